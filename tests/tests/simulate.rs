//! `guqin simulate` as an operator runs it: the run folder `guqin perform` writes, from one
//! process in simulated time, and bad input refused with a clear message.

use std::time::Duration;

use run::RunFolder;
use system_tests::{run, scores, tempdir};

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
    let (code, stdout, stderr) =
        guqin(&["simulate", score.to_str().unwrap(), "--registration-mm", "0", "--out", out.to_str().unwrap()]);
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
