//! Rig configuration (`rigs/*.toml`): where the instrument, the arms and the camera stand, which
//! hand is on which arm, finger geometry, limits, timing and gating parameters.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::geometry::{GuqinModel, Pose};
use crate::robot::Side;
use crate::robot::{ArmModel, JointVector, RobotError, shipped_urdf};
use crate::score::{Extended, Finger};

#[derive(Debug, Error)]
pub enum RigError {
    #[error("cannot read rig {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("rig {path}: {message}")]
    Parse { path: String, message: String },
    #[error("rig {rig}: {side} arm names hand {hand:?}, which the rig does not define")]
    UnknownHand { rig: String, side: Side, hand: String },
    #[error("rig {rig}: no URDF for robot {robot:?} (shipped: ur5, elfin3)")]
    UnknownRobot { rig: String, robot: String },
    #[error("rig {rig}: {side} arm: {source}")]
    Robot { rig: String, side: Side, source: RobotError },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuqinPlacement {
    /// The guqin frame in the world frame, as the rig was set up (the twin perturbs it).
    pub pose: Pose,
    #[serde(flatten)]
    pub model: GuqinModel,
}

/// A pinhole RGB-D camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Camera frame (x right, y down, z forward) in the world frame.
    pub pose: Pose,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// One arm and the hand on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Robot model name; its URDF ships under `robots/`.
    pub robot: String,
    pub base_link: String,
    pub tip_link: String,
    /// Arm base in the world frame.
    pub base: Pose,
    /// Name of a `[hands.*]` entry.
    pub hand: String,
    /// A comfortable configuration the planner and the executors return to.
    pub home: JointVector,
    /// Per-joint acceleration limit, rad/s^2 (URDF carries position and velocity limits).
    pub accel_limit: f64,
    /// Per-joint velocity limits, rad/s, in place of the URDF's (the arm's own, with their
    /// source in the rig file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_limit: Option<JointVector>,
    /// Radius of the capsule around each link for collision checks, metres.
    pub link_radius: f64,
    /// Servo rate of the controller, Hz.
    pub rate_hz: f64,
    /// The arm's real controller (`ur://HOST`, `elfin://HOST`); none: the twin's arm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<String>,
}

/// A finger of a hand model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FingerModel {
    /// Fingertip in the flange frame, metres, with the hand in its working posture.
    pub tip: [f64; 3],
    /// Strings this finger can play (the paper's F(s) read the other way round).
    pub strings: Vec<u8>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandModel {
    pub model: String,
    pub fingers: BTreeMap<Finger, FingerModel>,
    /// The finger carrying the tactile sensor, for a hand that touches strings.
    pub working_finger: Option<Finger>,
    /// Fingertip capsule radius for contact and collision, metres.
    pub tip_radius: f64,
    /// How far a finger other than the extended one is curled back towards the flange, metres.
    pub curl_lift: f64,
    /// The palm as a capsule along the flange's z axis from the flange, for collision checks;
    /// the fingers run from its end to their tips.
    pub palm_length: f64,
    pub palm_radius: f64,
    /// How much longer than the rig's pluck primitive this hand's actuators take for each of its
    /// phases (descend, stroke, retract) when it plucks; 1 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pluck_time_scale: Option<f64>,
}

impl HandModel {
    /// Fingertip of `finger` in the flange frame, with `extended` the fingers the hand plays with.
    pub fn tip_in_flange(&self, finger: Finger, extended: Extended) -> Option<Point3<f64>> {
        let f = self.fingers.get(&finger)?;
        let lift = if extended.contains(finger) { 0.0 } else { self.curl_lift };
        Some(Point3::new(f.tip[0], f.tip[1], f.tip[2] - lift))
    }

    /// Fingertip of `finger` in the world, given the flange pose in the world.
    pub fn tip_in_world(
        &self,
        world_from_flange: &Isometry3<f64>,
        finger: Finger,
        extended: Extended,
    ) -> Option<Point3<f64>> {
        Some(world_from_flange * self.tip_in_flange(finger, extended)?)
    }

    /// How far apart the tips of two fingers are with both out: the widest two strings a
    /// chord's stroke with them can reach, the hand turned so that the line between the tips
    /// crosses the strings.
    pub fn span(&self, a: Finger, b: Finger) -> Option<f64> {
        let both = Extended::of([a, b]);
        Some((self.tip_in_flange(a, both)? - self.tip_in_flange(b, both)?).norm())
    }
}

/// Finger assignment and trajectory weights (paper eq. 6-8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerWeights {
    pub w_r: f64,
    pub w_s: f64,
    pub w_d: f64,
    pub lambda: f64,
}

/// Phase durations and offsets of the right hand's pluck, seconds and metres (string frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PluckPrimitive {
    /// Hover above the string, (dx, dy, dz) in the string frame.
    pub hover: [f64; 3],
    /// Just before the string, on the far side of the stroke.
    pub pre_pluck: [f64; 3],
    /// Through the string: the end of the stroke, below and past the centerline.
    pub pluck: [f64; 3],
    pub retract: [f64; 3],
    /// Hover to pre-pluck, s.
    pub descend_s: f64,
    /// Pre-pluck to the end of the stroke, s; the tip crosses the string half-way, at t_K.
    pub stroke_s: f64,
    pub retract_s: f64,
    /// Where along the string the right hand plucks, fraction u from the yueshan.
    pub u: f64,
    /// The right hand's plucking finger stays at least this far along the string from the left
    /// hand's contact, metres: where the left hand works near the yueshan (hui 1-2), the right
    /// hand plucks nearer the yueshan, as a player's does, down to `u_min`.
    #[serde(default = "default_clear_of_left")]
    pub clear_of_left: f64,
    #[serde(default = "default_u_min")]
    pub u_min: f64,
}

fn default_clear_of_left() -> f64 {
    0.11
}

fn default_u_min() -> f64 {
    0.025
}

impl PluckPrimitive {
    /// The fraction of the string the right hand plucks at, with the left hand at fraction
    /// `left` (None: not on the string) on a string `length` metres long.
    pub fn fraction(&self, left: Option<f64>, length: f64) -> f64 {
        left.map_or(self.u, |x| self.u.min(x - self.clear_of_left / length).max(self.u_min))
    }
}

/// The left hand's touch (harmonic) and press (stopped) primitives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactPrimitive {
    /// Approach point above the hui, string frame.
    pub approach: [f64; 3],
    /// Touch: resting on the string (harmonic), string frame.
    pub touch: [f64; 3],
    /// Press: the string pushed onto the board (stopped), string frame.
    pub press: [f64; 3],
    /// Contact established this long before t_K, s.
    pub contact_lead_s: f64,
    /// A stopped note's press established this long before t_K, s (`contact_lead_s` when
    /// absent): no gate waits for it, and a press made early on a string still ringing sounds
    /// as a note of its own.
    #[serde(default)]
    pub press_lead_s: Option<f64>,
    /// Harmonic contact window after the pluck: d_min <= t_T_off - t_K <= d_max (eq. 10).
    pub hold_min_s: f64,
    pub hold_max_s: f64,
    /// Hold after the pluck the planner commands for a harmonic, s.
    pub hold_s: f64,
    /// Time to approach and to release, s.
    pub approach_s: f64,
    pub release_s: f64,
}

impl ContactPrimitive {
    /// How long before t_K the contact of a stopped (`stopped`) or harmonic event is made, s.
    pub fn lead_s(&self, stopped: bool) -> f64 {
        if stopped { self.press_lead_s.unwrap_or(self.contact_lead_s) } else { self.contact_lead_s }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingConfig {
    /// Time from `perform/start` to the epoch T0, s.
    pub lead_time_s: f64,
    /// Pre-roll before the first onset so arms reach their first hover, s.
    pub preroll_s: f64,
    /// Actuator latency the schedule compensates (command ahead of the wanted contact), s.
    pub actuator_latency_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GatingConfig {
    /// Proprioceptive gate |q_cmd - q_meas|_inf, rad, arm and hand.
    pub eps_arm: f64,
    pub eps_hand: f64,
    /// Tactile force window, raw sensor units.
    pub force_min: f64,
    pub force_max: f64,
    /// Raw reading above which the tactile finger is in contact.
    pub contact_threshold: f64,
}

/// How long a run waits on each answer it needs, s (the rig file's `[waits]`, each with its
/// reason there). Long enough for a loaded host: an answer that comes late but within its wait
/// is reported as slow, with how long it took (`Waited`), not as missing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaitsConfig {
    /// Every node's liveliness token, from its launch (or from joining a running stack).
    pub nodes_up_s: f64,
    /// One camera frame, asked of the camera source by the vision node.
    pub frame_s: f64,
    /// The instrument's geometry from the vision node, once every node is up.
    pub geometry_s: f64,
    /// The planner's schedule.
    pub plan_s: f64,
    /// Every node's acknowledgement of a schedule (of its head, when it is streamed).
    pub schedule_ack_s: f64,
    /// A window's acknowledgement by every node after its put; less than the windows'
    /// lookahead (`protocol::streaming::LOOKAHEAD_S`, checked where windows are put), or the
    /// arms would run out first.
    pub window_ack_s: f64,
    /// The tactile gate's answer past its stroke's command time; the pluck is decided then.
    pub gate_reply_s: f64,
    /// While a host stall is caught up, the stroke's wait for its gate's answer (counted in the
    /// arm's waking time; less than an arm's silence before it is cut off).
    pub gate_catch_up_s: f64,
}

impl WaitsConfig {
    fn check(&self) -> Result<(), String> {
        let all = [
            ("nodes_up_s", self.nodes_up_s),
            ("frame_s", self.frame_s),
            ("geometry_s", self.geometry_s),
            ("plan_s", self.plan_s),
            ("schedule_ack_s", self.schedule_ack_s),
            ("window_ack_s", self.window_ack_s),
            ("gate_reply_s", self.gate_reply_s),
            ("gate_catch_up_s", self.gate_catch_up_s),
        ];
        if let Some((name, v)) = all.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(format!("waits: {name} {v} is not a positive number of seconds"));
        }
        Ok(())
    }
}

/// How long one wait took against what the rig allows it: slow past half of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waited {
    /// The rig's name for the wait, `waits.NAME`.
    pub name: &'static str,
    pub limit_s: f64,
    pub took_s: f64,
}

impl Waited {
    pub fn new(name: &'static str, limit_s: f64, took: std::time::Duration) -> Self {
        Waited { name, limit_s, took_s: took.as_secs_f64() }
    }

    /// Said when the answer came late: how long it took against its wait.
    pub fn slow(&self) -> Option<String> {
        (self.took_s > self.limit_s / 2.0).then(|| self.to_string())
    }
}

impl std::fmt::Display for Waited {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.1} s of the {} s the rig allows (waits.{})", self.took_s, self.limit_s, self.name)
    }
}

/// A whole rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rig {
    pub name: String,
    pub guqin: GuqinPlacement,
    pub camera: CameraConfig,
    pub right: ArmConfig,
    pub left: ArmConfig,
    pub hands: BTreeMap<String, HandModel>,
    pub planner: PlannerWeights,
    pub pluck: PluckPrimitive,
    pub contact: ContactPrimitive,
    pub timing: TimingConfig,
    pub gating: GatingConfig,
    pub waits: WaitsConfig,
    /// What calibration measured on this rig (`guqin perform --primitives FILE`); none in a
    /// rig file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub primitives: Option<crate::primitives::PrimitiveLibrary>,
}

/// Text of the shipped default rig.
pub const DEFAULT_RIG_TOML: &str = include_str!("../../rigs/default.toml");

impl Rig {
    pub fn default_rig() -> Result<Self, RigError> {
        Self::parse(DEFAULT_RIG_TOML, "rigs/default.toml")
    }

    /// The rig at `path`, or the shipped default rig.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, RigError> {
        path.map_or_else(Self::default_rig, Self::load)
    }

    pub fn load(path: &Path) -> Result<Self, RigError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| RigError::Io { path: shown.clone(), source })?;
        Self::parse(&text, &shown)
    }

    pub fn parse(text: &str, path: &str) -> Result<Self, RigError> {
        let rig: Rig =
            toml::from_str(text).map_err(|e| RigError::Parse { path: path.to_owned(), message: e.to_string() })?;
        for side in [Side::Left, Side::Right] {
            rig.hand(side)?;
            rig.arm_model(side)?;
        }
        let c = &rig.contact;
        if !(0.0 <= c.hold_min_s && c.hold_min_s <= c.hold_s && c.hold_s <= c.hold_max_s) {
            let message = format!(
                "contact: hold_s {} outside the contact window hold_min_s {} ..= hold_max_s {}",
                c.hold_s, c.hold_min_s, c.hold_max_s
            );
            return Err(RigError::Parse { path: path.to_owned(), message });
        }
        rig.waits.check().map_err(|message| RigError::Parse { path: path.to_owned(), message })?;
        Ok(rig)
    }

    /// The rig as a rig file (what `parse` reads back).
    pub fn to_toml(&self) -> Result<String, RigError> {
        toml::to_string(self).map_err(|e| RigError::Parse { path: self.name.clone(), message: e.to_string() })
    }

    pub fn arm(&self, side: Side) -> &ArmConfig {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }

    /// The pluck primitive as the right hand plays it: the rig's, its phases stretched by the
    /// hand's `pluck_time_scale`.
    pub fn right_pluck(&self) -> PluckPrimitive {
        let k = self.hand(Side::Right).ok().and_then(|h| h.pluck_time_scale).unwrap_or(1.0);
        PluckPrimitive {
            descend_s: self.pluck.descend_s * k,
            stroke_s: self.pluck.stroke_s * k,
            retract_s: self.pluck.retract_s * k,
            ..self.pluck
        }
    }

    pub fn hand(&self, side: Side) -> Result<&HandModel, RigError> {
        let arm = self.arm(side);
        self.hands.get(&arm.hand).ok_or_else(|| RigError::UnknownHand {
            rig: self.name.clone(),
            side,
            hand: arm.hand.clone(),
        })
    }

    /// The kinematic model of one arm, from its shipped URDF.
    pub fn arm_model(&self, side: Side) -> Result<ArmModel, RigError> {
        let arm = self.arm(side);
        let xml = shipped_urdf(&arm.robot)
            .ok_or_else(|| RigError::UnknownRobot { rig: self.name.clone(), robot: arm.robot.clone() })?;
        let mut model = ArmModel::from_urdf(xml, &arm.base_link, &arm.tip_link).map_err(|source| RigError::Robot {
            rig: self.name.clone(),
            side,
            source,
        })?;
        if let Some(v) = arm.velocity_limit {
            for (limit, v) in model.limits.iter_mut().zip(v) {
                limit.velocity = v;
            }
        }
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rig_written_out_reads_back_the_same() {
        let mut rig = Rig::default_rig().unwrap();
        rig.right.hand = "linker-l20".into();
        assert_eq!(Rig::parse(&rig.to_toml().unwrap(), "written").unwrap(), rig);
    }

    #[test]
    fn a_wait_that_is_not_a_positive_time_is_refused_by_name() {
        let text = DEFAULT_RIG_TOML.replace("geometry_s = 60.0", "geometry_s = 0.0");
        let e = Rig::parse(&text, "r.toml").unwrap_err().to_string();
        assert!(e.contains("waits: geometry_s 0 is not a positive number of seconds"), "{e}");
        let text = DEFAULT_RIG_TOML.replace("[waits]\n", "[waits]\nnever_s = 1.0\n");
        assert!(Rig::parse(&text, "r.toml").is_err(), "an unknown wait");
    }

    #[test]
    fn an_answer_past_half_its_wait_is_slow_and_says_how_long_it_took() {
        let quick = Waited::new("geometry_s", 60.0, std::time::Duration::from_secs(29));
        assert_eq!(quick.slow(), None);
        let slow = Waited::new("geometry_s", 60.0, std::time::Duration::from_millis(34_200));
        assert_eq!(slow.slow().as_deref(), Some("34.2 s of the 60 s the rig allows (waits.geometry_s)"));
    }

    use crate::geometry::GuqinGeometry;
    use crate::instrument::StringId;

    #[test]
    fn default_rig_puts_hands_on_the_right_arms() {
        let rig = Rig::default_rig().unwrap();
        assert_eq!(rig.right.robot, "elfin3");
        assert_eq!(rig.left.robot, "ur5");
        assert_eq!(rig.hand(Side::Right).unwrap().model, "wuji");
        assert_eq!(rig.hand(Side::Left).unwrap().model, "linker-l20");
        assert_eq!(rig.hand(Side::Left).unwrap().working_finger, Some(Finger::Index));
        let r = rig.hand(Side::Right).unwrap();
        assert!(r.fingers.contains_key(&Finger::Index) && r.fingers.contains_key(&Finger::Middle));
        assert!(rig.arm_model(Side::Right).unwrap().within_limits(&rig.right.home));
        assert!(rig.arm_model(Side::Left).unwrap().within_limits(&rig.left.home));
    }

    #[test]
    fn arm_bases_sit_where_their_hands_work() {
        // The Elfin 3 reaches ~0.59 m shoulder to wrist: its base must be near the plucking zone;
        // the UR5 stands beside hui 8-9.
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let world = rig.guqin.pose.iso();
        let pluck = world * g.string(StringId::new(4).unwrap()).at(rig.pluck.u);
        let right = rig.right.base.iso().translation.vector;
        assert!((pluck.coords - right).norm() < 0.45);
        let hui8 = world * g.hui[7];
        let left = rig.left.base.iso().translation.vector;
        assert!((hui8.x - left.x).abs() < 0.15);
    }

    #[test]
    fn rig_errors_are_specific() {
        let broken = DEFAULT_RIG_TOML.replacen("hand = \"wuji\"", "hand = \"nope\"", 1);
        assert!(matches!(Rig::parse(&broken, "x"), Err(RigError::UnknownHand { .. })));
        let broken = DEFAULT_RIG_TOML.replacen("robot = \"ur5\"", "robot = \"kuka\"", 1);
        assert!(matches!(Rig::parse(&broken, "x"), Err(RigError::UnknownRobot { .. })));
        assert!(matches!(Rig::parse("name = 3", "x"), Err(RigError::Parse { .. })));
        let outside = DEFAULT_RIG_TOML.replacen("hold_s = 0.15", "hold_s = 0.05", 1);
        assert!(
            matches!(Rig::parse(&outside, "x"), Err(RigError::Parse { message, .. }) if message.contains("contact window"))
        );
    }
}
