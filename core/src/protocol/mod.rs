//! The bus protocol: key-expressions, message types and their wire codec.

pub mod codec;
#[cfg(any(test, feature = "fixtures"))]
pub mod fixtures;
pub mod intake;
pub mod keys;
pub mod messages;
pub mod node;
pub mod streaming;

pub use codec::{BinaryMessage, DecodeError, Message, SCHEMA_VERSION, decode, encode};
pub use intake::InvalidSchedule;
pub use keys::{Keys, Node, Service, Side, Topic, TruthTopic};
pub use messages::*;
pub use streaming::{InvalidWindow, Streaming};
