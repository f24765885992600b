//! The audio node's listening, pure: the schedule it listens for (taken, or refused with its
//! reason) and every detection stamped on the performance clock as an acoustic event.

use guqin_core::clock::Span;
use guqin_core::protocol::{
    AcousticEvent, AcousticKind, InvalidWindow, Node, Schedule, ScheduleAck, ScheduleWindow, Streaming,
};

use crate::analysis::{Analyzer, Listening, SAMPLE_RATE};
use crate::source::Block;

/// Listens for the pitches of the last schedule taken; deaf until one is.
#[derive(Default)]
pub struct Listener {
    analyzer: Option<Analyzer>,
    /// The schedule's events so far (a streamed one's windows add to them), no trajectory.
    held: Option<Streaming>,
    /// Samples the analyser has been given since the schedule was taken.
    analysed: u64,
}

impl Listener {
    /// Takes a schedule's events to listen for, or refuses it (keeping what it listened for).
    pub fn take(&mut self, schedule: &Schedule) -> ScheduleAck {
        let ack = ScheduleAck::of(Node::Audio, schedule);
        if ack.refused.is_none() {
            self.analyzer = Some(Analyzer::new(Listening::of_schedule(schedule)));
            self.analysed = 0;
            let mut held = Streaming::new(schedule.clone());
            held.forget_before(f64::INFINITY);
            self.held = Some(held);
        }
        ack
    }

    /// Adds a window of the streamed schedule taken to what it listens for, or refuses it. A
    /// window held already (put again, or streamed again for the next trial) is taken as it is;
    /// one ahead of its turn (one before it was lost on the way) is left for its re-put: `None`,
    /// no acknowledgement.
    pub fn extend(&mut self, window: &ScheduleWindow) -> Option<ScheduleAck> {
        let taken = match (&mut self.held, &mut self.analyzer) {
            (Some(held), _) if held.holds(window) => Ok(()),
            (Some(held), Some(analyzer)) => held.append(window.clone()).map(|()| {
                held.forget_before(f64::INFINITY);
                analyzer.listen_for(Listening::of_schedule(held.schedule()));
            }),
            _ => Err(InvalidWindow::NoHead { index: window.index, found: window.schedule_id }),
        };
        if matches!(taken, Err(InvalidWindow::OutOfTurn { .. })) {
            return None;
        }
        Some(ScheduleAck::of_window(Node::Audio, window, taken))
    }

    pub fn listening(&self) -> bool {
        self.analyzer.is_some()
    }

    /// The events heard in `block`, at the instant each onset was heard or each slide arrived
    /// (the block's first sample was heard at `block.t`).
    pub fn hear(&mut self, block: &Block) -> Vec<AcousticEvent> {
        let Some(a) = self.analyzer.as_mut() else { return Vec::new() };
        let first = self.analysed;
        self.analysed += block.samples.len() as u64;
        a.push(&block.samples)
            .into_iter()
            .map(|d| AcousticEvent {
                t_on_ns: block.t + Span::of_samples(d.onset_sample as i64 - first as i64, SAMPLE_RATE),
                kind: if d.slide { AcousticKind::Slide } else { AcousticKind::Onset },
                string: d.string,
                f0_hz: d.f0,
                confidence: d.confidence,
                loudness_dbfs: d.loudness_dbfs,
                snr_db: d.snr_db,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::clock::Stamp;
    use guqin_core::instrument::Articulation;
    use guqin_core::protocol::fixtures;

    /// A decaying tone (full scale 0.1, eight partials) starting at sample `start` of `len`.
    fn tone(len: usize, start: usize, f0: f64) -> Vec<f32> {
        (0..len)
            .map(|i| {
                let t = i.saturating_sub(start) as f64 / 48_000.0;
                let on = if i >= start { 1.0 } else { 0.0 };
                on * (1..=8)
                    .map(|k| (std::f64::consts::TAU * f0 * k as f64 * t).sin() * (-3.0 * t).exp() * 0.1 / k as f64)
                    .sum::<f64>()
            })
            .map(|x| x as f32)
            .collect()
    }

    #[test]
    fn an_onset_is_stamped_on_the_performance_clock_from_its_block() {
        let schedule = fixtures::schedule(vec![fixtures::event(1, 5, Articulation::Open, 0.5)], 0.0, 2.0);
        let f0 = schedule.events[0].expected_f0;
        let mut l = Listener::default();
        assert!(l.take(&schedule).refused.is_none());
        // 2 s in 10 ms blocks, the first sample heard at 7 s; the pluck at 0.5 s.
        let x = tone(96_000, 24_000, f0);
        let t0 = Stamp(7_000_000_000);
        let heard: Vec<AcousticEvent> = x
            .chunks(480)
            .enumerate()
            .flat_map(|(k, c)| l.hear(&Block { t: t0 + Span::from_millis(10) * k as i64, samples: c.to_vec() }))
            .collect();
        assert_eq!(heard.len(), 1, "{heard:?}");
        assert_eq!(heard[0].string, Some(schedule.events[0].string));
        let late_ms = (heard[0].t_on_ns - (t0 + Span::from_millis(500))).millis();
        assert!(late_ms.abs() < 3.0, "heard {late_ms} ms from the pluck");
    }

    #[test]
    fn a_refused_schedule_leaves_the_listener_as_it_was() {
        let mut l = Listener::default();
        let mut broken = fixtures::schedule(vec![fixtures::event(1, 5, Articulation::Open, 0.5)], 0.0, 2.0);
        broken.right.q.clear();
        let ack = l.take(&broken);
        assert!(ack.refused.as_ref().is_some_and(|r| r.contains("no samples")), "{ack:?}");
        assert!(!l.listening());
        assert!(l.hear(&Block { t: Stamp(0), samples: vec![0.0; 480] }).is_empty(), "deaf until a schedule is taken");
    }
}
