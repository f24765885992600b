//! The pipeline without transport: plan a benchmark score, drive the twin's controllers with the
//! schedule's commands in simulated time, listen to what the twin sounds, and score it.

use std::path::Path;

use audio::analysis::{Analyzer, candidates};
use audio::eval::{Heard, Reference, evaluate};
use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::{CompileRequest, Side};
use guqin_core::rig::Rig;
use guqin_core::score::load_score;
use sim::world::{World, WorldConfig};

fn play(score_file: &str, seed: u64) -> audio::eval::TrialMetrics {
    play_in(score_file, seed, None)
}

fn play_in(score_file: &str, seed: u64, room: Option<(f64, f64)>) -> audio::eval::TrialMetrics {
    let score = load_score(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores").join(score_file)).unwrap();
    let rig = Rig::default_rig().unwrap();
    let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
    let schedule = planner::compile(&CompileRequest { score: score.clone(), rig: rig.clone(), geometry }).unwrap();
    // The instrument stands where the rig says (vision does not measure its pose yet); strings,
    // tuning and servos are perturbed from the seed.
    let cfg = WorldConfig { seed, pose_mm: 0.0, pose_deg: 0.0, room, ..WorldConfig::default() };
    let mut world = World::new(&rig, &cfg).unwrap();
    // Twin time 0 is T0 - lead; the seed also moves the onsets against the analysis hop grid,
    // as real-time jitter does in a live run.
    let lead = 2.0 + 0.00137 * seed as f64;
    let mut audio = Vec::new();
    let mut next_cmd = [f64::NEG_INFINITY; 2];
    let end = schedule.duration_s + lead + 1.0;

    while world.time() < end {
        let t = world.time() - lead;
        for (k, side) in [Side::Left, Side::Right].into_iter().enumerate() {
            let traj = schedule.trajectory(side);
            if t >= next_cmd[k] {
                let q = traj.sample(t).unwrap();
                let finger = traj.phase_at(t + traj.latency_s).and_then(|p| p.finger);
                world.command(side, world.time(), q, finger);
                next_cmd[k] = t + 1.0 / traj.rate_hz;
            }
        }
        audio.extend(world.step().samples.iter().map(|x| *x as f32));
    }
    let played = schedule.events.iter().map(|e| (e.string, e.articulation));
    let detections = Analyzer::analyse(candidates(&schedule.tuning, played), &audio);
    let refs: Vec<Reference> = schedule.events.iter().map(|e| Reference { t: e.t_k, string: e.string, f0: e.expected_f0 }).collect();
    let heard: Vec<Heard> = detections.iter().map(|d| Heard { t: d.onset_s() - lead, string: d.string, f0: d.f0 }).collect();
    let m = evaluate(1, &refs, &heard);
    // Pitch against what the twin's strings really sound (its drifted tuning), not the score.
    let truth = guqin_core::Tuning(world.tuning_hz());
    let mut errors: Vec<f64> = schedule
        .events
        .iter()
        .zip(&heard)
        .map(|(e, h)| guqin_core::instrument::cents(h.f0, truth.pitch(e.string, e.articulation)).abs())
        .collect();
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    eprintln!("  pitch error against the true strings: median {median:.2} cents, max {:.2}", errors[errors.len() - 1]);
    assert!(median <= 3.0, "median pitch error {median} cents");

    eprintln!("{score_file} seed {seed}: C {} M {} W {} E {} rmse {:?} ms pitch {:?} cents", m.correct, m.unmatched, m.wrong, m.extra, m.rmse_t_ms, m.pitch_mae_cents);
    for e in &m.per_event {
        if e.outcome != audio::eval::Outcome::Correct {
            eprintln!("  event {} string {}: {:?}", e.index, e.string, e.outcome);
        }
    }
    m
}

#[test]
fn open_phrase_plays_correctly_in_the_twin() {
    for seed in 1..=8 {
        let m = play("cang-hai-xiao-open.toml", seed);
        assert_eq!((m.correct, m.extra), (25, 0), "seed {seed}");
    }
}

#[test]
fn harmonic_phrase_plays_correctly_in_the_twin() {
    for seed in 1..=8 {
        let m = play("cang-hai-xiao-h7.toml", seed);
        assert_eq!((m.correct, m.extra), (25, 0), "seed {seed}");
    }
}

#[test]
fn open_phrase_in_a_reverberant_room() {
    let m = play_in("cang-hai-xiao-open.toml", 1, Some((0.8, 0.3)));
    assert_eq!((m.correct, m.extra), (25, 0));
}
