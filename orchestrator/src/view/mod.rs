//! The live views: the Foxglove WebSocket server and the scene it draws, and the ROS 2 topics.
//! Uses no other layer of the orchestrator; the session's recorder feeds them.

pub mod ros2;
pub mod scene;
pub mod server;
