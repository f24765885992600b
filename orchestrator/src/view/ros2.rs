//! What a ROS 2 machine sees of the performance (`guqin perform --ros2`): the recording's data as
//! standard messages on the bridge's topics, built on the recorder's thread like the Foxglove
//! view, so never on a node's real-time path. Frames and joints are named as in the URDF on
//! `/robot_description` (`scene::urdf`); stamps are ROS time (the Unix epoch).
//!
//! Topics (in the bridge's namespace): `/joint_states` (each arm's measured joints, one message
//! per arm state), `/tf` (every link of an arm from its base by forward kinematics), `/tf_static`
//! (both arm bases and the guqin frame vision located, in the world; transient local),
//! `/robot_description` (transient local), `/rosout` (the recording's `/log` lines) and
//! `/events` (std_msgs/String, one JSON object per commanded pluck, heard note and scored event:
//! `EventJson`).

use audio::eval::{EventOutcome, Outcome};
use guqin_core::clock::{Clock, MonotonicClock, Stamp};
use guqin_core::protocol::{AcousticEvent, AcousticKind, ScheduledEvent, Side};
use nalgebra::Isometry3;
use ros2_bridge::{
    Bridge, Header, JointState, Log, LogLevel, Publisher, Qos, StringMsg, TfMessage, Time, TransformStamped,
};
use serde_json::json;

use super::scene;

/// A frame and where it is in its parent.
pub struct Frame {
    pub parent: String,
    pub child: String,
    pub pose: Isometry3<f64>,
}

/// Volatile topics keep the depth ROS 2's own publishers of them use; the latched ones their
/// last message.
const fn volatile(depth: u32) -> Qos {
    Qos { transient_local: false, depth }
}
const LATCHED: Qos = Qos { transient_local: true, depth: 1 };

/// The bridge's publishers, and the offset from the performance clock to ROS time.
pub struct Feed {
    joints: Publisher<JointState>,
    tf: Publisher<TfMessage>,
    tf_static: Publisher<TfMessage>,
    robot: Publisher<StringMsg>,
    rosout: Publisher<Log>,
    events: Publisher<StringMsg>,
    /// ROS time minus the performance clock, ns.
    unix_offset_ns: i64,
    /// The world poses of the arm bases, and of the guqin once located.
    bases: Vec<Frame>,
    failures: u64,
    _bridge: Bridge,
}

impl Feed {
    /// Declares the topics and publishes the robot and the arm bases at once, for tools that
    /// start before the instrument is located.
    pub fn start(mut bridge: Bridge, urdf: String, bases: Vec<Frame>) -> anyhow::Result<Feed> {
        let mut feed = Feed {
            joints: bridge.publisher("joint_states", volatile(10))?,
            tf: bridge.publisher("tf", volatile(100))?,
            tf_static: bridge.publisher("tf_static", LATCHED)?,
            robot: bridge.publisher("robot_description", LATCHED)?,
            rosout: bridge.publisher("rosout", volatile(1000))?,
            events: bridge.publisher("events", volatile(100))?,
            unix_offset_ns: ros2_bridge::unix_now_ns() - MonotonicClock.now().0,
            bases,
            failures: 0,
            _bridge: bridge,
        };
        let robot = StringMsg { data: urdf };
        feed.send(|f| f.robot.publish(&robot));
        feed.statics(None, MonotonicClock.now());
        Ok(feed)
    }

    fn time(&self, at: Stamp) -> Time {
        Time::from_unix_ns(at.0.saturating_add(self.unix_offset_ns))
    }

    /// A failed put is logged and the recording goes on: the ROS 2 side is a spectator.
    fn send(&mut self, put: impl FnOnce(&mut Feed) -> Result<(), ros2_bridge::Ros2Error>) {
        if let Err(e) = put(self) {
            self.failures += 1;
            if self.failures <= 10 || self.failures.is_power_of_two() {
                tracing::warn!(error = %e, count = self.failures, "a ROS 2 message was not published");
            }
        }
    }

    fn transforms(&self, frames: &[Frame], at: Stamp) -> TfMessage {
        let stamp = self.time(at);
        let transforms = frames
            .iter()
            .map(|f| {
                let (t, q) = (f.pose.translation.vector, f.pose.rotation);
                TransformStamped {
                    header: Header { stamp, frame_id: f.parent.clone() },
                    child_frame_id: f.child.clone(),
                    translation: [t.x, t.y, t.z],
                    rotation: [q.i, q.j, q.k, q.w],
                }
            })
            .collect();
        TfMessage { transforms }
    }

    /// `/tf_static`: the bases and, once located, the guqin; each message holds them all, since
    /// a late subscriber gets the last one only.
    fn statics(&mut self, guqin: Option<&Isometry3<f64>>, at: Stamp) {
        let mut msg = self.transforms(&self.bases, at);
        if let Some(pose) = guqin {
            let located = Frame { parent: "world".into(), child: GUQIN_FRAME.into(), pose: *pose };
            msg.transforms.extend(self.transforms(&[located], at).transforms);
        }
        self.send(|f| f.tf_static.publish(&msg));
    }

    /// The guqin where vision located it (the world from the guqin frame).
    pub fn located(&mut self, world_from_guqin: &Isometry3<f64>, at: Stamp) {
        self.statics(Some(world_from_guqin), at);
    }

    /// One arm state: its joints, named as in the URDF, and its links from its base.
    pub fn arm(&mut self, names: Vec<String>, q: &[f64], links: &[Frame], at: Stamp) {
        let joints = JointState {
            header: Header { stamp: self.time(at), frame_id: String::new() },
            name: names,
            position: q.to_vec(),
        };
        let tf = self.transforms(links, at);
        self.send(|f| f.joints.publish(&joints));
        self.send(|f| f.tf.publish(&tf));
    }

    /// A line of the run's log.
    pub fn log(&mut self, level: LogLevel, message: &str, at: Stamp) {
        let log = Log {
            stamp: self.time(at),
            level,
            name: ros2_bridge::NODE.into(),
            msg: message.to_owned(),
            file: String::new(),
            function: String::new(),
            line: 0,
        };
        self.send(|f| f.rosout.publish(&log));
    }

    fn event(&mut self, mut event: serde_json::Value, at: Stamp) {
        event["stamp"] = json!({ "sec": self.time(at).sec, "nanosec": self.time(at).nanosec });
        let msg = StringMsg { data: event.to_string() };
        self.send(|f| f.events.publish(&msg));
    }

    /// The right hand began the pluck of `event`.
    pub fn commanded(&mut self, event: &ScheduledEvent, at: Stamp) {
        let notes: Vec<_> =
            event.notes().map(|(s, a, _)| json!({ "string": u8::from(s), "articulation": a.mode_name() })).collect();
        self.event(json!({ "kind": "commanded", "event": event.index, "notes": notes }), at);
    }

    /// The audio node heard a note (or a slide arrive at one).
    pub fn heard(&mut self, heard: &AcousticEvent, at: Stamp) {
        let event = json!({
            "kind": "heard",
            "string": heard.string.map(u8::from),
            "f0_hz": heard.f0_hz,
            "slide": heard.kind == AcousticKind::Slide,
        });
        self.event(event, at);
    }

    /// A scored trial: each event's outcome.
    pub fn scored(&mut self, outcomes: &[EventOutcome], at: Stamp) {
        for o in outcomes {
            let kind = match o.outcome {
                Outcome::Correct => "correct",
                Outcome::Wrong => "wrong",
                Outcome::Unmatched => "missed",
            };
            let event = json!({
                "kind": kind,
                "event": o.index,
                "string": u8::from(o.string),
                "slide": o.slide,
                "onset_error_ms": o.onset_error_ms,
                "pitch_error_cents": o.pitch_error_cents,
            });
            self.event(event, at);
        }
    }
}

/// The guqin's frame on `/tf_static`, child of `world`.
pub const GUQIN_FRAME: &str = "guqin";

/// The world poses of both arms' bases, as the rig places them.
pub fn bases(rig: &guqin_core::rig::Rig) -> Vec<Frame> {
    [Side::Right, Side::Left]
        .map(|side| Frame { parent: "world".into(), child: scene::base_frame(side), pose: rig.arm(side).base.iso() })
        .into()
}
