//! A Han's Robot Elfin from a PC over its TCP command protocol (port 10003): strict request /
//! reply lockstep, start-up to the ready state, and servo streaming by StartServo + PushServoJ
//! at the servo period. No Zenoh; the executor wires it.

pub mod arm;
pub mod protocol;

pub use arm::{ElfinArm, ElfinConfig, ElfinState};

use std::net::SocketAddr;

#[derive(Debug, thiserror::Error)]
pub enum ElfinError {
    #[error("cannot reach the Elfin controller at {addr}: {source}")]
    Connect { addr: SocketAddr, source: std::io::Error },
    #[error("the Elfin controller at {addr}: {source}")]
    Io { addr: SocketAddr, source: std::io::Error },
    #[error("the Elfin controller at {addr} answered garbage: {source}")]
    Protocol { addr: SocketAddr, source: protocol::ProtocolError },
    #[error("the Elfin controller answered {got:?} to {asked}")]
    WrongReply { asked: String, got: String },
    #[error("the Elfin controller refused {command}: error {code} ({})", protocol::code::meaning(*code))]
    Fail { command: String, code: i32 },
    #[error("the Elfin controller answered {command} with {values:?}, not what it means")]
    Values { command: String, values: Vec<String> },
    #[error("the Elfin is not ready after {waited_s:.1} s: state machine at {fsm}")]
    NotReady { fsm: i32, waited_s: f64 },
}
