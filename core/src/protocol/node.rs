//! The processes of the system, by name.

use serde::{Deserialize, Serialize};

use crate::robot::Side;

/// The processes of the system; each name is also its binary's name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Node {
    #[serde(rename = "orchestrator")]
    Orchestrator,
    #[serde(rename = "planner-node")]
    Planner,
    #[serde(rename = "vision-node")]
    Vision,
    #[serde(rename = "audio-node")]
    Audio,
    #[serde(rename = "arm-left")]
    ArmLeft,
    #[serde(rename = "arm-right")]
    ArmRight,
    #[serde(rename = "sim-world")]
    Sim,
}

impl Node {
    /// Every process of the system.
    pub const ALL: [Node; 7] =
        [Node::Orchestrator, Node::Planner, Node::Vision, Node::Audio, Node::ArmLeft, Node::ArmRight, Node::Sim];
    /// The nodes `guqin perform` launches on a local stack, in start order.
    pub const STACK: [Node; 6] = [Node::Sim, Node::Vision, Node::Audio, Node::Planner, Node::ArmLeft, Node::ArmRight];

    pub fn name(self) -> &'static str {
        match self {
            Node::Orchestrator => "orchestrator",
            Node::Planner => "planner-node",
            Node::Vision => "vision-node",
            Node::Audio => "audio-node",
            Node::ArmLeft => "arm-left",
            Node::ArmRight => "arm-right",
            Node::Sim => "sim-world",
        }
    }
    /// The binary that runs this node.
    pub fn binary(self) -> &'static str {
        match self {
            Node::Orchestrator => "guqin",
            other => other.name(),
        }
    }
    pub fn from_name(s: &str) -> Option<Node> {
        Node::ALL.into_iter().find(|n| n.name() == s)
    }
    pub fn arm(side: Side) -> Node {
        match side {
            Side::Left => Node::ArmLeft,
            Side::Right => Node::ArmRight,
        }
    }
}

impl std::fmt::Display for Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
