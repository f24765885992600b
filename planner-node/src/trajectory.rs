//! Task-space targets (paper eq. 4-5) through inverse kinematics into joint waypoints, and the
//! sampled joint trajectory each executor streams.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::{ArmTrajectory, Phase, PhaseSpan, Side};
use guqin_core::rig::Rig;
use guqin_core::robot::{ArmModel, JointVector, min_jerk};
use guqin_core::score::{Extended, Finger, Score};
use nalgebra::Point3;

use crate::PlanError;
use crate::fingers::Stroke;
use crate::optimize::{Chunks, OptimizeError, Problem};
pub use crate::poses::{AlongString, Poses, Waypoint, left_poses, right_poses};
use crate::timing::{Onsets, PRE_PLUCK_DWELL_S};
use crate::transit::Transit;

/// Time to return home after the last event, s.
const HOMING_S: f64 = 1.0;
/// Samples waypoints at the arm's rate: min-jerk between them as the reference, then the
/// trajectory optimisation of eq. 8 through them (waypoints, dwells and `anchors` held), shifted
/// earlier by the actuator latency so the arm arrives on time, and checked against the limits.
/// The stretches an `earlier` trajectory of the arm solved the same are taken from it.
#[allow(clippy::too_many_arguments)]
fn sample(
    rig: &Rig,
    side: Side,
    model: &ArmModel,
    wps: &[Waypoint],
    anchors: &[f64],
    paths: &[Path],
    phases: Vec<PhaseSpan>,
    earlier: Option<(&[JointVector], &Chunks)>,
) -> Result<(ArmTrajectory, Chunks), PlanError> {
    let rate = rig.arm(side).rate_hz;
    // The delay calibration measured on this arm where there is one, else the rig file's.
    let latency = rig.primitives.as_ref().and_then(|l| l.delay_s(side)).unwrap_or(rig.timing.actuator_latency_s);
    let (t0, t1) = (wps[0].t, wps[wps.len() - 1].t);
    let n = ((t1 - t0) * rate).ceil() as usize + 1;
    let index = |t: f64| (((t - t0) * rate).round().max(0.0) as usize).min(n - 1);
    let mut reference = Vec::with_capacity(n);
    let mut seg = 0;
    for k in 0..n {
        let t = t0 + k as f64 / rate;
        while seg + 1 < wps.len() - 1 && t > wps[seg + 1].t {
            seg += 1;
        }
        let (a, b) = (wps[seg], wps[(seg + 1).min(wps.len() - 1)]);
        let s = if b.t > a.t { min_jerk((t - a.t) / (b.t - a.t)) } else { 1.0 };
        reference.push(std::array::from_fn(|j| a.q[j] + (b.q[j] - a.q[j]) * s));
    }
    // The hand stops at every waypoint, as the primitives are defined (a pass-through would cut
    // corners next to the strings): the waypoint's sample and its neighbours keep the
    // reference, which is at rest there; dwells are held throughout.
    let mut fixed = vec![false; n];
    for w in wps.windows(2) {
        let k = index(w[0].t);
        fixed[k.saturating_sub(1)..=(k + 1).min(n - 1)].fill(true);
        if w[0].q == w[1].q {
            fixed[k..=index(w[1].t)].fill(true);
        }
    }
    fixed[n - 2..].fill(true);
    for &t in anchors {
        fixed[index(t)] = true;
    }
    // A path along the string is the reference and is held: the fingertip stays pressed. Its
    // configurations are at its own times, interpolated onto the servo grid.
    for p in paths {
        let end = p.from + p.q.len() as f64 / rate;
        for (i, (r, f)) in reference.iter_mut().zip(fixed.iter_mut()).enumerate() {
            let t = t0 + i as f64 / rate;
            if t > p.from && t <= end {
                *r = p.at(t, rate);
                *f = true;
            }
        }
    }
    let problem = Problem { model, accel_limit: rig.arm(side).accel_limit, rate_hz: rate, lambda: rig.planner.lambda };
    let event_at = |phases: &[PhaseSpan], k: usize| {
        // Between phases the arm is travelling to the next event's.
        let t = t0 + k as f64 / rate;
        phases
            .iter()
            .find(|p| t >= p.start_s && t < p.end_s)
            .or_else(|| phases.iter().find(|p| p.start_s > t))
            .map_or(0, |p| p.event)
    };
    let (q, chunks) = problem.solve_again(&reference, &fixed, earlier).map_err(|source| {
        let OptimizeError::Infeasible { sample, .. } = &source;
        PlanError::Trajectory { event: event_at(&phases, *sample), side, source }
    })?;
    if let Some((k, joint, quantity, value, limit)) = problem.violation(&q) {
        return Err(PlanError::OverLimit {
            event: event_at(&phases, k),
            side,
            joint: joint + 1,
            quantity,
            value,
            limit,
        });
    }
    Ok((ArmTrajectory { side, rate_hz: rate, start_s: t0 - latency, latency_s: latency, q, phases }, chunks))
}

/// Configurations at the arm's rate from just after `from` (s after T0), held as they are;
/// the one at `from` is the contact the path starts from.
struct Path {
    from: f64,
    start: JointVector,
    q: Vec<JointVector>,
}

impl Path {
    /// The configuration at `t` (from < t <= its end), between its samples.
    fn at(&self, t: f64, rate: f64) -> JointVector {
        let x = ((t - self.from) * rate).clamp(0.0, self.q.len() as f64);
        let k = (x.floor() as usize).min(self.q.len() - 1);
        let (a, b) = (if k == 0 { self.start } else { self.q[k - 1] }, self.q[k]);
        let w = x - k as f64;
        std::array::from_fn(|j| a[j] + (b[j] - a[j]) * w)
    }
}

fn span(event: usize, phase: Phase, start_s: f64, end_s: f64, stroke: Stroke) -> PhaseSpan {
    PhaseSpan { event, phase, start_s, end_s, finger: Some(stroke.finger), with: stroke.with }
}

/// Hover -> Pre-pluck -> Pluck -> Retract for every event (paper section III-C).
/// An arm's trajectory and, per event it plays, (event index, the IK branch code of its
/// contact with the string).
pub type Planned = (ArmTrajectory, Vec<(usize, Option<u8>)>);

/// The right arm's plan, the waypoints it was sampled through and its optimisation's chunks.
pub struct RightPlan {
    pub planned: Planned,
    wps: Vec<Waypoint>,
    chunks: Chunks,
}

/// The right arm's plan; `earlier` is returned as it is where its waypoints are the ones the
/// routing gives now, and otherwise gives the stretches between waypoints that did not change
/// (the optimisation is not solved again for the same waypoints).
pub fn right_arm(
    rig: &Rig,
    score: &Score,
    strokes: &[Stroke],
    o: &Onsets,
    poses: &Poses,
    transit: &Transit,
    mut earlier: Option<RightPlan>,
) -> Result<RightPlan, PlanError> {
    let p = &rig.right_pluck();
    let start = -rig.timing.preroll_s;
    let mut plucks = Vec::new();
    let mut phases = Vec::new();
    let mut free_from = start;
    for ep in &poses.events {
        let (e, f, t_k) = (&score.events[ep.i], strokes[ep.i], o.t_k[ep.i]);
        let t_stroke = t_k - p.stroke_s / 2.0;
        let t_pre = t_stroke - PRE_PLUCK_DWELL_S;
        let t_hover = t_pre - p.descend_s;
        let t_end = t_k + p.stroke_s / 2.0;
        let t_ret = t_end + p.retract_s;
        let [hover, pre, end, ret] = [ep.q[0], ep.q[1], ep.q[2], ep.q[3]];
        plucks.push(
            [(t_hover, hover), (t_pre, pre), (t_stroke, pre), (t_end, end), (t_ret, ret)]
                .map(|(t, q)| Waypoint { t, q })
                .to_vec(),
        );
        phases.extend([
            span(e.index, Phase::Hover, free_from, t_hover, f),
            span(e.index, Phase::PrePluck, t_hover, t_stroke, f),
            span(e.index, Phase::Pluck, t_stroke, t_end, f),
            span(e.index, Phase::Retract, t_end, t_ret, f),
        ]);
        free_from = t_ret;
    }
    // The hand goes home only once the left hand is off the string: near the yueshan its way
    // home passes the left arm's wrist.
    let c = &rig.contact;
    let left_off =
        score.events.iter().zip(&o.t_k).zip(&o.contact_hold).filter(|((e, _), _)| e.left_fraction().is_some());
    let home_from = left_off.map(|((_, t), hold)| t + hold + c.release_s).fold(free_from, f64::max);
    if let Some(last) = plucks.last_mut().filter(|_| home_from > free_from) {
        let ret = last[last.len() - 1].q;
        last.push(Waypoint { t: home_from, q: ret });
    }
    // From the ready pose the hand has the first event's fingers out; on the way to an event,
    // that event's; on the way home, the last one's.
    let mut ways: Vec<Extended> = poses.events.iter().map(|ep| strokes[ep.i].extended()).collect();
    ways.push(ways.last().copied().unwrap_or_default());
    let wps = transit.join(poses.home, &plucks, &ways, start, home_from + HOMING_S);
    if let Some(plan) = earlier.take_if(|e| e.wps == wps) {
        return Ok(plan);
    }
    // The fingertip crosses the string at t_K: the optimisation keeps that sample.
    let solved = earlier.as_ref().map(|e| (e.planned.0.q.as_slice(), &e.chunks));
    let (trajectory, chunks) = sample(rig, Side::Right, &poses.model, &wps, &o.t_k, &[], phases, solved)?;
    let branches = poses.events.iter().map(|ep| (score.events[ep.i].index, ep.branch)).collect();
    Ok(RightPlan { planned: (trajectory, branches), wps, chunks })
}

/// Approach -> Touch -> Hold -> Release (harmonic) and Approach -> Press -> Hold -> Release
/// (stopped), the hold of an ornamented note moving along the string pressed; home while the
/// right hand plays open strings.
pub fn left_arm(
    rig: &Rig,
    g: &GuqinGeometry,
    score: &Score,
    o: &Onsets,
    poses: &Poses,
    transit: &Transit,
) -> Result<Planned, PlanError> {
    let c = &rig.contact;
    let finger = Stroke::one(rig.hand(Side::Left)?.working_finger.unwrap_or(Finger::Index));
    let start = -rig.timing.preroll_s;
    let rate = rig.arm(Side::Left).rate_hz;
    let mut contacts = Vec::new();
    let mut paths = Vec::new();
    let mut phases = Vec::new();
    let mut last = start;
    for ep in &poses.events {
        let (e, t_k) = (&score.events[ep.i], o.t_k[ep.i]);
        let first = if e.stopped() { Phase::Press } else { Phase::Touch };
        let on = t_k - c.lead_s(e.stopped());
        let held = o.contact_hold[ep.i];
        let off = t_k + held;
        let (a0, rel) = (on - c.approach_s, off + c.release_s);
        let [app, contact] = [ep.q[0], ep.q[1]];
        let mut way = vec![(a0, app), (on, contact)];
        let ornaments = e.ornaments.scaled(score.kappa);
        let mut left_at = contact;
        if let (false, Some(u)) = (ornaments.is_empty(), e.articulation.left_fraction()) {
            // On the servo grid (the trajectory's samples are at start + k / rate), from the
            // last sample at or before the pluck to the first after the last move.
            let from = start + ((t_k - start) * rate).floor() / rate;
            let steps = ((t_k + ornaments.moves_until(held) - from) * rate).ceil() as usize;
            let along = (1..=steps).map(|k| ornaments.fraction(u, held, from + k as f64 / rate - t_k));
            let hand = AlongString { rig, g, string: e.string, articulation: e.articulation, event: e.index };
            let q = hand.pressed(along, contact)?;
            // Held as it is, the path itself must be within the arm's limits.
            let checked: Vec<JointVector> = std::iter::repeat_n(contact, 2).chain(q.iter().copied()).collect();
            if let Some((_, joint, quantity, value, limit)) = poses.problem(rig).worst_excess(&checked) {
                return Err(PlanError::OverLimit {
                    event: e.index,
                    side: Side::Left,
                    joint: joint + 1,
                    quantity,
                    value,
                    limit,
                });
            }
            left_at = q.last().copied().unwrap_or(contact);
            way.extend([(from, contact), (from + steps as f64 / rate, left_at)]);
            paths.push(Path { from, start: contact, q });
        }
        let lift = ep.q.get(2).copied().unwrap_or(app);
        way.extend([(off, left_at), (rel, lift)]);
        contacts.push(way.into_iter().map(|(t, q)| Waypoint { t, q }).collect::<Vec<_>>());
        phases.extend([
            span(e.index, Phase::Approach, a0, on, finger),
            span(e.index, first, on, t_k, finger),
            span(e.index, Phase::Hold, t_k, off, finger),
            span(e.index, Phase::Release, off, rel, finger),
        ]);
        last = rel;
    }
    let end = (o.t_k.last().copied().unwrap_or(0.0) + rig.right_pluck().stroke_s + rig.right_pluck().retract_s)
        .max(last)
        + HOMING_S;
    // No finger is out before the first contact.
    let mut ways = vec![finger.extended(); contacts.len() + 1];
    ways[0] = Extended::NONE;
    let wps = transit.join(poses.home, &contacts, &ways, start, end);
    let (trajectory, _) = sample(rig, Side::Left, &poses.model, &wps, &[], &paths, phases, None)?;
    Ok((trajectory, poses.events.iter().map(|ep| (score.events[ep.i].index, ep.branch)).collect()))
}

/// The fingertip a joint configuration puts on the instrument, with the fingers `extended` out,
/// in the guqin frame (for tests and reports).
pub fn fingertip(
    rig: &Rig,
    g: &GuqinGeometry,
    side: Side,
    q: &JointVector,
    finger: Finger,
    extended: Extended,
) -> Result<Point3<f64>, PlanError> {
    let model = rig.arm_model(side)?;
    let guqin_from_flange = g.world_from_guqin.iso().inverse() * rig.arm(side).base.iso() * model.fk(q);
    let hand = rig.hand(side)?;
    hand.tip_in_world(&guqin_from_flange, finger, extended).ok_or(PlanError::NoFinger { event: 0, string: 0 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::rig::PluckPrimitive;

    #[test]
    fn the_right_hand_plucks_nearer_the_yueshan_where_the_left_works_at_hui_1_and_2() {
        let rig = Rig::default_rig().unwrap();
        let (p, len) = (rig.pluck, rig.guqin.model.sounding_length);
        assert_eq!(p.fraction(None, len), p.u);
        for hui in [3, 4, 7, 9] {
            let x = guqin_core::instrument::hui_fraction(hui).unwrap();
            assert_eq!(p.fraction(Some(x), len), p.u, "hui {hui}: the usual pluck point");
        }
        let at = |hui| p.fraction(Some(guqin_core::instrument::hui_fraction(hui).unwrap()), len);
        assert!(((guqin_core::instrument::hui_fraction(2).unwrap() - at(2)) * len - p.clear_of_left).abs() < 1e-12);
        assert!((at(1) - p.u_min).abs() < 1e-9, "hui 1: as near the yueshan as the hand goes");
        let near = PluckPrimitive { u_min: 0.03, ..p };
        assert_eq!(
            near.fraction(Some(guqin_core::instrument::hui_fraction(1).unwrap()), len),
            0.03,
            "never nearer than u_min"
        );
    }
}
