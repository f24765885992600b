//! Faults, each on a stack of its own: a killed right arm mid-phrase (the orchestrator aborts,
//! the left arm lets go and retracts, the recording holds everything up to the fault), a
//! vanished orchestrator (both arms stop and retract by themselves), a node restarted between
//! two runs (it rejoins and the next run plays), and a storm of malformed payloads on every key
//! for a whole phrase (dropped and counted; the phrase plays). Times are compared on
//! CLOCK_MONOTONIC, which every process here reads. (A link taken down is in `hosts.rs`.)

use std::path::Path;
use std::time::Duration;

use audio::eval::TrialMetrics;
use guqin_core::clock::{Clock, MonotonicClock, Span, Stamp};
use guqin_core::protocol::{ArmEvent, ArmEventKind, Keys, Node, Schedule, ScheduleAck, Side, decode, encode};
use run::records::Abort;
use serde_json::Value;
use system_tests::{
    Guard, free_port, metrics, pid_of, read_mcap, scores, spawn, spawn_logged, tempdir, trial_events, wait_for_text,
};
use transport::{Bus, BusArgs};

/// From a fault to the safe reaction, at most.
const REACTION: Span = Span::from_millis(300);
/// How far into the phrase the fault comes, after the arm starts performing (the lead-in is
/// 2.5 s).
const INTO_PHRASE: Duration = Duration::from_secs(6);

fn kill(pid: i32) -> Stamp {
    let at = MonotonicClock.now();
    // SAFETY: plain kill(2) on a pid this test found among its own descendants.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    at
}

fn messages<'a>(mcap: &'a Value, topic: &'a str) -> impl Iterator<Item = &'a Value> + 'a {
    mcap["messages"].as_array().unwrap().iter().filter(move |m| m["topic"] == topic)
}

fn log_time(m: &Value) -> Stamp {
    Stamp(m["log_time"].as_i64().unwrap())
}

#[test]
fn killing_arm_right_mid_phrase_aborts_the_run_and_the_left_arm_retracts() {
    let _one = system_tests::one_stack();
    let (port, out) = (free_port(), tempdir("kill-right"));
    let score = scores().join("cang-hai-xiao-h7.toml");
    let guqin = spawn(
        "guqin",
        &[
            "perform",
            score.to_str().unwrap(),
            "--realism",
            "ideal",
            "--out",
            out.to_str().unwrap(),
            "--port",
            &port.to_string(),
        ],
        &[],
    );
    assert!(
        wait_for_text(&out.join("logs/arm-right.log"), "performing", Duration::from_secs(90)),
        "the run never started"
    );
    std::thread::sleep(INTO_PHRASE);
    let pid = pid_of("arm-right", &format!("127.0.0.1:{port}")).expect("arm-right is running");
    let killed = kill(pid);

    let o = guqin.output(Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("arm-right went away mid-phrase"), "{stderr}");
    let abort: Abort = run::records::read(&out.join("abort.json"), "abort").unwrap();
    assert_eq!(abort.node.as_deref(), Some("arm-right"), "{abort:?}");

    let k = Keys::new("default").unwrap();
    let (abort_key, left_events, right_events, right_state) = (
        k.perform_abort().to_string(),
        k.arm_event(Side::Left).to_string(),
        k.arm_event(Side::Right).to_string(),
        k.arm_state(Side::Right).to_string(),
    );
    let mcap = read_mcap(&out.join("session.mcap"), &[&abort_key, &left_events, &right_events, &right_state, "/log"]);
    let aborted = log_time(messages(&mcap, &abort_key).next().expect("the abort is recorded"));
    eprintln!("kill -> abort: {:.1} ms", (aborted - killed).millis());
    assert!(aborted - killed < REACTION, "the orchestrator aborted {} ms after the kill", (aborted - killed).millis());

    // The left arm stopped within the bound and then got clear of the strings.
    let left: Vec<(Stamp, ArmEvent)> = messages(&mcap, &left_events)
        .map(|m| (log_time(m), serde_json::from_value(m["data"].clone()).unwrap()))
        .collect();
    let stopped =
        left.iter().find(|(_, e)| matches!(e.kind, ArmEventKind::SafetyStop { .. })).expect("left arm safety stop");
    eprintln!("kill -> left arm safety stop: {:.1} ms ({:?})", (stopped.0 - killed).millis(), stopped.1.kind);
    assert!(stopped.0 - killed < REACTION);
    assert!(
        left.iter().any(|(t, e)| *t > stopped.0 && matches!(e.kind, ArmEventKind::Retracted { .. })),
        "the left arm retracted"
    );

    // Every message up to the fault: the right arm's state stream has no hole until it died
    // (in the states' own stamps: a stall of the host delays them, it does not lose them), and
    // every arm event the orchestrator saw is in the file.
    let stamps: Vec<i64> = messages(&mcap, &right_state).map(|m| m["data"]["t_ns"].as_i64().unwrap()).collect();
    let gap = stamps.windows(2).map(|w| w[1] - w[0]).max().unwrap();
    assert!(gap < 100_000_000, "a {} ms hole in the right arm's states", gap / 1_000_000);
    let last = messages(&mcap, &right_state).map(log_time).last().unwrap();
    assert!(killed - last < Span::from_millis(100), "the last right-arm state is from before the fault");
    let events = trial_events(&out, 1);
    let seen = |side: Side| events.arms.iter().filter(|e| e.side == side).count();
    assert_eq!(seen(Side::Right), messages(&mcap, &right_events).count(), "right-arm events recorded");
    assert!(seen(Side::Left) <= left.len(), "left-arm events recorded");
    for schema in [
        "foxglove.RawAudio",
        "foxglove.Log",
        "foxglove.FrameTransforms",
        "foxglove.JointStates",
        "foxglove.SceneUpdate",
        "guqin.arm_state",
    ] {
        assert!(mcap["schemas"].as_array().unwrap().iter().any(|s| s == schema), "{schema} in {}", mcap["schemas"]);
        let encoding = if schema.starts_with("foxglove.") { "protobuf" } else { "jsonschema" };
        assert_eq!(mcap["encodings"][schema], encoding, "{schema}'s encoding");
    }
    // The Foxglove channels decode by their well-known schemas, and the audio is kept once.
    let logged: Vec<&str> = messages(&mcap, "/log").filter_map(|m| m["data"]["message"].as_str()).collect();
    assert!(logged.iter().any(|l| l.contains("arm-right")), "the abort on /log: {logged:?}");
    assert!(mcap["counts"]["/audio"].as_u64().unwrap() > 0, "{}", mcap["counts"]);
    assert!(
        mcap["counts"].get(k.audio_pcm().to_string()).is_none(),
        "audio/pcm kept beside /audio: {}",
        mcap["counts"]
    );
    std::fs::remove_dir_all(&out).ok();
}

/// The nodes started by the test around a hub of their own (the twin listens; the others and the
/// orchestrator connect), so that the orchestrator can die alone.
fn standalone_stack(port: u16, logs: &Path) -> Vec<Guard> {
    let hub = format!("tcp/127.0.0.1:{port}");
    let sim = [
        "--rig",
        "default",
        "--listen",
        &hub,
        "--realism",
        "ideal",
        "--seed",
        "1",
        "--pose-mm",
        "0",
        "--pose-deg",
        "0",
        "--height-mm",
        "0",
        "--registration-mm",
        "0",
    ];
    let mut nodes = vec![spawn_logged("sim-world", &sim, &logs.join("sim-world.log"))];
    std::thread::sleep(Duration::from_millis(500));
    for node in STANDALONE {
        nodes.push(start_node(node, &hub, logs));
    }
    nodes
}

/// The nodes of a standalone stack besides the twin, in start order.
const STANDALONE: [&str; 5] = ["vision-node", "audio-node", "planner-node", "arm-left", "arm-right"];

fn start_node(node: &str, hub: &str, logs: &Path) -> Guard {
    spawn_logged(node, &["--rig", "default", "--connect", hub], &logs.join(format!("{node}.log")))
}

/// `guqin perform` of `score` joining the stack at `hub`, to its end.
fn perform_joined(score: &str, hub: &str, out: &Path) -> std::process::Output {
    let score = scores().join(score);
    let args =
        ["perform", score.to_str().unwrap(), "--realism", "ideal", "--connect", hub, "--out", out.to_str().unwrap()];
    spawn("guqin", &args, &[]).output(Duration::from_secs(120))
}

fn all_correct(out: &Path) -> TrialMetrics {
    let t = metrics(out).trials.remove(0);
    assert_eq!((t.correct, t.extra), (25, 0), "{t:?}");
    t
}

#[test]
fn a_node_restarted_between_two_runs_rejoins_and_the_next_run_plays() {
    let _one = system_tests::one_stack();
    let (port, out) = (free_port(), tempdir("restart"));
    let mut nodes = standalone_stack(port, &out);
    let hub = format!("tcp/127.0.0.1:{port}");
    let o = perform_joined("cang-hai-xiao-h7.toml", &hub, &out.join("first"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    all_correct(&out.join("first"));
    // The left arm (the tactile gate) goes and comes back between the runs.
    let i = 1 + STANDALONE.iter().position(|n| *n == "arm-left").unwrap();
    let restarted = out.join("restarted");
    std::fs::create_dir_all(&restarted).unwrap();
    drop(std::mem::replace(&mut nodes[i], start_node("arm-left", &hub, &restarted)));
    let o = perform_joined("cang-hai-xiao-h7.toml", &hub, &out.join("second"));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let t = all_correct(&out.join("second"));
    assert_eq!(
        t.gate_latency_ms.as_ref().map(|g| g.count),
        Some(25),
        "every gate answered by the restarted arm: {t:?}"
    );
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn a_schedule_unfit_to_play_is_refused_by_both_arms_and_the_run_stops_naming_it() {
    let _one = system_tests::one_stack();
    let (port, out) = (free_port(), tempdir("refused"));
    let mut nodes = standalone_stack(port, &out);
    let hub = format!("tcp/127.0.0.1:{port}");
    let score = scores().join("cang-hai-xiao-h7.toml");
    let plan = spawn("guqin", &["plan", score.to_str().unwrap(), "--out", out.join("plan").to_str().unwrap()], &[])
        .output(Duration::from_secs(120));
    assert!(plan.status.success(), "{}", String::from_utf8_lossy(&plan.stderr));
    let good: Schedule = decode(&std::fs::read(out.join("plan/schedule.json")).unwrap()).unwrap();
    type Fault = fn(&mut Schedule);
    let faults: [(&str, Fault, &str); 3] = [
        ("empty", |s| s.left.q.clear(), "the left arm's trajectory: it has no samples"),
        ("nan", |s| s.right.q[100][2] = f64::NAN, "the right arm's trajectory: sample 100 joint 3 is NaN"),
        ("zero-rate", |s| s.right.rate_hz = 0.0, "the right arm's trajectory: its rate is 0 Hz"),
    ];
    let faulted = |n: usize, fault: Fault| {
        let mut s = Schedule { id: good.id + 1 + n as u64, ..good.clone() };
        fault(&mut s);
        s
    };

    // Put on the schedule key as they are: each node answers, refusing with the reason.
    let bus =
        Bus::observer(&BusArgs { rig: "default".into(), connect: vec![hub.clone()], ..BusArgs::default() }).unwrap();
    let acks = bus.subscribe::<ScheduleAck>(&bus.keys().ack_all()).unwrap();
    for (n, (name, fault, reason)) in faults.iter().enumerate() {
        let bad = faulted(n, *fault);
        let mut refused: Vec<Node> = Vec::new();
        let until = std::time::Instant::now() + Duration::from_secs(20);
        while refused.len() < 2 && std::time::Instant::now() < until {
            bus.put_reliable(&bus.keys().schedule(), &bad).unwrap();
            while let Some(a) = acks.recv_timeout(Duration::from_millis(300)) {
                let by_arm = matches!(a.node, Node::ArmLeft | Node::ArmRight) && !refused.contains(&a.node);
                if a.schedule_id == bad.id && by_arm {
                    assert_eq!(a.refused.as_deref().map(|r| r.starts_with(reason)), Some(true), "{name}: {a:?}");
                    refused.push(a.node);
                }
            }
        }
        assert_eq!(refused.len(), 2, "{name}: refused by both arms, not {refused:?}");
    }
    drop((acks, bus));

    // Given to `guqin perform`: it stops before the start, naming the reason (the nodes take
    // it window by window, so the orchestrator checks the whole first).
    for (n, (name, fault, reason)) in faults.iter().enumerate() {
        let file = out.join(format!("{name}.json"));
        std::fs::write(&file, encode(&faulted(n, *fault))).unwrap();
        let run = out.join(format!("run-{name}"));
        let args = [
            "perform",
            score.to_str().unwrap(),
            "--realism",
            "ideal",
            "--connect",
            &hub,
            "--schedule",
            file.to_str().unwrap(),
        ];
        let o = spawn("guqin", &[&args[..], &["--out", run.to_str().unwrap()]].concat(), &[])
            .output(Duration::from_secs(120));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {stderr}");
        let refused = format!("schedule {} refused by orchestrator ({reason}", good.id + 1 + n as u64);
        assert!(stderr.contains(&refused), "{name}: the reason in {stderr}");
    }

    // Nothing panicked, every node is still up, and the schedule as planned plays.
    let file = out.join("plan/schedule.json");
    let args = [
        "perform",
        score.to_str().unwrap(),
        "--realism",
        "ideal",
        "--connect",
        &hub,
        "--schedule",
        file.to_str().unwrap(),
    ];
    let o = spawn("guqin", &[&args[..], &["--out", out.join("good").to_str().unwrap()]].concat(), &[])
        .output(Duration::from_secs(120));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    all_correct(&out.join("good"));
    for (node, guard) in std::iter::once("sim-world").chain(STANDALONE).zip(&mut nodes) {
        assert!(guard.0.try_wait().unwrap().is_none(), "{node} still running");
        let log = std::fs::read_to_string(out.join(format!("{node}.log"))).unwrap();
        assert!(!log.contains("panicked"), "{node}: {log}");
    }
    std::fs::remove_dir_all(&out).ok();
}

/// Payloads that are not messages: empty, cut, not JSON, JSON of the wrong type or schema, bytes.
fn malformed(n: usize) -> Vec<u8> {
    match n % 7 {
        0 => Vec::new(),
        1 => b"{\"schema\":1,\"type\":\"perform_start\",\"run_id\":".to_vec(),
        2 => b"not json at all".to_vec(),
        3 => b"{\"schema\":1,\"type\":\"ping\",\"seq\":7}".to_vec(),
        4 => b"{\"schema\":99,\"type\":\"clock_tick\",\"seq\":1,\"t_ns\":1}".to_vec(),
        5 => b"{\"schema\":1,\"type\":\"arm_command\",\"q\":[1e999]}".to_vec(),
        _ => (0..64).map(|k| (k * 37 + n * 11) as u8).collect(),
    }
}

#[test]
fn a_storm_of_malformed_payloads_on_every_key_leaves_the_phrase_playing() {
    let _one = system_tests::one_stack();
    let (port, out) = (free_port(), tempdir("storm"));
    let _nodes = standalone_stack(port, &out);
    let hub = format!("tcp/127.0.0.1:{port}");
    let storm =
        Bus::observer(&BusArgs { rig: "default".into(), connect: vec![hub.clone()], ..BusArgs::default() }).unwrap();
    // Every key of the rig, wildcards filled in.
    let keys: Vec<String> = storm
        .keys()
        .table()
        .into_iter()
        .map(|(_, k)| k.replace("**", "x").replace('*', "arm-left"))
        .filter(|k| !k.ends_with("/x"))
        .collect();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sent = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let storming = {
        let (stop, sent, keys) = (stop.clone(), sent.clone(), keys.clone());
        std::thread::spawn(move || {
            let mut n = 0;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                for k in &keys {
                    let _ = storm.put_recorded(k, &malformed(n), n % 2 == 0);
                    n += 1;
                }
                sent.store(n, std::sync::atomic::Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(10));
            }
        })
    };
    let run = out.join("run");
    let o = perform_joined("cang-hai-xiao-h7.toml", &hub, &run);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    storming.join().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let t = all_correct(&run);
    let sent = sent.load(std::sync::atomic::Ordering::Relaxed);
    eprintln!(
        "{sent} malformed payloads on {} keys during the phrase; trial: onset RMSE {} ms, gated out {}",
        keys.len(),
        t.rmse_t_ms.unwrap_or(f64::NAN),
        t.gated_out
    );
    assert!(sent > 10 * keys.len(), "the storm blew: {sent}");
    assert_eq!((t.gated_out, t.safety_violations), (0, 0), "{t:?}");
    // The nodes said what they dropped, and the recording stays readable.
    let dropped: usize = STANDALONE
        .iter()
        .map(|n| {
            std::fs::read_to_string(out.join(format!("{n}.log")))
                .unwrap_or_default()
                .matches("dropped an undecodable message")
                .count()
        })
        .sum();
    assert!(dropped > 0, "no node reported a dropped message");
    let mcap = read_mcap(&run.join("session.mcap"), &[&Keys::new("default").unwrap().audio_event()]);
    let events = mcap["messages"].as_array().unwrap().iter().filter(|m| m["data"]["type"] == "acoustic_event").count();
    assert_eq!(events, 25, "every acoustic event recorded among the garbage");
    let kept: u64 = mcap["counts"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(t, _)| t.starts_with("/undecodable/"))
        .map(|(_, n)| n.as_u64().unwrap())
        .sum();
    eprintln!("{kept} undecodable payloads kept in the recording under /undecodable/");
    assert!(kept > 0, "what arrived is recorded: {}", mcap["counts"]);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn both_arms_stop_and_retract_when_the_orchestrator_vanishes() {
    let _one = system_tests::one_stack();
    let (port, out) = (free_port(), tempdir("kill-orchestrator"));
    let _nodes = standalone_stack(port, &out);
    let hub = format!("tcp/127.0.0.1:{port}");
    let observer =
        Bus::observer(&BusArgs { rig: "default".into(), connect: vec![hub.clone()], ..BusArgs::default() }).unwrap();
    let events = observer.subscribe::<ArmEvent>(&observer.keys().arm_event_all()).unwrap();
    let score = scores().join("cang-hai-xiao-h7.toml");
    let run = out.join("run");
    let guqin = spawn(
        "guqin",
        &["perform", score.to_str().unwrap(), "--realism", "ideal", "--connect", &hub, "--out", run.to_str().unwrap()],
        &[],
    );
    // The left arm's first phase is the sign that the phrase is under way.
    let started = std::iter::from_fn(|| events.recv_timeout(Duration::from_secs(90)))
        .find(|e| e.side == Side::Left && matches!(e.kind, ArmEventKind::Phase { .. }));
    assert!(started.is_some(), "the run never started");
    std::thread::sleep(INTO_PHRASE);
    let killed = kill(guqin.0.id() as i32);
    let mut stops = Vec::new();
    let mut retracted = Vec::new();
    while let Some(e) = events.recv_timeout(Duration::from_secs(10)) {
        match e.kind {
            ArmEventKind::SafetyStop { ref reason } => {
                eprintln!("{} arm: safety stop {:.1} ms after the kill ({reason})", e.side, (e.t_ns - killed).millis());
                stops.push((e.side, e.t_ns));
            }
            ArmEventKind::Retracted { after_ms } => {
                eprintln!(
                    "{} arm: off the strings {after_ms:.0} ms after its stop, {:.1} ms after the kill",
                    e.side,
                    (e.t_ns - killed).millis()
                );
                retracted.push((e.side, e.t_ns));
            }
            _ => {}
        }
        if retracted.len() == 2 {
            break;
        }
    }
    for side in [Side::Left, Side::Right] {
        let (_, t) = stops.iter().find(|(s, _)| *s == side).unwrap_or_else(|| panic!("{side} arm never stopped"));
        assert!(
            *t - killed < REACTION,
            "{side} arm stopped {} ms after the orchestrator vanished",
            (*t - killed).millis()
        );
        let (_, off) =
            retracted.iter().find(|(s, _)| *s == side).unwrap_or_else(|| panic!("{side} arm never retracted"));
        assert!(
            *off - killed < REACTION,
            "{side} arm off the strings {} ms after the orchestrator vanished",
            (*off - killed).millis()
        );
    }
    std::fs::remove_dir_all(&out).ok();
}
