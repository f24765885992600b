//! The left hand's role: Approach -> Touch -> Hold -> Release for harmonics, Press -> Hold ->
//! Release for stopped notes; its tactile stream, and the gate it answers once contact is
//! validated (paper section III-D).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use guqin_core::clock::{Epoch, Span, Stamp};
use guqin_core::protocol::TactileSample;
use guqin_core::protocol::{ArmEventKind, ArmMeasurement, ArmTrajectory, GateReply, GateRequest, Phase, Schedule};
use guqin_core::rig::GatingConfig;
use guqin_core::robot::JointVector;
use transport::{Bus, Incoming};

use crate::link::{Link, lock};
use crate::{Measured, Proprioception, Role};

/// Force is judged on the mean of the last few samples.
pub const FORCE_WINDOW: Span = Span::from_millis(5);
/// A gate with no tactile reading up to t_K is closed this long after t_K.
pub const STREAM_GRACE: Span = Span::from_millis(250);

/// How fast the sensor's baseline follows the readings while the fingertip is off the string,
/// s: slow against an approach (a reading climbing to the threshold in 10-20 ms moves it by a
/// few hundredths), fast against a force-sensing resistor's drift (minutes).
pub const BASELINE_TAU_S: f64 = 0.5;

/// What the tactile stream says about contact now. Readings are tared: the force is the reading
/// less the sensor's baseline, which follows the readings while the hand is away from the
/// strings (a resistive sensor's offset drifts; unloaded it reads its offset, not zero). Only
/// then: a light touch below the contact threshold would otherwise be tared off, and the next
/// touch read lighter.
#[derive(Debug, Default)]
pub struct Tactile {
    /// Onset of the current contact.
    since: Option<Stamp>,
    /// The forces of the last `FORCE_WINDOW`.
    recent: VecDeque<(Stamp, f64)>,
    /// The reading with nothing touching; none before the first reading away from the strings
    /// (until then the force is the reading).
    baseline: Option<f64>,
}

/// The gate's answer to a request, once there is one.
pub type Answer = Result<GateReply, &'static str>;

impl Tactile {
    /// The force the reading `raw` stands for, against the baseline so far.
    pub fn tared(&self, raw: f64) -> f64 {
        raw - self.baseline.unwrap_or(0.0)
    }

    /// Takes the reading `raw` of instant `at`, taken with the hand away from the strings
    /// (`away`) or not; Some(true) when contact begins, Some(false) when it ends.
    pub fn update(&mut self, at: Stamp, raw: f64, threshold: f64, away: bool) -> Option<bool> {
        let previous = self.latest();
        if away && self.baseline.is_none() {
            self.baseline = Some(raw);
        }
        let force = self.tared(raw);
        self.recent.push_back((at, force));
        while self.recent.front().is_some_and(|(t, _)| *t < at - FORCE_WINDOW) {
            self.recent.pop_front();
        }
        let contact = force > threshold;
        if away
            && !contact
            && let (Some(b), Some(previous)) = (self.baseline, previous)
        {
            let share = ((at - previous).secs() / BASELINE_TAU_S).clamp(0.0, 1.0);
            self.baseline = Some(b + (raw - b) * share);
        }
        match (contact, self.since) {
            (true, None) => {
                self.since = Some(at);
                Some(true)
            }
            (false, Some(_)) => {
                self.since = None;
                Some(false)
            }
            _ => None,
        }
    }

    /// The instant of the latest reading.
    pub fn latest(&self) -> Option<Stamp> {
        self.recent.back().map(|(t, _)| *t)
    }

    fn force(&self) -> f64 {
        self.recent.iter().map(|(_, r)| r).sum::<f64>() / self.recent.len().max(1) as f64
    }

    /// Validated contact: onset before t_K, the force of the last readings inside the band.
    pub fn validated(&self, t_k: Stamp, g: &GatingConfig) -> Option<(Stamp, f64)> {
        let since = self.since.filter(|s| *s < t_k)?;
        let f = self.force();
        (f >= g.force_min && f <= g.force_max).then_some((since, f))
    }

    /// The gate's answer to `req` at `now`, or None while it cannot be told yet. Judged in the
    /// stream's own time: after a stall of this host the readings up to t_K may still be on
    /// their way, so no reading past t_K means waiting (up to `STREAM_GRACE`), not no.
    pub fn answer(&self, req: &GateRequest, g: &GatingConfig, now: Stamp) -> Option<Answer> {
        if let Some((contact_ns, force)) = self.validated(req.t_k_ns, g) {
            return Some(Ok(GateReply { event: req.event, contact_ns, force, decided_ns: now }));
        }
        if self.latest().is_some_and(|t| t >= req.t_k_ns) {
            return Some(Err("no validated contact before the pluck onset"));
        }
        (now >= req.t_k_ns + STREAM_GRACE).then_some(Err("no tactile reading up to the pluck onset"))
    }
}

/// The left hand's tactile side: the stream it keeps from the measurements and the gate it
/// answers from it.
pub struct Touch {
    pub link: Arc<dyn Link>,
    pub gating: GatingConfig,
    pub tactile: Mutex<Tactile>,
    /// Whether the hand is away from the strings now (as its motion says: `Toucher`), so that
    /// the sensor's baseline may follow its readings.
    away: AtomicBool,
}

impl Touch {
    pub fn new(link: Arc<dyn Link>, gating: GatingConfig) -> Arc<Self> {
        Arc::new(Touch { link, gating, tactile: Mutex::default(), away: AtomicBool::new(true) })
    }

    /// The hand is away from the strings (`away`) or on its way to or on one.
    pub fn hand_away(&self, away: bool) {
        self.away.store(away, Ordering::Relaxed);
    }

    /// Takes a measurement's tactile reading, if any: the sample to publish, and a contact
    /// event when contact begins or ends (at the reading's own instant: read late after a
    /// stall, a contact still began on time).
    pub fn on_measurement(&self, m: &ArmMeasurement) -> Option<TactileSample> {
        let raw = m.tactile_raw?;
        let threshold = self.gating.contact_threshold;
        let (change, force) = {
            let mut tactile = lock(&self.tactile);
            let change = tactile.update(m.t_ns, raw, threshold, self.away.load(Ordering::Relaxed));
            (change, tactile.recent.back().map_or(raw, |(_, f)| *f))
        };
        if let Some(on) = change {
            let kind = if on { ArmEventKind::Contact { force } } else { ArmEventKind::ContactEnd };
            self.link.report(m.t_ns, None, kind);
        }
        Some(TactileSample { t_ns: m.t_ns, raw, force, contact: force > threshold })
    }

    /// The gate's answer to `req` now, or None while the stream cannot tell yet.
    pub fn answer(&self, req: &GateRequest) -> Option<Answer> {
        lock(&self.tactile).answer(req, &self.gating, self.link.now())
    }

    /// Waits for the answer to `req`, looking every 200 us.
    pub fn await_answer(&self, req: &GateRequest) -> Answer {
        loop {
            if let Some(answer) = self.answer(req) {
                return answer;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Answers the gate requests on the bus until `stop`, each in a thread of its own (several
    /// harmonics may be asked about at once).
    pub fn serve_gates(self: &Arc<Self>, bus: &Bus, stop: &AtomicBool) -> anyhow::Result<()> {
        let served = bus.serve(&bus.keys().gate_harmonic_all())?;
        while !stop.load(Ordering::Relaxed) {
            if let Some(q) = served.recv_timeout(Duration::from_millis(100)) {
                let touch = self.clone();
                std::thread::spawn(move || touch.reply(q));
            }
        }
        Ok(())
    }

    fn reply(&self, q: Incoming) {
        let sent = match q.request::<GateRequest>() {
            Ok(req) => match self.await_answer(&req) {
                Ok(reply) => q.reply(&reply),
                Err(reason) => q.reply_err(reason),
            },
            Err(e) => q.reply_err(&format!("undecodable gate request: {e}")),
        };
        if let Err(e) = sent {
            tracing::warn!(error = %e, "gate answer not sent");
        }
    }
}

/// The left hand's motion: it goes down to the string only from a settled approach pose; an
/// unsettled arm holds the approach pose through the event (no contact, so no open gate).
pub struct Toucher {
    touch: Arc<Touch>,
    settled: Proprioception,
    /// Events whose contact is skipped.
    skipped: Vec<usize>,
}

impl Toucher {
    /// The motion of the hand whose tactile side is `touch`.
    pub fn new(touch: Arc<Touch>, eps_arm: f64) -> Self {
        Toucher { touch, settled: Proprioception::new(eps_arm), skipped: Vec::new() }
    }
}

impl Role for Toucher {
    fn start(&mut self, _: &Schedule, epoch: Epoch) {
        self.settled.start(epoch);
        self.skipped.clear();
    }

    fn command(
        &mut self,
        t: f64,
        planned: JointVector,
        traj: &ArmTrajectory,
        measured: Option<Measured>,
    ) -> JointVector {
        let arm_t = t + traj.latency_s;
        // Away from the strings where the arm is now (its command of `latency_s` ago) and where
        // this command sends it.
        let away = |t: f64| traj.phase_at(t).is_none_or(|s| matches!(s.phase, Phase::Idle | Phase::Approach));
        self.touch.hand_away(away(t) && away(arm_t));
        let Some(span) = traj.phase_at(arm_t) else { return planned };
        if span.phase == Phase::Approach
            && !self.settled.decided(span.event)
            && let Err(unsettled) = self.settled.verdict(span.event, traj, t, measured)
        {
            self.skipped.push(span.event);
            let kind = ArmEventKind::Unsettled { deviation_rad: unsettled.deviation_rad() };
            self.touch.link.report(self.touch.link.now(), Some(span.event), kind);
        }
        if !self.skipped.contains(&span.event) {
            return planned;
        }
        // The approach pose is where the event's Release ends too: holding it is continuous.
        let approach = traj.phases.iter().find(|p| p.event == span.event && p.phase == Phase::Approach);
        approach.and_then(|p| traj.command_for(p.start_s)).unwrap_or(planned)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::recording::{Recorded, one_event};
    use guqin_core::instrument::Articulation;
    use guqin_core::protocol::{PhaseSpan, Side};

    fn gating() -> GatingConfig {
        GatingConfig { eps_arm: 0.05, eps_hand: 0.05, force_min: 0.2, force_max: 0.8, contact_threshold: 0.1 }
    }

    /// Readings every ms from 0: `raw(t_ms)`.
    fn stream(until_ms: i64, raw: impl Fn(i64) -> f64) -> Tactile {
        let mut t = Tactile::default();
        for ms in 0..=until_ms {
            t.update(ms_(ms), raw(ms), gating().contact_threshold, true);
        }
        t
    }

    /// The instant `ms` ms after the clock's origin.
    fn ms_(ms: i64) -> Stamp {
        Stamp::default() + Span::from_millis(ms)
    }

    const T_K: Stamp = Stamp(50_000_000);

    fn ask(t: &Tactile, now: Stamp) -> Option<Answer> {
        t.answer(&GateRequest { event: 3, t_k_ns: T_K }, &gating(), now)
    }

    #[test]
    fn contact_is_validated_only_inside_the_force_band_and_before_the_pluck() {
        let pressed = |f: f64| stream(60, move |ms| if ms >= 20 { f } else { 0.0 });
        let reply = ask(&pressed(0.5), ms_(60)).unwrap().unwrap();
        assert_eq!((reply.event, reply.contact_ns), (3, ms_(20)));
        assert_eq!(ask(&pressed(0.9), ms_(60)), Some(Err("no validated contact before the pluck onset")), "too hard");
        assert_eq!(ask(&pressed(0.15), ms_(60)), Some(Err("no validated contact before the pluck onset")), "too light");
        let late = stream(60, |ms| if ms >= 55 { 0.5 } else { 0.0 });
        assert!(ask(&late, ms_(60)).unwrap().is_err(), "contact after t_K does not open the gate");
    }

    #[test]
    fn a_sensor_offset_is_tared_off_and_a_slow_drift_followed_while_nothing_touches() {
        // Unloaded the sensor reads 0.3 (past the contact threshold itself); the press adds 0.5
        // at 20 ms.
        let pressed = stream(60, |ms| 0.3 + if ms >= 20 { 0.5 } else { 0.0 });
        let reply = ask(&pressed, ms_(60)).unwrap().unwrap();
        assert_eq!(reply.contact_ns, ms_(20));
        assert!((reply.force - 0.5).abs() < 1e-3, "{reply:?}");
        // Drifting 0.1 a second and never touched: after 3 s the baseline is behind by the rate
        // times its time constant, not by the drift's 0.3, and there was never a contact.
        let drift = |ms: i64| 0.3 + 1e-4 * ms as f64;
        let untouched = stream(3000, drift);
        let behind = untouched.tared(drift(3000));
        assert!(behind > 0.0 && behind < 1.1 * 0.1 * BASELINE_TAU_S, "{behind}");
        assert_eq!(untouched.since, None);
    }

    #[test]
    fn a_stream_behind_the_pluck_is_waited_for_then_the_gate_closes() {
        let behind = stream(30, |_| 0.0);
        assert_eq!(ask(&behind, T_K + Span::from_millis(100)), None, "the readings up to t_K may be on their way");
        assert_eq!(ask(&behind, T_K + STREAM_GRACE), Some(Err("no tactile reading up to the pluck onset")));
    }

    #[test]
    fn contact_onsets_and_ends_are_reported_at_the_readings_instant() {
        let link = Recorded::new(Err(String::new()), Duration::ZERO);
        let touch = Touch::new(link.clone(), gating());
        let measurement = |ns, tactile_raw| ArmMeasurement {
            side: Side::Left,
            t_ns: Stamp(ns),
            q: [0.0; 6],
            finger: None,
            tactile_raw,
        };
        let reading = |ns, raw| measurement(ns, Some(raw));
        assert!(touch.on_measurement(&reading(1, 0.0)).is_some_and(|s| !s.contact));
        assert!(touch.on_measurement(&reading(2, 0.5)).is_some_and(|s| s.contact));
        touch.on_measurement(&reading(3, 0.5));
        touch.on_measurement(&reading(4, 0.0));
        let kinds = link.kinds();
        assert_eq!(kinds.len(), 2, "{kinds:?}");
        assert!(matches!(kinds[0].1, ArmEventKind::Contact { force } if force == 0.5));
        assert!(matches!(kinds[1].1, ArmEventKind::ContactEnd));
        assert_eq!(touch.on_measurement(&measurement(5, None)), None, "no tactile reading");
    }

    #[test]
    fn an_unsettled_arm_holds_the_approach_pose_through_the_event() {
        let mut s = one_event(Articulation::Harmonic { hui: 7 });
        let span = |phase, start_s, end_s| PhaseSpan { event: 1, phase, start_s, end_s, finger: None, with: None };
        s.left.phases = vec![span(Phase::Approach, 0.0, 0.1), span(Phase::Touch, 0.1, 0.2)];
        s.left.q = (0..=400).map(|k| std::array::from_fn(|j| if j == 0 { k as f64 / 400.0 } else { 0.0 })).collect();
        let link = Recorded::new(Err(String::new()), Duration::ZERO);
        let mut toucher = Toucher::new(Touch::new(link.clone(), gating()), 0.05);
        toucher.start(&s, Epoch::default());
        let traj = &s.left;
        let approach = traj.command_for(0.0).unwrap();
        // Measured 0.2 rad off the command at the approach: the touch is skipped.
        let off = Measured { t: Stamp(0), q: std::array::from_fn(|j| approach[j] + if j == 0 { 0.2 } else { 0.0 }) };
        let held = toucher.command(0.0, approach, traj, Some(off));
        let later = toucher.command(0.15, traj.sample(0.15).unwrap(), traj, None);
        assert_eq!((held, later), (approach, approach));
        assert!(matches!(link.kinds()[..], [(Some(1), ArmEventKind::Unsettled { .. })]), "{:?}", link.kinds());
        // Settled in the next run, it moves as planned.
        toucher.start(&s, Epoch::default());
        let on = Measured { t: Stamp(0), q: approach };
        assert_eq!(toucher.command(0.0, approach, traj, Some(on)), approach);
        assert_eq!(toucher.command(0.15, traj.sample(0.15).unwrap(), traj, None), traj.sample(0.15).unwrap());
    }
}
