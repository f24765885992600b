//! arm-left: the left-hand executor (UR5 + Linker L20). Approach -> Touch -> Hold -> Release for
//! harmonics, Press -> Hold -> Release for stopped notes; publishes its tactile stream and
//! answers the right arm's gate once contact is validated.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::Parser;
use executor::{Executor, Measured, Proprioception, Role, SimBackend};
use guqin_core::clock::{Clock, PerformanceClock};
use guqin_core::protocol::*;
use guqin_core::rig::GatingConfig;
use guqin_core::robot::JointVector;
use transport::{ClockClient, Incoming, NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Left-arm executor: touches and presses, answers the tactile gate")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

/// Force is judged on the mean of the last few samples.
const FORCE_WINDOW_NS: i64 = 5_000_000;
/// A gate with no tactile reading up to t_K is closed this long after t_K.
const STREAM_GRACE_NS: i64 = 250_000_000;

/// What the tactile stream says about contact now.
#[derive(Default)]
struct Tactile {
    /// Onset of the current contact, ns on the performance clock.
    since: Option<i64>,
    recent: VecDeque<(i64, f64)>,
}

impl Tactile {
    fn update(&mut self, t_ns: i64, raw: f64, threshold: f64) -> Option<bool> {
        self.recent.push_back((t_ns, raw));
        while self.recent.front().is_some_and(|(t, _)| *t < t_ns - FORCE_WINDOW_NS) {
            self.recent.pop_front();
        }
        let contact = raw > threshold;
        match (contact, self.since) {
            (true, None) => {
                self.since = Some(t_ns);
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
    fn latest_ns(&self) -> Option<i64> {
        self.recent.back().map(|(t, _)| *t)
    }
    fn force(&self) -> f64 {
        self.recent.iter().map(|(_, r)| r).sum::<f64>() / self.recent.len().max(1) as f64
    }
    /// Validated contact (paper section III-D): onset before t_K, force within bounds.
    fn validated(&self, t_k_ns: i64, g: &GatingConfig) -> Option<(i64, f64)> {
        let since = self.since.filter(|s| *s < t_k_ns)?;
        let f = self.force();
        (f >= g.force_min && f <= g.force_max).then_some((since, f))
    }
}

fn answer(q: Incoming, tactile: Arc<Mutex<Tactile>>, gating: GatingConfig, clock: PerformanceClock) {
    let req = match q.request::<GateRequest>() {
        Ok(r) => r,
        Err(e) => {
            let _ = q.reply_err(&format!("undecodable gate request: {e}"));
            return;
        }
    };
    loop {
        if let Some((contact_ns, force)) = tactile.lock().expect("tactile").validated(req.t_k_ns, &gating) {
            let _ = q.reply(&GateReply { event: req.event, contact_ns, force, decided_ns: clock.now_ns() });
            return;
        }
        // Judged in the stream's own time: after a stall of this host the readings up to t_K
        // may still be on their way.
        if tactile.lock().expect("tactile").latest_ns().is_some_and(|t| t >= req.t_k_ns) {
            let _ = q.reply_err("no validated contact before the pluck onset");
            return;
        }
        if clock.now_ns() >= req.t_k_ns + STREAM_GRACE_NS {
            let _ = q.reply_err("no tactile reading up to the pluck onset");
            return;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// The left hand's role: it goes down to the string only from a settled approach pose; an
/// unsettled arm holds the approach pose through the event (no contact, so no open gate).
struct Toucher {
    bus: Arc<transport::Bus>,
    clock: PerformanceClock,
    settled: Proprioception,
    /// Events whose contact is skipped.
    skipped: Vec<usize>,
}

impl Role for Toucher {
    fn start(&mut self, _: &Schedule, epoch_ns: i64) {
        self.settled.start(epoch_ns);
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
        let Some(span) = traj.phase_at(arm_t) else { return planned };
        if span.phase == Phase::Approach
            && !self.settled.decided(span.event)
            && let Err(unsettled) = self.settled.verdict(span.event, traj, t, measured)
        {
            self.skipped.push(span.event);
            let kind = ArmEventKind::Unsettled { deviation_rad: unsettled.deviation_rad() };
            executor::report(&self.bus, Side::Left, self.clock.now_ns(), Some(span.event), kind);
        }
        if !self.skipped.contains(&span.event) {
            return planned;
        }
        // The approach pose is where the event's Release ends too: holding it is continuous.
        let approach = traj.phases.iter().find(|p| p.event == span.event && p.phase == Phase::Approach);
        approach.and_then(|p| traj.command_for(p.start_s)).unwrap_or(planned)
    }
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let NodeStart { bus, rig, stop } = transport::start(Node::ArmLeft, &cli.node)?;
    let sync = ClockClient::spawn(bus.clone(), Duration::from_millis(250));
    let clock = sync.clock();
    let tactile: Arc<Mutex<Tactile>> = Arc::default();
    let gating = rig.gating;

    let mut backend = {
        let (bus, tactile) = (bus.clone(), tactile.clone());
        SimBackend::new(bus.clone(), Side::Left, move |m| {
            let Some(raw) = m.tactile_raw else { return };
            // The reading's own instant: read late (a stalled host), a contact still began on time.
            let t_ns = m.t_ns;
            let change = tactile.lock().expect("tactile").update(t_ns, raw, gating.contact_threshold);
            let sample = TactileSample { t_ns, raw, contact: raw > gating.contact_threshold };
            let _ = bus.put(&bus.keys().tactile(), &sample);
            if let Some(on) = change {
                let kind = if on { ArmEventKind::Contact { force: raw } } else { ArmEventKind::ContactEnd };
                executor::report(&bus, Side::Left, t_ns, None, kind);
            }
        })?
    };

    let gate = {
        let (bus, tactile, clock, stop) = (bus.clone(), tactile.clone(), clock.clone(), stop.clone());
        std::thread::spawn(move || -> anyhow::Result<()> {
            let served = bus.serve(&bus.keys().gate_harmonic_all())?;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if let Some(q) = served.recv_timeout(Duration::from_millis(100)) {
                    let (tactile, clock) = (tactile.clone(), clock.clone());
                    std::thread::spawn(move || answer(q, tactile, gating, clock));
                }
            }
            Ok(())
        })
    };

    // The yardstick of the gate: a query answered at once, between the same two processes.
    let _ping = bus.answer::<Ping, Ping, _>(&bus.keys().gate_ping(), |p| p)?;
    let mut exec = Executor {
        side: Side::Left,
        bus: bus.clone(),
        clock,
        model: rig.arm_model(Side::Left)?,
        backend: &mut backend,
        stop,
    };
    let mut role = Toucher {
        bus: bus.clone(),
        clock: sync.clock(),
        settled: Proprioception::new(gating.eps_arm),
        skipped: Vec::new(),
    };
    exec.run(&mut role)?;
    gate.join().map_err(|_| anyhow::anyhow!("gate thread panicked"))?
}
