//! The right hand's role: Hover -> Pre-pluck -> Pluck -> Retract for every event; before a
//! harmonic pluck it asks the left hand's tactile gate, and plucks only once the gate is open.

use std::collections::HashMap;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use guqin_core::clock::{Clock, Epoch, MonotonicClock, Silence, Span, Stamp};
use guqin_core::protocol::{ArmEventKind, ArmTrajectory, GateRequest, Phase, Schedule};
use guqin_core::rig::WaitsConfig;
use guqin_core::robot::{JointVector, min_jerk};

use crate::link::{Link, lock};
use crate::{Measured, Proprioception, Role};

/// The gate is asked this long before the stroke is due.
pub const GATE_LEAD_S: f64 = 0.06;
/// Commands or measurements this far behind the clock are being caught up after a stall.
const CATCHING_UP: Span = Span::from_millis(10);
/// Of a gap in the waiting (this host froze), at most this much counts.
const AWAIT_STEP: Span = Span::from_millis(5);

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gate {
    Asked,
    Open,
    Closed,
}

/// The tactile gate of each harmonic event of a run: asked, then decided once, open or closed.
#[derive(Default)]
pub struct Gates {
    state: Mutex<HashMap<usize, Gate>>,
    decided: Condvar,
}

impl Gates {
    pub fn get(&self, event: usize) -> Option<Gate> {
        lock(&self.state).get(&event).copied()
    }

    /// Sets the gate whatever it was.
    pub fn set(&self, event: usize, gate: Gate) {
        lock(&self.state).insert(event, gate);
        self.decided.notify_all();
    }

    /// Decides an asked gate; false if it was decided already (that decision stands).
    pub fn decide(&self, event: usize, gate: Gate) -> bool {
        let mut state = lock(&self.state);
        let asked = state.get(&event) == Some(&Gate::Asked);
        if asked {
            state.insert(event, gate);
            self.decided.notify_all();
        }
        asked
    }

    /// The gate once it is decided, or still `Asked` after `limit` of waiting in the waking
    /// time of `clock` (a freeze of the host counts `AWAIT_STEP` at most).
    pub fn await_decision(&self, event: usize, limit: Span, clock: &dyn Clock) -> Option<Gate> {
        let mut waited = Silence::new(limit, AWAIT_STEP, clock.now());
        let mut state = lock(&self.state);
        loop {
            let gate = state.get(&event).copied();
            if gate != Some(Gate::Asked) || waited.check(clock.now(), Stamp::default()).is_some() {
                return gate;
            }
            state = self
                .decided
                .wait_timeout(state, Duration::from_millis(1))
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .0;
        }
    }

    pub fn clear(&self) {
        lock(&self.state).clear();
    }
}

/// The right hand's role over the shared loop.
pub struct Plucker {
    link: Arc<dyn Link>,
    epoch: Epoch,
    /// Stroke start and t_K of every harmonic event, by index.
    harmonics: Vec<(usize, f64, f64)>,
    /// The last event of the schedule looked at.
    known: usize,
    gates: Arc<Gates>,
    settled: Proprioception,
    /// The gate's answer is waited for this much past the stroke's command time, s (the rig's
    /// `waits.gate_reply_s`): the pluck is decided at the stroke (`Plucker::command`), not by
    /// the transport's timeout, which on a host that stalls can fire before a reply already
    /// sent is read.
    reply_s: f64,
    /// While a stall is caught up, the stroke waits this long at most for its gate's answer, s
    /// (`waits.gate_catch_up_s`: the twin catches up 150 ms in 15 ms; the orchestrator cuts off
    /// an arm silent for 200 ms), counted in this process's waking time: a further stall of the
    /// host holds up the answer too.
    catch_up_s: f64,
}

impl Plucker {
    /// A plucker whose strokes start only within `eps_arm` (rad) of their command and whose
    /// gates are waited for as `waits` says.
    pub fn new(link: Arc<dyn Link>, eps_arm: f64, waits: &WaitsConfig) -> Self {
        Plucker {
            link,
            epoch: Epoch::default(),
            harmonics: Vec::new(),
            known: 0,
            gates: Arc::default(),
            settled: Proprioception::new(eps_arm),
            reply_s: waits.gate_reply_s,
            catch_up_s: waits.gate_catch_up_s,
        }
    }

    /// The gates of the run under way.
    pub fn gates(&self) -> &Gates {
        &self.gates
    }

    /// Asks the gate for `event`, whose stroke is commanded at `deadline` (s after T0).
    fn ask(&self, event: usize, t_k: f64, deadline: f64) {
        let (link, gates) = (self.link.clone(), self.gates.clone());
        let request = GateRequest { event, t_k_ns: self.epoch.at(t_k) };
        let timeout = (self.epoch.at(deadline + self.reply_s) - link.now()).max(Span::from_millis(1)).to_std();
        gates.set(event, Gate::Asked);
        let asker = link.clone();
        asker.ask_gate(
            request,
            timeout,
            Box::new(move |result| {
                // The stroke may have been skipped already; that decision stands.
                if gates.decide(event, if result.is_ok() { Gate::Open } else { Gate::Closed }) {
                    let kind = match result {
                        Ok(r) => ArmEventKind::GateOpen { latency_ns: link.now() - r.decided_ns },
                        Err(reason) => ArmEventKind::GatedOut { reason },
                    };
                    link.report(link.now(), Some(event), kind);
                } else {
                    tracing::debug!(event, "the gate answered after the pluck was decided; it stays skipped");
                }
                // The raw round trip to the same process, right after, under the same load.
                if let Some(rtt_ns) = link.ping(event as u64) {
                    link.report(link.now(), Some(event), ArmEventKind::QueryRtt { rtt_ns });
                }
            }),
        );
    }

    /// Whether a stall is being caught up: command time `t` is well behind the clock (the loop
    /// is sending the commands it missed) or the arm's latest measurement is (the sensor streams
    /// are still catching up).
    fn catching_up(&self, t: f64, measured: Option<Measured>) -> bool {
        let now = self.link.now();
        let behind = |at: Stamp| now - at > CATCHING_UP;
        behind(self.epoch.at(t)) || measured.is_some_and(|m| behind(m.t))
    }

    /// Closes the gate of `event` if it is still unanswered, reporting why.
    fn close(&self, event: usize, reason: String) {
        if self.gates.decide(event, Gate::Closed) {
            self.link.report(self.link.now(), Some(event), ArmEventKind::GatedOut { reason });
        }
    }
}

impl Role for Plucker {
    fn start(&mut self, schedule: &Schedule, epoch: Epoch) {
        self.epoch = epoch;
        self.gates.clear();
        self.settled.start(epoch);
        self.harmonics.clear();
        self.known = 0;
        self.extend(schedule);
    }

    fn extend(&mut self, schedule: &Schedule) {
        let stroke = |i: usize| {
            schedule.right.phases.iter().rev().find(|p| p.event == i && p.phase == Phase::Pluck).map(|p| p.start_s)
        };
        let new = schedule.events.iter().filter(|e| e.index > self.known);
        self.harmonics.extend(new.filter(|e| e.harmonic()).filter_map(|e| Some((e.index, stroke(e.index)?, e.t_k))));
        self.known = schedule.events.last().map_or(self.known, |e| e.index);
    }

    fn command(
        &mut self,
        t: f64,
        planned: JointVector,
        traj: &ArmTrajectory,
        measured: Option<Measured>,
    ) -> JointVector {
        // `t` is command time; the arm is where these commands put it `latency_s` later.
        let arm_t = t + traj.latency_s;
        // The stroke starts only from a settled pre-pluck pose; otherwise it is skipped.
        if let Some(span) = traj.phase_at(arm_t).filter(|s| s.phase == Phase::Pluck)
            && !self.settled.decided(span.event)
            && let Err(unsettled) = self.settled.verdict(span.event, traj, t, measured)
        {
            self.gates.set(span.event, Gate::Closed);
            let reason = unsettled.to_string();
            for kind in [
                ArmEventKind::Unsettled { deviation_rad: unsettled.deviation_rad() },
                ArmEventKind::GatedOut { reason },
            ] {
                self.link.report(self.link.now(), Some(span.event), kind);
            }
        }
        for &(event, stroke_start, t_k) in &self.harmonics {
            if self.gates.get(event).is_none() && arm_t >= stroke_start - GATE_LEAD_S && arm_t < stroke_start {
                self.ask(event, t_k, stroke_start - traj.latency_s);
            }
        }
        // A pluck whose gate is not open when its stroke must be commanded is skipped: from
        // pre-pluck straight to the retract pose, which passes above the string.
        let Some(span) = traj.phase_at(arm_t).filter(|s| matches!(s.phase, Phase::Pluck | Phase::Retract)) else {
            return planned;
        };
        if self.gates.get(span.event) == Some(Gate::Asked) {
            // While a stall is caught up, the left hand's readings up to t_K are held up as this
            // arm's own are: its answer is waited for (the arm holds the pre-pluck pose meanwhile).
            let reason = if self.catching_up(t, measured) {
                self.gates.await_decision(span.event, Span::from_secs(self.catch_up_s), &MonotonicClock);
                format!(
                    "no reply from the gate after waiting {} s at the stroke (waits.gate_catch_up_s)",
                    self.catch_up_s
                )
            } else {
                "no reply from the gate by the stroke".to_owned()
            };
            self.close(span.event, reason);
        }
        if matches!(self.gates.get(span.event), None | Some(Gate::Open)) {
            return planned;
        }
        let find = |phase| traj.phases.iter().find(|p| p.event == span.event && p.phase == phase);
        let (Some(p), Some(r)) = (find(Phase::Pluck), find(Phase::Retract)) else { return planned };
        let (a, b) = (traj.command_for(p.start_s).unwrap_or(planned), traj.command_for(r.end_s).unwrap_or(planned));
        let s = min_jerk((arm_t - p.start_s) / (r.end_s - p.start_s));
        std::array::from_fn(|j| a[j] + (b[j] - a[j]) * s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::recording::{Recorded, one_event};
    use guqin_core::clock::ManualClock;
    use guqin_core::clock::Span;
    use guqin_core::instrument::Articulation;
    use guqin_core::protocol::{GateReply, PhaseSpan};
    use guqin_core::rig::Rig;

    #[test]
    fn a_gate_is_decided_once_and_its_answer_awaited() {
        let gates = Arc::new(Gates::default());
        gates.set(1, Gate::Asked);
        assert_eq!(
            gates.await_decision(1, Span::from_millis(20), &MonotonicClock),
            Some(Gate::Asked),
            "unanswered after the wait"
        );
        let answering = {
            let gates = gates.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(5));
                gates.decide(1, Gate::Open)
            })
        };
        assert_eq!(
            gates.await_decision(1, Span::from_secs(1.0), &MonotonicClock),
            Some(Gate::Open),
            "woken by the answer"
        );
        assert!(answering.join().unwrap());
        assert!(!gates.decide(1, Gate::Closed), "an answer after the decision changes nothing");
        assert_eq!(gates.get(1), Some(Gate::Open));
        assert_eq!(gates.await_decision(2, Span::from_secs(1.0), &MonotonicClock), None, "never asked");
    }

    #[test]
    fn a_stall_of_the_host_counts_only_a_step_of_the_wait_for_an_answer() {
        // The waiting clock jumps a whole second between two looks (the host froze): that gap
        // counts 5 ms, so a 100 ms wait is not over after it.
        let gates = Gates::default();
        gates.set(1, Gate::Asked);
        let clock = ManualClock::new(Stamp(0));
        let frozen = {
            let clock = clock.clone();
            std::thread::spawn(move || {
                clock.advance(Span::from_secs(1.0));
                std::thread::sleep(Duration::from_millis(20));
                clock.advance(Span::from_secs(1.0));
            })
        };
        let (gates, started) = (Arc::new(gates), std::time::Instant::now());
        let answer = {
            let gates = gates.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(60));
                gates.decide(1, Gate::Open)
            })
        };
        assert_eq!(
            gates.await_decision(1, Span::from_millis(100), &clock),
            Some(Gate::Open),
            "still waiting at the answer"
        );
        assert!(started.elapsed() >= Duration::from_millis(60));
        frozen.join().unwrap();
        assert!(answer.join().unwrap());
    }

    /// One harmonic event 1: pre-pluck 0.0-0.1 s, pluck 0.1-0.15 s, retract 0.15-0.3 s; joint 0
    /// of the plan is 1 in the middle of the stroke (0.11-0.14 s), 0 elsewhere.
    fn harmonic() -> Schedule {
        let mut s = one_event(Articulation::Harmonic { hui: 7 });
        let span = |phase, start_s, end_s| PhaseSpan { event: 1, phase, start_s, end_s, finger: None, with: None };
        s.right.phases =
            vec![span(Phase::PrePluck, 0.0, 0.1), span(Phase::Pluck, 0.1, 0.15), span(Phase::Retract, 0.15, 0.3)];
        s.right.latency_s = 0.0;
        s.right.q = (0..=400)
            .map(|k| {
                let t = k as f64 / 1000.0 - 0.1;
                std::array::from_fn(|j| if j == 0 && (0.11..0.14).contains(&t) { 1.0 } else { 0.0 })
            })
            .collect();
        s.right.start_s = -0.1;
        s.right.rate_hz = 1000.0;
        s
    }

    /// Drives `plucker` over the schedule from -0.1 s to 0.3 s at 1 kHz, the arm exactly where
    /// it was commanded; the commands of joint 0 during the stroke.
    fn play(plucker: &mut Plucker, link: &Recorded, schedule: &Schedule, pause_before_stroke: Duration) -> Vec<f64> {
        plucker.start(schedule, Epoch::default());
        let traj = &schedule.right;
        let mut stroke = Vec::new();
        for k in 0..=400 {
            let t = k as f64 / 1000.0 - 0.1;
            link.clock.set(Epoch::default().at(t));
            if k == 200 {
                std::thread::sleep(pause_before_stroke);
            }
            let planned = traj.sample(t).unwrap();
            let measured = Some(Measured { t: link.clock.now(), q: planned });
            let q = plucker.command(t, planned, traj, measured);
            if (0.1..0.15).contains(&t) {
                stroke.push(q[0]);
            }
        }
        stroke
    }

    fn reply() -> GateReply {
        GateReply { event: 1, contact_ns: Stamp(0), force: 1.0, decided_ns: Stamp(0) }
    }

    #[test]
    fn an_open_gate_plucks_as_planned() {
        let link = Recorded::new(Ok(reply()), Duration::ZERO);
        let mut plucker = Plucker::new(link.clone(), 0.05, &Rig::default_rig().unwrap().waits);
        let stroke = play(&mut plucker, &link, &harmonic(), Duration::from_millis(50));
        assert!(stroke.contains(&1.0), "{stroke:?}");
        assert_eq!(plucker.gates().get(1), Some(Gate::Open));
        assert!(link.kinds().iter().any(|(e, k)| *e == Some(1) && matches!(k, ArmEventKind::GateOpen { .. })));
    }

    #[test]
    fn a_late_answer_finds_the_gate_closed_and_the_stroke_skipped() {
        let link = Recorded::new(Ok(reply()), Duration::from_millis(300));
        let mut plucker = Plucker::new(link.clone(), 0.05, &Rig::default_rig().unwrap().waits);
        let stroke = play(&mut plucker, &link, &harmonic(), Duration::ZERO);
        assert!(stroke.iter().all(|q| *q == 0.0), "the stroke passes above the string: {stroke:?}");
        std::thread::sleep(Duration::from_millis(400));
        assert_eq!(plucker.gates().get(1), Some(Gate::Closed), "the late answer changes nothing");
        let kinds = link.kinds();
        let closed: Vec<_> = kinds.iter().filter(|(_, k)| matches!(k, ArmEventKind::GatedOut { .. })).collect();
        assert_eq!(closed.len(), 1, "{kinds:?}");
        assert!(!kinds.iter().any(|(_, k)| matches!(k, ArmEventKind::GateOpen { .. })), "{kinds:?}");
    }

    #[test]
    fn a_refused_gate_closes_with_its_reason() {
        let link = Recorded::new(Err("no validated contact before the pluck onset".into()), Duration::ZERO);
        let mut plucker = Plucker::new(link.clone(), 0.05, &Rig::default_rig().unwrap().waits);
        let stroke = play(&mut plucker, &link, &harmonic(), Duration::from_millis(50));
        assert!(stroke.iter().all(|q| *q == 0.0), "{stroke:?}");
        let kinds = link.kinds();
        assert!(
            kinds
                .iter()
                .any(|(_, k)| matches!(k, ArmEventKind::GatedOut { reason } if reason.contains("no validated"))),
            "{kinds:?}"
        );
    }
}
