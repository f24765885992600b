//! `guqin calibrate` and recalibration: the right hand's acoustic calibration (paper section
//! III-D, eq. 12-13) and the left hand's tactile one.
//! For every (finger, string) a score plays, trial plucks through the whole pipeline (arm,
//! instrument, audio node) starting from the visual estimate; each is scored against the
//! reference tone by L_A = w_s [s_hat != s] + w_f |f0_hat - f0_ref| + w_L |L - L_ref|, and the
//! pluck offset (dy, dz) moves in 1 mm steps, a step kept only when L_A falls (by more than a
//! trial's noise), until L_A is
//! below the threshold, no step helps, or the trial budget is spent. dx (along the string) is
//! not searched: it moves the pluck point, not whether the string sounds; dy (across) only
//! while the right string does not sound alone, since it moves the onset.
//!
//! The left hand, for every string the score touches for a harmonic: the contact height, by
//! lowering (or raising) the touch in 0.5 mm steps until the tactile reading through the hold
//! rests nearest the middle of the resting band (its spread is reported); then the hold, the shortest of the
//! candidate holds that leaves the harmonic: the octave above the open fundamental dominates and
//! the audio node names the string (a harmonic that sounds like another string's open tone is
//! not yet the harmonic the score asks for). The paper's Table II.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use audio::analysis::{Analyzer, Listening};
use guqin_core::instrument::StringId;
use guqin_core::primitives::{ContactCalibration, MeasuredDelay, PluckCalibration, PrimitiveLibrary};
use guqin_core::score::{Finger, Score, parse_score};

use crate::session::{PerformOptions, PlanRefused, Session, Stage};
use run::calibration::{Across, Budget, STEP_M, Search, Tone, lateness, loss, resting};
use run::records::{ContactRow, TrialPluck, table2_markdown};

/// A one-event score: `string` plucked by `finger`, open or (`harmonic`) at hui 7, in the
/// score's tuning.
fn single_event(score: &Score, finger: Finger, string: StringId, harmonic: bool) -> String {
    let hz: Vec<String> = StringId::all().map(|s| format!("{:.4}", score.tuning.open(s))).collect();
    let finger = serde_json::to_value(finger).expect("finger").as_str().expect("name").to_owned();
    let mode = if harmonic { "mode = \"harmonic\"\nhui = 7\n" } else { "" };
    format!(
        "title = \"calibration pluck: string {}, {finger}\"\ntuning = [{}]\n\n[[event]]\nstring = {}\nioi = 1.5\nfinger = \"{finger}\"\n{mode}",
        string.number(),
        hz.join(", "),
        string.number()
    )
}

/// The reference tone of a one-event score: the twin's ideal rendering of it (seeded as the
/// twin, so detuned as its strings are), analysed as a trial is.
fn reference_tone(bins: &Path, score_file: &Path, score: &Score, seed: u64, dir: &Path) -> anyhow::Result<Tone> {
    let wav = dir.join(format!("{}.ref.wav", score_file.file_stem().and_then(|s| s.to_str()).unwrap_or("ref")));
    crate::commands::render_reference(bins, score_file, seed, &wav)?;
    let samples = audio::source::load_wav(&wav)?;
    let found = Analyzer::analyse(Listening::of_score(score), &samples);
    let d = found.first().with_context(|| format!("{}: the reference rendering sounds nothing", wav.display()))?;
    let heard_after_s = d.onset_sample as f64 / f64::from(audio::analysis::SAMPLE_RATE) - sim::render::MARGIN_S;
    Ok(Tone { f0_hz: d.f0, loudness_dbfs: d.loudness_dbfs, heard_after_s })
}

/// The resting-touch band of the tactile reading, raw units.
const RESTING: [f64; 2] = [10.0, 15.0];
/// One contact-height step, metres, and the most steps either way.
const HEIGHT_STEP_M: f64 = 0.0005;
const HEIGHT_STEPS: i32 = 6;
/// Candidate holds after the pluck, s, shortest first; a calibration tries those inside the
/// rig's contact window (eq. 10), which the planner keeps every hold in.
const HOLDS_S: [f64; 11] = [0.02, 0.04, 0.06, 0.08, 0.10, 0.125, 0.15, 0.17, 0.20, 0.25, 0.30];

/// What one harmonic trial showed: the resting tactile reading (median, spread), the octave over
/// the open fundamental (dB), and whether the audio node named the string.
type Touched = (Option<(f64, f64)>, f64, bool);

/// The last string's contact height and offset across, m, and the index of its hold among the
/// candidates.
#[derive(Debug, Clone, Copy)]
struct Last {
    height: f64,
    across: f64,
    hold: usize,
}

/// Trial plucks and touches in one session: where their files go (`OUT/calibration/TAG-*`) and
/// what they did.
pub struct Calibrator<'s> {
    session: &'s mut dyn Stage,
    opts: &'s PerformOptions,
    bins: std::path::PathBuf,
    dir: std::path::PathBuf,
    tag: String,
    budget: Budget,
    /// Every trial pluck of the right hand (calibration.json, calibration.svg).
    pub log: Vec<TrialPluck>,
    /// The left hand's rows (Table II).
    pub table2: Vec<ContactRow>,
    /// Each trial's command-to-motion delays as the executors measured them (left, right), s.
    pub delays: Vec<[Option<f64>; 2]>,
    /// The candidate holds inside the rig's contact window, shortest first.
    holds: Vec<f64>,
    /// The last string's contact: where the next string's search starts.
    last: Option<Last>,
}

impl<'s> Calibrator<'s> {
    pub fn new(
        session: &'s mut dyn Stage,
        opts: &'s PerformOptions,
        budget: Budget,
        tag: &str,
    ) -> anyhow::Result<Self> {
        let bins = crate::session::stack::bin_dir(opts.bin_dir.as_deref())?;
        let dir = opts.out.join("calibration");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let c = &opts.rig.contact;
        let holds: Vec<f64> = HOLDS_S.into_iter().filter(|h| (c.hold_min_s..=c.hold_max_s).contains(h)).collect();
        anyhow::ensure!(
            !holds.is_empty(),
            "no candidate hold ({HOLDS_S:?} s) inside the rig's contact window {} ..= {} s",
            c.hold_min_s,
            c.hold_max_s
        );
        Ok(Calibrator {
            session,
            opts,
            bins,
            dir,
            tag: tag.to_owned(),
            budget,
            log: Vec::new(),
            table2: Vec::new(),
            delays: Vec::new(),
            holds,
            last: None,
        })
    }

    /// A one-event score written beside the trials, parsed.
    fn score(
        &self,
        name: &str,
        finger: Finger,
        string: StringId,
        harmonic: bool,
    ) -> anyhow::Result<(std::path::PathBuf, Score)> {
        let text = single_event(&self.opts.score, finger, string, harmonic);
        let file = self.dir.join(format!("{}-{name}.toml", self.tag));
        std::fs::write(&file, &text)?;
        let score = parse_score(&text, &file.display().to_string())?;
        Ok((file, score))
    }

    /// The right hand's pluck of `string` with `finger`, searched from the offset `library`
    /// holds for it (zero: the visual estimate).
    pub fn pluck(
        &mut self,
        library: &PrimitiveLibrary,
        finger: Finger,
        string: StringId,
    ) -> anyhow::Result<PluckCalibration> {
        let finger_name = finger.name();
        let (file, score) = self.score(&format!("{}-{finger_name}", string.number()), finger, string, false)?;
        let reference = reference_tone(&self.bins, &file, &score, self.opts.seed, &self.dir)?;
        let from = library.pluck_offset(finger, string);
        let Budget { threshold, trials: budget } = self.budget;
        let mut search = Search::new([1, 2].map(|k| (from[k] / STEP_M).round() as i32), threshold, budget);
        while let Some(at) = search.next() {
            let offset = [from[0], f64::from(at[0]) * STEP_M, f64::from(at[1]) * STEP_M];
            let mut rig = self.opts.rig.clone();
            rig.primitives = Some(PrimitiveLibrary {
                pluck: vec![PluckCalibration { finger, string, offset, loss: 0.0, trials: 0 }],
                ..library.clone()
            });
            let schedule = self.session.prepare(&score, &rig)?;
            let trial = search.trials() + 1;
            let name = format!("calibration/{}-{}-{finger_name}-{trial}", self.tag, string.number());
            let out = self.session.trial(
                &schedule,
                trial,
                &format!("{} string {} {finger_name} trial {trial}", self.tag, string.number()),
                &name,
            )?;
            self.delays.push(out.metrics.delay_ms.map(|d| d.map(|ms| ms * 1e-3)));
            let onset_s = schedule.events.first().map_or(0.0, |e| e.t_k);
            let l = loss(string, reference, onset_s, &out.heard);
            let accepted = search.report(at, l, lateness(reference, onset_s, &out.heard));
            eprintln!(
                "{} string {} {finger_name}: trial {trial}/{budget} offset dy {:+.0} dz {:+.0} mm: L_A {l:.3}{}",
                self.tag,
                string.number(),
                offset[1] * 1e3,
                offset[2] * 1e3,
                if accepted { " (kept)" } else { "" }
            );
            let envelope = envelope(&out.audio);
            self.log.push(TrialPluck {
                finger,
                string,
                trial,
                offset_mm: [offset[1] * 1e3, offset[2] * 1e3],
                loss: l,
                accepted,
                heard: out.heard,
                wav: format!("{name}.wav"),
                envelope,
            });
        }
        let (at, l) = search.best().expect("at least one trial");
        Ok(PluckCalibration {
            finger,
            string,
            offset: [from[0], f64::from(at[0]) * STEP_M, f64::from(at[1]) * STEP_M],
            loss: l,
            trials: search.trials(),
        })
    }
    /// The left hand's contact on `string` for a harmonic: the height (and offset across) from
    /// the one `library` holds (else the last string's, else zero: the visual estimate); across
    /// the string if that touch felt nothing; towards the resting band; then the shortest hold
    /// that leaves the harmonic; adds the row to Table II.
    pub fn contact(&mut self, library: &PrimitiveLibrary, string: StringId) -> anyhow::Result<ContactCalibration> {
        let finger = self.opts.rig.hand(guqin_core::protocol::Side::Left)?.working_finger.unwrap_or(Finger::Index);
        let (_, score) = self.score(&format!("{}-harmonic", string.number()), Finger::Index, string, true)?;
        let known = library.contact(finger, string).map(|c| (c.height, c.across));
        let (from, mut across) = known.or(self.last.map(|l| (l.height, l.across))).unwrap_or((0.0, 0.0));
        // The first string a hand calibrates is centred across even where it is felt: the
        // strings after it start from its offset, a registration error shared by all.
        let centre = known.is_none() && self.last.is_none();
        let (tag, opts) = (self.tag.clone(), self.opts);
        // Felt: over half the gate's contact threshold, three sigma over a rig sensor's noise
        // (0.8 units); a light touch under the threshold is still on the string.
        let felt_from = opts.rig.gating.contact_threshold / 2.0;
        let mut trials = 0;
        let (session, delays) = (&mut *self.session, &mut self.delays);
        let mut play = |height: f64, across: f64, hold: Option<f64>| -> anyhow::Result<Touched> {
            let mut rig = opts.rig.clone();
            let contact = ContactCalibration { finger, string, height, across, hold_s: hold };
            rig.primitives = Some(PrimitiveLibrary { contact: vec![contact], ..library.clone() });
            let schedule = session.prepare(&score, &rig)?;
            trials += 1;
            let name = format!("calibration/{tag}-{}-left-{trials}", string.number());
            let out = session.trial(
                &schedule,
                trials,
                &format!("{tag} string {} left hand trial {trials}", string.number()),
                &name,
            )?;
            delays.push(out.metrics.delay_ms.map(|d| d.map(|ms| ms * 1e-3)));
            let window = schedule.events[0].contact.context("a harmonic without a contact window")?;
            let octave =
                audio::spectrum::octave_over_fundamental(&schedule, &score.tuning, &out.audio, out.audio_start_s)[0];
            let named = out.heard.len() == 1 && out.heard[0].string == Some(string);
            Ok((resting(&out.tactile, window.on_s, window.off_s), octave, named))
        };
        let report = |height: f64, across: f64, (median, sd): (f64, f64)| {
            eprintln!(
                "{tag} string {} left hand: height {:+.1} mm, across {:+.1} mm: tactile {median:.1} +- {sd:.1}",
                string.number(),
                height * 1e3,
                across * 1e3
            );
        };
        // Across: a touch that feels nothing at the height that suits the last string is beside
        // this one, not above it (heights differ by a millimetre or two, a registration error
        // across by up to several).
        let first = play(from, across, None)?.0.unwrap_or((0.0, 0.0));
        report(from, across, first);
        let beside = first.0 < felt_from;
        let moved = beside || centre;
        if moved {
            let mut search = Across::new(!beside);
            while let Some(mm) = search.next() {
                let at = across + f64::from(mm) * 1e-3;
                let reading = play(from, at, None)?.0.unwrap_or((0.0, 0.0));
                report(from, at, reading);
                search.report(mm, reading.0 >= felt_from);
            }
            across += search.found().unwrap_or(0.0) * 1e-3;
        }
        // Height: step towards the middle of the resting band until the reading crosses it (or
        // the steps run out), then the height that read nearest the middle: a touch at the
        // band's edge damps the open fundamental too slowly for the harmonic to be heard as one
        // at its onset.
        let height_at = |steps: i32| from + f64::from(steps) * HEIGHT_STEP_M;
        let middle = (RESTING[0] + RESTING[1]) / 2.0;
        let towards = |median: f64| if median < middle { -1 } else { 1 };
        // The first touch is the height search's first step unless the touch moved across since.
        let mut tried: Vec<(i32, (f64, f64))> = if moved { Vec::new() } else { vec![(0, first)] };
        let mut steps = if moved { 0 } else { towards(first.0) };
        while tried.iter().all(|(k, _)| *k != steps) && steps.abs() <= HEIGHT_STEPS {
            let reading = play(height_at(steps), across, None)?.0.unwrap_or((0.0, 0.0));
            report(height_at(steps), across, reading);
            let median = reading.0;
            let crossed = tried.last().is_some_and(|(_, (m, _))| (m - middle).signum() != (median - middle).signum());
            tried.push((steps, reading));
            if crossed {
                break;
            }
            steps += towards(median);
        }
        let (steps, reading) =
            *tried.iter().min_by(|a, b| (a.1.0 - middle).abs().total_cmp(&(b.1.0 - middle).abs())).expect("one trial");
        let height = height_at(steps);
        // Hold: the shortest candidate that leaves the harmonic, searched from just below the
        // last string's (the same hand, most likely the same neighbourhood).
        let holds = &self.holds;
        let first = self.last.map_or(0, |l| l.hold.saturating_sub(1));
        let mut outcome: Vec<Option<f64>> = vec![None; holds.len()];
        let mut k = first;
        loop {
            let (_, octave, named) = play(height, across, Some(holds[k]))?;
            let heard = if named { "heard as its string" } else { "not heard as its string" };
            eprintln!(
                "{tag} string {} left hand: hold {:.0} ms: octave {octave:+.1} dB over the fundamental, {heard}",
                string.number(),
                holds[k] * 1e3
            );
            // The harmonic is left when its octave dominates and the monitoring names it.
            let left = octave > audio::spectrum::HARMONIC_DB && named;
            outcome[k] = left.then_some(octave);
            k = match (left, k) {
                (true, 0) => break,
                (true, _) if k <= first => k - 1,
                (true, _) => break,
                (false, _) if k < first => break,
                (false, _) if k + 1 < holds.len() => k + 1,
                (false, _) => break,
            };
        }
        let shortest = outcome.iter().position(Option::is_some);
        let found = shortest.map(|k| (holds[k], outcome[k].expect("left")));
        self.last = Some(Last { height, across, hold: shortest.unwrap_or(holds.len() - 1) });
        self.table2.push(ContactRow {
            finger,
            string,
            height_mm: height * 1e3,
            across_mm: across * 1e3,
            tactile_median: reading.0,
            tactile_sd: reading.1,
            hold_ms: found.map(|f| f.0 * 1e3),
            octave_db: found.map(|f| f.1),
            trials,
        });
        Ok(ContactCalibration { finger, string, height, across, hold_s: found.map(|f| f.0) })
    }
}

/// The strings `score` touches for a harmonic.
pub fn harmonic_strings(score: &Score) -> Vec<StringId> {
    let mut strings: Vec<StringId> = score
        .events
        .iter()
        .filter(|e| matches!(e.articulation, guqin_core::Articulation::Harmonic { .. }))
        .map(|e| e.string)
        .collect();
    strings.sort();
    strings.dedup();
    strings
}

/// The recording's envelope for the figure: peak magnitude (full scale 1) per 10 ms.
fn envelope(audio: &[i16]) -> Vec<f32> {
    audio.chunks(480).map(|c| c.iter().map(|x| f32::from(*x).abs()).fold(0.0, f32::max) / 32768.0).collect()
}

/// What a calibration covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    /// The (finger, string) pairs the score plays and the strings it touches for a harmonic.
    Score,
    /// Every finger of the right hand on every string, every string's contact for the left.
    Everything,
}

/// The score `guqin calibrate --all` calibrates in without one: every string in zheng diao.
pub fn every_string_score() -> anyhow::Result<Score> {
    let events: String =
        StringId::all().map(|s| format!("\n[[event]]\nstring = {}\nioi = 1.5\n", s.number())).collect();
    let text = format!("title = \"every string\"\ntuning = \"zheng-diao\"\n[defaults]\nfinger = \"index\"\n{events}");
    Ok(parse_score(&text, "every-string.toml")?)
}

/// Calibrates every (finger, string) `opts.score` plucks (every one the right hand has, with
/// `Scope::Everything`), from the visual estimate or from the
/// offsets of the `start` library (a recalibration), then the left hand on every string it
/// touches for a harmonic; writes `primitives.toml`, `calibration.json`, `calibration.svg` and
/// (with harmonics) `table2.md` and `table2.json` to `opts.out` and returns the library.
pub fn calibrate(
    opts: &PerformOptions,
    start: Option<&PrimitiveLibrary>,
    budget: Budget,
    scope: Scope,
    cancel: Arc<AtomicBool>,
) -> anyhow::Result<PrimitiveLibrary> {
    let mut session = Session::open(opts, cancel)?;
    let library = calibrate_on(&mut session, opts, start, budget, scope)?;
    session.finish()?;
    Ok(library)
}

/// `calibrate` with its trials played on `stage`.
pub fn calibrate_on(
    stage: &mut dyn Stage,
    opts: &PerformOptions,
    start: Option<&PrimitiveLibrary>,
    budget: Budget,
    scope: Scope,
) -> anyhow::Result<PrimitiveLibrary> {
    let (mut pairs, touched): (Vec<(Finger, StringId)>, Vec<StringId>) = match scope {
        Scope::Score => {
            let plan = stage.prepare(&opts.score, &opts.rig)?;
            (plan.events.iter().map(|e| (e.finger, e.string)).collect(), harmonic_strings(&opts.score))
        }
        Scope::Everything => {
            let fingers = opts.rig.hand(guqin_core::protocol::Side::Right)?.fingers.keys().copied().collect::<Vec<_>>();
            let pairs = fingers.iter().flat_map(|f| StringId::all().map(move |s| (*f, s))).collect();
            (pairs, StringId::all().collect())
        }
    };
    pairs.sort();
    pairs.dedup();
    let mut library = PrimitiveLibrary {
        rig: opts.rig.name.clone(),
        date: run::calibration::now_rfc3339(),
        seed: Some(opts.seed),
        ..start.cloned().unwrap_or_default()
    };
    let mut cal = Calibrator::new(stage, opts, budget, "calibration")?;
    for (finger, string) in pairs {
        match cal.pluck(&library, finger, string) {
            Ok(p) => library.set_pluck(p),
            // Not every finger reaches every string: with --all, what cannot be planned is left.
            Err(e) if scope == Scope::Everything && e.downcast_ref::<PlanRefused>().is_some() => {
                eprintln!("string {} {}: not calibrated: {e}", string.number(), finger.name());
            }
            Err(e) => return Err(e),
        }
    }
    for string in touched {
        let c = cal.contact(&library, string)?;
        library.set_contact(c);
    }
    if let Some(measured) = MeasuredDelay::median_of(&cal.delays) {
        let ms = |d: Option<f64>| d.map_or("not measured".to_owned(), |d| format!("{:.1} ms", d * 1e3));
        eprintln!(
            "command-to-motion delay over {} trials: left {}, right {} (the rig file assumes {:.1} ms); the schedule compensates the measured delay",
            cal.delays.len(),
            ms(measured.left_s),
            ms(measured.right_s),
            opts.rig.timing.actuator_latency_s * 1e3
        );
        library.delay = Some(measured);
    }
    let (log, table2) = (std::mem::take(&mut cal.log), std::mem::take(&mut cal.table2));
    if !table2.is_empty() {
        std::fs::write(opts.out.join("table2.md"), table2_markdown(&table2))?;
        std::fs::write(opts.out.join("table2.json"), serde_json::to_vec_pretty(&table2)?)?;
    }
    std::fs::write(opts.out.join("primitives.toml"), library.to_toml())?;
    std::fs::write(opts.out.join("calibration.json"), serde_json::to_vec_pretty(&log)?)?;
    std::fs::write(opts.out.join("calibration.svg"), run::figures::calibration(&log))?;
    Ok(library)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibrate_all_without_a_score_plays_every_string_in_zheng_diao() {
        let score = every_string_score().unwrap();
        assert_eq!(score.events.iter().map(|e| e.string.number()).collect::<Vec<_>>(), [1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(score.tuning, guqin_core::Tuning::zheng_diao());
    }

    #[test]
    fn a_single_pluck_score_parses_and_keeps_the_tuning() {
        let score = guqin_core::score::load_score(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores/cang-hai-xiao-open.toml"),
        )
        .unwrap();
        let text = single_event(&score, Finger::Middle, StringId::new(5).unwrap(), false);
        let one = parse_score(&text, "one.toml").unwrap();
        assert_eq!(one.events.len(), 1);
        assert_eq!((one.events[0].string.number(), one.events[0].finger), (5, Finger::Middle));
        for s in StringId::all() {
            assert!((one.tuning.open(s) - score.tuning.open(s)).abs() < 1e-3);
        }
        let h = parse_score(&single_event(&score, Finger::Index, StringId::new(2).unwrap(), true), "h.toml").unwrap();
        assert!(matches!(h.events[0].articulation, guqin_core::Articulation::Harmonic { .. }));
    }
}
