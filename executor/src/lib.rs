//! What both arm executors share: schedule intake and acknowledgement, streaming the joint
//! trajectory to a hardware backend on the performance clock, phase events, the tick watchdog
//! and the joint-limit guard; and each arm's role in it (`pluck` for the right hand, `touch`
//! for the left), so that an arm binary only wires them to its bus.

pub mod backend;
pub mod delay;
pub mod link;
pub mod pluck;
pub mod robot;
pub mod touch;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::time::Duration;

use guqin_core::clock::{Clock, Epoch, PerformanceClock, Silence, Span, Stamp};
use guqin_core::protocol::streaming::KEEP_BEHIND_S;
use guqin_core::protocol::*;
use guqin_core::robot::{ARM_DOF, ArmModel, JointLimit, JointVector, min_jerk};
use guqin_core::score::Extended;
use transport::Bus;

pub use backend::{Backend, Measured, SimBackend};
pub use link::{BusLink, Link, report};

/// Ticks missing for this long (in the loop's own waking time, `Silence`) stop the arm.
pub const TICK_TIMEOUT: Span = Span::from_millis(200);
/// How often windows are taken while an executor waits for its next tick.
const WINDOW_POLL: Duration = Duration::from_millis(10);
/// The shortest move of a retreat, s.
const RETREAT_MIN_S: f64 = 0.1;
/// A retreat moves each joint at no more than this share of its velocity limit.
const RETREAT_SPEED_SHARE: f64 = 0.5;

/// What one arm adds to the shared loop.
pub trait Role {
    /// Called once a performance starts, with its schedule (or the head of a streamed one)
    /// and epoch.
    fn start(&mut self, schedule: &Schedule, epoch: Epoch);
    /// Called each time a window of a streamed schedule has been added to it.
    fn extend(&mut self, _schedule: &Schedule) {}
    /// May replace the trajectory's command at command time `t` (s after T0), e.g. to skip a
    /// gated pluck; `measured` is the arm's latest measurement.
    fn command(
        &mut self,
        t: f64,
        planned: JointVector,
        traj: &ArmTrajectory,
        measured: Option<Measured>,
    ) -> JointVector;
}

/// Proprioceptive gating (paper section III-D): an event's active phase starts only while every
/// joint is within `eps` of where the commands put it. Decided once per event, when the phase is
/// due, on the latest measurement against the command in force at the instant it was measured:
/// a measurement that arrives late (a busy host) is then judged for where the arm was, not
/// against where it should be by now.
pub struct Proprioception {
    eps: f64,
    epoch: Epoch,
    verdicts: std::collections::HashMap<usize, Result<(), Unsettled>>,
}

/// A measurement older than this (s) no longer tells where the arm is: the event is not settled.
pub const MEASUREMENT_MAX_AGE_S: f64 = 0.25;

/// Why an event's active phase did not start.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Unsettled {
    #[error("arm not settled: {0:.3} rad from its command")]
    Deviation(f64),
    #[error("no measurement of the arm in the last {MEASUREMENT_MAX_AGE_S} s")]
    NotMeasured,
}

impl Unsettled {
    /// The deviation (rad) reported in `ArmEventKind::Unsettled`; infinite when not measured.
    pub fn deviation_rad(&self) -> f64 {
        match self {
            Unsettled::Deviation(d) => *d,
            Unsettled::NotMeasured => f64::INFINITY,
        }
    }
}

impl Proprioception {
    pub fn new(eps: f64) -> Self {
        Proprioception { eps, epoch: Epoch::default(), verdicts: Default::default() }
    }

    /// Forgets the last performance's verdicts; a new one starts at `epoch`.
    pub fn start(&mut self, epoch: Epoch) {
        self.epoch = epoch;
        self.verdicts.clear();
    }

    /// The verdict for `event` at command time `t`; the first call decides.
    pub fn verdict(
        &mut self,
        event: usize,
        traj: &ArmTrajectory,
        t: f64,
        measured: Option<Measured>,
    ) -> Result<(), Unsettled> {
        let (eps, epoch) = (self.eps, self.epoch);
        *self.verdicts.entry(event).or_insert_with(|| {
            let m = measured.ok_or(Unsettled::NotMeasured)?;
            let t_m = epoch.since(m.t);
            if t - t_m > MEASUREMENT_MAX_AGE_S {
                return Err(Unsettled::NotMeasured);
            }
            let expected = traj.sample(t_m - traj.latency_s).ok_or(Unsettled::NotMeasured)?;
            let deviation = m.q.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            if deviation <= eps { Ok(()) } else { Err(Unsettled::Deviation(deviation)) }
        })
    }

    /// Whether `event` has been decided already.
    pub fn decided(&self, event: usize) -> bool {
        self.verdicts.contains_key(&event)
    }
}

/// The phase and event an executor is at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub phase: Phase,
    pub event: Option<usize>,
}

impl Progress {
    /// Before the first tick.
    pub const IDLE: Progress = Progress { phase: Phase::Idle, event: None };
}

/// One servo tick of a schedule: when its command is due, its command time, what the plan
/// commands and where in the plan the arm is then.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// When its command is due.
    pub due: Stamp,
    /// Command time, s after T0.
    pub t: f64,
    pub planned: JointVector,
    pub progress: Progress,
    /// The fingers the hand extends then.
    pub fingers: Extended,
}

/// The servo ticks of one (validated) trajectory on the performance clock, from its first
/// sample or from `now`, whichever is later. Pure: the executor's loop steps it, and so does the
/// schedule fuzzer. The trajectory is given at each step: a streamed one grows as its windows
/// arrive (and forgets what was played).
pub struct Stepping {
    epoch: Epoch,
    period: Span,
    next: Stamp,
    /// The clock ran out before the trajectory did (an epoch at the end of time).
    overflowed: bool,
}

impl Stepping {
    pub fn new(traj: &ArmTrajectory, epoch: Epoch, now: Stamp) -> Self {
        let period = Span::from_secs(1.0 / traj.rate_hz).max(Span(1));
        let next = epoch.at(traj.start_s).max(now);
        Stepping { epoch, period, next, overflowed: false }
    }

    pub fn period(&self) -> Span {
        self.period
    }

    /// When the next command is due, held in `traj` or not; None once the clock ran out.
    pub fn next(&self) -> Option<Stamp> {
        (!self.overflowed).then_some(self.next)
    }

    /// When the next command is due; None once `traj` holds no more.
    pub fn due(&self, traj: &ArmTrajectory) -> Option<Stamp> {
        self.next().filter(|n| *n <= self.epoch.at(traj.end_s()))
    }

    /// The next command's command time, s after T0.
    pub fn t(&self) -> f64 {
        self.epoch.since(self.next)
    }

    /// The tick due next, and on to the one after.
    pub fn step(&mut self, traj: &ArmTrajectory) -> Option<Step> {
        let due = self.due(traj)?;
        let t = self.t();
        let planned = traj.sample(t)?;
        let span = traj.phase_at(t + traj.latency_s);
        let progress = Progress { phase: span.map_or(Phase::Idle, |s| s.phase), event: span.map(|s| s.event) };
        match self.next.0.checked_add(self.period.0) {
            Some(next) => self.next = Stamp(next),
            None => self.overflowed = true,
        }
        Some(Step { due, t, planned, progress, fingers: span.map(|s| s.extended()).unwrap_or_default() })
    }
}

/// One arm playing a schedule tick by tick, without waiting or transport: the servo ticks
/// (`Stepping`), the role's say over each command, the phase each tick enters and the
/// joint-limit guard. The executor's loop drives it on the performance clock, a run in
/// simulated time (`simulate`) on the twin's.
pub struct Playing<'a> {
    stepping: Stepping,
    limits: &'a [JointLimit; ARM_DOF],
    progress: Progress,
    delay: delay::Delay,
}

/// What one tick commands: `q` due at `due`, with the hand's `fingers`; a command outside the
/// joint limits is reported and never sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    pub due: Stamp,
    pub q: JointVector,
    pub fingers: Extended,
    pub within_limits: bool,
}

impl<'a> Playing<'a> {
    /// Plays `traj` (validated) from T0 at `epoch`, its first tick no earlier than `now`.
    pub fn new(traj: &ArmTrajectory, epoch: Epoch, now: Stamp, limits: &'a [JointLimit; ARM_DOF]) -> Self {
        let stepping = Stepping::new(traj, epoch, now);
        let delay = delay::Delay::new(stepping.period().secs());
        Playing { stepping, limits, progress: Progress::IDLE, delay }
    }

    /// When the next tick is due; None once `traj` holds no more.
    pub fn due(&self, traj: &ArmTrajectory) -> Option<Stamp> {
        self.stepping.due(traj)
    }

    /// When the next tick is due, held yet or not; None once the clock ran out.
    pub fn next(&self) -> Option<Stamp> {
        self.stepping.next()
    }

    /// The next tick's command time, s after T0.
    pub fn t(&self) -> f64 {
        self.stepping.t()
    }

    pub fn period(&self) -> Span {
        self.stepping.period()
    }

    /// The phase and event the last tick was in.
    pub fn progress(&self) -> Progress {
        self.progress
    }

    /// The arm's command-to-motion delay so far, s, and the measurements it rests on.
    pub fn delay(&self) -> Option<(f64, usize)> {
        self.delay.estimate()
    }

    /// What the arm reports when its schedule is done: the delay it measured (when it moved
    /// enough to tell), then `Finished`.
    pub fn finish(&self) -> Vec<ArmEventKind> {
        let delay = self.delay().map(|(d, n)| ArmEventKind::Delay {
            delay_ns: Span::from_secs(d),
            measurements: u32::try_from(n).unwrap_or(u32::MAX),
        });
        delay.into_iter().chain([ArmEventKind::Finished]).collect()
    }

    /// The next tick of `traj`, as the role commands it from the arm's latest measurement;
    /// `report` is told of a new phase and of a command outside the joint limits. None once
    /// `traj` holds no more.
    pub fn tick(
        &mut self,
        traj: &ArmTrajectory,
        role: &mut dyn Role,
        measured: Option<Measured>,
        report: &mut dyn FnMut(Option<usize>, ArmEventKind),
    ) -> Option<Tick> {
        let step = self.stepping.step(traj)?;
        if let Some(m) = &measured {
            self.delay.measured(self.stepping.epoch.since(m.t), &m.q);
        }
        let q = role.command(step.t, step.planned, traj, measured);
        self.delay.commanded(step.t, q);
        if step.progress != self.progress {
            report(step.progress.event, ArmEventKind::Phase { phase: step.progress.phase });
            self.progress = step.progress;
        }
        let violation = outside_limits(self.limits, &q);
        let within_limits = violation.is_none();
        if let Some(v) = violation {
            report(None, v);
        }
        Some(Tick { due: step.due, q, fingers: step.fingers, within_limits })
    }
}

/// The violation of the first joint of `q` outside its limits, if any.
pub fn outside_limits(limits: &[JointLimit; ARM_DOF], q: &JointVector) -> Option<ArmEventKind> {
    let j = limits.iter().zip(q).position(|(l, v)| *v < l.lower || *v > l.upper)?;
    Some(ArmEventKind::LimitViolation { joint: j + 1, value: q[j] })
}

/// What a performance listens to besides the clock.
struct Inboxes<'a> {
    aborts: &'a transport::Inbox<PerformAbort>,
    /// The other arm's events: its safety stop stops this arm too.
    peer: &'a transport::Inbox<ArmEvent>,
    windows: &'a transport::Inbox<ScheduleWindow>,
    alive: &'a transport::AliveWatch,
}

/// Ticks between two forgettings of what the arm played.
const FORGET_EVERY: u64 = 1000;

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
        report(&self.bus, self.side, self.clock.now(), event, kind);
    }

    /// Serves performances until stopped: take each schedule, acknowledge it, play it on start.
    pub fn run(&mut self, role: &mut dyn Role) -> anyhow::Result<()> {
        let keys = self.bus.keys().clone();
        let schedules = self.bus.subscribe::<Schedule>(&keys.schedule())?;
        let starts = self.bus.subscribe::<PerformStart>(&keys.perform_start())?;
        let aborts = self.bus.subscribe::<PerformAbort>(&keys.perform_abort())?;
        let peer = self.bus.subscribe::<ArmEvent>(&keys.arm_event(self.side.other()))?;
        let windows = self.bus.subscribe::<ScheduleWindow>(&keys.schedule_window())?;
        let alive = self.bus.watch_alive()?;
        let last_tick = Arc::new(AtomicI64::new(0));
        let _ticks = {
            let (last_tick, clock) = (last_tick.clone(), self.clock.clone());
            self.bus
                .on::<ClockTick, _>(&keys.clock_tick(), move |_, _| last_tick.store(clock.now().0, Ordering::Relaxed))?
        };
        // A late joiner asks for the current schedule.
        let mut schedule: Option<Schedule> = self
            .bus
            .query::<FrameRequest, Schedule>(&keys.schedule_service(), &FrameRequest {}, Duration::from_millis(300))
            .ok();
        if let Some(s) = schedule.take() {
            schedule = self.take(s, None)?;
        }
        while !self.stop.load(Ordering::Relaxed) {
            for s in schedules.drain() {
                schedule = self.take(s, schedule)?;
            }
            if let Some(start) = starts.recv_timeout(Duration::from_millis(20)) {
                match &schedule {
                    Some(s) if s.id == start.schedule_id => {
                        let s = s.clone();
                        aborts.drain();
                        let inboxes = Inboxes { aborts: &aborts, peer: &peer, windows: &windows, alive: &alive };
                        self.perform(&s, &start, role, &inboxes, &last_tick)?;
                    }
                    _ => tracing::warn!(schedule = start.schedule_id, "start for a schedule this arm does not hold"),
                }
            }
        }
        Ok(())
    }

    /// Answers schedule `s`: the schedule held from now on is `s` if it is valid, else `held`.
    fn take(&self, s: Schedule, held: Option<Schedule>) -> anyhow::Result<Option<Schedule>> {
        let ack = ScheduleAck::of(self.node(), &s);
        self.bus.put_reliable(&self.bus.keys().ack(self.node()), &ack)?;
        match &ack.refused {
            None => Ok(Some(s)),
            Some(reason) => {
                tracing::warn!(schedule = s.id, %reason, "schedule refused");
                Ok(held)
            }
        }
    }

    /// Sleeps until `due`, taking the windows that come meanwhile: before the first tick the
    /// wait is the whole pre-roll, and a window must not wait for it to be acknowledged.
    fn wait_until(
        &self,
        due: Stamp,
        held: &mut Streaming,
        windows: &transport::Inbox<ScheduleWindow>,
        run: &str,
        role: &mut dyn Role,
    ) -> Result<(), String> {
        let wait = due - self.clock.now();
        let until = std::time::Instant::now() + if wait > Span::ZERO { wait.to_std() } else { Duration::ZERO };
        loop {
            self.absorb(held, windows, run, role)?;
            let left = until.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Ok(());
            }
            std::thread::sleep(left.min(WINDOW_POLL));
        }
    }

    /// Adds the windows of run `run` that have come to `held`, acknowledging each; a refused
    /// one is the reason to stop.
    fn absorb(
        &self,
        held: &mut Streaming,
        windows: &transport::Inbox<ScheduleWindow>,
        run: &str,
        role: &mut dyn Role,
    ) -> Result<(), String> {
        for w in windows.drain().into_iter().filter(|w| w.run_id == run) {
            let index = w.index;
            let again = held.holds(&w);
            let taken = if again { Ok(()) } else { held.append(w.clone()) };
            if let Err(InvalidWindow::OutOfTurn { expected, .. }) = taken {
                // One before it was lost on the way: it comes again, and this one after it.
                tracing::warn!(window = index, expected, "window ahead of its turn; left for its re-put");
                continue;
            }
            let ack = ScheduleAck::of_window(self.node(), &w, taken.clone());
            if let Err(e) = self.bus.put_reliable(&self.bus.keys().ack(self.node()), &ack) {
                tracing::warn!(error = %e, window = index, "window acknowledgement not sent");
            }
            match taken {
                Ok(()) if again => {}
                Ok(()) => role.extend(held.schedule()),
                Err(e) => return Err(format!("schedule window refused: {e}")),
            }
        }
        Ok(())
    }

    fn perform(
        &mut self,
        schedule: &Schedule,
        start: &PerformStart,
        role: &mut dyn Role,
        inboxes: &Inboxes,
        last_tick: &AtomicI64,
    ) -> anyhow::Result<()> {
        let Inboxes { aborts, peer: peer_events, windows, alive } = inboxes;
        // Nodes that came and went, aborts and the other arm's stops before this start concern
        // earlier runs (a peer restarted between runs has come back, or the start would not
        // have come).
        while alive.recv_timeout(Duration::ZERO).is_some() {}
        aborts.drain();
        peer_events.drain();
        let side = self.side;
        let mut held = Streaming::new(schedule.clone());
        let epoch = Epoch(start.epoch_ns);
        role.start(held.schedule(), epoch);
        let state_key = self.bus.keys().arm_state(side);
        let limits = self.model.limits;
        let mut playing = Playing::new(held.schedule().trajectory(side), epoch, self.clock.now(), &limits);
        last_tick.store(self.clock.now().0, Ordering::Relaxed);
        let mut ticks = Silence::new(TICK_TIMEOUT, playing.period() * 2, self.clock.now());
        let mut k: u64 = 0;
        tracing::info!(run = %start.run_id, "performing");
        let peer = Node::arm(side.other());
        let mut last_q: Option<JointVector> = None;
        while let Some(due) = playing.next() {
            let stop = if self.stop.load(Ordering::Relaxed) {
                Some("executor stopped".to_owned())
            } else if let Some(f) = self.backend.fault() {
                Some(format!("{}: {f}", self.node()))
            } else if let Some(a) = aborts.drain().into_iter().next() {
                Some(format!("abort: {}", a.reason))
            } else if let Some(why) = peer_events.drain().into_iter().find_map(|e| match e.kind {
                ArmEventKind::SafetyStop { reason } => Some(reason),
                _ => None,
            }) {
                Some(format!("{peer} stopped: {why}"))
            } else {
                // The peer arm or the orchestrator vanishing stops this arm too.
                std::iter::from_fn(|| alive.recv_timeout(Duration::ZERO)).find_map(|e| match e {
                    transport::AliveEvent::Gone(n) if n == peer || n == Node::Orchestrator => {
                        Some(format!("{n} went away"))
                    }
                    _ => None,
                })
            };
            let stop = match stop {
                Some(s) => Some(s),
                None => self.wait_until(due, &mut held, windows, &start.run_id, role).err().or_else(|| {
                    ticks
                        .check(self.clock.now(), Stamp(last_tick.load(Ordering::Relaxed)))
                        .map(|_| "clock ticks stopped".to_owned())
                }),
            };
            // The windows that came in time, and whether the next tick is among them.
            let stop = stop.or_else(|| self.absorb(&mut held, windows, &start.run_id, role).err());
            let ran_out = stop.is_none() && playing.due(held.schedule().trajectory(side)).is_none();
            if ran_out && held.complete() {
                break;
            }
            let stop = stop.or_else(|| {
                ran_out.then(|| {
                    format!("the schedule ran out at {:.3} s: window {} has not come", playing.t(), held.held() + 1)
                })
            });
            if let Some(reason) = stop {
                let (traj, home) = (held.schedule().trajectory(side), held.home(side));
                return self.safety_stop(traj, home, playing.t(), last_q, playing.progress().event, reason);
            }
            let measured = self.backend.measured();
            let traj = held.schedule().trajectory(side);
            let Some(tick) = playing.tick(traj, role, measured, &mut |event, kind| self.event(event, kind)) else {
                break;
            };
            if tick.within_limits {
                self.backend.send(tick.due, &tick.q, tick.fingers)?;
                last_q = Some(tick.q);
            }
            if k.is_multiple_of(2) {
                let q_cmd = tick.q;
                let q_meas = self.backend.measured().map_or(q_cmd, |m| m.q);
                let progress = playing.progress();
                let state =
                    ArmState { side, t_ns: tick.due, q_cmd, q_meas, phase: progress.phase, event: progress.event };
                self.bus.put(&state_key, &state)?;
            }
            if k.is_multiple_of(FORGET_EVERY) {
                held.forget_before(playing.t() - KEEP_BEHIND_S);
            }
            k += 1;
        }
        let assumed_ms = held.schedule().trajectory(side).latency_s * 1e3;
        match playing.delay() {
            Some((d, n)) => tracing::info!(
                "command-to-motion delay {:.1} ms over {n} measurements (the schedule assumed {assumed_ms:.1} ms)",
                d * 1e3
            ),
            None => tracing::info!("command-to-motion delay: the arm did not move enough to tell"),
        }
        for kind in playing.finish() {
            self.event(playing.progress().event, kind);
        }
        Ok(())
    }

    /// Sends a command unless it is outside the joint limits (then reported, never sent).
    fn guarded_send(&mut self, due: Stamp, q: &JointVector, fingers: Extended) -> anyhow::Result<()> {
        match outside_limits(&self.model.limits, q) {
            None => self.backend.send(due, q, fingers),
            Some(violation) => {
                self.event(None, violation);
                Ok(())
            }
        }
    }

    /// Stops the schedule at command time `t` and leaves the strings: to the lift-off pose of
    /// the event under way (the end of its Retract or Release, above the string; `Retracted`
    /// once there), then `home` (where the trajectory starts and ends), each a min-jerk move at no more than half of every joint's
    /// velocity limit.
    fn safety_stop(
        &mut self,
        traj: &ArmTrajectory,
        home: JointVector,
        t: f64,
        from: Option<JointVector>,
        event: Option<usize>,
        reason: String,
    ) -> anyhow::Result<()> {
        let started = std::time::Instant::now();
        tracing::warn!(%reason, "safety stop");
        self.event(event, ArmEventKind::SafetyStop { reason });
        let Some(mut q) = from else {
            // Nothing was commanded yet: the arm has not left home.
            self.event(event, ArmEventKind::Retracted { after_ms: 0.0 });
            return Ok(());
        };
        if self.backend.fault().is_some() {
            // Its controller has stopped it and takes no more commands.
            return Ok(());
        }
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
        let duration =
            (0..q.len()).map(|j| step(q[j], target[j], self.model.limits[j].velocity)).fold(RETREAT_MIN_S, f64::max);
        let n = (duration * rate_hz).ceil() as usize;
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let from = *q;
        for k in 1..=n {
            let s = min_jerk(k as f64 / n as f64);
            let cmd: JointVector = std::array::from_fn(|j| from[j] + (target[j] - from[j]) * s);
            self.guarded_send(self.clock.now(), &cmd, Extended::NONE)?;
            std::thread::sleep(period);
        }
        *q = target;
        Ok(())
    }
}

/// Where the arm leaves the string from at arm time `t`: the end of the event's Retract (right
/// hand) or Release (left hand) while one of its contact phases runs; None when the hand is
/// already clear of the strings.
pub fn lift_off(traj: &ArmTrajectory, t: f64) -> Option<JointVector> {
    let span = traj.phase_at(t)?;
    if matches!(span.phase, Phase::Hover | Phase::Idle) {
        return None;
    }
    let clear =
        traj.phases.iter().find(|p| p.event == span.event && matches!(p.phase, Phase::Retract | Phase::Release))?;
    traj.command_for(clear.end_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Joint 0 ramps at 1 rad/s from 0 s, commands 10 ms ahead of the arm.
    fn ramp() -> ArmTrajectory {
        let q = (0..=1000).map(|k| std::array::from_fn(|j| if j == 0 { k as f64 / 1000.0 } else { 0.0 })).collect();
        ArmTrajectory { side: Side::Right, rate_hz: 1000.0, start_s: 0.0, latency_s: 0.01, q, phases: Vec::new() }
    }

    const EPOCH: Epoch = Epoch(Stamp(5_000_000_000));

    fn measured(at_s: f64, joint0: f64) -> Option<Measured> {
        Some(Measured { t: EPOCH.at(at_s), q: std::array::from_fn(|j| if j == 0 { joint0 } else { 0.0 }) })
    }

    fn verdict(t: f64, m: Option<Measured>) -> Result<(), Unsettled> {
        let mut p = Proprioception::new(0.05);
        p.start(EPOCH);
        p.verdict(1, &ramp(), t, m)
    }

    #[test]
    fn a_late_measurement_is_judged_for_the_instant_it_was_taken() {
        // Measured on track at 0.3 s (where the command of 0.29 s put it), read at 0.42 s: the
        // arm has been 0.12 rad behind by now only if one compares with the present command.
        assert_eq!(verdict(0.42, measured(0.3, 0.29)), Ok(()));
        let behind = verdict(0.42, measured(0.42, 0.29)).unwrap_err().deviation_rad();
        assert!((behind - 0.12).abs() < 1e-9, "{behind}");
    }

    #[test]
    fn no_recent_measurement_is_not_settled() {
        assert_eq!(verdict(0.5, None), Err(Unsettled::NotMeasured));
        assert_eq!(verdict(0.3 + MEASUREMENT_MAX_AGE_S + 0.01, measured(0.3, 0.29)), Err(Unsettled::NotMeasured));
    }

    #[test]
    fn the_first_verdict_for_an_event_stands() {
        let mut p = Proprioception::new(0.05);
        p.start(EPOCH);
        assert!(p.verdict(1, &ramp(), 0.5, measured(0.5, 0.0)).is_err());
        assert!(p.verdict(1, &ramp(), 0.5, measured(0.5, 0.49)).is_err());
        assert!(p.decided(1) && !p.decided(2));
        p.start(EPOCH);
        assert_eq!(p.verdict(1, &ramp(), 0.5, measured(0.5, 0.49)), Ok(()));
    }
}
