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
    /// Queryable: CompileRequest -> Schedule.
    pub fn plan_compile(&self) -> Service<CompileRequest, Schedule> {
        Service::new(self.key("plan/compile"))
    }
    /// Put: the current Schedule.
    pub fn schedule(&self) -> Topic<Schedule> {
        Topic::new(self.key("schedule"))
    }
    /// Queryable on the orchestrator, on the same key: the current Schedule (for a late joiner).
    pub fn schedule_service(&self) -> Service<FrameRequest, Schedule> {
        Service::new(self.key("schedule"))
    }
    /// Put by each node: ScheduleAck once it holds the schedule (or refuses it).
    pub fn ack(&self, node: Node) -> Topic<ScheduleAck> {
        Topic::new(self.key(&format!("ack/{}", node.name())))
    }
    pub fn ack_all(&self) -> Topic<ScheduleAck> {
        Topic::new(self.key("ack/*"))
    }
    /// Queryable on the orchestrator: ClockSyncRequest -> ClockSyncReply.
    pub fn clock_sync(&self) -> Service<ClockSyncRequest, ClockSyncReply> {
        Service::new(self.key("clock/sync"))
    }
    /// Put at 50 Hz: ClockTick.
    pub fn clock_tick(&self) -> Topic<ClockTick> {
        Topic::new(self.key("clock/tick"))
    }
    pub fn perform_start(&self) -> Topic<PerformStart> {
        Topic::new(self.key("perform/start"))
    }
    pub fn perform_abort(&self) -> Topic<PerformAbort> {
        Topic::new(self.key("perform/abort"))
    }
    /// Put: ArmState at the arm's rate.
    pub fn arm_state(&self, side: Side) -> Topic<ArmState> {
        Topic::new(self.key(&format!("arm/{side}/state")))
    }
    /// Put: ArmEvent (phase transitions, gating outcomes).
    pub fn arm_event(&self, side: Side) -> Topic<ArmEvent> {
        Topic::new(self.key(&format!("arm/{side}/event")))
    }
    pub fn arm_event_all(&self) -> Topic<ArmEvent> {
        Topic::new(self.key("arm/*/event"))
    }
    /// Put at 1 kHz by the left arm: TactileSample.
    pub fn tactile(&self) -> Topic<TactileSample> {
        Topic::new(self.key("arm/left/tactile"))
    }
    /// Queryable on the left arm: GateRequest -> GateReply for harmonic event `index`.
    pub fn gate_harmonic(&self, index: usize) -> Service<GateRequest, GateReply> {
        Service::new(self.key(&format!("gate/harmonic/{index}")))
    }
    pub fn gate_harmonic_all(&self) -> Service<GateRequest, GateReply> {
        Service::new(self.key("gate/harmonic/*"))
    }
    /// Query: Ping -> Ping, answered by the left arm at once (the raw round trip).
    pub fn gate_ping(&self) -> Service<Ping, Ping> {
        Service::new(self.key("gate/ping"))
    }
    /// Put: PcmFrame (binary).
    pub fn audio_pcm(&self) -> Topic<PcmFrame> {
        Topic::new(self.key("audio/pcm"))
    }
    /// Put: AcousticEvent.
    pub fn audio_event(&self) -> Topic<AcousticEvent> {
        Topic::new(self.key("audio/event"))
    }
    /// Queryable on the camera source: FrameRequest -> RgbdFrame (binary).
    pub fn vision_frame(&self) -> Service<FrameRequest, RgbdFrame> {
        Service::new(self.key("vision/frame"))
    }
    /// Put: GuqinGeometry.
    pub fn vision_geometry(&self) -> Topic<GuqinGeometry> {
        Topic::new(self.key("vision/geometry"))
    }
    /// Queryable on the same key: FrameRequest -> the GuqinGeometry vision found.
    pub fn vision_geometry_service(&self) -> Service<FrameRequest, GuqinGeometry> {
        Service::new(self.key("vision/geometry"))
    }
    /// Queryable: FrameRequest -> VisionOverlay (binary), the last frame vision looked at with
    /// what it found drawn on it.
    pub fn vision_overlay(&self) -> Service<FrameRequest, VisionOverlay> {
        Service::new(self.key("vision/overlay"))
    }
    /// Joint setpoints to the twin's controller: ArmCommand.
    pub fn sim_arm_cmd(&self, side: Side) -> Topic<ArmCommand> {
        Topic::new(self.key(&format!("sim/arm/{side}/cmd")))
    }
    /// Measured joints from the twin's controller: ArmMeasurement.
    pub fn sim_arm_meas(&self, side: Side) -> Topic<ArmMeasurement> {
        Topic::new(self.key(&format!("sim/arm/{side}/meas")))
    }
    /// Ground truth for accuracy measurements only: `sim/truth/{topic}`.
    fn sim_truth(&self, topic: TruthTopic) -> String {
        self.key(&format!("sim/truth/{}", topic.name()))
    }
    /// The twin's perturbed instrument (truth).
    pub fn sim_truth_geometry(&self) -> Topic<GuqinGeometry> {
        Topic::new(self.sim_truth(TruthTopic::Geometry))
    }
    /// Every string excitation with its time and pitch (truth).
    pub fn sim_truth_excitation(&self) -> Topic<TruthExcitation> {
        Topic::new(self.sim_truth(TruthTopic::Excitation))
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
            ("plan/compile", self.plan_compile().into()),
            ("schedule", self.schedule().into()),
            ("ack", self.ack_all().into()),
            ("clock/sync", self.clock_sync().into()),
            ("clock/tick", self.clock_tick().into()),
            ("perform/start", self.perform_start().into()),
            ("perform/abort", self.perform_abort().into()),
            ("arm/left/state", self.arm_state(Side::Left).into()),
            ("arm/right/state", self.arm_state(Side::Right).into()),
            ("arm/*/event", self.arm_event_all().into()),
            ("arm/left/tactile", self.tactile().into()),
            ("gate/harmonic/*", self.gate_harmonic_all().into()),
            ("gate/ping", self.gate_ping().into()),
            ("audio/pcm", self.audio_pcm().into()),
            ("audio/event", self.audio_event().into()),
            ("vision/frame", self.vision_frame().into()),
            ("vision/geometry", self.vision_geometry().into()),
            ("vision/overlay", self.vision_overlay().into()),
            ("sim/arm/left/cmd", self.sim_arm_cmd(Side::Left).into()),
            ("sim/arm/right/cmd", self.sim_arm_cmd(Side::Right).into()),
            ("sim/arm/left/meas", self.sim_arm_meas(Side::Left).into()),
            ("sim/arm/right/meas", self.sim_arm_meas(Side::Right).into()),
            ("sim/truth/**", self.sim_truth_all()),
            ("alive/*", self.alive_all()),
        ]
    }

    /// What `node` puts (and may delete), for access control: its own keys, nothing else.
    /// Queries, replies and subscriptions are not listed: every node of the rig may make them.
    pub fn puts_of(&self, node: Node) -> Vec<String> {
        match node {
            Node::Orchestrator => vec![self.schedule().into(), self.key("perform/**"), self.key("clock/**")],
            Node::Planner => Vec::new(),
            Node::Vision => vec![self.key("vision/**")],
            Node::Audio => vec![self.audio_event().into(), self.audio_pcm().into(), self.ack(node).into()],
            Node::ArmLeft | Node::ArmRight => {
                let side = if node == Node::ArmLeft { Side::Left } else { Side::Right };
                vec![self.key(&format!("arm/{side}/**")), self.ack(node).into(), self.sim_arm_cmd(side).into()]
            }
            Node::Sim => vec![self.audio_pcm().into(), self.key("sim/arm/*/meas"), self.sim_truth_all()],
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
