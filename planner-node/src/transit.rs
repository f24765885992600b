//! Free moves (from the ready pose, between events, back to it) kept clear of the other arm's
//! trajectory and of the instrument, through a via configuration where the straight joint path
//! would meet them.

use guqin_core::protocol::{ArmTrajectory, Side};
use guqin_core::rig::Rig;
use guqin_core::robot::{ARM_DOF, JointVector, min_jerk};
use guqin_core::score::Extended;

use crate::collision::{ArmPose, Scene};
use crate::optimize::Problem;
use crate::poses::{Poses, Waypoint};

/// A free move keeps this far from the other arm and the instrument along its reference path
/// (the optimised path stays within a few millimetres of it), metres.
pub const TRANSIT_CLEARANCE_M: f64 = 0.01;

/// The moves from and back to the ready pose have time to spare: this many times their least
/// time, in which the min-jerk reference keeps within the acceleration limit (its peak is
/// 5.77 d/T^2 where the least time's bang-bang needs 4 d/T^2).
const SPARE: f64 = 1.25;

/// One arm's free moves against the other arm's trajectory (none: the other arm is not planned
/// yet, and every move is straight).
pub struct Transit<'a> {
    scene: &'a Scene<'a>,
    side: Side,
    other: Option<&'a ArmTrajectory>,
    problem: Problem<'a>,
}

impl<'a> Transit<'a> {
    pub fn new(scene: &'a Scene<'a>, rig: &Rig, poses: &'a Poses, other: Option<&'a ArmTrajectory>) -> Self {
        Transit { scene, side: poses.side(), other, problem: poses.problem(rig) }
    }

    /// The waypoints of the move from `a` to `b`, ends included: straight if that is clear,
    /// else through the clearer of two via configurations that is (the wrist turned first, or
    /// the arm moved first: near the yueshan the UR5 turning its wrist on the way sweeps its
    /// hand through the Elfin's shoulder). `times` gives the move's start and end from the
    /// least time its route needs, which the legs share in proportion to their own.
    pub fn route(
        &self,
        a: JointVector,
        b: JointVector,
        finger: Extended,
        times: impl Fn(f64) -> (f64, f64),
    ) -> Vec<Waypoint> {
        let timed = |via: Option<JointVector>| {
            let legs: Vec<JointVector> = [Some(a), via, Some(b)].into_iter().flatten().collect();
            let need: Vec<f64> = legs.windows(2).map(|w| self.problem.rest_to_rest(&w[0], &w[1]).0).collect();
            let total: f64 = need.iter().sum();
            let (t0, t1) = times(total);
            let mut t = t0;
            let mut wps = vec![Waypoint { t, q: a }];
            for (q, n) in legs[1..].iter().zip(&need) {
                t += (t1 - t0) * n / total.max(f64::MIN_POSITIVE);
                wps.push(Waypoint { t, q: *q });
            }
            wps
        };
        let direct = timed(None);
        let Some(other) = self.other.filter(|_| a != b) else { return direct };
        let clearance = |wps: &[Waypoint]| {
            wps.windows(2).map(|w| self.clearance(other, &w[0], &w[1], finger)).fold(f64::INFINITY, f64::min)
        };
        if clearance(&direct) >= TRANSIT_CLEARANCE_M {
            return direct;
        }
        let wrist_first: JointVector = std::array::from_fn(|j| if j < 3 { a[j] } else { b[j] });
        let arm_first: JointVector = std::array::from_fn(|j| if j < 3 { b[j] } else { a[j] });
        [wrist_first, arm_first]
            .into_iter()
            .map(|v| timed(Some(v)))
            .map(|wps| (clearance(&wps), wps))
            .filter(|(c, _)| *c >= TRANSIT_CLEARANCE_M)
            .max_by(|x, y| x.0.total_cmp(&y.0))
            .map_or(direct, |(_, wps)| wps)
    }

    /// An arm's waypoints: every event's primitive (`events`, each at rest at its ends) joined
    /// by the free moves from `home` at `start`, between them, and back to `home` at `end`,
    /// with `fingers[k]` the fingers out on the way to event k (the last, on the way home). The
    /// move from home starts earlier, and the move back ends later, where their route needs it.
    pub fn join(
        &self,
        home: JointVector,
        events: &[Vec<Waypoint>],
        fingers: &[Extended],
        start: f64,
        end: f64,
    ) -> Vec<Waypoint> {
        let (Some(first), Some(last)) = (events.first().and_then(|e| e.first()), events.last().and_then(|e| e.last()))
        else {
            return vec![Waypoint { t: start, q: home }, Waypoint { t: end, q: home }];
        };
        // An earlier start keeps to the grid of the pre-roll's, where the primitives' waypoints
        // fall on the same samples.
        let rate = self.problem.rate_hz;
        let lead_in = |need: f64| (start - ((start - (first.t - SPARE * need)) * rate).ceil().max(0.0) / rate, first.t);
        let mut wps = self.route(home, first.q, fingers[0], lead_in);
        wps.pop();
        // The moves between events are independent of each other: routed on every core.
        let gaps: Vec<_> = events
            .windows(2)
            .zip(&fingers[1..])
            .map(|(w, &finger)| Some((*w[0].last()?, *w[1].first()?, finger)))
            .collect();
        let legs = crate::workers::map(&gaps, |gap| {
            gap.map(|(from, to, finger)| self.route(from.q, to.q, finger, |_| (from.t, to.t)))
        });
        for (k, event) in events.iter().enumerate() {
            wps.extend(event);
            if let Some(leg) = legs.get(k).and_then(Option::as_ref) {
                wps.extend(&leg[1..leg.len() - 1]);
            }
        }
        wps.extend(
            &self.route(last.q, home, fingers[events.len()], |need| (last.t, end.max(last.t + SPARE * need)))[1..],
        );
        wps
    }

    /// The least clearance (up to a little more than needed) along the min-jerk move from `a`
    /// to `b`, the other arm where its trajectory has it at each instant.
    fn clearance(&self, other: &ArmTrajectory, a: &Waypoint, b: &Waypoint, finger: Extended) -> f64 {
        self.instants(other, a, b, finger, true).fold(f64::INFINITY, f64::min)
    }

    /// The clearance at each instant of the move, up to `ENOUGH` (where it is farther, it is
    /// `ENOUGH`); `skip` false measures every instant.
    fn instants(
        &self,
        other: &ArmTrajectory,
        a: &Waypoint,
        b: &Waypoint,
        finger: Extended,
        skip: bool,
    ) -> impl Iterator<Item = f64> {
        // As many instants as either arm needs to move no joint more than `TRANSIT_STEP_RAD`
        // between two (the min-jerk move's peak speed is 1.875 times its mean), at most one per
        // servo period: a slow move is checked as finely as a fast one. The plan's own check
        // walks every state afterwards.
        let own = a.q.iter().zip(&b.q).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) * 1.875;
        let moved = own.max(travel(other, a.t, b.t));
        let per_period = ((b.t - a.t) * self.problem.rate_hz).ceil().max(1.0);
        let n = (moved / TRANSIT_STEP_RAD).ceil().clamp(1.0, per_period) as usize;
        // Measured out to `MEASURED_TO`, a clearance lets the instants after it go unmeasured
        // while the arms cannot have moved enough since (`Scene::moved`) to come nearer than
        // `ENOUGH`: the same answer as measuring every instant. The instrument's clearance and
        // the other arm's are kept apart: only this arm's motion brings it nearer the
        // instrument.
        let mut instrument: Option<([ArmPose; 2], f64)> = None;
        let mut arm: Option<([ArmPose; 2], f64)> = None;
        let (a, b) = (*a, *b);
        let own = usize::from(self.side == Side::Left);
        (0..=n).map(move |k| {
            let t = a.t + (b.t - a.t) * k as f64 / n as f64;
            let s = min_jerk(k as f64 / n as f64);
            let q: JointVector = std::array::from_fn(|j| a.q[j] + (b.q[j] - a.q[j]) * s);
            let o = (other.command_for(t).expect("trajectories are never empty"), finger_at(other, t));
            let poses = match self.side {
                Side::Right => [(q, finger), o],
                Side::Left => [o, (q, finger)],
            };
            let clear = |measured: &Option<([ArmPose; 2], f64)>, both: bool| {
                measured.as_ref().filter(|_| skip).is_some_and(|(at, c)| {
                    let moved = self.scene.moved(at, &poses);
                    c - moved[own] - if both { moved[1 - own] } else { 0.0 } >= ENOUGH
                })
            };
            let (to_instrument, to_arm) = (!clear(&instrument, false), !clear(&arm, true));
            let mut least = ENOUGH;
            if to_instrument || to_arm {
                let mine = self.scene.posture(self.side, &q, finger);
                if to_instrument {
                    let c = self.scene.clearance_to_instrument(&mine, MEASURED_TO);
                    instrument = Some((poses, c));
                    least = least.min(c);
                }
                if to_arm {
                    let theirs = self.scene.posture(self.side.other(), &o.0, o.1);
                    let c = mine.clearance_to(&theirs, MEASURED_TO);
                    arm = Some((poses, c));
                    least = least.min(c);
                }
            }
            least
        })
    }
}

/// How near a free move's clearance is measured, m: past twice what it needs, the via's choice
/// would not change.
const ENOUGH: f64 = 2.0 * TRANSIT_CLEARANCE_M;

/// The finest joint step the free moves' clearance is checked at, rad.
const TRANSIT_STEP_RAD: f64 = 0.01;

/// How far the free moves' clearance is measured exactly at an instant, m: beyond what they
/// need, so that the instants after it need not be.
const MEASURED_TO: f64 = 0.1;

/// The largest distance one joint of `traj` travels between arm times `t0` and `t1`, rad.
fn travel(traj: &ArmTrajectory, t0: f64, t1: f64) -> f64 {
    let index = |t: f64| {
        (((t - traj.latency_s - traj.start_s) * traj.rate_hz).max(0.0) as usize).min(traj.q.len().saturating_sub(1))
    };
    let samples = &traj.q[index(t0)..=index(t1).max(index(t0))];
    (0..ARM_DOF).map(|j| samples.windows(2).map(|w| (w[1][j] - w[0][j]).abs()).sum::<f64>()).fold(0.0, f64::max)
}

/// The fingers an arm's hand has extended at `t`: its phase's, or its last phase's until the
/// next (as the collision check has it).
fn finger_at(traj: &ArmTrajectory, t: f64) -> Extended {
    // Phases are in time order: the last one begun by `t`.
    traj.phases[..traj.phases.partition_point(|p| p.start_s <= t)].last().map(|p| p.extended()).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::request;
    use guqin_core::geometry::GuqinGeometry;
    use guqin_core::protocol::{CompileRequest, Phase};
    use guqin_core::score::parse_score;

    #[test]
    fn skipping_instants_finds_the_clearance_measuring_every_instant_finds() {
        // Every free move of both arms in the phrase of every technique (the left hand near the
        // yueshan, chords, a fast run) against the other arm's planned trajectory, also with
        // the left arm's base moved towards the right arm, where the moves come near it.
        let req = crate::feasible(&request("techniques.toml")).unwrap();
        let schedule = crate::compile(&req).unwrap();
        let targets = crate::targets(&req).unwrap();
        let mut near = 0;
        for dx in [0.0, 0.1, 0.2, 0.3] {
            let mut rig = req.rig.clone();
            rig.left.base.xyz[0] -= dx;
            let scene = Scene::new(&rig, &req.geometry).unwrap();
            for (poses, traj, other) in [
                (&targets.right_poses, &schedule.right, &schedule.left),
                (&targets.left_poses, &schedule.left, &schedule.right),
            ] {
                let transit = Transit::new(&scene, &rig, poses, Some(other));
                let at = |t: f64| Waypoint { t, q: traj.command_for(t).unwrap() };
                let moves = traj.phases.windows(2).map(|w| (w[0].end_s, w[1].start_s)).filter(|(t0, t1)| t1 > t0);
                for (t0, t1) in moves {
                    let (a, b, finger) = (at(t0), at(t1), finger_at(traj, t0));
                    let fast: Vec<f64> = transit.instants(other, &a, &b, finger, true).collect();
                    let every: Vec<f64> = transit.instants(other, &a, &b, finger, false).collect();
                    assert_eq!(fast, every, "{} {t0}..{t1}, left base {dx} m nearer", poses.side());
                    near += fast.iter().filter(|&&c| c < ENOUGH).count();
                }
            }
        }
        assert!(near > 100, "{near} instants come near enough to be measured");
    }

    #[test]
    fn a_move_from_the_ready_pose_that_would_sweep_through_the_right_arm_goes_through_a_via() {
        // Near the yueshan the left arm works with its wrist turned: turning it on the way from
        // the ready pose sweeps the hand through the Elfin's shoulder.
        let rig = Rig::default_rig().unwrap();
        let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let score = parse_score(
            "[[event]]\nstring = 3\nmode = \"harmonic\"\nhui = 2\nioi = 1.0\nfinger = \"index\"\n",
            "one.toml",
        )
        .unwrap();
        let req = CompileRequest { score, rig: rig.clone(), geometry: geometry.clone() };
        let schedule = crate::compile(&req).unwrap();
        let targets = crate::targets(&req).unwrap();
        let scene = Scene::new(&rig, &geometry).unwrap();
        let transit = Transit::new(&scene, &rig, &targets.left_poses, Some(&schedule.right));
        let approach = schedule.left.phases.iter().find(|p| p.phase == Phase::Approach).unwrap().start_s;
        let (home, to) = (rig.arm(Side::Left).home, schedule.left.command_for(approach).unwrap());
        let start = -rig.timing.preroll_s;
        let straight = transit.clearance(
            &schedule.right,
            &Waypoint { t: start, q: home },
            &Waypoint { t: approach, q: to },
            Extended::NONE,
        );
        assert!(straight < 0.0, "the straight move collides: {straight} m");
        let route = transit.route(home, to, Extended::NONE, |_| (start, approach));
        assert_eq!(route.len(), 3, "through one via");
        for leg in route.windows(2) {
            let c = transit.clearance(&schedule.right, &leg[0], &leg[1], Extended::NONE);
            assert!(c >= TRANSIT_CLEARANCE_M, "{c} m");
        }
    }
}
