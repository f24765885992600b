//! The real-arm drivers against the twin speaking each controller's protocol: outside clients
//! (ur_rtde's RTDEReceiveInterface, a plain-socket Elfin client) see the twin as the arms, the
//! executors play the harmonic phrase on their drivers, a stopped RTDE stream stops both arms,
//! and the read-only view a lab starts with.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use guqin_core::rig::Rig;
use system_tests::{
    Guard, bin_dir, controller_address, free_port, metrics, python_with_ur_rtde, registered_twin_bins, scores, spawn,
    spawn_logged, tempdir, wait_for_text,
};

/// A twin serving `args` (its controllers) on a rig name of its own, its log in `dir`; returned
/// once its log says `ready` (its controllers serve at once; its world runs once it has waited
/// 10 s for a performance clock, and none comes).
fn twin(dir: &Path, args: &[&str], ready: &str) -> Guard {
    let rig = format!("arms-{}-{}", std::process::id(), free_port());
    let log = dir.join("sim-world.log");
    let mut all = vec!["--rig", &rig, "--realism", "ideal"];
    all.extend(args);
    let g = spawn_logged("sim-world", &all, &log);
    assert!(wait_for_text(&log, ready, Duration::from_secs(30)), "{}", std::fs::read_to_string(&log).unwrap());
    g
}

fn home(side: guqin_core::protocol::Side) -> Vec<f64> {
    Rig::default_rig().unwrap().arm(side).home.to_vec()
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn ur_rtde_reads_the_twin_as_a_ur_at_125_and_500_hz_and_its_joints_are_the_truth() {
    let python = python_with_ur_rtde();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/ur_rtde_receive.py");
    let expected = home(guqin_core::protocol::Side::Left).iter().map(f64::to_string).collect::<Vec<_>>().join(",");
    // The e-Series with its speed slider at 40 %.
    for (controller, hz, slider) in [("cb3", 125.0, "1"), ("e-series", 500.0, "0.4")] {
        let dir = tempdir(&format!("ur-rtde-{controller}"));
        let at = controller_address().to_string();
        // At rest: its world need not run.
        let args = ["--serve-ur", &at, "--controller", controller, "--ur-speed-slider", slider];
        let _twin = twin(&dir, &args, "twin UR controller: rtde");
        let seen = json(&Command::new(&python).arg(&script).args([&at, "5", &expected]).output().unwrap());
        eprintln!("{controller}: {seen}");
        let rate = seen["rate_hz"].as_f64().unwrap();
        assert!((rate - hz).abs() < hz * 0.05, "{controller}: {rate} Hz");
        assert!(seen["packages"].as_u64().unwrap() as f64 >= 4.5 * hz, "{controller}: {seen}");
        let err = seen["max_q_error_rad"].as_f64().unwrap();
        assert!(err <= 1e-6, "{controller}: actual_q {err} rad from the twin's truth (home at rest)");
        assert_eq!((seen["robot_mode"].as_i64(), seen["safety_mode"].as_i64()), (Some(7), Some(1)));
        let scaling = (seen["speed_scaling"].as_f64(), seen["target_speed_fraction"].as_f64());
        assert_eq!(scaling, (slider.parse().ok(), Some(1.0)), "{controller}: the slider and the controller's own");
        // ur_rtde's RTDEIOInterface moves the slider, as a lab's script would.
        let set = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/ur_rtde_speed_slider.py");
        let slid = json(&Command::new(&python).arg(&set).args([&at, "0.25"]).output().unwrap());
        assert_eq!(slid["taken"].as_bool(), Some(true), "{controller}: {slid}");
        assert_eq!(slid["after"].as_f64(), Some(0.25), "{controller}: {slid}");
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn a_plain_socket_client_reads_the_twins_elfin_and_streams_a_motion_it_follows() {
    let dir = tempdir("elfin-client");
    let at = controller_address().to_string();
    let _twin = twin(&dir, &["--serve-elfin", &at], "twin running");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/elfin_client.py");
    let seen = json(&Command::new("python3").arg(script).args([&at, "10003"]).output().unwrap());
    eprintln!("{seen}");
    assert_eq!((seen["act_pos_fields"].as_u64(), seen["robot_state_fields"].as_u64()), (Some(24), Some(13)));
    let start: Vec<f64> = serde_json::from_value(seen["start_deg"].clone()).unwrap();
    for (read, truth) in start.iter().zip(home(guqin_core::protocol::Side::Right)) {
        assert!((read - truth.to_degrees()).abs() < 1e-4, "ReadActPos {read} deg, home {} deg", truth.to_degrees());
    }
    assert!(seen["pushed"].as_u64().unwrap() >= 90, "a PushServoJ every 10 ms for 1 s: {seen}");
    let end = seen["end_deg"][0].as_f64().unwrap();
    let target = seen["target_deg"].as_f64().unwrap();
    assert!((end - target).abs() < 0.5, "joint 1 at {end} deg, streamed to {target} deg");
    std::fs::remove_dir_all(&dir).ok();
}

/// `guqin perform` with both executors on their drivers: its output and run folder.
fn perform_on_drivers(tag: &str, env: &[(&str, &Path)]) -> (std::process::Output, std::path::PathBuf) {
    let _one = system_tests::one_stack();
    let out = tempdir(tag);
    let bins = registered_twin_bins(&format!("{tag}-bins"));
    let score = scores().join("cang-hai-xiao-h7.toml");
    let args = [
        "perform",
        score.to_str().unwrap(),
        "--realism",
        "ideal",
        "--arms",
        "protocol",
        "--bin-dir",
        bins.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = spawn("guqin", &args, env).output(Duration::from_secs(120));
    std::fs::remove_dir_all(&bins).ok();
    (o, out)
}

#[test]
fn the_harmonic_phrase_plays_with_both_executors_on_their_real_drivers() {
    let (o, out) = perform_on_drivers("arms-protocol", &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("ur://") && stderr.contains("elfin://"), "{stderr}");
    let log = |node: &str| std::fs::read_to_string(out.join("logs").join(format!("{node}.log"))).unwrap();
    assert!(log("arm-left").contains("the UR program connected back"), "{}", log("arm-left"));
    assert!(log("arm-right").contains("the Elfin is up, streaming PushServoJ"), "{}", log("arm-right"));
    let t = &metrics(&out).trials[0];
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    assert_eq!((t.events, t.correct, t.extra, t.gated_out, t.safety_violations), (25, 25, 0, 0, 0), "{t:?}");
    std::fs::remove_dir_all(&out).ok();
}

/// A UR whose speed slider stands at half: its executor refuses to play, naming the slider, and
/// the run stops before the phrase begins.
#[test]
fn a_ur_at_half_speed_is_refused_naming_its_speed_slider() {
    let (o, _) = perform_on_drivers("arms-half-speed", &[("GUQIN_TWIN_UR_SPEED_SLIDER", Path::new("0.5"))]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(stderr.contains("speed slider 50 %"), "the refusal names the slider: {stderr}");
}

/// Seconds of the day of a log line's UTC stamp (`2026-12-24T04:31:45.452403Z ...`).
fn stamp(line: &str) -> f64 {
    let time = line.split('T').nth(1).and_then(|t| t.split('Z').next()).unwrap_or_else(|| panic!("{line}"));
    let f: Vec<f64> = time.split(':').map(|x| x.parse().unwrap()).collect();
    f[0] * 3600.0 + f[1] * 60.0 + f[2]
}

fn line_with(out: &Path, node: &str, text: &str) -> f64 {
    let log = std::fs::read_to_string(out.join("logs").join(format!("{node}.log"))).unwrap();
    stamp(log.lines().find(|l| l.contains(text)).unwrap_or_else(|| panic!("{node}: no {text:?} in\n{log}")))
}

#[test]
fn a_ur_stream_that_stops_mid_phrase_stops_both_arms_and_the_abort_names_it() {
    let (o, out) = perform_on_drivers("arms-stream-stops", &[("GUQIN_TWIN_UR_STREAM_STOPS_AFTER", Path::new("6"))]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(stderr.contains("no RTDE data from the UR controller"), "the abort names the cause: {stderr}");
    let halted = line_with(&out, "sim-world", "stops its RTDE stream");
    // The twin's UR stops its arm (stopj) when the program's read timeout passes; the right arm
    // stops its performance on the left's safety stop.
    let left = line_with(&out, "sim-world", "socket timed out waiting for command") - halted;
    let right = line_with(&out, "arm-right", "safety stop") - halted;
    eprintln!("after the stream stopped: left arm stopped in {:.0} ms, right arm in {:.0} ms", left * 1e3, right * 1e3);
    let bound = f64::from(ur_driver::arm::READ_TIMEOUT_MS) / 1e3 + 0.1;
    assert!(left <= bound && right <= bound, "left {left:.3} s, right {right:.3} s, bound {bound} s");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn read_only_shows_the_arm_at_its_rate_ends_on_ctrl_c_and_names_an_address_that_does_not_answer() {
    let dir = tempdir("read-only");
    let at = controller_address().to_string();
    let _twin = twin(&dir, &["--serve-ur", &at], "twin UR controller: rtde");
    let url = format!("ur://{at}:30004");
    let log = dir.join("arm-left.log");
    let viewer = spawn_logged("arm-left", &["--robot", &url, "--read-only"], &log);
    assert!(wait_for_text(&log, "mode RUNNING", Duration::from_secs(10)), "{}", std::fs::read_to_string(&log).unwrap());
    std::thread::sleep(Duration::from_secs(1));
    unsafe { libc::kill(viewer.0.id() as i32, libc::SIGINT) };
    let o = viewer.output(Duration::from_secs(5));
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(o.status.success(), "{text}");
    let lines = text.lines().filter(|l| l.contains("mode RUNNING  safety NORMAL  q [")).count();
    assert!(lines >= 100, "about 125 lines a second: {lines}");
    assert!(text.contains(&format!("{:+.5}", home(guqin_core::protocol::Side::Left)[0])), "{text}");
    assert!(text.ends_with(&format!("{url}: disconnected\n")), "{text}");

    let nothing = format!("ur://127.0.0.1:{}", free_port());
    let started = Instant::now();
    let o = Command::new(bin_dir().join("arm-left")).args(["--robot", &nothing, "--read-only"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && started.elapsed() < Duration::from_secs(5), "{stderr}");
    assert!(stderr.contains(&nothing["ur://".len()..]), "the address is named: {stderr}");
    std::fs::remove_dir_all(&dir).ok();
}
