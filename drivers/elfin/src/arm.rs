//! An Elfin arm: one connection, one request at a time, the servo fed every period.

use std::io::{Read, Write};
use std::net::{IpAddr, SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::ElfinError;
use crate::protocol::{self, FSM_READY, Reply, Request, code, number};

#[derive(Debug, Clone)]
pub struct ElfinConfig {
    pub host: IpAddr,
    pub port: u16,
    /// StartServo's servo time: one PushServoJ per period, s. Han's protocol recommends more
    /// than 0.015 (HANS-EN 3.72); at 0.02 a missed push leaves 40 ms before the controller's
    /// two-missed-periods rule ends servo mode. At 0.01 (Han's TCP ROS driver's) a two-core host
    /// under load missed two periods mid-phrase.
    pub servo_time_s: f64,
    /// StartServo's lookahead, s (HANS-EN: 0.05-0.2 recommended).
    pub lookahead_s: f64,
    pub connect_timeout: Duration,
    /// How long start-up waits for the ready state.
    pub ready_timeout: Duration,
}

impl ElfinConfig {
    pub fn new(host: IpAddr, port: u16) -> ElfinConfig {
        ElfinConfig {
            host,
            port,
            servo_time_s: 0.02,
            lookahead_s: 0.05,
            connect_timeout: Duration::from_secs(3),
            ready_timeout: Duration::from_secs(10),
        }
    }
}

/// What ReadActPos and ReadRobotState say.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElfinState {
    pub q: [f64; 6],
    pub moving: bool,
    pub enabled: bool,
    pub error: bool,
    pub error_code: i32,
    pub emergency_stop: bool,
    pub electrified: bool,
}

/// One connection in lockstep: each request waits for its reply.
struct Link {
    stream: TcpStream,
    addr: SocketAddr,
    buf: Vec<u8>,
}

impl Link {
    fn open(cfg: &ElfinConfig) -> Result<Link, ElfinError> {
        let addr = SocketAddr::new(cfg.host, cfg.port);
        let stream = TcpStream::connect_timeout(&addr, cfg.connect_timeout)
            .map_err(|e| ElfinError::Connect { addr, source: e })?;
        let io = |e| ElfinError::Io { addr, source: e };
        stream.set_nodelay(true).map_err(io)?;
        stream.set_read_timeout(Some(cfg.connect_timeout)).map_err(io)?;
        Ok(Link { stream, addr, buf: Vec::new() })
    }

    fn call(&mut self, name: &str, params: &[String]) -> Result<Vec<String>, ElfinError> {
        let addr = self.addr;
        let io = |e| ElfinError::Io { addr, source: e };
        self.stream.write_all(Request::new(name, params).encode().as_bytes()).map_err(io)?;
        let msg = loop {
            let garbage = |e| ElfinError::Protocol { addr, source: e };
            if let Some(m) = protocol::take_messages(&mut self.buf).map_err(garbage)?.into_iter().next() {
                break m;
            }
            let mut chunk = [0u8; 1024];
            match self.stream.read(&mut chunk) {
                Ok(0) => return Err(io(std::io::ErrorKind::UnexpectedEof.into())),
                Ok(n) => self.buf.extend(&chunk[..n]),
                Err(e) => return Err(io(e)),
            }
        };
        match Reply::parse(&msg).map_err(|e| ElfinError::Protocol { addr, source: e })? {
            Reply::Ok { name: n, values } if n == name => Ok(values),
            Reply::Fail { name: n, code } if n == name || n == "errorcmd" => {
                Err(ElfinError::Fail { command: name.into(), code })
            }
            _ => Err(ElfinError::WrongReply { asked: name.into(), got: msg }),
        }
    }

    fn numbers(&mut self, name: &str, n: usize) -> Result<Vec<f64>, ElfinError> {
        let values = self.call(name, &["0".into()])?;
        let parsed: Option<Vec<f64>> = values.iter().map(|v| v.parse().ok()).collect();
        match parsed {
            Some(p) if p.len() >= n => Ok(p),
            _ => Err(ElfinError::Values { command: name.into(), values }),
        }
    }

    fn fsm(&mut self) -> Result<i32, ElfinError> {
        Ok(self.numbers("ReadCurFSM", 1)?[0] as i32)
    }

    fn state(&mut self) -> Result<ElfinState, ElfinError> {
        let pos = self.numbers("ReadActPos", 6)?;
        let s = self.numbers("ReadRobotState", 13)?;
        Ok(ElfinState {
            q: std::array::from_fn(|i| pos[i].to_radians()),
            moving: s[0] != 0.0,
            enabled: s[1] != 0.0,
            error: s[2] != 0.0,
            error_code: s[3] as i32,
            emergency_stop: s[7] != 0.0,
            electrified: s[9] != 0.0,
        })
    }

    fn joints(&mut self) -> Result<[f64; 6], ElfinError> {
        let pos = self.numbers("ReadActPos", 6)?;
        Ok(std::array::from_fn(|i| pos[i].to_radians()))
    }
}

#[derive(Default)]
struct Shared {
    state: Mutex<Option<(ElfinState, Instant)>>,
    target: Mutex<Option<[f64; 6]>>,
    fault: Mutex<Option<String>>,
    stop: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The robot state is read every this many periods; the joints every period.
const STATE_EVERY: u64 = 10;

pub struct ElfinArm {
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
    pub addr: SocketAddr,
    pub period: Duration,
}

impl ElfinArm {
    /// Reads the arm's joints and state every servo period and never commands it.
    pub fn read_only(cfg: &ElfinConfig) -> Result<ElfinArm, ElfinError> {
        let mut link = Link::open(cfg)?;
        let first = link.state()?;
        Ok(ElfinArm::spawn(link, cfg, first, false))
    }

    /// Start-up (power, master, enable, a reset if it is in error, the ready state), then servo
    /// mode fed every period: the arm holds where it is until the first `set_target`.
    pub fn connect(cfg: &ElfinConfig) -> Result<ElfinArm, ElfinError> {
        let mut link = Link::open(cfg)?;
        link.call("Electrify", &[])?;
        link.call("StartMaster", &[])?;
        // Both names are in use (HANS-EN's GrpPowerOn, newer firmware's GrpEnable).
        match link.call("GrpEnable", &["0".into()]) {
            Err(ElfinError::Fail { code: code::INVALID_COMMAND, .. }) => {
                link.call("GrpPowerOn", &["0".into()]).map(drop)?
            }
            other => other.map(drop)?,
        }
        if link.state()?.error {
            link.call("GrpReset", &["0".into()])?;
        }
        let started = Instant::now();
        loop {
            let fsm = link.fsm()?;
            if fsm == FSM_READY {
                break;
            }
            if started.elapsed() > cfg.ready_timeout {
                return Err(ElfinError::NotReady { fsm, waited_s: started.elapsed().as_secs_f64() });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let first = link.state()?;
        link.call("StartServo", &["0".into(), number(cfg.servo_time_s), number(cfg.lookahead_s)])?;
        tracing::info!(addr = %link.addr, servo_time_s = cfg.servo_time_s, "the Elfin is up, streaming PushServoJ");
        Ok(ElfinArm::spawn(link, cfg, first, true))
    }

    fn spawn(mut link: Link, cfg: &ElfinConfig, first: ElfinState, servo: bool) -> ElfinArm {
        let shared = Arc::new(Shared::default());
        *lock(&shared.state) = Some((first, Instant::now()));
        let period = Duration::from_secs_f64(cfg.servo_time_s);
        let addr = link.addr;
        let worker = {
            let shared = shared.clone();
            std::thread::spawn(move || {
                let mut next = Instant::now();
                let mut late = 0u64;
                for k in 0u64.. {
                    if shared.stop.load(Ordering::Relaxed) {
                        if servo {
                            let _ = link.call("GrpStop", &["0".into()]);
                        }
                        return;
                    }
                    let mut step = || -> Result<(), ElfinError> {
                        if servo {
                            let q = lock(&shared.target).unwrap_or(first.q);
                            let mut params = vec!["0".to_owned()];
                            params.extend(q.iter().map(|x| number(x.to_degrees())));
                            link.call("PushServoJ", &params)?;
                        }
                        let mut s = lock(&shared.state).map_or(first, |(s, _)| s);
                        if k % STATE_EVERY == 0 {
                            s = link.state()?;
                        } else {
                            s.q = link.joints()?;
                        }
                        *lock(&shared.state) = Some((s, Instant::now()));
                        // Read-only, a fault is shown, not acted on.
                        if servo && (s.error || s.emergency_stop) {
                            let c = s.error_code;
                            let what = if s.emergency_stop {
                                "emergency stop".to_owned()
                            } else {
                                format!("error {c} ({})", code::meaning(c))
                            };
                            return Err(ElfinError::Fail { command: format!("the motion ({what})"), code: c });
                        }
                        Ok(())
                    };
                    if let Err(e) = step() {
                        let why = format!("the Elfin at {addr} stopped: {e}");
                        tracing::error!("{why}");
                        lock(&shared.fault).get_or_insert(why);
                        return;
                    }
                    next += period;
                    let now = Instant::now();
                    if now > next + period {
                        // Behind by more than a period: start again from now (the controller
                        // ends servo mode past two).
                        late += 1;
                        tracing::warn!(late, behind_ms = (now - next).as_secs_f64() * 1e3, "Elfin servo period missed");
                        next = now;
                    } else if next > now {
                        std::thread::sleep(next - now);
                    }
                }
            })
        };
        ElfinArm { shared, worker: Some(worker), addr, period }
    }

    /// The joints to servo to from the next period on.
    pub fn set_target(&self, q: [f64; 6]) {
        *lock(&self.shared.target) = Some(q);
    }

    /// The newest state read, and when.
    pub fn state(&self) -> Option<(ElfinState, Instant)> {
        *lock(&self.shared.state)
    }

    /// What went wrong, once something has.
    pub fn fault(&self) -> Option<String> {
        lock(&self.shared.fault).clone()
    }
}

impl Drop for ElfinArm {
    /// Stops the group (servo mode ends) and the connection.
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.worker.take() {
            let _ = h.join();
        }
    }
}
