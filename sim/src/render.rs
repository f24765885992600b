//! An ideal performance straight from the score, without robots: every pluck at its ideal
//! onset with the nominal stroke, harmonic touches and stopped presses held as the rig's
//! contact primitive says. The reference template for evaluation (`sim-world render`).

use std::path::PathBuf;

use guqin_core::instrument::{Articulation, STRING_COUNT, StringId, Tuning};
use guqin_core::rig::Rig;
use guqin_core::rng::SeededRng;
use guqin_core::score::Score;
use guqin_core::wav::WavError;

use crate::strings::{Instrument, SAMPLE_RATE, Touch};

/// Contact force of an ideal touch, raw tactile units (the calibrated resting contact).
const TOUCH_FORCE: f64 = 12.5;
/// Amplitude of an ideal pluck (full scale 1).
const PLUCK_AMP: f64 = 0.2;
/// Silence before the first onset and after the last event, s.
/// Silence before the first onset of a rendering, s.
pub const MARGIN_S: f64 = 0.5;

/// What happens to one string at one moment.
enum Action {
    Pluck(StringId, f64),
    Touch(usize, Option<f64>),
    Stop(usize, Option<f64>),
}

/// `sim-world render`: where the reference template and its truth go.
#[derive(clap::Args, Debug, Clone)]
pub struct RenderArgs {
    pub score: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Detune the strings as the twin of this seed is (default: the score's tuning).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Also write the ground truth (every pluck: time s, string, sounding f0 Hz) as JSON.
    #[arg(long)]
    pub truth: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(transparent)]
    Wav(#[from] WavError),
    #[error("writing {0}: {1}")]
    Truth(PathBuf, std::io::Error),
}

/// Renders `score` as `args` say (the twin's drift bound `drift_cents` for a seed) and writes
/// the WAV and the truth; returns the render's length, s.
pub fn write(score: &Score, rig: &Rig, args: &RenderArgs, drift_cents: f64) -> Result<f64, RenderError> {
    let tuning = tuning_for(score, args.seed, drift_cents);
    let rendered = ideal(score, rig, tuning, crate::world::WorldConfig::default().noise_dbfs, args.seed.unwrap_or(0));
    guqin_core::wav::write_mono_i16(&args.out, &rendered.pcm16())?;
    if let Some(path) = &args.truth {
        let json = serde_json::to_vec_pretty(&rendered.truth()).expect("plain numbers serialise");
        std::fs::write(path, json).map_err(|e| RenderError::Truth(path.clone(), e))?;
    }
    Ok(rendered.seconds())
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

/// One pluck of the ground truth, as `sim-world render --truth` writes it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TruthPluck {
    /// Seconds from the start of the render.
    pub t: f64,
    pub string: u8,
    /// The pitch it sounds, Hz.
    pub f0: f64,
}

impl Rendered {
    pub fn truth(&self) -> Vec<TruthPluck> {
        self.plucks.iter().map(|(t, s, f0)| TruthPluck { t: *t, string: s.number(), f0: *f0 }).collect()
    }

    pub fn pcm16(&self) -> Vec<i16> {
        self.samples.iter().map(|x| guqin_core::wav::to_pcm16(*x)).collect()
    }

    pub fn seconds(&self) -> f64 {
        self.samples.len() as f64 / f64::from(SAMPLE_RATE)
    }
}

/// The ideal performance at 48 kHz, with a microphone noise floor at `noise_dbfs` (seeded by
/// `noise_seed`); the first onset is at `MARGIN_S`.
pub fn ideal(score: &Score, rig: &Rig, tuning_hz: [f64; STRING_COUNT], noise_dbfs: f64, noise_seed: u64) -> Rendered {
    let c = &rig.contact;
    let mut actions: Vec<(f64, Action)> = Vec::new();
    let onsets = score.ideal_onsets();
    let left_string = |i: usize| score.events[i].left_note().map(|(string, _)| string);
    let contact_on = |i: usize| score.events[i].left_note().map(|_| MARGIN_S + onsets[i] - c.contact_lead_s);
    for (i, (e, t)) in score.events.iter().zip(&onsets).enumerate() {
        let t = MARGIN_S + t;
        // A chord's two strings in the same stroke, at the same fraction of the string.
        let u = rig.pluck.fraction(score.left_during_pluck(i), rig.guqin.model.sounding_length);
        for string in std::iter::once(e.string).chain(e.with.map(|w| w.string)) {
            actions.push((t, Action::Pluck(string, u)));
        }
        let Some((string, articulation)) = e.left_note() else { continue };
        let s = string.index();
        // The finger leaves the string no later than the next contact on it: a note stopped (or
        // touched) right after the previous one on the same string stays down through its pluck.
        let next_on_string = (i + 1..score.events.len()).find(|j| left_string(*j) == Some(string)).and_then(contact_on);
        let release = |at: f64| next_on_string.map_or(at, |on| at.min(on));
        match articulation {
            Articulation::Open => {}
            Articulation::Harmonic { .. } => {
                actions.push((t - c.contact_lead_s, Action::Touch(s, articulation.left_fraction())));
                actions.push((release(t + c.hold_s), Action::Touch(s, None)));
            }
            Articulation::Stopped { .. } => {
                actions.push((t - c.contact_lead_s, Action::Stop(s, articulation.left_fraction())));
                actions.push((release(t + score.kappa * e.ioi - c.release_s), Action::Stop(s, None)));
            }
        }
    }
    // Stable: at one instant, a release goes before the next contact pushed after it.
    actions.sort_by(|a, b| a.0.total_cmp(&b.0));
    let end = MARGIN_S
        + onsets.last().copied().unwrap_or(0.0)
        + score.events.last().map_or(0.0, |e| score.kappa * e.ioi)
        + MARGIN_S;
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
            Action::Stop(s, x) => inst.strings[s].set_stop(x, 0.0),
        }
    }
    inst.render(&mut out[at..]);
    let mut noise = SeededRng::stream(noise_seed, "microphone");
    let sigma = 10f64.powf(noise_dbfs / 20.0);
    out.iter_mut().for_each(|x| *x += sigma * noise.normal());
    Rendered { samples: out, plucks }
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::instrument::cents;
    use guqin_core::score::parse_score;

    /// The example of consecutive stopped notes on one string (string 7), moved to `string`.
    fn stopped_run(string: u8) -> Score {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores/examples/stopped-run.toml");
        let text = std::fs::read_to_string(path).unwrap().replace("string = 7", &format!("string = {string}"));
        parse_score(&text, "stopped-run.toml").unwrap()
    }

    #[test]
    fn consecutive_stopped_notes_on_one_string_each_sound_their_pitch() {
        let rig = Rig::default_rig().unwrap();
        for string in 1..=7 {
            let score = stopped_run(string);
            let r = ideal(&score, &rig, score.tuning.0, -90.0, 1);
            assert_eq!(r.plucks.len(), score.events.len());
            for ((_, _, heard), e) in r.plucks.iter().zip(&score.events) {
                let want = score.tuning.pitch(e.string, e.articulation);
                assert!(
                    cents(*heard, want).abs() < 0.01,
                    "string {string} event {}: sounds {heard:.2} Hz, intended {want:.2} Hz",
                    e.index
                );
            }
        }
    }

    #[test]
    fn a_chord_sounds_both_strings_each_at_its_pitch() {
        let rig = Rig::default_rig().unwrap();
        let toml = "[defaults]\nfinger = \"middle\"\n\
                    [[event]]\nstring = 1\nioi = 1.0\nwith = { string = 6, mode = \"open\" }\n\
                    [[event]]\nstring = 7\nioi = 1.0\nwith = { string = 5, mode = \"stopped\", hui = 9 }\n\
                    [[event]]\nstring = 3\nioi = 1.0\nwith = { string = 4, mode = \"harmonic\", hui = 7 }\n";
        let score = parse_score(toml, "chords.toml").unwrap();
        let r = ideal(&score, &rig, score.tuning.0, -90.0, 1);
        let notes: Vec<(StringId, Articulation)> = score
            .events
            .iter()
            .flat_map(|e| std::iter::once((e.string, e.articulation)).chain(e.with.map(|w| (w.string, w.articulation))))
            .collect();
        assert_eq!(r.plucks.len(), 6);
        for ((t, string, heard), (s, a)) in r.plucks.iter().zip(&notes) {
            assert_eq!(string, s, "at {t:.2} s");
            let want = score.tuning.pitch(*s, *a);
            assert!(cents(*heard, want).abs() < 1.0, "string {s}: sounds {heard:.2} Hz, intended {want:.2} Hz");
        }
    }
}
