//! The performance on standard ROS 2 topics, in rmw_zenoh's wire format, so that `ros2 topic
//! echo`, RViz and rosbag2 on a ROS 2 machine see it with no ROS 2 on the rig's hosts. The pure
//! parts (type descriptions and hashes, CDR, keys and tokens) and the session that publishes.

pub mod bridge;
pub mod cdr;
pub mod graph;
pub mod msgs;
pub mod types;

pub use bridge::{Bridge, NODE, Publisher, Ros2Error, Settings, unix_now_ns};
pub use graph::{Distro, Qos};
pub use msgs::{Header, JointState, Log, LogLevel, RosMessage, StringMsg, TfMessage, Time, TransformStamped};
