//! The twin's physics, one millisecond at a time: arm servos, fingertips from forward kinematics,
//! plucks, touches and presses on the true strings, the tactile sensor and the microphone.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::instrument::{STRING_COUNT, StringId, Tuning};
use guqin_core::protocol::{ExcitationKind, Side};
use guqin_core::rig::{HandModel, Rig, RigError};
use guqin_core::rng::SeededRng;
use guqin_core::robot::{ArmModel, JointVector};
use guqin_core::score::{Extended, Finger};
use nalgebra::{Isometry3, Point3};

use crate::realism::{Imperfections, Realism};
use crate::servo::{Network, Servo, ServoParams};
use crate::strings::{Instrument, SAMPLE_RATE, Touch};

/// Samples in one physics step (1 ms).
pub const STEP_SAMPLES: usize = (SAMPLE_RATE / 1000) as usize;
pub const STEP_S: f64 = 0.001;

/// Below this penetration a fingertip slides over the string without sounding it, metres.
pub const PLUCK_DEPTH_MIN: f64 = 0.001;
/// Half-width of a fingertip pad's contact patch across the string, metres.
const CONTACT_HALF_WIDTH: f64 = 0.004;
/// A fingertip below the string within this distance across it has caught the string, metres.
const CATCH_HALF_WIDTH: f64 = 0.001;
/// A caught string released after being dragged at least this far across sounds, metres; a
/// resting finger that lifts off does not pluck.
const PLUCK_DRAG_MIN: f64 = 0.001;

/// A string held by a fingertip: where across it the tip took it, and how deep it has pressed.
#[derive(Debug, Clone, Copy)]
struct Catch {
    entry: f64,
    depth: f64,
    /// How far across the string (either side) it is carried before it slips off the tip.
    release: f64,
}
/// A fingertip slower than this rests on the string (touch); faster, it strokes through, m/s.
const RESTING_SPEED: f64 = 0.1;
/// Tactile sensor gain, raw units per millimetre of penetration, and its noise.
const TACTILE_UNITS_PER_MM: f64 = 5.0;
const TACTILE_NOISE: f64 = 0.4;
/// Pluck amplitude per millimetre of penetration (full scale 1), and its ceiling.
const AMP_PER_MM: f64 = 0.06;
const AMP_MAX: f64 = 0.3;
/// A penetration of this fraction of the string's height above the board stops the string.
const PRESS_FRACTION: f64 = 0.75;

/// The twin's departures from the rig file, each drawn uniformly within its bound from the seed.
#[derive(Debug, Clone)]
pub struct WorldConfig {
    pub seed: u64,
    /// Nominal controller behaviour; latency and lag are each scaled by 1 +- `servo_spread`.
    pub servo: ServoParams,
    pub servo_spread: f64,
    /// Per-string tuning drift bound, cents.
    pub drift_cents: f64,
    /// Instrument placement against the rig's nominal pose: translation in the table plane (mm),
    /// yaw (degrees; roll and pitch a sixth of it).
    pub pose_mm: f64,
    pub pose_deg: f64,
    /// String height bound at each end, mm.
    pub height_mm: f64,
    /// Registration of each arm's base against the world (the hand-eye calibration's error,
    /// which vision cannot see): a translation bound per axis, mm.
    pub registration_mm: f64,
    /// Microphone noise floor, dBFS RMS.
    pub noise_dbfs: f64,
    /// A room between the instrument and the microphone: (T60 s, wet share), or none.
    pub room: Option<(f64, f64)>,
    /// What the strings are tuned to, before their drift (zheng diao unless a piece in
    /// another tuning is played on a twin tuned for it).
    pub tuning: Tuning,
    /// What a rig adds (`crate::realism`).
    pub realism: Realism,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            seed: 1,
            servo: ServoParams::default(),
            servo_spread: 0.2,
            drift_cents: 25.0,
            pose_mm: 20.0,
            pose_deg: 3.0,
            height_mm: 1.5,
            registration_mm: 2.0,
            noise_dbfs: -60.0,
            room: None,
            tuning: Tuning::zheng_diao(),
            realism: Realism::Ideal,
        }
    }
}

/// The true instrument: the rig's nominal one, displaced and with its strings' heights varied.
pub fn true_geometry(rig: &Rig, cfg: &WorldConfig) -> GuqinGeometry {
    let mut rng = SeededRng::stream(cfg.seed, "instrument pose");
    let (mm, deg) = (cfg.pose_mm / 1e3, cfg.pose_deg.to_radians());
    let offset = Isometry3::from_parts(
        nalgebra::Translation3::new(rng.symmetric(mm), rng.symmetric(mm), rng.symmetric(mm / 10.0)),
        nalgebra::UnitQuaternion::from_euler_angles(
            rng.symmetric(deg / 6.0),
            rng.symmetric(deg / 6.0),
            rng.symmetric(deg),
        ),
    );
    let world_from_guqin = guqin_core::geometry::Pose::from_iso(&(rig.guqin.pose.iso() * offset));
    let mut g = GuqinGeometry::nominal(&rig.guqin.model, world_from_guqin);
    let mut heights = SeededRng::stream(cfg.seed, "string heights");
    for line in &mut g.strings {
        line.yueshan.z += heights.symmetric(cfg.height_mm / 1e3);
        line.longyin.z += heights.symmetric(cfg.height_mm / 1e3);
    }
    g
}

/// Where an arm's base truly is: the rig's pose, off by the registration error.
pub fn true_base(rig: &Rig, side: Side, cfg: &WorldConfig) -> Isometry3<f64> {
    let mut rng =
        SeededRng::stream(cfg.seed, if side == Side::Left { "registration left" } else { "registration right" });
    let mm = cfg.registration_mm * cfg.realism.imperfections().registration_scale / 1e3;
    nalgebra::Translation3::new(rng.symmetric(mm), rng.symmetric(mm), rng.symmetric(mm)) * rig.arm(side).base.iso()
}

/// Something that changed what a string sounds, for the ground-truth stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Excitation {
    /// Seconds since the twin started.
    pub t: f64,
    pub string: StringId,
    pub kind: ExcitationKind,
    pub f0_hz: f64,
    pub depth_m: f64,
}

struct ArmSim {
    model: ArmModel,
    hand: HandModel,
    world_from_base: Isometry3<f64>,
    servo: Servo,
    /// Fingertips in the guqin frame at the end of the last step.
    tips: Vec<(Finger, Point3<f64>)>,
}

impl ArmSim {
    fn tips(&self, guqin_from_world: &Isometry3<f64>) -> Vec<(Finger, Point3<f64>)> {
        let flange = guqin_from_world * self.world_from_base * self.model.fk(&self.servo.q());
        let extended = self.servo.fingers();
        self.hand.fingers.keys().filter_map(|f| Some((*f, self.hand.tip_in_world(&flange, *f, extended)?))).collect()
    }
}

/// Where a point is relative to one string: along it (u), across it (r, towards the player) and
/// above its centerline (h), metres.
fn string_coords(g: &GuqinGeometry, s: StringId, p: &Point3<f64>) -> (f64, f64, f64) {
    let line = g.string(s);
    let d = line.longyin - line.yueshan;
    let u = (p - line.yueshan).dot(&d) / d.norm_squared();
    let rel = p - line.at(u);
    let f = g.frame(s);
    (u, rel.dot(&f.r), rel.dot(&f.n))
}

pub struct World {
    geometry: GuqinGeometry,
    guqin_from_world: Isometry3<f64>,
    tuning_hz: [f64; STRING_COUNT],
    arms: [ArmSim; 2],
    instrument: Instrument,
    noise: SeededRng,
    noise_sigma: f64,
    room: Option<crate::reverb::Reverb>,
    lab: Imperfections,
    /// Stroke-to-stroke spread of the pluck's release, and the tactile sensor's wandering offset.
    pluck: SeededRng,
    tactile_offset: f64,
    /// Each string's tuning drift through the session, cents per second.
    drift_per_s: [f64; STRING_COUNT],
    /// The fingertip pad's draws, and what it adds to the depth of the left hand's contact now
    /// or next (drawn again as each contact ends), m.
    pad: SeededRng,
    left_pad_m: f64,
    left_in_contact: bool,
    /// Each string's pressed stop point as the pad holds it along a slide, and the draws of
    /// its slips.
    stick: [StickSlip; STRING_COUNT],
    slip: SeededRng,
    /// Touch or press on each string at the last step: (kind, fraction).
    contact: [Option<(ExcitationKind, f64)>; STRING_COUNT],
    /// Strings caught by a fingertip: (arm, finger, string).
    caught: std::collections::BTreeMap<(usize, Finger, usize), Catch>,
    time: f64,
    samples: Vec<f64>,
}

/// A pressed pad's hold on its string along a slide (`Imperfections::slide_slip_m`): its skin
/// sticks where it pressed until the finger has moved a slip's length past, then slips to the
/// finger, so the stop point moves in steps.
#[derive(Debug, Clone, Copy, Default)]
struct StickSlip {
    held_m: Option<f64>,
    next_slip_m: f64,
}

impl StickSlip {
    /// The stop point, m along the string, with the finger at `at_m`; each slip's length is
    /// `slip_m` times a draw in 0.5-1.5.
    fn follow(&mut self, at_m: f64, slip_m: f64, rng: &mut SeededRng) -> f64 {
        match self.held_m {
            Some(held) if (at_m - held).abs() < self.next_slip_m => held,
            _ => {
                self.held_m = Some(at_m);
                self.next_slip_m = slip_m * (0.5 + rng.uniform());
                at_m
            }
        }
    }
}

/// What one step produced.
pub struct StepOutput<'a> {
    pub samples: &'a [f64],
    pub excitations: Vec<Excitation>,
    /// Raw reading of the left hand's tactile sensor.
    pub tactile_raw: f64,
}

impl World {
    pub fn new(rig: &Rig, cfg: &WorldConfig) -> Result<World, RigError> {
        let geometry = true_geometry(rig, cfg);
        let guqin_from_world = geometry.world_from_guqin.iso().inverse();
        let mut drift = SeededRng::stream(cfg.seed, "tuning drift");
        let tuning_hz = cfg.tuning.0.map(|f| f * 2f64.powf(drift.symmetric(cfg.drift_cents) / 1200.0));
        let lab = cfg.realism.imperfections();
        let arm = |side: Side| -> Result<ArmSim, RigError> {
            let i = usize::from(side == Side::Right);
            let model = rig.arm_model(side)?;
            let mut noise = SeededRng::stream(cfg.seed, if side == Side::Left { "servo left" } else { "servo right" });
            let spread = |n: &mut SeededRng| 1.0 + n.symmetric(cfg.servo_spread);
            let params = ServoParams {
                latency_s: cfg.servo.latency_s * spread(&mut noise),
                tau_s: cfg.servo.tau_s * spread(&mut noise),
                noise_rad: cfg.servo.noise_rad,
            };
            let home = rig.arm(side).home;
            let mut a = ArmSim {
                servo: Servo::new(params, model.limits, home, noise).on_rig(
                    lab.control_period_s[i],
                    (lab.jitter_mean_s > 0.0).then(|| Network {
                        mean_s: lab.jitter_mean_s,
                        late_probability: lab.late_probability,
                        late_s: lab.late_s,
                        rng: SeededRng::stream(
                            cfg.seed,
                            if side == Side::Left { "network left" } else { "network right" },
                        ),
                    }),
                    lab.encoder_rad[i],
                ),
                model,
                hand: rig.hand(side)?.clone(),
                world_from_base: true_base(rig, side, cfg),
                tips: Vec::new(),
            };
            a.tips = a.tips(&guqin_from_world);
            Ok(a)
        };
        Ok(World {
            arms: [arm(Side::Left)?, arm(Side::Right)?],
            guqin_from_world,
            geometry,
            tuning_hz,
            instrument: Instrument::new(tuning_hz),
            noise: SeededRng::stream(cfg.seed, "microphone"),
            // Noise powers add: the microphone's floor and, on a rig, the arms' own noise.
            noise_sigma: (10f64.powf(cfg.noise_dbfs / 10.0)
                + lab.machine_noise_dbfs.map_or(0.0, |d| 10f64.powf(d / 10.0)))
            .sqrt(),
            room: cfg.room.or(lab.room).map(|(t60, wet)| crate::reverb::Reverb::new(t60, wet)),
            lab,
            pluck: SeededRng::stream(cfg.seed, "pluck release"),
            tactile_offset: 0.0,
            drift_per_s: {
                let mut rate = SeededRng::stream(cfg.seed, "session drift");
                std::array::from_fn(|_| rate.symmetric(lab.session_drift_cents_per_min) / 60.0)
            },
            pad: SeededRng::stream(cfg.seed, "fingertip pad"),
            left_pad_m: 0.0,
            left_in_contact: false,
            stick: [StickSlip::default(); STRING_COUNT],
            slip: SeededRng::stream(cfg.seed, "slide slip"),
            contact: [None; STRING_COUNT],
            caught: Default::default(),
            time: 0.0,
            samples: vec![0.0; STEP_SAMPLES],
        })
    }

    fn arm_mut(&mut self, side: Side) -> &mut ArmSim {
        &mut self.arms[usize::from(side == Side::Right)]
    }

    /// The open-string fundamentals the twin's strings really have.
    pub fn tuning_hz(&self) -> [f64; STRING_COUNT] {
        self.tuning_hz
    }
    pub fn geometry(&self) -> &GuqinGeometry {
        &self.geometry
    }
    /// Seconds since the twin started.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// A joint setpoint that arrived at twin time `t` (see `arrival`).
    pub fn command(&mut self, side: Side, t: f64, q: JointVector, fingers: Extended) {
        self.arm_mut(side).servo.command(t, q, fingers);
    }

    /// Joints alone from a controller's own protocol, arrived at twin time `t`.
    pub fn command_joints(&mut self, side: Side, t: f64, q: JointVector) {
        self.arm_mut(side).servo.joints(t, q);
    }

    /// The hand's fingers alone, arrived at twin time `t`.
    pub fn command_hand(&mut self, side: Side, t: f64, fingers: Extended) {
        self.arm_mut(side).servo.hand(t, fingers);
    }

    /// Stops one arm where it is (its controller's protective stop or stopj).
    pub fn halt(&mut self, side: Side) {
        self.arm_mut(side).servo.halt();
    }

    /// One arm's true joints and the position its servo drives to: what a controller knows
    /// exactly, unlike the noisy `measure`.
    pub fn truth(&self, side: Side) -> (JointVector, JointVector) {
        let servo = &self.arms[usize::from(side == Side::Right)].servo;
        (servo.q(), servo.target())
    }

    /// Encoder reading and extended finger of one arm (a chord's first, thumb first).
    pub fn measure(&mut self, side: Side) -> (JointVector, Option<Finger>) {
        let servo = &mut self.arm_mut(side).servo;
        (servo.measured(), servo.fingers().iter().next())
    }

    /// Follows one fingertip against one string over a step from (r0, h0) to (r1, h1). A tip
    /// below the centreline within the catch zone drags the string along; when it leaves the
    /// zone (either side) or lifts off, the string is released, and sounds if it was dragged at
    /// least `PLUCK_DRAG_MIN` across: a pluck. Returns its moment within the step (0..1) and the
    /// deepest penetration of the catch.
    fn catch_and_release(
        &mut self,
        arm: usize,
        finger: Finger,
        s: StringId,
        (r0, h0): (f64, f64),
        (r1, h1): (f64, f64),
    ) -> Option<(f64, f64)> {
        let key = (arm, finger, s.index());
        let w = CATCH_HALF_WIDTH;
        let caught = match self.caught.get(&key).copied() {
            Some(c) => c,
            None => {
                // Entering the zone, or passing right across it within one step, below the string.
                let crosses = r0.signum() != r1.signum() && r0.abs() >= w && r1.abs() >= w;
                let below = -h1.min(h0) > PLUCK_DEPTH_MIN;
                if !(below && (r1.abs() < w || crosses)) {
                    return None;
                }
                let depth = -h0.min(h1);
                // On a rig the string's stiffness carries it past the catch before it slips off,
                // the further the deeper the stroke, never the same twice.
                let carry =
                    self.lab.carry_per_depth * depth * (1.0 + self.lab.carry_spread * self.pluck.normal()).max(0.0);
                Catch { entry: r0.clamp(-w, w), depth, release: w + carry }
            }
        };
        let depth = caught.depth.max(-h1);
        let w = caught.release;
        if r1.abs() < w && h1 < 0.0 {
            self.caught.insert(key, Catch { depth, ..caught });
            return None;
        }
        self.caught.remove(&key);
        let exit = r1.clamp(-w, w);
        let drag = (exit - caught.entry).abs();
        let alpha =
            if r1.abs() >= w && (r1 - r0).abs() > 1e-12 { ((exit - r0) / (r1 - r0)).clamp(0.0, 1.0) } else { 1.0 };
        (drag >= PLUCK_DRAG_MIN && depth > PLUCK_DEPTH_MIN).then_some((alpha, depth))
    }

    /// Advances one millisecond.
    pub fn step(&mut self) -> StepOutput<'_> {
        let t_end = self.time + STEP_S;
        let mut plucks: Vec<(f64, StringId, f64, f64)> = Vec::new(); // (alpha, string, u, depth)
        let mut resting: [Option<(f64, f64)>; STRING_COUNT] = [None; STRING_COUNT]; // (u, depth)
        let mut tactile_depth: f64 = 0.0;
        for ai in 0..2 {
            self.arms[ai].servo.step(t_end, STEP_S);
            let now = self.arms[ai].tips(&self.guqin_from_world);
            let working = self.arms[ai].hand.working_finger;
            let is_left = ai == 0;
            let before = std::mem::take(&mut self.arms[ai].tips);
            for ((finger, p0), (_, p1)) in before.iter().zip(&now) {
                for s in StringId::all() {
                    let (_, r0, h0) = string_coords(&self.geometry, s, p0);
                    let (u1, r1, h1) = string_coords(&self.geometry, s, p1);
                    if !(0.0..=1.0).contains(&u1) {
                        continue;
                    }
                    if let Some((alpha, depth)) = self.catch_and_release(ai, *finger, s, (r0, h0), (r1, h1)) {
                        plucks.push((alpha, s, u1, depth));
                    }
                    // Across the string and down: a fingertip sliding along it stays on it.
                    let speed = (r1 - r0).hypot(h1 - h0) / STEP_S;
                    // The left hand's pad takes up a share of the depth, another each contact.
                    let h1 = if is_left && h1 < 0.0 { (h1 - self.left_pad_m).min(1e-9) } else { h1 };
                    if r1.abs() < CONTACT_HALF_WIDTH && h1 < 0.0 && speed < RESTING_SPEED {
                        let slot = &mut resting[s.index()];
                        if slot.is_none_or(|(_, d)| -h1 > d) {
                            *slot = Some((u1, -h1));
                        }
                        if is_left && Some(*finger) == working {
                            tactile_depth = tactile_depth.max(-h1);
                        }
                    }
                }
            }
            self.arms[ai].tips = now;
        }

        let mut excitations = Vec::new();
        // Touches and presses hold for the whole step.
        for s in StringId::all() {
            let i = s.index();
            let line = self.geometry.string(s);
            let state = resting[i].map(|(u, depth)| {
                let height = line.at(u).z;
                let kind = if depth >= PRESS_FRACTION * height { ExcitationKind::Press } else { ExcitationKind::Touch };
                (kind, u, depth)
            });
            let vs = &mut self.instrument.strings[i];
            match state {
                Some((ExcitationKind::Press, u, depth)) => {
                    let height = line.at(u).z;
                    let lightness = 1.0 - (depth - PRESS_FRACTION * height) / ((1.0 - PRESS_FRACTION) * height);
                    let stop = if self.lab.slide_slip_m > 0.0 {
                        let length = line.length();
                        self.stick[i].follow(u * length, self.lab.slide_slip_m, &mut self.slip) / length
                    } else {
                        u
                    };
                    vs.set_touch(None);
                    vs.set_stop(Some(stop), lightness);
                }
                Some((_, u, depth)) => {
                    vs.set_stop(None, 0.0);
                    vs.set_touch(Some(Touch { fraction: u, force: TACTILE_UNITS_PER_MM * depth * 1000.0 }));
                }
                None => {
                    vs.set_touch(None);
                    vs.set_stop(None, 0.0);
                }
            }
            let now = state.map(|(k, u, _)| (k, u));
            if now.is_none_or(|c| c.0 != ExcitationKind::Press) {
                self.stick[i] = StickSlip::default();
            }
            if now.map(|c| c.0) != self.contact[i].map(|c| c.0) {
                let kind = now.map_or(ExcitationKind::Release, |c| c.0);
                excitations.push(Excitation {
                    t: self.time,
                    string: s,
                    kind,
                    f0_hz: vs.sounding_f0(),
                    depth_m: state.map_or(0.0, |c| c.2),
                });
            }
            self.contact[i] = now;
        }

        // Render, splitting the step at each pluck so onsets are sample-accurate.
        plucks.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.samples.iter_mut().for_each(|x| *x = 0.0);
        let mut start = 0;
        let mut buf = std::mem::take(&mut self.samples);
        for (alpha, s, u, depth) in plucks {
            let at = ((alpha * STEP_SAMPLES as f64) as usize).min(STEP_SAMPLES);
            if at > start {
                self.instrument.render(&mut buf[start..at]);
                start = at;
            }
            let sounded = (depth + self.lab.pad_sigma_m * self.pad.normal()).max(0.0);
            let vs = &mut self.instrument.strings[s.index()];
            vs.pluck(u, (AMP_PER_MM * sounded * 1000.0).min(AMP_MAX));
            excitations.push(Excitation {
                t: self.time + alpha * STEP_S,
                string: s,
                kind: ExcitationKind::Pluck,
                f0_hz: vs.sounding_pitch(),
                depth_m: depth,
            });
            if self.lab.sympathy > 0.0 {
                self.instrument.sympathise(s.index(), self.lab.sympathy);
            }
        }
        if start < STEP_SAMPLES {
            self.instrument.render(&mut buf[start..]);
        }
        if self.left_in_contact && tactile_depth == 0.0 {
            self.left_pad_m = self.lab.pad_sigma_m * self.pad.normal();
        }
        self.left_in_contact = tactile_depth > 0.0;
        // Each string's tension drifts: retuned every 100 ms of the session.
        if self.lab.session_drift_cents_per_min != 0.0 && (t_end * 10.0).floor() > (self.time * 10.0).floor() {
            for (i, vs) in self.instrument.strings.iter_mut().enumerate() {
                vs.retune(self.tuning_hz[i] * 2f64.powf(self.drift_per_s[i] * t_end / 1200.0));
            }
        }
        if let Some(room) = &mut self.room {
            room.process(&mut buf);
        }
        for x in buf.iter_mut() {
            *x += self.noise_sigma * self.noise.normal();
        }
        self.samples = buf;
        self.time = t_end;
        let sigma = if self.lab.tactile_noise > 0.0 { self.lab.tactile_noise } else { TACTILE_NOISE };
        self.tactile_offset += self.lab.tactile_walk * STEP_S.sqrt() * self.pluck.normal();
        let tactile_raw =
            TACTILE_UNITS_PER_MM * tactile_depth * 1000.0 + self.tactile_offset + sigma * self.noise.normal();
        StepOutput { samples: &self.samples, excitations, tactile_raw }
    }
}

/// The twin time (s) at which a setpoint stamped for `stamp` and read off the bus at `received`
/// arrives at the arm: when it was read, so that a late sender shows as an arm lagging its
/// command. Except when the twin itself is behind the clock at `world` (its host stalled, the
/// twin and every node with it): then a setpoint the twin reads ahead of its own time arrives no
/// earlier than its stamp. The world a twin stands in for does not stall with the host; without
/// this, each stall of the host would arrive as a burst that leaves out the stroke.
pub fn arrival(stamp: f64, received: f64, world: f64) -> f64 {
    received.min(stamp.max(world))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_setpoint_arrives_when_read_unless_the_twin_stalled_with_its_sender() {
        // On time: read 0.4 ms after its stamp, at the step it is read in.
        assert_eq!(arrival(1.0, 1.0004, 1.001), 1.0004);
        // The sender stalled, the twin did not: the arm gets it late.
        assert_eq!(arrival(1.0, 1.15, 1.15), 1.15);
        // The twin stalled alone: the setpoint was sent, and arrives, on time.
        assert_eq!(arrival(1.1, 1.1003, 1.0), 1.1);
        // Both stalled from 1.0 to 1.15 s: catching up through 1.0-1.15, the twin takes each
        // setpoint of the sender's burst at its stamp, and one stamped before its time at once.
        assert_eq!(arrival(1.08, 1.151, 1.002), 1.08);
        assert_eq!(arrival(1.0, 1.151, 1.002), 1.002);
    }

    #[test]
    fn a_pressed_pad_along_a_slide_sticks_and_slips_in_steps_and_holds_still_under_a_still_finger() {
        let mut rng = SeededRng::stream(3, "slide slip");
        let slip = 0.0008;
        // A slide of 20 mm at 0.1 m/s, a 1 ms step.
        let mut stick = StickSlip::default();
        let stops: Vec<f64> = (0..=200).map(|k| stick.follow(0.4 + 1e-4 * k as f64, slip, &mut rng)).collect();
        let mut steps: Vec<f64> = stops.windows(2).map(|w| w[1] - w[0]).filter(|d| *d != 0.0).collect();
        steps.sort_by(f64::total_cmp);
        assert!(steps.len() >= 14 && steps.len() <= 50, "{} slips over 20 mm", steps.len());
        assert!(steps[0] >= 0.5 * slip - 1e-4 - 1e-12 && steps[steps.len() - 1] <= 1.5 * slip + 1e-4, "{steps:?}");
        let lag = stops.iter().enumerate().map(|(k, s)| (0.4 + 1e-4 * k as f64 - s).abs()).fold(0.0, f64::max);
        assert!(lag < 1.5 * slip, "the stop point never falls a slip behind: {lag}");
        // A still finger, trembling by 0.05 mm: the stop point stays where it pressed.
        let mut stick = StickSlip::default();
        let still: Vec<f64> = (0..200).map(|k| stick.follow(0.4 + 5e-5 * (k as f64).sin(), slip, &mut rng)).collect();
        assert!(still.iter().all(|s| *s == still[0]), "a still press does not slip");
    }

    fn run(seed: u64) -> (Vec<f64>, [f64; STRING_COUNT], GuqinGeometry) {
        let rig = Rig::default_rig().unwrap();
        let mut w = World::new(&rig, &WorldConfig { seed, ..WorldConfig::default() }).unwrap();
        let mut home = rig.left.home;
        let mut audio = Vec::new();
        for k in 0..300 {
            home[0] += 1e-4;
            w.command(Side::Left, k as f64 * STEP_S, home, Finger::Index.into());
            let out = w.step();
            audio.extend_from_slice(out.samples);
            audio.push(out.tactile_raw);
            let (q, _) = w.measure(Side::Left);
            audio.extend_from_slice(&q);
        }
        (audio, w.tuning_hz(), w.geometry().clone())
    }

    /// Where across the string (mm) a tip sweeping across it at `depth_mm` lets it go, over
    /// `strokes` strokes of one world.
    fn releases(realism: Realism, depth_mm: f64, strokes: usize) -> Vec<f64> {
        let rig = Rig::default_rig().unwrap();
        let mut w = World::new(&rig, &WorldConfig { realism, ..WorldConfig::default() }).unwrap();
        let s = StringId::new(4).unwrap();
        let h = -depth_mm / 1e3;
        (0..strokes)
            .filter_map(|_| {
                (0..80).find_map(|k| {
                    let r = |k: i32| -0.004 + f64::from(k) * 1e-4;
                    w.catch_and_release(0, Finger::Index, s, (r(k), h), (r(k + 1), h))
                        .map(|(a, _)| (r(k) + a * 1e-4) * 1e3)
                })
            })
            .collect()
    }

    #[test]
    fn on_a_rig_the_string_is_carried_past_the_catch_the_further_the_deeper_never_the_same_twice() {
        let ideal = releases(Realism::Ideal, 2.0, 20);
        assert!(ideal.iter().all(|r| (r - 1.0).abs() < 1e-6), "released at the catch's edge: {ideal:?}");
        let (shallow, deep) = (releases(Realism::Lab, 1.5, 40), releases(Realism::Lab, 3.0, 40));
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let spread =
            |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min);
        assert_eq!((shallow.len(), deep.len()), (40, 40), "every stroke plucks");
        // 1 mm of catch and 0.5 mm per mm of depth, 30 % spread.
        assert!((mean(&shallow) - 1.75).abs() < 0.15 && (mean(&deep) - 2.5).abs() < 0.2, "{shallow:?} {deep:?}");
        assert!(spread(&deep) > 0.5, "{deep:?}");
    }

    #[test]
    fn same_seed_same_world_bit_for_bit_other_seed_other_perturbations() {
        let (a, ta, ga) = run(7);
        let (b, tb, gb) = run(7);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert_eq!((ta, &ga), (tb, &gb));
        let (c, tc, gc) = run(8);
        assert_ne!(ta, tc);
        assert_ne!(ga.world_from_guqin, gc.world_from_guqin);
        assert_ne!(ga.strings, gc.strings);
        assert!(a.iter().zip(&c).any(|(x, y)| x != y));
    }

    #[test]
    fn perturbations_stay_within_their_bounds() {
        let rig = Rig::default_rig().unwrap();
        let nominal = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        for seed in 0..50 {
            let cfg = WorldConfig { seed, ..WorldConfig::default() };
            let g = true_geometry(&rig, &cfg);
            let d = rig.guqin.pose.iso().inverse() * g.world_from_guqin.iso();
            let t = d.translation.vector;
            assert!(t.x.abs() <= 0.020 && t.y.abs() <= 0.020 && t.z.abs() <= 0.002);
            assert!(d.rotation.angle().to_degrees() <= 3.0 * (1.0 + 2.0 / 6.0));
            for (a, b) in g.strings.iter().zip(&nominal.strings) {
                assert!((a.yueshan.z - b.yueshan.z).abs() <= 0.0015 && (a.longyin.z - b.longyin.z).abs() <= 0.0015);
            }
            for side in [Side::Left, Side::Right] {
                let off = true_base(&rig, side, &cfg).translation.vector - rig.arm(side).base.iso().translation.vector;
                assert!(off.amax() <= 0.002 && off.amax() > 0.0, "{off}");
            }
            let w = World::new(&rig, &cfg).unwrap();
            for (f, n) in w.tuning_hz().iter().zip(Tuning::zheng_diao().0) {
                assert!(guqin_core::instrument::cents(*f, n).abs() <= 25.0);
            }
        }
    }
}
