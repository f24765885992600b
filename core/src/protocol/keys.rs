//! Every key-expression of the system (DESIGN.md section 3), built from the rig name. No other
//! crate spells a key.

use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use crate::robot::Side;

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
        [Node::Orchestrator, Node::Planner, Node::Vision, Node::Audio, Node::ArmLeft, Node::ArmRight, Node::Sim]
            .into_iter()
            .find(|n| n.name() == s)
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

#[derive(Debug, Error, PartialEq)]
#[error("rig name {0:?} is not usable in a key-expression (letters, digits, '-' and '_' only)")]
pub struct BadRigName(pub String);

/// The key space of one rig: `guqin/{rig}/...`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    pub fn new(rig: &str) -> Result<Self, BadRigName> {
        let ok = !rig.is_empty() && rig.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok { Ok(Keys { prefix: format!("guqin/{rig}") }) } else { Err(BadRigName(rig.to_owned())) }
    }

    /// The rig's name.
    pub fn rig(&self) -> &str {
        self.prefix.strip_prefix("guqin/").unwrap_or(&self.prefix)
    }

    fn key(&self, rest: &str) -> String {
        format!("{}/{rest}", self.prefix)
    }

    /// Everything of this rig: `guqin/{rig}/**`.
    pub fn all(&self) -> String {
        self.key("**")
    }
    /// Queryable: CompileRequest -> Schedule.
    pub fn plan_compile(&self) -> String {
        self.key("plan/compile")
    }
    /// Put + queryable: the current Schedule.
    pub fn schedule(&self) -> String {
        self.key("schedule")
    }
    /// Put by each node: ScheduleAck once it holds the schedule.
    pub fn ack(&self, node: Node) -> String {
        self.key(&format!("ack/{}", node.name()))
    }
    pub fn ack_all(&self) -> String {
        self.key("ack/*")
    }
    /// Queryable on the orchestrator: ClockSyncRequest -> ClockSyncReply.
    pub fn clock_sync(&self) -> String {
        self.key("clock/sync")
    }
    /// Put at 50 Hz: ClockTick.
    pub fn clock_tick(&self) -> String {
        self.key("clock/tick")
    }
    pub fn perform_start(&self) -> String {
        self.key("perform/start")
    }
    pub fn perform_abort(&self) -> String {
        self.key("perform/abort")
    }
    /// Put: ArmState at the arm's rate.
    pub fn arm_state(&self, side: Side) -> String {
        self.key(&format!("arm/{side}/state"))
    }
    /// Put: ArmEvent (phase transitions, gating outcomes).
    pub fn arm_event(&self, side: Side) -> String {
        self.key(&format!("arm/{side}/event"))
    }
    pub fn arm_event_all(&self) -> String {
        self.key("arm/*/event")
    }
    /// Put at 1 kHz by the left arm: TactileSample.
    pub fn tactile(&self) -> String {
        self.key("arm/left/tactile")
    }
    /// Queryable on the left arm: GateRequest -> GateReply for harmonic event `index`.
    pub fn gate_harmonic(&self, index: usize) -> String {
        self.key(&format!("gate/harmonic/{index}"))
    }
    pub fn gate_harmonic_all(&self) -> String {
        self.key("gate/harmonic/*")
    }
    /// Query: Ping -> Ping, answered by the left arm at once (the raw round trip).
    pub fn gate_ping(&self) -> String {
        self.key("gate/ping")
    }
    /// Put: PcmFrame (binary).
    pub fn audio_pcm(&self) -> String {
        self.key("audio/pcm")
    }
    /// Put: AcousticEvent.
    pub fn audio_event(&self) -> String {
        self.key("audio/event")
    }
    /// Queryable on the camera source: FrameRequest -> RgbdFrame (binary).
    pub fn vision_frame(&self) -> String {
        self.key("vision/frame")
    }
    /// Put + queryable: GuqinGeometry.
    pub fn vision_geometry(&self) -> String {
        self.key("vision/geometry")
    }
    /// Queryable: FrameRequest -> VisionOverlay (binary), the last frame vision looked at with
    /// what it found drawn on it.
    pub fn vision_overlay(&self) -> String {
        self.key("vision/overlay")
    }
    /// Joint setpoints to the twin's controller: ArmCommand.
    pub fn sim_arm_cmd(&self, side: Side) -> String {
        self.key(&format!("sim/arm/{side}/cmd"))
    }
    /// Measured joints from the twin's controller: ArmMeasurement.
    pub fn sim_arm_meas(&self, side: Side) -> String {
        self.key(&format!("sim/arm/{side}/meas"))
    }
    /// Ground truth for accuracy measurements only: `sim/truth/{topic}`.
    pub fn sim_truth(&self, topic: TruthTopic) -> String {
        self.key(&format!("sim/truth/{}", topic.name()))
    }
    pub fn sim_truth_all(&self) -> String {
        self.key("sim/truth/**")
    }
    /// Liveliness token of a node.
    pub fn alive(&self, node: Node) -> String {
        self.key(&format!("alive/{}", node.name()))
    }
    pub fn alive_all(&self) -> String {
        self.key("alive/*")
    }
    /// The node a liveliness key belongs to.
    pub fn node_of_alive(&self, key: &str) -> Option<Node> {
        key.strip_prefix(&self.key("alive/")).and_then(Node::from_name)
    }
    /// Every key-expression with a name, for tools outside Rust.
    pub fn table(&self) -> Vec<(&'static str, String)> {
        vec![
            ("all", self.all()),
            ("plan/compile", self.plan_compile()),
            ("schedule", self.schedule()),
            ("ack", self.ack_all()),
            ("clock/sync", self.clock_sync()),
            ("clock/tick", self.clock_tick()),
            ("perform/start", self.perform_start()),
            ("perform/abort", self.perform_abort()),
            ("arm/left/state", self.arm_state(Side::Left)),
            ("arm/right/state", self.arm_state(Side::Right)),
            ("arm/*/event", self.arm_event_all()),
            ("arm/left/tactile", self.tactile()),
            ("gate/harmonic/*", self.gate_harmonic_all()),
            ("gate/ping", self.gate_ping()),
            ("audio/pcm", self.audio_pcm()),
            ("audio/event", self.audio_event()),
            ("vision/frame", self.vision_frame()),
            ("vision/geometry", self.vision_geometry()),
            ("vision/overlay", self.vision_overlay()),
            ("sim/arm/left/cmd", self.sim_arm_cmd(Side::Left)),
            ("sim/arm/right/cmd", self.sim_arm_cmd(Side::Right)),
            ("sim/arm/left/meas", self.sim_arm_meas(Side::Left)),
            ("sim/arm/right/meas", self.sim_arm_meas(Side::Right)),
            ("sim/truth/**", self.sim_truth_all()),
            ("alive/*", self.alive_all()),
        ]
    }

    /// What `node` puts (and may delete), for access control: its own keys, nothing else.
    /// Queries, replies and subscriptions are not listed: every node of the rig may make them.
    pub fn puts_of(&self, node: Node) -> Vec<String> {
        match node {
            Node::Orchestrator => vec![self.schedule(), self.key("perform/**"), self.key("clock/**")],
            Node::Planner => Vec::new(),
            Node::Vision => vec![self.key("vision/**")],
            Node::Audio => vec![self.audio_event(), self.audio_pcm(), self.ack(node)],
            Node::ArmLeft | Node::ArmRight => {
                let side = if node == Node::ArmLeft { Side::Left } else { Side::Right };
                vec![self.key(&format!("arm/{side}/**")), self.ack(node), self.sim_arm_cmd(side)]
            }
            Node::Sim => vec![self.audio_pcm(), self.key("sim/arm/*/meas"), self.sim_truth_all()],
        }
    }

    /// The part of a key after `guqin/{rig}/`, for display.
    pub fn relative<'a>(&self, key: &'a str) -> &'a str {
        key.strip_prefix(&self.prefix).and_then(|k| k.strip_prefix('/')).unwrap_or(key)
    }
}

/// What the twin publishes as ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TruthTopic {
    /// TruthGeometry: the perturbed instrument.
    Geometry,
    /// Excitation: every string excitation with its time and pitch.
    Excitation,
}

impl TruthTopic {
    pub fn name(self) -> &'static str {
        match self {
            TruthTopic::Geometry => "geometry",
            TruthTopic::Excitation => "excitation",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_design_table() {
        let k = Keys::new("default").unwrap();
        assert_eq!(k.plan_compile(), "guqin/default/plan/compile");
        assert_eq!(k.schedule(), "guqin/default/schedule");
        assert_eq!(k.clock_sync(), "guqin/default/clock/sync");
        assert_eq!(k.clock_tick(), "guqin/default/clock/tick");
        assert_eq!(k.perform_start(), "guqin/default/perform/start");
        assert_eq!(k.perform_abort(), "guqin/default/perform/abort");
        assert_eq!(k.arm_state(Side::Left), "guqin/default/arm/left/state");
        assert_eq!(k.arm_event(Side::Right), "guqin/default/arm/right/event");
        assert_eq!(k.tactile(), "guqin/default/arm/left/tactile");
        assert_eq!(k.gate_harmonic(12), "guqin/default/gate/harmonic/12");
        assert_eq!(k.audio_pcm(), "guqin/default/audio/pcm");
        assert_eq!(k.audio_event(), "guqin/default/audio/event");
        assert_eq!(k.vision_frame(), "guqin/default/vision/frame");
        assert_eq!(k.vision_geometry(), "guqin/default/vision/geometry");
        assert_eq!(k.sim_arm_cmd(Side::Left), "guqin/default/sim/arm/left/cmd");
        assert_eq!(k.sim_arm_meas(Side::Right), "guqin/default/sim/arm/right/meas");
        assert_eq!(k.sim_truth(TruthTopic::Excitation), "guqin/default/sim/truth/excitation");
        assert_eq!(k.alive(Node::ArmLeft), "guqin/default/alive/arm-left");
        assert_eq!(k.all(), "guqin/default/**");
    }

    #[test]
    fn rig_names_are_checked_and_alive_keys_parse_back() {
        assert!(Keys::new("lab-2_b").is_ok());
        for bad in ["", "a/b", "a*", "x y", "$"] {
            assert!(Keys::new(bad).is_err(), "{bad:?}");
        }
        let k = Keys::new("lab").unwrap();
        for n in Node::STACK {
            assert_eq!(k.node_of_alive(&k.alive(n)), Some(n));
            assert_eq!(Node::from_name(n.name()), Some(n));
        }
        assert_eq!(k.node_of_alive("guqin/other/alive/arm-left"), None);
        assert_eq!(k.relative("guqin/lab/audio/event"), "audio/event");
    }
}
