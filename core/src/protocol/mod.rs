//! The bus protocol: key-expressions, message types and their wire codec.

pub mod codec;
pub mod keys;
pub mod messages;

pub use codec::{BinaryMessage, DecodeError, Message, SCHEMA_VERSION, decode, encode};
pub use keys::{Keys, Node, Side, TruthTopic};
pub use messages::*;
