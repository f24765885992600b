//! Task-space targets (paper eq. 4-5) through inverse kinematics into joint waypoints, and the
//! sampled joint trajectory each executor streams.

use guqin_core::geometry::{GuqinGeometry, StringFrame};
use guqin_core::instrument::Articulation;
use guqin_core::protocol::{ArmTrajectory, Phase, PhaseSpan, Side};
use guqin_core::rig::Rig;
use guqin_core::rng::SeededRng;
use guqin_core::robot::{ArmModel, JointVector};
use guqin_core::score::{Finger, Score};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion};

use crate::timing::{Onsets, PRE_PLUCK_DWELL_S};
use crate::analytic::{self, Kinematics};
use crate::optimize::{OptimizeError, Problem};
use crate::{PlanError, ik};

/// Time to return home after the last event, s.
const HOMING_S: f64 = 1.0;
/// Steps of the continuation from the last pose when a direct solve fails.
const CONTINUATION_STEPS: usize = 16;
/// Random restarts around the seed when the continuation fails too.
const RESTARTS: usize = 64;

#[derive(Debug, Clone, Copy)]
struct Waypoint {
    t: f64,
    q: JointVector,
}

/// Solves fingertip targets for one arm, keeping each solution near the previous one.
/// Where a waypoint's joints come from: a fixed configuration (home), or the branch the
/// solver picks for one of its targets.
#[derive(Debug, Clone, Copy)]
enum Slot {
    Fixed(JointVector),
    Target(usize),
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
            seed: nominal,
        })
    }

    /// Adds a fingertip target (the finger on the string frame's axes) and returns its slot.
    fn reach(&mut self, frame: &StringFrame, tip: Point3<f64>, finger: Finger, event: usize, what: &'static str) -> Result<Slot, PlanError> {
        let hand = self.rig.hand(self.side)?;
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[frame.t, -frame.r, -frame.n]));
        let offset = hand
            .tip_in_flange(finger, Some(finger))
            .ok_or(PlanError::NoFinger { event, string: 0 })?;
        let pos = tip - rot * offset.coords;
        let flange = Isometry3::from_parts(Translation3::from(pos.coords), UnitQuaternion::from_rotation_matrix(&rot));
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
        self.layers.push(candidates);
        Ok(Slot::Target(self.layers.len() - 1))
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
        for layer in &self.layers {
            let (next, from): (Vec<(f64, JointVector)>, Vec<usize>) = layer
                .iter()
                .map(|(_, b)| {
                    best.iter()
                        .enumerate()
                        .map(|(i, (c, p))| {
                            let q = twin(b, p);
                            ((c + distance(p, &q) + NOMINAL_WEIGHT * distance(&q, &self.nominal), q), i)
                        })
                        .min_by(|x, y| x.0.0.total_cmp(&y.0.0))
                        .expect("layers are never empty")
                })
                .unzip();
            best = next;
            back.push(from);
        }
        // Walk back from the cheapest end, then realise the twins forward along the chosen path.
        let Some(mut i) = best.iter().enumerate().min_by(|x, y| x.1.0.total_cmp(&y.1.0)).map(|(i, _)| i) else { return Vec::new() };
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

    /// Waypoints with every target slot replaced by its chosen branch, and the branch code of
    /// each slot in `of` (None for an arm solved numerically).
    fn waypoints(&self, slots: &[(f64, Slot)], of: &[Slot]) -> (Vec<Waypoint>, Vec<Option<u8>>) {
        let path = self.resolve();
        let q = |slot: Slot| match slot {
            Slot::Fixed(q) => (None, q),
            Slot::Target(k) => path[k],
        };
        (slots.iter().map(|&(t, slot)| Waypoint { t, q: q(slot).1 }).collect(), of.iter().map(|&s| q(s).0).collect())
    }

    /// Damped least squares from the previous solution, with continuation and restarts.
    fn numerical(&mut self, target: &Isometry3<f64>, event: usize, what: &'static str) -> Option<JointVector> {
        let solved = ik::solve(&self.model, target, &self.seed).or_else(|| self.continuation(target)).or_else(|| {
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

/// Weight of the distance to the nominal pose against the joint steps along the path.
const NOMINAL_WEIGHT: f64 = 0.05;

fn distance(a: &JointVector, b: &JointVector) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// Samples waypoints at the arm's rate: min-jerk between them as the reference, then the
/// trajectory optimisation of eq. 8 through them (waypoints, dwells and `anchors` held), shifted
/// earlier by the actuator latency so the arm arrives on time, and checked against the limits.
fn sample(rig: &Rig, side: Side, model: &ArmModel, wps: &[Waypoint], anchors: &[f64], phases: Vec<PhaseSpan>) -> Result<ArmTrajectory, PlanError> {
    let rate = rig.arm(side).rate_hz;
    let latency = rig.timing.actuator_latency_s;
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
    let problem = Problem { model, accel_limit: rig.arm(side).accel_limit, rate_hz: rate, lambda: rig.planner.lambda };
    let event_at = |phases: &[PhaseSpan], k: usize| {
        // Between phases the arm is travelling to the next event's.
        let t = t0 + k as f64 / rate;
        phases.iter().find(|p| t >= p.start_s && t < p.end_s).or_else(|| phases.iter().find(|p| p.start_s > t)).map_or(0, |p| p.event)
    };
    let q = problem.solve(&reference, &fixed).map_err(|source| {
        let OptimizeError::Infeasible { sample, .. } = &source;
        PlanError::Trajectory { event: event_at(&phases, *sample), side, source }
    })?;
    if let Some((k, joint, quantity, value, limit)) = problem.violation(&q) {
        return Err(PlanError::OverLimit { event: event_at(&phases, k), side, joint: joint + 1, quantity, value, limit });
    }
    Ok(ArmTrajectory { side, rate_hz: rate, start_s: t0 - latency, latency_s: latency, q, phases })
}

fn span(event: usize, phase: Phase, start_s: f64, end_s: f64, finger: Option<Finger>) -> PhaseSpan {
    PhaseSpan { event, phase, start_s, end_s, finger }
}

/// Hover -> Pre-pluck -> Pluck -> Retract for every event (paper section III-C).
/// An arm's trajectory and, per event it plays, (event index, the IK branch code of its
/// contact with the string).
pub type Planned = (ArmTrajectory, Vec<(usize, Option<u8>)>);

pub fn right_arm(rig: &Rig, g: &GuqinGeometry, score: &Score, fingers: &[Finger], o: &Onsets) -> Result<Planned, PlanError> {
    let mut solver = Solver::new(rig, g, Side::Right)?;
    let p = &rig.right_pluck();
    let start = -rig.timing.preroll_s;
    let mut slots = vec![(start, Slot::Fixed(rig.right.home))];
    let mut phases = Vec::new();
    let mut contacts = Vec::new();
    let mut free_from = start;
    // The fingertip crosses the string at t_K: the optimisation keeps that sample.
    let anchors = &o.t_k;
    for (i, e) in score.events.iter().enumerate() {
        let (f, t_k) = (fingers[i], o.t_k[i]);
        let frame = g.frame(e.string);
        let c = g.string(e.string).at(p.u);
        let t_stroke = t_k - p.stroke_s / 2.0;
        let t_pre = t_stroke - PRE_PLUCK_DWELL_S;
        let t_hover = t_pre - p.descend_s;
        let t_end = t_k + p.stroke_s / 2.0;
        let t_ret = t_end + p.retract_s;
        // The calibrated offset for this finger on this string moves the whole stroke.
        let d = rig.primitives.as_ref().map_or([0.0; 3], |l| l.pluck_offset(f, e.string));
        let at = |w: [f64; 3]| frame.offset(c, [w[0] + d[0], w[1] + d[1], w[2] + d[2]]);
        let q_hover = solver.reach(&frame, at(p.hover), f, e.index, "hover")?;
        let q_pre = solver.reach(&frame, at(p.pre_pluck), f, e.index, "pre-pluck")?;
        let q_end = solver.reach(&frame, at(p.pluck), f, e.index, "pluck")?;
        contacts.push((e.index, q_end));
        let q_ret = solver.reach(&frame, at(p.retract), f, e.index, "retract")?;
        slots.extend([(t_hover, q_hover), (t_pre, q_pre), (t_stroke, q_pre), (t_end, q_end), (t_ret, q_ret)]);
        phases.extend([
            span(e.index, Phase::Hover, free_from, t_hover, Some(f)),
            span(e.index, Phase::PrePluck, t_hover, t_stroke, Some(f)),
            span(e.index, Phase::Pluck, t_stroke, t_end, Some(f)),
            span(e.index, Phase::Retract, t_end, t_ret, Some(f)),
        ]);
        free_from = t_ret;
    }
    slots.push((free_from + HOMING_S, Slot::Fixed(rig.right.home)));
    let (events, of): (Vec<usize>, Vec<Slot>) = contacts.into_iter().unzip();
    let (waypoints, branches) = solver.waypoints(&slots, &of);
    Ok((sample(rig, Side::Right, &solver.model, &waypoints, anchors, phases)?, events.into_iter().zip(branches).collect()))
}

/// Approach -> Touch -> Hold -> Release (harmonic) and Approach -> Press -> Hold -> Release
/// (stopped); home while the right hand plays open strings.
pub fn left_arm(rig: &Rig, g: &GuqinGeometry, score: &Score, o: &Onsets) -> Result<Planned, PlanError> {
    let mut solver = Solver::new(rig, g, Side::Left)?;
    let c = &rig.contact;
    let hand = rig.hand(Side::Left)?;
    let finger = hand.working_finger.unwrap_or(Finger::Index);
    let start = -rig.timing.preroll_s;
    let mut slots = vec![(start, Slot::Fixed(rig.left.home))];
    let mut phases = Vec::new();
    let mut contacts = Vec::new();
    let mut last = start;
    for (i, e) in score.events.iter().enumerate() {
        let Some(u) = e.articulation.left_fraction() else { continue };
        let t_k = o.t_k[i];
        let (frame, point) = (g.frame(e.string), g.string(e.string).at(u));
        let (depth, first) = match e.articulation {
            Articulation::Stopped { .. } => (c.press, Phase::Press),
            _ => (c.touch, Phase::Touch),
        };
        let on = t_k - c.contact_lead_s;
        let off = t_k + crate::timing::contact_hold(rig, score, i);
        let (a0, rel) = (on - c.approach_s, off + c.release_s);
        // The calibrated contact height for this finger on this string.
        let dz = rig.primitives.as_ref().and_then(|l| l.contact(finger, e.string)).map_or(0.0, |c| c.height);
        let q_app = solver.reach(&frame, frame.offset(point, c.approach), finger, e.index, "approach")?;
        let q_touch = solver.reach(&frame, frame.offset(point, [depth[0], depth[1], depth[2] + dz]), finger, e.index, "contact")?;
        contacts.push((e.index, q_touch));
        slots.extend([(a0, q_app), (on, q_touch), (off, q_touch), (rel, q_app)]);
        phases.extend([
            span(e.index, Phase::Approach, a0, on, Some(finger)),
            span(e.index, first, on, t_k, Some(finger)),
            span(e.index, Phase::Hold, t_k, off, Some(finger)),
            span(e.index, Phase::Release, off, rel, Some(finger)),
        ]);
        last = rel;
    }
    let end = (o.t_k.last().copied().unwrap_or(0.0) + rig.right_pluck().stroke_s + rig.right_pluck().retract_s).max(last) + HOMING_S;
    slots.push((end, Slot::Fixed(rig.left.home)));
    let (events, of): (Vec<usize>, Vec<Slot>) = contacts.into_iter().unzip();
    let (waypoints, branches) = solver.waypoints(&slots, &of);
    Ok((sample(rig, Side::Left, &solver.model, &waypoints, &[], phases)?, events.into_iter().zip(branches).collect()))
}

/// The fingertip a joint configuration puts on the instrument, in the guqin frame (for tests
/// and reports).
pub fn fingertip(rig: &Rig, g: &GuqinGeometry, side: Side, q: &JointVector, finger: Finger) -> Result<Point3<f64>, PlanError> {
    let model = rig.arm_model(side)?;
    let guqin_from_flange = g.world_from_guqin.iso().inverse() * rig.arm(side).base.iso() * model.fk(q);
    let hand = rig.hand(side)?;
    hand.tip_in_world(&guqin_from_flange, finger, Some(finger)).ok_or(PlanError::NoFinger { event: 0, string: 0 })
}

