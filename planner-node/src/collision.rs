//! Collision checks with parry3d: a capsule per link of both arms and per part of both hands,
//! boxes for the guqin body and the table, and the clearance of every sampled state.
//!
//! The extended finger is meant to touch the strings (and, pressing, the board), so its capsule
//! is checked against the other arm and the table but not against the guqin body; the curled
//! fingers, the palm and every link are checked against everything.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::{Clearance, Schedule, Side};
use guqin_core::rig::{HandModel, Rig};
use guqin_core::robot::{ARM_DOF, ArmModel, JointVector};
use guqin_core::score::{Extended, Finger};
use nalgebra::{Isometry3, Point3, Translation3};
use parry3d_f64::bounding_volume::{Aabb, BoundingVolume};
use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::query;
use parry3d_f64::shape::{Capsule, Cuboid, Shape};

use crate::PlanError;

/// Links whose capsules start at the arm's mount: they stand on the table by design.
const MOUNTED_LINKS: usize = 2;
/// The table top is the world plane z = 0; the slab below it is this thick, m.
const TABLE_THICKNESS: f64 = 0.05;
/// Half extent of the table around the world origin, m.
const TABLE_HALF_EXTENT: f64 = 2.0;

/// A body of the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Body {
    Link { side: Side, link: usize },
    Palm(Side),
    Finger { side: Side, finger: Finger },
    Guqin,
    Table,
}

impl std::fmt::Display for Body {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Body::Link { side, link } => write!(f, "{side} arm link {link}"),
            Body::Palm(side) => write!(f, "{side} palm"),
            Body::Finger { side, finger } => write!(f, "{side} {finger:?} finger"),
            Body::Guqin => f.write_str("guqin body"),
            Body::Table => f.write_str("table"),
        }
    }
}

/// One capsule of an arm at one instant, in the world frame.
struct Part {
    body: Body,
    capsule: Capsule,
    aabb: Aabb,
    /// Whether it may touch the guqin (the extended finger) or the table (the mounted links).
    touches_guqin: bool,
    touches_table: bool,
    /// Lower bounds of its distance to the guqin and to the table: the last measurement less
    /// how far the capsule has moved since (a capsule moves no point farther than its ends).
    lower: [f64; 2],
}

impl Part {
    fn new(body: Body, capsule: Capsule, touches_guqin: bool, touches_table: bool) -> Self {
        let (a, b, r) = (capsule.segment.a, capsule.segment.b, Vector::splat(capsule.radius));
        Part {
            body,
            aabb: Aabb::new(a.min(b) - r, a.max(b) + r),
            capsule,
            touches_guqin,
            touches_table,
            lower: [f64::NEG_INFINITY; 2],
        }
    }

    /// Carries the distance bounds of the same part at the previous instant over to this one.
    fn follow(&mut self, before: &Part) {
        let moved = (self.capsule.segment.a - before.capsule.segment.a)
            .length()
            .max((self.capsule.segment.b - before.capsule.segment.b).length())
            + (self.capsule.radius - before.capsule.radius).abs();
        self.lower = before.lower.map(|l| l - moved);
    }
}

/// An arm's configuration and the fingers its hand has out.
type ArmPose = (JointVector, Extended);

/// The first pass of the check measures every this many states (at 200 Hz, 125 ms apart).
const ANCHOR_EVERY: usize = 25;

/// One arm's parts at the last pose measured.
#[derive(Default)]
struct ArmState {
    parts: Vec<Part>,
    pose: Option<ArmPose>,
}

/// One state of the schedule: both arms' poses, and the event it counts towards.
struct Instant {
    t: f64,
    /// The event of the phase either arm is in (the right arm's first).
    event: Option<usize>,
    /// The next event either arm begins, between phases.
    upcoming: Option<usize>,
    poses: [ArmPose; 2],
}

impl Instant {
    fn collision(&self, c: &Closest) -> PlanError {
        PlanError::Collision {
            event: self.event.or(self.upcoming).unwrap_or(0),
            t_s: self.t,
            a: c.a.to_string(),
            b: c.b.to_string(),
            depth_m: -c.distance,
        }
    }
}

/// The states of a schedule in time order, on the finer of the two arms' grids.
struct Instants<'s> {
    schedule: &'s Schedule,
    start: f64,
    rate: f64,
    k: usize,
    n: usize,
    /// Per arm, the phase at or after the last state.
    cursors: [usize; 2],
}

impl<'s> Instants<'s> {
    fn new(schedule: &'s Schedule) -> Self {
        let rate = schedule.right.rate_hz.max(schedule.left.rate_hz);
        let start =
            schedule.right.start_s.min(schedule.left.start_s) + schedule.right.latency_s.min(schedule.left.latency_s);
        let end =
            schedule.right.end_s().max(schedule.left.end_s()) + schedule.right.latency_s.max(schedule.left.latency_s);
        let n = ((end - start) * rate).ceil() as usize + 1;
        Instants { schedule, start, rate, k: 0, n, cursors: [0; 2] }
    }
}

impl Iterator for Instants<'_> {
    type Item = Instant;

    fn next(&mut self) -> Option<Instant> {
        if self.k >= self.n {
            return None;
        }
        let t = self.start + self.k as f64 / self.rate;
        self.k += 1;
        let mut event = None;
        let mut upcoming = None;
        let poses = [Side::Right, Side::Left].map(|side| {
            let traj = self.schedule.trajectory(side);
            let cursor = &mut self.cursors[usize::from(side == Side::Left)];
            // Phases are in time order: a cursor finds the one at t.
            while *cursor < traj.phases.len() && traj.phases[*cursor].end_s <= t {
                *cursor += 1;
            }
            let active = traj.phases.get(*cursor).filter(|p| p.start_s <= t);
            event = event.or(active.map(|p| p.event));
            upcoming = upcoming.or(traj.phases.get(*cursor).map(|p| p.event));
            // The hand keeps the fingers of its last phase extended until the next one.
            let finger = active.or(cursor.checked_sub(1).map(|c| &traj.phases[c])).map(|p| p.extended());
            (traj.command_for(t).expect("trajectories are never empty"), finger.unwrap_or_default())
        });
        Some(Instant { t, event, upcoming, poses })
    }
}

/// A state measured in full by the check's first pass.
struct Anchor {
    k: usize,
    poses: [ArmPose; 2],
    closest: Closest,
    apart: Apart,
}

/// The smallest clearances found so far: overall (with its instant) and per event.
struct Minima {
    overall: Option<(Closest, f64)>,
    per_event: Vec<Option<f64>>,
}

impl Minima {
    fn new(events: usize) -> Self {
        Minima { overall: None, per_event: vec![None; events] }
    }

    /// Only what is nearer than this at `s` could lower a minimum kept (its event's, or the
    /// overall one between events).
    fn bound(&self, s: &Instant) -> f64 {
        match s.event {
            Some(e) => self.per_event[e - 1].unwrap_or(f64::INFINITY),
            None => self.overall.map_or(f64::INFINITY, |(c, _)| c.distance),
        }
    }

    /// Takes the closest pair measured at `s`; a collision is the error.
    fn take(&mut self, s: &Instant, c: Closest) -> Result<(), PlanError> {
        if c.distance < 0.0 {
            return Err(s.collision(&c));
        }
        if let Some(e) = s.event {
            let slot = &mut self.per_event[e - 1];
            *slot = Some(slot.map_or(c.distance, |d| d.min(c.distance)));
        }
        if self.overall.is_none_or(|(o, _)| c.distance < o.distance) {
            self.overall = Some((c, s.t));
        }
        Ok(())
    }

    /// Writes the events' clearances and returns the overall one.
    fn report(self, schedule: &mut Schedule) -> Clearance {
        for (e, c) in schedule.events.iter_mut().zip(self.per_event) {
            e.clearance_m = c;
        }
        let (c, t) = self.overall.expect("a schedule has at least one state");
        Clearance { distance_m: c.distance, t_s: t, bodies: [c.a.to_string(), c.b.to_string()] }
    }
}

/// For every joint of an arm, how far from the joint's origin any capsule end beyond it can
/// be: the lengths from frame to frame of the chain from it on (the same at every
/// configuration) plus the farthest end of the hand's capsules from the flange.
fn reach(model: &ArmModel, hand: &HandModel, q: &JointVector) -> JointVector {
    let frames: Vec<Point3<f64>> =
        model.link_frames(q).iter().map(|(_, t)| Point3::from(t.translation.vector)).collect();
    let hand_reach = hand
        .fingers
        .keys()
        .flat_map(|&f| {
            [Extended::NONE, Extended::of([f])].into_iter().flat_map(move |e| {
                let tip = hand.tip_in_flange(f, e).expect("a finger of the hand");
                [tip.coords.norm(), Point3::new(tip.x, tip.y, hand.palm_length).coords.norm()]
            })
        })
        .fold(hand.palm_length, f64::max);
    let mut from = 0;
    model.moving_frames(q).iter().enumerate().fold([0.0; ARM_DOF], |mut r, (j, (origin, _))| {
        // The joint's own frame; from the base if it cannot be told (longer, still a bound).
        from = (from..frames.len()).find(|&i| (frames[i].coords - origin).norm() < 1e-9).unwrap_or(0);
        r[j] = frames[from..].windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>() + hand_reach;
        r
    })
}

/// One arm's capsules at one configuration.
pub(crate) struct Posture(Vec<Part>);

impl Posture {
    /// Whether the two postures come nearer each other than `distance` (bounding boxes first).
    pub(crate) fn within(&self, other: &Posture, distance: f64) -> bool {
        self.0.iter().any(|a| {
            other.0.iter().any(|b| {
                gap(&a.aabb, &b.aabb) < distance
                    && signed_distance(&Pose::IDENTITY, &a.capsule, &Pose::IDENTITY, &b.capsule) < distance
            })
        })
    }
}

/// A box of the static scene, with its bounding box computed once.
struct Obstacle {
    body: Body,
    pose: Pose,
    shape: Cuboid,
    aabb: Aabb,
}

impl Obstacle {
    fn new(body: Body, pose: Pose, shape: Cuboid) -> Self {
        Obstacle { body, aabb: shape.compute_aabb(&pose), pose, shape }
    }

    /// Whether `part` is meant to touch this body (and so is not checked against it).
    fn touched_by(&self, part: &Part) -> bool {
        match self.body {
            Body::Guqin => part.touches_guqin,
            _ => part.touches_table,
        }
    }
}

/// The static scene and both arms' collision models.
pub struct Scene<'a> {
    rig: &'a Rig,
    arms: [(Side, ArmModel, &'a HandModel); 2],
    /// The guqin body and the table, in the order of `Part::lower`.
    obstacles: [Obstacle; 2],
    /// Per arm and joint, the reach of [`reach`].
    reach: [JointVector; 2],
}

/// The smallest clearance found so far, and between what.
#[derive(Debug, Clone, Copy)]
struct Closest {
    distance: f64,
    a: Body,
    b: Body,
}

impl<'a> Scene<'a> {
    pub fn new(rig: &'a Rig, g: &GuqinGeometry) -> Result<Self, PlanError> {
        let m = &rig.guqin.model;
        let centre = Point3::new((m.board_x[0] + m.board_x[1]) / 2.0, 0.0, -m.board_thickness / 2.0);
        let board = g.world_from_guqin.iso() * Translation3::from(centre.coords);
        let half = Vector::new((m.board_x[1] - m.board_x[0]) / 2.0, m.board_width / 2.0, m.board_thickness / 2.0);
        let table = Isometry3::translation(0.0, 0.0, -TABLE_THICKNESS / 2.0);
        let arms = [
            (Side::Right, rig.arm_model(Side::Right)?, rig.hand(Side::Right)?),
            (Side::Left, rig.arm_model(Side::Left)?, rig.hand(Side::Left)?),
        ];
        let reach = arms.each_ref().map(|(side, model, hand)| reach(model, hand, &rig.arm(*side).home));
        Ok(Scene {
            rig,
            arms,
            reach,
            obstacles: [
                Obstacle::new(Body::Guqin, board.into(), Cuboid::new(half)),
                Obstacle::new(
                    Body::Table,
                    table.into(),
                    Cuboid::new(Vector::new(TABLE_HALF_EXTENT, TABLE_HALF_EXTENT, TABLE_THICKNESS / 2.0)),
                ),
            ],
        })
    }

    /// The capsules of one arm and its hand at `q`, with `extended` the fingers it plays with.
    fn parts(&self, arm: usize, q: &JointVector, extended: Extended) -> Vec<Part> {
        let (side, model, hand) = &self.arms[arm];
        let cfg = self.rig.arm(*side);
        let base = cfg.base.iso();
        let world = |p: Point3<f64>| -> Vector {
            let w = base * p;
            Vector::new(w.x, w.y, w.z)
        };
        let frames = model.link_frames(q);
        let mut points = vec![Point3::origin()];
        points.extend(frames.iter().map(|(_, t)| Point3::from(t.translation.vector)));
        points.dedup_by(|a, b| (*a - *b).norm() < 1e-6);
        let mut parts: Vec<Part> = points
            .windows(2)
            .enumerate()
            .map(|(link, w)| {
                Part::new(
                    Body::Link { side: *side, link: link + 1 },
                    Capsule::new(world(w[0]), world(w[1]), cfg.link_radius),
                    false,
                    link < MOUNTED_LINKS,
                )
            })
            .collect();
        let flange = frames.last().map_or_else(Isometry3::identity, |(_, t)| *t);
        let palm_end = flange * Point3::new(0.0, 0.0, hand.palm_length);
        parts.push(Part::new(
            Body::Palm(*side),
            Capsule::new(world(flange * Point3::origin()), world(palm_end), hand.palm_radius),
            false,
            false,
        ));
        for &finger in hand.fingers.keys() {
            let Some(tip) = hand.tip_in_flange(finger, extended) else { continue };
            let root = Point3::new(tip.x, tip.y, hand.palm_length);
            let capsule = Capsule::new(world(flange * root), world(flange * tip), hand.tip_radius);
            parts.push(Part::new(Body::Finger { side: *side, finger }, capsule, extended.contains(finger), false));
        }
        parts
    }

    /// Clearance of every state of the schedule, on the finer of the two arms' grids: the
    /// smallest overall and per event (in `events[i].clearance_m`), or the first collision.
    ///
    /// The same as measuring every state, without measuring most: a first pass measures every
    /// `ANCHOR_EVERY`-th state, which bounds each event's minimum from above; a state between
    /// two measured ones is nearer than either by at most how far the arms can have moved
    /// (`Scene::moved`), and is measured only where that lower bound does not clear the
    /// minimum of its event (or zero, so that no collision is missed).
    pub fn check(&self, schedule: &mut Schedule) -> Result<Clearance, PlanError> {
        let instants = || Instants::new(schedule);
        let mut anchors: Vec<Anchor> = Vec::new();
        let mut upper = vec![f64::INFINITY; schedule.events.len()];
        let mut upper_overall = f64::INFINITY;
        let mut arms = [ArmState::default(), ArmState::default()];
        let last = instants().n - 1;
        for (k, s) in instants().enumerate().filter(|(k, _)| k % ANCHOR_EVERY == 0 || *k == last) {
            self.pose(&mut arms, &s);
            let [right, left] = &mut arms;
            let (c, apart) = self.closest_by_kind(&mut right.parts, &mut left.parts);
            if let Some(e) = s.event {
                upper[e - 1] = upper[e - 1].min(c.distance);
            }
            upper_overall = upper_overall.min(c.distance);
            anchors.push(Anchor { k, poses: s.poses, closest: c, apart });
        }
        let mut minima = Minima::new(schedule.events.len());
        let mut arms = [ArmState::default(), ArmState::default()];
        // The last state measured in this pass, and lower bounds of its clearances.
        let mut measured: Option<([ArmPose; 2], Apart)> = None;
        let mut next = 0;
        for (k, s) in instants().enumerate() {
            let bound = minima.bound(&s);
            while anchors[next].k < k {
                next += 1;
            }
            let after = &anchors[next];
            let c = if after.k == k {
                Some(after.closest).filter(|c| c.distance < bound)
            } else {
                let before = &anchors[next - 1];
                let from = |poses: &[ArmPose; 2], apart: &Apart| {
                    let [r, l] = self.moved(poses, &s.poses);
                    (apart.right - r).min(apart.left - l).min(apart.arms - r - l)
                };
                let lower = from(&before.poses, &before.apart)
                    .max(from(&after.poses, &after.apart))
                    .max(measured.map_or(f64::NEG_INFINITY, |(poses, apart)| from(&poses, &apart)));
                // Below its event's minimum it would lower that; at the overall minimum before
                // any state has reached it, it would be the first to; below zero it collides.
                let threshold = match s.event {
                    Some(e) => upper[e - 1],
                    None => upper_overall,
                }
                .max(0.0);
                let reached = minima.overall.is_some_and(|(o, _)| o.distance <= lower);
                if lower > threshold || (lower == threshold && reached) {
                    continue;
                }
                self.pose(&mut arms, &s);
                let [right, left] = &mut arms;
                let c = self.closest(&mut right.parts, &mut left.parts, bound);
                let d = c.map_or(bound, |c| c.distance);
                measured = Some((s.poses, Apart { right: d, left: d, arms: d }));
                c
            };
            if let Some(c) = c {
                minima.take(&s, c)?;
            }
        }
        Ok(minima.report(schedule))
    }

    /// [`Scene::check`] measuring every state.
    #[cfg(test)]
    pub(crate) fn check_every_state(&self, schedule: &mut Schedule) -> Result<Clearance, PlanError> {
        let mut minima = Minima::new(schedule.events.len());
        let mut arms = [ArmState::default(), ArmState::default()];
        for s in Instants::new(schedule) {
            self.pose(&mut arms, &s);
            let [right, left] = &mut arms;
            if let Some(c) = self.closest(&mut right.parts, &mut left.parts, minima.bound(&s)) {
                minima.take(&s, c)?;
            }
        }
        Ok(minima.report(schedule))
    }

    /// Brings both arms' parts to one state.
    fn pose(&self, arms: &mut [ArmState; 2], s: &Instant) {
        for (i, state) in arms.iter_mut().enumerate() {
            let (q, finger) = s.poses[i];
            if state.pose != Some((q, finger)) {
                let mut parts = self.parts(i, &q, finger);
                for (p, before) in parts.iter_mut().zip(&state.parts) {
                    p.follow(before);
                }
                state.parts = parts;
                state.pose = Some((q, finger));
            }
        }
    }

    /// How far any point of either arm's capsules can be from where it was with the arms at
    /// `from` (infinite where a hand's fingers change): turning joint j alone by d moves no
    /// point farther than d times its reach, and any change of configuration is one joint
    /// turned after another.
    fn moved(&self, from: &[ArmPose; 2], to: &[ArmPose; 2]) -> [f64; 2] {
        std::array::from_fn(|i| {
            let ((a, fa), (b, fb)) = (from[i], to[i]);
            if fa != fb {
                return f64::INFINITY;
            }
            (0..ARM_DOF).map(|j| (b[j] - a[j]).abs() * self.reach[i][j]).sum::<f64>()
        })
    }

    /// How far apart the two arms (links, palms and fingers) are with the right arm at `right`
    /// and the left at `left`, each with its extended fingers; negative by the depth where they
    /// overlap.
    #[cfg(test)]
    pub(crate) fn between_arms(&self, right: (&JointVector, Extended), left: (&JointVector, Extended)) -> f64 {
        let (r, l) = (self.posture(Side::Right, right.0, right.1), self.posture(Side::Left, left.0, left.1));
        r.0.iter()
            .flat_map(|a| {
                l.0.iter().map(move |b| signed_distance(&Pose::IDENTITY, &a.capsule, &Pose::IDENTITY, &b.capsule))
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// One arm's capsules at `q` with the fingers `extended`, kept for repeated queries.
    pub(crate) fn posture(&self, side: Side, q: &JointVector, extended: Extended) -> Posture {
        Posture(self.parts(usize::from(side == Side::Left), q, extended))
    }

    /// How far the arm on `side` (links, palm and fingers) is from the other arm and from the
    /// guqin and the table, each arm at its configuration with its extended fingers; negative
    /// by the depth of an overlap. Pairs whose bounding boxes are `enough` apart are not
    /// measured: the answer is exact below `enough`, and at least `enough` otherwise.
    pub(crate) fn clearance_of(
        &self,
        side: Side,
        own: (&JointVector, Extended),
        other: (&JointVector, Extended),
        enough: f64,
    ) -> f64 {
        let i = usize::from(side == Side::Left);
        let (mine, theirs) = (self.parts(i, own.0, own.1), self.parts(1 - i, other.0, other.1));
        let mut least = enough;
        for p in &mine {
            let obstacles =
                self.obstacles.iter().filter(|o| !o.touched_by(p)).map(|o| (&o.pose, &o.shape as &dyn Shape, &o.aabb));
            let arm = theirs.iter().map(|b| (&Pose::IDENTITY, &b.capsule as &dyn Shape, &b.aabb));
            for (pose, shape, aabb) in obstacles.chain(arm) {
                if gap(&p.aabb, aabb) < least {
                    least = least.min(signed_distance(&Pose::IDENTITY, &p.capsule, pose, shape));
                }
            }
        }
        least
    }

    /// The closest pair at one instant if it is nearer than `bound` (pairs whose bounding boxes
    /// are farther apart than that are not measured).
    fn closest(&self, right: &mut [Part], left: &mut [Part], bound: f64) -> Option<Closest> {
        let mut best: Option<Closest> = None;
        for part in right.iter_mut().chain(left.iter_mut()) {
            for (k, o) in self.obstacles.iter().enumerate() {
                if !o.touched_by(part) {
                    let mut lower = part.lower[k];
                    consider(&mut best, bound, part, &mut lower, (o.body, &o.pose, &o.shape, &o.aabb));
                    part.lower[k] = lower;
                }
            }
        }
        let hull = |parts: &[Part]| parts.iter().skip(1).fold(parts[0].aabb, |a, p| a.merged(&p.aabb));
        if gap(&hull(right), &hull(left)) < best.map_or(bound, |c| c.distance) {
            for a in right.iter() {
                for b in left.iter() {
                    consider(
                        &mut best,
                        bound,
                        a,
                        &mut { f64::NEG_INFINITY },
                        (b.body, &Pose::IDENTITY, &b.capsule, &b.aabb),
                    );
                }
            }
        }
        best
    }

    /// The closest pair at one instant, and the clearance of each kind of pair (the closest
    /// pair the nearest of them, and of equally near pairs the one [`Scene::closest`] finds).
    fn closest_by_kind(&self, right: &mut [Part], left: &mut [Part]) -> (Closest, Apart) {
        let distance = |c: Option<(Closest, usize)>| c.map_or(f64::INFINITY, |(c, _)| c.distance);
        // Pairs in the order of their lower bounds, until the nearest so far is no farther.
        let nearest = |mut pairs: Vec<(f64, usize, &Part, Body, &Pose, &dyn Shape)>, limit: f64| {
            pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
            let mut best: Option<(Closest, usize)> = None;
            let mut measured = Vec::new();
            for (lower, order, a, body, pose, shape) in pairs {
                if lower >= limit || lower > distance(best) {
                    break;
                }
                let d = signed_distance(&Pose::IDENTITY, &a.capsule, pose, shape);
                measured.push((order, d));
                if best.is_none_or(|(c, o)| d < c.distance || (d == c.distance && order < o)) {
                    best = Some((Closest { distance: d, a: a.body, b: body }, order));
                }
            }
            (best, measured)
        };
        let to_obstacles = |parts: &mut [Part], first: usize| {
            let k_of = |order: usize| (order - first) % 2;
            let pairs = parts
                .iter()
                .enumerate()
                .flat_map(|(i, p)| self.obstacles.iter().enumerate().map(move |(k, o)| (i, k, p, o)))
                .filter(|(_, _, p, o)| !o.touched_by(p))
                .map(|(i, k, p, o)| {
                    (
                        p.lower[k].max(gap(&p.aabb, &o.aabb)),
                        first + 2 * i + k,
                        p,
                        o.body,
                        &o.pose,
                        &o.shape as &dyn Shape,
                    )
                })
                .collect();
            let (best, measured) = nearest(pairs, f64::INFINITY);
            for (order, d) in measured {
                parts[(order - first) / 2].lower[k_of(order)] = d;
            }
            best
        };
        let r = to_obstacles(right, 0);
        let l = to_obstacles(left, 2 * right.len());
        // The arms are measured only below `ARMS_BEYOND` past the nearer arm's clearance (a
        // lower bound of theirs otherwise).
        let limit = distance(r).min(distance(l)) + ARMS_BEYOND;
        let first = 2 * (right.len() + left.len());
        let pairs = right
            .iter()
            .enumerate()
            .flat_map(|(i, a)| left.iter().enumerate().map(move |(j, b)| (i, j, a, b)))
            .map(|(i, j, a, b)| {
                let order = first + i * left.len() + j;
                (gap(&a.aabb, &b.aabb), order, a, b.body, &Pose::IDENTITY, &b.capsule as &dyn Shape)
            })
            .collect();
        let (arms, _) = nearest(pairs, limit);
        let apart = Apart { right: distance(r), left: distance(l), arms: distance(arms).min(limit) };
        let closest = [r, l, arms]
            .into_iter()
            .flatten()
            .reduce(|a, b| if b.0.distance < a.0.distance { b } else { a })
            .expect("an arm has parts");
        (closest.0, apart)
    }
}

/// How far beyond the nearer arm's clearance to the guqin and the table the check's first pass
/// measures the arms' from each other, m: farther, they are not the nearest pair before one
/// of them has moved this far.
const ARMS_BEYOND: f64 = 0.2;

/// The clearances of one state by kind of pair.
#[derive(Debug, Clone, Copy)]
struct Apart {
    /// The right arm from the guqin and the table.
    right: f64,
    /// The left arm from them.
    left: f64,
    /// The arms from each other.
    arms: f64,
}

/// Measures a part against a body unless a lower bound of their distance (their boxes' gap,
/// or `lower`, kept from an earlier measurement) already reaches the closest pair so far (or
/// `bound`); `lower` becomes the measured distance.
fn consider(
    best: &mut Option<Closest>,
    bound: f64,
    a: &Part,
    lower: &mut f64,
    (body, pose, shape, aabb): (Body, &Pose, &dyn Shape, &Aabb),
) {
    let limit = best.map_or(bound, |c| c.distance);
    if *lower >= limit || gap(&a.aabb, aabb) >= limit {
        return;
    }
    let d = signed_distance(&Pose::IDENTITY, &a.capsule, pose, shape);
    *lower = d;
    if d < limit {
        *best = Some(Closest { distance: d, a: a.body, b: body });
    }
}

/// Distance between two boxes (0 where they overlap), a lower bound of their contents'.
fn gap(a: &Aabb, b: &Aabb) -> f64 {
    let d = (a.mins - b.maxs).max(b.mins - a.maxs).max(Vector::ZERO);
    d.length()
}

/// Distance between two shapes, negative by the penetration depth where they overlap.
fn signed_distance(p1: &Pose, s1: &dyn Shape, p2: &Pose, s2: &dyn Shape) -> f64 {
    match query::distance(p1, s1, p2, s2) {
        Ok(d) if d.distance > 0.0 => d.distance,
        _ => query::contact(p1, s1, p2, s2, 0.0).ok().flatten().map_or(0.0, |c| c.dist.min(0.0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::protocol::CompileRequest;
    use guqin_core::score::load_score;

    fn request(file: &str) -> CompileRequest {
        let score = load_score(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores").join(file)).unwrap();
        let rig = Rig::default_rig().unwrap();
        let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        CompileRequest { score, rig, geometry }
    }

    /// Both checks' verdicts on a schedule: the clearance or collision, and every event's.
    fn verdicts(scene: &Scene, schedule: &Schedule) -> [String; 2] {
        let run = |every: bool| {
            let mut s = schedule.clone();
            let r = if every { scene.check_every_state(&mut s) } else { scene.check(&mut s) };
            format!("{r:?} {:?}", s.events.iter().map(|e| e.clearance_m).collect::<Vec<_>>())
        };
        [run(false), run(true)]
    }

    #[test]
    fn skipping_states_finds_what_measuring_every_state_finds() {
        for f in ["cang-hai-xiao-open.toml", "cang-hai-xiao-h7.toml", "techniques.toml"] {
            let req = crate::feasible(&request(f)).unwrap();
            let schedule = crate::compile(&req).unwrap();
            let scene = Scene::new(&req.rig, &req.geometry).unwrap();
            let [fast, every] = verdicts(&scene, &schedule);
            assert!(fast.starts_with("Ok"), "{f}: {fast}");
            assert_eq!(fast, every, "{f}");
            // The left arm's base moved toward the right's: nearer misses, then collisions
            // (the first, as measuring every state finds it).
            let mut collided = false;
            for dx in [0.1, 0.2, 0.3, 0.4] {
                let mut rig = req.rig.clone();
                rig.left.base.xyz[0] -= dx;
                let scene = Scene::new(&rig, &req.geometry).unwrap();
                let [fast, every] = verdicts(&scene, &schedule);
                assert_eq!(fast, every, "{f}, left base {dx} m nearer");
                collided |= fast.contains("Collision");
            }
            assert!(collided, "{f}: some placement collides");
        }
    }

    #[test]
    fn no_capsule_end_moves_farther_than_the_reach_bound() {
        let rig = Rig::default_rig().unwrap();
        let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let scene = Scene::new(&rig, &geometry).unwrap();
        let finger = Extended::of([Finger::Index]);
        for (i, side) in [Side::Right, Side::Left].into_iter().enumerate() {
            let home = rig.arm(side).home;
            for k in 0..50 {
                let q: JointVector = std::array::from_fn(|j| home[j] + 0.7 * ((k * (j + 3)) as f64).sin());
                let (a, b) = (scene.posture(side, &home, finger), scene.posture(side, &q, finger));
                let mut poses = [(home, finger); 2];
                let from = poses;
                poses[i].0 = q;
                let bound = scene.moved(&from, &poses)[i];
                for (pa, pb) in a.0.iter().zip(&b.0) {
                    let (sa, sb) = (pa.capsule.segment, pb.capsule.segment);
                    let moved = (sa.a - sb.a).length().max((sa.b - sb.b).length());
                    assert!(moved <= bound + 1e-12, "{side} {}: {moved} m > {bound} m", pa.body);
                }
            }
        }
    }
}
