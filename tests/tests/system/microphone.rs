//! The microphone path for real: a PulseAudio server of the test's own with a null sink, a twin
//! recording played into the sink, the audio node capturing the sink's monitor through cpal as
//! the default input (ALSA's default device goes through PulseAudio), and the capture scored
//! as the file is.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use audio::eval::TrialMetrics;
use system_tests::{Stalls, free_port, run, scores, spawn, tempdir};

/// A PulseAudio server in a runtime folder of its own, killed when dropped.
struct Pulse {
    runtime: PathBuf,
}

impl Pulse {
    /// Starts the server, or says why it cannot.
    fn start() -> Result<Pulse, String> {
        for tool in ["pulseaudio", "pactl", "paplay"] {
            if Command::new("sh")
                .args(["-c", &format!("command -v {tool}")])
                .output()
                .map(|o| !o.status.success())
                .unwrap_or(true)
            {
                return Err(format!(
                    "{tool} is not installed (Debian: pulseaudio pulseaudio-utils libasound2-plugins; make test installs them)"
                ));
            }
        }
        let runtime = tempdir("pulse");
        std::fs::set_permissions(&runtime, std::os::unix::fs::PermissionsExt::from_mode(0o700)).unwrap();
        let pulse = Pulse { runtime };
        let started = pulse
            .command("pulseaudio")
            .args([
                "--daemonize=yes",
                "--exit-idle-time=-1",
                "-n",
                "--load=module-null-sink sink_name=guqin_room",
                "--load=module-native-protocol-unix",
            ])
            .output()
            .unwrap();
        if !started.status.success() {
            return Err(format!("pulseaudio did not start: {}", String::from_utf8_lossy(&started.stderr)));
        }
        for args in [["set-default-sink", "guqin_room"], ["set-default-source", "guqin_room.monitor"]] {
            let o = pulse.command("pactl").args(args).output().unwrap();
            assert!(o.status.success(), "pactl {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        }
        Ok(pulse)
    }

    /// The server, or None after saying visibly why `what` is skipped.
    fn start_or_skip(what: &str) -> Option<Pulse> {
        Pulse::start().map_err(|why| eprintln!("SKIPPED: {what} needs a PulseAudio server: {why}")).ok()
    }

    /// The server's process id, from the file it writes.
    fn pid(&self) -> Option<i32> {
        std::fs::read_to_string(self.runtime.join("pulse/pid")).ok()?.trim().parse().ok()
    }

    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("XDG_RUNTIME_DIR", &self.runtime);
        c
    }
}

impl Drop for Pulse {
    fn drop(&mut self) {
        if let Some(pid) = self.pid() {
            unsafe { libc::kill(pid, libc::SIGTERM) };
        }
        std::fs::remove_dir_all(&self.runtime).ok();
    }
}

fn eval_json(score: &Path, wavs: &[&Path]) -> Vec<TrialMetrics> {
    let mut args = vec!["eval", "--score", score.to_str().unwrap(), "--json"];
    args.extend(wavs.iter().map(|w| w.to_str().unwrap()));
    let (o, _) = run("guqin", &args, Duration::from_secs(60));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn a_twin_recording_heard_through_the_default_input_scores_as_the_file_does() {
    let Some(pulse) = Pulse::start_or_skip("the microphone test") else { return };
    let dir = tempdir("mic");
    let score = scores().join("cang-hai-xiao-h7.toml");
    let played = dir.join("played.wav");
    let heard = dir.join("heard.wav");
    let (o, _) = run(
        "sim-world",
        &["render", score.to_str().unwrap(), "--out", played.to_str().unwrap(), "--seed", "5"],
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // "OUT: 29.8 s of ideal performance": the recording runs 4 s past it.
    let rendered = String::from_utf8_lossy(&o.stdout);
    let length: f64 =
        rendered.rsplit(": ").next().and_then(|r| r.split(' ').next()).and_then(|x| x.parse().ok()).unwrap();
    let seconds = format!("{:.0}", length.ceil() + 4.0);

    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let rig = format!("mictest{}", std::process::id());
    let args = [
        "--source",
        "mic",
        "--record",
        heard.to_str().unwrap(),
        "--seconds",
        &seconds,
        "--listen",
        &listen,
        "--rig",
        &rig,
    ];
    let mut node = spawn("audio-node", &args, &[("XDG_RUNTIME_DIR", &pulse.runtime)]);
    // Play once the node has opened the input.
    let mut stderr = BufReader::new(node.0.stderr.take().unwrap());
    let mut log = String::new();
    loop {
        let mut line = String::new();
        assert!(stderr.read_line(&mut line).unwrap() > 0, "audio-node ended before listening:\n{log}");
        log += &line;
        if line.contains("listening to audio input") {
            break;
        }
    }
    eprintln!("{}", log.trim());
    let o = pulse.command("paplay").arg(&played).output().unwrap();
    assert!(o.status.success(), "paplay: {}", String::from_utf8_lossy(&o.stderr));
    let out = node.output(Duration::from_secs_f64(length + 20.0));
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).ok();
    assert!(out.status.success(), "audio-node failed:\n{log}{rest}");

    let trials = eval_json(&score, &[&played, &heard]);
    let (file, mic) = (&trials[0], &trials[1]);
    eprintln!("from the file: {file:?}\nthrough the microphone: {mic:?}");
    let counts =
        |t: &TrialMetrics| (t.events, t.correct, t.unmatched, t.wrong, t.extra, t.s_evt, t.full_phrase_success);
    assert_eq!(counts(file), counts(mic), "events, correct, unmatched, wrong, extra, s_evt, full_phrase_success");
    assert_eq!(file.correct, 25);
    // The capture went through PulseAudio's resampler and 16-bit quantisation twice.
    for (k, a, b, tol) in [
        ("rmse_t_ms", file.rmse_t_ms, mic.rmse_t_ms, 1.0),
        ("mae_ioi_ms", file.mae_ioi_ms, mic.mae_ioi_ms, 1.0),
        ("pitch_mae_cents", file.pitch_mae_cents, mic.pitch_mae_cents, 0.5),
    ] {
        let (a, b) = (a.unwrap(), b.unwrap());
        assert!((a - b).abs() <= tol, "{k}: file {a}, microphone {b}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn without_an_input_device_the_node_says_so_and_exits() {
    let runtime = tempdir("no-pulse");
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let rig = format!("nomic{}", std::process::id());
    // A server address that does not exist: ALSA's default device finds no PulseAudio behind it
    // (and none is spawned), as on a host without a sound card.
    let nowhere = runtime.join("no-such-socket");
    let server = format!("unix:{}", nowhere.display());
    let g = spawn(
        "audio-node",
        &["--source", "mic", "--listen", &listen, "--rig", &rig],
        &[("XDG_RUNTIME_DIR", &runtime), ("PULSE_SERVER", Path::new(&server))],
    );
    let out = g.output(Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    let last = stderr.lines().last().unwrap_or_default();
    assert!(last.starts_with("audio-node: no audio input device"), "{stderr}");
    std::fs::remove_dir_all(&runtime).ok();
}

/// `guqin perform --listen mic`: the twin on the default output (the null sink), the audio node
/// on the default input (its monitor), as on a rig; scored as the direct `audio/pcm` path is.
/// The host freezes whole now and then (every process, the sound server too, stopped 150 ms every
/// 1.5 s), as shared machines do: the sound must carry on without a gap, which would be heard as
/// a false onset.
#[test]
fn a_performance_through_speaker_and_microphone_scores_as_the_direct_stream() {
    let Some(pulse) = Pulse::start_or_skip("the speaker-and-microphone run") else { return };
    let score = scores().join("cang-hai-xiao-open.toml");
    // Both paths hear one performance only if the twin plays it alike: arms registered exactly
    // (with the default registration error a deep stroke now and then catches a neighbour).
    let bins = system_tests::registered_twin_bins("mic-bins");
    let perform = |listen: &str, stalled: bool| {
        let out = tempdir(&format!("listen-{listen}"));
        let port = free_port().to_string();
        let args = [
            "perform",
            score.to_str().unwrap(),
            "--realism",
            "ideal",
            "--listen",
            listen,
            "--out",
            out.to_str().unwrap(),
            "--port",
            &port,
            "--bin-dir",
            bins.to_str().unwrap(),
        ];
        let child = spawn("guqin", &args, &[("XDG_RUNTIME_DIR", &pulse.runtime)]);
        let stalls = stalled.then(|| {
            Stalls::start(
                &[child.0.id(), pulse.pid().expect("pulseaudio wrote its pid") as u32],
                Duration::from_millis(1500),
                Duration::from_millis(150),
            )
        });
        let o = child.output(Duration::from_secs(120));
        let stalls = stalls.map_or(0, Stalls::finish);
        assert!(o.status.success(), "perform --listen {listen}: {}", String::from_utf8_lossy(&o.stderr));
        eprintln!("perform --listen {listen}: {stalls} host stalls");
        let trial = system_tests::metrics(&out).trials.remove(0);
        std::fs::remove_dir_all(&out).ok();
        trial
    };
    let direct = perform("twin", false);
    let mic = perform("mic", true);
    let show = |t: &TrialMetrics| {
        format!(
            "C {} M {} W {} E {} RMSE_t {:?} ms MAE_IOI {:?} ms pitch MAE {:?} c",
            t.correct, t.unmatched, t.wrong, t.extra, t.rmse_t_ms, t.mae_ioi_ms, t.pitch_mae_cents
        )
    };
    eprintln!("direct audio/pcm: {}\nspeaker and microphone: {}", show(&direct), show(&mic));
    let counts =
        |t: &TrialMetrics| (t.events, t.correct, t.unmatched, t.wrong, t.extra, t.s_evt, t.full_phrase_success);
    assert_eq!(counts(&direct), counts(&mic), "events, correct, unmatched, wrong, extra, s_evt, full_phrase_success");
    assert_eq!(mic.correct, 25);
    let (a, b) = (direct.pitch_mae_cents.unwrap(), mic.pitch_mae_cents.unwrap());
    assert!((a - b).abs() <= 1.0, "pitch MAE: direct {a}, microphone {b}");
    std::fs::remove_dir_all(&bins).ok();
}
