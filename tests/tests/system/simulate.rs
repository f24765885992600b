//! `guqin simulate` and `guqin experiment repertoire` as an operator runs them: the run folder
//! `guqin perform` writes, from one process in simulated time, a collection played and
//! reported phrase by phrase, and bad input refused with a clear message.

use std::os::unix::fs::PermissionsExt;
use std::time::Duration;

use run::RunFolder;
use system_tests::{Swap, bin_dir, bins_with, render_headless, run, scores, tempdir};

fn guqin(args: &[&str]) -> (i32, String, String) {
    let (o, _) = run("guqin", args, Duration::from_secs(120));
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn simulate_writes_the_run_folder_perform_writes_and_says_how_fast_it_ran() {
    let out = tempdir("simulate-h7");
    let score = scores().join("cang-hai-xiao-h7.toml");
    let (code, stdout, stderr) = guqin(&[
        "simulate",
        score.to_str().unwrap(),
        "--realism",
        "ideal",
        "--registration-mm",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    assert!(stdout.contains("x real time)"), "{stdout}");
    let folder = RunFolder::new(&out);
    let metrics = folder.read_metrics().unwrap();
    let t = &metrics.trials[0];
    assert_eq!((t.correct, t.unmatched, t.wrong, t.extra, t.gated_out), (25, 0, 0, 0, 0), "{stdout}");
    assert!(metrics.vision.is_some_and(|v| v.string_rms_mm < 0.5), "vision against the twin's truth");
    for file in
        [folder.schedule_file(), folder.trial_wav(1), folder.trial_events(1), folder.geometry(), folder.report_html()]
    {
        assert!(file.is_file(), "{} missing", file.display());
    }
    assert!(folder.schedule().is_ok(), "the schedule played is kept");
    // The folder is a run folder like any other: its report is written again from it.
    let (code, stdout, stderr) = guqin(&["report", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
}

#[test]
fn simulate_refuses_a_malformed_score_and_a_file_that_is_not_a_schedule() {
    let dir = tempdir("simulate-bad");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[[event]]\nstring = 9\n").unwrap();
    let (code, _, stderr) = guqin(&["simulate", bad.to_str().unwrap(), "--out", dir.join("a").to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("bad.toml:2"), "{stderr}");
    let not_a_schedule = dir.join("schedule.json");
    std::fs::write(&not_a_schedule, "{\"id\": 1}").unwrap();
    let score = scores().join("cang-hai-xiao-open.toml");
    let args = ["simulate", score.to_str().unwrap(), "--schedule", not_a_schedule.to_str().unwrap()];
    let (code, _, stderr) = guqin(&args);
    assert_ne!(code, 0);
    assert!(stderr.contains("not a schedule"), "{stderr}");
}

#[test]
fn the_repertoire_experiment_plays_a_collection_and_says_why_a_phrase_did_not_play() {
    let dir = tempdir("repertoire");
    let inputs = dir.join("in");
    std::fs::create_dir_all(&inputs).unwrap();
    std::fs::copy(scores().join("cang-hai-xiao-h7.toml"), inputs.join("h7_1.toml")).unwrap();
    std::fs::copy(scores().join("musicxml/import-example.musicxml"), inputs.join("example.musicxml")).unwrap();
    std::fs::write(inputs.join("bad_2.toml"), "[[event]]\nstring = 9\n").unwrap();
    // Strings 1 and 7 together: no two fingers of the right hand span them.
    std::fs::write(
        inputs.join("wide.toml"),
        "[[event]]\nstring = 1\nioi = 1.0\nfinger = \"middle\"\nwith = { string = 7, mode = \"open\" }\n",
    )
    .unwrap();
    let out = dir.join("out");
    let args = ["experiment", "repertoire", inputs.to_str().unwrap(), "--jobs", "2", "--out", out.to_str().unwrap()];
    let (code, stdout, stderr) = guqin(&args);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    assert!(stderr.contains("phrase 4 of 4"), "a progress line per phrase: {stderr}");
    // The twin's arms stand off their registration and nothing is calibrated for it: every
    // string is calibrated first, in simulated time, and stored for the twin of the seed.
    assert!(stderr.contains("calibrating every string first"), "{stderr}");
    assert!(out.join("calibration/primitives.toml").is_file());
    let report: run::repertoire::Repertoire =
        serde_json::from_slice(&std::fs::read(out.join("repertoire.json")).unwrap()).unwrap();
    let by_file = |end: &str| report.phrases.iter().find(|p| p.file.ends_with(end)).unwrap();
    let h7 = by_file("h7_1.toml");
    assert_eq!(h7.piece, "h7", "a phrase file's piece is its stem before _N");
    let played = h7.played.as_ref().unwrap();
    assert_eq!((played.correct, played.events, played.gated_out), (25, 25, 0), "every harmonic's gate opened");
    assert!(out.join(&played.run).join("metrics.json").is_file(), "each phrase has its run folder");
    let example = by_file("example.musicxml");
    assert!(example.asks.chords >= 1 && example.played.is_some(), "{example:?}");
    assert!(out.join(&example.played.as_ref().unwrap().run).join("score.toml").is_file(), "the imported score kept");
    let (stage, reason) = by_file("bad_2.toml").refused.clone().unwrap();
    assert_eq!(stage, run::repertoire::Stage::Import);
    assert!(reason.contains("bad_2.toml:2"), "{reason}");
    let (stage, reason) = by_file("wide.toml").refused.clone().unwrap();
    assert_eq!(stage, run::repertoire::Stage::Plan);
    assert!(reason.contains("no two fingers of the right hand span it"), "{reason}");
    assert_eq!((report.overall.phrases, report.overall.played), (4, 2));
    assert!(report.techniques.iter().any(|t| t.technique == "chord"));
    assert!(stdout.contains("phrases (2 played)"), "{stdout}");
    for f in ["repertoire.md", "repertoire.html"] {
        assert!(out.join(f).is_file(), "{f}");
    }
}

#[test]
fn the_repertoire_experiment_live_gives_a_phrase_whose_node_failed_its_row_and_carries_on() {
    // Three short phrases live over Zenoh, one phrase at a time; the right arm's executor fails
    // as it starts for the second.
    let dir = tempdir("repertoire-live");
    let inputs = dir.join("in");
    std::fs::create_dir_all(&inputs).unwrap();
    for (name, strings) in [("a_1", [5, 6, 7]), ("a_2", [4, 5, 6]), ("a_3", [3, 4, 5])] {
        let events: String =
            strings.iter().map(|s| format!("[[event]]\nstring = {s}\nioi = 0.8\nfinger = \"middle\"\n")).collect();
        std::fs::write(inputs.join(format!("{name}.toml")), events).unwrap();
    }
    let bins = bins_with("repertoire-live-bins", Swap::FailsOnStart("arm-right", 2));
    std::fs::remove_file(bins.join("sim-world")).unwrap();
    let twin = format!("#!/bin/sh\nexec '{}' --registration-mm 0 \"$@\"\n", bin_dir().join("sim-world").display());
    std::fs::write(bins.join("sim-world"), twin).unwrap();
    std::fs::set_permissions(bins.join("sim-world"), std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = dir.join("out");
    let args = [
        "experiment",
        "repertoire",
        inputs.to_str().unwrap(),
        "--live",
        "--bin-dir",
        bins.to_str().unwrap(),
        "--nominal",
        "--out",
        out.to_str().unwrap(),
    ];
    let (o, _) = run("guqin", &args, Duration::from_secs(240));
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert_eq!(o.status.code(), Some(0), "{stdout}\n{stderr}");
    let report: run::repertoire::Repertoire =
        serde_json::from_slice(&std::fs::read(out.join("repertoire.json")).unwrap()).unwrap();
    let by_file = |end: &str| report.phrases.iter().find(|p| p.file.ends_with(end)).unwrap();
    for f in ["a_1.toml", "a_3.toml"] {
        let played = by_file(f).played.as_ref().unwrap_or_else(|| panic!("{f}: {:?}", by_file(f).refused));
        assert_eq!((played.correct, played.events), (3, 3), "{f}");
    }
    let (stage, reason) = by_file("a_2.toml").refused.clone().expect("the phrase whose node failed");
    assert_eq!(stage, run::repertoire::Stage::Run);
    assert!(reason.contains("arm-right") && reason.contains("the controller dropped out"), "{reason}");
    assert_eq!((report.overall.phrases, report.overall.played), (3, 2));
    let markdown = std::fs::read_to_string(out.join("repertoire.md")).unwrap();
    assert!(markdown.contains("the controller dropped out"), "the row says why: {markdown}");
}

#[test]
fn the_repertoire_experiment_exits_non_zero_only_when_nothing_played() {
    let dir = tempdir("repertoire-none");
    std::fs::write(dir.join("bad.toml"), "[[event]]\nstring = 9\n").unwrap();
    let out = dir.join("out");
    let args = ["experiment", "repertoire", dir.to_str().unwrap(), "--nominal", "--out", out.to_str().unwrap()];
    let (code, stdout, stderr) = guqin(&args);
    assert_eq!(code, 2, "{stdout}\n{stderr}");
    assert!(stderr.contains("no phrase played"), "{stderr}");
    assert!(out.join("repertoire.md").is_file(), "the report is written all the same");
}

#[test]
fn the_repertoire_experiment_plays_twenty_phrases_of_two_pieces_each_in_its_tuning() {
    use repertoire::synthetic::{Style, phrase_xml};
    use repertoire::{Key, TuningLine};
    let dir = tempdir("repertoire-20");
    let inputs = dir.join("in");
    std::fs::create_dir_all(&inputs).unwrap();
    // Two pieces of ten phrases each, written in the style of real pieces (harmonics, chords,
    // stopped notes, fast values) for their tunings, the tunings given by a table.
    let pieces = [("pingsha", "1=F 正调定弦"), ("guangling", "1=F 慢三弦定弦")];
    std::fs::write(dir.join("tunings.csv"), pieces.map(|(p, t)| format!("{p},{t}\n")).concat()).unwrap();
    let key = Key::parse("F").unwrap();
    for (k, (piece, line)) in pieces.iter().enumerate() {
        let tuning = TuningLine::parse(line).unwrap().tuning;
        for n in 1..=10u64 {
            let xml = phrase_xml(&Style::qin(8 + 2 * n as usize), &tuning, key, 10 * k as u64 + n);
            std::fs::write(inputs.join(format!("{piece}_{n}.musicxml")), xml).unwrap();
        }
    }
    let out = dir.join("out");
    let table = dir.join("tunings.csv");
    let args = [
        "experiment",
        "repertoire",
        inputs.to_str().unwrap(),
        "--tuning-table",
        table.to_str().unwrap(),
        "--registration-mm",
        "0",
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ];
    let (code, stdout, stderr) = guqin(&args);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let report: run::repertoire::Repertoire =
        serde_json::from_slice(&std::fs::read(out.join("repertoire.json")).unwrap()).unwrap();
    assert_eq!(report.phrases.len(), 20);
    assert!(report.phrases.iter().all(|p| p.played.is_some() || p.refused.is_some()), "every phrase has its row");
    let names: Vec<&str> = report.pieces.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["guangling", "pingsha"], "phrase files NAME_N make piece NAME");
    assert_eq!(report.pieces.iter().map(|t| t.phrases).sum::<usize>(), 20);
    let o = &report.overall;
    assert_eq!(
        (o.events, o.correct),
        (report.pieces.iter().map(|t| t.events).sum(), report.pieces.iter().map(|t| t.correct).sum())
    );
    eprintln!("{}", report.headline());
    assert!(o.played >= 18 && o.correct_percent() >= 95.0, "{}", report.headline());
    // Each piece on a twin tuned as its score says.
    assert!(report.pieces.iter().all(|t| t.correct_percent() >= 95.0), "{:?}", report.pieces);
    let guangling = report.phrases.iter().find_map(|p| p.played.as_ref().filter(|_| p.piece == "guangling")).unwrap();
    let imported = std::fs::read_to_string(out.join(&guangling.run).join("score.toml")).unwrap();
    assert!(imported.contains("慢三弦"), "a guangling phrase imported in its own tuning: {imported}");
    let md = std::fs::read_to_string(out.join("repertoire.md")).unwrap();
    assert!(report.phrases.iter().all(|p| md.contains(&format!("| {} |", p.file))), "every phrase in repertoire.md");
    // The HTML as a browser renders it: the headline, a bar per technique, every phrase's row.
    let dom = render_headless(&out.join("repertoire.html"));
    assert!(dom.contains(&report.headline()), "the headline");
    assert_eq!(dom.matches("<rect").count(), report.techniques.len(), "a bar per technique");
    assert!(report.phrases.iter().all(|p| dom.contains(&p.file)), "every phrase's row");
}

/// The test piece (`system_tests::piece`: 101 events, octave chords, harmonics at six hui,
/// stopped notes at fen positions, two runs of 0.125 s notes) at the kappa `--auto-kappa` finds,
/// on five twins seeded apart (the instrument's placement, the strings, the noise): at least 99%
/// of its notes correct and no extra detection on every one.
#[test]
fn the_test_piece_plays_at_least_99_percent_correct_with_no_extra_on_five_seeds() {
    let dir = tempdir("piece");
    let score = dir.join("piece.toml");
    std::fs::write(&score, system_tests::piece::test_piece()).unwrap();
    let (notes, chords, harmonics, stopped) = system_tests::piece::counts();
    assert!(notes >= 80 && chords >= 4 && harmonics >= 20 && stopped >= 20);
    for seed in 1..=5 {
        let out = dir.join(format!("seed-{seed}"));
        let seed = seed.to_string();
        let args = [
            "simulate",
            score.to_str().unwrap(),
            "--realism",
            "ideal",
            "--auto-kappa",
            "--seed",
            &seed,
            "--registration-mm",
            "0",
            "--out",
            out.to_str().unwrap(),
        ];
        let (code, stdout, stderr) = guqin(&args);
        assert_eq!(code, 0, "seed {seed}: {stdout}\n{stderr}");
        eprintln!("seed {seed}:\n{stdout}");
        let t = &system_tests::metrics(&out).trials[0];
        assert_eq!(t.events, notes, "a chord's strings count as notes");
        let wrong: Vec<_> = t.per_event.iter().filter(|e| e.outcome != audio::eval::Outcome::Correct).collect();
        assert!(
            100 * t.correct >= 99 * notes && t.extra == 0,
            "seed {seed}: {} of {notes} correct, not: {wrong:?}, extra at {:?} s",
            t.correct,
            t.extra_at_s
        );
    }
}

/// The feedback loops against the lab twin, on five seeds this test chose and the realism work
/// never looked at: uncalibrated the harmonic phrase falls clearly short; after `guqin calibrate
/// --simulate` of the same twin (once per seed, with the harmonic phrase: the open phrase plays
/// the same strings with the same finger) both benchmark phrases reach at least 96.8 % correct
/// (the paper's best) with onset RMSE under 20 ms and no safety stop, in simulated time.
#[test]
fn on_the_lab_twin_calibration_brings_both_phrases_to_the_papers_best_on_five_seeds() {
    let dir = tempdir("lab-loops");
    let (mut before, mut after, mut events, mut h7) = (0, 0, 0, [0, 0]);
    for seed in 31..=35 {
        let state = dir.join(format!("state-{seed}"));
        let seed = seed.to_string();
        let play = |phrase: &str, tag: &str| {
            let score = scores().join(format!("{phrase}.toml"));
            let out = dir.join(format!("{phrase}-{seed}-{tag}"));
            let args = ["simulate", score.to_str().unwrap(), "--realism", "lab", "--seed", &seed];
            let args = [&args[..], &["--out", out.to_str().unwrap()]].concat();
            let o = system_tests::spawn("guqin", &args, &[(system_tests::STATE_DIR_VAR, &state)])
                .output(Duration::from_secs(120));
            assert!(o.status.success(), "{phrase} seed {seed}: {}", String::from_utf8_lossy(&o.stderr));
            system_tests::metrics(&out).trials[0].clone()
        };
        let phrases = ["cang-hai-xiao-h7", "cang-hai-xiao-open"];
        let uncalibrated = phrases.map(|p| play(p, "before"));
        let score = scores().join("cang-hai-xiao-h7.toml");
        let out = dir.join(format!("cal-{seed}"));
        let args = ["calibrate", score.to_str().unwrap(), "--simulate", "--realism", "lab", "--seed", &seed];
        let args = [&args[..], &["--out", out.to_str().unwrap()]].concat();
        let o = system_tests::spawn("guqin", &args, &[(system_tests::STATE_DIR_VAR, &state)])
            .output(Duration::from_secs(300));
        assert!(o.status.success(), "calibrate seed {seed}: {}", String::from_utf8_lossy(&o.stderr));
        for (phrase, uncalibrated) in phrases.iter().zip(&uncalibrated) {
            let calibrated = play(phrase, "after");
            if *phrase == phrases[0] {
                h7 = [h7[0] + uncalibrated.correct, h7[1] + calibrated.correct];
            }
            let rmse = calibrated.rmse_t_ms.unwrap_or(f64::INFINITY);
            eprintln!(
                "{phrase} seed {seed}: {} correct before calibration, {} after, RMSE {rmse:.1} ms",
                uncalibrated.correct, calibrated.correct
            );
            assert!(rmse < 20.0 && calibrated.safety_violations == 0, "{phrase} seed {seed}: {calibrated:?}");
            before += uncalibrated.correct;
            after += calibrated.correct;
            events += calibrated.events;
        }
    }
    eprintln!("lab twin, seeds 31-35: {before} of {events} correct before calibration, {after} after");
    assert!(1000 * after >= 968 * events, "{after} of {events} after calibration");
    assert!(2 * h7[0] < h7[1], "calibration must matter: the harmonic phrase {} before, {} after", h7[0], h7[1]);
    std::fs::remove_dir_all(&dir).ok();
}
