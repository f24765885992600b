//! The live view: the Foxglove WebSocket server and the scene it draws. Uses no other layer of
//! the orchestrator; the session's recorder feeds it.

pub mod scene;
pub mod server;
