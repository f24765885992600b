//! A Universal Robots arm from a PC: the RTDE client (state at the controller's rate), external
//! control (the PC serves the reverse interface, the controller runs this project's URScript
//! and servoj's every setpoint) and the dashboard. No Zenoh; the executor wires it.

pub mod arm;
pub mod client;
pub mod dashboard;
pub mod reverse;
pub mod rtde;
pub mod script;

pub use arm::{UrArm, UrConfig};
pub use client::{RobotState, RtdeClient};

use std::net::SocketAddr;

#[derive(Debug, thiserror::Error)]
pub enum UrError {
    #[error("cannot reach the UR controller at {addr}: {source}")]
    Connect { addr: SocketAddr, source: std::io::Error },
    #[error("the UR controller at {addr} refused: {reason}")]
    Refused { addr: SocketAddr, reason: String },
    #[error("RTDE from {addr}: {source}")]
    Rtde { addr: SocketAddr, source: rtde::RtdeError },
    #[error("UR dashboard: {0}")]
    Dashboard(String),
    #[error("the UR controller's program did not connect back to {addr} within {waited_s:.1} s")]
    NoProgram { addr: SocketAddr, waited_s: f64 },
    #[error("{0}")]
    Io(std::io::Error),
}
