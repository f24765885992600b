//! The twin's left arm as a UR controller: RTDE on 30004 (every output ur_rtde's default receive
//! recipe asks for, at 125 Hz as a CB3 or 500 Hz as an e-Series), the dashboard on 29999, and
//! the primary interface on 30001 that runs this project's program: it connects back to the
//! PC's reverse interface and servos every message, and stops the arm (stopj) when none comes
//! within the read timeout. A command past a joint's speed limit is a protective stop. The speed
//! slider (`speed_scaling`; set here or by an RTDE client's `speed_slider_fraction`) slows the
//! servo: each setpoint is followed only that share of the way per step, as a UR does.

use std::collections::HashSet;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use guqin_core::robot::{ARM_DOF, JointLimit, JointVector};
use ur_driver::client::{
    ROBOT_MODE_RUNNING, RUNTIME_PLAYING, SAFETY_MODE_NORMAL, SAFETY_MODE_PROTECTIVE_STOP, robot_mode_name,
    safety_mode_name,
};
use ur_driver::reverse::Message;
use ur_driver::rtde::{self, Reply, Request, Value, VarType, Version};
use ur_driver::script::{PRIMARY_PORT, Program};
use ur_driver::{dashboard, reverse};

use super::{SpeedGuard, TwinArm, Uptime, lock};

/// Which controller the twin plays: its step, RTDE rate and software version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Generation {
    /// CB3, software 3.15: 8 ms step, RTDE at 125 Hz.
    Cb3,
    /// e-Series, software 5.11: 2 ms step, RTDE at 500 Hz.
    ESeries,
}

impl Generation {
    pub fn version(self) -> Version {
        match self {
            Generation::Cb3 => Version { major: 3, minor: 15, bugfix: 8, build: 106339 },
            Generation::ESeries => Version { major: 5, minor: 11, bugfix: 13, build: 1125 },
        }
    }
    pub fn step_s(self) -> f64 {
        match self {
            Generation::Cb3 => 0.008,
            Generation::ESeries => 0.002,
        }
    }
}

const POWER_OFF: i32 = 3;
const IDLE: i32 = 5;
const RUNTIME_STOPPED: u32 = 1;
/// A joint in running mode (URCL `JointMode`).
const JOINT_RUNNING: i32 = 253;
const POLL: Duration = Duration::from_millis(10);
/// A client that takes no data for this long is dropped, as the controller drops it.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);

struct Status {
    robot_mode: i32,
    safety_mode: i32,
    runtime_state: u32,
    /// The last program received, to `play` again from the dashboard.
    loaded: Option<Program>,
}

struct Shared {
    arm: Arc<dyn TwinArm>,
    generation: Generation,
    limits: [JointLimit; ARM_DOF],
    boot: Uptime,
    status: Mutex<Status>,
    /// Inputs written by an RTDE client, one owner each.
    inputs: Mutex<HashSet<String>>,
    /// Bumped to end the running program (a new one, `stop`, power off).
    program: AtomicU64,
    stop: Arc<AtomicBool>,
    /// No more RTDE data from now on (a controller whose stream stopped).
    stream_halted: AtomicBool,
    /// The speed slider, 0-1.
    slider: Mutex<f64>,
}

/// The controller's servers, until `stop`.
pub struct UrController {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
    pub rtde: SocketAddr,
}

impl UrController {
    /// Serves on `host` (RTDE on `rtde_port`, the dashboard and the primary interface on their
    /// own ports); the arm starts RUNNING and NORMAL.
    pub fn serve(
        host: IpAddr,
        rtde_port: u16,
        generation: Generation,
        arm: Arc<dyn TwinArm>,
        limits: [JointLimit; ARM_DOF],
        stop: Arc<AtomicBool>,
    ) -> std::io::Result<UrController> {
        let shared = Arc::new(Shared {
            arm,
            generation,
            limits,
            boot: Uptime(Instant::now()),
            status: Mutex::new(Status {
                robot_mode: ROBOT_MODE_RUNNING,
                safety_mode: SAFETY_MODE_NORMAL,
                runtime_state: RUNTIME_STOPPED,
                loaded: None,
            }),
            inputs: Mutex::default(),
            program: AtomicU64::new(0),
            stop,
            stream_halted: AtomicBool::new(false),
            slider: Mutex::new(1.0),
        });
        let bind = |port: u16| -> std::io::Result<TcpListener> {
            let l = TcpListener::bind((host, port))
                .map_err(|e| std::io::Error::new(e.kind(), format!("UR controller on {host}:{port}: {e}")))?;
            l.set_nonblocking(true)?;
            Ok(l)
        };
        let (rtde_l, dash_l, primary_l) = (bind(rtde_port)?, bind(dashboard::PORT)?, bind(PRIMARY_PORT)?);
        let rtde = rtde_l.local_addr()?;
        let threads = vec![
            accept_loop(rtde_l, shared.clone(), rtde_session),
            accept_loop(dash_l, shared.clone(), dashboard_session),
            accept_loop(primary_l, shared.clone(), primary_session),
        ];
        tracing::info!(%rtde, version = %generation.version(), "twin's UR controller serving");
        Ok(UrController { shared, threads, rtde })
    }

    /// From now on the controller sends no more RTDE data (its connections stay open).
    pub fn halt_stream(&self) {
        tracing::warn!("the twin's UR controller stops its RTDE stream");
        self.shared.stream_halted.store(true, Ordering::Relaxed);
    }

    /// Sets the speed slider (a share of full speed, as on the teach pendant).
    pub fn set_speed_slider(&self, fraction: f64) {
        *lock(&self.shared.slider) = fraction.clamp(0.0, 1.0);
    }

    /// Whether this project's program runs.
    pub fn playing(&self) -> bool {
        lock(&self.shared.status).runtime_state == RUNTIME_PLAYING
    }

    pub fn join(self) {
        for t in self.threads {
            let _ = t.join();
        }
    }
}

/// Accepts on `l` until stop, each connection on its own thread.
fn accept_loop(l: TcpListener, shared: Arc<Shared>, session: fn(TcpStream, Arc<Shared>)) -> JoinHandle<()> {
    std::thread::spawn(move || {
        let mut sessions = Vec::new();
        while !shared.stop.load(Ordering::Relaxed) {
            match l.accept() {
                Ok((s, _)) => {
                    let shared = shared.clone();
                    if s.set_nonblocking(false).is_ok() {
                        sessions.push(std::thread::spawn(move || session(s, shared)));
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(POLL),
                Err(e) => tracing::warn!(error = %e, "UR controller: accept failed"),
            }
            sessions.retain(|h: &JoinHandle<()>| !h.is_finished());
        }
        for h in sessions {
            let _ = h.join();
        }
    })
}

/// One output setup: names, their types, the rate.
struct Recipe {
    id: u8,
    names: Vec<String>,
    types: Vec<VarType>,
    period: Duration,
}

/// What one RTDE client gets: the handshake, then data at its rate.
fn rtde_session(stream: TcpStream, shared: Arc<Shared>) {
    let peer = stream.peer_addr().ok();
    if stream.set_write_timeout(Some(WRITE_TIMEOUT)).and_then(|()| stream.set_nodelay(true)).is_err() {
        return;
    }
    let Ok(mut reading) = stream.try_clone() else { return };
    let (tx, rx) = mpsc::channel::<Result<Request, String>>();
    // Reads on its own so that a slow client's requests never hold the stream; ends with the
    // connection.
    std::thread::spawn(move || {
        loop {
            let r = rtde::read_package(&mut reading)
                .and_then(|(kind, payload)| Request::decode(kind, &payload))
                .map_err(|e| e.to_string());
            let end = r.is_err();
            if tx.send(r).is_err() || end {
                return;
            }
        }
    });
    let mut session = RtdeSession {
        stream,
        shared: shared.clone(),
        recipe: None,
        inputs: Vec::new(),
        input_recipes: Vec::new(),
        recipes: 0,
        last: None,
    };
    let mut streaming = false;
    let mut due = Instant::now();
    while !shared.stop.load(Ordering::Relaxed) {
        let wait = if streaming { due.saturating_duration_since(Instant::now()) } else { POLL * 10 };
        let sent = match rx.recv_timeout(wait) {
            Ok(Ok(req)) => session.answer(req, &mut streaming),
            Ok(Err(e)) => {
                tracing::debug!(?peer, error = %e, "RTDE client left or sent garbage; connection closed");
                break;
            }
            Err(RecvTimeoutError::Timeout) => Ok(()),
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let sent = sent.and_then(|()| {
            let now = Instant::now();
            let Some(period) = session.recipe.as_ref().map(|r| r.period).filter(|_| streaming && now >= due) else {
                return Ok(());
            };
            // Behind by more than a package: skip to the newest, as the controller does.
            due = if now > due + period { now + period } else { due + period };
            if shared.stream_halted.load(Ordering::Relaxed) { Ok(()) } else { session.data() }
        });
        if let Err(e) = sent {
            tracing::info!(?peer, error = %e, "RTDE client dropped (not reading)");
            break;
        }
    }
    let mut held = lock(&shared.inputs);
    for name in &session.inputs {
        held.remove(name);
    }
}

struct RtdeSession {
    stream: TcpStream,
    shared: Arc<Shared>,
    recipe: Option<Recipe>,
    /// The inputs this client owns.
    inputs: Vec<String>,
    /// Its input recipes by id, to read its data packages by.
    input_recipes: Vec<(u8, Vec<(String, VarType)>)>,
    /// Recipes set up so far, outputs and inputs: each takes the next id from 1, as on the
    /// controller (ur_rtde counts on it).
    recipes: u8,
    /// The joints at the last package, for their speeds.
    last: Option<(f64, JointVector)>,
}

impl RtdeSession {
    fn next_recipe(&mut self) -> u8 {
        self.recipes = self.recipes.saturating_add(1);
        self.recipes
    }

    fn reply(&mut self, r: &Reply) -> std::io::Result<()> {
        rtde::send_reply(&mut self.stream, r)
    }

    fn answer(&mut self, req: Request, streaming: &mut bool) -> std::io::Result<()> {
        let version = self.shared.generation.version();
        match req {
            Request::ProtocolVersion(v) => {
                self.reply(&Reply::ProtocolVersion { accepted: v == rtde::PROTOCOL_VERSION })
            }
            Request::ControllerVersion => self.reply(&Reply::ControllerVersion(version)),
            Request::SetupOutputs { frequency, names } => {
                let found: Vec<Option<VarType>> = names.iter().map(|n| rtde::output_type(n, version)).collect();
                let types = found.iter().map(|t| t.map_or(rtde::NOT_FOUND, VarType::name).to_owned()).collect();
                let max = 1.0 / self.shared.generation.step_s();
                let hz = if frequency > 0.0 { frequency.min(max) } else { max };
                self.recipe = found.iter().all(Option::is_some).then(|| Recipe {
                    id: self.next_recipe(),
                    names: names.clone(),
                    types: found.into_iter().flatten().collect(),
                    period: Duration::from_secs_f64(1.0 / hz),
                });
                self.reply(&Reply::OutputsSetup { recipe: self.recipe.as_ref().map_or(0, |r| r.id), types })
            }
            Request::SetupInputs { names } => {
                let shared = self.shared.clone();
                let mut held = lock(&shared.inputs);
                let types: Vec<String> = names
                    .iter()
                    .map(|n| match input_type(n) {
                        None => rtde::NOT_FOUND.to_owned(),
                        Some(_) if held.contains(n) && !self.inputs.contains(n) => rtde::IN_USE.to_owned(),
                        Some(t) => t.name().to_owned(),
                    })
                    .collect();
                let accepted = types.iter().all(|t| t != rtde::NOT_FOUND && t != rtde::IN_USE);
                let recipe = if accepted {
                    let id = self.next_recipe();
                    let fields = names.iter().filter_map(|n| Some((n.clone(), input_type(n)?))).collect();
                    self.input_recipes.push((id, fields));
                    for n in names {
                        held.insert(n.clone());
                        self.inputs.push(n);
                    }
                    id
                } else {
                    0
                };
                drop(held);
                self.reply(&Reply::InputsSetup { recipe, types })
            }
            Request::Start => {
                *streaming = self.recipe.is_some();
                self.reply(&Reply::Started { accepted: *streaming })
            }
            Request::Pause => {
                *streaming = false;
                self.reply(&Reply::Paused { accepted: true })
            }
            // Of the inputs only the speed slider acts: the twin's arm is commanded by its
            // program. A package that does not fit the recipe is dropped, as the controller does.
            Request::Data { recipe, fields } => {
                if let Some((_, recipe)) = self.input_recipes.iter().find(|(id, _)| *id == recipe) {
                    let types: Vec<VarType> = recipe.iter().map(|(_, t)| *t).collect();
                    if let Ok(values) = rtde::decode_fields(&types, &fields) {
                        let named = |name: &str| recipe.iter().position(|(n, _)| n == name).map(|i| values[i].clone());
                        if let (Some(Value::Uint32(1)), Some(Value::Double(f))) =
                            (named("speed_slider_mask"), named("speed_slider_fraction"))
                        {
                            *lock(&self.shared.slider) = f.clamp(0.0, 1.0);
                        }
                    }
                }
                Ok(())
            }
            Request::Text(t) => {
                tracing::info!(source = %t.source, "RTDE client says: {}", t.message);
                Ok(())
            }
        }
    }

    fn data(&mut self) -> std::io::Result<()> {
        let Some(recipe) = &self.recipe else { return Ok(()) };
        let t = self.shared.boot.s();
        let (q, target) = self.shared.arm.truth();
        let qd: JointVector = match self.last {
            Some((t0, q0)) if t > t0 => std::array::from_fn(|j| (q[j] - q0[j]) / (t - t0)),
            _ => [0.0; ARM_DOF],
        };
        self.last = Some((t, q));
        let slider = *lock(&self.shared.slider);
        let (robot_mode, safety_mode, runtime_state) = {
            let s = lock(&self.shared.status);
            (s.robot_mode, s.safety_mode, s.runtime_state)
        };
        let values: Vec<Value> = recipe
            .names
            .iter()
            .zip(&recipe.types)
            .map(|(name, ty)| match name.as_str() {
                "timestamp" => Value::Double(t),
                "actual_q" => Value::Vector6d(q),
                "target_q" => Value::Vector6d(target),
                "actual_qd" | "target_qd" => Value::Vector6d(qd),
                "robot_mode" => Value::Int32(robot_mode),
                "safety_mode" => Value::Int32(safety_mode),
                "runtime_state" => Value::Uint32(runtime_state),
                "speed_scaling" => Value::Double(slider),
                // The controller's own slowdown near a safety limit: not modelled.
                "target_speed_fraction" => Value::Double(1.0),
                "joint_mode" => Value::Vector6Int32([JOINT_RUNNING; 6]),
                "actual_main_voltage" | "actual_robot_voltage" => Value::Double(48.0),
                "joint_temperatures" => Value::Vector6d([30.0; 6]),
                "actual_execution_time" => Value::Double(0.3),
                _ => Value::zero(*ty),
            })
            .collect();
        let recipe = recipe.id;
        self.reply(&Reply::Data { recipe, fields: rtde::encode_fields(&values) })
    }
}

/// The inputs a client may set up (registers, the speed slider and the I/O ur_rtde's
/// RTDEIOInterface asks for).
fn input_type(name: &str) -> Option<VarType> {
    let index = |p: &str| name.strip_prefix(p).and_then(|n| n.parse::<u32>().ok()).filter(|n| *n < 48);
    const OUTPUTS_U8: [&str; 8] = [
        "standard_digital_output_mask",
        "standard_digital_output",
        "configurable_digital_output_mask",
        "configurable_digital_output",
        "tool_digital_output_mask",
        "tool_digital_output",
        "standard_analog_output_mask",
        "standard_analog_output_type",
    ];
    if OUTPUTS_U8.contains(&name) {
        Some(VarType::Uint8)
    } else if name == "standard_analog_output_0" || name == "standard_analog_output_1" {
        Some(VarType::Double)
    } else if index("input_int_register_").is_some() {
        Some(VarType::Int32)
    } else if index("input_double_register_").is_some() {
        Some(VarType::Double)
    } else if index("input_bit_register_").is_some() || name == "speed_slider_mask" {
        Some(if name == "speed_slider_mask" { VarType::Uint32 } else { VarType::Bool })
    } else if name == "speed_slider_fraction" {
        Some(VarType::Double)
    } else {
        None
    }
}

/// The dashboard: one line in, one line out.
fn dashboard_session(stream: TcpStream, shared: Arc<Shared>) {
    let Ok(mut out) = stream.try_clone() else { return };
    if stream.set_read_timeout(Some(POLL * 10)).is_err() || writeln!(out, "{}", dashboard::WELCOME).is_err() {
        return;
    }
    let mut lines = BufReader::new(stream);
    let mut line = String::new();
    while !shared.stop.load(Ordering::Relaxed) {
        match lines.read_line(&mut line) {
            Ok(0) => return,
            Ok(_) if line.ends_with('\n') => {}
            Ok(_) => continue,
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => continue,
            Err(_) => return,
        }
        let command = line.trim().to_owned();
        line.clear();
        let answer = dashboard_answer(&shared, &command);
        if writeln!(out, "{answer}").is_err() || command == "quit" {
            return;
        }
    }
}

fn dashboard_answer(shared: &Arc<Shared>, command: &str) -> String {
    let mut s = lock(&shared.status);
    match command {
        "robotmode" => format!("Robotmode: {}", robot_mode_name(s.robot_mode)),
        "safetymode" => format!("Safetymode: {}", safety_mode_name(s.safety_mode)),
        "safetystatus" => format!("Safetystatus: {}", safety_mode_name(s.safety_mode)),
        "power on" => {
            if s.robot_mode == POWER_OFF {
                s.robot_mode = IDLE;
            }
            "Powering on".into()
        }
        "power off" => {
            s.robot_mode = POWER_OFF;
            drop(s);
            end_program(shared);
            "Powering off".into()
        }
        "brake release" => {
            if s.robot_mode == IDLE {
                s.robot_mode = ROBOT_MODE_RUNNING;
            }
            "Brake releasing".into()
        }
        "unlock protective stop" => {
            if s.safety_mode == SAFETY_MODE_PROTECTIVE_STOP {
                s.safety_mode = SAFETY_MODE_NORMAL;
            }
            "Protective stop releasing".into()
        }
        "play" => match s.loaded.clone() {
            Some(p) if s.runtime_state != RUNTIME_PLAYING => {
                drop(s);
                start_program(shared, p);
                "Starting program".into()
            }
            _ => "Failed to execute: play".into(),
        },
        "stop" if s.runtime_state == RUNTIME_PLAYING => {
            drop(s);
            end_program(shared);
            "Stopped".into()
        }
        "stop" => "Failed to execute: stop".into(),
        "programState" => {
            let state = if s.runtime_state == RUNTIME_PLAYING { "PLAYING" } else { "STOPPED" };
            format!("{state} guqin_external_control")
        }
        "PolyscopeVersion" => format!("URSoftware {}", shared.generation.version()),
        "quit" => "Disconnected".into(),
        other => format!("could not understand: '{other}'"),
    }
}

/// The primary interface: a program sent to it runs, if it is this project's.
fn primary_session(mut stream: TcpStream, shared: Arc<Shared>) {
    let _ = stream.set_read_timeout(Some(Duration::from_millis(200)));
    let mut text = Vec::new();
    let mut chunk = [0u8; 4096];
    // The program ends with its call; the sender may keep the connection open.
    loop {
        match stream.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => text.extend(&chunk[..n]),
            Err(_) => break,
        }
        if text.len() > 1 << 20 || text.ends_with(b"guqin_external_control()\n") {
            break;
        }
    }
    let text = String::from_utf8_lossy(&text);
    match Program::recognise(&text) {
        Some(p) => start_program(&shared, p),
        None => tracing::warn!(bytes = text.len(), "UR controller: a program that is not this project's; not run"),
    }
}

/// Runs `p` on its own thread (ending the one that ran).
fn start_program(shared: &Arc<Shared>, p: Program) {
    let me = shared.program.fetch_add(1, Ordering::SeqCst) + 1;
    {
        let mut s = lock(&shared.status);
        s.loaded = Some(p.clone());
        if s.robot_mode != ROBOT_MODE_RUNNING || s.safety_mode != SAFETY_MODE_NORMAL {
            tracing::warn!(
                mode = robot_mode_name(s.robot_mode),
                safety = safety_mode_name(s.safety_mode),
                "program not started"
            );
            return;
        }
        s.runtime_state = RUNTIME_PLAYING;
    }
    let shared = shared.clone();
    std::thread::spawn(move || {
        let why = run_program(&shared, &p, me);
        tracing::info!("the twin's UR program ended: {why}");
        shared.arm.halt();
        let mut s = lock(&shared.status);
        if shared.program.load(Ordering::SeqCst) == me {
            s.runtime_state = RUNTIME_STOPPED;
        }
    });
}

fn end_program(shared: &Shared) {
    shared.program.fetch_add(1, Ordering::SeqCst);
    lock(&shared.status).runtime_state = RUNTIME_STOPPED;
    shared.arm.halt();
}

/// The program's loop; why it ended.
fn run_program(shared: &Shared, p: &Program, me: u64) -> String {
    let addr = match (p.host.parse::<IpAddr>(), p.port) {
        (Ok(ip), port) => SocketAddr::new(ip, port),
        (Err(_), _) => return format!("cannot open {}: not an address", p.host),
    };
    let mut socket = match TcpStream::connect_timeout(&addr, Duration::from_secs(1)) {
        Ok(s) => s,
        Err(e) => return format!("cannot reach the PC at {addr}: {e}"),
    };
    let _ = socket.set_nodelay(true);
    let step = shared.generation.step_s();
    let mut guard = SpeedGuard::new(shared.limits, shared.arm.truth().0);
    // The setpoint the servo is given: the program's, followed only the slider's share of the
    // way each step.
    let mut servo = shared.arm.truth().0;
    let mut timeout = Duration::from_secs_f64(p.first_timeout_s.max(0.001));
    loop {
        if shared.stop.load(Ordering::Relaxed) || shared.program.load(Ordering::SeqCst) != me {
            return "stopped".into();
        }
        if socket.set_read_timeout(Some(timeout)).is_err() {
            return "reverse socket unusable".into();
        }
        let m = match Message::read(&mut socket) {
            Ok(Ok(m)) => m,
            Ok(Err(e)) => return format!("a message it cannot take: {e}"),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                return format!(
                    "socket timed out waiting for command on the reverse socket ({} ms): stopj",
                    timeout.as_millis()
                );
            }
            Err(e) => return format!("reverse socket closed: {e}"),
        };
        timeout = Duration::from_millis(m.read_timeout_ms.clamp(1, reverse::MAX_READ_TIMEOUT_MS) as u64);
        match m.mode {
            reverse::ControlMode::Servoj => {
                let s = *lock(&shared.slider);
                servo = std::array::from_fn(|j| servo[j] + s * (m.q[j] - servo[j]));
                match guard.take(servo, step, p.lookahead_s) {
                    Ok(_) => shared.arm.command(servo),
                    Err(over) => {
                        lock(&shared.status).safety_mode = SAFETY_MODE_PROTECTIVE_STOP;
                        return format!("protective stop: {over}");
                    }
                }
            }
            reverse::ControlMode::Idle => {
                servo = shared.arm.truth().0;
                guard.restart(servo);
            }
            reverse::ControlMode::Stopped => return "stopped by the PC".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::Standalone;
    use guqin_core::protocol::Side;
    use guqin_core::rig::Rig;
    use ur_driver::{UrArm, UrConfig};

    fn controller(generation: Generation) -> (UrController, Arc<Standalone>, Arc<AtomicBool>, IpAddr) {
        let rig = Rig::default_rig().unwrap();
        let world = crate::world::World::new(&rig, &crate::world::WorldConfig::default()).unwrap();
        let arm = Arc::new(Standalone { world: Arc::new(Mutex::new(world)), side: Side::Left });
        let stop = Arc::new(AtomicBool::new(false));
        let host = crate::controllers::tests::loopback();
        let limits = rig.arm_model(Side::Left).unwrap().limits;
        let c = UrController::serve(host, rtde::PORT, generation, arm.clone(), limits, stop.clone()).unwrap();
        (c, arm, stop, host)
    }

    #[test]
    fn the_driver_reads_the_twin_at_its_rate_and_streams_a_motion_it_follows() {
        for generation in [Generation::Cb3, Generation::ESeries] {
            let (c, arm, stop, host) = controller(generation);
            let ur = UrArm::connect(&UrConfig::new(host, rtde::PORT)).unwrap();
            assert_eq!(ur.frequency, if generation == Generation::Cb3 { 125.0 } else { 500.0 });
            let home = arm.truth().0;
            let mut q = home;
            let started = Instant::now();
            while started.elapsed() < Duration::from_millis(400) {
                q[0] = home[0] + 0.5 * started.elapsed().as_secs_f64();
                ur.set_target(q);
                std::thread::sleep(Duration::from_millis(2));
            }
            let mut w = lock(&arm.world);
            for _ in 0..200 {
                w.step();
            }
            drop(w);
            let moved = arm.truth().0[0] - home[0];
            assert!(moved > 0.15, "{generation:?}: joint 1 moved {moved} rad");
            assert!(ur.fault().is_none(), "{:?}", ur.fault());
            assert!(c.playing());
            drop(ur);
            stop.store(true, Ordering::Relaxed);
            c.join();
        }
    }

    #[test]
    fn commands_that_stop_are_a_stopj_and_a_fast_one_is_a_protective_stop() {
        let (c, arm, stop, host) = controller(Generation::Cb3);
        let ur = UrArm::connect(&UrConfig::new(host, rtde::PORT)).unwrap();
        let mut q = arm.truth().0;
        q[1] += 0.5; // in one step: 62 rad/s
        ur.set_target(q);
        let until = Instant::now() + Duration::from_secs(2);
        while ur.fault().is_none() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let fault = ur.fault().expect("a protective stop");
        assert!(fault.contains("PROTECTIVE_STOP"), "{fault}");
        assert!(!c.playing());
        drop(ur);
        stop.store(true, Ordering::Relaxed);
        c.join();
    }

    /// The speed slider as an RTDE client sets it: an input recipe of the mask and the fraction,
    /// then one data package.
    fn set_slider_over_rtde(host: IpAddr, fraction: f64) {
        let mut s = TcpStream::connect((host, rtde::PORT)).unwrap();
        let names = vec!["speed_slider_mask".to_owned(), "speed_slider_fraction".to_owned()];
        rtde::send_request(&mut s, &Request::SetupInputs { names }).unwrap();
        let (kind, payload) = rtde::read_package(&mut s).unwrap();
        let Ok(Reply::InputsSetup { recipe, types }) = Reply::decode(kind, &payload) else { panic!("{kind}") };
        assert_eq!(types, ["UINT32", "DOUBLE"]);
        let fields = rtde::encode_fields(&[Value::Uint32(1), Value::Double(fraction)]);
        rtde::send_request(&mut s, &Request::Data { recipe, fields }).unwrap();
        let until = Instant::now() + Duration::from_secs(2);
        let read = || UrArm::read_only(&UrConfig::new(host, rtde::PORT)).unwrap();
        let ur = read();
        while ur.state().is_none_or(|(st, _)| st.speed_scaling != fraction) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(ur.state().map(|(st, _)| st.speed_scaling), Some(fraction));
    }

    #[test]
    fn a_speed_slider_below_full_is_refused_at_the_start_and_ends_the_performance_when_lowered() {
        let (c, arm, stop, host) = controller(Generation::Cb3);
        c.set_speed_slider(0.5);
        let refused = UrArm::connect(&UrConfig::new(host, rtde::PORT)).err().expect("refused at 50 %").to_string();
        assert!(refused.contains("speed slider 50 %"), "{refused}");
        set_slider_over_rtde(host, 1.0);
        let ur = UrArm::connect(&UrConfig::new(host, rtde::PORT)).unwrap();
        ur.set_target(arm.truth().0);
        std::thread::sleep(Duration::from_millis(100));
        assert!(ur.fault().is_none(), "{:?}", ur.fault());
        set_slider_over_rtde(host, 0.3);
        let until = Instant::now() + Duration::from_secs(2);
        while ur.fault().is_none() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let fault = ur.fault().expect("the performance ends");
        assert!(fault.contains("runs at 30 % of its commanded speed"), "{fault}");
        drop(ur);
        stop.store(true, Ordering::Relaxed);
        c.join();
    }

    #[test]
    fn at_half_speed_the_servo_follows_each_setpoint_half_the_way_per_step() {
        let (c, arm, stop, host) = controller(Generation::Cb3);
        c.set_speed_slider(0.5);
        // The PC's side of the program, as the driver plays it (the driver itself would refuse
        // to play at half speed).
        let pc = TcpListener::bind((host, 0)).unwrap();
        let back = pc.local_addr().unwrap();
        let program =
            Program { host: host.to_string(), port: back.port(), lookahead_s: 0.03, gain: 300.0, first_timeout_s: 2.0 };
        TcpStream::connect((host, PRIMARY_PORT)).unwrap().write_all(program.text().as_bytes()).unwrap();
        let (mut reverse, _) = pc.accept().unwrap();
        let home = arm.truth().0;
        let mut q = home;
        q[0] += 0.004; // 0.5 rad/s over one 8 ms step: within the limit
        let servo = Message { read_timeout_ms: 200, q, mode: reverse::ControlMode::Servoj };
        servo.write(&mut reverse).unwrap();
        let until = Instant::now() + Duration::from_secs(2);
        // The world steps only when told to (no bus here): until the setpoint is in.
        let target = || {
            lock(&arm.world).step();
            arm.truth().1[0] - home[0]
        };
        while target() == 0.0 && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(1));
        }
        let first = target();
        assert!((first - 0.002).abs() < 1e-9, "the servo's target moved {first} rad of 0.004 in one step");
        servo.write(&mut reverse).unwrap();
        let until = Instant::now() + Duration::from_secs(2);
        while target() < 0.0029 && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(1));
        }
        let second = target();
        assert!((second - 0.003).abs() < 1e-9, "{second} rad after two steps");
        drop(reverse);
        stop.store(true, Ordering::Relaxed);
        c.join();
    }

    #[test]
    fn garbage_closes_the_connection_and_the_next_client_is_served() {
        let (c, _arm, stop, host) = controller(Generation::Cb3);
        let bad = [vec![0u8, 1, b'V'], rtde::frame(b'V', &[1, 2, 3]), rtde::frame(b'Z', &[]), vec![0xff; 3000]];
        for bytes in bad {
            let mut s = TcpStream::connect((host, rtde::PORT)).unwrap();
            s.write_all(&bytes).unwrap();
            s.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
            let mut b = [0u8; 16];
            assert!(matches!(s.read(&mut b), Ok(0) | Err(_)), "{bytes:?} answered");
        }
        // A client gone mid-handshake, then one that reads.
        drop(TcpStream::connect((host, rtde::PORT)).unwrap());
        let ur = UrArm::read_only(&UrConfig::new(host, rtde::PORT)).unwrap();
        std::thread::sleep(Duration::from_millis(100));
        assert!(ur.state().is_some() && ur.fault().is_none());
        drop(ur);
        stop.store(true, Ordering::Relaxed);
        c.join();
    }
}
