//! The dashboard server (TCP 29999): one line asked, one line answered. Power, brakes, play and
//! stop, and the robot's mode.

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use crate::UrError;

pub const PORT: u16 = 29999;
/// The first line a dashboard server says.
pub const WELCOME: &str = "Connected: Universal Robots Dashboard Server";

pub struct Dashboard {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
}

impl Dashboard {
    pub fn connect(host: std::net::IpAddr, timeout: Duration) -> Result<Dashboard, UrError> {
        let addr = SocketAddr::new(host, PORT);
        let stream = TcpStream::connect_timeout(&addr, timeout).map_err(|e| UrError::Connect { addr, source: e })?;
        stream.set_read_timeout(Some(timeout)).map_err(UrError::Io)?;
        let mut d = Dashboard { reader: BufReader::new(stream.try_clone().map_err(UrError::Io)?), writer: stream };
        let hello = d.line()?;
        if !hello.starts_with(WELCOME) {
            return Err(UrError::Dashboard(format!("{addr} is not a dashboard server: it said {hello:?}")));
        }
        Ok(d)
    }

    fn line(&mut self) -> Result<String, UrError> {
        let mut s = String::new();
        match self.reader.read_line(&mut s) {
            Ok(0) => Err(UrError::Dashboard("the dashboard server closed the connection".into())),
            Ok(_) => Ok(s.trim_end().to_owned()),
            Err(e) => Err(UrError::Io(e)),
        }
    }

    /// Asks `command`, returns the answer.
    pub fn ask(&mut self, command: &str) -> Result<String, UrError> {
        self.writer.write_all(format!("{command}\n").as_bytes()).map_err(UrError::Io)?;
        self.line()
    }

    /// The robot's mode as the dashboard names it (`RUNNING`, `IDLE`, `POWER_OFF`, ...).
    pub fn robot_mode(&mut self) -> Result<String, UrError> {
        let a = self.ask("robotmode")?;
        a.strip_prefix("Robotmode: ")
            .map(str::to_owned)
            .ok_or_else(|| UrError::Dashboard(format!("robotmode answered {a:?}")))
    }

    /// Asks `command` and expects an answer that starts with `expected`.
    fn expect(&mut self, command: &str, expected: &str) -> Result<(), UrError> {
        let a = self.ask(command)?;
        if a.starts_with(expected) { Ok(()) } else { Err(UrError::Dashboard(format!("{command:?} answered {a:?}"))) }
    }

    pub fn power_on(&mut self) -> Result<(), UrError> {
        self.expect("power on", "Powering on")
    }
    pub fn brake_release(&mut self) -> Result<(), UrError> {
        self.expect("brake release", "Brake releasing")
    }
    pub fn play(&mut self) -> Result<(), UrError> {
        self.expect("play", "Starting program")
    }
    pub fn stop(&mut self) -> Result<(), UrError> {
        self.expect("stop", "Stopped")
    }

    /// Powers the arm on and releases its brakes, waiting up to `limit` for `RUNNING`.
    pub fn bring_up(&mut self, limit: Duration) -> Result<(), UrError> {
        let until = Instant::now() + limit;
        if self.robot_mode()? == "POWER_OFF" {
            self.power_on()?;
        }
        loop {
            match self.robot_mode()?.as_str() {
                "RUNNING" => return Ok(()),
                "IDLE" => self.brake_release()?,
                _ => {}
            }
            if Instant::now() > until {
                let mode = self.robot_mode()?;
                return Err(UrError::Dashboard(format!("the robot is {mode}, not RUNNING, after {limit:?}")));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}
