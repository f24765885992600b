//! Every message that crosses the bus. Control messages are JSON (see `codec`); PCM and RGB-D
//! frames are binary with a JSON header.

use serde::{Deserialize, Serialize};

use super::codec::{BinaryMessage, DecodeError, Message, decode_binary, encode_binary};
use super::node::Node;
use crate::clock::{Span, Stamp};
use crate::geometry::GuqinGeometry;
use crate::instrument::{Articulation, StringId, Tuning};
use crate::ornament::Ornaments;
use crate::rig::{CameraConfig, Rig};
use crate::robot::JointVector;
use crate::robot::Side;
use crate::score::{Extended, Finger, Score};

macro_rules! message {
    ($($t:ty => $name:literal),* $(,)?) => {
        $(impl Message for $t { const TYPE: &'static str = $name; })*
        /// The `type` tag of every JSON message, for tools that decode whatever arrives.
        pub const MESSAGE_TYPES: &[&str] = &[$($name),*];
    };
}

message! {
    CompileRequest => "compile_request",
    PlanFailure => "plan_failure",
    Schedule => "schedule",
    ScheduleWindow => "schedule_window",
    ScheduleAck => "schedule_ack",
    ClockSyncRequest => "clock_sync_request",
    ClockSyncReply => "clock_sync_reply",
    ClockTick => "clock_tick",
    PerformStart => "perform_start",
    PerformAbort => "perform_abort",
    ArmState => "arm_state",
    ArmEvent => "arm_event",
    TactileSample => "tactile_sample",
    GateRequest => "gate_request",
    GateReply => "gate_reply",
    Ping => "ping",
    AcousticEvent => "acoustic_event",
    FrameRequest => "frame_request",
    GuqinGeometry => "guqin_geometry",
    ArmCommand => "arm_command",
    HandCommand => "hand_command",
    ArmMeasurement => "arm_measurement",
    TruthExcitation => "truth_excitation",
    PcmHeader => "pcm_frame",
    RgbdHeader => "rgbd_frame",
    OverlayHeader => "vision_overlay",
}

/// Orchestrator -> planner: everything the pure planner needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompileRequest {
    pub score: Score,
    pub rig: Rig,
    pub geometry: GuqinGeometry,
}

/// Planner -> orchestrator when a score cannot be planned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanFailure {
    /// The event the failure is about, 1-based, if any.
    pub event: Option<usize>,
    pub message: String,
}

/// A phase of a hand's state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Idle,
    // Right hand.
    Hover,
    PrePluck,
    Pluck,
    Retract,
    // Left hand.
    Approach,
    Touch,
    Hold,
    Release,
    Press,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Idle => "idle",
            Phase::Hover => "hover",
            Phase::PrePluck => "pre-pluck",
            Phase::Pluck => "pluck",
            Phase::Retract => "retract",
            Phase::Approach => "approach",
            Phase::Touch => "touch",
            Phase::Hold => "hold",
            Phase::Release => "release",
            Phase::Press => "press",
        }
    }
}

/// JSON has no NaN or infinity: serde_json writes them as null. The schedule's numbers read
/// null back as NaN, so that a non-finite value arrives and `Schedule::validate` names it
/// instead of the whole message being dropped undecoded.
pub(super) mod non_finite {
    use serde::{Deserialize, Deserializer};

    pub fn f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    pub fn samples<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<super::JointVector>, D::Error> {
        let q = Vec::<[Option<f64>; 6]>::deserialize(d)?;
        Ok(q.into_iter().map(|s| s.map(|v| v.unwrap_or(f64::NAN))).collect())
    }
}

/// One phase of one event on one arm, in seconds after the epoch T0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhaseSpan {
    pub event: usize,
    pub phase: Phase,
    #[serde(deserialize_with = "non_finite::f64")]
    pub start_s: f64,
    #[serde(deserialize_with = "non_finite::f64")]
    pub end_s: f64,
    /// The finger the hand extends during this phase.
    pub finger: Option<Finger>,
    /// The second finger out during a chord's stroke.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub with: Option<Finger>,
}

impl PhaseSpan {
    /// The fingers the hand has out during this phase.
    pub fn extended(&self) -> Extended {
        Extended::of(self.finger.into_iter().chain(self.with))
    }
}

/// A joint trajectory sampled at the arm's servo rate, with the phases laid over it.
///
/// Samples are commands: sample k is sent at `start_s + k / rate_hz` and the arm reaches it
/// about `latency_s` later. Phases are in arm time (when the arm is there).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmTrajectory {
    pub side: Side,
    #[serde(deserialize_with = "non_finite::f64")]
    pub rate_hz: f64,
    /// Command time of sample 0, seconds after T0 (negative during the pre-roll).
    #[serde(deserialize_with = "non_finite::f64")]
    pub start_s: f64,
    /// How far commands lead the arm (actuator latency the plan compensates), s.
    #[serde(deserialize_with = "non_finite::f64")]
    pub latency_s: f64,
    #[serde(deserialize_with = "non_finite::samples")]
    pub q: Vec<JointVector>,
    pub phases: Vec<PhaseSpan>,
}

impl ArmTrajectory {
    pub fn end_s(&self) -> f64 {
        self.start_s + self.q.len().saturating_sub(1) as f64 / self.rate_hz
    }

    /// Joint positions at `t` seconds after T0, linearly interpolated, held at the ends.
    pub fn sample(&self, t: f64) -> Option<JointVector> {
        let last = self.q.len().checked_sub(1)?;
        let x = ((t - self.start_s) * self.rate_hz).clamp(0.0, last as f64);
        let i = (x.floor() as usize).min(last);
        let j = (i + 1).min(last);
        let w = x - i as f64;
        Some(std::array::from_fn(|k| self.q[i][k] * (1.0 - w) + self.q[j][k] * w))
    }

    /// The command that makes the arm be at its planned pose at arm time `t`.
    pub fn command_for(&self, t: f64) -> Option<JointVector> {
        self.sample(t - self.latency_s)
    }

    /// The phase span active at arm time `t`, if any.
    pub fn phase_at(&self, t: f64) -> Option<&PhaseSpan> {
        self.phases.iter().find(|p| t >= p.start_s && t < p.end_s)
    }
}

/// Which bound of the feasibility constraint (DESIGN.md section 4) set an onset gap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Bound {
    /// kappa * tau_i: the score's own timing.
    Score,
    RightArm,
    LeftArm,
    /// The last event: nothing follows.
    Last,
}

impl std::fmt::Display for Bound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Bound::Score => "score's timing",
            Bound::RightArm => "right arm's pluck cycle",
            Bound::LeftArm => "left arm's contact window and travel",
            Bound::Last => "last event",
        })
    }
}

/// A limited quantity of a joint's motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    Position,
    Velocity,
    Acceleration,
}

impl Quantity {
    pub fn unit(self) -> &'static str {
        match self {
            Quantity::Position => "rad",
            Quantity::Velocity => "rad/s",
            Quantity::Acceleration => "rad/s^2",
        }
    }
}

impl std::fmt::Display for Quantity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Quantity::Position => "position",
            Quantity::Velocity => "velocity",
            Quantity::Acceleration => "acceleration",
        })
    }
}

/// The joint limit that sets an arm's travel between two events: the joint (1-based) whose
/// time-optimal motion is the longest, and whether its velocity or acceleration limit binds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct JointLimit {
    pub joint: u8,
    pub quantity: Quantity,
}

impl std::fmt::Display for JointLimit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "joint {} {}", self.joint, self.quantity)
    }
}

/// The left hand's contact around one pluck, seconds after T0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactWindow {
    pub on_s: f64,
    pub off_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduledEvent {
    pub index: usize,
    pub string: StringId,
    #[serde(flatten)]
    pub articulation: Articulation,
    /// The left hand's ornaments on this stopped note, in performance time (the score's times
    /// scaled by kappa); the vibrato sways in whole cycles within the contact window.
    #[serde(default, skip_serializing_if = "Ornaments::is_empty")]
    pub ornaments: Ornaments,
    pub score_finger: Finger,
    /// The working finger the planner assigned (paper eq. 6).
    pub finger: Finger,
    /// Pluck onset t_K, seconds after T0: the moment the fingertip crosses the string.
    #[serde(deserialize_with = "non_finite::f64")]
    pub t_k: f64,
    /// Fundamental the event should sound, Hz, from the score's tuning.
    pub expected_f0: f64,
    pub contact: Option<ContactWindow>,
    pub binding: Bound,
    /// When an arm binds: the joint limit that sets its travel to the next event.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub binding_limit: Option<JointLimit>,
    /// Closed-form IK branch code of each arm's configuration on the string (bit 2 shoulder,
    /// bit 1 elbow, bit 0 wrist); None for an arm not touching the string or solved numerically.
    #[serde(default)]
    pub right_branch: Option<u8>,
    #[serde(default)]
    pub left_branch: Option<u8>,
    /// Smallest clearance between bodies while this event's phases run, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clearance_m: Option<f64>,
    /// A chord's second string, sounded by a second finger in the same stroke.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub with: Option<ScheduledChordNote>,
}

/// The second note of a chord's stroke.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScheduledChordNote {
    pub string: StringId,
    #[serde(flatten)]
    pub articulation: Articulation,
    pub score_finger: Option<Finger>,
    pub finger: Finger,
    pub expected_f0: f64,
}

impl ScheduledEvent {
    /// The strings this event sounds, each with its articulation and the fundamental it should
    /// sound: its own, then a chord's other.
    pub fn notes(&self) -> impl Iterator<Item = (StringId, Articulation, f64)> + '_ {
        std::iter::once((self.string, self.articulation, self.expected_f0))
            .chain(self.with.map(|w| (w.string, w.articulation, w.expected_f0)))
    }
    /// Whether the pluck waits for the left hand's gate: a harmonic on either string.
    pub fn harmonic(&self) -> bool {
        let harmonic = |a: &Articulation| matches!(a, Articulation::Harmonic { .. });
        harmonic(&self.articulation) || self.with.is_some_and(|w| harmonic(&w.articulation))
    }
}

/// The compiled, executable plan of one performance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    pub id: u64,
    pub version: u32,
    pub title: String,
    pub rig: String,
    pub tuning: Tuning,
    pub kappa: f64,
    pub events: Vec<ScheduledEvent>,
    pub right: ArmTrajectory,
    pub left: ArmTrajectory,
    /// End of the last motion, seconds after T0.
    pub duration_s: f64,
    /// The smallest distance between two bodies over the plan, when collisions were checked.
    pub clearance: Option<Clearance>,
    /// On a head put ahead of a performance: what the windows after it bring (`streaming`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub streamed: Option<Streamed>,
}

/// The closest approach of two bodies over a plan (arm links, hand parts, guqin body, table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Clearance {
    pub distance_m: f64,
    /// When, seconds after T0 (arm time).
    pub t_s: f64,
    pub bodies: [String; 2],
}

impl Schedule {
    pub fn trajectory(&self, side: Side) -> &ArmTrajectory {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
}

/// How much of a schedule its head does not hold: what the windows after it bring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Streamed {
    /// Windows after the head, numbered 1, 2, ...
    pub windows: u32,
    /// The whole schedule's events.
    pub events: usize,
    /// The whole trajectory's samples, right arm and left arm.
    pub right_samples: usize,
    pub left_samples: usize,
}

impl Streamed {
    pub fn samples(&self, side: Side) -> usize {
        match side {
            Side::Right => self.right_samples,
            Side::Left => self.left_samples,
        }
    }
}

/// One arm's share of a window: samples from `first` (an index into the whole trajectory) on,
/// and the phases of the window's events.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryPart {
    pub first: usize,
    #[serde(deserialize_with = "non_finite::samples")]
    pub q: Vec<JointVector>,
    pub phases: Vec<PhaseSpan>,
}

/// Window `index` of schedule `schedule_id`, put for run `run_id` ahead of its clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduleWindow {
    pub schedule_id: u64,
    pub run_id: String,
    pub index: u32,
    pub events: Vec<ScheduledEvent>,
    pub right: TrajectoryPart,
    pub left: TrajectoryPart,
}

impl ScheduleWindow {
    pub fn part(&self, side: Side) -> &TrajectoryPart {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
}

/// A node's answer to schedule `schedule_id`: it holds it and is ready to perform it, or it
/// refused it (`Schedule::validate`'s reason) and keeps what it held before.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduleAck {
    pub node: Node,
    pub schedule_id: u64,
    /// The window answered; None for the schedule (or its head).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refused: Option<String>,
}

impl ScheduleAck {
    /// `node`'s answer to window `window`: taken, or refused with the reason.
    pub fn of_window(node: Node, window: &ScheduleWindow, taken: Result<(), impl std::fmt::Display>) -> Self {
        let refused = taken.err().map(|e| e.to_string());
        ScheduleAck { node, schedule_id: window.schedule_id, window: Some(window.index), refused }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClockSyncRequest {
    /// The client's local clock when it sent the request, ns.
    pub client_ns: Stamp,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClockSyncReply {
    pub client_ns: Stamp,
    /// The performance clock when the orchestrator answered, ns.
    pub server_ns: Stamp,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClockTick {
    pub seq: u64,
    /// Performance clock, ns.
    pub t_ns: Stamp,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerformStart {
    pub run_id: String,
    pub schedule_id: u64,
    /// T0 on the performance clock, ns.
    pub epoch_ns: Stamp,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerformAbort {
    pub run_id: String,
    pub reason: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmState {
    pub side: Side,
    pub t_ns: Stamp,
    pub q_cmd: JointVector,
    pub q_meas: JointVector,
    pub phase: Phase,
    pub event: Option<usize>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ArmEventKind {
    /// A phase began.
    Phase { phase: Phase },
    /// The left hand's tactile reading validated contact (t_T_on).
    Contact { force: f64 },
    /// The left hand left the string (t_T_off).
    ContactEnd,
    /// The right hand's gate opened: pluck released, `latency_ns` after the left arm decided.
    GateOpen { latency_ns: Span },
    /// A raw query round trip to the left arm (`gate/ping`), measured beside the gates.
    QueryRtt { rtt_ns: Span },
    /// No validated contact by the deadline: the pluck was skipped.
    GatedOut { reason: String },
    /// Proprioceptive gate: the arm was this far (rad, worst joint) from its command when an
    /// event's active phase was due, so the event's contact or pluck was skipped.
    Unsettled { deviation_rad: f64 },
    /// The executor stopped the schedule and is leaving the strings (see `Retracted`).
    SafetyStop { reason: String },
    /// After a safety stop: the hand is off the strings, this long after the stop (the arm
    /// then goes home).
    Retracted { after_ms: f64 },
    /// A command outside the joint limits was withheld (a safety violation).
    LimitViolation { joint: usize, value: f64 },
    /// The last event of the schedule is done.
    Finished,
    /// The arm's command-to-motion delay over the schedule, as the executor measured it from
    /// its commands and the joints measured back (`executor::delay`), and the measurements it
    /// rests on; sent with `Finished` when the arm moved enough to tell.
    Delay { delay_ns: Span, measurements: u32 },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmEvent {
    pub side: Side,
    pub t_ns: Stamp,
    pub event: Option<usize>,
    #[serde(flatten)]
    pub kind: ArmEventKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TactileSample {
    pub t_ns: Stamp,
    /// Raw sensor units.
    pub raw: f64,
    /// The reading less the sensor's baseline (tared while the fingertip was off the string),
    /// raw units: what the gate judges.
    pub force: f64,
    pub contact: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GateRequest {
    pub event: usize,
    /// The pluck onset the right arm is about to release, performance clock, ns.
    pub t_k_ns: Stamp,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GateReply {
    pub event: usize,
    /// Validated contact onset t_T_on, performance clock, ns.
    pub contact_ns: Stamp,
    pub force: f64,
    /// When the left arm decided: the contact validated with the request in hand, ns.
    pub decided_ns: Stamp,
}

/// A raw query round trip (`gate/ping`), the yardstick of the gate's latency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ping {
    pub seq: u64,
}

/// z^A = (t_on, string, f0, L, SNR) (paper eq. 12), and a note reached by a slide (a pitch
/// change without an onset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AcousticEvent {
    /// Onset on the performance clock, ns; for a slide, when the pitch arrived at its note.
    pub t_on_ns: Stamp,
    #[serde(default)]
    pub kind: AcousticKind,
    /// Identified string, `None` when no string's expected pitch is within tolerance.
    pub string: Option<StringId>,
    pub f0_hz: f64,
    pub confidence: f64,
    pub loudness_dbfs: f64,
    pub snr_db: f64,
}

/// How a heard note began.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum AcousticKind {
    /// A pluck's onset.
    #[default]
    Onset,
    /// The left hand slid the ringing string to a new note: its loudness and SNR are the
    /// string's as it arrived.
    Slide,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct FrameRequest {}

/// The fingers a hand extends from the instant `t_ns` on, for a hand apart from its arm's
/// controller (an arm on its own protocol, the twin's hand on the bus).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandCommand {
    pub side: Side,
    pub seq: u64,
    pub t_ns: Stamp,
    pub finger: Option<Finger>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub with: Option<Finger>,
}

impl HandCommand {
    pub fn new(side: Side, seq: u64, t_ns: Stamp, fingers: Extended) -> HandCommand {
        let mut out = fingers.iter();
        HandCommand { side, seq, t_ns, finger: out.next(), with: out.next() }
    }

    pub fn extended(&self) -> Extended {
        Extended::of(self.finger.into_iter().chain(self.with))
    }
}

/// Joint setpoint for a controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmCommand {
    pub side: Side,
    pub seq: u64,
    pub t_ns: Stamp,
    pub q: JointVector,
    /// The finger the hand extends (the others are curled).
    pub finger: Option<Finger>,
    /// A second finger out, for a chord's stroke.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub with: Option<Finger>,
}

impl ArmCommand {
    /// Setpoint `seq` of `side` for the instant `t_ns`, with `fingers` out (a chord's two, the
    /// thumb's first).
    pub fn new(side: Side, seq: u64, t_ns: Stamp, q: JointVector, fingers: Extended) -> ArmCommand {
        let mut out = fingers.iter();
        ArmCommand { side, seq, t_ns, q, finger: out.next(), with: out.next() }
    }

    /// The fingers the hand has out.
    pub fn extended(&self) -> Extended {
        Extended::of(self.finger.into_iter().chain(self.with))
    }
}

/// Measured joints from a controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmMeasurement {
    pub side: Side,
    pub t_ns: Stamp,
    pub q: JointVector,
    pub finger: Option<Finger>,
    /// Raw reading of the hand's tactile sensor, if it has one.
    pub tactile_raw: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExcitationKind {
    Pluck,
    Touch,
    Press,
    Release,
}

/// Ground truth from the twin: something changed what a string sounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthExcitation {
    pub t_ns: Stamp,
    pub string: StringId,
    pub kind: ExcitationKind,
    /// The fundamental the string sounds afterwards, Hz.
    pub f0_hz: f64,
    /// Penetration below the string, metres (pluck, touch, press).
    pub depth_m: f64,
}

/// Header of a binary PCM frame; the payload is s16le mono.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PcmHeader {
    pub sample_rate: u32,
    /// Index of the first sample since the source started.
    pub start_sample: u64,
    /// Performance-clock time of the first sample, ns, as the source estimates it.
    pub t_ns: Stamp,
    pub count: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PcmFrame {
    pub header: PcmHeader,
    pub samples: Vec<i16>,
}

impl BinaryMessage for PcmFrame {
    fn to_bytes(&self) -> Vec<u8> {
        let payload: Vec<u8> = self.samples.iter().flat_map(|s| s.to_le_bytes()).collect();
        encode_binary(&self.header, &[&payload])
    }
    fn from_bytes(bytes: &[u8]) -> Result<Self, DecodeError> {
        let (header, payload): (PcmHeader, _) = decode_binary(bytes)?;
        if payload.len() != header.count * 2 {
            return Err(DecodeError::Payload(format!(
                "pcm frame announces {} samples but carries {} bytes",
                header.count,
                payload.len()
            )));
        }
        let samples = payload.chunks_exact(2).map(|c| i16::from_le_bytes([c[0], c[1]])).collect();
        Ok(PcmFrame { header, samples })
    }
}

/// Header of a binary RGB-D frame; the payload is the color PNG then the 16-bit depth PNG (mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RgbdHeader {
    pub t_ns: Stamp,
    pub camera: CameraConfig,
    pub color_len: usize,
    pub depth_len: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RgbdFrame {
    pub t_ns: Stamp,
    pub camera: CameraConfig,
    pub color_png: Vec<u8>,
    pub depth_png: Vec<u8>,
}

impl BinaryMessage for RgbdFrame {
    fn to_bytes(&self) -> Vec<u8> {
        let header = RgbdHeader {
            t_ns: self.t_ns,
            camera: self.camera,
            color_len: self.color_png.len(),
            depth_len: self.depth_png.len(),
        };
        encode_binary(&header, &[&self.color_png, &self.depth_png])
    }
    fn from_bytes(bytes: &[u8]) -> Result<Self, DecodeError> {
        let (h, payload): (RgbdHeader, _) = decode_binary(bytes)?;
        if payload.len() != h.color_len + h.depth_len {
            return Err(DecodeError::Payload(format!(
                "rgbd frame announces {} + {} bytes but carries {}",
                h.color_len,
                h.depth_len,
                payload.len()
            )));
        }
        let (color, depth) = payload.split_at(h.color_len);
        Ok(RgbdFrame { t_ns: h.t_ns, camera: h.camera, color_png: color.to_vec(), depth_png: depth.to_vec() })
    }
}

/// The debug overlay of the frame taken at `t_ns` (PNG): the color image with the board
/// outline, strings and hui vision found drawn on it, or the reason it found none.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionOverlay {
    pub t_ns: Stamp,
    pub png: Vec<u8>,
}

/// Header of a binary VisionOverlay; the payload is the PNG.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OverlayHeader {
    pub t_ns: Stamp,
    pub len: usize,
}

impl BinaryMessage for VisionOverlay {
    fn to_bytes(&self) -> Vec<u8> {
        encode_binary(&OverlayHeader { t_ns: self.t_ns, len: self.png.len() }, &[&self.png])
    }
    fn from_bytes(bytes: &[u8]) -> Result<Self, DecodeError> {
        let (h, payload): (OverlayHeader, _) = decode_binary(bytes)?;
        if payload.len() != h.len {
            return Err(DecodeError::Payload(format!(
                "overlay announces {} bytes but carries {}",
                h.len,
                payload.len()
            )));
        }
        Ok(VisionOverlay { t_ns: h.t_ns, png: payload.to_vec() })
    }
}
