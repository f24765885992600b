//! The twin on the bus in real time: commands in, the `broadcast` of every step out on the
//! performance clock, and camera frames served to whoever asks.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use guqin_core::clock::{Clock, Epoch, Span, Stamp};
use guqin_core::instrument::StringId;
use guqin_core::protocol::{ArmCommand, HandCommand, Side, TruthExcitation};
use guqin_core::rig::{Rig, RigError};
use guqin_core::robot::JointVector;
use transport::{Bus, BusError, ClockClient};

use crate::broadcast::{Arrival, Broadcast};
use crate::controllers::TwinArm;
use crate::controllers::elfin::ElfinController;
use crate::controllers::ur::{Generation, UrController};
use crate::realism::Realism;
use crate::servo::ServoParams;
use crate::world::{World, WorldConfig};

/// Behind the clock (its host stalled), the twin pauses this long per 1 ms step as it catches
/// up, at most ten times real time: the nodes stalled with it then resend their streams before
/// the world has run past them (`world::arrival`). A step takes about 5 us. Through a
/// loudspeaker, its primed queue plays on while the twin catches up (`speaker`).
const CATCH_UP_PAUSE: Duration = Duration::from_micros(100);

/// How the twin departs from the rig file, and where its sound goes.
#[derive(clap::Args, Debug, Clone)]
pub struct TwinArgs {
    /// Seed of every perturbation and noise source.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// How hard the twin is: `ideal`, or `lab` with a rig's imperfections (controller steps,
    /// network jitter, the pluck's release spread, sensor drift, a room).
    #[arg(long, value_enum, default_value_t = Realism::default())]
    pub realism: Realism,
    /// Controller transport latency, ms.
    #[arg(long, default_value_t = 3.0)]
    pub latency_ms: f64,
    /// Servo lag time constant, ms.
    #[arg(long, default_value_t = 20.0)]
    pub lag_ms: f64,
    /// Per-string tuning drift bound, cents.
    #[arg(long, default_value_t = 25.0)]
    pub drift_cents: f64,
    /// Instrument placement error bound in the table plane, mm.
    #[arg(long, default_value_t = 20.0)]
    pub pose_mm: f64,
    /// Instrument yaw error bound, degrees.
    #[arg(long, default_value_t = 3.0)]
    pub pose_deg: f64,
    /// String height error bound, mm.
    #[arg(long, default_value_t = 1.5)]
    pub height_mm: f64,
    /// Registration error bound of each arm's base, per axis, mm (what hand-eye calibration
    /// leaves and listening has to take out).
    #[arg(long, default_value_t = 2.0)]
    pub registration_mm: f64,
    /// Put the instrument in a room with this reverberation time, s (default: none).
    #[arg(long)]
    pub room_t60: Option<f64>,
    /// Share of reverberant sound at the microphone, with --room-t60.
    #[arg(long, default_value_t = 0.3)]
    pub room_wet: f64,
    /// The camera does not see this string (as if a hand or a cloth covered it); repeatable.
    #[arg(long, value_name = "STRING", value_parser = clap::value_parser!(u8).range(1..=7))]
    pub hide_string: Vec<u8>,
    /// Serve the left arm as a UR controller on this address (RTDE on 30004, or the port given
    /// as ADDR:PORT; the dashboard on 29999 and the primary interface on 30001 of the same
    /// address): its executor then drives it with `--robot ur://ADDR`.
    #[arg(long, value_name = "ADDR")]
    pub serve_ur: Option<String>,
    /// Which UR controller the twin plays.
    #[arg(long, value_enum, default_value_t = Generation::Cb3)]
    pub controller: Generation,
    /// Serve the right arm as an Elfin controller on this address (port 10003, or ADDR:PORT).
    #[arg(long, value_name = "ADDR")]
    pub serve_elfin: Option<String>,
    /// The twin's UR controller stops sending RTDE data this many seconds after its program
    /// starts (a controller whose stream stopped; a run started by `guqin perform` takes it
    /// from the environment).
    #[arg(long, value_name = "SECONDS", env = "GUQIN_TWIN_UR_STREAM_STOPS_AFTER")]
    pub ur_stream_stops_after: Option<f64>,
    /// The twin's UR's speed slider, 0-1, as on its teach pendant (an RTDE client may set it
    /// too); below 1 the arm follows its commands slower and the executor refuses to play.
    #[arg(long, value_name = "FRACTION", default_value_t = 1.0, env = "GUQIN_TWIN_UR_SPEED_SLIDER")]
    pub ur_speed_slider: f64,
    /// Play the instrument's sound on the default audio output instead of publishing it on
    /// audio/pcm (the audio node then listens through a real input: `--source mic`).
    #[arg(long)]
    pub speaker: bool,
}

impl TwinArgs {
    pub fn config(&self) -> WorldConfig {
        WorldConfig {
            seed: self.seed,
            servo: ServoParams { latency_s: self.latency_ms / 1e3, tau_s: self.lag_ms / 1e3, ..ServoParams::default() },
            drift_cents: self.drift_cents,
            pose_mm: self.pose_mm,
            pose_deg: self.pose_deg,
            height_mm: self.height_mm,
            registration_mm: self.registration_mm,
            room: self.room_t60.map(|t| (t, self.room_wet)),
            realism: self.realism,
            ..WorldConfig::default()
        }
    }

    /// The camera of this twin: its lighting and noise from the seed, the strings it is told not
    /// to see hidden.
    pub fn imaging(&self) -> crate::camera::Imaging {
        let mut imaging = crate::camera::Imaging::new(self.seed, self.realism);
        imaging.hidden = self.hide_string.iter().filter_map(|n| StringId::new(*n).ok()).collect();
        imaging
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TwinError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error("the loudspeaker: {0:#}")]
    Speaker(anyhow::Error),
    #[error("the camera thread panicked")]
    Camera,
    #[error("{0}")]
    Controller(String),
}

/// `ADDR` or `ADDR:PORT`.
fn address(spec: &str, port: u16) -> Result<std::net::SocketAddr, TwinError> {
    let bad = || TwinError::Controller(format!("{spec:?} is not an address (ADDR or ADDR:PORT)"));
    match spec.parse::<std::net::SocketAddr>() {
        Ok(a) => Ok(a),
        Err(_) => Ok(std::net::SocketAddr::new(spec.parse().map_err(|_| bad())?, port)),
    }
}

/// One of the twin's arms as its controller on the network has it: the true joints, and
/// setpoints into the world at the step they arrive in.
struct BusArm {
    world: Arc<Mutex<World>>,
    inbox: Arc<Mutex<Vec<(Stamp, Arrival)>>>,
    clock: guqin_core::clock::PerformanceClock,
    side: Side,
}

impl TwinArm for BusArm {
    fn truth(&self) -> (JointVector, JointVector) {
        self.world.lock().unwrap_or_else(|e| e.into_inner()).truth(self.side)
    }
    fn command(&self, q: JointVector) {
        let now = self.clock.now();
        let joints = Arrival::Joints { side: self.side, t_ns: now, q };
        self.inbox.lock().unwrap_or_else(|e| e.into_inner()).push((now, joints));
    }
    fn halt(&self) {
        self.world.lock().unwrap_or_else(|e| e.into_inner()).halt(self.side)
    }
}

/// Runs the twin until `stop`, on the performance clock as soon as it answers.
pub fn serve(bus: Arc<Bus>, rig: &Rig, args: &TwinArgs, stop: Arc<AtomicBool>) -> Result<(), TwinError> {
    let world = Arc::new(Mutex::new(World::new(rig, &args.config())?));
    let keys = bus.keys().clone();
    let sync = ClockClient::spawn(bus.clone(), Duration::from_millis(250));
    let clock = sync.clock();

    // Commands arrive on Zenoh threads; they enter the physics at the next step with their
    // arrival time.
    let inbox: Arc<Mutex<Vec<(Stamp, Arrival)>>> = Arc::default();
    let mut subs = Vec::new();
    for side in [Side::Left, Side::Right] {
        let (arms, hands, clock) = (inbox.clone(), inbox.clone(), clock.clone());
        let clock2 = clock.clone();
        subs.push(bus.on::<ArmCommand, _>(&keys.sim_arm_cmd(side), move |c, _| {
            arms.lock().unwrap_or_else(|e| e.into_inner()).push((clock.now(), Arrival::Arm(c)));
        })?);
        subs.push(bus.on::<HandCommand, _>(&keys.sim_hand_cmd(side), move |h, _| {
            hands.lock().unwrap_or_else(|e| e.into_inner()).push((clock2.now(), Arrival::Hand(h)));
        })?);
    }
    let arm = |side| -> Arc<dyn TwinArm> {
        Arc::new(BusArm { world: world.clone(), inbox: inbox.clone(), clock: clock.clone(), side })
    };
    let ur = match &args.serve_ur {
        Some(spec) => {
            let at = address(spec, ur_driver::rtde::PORT)?;
            let limits = rig.arm_model(Side::Left)?.limits;
            let c = UrController::serve(at.ip(), at.port(), args.controller, arm(Side::Left), limits, stop.clone())
                .map_err(|e| TwinError::Controller(e.to_string()))?;
            c.set_speed_slider(args.ur_speed_slider);
            println!("twin UR controller: rtde {} ({:?})", c.rtde, args.controller);
            Some(Arc::new(c))
        }
        None => None,
    };
    if let (Some(c), Some(after)) = (&ur, args.ur_stream_stops_after) {
        let (c, stop) = (c.clone(), stop.clone());
        std::thread::spawn(move || {
            while !c.playing() && !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(5));
            }
            std::thread::sleep(Duration::from_secs_f64(after));
            c.halt_stream();
        });
    }
    let elfin = match &args.serve_elfin {
        Some(spec) => {
            let at = address(spec, elfin_driver::protocol::PORT)?;
            let model = rig.arm_model(Side::Right)?;
            let c = ElfinController::serve(at.ip(), at.port(), arm(Side::Right), model, stop.clone())
                .map_err(|e| TwinError::Controller(e.to_string()))?;
            println!("twin Elfin controller: {}", c.addr);
            Some(c)
        }
        None => None,
    };

    // The controllers serve at once (their executors connect as they start); the world waits
    // for the performance clock.
    if !sync.wait_synced(Duration::from_secs(10)) {
        tracing::warn!("no performance clock yet; running on the local clock until it answers");
    }
    let camera = {
        let (bus, world, stop, clock) = (bus.clone(), world.clone(), stop.clone(), clock.clone());
        let (cam, model) = (rig.camera, rig.guqin.model.clone());
        let mut imaging = args.imaging();
        std::thread::spawn(move || -> Result<(), BusError> {
            let served = bus.serve(&bus.keys().vision_frame())?;
            while !stop.load(Ordering::Relaxed) {
                if let Some(q) = served.recv_timeout(Duration::from_millis(100)) {
                    let geometry = world.lock().unwrap_or_else(|e| e.into_inner()).geometry().clone();
                    match crate::camera::render(&cam, &model, &geometry, &mut imaging, clock.now()) {
                        Ok(frame) => q.reply_binary(&frame)?,
                        Err(e) => q.reply_err(&e.to_string())?,
                    }
                }
            }
            Ok(())
        })
    };

    let mut speaker = args.speaker.then(crate::speaker::Speaker::open).transpose().map_err(TwinError::Speaker)?;
    let tuning = world.lock().unwrap_or_else(|e| e.into_inner()).tuning_hz();
    tracing::info!(seed = args.seed, ?tuning, "twin running");
    let mut broadcast = Broadcast::new(Epoch(clock.now()), speaker.is_none());
    while !stop.load(Ordering::Relaxed) {
        let wait = broadcast.due() - clock.now();
        std::thread::sleep(if wait > Span::ZERO { wait.to_std() } else { CATCH_UP_PAUSE });
        let commands = std::mem::take(&mut *inbox.lock().unwrap_or_else(|e| e.into_inner()));
        let out = broadcast.step(&mut world.lock().unwrap_or_else(|e| e.into_inner()), commands);
        if let Some(s) = &mut speaker {
            s.play(&out.sound);
        }
        for e in &out.excitations {
            bus.put::<TruthExcitation>(&keys.sim_truth_excitation(), e)?;
        }
        for m in &out.measurements {
            bus.put(&keys.sim_arm_meas(m.side), m)?;
        }
        if let Some(frame) = &out.pcm {
            bus.put_binary(&keys.audio_pcm(), frame)?;
        }
        if let Some(g) = &out.geometry {
            bus.put(&keys.sim_truth_geometry(), g)?;
        }
    }
    camera.join().map_err(|_| TwinError::Camera)??;
    if let Some(c) = ur.and_then(|c| Arc::try_unwrap(c).ok()) {
        c.join();
    }
    if let Some(c) = elfin {
        c.join();
    }
    tracing::info!("twin stopped");
    Ok(())
}
