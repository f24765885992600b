//! The messages the bridge publishes, each serialized in its type's field order (`types`).

use crate::cdr::Writer;
use crate::types::{self, MsgType};

/// A message of one of the ROS 2 types in `types`.
pub trait RosMessage {
    const TYPE: &'static MsgType;
    fn write(&self, w: &mut Writer);

    /// The CDR payload, header included.
    fn to_cdr(&self) -> Vec<u8> {
        let mut w = Writer::default();
        self.write(&mut w);
        w.finish()
    }
}

/// builtin_interfaces/Time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the Unix epoch (ROS time); before the epoch is the epoch.
    pub fn from_unix_ns(ns: i64) -> Time {
        let ns = ns.max(0);
        Time { sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX), nanosec: (ns % 1_000_000_000) as u32 }
    }

    fn write(&self, w: &mut Writer) {
        w.i32(self.sec);
        w.u32(self.nanosec);
    }
}

/// std_msgs/Header.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    fn write(&self, w: &mut Writer) {
        self.stamp.write(w);
        w.string(&self.frame_id);
    }
}

/// sensor_msgs/JointState (positions only: the arms report no velocity or effort, and empty
/// sequences say so).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
}

impl RosMessage for JointState {
    const TYPE: &'static MsgType = &types::JOINT_STATE;
    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        w.strings(&self.name);
        w.f64s(&self.position);
        w.f64s(&[]);
        w.f64s(&[]);
    }
}

/// geometry_msgs/TransformStamped: `child_frame_id` in `header.frame_id`, translation in metres,
/// rotation as a unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

/// tf2_msgs/TFMessage.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl RosMessage for TfMessage {
    const TYPE: &'static MsgType = &types::TF_MESSAGE;
    fn write(&self, w: &mut Writer) {
        w.count(self.transforms.len());
        for t in &self.transforms {
            t.header.write(w);
            w.string(&t.child_frame_id);
            t.translation.iter().chain(&t.rotation).for_each(|v| w.f64(*v));
        }
    }
}

/// std_msgs/String.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StringMsg {
    pub data: String,
}

impl RosMessage for StringMsg {
    const TYPE: &'static MsgType = &types::STRING;
    fn write(&self, w: &mut Writer) {
        w.string(&self.data);
    }
}

/// rcl_interfaces/Log severities (the message's constants).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    Debug = 10,
    Info = 20,
    Warn = 30,
    Error = 40,
    Fatal = 50,
}

/// rcl_interfaces/Log: a line of `/rosout`.
#[derive(Debug, Clone, PartialEq)]
pub struct Log {
    pub stamp: Time,
    pub level: LogLevel,
    /// The logger's name.
    pub name: String,
    pub msg: String,
    pub file: String,
    pub function: String,
    pub line: u32,
}

impl RosMessage for Log {
    const TYPE: &'static MsgType = &types::LOG;
    fn write(&self, w: &mut Writer) {
        self.stamp.write(w);
        w.u8(self.level as u8);
        w.string(&self.name);
        w.string(&self.msg);
        w.string(&self.file);
        w.string(&self.function);
        w.u32(self.line);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn le32(b: &[u8], at: usize) -> u32 {
        u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
    }

    #[test]
    fn a_joint_state_lays_out_its_sequences_aligned() {
        let js = JointState {
            header: Header { stamp: Time { sec: 3, nanosec: 4 }, frame_id: String::new() },
            name: vec!["right_j1".into()],
            position: vec![0.5],
        };
        let b = js.to_cdr();
        let body = &b[4..];
        assert_eq!((le32(body, 0), le32(body, 4)), (3, 4));
        assert_eq!(le32(body, 8), 1, "frame_id: the NUL alone");
        assert_eq!(body[12], 0);
        // name: count at 16 (aligned), one string of 9 bytes with its NUL.
        assert_eq!((le32(body, 16), le32(body, 20)), (1, 9));
        assert_eq!(&body[24..33], b"right_j1\0");
        // position: count at 36, the double at 40 (aligned to 8), then two empty sequences.
        assert_eq!(le32(body, 36), 1);
        assert_eq!(&body[40..48], &0.5f64.to_le_bytes());
        assert_eq!((le32(body, 48), le32(body, 52)), (0, 0));
        assert_eq!(body.len(), 56);
    }

    #[test]
    fn a_log_line_carries_its_level_as_one_byte() {
        let log = Log {
            stamp: Time::from_unix_ns(1_500_000_001),
            level: LogLevel::Warn,
            name: "g".into(),
            msg: String::new(),
            file: String::new(),
            function: String::new(),
            line: 9,
        };
        let b = log.to_cdr();
        let body = &b[4..];
        assert_eq!((le32(body, 0), le32(body, 4)), (1, 500_000_001));
        assert_eq!(body[8], 30);
        assert_eq!(le32(body, 12), 2, "name aligned to 4 after the level");
        assert_eq!(le32(body, body.len() - 4), 9);
    }
}
