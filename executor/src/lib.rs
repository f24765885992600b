//! What both arm executors share: schedule intake and acknowledgement, streaming the joint
//! trajectory to a hardware backend on the performance clock, phase events, the tick watchdog
//! and the joint-limit guard. Each arm crate adds only its role (`Role`) and its `main`.

pub mod backend;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::time::Duration;

use guqin_core::clock::{Clock, PerformanceClock, Silence};
use guqin_core::protocol::*;
use guqin_core::robot::{ArmModel, JointVector};
use transport::Bus;

pub use backend::{Backend, SimBackend};

/// Ticks missing for this long (in the loop's own waking time, `Silence`) stop the arm.
pub const TICK_TIMEOUT_NS: i64 = 200_000_000;
/// The shortest move of a retreat, s.
const RETREAT_MIN_S: f64 = 0.1;
/// A retreat moves each joint at no more than this share of its velocity limit.
const RETREAT_SPEED_SHARE: f64 = 0.5;

/// What one arm adds to the shared loop.
pub trait Role {
    /// Called once a performance starts, with its schedule and epoch.
    fn start(&mut self, schedule: &Schedule, epoch_ns: i64);
    /// May replace the trajectory's command at command time `t` (s after T0), e.g. to skip a
    /// gated pluck; `measured` is the arm's latest measured joints.
    fn command(&mut self, t: f64, planned: JointVector, traj: &ArmTrajectory, measured: Option<JointVector>) -> JointVector;
}

/// Proprioceptive gating (paper section III-D): an event's active phase starts only while every
/// joint is within `eps` of where the commands put it (the command sent one actuator latency
/// earlier). Decided once per event, when the phase is due.
pub struct Proprioception {
    eps: f64,
    verdicts: std::collections::HashMap<usize, Result<(), f64>>,
}

impl Proprioception {
    pub fn new(eps: f64) -> Self {
        Proprioception { eps, verdicts: Default::default() }
    }

    pub fn clear(&mut self) {
        self.verdicts.clear();
    }

    /// The verdict for `event` at command time `t`: `Err(deviation)` (rad) when a joint is
    /// farther than `eps` from its command, or nothing is measured; the first call decides.
    pub fn verdict(&mut self, event: usize, traj: &ArmTrajectory, t: f64, measured: Option<JointVector>) -> Result<(), f64> {
        let eps = self.eps;
        *self.verdicts.entry(event).or_insert_with(|| {
            let (Some(q), Some(expected)) = (measured, traj.sample(t - traj.latency_s)) else { return Err(f64::INFINITY) };
            let deviation = q.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            if deviation <= eps { Ok(()) } else { Err(deviation) }
        })
    }

    /// Whether `event` has been decided already.
    pub fn decided(&self, event: usize) -> bool {
        self.verdicts.contains_key(&event)
    }
}

/// The phase, event and command an executor is at.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Progress {
    phase: Phase,
    event: Option<usize>,
}

pub struct Executor<'a> {
    pub side: Side,
    pub bus: Arc<Bus>,
    pub clock: PerformanceClock,
    pub model: ArmModel,
    pub backend: &'a mut dyn Backend,
    pub stop: Arc<AtomicBool>,
}

impl Executor<'_> {
    fn node(&self) -> Node {
        Node::arm(self.side)
    }

    fn event(&self, event: Option<usize>, kind: ArmEventKind) {
        let msg = ArmEvent { side: self.side, t_ns: self.clock.now_ns(), event, kind };
        if let Err(e) = self.bus.put(&self.bus.keys().arm_event(self.side), &msg) {
            tracing::warn!(error = %e, "arm event not sent");
        }
    }

    /// Serves performances until stopped: take each schedule, acknowledge it, play it on start.
    pub fn run(&mut self, role: &mut dyn Role) -> anyhow::Result<()> {
        let keys = self.bus.keys().clone();
        let schedules = self.bus.subscribe::<Schedule>(&keys.schedule())?;
        let starts = self.bus.subscribe::<PerformStart>(&keys.perform_start())?;
        let aborts = self.bus.subscribe::<PerformAbort>(&keys.perform_abort())?;
        let alive = self.bus.watch_alive()?;
        let last_tick = Arc::new(AtomicI64::new(0));
        let _ticks = {
            let (last_tick, clock) = (last_tick.clone(), self.clock.clone());
            self.bus.on::<ClockTick, _>(&keys.clock_tick(), move |_, _| last_tick.store(clock.now_ns(), Ordering::Relaxed))?
        };
        // A late joiner asks for the current schedule.
        let mut schedule: Option<Schedule> =
            self.bus.query::<FrameRequest, Schedule>(&keys.schedule(), &FrameRequest {}, Duration::from_millis(300)).ok();
        if let Some(s) = &schedule {
            self.ack(s)?;
        }
        while !self.stop.load(Ordering::Relaxed) {
            for s in schedules.drain() {
                self.ack(&s)?;
                schedule = Some(s);
            }
            if let Some(start) = starts.recv_timeout(Duration::from_millis(20)) {
                match &schedule {
                    Some(s) if s.id == start.schedule_id => {
                        let s = s.clone();
                        aborts.drain();
                        self.perform(&s, &start, role, &aborts, &alive, &last_tick)?;
                    }
                    _ => tracing::warn!(schedule = start.schedule_id, "start for a schedule this arm does not hold"),
                }
            }
        }
        Ok(())
    }

    fn ack(&self, s: &Schedule) -> anyhow::Result<()> {
        let ack = ScheduleAck { node: self.node(), schedule_id: s.id };
        self.bus.put_reliable(&self.bus.keys().ack(self.node()), &ack)?;
        Ok(())
    }

    fn perform(
        &mut self,
        schedule: &Schedule,
        start: &PerformStart,
        role: &mut dyn Role,
        aborts: &transport::Inbox<PerformAbort>,
        alive: &transport::AliveWatch,
        last_tick: &AtomicI64,
    ) -> anyhow::Result<()> {
        // Nodes that came and went, and aborts, before this start concern earlier runs (a peer
        // restarted between runs has come back, or the start would not have come).
        while alive.recv_timeout(Duration::ZERO).is_some() {}
        aborts.drain();
        let traj = schedule.trajectory(self.side);
        let epoch = start.epoch_ns;
        role.start(schedule, epoch);
        let period_ns = (1e9 / traj.rate_hz) as i64;
        let state_key = self.bus.keys().arm_state(self.side);
        let mut progress = Progress { phase: Phase::Idle, event: None };
        let first_ns = epoch + (traj.start_s * 1e9) as i64;
        let end_ns = epoch + (traj.end_s() * 1e9) as i64;
        let mut next = first_ns.max(self.clock.now_ns());
        last_tick.store(self.clock.now_ns(), Ordering::Relaxed);
        let mut ticks = Silence::new(TICK_TIMEOUT_NS, 2 * period_ns, self.clock.now_ns());
        let mut k: u64 = 0;
        tracing::info!(run = %start.run_id, "performing");
        let peer = Node::arm(self.side.other());
        let mut last_q: Option<JointVector> = None;
        while next <= end_ns {
            let stop = if self.stop.load(Ordering::Relaxed) {
                Some("executor stopped".to_owned())
            } else if let Some(a) = aborts.drain().into_iter().next() {
                Some(format!("abort: {}", a.reason))
            } else {
                // The peer arm or the orchestrator vanishing stops this arm too.
                std::iter::from_fn(|| alive.recv_timeout(Duration::ZERO)).find_map(|e| match e {
                    transport::AliveEvent::Gone(n) if n == peer || n == Node::Orchestrator => Some(format!("{n} went away")),
                    _ => None,
                })
            };
            let stop = stop.or_else(|| {
                let wait = next - self.clock.now_ns();
                if wait > 0 {
                    std::thread::sleep(Duration::from_nanos(wait as u64));
                }
                ticks.check(self.clock.now_ns(), last_tick.load(Ordering::Relaxed)).map(|_| "clock ticks stopped".to_owned())
            });
            if let Some(reason) = stop {
                let t = (next - epoch) as f64 / 1e9;
                return self.safety_stop(traj, t, last_q, progress.event, reason);
            }
            let t = (next - epoch) as f64 / 1e9;
            let planned = traj.sample(t).expect("a trajectory has samples");
            let q = role.command(t, planned, traj, self.backend.measured());
            let span = traj.phase_at(t + traj.latency_s);
            let now = Progress { phase: span.map_or(Phase::Idle, |s| s.phase), event: span.map(|s| s.event) };
            if now != progress {
                self.event(now.event, ArmEventKind::Phase { phase: now.phase });
                progress = now;
            }
            if self.guarded_send(next, &q, span.and_then(|s| s.finger))? {
                last_q = Some(q);
            }
            if k % 2 == 0 {
                let q_meas = self.backend.measured().unwrap_or(q);
                let state = ArmState { side: self.side, t_ns: next, q_cmd: q, q_meas, phase: progress.phase, event: progress.event };
                self.bus.put(&state_key, &state)?;
            }
            k += 1;
            next += period_ns;
        }
        self.event(progress.event, ArmEventKind::Finished);
        Ok(())
    }

    /// Sends a command unless it is outside the joint limits (then reported, never sent).
    fn guarded_send(&mut self, t_ns: i64, q: &JointVector, finger: Option<guqin_core::score::Finger>) -> anyhow::Result<bool> {
        match self.model.limits.iter().zip(q).position(|(l, v)| *v < l.lower || *v > l.upper) {
            None => {
                self.backend.send(t_ns, q, finger)?;
                Ok(true)
            }
            Some(j) => {
                self.event(None, ArmEventKind::LimitViolation { joint: j + 1, value: q[j] });
                Ok(false)
            }
        }
    }

    /// Stops the schedule at command time `t` and leaves the strings: to the lift-off pose of
    /// the event under way (the end of its Retract or Release, above the string; `Retracted`
    /// once there), then home, each a min-jerk move at no more than half of every joint's
    /// velocity limit.
    fn safety_stop(&mut self, traj: &ArmTrajectory, t: f64, from: Option<JointVector>, event: Option<usize>, reason: String) -> anyhow::Result<()> {
        let started = std::time::Instant::now();
        tracing::warn!(%reason, "safety stop");
        self.event(event, ArmEventKind::SafetyStop { reason });
        let Some(mut q) = from else {
            // Nothing was commanded yet: the arm has not left home.
            self.event(event, ArmEventKind::Retracted { after_ms: 0.0 });
            return Ok(());
        };
        let home = *traj.q.last().expect("a trajectory has samples");
        // Off the strings first (reported as soon as it is), then home.
        let lift = lift_off(traj, t + traj.latency_s);
        if let Some(target) = lift {
            self.move_to(&mut q, target, traj.rate_hz)?;
        }
        self.event(event, ArmEventKind::Retracted { after_ms: started.elapsed().as_secs_f64() * 1e3 });
        self.move_to(&mut q, home, traj.rate_hz)
    }

    /// A min-jerk move from `q` to `target`, streamed at `rate_hz`, no joint faster than
    /// `RETREAT_SPEED_SHARE` of its limit; `q` ends at `target`.
    fn move_to(&mut self, q: &mut JointVector, target: JointVector, rate_hz: f64) -> anyhow::Result<()> {
        let step = |a: f64, b: f64, v: f64| (b - a).abs() * 1.875 / (RETREAT_SPEED_SHARE * v);
        let duration = (0..q.len()).map(|j| step(q[j], target[j], self.model.limits[j].velocity)).fold(RETREAT_MIN_S, f64::max);
        let n = (duration * rate_hz).ceil() as usize;
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let from = *q;
        for k in 1..=n {
            let s = k as f64 / n as f64;
            let s = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            let cmd: JointVector = std::array::from_fn(|j| from[j] + (target[j] - from[j]) * s);
            self.guarded_send(self.clock.now_ns(), &cmd, None)?;
            std::thread::sleep(period);
        }
        *q = target;
        Ok(())
    }
}

/// Where the arm leaves the string from at arm time `t`: the end of the event's Retract (right
/// hand) or Release (left hand) while one of its contact phases runs; None when the hand is
/// already clear of the strings.
fn lift_off(traj: &ArmTrajectory, t: f64) -> Option<JointVector> {
    let span = traj.phase_at(t)?;
    if matches!(span.phase, Phase::Hover | Phase::Idle) {
        return None;
    }
    let clear = traj.phases.iter().find(|p| p.event == span.event && matches!(p.phase, Phase::Retract | Phase::Release))?;
    traj.command_for(clear.end_s)
}
