//! A performance in simulated time goes through the executors' own gating: the left hand's
//! contact opens the right hand's gate before every harmonic pluck, a contact the left hand
//! cannot make keeps the pluck skipped, and the same seed plays the same performance.

use std::path::Path;

use guqin_core::protocol::{ArmEventKind, CompileRequest, Schedule, Side};
use guqin_core::rig::Rig;
use guqin_core::score::load_score;
use sim::realism::Realism;
use sim::world::WorldConfig;
use simulate::{SimulatedTrial, Simulation};

fn score(name: &str) -> guqin_core::score::Score {
    load_score(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores").join(name)).unwrap()
}

/// The score planned for what vision sees on the twin of `cfg`, played once.
fn play(name: &str, cfg: &WorldConfig) -> (Schedule, SimulatedTrial) {
    let rig = Rig::default_rig().unwrap();
    let mut sim = Simulation::new(&rig, cfg).unwrap();
    let geometry = sim.locate().unwrap().geometry;
    let schedule = planner::compile(&CompileRequest { score: score(name), rig, geometry }).unwrap();
    let trial = sim.trial(&schedule, 1).unwrap();
    (schedule, trial)
}

fn count(trial: &SimulatedTrial, side: Side, kind: fn(&ArmEventKind) -> bool) -> usize {
    trial.captured.arm_events.iter().filter(|e| e.side == side && kind(&e.kind)).count()
}

#[test]
fn every_harmonic_pluck_waits_for_the_left_hands_contact_and_the_phrase_plays_correctly() {
    // Arms registered exactly: the left hand's contact lands in the gate's force band.
    let cfg = WorldConfig { registration_mm: 0.0, ..WorldConfig::default() };
    let (schedule, trial) = play("cang-hai-xiao-h7.toml", &cfg);
    let harmonics = schedule.events.iter().filter(|e| e.harmonic()).count();
    assert!(harmonics >= 10, "{harmonics} harmonics");
    let m = &trial.metrics;
    assert_eq!((m.correct, m.unmatched, m.wrong, m.extra, m.gated_out), (25, 0, 0, 0, 0), "{m:?}");
    assert_eq!(count(&trial, Side::Right, |k| matches!(k, ArmEventKind::GateOpen { .. })), harmonics);
    assert_eq!(m.gate_latency_ms.as_ref().map(|l| l.count), Some(harmonics));
    // The left hand's contacts were felt by its tactile stream, and both arms played to the end.
    assert!(count(&trial, Side::Left, |k| matches!(k, ArmEventKind::Contact { .. })) >= harmonics);
    assert!(trial.tactile.iter().any(|s| s.contact));
    for side in [Side::Left, Side::Right] {
        assert_eq!(count(&trial, side, |k| matches!(k, ArmEventKind::Finished)), 1, "{side:?}");
    }
    assert!(!trial.audio.is_empty() && trial.wav_start >= trial.captured.from);
}

#[test]
fn a_contact_the_left_hand_cannot_make_leaves_every_harmonic_pluck_skipped() {
    // The twin's default registration error (2 mm) with the rig's nominal primitives: the left
    // hand touches outside the force band, so no gate opens, and no harmonic sounds.
    let (schedule, trial) = play("cang-hai-xiao-h7.toml", &WorldConfig::default());
    let harmonics = schedule.events.iter().filter(|e| e.harmonic()).count();
    let m = &trial.metrics;
    assert_eq!(m.gated_out, harmonics, "{m:?}");
    assert_eq!(count(&trial, Side::Right, |k| matches!(k, ArmEventKind::GateOpen { .. })), 0);
    assert!(m.gated_out_reasons.contains_key("no reply from the gate by the stroke"), "{:?}", m.gated_out_reasons);
    assert_eq!(m.correct, 0, "{m:?}");
}

/// The signed onset errors of a trial's matched events, ms.
fn onset_errors(trial: &SimulatedTrial) -> Vec<f64> {
    trial.metrics.per_event.iter().filter_map(|e| e.onset_error_ms).collect()
}

#[test]
fn on_the_lab_twin_onsets_spread_from_stroke_to_stroke_as_on_a_rig_and_the_seed_still_decides_them() {
    let ideal = WorldConfig { seed: 3, registration_mm: 0.0, ..WorldConfig::default() };
    let lab = WorldConfig { realism: Realism::Lab, ..ideal.clone() };
    let (_, i) = play("cang-hai-xiao-open.toml", &ideal);
    let (_, a) = play("cang-hai-xiao-open.toml", &lab);
    let (_, b) = play("cang-hai-xiao-open.toml", &lab);
    assert_eq!((a.metrics.clone(), a.audio.clone()), (b.metrics, b.audio), "one seed, one performance");
    let sd = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let (ei, ea) = (onset_errors(&i), onset_errors(&a));
    let (_, p50, p95) = a.metrics.onset_error_spread().unwrap();
    eprintln!("onset error sd: ideal {:.2} ms, lab {:.2} ms; lab |e| p50 {p50:.1} / p95 {p95:.1} ms", sd(&ei), sd(&ea));
    assert_eq!((ea.len(), a.metrics.correct), (25, 25), "{:?}", a.metrics);
    // Not one offset for every note: the release and the controller step move each onset.
    assert!(sd(&ea) >= 1.0 && sd(&ea) > 3.0 * sd(&ei), "lab {:?}, ideal {:?}", ea, ei);
    assert!(p95 > p50 && p50 > 0.0, "p50 {p50} p95 {p95}");
}

#[test]
fn the_same_seed_plays_the_same_performance() {
    let cfg = WorldConfig { seed: 3, registration_mm: 0.0, ..WorldConfig::default() };
    let (_, a) = play("cang-hai-xiao-open.toml", &cfg);
    let (_, b) = play("cang-hai-xiao-open.toml", &cfg);
    assert_eq!(a.metrics, b.metrics);
    assert_eq!(a.captured, b.captured);
    assert_eq!(a.audio, b.audio);
}

#[test]
fn every_note_of_the_left_hands_phrase_is_heard_correct_its_approaches_once_settled() {
    // Two slides up and two down, chuo, zhu, yin, nao: the plucks are heard at their strings and
    // pitches (a chuo or zhu after its approach), each note a slide reaches as an event of its
    // own, and no slide or sway is taken for a pluck.
    for seed in 1..=3 {
        let cfg = WorldConfig { seed, registration_mm: 0.0, ..WorldConfig::default() };
        let rig = Rig::default_rig().unwrap();
        let mut sim = Simulation::new(&rig, &cfg).unwrap();
        let geometry = sim.locate().unwrap().geometry;
        let req = planner::feasible(&CompileRequest { score: score("left-hand.toml"), rig, geometry }).unwrap();
        let schedule = planner::compile(&req).unwrap();
        assert!(schedule.events.iter().filter(|e| e.ornaments.approach.is_some()).count() >= 3);
        let m = sim.trial(&schedule, 1).unwrap().metrics;
        let slides: usize = schedule.events.iter().map(|e| e.ornaments.slides.len()).sum();
        assert_eq!((schedule.events.len(), slides), (16, 4));
        assert_eq!(
            (m.events, m.correct, m.unmatched, m.wrong, m.extra),
            (20, 20, 0, 0, 0),
            "seed {seed}: {:?}",
            m.per_event
        );
        let slid = m.per_event.iter().filter(|o| o.slide.is_some());
        assert!(
            slid.clone().all(|o| o.onset_error_ms.is_some_and(|ms| ms.abs() <= 30.0)),
            "seed {seed}: {:?}",
            m.per_event
        );
        eprintln!(
            "seed {seed}: slides heard {:?} ms from the score",
            slid.map(|o| o.onset_error_ms.map(|ms| ms.round())).collect::<Vec<_>>()
        );
        // The left hand's voice as heard: every ornamented note scored and heard over most of
        // it; its contour within its bound, every slide heard reaches its note on time, every
        // vibrato at the score's rate and the intended width (audio::voice's bounds).
        assert_eq!(m.voice.len(), 9, "seed {seed}");
        for v in &m.voice {
            eprintln!(
                "seed {seed} event {} {:?}: offset {:?} c, contour rms {:?} c over {:.0}% of it",
                v.index,
                v.techniques,
                v.offset_cents.map(|c| c.round()),
                v.contour_rms_cents.map(|c| (c * 10.0).round() / 10.0),
                v.heard_share * 100.0
            );
            let short = v.shortfalls();
            assert!(short.is_empty(), "seed {seed} event {}: {short:?}", v.index);
            assert!(v.contour_rms_cents.is_some() && v.heard_share >= 0.5, "seed {seed} event {}: {v:?}", v.index);
        }
        assert!(m.voice.iter().flat_map(|v| &v.slides).filter(|s| s.reached == Some(true)).count() >= 3, "seed {seed}");
    }
}
