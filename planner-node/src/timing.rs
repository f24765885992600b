//! Temporal coordination (paper eq. 9-11): pluck onsets at the score's timing, checked against
//! each arm's minimum cycle and the left hand's contact window; the smallest feasible kappa.

use guqin_core::instrument::Articulation;
use guqin_core::protocol::{Bound, ContactWindow, ScheduledEvent, Side};
use guqin_core::rig::Rig;
use guqin_core::score::{Event, Finger, Score};

use crate::PlanError;

/// Onsets t_K_i, seconds after T0 (t_K_1 = 0), and the bound that set each gap.
pub struct Onsets {
    pub t_k: Vec<f64>,
    pub binding: Vec<Bound>,
}

/// Right hand: descend, dwell, stroke, retract, and travel that grows with the string jump.
pub fn right_cycle(rig: &Rig, string_jump: u8) -> f64 {
    let p = &rig.right_pluck();
    p.descend_s + PRE_PLUCK_DWELL_S + p.stroke_s + p.retract_s + TRAVEL_BASE_S + TRAVEL_PER_STRING_S * f64::from(string_jump)
}

/// Left hand: the contact window of a harmonic or stopped event, release, then travel to the
/// next contact (if the next event has one) and its approach.
pub fn left_cycle(rig: &Rig, e: &Event, next: &Event) -> f64 {
    let c = &rig.contact;
    // A stopped note's press lasts what the gap leaves (contact_hold), at least the hold.
    let hold = match e.articulation {
        Articulation::Harmonic { .. } => harmonic_hold(rig, e),
        _ => c.hold_s,
    };
    left_travel(rig, e, next).map_or(0.0, |travel| hold + c.release_s + travel + c.approach_s + c.contact_lead_s)
}

/// The left hand's travel from one contact to the next, s; `None` unless both events have one.
fn left_travel(rig: &Rig, e: &Event, next: &Event) -> Option<f64> {
    let (u0, u1) = (e.articulation.left_fraction()?, next.articulation.left_fraction()?);
    let m = &rig.guqin.model;
    let along = (u1 - u0).abs() * m.sounding_length;
    let across = f64::from(e.string.number().abs_diff(next.string.number())) * m.spacing_yueshan;
    Some(TRAVEL_BASE_S + along.hypot(across) / LEFT_TRAVEL_SPEED)
}

/// The right hand waits at pre-pluck this long before its stroke, so the servo settles.
pub const PRE_PLUCK_DWELL_S: f64 = 0.03;
const TRAVEL_BASE_S: f64 = 0.10;
const TRAVEL_PER_STRING_S: f64 = 0.035;
/// Average fingertip speed of the left hand between contacts, m/s: slow enough for the UR5's
/// joint velocity limits over the hui range.
const LEFT_TRAVEL_SPEED: f64 = 0.25;

/// How long after t_K the left hand stays on the string: a harmonic's commanded hold (eq. 10);
/// a stopped note is held through its sounding duration D_i (eq. 11), until the hand must leave
/// for the next event.
pub fn contact_hold(rig: &Rig, score: &Score, i: usize) -> f64 {
    let c = &rig.contact;
    let e = &score.events[i];
    match e.articulation {
        Articulation::Stopped { .. } => {
            let leave = match score.events.get(i + 1).and_then(|n| left_travel(rig, e, n)) {
                Some(travel) => c.release_s + travel + c.approach_s + c.contact_lead_s,
                None => c.release_s,
            };
            (score.kappa * e.ioi - leave).max(c.hold_s)
        }
        _ => harmonic_hold(rig, e),
    }
}

/// A harmonic's hold after t_K: the library's calibrated hold for the left hand's working
/// finger on this string, else the rig's, kept inside the contact window of eq. 10
/// (hold_min_s..hold_max_s). The shortest hold that left the harmonic in calibration is the
/// edge of what works, and the release comes a few ms earlier or later from one pluck to the
/// next, so the window's lower bound is the margin.
fn harmonic_hold(rig: &Rig, e: &Event) -> f64 {
    let c = &rig.contact;
    rig.primitives
        .as_ref()
        .zip(rig.hand(Side::Left).ok().map(|h| h.working_finger.unwrap_or(Finger::Index)))
        .and_then(|(l, f)| l.contact(f, e.string))
        .and_then(|c| c.hold_s)
        .unwrap_or(c.hold_s)
        .max(c.hold_min_s)
        .min(c.hold_max_s)
}

/// The least time the arms need between event `i` and the next, and which arm needs it.
fn arm_need(rig: &Rig, e: &Event, next: &Event) -> (f64, Bound) {
    let right = right_cycle(rig, e.string.number().abs_diff(next.string.number()));
    let left = left_cycle(rig, e, next);
    if left > right { (left, Bound::LeftArm) } else { (right, Bound::RightArm) }
}

/// The smallest kappa for which every gap kappa * tau_i leaves the arms the time they need
/// (eq. 9); 0 for a phrase of one event.
pub fn feasible_kappa(score: &Score, rig: &Rig) -> f64 {
    score.events.windows(2).map(|w| arm_need(rig, &w[0], &w[1]).0 / w[0].ioi).fold(0.0, f64::max)
}

/// Onsets at the score's timing (t_K_{i+1} = t_K_i + kappa tau_i), refused at the first gap
/// shorter than an arm needs. Each event's binding bound is the one with the least slack.
pub fn onsets(score: &Score, rig: &Rig) -> Result<Onsets, PlanError> {
    let mut t_k = Vec::with_capacity(score.events.len());
    let mut binding = Vec::with_capacity(score.events.len());
    let mut t = 0.0;
    for (i, e) in score.events.iter().enumerate() {
        t_k.push(t);
        let Some(next) = score.events.get(i + 1) else {
            binding.push(Bound::Last);
            break;
        };
        let gap = score.kappa * e.ioi;
        let (need, bound) = arm_need(rig, e, next);
        // A gap within a microsecond of the need is feasible: --auto-kappa lands exactly on it.
        if need > gap + 1e-6 {
            return Err(PlanError::Infeasible {
                event: e.index,
                bound,
                needed_s: need,
                given_s: gap,
                kappa: score.kappa,
                kappa_needed: feasible_kappa(score, rig),
            });
        }
        binding.push(if gap - need < BINDING_SLACK_S { bound } else { Bound::Score });
        t += gap;
    }
    Ok(Onsets { t_k, binding })
}

/// A gap with less slack than this over an arm's need is bound by that arm.
const BINDING_SLACK_S: f64 = 0.01;

pub fn scheduled_events(score: &Score, rig: &Rig, fingers: &[Finger], o: &Onsets) -> Vec<ScheduledEvent> {
    score
        .events
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let t_k = o.t_k[i];
            let contact = match e.articulation {
                Articulation::Open => None,
                _ => Some(ContactWindow { on_s: t_k - rig.contact.contact_lead_s, off_s: t_k + contact_hold(rig, score, i) }),
            };
            ScheduledEvent {
                index: e.index,
                string: e.string,
                articulation: e.articulation,
                score_finger: e.finger,
                finger: fingers[i],
                t_k,
                expected_f0: score.tuning.pitch(e.string, e.articulation),
                contact,
                binding: o.binding[i],
                right_branch: None,
                left_branch: None,
                clearance_m: None,
            }
        })
        .collect()
}
