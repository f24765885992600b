//! rmw_zenoh's names: the distro's type hash, ROS names, the data key expression, the liveliness
//! tokens of the graph, the QoS string in them, the publisher GID and the 33-byte attachment.

use thiserror::Error;

use crate::types::MsgType;

/// Which ROS 2 the other side runs: the type hash part of every key differs, so the two do not
/// interoperate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Distro {
    /// Jazzy and later: RIHS01 type hashes.
    #[default]
    Jazzy,
    /// Humble: no type hashes (`TypeHashNotSupported`).
    Humble,
}

impl Distro {
    pub fn type_hash(self, t: &MsgType) -> String {
        match self {
            Distro::Jazzy => t.rihs01(),
            Distro::Humble => "TypeHashNotSupported".to_owned(),
        }
    }
}

#[derive(Debug, Error, PartialEq)]
pub enum NameError {
    #[error(
        "ROS 2 {what} {name:?} is not a valid ROS name (letters, digits and '_', not starting with a digit, parts separated by '/')"
    )]
    Invalid { what: &'static str, name: String },
}

/// A ROS name part: letters, digits and `_`, not starting with a digit.
fn valid_token(s: &str) -> bool {
    s.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// A node's place in the graph: its domain, namespace and name, as ROS 2 names them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeName {
    domain: u32,
    /// `/` or `/a/b`.
    namespace: String,
    name: String,
}

impl NodeName {
    /// `namespace` with or without its leading `/` (empty or `/` is the root).
    pub fn new(domain: u32, namespace: &str, name: &str) -> Result<NodeName, NameError> {
        let inner = namespace.trim_start_matches('/');
        if !(inner.is_empty() || inner.split('/').all(valid_token)) {
            return Err(NameError::Invalid { what: "namespace", name: namespace.to_owned() });
        }
        if !valid_token(name) {
            return Err(NameError::Invalid { what: "node name", name: name.to_owned() });
        }
        Ok(NodeName { domain, namespace: format!("/{inner}"), name: name.to_owned() })
    }

    pub fn domain(&self) -> u32 {
        self.domain
    }

    /// The fully qualified name of the node's topic `topic` (relative, e.g. `joint_states`).
    pub fn topic(&self, topic: &str) -> Result<String, NameError> {
        if !topic.split('/').all(valid_token) {
            return Err(NameError::Invalid { what: "topic", name: topic.to_owned() });
        }
        Ok(match self.namespace.as_str() {
            "/" => format!("/{topic}"),
            ns => format!("{ns}/{topic}"),
        })
    }

    /// The node's liveliness token (`NN`), for `ros2 node list`.
    pub fn node_token(&self, zid: &str, node_id: u32) -> String {
        let head = self.token_head(zid, node_id, node_id, "NN");
        format!("{head}/{}/{}", mangle(&self.namespace), self.name)
    }

    /// A publisher's liveliness token (`MP`), for `ros2 topic list` and `ros2 topic info`.
    pub fn publisher_token(&self, zid: &str, node_id: u32, entity_id: u32, endpoint: &Endpoint) -> String {
        let head = self.token_head(zid, node_id, entity_id, "MP");
        format!(
            "{head}/{}/{}/{}/{}/{}/{}",
            mangle(&self.namespace),
            self.name,
            mangle(&endpoint.topic),
            endpoint.type_name,
            endpoint.type_hash,
            endpoint.qos.token_part()
        )
    }

    /// `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>`: the default enclave.
    fn token_head(&self, zid: &str, node_id: u32, entity_id: u32, kind: &str) -> String {
        format!("@ros2_lv/{}/{zid}/{node_id}/{entity_id}/{kind}/%", self.domain)
    }
}

/// `/` becomes `%` in a token's parts (the root, `/`, is `%` alone).
fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// What a topic is to a subscriber: its fully qualified name, its type and hash, its QoS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    pub topic: String,
    /// `pkg::msg::dds_::Name_`.
    pub type_name: String,
    pub type_hash: String,
    pub qos: Qos,
}

impl Endpoint {
    pub fn new(node: &NodeName, topic: &str, t: &MsgType, distro: Distro, qos: Qos) -> Result<Endpoint, NameError> {
        Ok(Endpoint { topic: node.topic(topic)?, type_name: t.dds_name(), type_hash: distro.type_hash(t), qos })
    }

    /// `<domain>/<topic without its outer slashes>/<type>/<hash>`: where the samples go.
    pub fn data_key(&self, domain: u32) -> String {
        format!("{domain}/{}/{}/{}", self.topic.trim_matches('/'), self.type_name, self.type_hash)
    }
}

/// The QoS of a publisher, always reliable and keep-last (what the bridge uses).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Transient local: kept for subscribers that join later (`/tf_static`,
    /// `/robot_description`); otherwise volatile.
    pub transient_local: bool,
    pub depth: u32,
}

impl Qos {
    /// rmw_zenoh's compact form: each field empty where it is rmw_zenoh's default (reliable,
    /// volatile, keep last, depth 42, no deadline or lifespan, automatic liveliness).
    pub fn token_part(&self) -> String {
        let durability = if self.transient_local { "1" } else { "" };
        let depth = if self.depth == 42 { String::new() } else { self.depth.to_string() };
        format!(":{durability}:,{depth}:,:,:,,")
    }
}

/// A publisher's GID as rmw_zenoh makes it: XXH3-128 of its liveliness token, low half first,
/// each half little endian.
pub fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

/// The attachment rmw_zenoh requires on every sample (zenoh-ext serialization): the sequence
/// number and the source time (ns since the Unix epoch), little endian, then the GID as a
/// sequence (its length, 16, as one LEB128 byte).
pub fn attachment(sequence: i64, source_ns: i64, gid: &[u8; 16]) -> [u8; 33] {
    let mut a = [0u8; 33];
    a[..8].copy_from_slice(&sequence.to_le_bytes());
    a[8..16].copy_from_slice(&source_ns.to_le_bytes());
    a[16] = 16;
    a[17..].copy_from_slice(gid);
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{JOINT_STATE, STRING, TF_MESSAGE};

    fn root() -> NodeName {
        NodeName::new(0, "/", "guqin").unwrap()
    }

    #[test]
    fn data_keys_follow_rmw_zenohs_design_examples() {
        let chatter =
            Endpoint::new(&root(), "chatter", &STRING, Distro::Jazzy, Qos { transient_local: false, depth: 7 });
        assert_eq!(
            chatter.unwrap().data_key(0),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        let robot1 = NodeName::new(3, "robot1", "guqin").unwrap();
        let e = Endpoint::new(
            &robot1,
            "joint_states",
            &JOINT_STATE,
            Distro::Humble,
            Qos { transient_local: false, depth: 10 },
        );
        assert_eq!(
            e.unwrap().data_key(3),
            "3/robot1/joint_states/sensor_msgs::msg::dds_::JointState_/TypeHashNotSupported"
        );
    }

    #[test]
    fn tokens_have_rmw_zenohs_parts_mangled() {
        // The talker's tokens as a Jazzy rmw_zenoh declares them (design.md), with our zid.
        let talker = NodeName::new(0, "/", "talker").unwrap();
        assert_eq!(talker.node_token("8c4b7a", 0), "@ros2_lv/0/8c4b7a/0/0/NN/%/%/talker");
        let chatter =
            Endpoint::new(&talker, "chatter", &STRING, Distro::Jazzy, Qos { transient_local: false, depth: 7 });
        assert_eq!(
            talker.publisher_token("8c4b7a", 0, 11, &chatter.unwrap()),
            "@ros2_lv/0/8c4b7a/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
        );
        let lab = NodeName::new(5, "/lab/left", "guqin").unwrap();
        let tf = Endpoint::new(&lab, "tf_static", &TF_MESSAGE, Distro::Humble, Qos { transient_local: true, depth: 1 });
        let token = lab.publisher_token("ab", 0, 3, &tf.unwrap());
        assert!(token.starts_with("@ros2_lv/5/ab/0/3/MP/%/%lab%left/guqin/%lab%left%tf_static/"), "{token}");
        assert!(token.ends_with("/TypeHashNotSupported/:1:,1:,:,:,,"), "{token}");
        assert_eq!(token.split('/').count(), 13);
    }

    #[test]
    fn the_qos_part_leaves_rmw_zenohs_defaults_empty() {
        assert_eq!(Qos { transient_local: false, depth: 42 }.token_part(), "::,:,:,:,,");
        assert_eq!(Qos { transient_local: false, depth: 10 }.token_part(), "::,10:,:,:,,");
    }

    #[test]
    fn names_that_ros_refuses_are_refused() {
        for bad in ["1lab", "lab/", "a b", "lab//x"] {
            assert!(NodeName::new(0, bad, "guqin").is_err(), "{bad:?}");
        }
        assert!(NodeName::new(0, "/", "9").is_err());
        assert!(root().topic("joint-states").is_err());
        assert_eq!(NodeName::new(0, "", "n").unwrap().topic("tf").unwrap(), "/tf");
    }

    #[test]
    fn the_attachment_is_33_bytes_in_zenoh_ext_order() {
        let gid = gid("@ros2_lv/0/ab/0/1/MP/%/%/guqin/%tf/x/y/::,:,:,:,,");
        let a = attachment(3, 0x18e8_ac39_2df0_a5dc, &gid);
        assert_eq!(&a[..8], &[3, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(&a[8..16], &[0xdc, 0xa5, 0xf0, 0x2d, 0x39, 0xac, 0xe8, 0x18]);
        assert_eq!(a[16], 0x10);
        assert_eq!(&a[17..], &gid);
    }

    #[test]
    fn the_gid_is_xxh3_128_of_the_token() {
        // XXH3-128 as the reference implementation (Python's `xxhash`) computes it, at each of
        // its input length classes.
        let cases: [(&[u8], u128); 4] = [
            (b"", 0x99aa06d3014798d86001c324468d497f),
            (b"a", 0xa96faf705af16834e6c632b61e964e1f),
            (&[b'x'; 200], 0x062dfbe359870f1a0f7bed28ebd8500d),
            (&[b'y'; 300], 0xa3933e7f9f1e57e0e59d0f1da61c2ee0),
        ];
        for (input, expected) in cases {
            assert_eq!(xxhash_rust::xxh3::xxh3_128(input), expected, "{} bytes", input.len());
        }
        assert_eq!(gid("a"), 0xa96faf705af16834e6c632b61e964e1f_u128.to_le_bytes());
    }
}
