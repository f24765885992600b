//! The whole system as separate processes on loopback: `guqin perform` launches the six nodes,
//! plays each benchmark phrase in the twin over Zenoh, and leaves metrics.json behind. Every
//! process a test starts is stopped by it, also on failure.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use audio::eval::{Outcome, TrialMetrics};
use audio::voice::Shortfall;
use guqin_core::protocol::{ArmEventKind, ExcitationKind, Phase, Side};
use guqin_core::{Finger, StringId};
use run::ExperimentFolder;
use run::records::{ContactRow, TrialPluck};
use system_tests::{
    STATE_DIR_VAR, Stalls, Swap, bin_dir, bins_with, metrics, registered_twin_bins, render_headless, run, scores,
    spawn, tempdir, trial_events,
};

/// Runs guqin with `args`, killing it after `limit`.
fn guqin(args: &[&str], limit: Duration) -> (Output, Duration) {
    run("guqin", args, limit)
}

/// Trials per benchmark phrase in the stack tests: one shows that the stack plays it, five
/// (`make soak`) measure it as Table I does.
fn trials() -> usize {
    system_tests::at_scale(1, 5)
}

/// A host that freezes whole now and then: every process of the stack stopped for `.1` every
/// `.0`.
type HostStalls = (Duration, Duration);

/// The phrase in `file`, `trials` trials, on the exact twin (`--realism ideal`) with the node
/// binaries of `bins` (a registered `sim-world`, so that no calibration is needed), the host
/// stalling as `stalls` says. The lab twin's benchmark phrases live are
/// `live_on_the_lab_twin_after_calibration_both_phrases_reach_the_papers_best_on_five_seeds`.
fn perform_benchmark(file: &str, harmonics: bool, bins: &Path, trials: usize, stalls: Option<HostStalls>) {
    let _one = system_tests::one_stack();
    let out = tempdir(file);
    let score = scores().join(file);
    let trials_arg = trials.to_string();
    let mut args = vec!["perform", score.to_str().unwrap(), "--trials", &trials_arg, "--out", out.to_str().unwrap()];
    args.extend(["--realism", "ideal", "--bin-dir", bins.to_str().unwrap()]);
    let started = std::time::Instant::now();
    let child = spawn("guqin", &args, &[]);
    let stalled = stalls.map(|(every, stall)| Stalls::start(&[child.0.id()], every, stall));
    let o = child.output(Duration::from_secs(60 + 40 * trials as u64));
    let stalled = stalled.map(Stalls::finish);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "perform failed: {stderr}");
    eprintln!(
        "{file}: {:.1} s wall, {stalled:?} host stalls\n{}",
        started.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&o.stdout)
    );
    let metrics = metrics(&out);
    // The twin displaced the instrument; vision's estimate, which the plan was made for, against
    // the truth.
    let v = metrics.vision.expect("vision against the twin's truth");
    let (strings, hui, pose) = (v.string_rms_mm, v.hui_max_mm, v.pose_deg);
    assert!(strings <= 0.5 && hui <= 1.0 && pose <= 0.3, "{v:?}");
    let folder = run::RunFolder::new(&out);
    let vision: run::records::VisionRecord = run::records::read(&folder.geometry(), "geometry.json").unwrap();
    assert_eq!(vision.frames.len(), 7, "a local frame per string");
    assert_eq!(vision.geometry.uncertainty.map(|u| u.hui_mm.len()), Some(13));
    assert!(std::fs::metadata(folder.vision_overlay()).unwrap().len() > 10_000);
    let mut figures = vec!["timeline".to_owned()];
    for trial in 1..=trials {
        let t = &metrics.trials[trial - 1];
        assert_eq!(t.events, 25);
        assert_eq!((t.correct, t.extra), (25, 0), "trial {trial}: {t:?}");
        assert_eq!((t.gated_out, t.safety_violations), (0, 0), "trial {trial}");
        // Commanded against acoustic onsets: the schedule compensates the actuator latency.
        let rmse = t.rmse_t_ms.unwrap();
        assert!(rmse < 10.0, "trial {trial}: onset RMSE {rmse} ms");
        for (i, e) in t.per_event.iter().enumerate() {
            assert_eq!(e.index, i + 1, "events in order");
            assert_eq!(e.outcome, Outcome::Correct, "trial {trial} event {}", i + 1);
        }
        // Every event executed: the right hand began the pluck of each.
        let events = trial_events(&out, trial);
        let plucked = |i: usize| {
            events.arms.iter().any(|e| {
                e.side == Side::Right && e.event == Some(i) && e.kind == ArmEventKind::Phase { phase: Phase::Pluck }
            })
        };
        assert!((1..=25).all(plucked), "trial {trial}: a pluck phase per event");
        if harmonics {
            let (g, r) = (t.gate_latency_ms.as_ref().unwrap(), t.query_rtt_ms.as_ref().unwrap());
            assert_eq!(g.count, 25, "trial {trial}: a gate latency per harmonic: {t:?}");
            assert!(r.count >= 25, "trial {trial}: a raw round trip per gate");
            eprintln!(
                "trial {trial}: gate p50 {} p99 {} ms, raw round trip p50 {} p99 {} ms",
                g.p50, g.p99, r.p50, r.p99
            );
        }
        assert!(out.join(format!("trial-{trial}.wav")).exists());
        figures.extend(["sound", "outcome", "tactile"].map(|f| format!("{f}-{trial}")));
    }
    // The recorded session, replayed on the bus, scores as the live run.
    let replayed = out.join("replay");
    let session = out.join("session.mcap");
    let (o, _) = guqin(
        &["replay", session.to_str().unwrap(), "--speed", "0", "--out", replayed.to_str().unwrap()],
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "replay: {}", String::from_utf8_lossy(&o.stderr));
    let eval = |dir: &std::path::Path| {
        let wavs: Vec<String> =
            (1..=trials).map(|t| dir.join(format!("trial-{t}.wav")).to_string_lossy().into_owned()).collect();
        let mut args = vec!["eval", "--score", score.to_str().unwrap(), "--json"];
        args.extend(wavs.iter().map(String::as_str));
        let (o, _) = guqin(&args, Duration::from_secs(60));
        assert!(o.status.success(), "eval: {}", String::from_utf8_lossy(&o.stderr));
        o.stdout
    };
    assert_eq!(
        String::from_utf8(eval(&replayed)).unwrap(),
        String::from_utf8(eval(&out)).unwrap(),
        "replayed and live metrics"
    );
    // The report opens in a browser with every figure laid out.
    let dom = render_headless(&out.join("report.html"));
    let rendered = dom.split("data-rendered=\"").nth(1).and_then(|r| r.split('"').next()).unwrap_or("");
    assert_eq!(rendered, figures.join(" "), "figures drawn by the browser");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn open_phrase_over_zenoh() {
    let bins = registered_twin_bins("open-bins");
    perform_benchmark("cang-hai-xiao-open.toml", false, &bins, trials(), None);
    std::fs::remove_dir_all(&bins).ok();
}

#[test]
fn harmonic_phrase_over_zenoh() {
    let bins = registered_twin_bins("h7-bins");
    perform_benchmark("cang-hai-xiao-h7.toml", true, &bins, trials(), None);
    std::fs::remove_dir_all(&bins).ok();
}

/// Stopped notes in a row on one string, live: the left hand lifts and presses again while the
/// string still rings, the press is not taken for a pluck, and each note is heard once, at its
/// pitch (against what the twin's string sounded), at its pluck.
#[test]
fn consecutive_stopped_notes_on_one_string_play_live_in_the_twin() {
    let _one = system_tests::one_stack();
    let bins = registered_twin_bins("stopped-bins");
    let out = tempdir("stopped-run");
    let score = scores().join("examples/stopped-run.toml");
    let (o, _) = guqin(
        &[
            "perform",
            score.to_str().unwrap(),
            "--realism",
            "ideal",
            "--out",
            out.to_str().unwrap(),
            "--bin-dir",
            bins.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    std::fs::remove_dir_all(&bins).ok();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    let metrics = metrics(&out);
    let t = &metrics.trials[0];
    let n = t.events;
    assert_eq!(n, 8);
    assert_eq!((t.correct, t.extra), (n, 0), "{t:?}");
    // Each heard note against the twin's own pluck of it: onset and pitch.
    let events = trial_events(&out, 1);
    let plucks: Vec<_> = events.truth.iter().filter(|e| e.kind == ExcitationKind::Pluck).collect();
    let heard = &events.heard;
    assert_eq!((plucks.len(), heard.len()), (8, 8), "{events:?}");
    for (p, h) in plucks.iter().zip(heard) {
        let onset_ms = (h.t - p.t) * 1e3;
        let cents = 1200.0 * (h.f0_hz / p.f0_hz).log2();
        eprintln!("pluck at {:.3} s, {:.2} Hz: heard {onset_ms:+.1} ms, {cents:+.2} cents", p.t, p.f0_hz);
        assert!(onset_ms.abs() <= 10.0 && cents.abs() <= 5.0, "pluck {p:?} heard as {h:?}");
    }
    std::fs::remove_dir_all(&out).ok();
}

/// The feedback loops live against the lab twin, on the five seeds the simulated-time test
/// chose (`simulate::on_the_lab_twin_calibration_brings_both_phrases_to_the_papers_best_on_five_seeds`):
/// after `guqin calibrate --simulate` of each seed's twin, both benchmark phrases played live
/// over Zenoh (`guqin perform --realism lab`) reach at least 96.8 % correct with onset RMSE
/// under 20 ms and no safety stop. Ten live phrases, about ten minutes: `make soak`.
#[test]
#[ignore = "soak: ten live phrases on the lab twin"]
fn live_on_the_lab_twin_after_calibration_both_phrases_reach_the_papers_best_on_five_seeds() {
    let _one = system_tests::one_stack();
    let dir = tempdir("lab-live");
    let (mut correct, mut events) = (0, 0);
    for seed in 31..=35 {
        let state = dir.join(format!("state-{seed}"));
        let seed = seed.to_string();
        let env = [(system_tests::STATE_DIR_VAR, state.as_path())];
        let h7 = scores().join("cang-hai-xiao-h7.toml");
        let out = dir.join(format!("cal-{seed}"));
        let args = ["calibrate", h7.to_str().unwrap(), "--simulate", "--realism", "lab", "--seed", &seed];
        let o = spawn("guqin", &[&args[..], &["--out", out.to_str().unwrap()]].concat(), &env)
            .output(Duration::from_secs(300));
        assert!(o.status.success(), "calibrate seed {seed}: {}", String::from_utf8_lossy(&o.stderr));
        for phrase in ["cang-hai-xiao-h7", "cang-hai-xiao-open"] {
            let score = scores().join(format!("{phrase}.toml"));
            let out = dir.join(format!("{phrase}-{seed}"));
            let args = ["perform", score.to_str().unwrap(), "--realism", "lab", "--seed", &seed];
            let o = spawn("guqin", &[&args[..], &["--out", out.to_str().unwrap()]].concat(), &env)
                .output(Duration::from_secs(120));
            assert!(o.status.success(), "{phrase} seed {seed}: {}", String::from_utf8_lossy(&o.stderr));
            let t = metrics(&out).trials[0].clone();
            let rmse = t.rmse_t_ms.unwrap_or(f64::INFINITY);
            eprintln!("{phrase} seed {seed} live: {} of {} correct, RMSE {rmse:.1} ms", t.correct, t.events);
            assert!(rmse < 20.0 && t.safety_violations == 0, "{phrase} seed {seed}: {t:?}");
            (correct, events) = (correct + t.correct, events + t.events);
        }
    }
    eprintln!("lab twin live, seeds 31-35: {correct} of {events} correct after calibration");
    assert!(1000 * correct >= 968 * events, "{correct} of {events}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The test piece (`system_tests::piece`, 101 events) live over Zenoh, its schedule streamed in
/// windows, at the kappa `--auto-kappa` finds: the counts its simulated run on the same seed
/// gives, at least 99% of the notes correct and no extra. Four minutes live: `make soak` (the
/// same piece in simulated time is in `make test`, `simulate.rs`).
#[test]
#[ignore = "soak: a whole piece live"]
fn the_test_piece_live_gives_the_counts_of_its_simulated_run() {
    let _one = system_tests::one_stack();
    let dir = tempdir("piece-live");
    let score = dir.join("piece.toml");
    std::fs::write(&score, system_tests::piece::test_piece()).unwrap();
    let counts = |out: &Path| {
        let t = &metrics(out).trials[0];
        (t.events, t.correct, t.unmatched, t.wrong, t.extra)
    };
    let simulated = dir.join("simulated");
    let args =
        ["simulate", score.to_str().unwrap(), "--realism", "ideal", "--auto-kappa", "--registration-mm", "0", "--out"];
    let (o, _) = guqin(&[&args[..], &[simulated.to_str().unwrap()]].concat(), Duration::from_secs(120));
    assert!(o.status.success(), "simulate: {}", String::from_utf8_lossy(&o.stderr));
    let bins = registered_twin_bins("piece-bins");
    let live = dir.join("live");
    let args = [
        "perform",
        score.to_str().unwrap(),
        "--realism",
        "ideal",
        "--auto-kappa",
        "--bin-dir",
        bins.to_str().unwrap(),
        "--out",
    ];
    let (o, wall) = guqin(&[&args[..], &[live.to_str().unwrap()]].concat(), Duration::from_secs(600));
    std::fs::remove_dir_all(&bins).ok();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "perform: {stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    eprintln!("live in {:.0} s:\n{stdout}", wall.as_secs_f64());
    let (notes, correct, _, _, extra) = counts(&live);
    assert!(100 * correct >= 99 * notes && extra == 0, "live: {:?}", counts(&live));
    assert_eq!(counts(&live), counts(&simulated), "live and simulated (events, C, M, W, E)");
    std::fs::remove_dir_all(&dir).ok();
}

/// The left hand's phrase (two slides up and two down, chuo, zhu, yin, nao) live over Zenoh:
/// the executors play the pressed paths the planner laid along the strings, and every note is
/// heard correct, each plucked one at its onset and each a slide reaches at its arrival, with no
/// slide or sway taken for a pluck.
#[test]
fn the_left_hands_phrase_plays_live_every_note_correct() {
    let _one = system_tests::one_stack();
    let dir = tempdir("left-hand-live");
    let bins = registered_twin_bins("left-hand-bins");
    let score = scores().join("left-hand.toml");
    let args = [
        "perform",
        score.to_str().unwrap(),
        "--realism",
        "ideal",
        "--auto-kappa",
        "--bin-dir",
        bins.to_str().unwrap(),
        "--out",
    ];
    let (o, _) = guqin(&[&args[..], &[dir.to_str().unwrap()]].concat(), Duration::from_secs(300));
    std::fs::remove_dir_all(&bins).ok();
    assert!(o.status.success(), "perform: {}", String::from_utf8_lossy(&o.stderr));
    let t = &metrics(&dir).trials[0];
    assert_eq!((t.events, t.correct, t.unmatched, t.wrong, t.extra), (20, 20, 0, 0, 0), "{:?}", t.per_event);
    assert_eq!(t.safety_violations, 0);
    let slid: Vec<f64> = t.per_event.iter().filter(|o| o.slide.is_some()).filter_map(|o| o.onset_error_ms).collect();
    eprintln!("slides heard {slid:?} ms from the score");
    assert!(slid.len() == 4 && slid.iter().all(|ms| ms.abs() <= 30.0), "{slid:?}");
    // Heard live: every ornamented note scored, its contour within its bound and every slide
    // heard on time. The vibrato's width varies live from run to run (a yin measured 18.7 cents
    // wide against the intended 27.6 in one run, 27.6 in another): printed, held to its bound
    // in simulated time.
    assert_eq!(t.voice.len(), 9);
    for v in &t.voice {
        let short = v.shortfalls();
        eprintln!("event {} {:?}: contour rms {:?} c; {short:?}", v.index, v.techniques, v.contour_rms_cents);
        let missed: Vec<_> = short
            .iter()
            .filter(|s| {
                matches!(s, Shortfall::Contour { .. } | Shortfall::SlideMissed { .. } | Shortfall::SlideOffTime { .. })
            })
            .collect();
        assert!(missed.is_empty(), "event {}: {missed:?}", v.index);
    }
    assert!(dir.join("report.html").exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// `guqin perform --foxglove` serves the performance to the Foxglove app live: a viewer that
/// speaks its WebSocket protocol and subscribes to every channel receives, while the H7 phrase
/// plays, the transforms of every link of both arms, the tactile samples, every acoustic event,
/// the log lines and the scene; a second viewer that subscribes and then never reads stalls
/// nothing: the phrase plays 25/25.
#[test]
fn a_foxglove_viewer_watches_the_harmonic_phrase_live() {
    use foxglove::Decode;
    use foxglove::schemas::FrameTransforms;
    use system_tests::foxglove::Viewer;
    let _one = system_tests::one_stack();
    let out = tempdir("foxglove-live");
    let score = scores().join("cang-hai-xiao-h7.toml");
    let bins = registered_twin_bins("foxglove-bins");
    let port = system_tests::free_port();
    let addr = format!("127.0.0.1:{port}");
    let (out_arg, bins_arg) = (out.to_str().unwrap(), bins.to_str().unwrap());
    let args = [
        "perform",
        score.to_str().unwrap(),
        "--realism",
        "ideal",
        "--out",
        out_arg,
        "--bin-dir",
        bins_arg,
        "--foxglove",
        &addr,
    ];
    let child = spawn("guqin", &args, &[]);
    let viewer = Viewer::connect(port, Duration::from_secs(60), false).expect("a viewer connects");
    let stalled = Viewer::connect(port, Duration::from_secs(10), true).expect("a second viewer connects");
    let o = child.output(Duration::from_secs(150));
    let (seen, _) = (viewer.finish(), stalled.finish());
    std::fs::remove_dir_all(&bins).ok();
    assert!(o.status.success(), "perform: {}", String::from_utf8_lossy(&o.stderr));
    let t = &metrics(&out).trials[0];
    assert_eq!((t.correct, t.extra), (25, 0), "{:?} {:?}", t.gated_out_reasons, t.per_event);
    let count = |topic: &str| seen.get(topic).map_or(0, |c| c.messages.len());
    let counts: Vec<(&String, usize)> = seen.iter().map(|(k, c)| (k, c.messages.len())).collect();
    eprintln!("foxglove: {counts:?}; gate p50 {:?} ms", t.gate_latency_ms.as_ref().map(|g| g.p50));
    // Every link of both arms, as the recording's /tf names them.
    let rig = guqin_core::rig::Rig::default_rig().unwrap();
    let mut links: Vec<String> = Vec::new();
    for side in [Side::Right, Side::Left] {
        links.push(format!("{side}_base"));
        let model = rig.arm_model(side).unwrap();
        links.extend(model.link_frames(&[0.0; guqin_core::robot::ARM_DOF]).iter().map(|(n, _)| format!("{side}_{n}")));
    }
    let tf = seen.get("/tf").expect("/tf advertised");
    assert_eq!((tf.encoding.as_str(), tf.schema_name.as_str()), ("protobuf", "foxglove.FrameTransforms"));
    let framed: std::collections::BTreeSet<String> = tf
        .messages
        .iter()
        .flat_map(|(_, m)| FrameTransforms::decode(&m[..]).unwrap().transforms)
        .map(|f| f.child_frame_id)
        .collect();
    assert!(links.iter().all(|l| framed.contains(l)), "{links:?} against {framed:?}");
    let joints = seen.get("/joint_states").expect("/joint_states advertised");
    let named: std::collections::BTreeSet<String> = joints
        .messages
        .iter()
        .flat_map(|(_, m)| foxglove::schemas::JointStates::decode(&m[..]).unwrap().joints)
        .map(|j| j.name)
        .collect();
    assert_eq!(named.len(), 2 * guqin_core::robot::ARM_DOF, "{named:?}");
    let rig_key = |k: &str| format!("guqin/{}/{k}", rig.name);
    assert!(count(&rig_key("arm/left/tactile")) > 1000, "{counts:?}");
    let heard = trial_events(&out, 1).heard.len();
    assert!(count(&rig_key("audio/event")) >= heard && heard >= 25, "{counts:?}");
    assert!(count("/log") >= 3 && count("/scene") >= 1, "{counts:?}");
    assert_eq!(seen.get("/audio").map(|c| c.schema_name.as_str()), Some("foxglove.RawAudio"));
    // The checked-in layout shows channels the run has.
    let layout = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../foxglove/guqin-layout.json"));
    let layout: serde_json::Value = serde_json::from_str(&layout.unwrap()).unwrap();
    let mut shown: Vec<String> =
        layout["configById"]["3D!guqin"]["topics"].as_object().unwrap().keys().cloned().collect();
    for panel in layout["configById"].as_object().unwrap().values() {
        let paths = panel["paths"].as_array().into_iter().flatten().map(|p| &p["value"]);
        for path in paths.chain([&panel["topicPath"], &panel["topicToRender"]]).filter_map(|p| p.as_str()) {
            shown.push(path.trim_start_matches('"').split(['"', '.']).next().unwrap().to_owned());
        }
    }
    assert!(shown.len() >= 6 && shown.iter().all(|t| count(t) > 0), "{shown:?} against {counts:?}");
    // The arms' URDF as the 3D panel reads it (a string `data`): each arm's chain from its base
    // to its flange, its links the /tf frames.
    let robot = seen.get("/robot_description").expect("/robot_description advertised");
    assert_eq!(robot.schema_name, "std_msgs/String");
    let urdf: serde_json::Value = serde_json::from_slice(&robot.messages[0].1).unwrap();
    for side in [Side::Right, Side::Left] {
        let last = links.iter().rfind(|l| l.starts_with(&format!("{side}_"))).unwrap();
        let served =
            guqin_core::robot::ArmModel::from_urdf(urdf["data"].as_str().unwrap(), &format!("{side}_base"), last);
        assert!(served.is_ok(), "{side}: {served:?}");
    }
    // The events as markers: each pluck as the right arm strikes it, each heard note, and once
    // the trial is scored all 25 correct (green), each at its place on its string.
    let markers: Vec<foxglove::schemas::SceneEntity> = seen["/markers"]
        .messages
        .iter()
        .flat_map(|(_, m)| foxglove::schemas::SceneUpdate::decode(&m[..]).unwrap().entities)
        .collect();
    let with_id = |prefix: &str| markers.iter().filter(|e| e.id.starts_with(prefix)).collect::<Vec<_>>();
    assert_eq!(with_id("commanded").len(), 25, "{counts:?}");
    assert!(with_id("heard-").len() >= 25, "{counts:?}");
    let scored = with_id("event-");
    let green = |e: &&&foxglove::schemas::SceneEntity| e.spheres[0].color.is_some_and(|c| c.g > 0.5 && c.r < 0.5);
    assert_eq!((scored.len(), scored.iter().filter(green).count()), (25, 25));
    assert!(count("/log") >= 3 + 25 + heard, "every commanded and heard event on /log: {counts:?}");
    // The recording replayed to a viewer: the same channels, each with what it carried.
    let port = system_tests::free_port();
    let addr = format!("127.0.0.1:{port}");
    let session = out.join("session.mcap");
    let child = spawn("guqin", &["replay", session.to_str().unwrap(), "--speed", "4", "--foxglove", &addr], &[]);
    let viewer = Viewer::connect(port, Duration::from_secs(30), false).expect("a viewer connects to the replay");
    let o = child.output(Duration::from_secs(60));
    let replayed = viewer.finish();
    assert!(o.status.success(), "replay: {}", String::from_utf8_lossy(&o.stderr));
    let carried = |s: &system_tests::foxglove::Seen| -> Vec<(String, String)> {
        s.values().filter(|c| !c.messages.is_empty()).map(|c| (c.topic.clone(), c.schema_name.clone())).collect()
    };
    assert_eq!(carried(&replayed), carried(&seen), "replayed and live channels");
    std::fs::remove_dir_all(&out).ok();
}

/// The gate's latency with a viewer that subscribes to everything and never reads, against
/// none, side by side: runs of the H7 phrase in turn, each of `trials`. A measurement
/// (`bench/foxglove.sh`), not a bound: the figures go in the README.
#[test]
#[ignore]
fn a_stalled_foxglove_viewer_against_none_gate_latency() {
    use system_tests::foxglove::Viewer;
    let _one = system_tests::one_stack();
    let bins = registered_twin_bins("foxglove-bench-bins");
    let score = scores().join("cang-hai-xiao-h7.toml");
    for round in 0..4 {
        let viewed = round % 2 == 1;
        let out = tempdir("foxglove-bench");
        let port = system_tests::free_port();
        let addr = format!("127.0.0.1:{port}");
        let mut args = vec!["perform", score.to_str().unwrap(), "--trials", "2", "--out", out.to_str().unwrap()];
        args.extend(["--realism", "ideal", "--bin-dir", bins.to_str().unwrap()]);
        if viewed {
            args.extend(["--foxglove", &addr]);
        }
        let child = spawn("guqin", &args, &[]);
        let stalled = viewed.then(|| Viewer::connect(port, Duration::from_secs(60), true).expect("a viewer connects"));
        let o = child.output(Duration::from_secs(200));
        drop(stalled);
        assert!(o.status.success(), "perform: {}", String::from_utf8_lossy(&o.stderr));
        for t in &metrics(&out).trials {
            let g = t.gate_latency_ms.as_ref().unwrap();
            eprintln!(
                "{} trial {}: {}/25 correct, {} extra, gate p50 {:.2} p99 {:.2} ms",
                if viewed { "stalled viewer" } else { "no viewer    " },
                t.trial,
                t.correct,
                t.extra,
                g.p50,
                g.p99
            );
        }
        std::fs::remove_dir_all(&out).ok();
    }
    std::fs::remove_dir_all(&bins).ok();
}

/// A shared host freezes whole at times (this one for up to 180 ms every two minutes); the
/// twin, the settle gate and the tactile gate take it as the world did not stall with it, so the
/// phrase still plays 25/25. Here it stalls 150 ms every 1.5 s, a dozen times a trial (one
/// trial; two in `make soak`).
#[test]
fn harmonic_phrase_through_host_stalls() {
    let bins = registered_twin_bins("stalled-bins");
    perform_benchmark(
        "cang-hai-xiao-h7.toml",
        true,
        &bins,
        system_tests::at_scale(1, 2),
        Some((Duration::from_millis(1500), Duration::from_millis(150))),
    );
    std::fs::remove_dir_all(&bins).ok();
}

fn perform_with_bins(bins: &Path) -> (Output, Duration) {
    let _one = system_tests::one_stack();
    let out = bins.join("run");
    let score = scores().join("cang-hai-xiao-open.toml");
    guqin(
        &[
            "perform",
            score.to_str().unwrap(),
            "--realism",
            "ideal",
            "--out",
            out.to_str().unwrap(),
            "--bin-dir",
            bins.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    )
}

#[test]
fn a_missing_node_binary_is_named() {
    let bins = bins_with("missing", Swap::Missing("arm-left"));
    let (o, took) = perform_with_bins(&bins);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("arm-left"), "{stderr}");
    assert!(took < Duration::from_secs(30), "{took:?}");
    std::fs::remove_dir_all(&bins).ok();
}

#[test]
fn a_node_crashing_at_start_is_named() {
    let bins = bins_with("broken", Swap::Broken("arm-right"));
    let (o, took) = perform_with_bins(&bins);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("arm-right exited"), "{stderr}");
    assert!(stderr.contains("cannot open the controller"), "the node's own last words are shown: {stderr}");
    assert!(took < Duration::from_secs(30), "{took:?}");
    std::fs::remove_dir_all(&bins).ok();
}

#[test]
fn calibration_by_listening_recovers_a_shallow_pluck_finds_the_left_hand_and_perform_plays_with_the_library() {
    let _one = system_tests::one_stack();
    let dir = tempdir("calibrate");
    let score = dir.join("two.toml");
    std::fs::write(&score, "title = \"two plucks\"\n[defaults]\nfinger = \"index\"\n[[event]]\nstring = 3\nioi = 1.0\n[[event]]\nstring = 5\nioi = 1.0\nmode = \"harmonic\"\nhui = 7\n").unwrap();
    // String 3's stroke starts 2 mm too shallow: it sounds weak.
    let start = dir.join("start.toml");
    std::fs::write(&start, "rig = \"default\"\ndate = \"2026-12-13T00:00:00Z\"\n[[pluck]]\nfinger = \"index\"\nstring = 3\noffset = [0.0, 0.0, 0.002]\nloss = 0.0\ntrials = 0\n").unwrap();
    let out = dir.join("cal");
    let args = [
        "calibrate",
        score.to_str().unwrap(),
        "--realism",
        "ideal",
        "--start",
        start.to_str().unwrap(),
        "--budget",
        "4",
        "--seed",
        "2",
        "--out",
        out.to_str().unwrap(),
    ];
    // Live, and the left hand's first string is centred across (a dozen touches more): the
    // calibration took 121 s on a two-core machine, the whole test 66 s before the centring.
    let (o, took) = guqin(&args, Duration::from_secs(300));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    eprintln!("calibration: {:.1} s\n{}", took.as_secs_f64(), String::from_utf8_lossy(&o.stdout));
    let log: Vec<TrialPluck> = run::records::read(&out.join("calibration.json"), "calibration log").unwrap();
    let s3: Vec<&TrialPluck> = log.iter().filter(|t| t.string.number() == 3).collect();
    let (first, kept) = (s3[0].loss, s3.iter().rfind(|t| t.accepted).unwrap());
    assert!(kept.loss < first, "the kept offset sounds closer to the reference: {s3:?}");
    assert!(kept.offset_mm[1] < 2.0, "deeper than the shallow start: {kept:?}");
    // The left hand on string 5: resting at the band's reading, the shortest hold inside the
    // contact window that leaves the harmonic.
    let table2: Vec<ContactRow> = run::records::read(&out.join("table2.json"), "table 2").unwrap();
    let row = &table2[0];
    assert_eq!(row.string.number(), 5, "{table2:?}");
    let tactile = row.tactile_median;
    assert!((10.0..=15.0).contains(&tactile), "{row:?}");
    let hold = row.hold_ms.expect("a hold that leaves the harmonic");
    assert!((100.0..=300.0).contains(&hold), "inside the rig's contact window (eq. 10): {row:?}");
    let library = std::fs::read_to_string(out.join("primitives.toml")).unwrap();
    assert!(library.contains("[[contact]]"), "{library}");
    assert!(library.contains("rig = \"default\"") && library.contains("seed = 2"), "{library}");
    assert!(
        std::fs::read_to_string(out.join("calibration.svg")).unwrap().matches("class=\"trial\"").count()
            >= 2 * s3.len()
    );
    // The library in use, said so.
    let run = dir.join("run");
    let lib = out.join("primitives.toml");
    let (o, _) = guqin(
        &[
            "perform",
            score.to_str().unwrap(),
            "--realism",
            "ideal",
            "--primitives",
            lib.to_str().unwrap(),
            "--seed",
            "2",
            "--out",
            run.to_str().unwrap(),
        ],
        Duration::from_secs(90),
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains(&format!("primitives: {} (calibrated", lib.display())), "{stderr}");
    let metrics = metrics(&run);
    assert_eq!(metrics.trials[0].correct, 2, "{metrics:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn without_a_calibration_the_summary_names_the_cause_and_the_fix_and_calibrate_stores_one_perform_then_uses() {
    let _one = system_tests::one_stack();
    let dir = tempdir("current-calibration");
    let state = dir.join("state");
    let score = dir.join("three.toml");
    let events: String = [7, 6, 5].iter().map(|s| format!("[[event]]\nstring = {s}\nioi = 0.8\n")).collect();
    let text = format!(
        "title = \"three harmonics\"\nkappa = 1.45\n[defaults]\nfinger = \"index\"\nmode = \"harmonic\"\nhui = 7\n{events}"
    );
    std::fs::write(&score, text).unwrap();
    let guqin_here = |args: &[&str], limit| spawn("guqin", args, &[(STATE_DIR_VAR, &state)]).output(limit);
    let perform = |run: &str| {
        let out = dir.join(run);
        let args = ["perform", score.to_str().unwrap(), "--realism", "ideal", "--out", out.to_str().unwrap()];
        let o = guqin_here(&args, Duration::from_secs(90));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (stdout, stderr) =
            (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned());
        (metrics(&out).trials[0].correct, stdout, stderr)
    };
    // The twin of seed 1 sits its strings where the nominal touch finds no contact.
    let (correct, stdout, stderr) = perform("nominal");
    assert!(
        stderr.contains("primitives: the rig's nominal ones (no calibration of rig default on the twin of seed 1"),
        "{stderr}"
    );
    assert!(correct < 3, "{stdout}");
    assert!(
        stdout.contains("plucks gated out: the left hand had no contact in the tactile band"),
        "the cause: {stdout}"
    );
    assert!(stdout.contains(&format!("`guqin calibrate {}`", score.display())), "the fix: {stdout}");

    let out = dir.join("cal");
    // Calibrated in simulated time on the same twin (the live calibration has its own test).
    let args = [
        "calibrate",
        score.to_str().unwrap(),
        "--realism",
        "ideal",
        "--simulate",
        "--budget",
        "4",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = guqin_here(&args, Duration::from_secs(400));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let current = state.join("calibration/default-twin-seed-1.toml");
    assert!(
        stdout.contains(&format!("stored as the current calibration (guqin perform uses it): {}", current.display())),
        "{stdout}"
    );

    let (correct, stdout, stderr) = perform("calibrated");
    let said = format!("primitives: {} (calibrated", current.display());
    assert!(
        stderr.contains(&said) && stderr.contains("the current calibration of rig default on the twin of seed 1"),
        "{stderr}"
    );
    assert_eq!(correct, 3, "{stdout}");
    assert!(!stdout.contains("gated out") && !stdout.contains("unheard"), "nothing to diagnose: {stdout}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_pluck_that_missed_its_string_is_recalibrated_before_the_next_trial() {
    let _one = system_tests::one_stack();
    let dir = tempdir("recalibrate");
    let score = dir.join("four.toml");
    let events: String = [5, 3, 6, 3].iter().map(|s| format!("[[event]]\nstring = {s}\nioi = 1.0\n")).collect();
    std::fs::write(&score, format!("title = \"four plucks\"\n[defaults]\nfinger = \"index\"\n{events}")).unwrap();
    // String 3's stroke 4 mm too shallow: more than the 3.5 mm it reaches below the string,
    // whatever the twin's registration error (at most 2 mm).
    let lib = dir.join("shallow.toml");
    std::fs::write(&lib, "rig = \"default\"\ndate = \"2026-12-14T00:00:00Z\"\n[[pluck]]\nfinger = \"index\"\nstring = 3\noffset = [0.0, 0.0, 0.004]\nloss = 0.0\ntrials = 0\n").unwrap();
    let run = dir.join("run");
    let args = [
        "perform",
        score.to_str().unwrap(),
        "--realism",
        "ideal",
        "--primitives",
        lib.to_str().unwrap(),
        "--trials",
        "2",
        "--recalibrate",
        "--seed",
        "2",
        "--out",
        run.to_str().unwrap(),
    ];
    let (o, took) = guqin(&args, Duration::from_secs(240));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    eprintln!("recalibration: {:.1} s\n{}", took.as_secs_f64(), String::from_utf8_lossy(&o.stdout));
    assert!(stderr.contains("recalibrating before trial 2: string 3 index"), "{stderr}");
    let metrics = metrics(&run);
    let (first, second) = (&metrics.trials[0], &metrics.trials[1]);
    let outcome = |t: &TrialMetrics, i: usize| t.per_event[i].outcome;
    assert_eq!(
        (0..4).map(|i| outcome(first, i)).collect::<Vec<_>>(),
        [Outcome::Correct, Outcome::Unmatched, Outcome::Correct, Outcome::Unmatched],
        "{first:?}"
    );
    assert_eq!(second.correct, 4, "the next trial plays every event: {second:?}");
    let r = &metrics.recalibrations[0];
    assert_eq!(r.after_trial, 1);
    assert_eq!(r.queued.plucks, [(Finger::Index, StringId::new(3).unwrap())], "{r:?}");
    let dz = r.plucks[0].offset[2];
    assert!(dz <= 0.002, "deep enough to catch the string: {r:?}");
    let library = std::fs::read_to_string(run.join("primitives.toml")).unwrap();
    assert!(library.contains("string = 3"), "{library}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_hold_sweep_leaves_the_harmonic_with_a_hold_of_100_and_150_ms_and_not_with_1_ms() {
    let _one = system_tests::one_stack();
    let dir = tempdir("hold-sweep");
    let score = dir.join("h5.toml");
    let events: String = [7, 6, 5, 4, 3].iter().map(|s| format!("[[event]]\nstring = {s}\nioi = 0.8\n")).collect();
    std::fs::write(
        &score,
        format!("title = \"five harmonics\"\nkappa = 1.45\n[defaults]\nfinger = \"index\"\nmode = \"harmonic\"\nhui = 7\n{events}"),
    )
    .unwrap();
    let out = dir.join("sweep");
    let bins = registered_twin_bins("sweep-bins");
    let (o, _) = guqin(
        &[
            "experiment",
            "hold-sweep",
            "--realism",
            "ideal",
            "--score",
            score.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--bin-dir",
            bins.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    std::fs::remove_dir_all(&bins).ok();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    let sweep = ExperimentFolder::new(&out).read_hold_sweep().unwrap_or_else(|e| panic!("{e}"));
    let db = |k: usize| &sweep[k].octave_over_fundamental_db;
    assert_eq!(sweep[0].hold_ms, 1.0);
    for k in [1, 2] {
        assert!(db(k).iter().all(|d| *d > 10.0), "{} ms: the octave is left: {:?}", sweep[k].hold_ms, db(k));
        // Released at once, the finger takes the fundamental out far less. Not always wholly:
        // within the UR5's true acceleration the release takes 0.12 s and the pad leaves the
        // string about 35 ms after it begins, so a 1 ms hold leaves the fundamental on a par with
        // the octave on some strings (measured -18.6 to +1.0 dB, against 28-43 dB held).
        for (short, held) in db(0).iter().zip(db(k)) {
            assert!(*short < held - 20.0, "1 ms {:?} against {} ms {:?}", db(0), sweep[k].hold_ms, db(k));
        }
    }
    let html = std::fs::read_to_string(out.join("hold-sweep.html")).unwrap();
    assert_eq!(html.matches("<svg").count(), 3, "a tactile trace per hold");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn another_right_hand_by_configuration_stretches_the_phrase_and_keeps_its_order() {
    let _one = system_tests::one_stack();
    let out = tempdir("transfer");
    let score = scores().join("cang-hai-xiao-open.toml");
    let (o, _) = guqin(
        &[
            "experiment",
            "transfer",
            "--realism",
            "ideal",
            "--right-hand",
            "l20",
            "--score",
            score.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    let t = ExperimentFolder::new(&out).read_transfer().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(t.right_hand, "linker-l20");
    assert!(t.kappa > 1.0 && t.a > 1.0, "stretched: {t:?}");
    assert!(t.r2 > 0.99, "{t:?}");
    assert!(t.in_order);
    assert!(t.accepted >= 24, "{t:?}");
    // The nodes ran on the swapped rig.
    let rig = std::fs::read_to_string(out.join("run").join("rig.toml")).unwrap();
    let right = rig.split("\n[right]\n").nth(1).and_then(|r| r.split("\n[").next()).unwrap_or("");
    assert!(right.contains("hand = \"linker-l20\""), "{right}");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn table1_scores_both_modes_against_the_reference_template() {
    let _one = system_tests::one_stack();
    let out = tempdir("table1");
    // The scoring against the template on a registered twin; calibrated runs are measured by
    // bench/table1-seeds.sh (the default registration error gates out harmonics until the left
    // hand is calibrated).
    let (bins, scores) = (registered_twin_bins("table1-bins"), scores());
    let args = [
        "experiment",
        "table1",
        "--realism",
        "ideal",
        "--trials",
        "1",
        "--seed",
        "3",
        "--scores",
        scores.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--bin-dir",
        bins.to_str().unwrap(),
    ];
    let (o, _) = guqin(&args, Duration::from_secs(180));
    std::fs::remove_dir_all(&bins).ok();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = String::from_utf8_lossy(&o.stdout).into_owned();
    eprintln!("{md}");
    assert!(md.contains("| Open | O1 | 25/25 | 0/0/0 |") && md.contains("| H7 | H1 | 25/25 | 0/0/0 |"), "{md}");
    let t = ExperimentFolder::new(&out).read_table1().unwrap_or_else(|e| panic!("{e}"));
    for m in &t.modes {
        let level = m.trials[0].level_mae_db.expect("a level error against the template");
        assert!(level < 10.0, "{}: {level} dB", m.mode);
        // Against the template the twin's detuned strings are no pitch error.
        let pitch = m.trials[0].pitch_mae_cents.unwrap();
        assert!(pitch < 5.0, "{}: {pitch} cents", m.mode);
        assert_eq!(m.live.len(), 1);
    }
    for f in ["table1.md", "fig5-open.svg", "fig5-h7.svg", "open/report.html", "h7/metrics.json", "h7/reference.wav"] {
        assert!(out.join(f).exists(), "{f}");
    }
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn an_instrument_vision_cannot_make_out_stops_the_performance_with_the_reason() {
    let bins = bins_with("hidden-string", Swap::Extra("sim-world", "--hide-string 3"));
    let (o, took) = perform_with_bins(&bins);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("vision-node: the instrument was not found: string 3 is seen over only"), "{stderr}");
    assert!(!bins.join("run").join("schedule.json").exists(), "nothing planned");
    assert!(took < Duration::from_secs(30), "{took:?}");
    std::fs::remove_dir_all(&bins).ok();
}

#[test]
fn check_accepts_every_shipped_score_and_refuses_a_bad_one() {
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in [scores(), scores().join("examples")] {
        files.extend(
            std::fs::read_dir(dir)
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|e| e == "toml")),
        );
    }
    assert!(files.len() >= 5, "{files:?}");
    for f in &files {
        let (o, _) = guqin(&["check", f.to_str().unwrap()], Duration::from_secs(10));
        assert!(o.status.success(), "{}: {}", f.display(), String::from_utf8_lossy(&o.stderr));
        // At the kappa (and primitives) --auto-kappa finds: the phrase of every technique is
        // written at the score's tempo, faster than the arms.
        let (o, _) = guqin(&["plan", f.to_str().unwrap(), "--auto-kappa"], Duration::from_secs(60));
        assert!(o.status.success(), "plan {}: {}", f.display(), String::from_utf8_lossy(&o.stderr));
    }
    let dir = tempdir("bad");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[[event]]\nstring = 8\nioi = 1\nfinger = \"index\"\n").unwrap();
    let (o, _) = guqin(&["check", bad.to_str().unwrap()], Duration::from_secs(10));
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.starts_with(&format!("{}:2:10: string 8", bad.display())), "{stderr}");
    let (o, _) = guqin(&["perform", bad.to_str().unwrap()], Duration::from_secs(10));
    assert_eq!(o.status.code(), Some(2), "nothing is performed");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn eval_scores_a_rendered_reference_and_refuses_a_corrupt_recording() {
    // The render takes both cores for seconds: not while a stack plays in real time.
    let _one = system_tests::one_stack();
    let dir = tempdir("eval");
    let score = scores().join("cang-hai-xiao-h7.toml");
    let reference = dir.join("ref.wav");
    let o = Command::new(bin_dir().join("sim-world"))
        .args(["render", score.to_str().unwrap(), "--out", reference.to_str().unwrap(), "--seed", "4"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Against the score's own timing, and against itself as the reference.
    let (o, _) = guqin(
        &["eval", "--score", score.to_str().unwrap(), reference.to_str().unwrap(), "--json"],
        Duration::from_secs(30),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let trials: Vec<TrialMetrics> = serde_json::from_slice(&o.stdout).expect("--json prints one JSON document");
    assert_eq!((trials[0].correct, trials[0].extra), (25, 0), "{trials:?}");
    let (o, _) = guqin(
        &[
            "eval",
            "--score",
            score.to_str().unwrap(),
            "--reference",
            reference.to_str().unwrap(),
            reference.to_str().unwrap(),
            "--json",
        ],
        Duration::from_secs(30),
    );
    let trials: Vec<TrialMetrics> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(trials[0].s_evt, 10.0);
    assert_eq!(trials[0].rmse_t_ms, Some(0.0));

    let corrupt = dir.join("corrupt.wav");
    std::fs::write(&corrupt, b"RIFF....WAVEfmt nothing here").unwrap();
    let (o, _) =
        guqin(&["eval", "--score", score.to_str().unwrap(), corrupt.to_str().unwrap()], Duration::from_secs(10));
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("corrupt.wav"), "{stderr}");

    // Truncated mid-sample-data: refused, named.
    let truncated = dir.join("truncated.wav");
    let bytes = std::fs::read(&reference).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2 + 1]).unwrap();
    let (o, _) =
        guqin(&["eval", "--score", score.to_str().unwrap(), truncated.to_str().unwrap()], Duration::from_secs(10));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("truncated.wav"));

    // Silence: nothing heard, every event unmatched; a result, not an error.
    let silence = dir.join("silence.wav");
    guqin_core::wav::write_mono_i16(&silence, &vec![0; 48_000 * 3]).unwrap();
    let (o, _) = guqin(
        &["eval", "--score", score.to_str().unwrap(), silence.to_str().unwrap(), "--json"],
        Duration::from_secs(10),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let trials: Vec<TrialMetrics> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((trials[0].correct, trials[0].unmatched, trials[0].extra), (0, 25, 0));
    assert_eq!(trials[0].s_evt, 0.0);
    std::fs::remove_dir_all(&dir).ok();
}

/// `guqin plan` refuses what cannot be played with exit 2 and a message naming why; a score too
/// fast for the arms plays at the kappa `--auto-kappa` finds.
#[test]
fn plan_refuses_unplayable_input_with_exit_2() {
    let dir = tempdir("plan-refusals");
    let default_rig = std::fs::read_to_string(scores().join("../rigs/default.toml")).unwrap();
    let score = scores().join("cang-hai-xiao-open.toml");
    let refused = |rig: String, expect: &str| {
        let file = dir.join("rig.toml");
        std::fs::write(&file, rig).unwrap();
        let (o, _) =
            guqin(&["plan", score.to_str().unwrap(), "--rig-file", file.to_str().unwrap()], Duration::from_secs(20));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{expect}: {stderr}");
        assert!(stderr.contains(expect), "{expect}: {stderr}");
    };
    let placed = "pose = { xyz = [0.0, 0.0, 0.10]";
    assert!(default_rig.contains(placed));
    refused(
        default_rig.replace(placed, "pose = { xyz = [2.0, 0.0, 0.10]"),
        "event 1: the right arm cannot reach its hover target",
    );
    refused(default_rig.replace(placed, "pose = { xyz = [nan, 0.0, 0.10]"), "input is not finite: instrument geometry");
    let no_seventh = default_rig
        .replace("strings = [4, 5, 6, 7]", "strings = [4, 5, 6]")
        .replace("strings = [1, 2, 3, 4, 5, 6, 7]", "strings = [1, 2, 3, 4, 5, 6]");
    refused(no_seventh, "event 1: no finger of the right hand can play string 7");

    let fast = dir.join("fast.toml");
    std::fs::write(
        &fast,
        "[defaults]\nfinger = \"index\"\n[[event]]\nstring = 1\nioi = 0.1\n[[event]]\nstring = 7\nioi = 0.8\n",
    )
    .unwrap();
    let (o, _) = guqin(&["plan", fast.to_str().unwrap()], Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("event 1: the right arm's pluck cycle needs"), "{stderr}");
    let (o, _) = guqin(&["plan", fast.to_str().unwrap(), "--auto-kappa"], Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("auto-kappa: kappa "), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}
