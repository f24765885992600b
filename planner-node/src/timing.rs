//! Temporal coordination (paper eq. 9-11): pluck onsets at the score's timing, checked against
//! each arm's minimum cycle (its phases plus the time-optimal travel its joint limits allow
//! along its path) and the left hand's contact window; the smallest feasible kappa.

use guqin_core::instrument::{Articulation, StringId};
use guqin_core::protocol::{Bound, ContactWindow, JointLimit, ScheduledChordNote, ScheduledEvent, Side};
use guqin_core::rig::Rig;
use guqin_core::score::{Event, Finger, Score};

use crate::PlanError;
use crate::fingers::Stroke;
use crate::poses::Poses;

/// Onsets t_K_i, seconds after T0 (t_K_1 = 0), the bound that set each gap (and the joint limit
/// behind an arm's), and how long after t_K the left hand stays on the string.
pub struct Onsets {
    pub t_k: Vec<f64>,
    pub binding: Vec<Bound>,
    pub binding_limit: Vec<Option<JointLimit>>,
    pub contact_hold: Vec<f64>,
}

/// Each hand's time-optimal travel from one event to the next, from the joint configurations
/// the planner will command (eq. 9's T_min comes from the arms' own limits along their path).
pub struct Travels {
    /// Per gap i -> i + 1: the right hand from retract to the next hover.
    right: Vec<Travel>,
    /// Per gap: the left hand from one contact's approach pose to the next's, when both events
    /// have a contact.
    left: Vec<Option<Travel>>,
}

/// A travel's least time, s, and the joint limit that sets it (None for no motion).
pub type Travel = (f64, Option<JointLimit>);

impl Travels {
    pub fn new(rig: &Rig, events: usize, right: &Poses, left: &Poses) -> Travels {
        let gaps = 0..events.saturating_sub(1);
        Travels {
            right: gaps.clone().map(|i| right.travel(rig, i, i + 1).unwrap_or((0.0, None))).collect(),
            left: gaps.map(|i| left.travel(rig, i, i + 1)).collect(),
        }
    }
}

/// Right hand: descend, dwell, stroke, retract, then its travel to the next hover.
pub fn right_cycle(rig: &Rig, travel_s: f64) -> f64 {
    let p = &rig.right_pluck();
    p.descend_s + PRE_PLUCK_DWELL_S + p.stroke_s + p.retract_s + travel_s
}

/// Left hand: the contact window of a harmonic or stopped event, release, then its travel to
/// the next contact (if the next event has one) and its approach.
pub fn left_cycle(rig: &Rig, e: &Event, travel: Option<Travel>) -> f64 {
    let c = &rig.contact;
    // A stopped note's press lasts what the gap leaves (contact_hold), at least the hold.
    let hold = match e.left_note() {
        Some((string, Articulation::Harmonic { .. })) => harmonic_hold(rig, string),
        _ => c.hold_s,
    };
    travel.map_or(0.0, |(t, _)| hold + c.release_s + t + c.approach_s + c.contact_lead_s)
}

/// The right hand waits at pre-pluck this long before its stroke, so the servo settles.
pub const PRE_PLUCK_DWELL_S: f64 = 0.03;

/// How long after t_K the left hand stays on the string: a harmonic's commanded hold (eq. 10);
/// a stopped note is held through its sounding duration D_i (eq. 11), until the hand must leave
/// for the next event.
fn contact_hold(rig: &Rig, score: &Score, travels: &Travels, i: usize) -> f64 {
    let c = &rig.contact;
    let e = &score.events[i];
    match e.left_note() {
        Some((_, Articulation::Stopped { .. })) => (score.kappa * e.ioi - leave(rig, travels, i)).max(c.hold_s),
        Some((string, _)) => harmonic_hold(rig, string),
        None => c.hold_s,
    }
}

/// A harmonic's hold after t_K: the library's calibrated hold for the left hand's working
/// finger on this string, else the rig's, kept inside the contact window of eq. 10
/// (hold_min_s..hold_max_s). The shortest hold that left the harmonic in calibration is the
/// edge of what works, and the release comes a few ms earlier or later from one pluck to the
/// next, so the window's lower bound is the margin.
fn harmonic_hold(rig: &Rig, string: StringId) -> f64 {
    let c = &rig.contact;
    rig.primitives
        .as_ref()
        .zip(rig.hand(Side::Left).ok().map(|h| h.working_finger.unwrap_or(Finger::Index)))
        .and_then(|(l, f)| l.contact(f, string))
        .and_then(|c| c.hold_s)
        .unwrap_or(c.hold_s)
        .max(c.hold_min_s)
        .min(c.hold_max_s)
}

/// How long before the next onset the left hand must let go of a stopped note `i`: its release,
/// and its travel and approach to the next contact if there is one.
fn leave(rig: &Rig, travels: &Travels, i: usize) -> f64 {
    let c = &rig.contact;
    match travels.left.get(i).copied().flatten() {
        Some((travel, _)) => c.release_s + travel + c.approach_s + c.contact_lead_s,
        None => c.release_s,
    }
}

/// The smallest kappa at which the left hand finishes the approach and slides of event `i`
/// (score time, scaled by kappa) and still leaves in time (`leave`, not scaled): 0 for a note
/// without them. Its vibrato sways in whole cycles within whatever hold there is.
fn ornament_kappa(rig: &Rig, score: &Score, travels: &Travels, i: usize) -> f64 {
    let e = &score.events[i];
    let moves = e.ornaments.moves_until(0.0);
    if moves == 0.0 || i + 1 == score.events.len() {
        return 0.0;
    }
    let room = e.ioi - moves;
    if room <= 0.0 { f64::INFINITY } else { leave(rig, travels, i) / room }
}

/// What the arms need between event `i` and the next: the time, which arm needs it, and what
/// makes it up (the arm's fixed intervals, its travel and the joint limit behind it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Need {
    pub need_s: f64,
    pub bound: Bound,
    /// The binding arm's fixed intervals: the right hand's descend, dwell, stroke and retract;
    /// the left hand's hold, release, approach and contact lead (or its moves along the string
    /// and release, when those bind). No kappa shortens them.
    pub fixed_s: f64,
    /// Its time-optimal travel to the next event, and the joint limit that sets it.
    pub travel_s: f64,
    pub limit: Option<JointLimit>,
}

/// The least time the arms need between event `i` and the next, which arm needs it, and what
/// makes that up.
fn arm_need(rig: &Rig, score: &Score, travels: &Travels, i: usize) -> Need {
    let (right_travel, right_limit) = travels.right[i];
    let right = right_cycle(rig, right_travel);
    let left_travel = travels.left[i];
    let left = left_cycle(rig, &score.events[i], left_travel);
    if left > right {
        let (travel_s, limit) = left_travel.unwrap_or((0.0, None));
        Need { need_s: left, bound: Bound::LeftArm, fixed_s: left - travel_s, travel_s, limit }
    } else {
        Need {
            need_s: right,
            bound: Bound::RightArm,
            fixed_s: right - right_travel,
            travel_s: right_travel,
            limit: right_limit,
        }
    }
}

/// The need of the gap after event `i` at the score's kappa: the arms', or the left hand's moves
/// along the string and its leaving where those take longer.
fn gap_need(rig: &Rig, score: &Score, travels: &Travels, i: usize) -> Need {
    let need = arm_need(rig, score, travels, i);
    let e = &score.events[i];
    let ornamented = score.kappa * e.ornaments.moves_until(0.0) + leave(rig, travels, i);
    if score.kappa < ornament_kappa(rig, score, travels, i) && ornamented > need.need_s {
        return Need { need_s: ornamented, bound: Bound::LeftArm, fixed_s: ornamented, travel_s: 0.0, limit: None };
    }
    need
}

/// One gap between events as planned: what the score gives it (kappa * tau_i) and what the arms
/// need of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapNeed {
    /// The gap's first event (1-based).
    pub event: usize,
    pub given_s: f64,
    pub need: Need,
}

/// Every gap's need at the score's kappa, in order.
pub fn needs(score: &Score, rig: &Rig, travels: &Travels) -> Vec<GapNeed> {
    (0..score.events.len().saturating_sub(1))
        .map(|i| GapNeed {
            event: score.events[i].index,
            given_s: score.kappa * score.events[i].ioi,
            need: gap_need(rig, score, travels, i),
        })
        .collect()
}

/// The smallest kappa for which every gap kappa * tau_i leaves the arms the time they need
/// (eq. 9); 0 for a phrase of one event.
pub fn feasible_kappa(score: &Score, rig: &Rig, travels: &Travels) -> f64 {
    (0..score.events.len().saturating_sub(1))
        .map(|i| {
            (arm_need(rig, score, travels, i).need_s / score.events[i].ioi).max(ornament_kappa(rig, score, travels, i))
        })
        .fold(0.0, f64::max)
}

/// Onsets at the score's timing (t_K_{i+1} = t_K_i + kappa tau_i), refused at the first gap
/// shorter than an arm needs. Each event's binding bound is the one with the least slack.
pub fn onsets(score: &Score, rig: &Rig, travels: &Travels) -> Result<Onsets, PlanError> {
    let n = score.events.len();
    let mut o = Onsets {
        t_k: Vec::with_capacity(n),
        binding: Vec::with_capacity(n),
        binding_limit: Vec::with_capacity(n),
        contact_hold: Vec::new(),
    };
    let mut t = 0.0;
    for (i, e) in score.events.iter().enumerate() {
        o.t_k.push(t);
        if i + 1 == n {
            o.binding.push(Bound::Last);
            o.binding_limit.push(None);
            break;
        }
        let gap = score.kappa * e.ioi;
        // The left hand's moves along the string come before it leaves.
        let Need { need_s: need, bound, limit, .. } = gap_need(rig, score, travels, i);
        // A gap within a microsecond of the need is feasible: --auto-kappa lands exactly on it.
        if need > gap + 1e-6 {
            return Err(PlanError::Infeasible {
                event: e.index,
                bound,
                limit,
                needed_s: need,
                given_s: gap,
                kappa: score.kappa,
                kappa_needed: feasible_kappa(score, rig, travels),
            });
        }
        let binds = gap - need < BINDING_SLACK_S;
        o.binding.push(if binds { bound } else { Bound::Score });
        o.binding_limit.push(if binds { limit } else { None });
        t += gap;
    }
    o.contact_hold = (0..n).map(|i| contact_hold(rig, score, travels, i)).collect();
    Ok(o)
}

/// A gap with less slack than this over an arm's need is bound by that arm.
const BINDING_SLACK_S: f64 = 0.01;

pub fn scheduled_events(score: &Score, rig: &Rig, strokes: &[Stroke], o: &Onsets) -> Vec<ScheduledEvent> {
    score
        .events
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let t_k = o.t_k[i];
            let contact = e
                .left_note()
                .map(|_| ContactWindow { on_s: t_k - rig.contact.lead_s(e.stopped()), off_s: t_k + o.contact_hold[i] });
            let with = e.with.zip(strokes[i].with).map(|(c, finger)| ScheduledChordNote {
                string: c.string,
                articulation: c.articulation,
                score_finger: c.finger,
                finger,
                expected_f0: score.tuning.pitch(c.string, c.articulation),
            });
            ScheduledEvent {
                index: e.index,
                string: e.string,
                articulation: e.articulation,
                ornaments: e.ornaments.scaled(score.kappa),
                score_finger: e.finger,
                finger: strokes[i].finger,
                t_k,
                expected_f0: score.tuning.pitch(e.string, e.articulation),
                contact,
                binding: o.binding[i],
                binding_limit: o.binding_limit[i],
                right_branch: None,
                left_branch: None,
                clearance_m: None,
                with,
            }
        })
        .collect()
}
