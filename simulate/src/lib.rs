//! A performance in simulated time: the executors' own stepping and roles (`executor::Playing`,
//! the right hand's `Plucker` with its tactile gate, the left hand's `Toucher` and `Touch`)
//! drive the twin's physics (`sim::broadcast`) one millisecond at a time, the audio node's
//! `Listener` hears the twin's sound, vision looks at the twin's camera, the schedule is
//! streamed in windows as the orchestrator streams it (`protocol::streaming`), and each trial is
//! scored as a live one is (`run::scoring`). No transport and no waiting: as fast as the machine
//! allows, and a pass here means the same code passed.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use audio::eval::TrialMetrics;
use audio::listener::Listener;
use audio::source::Block;
use executor::link::{GateAnswer, Link, lock};
use executor::pluck::Plucker;
use executor::touch::{Touch, Toucher};
use executor::{Measured, Playing, Role};
use guqin_core::clock::{Clock, Epoch, ManualClock, Span, Stamp};
use guqin_core::geometry::{GeometryAccuracy, GuqinGeometry};
use guqin_core::protocol::streaming::{KEEP_BEHIND_S, WINDOW_S};
use guqin_core::protocol::{
    AcousticEvent, ArmCommand, ArmEvent, ArmEventKind, GateRequest, Schedule, Side, Streaming, TactileSample,
    TruthExcitation, VisionOverlay,
};
use guqin_core::rig::{Rig, RigError};
use guqin_core::robot::{ARM_DOF, JointLimit};
use run::scoring::{Captured, lead_s, trial_window};
use sim::broadcast::{Arrival, Broadcast};
use sim::camera::Imaging;
use sim::world::{World, WorldConfig};

/// One twin step on the performance clock.
const STEP: Span = Span::from_millis(1);

#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error("the twin's camera: {0}")]
    Camera(String),
    #[error("vision: {0}")]
    Vision(String),
    /// What every node would refuse the schedule for.
    #[error("schedule {id} refused: {reason}")]
    Schedule { id: u64, reason: String },
}

/// What vision made of the twin's camera: the geometry, its debug overlay, and how far the
/// geometry is from the twin's truth.
pub struct Sighted {
    pub geometry: GuqinGeometry,
    pub overlay: Option<VisionOverlay>,
    pub accuracy: GeometryAccuracy,
}

/// One trial played in simulated time: what a live trial captures, and its Table-I metrics.
pub struct SimulatedTrial {
    pub metrics: TrialMetrics,
    pub captured: Captured,
    pub truth: Vec<TruthExcitation>,
    pub tactile: Vec<TactileSample>,
    /// The recording of the trial's window and the instant of its first sample.
    pub audio: Vec<i16>,
    pub wav_start: Stamp,
}

/// The twin and the rig's nodes in one process, on one simulated performance clock (its origin
/// the twin's start).
pub struct Simulation {
    rig: Rig,
    seed: u64,
    realism: sim::realism::Realism,
    /// Each arm's joint limits (left, right), which its executor guards.
    limits: [[JointLimit; ARM_DOF]; 2],
    world: World,
    broadcast: Broadcast,
    clock: ManualClock,
    /// The audio node's listener and the schedule it listens for.
    listener: Listener,
    listening_for: Option<u64>,
}

impl Simulation {
    /// The twin `cfg` describes, with the nodes of `rig`.
    pub fn new(rig: &Rig, cfg: &WorldConfig) -> Result<Simulation, SimulateError> {
        let origin = Stamp::default();
        Ok(Simulation {
            rig: rig.clone(),
            seed: cfg.seed,
            realism: cfg.realism,
            limits: [rig.arm_model(Side::Left)?.limits, rig.arm_model(Side::Right)?.limits],
            world: World::new(rig, cfg)?,
            broadcast: Broadcast::new(Epoch(origin), true),
            clock: ManualClock::new(origin),
            listener: Listener::default(),
            listening_for: None,
        })
    }

    /// The twin's true instrument.
    pub fn truth(&self) -> &GuqinGeometry {
        self.world.geometry()
    }

    /// Simulated time so far.
    pub fn elapsed(&self) -> Span {
        self.clock.now() - Stamp::default()
    }

    /// Vision on one frame of the twin's camera, as the vision node looks at it.
    pub fn locate(&mut self) -> Result<Sighted, SimulateError> {
        let mut imaging = Imaging::new(self.seed, self.realism);
        let frame = sim::camera::render(
            &self.rig.camera,
            &self.rig.guqin.model,
            self.world.geometry(),
            &mut imaging,
            self.clock.now(),
        )
        .map_err(|e| SimulateError::Camera(e.to_string()))?;
        let mut sight = vision::node::Sight::default();
        let geometry = sight
            .take(vision::node::Seen::of(&frame, &self.rig))
            .map_err(|e| SimulateError::Vision(e.to_owned()))?
            .clone();
        let accuracy = geometry.accuracy(self.world.geometry());
        Ok(Sighted { geometry, overlay: sight.overlay, accuracy })
    }

    /// Plays `schedule` once, as trial `trial`, from T0 the rig's lead time ahead, streamed
    /// as a live one is: its head held first, each window added `LOOKAHEAD_S` ahead of the
    /// clock (and what was played forgotten); both arms' ticks due by each step commanded, the
    /// step taken, its measurements given to the arms and the left hand's tactile stream, the
    /// gates answered once the stream tells, its sound heard; to the end of the trial's window.
    pub fn trial(&mut self, schedule: &Schedule, trial: usize) -> Result<SimulatedTrial, SimulateError> {
        let refused = |reason: String| SimulateError::Schedule { id: schedule.id, reason };
        schedule.validate().map_err(|e| refused(e.to_string()))?;
        let (head, windows) = schedule.windows(WINDOW_S);
        if self.listening_for != Some(schedule.id) {
            self.listener.take(&head);
            self.listening_for = Some(schedule.id);
        }
        let epoch = Epoch(self.clock.now() + Span::from_secs(lead_s(schedule, &self.rig.timing)));
        let (from, end) = trial_window(schedule, epoch);
        let exchange = Arc::new(Exchange::default());
        let links = [Side::Left, Side::Right]
            .map(|side| Arc::new(TwinLink { side, clock: self.clock.clone(), exchange: exchange.clone() }));
        let touch = Touch::new(links[0].clone(), self.rig.gating);
        let eps = self.rig.gating.eps_arm;
        let mut toucher = Toucher::new(touch.clone(), eps);
        let mut plucker = Plucker::new(links[1].clone(), eps, &self.rig.waits);
        let mut held = Streaming::new(head.clone());
        let mut windows = windows.into_iter().peekable();
        toucher.start(held.schedule(), epoch);
        plucker.start(held.schedule(), epoch);
        let now = self.clock.now();
        let [left, right] = self.limits;
        let mut playing = [
            Playing::new(&held.schedule().left, epoch, now, &left),
            Playing::new(&held.schedule().right, epoch, now, &right),
        ];
        let mut finished = [false; 2];
        let mut measured: [Option<Measured>; 2] = [None; 2];
        let mut seq = 0u64;
        let (mut truth, mut tactile, mut heard) = (Vec::new(), Vec::new(), Vec::<(AcousticEvent, Stamp)>::new());
        let (mut audio, mut wav_start) = (Vec::new(), None);

        while self.clock.now() < end {
            let now = self.clock.now();
            while let Some(w) = windows.next_if(|w| epoch.at(w.put_at(&head)) <= now) {
                self.listener.extend(&w);
                held.append(w).map_err(|e| refused(e.to_string()))?;
                toucher.extend(held.schedule());
                plucker.extend(held.schedule());
            }
            let mut commands = Vec::new();
            for k in 0..2 {
                let role: &mut dyn Role = if k == 0 { &mut toucher } else { &mut plucker };
                let (link, side) = (&links[k], links[k].side);
                let traj = held.schedule().trajectory(side);
                while playing[k].due(traj).is_some_and(|d| d <= now) {
                    let report = &mut |event, kind| link.report(now, event, kind);
                    let Some(tick) = playing[k].tick(traj, role, measured[k], report) else { break };
                    if tick.within_limits {
                        seq += 1;
                        commands.push((now, ArmCommand::new(side, seq, tick.due, tick.q, tick.fingers)));
                    }
                }
                if playing[k].due(traj).is_none() && held.complete() && !finished[k] {
                    finished[k] = true;
                    for kind in playing[k].finish() {
                        link.report(now, playing[k].progress().event, kind);
                    }
                }
            }
            if (now - Stamp::default()).0 % Span::from_secs(1.0).0 == 0 {
                held.forget_before(epoch.since(now) - KEEP_BEHIND_S);
            }
            let step = self.step(commands);
            for m in &step.out.measurements {
                measured[usize::from(m.side == Side::Right)] = Some(Measured { t: m.t_ns, q: m.q });
                if m.side == Side::Left
                    && let Some(sample) = touch.on_measurement(m)
                {
                    tactile.push(sample);
                }
            }
            exchange.answer(&touch);
            truth.extend(step.out.excitations);
            heard.extend(step.heard);
            if let Some(frame) = step.out.pcm.filter(|f| f.header.t_ns >= from && f.header.t_ns < end) {
                wav_start.get_or_insert(frame.header.t_ns);
                audio.extend(frame.samples);
            }
        }
        let arm_events = std::mem::take(&mut *lock(&exchange.events));
        let captured = Captured { epoch, from, end, heard, arm_events };
        let wav_start = wav_start.unwrap_or(from);
        let metrics = run::scoring::score(trial, schedule, &captured, (wav_start, &audio));
        Ok(SimulatedTrial { metrics, captured, truth, tactile, audio, wav_start })
    }
}

/// What one step of the twin gave: its messages, and what the listener heard in its sound
/// (with the instant it was heard).
struct Stepped {
    out: sim::broadcast::Outbox,
    heard: Vec<(AcousticEvent, Stamp)>,
}

impl Simulation {
    /// One step of the twin with `commands` (each with the instant it arrived), its sound heard.
    fn step(&mut self, commands: Vec<(Stamp, ArmCommand)>) -> Stepped {
        let out = self.broadcast.step(&mut self.world, commands.into_iter().map(|(t, c)| (t, Arrival::Arm(c))));
        self.clock.advance(STEP);
        let heard = match &out.pcm {
            Some(frame) => {
                let samples = frame.samples.iter().map(|s| guqin_core::wav::from_pcm16(*s)).collect();
                let now = self.clock.now();
                self.listener.hear(&Block { t: frame.header.t_ns, samples }).into_iter().map(|a| (a, now)).collect()
            }
            None => Vec::new(),
        };
        Stepped { out, heard }
    }

    /// The twin runs on for `span` (to the millisecond) with no new commands: the arms hold where
    /// they are, the strings ring out, the listener hears it.
    pub fn idle(&mut self, span: Span) {
        for _ in 0..(span.0 / STEP.0).max(0) {
            self.step(Vec::new());
        }
    }
}

/// What the arms of a simulated run tell the rig and ask of each other.
#[derive(Default)]
struct Exchange {
    events: Mutex<Vec<ArmEvent>>,
    /// Gate requests not answered yet.
    asked: Mutex<Vec<(GateRequest, GateAnswer)>>,
}

impl Exchange {
    /// Answers every asked gate the left hand's tactile stream can tell about by now.
    fn answer(&self, touch: &Touch) {
        let asked = std::mem::take(&mut *lock(&self.asked));
        let mut waiting = Vec::new();
        for (request, answered) in asked {
            match touch.answer(&request) {
                Some(answer) => answered(answer.map_err(str::to_owned)),
                None => waiting.push((request, answered)),
            }
        }
        lock(&self.asked).extend(waiting);
    }
}

/// One arm's link in a simulated run: on the simulated clock, its gate questions answered by
/// `Exchange::answer` between steps (at once, where the bus takes a round trip).
struct TwinLink {
    side: Side,
    clock: ManualClock,
    exchange: Arc<Exchange>,
}

impl Link for TwinLink {
    fn now(&self) -> Stamp {
        self.clock.now()
    }

    fn report(&self, t: Stamp, event: Option<usize>, kind: ArmEventKind) {
        lock(&self.exchange.events).push(ArmEvent { side: self.side, t_ns: t, event, kind });
    }

    fn ask_gate(&self, request: GateRequest, _: Duration, answered: GateAnswer) {
        lock(&self.exchange.asked).push((request, answered));
    }

    fn ping(&self, _: u64) -> Option<Span> {
        None
    }
}
