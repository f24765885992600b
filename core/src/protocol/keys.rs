//! Every key-expression of the system (DESIGN.md section 3), built from the rig name. No other
//! crate spells a key.

use std::marker::PhantomData;

use thiserror::Error;

use super::messages::*;
use crate::geometry::GuqinGeometry;

pub use super::node::Node;
pub use crate::robot::Side;

/// A key-expression and the message put on it: a put or a subscription of another message on
/// it does not compile (`transport::Bus` takes these, not strings).
pub struct Topic<M> {
    key: String,
    _message: PhantomData<fn() -> M>,
}

/// A queryable key-expression with its request and its reply.
pub struct Service<Q, R> {
    key: String,
    _exchange: PhantomData<fn(Q) -> R>,
}

/// What both kinds of key share: the expression itself, shown and compared as a string.
macro_rules! key_expression {
    ($name:ident < $($p:ident),* >, $marker:ident) => {
        impl<$($p),*> $name<$($p),*> {
            fn new(key: String) -> Self {
                $name { key, $marker: PhantomData }
            }
            pub fn as_str(&self) -> &str {
                &self.key
            }
        }
        impl<$($p),*> std::ops::Deref for $name<$($p),*> {
            type Target = str;
            fn deref(&self) -> &str {
                &self.key
            }
        }
        impl<$($p),*> std::fmt::Display for $name<$($p),*> {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(&self.key)
            }
        }
        impl<$($p),*> std::fmt::Debug for $name<$($p),*> {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "{}({:?})", stringify!($name), self.key)
            }
        }
        impl<$($p),*> Clone for $name<$($p),*> {
            fn clone(&self) -> Self {
                Self::new(self.key.clone())
            }
        }
        impl<$($p),*> PartialEq<&str> for $name<$($p),*> {
            fn eq(&self, other: &&str) -> bool {
                self.key == *other
            }
        }
        impl<$($p),*> From<$name<$($p),*>> for String {
            fn from(k: $name<$($p),*>) -> String {
                k.key
            }
        }
    };
}

key_expression!(Topic<M>, _message);
key_expression!(Service<Q, R>, _exchange);

#[derive(Debug, Error, PartialEq)]
#[error("rig name {0:?} is not usable in a key-expression (letters, digits, '-' and '_' only)")]
pub struct BadRigName(pub String);

/// The key space of one rig: `guqin/{rig}/...`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

/// The root of every key of the system: `guqin/{rig}/...`.
const ROOT: &str = "guqin/";

/// Whether `key` is one of this system's (of any rig), e.g. a recorded channel to replay.
pub fn is_system_key(key: &str) -> bool {
    key.starts_with(ROOT)
}

impl Keys {
    pub fn new(rig: &str) -> Result<Self, BadRigName> {
        let ok = !rig.is_empty() && rig.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok { Ok(Keys { prefix: format!("{ROOT}{rig}") }) } else { Err(BadRigName(rig.to_owned())) }
    }

    /// The rig's name.
    pub fn rig(&self) -> &str {
        self.prefix.strip_prefix(ROOT).unwrap_or(&self.prefix)
    }

    fn key(&self, rest: &str) -> String {
        format!("{}/{rest}", self.prefix)
    }

    /// Everything of this rig: `guqin/{rig}/**`.
    pub fn all(&self) -> String {
        self.key("**")
    }
    /// Ground truth for accuracy measurements only: `sim/truth/{topic}`.
    #[cfg(test)]
    fn sim_truth(&self, topic: TruthTopic) -> String {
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
    /// What `node` puts (and may delete), for access control: its own keys, nothing else.
    /// Queries, replies and subscriptions are not listed: every node of the rig may make them.
    pub fn puts_of(&self, node: Node) -> Vec<String> {
        match node {
            Node::Orchestrator => vec![
                self.schedule().into(),
                self.schedule_window().into(),
                self.key("perform/**"),
                self.key("clock/**"),
            ],
            Node::Planner => Vec::new(),
            Node::Vision => vec![self.key("vision/**")],
            Node::Audio => vec![self.audio_event().into(), self.audio_pcm().into(), self.ack(node).into()],
            Node::ArmLeft | Node::ArmRight => {
                let side = if node == Node::ArmLeft { Side::Left } else { Side::Right };
                vec![
                    self.key(&format!("arm/{side}/**")),
                    self.ack(node).into(),
                    self.sim_arm_cmd(side).into(),
                    self.sim_hand_cmd(side).into(),
                ]
            }
            Node::Sim => vec![self.audio_pcm().into(), self.key("sim/arm/*/meas"), self.sim_truth_all()],
        }
    }

    /// The part of a key after `guqin/{rig}/`, for display.
    pub fn relative<'a>(&self, key: &'a str) -> &'a str {
        key.strip_prefix(&self.prefix).and_then(|k| k.strip_prefix('/')).unwrap_or(key)
    }
}

/// A key method called with each value of its one argument's kind (or with none).
macro_rules! every {
    ($keys:ident, $name:ident,) => {
        vec![String::from($keys.$name())]
    };
    ($keys:ident, $name:ident, Node) => {
        Node::ALL.map(|n| String::from($keys.$name(n))).to_vec()
    };
    ($keys:ident, $name:ident, Side) => {
        [Side::Left, Side::Right].map(|s| String::from($keys.$name(s))).to_vec()
    };
    ($keys:ident, $name:ident, usize) => {
        vec![String::from($keys.$name(1))]
    };
}

/// Each typed key of the rig, defined once: the method that builds it, with its message (or its
/// request and reply), and the rows it gives `Keys::table` (`guqin keys`), with each row's
/// arguments.
macro_rules! keys {
    ($(
        $(#[doc = $doc:literal])*
        $name:ident($($arg:ident: $ty:ident),*) -> $kind:ident<$($m:ty),+> = $path:expr;
        table [$($row:literal $(($($rarg:expr),*))?),*];
    )*) => {
        impl Keys {
            $(
                $(#[doc = $doc])*
                pub fn $name(&self $(, $arg: $ty)*) -> $kind<$($m),+> {
                    $kind::new(self.key(&$path))
                }
            )*

            /// Every key-expression a method here builds, each with an argument of every
            /// kind it takes (each node, each side, event 1): what the design page must name.
            pub fn every(&self) -> Vec<String> {
                let mut keys = vec![self.all(), self.sim_truth_all(), self.alive_all()];
                keys.extend(Node::ALL.map(|n| self.alive(n)));
                $(keys.extend(every!(self, $name, $($ty)*));)*
                keys
            }

            /// Every key-expression with a name, for tools outside Rust: the rows the keys'
            /// definitions give, between the rig's whole space and the liveliness tokens.
            pub fn table(&self) -> Vec<(&'static str, String)> {
                let mut rows = vec![("all", self.all())];
                $($(rows.push(($row, self.$name($($($rarg),*)?).into()));)*)*
                rows.push(("sim/truth/**", self.sim_truth_all()));
                rows.push(("alive/*", self.alive_all()));
                rows
            }
        }
    };
}

keys! {
    /// Queryable: CompileRequest -> Schedule.
    plan_compile() -> Service<CompileRequest, Schedule> = "plan/compile";
    table ["plan/compile"];
    /// Put: the current Schedule, or the head of one streamed in windows.
    schedule() -> Topic<Schedule> = "schedule";
    table ["schedule"];
    /// Put ahead of the clock while a performance runs: each ScheduleWindow after the head.
    schedule_window() -> Topic<ScheduleWindow> = "schedule/window";
    table ["schedule/window"];
    /// Queryable on the orchestrator, on the same key: the current Schedule (for a late joiner).
    schedule_service() -> Service<FrameRequest, Schedule> = "schedule";
    table [];
    /// Put by each node: ScheduleAck once it holds the schedule (or refuses it).
    ack(node: Node) -> Topic<ScheduleAck> = format!("ack/{}", node.name());
    table [];
    ack_all() -> Topic<ScheduleAck> = "ack/*";
    table ["ack"];
    /// Queryable on the orchestrator: ClockSyncRequest -> ClockSyncReply.
    clock_sync() -> Service<ClockSyncRequest, ClockSyncReply> = "clock/sync";
    table ["clock/sync"];
    /// Put at 50 Hz: ClockTick.
    clock_tick() -> Topic<ClockTick> = "clock/tick";
    table ["clock/tick"];
    perform_start() -> Topic<PerformStart> = "perform/start";
    table ["perform/start"];
    perform_abort() -> Topic<PerformAbort> = "perform/abort";
    table ["perform/abort"];
    /// Put: ArmState at the arm's rate.
    arm_state(side: Side) -> Topic<ArmState> = format!("arm/{side}/state");
    table ["arm/left/state" (Side::Left), "arm/right/state" (Side::Right)];
    /// Put: ArmEvent (phase transitions, gating outcomes).
    arm_event(side: Side) -> Topic<ArmEvent> = format!("arm/{side}/event");
    table [];
    arm_event_all() -> Topic<ArmEvent> = "arm/*/event";
    table ["arm/*/event"];
    /// Put at 1 kHz by the left arm: TactileSample.
    tactile() -> Topic<TactileSample> = "arm/left/tactile";
    table ["arm/left/tactile"];
    /// Queryable on the left arm: GateRequest -> GateReply for harmonic event `index`.
    gate_harmonic(index: usize) -> Service<GateRequest, GateReply> = format!("gate/harmonic/{index}");
    table [];
    gate_harmonic_all() -> Service<GateRequest, GateReply> = "gate/harmonic/*";
    table ["gate/harmonic/*"];
    /// Query: Ping -> Ping, answered by the left arm at once (the raw round trip).
    gate_ping() -> Service<Ping, Ping> = "gate/ping";
    table ["gate/ping"];
    /// Put: PcmFrame (binary).
    audio_pcm() -> Topic<PcmFrame> = "audio/pcm";
    table ["audio/pcm"];
    /// Put: AcousticEvent.
    audio_event() -> Topic<AcousticEvent> = "audio/event";
    table ["audio/event"];
    /// Queryable on the camera source: FrameRequest -> RgbdFrame (binary).
    vision_frame() -> Service<FrameRequest, RgbdFrame> = "vision/frame";
    table ["vision/frame"];
    /// Put: GuqinGeometry.
    vision_geometry() -> Topic<GuqinGeometry> = "vision/geometry";
    table ["vision/geometry"];
    /// Queryable on the same key: FrameRequest -> the GuqinGeometry vision found.
    vision_geometry_service() -> Service<FrameRequest, GuqinGeometry> = "vision/geometry";
    table [];
    /// Queryable: FrameRequest -> VisionOverlay (binary), the last frame vision looked at with
    /// what it found drawn on it.
    vision_overlay() -> Service<FrameRequest, VisionOverlay> = "vision/overlay";
    table ["vision/overlay"];
    /// Joint setpoints to the twin's controller: ArmCommand.
    sim_arm_cmd(side: Side) -> Topic<ArmCommand> = format!("sim/arm/{side}/cmd");
    table ["sim/arm/left/cmd" (Side::Left), "sim/arm/right/cmd" (Side::Right)];
    /// The fingers to the twin's hand, when the arm is on its own protocol: HandCommand.
    sim_hand_cmd(side: Side) -> Topic<HandCommand> = format!("sim/hand/{side}/cmd");
    table ["sim/hand/left/cmd" (Side::Left), "sim/hand/right/cmd" (Side::Right)];
    /// Measured joints from the twin's controller: ArmMeasurement.
    sim_arm_meas(side: Side) -> Topic<ArmMeasurement> = format!("sim/arm/{side}/meas");
    table ["sim/arm/left/meas" (Side::Left), "sim/arm/right/meas" (Side::Right)];
    /// The twin's perturbed instrument (truth, for accuracy measurements only).
    sim_truth_geometry() -> Topic<GuqinGeometry> = format!("sim/truth/{}", TruthTopic::Geometry.name());
    table [];
    /// Every string excitation with its time and pitch (truth).
    sim_truth_excitation() -> Topic<TruthExcitation> = format!("sim/truth/{}", TruthTopic::Excitation.name());
    table [];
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
        assert_eq!(k.schedule_window(), "guqin/default/schedule/window");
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
