//! A session on the stack: bring it up (or join it), locate the instrument, plan and hand out
//! schedules, and play trials on the performance clock, scoring what the audio node heard. The
//! drivers (perform, calibrate, recalibrate, the experiments) play their trials in one. The
//! session layer: uses `view` (to feed the live view) and nothing of `drivers` or `commands`.

pub mod feed;
pub mod record;
pub(crate) mod spool;
pub mod stack;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use audio::eval::TrialMetrics;
use guqin_core::clock::{Clock, Epoch, MonotonicClock, Silence, Span, Stamp};
use guqin_core::geometry::{GeometryAccuracy, GuqinGeometry};
use guqin_core::primitives::TwinOf;
use guqin_core::protocol::*;
use guqin_core::rig::{Rig, Waited, WaitsConfig};
use guqin_core::score::Score;
use transport::{AliveEvent, Bus, BusArgs, BusError};

use crate::view::server::Viewer;
use feed::Feed;
use record::{Level, Recorder};
use run::RunFolder;
use run::records::{Abort, TrialEvents, VisionRecord};
use run::scoring::Captured;
use sim::realism::Realism;
use spool::{PcmBuffer, TactileTrace};
use stack::Stack;

#[derive(Clone)]
pub struct PerformOptions {
    pub score: Score,
    pub rig: Rig,
    pub trials: usize,
    pub seed: u64,
    pub out: PathBuf,
    pub connect: Option<String>,
    /// Joining a deployment: its Zenoh configuration (e.g. config/operator.json5) and the
    /// credentials file to log in with.
    pub zenoh_config: Option<PathBuf>,
    pub credentials: Option<PathBuf>,
    /// Loopback port of the local stack's hub (default: a free one).
    pub port: Option<u16>,
    pub bin_dir: Option<PathBuf>,
    /// How long the nodes may take to come up, when not the rig's `waits.nodes_up_s`.
    pub node_timeout: Option<Duration>,
    pub listen: Listen,
    /// How the local stack's executors reach the twin's arms.
    pub arms: Arms,
    /// Between trials, recalibrate what the last trial queued (`guqin perform --recalibrate`).
    pub recalibrate: Option<run::calibration::Budget>,
    /// A schedule compiled already (`guqin plan --out`), played as it is instead of planning.
    pub schedule: Option<Schedule>,
    /// Search kappa again on the instrument vision located (`--auto-kappa`: the first search
    /// was on the rig's nominal geometry, before any node was up).
    pub auto_kappa: bool,
    /// Serve the performance live to the Foxglove app here (`--foxglove`).
    pub foxglove: Option<std::net::SocketAddr>,
    /// Publish the performance on ROS 2 topics through this router (`--ros2`).
    pub ros2: Option<ros2_bridge::Settings>,
    /// How hard the twin this run launches is.
    pub realism: Realism,
}

impl PerformOptions {
    /// The twin when this run launches its own stack; None when it joins nodes (a rig, whose
    /// calibration is the rig's).
    pub fn twin(&self) -> Option<TwinOf> {
        (self.connect.is_none() && self.zenoh_config.is_none())
            .then_some(TwinOf { seed: self.seed, profile: self.realism.name() })
    }

    /// On the twin, the local stack (or the nodes at `connect`), listening to its stream.
    pub fn on_twin(
        score: Score,
        rig: Rig,
        trials: usize,
        seed: u64,
        out: PathBuf,
        connect: Option<String>,
        node_timeout: Option<Duration>,
    ) -> Self {
        PerformOptions {
            score,
            rig,
            trials,
            seed,
            out,
            connect,
            zenoh_config: None,
            credentials: None,
            port: None,
            bin_dir: None,
            node_timeout,
            listen: Listen::Twin,
            arms: Arms::Bus,
            recalibrate: None,
            schedule: None,
            auto_kappa: false,
            foxglove: None,
            ros2: None,
            realism: Realism::Ideal,
        }
    }
}

/// How the audio node hears the instrument.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Listen {
    /// The twin's audio/pcm stream.
    Twin,
    /// As on a rig: the twin plays on the default audio output, the audio node listens on the
    /// default input and publishes what it hears on audio/pcm.
    Mic,
}

/// How the local stack's executors reach the twin's arms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Arms {
    /// Setpoints on the bus to the twin's controllers.
    Bus,
    /// The real drivers: the twin serves its left arm as a UR and its right arm as an Elfin on
    /// a loopback address of this run's own, and each executor drives its arm over the
    /// controller's protocol.
    Protocol,
}

/// Acknowledgements needed before a start.
const ACKERS: [Node; 3] = [Node::ArmLeft, Node::ArmRight, Node::Audio];
/// An arm that has sent no state for this long while it performs is cut off (a link down is
/// seen by Zenoh only when its lease expires, seconds later); the arms' own tick watchdog
/// waits 200 ms. Counted in the watch loop's own waking time (`Silence`).
const ARM_SILENCE: Span = Span::from_millis(200);
/// The trial loop's pace, and with it how soon a fault is acted on.
const WATCH_PERIOD: Duration = Duration::from_millis(25);

/// Background services of the orchestrator: the clock server, the ticks and the schedule
/// queryable, all stopped with the flag.
struct Services {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
    _clock: transport::Answering,
}

impl Services {
    fn start(bus: &Arc<Bus>, schedule: Arc<Mutex<Option<Schedule>>>) -> anyhow::Result<Services> {
        let stop = Arc::new(AtomicBool::new(false));
        let clock = transport::serve_clock(bus, MonotonicClock)?;
        let schedule_q = bus.serve(&bus.keys().schedule_service())?;
        let mut threads = Vec::new();
        let (s, b) = (stop.clone(), bus.clone());
        threads.push(std::thread::spawn(move || {
            let mut seq = 0;
            while !s.load(Ordering::Relaxed) {
                let _ = b.put(&b.keys().clock_tick(), &ClockTick { seq, t_ns: MonotonicClock.now() });
                seq += 1;
                std::thread::sleep(Duration::from_millis(20));
            }
        }));
        let s = stop.clone();
        threads.push(std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                if let Some(q) = schedule_q.recv_timeout(Duration::from_millis(50)) {
                    let current = schedule.lock().expect("schedule").clone();
                    let _ = match current {
                        Some(sch) => q.reply(&sch),
                        None => q.reply_err("no schedule yet"),
                    };
                }
            }
        }));
        Ok(Services { stop, threads, _clock: clock })
    }
}

impl Drop for Services {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// What the orchestrator hears during a run.
struct Listeners {
    /// Each acoustic event with the performance time it arrived.
    audio: Arc<Mutex<Vec<(AcousticEvent, Stamp)>>>,
    arm_events: transport::Inbox<ArmEvent>,
    truth: transport::Inbox<TruthExcitation>,
    pcm: PcmBuffer,
    right: Arc<Mutex<Option<ArmState>>>,
    /// When the last state of each arm (left, right) arrived, monotonic ns.
    heard_from: Arc<[AtomicI64; 2]>,
    tactile: transport::Inbox<TactileSample>,
    /// The trial's tactile trace, on disk while it plays.
    trace: Mutex<TactileTrace>,
    _subs: Vec<transport::Subscription>,
}

impl Listeners {
    fn new(bus: &Bus) -> anyhow::Result<Listeners> {
        let k = bus.keys();
        let pcm = PcmBuffer::new().context("a spool for the audio stream")?;
        let right: Arc<Mutex<Option<ArmState>>> = Arc::default();
        let audio: Arc<Mutex<Vec<(AcousticEvent, Stamp)>>> = Arc::default();
        let p = pcm.clone();
        let r = right.clone();
        let a = audio.clone();
        let heard_from: Arc<[AtomicI64; 2]> = Arc::default();
        let (hl, hr) = (heard_from.clone(), heard_from.clone());
        let subs = vec![
            bus.on::<AcousticEvent, _>(&k.audio_event(), move |e, _| {
                a.lock().expect("audio").push((e, MonotonicClock.now()))
            })?,
            bus.on_binary::<PcmFrame, _>(&k.audio_pcm(), move |f| p.insert(f))?,
            bus.on::<ArmState, _>(&k.arm_state(Side::Right), move |s, _| {
                hr[1].store(MonotonicClock.now().0, Ordering::Relaxed);
                *r.lock().expect("state") = Some(s);
            })?,
            bus.on::<ArmState, _>(&k.arm_state(Side::Left), move |_, _| {
                hl[0].store(MonotonicClock.now().0, Ordering::Relaxed)
            })?,
        ];
        Ok(Listeners {
            audio,
            arm_events: bus.subscribe(&k.arm_event_all())?,
            truth: bus.subscribe(&k.sim_truth_excitation())?,
            tactile: bus.subscribe(&k.tactile())?,
            trace: Mutex::new(TactileTrace::new().context("a spool for the tactile trace")?),
            pcm,
            right,
            heard_from,
            _subs: subs,
        })
    }
}

/// The instrument geometry from vision. The vision node answers once it has looked at a frame:
/// the geometry, or why it has none; until then a query goes unanswered and is asked again.
fn locate(bus: &Bus, waits: &WaitsConfig, cancelled: &dyn Fn() -> bool) -> anyhow::Result<GuqinGeometry> {
    let started = Instant::now();
    let limit = Duration::from_secs_f64(waits.geometry_s);
    loop {
        if cancelled() {
            bail!("interrupted while waiting for the instrument's geometry");
        }
        let ask = limit.saturating_sub(started.elapsed()).min(Duration::from_secs(1));
        match bus.query::<FrameRequest, GuqinGeometry>(&bus.keys().vision_geometry_service(), &FrameRequest {}, ask) {
            Ok(g) => {
                if let Some(slow) = Waited::new("geometry_s", waits.geometry_s, started.elapsed()).slow() {
                    eprintln!("slow: vision-node located the instrument in {slow}");
                }
                return Ok(g);
            }
            Err(BusError::Refused { message, .. }) => bail!("vision-node: {message}"),
            Err(e) if started.elapsed() >= limit => bail!(
                "vision-node: no instrument geometry within {} s (waits.geometry_s in the rig file): it is up \
                 but has not located the instrument in a frame yet (the last query: {e})",
                waits.geometry_s
            ),
            Err(BusError::Timeout { .. }) => {}
            Err(_) => std::thread::sleep(Duration::from_millis(200)),
        }
    }
}

/// The planner's schedule for `score` on `rig` and the instrument `geometry`.
fn plan(bus: &Bus, score: &Score, rig: &Rig, geometry: &GuqinGeometry) -> anyhow::Result<Schedule> {
    let req = CompileRequest { score: score.clone(), rig: rig.clone(), geometry: geometry.clone() };
    let started = Instant::now();
    let limit = rig.waits.plan_s;
    match bus.query::<_, Schedule>(&bus.keys().plan_compile(), &req, Duration::from_secs_f64(limit)) {
        Ok(s) => {
            if let Some(slow) = Waited::new("plan_s", limit, started.elapsed()).slow() {
                eprintln!("slow: planner-node answered in {slow}");
            }
            Ok(s)
        }
        Err(BusError::Refused { message, .. }) => {
            let f: PlanFailure = decode(message.as_bytes()).unwrap_or(PlanFailure { event: None, message });
            bail!(PlanRefused(f))
        }
        Err(e @ BusError::Timeout { .. }) => {
            Err(e).context(format!("planner-node: no schedule within {limit} s (waits.plan_s in the rig file)"))
        }
        Err(e) => Err(e).context("planner-node"),
    }
}

/// Writes what vision found to the run folder (`geometry.json`, `vision-overlay.png`) and, on
/// the twin, how far it is from the truth.
fn vision_outputs(
    bus: &Bus,
    truth: &transport::Inbox<GuqinGeometry>,
    geometry: &GuqinGeometry,
    out: &Path,
) -> anyhow::Result<Option<GeometryAccuracy>> {
    let overlay = match bus
        .query_bytes(&bus.keys().vision_overlay(), encode(&FrameRequest {}), Duration::from_secs(2))
        .map(|b| VisionOverlay::from_bytes(&b))
    {
        Ok(Ok(o)) => Some(o),
        Ok(Err(e)) => {
            eprintln!("vision overlay: {e}");
            None
        }
        Err(e) => {
            eprintln!("vision overlay: {e}");
            None
        }
    };
    // The twin publishes its truth every second; a rig has none.
    let accuracy = truth.recv_timeout(Duration::from_millis(1500)).map(|t| geometry.accuracy(&t));
    write_vision(&RunFolder::new(out), geometry, overlay.as_ref())?;
    if let Some(a) = &accuracy {
        say_accuracy(a);
    }
    Ok(accuracy)
}

/// Writes `geometry.json` and the overlay to `folder`.
pub(crate) fn write_vision(
    folder: &RunFolder,
    geometry: &GuqinGeometry,
    overlay: Option<&VisionOverlay>,
) -> anyhow::Result<()> {
    run::records::write(&folder.geometry(), &VisionRecord::of(geometry))?;
    if let Some(o) = overlay {
        std::fs::write(folder.vision_overlay(), &o.png)?;
    }
    Ok(())
}

/// Says how far what vision found is from the twin's truth.
pub(crate) fn say_accuracy(a: &GeometryAccuracy) {
    eprintln!(
        "vision against the twin's truth: strings {:.3} mm rms, hui {:.3} mm max, pose {:.4} deg",
        a.string_rms_mm, a.hui_max_mm, a.pose_deg
    );
}

/// The planner refused the score (exit status 2).
#[derive(Debug)]
pub struct PlanRefused(pub PlanFailure);

impl std::fmt::Display for PlanRefused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0.event {
            Some(e) => write!(f, "the planner refused the score at event {e}: {}", self.0.message),
            None => write!(f, "the planner refused the score: {}", self.0.message),
        }
    }
}

impl std::error::Error for PlanRefused {}

impl From<planner::PlanError> for PlanRefused {
    /// The planner's refusal, planned in this process.
    fn from(e: planner::PlanError) -> PlanRefused {
        PlanRefused(PlanFailure { event: e.event(), message: e.to_string() })
    }
}

/// Nodes refused the schedule (exit status 2): each with its reason.
#[derive(Debug, thiserror::Error)]
#[error("schedule {schedule} refused by {}", by.join("; "))]
pub struct ScheduleRefused {
    pub schedule: u64,
    pub by: Vec<String>,
}

fn distribute(
    bus: &Bus,
    schedule: &Schedule,
    acks: &transport::Inbox<ScheduleAck>,
    limit_s: f64,
    cancelled: &dyn Fn() -> bool,
    exited: &mut dyn FnMut() -> Option<(Node, String)>,
) -> anyhow::Result<()> {
    let started = Instant::now();
    let deadline = started + Duration::from_secs_f64(limit_s);
    let mut have: Vec<ScheduleAck> = Vec::new();
    while ACKERS.iter().any(|n| have.iter().all(|a| a.node != *n)) {
        if cancelled() {
            bail!("interrupted");
        }
        // A node that ends on the schedule (an executor whose arm refuses to move) is named.
        if let Some((node, why)) = exited() {
            bail!("{node} exited before it acknowledged schedule {}: {why}", schedule.id);
        }
        if Instant::now() > deadline {
            let missing: Vec<&str> =
                ACKERS.iter().filter(|n| have.iter().all(|a| a.node != **n)).map(|n| n.name()).collect();
            bail!(
                "no acknowledgement of schedule {} from {} within {limit_s} s (waits.schedule_ack_s in the rig file)",
                schedule.id,
                missing.join(", ")
            );
        }
        bus.put_reliable(&bus.keys().schedule(), schedule)?;
        let until = Instant::now() + Duration::from_millis(300);
        while let Some(a) = acks.recv_timeout(until.saturating_duration_since(Instant::now())) {
            if a.schedule_id == schedule.id && a.window.is_none() && have.iter().all(|h| h.node != a.node) {
                have.push(a);
            }
        }
    }
    let refusals: Vec<String> =
        have.iter().filter_map(|a| Some(format!("{} ({})", a.node.name(), a.refused.as_deref()?))).collect();
    if !refusals.is_empty() {
        return Err(ScheduleRefused { schedule: schedule.id, by: refusals }.into());
    }
    Ok(())
}

/// The live progress line: rewritten in place on a terminal, one line per event elsewhere.
fn progress(
    label: &str,
    schedule: &Schedule,
    state: Option<&ArmState>,
    arm_events: &[ArmEvent],
    t: f64,
    last_event: &mut usize,
) {
    use std::io::IsTerminal;
    let n = schedule.events.len();
    let (event, phase) = state.map_or((0, "idle"), |s| (s.event.unwrap_or(0), s.phase.name()));
    // The latest tactile gate's state, for phrases with harmonics.
    let gate = arm_events.iter().rev().find_map(|e| match (&e.kind, e.event) {
        (ArmEventKind::GateOpen { .. }, Some(i)) => Some(format!("  gate {i} open")),
        (ArmEventKind::GatedOut { .. }, Some(i)) => Some(format!("  gate {i} CLOSED")),
        _ => None,
    });
    let line = format!("[{label}] event {event:>2} of {n}  {phase:<9} t = {t:+6.1} s{}", gate.unwrap_or_default());
    if std::io::stderr().is_terminal() {
        eprint!("\r{line} ");
    } else if event != *last_event && event != 0 {
        eprintln!("{line}");
    }
    *last_event = event;
}

/// One trial: its Table-I metrics, what the audio node heard (re-stamped on a clock whose
/// origin is T0) and the tactile trace (s after T0, raw units).
pub struct TrialOutcome {
    pub metrics: TrialMetrics,
    pub heard: Vec<AcousticEvent>,
    pub tactile: Vec<(f64, f64)>,
    /// The recording (48 kHz) and the time of its first sample.
    pub audio: Vec<i16>,
    pub audio_start_s: f64,
}

/// Writes a trial's files to `out` (`FILE-events.json`, `FILE.wav`) and returns what it
/// measured, heard and felt, on a clock whose origin is its T0.
#[allow(clippy::too_many_arguments)]
pub(crate) fn keep_trial(
    out: &Path,
    file: &str,
    metrics: TrialMetrics,
    captured: &Captured,
    truth: &[TruthExcitation],
    tactile: &[TactileSample],
    wav_start: Stamp,
    audio: Vec<i16>,
) -> anyhow::Result<TrialOutcome> {
    let epoch = captured.epoch;
    let record = TrialEvents::of(epoch, &captured.heard, &captured.arm_events, truth, tactile, Some(wav_start));
    run::records::write(&out.join(format!("{file}-events.json")), &record)?;
    guqin_core::wav::write_mono_i16(&out.join(format!("{file}.wav")), &audio)?;
    let heard = captured
        .heard_in_run()
        .map(|(a, _)| AcousticEvent { t_on_ns: Stamp::default() + (a.t_on_ns - epoch.0), ..a.clone() })
        .collect();
    let tactile = tactile.iter().map(|x| (epoch.since(x.t_ns), x.force)).collect();
    Ok(TrialOutcome { metrics, heard, tactile, audio, audio_start_s: epoch.since(wav_start) })
}

/// Where trials are played: the stack (`Session`) or the twin in simulated time
/// (`simulated::SimulatedStage`). Calibration plays its trial plucks on either.
pub trait Stage {
    /// `score` planned on `rig` for the located instrument, ready to play; the planner's
    /// refusal is `PlanRefused`.
    fn prepare(&mut self, score: &Score, rig: &Rig) -> anyhow::Result<Schedule>;
    /// Plays `schedule` once as trial `trial`; its files are `FILE-events.json` and `FILE.wav`
    /// in the run folder, `label` its progress line.
    fn trial(&mut self, schedule: &Schedule, trial: usize, label: &str, file: &str) -> anyhow::Result<TrialOutcome>;
}

impl Stage for Session {
    fn prepare(&mut self, score: &Score, rig: &Rig) -> anyhow::Result<Schedule> {
        Session::prepare(self, score, rig)
    }

    fn trial(&mut self, schedule: &Schedule, trial: usize, label: &str, file: &str) -> anyhow::Result<TrialOutcome> {
        Session::trial(self, schedule, trial, label, file)
    }
}

/// What watching a trial took in: what is scored, the twin's truth and the tactile trace, and
/// why it stopped early (with the node that went) if it did.
struct Watched {
    captured: Captured,
    truth: Vec<TruthExcitation>,
    tactile: Vec<TactileSample>,
    aborted: Option<(String, Option<Node>)>,
}

/// The stack up (launched or joined), the orchestrator's services running, the instrument
/// located: schedules are prepared and trials played in it, one after another.
pub struct Session {
    bus: Arc<Bus>,
    recorder: Recorder,
    /// The head of the schedule handed out (what a late joiner is given).
    current: Arc<Mutex<Option<Schedule>>>,
    /// The windows after it, streamed in every trial.
    windows: Vec<ScheduleWindow>,
    _services: Services,
    watch: transport::AliveWatch,
    stack: Option<Stack>,
    listeners: Listeners,
    acks: transport::Inbox<ScheduleAck>,
    cancel: Arc<AtomicBool>,
    out: PathBuf,
    rig: Rig,
    /// What vision found, and on the twin how far that is from the truth.
    pub geometry: GuqinGeometry,
    pub vision: Option<GeometryAccuracy>,
}

impl Session {
    /// Brings the stack up (or joins it at `opts.connect`) and locates the instrument.
    pub fn open(opts: &PerformOptions, cancel: Arc<AtomicBool>) -> anyhow::Result<Session> {
        let cancelled = || cancel.load(Ordering::Relaxed);
        std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
        let rig_name = opts.rig.name.clone();
        let joining = opts.connect.is_some() || opts.zenoh_config.is_some();
        let (bus_args, hub) = match joining {
            true => {
                let access = BusArgs {
                    config: opts.zenoh_config.clone(),
                    credentials: opts.credentials.clone(),
                    ..BusArgs::default()
                };
                (BusArgs { rig: rig_name.clone(), connect: opts.connect.iter().cloned().collect(), ..access }, None)
            }
            false => {
                let port = match opts.port {
                    Some(p) => p,
                    None => stack::free_ports(1)?[0],
                };
                let hub = stack::endpoint(port);
                (BusArgs { rig: rig_name.clone(), listen: vec![hub.clone()], ..BusArgs::default() }, Some(hub))
            }
        };
        let bus = Arc::new(Bus::open(Node::Orchestrator, &bus_args).context("opening the bus")?);
        let viewer = opts.foxglove.map(Viewer::start).transpose()?;
        if let Some(v) = &viewer {
            eprintln!(
                "foxglove: serving the performance at ws://{}:{} (layout: foxglove/guqin-layout.json)",
                opts.foxglove.map_or_else(String::new, |a| a.ip().to_string()),
                v.port()
            );
        }
        // Joined before the stack starts, so that an unreachable router stops the run at once.
        let ros2 = match &opts.ros2 {
            Some(settings) => {
                let bridge = ros2_bridge::Bridge::open(settings).context("--ros2")?;
                eprintln!(
                    "ros2: node {} in namespace {} on ROS_DOMAIN_ID {} ({:?}) through {}",
                    ros2_bridge::NODE,
                    settings.namespace,
                    settings.domain,
                    settings.distro,
                    settings.router.join(", ")
                );
                Some(bridge)
            }
            None => None,
        };
        let recorder = Recorder::start(&bus, &opts.out.join("session.mcap"), &opts.rig, viewer, ros2)?;
        let current: Arc<Mutex<Option<Schedule>>> = Arc::default();
        let services = Services::start(&bus, current.clone())?;
        let watch = bus.watch_alive()?;
        let mut stack = match &hub {
            Some(hub) => {
                let bins = stack::bin_dir(opts.bin_dir.as_deref())?;
                let seed = opts.seed.to_string();
                let realism = opts.realism.name().to_owned();
                let mic = opts.listen == Listen::Mic;
                // Every node plays on the rig this run plays on (the twin's arms hold its hands).
                let rig_file = opts.out.join("rig.toml");
                std::fs::write(&rig_file, opts.rig.to_toml()?)?;
                let rig_file = rig_file.to_string_lossy().into_owned();
                let controllers = match opts.arms {
                    Arms::Bus => None,
                    Arms::Protocol => {
                        let at = stack::free_loopback()?;
                        eprintln!("the twin's arms as controllers: ur://{at} (UR CB3), elfin://{at} (Elfin)");
                        Some(at)
                    }
                };
                let extra = |n: Node| {
                    let mut args: Vec<String> = match (n, controllers) {
                        (Node::Sim, Some(at)) => {
                            let at = at.to_string();
                            ["--seed", &seed, "--realism", &realism, "--serve-ur", &at, "--serve-elfin", &at]
                                .map(String::from)
                                .to_vec()
                        }
                        (Node::ArmLeft, Some(at)) => vec!["--robot".to_owned(), format!("ur://{at}")],
                        (Node::ArmRight, Some(at)) => vec!["--robot".to_owned(), format!("elfin://{at}")],
                        (Node::Sim, None) => ["--seed", &seed, "--realism", &realism].map(String::from).to_vec(),
                        (Node::Audio, _) if mic => ["--source", "mic", "--publish"].map(String::from).to_vec(),
                        _ => vec![],
                    };
                    args.extend(["--rig-file".to_owned(), rig_file.clone()]);
                    if n == Node::Sim && mic {
                        args.push("--speaker".to_owned());
                    }
                    args
                };
                eprintln!("starting the local stack on {hub} ({})", Node::STACK.map(|n| n.name()).join(", "));
                Some(Stack::launch(&Node::STACK, &bins, hub, &rig_name, extra, &opts.out.join("logs"))?)
            }
            None => None,
        };
        let waits = opts.rig.waits;
        if waits.window_ack_s >= streaming::LOOKAHEAD_S {
            bail!(
                "waits.window_ack_s {} s in the rig file must be shorter than the windows' lookahead, {} s",
                waits.window_ack_s,
                streaming::LOOKAHEAD_S
            );
        }
        let nodes_up = opts.node_timeout.unwrap_or(Duration::from_secs_f64(waits.nodes_up_s));
        let up = stack::wait_alive(&watch, &Node::STACK, nodes_up, stack.as_mut(), &cancelled)?;
        eprintln!("all nodes up");
        if let Some(slow) = Waited::new("nodes_up_s", nodes_up.as_secs_f64(), up).slow() {
            eprintln!("slow: the nodes came up in {slow}");
        }
        recorder.log(Level::Info, "all nodes up");
        // Subscribed before vision is asked, so that the twin's truth (once a second) is waiting.
        let truth = bus.subscribe::<GuqinGeometry>(&bus.keys().sim_truth_geometry())?;
        let geometry = locate(&bus, &waits, &cancelled)?;
        recorder.scene(&geometry);
        let vision = vision_outputs(&bus, &truth, &geometry, &opts.out)?;
        let acks = bus.subscribe::<ScheduleAck>(&bus.keys().ack_all())?;
        let listeners = Listeners::new(&bus)?;
        Ok(Session {
            bus,
            recorder,
            current,
            windows: Vec::new(),
            _services: services,
            watch,
            stack,
            listeners,
            acks,
            cancel,
            out: opts.out.clone(),
            rig: opts.rig.clone(),
            geometry,
            vision,
        })
    }

    /// Plans `score` on `rig` for the located instrument and has every node acknowledge it.
    pub fn prepare(&mut self, score: &Score, rig: &Rig) -> anyhow::Result<Schedule> {
        let schedule = plan(&self.bus, score, rig, &self.geometry)?;
        self.hand_out(schedule)
    }

    /// Has every node acknowledge the head of `schedule` as it is (the windows after it are
    /// streamed in each trial); a refusal (the orchestrator's own check of the whole, or a
    /// node's of the head) is `ScheduleRefused`.
    pub fn hand_out(&mut self, schedule: Schedule) -> anyhow::Result<Schedule> {
        // The nodes see each window only as it comes: the whole is checked here first.
        if let Err(e) = schedule.validate() {
            let by = vec![format!("{} ({e})", Node::Orchestrator.name())];
            return Err(ScheduleRefused { schedule: schedule.id, by }.into());
        }
        let (head, windows) = schedule.windows(streaming::WINDOW_S);
        self.recorder.plan(&schedule);
        *self.current.lock().expect("schedule") = Some(head.clone());
        self.windows = windows;
        let cancel = self.cancel.clone();
        let stack = &mut self.stack;
        let mut exited = || stack.as_mut().and_then(Stack::exited);
        let limit_s = self.rig.waits.schedule_ack_s;
        distribute(&self.bus, &head, &self.acks, limit_s, &|| cancel.load(Ordering::Relaxed), &mut exited)?;
        let largest = self.windows.iter().map(|w| encode(w).len()).max().unwrap_or(0);
        eprintln!(
            "schedule {} acknowledged by {} (head {:.0} KB; {} windows of {} s to stream, the largest {:.0} KB)",
            schedule.id,
            ACKERS.map(|n| n.name()).join(", "),
            encode(&head).len() as f64 / 1e3,
            self.windows.len(),
            streaming::WINDOW_S,
            largest as f64 / 1e3
        );
        self.recorder.log(Level::Info, format!("schedule {} acknowledged", schedule.id));
        Ok(schedule)
    }

    /// Plays `schedule` once; `file` names the trial's files in the run folder (`FILE.wav`,
    /// `FILE-events.json`), `label` its progress line. An aborted trial writes what it took in
    /// and `abort.json`, and is an error naming why.
    pub fn trial(
        &mut self,
        schedule: &Schedule,
        trial: usize,
        label: &str,
        file: &str,
    ) -> anyhow::Result<TrialOutcome> {
        let (epoch, run_id) = self.start(schedule, trial, label)?;
        let watched = self.watch(schedule, epoch, &run_id, label);
        let Watched { captured, truth, tactile, aborted } = watched;
        let events_file = self.out.join(format!("{file}-events.json"));
        if let Some((reason, gone)) = aborted {
            let record = TrialEvents::of(epoch, &captured.heard, &captured.arm_events, &truth, &tactile, None);
            run::records::write(&events_file, &record)?;
            let t = epoch.since(MonotonicClock.now());
            let abort = Abort { trial, reason: reason.clone(), node: gone.map(|n| n.to_string()), t };
            run::records::write(&RunFolder::new(&self.out).abort(), &abort)?;
            bail!("{reason}: the run was aborted");
        }
        let (wav_start, audio) =
            self.listeners.pcm.recording(captured.from, captured.end).context("the trial's audio from its spool")?;
        let metrics = run::scoring::score(trial, schedule, &captured, (wav_start, &audio));
        self.recorder.outcomes(&metrics.per_event);
        keep_trial(&self.out, file, metrics, &captured, &truth, &tactile, wav_start, audio)
    }

    /// Starts a trial of `schedule`: its T0 far enough ahead for the arms' pre-roll (or a
    /// lead-in that needs longer), the inboxes emptied, `perform/start` put. Returns T0 and
    /// the run's id.
    fn start(&self, schedule: &Schedule, trial: usize, label: &str) -> anyhow::Result<(Epoch, String)> {
        let epoch = Epoch(MonotonicClock.now() + Span::from_secs(run::scoring::lead_s(schedule, &self.rig.timing)));
        let run_id = format!("{}-{trial}", schedule.id);
        let listeners = &self.listeners;
        listeners.audio.lock().expect("audio").clear();
        listeners.arm_events.drain();
        listeners.truth.drain();
        listeners.tactile.drain();
        listeners.trace.lock().expect("trace").clear().context("emptying the tactile spool")?;
        let start = PerformStart { run_id: run_id.clone(), schedule_id: schedule.id, epoch_ns: epoch.0 };
        self.bus.put_reliable(&self.bus.keys().perform_start(), &start)?;
        self.recorder.trial();
        self.recorder.log(Level::Info, format!("{label}: run {run_id}"));
        Ok((epoch, run_id))
    }

    /// Watches a started trial to the end of its window, or until an arm goes or falls silent
    /// or the operator interrupts (the arms are then told to abort and awaited as they
    /// retract): what it took in, and why it stopped early if it did.
    fn watch(&self, schedule: &Schedule, epoch: Epoch, run_id: &str, label: &str) -> Watched {
        let (bus, listeners) = (&self.bus, &self.listeners);
        let (from, end) = run::scoring::trial_window(schedule, epoch);
        let head = self.current.lock().expect("schedule").clone().filter(|h| h.id == schedule.id);
        let head = head.unwrap_or_else(|| schedule.clone());
        let windows = if head.streamed.is_some() { &self.windows[..] } else { &[] };
        let mut feed = Feed::new(&head, windows, run_id, &ACKERS, self.rig.waits.window_ack_s);
        let mut put =
            |w: &ScheduleWindow| bus.put_reliable(&bus.keys().schedule_window(), w).map_err(|e| e.to_string());
        let mut arm_events: Vec<ArmEvent> = Vec::new();
        let mut truth: Vec<TruthExcitation> = Vec::new();
        let mut tactile = listeners.trace.lock().expect("trace");
        let mut last_event = 0;
        // Each arm is watched from its first state until it reports the end of its trajectory.
        let (mut watched, mut finished) = ([false; 2], [false; 2]);
        let mut silence: [Silence; 2] =
            std::array::from_fn(|_| Silence::new(ARM_SILENCE, Span::from(WATCH_PERIOD) * 2, MonotonicClock.now()));
        let mut aborted = None;
        while MonotonicClock.now() < end {
            // Waiting on liveliness paces the loop and wakes it the moment a node goes.
            let gone = self.watch.recv_timeout(WATCH_PERIOD).and_then(|e| match e {
                AliveEvent::Gone(node) if Node::STACK.contains(&node) => Some(node),
                _ => None,
            });
            let now = MonotonicClock.now();
            let silent = [Side::Left, Side::Right].into_iter().find_map(|side| {
                let i = usize::from(side == Side::Right);
                let last = Stamp(listeners.heard_from[i].load(Ordering::Relaxed));
                watched[i] |= last >= epoch.at(-self.rig.timing.preroll_s);
                silence[i].check(now, last).filter(|_| watched[i] && !finished[i]).map(|_| {
                    let silent_ms = (now - last).millis() as i64;
                    (
                        format!("{} fell silent mid-phrase (no state for {silent_ms} ms)", Node::arm(side)),
                        Some(Node::arm(side)),
                    )
                })
            });
            let fed = feed.pump(epoch.since(now), &mut put, self.acks.drain());
            // An arm that stops on its own (its controller faulted, its connection lost) stops
            // the run; its controller has stopped it, so it is not waited on to retract.
            let mut stopped = None;
            for e in listeners.arm_events.drain() {
                finished[usize::from(e.side == Side::Right)] |= matches!(e.kind, ArmEventKind::Finished);
                if let ArmEventKind::SafetyStop { reason } = &e.kind
                    && stopped.is_none()
                {
                    stopped = Some((reason.clone(), Some(Node::arm(e.side))));
                }
                arm_events.push(e);
            }
            let reason = if self.cancel.load(Ordering::Relaxed) {
                Some(("operator interrupt".to_owned(), None))
            } else {
                gone.map(|n| (format!("{n} went away mid-phrase"), Some(n)))
                    .or(stopped)
                    .or(silent)
                    .or(fed.err().map(|r| (r, None)))
            };
            if let Some((reason, gone)) = reason {
                let abort = PerformAbort { run_id: run_id.to_owned(), reason: reason.clone() };
                if let Err(e) = bus.put_reliable(&bus.keys().perform_abort(), &abort) {
                    tracing::warn!(error = %e, "the abort could not be put; the arms stop on their own watchdogs");
                }
                self.recorder.log(Level::Error, format!("aborted: {reason}"));
                eprintln!();
                arm_events.extend(settle(listeners, gone));
                aborted = Some((reason, gone));
                break;
            }
            truth.extend(listeners.truth.drain());
            tactile.extend(listeners.tactile.drain());
            let t = epoch.since(MonotonicClock.now());
            progress(label, schedule, listeners.right.lock().expect("state").as_ref(), &arm_events, t, &mut last_event);
        }
        if aborted.is_none() {
            eprintln!();
            arm_events.extend(listeners.arm_events.drain());
        }
        truth.extend(listeners.truth.drain());
        tactile.extend(listeners.tactile.drain());
        let tactile = tactile.read().unwrap_or_else(|e| {
            tracing::warn!(error = %e, "the tactile trace could not be read back from its spool");
            Vec::new()
        });
        let heard = std::mem::take(&mut *listeners.audio.lock().expect("audio"));
        Watched { captured: Captured { epoch, from, end, heard, arm_events }, truth, tactile, aborted }
    }

    /// Stops the local stack and closes the recording; returns how many messages it holds.
    pub fn finish(mut self) -> anyhow::Result<u64> {
        drop(self.stack.take());
        let recorded = self.recorder.finish()?;
        eprintln!("session.mcap: {recorded} messages");
        Ok(recorded)
    }
}

/// After an abort: the arms' events until every arm still up has retracted (or `SETTLE`).
fn settle(listeners: &Listeners, gone: Option<Node>) -> Vec<ArmEvent> {
    let deadline = Instant::now() + SETTLE;
    let mut waiting: Vec<Side> =
        [Side::Left, Side::Right].into_iter().filter(|s| Some(Node::arm(*s)) != gone).collect();
    let mut events = Vec::new();
    while !waiting.is_empty() && Instant::now() < deadline {
        if let Some(e) = listeners.arm_events.recv_timeout(Duration::from_millis(50)) {
            if matches!(e.kind, ArmEventKind::Retracted { .. }) {
                waiting.retain(|s| *s != e.side);
            }
            events.push(e);
        }
    }
    events
}

/// How long an abort waits for the arms to report that they have retracted.
const SETTLE: Duration = Duration::from_secs(5);
