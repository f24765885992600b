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
pub(crate) type ArmPose = (JointVector, Extended);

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
    /// Its index among the schedule's states.
    k: usize,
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

    /// The states from the `k`-th on.
    fn from(self, k: usize) -> Self {
        Instants { k, ..self }
    }

    /// The `k`-th state (k not before the last one taken, and within the schedule).
    fn at(&mut self, k: usize) -> Instant {
        self.k = k;
        self.next().expect("a state of the schedule")
    }
}

impl Iterator for Instants<'_> {
    type Item = Instant;

    fn next(&mut self) -> Option<Instant> {
        if self.k >= self.n {
            return None;
        }
        let (k, t) = (self.k, self.start + self.k as f64 / self.rate);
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
        Some(Instant { k, t, event, upcoming, poses })
    }
}

/// A state measured in full by the check's first pass.
struct Anchor {
    k: usize,
    event: Option<usize>,
    poses: [ArmPose; 2],
    closest: Closest,
    apart: Apart,
}

/// Upper bounds of the smallest clearances, from the anchors: per event and overall.
struct Upper {
    per_event: Vec<f64>,
    overall: f64,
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

    /// Takes in the minima of the states after these (the overall minimum stays the earliest
    /// of equally near ones).
    fn merge(&mut self, later: Minima) {
        for (slot, d) in self.per_event.iter_mut().zip(later.per_event) {
            *slot = match (*slot, d) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
        }
        if let Some((c, t)) = later.overall.filter(|(c, _)| self.overall.is_none_or(|(o, _)| c.distance < o.distance)) {
            self.overall = Some((c, t));
        }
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
            other
                .0
                .iter()
                .any(|b| gap(&a.aabb, &b.aabb) < distance && capsule_distance(&a.capsule, &b.capsule) < distance)
        })
    }
}

/// A box of the static scene, with its bounding box computed once.
struct Obstacle {
    body: Body,
    pose: Pose,
    shape: Cuboid,
    aabb: Aabb,
    /// The box's frame from the world's.
    local: Isometry3<f64>,
}

impl Obstacle {
    fn new(body: Body, iso: Isometry3<f64>, shape: Cuboid) -> Self {
        let pose: Pose = iso.into();
        Obstacle { body, aabb: shape.compute_aabb(&pose), pose, shape, local: iso.inverse() }
    }

    /// How far `capsule` is from the box, negative by the depth of an overlap: in closed form
    /// where they are apart, from parry's contact query where they overlap.
    fn distance(&self, capsule: &Capsule) -> f64 {
        let local = |v: Vector| self.local * Point3::new(v.x, v.y, v.z);
        let h = self.shape.half_extents;
        let d = segment_to_box(local(capsule.segment.a), local(capsule.segment.b), [h.x, h.y, h.z]) - capsule.radius;
        if d > 0.0 { d } else { signed_distance(capsule, &self.pose, &self.shape) }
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
    /// Per arm, where its base is in the world.
    bases: [Isometry3<f64>; 2],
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
            bases: arms.each_ref().map(|(side, ..)| rig.arm(*side).base.iso()),
            arms,
            reach,
            obstacles: [
                Obstacle::new(Body::Guqin, board, Cuboid::new(half)),
                Obstacle::new(
                    Body::Table,
                    table,
                    Cuboid::new(Vector::new(TABLE_HALF_EXTENT, TABLE_HALF_EXTENT, TABLE_THICKNESS / 2.0)),
                ),
            ],
        })
    }

    /// The capsules of one arm and its hand at `q`, with `extended` the fingers it plays with.
    fn parts(&self, arm: usize, q: &JointVector, extended: Extended) -> Vec<Part> {
        let (side, model, hand) = &self.arms[arm];
        let cfg = self.rig.arm(*side);
        let vector = |p: Point3<f64>| Vector::new(p.x, p.y, p.z);
        // The link frames in the world, from the arm's mount on.
        let frames = model.link_frames(q);
        let base = &self.bases[arm];
        let mut points = Vec::with_capacity(frames.len() + 1);
        points.push(base * Point3::origin());
        points.extend(frames.iter().map(|(_, t)| base * Point3::from(t.translation.vector)));
        points.dedup_by(|a, b| (*a - *b).norm() < 1e-6);
        let mut parts = Vec::with_capacity(points.len() + hand.fingers.len());
        parts.extend(points.windows(2).enumerate().map(|(link, w)| {
            Part::new(
                Body::Link { side: *side, link: link + 1 },
                Capsule::new(vector(w[0]), vector(w[1]), cfg.link_radius),
                false,
                link < MOUNTED_LINKS,
            )
        }));
        let flange = base * frames.last().map_or_else(Isometry3::identity, |(_, t)| *t);
        let palm_end = flange * Point3::new(0.0, 0.0, hand.palm_length);
        parts.push(Part::new(
            Body::Palm(*side),
            Capsule::new(vector(flange * Point3::origin()), vector(palm_end), hand.palm_radius),
            false,
            false,
        ));
        for &finger in hand.fingers.keys() {
            let Some(tip) = hand.tip_in_flange(finger, extended) else { continue };
            let root = Point3::new(tip.x, tip.y, hand.palm_length);
            let capsule = Capsule::new(vector(flange * root), vector(flange * tip), hand.tip_radius);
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
    ///
    /// Both passes share the states out over the cores in runs of consecutive states.
    pub fn check(&self, schedule: &mut Schedule) -> Result<Clearance, PlanError> {
        let parts = crate::workers::ranges(Instants::new(schedule).n, ANCHOR_EVERY);
        let anchors: Vec<Anchor> =
            crate::workers::map(&parts, |range| self.anchors(schedule, range.clone())).into_iter().flatten().collect();
        let mut upper = Upper { per_event: vec![f64::INFINITY; schedule.events.len()], overall: f64::INFINITY };
        for a in &anchors {
            if let Some(e) = a.event {
                upper.per_event[e - 1] = upper.per_event[e - 1].min(a.closest.distance);
            }
            upper.overall = upper.overall.min(a.closest.distance);
        }
        let mut minima = Minima::new(schedule.events.len());
        for part in crate::workers::map(&parts, |range| self.between(schedule, &anchors, &upper, range.clone())) {
            minima.merge(part?);
        }
        Ok(minima.report(schedule))
    }

    /// The first pass over `range`: every `ANCHOR_EVERY`-th state (and the last) measured.
    fn anchors(&self, schedule: &Schedule, range: std::ops::Range<usize>) -> Vec<Anchor> {
        let mut arms = [ArmState::default(), ArmState::default()];
        let mut instants = Instants::new(schedule);
        let last = instants.n - 1;
        range
            .filter(|k| k % ANCHOR_EVERY == 0 || *k == last)
            .map(|k| {
                let s = instants.at(k);
                self.pose(&mut arms, &s);
                let [right, left] = &mut arms;
                let (closest, apart) = self.closest_by_kind(&mut right.parts, &mut left.parts);
                Anchor { k: s.k, event: s.event, poses: s.poses, closest, apart }
            })
            .collect()
    }

    /// The second pass over `range` (starting at an anchor): the smallest clearances of its
    /// states, measuring only those the anchors' bounds (`upper`) cannot rule out.
    fn between(
        &self,
        schedule: &Schedule,
        anchors: &[Anchor],
        upper: &Upper,
        range: std::ops::Range<usize>,
    ) -> Result<Minima, PlanError> {
        let mut minima = Minima::new(schedule.events.len());
        let mut arms = [ArmState::default(), ArmState::default()];
        // The last state measured in this pass, and lower bounds of its clearances.
        let mut measured: Option<([ArmPose; 2], Apart)> = None;
        let mut next = anchors.partition_point(|a| a.k < range.start);
        for s in Instants::new(schedule).from(range.start).take(range.len()) {
            let k = s.k;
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
                    Some(e) => upper.per_event[e - 1],
                    None => upper.overall,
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
        Ok(minima)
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
    pub(crate) fn moved(&self, from: &[ArmPose; 2], to: &[ArmPose; 2]) -> [f64; 2] {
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
            .flat_map(|a| l.0.iter().map(move |b| capsule_distance(&a.capsule, &b.capsule)))
            .fold(f64::INFINITY, f64::min)
    }

    /// One arm's capsules at `q` with the fingers `extended`, kept for repeated queries.
    pub(crate) fn posture(&self, side: Side, q: &JointVector, extended: Extended) -> Posture {
        Posture(self.parts(usize::from(side == Side::Left), q, extended))
    }

    /// How far a posture (links, palm and fingers) is from the guqin and the table; negative by
    /// the depth of an overlap. Pairs whose bounding boxes are `enough` apart are not measured:
    /// the answer is exact below `enough`, and at least `enough` otherwise.
    pub(crate) fn clearance_to_instrument(&self, posture: &Posture, enough: f64) -> f64 {
        let pairs = posture
            .0
            .iter()
            .flat_map(|p| self.obstacles.iter().filter(|o| !o.touched_by(p)).map(move |o| (p, Against::Obstacle(o))));
        nearest_below(pairs, enough)
    }
}

impl Posture {
    /// How far apart two arms' postures are, as [`Scene::clearance_to_instrument`] measures.
    pub(crate) fn clearance_to(&self, other: &Posture, enough: f64) -> f64 {
        nearest_below(self.0.iter().flat_map(|p| other.0.iter().map(move |o| (p, Against::Part(o)))), enough)
    }
}

/// The least distance of the pairs, exact below `enough` (pairs whose bounding boxes are
/// farther apart than the least so far are not measured), `enough` where none is nearer.
fn nearest_below<'s>(pairs: impl Iterator<Item = (&'s Part, Against<'s>)>, enough: f64) -> f64 {
    pairs.fold(
        enough,
        |least, (p, other)| {
            if gap(&p.aabb, other.aabb()) < least { least.min(other.distance(&p.capsule)) } else { least }
        },
    )
}

impl<'a> Scene<'a> {
    /// The closest pair at one instant if it is nearer than `bound` (pairs whose bounding boxes
    /// are farther apart than that are not measured).
    fn closest(&self, right: &mut [Part], left: &mut [Part], bound: f64) -> Option<Closest> {
        let mut best: Option<Closest> = None;
        for part in right.iter_mut().chain(left.iter_mut()) {
            for (k, o) in self.obstacles.iter().enumerate() {
                if !o.touched_by(part) {
                    let mut lower = part.lower[k];
                    consider(&mut best, bound, part, &mut lower, Against::Obstacle(o));
                    part.lower[k] = lower;
                }
            }
        }
        let hull = |parts: &[Part]| parts.iter().skip(1).fold(parts[0].aabb, |a, p| a.merged(&p.aabb));
        if gap(&hull(right), &hull(left)) < best.map_or(bound, |c| c.distance) {
            for a in right.iter() {
                for b in left.iter() {
                    consider(&mut best, bound, a, &mut { f64::NEG_INFINITY }, Against::Part(b));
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
        let nearest = |mut pairs: Vec<(f64, usize, &Part, Against)>, limit: f64| {
            // Pairs at or past the limit are never measured; of equally near ones all are.
            pairs.retain(|p| p.0 < limit);
            pairs.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
            let mut best: Option<(Closest, usize)> = None;
            let mut measured = Vec::new();
            for (lower, order, a, other) in pairs {
                if lower >= limit || lower > distance(best) {
                    break;
                }
                let d = other.distance(&a.capsule);
                measured.push((order, d));
                if best.is_none_or(|(c, o)| d < c.distance || (d == c.distance && order < o)) {
                    best = Some((Closest { distance: d, a: a.body, b: other.body() }, order));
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
                .map(|(i, k, p, o)| (p.lower[k].max(gap(&p.aabb, &o.aabb)), first + 2 * i + k, p, Against::Obstacle(o)))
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
                (gap(&a.aabb, &b.aabb), order, a, Against::Part(b))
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
fn consider(best: &mut Option<Closest>, bound: f64, a: &Part, lower: &mut f64, other: Against) {
    let limit = best.map_or(bound, |c| c.distance);
    if *lower >= limit || gap(&a.aabb, other.aabb()) >= limit {
        return;
    }
    let d = other.distance(&a.capsule);
    *lower = d;
    if d < limit {
        *best = Some(Closest { distance: d, a: a.body, b: other.body() });
    }
}

/// What a part is measured against: a box of the static scene, or a part of the other arm.
#[derive(Clone, Copy)]
enum Against<'s> {
    Obstacle(&'s Obstacle),
    Part(&'s Part),
}

impl Against<'_> {
    fn body(&self) -> Body {
        match self {
            Against::Obstacle(o) => o.body,
            Against::Part(p) => p.body,
        }
    }

    fn aabb(&self) -> &Aabb {
        match self {
            Against::Obstacle(o) => &o.aabb,
            Against::Part(p) => &p.aabb,
        }
    }

    /// How far `capsule` is from it, negative by the depth of an overlap.
    fn distance(&self, capsule: &Capsule) -> f64 {
        match self {
            Against::Obstacle(o) => o.distance(capsule),
            Against::Part(p) => capsule_distance(capsule, &p.capsule),
        }
    }
}

/// Distance between two boxes (0 where they overlap), a lower bound of their contents'.
fn gap(a: &Aabb, b: &Aabb) -> f64 {
    let d = (a.mins - b.maxs).max(b.mins - a.maxs).max(Vector::ZERO);
    d.length()
}

/// Distance from a capsule (in the world frame) to a box at `pose`, negative by the
/// penetration depth where they overlap.
fn signed_distance(capsule: &Capsule, pose: &Pose, cuboid: &Cuboid) -> f64 {
    match query::distance(&Pose::IDENTITY, capsule, pose, cuboid) {
        Ok(d) if d.distance > 0.0 => d.distance,
        _ => {
            query::contact(&Pose::IDENTITY, capsule, pose, cuboid, 0.0).ok().flatten().map_or(0.0, |c| c.dist.min(0.0))
        }
    }
}

/// Distance from the segment a-b to the box of half extents `h` about the origin (0 where they
/// meet). The squared distance from a point moving along the segment is convex and, between
/// the parameters where the point crosses a face's plane, a quadratic: its least value is at
/// the vertex of one of those pieces or at their ends.
fn segment_to_box(a: Point3<f64>, b: Point3<f64>, h: [f64; 3]) -> f64 {
    let d = b - a;
    // The ends and at most two planes' crossings per axis, on the stack: this is measured at
    // every state the check looks at.
    let (mut cuts, mut len) = ([0.0; 8], 2);
    cuts[1] = 1.0;
    for i in (0..3).filter(|&i| d[i] != 0.0) {
        for t in [(-h[i] - a[i]) / d[i], (h[i] - a[i]) / d[i]].into_iter().filter(|t| *t > 0.0 && *t < 1.0) {
            cuts[len] = t;
            len += 1;
        }
    }
    let cuts = &mut cuts[..len];
    cuts.sort_by(f64::total_cmp);
    let outside = |t: f64| -> [f64; 3] {
        std::array::from_fn(|i| {
            let x = a[i] + t * d[i];
            if x > h[i] {
                x - h[i]
            } else if x < -h[i] {
                x + h[i]
            } else {
                0.0
            }
        })
    };
    let squared = |t: f64| outside(t).iter().map(|e| e * e).sum::<f64>();
    let mut least = squared(0.0).min(squared(1.0));
    for w in cuts.windows(2) {
        // Within the piece the same coordinates are outside, on the same sides: the sum of their
        // squares is least where its derivative vanishes.
        let mid = outside((w[0] + w[1]) / 2.0);
        let (mut num, mut den) = (0.0, 0.0);
        for i in (0..3).filter(|&i| mid[i] != 0.0) {
            let face = if mid[i] > 0.0 { h[i] } else { -h[i] };
            num += (a[i] - face) * d[i];
            den += d[i] * d[i];
        }
        if den > 0.0 {
            least = least.min(squared((-num / den).clamp(w[0], w[1])));
        }
    }
    least.sqrt()
}

/// Distance between two capsules, negative by the depth where they overlap: that of their
/// segments (closest points in closed form, Ericson's *Real-Time Collision Detection* 5.1.9)
/// less both radii. Several times faster than the general query on this, the commonest pair.
fn capsule_distance(c1: &Capsule, c2: &Capsule) -> f64 {
    let (p1, p2) = (c1.segment.a, c2.segment.a);
    let (d1, d2, r) = (c1.segment.b - p1, c2.segment.b - p2, p1 - p2);
    let (a, e, f) = (d1.dot(d1), d2.dot(d2), d2.dot(r));
    const EPS: f64 = 1e-18;
    let (s, t) = if a <= EPS && e <= EPS {
        (0.0, 0.0)
    } else if a <= EPS {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(r);
        if e <= EPS {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let s = if denom > 0.0 { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
            let t = (b * s + f) / e;
            if t < 0.0 {
                ((-c / a).clamp(0.0, 1.0), 0.0)
            } else if t > 1.0 {
                (((b - c) / a).clamp(0.0, 1.0), 1.0)
            } else {
                (s, t)
            }
        }
    };
    ((p1 + d1 * s) - (p2 + d2 * t)).length() - c1.radius - c2.radius
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::request;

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
    fn capsules_are_as_far_apart_as_the_general_query_says() {
        // Crossing, parallel, end to end, overlapping and degenerate (a point) segments.
        let capsule = |a: [f64; 3], b: [f64; 3], r: f64| Capsule::new(Vector::from(a), Vector::from(b), r);
        let mut pairs = vec![
            (capsule([0.0; 3], [1.0, 0.0, 0.0], 0.05), capsule([0.5, -1.0, 0.2], [0.5, 1.0, 0.2], 0.03)),
            (capsule([0.0; 3], [1.0, 0.0, 0.0], 0.05), capsule([0.0, 0.3, 0.0], [1.0, 0.3, 0.0], 0.05)),
            (capsule([0.0; 3], [1.0, 0.0, 0.0], 0.05), capsule([1.2, 0.0, 0.0], [2.0, 0.0, 0.0], 0.05)),
            (capsule([0.0; 3], [1.0, 0.0, 0.0], 0.05), capsule([0.5, 0.02, -0.5], [0.5, 0.02, 0.5], 0.04)),
            (capsule([0.3; 3], [0.3; 3], 0.05), capsule([0.0; 3], [1.0, 1.0, 0.0], 0.02)),
        ];
        for k in 0..200 {
            let v = |i: usize| std::array::from_fn(|j| (((k * 7 + i * 3 + j) as f64) * 1.37).sin() * 0.4);
            pairs.push((capsule(v(0), v(1), 0.03), capsule(v(2), v(3), 0.05)));
        }
        for (a, b) in &pairs {
            let general = match query::distance(&Pose::IDENTITY, a, &Pose::IDENTITY, b).unwrap().distance {
                d if d > 0.0 => d,
                _ => query::contact(&Pose::IDENTITY, a, &Pose::IDENTITY, b, 0.0).unwrap().map_or(0.0, |c| c.dist),
            };
            let closed = capsule_distance(a, b);
            assert!((closed - general).abs() < 1e-6, "{a:?} {b:?}: {closed} m, the query says {general} m");
        }
    }

    #[test]
    fn capsules_are_as_far_from_a_box_as_the_general_query_says() {
        let rig = Rig::default_rig().unwrap();
        let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let scene = Scene::new(&rig, &geometry).unwrap();
        let (mut apart, mut overlapping) = (0, 0);
        for o in &scene.obstacles {
            let centre = o.local.inverse() * Point3::origin();
            for k in 0..400 {
                let v = |i: usize| {
                    Vector::from(std::array::from_fn::<f64, 3, _>(|j| {
                        centre[j] + (((k * 11 + i * 5 + j) as f64) * 0.73).sin() * [1.2, 0.5, 0.3][j]
                    }))
                };
                // Segments of every length, a point among them.
                let b = if k % 50 == 0 { v(0) } else { v(1) };
                let capsule = Capsule::new(v(0), b, 0.02);
                let general = signed_distance(&capsule, &o.pose, &o.shape);
                let closed = o.distance(&capsule);
                assert!(
                    (closed - general).abs() < 1e-6,
                    "{} {capsule:?}: {closed} m, the query says {general} m",
                    o.body
                );
                if general > 0.0 { apart += 1 } else { overlapping += 1 }
            }
        }
        assert!(apart > 100 && overlapping > 100, "{apart} apart, {overlapping} overlapping");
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
