//! Collision checks with parry3d: a capsule per link of both arms and per part of both hands,
//! boxes for the guqin body and the table, and the clearance of every sampled state.
//!
//! The extended finger is meant to touch the strings (and, pressing, the board), so its capsule
//! is checked against the other arm and the table but not against the guqin body; the curled
//! fingers, the palm and every link are checked against everything.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::{Clearance, Schedule, Side};
use guqin_core::rig::{HandModel, Rig};
use guqin_core::robot::{ArmModel, JointVector};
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

/// One arm while the check walks the schedule: its parts at the last pose, and where it is in
/// its phases.
#[derive(Default)]
struct ArmState {
    parts: Vec<Part>,
    pose: Option<(JointVector, Extended)>,
    cursor: usize,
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
        Ok(Scene {
            rig,
            arms: [
                (Side::Right, rig.arm_model(Side::Right)?, rig.hand(Side::Right)?),
                (Side::Left, rig.arm_model(Side::Left)?, rig.hand(Side::Left)?),
            ],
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
    pub fn check(&self, schedule: &mut Schedule) -> Result<Clearance, PlanError> {
        let rate = schedule.right.rate_hz.max(schedule.left.rate_hz);
        let start =
            schedule.right.start_s.min(schedule.left.start_s) + schedule.right.latency_s.min(schedule.left.latency_s);
        let end =
            schedule.right.end_s().max(schedule.left.end_s()) + schedule.right.latency_s.max(schedule.left.latency_s);
        let n = ((end - start) * rate).ceil() as usize + 1;
        let mut overall: Option<(Closest, f64)> = None;
        let mut per_event: Vec<Option<f64>> = vec![None; schedule.events.len()];
        let mut arms = [ArmState::default(), ArmState::default()];
        for k in 0..n {
            let t = start + k as f64 / rate;
            let mut event = None;
            let mut upcoming = None;
            for (i, side) in [Side::Right, Side::Left].into_iter().enumerate() {
                let traj = schedule.trajectory(side);
                let state = &mut arms[i];
                // Phases are in time order: a cursor finds the one at t.
                while state.cursor < traj.phases.len() && traj.phases[state.cursor].end_s <= t {
                    state.cursor += 1;
                }
                let active = traj.phases.get(state.cursor).filter(|p| p.start_s <= t);
                event = event.or(active.map(|p| p.event));
                upcoming = upcoming.or(traj.phases.get(state.cursor).map(|p| p.event));
                // The hand keeps the fingers of its last phase extended until the next one.
                let finger = active.or(state.cursor.checked_sub(1).map(|c| &traj.phases[c])).map(|p| p.extended());
                let finger = finger.unwrap_or_default();
                let q = traj.command_for(t).expect("trajectories are never empty");
                if state.pose != Some((q, finger)) {
                    let mut parts = self.parts(i, &q, finger);
                    for (p, before) in parts.iter_mut().zip(&state.parts) {
                        p.follow(before);
                    }
                    state.parts = parts;
                    state.pose = Some((q, finger));
                }
            }
            // Only what could lower the minimum being kept (the event's, or the overall one).
            let bound = match event {
                Some(e) => per_event[e - 1].unwrap_or(f64::INFINITY),
                None => overall.map_or(f64::INFINITY, |(c, _)| c.distance),
            };
            let [right, left] = &mut arms;
            let c = self.closest(&mut right.parts, &mut left.parts, bound);
            if let Some(c) = c {
                if c.distance < 0.0 {
                    return Err(PlanError::Collision {
                        event: event.or(upcoming).unwrap_or(0),
                        t_s: t,
                        a: c.a.to_string(),
                        b: c.b.to_string(),
                        depth_m: -c.distance,
                    });
                }
                if let Some(e) = event {
                    let slot = &mut per_event[e - 1];
                    *slot = Some(slot.map_or(c.distance, |d| d.min(c.distance)));
                }
                if overall.is_none_or(|(o, _)| c.distance < o.distance) {
                    overall = Some((c, t));
                }
            }
        }
        for (e, c) in schedule.events.iter_mut().zip(per_event) {
            e.clearance_m = c;
        }
        let (c, t) = overall.expect("a schedule has at least one state");
        Ok(Clearance { distance_m: c.distance, t_s: t, bodies: [c.a.to_string(), c.b.to_string()] })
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
