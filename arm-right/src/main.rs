//! arm-right: the right-hand executor (Elfin 3 + Wuji hand). Hover -> Pre-pluck -> Pluck ->
//! Retract for every event; before a harmonic pluck it asks the left arm's tactile gate.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::Parser;
use executor::{Executor, Proprioception, Role, SimBackend};
use guqin_core::clock::Clock;
use guqin_core::instrument::Articulation;
use guqin_core::protocol::*;
use guqin_core::robot::JointVector;
use transport::{Bus, ClockClient, NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Right-arm executor: plucks, gated by the left hand's contact for harmonics")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

/// The gate is asked this long before the stroke is due.
const GATE_LEAD_S: f64 = 0.06;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Gate {
    Asked,
    Open,
    Closed,
}

struct Plucker {
    bus: Arc<Bus>,
    clock: guqin_core::clock::PerformanceClock,
    epoch_ns: i64,
    /// Stroke start and t_K of every harmonic event, by index.
    harmonics: Vec<(usize, f64, f64)>,
    gates: Arc<Mutex<HashMap<usize, Gate>>>,
    settled: Proprioception,
}

impl Plucker {
    /// Asks the gate for `event`; no answer by `deadline` (command time, s after T0) closes it.
    fn ask(&self, event: usize, t_k: f64, deadline: f64) {
        let (bus, gates, clock) = (self.bus.clone(), self.gates.clone(), self.clock.clone());
        let t_k_ns = self.epoch_ns + (t_k * 1e9) as i64;
        let deadline_ns = self.epoch_ns + (deadline * 1e9) as i64;
        gates.lock().expect("gates").insert(event, Gate::Asked);
        std::thread::spawn(move || {
            let timeout = Duration::from_nanos((deadline_ns - clock.now_ns()).max(1_000_000) as u64);
            let req = GateRequest { event, t_k_ns };
            let result = bus.query::<_, GateReply>(&bus.keys().gate_harmonic(event), &req, timeout);
            let state = if result.is_ok() { Gate::Open } else { Gate::Closed };
            gates.lock().expect("gates").insert(event, state);
            let kind = match result {
                Ok(r) => ArmEventKind::GateOpen { latency_ns: clock.now_ns() - r.decided_ns },
                Err(e) => ArmEventKind::GatedOut { reason: e.to_string() },
            };
            let report = |kind| {
                let msg = ArmEvent { side: Side::Right, t_ns: clock.now_ns(), event: Some(event), kind };
                let _ = bus.put(&bus.keys().arm_event(Side::Right), &msg);
            };
            report(kind);
            // The raw round trip to the same process, right after, under the same load.
            if let Some(rtt_ns) = ping(&bus, &clock, event as u64) {
                report(ArmEventKind::QueryRtt { rtt_ns });
            }
        });
    }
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
        self.gates.lock().expect("gates").clear();
        self.settled.clear();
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

    fn command(&mut self, t: f64, planned: JointVector, traj: &ArmTrajectory, measured: Option<JointVector>) -> JointVector {
        // `t` is command time; the arm is where these commands put it `latency_s` later.
        let arm_t = t + traj.latency_s;
        // The stroke starts only from a settled pre-pluck pose; otherwise it is skipped.
        if let Some(span) = traj.phase_at(arm_t).filter(|s| s.phase == Phase::Pluck)
            && !self.settled.decided(span.event)
            && let Err(deviation) = self.settled.verdict(span.event, traj, t, measured)
        {
            self.gates.lock().expect("gates").insert(span.event, Gate::Closed);
            let reason = format!("arm not settled: {deviation:.3} rad from its command");
            for kind in [ArmEventKind::Unsettled { deviation_rad: deviation }, ArmEventKind::GatedOut { reason }] {
                let msg = ArmEvent { side: Side::Right, t_ns: self.clock.now_ns(), event: Some(span.event), kind };
                let _ = self.bus.put(&self.bus.keys().arm_event(Side::Right), &msg);
            }
        }
        for &(event, stroke_start, t_k) in &self.harmonics {
            let asked = self.gates.lock().expect("gates").contains_key(&event);
            if !asked && arm_t >= stroke_start - GATE_LEAD_S && arm_t < stroke_start {
                self.ask(event, t_k, stroke_start - traj.latency_s);
            }
        }
        // A pluck whose gate is not open when its stroke must be commanded is skipped: from
        // pre-pluck straight to the retract pose, which passes above the string.
        let Some(span) = traj.phase_at(arm_t).filter(|s| matches!(s.phase, Phase::Pluck | Phase::Retract)) else {
            return planned;
        };
        if !matches!(self.gates.lock().expect("gates").get(&span.event), Some(Gate::Asked | Gate::Closed)) {
            return planned;
        }
        let find = |phase| traj.phases.iter().find(|p| p.event == span.event && p.phase == phase);
        let (Some(p), Some(r)) = (find(Phase::Pluck), find(Phase::Retract)) else { return planned };
        let (a, b) = (traj.command_for(p.start_s).unwrap_or(planned), traj.command_for(r.end_s).unwrap_or(planned));
        let s = ((arm_t - p.start_s) / (r.end_s - p.start_s)).clamp(0.0, 1.0);
        let s = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
        std::array::from_fn(|j| a[j] + (b[j] - a[j]) * s)
    }
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let NodeStart { bus, rig, stop } = transport::start(Node::ArmRight, &cli.node)?;
    let sync = ClockClient::spawn(bus.clone(), Duration::from_millis(250));
    let mut backend = SimBackend::new(bus.clone(), Side::Right, |_| {})?;
    let settled = Proprioception::new(rig.gating.eps_arm);
    let mut role = Plucker { bus: bus.clone(), clock: sync.clock(), epoch_ns: 0, harmonics: Vec::new(), gates: Arc::default(), settled };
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
