//! arm-right: the right-hand executor (Elfin 3 + Wuji hand). Hover -> Pre-pluck -> Pluck ->
//! Retract for every event; before a harmonic pluck it asks the left arm's tactile gate.

use std::collections::HashMap;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use clap::Parser;
use executor::{Executor, Measured, Proprioception, Role, SimBackend};
use guqin_core::clock::{Clock, MonotonicClock, Silence};
use guqin_core::instrument::Articulation;
use guqin_core::protocol::*;
use guqin_core::robot::{JointVector, min_jerk};
use transport::{Bus, ClockClient, NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Right-arm executor: plucks, gated by the left hand's contact for harmonics")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

/// The gate is asked this long before the stroke is due.
const GATE_LEAD_S: f64 = 0.06;
/// A reply is waited for this much past the stroke's command time: the pluck is decided at the
/// stroke (`Plucker::command`), not by the transport's timeout, which on a host that stalls can
/// fire before a reply already sent is read.
const GATE_REPLY_GRACE_S: f64 = 0.25;
/// Commands or measurements this far behind the clock are being caught up after a stall.
const CATCHING_UP_NS: i64 = 10_000_000;
/// While a stall is caught up, the stroke waits this long at most for its gate's answer (the
/// twin catches up 150 ms in 15 ms; the orchestrator cuts off an arm silent for 200 ms),
/// counted in this process's waking time: a further stall of the host holds up the answer too.
const GATE_AWAIT_S: f64 = 0.1;
/// Of a gap in the waiting (this host froze), at most this much counts.
const AWAIT_STEP_NS: i64 = 5_000_000;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Gate {
    Asked,
    Open,
    Closed,
}

/// The tactile gate of each harmonic event of a run: asked, then decided once, open or closed.
#[derive(Default)]
struct Gates {
    state: Mutex<HashMap<usize, Gate>>,
    decided: Condvar,
}

impl Gates {
    fn get(&self, event: usize) -> Option<Gate> {
        self.state.lock().expect("gates").get(&event).copied()
    }

    /// Sets the gate whatever it was.
    fn set(&self, event: usize, gate: Gate) {
        self.state.lock().expect("gates").insert(event, gate);
        self.decided.notify_all();
    }

    /// Decides an asked gate; false if it was decided already (that decision stands).
    fn decide(&self, event: usize, gate: Gate) -> bool {
        let mut state = self.state.lock().expect("gates");
        let asked = state.get(&event) == Some(&Gate::Asked);
        if asked {
            state.insert(event, gate);
            self.decided.notify_all();
        }
        asked
    }

    /// The gate once it is decided, or still `Asked` after `limit_ns` of waiting in this
    /// process's waking time.
    fn await_decision(&self, event: usize, limit_ns: i64) -> Option<Gate> {
        let mut waited = Silence::new(limit_ns, AWAIT_STEP_NS, MonotonicClock.now_ns());
        let mut state = self.state.lock().expect("gates");
        loop {
            let gate = state.get(&event).copied();
            if gate != Some(Gate::Asked) || waited.check(MonotonicClock.now_ns(), 0).is_some() {
                return gate;
            }
            state = self.decided.wait_timeout(state, Duration::from_millis(1)).expect("gates").0;
        }
    }

    fn clear(&self) {
        self.state.lock().expect("gates").clear();
    }
}

struct Plucker {
    bus: Arc<Bus>,
    clock: guqin_core::clock::PerformanceClock,
    epoch_ns: i64,
    /// Stroke start and t_K of every harmonic event, by index.
    harmonics: Vec<(usize, f64, f64)>,
    gates: Arc<Gates>,
    settled: Proprioception,
}

impl Plucker {
    /// Asks the gate for `event`, whose stroke is commanded at `deadline` (s after T0).
    fn ask(&self, event: usize, t_k: f64, deadline: f64) {
        let (bus, gates, clock) = (self.bus.clone(), self.gates.clone(), self.clock.clone());
        let t_k_ns = self.epoch_ns + (t_k * 1e9) as i64;
        let wait_until_ns = self.epoch_ns + ((deadline + GATE_REPLY_GRACE_S) * 1e9) as i64;
        gates.set(event, Gate::Asked);
        std::thread::spawn(move || {
            let timeout = Duration::from_nanos((wait_until_ns - clock.now_ns()).max(1_000_000) as u64);
            let req = GateRequest { event, t_k_ns };
            let result = bus.query::<_, GateReply>(&bus.keys().gate_harmonic(event), &req, timeout);
            // The stroke may have been skipped already; that decision stands.
            if gates.decide(event, if result.is_ok() { Gate::Open } else { Gate::Closed }) {
                let kind = match result {
                    Ok(r) => ArmEventKind::GateOpen { latency_ns: clock.now_ns() - r.decided_ns },
                    Err(e) => ArmEventKind::GatedOut { reason: e.to_string() },
                };
                report(&bus, &clock, event, kind);
            } else {
                tracing::warn!(event, "the gate answered after the pluck was decided; it stays skipped");
            }
            // The raw round trip to the same process, right after, under the same load.
            if let Some(rtt_ns) = ping(&bus, &clock, event as u64) {
                report(&bus, &clock, event, ArmEventKind::QueryRtt { rtt_ns });
            }
        });
    }

    /// Whether a stall is being caught up: command time `t` is well behind the clock (the loop
    /// is sending the commands it missed) or the arm's latest measurement is (the sensor streams
    /// are still catching up).
    fn catching_up(&self, t: f64, measured: Option<Measured>) -> bool {
        let now = self.clock.now_ns();
        let behind = |t_ns: i64| now - t_ns > CATCHING_UP_NS;
        behind(self.epoch_ns + (t * 1e9) as i64) || measured.is_some_and(|m| behind(m.t_ns))
    }

    /// Closes the gate of `event` if it is still unanswered, reporting why.
    fn close(&self, event: usize, reason: String) {
        if self.gates.decide(event, Gate::Closed) {
            report(&self.bus, &self.clock, event, ArmEventKind::GatedOut { reason });
        }
    }
}

/// Puts an arm event of the right arm about `event`.
fn report(bus: &Bus, clock: &guqin_core::clock::PerformanceClock, event: usize, kind: ArmEventKind) {
    executor::report(bus, Side::Right, clock.now_ns(), Some(event), kind);
}

/// One raw query round trip to the left arm, ns.
fn ping(bus: &Bus, clock: &guqin_core::clock::PerformanceClock, seq: u64) -> Option<i64> {
    let sent = clock.now_ns();
    bus.query::<_, Ping>(&bus.keys().gate_ping(), &Ping { seq }, Duration::from_millis(500)).ok()?;
    Some(clock.now_ns() - sent)
}

impl Role for Plucker {
    fn start(&mut self, schedule: &Schedule, epoch_ns: i64) {
        self.epoch_ns = epoch_ns;
        self.gates.clear();
        self.settled.start(epoch_ns);
        let stroke = |i: usize| {
            schedule.right.phases.iter().find(|p| p.event == i && p.phase == Phase::Pluck).map(|p| p.start_s)
        };
        self.harmonics = schedule
            .events
            .iter()
            .filter(|e| matches!(e.articulation, Articulation::Harmonic { .. }))
            .filter_map(|e| Some((e.index, stroke(e.index)?, e.t_k)))
            .collect();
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
                report(&self.bus, &self.clock, span.event, kind);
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
            let key = self.bus.keys().gate_harmonic(span.event);
            // While a stall is caught up, the left hand's readings up to t_K are held up as this
            // arm's own are: its answer is waited for (the arm holds the pre-pluck pose meanwhile).
            let reason = if self.catching_up(t, measured) {
                self.gates.await_decision(span.event, (GATE_AWAIT_S * 1e9) as i64);
                format!("no reply on {key} after waiting {GATE_AWAIT_S} s at the stroke")
            } else {
                format!("no reply on {key} by the stroke")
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

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let NodeStart { bus, rig, stop } = transport::start(Node::ArmRight, &cli.node)?;
    let sync = ClockClient::spawn(bus.clone(), Duration::from_millis(250));
    let mut backend = SimBackend::new(bus.clone(), Side::Right, |_| {})?;
    let settled = Proprioception::new(rig.gating.eps_arm);
    let mut role = Plucker {
        bus: bus.clone(),
        clock: sync.clock(),
        epoch_ns: 0,
        harmonics: Vec::new(),
        gates: Arc::default(),
        settled,
    };
    let mut exec = Executor {
        side: Side::Right,
        bus: bus.clone(),
        clock: sync.clock(),
        model: rig.arm_model(Side::Right)?,
        backend: &mut backend,
        stop,
    };
    exec.run(&mut role)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gate_is_decided_once_and_its_answer_awaited() {
        let gates = Arc::new(Gates::default());
        gates.set(1, Gate::Asked);
        assert_eq!(gates.await_decision(1, 20_000_000), Some(Gate::Asked), "unanswered after the wait");
        let answering = {
            let gates = gates.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(5));
                gates.decide(1, Gate::Open)
            })
        };
        assert_eq!(gates.await_decision(1, 1_000_000_000), Some(Gate::Open), "woken by the answer");
        assert!(answering.join().unwrap());
        assert!(!gates.decide(1, Gate::Closed), "an answer after the decision changes nothing");
        assert_eq!(gates.get(1), Some(Gate::Open));
        assert_eq!(gates.await_decision(2, 1_000_000_000), None, "never asked");
    }
}
