//! The ROS 2 message types the bridge publishes, described as rosidl describes them, and their
//! RIHS01 type hashes computed from those descriptions (REP 2011), as rosidl computes them.

use sha2::{Digest, Sha256};

/// A field's element type, with the number rosidl's `FieldType` gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Base {
    Uint8,
    Int32,
    Uint32,
    Float64,
    String,
    Nested(&'static MsgType),
}

impl Base {
    fn type_id(self) -> u32 {
        match self {
            Base::Nested(_) => 1,
            Base::Uint8 => 3,
            Base::Int32 => 6,
            Base::Uint32 => 7,
            Base::Float64 => 11,
            Base::String => 17,
        }
    }
}

/// One field: its name, its element type, and whether it is an unbounded sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    pub base: Base,
    pub sequence: bool,
}

const fn field(name: &'static str, base: Base) -> Field {
    Field { name, base, sequence: false }
}

const fn sequence(name: &'static str, base: Base) -> Field {
    Field { name, base, sequence: true }
}

/// A message type: `package/msg/name` and its fields in declaration order (constants are not
/// fields and take no part in the hash).
#[derive(Debug, PartialEq, Eq)]
pub struct MsgType {
    pub package: &'static str,
    pub name: &'static str,
    pub fields: &'static [Field],
}

impl MsgType {
    /// `sensor_msgs/msg/JointState`: the name in type descriptions and `ros2 topic list`.
    pub fn ros_name(&self) -> String {
        format!("{}/msg/{}", self.package, self.name)
    }

    /// `sensor_msgs::msg::dds_::JointState_`: the name in rmw_zenoh's keys and tokens.
    pub fn dds_name(&self) -> String {
        format!("{}::msg::dds_::{}_", self.package, self.name)
    }

    /// The RIHS01 hash, `RIHS01_` and 64 lowercase hex digits.
    pub fn rihs01(&self) -> String {
        let digest = Sha256::digest(self.hashable_description().as_bytes());
        let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
        format!("RIHS01_{hex}")
    }

    /// The JSON text that is hashed: Python's `json.dumps` of rosidl's hashable description
    /// (separators `", "` and `": "`, keys in the order built, every referenced type once,
    /// sorted by name). Every name here is ASCII, so no escaping arises.
    fn hashable_description(&self) -> String {
        let mut referenced: Vec<&MsgType> = Vec::new();
        self.collect_nested(&mut referenced);
        referenced.sort_by_key(|t| t.ros_name());
        let described: Vec<String> = referenced.iter().map(|t| t.description()).collect();
        format!(
            "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
            self.description(),
            described.join(", ")
        )
    }

    fn description(&self) -> String {
        let fields: Vec<String> = self
            .fields
            .iter()
            .map(|f| {
                let offset = if f.sequence { 144 } else { 0 };
                let nested = match f.base {
                    Base::Nested(t) => t.ros_name(),
                    _ => String::new(),
                };
                format!(
                    "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \"{nested}\"}}}}",
                    f.name,
                    f.base.type_id() + offset
                )
            })
            .collect();
        format!("{{\"type_name\": \"{}\", \"fields\": [{}]}}", self.ros_name(), fields.join(", "))
    }

    fn collect_nested(&self, into: &mut Vec<&'static MsgType>) {
        for f in self.fields {
            if let Base::Nested(t) = f.base
                && !into.contains(&t)
            {
                into.push(t);
                t.collect_nested(into);
            }
        }
    }
}

pub static TIME: MsgType = MsgType {
    package: "builtin_interfaces",
    name: "Time",
    fields: &[field("sec", Base::Int32), field("nanosec", Base::Uint32)],
};

pub static HEADER: MsgType = MsgType {
    package: "std_msgs",
    name: "Header",
    fields: &[field("stamp", Base::Nested(&TIME)), field("frame_id", Base::String)],
};

pub static STRING: MsgType = MsgType { package: "std_msgs", name: "String", fields: &[field("data", Base::String)] };

pub static JOINT_STATE: MsgType = MsgType {
    package: "sensor_msgs",
    name: "JointState",
    fields: &[
        field("header", Base::Nested(&HEADER)),
        sequence("name", Base::String),
        sequence("position", Base::Float64),
        sequence("velocity", Base::Float64),
        sequence("effort", Base::Float64),
    ],
};

pub static VECTOR3: MsgType = MsgType {
    package: "geometry_msgs",
    name: "Vector3",
    fields: &[field("x", Base::Float64), field("y", Base::Float64), field("z", Base::Float64)],
};

pub static QUATERNION: MsgType = MsgType {
    package: "geometry_msgs",
    name: "Quaternion",
    fields: &[
        field("x", Base::Float64),
        field("y", Base::Float64),
        field("z", Base::Float64),
        field("w", Base::Float64),
    ],
};

pub static TRANSFORM: MsgType = MsgType {
    package: "geometry_msgs",
    name: "Transform",
    fields: &[field("translation", Base::Nested(&VECTOR3)), field("rotation", Base::Nested(&QUATERNION))],
};

pub static TRANSFORM_STAMPED: MsgType = MsgType {
    package: "geometry_msgs",
    name: "TransformStamped",
    fields: &[
        field("header", Base::Nested(&HEADER)),
        field("child_frame_id", Base::String),
        field("transform", Base::Nested(&TRANSFORM)),
    ],
};

pub static TF_MESSAGE: MsgType = MsgType {
    package: "tf2_msgs",
    name: "TFMessage",
    fields: &[sequence("transforms", Base::Nested(&TRANSFORM_STAMPED))],
};

pub static LOG: MsgType = MsgType {
    package: "rcl_interfaces",
    name: "Log",
    fields: &[
        field("stamp", Base::Nested(&TIME)),
        field("level", Base::Uint8),
        field("name", Base::String),
        field("msg", Base::String),
        field("file", Base::String),
        field("function", Base::String),
        field("line", Base::Uint32),
    ],
};

#[cfg(test)]
mod tests {
    use super::*;

    /// The hashes ROS 2 Jazzy's own generated code carries for these types (rosidl's
    /// `*__type_description` output, `TYPE_HASH` constants), which `rosbags`' Jazzy store
    /// computes too.
    #[test]
    fn hashes_are_those_ros_2_jazzy_publishes() {
        let published = [
            (&TIME, "b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"),
            (&HEADER, "f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"),
            (&STRING, "df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"),
            (&JOINT_STATE, "a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"),
            (&TRANSFORM_STAMPED, "0a241f87d04668d94099cbb5ba11691d5ad32c2f29682e4eb5653424bd275206"),
            (&TRANSFORM, "beb83fbe698636351461f6f35d1abb20010c43d55374d81bd041f1ba2581fddc"),
            (&VECTOR3, "cc12fe83e4c02719f1ce8070bfd14aecd40f75a96696a67a2a1f37f7dbb0765d"),
            (&QUATERNION, "8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684"),
            (&TF_MESSAGE, "e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"),
            (&LOG, "e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac"),
        ];
        for (t, hash) in published {
            assert_eq!(t.rihs01(), format!("RIHS01_{hash}"), "{}", t.ros_name());
        }
    }

    #[test]
    fn a_changed_field_changes_the_hash() {
        static RENAMED: MsgType =
            MsgType { package: "std_msgs", name: "String", fields: &[field("text", Base::String)] };
        assert_ne!(RENAMED.rihs01(), STRING.rihs01());
    }

    #[test]
    fn names_take_the_ros_and_the_dds_forms() {
        assert_eq!(JOINT_STATE.ros_name(), "sensor_msgs/msg/JointState");
        assert_eq!(TF_MESSAGE.dds_name(), "tf2_msgs::msg::dds_::TFMessage_");
        // Each referenced type once, even when reached twice (Header and Time through
        // TransformStamped).
        let text = TF_MESSAGE.hashable_description();
        assert_eq!(text.matches("\"type_name\": \"builtin_interfaces/msg/Time\"").count(), 1);
    }
}
