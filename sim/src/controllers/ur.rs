//! The twin's left arm as a UR controller: RTDE on 30004 (every output ur_rtde's default receive
//! recipe asks for, at 125 Hz as a CB3 or 500 Hz as an e-Series), the dashboard on 29999, and
//! the primary interface on 30001 that runs this project's program: it connects back to the
//! PC's reverse interface and servos every message, and stops the arm (stopj) when none comes
//! within the read timeout. A command past a joint's speed limit is a protective stop.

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
    let mut session = RtdeSession { stream, shared: shared.clone(), recipe: None, inputs: Vec::new(), last: None };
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
    /// The joints at the last package, for their speeds.
    last: Option<(f64, JointVector)>,
}

impl RtdeSession {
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
                    names: names.clone(),
                    types: found.into_iter().flatten().collect(),
                    period: Duration::from_secs_f64(1.0 / hz),
                });
                self.reply(&Reply::OutputsSetup { recipe: 1, types })
            }
            Request::SetupInputs { names } => {
                let mut held = lock(&self.shared.inputs);
                let types: Vec<String> = names
                    .iter()
                    .map(|n| match input_type(n) {
                        None => rtde::NOT_FOUND.to_owned(),
                        Some(_) if held.contains(n) && !self.inputs.contains(n) => rtde::IN_USE.to_owned(),
                        Some(t) => t.name().to_owned(),
                    })
                    .collect();
                if types.iter().all(|t| t != rtde::NOT_FOUND && t != rtde::IN_USE) {
                    for n in names {
                        held.insert(n.clone());
                        self.inputs.push(n);
                    }
                }
                drop(held);
                self.reply(&Reply::InputsSetup { recipe: 2, types })
            }
            Request::Start => {
                *streaming = self.recipe.is_some();
                self.reply(&Reply::Started { accepted: *streaming })
            }
            Request::Pause => {
                *streaming = false;
                self.reply(&Reply::Paused { accepted: true })
            }
            // Inputs are taken and not acted on: the twin's arm is commanded by its program.
            Request::Data { .. } => Ok(()),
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
                "speed_scaling" | "target_speed_fraction" => Value::Double(1.0),
                "joint_mode" => Value::Vector6Int32([JOINT_RUNNING; 6]),
                "actual_main_voltage" | "actual_robot_voltage" => Value::Double(48.0),
                "joint_temperatures" => Value::Vector6d([30.0; 6]),
                "actual_execution_time" => Value::Double(0.3),
                _ => Value::zero(*ty),
            })
            .collect();
        self.reply(&Reply::Data { recipe: 1, fields: rtde::encode_fields(&values) })
    }
}

/// The inputs a client may set up (registers and the speed slider).
fn input_type(name: &str) -> Option<VarType> {
    let index = |p: &str| name.strip_prefix(p).and_then(|n| n.parse::<u32>().ok()).filter(|n| *n < 48);
    if index("input_int_register_").is_some() {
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
            reverse::ControlMode::Servoj => match guard.take(m.q, step, p.lookahead_s) {
                Ok(_) => shared.arm.command(m.q),
                Err(over) => {
                    lock(&shared.status).safety_mode = SAFETY_MODE_PROTECTIVE_STOP;
                    return format!("protective stop: {over}");
                }
            },
            reverse::ControlMode::Idle => guard.restart(shared.arm.truth().0),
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
