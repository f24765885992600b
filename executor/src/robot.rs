//! A real arm behind `Backend`: `ur://HOST[:PORT]` (a UR over RTDE and external control) or
//! `elfin://HOST[:PORT]` (an Elfin over Han's protocol), the hand beside it on its own trait,
//! and the read-only view a lab starts with.

use std::net::IpAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use elfin_driver::{ElfinArm, ElfinConfig};
use guqin_core::clock::{Clock, PerformanceClock, Span, Stamp};
use guqin_core::protocol::{ArmMeasurement, HandCommand, Side};
use guqin_core::robot::JointVector;
use guqin_core::score::Extended;
use transport::Bus;
use ur_driver::client::{robot_mode_name, safety_mode_name};
use ur_driver::{UrArm, UrConfig};

use crate::backend::{Backend, Measured};

/// Where an arm's controller is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotUrl {
    Ur { host: IpAddr, port: u16 },
    Elfin { host: IpAddr, port: u16 },
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum UrlError {
    #[error("{0:?} is not a robot address: give ur://HOST[:PORT] or elfin://HOST[:PORT]")]
    Scheme(String),
    #[error("{0:?}: the host must be an IP address")]
    Host(String),
    #[error("{0:?}: the port is not a number")]
    Port(String),
}

impl std::str::FromStr for RobotUrl {
    type Err = UrlError;
    fn from_str(s: &str) -> Result<RobotUrl, UrlError> {
        let (scheme, rest) = s.split_once("://").ok_or_else(|| UrlError::Scheme(s.into()))?;
        let default = match scheme {
            "ur" => ur_driver::rtde::PORT,
            "elfin" => elfin_driver::protocol::PORT,
            _ => return Err(UrlError::Scheme(s.into())),
        };
        let rest = rest.trim_end_matches('/');
        let (host, port) = match rest.rsplit_once(':') {
            Some((h, p)) if !h.contains(':') || h.ends_with(']') => {
                (h.trim_matches(['[', ']']), p.parse().map_err(|_| UrlError::Port(s.into()))?)
            }
            _ => (rest, default),
        };
        let host = host.parse().map_err(|_| UrlError::Host(s.into()))?;
        Ok(if scheme == "ur" { RobotUrl::Ur { host, port } } else { RobotUrl::Elfin { host, port } })
    }
}

impl std::fmt::Display for RobotUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            RobotUrl::Ur { host, port } => write!(f, "ur://{host}:{port}"),
            RobotUrl::Elfin { host, port } => write!(f, "elfin://{host}:{port}"),
        }
    }
}

/// Which arm an executor drives: the twin's over the bus unless a controller is named.
#[derive(Debug, Clone, clap::Args)]
pub struct RobotArgs {
    /// The arm's controller: ur://HOST[:RTDE_PORT] or elfin://HOST[:PORT] (default: the rig
    /// file's `controller` for this arm, else the twin's arm over the bus).
    #[arg(long, value_name = "URL")]
    pub robot: Option<RobotUrl>,
    /// Connect, print the arm's state and joints at its rate, never command it; Ctrl-C ends.
    #[arg(long, requires = "robot")]
    pub read_only: bool,
}

impl RobotArgs {
    /// The controller named here or in the rig file's `controller` for this arm.
    pub fn url(&self, configured: Option<&str>) -> anyhow::Result<Option<RobotUrl>> {
        match (self.robot, configured) {
            (Some(u), _) => Ok(Some(u)),
            (None, Some(c)) => Ok(Some(c.parse().map_err(|e| anyhow::anyhow!("the rig file's controller: {e}"))?)),
            (None, None) => Ok(None),
        }
    }

    /// With `--read-only`: runs the read-only view to Ctrl-C, and true; else false.
    pub fn serve_read_only(&self) -> anyhow::Result<bool> {
        let Some(url) = self.robot.filter(|_| self.read_only) else { return Ok(false) };
        transport::init_logging();
        let stop = transport::shutdown_flag();
        read_only(url, &stop, &mut std::io::stdout().lock())?;
        Ok(true)
    }
}

/// A connected arm.
pub enum Driver {
    Ur(UrArm),
    Elfin(ElfinArm),
}

impl Driver {
    /// Connects to `url`, to command it or (`read_only`) only to read it.
    pub fn connect(url: RobotUrl, read_only: bool) -> anyhow::Result<Driver> {
        Ok(match url {
            RobotUrl::Ur { host, port } => {
                let cfg = UrConfig::new(host, port);
                Driver::Ur(if read_only { UrArm::read_only(&cfg)? } else { UrArm::connect(&cfg)? })
            }
            RobotUrl::Elfin { host, port } => {
                let cfg = ElfinConfig::new(host, port);
                Driver::Elfin(if read_only { ElfinArm::read_only(&cfg)? } else { ElfinArm::connect(&cfg)? })
            }
        })
    }

    /// `connect`, trying again while nothing answers at `url` (a controller still booting, a
    /// twin still starting), for up to `limit`.
    pub fn connect_within(url: RobotUrl, limit: Duration) -> anyhow::Result<Driver> {
        let until = Instant::now() + limit;
        loop {
            match Driver::connect(url, false) {
                Err(e) if Instant::now() < until && unreachable(&e) => std::thread::sleep(Duration::from_millis(200)),
                other => return other,
            }
        }
    }

    fn set_target(&self, q: JointVector) {
        match self {
            Driver::Ur(a) => a.set_target(q),
            Driver::Elfin(a) => a.set_target(q),
        }
    }

    /// The newest joints and when they came.
    fn joints(&self) -> Option<(JointVector, Instant)> {
        match self {
            Driver::Ur(a) => a.state().map(|(s, at)| (s.actual_q, at)),
            Driver::Elfin(a) => a.state().map(|(s, at)| (s.q, at)),
        }
    }

    pub fn fault(&self) -> Option<String> {
        match self {
            Driver::Ur(a) => a.fault(),
            Driver::Elfin(a) => a.fault(),
        }
    }

    /// One line of what the arm says: its modes and joints.
    fn describe(&self) -> Option<String> {
        let joints = |q: &JointVector| q.iter().map(|x| format!("{x:+.5}")).collect::<Vec<_>>().join(" ");
        match self {
            Driver::Ur(a) => a.state().map(|(s, _)| {
                format!(
                    "t {:.3} s  mode {}  safety {}  q [{}] rad",
                    s.timestamp,
                    robot_mode_name(s.robot_mode),
                    safety_mode_name(s.safety_mode),
                    joints(&s.actual_q)
                )
            }),
            Driver::Elfin(a) => a.state().map(|(s, _)| {
                let state = if s.error {
                    format!("error {} ({})", s.error_code, elfin_driver::protocol::code::meaning(s.error_code))
                } else if s.enabled {
                    "enabled".into()
                } else {
                    "disabled".into()
                };
                format!("{state}  electrified {}  q [{}] rad", s.electrified, joints(&s.q))
            }),
        }
    }

    /// How often the arm reports.
    fn period(&self) -> Duration {
        match self {
            Driver::Ur(a) => Duration::from_secs_f64(1.0 / a.frequency),
            Driver::Elfin(a) => a.period,
        }
    }
}

fn unreachable(e: &anyhow::Error) -> bool {
    matches!(e.downcast_ref(), Some(ur_driver::UrError::Connect { .. }))
        || matches!(e.downcast_ref(), Some(elfin_driver::ElfinError::Connect { .. }))
}

/// Connects to `url` read-only and prints what the arm says at its rate until `stop`; the arm is
/// never commanded.
pub fn read_only(url: RobotUrl, stop: &AtomicBool, out: &mut impl std::io::Write) -> anyhow::Result<()> {
    let driver = Driver::connect(url, true)?;
    writeln!(out, "{url}: connected read-only")?;
    let period = driver.period();
    while !stop.load(Ordering::Relaxed) {
        if let Some(f) = driver.fault() {
            anyhow::bail!("{url}: {f}");
        }
        if let Some(line) = driver.describe() {
            writeln!(out, "{line}")?;
        }
        std::thread::sleep(period);
    }
    writeln!(out, "{url}: disconnected")?;
    Ok(())
}

/// A hand: the fingers it extends. The twin's hand, on the bus, is the one there is; a real
/// hand's driver takes the fingers out for an instant and says when they are (see the README).
pub trait Hand {
    fn extend(&mut self, t: Stamp, fingers: Extended) -> anyhow::Result<()>;
}

/// The twin's hand, commanded on `sim/hand/{side}/cmd`; its readings (the left hand's tactile
/// sensor) come with the twin's measurements, which `on_measurement` takes.
pub struct TwinHand {
    bus: Arc<Bus>,
    side: Side,
    seq: u64,
    last: Option<Extended>,
    _meas: transport::Subscription,
}

/// The hand is told again at least this often, so a lost message is not lost for long.
const HAND_REFRESH: u64 = 25;

impl TwinHand {
    pub fn new(
        bus: Arc<Bus>,
        side: Side,
        on_measurement: impl Fn(&ArmMeasurement) + Send + Sync + 'static,
    ) -> anyhow::Result<TwinHand> {
        let sub = bus.on::<ArmMeasurement, _>(&bus.keys().sim_arm_meas(side), move |m, _| on_measurement(&m))?;
        Ok(TwinHand { bus, side, seq: 0, last: None, _meas: sub })
    }
}

impl Hand for TwinHand {
    fn extend(&mut self, t: Stamp, fingers: Extended) -> anyhow::Result<()> {
        self.seq += 1;
        if self.last == Some(fingers) && !self.seq.is_multiple_of(HAND_REFRESH) {
            return Ok(());
        }
        self.last = Some(fingers);
        let cmd = HandCommand::new(self.side, self.seq, t, fingers);
        self.bus.put(&self.bus.keys().sim_hand_cmd(self.side), &cmd)?;
        Ok(())
    }
}

/// A real arm's driver and a hand, as the executor drives them.
pub struct RobotBackend<H: Hand> {
    pub driver: Driver,
    pub hand: H,
    pub clock: PerformanceClock,
}

impl<H: Hand> Backend for RobotBackend<H> {
    fn send(&mut self, t: Stamp, q: &JointVector, fingers: Extended) -> anyhow::Result<()> {
        if self.driver.fault().is_none() {
            self.driver.set_target(*q);
        }
        self.hand.extend(t, fingers)
    }
    fn measured(&self) -> Option<Measured> {
        let (q, at) = self.driver.joints()?;
        let age = Span::from_secs(at.elapsed().as_secs_f64());
        Some(Measured { t: self.clock.now() - age, q })
    }
    fn fault(&self) -> Option<String> {
        self.driver.fault()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_addresses_parse_with_their_default_ports() {
        let ip = |s: &str| s.parse::<IpAddr>().unwrap();
        assert_eq!("ur://10.0.0.2".parse(), Ok(RobotUrl::Ur { host: ip("10.0.0.2"), port: 30004 }));
        assert_eq!("ur://127.0.0.3:40004".parse(), Ok(RobotUrl::Ur { host: ip("127.0.0.3"), port: 40004 }));
        assert_eq!("elfin://192.168.0.10".parse(), Ok(RobotUrl::Elfin { host: ip("192.168.0.10"), port: 10003 }));
        assert_eq!("elfin://[::1]:10003".parse(), Ok(RobotUrl::Elfin { host: ip("::1"), port: 10003 }));
        assert!(matches!("kuka://1.2.3.4".parse::<RobotUrl>(), Err(UrlError::Scheme(_))));
        assert!(matches!("ur://robot.lab".parse::<RobotUrl>(), Err(UrlError::Host(_))));
        assert!(matches!("ur://1.2.3.4:x".parse::<RobotUrl>(), Err(UrlError::Port(_))));
    }
}
