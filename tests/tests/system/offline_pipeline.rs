//! The pipeline without transport (`simulate`): plan a score, play it in simulated time through
//! the executors' roles on the twin, listen to what the twin sounds, and score it, against the
//! twin's truth.

use std::path::Path;

use audio::eval::{Heard, ONSET_WINDOW_S, TrialMetrics, evaluate_schedule, onset_f_measure};
use guqin_core::clock::Span;
use guqin_core::instrument::cents;
use guqin_core::protocol::{AcousticKind, CompileRequest, ExcitationKind, Schedule};
use guqin_core::rig::Rig;
use guqin_core::score::{Score, load_score, parse_score};
use sim::world::WorldConfig;
use simulate::Simulation;

/// One trial in the twin, scored from what the analysis heard and from the twin's truth.
struct Played {
    heard: TrialMetrics,
    truth: TrialMetrics,
    /// Each onset-matched detection's onset against the twin's pluck, ms.
    onset_errors_ms: Vec<f64>,
    onsets: audio::eval::OnsetScore,
    /// Onset-matched detections (50 ms) with the right string label, and all of them.
    labels_right: usize,
    /// |f0 - the sounding f0 the twin reports| of each onset-matched detection, cents.
    pitch_errors: Vec<f64>,
    schedule: Schedule,
}

fn play(score_file: &str, seed: u64) -> Played {
    play_in(score_file, seed, None)
}

fn play_in(score_file: &str, seed: u64, room: Option<(f64, f64)>) -> Played {
    let score = load_score(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores").join(score_file)).unwrap();
    play_score(score_file, score, seed, room)
}

fn play_score(score_file: &str, score: Score, seed: u64, room: Option<(f64, f64)>) -> Played {
    let rig = Rig::default_rig().unwrap();
    // The instrument stands where the rig says and each arm's base where it is registered;
    // strings (their heights too), tuning and servos are perturbed from the seed, and the plan is
    // made for what vision sees, as in a live run (the nominal geometry would leave the left
    // hand's contact outside the gate's force band where a string stands higher or lower).
    let cfg = WorldConfig { seed, pose_mm: 0.0, pose_deg: 0.0, registration_mm: 0.0, room, ..WorldConfig::default() };
    let mut sim = Simulation::new(&rig, &cfg).unwrap();
    let geometry = sim.locate().unwrap().geometry;
    let schedule = planner::compile(&CompileRequest { score: score.clone(), rig: rig.clone(), geometry }).unwrap();
    // The seed also moves the onsets against the analysis hop grid, as real-time jitter does in
    // a live run.
    sim.idle(Span::from_millis(seed as i64 % 10));
    let trial = sim.trial(&schedule, 1).unwrap();
    let epoch = trial.captured.epoch;
    let heard: Vec<Heard> = trial
        .captured
        .heard_in_run()
        .map(|(a, _)| Heard {
            t: epoch.since(a.t_on_ns),
            string: a.string,
            f0: a.f0_hz,
            slide: a.kind == AcousticKind::Slide,
        })
        .collect();
    // The truth: every pluck the twin's strings felt, with the pitch they sounded.
    let truth: Vec<Heard> = trial
        .truth
        .iter()
        .filter(|e| e.kind == ExcitationKind::Pluck)
        .map(|p| Heard { t: epoch.since(p.t_ns), string: Some(p.string), f0: p.f0_hz, slide: false })
        .collect();

    let onsets = onset_f_measure(
        &truth.iter().map(|h| h.t).collect::<Vec<_>>(),
        &heard.iter().map(|h| h.t).collect::<Vec<_>>(),
        ONSET_WINDOW_S,
    );
    let labels_right = onsets.matched.iter().filter(|(i, j)| heard[*j].string == truth[*i].string).count();
    let pitch_errors: Vec<f64> = onsets.matched.iter().map(|(i, j)| cents(heard[*j].f0, truth[*i].f0).abs()).collect();
    let onset_errors_ms = onsets.matched.iter().map(|(i, j)| (heard[*j].t - truth[*i].t) * 1e3).collect();
    let p = Played {
        heard: trial.metrics,
        truth: evaluate_schedule(1, &schedule, &truth),
        onset_errors_ms,
        onsets,
        labels_right,
        pitch_errors,
        schedule,
    };

    let m = &p.heard;
    eprintln!(
        "{score_file} seed {seed}: C {} M {} W {} E {} rmse {:.2?} ms pitch MAE {:.2?} c | onset F1 {:.3} labels {}/{} median pitch error {:.2} c",
        m.correct,
        m.unmatched,
        m.wrong,
        m.extra,
        m.rmse_t_ms,
        m.pitch_mae_cents,
        p.onsets.f_measure,
        p.labels_right,
        p.onsets.matched.len(),
        median(&p.pitch_errors)
    );
    for e in &m.per_event {
        if e.outcome != audio::eval::Outcome::Correct {
            eprintln!("  event {} string {}: {:?}", e.index, e.string, e.outcome);
        }
    }
    p
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Issue #5's bar over ten seeds: onset F1 >= 0.98 (50 ms), string labels >= 99 %, median pitch
/// error <= 3 cents against the twin's truth, and the Table-I row the analysis gives equal to
/// the one the truth gives.
fn ten_seeds_meet_the_bar(score_file: &str) {
    let (mut right, mut matched, mut errors) = (0, 0, Vec::new());
    for seed in 1..=10 {
        let p = play(score_file, seed);
        assert!(p.onsets.f_measure >= 0.98, "seed {seed}: onset F1 {}", p.onsets.f_measure);
        let (h, t) = (&p.heard, &p.truth);
        assert_eq!(
            (h.correct, h.unmatched, h.wrong, h.extra, h.full_phrase_success),
            (t.correct, t.unmatched, t.wrong, t.extra, t.full_phrase_success),
            "seed {seed}"
        );
        assert_eq!(h.s_evt, t.s_evt);
        assert_eq!((h.correct, h.extra), (25, 0), "seed {seed}: the twin played every event");
        // Timing and pitch as heard differ from the truth only by the analysis' own error.
        let close = |a: Option<f64>, b: Option<f64>, tol: f64| a.zip(b).is_some_and(|(a, b)| (a - b).abs() <= tol);
        assert!(
            close(h.rmse_t_ms, t.rmse_t_ms, 1.0) && close(h.mae_ioi_ms, t.mae_ioi_ms, 1.0),
            "seed {seed}: timing {:?} {:?} vs truth {:?} {:?}",
            h.rmse_t_ms,
            h.mae_ioi_ms,
            t.rmse_t_ms,
            t.mae_ioi_ms
        );
        assert!(
            close(h.pitch_mae_cents, t.pitch_mae_cents, 1.5),
            "seed {seed}: pitch MAE {:?} vs truth {:?}",
            h.pitch_mae_cents,
            t.pitch_mae_cents
        );
        right += p.labels_right;
        matched += p.onsets.matched.len();
        errors.extend(p.pitch_errors);
    }
    let accuracy = right as f64 / matched as f64;
    let med = median(&errors);
    eprintln!(
        "{score_file}, 10 seeds: string labels {right}/{matched} ({:.2} %), median pitch error {med:.2} cents, max {:.2}",
        100.0 * accuracy,
        errors.iter().copied().fold(0.0, f64::max)
    );
    assert!(accuracy >= 0.99, "string label accuracy {accuracy}");
    assert!(med <= 3.0, "median pitch error {med} cents");
}

#[test]
fn open_phrase_over_ten_seeds() {
    ten_seeds_meet_the_bar("cang-hai-xiao-open.toml");
}

#[test]
fn harmonic_phrase_over_ten_seeds() {
    ten_seeds_meet_the_bar("cang-hai-xiao-h7.toml");
}

#[test]
fn open_phrase_in_a_reverberant_room() {
    let p = play_in("cang-hai-xiao-open.toml", 1, Some((0.8, 0.3)));
    assert_eq!((p.heard.correct, p.heard.extra), (25, 0));
    assert!(p.onsets.f_measure >= 0.98, "onset F1 {}", p.onsets.f_measure);
}

#[test]
fn consecutive_stopped_notes_on_one_string_each_sound_their_note_on_every_string() {
    // The left hand lifts from one stopped note and presses the next while the string still
    // rings: the press is no pluck, and every note is heard once, at its pitch, at its pluck.
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores/examples/stopped-run.toml"))
            .unwrap();
    for string in 1u8..=7 {
        let score =
            parse_score(&text.replace("string = 7", &format!("string = {string}")), "stopped-run.toml").unwrap();
        let n = score.events.len();
        let p = play_score(&format!("stopped run on string {string}"), score, u64::from(string), None);
        let (h, t) = (&p.heard, &p.truth);
        assert_eq!((t.correct, t.extra), (n, 0), "string {string}: the twin sounded every note once: {t:?}");
        assert_eq!((h.correct, h.unmatched, h.wrong, h.extra), (n, 0, 0, 0), "string {string}: {h:?}");
        assert_eq!(p.onsets.matched.len(), n, "string {string}: every pluck's onset heard");
        let worst_pitch = p.pitch_errors.iter().copied().fold(0.0, f64::max);
        assert!(worst_pitch <= 5.0, "string {string}: a note {worst_pitch:.2} cents from what the twin sounded");
        let worst_onset = p.onset_errors_ms.iter().map(|e| e.abs()).fold(0.0, f64::max);
        assert!(worst_onset <= 10.0, "string {string}: an onset {worst_onset:.1} ms from its pluck");
    }
}

#[test]
fn harmonics_at_hui_1_to_5_and_stopped_notes_at_hui_2_to_5_plan_clear_of_the_right_arm_and_sound_on_every_string() {
    // Near the yueshan the left arm works beside the right hand: every note plans without
    // collision, with its clearance reported, and sounds at its pitch.
    for string in 1u8..=7 {
        let mut toml = String::from("[defaults]\nfinger = \"index\"\n");
        for hui in 1..=5 {
            toml += &format!("[[event]]\nstring = {string}\nmode = \"harmonic\"\nhui = {hui}\nioi = 1.0\n");
        }
        for hui in 2..=5 {
            toml += &format!("[[event]]\nstring = {string}\nmode = \"stopped\"\nhui = {hui}\nioi = 1.0\n");
        }
        let score = parse_score(&toml, "near-the-yueshan.toml").unwrap();
        let n = score.events.len();
        let p = play_score(&format!("hui 1-5 on string {string}"), score, u64::from(string), None);
        let clearance: Vec<f64> =
            p.schedule.events.iter().map(|e| e.clearance_m.expect("every event's clearance")).collect();
        eprintln!(
            "string {string}: clearance per event (mm) {:.1?}",
            clearance.iter().map(|c| c * 1e3).collect::<Vec<_>>()
        );
        assert!(clearance.iter().all(|c| *c > 0.0), "string {string}");
        let (h, t) = (&p.heard, &p.truth);
        assert_eq!((t.correct, t.extra), (n, 0), "string {string}: the twin sounded every note once: {t:?}");
        assert_eq!((h.correct, h.unmatched, h.wrong, h.extra), (n, 0, 0, 0), "string {string}: {h:?}");
    }
}

#[test]
fn stopped_notes_past_hui_13_towards_the_longyin_plan_and_sound_on_every_string() {
    // Between hui 13 and the longyin lie the semitone and the quarter tones above each open
    // string (13.55 is the semitone), which real pieces use often. Every note plans, sounds and
    // is heard at its pitch, and only it: the open string above, tuned near the stopped pitch,
    // is not heard on the stopped note's own partials.
    for string in 1u8..=7 {
        let mut toml = String::from("[defaults]\nfinger = \"index\"\nmode = \"stopped\"\n");
        for hui in [13.2, 13.55, 13.8, 13.35] {
            toml += &format!("[[event]]\nstring = {string}\nhui = {hui}\nioi = 1.0\n");
        }
        let score = parse_score(&toml, "past-hui-13.toml").unwrap();
        let n = score.events.len();
        let p = play_score(&format!("past hui 13 on string {string}"), score, u64::from(string), None);
        let (h, t) = (&p.heard, &p.truth);
        assert_eq!((t.correct, t.extra), (n, 0), "string {string}: the twin sounded every note once: {t:?}");
        assert_eq!((h.correct, h.unmatched, h.wrong, h.extra), (n, 0, 0, 0), "string {string}: {h:?}");
        let worst_pitch = p.pitch_errors.iter().copied().fold(0.0, f64::max);
        assert!(worst_pitch <= 5.0, "string {string}: a note {worst_pitch:.2} cents from what the twin sounded");
    }
}

#[test]
fn pitch_alike_strings_are_heard_as_the_score_plays_them_in_the_twin() {
    // String 4 stopped at hui 10 sounds 130.67 Hz, string 6 open 130.81 Hz: one pitch to the
    // ear, told apart by which the score plays when.
    let mut toml = String::from("[defaults]\nfinger = \"index\"\n");
    for k in 0..6 {
        toml += if k % 2 == 0 {
            "[[event]]\nstring = 6\nioi = 1.0\n"
        } else {
            "[[event]]\nstring = 4\nmode = \"stopped\"\nhui = 10\nioi = 1.0\n"
        };
    }
    let score = parse_score(&toml, "alike.toml").unwrap();
    for seed in [1, 2, 3] {
        let p = play_score("pitch-alike strings 4 and 6", score.clone(), seed, None);
        let (h, t) = (&p.heard, &p.truth);
        assert_eq!((t.correct, t.extra), (6, 0), "seed {seed}: the twin sounded every note once: {t:?}");
        assert_eq!((h.correct, h.unmatched, h.wrong, h.extra), (6, 0, 0, 0), "seed {seed}: {h:?}");
        // Heard at its pluck, not at the press of string 4 while string 6 rings at its pitch.
        assert_eq!(p.onsets.matched.len(), 6, "seed {seed}: every pluck's onset heard");
        let worst_onset = p.onset_errors_ms.iter().map(|e| e.abs()).fold(0.0, f64::max);
        assert!(worst_onset <= 10.0, "seed {seed}: an onset {worst_onset:.1} ms from its pluck");
    }
}

#[test]
fn chords_are_heard_and_scored_string_by_string() {
    // An octave (strings 1 and 6), a fifth (1 and 5), strings 6 and 4, 3 and 4, an open string
    // over a stopped one and over a harmonic.
    // At kappa 1.2: the two-finger strokes need up to 1.075 within the Elfin's true limits.
    let toml = "kappa = 1.2\n[defaults]\nfinger = \"middle\"\n\
                [[event]]\nstring = 1\nioi = 2.0\nwith = { string = 6, mode = \"open\" }\n\
                [[event]]\nstring = 1\nioi = 2.0\nwith = { string = 5, mode = \"open\" }\n\
                [[event]]\nstring = 6\nioi = 2.0\nwith = { string = 4, mode = \"open\" }\n\
                [[event]]\nstring = 3\nioi = 2.0\nwith = { string = 4, mode = \"open\" }\n\
                [[event]]\nstring = 7\nioi = 2.0\nwith = { string = 5, mode = \"stopped\", hui = 9 }\n\
                [[event]]\nstring = 3\nioi = 2.0\nwith = { string = 4, mode = \"harmonic\", hui = 7 }\n";
    let mut octave_heard = 0;
    for seed in 1..=3 {
        let p = play_score("chords.toml", parse_score(toml, "chords.toml").unwrap(), seed, None);
        let (h, t) = (&p.heard, &p.truth);
        assert_eq!((t.events, t.correct, t.extra), (12, 12, 0), "seed {seed}: the twin sounds every string");
        // Each chord's two outcomes under its event's index, one per string.
        let strings: Vec<(usize, u8)> = h.per_event.iter().map(|e| (e.index, e.string.number())).collect();
        assert_eq!(strings[..4], [(1, 1), (1, 6), (2, 1), (2, 5)], "seed {seed}");
        // Every string of every chord heard, but for the upper string of the octave, which
        // shares every partial with the lower one (see the analysis' CHORD_UPPER_SHARE_MAX).
        let octave_upper = h.per_event[1].outcome == audio::eval::Outcome::Correct;
        octave_heard += usize::from(octave_upper);
        assert_eq!((h.wrong, h.extra), (0, 0), "seed {seed}");
        assert_eq!(h.correct, 11 + usize::from(octave_upper), "seed {seed}");
    }
    eprintln!("the octave's upper string heard in {octave_heard} of 3 seeds");
}
