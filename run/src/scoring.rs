//! A trial's Table-I metrics from what was captured while it played: the acoustic events in the
//! trial's window against the schedule's events (paper section IV, DESIGN.md section 6), and
//! from the arms' events the gated-out plucks with their reasons, the safety violations and the
//! gate's latencies.

use audio::eval::{Heard, Latency, TrialMetrics, evaluate_schedule};
use guqin_core::clock::{Epoch, Span, Stamp};
use guqin_core::protocol::{AcousticEvent, AcousticKind, ArmEvent, ArmEventKind, Schedule, Side};
use guqin_core::rig::TimingConfig;
use guqin_core::wav::SAMPLE_RATE;

/// Listening goes on this long after the last motion, s.
pub const TAIL_S: f64 = 1.5;

/// The window a trial of `schedule` with T0 at `epoch` is scored in: from the first command to
/// `TAIL_S` after the last motion.
pub fn trial_window(schedule: &Schedule, epoch: Epoch) -> (Stamp, Stamp) {
    (epoch.at(schedule.right.start_s.min(schedule.left.start_s)), epoch.at(schedule.duration_s + TAIL_S))
}

/// How far ahead of its start a trial's T0 lies, s: the rig's lead time, then the arms'
/// pre-roll or, where the first command comes earlier, that.
pub fn lead_s(schedule: &Schedule, timing: &TimingConfig) -> f64 {
    let first_command =
        schedule.right.start_s.min(schedule.left.start_s) + schedule.right.latency_s.min(schedule.left.latency_s);
    timing.lead_time_s + timing.preroll_s.max(-first_command)
}

/// What a trial captured, on the performance clock.
#[derive(Debug, Clone, PartialEq)]
pub struct Captured {
    /// T0 of the trial.
    pub epoch: Epoch,
    /// The window its sound is scored in.
    pub from: Stamp,
    pub end: Stamp,
    /// Every acoustic event heard, with the instant it reached the orchestrator.
    pub heard: Vec<(AcousticEvent, Stamp)>,
    pub arm_events: Vec<ArmEvent>,
}

impl Captured {
    /// The acoustic events inside the trial's window.
    pub fn heard_in_run(&self) -> impl Iterator<Item = &(AcousticEvent, Stamp)> {
        self.heard.iter().filter(|(a, _)| a.t_on_ns >= self.from && a.t_on_ns <= self.end)
    }
}

/// Trial `trial` of `schedule` as `captured` scores, its ornamented notes heard in `sound` (the
/// trial's audio from the instant it starts at).
pub fn score(trial: usize, schedule: &Schedule, captured: &Captured, sound: (Stamp, &[i16])) -> TrialMetrics {
    let in_run: Vec<&(AcousticEvent, Stamp)> = captured.heard_in_run().collect();
    let heard: Vec<Heard> = in_run
        .iter()
        .map(|(a, _)| Heard {
            t: captured.epoch.since(a.t_on_ns),
            string: a.string,
            f0: a.f0_hz,
            slide: a.kind == AcousticKind::Slide,
        })
        .collect();
    let mut m = evaluate_schedule(trial, schedule, &heard);
    m.audio_event_latency_ms =
        Latency::of(&in_run.iter().map(|(a, at)| (*at - a.t_on_ns).millis()).collect::<Vec<_>>());
    let arm_events = &captured.arm_events;
    for e in arm_events {
        if let ArmEventKind::GatedOut { reason } = &e.kind {
            m.gated_out += 1;
            *m.gated_out_reasons.entry(reason.clone()).or_default() += 1;
        }
    }
    m.safety_violations = arm_events.iter().filter(|e| matches!(e.kind, ArmEventKind::LimitViolation { .. })).count();
    let ms = |f: fn(&ArmEventKind) -> Option<Span>| {
        Latency::of(&arm_events.iter().filter_map(|e| f(&e.kind)).map(Span::millis).collect::<Vec<_>>())
    };
    m.gate_latency_ms = ms(|k| match k {
        ArmEventKind::GateOpen { latency_ns } => Some(*latency_ns),
        _ => None,
    });
    m.query_rtt_ms = ms(|k| match k {
        ArmEventKind::QueryRtt { rtt_ns } => Some(*rtt_ns),
        _ => None,
    });
    for e in arm_events {
        if let ArmEventKind::Delay { delay_ns, .. } = e.kind {
            m.delay_ms[usize::from(e.side == Side::Right)] = Some(delay_ns.millis());
        }
    }
    let samples: Vec<f32> = sound.1.iter().map(|v| f32::from(*v) / 32768.0).collect();
    m.voice = audio::voice::score(schedule, &samples, f64::from(SAMPLE_RATE), captured.epoch.since(sound.0));
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::instrument::{Articulation, StringId};
    use guqin_core::protocol::{ScheduledEvent, Side, fixtures};

    const EPOCH: Epoch = Epoch(Stamp(10_000_000_000));

    /// Harmonics at hui 7 on `strings`, one a second from 0 s, each expected at 100 Hz per
    /// string number.
    fn schedule(strings: &[u8]) -> Schedule {
        let events = strings
            .iter()
            .enumerate()
            .map(|(i, s)| ScheduledEvent {
                expected_f0: 100.0 * f64::from(*s),
                ..fixtures::event(i + 1, *s, Articulation::Harmonic { hui: 7 }, i as f64)
            })
            .collect();
        fixtures::schedule(events, 0.0, 3.0)
    }

    fn heard(t_s: f64, string: u8, late_ms: i64) -> (AcousticEvent, Stamp) {
        let t_on_ns = EPOCH.at(t_s);
        let a = AcousticEvent {
            t_on_ns,
            kind: AcousticKind::Onset,
            string: StringId::new(string).ok(),
            f0_hz: 100.0 * f64::from(string),
            confidence: 1.0,
            loudness_dbfs: -20.0,
            snr_db: 30.0,
        };
        (a, t_on_ns + Span::from_millis(late_ms))
    }

    fn arm(kind: ArmEventKind) -> ArmEvent {
        ArmEvent { side: Side::Right, t_ns: EPOCH.0, event: Some(3), kind }
    }

    #[test]
    fn a_trial_scores_what_was_heard_in_its_window_and_what_the_arms_reported() {
        let captured = Captured {
            epoch: EPOCH,
            from: EPOCH.at(-0.5),
            end: EPOCH.at(2.5),
            // Events 1 and 2 heard 140 ms before they reached the orchestrator; one onset after
            // the window is not this trial's.
            heard: vec![heard(0.0, 5, 140), heard(1.0, 6, 140), heard(2.9, 7, 140)],
            arm_events: vec![
                arm(ArmEventKind::GateOpen { latency_ns: Span(300_000) }),
                arm(ArmEventKind::GatedOut { reason: "no reply from the gate by the stroke".into() }),
                arm(ArmEventKind::QueryRtt { rtt_ns: Span(400_000) }),
                arm(ArmEventKind::Delay { delay_ns: Span(28_500_000), measurements: 900 }),
            ],
        };
        let m = score(1, &schedule(&[5, 6, 7]), &captured, (EPOCH.0, &[]));
        assert_eq!((m.events, m.correct, m.unmatched, m.extra), (3, 2, 1, 0), "{m:?}");
        assert_eq!(m.gated_out, 1);
        assert_eq!(m.gated_out_reasons.get("no reply from the gate by the stroke"), Some(&1));
        assert_eq!(m.audio_event_latency_ms.as_ref().map(|l| (l.count, l.p50)), Some((2, 140.0)));
        assert_eq!(m.gate_latency_ms.as_ref().map(|l| l.p50), Some(0.3));
        assert_eq!(m.query_rtt_ms.as_ref().map(|l| l.p50), Some(0.4));
        assert_eq!(m.safety_violations, 0);
        assert_eq!(m.delay_ms, [None, Some(28.5)], "the right arm measured its delay, the left did not");
    }
}
