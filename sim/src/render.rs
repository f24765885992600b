//! An ideal performance straight from the score, without robots: every pluck at its ideal
//! onset with the nominal stroke, harmonic touches and stopped presses held as the rig's
//! contact primitive says. The reference template for evaluation (`sim-world render`).

use guqin_core::instrument::{Articulation, STRING_COUNT, StringId, Tuning};
use guqin_core::rig::Rig;
use guqin_core::rng::SeededRng;
use guqin_core::score::Score;

use crate::strings::{Instrument, SAMPLE_RATE, Touch};

/// Contact force of an ideal touch, raw tactile units (the calibrated resting contact).
const TOUCH_FORCE: f64 = 12.5;
/// Amplitude of an ideal pluck (full scale 1).
const PLUCK_AMP: f64 = 0.2;
/// Silence before the first onset and after the last event, s.
const MARGIN_S: f64 = 0.5;

/// What happens to one string at one moment.
enum Action {
    Pluck(StringId, f64),
    Touch(usize, Option<f64>),
    Stop(usize, Option<f64>),
}

/// The tuning the ideal strings have: nominal, or drifted like the twin's for a seed.
pub fn tuning_for(score: &Score, seed: Option<u64>, drift_cents: f64) -> [f64; STRING_COUNT] {
    match seed {
        None => score.tuning.0,
        Some(s) => {
            let mut drift = SeededRng::stream(s, "tuning drift");
            Tuning::zheng_diao().0.map(|f| f * 2f64.powf(drift.symmetric(drift_cents) / 1200.0))
        }
    }
}

/// An ideal performance and its ground truth.
pub struct Rendered {
    /// 48 kHz, full scale 1.
    pub samples: Vec<f64>,
    /// Every pluck: seconds from the start, string, the pitch it sounds.
    pub plucks: Vec<(f64, StringId, f64)>,
}

/// The ideal performance at 48 kHz, with a microphone noise floor at `noise_dbfs` (seeded by
/// `noise_seed`); the first onset is at `MARGIN_S`.
pub fn ideal(score: &Score, rig: &Rig, tuning_hz: [f64; STRING_COUNT], noise_dbfs: f64, noise_seed: u64) -> Rendered {
    let c = &rig.contact;
    let mut actions: Vec<(f64, Action)> = Vec::new();
    let onsets = score.ideal_onsets();
    for (e, t) in score.events.iter().zip(&onsets) {
        let (s, t) = (e.string.index(), MARGIN_S + t);
        actions.push((t, Action::Pluck(e.string, rig.pluck.u)));
        match e.articulation {
            Articulation::Open => {}
            Articulation::Harmonic { .. } => {
                actions.push((t - c.contact_lead_s, Action::Touch(s, e.articulation.left_fraction())));
                actions.push((t + c.hold_s, Action::Touch(s, None)));
            }
            Articulation::Stopped { .. } => {
                actions.push((t - c.contact_lead_s, Action::Stop(s, e.articulation.left_fraction())));
                actions.push((t + score.kappa * e.ioi - c.release_s, Action::Stop(s, None)));
            }
        }
    }
    actions.sort_by(|a, b| a.0.total_cmp(&b.0));
    let end = MARGIN_S + onsets.last().copied().unwrap_or(0.0) + score.events.last().map_or(0.0, |e| score.kappa * e.ioi) + MARGIN_S;
    let total = (end * f64::from(SAMPLE_RATE)) as usize;
    let mut inst = Instrument::new(tuning_hz);
    let mut out = vec![0.0; total];
    let mut at = 0;
    let mut plucks = Vec::new();
    for (t, action) in actions {
        let k = ((t * f64::from(SAMPLE_RATE)) as usize).min(total);
        if k > at {
            inst.render(&mut out[at..k]);
            at = k;
        }
        match action {
            Action::Pluck(s, u) => {
                let string = &mut inst.strings[s.index()];
                string.pluck(u, PLUCK_AMP);
                plucks.push((t, s, string.sounding_pitch()));
            }
            Action::Touch(s, x) => inst.strings[s].set_touch(x.map(|fraction| Touch { fraction, force: TOUCH_FORCE })),
            Action::Stop(s, x) => inst.strings[s].set_stop(x),
        }
    }
    inst.render(&mut out[at..]);
    let mut noise = SeededRng::stream(noise_seed, "microphone");
    let sigma = 10f64.powf(noise_dbfs / 20.0);
    out.iter_mut().for_each(|x| *x += sigma * noise.normal());
    Rendered { samples: out, plucks }
}
