//! The planner: score + rig + geometry -> a bimanual schedule (paper section III-C). Pure; the
//! node's `main.rs` serves it on `plan/compile`.

pub mod analytic;
pub mod collision;
pub mod fingers;
pub mod ik;
pub mod optimize;
pub mod poses;
pub mod timing;
pub mod trajectory;
pub mod transit;
mod workers;

use guqin_core::protocol::{Bound, CompileRequest, JointLimit, Schedule, Side};
use guqin_core::rig::RigError;
use guqin_core::score::Score;
use optimize::{OptimizeError, Quantity};
use thiserror::Error;
use transit::Transit;

#[derive(Debug, Error)]
pub enum PlanError {
    #[error("event {event}: no finger of the right hand can play string {string}")]
    NoFinger { event: usize, string: u8 },
    #[error("event {event}: the {side} arm cannot reach its {what} target")]
    Unreachable { event: usize, side: Side, what: &'static str },
    #[error("event {event}: the {side} arm would exceed joint {joint}'s {quantity} limit ({value:.2} > {limit:.2} {})", quantity.unit())]
    OverLimit { event: usize, side: Side, joint: usize, quantity: Quantity, value: f64, limit: f64 },
    #[error("event {event}: the {side} arm's trajectory: {source}")]
    Trajectory { event: usize, side: Side, source: OptimizeError },
    #[error(
        "event {event}: the {bound} needs {needed_s:.3} s before the next event{} but the score gives {given_s:.3} s \
         (kappa {kappa:.3}); the timing needs kappa >= {kappa_needed:.3} (--auto-kappa finds the kappa for the whole plan)",
        limit.map_or(String::new(), |l| format!(" (its travel set by {l})"))
    )]
    Infeasible {
        event: usize,
        bound: Bound,
        limit: Option<JointLimit>,
        needed_s: f64,
        given_s: f64,
        kappa: f64,
        kappa_needed: f64,
    },
    #[error("event {event}: at {t_s:.3} s the {a} and the {b} collide ({:.1} mm deep)", depth_m * 1e3)]
    Collision { event: usize, t_s: f64, a: String, b: String, depth_m: f64 },
    #[error(
        "event {event}: a chord on strings {string} and {with}, {:.0} mm apart at the pluck point: no two fingers \
         of the right hand span it (the widest two, {:.0} mm)", apart_m * 1e3, widest_m * 1e3
    )]
    Span { event: usize, string: u8, with: u8, apart_m: f64, widest_m: f64 },
    #[error("input is not finite: {0}")]
    NotFinite(&'static str),
    #[error(transparent)]
    Rig(#[from] RigError),
}

impl PlanError {
    /// The event the error is about, if any.
    pub fn event(&self) -> Option<usize> {
        match self {
            PlanError::NoFinger { event, .. }
            | PlanError::Unreachable { event, .. }
            | PlanError::OverLimit { event, .. }
            | PlanError::Trajectory { event, .. }
            | PlanError::Collision { event, .. }
            | PlanError::Infeasible { event, .. }
            | PlanError::Span { event, .. } => Some(*event),
            _ => None,
        }
    }
}

/// Compiles a score into a schedule.
pub fn compile(req: &CompileRequest) -> Result<Schedule, PlanError> {
    let CompileRequest { score, rig, geometry } = req;
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !score.events.iter().all(|e| e.ioi.is_finite()) || !score.kappa.is_finite() {
        return Err(PlanError::NotFinite("score timing"));
    }
    if !geometry.strings.iter().all(|l| finite(l.yueshan.coords.as_slice()) && finite(l.longyin.coords.as_slice()))
        || !geometry.hui.iter().all(|h| finite(h.coords.as_slice()))
        || !finite(&geometry.world_from_guqin.xyz)
        || !finite(&geometry.world_from_guqin.rpy)
    {
        return Err(PlanError::NotFinite("instrument geometry"));
    }
    for side in [Side::Right, Side::Left] {
        let arm = rig.arm(side);
        if !finite(&arm.home)
            || !finite(&arm.base.xyz)
            || !finite(&arm.base.rpy)
            || !finite(&[arm.accel_limit, arm.rate_hz, rig.planner.lambda])
        {
            return Err(PlanError::NotFinite("rig arm placement or limits"));
        }
    }
    let Targets { strokes, right_poses, left_poses, travels } = targets(req)?;
    let onsets = timing::onsets(score, rig, &travels)?;
    // The right arm's free moves first, straight; the left's kept clear of them; then the
    // right's kept clear of the left's.
    let scene = collision::Scene::new(rig, geometry)?;
    let straight_transit = Transit::new(&scene, rig, &right_poses, None);
    let straight = trajectory::right_arm(rig, score, &strokes, &onsets, &right_poses, &straight_transit, None)?;
    let left_transit = Transit::new(&scene, rig, &left_poses, Some(&straight.planned.0));
    let (left, left_branches) = trajectory::left_arm(rig, geometry, score, &onsets, &left_poses, &left_transit)?;
    let right_transit = Transit::new(&scene, rig, &right_poses, Some(&left));
    let right = trajectory::right_arm(rig, score, &strokes, &onsets, &right_poses, &right_transit, Some(straight))?;
    let (right, right_branches) = right.planned;
    let mut events = timing::scheduled_events(score, rig, &strokes, &onsets);
    for (index, b) in right_branches {
        events[index - 1].right_branch = b;
    }
    for (index, b) in left_branches {
        events[index - 1].left_branch = b;
    }
    let duration_s = right.end_s().max(left.end_s());
    let id = schedule_id(req);
    let mut schedule = Schedule {
        id,
        version: 1,
        title: score.title.clone(),
        rig: rig.name.clone(),
        tuning: score.tuning,
        kappa: score.kappa,
        events,
        right,
        left,
        duration_s,
        clearance: None,
        streamed: None,
    };
    schedule.clearance = Some(scene.check(&mut schedule)?);
    Ok(schedule)
}

/// What the timing needs from the arms: the right hand's fingers, both arms' targets through
/// inverse kinematics, and each hand's travels between them.
struct Targets {
    strokes: Vec<fingers::Stroke>,
    right_poses: trajectory::Poses,
    left_poses: trajectory::Poses,
    travels: timing::Travels,
}

fn targets(req: &CompileRequest) -> Result<Targets, PlanError> {
    let CompileRequest { score, rig, geometry } = req;
    let apart: Vec<Option<f64>> =
        (0..score.events.len()).map(|i| poses::chord_apart(rig, geometry, score, i)).collect();
    let strokes = fingers::assign(&score.events, &apart, rig.hand(Side::Right)?, &rig.planner)?;
    let right_poses = trajectory::right_poses(rig, geometry, score, &strokes)?;
    let left_poses = trajectory::left_poses(rig, geometry, score, &right_poses)?;
    let travels = timing::Travels::new(rig, score.events.len(), &right_poses, &left_poses);
    Ok(Targets { strokes, right_poses, left_poses, travels })
}

/// The timing bound of eq. 9 for a request: the smallest kappa at which every gap leaves the
/// arms the time their phases and travels need.
pub fn timing_kappa(req: &CompileRequest) -> Result<f64, PlanError> {
    Ok(timing::feasible_kappa(&req.score, &req.rig, &targets(req)?.travels))
}

/// What each gap between events gives and needs at the request's kappa, and what sets the need
/// (`guqin plan`'s most time-limited events).
pub fn needs(req: &CompileRequest) -> Result<Vec<timing::GapNeed>, PlanError> {
    Ok(timing::needs(&req.score, &req.rig, &targets(req)?.travels))
}

/// The request slowed just enough to plan (`--auto-kappa`): the smallest kappa (at least the
/// score's) at which the timing bound of eq. 9 holds, then, where a travel between events
/// would still exceed a joint's velocity or acceleration limit, stretched (by the ratio to the
/// limit, or its square root for an acceleration) until it compiles. The primitives take fixed
/// times that no kappa lengthens: the left hand's approach and release, which near the ends of
/// the strings its wrist cannot make within its acceleration limit, and the right hand's
/// descend, stroke and retract, which with the hand turned across a chord's two strings can ask
/// the arm's joints for more than their velocity limit. Where an arm's trajectory finds no
/// solution, its primitives are slowed first (the left's by half again each time, up to
/// `MAX_CONTACT_SLOWDOWN` times; the right's by a quarter, up to `MAX_PLUCK_SLOWDOWN` times),
/// and kappa only after. Where the arms would collide, the right hand plucks nearer the yueshan
/// (by `PLUCK_POINT_STEP` of the string at a time, down to the rig's `u_min`). After each such
/// change the kappa starts again from the new timing bound, and once a kappa plans the search
/// goes down again to the lowest that does (within `KAPPA_TOLERANCE`).
pub fn feasible(req: &CompileRequest) -> Result<CompileRequest, PlanError> {
    let written = req.score.kappa;
    let mut req = req.clone();
    let (approach_s, release_s) = (req.rig.contact.approach_s, req.rig.contact.release_s);
    let pluck = req.rig.pluck;
    let (mut slowdown, mut pluck_slowdown) = (1.0, 1.0);
    // Each change of the primitives or the pluck point starts the kappa again from its own
    // timing bound: what an earlier pluck point needed says nothing of the new one's.
    let restart = |req: &CompileRequest| -> Result<f64, PlanError> { Ok(written.max(timing_kappa(req)?)) };
    req.score.kappa = restart(&req)?;
    for _ in 0..KAPPA_SEARCH_STEPS {
        match compile(&req) {
            Ok(_) => {
                let floor = restart(&req)?;
                return lowest_feasible(req, floor);
            }
            Err(PlanError::OverLimit { quantity: Quantity::Velocity, value, limit, .. }) => {
                req.score.kappa *= (value / limit) * 1.01
            }
            Err(PlanError::OverLimit { quantity: Quantity::Acceleration, value, limit, .. }) => {
                req.score.kappa *= (value / limit).sqrt() * 1.01
            }
            Err(PlanError::Trajectory { side: Side::Left, .. }) if slowdown < MAX_CONTACT_SLOWDOWN => {
                slowdown = (slowdown * 1.5).min(MAX_CONTACT_SLOWDOWN);
                req.rig.contact.approach_s = approach_s * slowdown;
                req.rig.contact.release_s = release_s * slowdown;
                req.score.kappa = restart(&req)?;
            }
            Err(PlanError::Trajectory { side: Side::Right, .. }) if pluck_slowdown < MAX_PLUCK_SLOWDOWN => {
                pluck_slowdown = (pluck_slowdown * 1.25).min(MAX_PLUCK_SLOWDOWN);
                req.rig.pluck.descend_s = pluck.descend_s * pluck_slowdown;
                req.rig.pluck.stroke_s = pluck.stroke_s * pluck_slowdown;
                req.rig.pluck.retract_s = pluck.retract_s * pluck_slowdown;
                req.score.kappa = restart(&req)?;
            }
            Err(PlanError::Trajectory { .. }) => req.score.kappa *= 1.1,
            // Nearer the yueshan the right arm's forearm and hand keep further from the left
            // hand working between hui 3 and 7.
            Err(PlanError::Collision { .. }) if req.rig.pluck.u > req.rig.pluck.u_min => {
                req.rig.pluck.u = (req.rig.pluck.u - PLUCK_POINT_STEP).max(req.rig.pluck.u_min);
                req.score.kappa = restart(&req)?;
            }
            Err(e) => return Err(e),
        }
    }
    compile(&req).map(|_| req)
}

/// The search of [`feasible`] climbs by the ratio a limit was exceeded by, and can overshoot:
/// down again, by bisection between `floor` (the request's timing bound) and the feasible
/// kappa `req` has, to within `KAPPA_TOLERANCE`; the lowest kappa that plans.
fn lowest_feasible(mut req: CompileRequest, floor: f64) -> Result<CompileRequest, PlanError> {
    let (mut lo, mut hi) = (floor, req.score.kappa);
    if compile(&CompileRequest { score: Score { kappa: lo, ..req.score.clone() }, ..req.clone() }).is_ok() {
        hi = lo;
    }
    while hi - lo > KAPPA_TOLERANCE * lo {
        let mid = 0.5 * (lo + hi);
        let trial = CompileRequest { score: Score { kappa: mid, ..req.score.clone() }, ..req.clone() };
        if compile(&trial).is_ok() { hi = mid } else { lo = mid }
    }
    req.score.kappa = hi;
    Ok(req)
}

/// How close to the lowest feasible kappa the search down comes, a share of it.
const KAPPA_TOLERANCE: f64 = 0.01;

/// The kappa of [`feasible`] (the contact primitives it may have slowed aside).
pub fn feasible_kappa(req: &CompileRequest) -> Result<f64, PlanError> {
    feasible(req).map(|r| r.score.kappa)
}

/// How many times slower than the rig's the left hand's approach and release may be made.
pub const MAX_CONTACT_SLOWDOWN: f64 = 3.0;
/// How many times slower than the rig's the right hand's pluck may be made: at twice its time
/// the fingertip still crosses the string at about 0.18 m/s, a stroke rather than a rest.
pub const MAX_PLUCK_SLOWDOWN: f64 = 2.0;

/// How far nearer the yueshan each step of [`feasible`] moves the pluck point, a fraction of the
/// string (11 mm on the default instrument).
pub const PLUCK_POINT_STEP: f64 = 0.01;

const KAPPA_SEARCH_STEPS: usize = 60;

/// A stable id for the same request (FNV-1a of its JSON).
fn schedule_id(req: &CompileRequest) -> u64 {
    guqin_core::protocol::encode(req)
        .iter()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(*b)).wrapping_mul(0x100_0000_01b3))
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::geometry::GuqinGeometry;
    use guqin_core::instrument::Articulation;
    use guqin_core::rig::Rig;
    use guqin_core::score::{Finger, load_score, parse_score};

    /// A request for a score of `scores/` on the default rig and the nominal instrument.
    pub(crate) fn request(score_file: &str) -> CompileRequest {
        let score =
            load_score(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores").join(score_file)).unwrap();
        let rig = Rig::default_rig().unwrap();
        let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        CompileRequest { score, rig, geometry }
    }

    #[test]
    fn benchmarks_plan_within_limits_without_jumps_on_the_score_timing() {
        for f in ["cang-hai-xiao-open.toml", "cang-hai-xiao-h7.toml"] {
            let req = request(f);
            let s = compile(&req).unwrap();
            assert_eq!(s.validate(), Ok(()), "{f}: what the executors take");
            let ideal = req.score.ideal_onsets();
            for (e, t) in s.events.iter().zip(&ideal) {
                assert!((e.t_k - t).abs() < 1e-9, "{f}: event {} moved off the score's timing", e.index);
            }
            for side in [Side::Left, Side::Right] {
                assert_eq!(violation(&req, side, &s.trajectory(side).q), None, "{f} {side}: within limits");
            }
            // No collision, and the clearance reported overall and per event.
            let c = s.clearance.as_ref().expect("clearance reported");
            assert!(c.distance_m > 0.0);
            eprintln!(
                "{f}: closest approach {:.1} mm, {} and {} at {:.2} s",
                c.distance_m * 1e3,
                c.bodies[0],
                c.bodies[1],
                c.t_s
            );
            assert!(s.events.iter().all(|e| e.clearance_m.is_some_and(|d| d >= c.distance_m)));
            // Every event's pluck has its branch; contacts have the left arm's.
            assert!(
                s.events.iter().all(|e| e.right_branch.is_some() && e.left_branch.is_some() == e.contact.is_some())
            );
        }
    }

    /// The first limit one arm's trajectory breaks (the optimisation's own check).
    fn violation(
        req: &CompileRequest,
        side: Side,
        q: &[guqin_core::robot::JointVector],
    ) -> Option<optimize::Violation> {
        let model = req.rig.arm_model(side).unwrap();
        let arm = req.rig.arm(side);
        optimize::Problem {
            model: &model,
            accel_limit: arm.accel_limit,
            rate_hz: arm.rate_hz,
            lambda: req.rig.planner.lambda,
        }
        .violation(q)
    }

    #[test]
    fn a_binding_acceleration_limit_is_met_by_the_optimisation() {
        let mut req = request("cang-hai-xiao-open.toml");
        let unlimited = compile(&req).unwrap();
        let peak = |q: &[guqin_core::robot::JointVector], rate: f64| {
            q.windows(3)
                .flat_map(|w| (0..6).map(move |j| (w[2][j] - 2.0 * w[1][j] + w[0][j]).abs() * rate * rate))
                .fold(0.0, f64::max)
        };
        let before = peak(&unlimited.right.q, req.rig.right.rate_hz);
        // Below what the min-jerk reference needs: the QP must bend the strokes to meet it.
        req.rig.right.accel_limit = 0.95 * before;
        let s = compile(&req).unwrap();
        let after = peak(&s.right.q, req.rig.right.rate_hz);
        eprintln!(
            "right arm peak acceleration {before:.1} rad/s^2 -> {after:.1} under a {:.1} limit",
            req.rig.right.accel_limit
        );
        assert_eq!(violation(&req, Side::Right, &s.right.q), None);
        assert!(after <= req.rig.right.accel_limit * (1.0 + 1e-6));
        // The pluck instants are kept: the fingertip still crosses the string at t_K.
        for e in &s.events {
            let k = ((e.t_k - (s.right.start_s + s.right.latency_s)) * s.right.rate_hz).round() as usize;
            assert_eq!(s.right.q[k], unlimited.right.q[k], "event {}", e.index);
        }
    }

    #[test]
    fn a_calibrated_pluck_offset_moves_the_end_of_the_stroke_by_that_offset() {
        use guqin_core::primitives::{PluckCalibration, PrimitiveLibrary};
        let mut req = request("cang-hai-xiao-open.toml");
        let nominal = compile(&req).unwrap();
        let first = &nominal.events[0];
        let offset = [0.0, 0.001, -0.0015];
        req.rig.primitives = Some(PrimitiveLibrary {
            rig: req.rig.name.clone(),
            date: "2026-12-13T00:00:00Z".into(),
            seed: None,
            pluck: vec![PluckCalibration { finger: first.finger, string: first.string, offset, loss: 0.0, trials: 1 }],
            contact: vec![],
            delay: None,
        });
        let calibrated = compile(&req).unwrap();
        // The stroke's end is a waypoint the arm rests at, reached exactly.
        let stroke_end = |s: &Schedule, e: &guqin_core::protocol::ScheduledEvent| {
            let t_end = e.t_k + req.rig.right_pluck().stroke_s / 2.0;
            let k = ((t_end - (s.right.start_s + s.right.latency_s)) * s.right.rate_hz).round() as usize;
            trajectory::fingertip(&req.rig, &req.geometry, Side::Right, &s.right.q[k], e.finger, e.finger.into())
                .unwrap()
        };
        let frame = req.geometry.frame(first.string);
        let moved =
            frame.matrix().transpose() * (stroke_end(&calibrated, &calibrated.events[0]) - stroke_end(&nominal, first));
        for (axis, (got, want)) in moved.iter().zip(offset).enumerate() {
            assert!((got - want).abs() < 1e-6, "axis {axis}: moved {got} m, calibrated {want} m");
        }
        // Events on other strings or fingers keep their nominal stroke.
        let other = nominal.events.iter().position(|e| (e.string, e.finger) != (first.string, first.finger)).unwrap();
        assert!(
            (stroke_end(&calibrated, &calibrated.events[other]) - stroke_end(&nominal, &nominal.events[other])).norm()
                < 1e-6
        );
    }

    #[test]
    fn a_calibrated_hold_is_commanded_inside_the_contact_window() {
        use guqin_core::primitives::{ContactCalibration, PrimitiveLibrary};
        let mut req = request("cang-hai-xiao-h7.toml");
        let string = req.score.events[0].string;
        let hold = |s: &Schedule, i: usize| s.events[i].contact.map(|c| c.off_s - s.events[i].t_k).unwrap();
        let c = req.rig.contact;
        for (calibrated, commanded) in [(0.08, c.hold_min_s), (0.125, 0.125), (0.5, c.hold_max_s)] {
            let contact = vec![ContactCalibration {
                finger: guqin_core::score::Finger::Index,
                string,
                height: 0.0,
                across: 0.0,
                hold_s: Some(calibrated),
            }];
            req.rig.primitives = Some(PrimitiveLibrary {
                rig: req.rig.name.clone(),
                date: "2026-12-14T00:00:00Z".into(),
                seed: None,
                pluck: vec![],
                contact,
                delay: None,
            });
            let s = compile(&req).unwrap();
            assert!((hold(&s, 0) - commanded).abs() < 1e-9, "calibrated {calibrated} s: commanded {} s", hold(&s, 0));
            // Other strings keep the rig's hold.
            let other = s.events.iter().position(|e| e.string != string).unwrap();
            assert!((hold(&s, other) - c.hold_s).abs() < 1e-9);
        }
    }

    #[test]
    fn a_chords_two_fingertips_cross_both_strings_together_at_the_onset() {
        let mut req = request("cang-hai-xiao-open.toml");
        // The octave of zheng diao, an open string over a stopped one, an open string over a
        // harmonic (the left hand on the chord's other note), then a single note.
        let toml = "[defaults]\nfinger = \"middle\"\n\
                    [[event]]\nstring = 1\nioi = 1.5\nwith = { string = 6, mode = \"open\" }\n\
                    [[event]]\nstring = 7\nioi = 1.5\nwith = { string = 5, mode = \"stopped\", hui = 9 }\n\
                    [[event]]\nstring = 3\nioi = 1.5\nwith = { string = 4, mode = \"harmonic\", hui = 7 }\n\
                    [[event]]\nstring = 2\nioi = 1.5\n";
        req.score = parse_score(toml, "chords.toml").unwrap();
        req.score.kappa = feasible_kappa(&req).unwrap();
        let s = compile(&req).unwrap();
        eprintln!("chords plan at kappa {:.3}", req.score.kappa);
        assert_eq!(s.validate(), Ok(()));
        for side in [Side::Left, Side::Right] {
            assert_eq!(violation(&req, side, &s.trajectory(side).q), None, "{side}: within limits");
        }
        assert!(s.clearance.as_ref().is_some_and(|c| c.distance_m > 0.0), "collision-free");
        let k_of = |t: f64| ((t - (s.right.start_s + s.right.latency_s)) * s.right.rate_hz).round() as usize;
        for e in &s.events[..3] {
            let with = e.with.expect("a chord in the schedule");
            assert_ne!(with.finger, e.finger);
            assert_eq!(e.contact.is_some(), e.index > 1, "event {}: the left hand on the touched note", e.index);
            let out = guqin_core::score::Extended::of([e.finger, with.finger]);
            let q = &s.right.q[k_of(e.t_k)];
            // Each tip in its own string's frame: across the centerline and below it.
            let place = |finger, string| {
                let tip = trajectory::fingertip(&req.rig, &req.geometry, Side::Right, q, finger, out).unwrap();
                let line = req.geometry.string(string);
                let frame = req.geometry.frame(string);
                let v = tip - line.yueshan;
                (
                    v.dot(&frame.r),
                    v.dot(&frame.n) - (line.at(v.dot(&frame.t) / line.length()) - line.yueshan).dot(&frame.n),
                )
            };
            let (a, b) = (place(e.finger, e.string), place(with.finger, with.string));
            eprintln!(
                "event {}: {:?} on string {} at {:+.2} mm across, {:+.2} mm up; {:?} on string {} at {:+.2}, {:+.2}",
                e.index,
                e.finger,
                e.string,
                a.0 * 1e3,
                a.1 * 1e3,
                with.finger,
                with.string,
                b.0 * 1e3,
                b.1 * 1e3
            );
            assert!((a.0 - b.0).abs() < 5e-4 && (a.1 - b.1).abs() < 5e-4, "event {}: {a:?} vs {b:?}", e.index);
            assert!(
                a.0.abs() < 2e-3 && (a.1 - req.rig.right_pluck().pluck[2]).abs() < 1e-3,
                "event {}: {a:?}",
                e.index
            );
        }
        assert!(s.events[3].with.is_none());
    }

    #[test]
    fn a_phrase_of_every_technique_plans_within_limits_and_collision_free_at_the_kappa_found() {
        use guqin_core::Articulation;
        let req = request("techniques.toml");
        // What the phrase holds, so that it keeps testing what it says.
        let events = &req.score.events;
        let chords = events.iter().filter(|e| e.with.is_some()).count();
        let harmonic_hui: std::collections::BTreeSet<u8> = events
            .iter()
            .flat_map(|e| [Some(e.articulation), e.with.map(|w| w.articulation)])
            .filter_map(|a| match a {
                Some(Articulation::Harmonic { hui }) => Some(hui),
                _ => None,
            })
            .collect();
        let stopped: Vec<f64> = events
            .iter()
            .filter_map(|e| match e.articulation {
                Articulation::Stopped { hui } => Some(hui.value()),
                _ => None,
            })
            .collect();
        let run = events.windows(4).any(|w| w.iter().take(3).all(|e| e.ioi <= 0.125));
        assert!(chords >= 3 && harmonic_hui.len() >= 6 && run, "{chords} chords, harmonics at {harmonic_hui:?}");
        assert!(stopped.iter().any(|h| h.fract() != 0.0) && stopped.iter().any(|h| *h > 13.0));
        assert!(stopped.iter().filter(|h| **h <= 5.0).count() >= 3, "the left hand at hui 1-5: {stopped:?}");

        let slowed = feasible(&req).unwrap();
        let s = compile(&slowed).unwrap();
        eprintln!(
            "techniques: kappa {:.3}, stroke {:.3} s, pluck point {:.3}, approach {:.3} s; closest approach {:.1} mm",
            slowed.score.kappa,
            slowed.rig.pluck.stroke_s,
            slowed.rig.pluck.u,
            slowed.rig.contact.approach_s,
            s.clearance.as_ref().unwrap().distance_m * 1e3
        );
        assert_eq!(s.validate(), Ok(()));
        for side in [Side::Left, Side::Right] {
            assert_eq!(violation(&slowed, side, &s.trajectory(side).q), None, "{side}: within limits");
        }
        assert!(s.clearance.as_ref().is_some_and(|c| c.distance_m > 0.0), "collision-free");
        for (e, planned) in events.iter().zip(&s.events) {
            assert_eq!(planned.with.map(|w| w.string), e.with.map(|w| w.string), "event {}", e.index);
            assert_eq!(planned.contact.is_some(), e.left_note().is_some(), "event {}", e.index);
        }
    }

    /// The search's kappa does not depend on the way it came: searched again from where it
    /// ended (its pluck point and primitives), from the score's own kappa, it finds the same.
    #[test]
    fn the_kappa_searched_through_a_change_of_pluck_point_is_the_one_searched_after_it() {
        for f in ["techniques.toml", "left-hand.toml", "cang-hai-xiao-h7.toml"] {
            let req = request(f);
            let found = feasible(&req).unwrap();
            let again = feasible(&CompileRequest { score: req.score.clone(), ..found.clone() }).unwrap();
            let (k, k_again) = (found.score.kappa, again.score.kappa);
            eprintln!("{f}: kappa {k:.3} (pluck point {:.3}), searched again {k_again:.3}", found.rig.pluck.u);
            assert!((k - k_again).abs() <= 2.0 * KAPPA_TOLERANCE * k_again, "{f}: {k} then {k_again}");
            // And it is the lowest that plans, to the search's tolerance.
            let below = Score { kappa: k / (1.0 + 2.0 * KAPPA_TOLERANCE), ..found.score.clone() };
            let floor = req.score.kappa.max(timing_kappa(&found).unwrap());
            assert!(
                below.kappa < floor || compile(&CompileRequest { score: below, ..found.clone() }).is_err(),
                "{f}: kappa {k} is not the lowest"
            );
        }
    }

    #[test]
    fn a_plan_that_collides_is_refused_naming_event_time_and_bodies() {
        let mut req = request("cang-hai-xiao-open.toml");
        let hand = req.rig.right.hand.clone();
        // A palm this thick clears the board at the ready pose but not while the finger plucks.
        req.rig.hands.get_mut(&hand).unwrap().palm_radius = 0.11;
        let err = compile(&req).unwrap_err();
        let PlanError::Collision { event, t_s, ref a, ref b, depth_m } = err else { panic!("{err}") };
        assert_eq!((event, a.as_str(), b.as_str()), (1, "right palm", "guqin body"), "{err}");
        assert!(t_s > -req.rig.timing.preroll_s && t_s < 0.1 && depth_m > 0.0, "{err}");
        assert!(err.to_string().starts_with("event 1: at "), "{err}");
        eprintln!("{err}");
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let mut req = request("cang-hai-xiao-open.toml");
        req.geometry.strings[3].yueshan.x = f64::NAN;
        assert!(matches!(compile(&req), Err(PlanError::NotFinite(_))));
        for poison in 0..3 {
            let mut req = request("cang-hai-xiao-open.toml");
            match poison {
                0 => req.rig.left.home[2] = f64::NAN,
                1 => req.rig.right.base.rpy[0] = f64::INFINITY,
                _ => req.geometry.world_from_guqin.xyz[1] = f64::NAN,
            }
            assert!(matches!(compile(&req), Err(PlanError::NotFinite(_))), "case {poison}");
        }

        let mut req = request("cang-hai-xiao-open.toml");
        req.geometry.world_from_guqin.xyz[0] += 2.0;
        assert!(matches!(compile(&req), Err(PlanError::Unreachable { event: 1, .. })), "an instrument 2 m away");

        let mut req = request("cang-hai-xiao-open.toml");
        let hand = req.rig.right.hand.clone();
        req.rig.hands.get_mut(&hand).unwrap().fingers.retain(|_, f| !f.strings.contains(&7));
        assert!(matches!(compile(&req), Err(PlanError::NoFinger { event: 1, string: 7 })));

        let mut req = request("cang-hai-xiao-open.toml");
        req.score = parse_score("[[event]]\nstring = 1\nioi = 1\nfinger = \"index\"\n", "s.toml").unwrap();
        req.score.events[0].ioi = f64::INFINITY;
        assert!(matches!(compile(&req), Err(PlanError::NotFinite(_))));
    }

    #[test]
    fn a_phrase_too_fast_for_the_arms_is_refused_naming_the_bound() {
        let mut req = request("cang-hai-xiao-open.toml");
        let toml =
            "[defaults]\nfinger = \"index\"\n[[event]]\nstring = 1\nioi = 0.1\n[[event]]\nstring = 7\nioi = 0.8\n";
        req.score = parse_score(toml, "fast.toml").unwrap();
        let err = compile(&req).unwrap_err();
        let PlanError::Infeasible { event, bound, needed_s, given_s, kappa_needed, .. } = err else { panic!("{err}") };
        assert_eq!((event, bound, given_s), (1, Bound::RightArm, 0.1));
        assert!(err_text(&req).contains("right arm's pluck cycle"), "{}", err_text(&req));
        assert!((kappa_needed - needed_s / 0.1).abs() < 1e-9);
        // The smallest feasible kappa makes the timing feasible, and nothing smaller does.
        req.score.kappa = timing_kappa(&req).unwrap();
        let s = compile(&req).unwrap();
        assert_eq!(s.events[0].binding, Bound::RightArm, "the arm's cycle binds at the smallest kappa");
        req.score.kappa *= 0.99;
        assert!(matches!(compile(&req), Err(PlanError::Infeasible { .. })));
        // --auto-kappa: the whole plan (timing and joint velocities) is feasible at the kappa found.
        let kappa = feasible_kappa(&req).unwrap();
        req.score.kappa = kappa;
        assert!(compile(&req).is_ok(), "kappa {kappa}");
    }

    #[test]
    fn auto_kappa_slows_the_left_hands_approach_where_no_kappa_would_do() {
        // String 7 stopped near hui 4.6, string 1 open, string 1 stopped at hui 5.62: at any
        // kappa an 80 ms approach to the last note (and a 50 ms release) asks the UR5's wrist 1
        // for more than its acceleration limit.
        let mut req = request("cang-hai-xiao-open.toml");
        (req.rig.contact.approach_s, req.rig.contact.release_s) = (0.08, 0.05);
        let toml = "kappa = 6\n[defaults]\nfinger = \"index\"\n\
                    [[event]]\nstring = 7\nioi = 1.0\nmode = \"stopped\"\nhui = 4.568\n\
                    [[event]]\nstring = 1\nioi = 0.5\n\
                    [[event]]\nstring = 1\nioi = 0.125\nmode = \"stopped\"\nhui = 5.62\n";
        req.score = parse_score(toml, "wrist.toml").unwrap();
        for kappa in [6.0, 12.0] {
            req.score.kappa = kappa;
            let err = compile(&req).unwrap_err();
            assert!(matches!(err, PlanError::Trajectory { side: Side::Left, .. }), "kappa {kappa}: {err}");
        }
        let slowed = feasible(&req).unwrap();
        let c = (&slowed.rig.contact, &req.rig.contact);
        assert!(c.0.approach_s > c.1.approach_s && c.0.release_s > c.1.release_s, "{c:?}");
        assert!(c.0.approach_s <= c.1.approach_s * MAX_CONTACT_SLOWDOWN);
        assert!(slowed.score.kappa >= req.score.kappa);
        assert!(compile(&slowed).is_ok(), "the slowed request plans");
        // A score that plans as it is keeps the rig's primitives.
        let open = request("cang-hai-xiao-open.toml");
        assert_eq!(feasible(&open).unwrap().rig.contact, open.rig.contact);
    }

    /// Sounding fraction and height above the string of the left fingertip at `t` s after T0.
    fn left_tip_on(req: &CompileRequest, s: &Schedule, string: guqin_core::instrument::StringId, t: f64) -> (f64, f64) {
        let (rig, g) = (&req.rig, &req.geometry);
        let traj = &s.left;
        let q = traj.sample(t - traj.latency_s).unwrap();
        let finger = rig.hand(Side::Left).unwrap().working_finger.unwrap_or(Finger::Index);
        let tip = trajectory::fingertip(rig, g, Side::Left, &q, finger, finger.into()).unwrap();
        let line = g.string(string);
        let along = line.longyin - line.yueshan;
        let u = (tip - line.yueshan).dot(&along) / along.norm_squared();
        (u, tip.z - line.at(u).z)
    }

    #[test]
    fn a_calibrated_touch_across_and_measured_delays_move_the_touch_and_the_commands() {
        use guqin_core::primitives::{ContactCalibration, MeasuredDelay, PrimitiveLibrary};
        let mut req = request("cang-hai-xiao-h7.toml");
        let nominal = compile(&req).unwrap();
        let first = &nominal.events[0];
        let finger = req.rig.hand(Side::Left).unwrap().working_finger.unwrap_or(Finger::Index);
        let contact =
            vec![ContactCalibration { finger, string: first.string, height: 0.0, across: 0.002, hold_s: None }];
        let delay = Some(MeasuredDelay { left_s: Some(0.030), right_s: None });
        req.rig.primitives = Some(PrimitiveLibrary {
            rig: req.rig.name.clone(),
            date: "2026-12-24T00:00:00Z".into(),
            seed: None,
            pluck: vec![],
            contact,
            delay,
        });
        let calibrated = compile(&req).unwrap();
        assert_eq!(calibrated.left.latency_s, 0.030, "the left arm's measured delay");
        assert_eq!(calibrated.right.latency_s, req.rig.timing.actuator_latency_s, "the rig file's where none was");
        // At t_K the touch rests 2 mm further across its string, at the same height.
        let tip = |s: &Schedule| {
            let q = s.left.sample(first.t_k - s.left.latency_s).unwrap();
            trajectory::fingertip(&req.rig, &req.geometry, Side::Left, &q, finger, finger.into()).unwrap()
        };
        let moved = req.geometry.frame(first.string).matrix().transpose() * (tip(&calibrated) - tip(&nominal));
        assert!((moved.y - 0.002).abs() < 1e-4 && moved.z.abs() < 1e-4, "moved {moved:?} in the string's frame");
    }

    #[test]
    fn the_left_hand_slides_and_sways_pressed_along_the_string_as_the_score_asks() {
        let req = feasible(&request("left-hand.toml")).unwrap();
        let s = compile(&req).unwrap();
        assert_eq!(s.validate(), Ok(()));
        let (mut checked, mut worst) = (0, 0.0f64);
        for (e, se) in req.score.events.iter().zip(&s.events).filter(|(e, _)| !e.ornaments.is_empty()) {
            let Articulation::Stopped { hui } = e.articulation else { unreachable!("ornaments are on stopped notes") };
            let contact = se.contact.unwrap();
            let (held, o) = (contact.off_s - se.t_k, &se.ornaments);
            assert_eq!(o, &e.ornaments.scaled(req.score.kappa), "event {}: in performance time", e.index);
            let (_, press) = left_tip_on(&req, &s, e.string, se.t_k);
            // Up to the release, which begins at the contact window's end.
            for k in 0..100 {
                let t = held * k as f64 / 100.0;
                let (u, z) = left_tip_on(&req, &s, e.string, se.t_k + t);
                let want = o.fraction(hui.fraction(), held, t);
                let mm = (u - want).abs() * req.rig.guqin.model.sounding_length * 1e3;
                // Between the arm's samples (125 Hz for the UR5) the executor interpolates its
                // joints: 0.5 mm of the string is about a cent.
                assert!(mm < 0.5, "event {} at {t:.3} s: the fingertip {mm:.3} mm off its place", e.index);
                worst = worst.max(mm);
                assert!(
                    (z - press).abs() < 1e-4,
                    "event {} at {t:.3} s: {:.3} mm off the press",
                    e.index,
                    (z - press) * 1e3
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 9 * 100, "nine ornamented notes");
        eprintln!("left-hand.toml at kappa {:.3}: the fingertip at most {worst:.3} mm off its place", req.score.kappa);
    }

    #[test]
    fn a_slide_too_fast_for_the_left_arm_is_refused_naming_the_event_until_auto_kappa() {
        let mut req = request("cang-hai-xiao-open.toml");
        let toml = "[defaults]\nfinger = \"middle\"\n[[event]]\nstring = 4\nioi = 1.0\n\
                    [[event]]\nstring = 5\nioi = 1.0\nmode = \"stopped\"\nhui = 10\n\
                    [[event.slide]]\nto = 7\nat = 0.3\ndur = 0.03\n[[event]]\nstring = 6\nioi = 1.0\n";
        req.score = parse_score(toml, "fast.toml").unwrap();
        let err = compile(&req).unwrap_err();
        assert!(
            matches!(err, PlanError::OverLimit { event: 2, side: Side::Left, .. }),
            "a three-hui slide in 30 ms: {err}"
        );
        let slowed = feasible(&req).unwrap();
        assert!(slowed.score.kappa > 1.0 && compile(&slowed).is_ok(), "kappa {}", slowed.score.kappa);
    }

    #[test]
    fn auto_kappa_slows_the_stroke_of_a_chord_the_arm_cannot_strike_in_the_rigs_time() {
        // Index finger on string 6 and thumb on string 4: the turned hand's stroke asks the
        // Elfin's joint 3 for more than 1.57 rad/s at any kappa.
        let mut req = request("cang-hai-xiao-open.toml");
        let toml = "[defaults]\nfinger = \"index\"\n\
                    [[event]]\nstring = 1\nioi = 0.25\n\
                    [[event]]\nstring = 1\nioi = 0.25\nmode = \"stopped\"\nhui = 5.62\n\
                    [[event]]\nstring = 6\nioi = 0.25\nwith = { string = 4, mode = \"open\" }\n";
        req.score = parse_score(toml, "stroke.toml").unwrap();
        for kappa in [10.0, 40.0] {
            req.score.kappa = kappa;
            let err = compile(&req).unwrap_err();
            assert!(matches!(err, PlanError::Trajectory { event: 3, side: Side::Right, .. }), "kappa {kappa}: {err}");
        }
        req.score.kappa = 1.0;
        let slowed = feasible(&req).unwrap();
        let (p, rig) = (&slowed.rig.pluck, &req.rig.pluck);
        assert!(p.stroke_s > rig.stroke_s && p.stroke_s <= rig.stroke_s * MAX_PLUCK_SLOWDOWN, "{p:?}");
        assert!((p.descend_s / rig.descend_s - p.stroke_s / rig.stroke_s).abs() < 1e-9);
        assert!(compile(&slowed).is_ok());
        eprintln!("stroke slowed to {:.3} s at kappa {:.3}", p.stroke_s, slowed.score.kappa);
    }

    #[test]
    fn a_hui_7_to_hui_5_move_on_the_next_string_in_1_2_s_plans_at_kappa_1() {
        let mut req = request("cang-hai-xiao-h7.toml");
        let toml = "[defaults]\nfinger = \"index\"\nmode = \"harmonic\"\n\
                    [[event]]\nstring = 6\nhui = 7\nioi = 1.2\n[[event]]\nstring = 5\nhui = 5\nioi = 1.2\n";
        req.score = parse_score(toml, "move.toml").unwrap();
        let s = compile(&req).unwrap();
        assert!((s.events[1].t_k - 1.2).abs() < 1e-9);
        // The left hand's need is its phases plus the time-optimal travel its joints allow.
        let kappa = timing_kappa(&req).unwrap();
        eprintln!(
            "hui 7 -> hui 5 on the next string: the timing needs kappa {kappa:.3} ({:.3} s of 1.2 s)",
            kappa * 1.2
        );
        assert!(kappa < 1.0);
        // At that kappa an arm binds (within the arms' true limits the right hand's cycle is the
        // longer), and the plan names the joint limit behind its travel.
        req.score.kappa = kappa;
        let s = compile(&req).unwrap();
        let bound = s.events[0].binding;
        assert!(matches!(bound, Bound::LeftArm | Bound::RightArm), "{bound}");
        let limit = s.events[0].binding_limit.expect("a joint limit binds");
        eprintln!("binding: {bound} ({limit})");
        assert!((1..=6).contains(&limit.joint));
        // Faster than that is refused naming the bound and the limit.
        req.score.kappa *= 0.95;
        let err = compile(&req).unwrap_err();
        assert!(matches!(err, PlanError::Infeasible { event: 1, bound: b, limit: Some(_), .. } if b == bound), "{err}");
        assert!(err.to_string().contains(&format!("its travel set by {limit}")), "{err}");
    }

    #[test]
    fn adjacent_events_never_switch_branch() {
        for f in ["cang-hai-xiao-open.toml", "cang-hai-xiao-h7.toml"] {
            let req = request(f);
            let s = compile(&req).unwrap();
            for side in [Side::Left, Side::Right] {
                let traj = s.trajectory(side);
                // The configuration at each of the arm's events, in order.
                let mut at_events: Vec<(usize, guqin_core::robot::JointVector)> = Vec::new();
                for p in &traj.phases {
                    if at_events.last().is_none_or(|(e, _)| *e != p.event) {
                        at_events.push((p.event, traj.sample(p.end_s).unwrap()));
                    }
                }
                let worst = at_events
                    .windows(2)
                    .map(|w| w[0].1.iter().zip(&w[1].1).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
                    .fold(0.0, f64::max);
                eprintln!("{f} {side}: largest joint step between adjacent events {worst:.3} rad");
                assert!(worst < 0.8, "{f} {side}: a branch switch ({worst} rad)");
            }
        }
    }

    fn err_text(req: &CompileRequest) -> String {
        compile(req).unwrap_err().to_string()
    }
}
