//! The RTDE client: negotiates protocol v2, checks the controller's version, sets up the output
//! recipe at the controller's rate and reads every data package as a `RobotState`.

use std::net::{IpAddr, SocketAddr, TcpStream};
use std::time::Duration;

use crate::UrError;
use crate::rtde::{self, Reply, Request, Value, VarType, Version};

/// The oldest controller this driver takes: RTDE came with CB3 software 3.4.
pub const OLDEST: Version = Version { major: 3, minor: 4, bugfix: 0, build: 0 };
/// RTDE's rate on a CB3 (major < 5) and on an e-Series, Hz.
pub const CB3_HZ: f64 = 125.0;
pub const E_SERIES_HZ: f64 = 500.0;

/// The output recipe, in order.
pub const RECIPE: [&str; 9] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "target_q",
    "robot_mode",
    "safety_mode",
    "runtime_state",
    "speed_scaling",
    "target_speed_fraction",
];

/// The least execution speed a commanded arm may run at (a share of what it is commanded): the
/// other arm keeps the performance clock, so an arm slowed by its speed slider plays late.
pub const FULL_SPEED: f64 = 0.999;

/// `robot_mode` RUNNING and `safety_mode` NORMAL (URCL `ur/datatypes.h`).
pub const ROBOT_MODE_RUNNING: i32 = 7;
pub const SAFETY_MODE_NORMAL: i32 = 1;
pub const SAFETY_MODE_PROTECTIVE_STOP: i32 = 3;
/// `runtime_state` PLAYING: a program runs.
pub const RUNTIME_PLAYING: u32 = 2;

/// One data package of the recipe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Seconds since the controller started.
    pub timestamp: f64,
    pub actual_q: [f64; 6],
    pub actual_qd: [f64; 6],
    pub target_q: [f64; 6],
    pub robot_mode: i32,
    pub safety_mode: i32,
    pub runtime_state: u32,
    /// The speed slider on the teach pendant, 0-1.
    pub speed_scaling: f64,
    /// The controller's own slowdown (a safety limit approached), 0-1. The arm executes at
    /// `speed_scaling * target_speed_fraction` of the commanded speed (ur_robot_driver's
    /// speed scaling).
    pub target_speed_fraction: f64,
}

/// URCL's names of `robot_mode`.
pub fn robot_mode_name(m: i32) -> &'static str {
    match m {
        -1 => "NO_CONTROLLER",
        0 => "DISCONNECTED",
        1 => "CONFIRM_SAFETY",
        2 => "BOOTING",
        3 => "POWER_OFF",
        4 => "POWER_ON",
        5 => "IDLE",
        6 => "BACKDRIVE",
        7 => "RUNNING",
        8 => "UPDATING_FIRMWARE",
        _ => "UNKNOWN",
    }
}

/// URCL's names of `safety_mode`.
pub fn safety_mode_name(m: i32) -> &'static str {
    match m {
        1 => "NORMAL",
        2 => "REDUCED",
        3 => "PROTECTIVE_STOP",
        4 => "RECOVERY",
        5 => "SAFEGUARD_STOP",
        6 => "SYSTEM_EMERGENCY_STOP",
        7 => "ROBOT_EMERGENCY_STOP",
        8 => "VIOLATION",
        9 => "FAULT",
        10 => "VALIDATE_JOINT_ID",
        11 => "UNDEFINED_SAFETY_MODE",
        _ => "UNKNOWN",
    }
}

impl RobotState {
    fn from_values(v: &[Value]) -> Option<RobotState> {
        let d = |i: usize| if let Some(Value::Double(x)) = v.get(i) { Some(*x) } else { None };
        let v6 = |i: usize| if let Some(Value::Vector6d(x)) = v.get(i) { Some(*x) } else { None };
        let i32_ = |i: usize| if let Some(Value::Int32(x)) = v.get(i) { Some(*x) } else { None };
        let Some(Value::Uint32(runtime_state)) = v.get(6) else { return None };
        Some(RobotState {
            timestamp: d(0)?,
            actual_q: v6(1)?,
            actual_qd: v6(2)?,
            target_q: v6(3)?,
            robot_mode: i32_(4)?,
            safety_mode: i32_(5)?,
            runtime_state: *runtime_state,
            speed_scaling: d(7)?,
            target_speed_fraction: d(8)?,
        })
    }

    /// Why a commanded arm in this state must not move, if it must not.
    pub fn not_ready(&self) -> Option<String> {
        if self.robot_mode != ROBOT_MODE_RUNNING {
            Some(format!("the robot is in mode {}, not RUNNING", robot_mode_name(self.robot_mode)))
        } else if self.safety_mode != SAFETY_MODE_NORMAL {
            Some(format!("the robot's safety mode is {}, not NORMAL", safety_mode_name(self.safety_mode)))
        } else if self.speed_scaling * self.target_speed_fraction < FULL_SPEED {
            Some(format!(
                "the arm runs at {:.0} % of its commanded speed (speed slider {:.0} %, the controller's own \
                 slowdown {:.0} %): a performance needs 100 %, set the speed slider to 100 % on the teach pendant",
                100.0 * self.speed_scaling * self.target_speed_fraction,
                100.0 * self.speed_scaling,
                100.0 * self.target_speed_fraction
            ))
        } else {
            None
        }
    }
}

pub struct RtdeClient {
    stream: TcpStream,
    pub addr: SocketAddr,
    pub version: Version,
    pub frequency: f64,
    recipe: u8,
    types: Vec<VarType>,
}

impl RtdeClient {
    /// Connects and starts the recipe's stream; every refusal names its reason.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<RtdeClient, UrError> {
        let stream = TcpStream::connect_timeout(&addr, timeout).map_err(|e| UrError::Connect { addr, source: e })?;
        stream.set_read_timeout(Some(timeout)).map_err(UrError::Io)?;
        stream.set_nodelay(true).map_err(UrError::Io)?;
        let mut c = RtdeClient { stream, addr, version: OLDEST, frequency: CB3_HZ, recipe: 0, types: Vec::new() };
        match c.ask(Request::ProtocolVersion(rtde::PROTOCOL_VERSION))? {
            Reply::ProtocolVersion { accepted: true } => {}
            other => return Err(c.refused(format!("protocol version 2 not accepted ({other:?})"))),
        }
        c.version = match c.ask(Request::ControllerVersion)? {
            Reply::ControllerVersion(v) => v,
            other => return Err(c.refused(format!("no controller version ({other:?})"))),
        };
        if c.version < OLDEST {
            return Err(
                c.refused(format!("controller {} is older than {OLDEST}, the oldest this driver supports", c.version))
            );
        }
        c.frequency = if c.version.major < 5 { CB3_HZ } else { E_SERIES_HZ };
        let names: Vec<String> = RECIPE.iter().map(|s| (*s).to_owned()).collect();
        let (recipe, types) = match c.ask(Request::SetupOutputs { frequency: c.frequency, names })? {
            Reply::OutputsSetup { recipe, types } => (recipe, types),
            other => return Err(c.refused(format!("no output setup ({other:?})"))),
        };
        let missing: Vec<&str> =
            RECIPE.iter().zip(&types).filter(|(_, t)| *t == rtde::NOT_FOUND).map(|(n, _)| *n).collect();
        if !missing.is_empty() {
            return Err(c.refused(format!("the controller does not know {}", missing.join(", "))));
        }
        let in_use: Vec<&str> =
            RECIPE.iter().zip(&types).filter(|(_, t)| *t == rtde::IN_USE).map(|(n, _)| *n).collect();
        if !in_use.is_empty() {
            return Err(c.refused(format!("{} already in use by another client", in_use.join(", "))));
        }
        if types.len() != RECIPE.len() {
            return Err(c.refused(format!("{} types for {} outputs", types.len(), RECIPE.len())));
        }
        c.types =
            types.iter().map(|t| VarType::parse(t)).collect::<Result<_, _>>().map_err(|e| c.refused(e.to_string()))?;
        c.recipe = recipe;
        match c.ask(Request::Start)? {
            Reply::Started { accepted: true } => Ok(c),
            other => Err(c.refused(format!("the stream did not start ({other:?})"))),
        }
    }

    fn refused(&self, reason: String) -> UrError {
        UrError::Refused { addr: self.addr, reason }
    }

    /// The local address the controller is reached from (where it can connect back to).
    pub fn local_ip(&self) -> Result<IpAddr, UrError> {
        Ok(self.stream.local_addr().map_err(UrError::Io)?.ip())
    }

    /// Sends `r` and reads its reply, passing over text messages.
    fn ask(&mut self, r: Request) -> Result<Reply, UrError> {
        rtde::send_request(&mut self.stream, &r).map_err(UrError::Io)?;
        let kind = r.kind();
        loop {
            let reply = self.read()?;
            if reply.kind() == kind {
                return Ok(reply);
            }
            if !matches!(reply, Reply::Text(_)) {
                return Err(self.refused(format!("answered {:?} to {:?}", reply.kind() as char, kind as char)));
            }
        }
    }

    fn read(&mut self) -> Result<Reply, UrError> {
        let (kind, payload) =
            rtde::read_package(&mut self.stream).map_err(|e| UrError::Rtde { addr: self.addr, source: e })?;
        let reply = Reply::decode(kind, &payload).map_err(|e| UrError::Rtde { addr: self.addr, source: e })?;
        if let Reply::Text(t) = &reply {
            tracing::info!(source = %t.source, level = t.level, "controller: {}", t.message);
        }
        Ok(reply)
    }

    /// Waits at most `limit` for each package.
    pub fn set_timeout(&self, limit: Duration) -> Result<(), UrError> {
        self.stream.set_read_timeout(Some(limit)).map_err(UrError::Io)
    }

    /// The next data package.
    pub fn read_state(&mut self) -> Result<RobotState, UrError> {
        loop {
            if let Reply::Data { recipe, fields } = self.read()? {
                if recipe != self.recipe {
                    let e = rtde::RtdeError::WrongRecipe { got: recipe, expected: self.recipe };
                    return Err(UrError::Rtde { addr: self.addr, source: e });
                }
                let values = rtde::decode_fields(&self.types, &fields)
                    .map_err(|e| UrError::Rtde { addr: self.addr, source: e })?;
                return RobotState::from_values(&values)
                    .ok_or_else(|| self.refused("the recipe's types are not the ones asked for".into()));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::net::TcpListener;

    /// A controller that answers the handshake as `answer` says, once.
    fn fake(answer: impl FnOnce(&mut TcpStream) + Send + 'static) -> SocketAddr {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        std::thread::spawn(move || {
            let (mut s, _) = l.accept().unwrap();
            answer(&mut s);
            std::thread::sleep(Duration::from_millis(200));
        });
        addr
    }

    fn reply(s: &mut TcpStream, r: Reply) {
        let _ = rtde::read_package(s).unwrap();
        rtde::send_reply(s, &r).unwrap();
    }

    fn version(major: u32, minor: u32) -> Reply {
        Reply::ControllerVersion(Version { major, minor, bugfix: 0, build: 0 })
    }

    fn refusal(addr: SocketAddr) -> String {
        match RtdeClient::connect(addr, Duration::from_secs(2)) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("connected"),
        }
    }

    #[test]
    fn an_old_controller_a_missing_variable_and_one_in_use_are_refused_with_the_reason() {
        let old = fake(|s| {
            reply(s, Reply::ProtocolVersion { accepted: true });
            reply(s, version(3, 2));
        });
        assert!(refusal(old).contains("controller 3.2.0.0 is older than 3.4.0.0"));
        let missing = fake(|s| {
            reply(s, Reply::ProtocolVersion { accepted: true });
            reply(s, version(3, 15));
            let mut types = vec!["DOUBLE".to_owned(); RECIPE.len()];
            types[6] = rtde::NOT_FOUND.into();
            reply(s, Reply::OutputsSetup { recipe: 1, types });
        });
        assert!(refusal(missing).contains("does not know runtime_state"));
        let in_use = fake(|s| {
            reply(s, Reply::ProtocolVersion { accepted: true });
            reply(s, version(5, 11));
            let mut types = vec!["DOUBLE".to_owned(); RECIPE.len()];
            types[1] = rtde::IN_USE.into();
            reply(s, Reply::OutputsSetup { recipe: 1, types });
        });
        assert!(refusal(in_use).contains("actual_q already in use"));
        let v1 = fake(|s| reply(s, Reply::ProtocolVersion { accepted: false }));
        assert!(refusal(v1).contains("protocol version 2 not accepted"));
    }

    #[test]
    fn garbage_a_wrong_size_and_a_silent_peer_are_errors_not_panics() {
        let garbage = fake(|s| {
            let _ = rtde::read_package(s);
            s.write_all(&[0, 1, 0xff, 0xee]).unwrap();
        });
        assert!(refusal(garbage).contains("shorter than its 3-byte header"));
        let wrong = fake(|s| {
            let _ = rtde::read_package(s);
            s.write_all(&rtde::frame(rtde::REQUEST_PROTOCOL_VERSION, &[1, 2, 3])).unwrap();
        });
        let e = refusal(wrong);
        assert!(e.contains("payload of 6 bytes, expected 4"), "{e}");
        let unknown = fake(|s| {
            let _ = rtde::read_package(s);
            s.write_all(&rtde::frame(b'Z', &[])).unwrap();
        });
        assert!(refusal(unknown).contains("unknown package type 0x5a"));
        let silent = fake(|s| {
            let _ = rtde::read_package(s);
            std::thread::sleep(Duration::from_secs(3));
        });
        let started = std::time::Instant::now();
        let e = refusal(silent);
        assert!(started.elapsed() < Duration::from_secs(3), "{e}");
        let nobody = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
        assert!(refusal(nobody).contains(&format!("cannot reach the UR controller at {nobody}")));
    }
}
