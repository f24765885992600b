//! Inverse kinematics over a whole phrase, before the timing: each arm's joint configurations
//! at its targets on the strings, every closed-form branch considered and one branch path
//! chosen so the arm never jumps between branches (paper section III-B), and the time-optimal
//! travel between them that the timing needs.

use guqin_core::geometry::{GuqinGeometry, StringFrame};
use guqin_core::instrument::Articulation;
use guqin_core::protocol::{JointLimit, Side};
use guqin_core::rig::Rig;
use guqin_core::rng::SeededRng;
use guqin_core::robot::{ArmModel, JointVector};
use guqin_core::score::{Extended, Finger, Score};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion};

use crate::analytic::{self, Kinematics};
use crate::collision::{Posture, Scene};
use crate::fingers::Stroke;
use crate::optimize::Problem;
use crate::{PlanError, ik};

/// Steps of the continuation from the last pose when a direct solve fails.
const CONTINUATION_STEPS: usize = 16;
/// Random restarts around the seed when the continuation fails too.
const RESTARTS: usize = 64;

/// Where an arm is to be at rest, and when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    pub t: f64,
    pub q: JointVector,
}

/// Inverse kinematics for one arm over a whole phrase: every target's candidate solutions (all
/// closed-form branches and 2*pi twins within limits), then one shortest path through the
/// layered graph of candidates, so the arm never switches branch between targets.
struct Solver<'a> {
    side: Side,
    model: ArmModel,
    kinematics: Option<Kinematics>,
    base_from_guqin: Isometry3<f64>,
    rig: &'a Rig,
    nominal: JointVector,
    /// Candidates of each target, in order, with their closed-form branch codes.
    layers: Vec<Vec<(Option<u8>, JointVector)>>,
    /// Extra path cost of each candidate: a configuration that would meet the other arm.
    penalty: Vec<Vec<f64>>,
    /// Numerical IK only (an arm without a closed form): the previous solution and pose.
    seed: JointVector,
    last: Isometry3<f64>,
}

impl<'a> Solver<'a> {
    fn new(rig: &'a Rig, geometry: &GuqinGeometry, side: Side) -> Result<Self, PlanError> {
        let model = rig.arm_model(side)?;
        let nominal = rig.arm(side).home;
        Ok(Solver {
            side,
            last: model.fk(&nominal),
            kinematics: Kinematics::of(&model),
            model,
            base_from_guqin: rig.arm(side).base.iso().inverse() * geometry.world_from_guqin.iso(),
            rig,
            nominal,
            layers: Vec::new(),
            penalty: Vec::new(),
            seed: nominal,
        })
    }

    /// Adds a fingertip target (`finger`'s tip at `tip`, the hand turned to `hand`, guqin
    /// frame, with the fingers `extended` out) and returns its layer.
    fn reach(
        &mut self,
        hand: &Rotation3<f64>,
        tip: Point3<f64>,
        finger: Finger,
        extended: Extended,
        event: usize,
        what: &'static str,
    ) -> Result<usize, PlanError> {
        let model = self.rig.hand(self.side)?;
        let offset = model.tip_in_flange(finger, extended).ok_or(PlanError::NoFinger { event, string: 0 })?;
        let pos = tip - hand * offset.coords;
        let flange = Isometry3::from_parts(Translation3::from(pos.coords), UnitQuaternion::from_rotation_matrix(hand));
        let target = self.base_from_guqin * flange;
        let candidates: Vec<(Option<u8>, JointVector)> = match &self.kinematics {
            // Branches with at least one twin within limits (twins are picked along the path).
            Some(k) => k
                .branches(&target)
                .into_iter()
                .filter(|(_, b)| analytic::nearest_twin(&self.model, b, b).is_some())
                .map(|(c, b)| (Some(c), b))
                .collect(),
            None => self.numerical(&target, event, what).into_iter().map(|q| (None, q)).collect(),
        };
        if candidates.is_empty() {
            return Err(PlanError::Unreachable { event, side: self.side, what });
        }
        self.penalty.push(vec![0.0; candidates.len()]);
        self.layers.push(candidates);
        Ok(self.layers.len() - 1)
    }

    /// Makes the path avoid the candidates of `layer` for which `meets` holds, where another
    /// candidate does not.
    fn avoid(&mut self, layer: usize, meets: impl Fn(&JointVector) -> bool) {
        for (p, (_, q)) in self.penalty[layer].iter_mut().zip(&self.layers[layer]) {
            if meets(q) {
                *p = MEETS_THE_OTHER_ARM;
            }
        }
    }

    /// The branch of every target: the path from the nominal pose through one candidate per
    /// layer that minimises the sum of the largest joint steps, plus a pull towards the nominal
    /// pose that keeps the arm in its calibrated posture (dynamic programming over layers; each
    /// joint takes the 2*pi twin nearest to where the path comes from).
    fn resolve(&self) -> Vec<(Option<u8>, JointVector)> {
        let twin = |b: &JointVector, from: &JointVector| analytic::nearest_twin(&self.model, b, from).unwrap_or(*b);
        // Per candidate of the current layer: path cost, the configuration it realises, and
        // the candidate of the previous layer it came from.
        let mut best: Vec<(f64, JointVector)> = vec![(0.0, self.nominal)];
        let mut back: Vec<Vec<usize>> = Vec::new();
        for (layer, penalty) in self.layers.iter().zip(&self.penalty) {
            let (next, from): (Vec<(f64, JointVector)>, Vec<usize>) = layer
                .iter()
                .zip(penalty)
                .map(|((_, b), extra)| {
                    best.iter()
                        .enumerate()
                        .map(|(i, (c, p))| {
                            let q = twin(b, p);
                            ((c + sweep(p, &q) + NOMINAL_WEIGHT * sweep(&q, &self.nominal) + extra, q), i)
                        })
                        .min_by(|x, y| x.0.0.total_cmp(&y.0.0))
                        .expect("layers are never empty")
                })
                .unzip();
            best = next;
            back.push(from);
        }
        // Walk back from the cheapest end, then realise the twins forward along the chosen path.
        let Some(mut i) = best.iter().enumerate().min_by(|x, y| x.1.0.total_cmp(&y.1.0)).map(|(i, _)| i) else {
            return Vec::new();
        };
        let mut choice = vec![0; self.layers.len()];
        for k in (0..self.layers.len()).rev() {
            choice[k] = i;
            i = back[k][i];
        }
        let mut q = self.nominal;
        self.layers
            .iter()
            .zip(&choice)
            .map(|(layer, &c)| {
                q = twin(&layer[c].1, &q);
                (layer[c].0, q)
            })
            .collect()
    }

    /// The configuration of every target on the branch path, grouped per event.
    fn poses(self, targets: Vec<Targets>) -> Poses {
        let path = self.resolve();
        let events = targets
            .into_iter()
            .map(|t| EventPoses {
                i: t.i,
                stroke: t.stroke,
                q: t.layers.iter().map(|k| path[*k].1).collect(),
                branch: path[t.layers[t.contact]].0,
            })
            .collect();
        Poses { side: self.side, model: self.model, home: self.nominal, events }
    }

    /// Damped least squares from the previous solution, with continuation and restarts.
    fn numerical(&mut self, target: &Isometry3<f64>, event: usize, what: &'static str) -> Option<JointVector> {
        let solved =
            ik::solve(&self.model, target, &self.seed).or_else(|| self.continuation(target)).or_else(|| {
                let mut rng = SeededRng::stream(event as u64, what);
                (0..RESTARTS)
                    .filter_map(|_| {
                        let s: JointVector = std::array::from_fn(|i| self.seed[i] + rng.symmetric(1.0));
                        ik::solve(&self.model, target, &s)
                    })
                    .min_by(|a, b| distance(a, &self.seed).total_cmp(&distance(b, &self.seed)))
            })?;
        self.seed = solved;
        self.last = *target;
        Some(solved)
    }

    fn continuation(&self, target: &Isometry3<f64>) -> Option<JointVector> {
        let mut q = self.seed;
        for k in 1..=CONTINUATION_STEPS {
            let pose = self.last.lerp_slerp(target, k as f64 / CONTINUATION_STEPS as f64);
            q = ik::solve(&self.model, &pose, &q)?;
        }
        Some(q)
    }
}

/// One event's targets as layers of the solver.
struct Targets {
    /// Position in the score, and the fingers.
    i: usize,
    stroke: Stroke,
    /// The layers of its targets in order, and which of them is the contact with the string.
    layers: Vec<usize>,
    contact: usize,
}

/// Weight of the distance to the nominal pose against the joint steps along the path.
const NOMINAL_WEIGHT: f64 = 0.05;
/// Path cost of a configuration that meets the other arm: more than any joint steps, so the
/// path takes another branch wherever one is clear.
const MEETS_THE_OTHER_ARM: f64 = 100.0;
/// The left arm's contact and approach configurations keep this far from the right arm's
/// configurations around the same pluck, metres.
const ARM_CLEARANCE_M: f64 = 0.01;

fn distance(a: &JointVector, b: &JointVector) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// The branch path's step between configurations: the largest joint step, a wrist joint's
/// weighed at `WRIST_WEIGHT` (an arm joint swings the whole arm through the workspace; near the
/// yueshan turning the wrist beats swinging the base round).
fn sweep(a: &JointVector, b: &JointVector) -> f64 {
    a.iter()
        .zip(b)
        .enumerate()
        .map(|(j, (x, y))| (x - y).abs() * if j < 3 { 1.0 } else { WRIST_WEIGHT })
        .fold(0.0, f64::max)
}

const WRIST_WEIGHT: f64 = 0.5;

/// One arm's joint configurations at its targets over a whole phrase, solved before the timing:
/// the targets are places on the strings, and only their times come from the timing, which
/// needs the joint motion between them (`travel`).
pub struct Poses {
    side: Side,
    pub(crate) model: ArmModel,
    pub(crate) home: JointVector,
    /// The events this arm plays, in order.
    pub(crate) events: Vec<EventPoses>,
}

/// One event's targets on the branch path.
pub(crate) struct EventPoses {
    /// Position of the event in the score.
    pub(crate) i: usize,
    /// The fingers it plays with.
    pub(crate) stroke: Stroke,
    /// Right hand: hover, pre-pluck, pluck end, retract. Left hand: approach, contact, and for a
    /// note slid elsewhere the approach pose above its last place.
    pub(crate) q: Vec<JointVector>,
    /// Closed-form branch code of the contact with the string.
    pub(crate) branch: Option<u8>,
}

impl Poses {
    fn of(&self, i: usize) -> Option<&EventPoses> {
        self.events.binary_search_by_key(&i, |e| e.i).ok().map(|k| &self.events[k])
    }

    /// The time-optimal travel of this arm from where it leaves event `i` (the right hand's
    /// retract, the left hand's approach pose after release) to where it starts event `j` (the
    /// right hand's hover, the left hand's approach pose), and the joint limit that sets it;
    /// None unless the arm plays both.
    pub fn travel(&self, rig: &Rig, i: usize, j: usize) -> Option<(f64, Option<JointLimit>)> {
        let (from, to) = (self.of(i)?, self.of(j)?);
        // The left hand leaves from its approach pose, where its release ends (above where a
        // slide took it).
        let leave =
            if self.side == Side::Right { &from.q[from.q.len() - 1] } else { from.q.get(2).unwrap_or(&from.q[0]) };
        Some(self.problem(rig).rest_to_rest(leave, &to.q[0]))
    }

    pub fn side(&self) -> Side {
        self.side
    }

    /// The trajectory optimisation of this arm, with its limits.
    pub fn problem<'a>(&'a self, rig: &Rig) -> Problem<'a> {
        let arm = rig.arm(self.side);
        Problem { model: &self.model, accel_limit: arm.accel_limit, rate_hz: arm.rate_hz, lambda: rig.planner.lambda }
    }
}

/// The hand turned along the string, fingers down: the posture of a single pluck and of the
/// left hand's touch and press.
fn along(frame: &StringFrame) -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[frame.t, -frame.r, -frame.n]))
}

/// The fraction of the string the right hand plucks event `i` at: the pluck primitive's, kept
/// clear of the left hand around the event.
fn pluck_fraction(rig: &Rig, score: &Score, i: usize) -> f64 {
    rig.right_pluck().fraction(score.left_during_pluck(i), rig.guqin.model.sounding_length)
}

/// Where the right hand plucks event `i`'s string.
fn pluck_point(rig: &Rig, g: &GuqinGeometry, score: &Score, i: usize) -> Point3<f64> {
    g.string(score.events[i].string).at(pluck_fraction(rig, score, i))
}

/// How far apart a chord's two strings are at its pluck point (None for a single note): the
/// least span of the two fingers that play it.
pub fn chord_apart(rig: &Rig, g: &GuqinGeometry, score: &Score, i: usize) -> Option<f64> {
    let with = score.events[i].with?;
    let c = pluck_point(rig, g, score, i);
    let line = g.string(with.string);
    let d = (line.longyin - line.yueshan).normalize();
    let v = c - line.yueshan;
    Some((v - d * v.dot(&d)).norm())
}

/// A chord's stroke: the hand turned about the board's normal (and tilted, where the two tips
/// are not equally long) so that the line between the two fingertips crosses both strings, the
/// two tips centred along the strings on the pluck point. Returns the hand's orientation and
/// where the main finger's string is crossed.
fn chord_turn(
    rig: &Rig,
    g: &GuqinGeometry,
    score: &Score,
    i: usize,
    stroke: Stroke,
) -> Result<(Rotation3<f64>, Point3<f64>), PlanError> {
    let e = &score.events[i];
    let (Some(with), Some(g_finger)) = (e.with, stroke.with) else {
        return Ok((along(&g.frame(e.string)), pluck_point(rig, g, score, i)));
    };
    let hand = rig.hand(Side::Right)?;
    let rot0 = along(&g.frame(e.string));
    let ext = stroke.extended();
    let unreachable = || PlanError::Unreachable { event: e.index, side: Side::Right, what: "chord" };
    let tip =
        |f| hand.tip_in_flange(f, ext).ok_or(PlanError::NoFinger { event: e.index, string: with.string.number() });
    let v0 = rot0 * (tip(g_finger)? - tip(stroke.finger)?);
    let span = v0.norm();
    let (a, b) = (g.string(e.string), g.string(with.string));
    let u = pluck_fraction(rig, score, i);
    // The along-string offset of the second tip from the first keeps the sign it has with the
    // hand along the string, so the hand turns by less than a right angle.
    let sign = if v0.dot(&g.frame(e.string).t) >= 0.0 { 1.0 } else { -1.0 };
    let apart = |du: f64| (b.at(u + du / 2.0) - a.at(u - du / 2.0)).norm() - span;
    let across = chord_apart(rig, g, score, i).unwrap_or(0.0);
    if across > span {
        return Err(unreachable());
    }
    // Newton on the offset (in fractions of the string) that puts the tips `span` apart.
    let mut du = sign * (span * span - across * across).sqrt() / a.length();
    for _ in 0..8 {
        let h = 1e-7;
        let slope = (apart(du + h) - apart(du - h)) / (2.0 * h);
        if slope.abs() < 1e-12 {
            break;
        }
        du -= apart(du) / slope;
    }
    let (ca, cb) = (a.at(u - du / 2.0), b.at(u + du / 2.0));
    if apart(du).abs() > 1e-6 || !(0.0..=1.0).contains(&(u - du / 2.0)) || !(0.0..=1.0).contains(&(u + du / 2.0)) {
        return Err(unreachable());
    }
    let turn = Rotation3::rotation_between(&v0, &(cb - ca)).ok_or_else(unreachable)?;
    Ok((turn * rot0, ca))
}

/// The right hand's targets for every event (hover, pre-pluck, the stroke's end, retract), on
/// one branch path; a chord's with the hand turned across its two strings.
pub fn right_poses(rig: &Rig, g: &GuqinGeometry, score: &Score, strokes: &[Stroke]) -> Result<Poses, PlanError> {
    let mut solver = Solver::new(rig, g, Side::Right)?;
    let p = &rig.right_pluck();
    let mut targets = Vec::with_capacity(score.events.len());
    for (i, e) in score.events.iter().enumerate() {
        let (stroke, frame) = (strokes[i], g.frame(e.string));
        let f = stroke.finger;
        let (hand, c) = chord_turn(rig, g, score, i, stroke)?;
        // The calibrated offset for this finger on this string moves the whole stroke.
        let d = rig.primitives.as_ref().map_or([0.0; 3], |l| l.pluck_offset(f, e.string));
        let at = |w: [f64; 3]| frame.offset(c, [w[0] + d[0], w[1] + d[1], w[2] + d[2]]);
        let ext = stroke.extended();
        let layers = vec![
            solver.reach(&hand, at(p.hover), f, ext, e.index, "hover")?,
            solver.reach(&hand, at(p.pre_pluck), f, ext, e.index, "pre-pluck")?,
            solver.reach(&hand, at(p.pluck), f, ext, e.index, "pluck")?,
            solver.reach(&hand, at(p.retract), f, ext, e.index, "retract")?,
        ];
        targets.push(Targets { i, stroke, layers, contact: 2 });
    }
    Ok(solver.poses(targets))
}

/// The left hand's targets for every event it touches or presses (approach, contact), on one
/// branch path that keeps clear of the right arm at the same event (`right`): near the yueshan
/// the branch the left arm comes from can put its wrist where the right hand plucks.
pub fn left_poses(rig: &Rig, g: &GuqinGeometry, score: &Score, right: &Poses) -> Result<Poses, PlanError> {
    let mut solver = Solver::new(rig, g, Side::Left)?;
    let scene = Scene::new(rig, g)?;
    let c = &rig.contact;
    let finger = rig.hand(Side::Left)?.working_finger.unwrap_or(Finger::Index);
    let out = Extended::from(finger);
    let mut targets = Vec::new();
    for (i, e) in score.events.iter().enumerate() {
        let Some((string, articulation)) = e.left_note() else { continue };
        let Some(u) = articulation.left_fraction() else { continue };
        // An approach into the note presses where it starts.
        let u = e.ornaments.approach_start(u).unwrap_or(u);
        let contact = LeftContact::of(rig, g, string, articulation, finger);
        let point = g.string(string).at(u);
        let layers = vec![
            solver.reach(&contact.hand, contact.frame.offset(point, c.approach), finger, out, e.index, "approach")?,
            solver.reach(&contact.hand, contact.tip(g, u), finger, out, e.index, "contact")?,
        ];
        // The right hand at this event's pluck and, since a stopped note is held until the
        // next onset, on its way to the next event and at its pluck.
        let mut plucks: Vec<(JointVector, Extended)> =
            right.of(i).into_iter().flat_map(|r| r.q.iter().map(|q| (*q, r.stroke.extended()))).collect();
        if let (Some(r), Some(next)) = (right.of(i), right.of(i + 1)) {
            let (from, to) = (r.q[r.q.len() - 1], next.q[0]);
            let ext = next.stroke.extended();
            plucks.extend([0.25, 0.5, 0.75].map(|s| (std::array::from_fn(|j| from[j] + (to[j] - from[j]) * s), ext)));
            plucks.extend(next.q.iter().map(|q| (*q, ext)));
        }
        let plucks: Vec<Posture> = plucks.iter().map(|(q, f)| scene.posture(Side::Right, q, *f)).collect();
        for &k in &layers {
            solver.avoid(k, |q| {
                let left = scene.posture(Side::Left, q, out);
                plucks.iter().any(|r| r.within(&left, ARM_CLEARANCE_M))
            });
        }
        targets.push(Targets { i, stroke: Stroke::one(finger), layers, contact: 1 });
    }
    let mut poses = solver.poses(targets);
    // A note slid elsewhere is let go there: the pose above its last place, reached from the
    // contact along the string as the slide goes, is where the hand leaves from.
    for ep in &mut poses.events {
        let e = &score.events[ep.i];
        let Some((string, articulation)) = e.left_note() else { continue };
        let Some(u) = articulation.left_fraction() else { continue };
        let (from, to) = (e.ornaments.approach_start(u).unwrap_or(u), e.ornaments.end_fraction(u));
        if from == to {
            continue;
        }
        let hand = AlongString { rig, g, string, articulation, event: e.index };
        let along = (1..=LEAVE_STEPS).map(|k| from + (to - from) * k as f64 / LEAVE_STEPS as f64);
        let pressed = hand.pressed(along, ep.q[1])?;
        ep.q.push(hand.above(to, pressed[LEAVE_STEPS - 1])?);
    }
    Ok(poses)
}

/// Steps along the string from a slid note's contact to its last place, each solved from the
/// one before so the arm keeps its branch.
const LEAVE_STEPS: usize = 50;

/// Where the left hand's working fingertip goes on a string to touch or press it, and how the
/// hand is turned there.
struct LeftContact {
    frame: StringFrame,
    hand: Rotation3<f64>,
    string: guqin_core::instrument::StringId,
    /// The contact's offset from the string's line in its frame (the calibrated height and offset
    /// across in).
    depth: [f64; 3],
}

impl LeftContact {
    fn of(
        rig: &Rig,
        g: &GuqinGeometry,
        string: guqin_core::instrument::StringId,
        articulation: Articulation,
        finger: Finger,
    ) -> LeftContact {
        let c = &rig.contact;
        let depth = if matches!(articulation, Articulation::Stopped { .. }) { c.press } else { c.touch };
        // The calibrated contact height and offset across for this finger on this string.
        let (dy, dz) = rig
            .primitives
            .as_ref()
            .and_then(|l| l.contact(finger, string))
            .map_or((0.0, 0.0), |c| (c.across, c.height));
        let frame = g.frame(string);
        LeftContact { hand: along(&frame), frame, string, depth: [depth[0], depth[1] + dy, depth[2] + dz] }
    }

    /// The fingertip in contact at sounding fraction `u`, guqin frame.
    fn tip(&self, g: &GuqinGeometry, u: f64) -> Point3<f64> {
        self.frame.offset(g.string(self.string).at(u), self.depth)
    }
}

/// The left hand on one note's string, moving along it: a slide or a vibrato keeps the
/// fingertip on the string at its press depth while it moves. Each configuration is solved from
/// the one before, so the arm stays on its branch.
pub struct AlongString<'a> {
    pub rig: &'a Rig,
    pub g: &'a GuqinGeometry,
    pub string: guqin_core::instrument::StringId,
    pub articulation: Articulation,
    pub event: usize,
}

impl AlongString<'_> {
    /// Pressed at each sounding fraction in turn, from `from` (the press at the first).
    pub fn pressed(
        &self,
        fractions: impl IntoIterator<Item = f64>,
        from: JointVector,
    ) -> Result<Vec<JointVector>, PlanError> {
        self.solve(fractions, from, None)
    }

    /// The approach pose above the string at sounding fraction `u`, from `from`.
    pub fn above(&self, u: f64, from: JointVector) -> Result<JointVector, PlanError> {
        Ok(self.solve([u], from, Some(self.rig.contact.approach))?[0])
    }

    /// At each fraction, at the contact's depth or at `depth` in the string's frame.
    fn solve(
        &self,
        fractions: impl IntoIterator<Item = f64>,
        from: JointVector,
        depth: Option<[f64; 3]>,
    ) -> Result<Vec<JointVector>, PlanError> {
        let AlongString { rig, g, string, articulation, event } = *self;
        let side = Side::Left;
        let model = rig.arm_model(side)?;
        let finger = rig.hand(side)?.working_finger.unwrap_or(Finger::Index);
        let offset = rig
            .hand(side)?
            .tip_in_flange(finger, Extended::from(finger))
            .ok_or(PlanError::NoFinger { event, string: string.number() })?;
        let mut contact = LeftContact::of(rig, g, string, articulation, finger);
        if let Some(d) = depth {
            contact.depth = d;
        }
        let base_from_guqin = rig.arm(side).base.iso().inverse() * g.world_from_guqin.iso();
        let rotation = UnitQuaternion::from_rotation_matrix(&contact.hand);
        let mut q = from;
        fractions
            .into_iter()
            .map(|u| {
                let flange = contact.tip(g, u) - contact.hand * offset.coords;
                let target = base_from_guqin * Isometry3::from_parts(Translation3::from(flange.coords), rotation);
                q = ik::solve(&model, &target, &q).ok_or(PlanError::Unreachable { event, side, what: "a slide" })?;
                Ok(q)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_event(string: u8, mode: &str, hui: u8) -> Score {
        let toml =
            format!("[[event]]\nstring = {string}\nmode = \"{mode}\"\nhui = {hui}\nioi = 1.0\nfinger = \"index\"\n");
        guqin_core::score::parse_score(&toml, "one.toml").unwrap()
    }

    #[test]
    fn the_left_arm_takes_the_branch_that_keeps_clear_of_the_right_hand_at_the_pluck() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let scene = crate::collision::Scene::new(&rig, &g).unwrap();
        for string in [1, 4, 7] {
            for hui in [3, 4] {
                let score = one_event(string, "harmonic", hui);
                let right = right_poses(&rig, &g, &score, &[Stroke::one(Finger::Index)]).unwrap();
                let left = left_poses(&rig, &g, &score, &right).unwrap();
                let clearance = |l: &JointVector| {
                    right.events[0]
                        .q
                        .iter()
                        .map(|r| scene.between_arms((r, Finger::Index.into()), (l, Finger::Index.into())))
                        .fold(f64::INFINITY, f64::min)
                };
                let chosen = left.events[0].q.iter().map(clearance).fold(f64::INFINITY, f64::min);
                // The branch the path would take without looking at the right arm: the one
                // nearest the ready pose.
                let mut solver = Solver::new(&rig, &g, Side::Left).unwrap();
                let e = &score.events[0];
                let (frame, point) =
                    (g.frame(e.string), g.string(e.string).at(e.articulation.left_fraction().unwrap()));
                let k = solver
                    .reach(
                        &along(&frame),
                        frame.offset(point, rig.contact.touch),
                        Finger::Index,
                        Finger::Index.into(),
                        1,
                        "contact",
                    )
                    .unwrap();
                let nearest = solver.resolve()[k].1;
                eprintln!(
                    "string {string} hui {hui}: {:.1} mm from the right arm (the nearest branch: {:.1} mm)",
                    chosen * 1e3,
                    clearance(&nearest) * 1e3
                );
                assert!(chosen >= ARM_CLEARANCE_M, "string {string} hui {hui}: {chosen} m");
                assert!(clearance(&nearest) < 0.0, "the nearest branch meets the right hand here");
            }
        }
    }
}
