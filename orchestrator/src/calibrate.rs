//! `guqin calibrate`: the right hand's acoustic calibration (paper section III-D, eq. 12-13).
//! For every (finger, string) a score plays, trial plucks through the whole pipeline (arm,
//! instrument, audio node) starting from the visual estimate; each is scored against the
//! reference tone by L_A = w_s [s_hat != s] + w_f |f0_hat - f0_ref| + w_L |L - L_ref|, and the
//! pluck offset (dy, dz) moves in 1 mm steps, a step kept only when L_A falls, until L_A is
//! below the threshold, no step helps, or the trial budget is spent. dx (along the string) is
//! not searched: it moves the pluck point, not whether the string sounds.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use audio::analysis::{Analyzer, candidates};
use guqin_core::instrument::StringId;
use guqin_core::primitives::{PluckCalibration, PrimitiveLibrary};
use guqin_core::protocol::AcousticEvent;
use guqin_core::score::{Finger, Score, parse_score};
use serde::Serialize;

use crate::perform::{PerformOptions, Session};

/// L_A's weights: a wrong or missing string costs 1; pitch per 50 cents and loudness per 10 dB
/// cost 1, each capped at 1.
const W_S: f64 = 1.0;
const CENTS_PER_UNIT: f64 = 50.0;
const DB_PER_UNIT: f64 = 10.0;
/// Each further detection (two strings sounding, E) costs this.
const W_EXTRA: f64 = 1.0;
/// One offset step, metres.
const STEP_M: f64 = 0.001;

/// What a pluck should sound like: the reference template's pitch and loudness.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tone {
    pub f0_hz: f64,
    pub loudness_dbfs: f64,
}

/// The acoustic loss of one trial pluck of `string` (paper eq. 12): what was heard against the
/// reference tone. Nothing heard costs every term in full.
pub fn loss(string: StringId, reference: Tone, heard: &[AcousticEvent]) -> f64 {
    let Some(first) = heard.first() else { return W_S + 2.0 };
    let cents = 1200.0 * (first.f0_hz / reference.f0_hz).log2();
    let label = if first.string == Some(string) { 0.0 } else { W_S };
    label + (cents.abs() / CENTS_PER_UNIT).min(1.0) + ((first.loudness_dbfs - reference.loudness_dbfs).abs() / DB_PER_UNIT).min(1.0) + W_EXTRA * (heard.len() - 1) as f64
}

/// The coordinate search over (dy, dz) in whole steps: from the current best, the four
/// neighbours in turn, depth first (deeper, then shallower: depth decides whether and how loud
/// a string sounds), then across; a neighbour that lowers the loss becomes the best and the
/// search goes on from it.
#[derive(Debug, Clone)]
pub struct Search {
    start: [i32; 2],
    tried: Vec<([i32; 2], f64)>,
    best: Option<([i32; 2], f64)>,
    threshold: f64,
    budget: usize,
}

impl Search {
    /// A search from `start` (in steps).
    pub fn new(start: [i32; 2], threshold: f64, budget: usize) -> Self {
        Search { start, tried: Vec::new(), best: None, threshold, budget }
    }

    /// The next offset to try, in steps, or None when done.
    pub fn next(&self) -> Option<[i32; 2]> {
        if self.tried.len() >= self.budget {
            return None;
        }
        let Some((at, l)) = self.best else { return Some(self.start) };
        if l <= self.threshold {
            return None;
        }
        [[0, -1], [0, 1], [1, 0], [-1, 0]].map(|d| [at[0] + d[0], at[1] + d[1]]).into_iter().find(|c| self.tried.iter().all(|(t, _)| t != c))
    }

    /// The loss of a trial at `at`; kept as the best only if it is lower.
    pub fn report(&mut self, at: [i32; 2], loss: f64) -> bool {
        self.tried.push((at, loss));
        let better = self.best.is_none_or(|(_, b)| loss < b);
        if better {
            self.best = Some((at, loss));
        }
        better
    }

    pub fn best(&self) -> Option<([i32; 2], f64)> {
        self.best
    }
    pub fn trials(&self) -> usize {
        self.tried.len()
    }
}

/// One trial pluck, for calibration.json and the figure.
#[derive(Debug, Clone, Serialize)]
pub struct TrialPluck {
    pub finger: Finger,
    pub string: StringId,
    pub trial: usize,
    pub offset_mm: [f64; 2],
    pub loss: f64,
    pub accepted: bool,
    pub heard: Vec<AcousticEvent>,
    pub wav: String,
}

/// A one-event score: `string` plucked open by `finger`, in `tuning`'s pitches.
fn single_pluck(score: &Score, finger: Finger, string: StringId) -> String {
    let hz: Vec<String> = StringId::all().map(|s| format!("{:.4}", score.tuning.open(s))).collect();
    let finger = serde_json::to_value(finger).expect("finger").as_str().expect("name").to_owned();
    format!("title = \"calibration pluck: string {}, {finger}\"\ntuning = [{}]\n\n[[event]]\nstring = {}\nioi = 1.5\nfinger = \"{finger}\"\n", string.number(), hz.join(", "), string.number())
}

/// The reference tone of a one-event score: the twin's ideal rendering of it (seeded as the
/// twin, so detuned as its strings are), analysed as a trial is.
fn reference_tone(bins: &Path, score_file: &Path, score: &Score, seed: u64, dir: &Path) -> anyhow::Result<Tone> {
    let wav = dir.join(format!("{}.ref.wav", score_file.file_stem().and_then(|s| s.to_str()).unwrap_or("ref")));
    crate::commands::render_reference(bins, score_file, seed, &wav)?;
    let samples = audio::source::load_wav(&wav)?;
    let found = Analyzer::analyse(candidates(&score.tuning, score.events.iter().map(|e| (e.string, e.articulation))), &samples);
    let d = found.first().with_context(|| format!("{}: the reference rendering sounds nothing", wav.display()))?;
    Ok(Tone { f0_hz: d.f0, loudness_dbfs: d.loudness_dbfs })
}

/// Calibrates every (finger, string) `opts.score` plucks, from the visual estimate or from the
/// offsets of the `start` library (a recalibration); writes `primitives.toml`,
/// `calibration.json` and `calibration.svg` to `opts.out` and returns the library.
pub fn calibrate(opts: &PerformOptions, start: Option<&PrimitiveLibrary>, threshold: f64, budget: usize, cancel: Arc<AtomicBool>) -> anyhow::Result<PrimitiveLibrary> {
    let mut session = Session::open(opts, cancel)?;
    let plan = session.prepare(&opts.score, &opts.rig)?;
    let mut pairs: Vec<(Finger, StringId)> = plan.events.iter().map(|e| (e.finger, e.string)).collect();
    pairs.sort();
    pairs.dedup();
    let bins = crate::stack::bin_dir(opts.bin_dir.as_deref())?;
    let dir = opts.out.join("calibration");
    std::fs::create_dir_all(&dir)?;
    let mut library = PrimitiveLibrary { rig: opts.rig.name.clone(), date: now_rfc3339(), seed: Some(opts.seed), ..Default::default() };
    let mut log: Vec<TrialPluck> = Vec::new();
    for (finger, string) in pairs {
        let text = single_pluck(&opts.score, finger, string);
        let file = dir.join(format!("{}-{}.toml", string.number(), serde_json::to_value(finger)?.as_str().unwrap_or("finger")));
        std::fs::write(&file, &text)?;
        let score = parse_score(&text, &file.display().to_string())?;
        let reference = reference_tone(&bins, &file, &score, opts.seed, &dir)?;
        let from = start.map_or([0.0; 3], |l| l.pluck_offset(finger, string));
        let mut search = Search::new([1, 2].map(|k| (from[k] / STEP_M).round() as i32), threshold, budget);
        while let Some(at) = search.next() {
            let offset = [0.0, f64::from(at[0]) * STEP_M, f64::from(at[1]) * STEP_M];
            let mut rig = opts.rig.clone();
            rig.primitives = Some(PrimitiveLibrary { pluck: vec![PluckCalibration { finger, string, offset, loss: 0.0, trials: 0 }], ..library.clone() });
            let schedule = session.prepare(&score, &rig)?;
            let trial = search.trials() + 1;
            let name = format!("calibration/{}-{:?}-{trial}", string.number(), finger).to_lowercase();
            let heard = session.trial(&schedule, trial, &format!("calibrate string {} {finger:?} trial {trial}", string.number()), &name)?.heard;
            let l = loss(string, reference, &heard);
            let accepted = search.report(at, l);
            eprintln!(
                "calibrate string {} {finger:?}: trial {trial}/{budget} offset dy {:+.0} dz {:+.0} mm: L_A {l:.3}{}",
                string.number(),
                offset[1] * 1e3,
                offset[2] * 1e3,
                if accepted { " (kept)" } else { "" }
            );
            log.push(TrialPluck { finger, string, trial, offset_mm: [offset[1] * 1e3, offset[2] * 1e3], loss: l, accepted, heard, wav: format!("{name}.wav") });
        }
        let (at, l) = search.best().expect("at least one trial");
        library.pluck.push(PluckCalibration { finger, string, offset: [0.0, f64::from(at[0]) * STEP_M, f64::from(at[1]) * STEP_M], loss: l, trials: search.trials() });
    }
    session.finish()?;
    std::fs::write(opts.out.join("primitives.toml"), library.to_toml())?;
    std::fs::write(opts.out.join("calibration.json"), serde_json::to_vec_pretty(&log)?)?;
    std::fs::write(opts.out.join("calibration.svg"), crate::figures::calibration(&log))?;
    Ok(library)
}

/// The current time as RFC 3339 UTC, to the second.
fn now_rfc3339() -> String {
    rfc3339(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64)
}

fn rfc3339(secs: i64) -> String {
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn heard(string: u8, f0: f64, db: f64) -> AcousticEvent {
        AcousticEvent { t_on_ns: 0, string: StringId::new(string).ok(), f0_hz: f0, confidence: 1.0, loudness_dbfs: db, snr_db: 40.0 }
    }

    #[test]
    fn the_loss_weighs_string_pitch_loudness_and_extra_detections() {
        let s = StringId::new(3).unwrap();
        let r = Tone { f0_hz: 200.0, loudness_dbfs: -20.0 };
        assert_eq!(loss(s, r, &[heard(3, 200.0, -20.0)]), 0.0);
        let cents_25 = 200.0 * 2f64.powf(25.0 / 1200.0);
        assert!((loss(s, r, &[heard(3, cents_25, -25.0)]) - 1.0).abs() < 1e-9, "half a unit each");
        assert_eq!(loss(s, r, &[heard(4, 200.0, -20.0)]), 1.0);
        assert_eq!(loss(s, r, &[heard(3, 200.0, -20.0), heard(4, 230.0, -30.0)]), 1.0);
        assert_eq!(loss(s, r, &[]), 3.0);
    }

    #[test]
    fn the_search_keeps_only_steps_that_lower_the_loss_and_stops() {
        // A bowl with its minimum at (2, -1) steps.
        let bowl = |a: [i32; 2]| f64::from((a[0] - 2).pow(2) + (a[1] + 1).pow(2)) * 0.1;
        let mut s = Search::new([0, 0], 0.05, 30);
        while let Some(at) = s.next() {
            s.report(at, bowl(at));
        }
        assert_eq!(s.best(), Some(([2, -1], 0.0)));
        // Within budget, and it stops as soon as the threshold is met.
        assert!(s.trials() <= 12, "{}", s.trials());
        let mut short = Search::new([5, 5], 0.0, 3);
        while let Some(at) = short.next() {
            short.report(at, bowl(at));
        }
        assert_eq!(short.trials(), 3);
    }

    #[test]
    fn a_single_pluck_score_parses_and_keeps_the_tuning() {
        let score = guqin_core::score::load_score(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores/cang-hai-xiao-open.toml")).unwrap();
        let text = single_pluck(&score, Finger::Middle, StringId::new(5).unwrap());
        let one = parse_score(&text, "one.toml").unwrap();
        assert_eq!(one.events.len(), 1);
        assert_eq!((one.events[0].string.number(), one.events[0].finger), (5, Finger::Middle));
        for s in StringId::all() {
            assert!((one.tuning.open(s) - score.tuning.open(s)).abs() < 1e-3);
        }
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339(951_782_400 + 3_723), "2000-02-29T01:02:03Z");
    }
}
