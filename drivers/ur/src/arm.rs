//! A UR arm streamed by this project's program: the RTDE stream paces a reverse-interface
//! message at every controller step, and anything wrong (no data, a protective stop, the program
//! gone) becomes the arm's fault, after which nothing more is sent: the program's read timeout
//! then stops the arm.

use std::io::Write;
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::UrError;
use crate::client::{RUNTIME_PLAYING, RobotState, RtdeClient, SAFETY_MODE_NORMAL, safety_mode_name};
use crate::reverse::{ControlMode, Message};
use crate::script::{PRIMARY_PORT, Program};

#[derive(Debug, Clone)]
pub struct UrConfig {
    pub host: IpAddr,
    pub rtde_port: u16,
    /// The program's read timeout: no message within it stops the arm, ms.
    pub read_timeout_ms: i32,
    pub lookahead_s: f64,
    pub gain: f64,
    /// For each connection and for the program to connect back.
    pub connect_timeout: Duration,
}

impl UrConfig {
    pub fn new(host: IpAddr, rtde_port: u16) -> UrConfig {
        UrConfig {
            host,
            rtde_port,
            read_timeout_ms: READ_TIMEOUT_MS,
            lookahead_s: 0.03,
            gain: 2000.0,
            connect_timeout: Duration::from_secs(3),
        }
    }
}

/// The program's read timeout this driver asks for, ms: URCL's 20 ms leaves a PC no room for a
/// scheduling hiccup (a loaded two-core host misses it, and the arm stops mid-phrase); within
/// 100 ms the arm holds its last setpoint, and past it stops.
pub const READ_TIMEOUT_MS: i32 = 100;

/// Silence on RTDE longer than this many controller steps (and at least `SILENCE_MIN`) is a fault.
const SILENT_STEPS: f64 = 5.0;
const SILENCE_MIN: Duration = Duration::from_millis(40);

#[derive(Default)]
struct Shared {
    state: Mutex<Option<(RobotState, Instant)>>,
    target: Mutex<Option<[f64; 6]>>,
    fault: Mutex<Option<String>>,
    stop: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

pub struct UrArm {
    shared: Arc<Shared>,
    reader: Option<JoinHandle<()>>,
    reverse: Option<TcpStream>,
    pub addr: SocketAddr,
    pub version: crate::rtde::Version,
    pub frequency: f64,
}

impl UrArm {
    /// Reads the arm's state at its rate and never commands it.
    pub fn read_only(cfg: &UrConfig) -> Result<UrArm, UrError> {
        let client = RtdeClient::connect(SocketAddr::new(cfg.host, cfg.rtde_port), cfg.connect_timeout)?;
        Ok(UrArm::spawn(client, None))
    }

    /// Connects, checks the arm is RUNNING and NORMAL, sends the program and waits for it to
    /// connect back; the arm then holds still until the first `set_target`.
    pub fn connect(cfg: &UrConfig) -> Result<UrArm, UrError> {
        let mut client = RtdeClient::connect(SocketAddr::new(cfg.host, cfg.rtde_port), cfg.connect_timeout)?;
        let first = client.read_state()?;
        if let Some(reason) = first.not_ready() {
            return Err(UrError::Refused { addr: client.addr, reason });
        }
        let listener = TcpListener::bind((client.local_ip()?, 0)).map_err(UrError::Io)?;
        let back = listener.local_addr().map_err(UrError::Io)?;
        let program = Program {
            host: back.ip().to_string(),
            port: back.port(),
            lookahead_s: cfg.lookahead_s,
            gain: cfg.gain,
            first_timeout_s: cfg.connect_timeout.as_secs_f64(),
        };
        let primary = SocketAddr::new(cfg.host, PRIMARY_PORT);
        let mut sender = TcpStream::connect_timeout(&primary, cfg.connect_timeout)
            .map_err(|e| UrError::Connect { addr: primary, source: e })?;
        sender.write_all(program.text().as_bytes()).map_err(UrError::Io)?;
        let reverse = accept_within(&listener, cfg.connect_timeout)?;
        reverse.set_nodelay(true).map_err(UrError::Io)?;
        tracing::info!(controller = %client.version, %back, "the UR program connected back");
        let writer = Writer { stream: reverse.try_clone().map_err(UrError::Io)?, read_timeout_ms: cfg.read_timeout_ms };
        let mut arm = UrArm::spawn(client, Some(writer));
        arm.reverse = Some(reverse);
        Ok(arm)
    }

    fn spawn(mut client: RtdeClient, mut writer: Option<Writer>) -> UrArm {
        let shared = Arc::new(Shared::default());
        let (addr, version, frequency) = (client.addr, client.version, client.frequency);
        let silence = Duration::from_secs_f64(SILENT_STEPS / frequency).max(SILENCE_MIN);
        let reader = {
            let shared = shared.clone();
            std::thread::spawn(move || {
                if let Err(e) = client.set_timeout(silence) {
                    *lock(&shared.fault) = Some(e.to_string());
                    return;
                }
                let mut playing = false;
                let mut last = Instant::now();
                while !shared.stop.load(Ordering::Relaxed) {
                    let state = match client.read_state() {
                        Ok(s) => s,
                        Err(UrError::Rtde { source: crate::rtde::RtdeError::Io(e), .. })
                            if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) =>
                        {
                            let ms = last.elapsed().as_secs_f64() * 1e3;
                            fault(&shared, format!("no RTDE data from the UR controller at {addr} for {ms:.0} ms"));
                            return;
                        }
                        Err(e) => {
                            fault(&shared, format!("the UR controller's stream ended: {e}"));
                            return;
                        }
                    };
                    last = Instant::now();
                    *lock(&shared.state) = Some((state, last));
                    let Some(w) = writer.as_mut() else { continue };
                    playing |= state.runtime_state == RUNTIME_PLAYING;
                    let why = if state.safety_mode != SAFETY_MODE_NORMAL {
                        Some(format!("the UR arm stopped: safety mode {}", safety_mode_name(state.safety_mode)))
                    } else if playing && state.runtime_state != RUNTIME_PLAYING {
                        Some("the UR controller's program stopped".to_owned())
                    } else {
                        state.not_ready()
                    };
                    if let Some(why) = why {
                        fault(&shared, why);
                        return;
                    }
                    let target = *lock(&shared.target);
                    if let Err(e) = w.send(target) {
                        fault(&shared, format!("the UR program's reverse connection: {e}"));
                        return;
                    }
                }
            })
        };
        UrArm { shared, reader: Some(reader), reverse: None, addr, version, frequency }
    }

    /// The joints to servo to from the next controller step on.
    pub fn set_target(&self, q: [f64; 6]) {
        *lock(&self.shared.target) = Some(q);
    }

    /// The newest state the controller sent, and when it came.
    pub fn state(&self) -> Option<(RobotState, Instant)> {
        *lock(&self.shared.state)
    }

    /// What went wrong, once something has; the arm is then stopped by its controller.
    pub fn fault(&self) -> Option<String> {
        lock(&self.shared.fault).clone()
    }
}

fn fault(shared: &Shared, why: String) {
    tracing::error!("{why}");
    lock(&shared.fault).get_or_insert(why);
}

struct Writer {
    stream: TcpStream,
    read_timeout_ms: i32,
}

impl Writer {
    fn send(&mut self, target: Option<[f64; 6]>) -> std::io::Result<()> {
        let (q, mode) = match target {
            Some(q) => (q, ControlMode::Servoj),
            None => ([0.0; 6], ControlMode::Idle),
        };
        Message { read_timeout_ms: self.read_timeout_ms, q, mode }.write(&mut self.stream)
    }
}

fn accept_within(listener: &TcpListener, limit: Duration) -> Result<TcpStream, UrError> {
    listener.set_nonblocking(true).map_err(UrError::Io)?;
    let until = Instant::now() + limit;
    loop {
        match listener.accept() {
            Ok((s, _)) => {
                s.set_nonblocking(false).map_err(UrError::Io)?;
                return Ok(s);
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock && Instant::now() < until => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                let addr = listener.local_addr().map_err(UrError::Io)?;
                return Err(UrError::NoProgram { addr, waited_s: limit.as_secs_f64() });
            }
            Err(e) => return Err(UrError::Io(e)),
        }
    }
}

impl Drop for UrArm {
    /// Ends the program (the arm stops) and the stream.
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(mut r) = self.reverse.take() {
            let stop = Message { read_timeout_ms: 0, q: [0.0; 6], mode: ControlMode::Stopped };
            let _ = stop.write(&mut r);
            let _ = r.shutdown(std::net::Shutdown::Both);
        }
        if let Some(h) = self.reader.take() {
            let _ = h.join();
        }
    }
}
