//! Temporal coordination (paper eq. 9-11): pluck onsets that respect the score, each arm's
//! minimum cycle, and the left hand's contact window.

use guqin_core::instrument::Articulation;
use guqin_core::protocol::{Bound, ContactWindow, ScheduledEvent};
use guqin_core::rig::Rig;
use guqin_core::score::{Finger, Score};

/// Onsets t_K_i, seconds after T0 (t_K_1 = 0), and the bound that set each gap.
pub struct Onsets {
    pub t_k: Vec<f64>,
    pub binding: Vec<Bound>,
}

/// Right hand: descend, dwell, stroke, retract, and travel that grows with the string jump.
pub fn right_cycle(rig: &Rig, string_jump: u8) -> f64 {
    let p = &rig.pluck;
    p.descend_s + PRE_PLUCK_DWELL_S + p.stroke_s + p.retract_s + TRAVEL_BASE_S + TRAVEL_PER_STRING_S * f64::from(string_jump)
}

/// Left hand: the contact window of a harmonic or stopped event, release, approach and travel.
pub fn left_cycle(rig: &Rig, a: &Articulation) -> f64 {
    let c = &rig.contact;
    match a {
        Articulation::Open => 0.0,
        _ => c.contact_lead_s + c.hold_s + c.release_s + c.approach_s + TRAVEL_BASE_S,
    }
}

/// The right hand waits at pre-pluck this long before its stroke, so the servo settles.
pub const PRE_PLUCK_DWELL_S: f64 = 0.03;
const TRAVEL_BASE_S: f64 = 0.10;
const TRAVEL_PER_STRING_S: f64 = 0.02;

pub fn onsets(score: &Score, rig: &Rig) -> Onsets {
    let mut t_k = Vec::with_capacity(score.events.len());
    let mut binding = Vec::with_capacity(score.events.len());
    let mut t = 0.0;
    for (i, e) in score.events.iter().enumerate() {
        t_k.push(t);
        let Some(next) = score.events.get(i + 1) else {
            binding.push(Bound::Last);
            break;
        };
        let candidates = [
            (score.kappa * e.ioi, Bound::Score),
            (right_cycle(rig, e.string.number().abs_diff(next.string.number())), Bound::RightArm),
            (left_cycle(rig, &e.articulation), Bound::LeftArm),
        ];
        let (gap, bound) = candidates.into_iter().fold((0.0, Bound::Score), |a, b| if b.0 > a.0 { b } else { a });
        binding.push(bound);
        t += gap;
    }
    Onsets { t_k, binding }
}

pub fn scheduled_events(score: &Score, rig: &Rig, fingers: &[Finger], o: &Onsets) -> Vec<ScheduledEvent> {
    score
        .events
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let t_k = o.t_k[i];
            let contact = match e.articulation {
                Articulation::Open => None,
                _ => Some(ContactWindow { on_s: t_k - rig.contact.contact_lead_s, off_s: t_k + rig.contact.hold_s }),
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
            }
        })
        .collect()
}
