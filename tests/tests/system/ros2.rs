//! The performance seen from a ROS 2 machine: `guqin perform --ros2` on the loopback stack, and
//! a Python client with PyPI's eclipse-zenoh and rosbags only (no project code, no ROS 2) as the
//! ROS 2 router and its subscribers (`tests/python/ros2_client.py`): the graph's tokens, the keys'
//! type hashes, the attachments, the payloads, the joints against the twin's, the latched topics
//! for a late joiner; with Jazzy's hashes and with Humble's none.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use guqin_core::protocol::{Keys, Side};
use system_tests::{Guard, free_port, metrics, python_with_rosbags, registered_twin_bins, scores, spawn, tempdir};

/// What the ROS 2 side saw of one run of `score` (the client's report), and the run folder.
fn seen_from_ros2(
    score: &str,
    distro: &str,
    namespace: &str,
    domain: u32,
    bins: &Path,
) -> (serde_json::Value, PathBuf) {
    let out = tempdir(&format!("ros2-{distro}"));
    let (router, hub) = (format!("tcp/127.0.0.1:{}", free_port()), free_port());
    let keys = Keys::new("default").unwrap();
    let side =
        |s: Side| serde_json::json!({ "meas": keys.sim_arm_meas(s).as_str(), "state": keys.arm_state(s).as_str() });
    let keys = serde_json::json!({ "left": side(Side::Left), "right": side(Side::Right) }).to_string();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/ros2_client.py");
    let hub_endpoint = format!("tcp/127.0.0.1:{hub}");
    let domain_arg = domain.to_string();
    let client_log = out.join("ros2-client.log");
    let mut client = Guard(
        Command::new(python_with_rosbags())
            .arg(&script)
            .args([&router, &hub_endpoint, distro, namespace, &domain_arg, &keys])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&client_log).unwrap())
            .spawn()
            .unwrap(),
    );
    let (tx, rx) = mpsc::channel();
    let stdout = BufReader::new(client.0.stdout.take().unwrap());
    std::thread::spawn(move || stdout.lines().map_while(Result::ok).for_each(|l| drop(tx.send(l))));
    assert_eq!(rx.recv_timeout(Duration::from_secs(30)).as_deref(), Ok("ready"), "the ROS 2 router did not start");

    let score = scores().join(score);
    let hub_arg = hub.to_string();
    let args = [
        "perform",
        score.to_str().unwrap(),
        "--trials",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--port",
        &hub_arg,
        "--bin-dir",
        bins.to_str().unwrap(),
        "--ros2",
        "--ros2-router",
        &router,
        "--ros2-distro",
        distro,
        "--ros2-namespace",
        namespace,
        "--ros2-domain",
        &domain_arg,
    ];
    let perform = spawn("guqin", &args, &[]).output(Duration::from_secs(150));
    assert!(perform.status.success(), "perform --ros2 failed: {}", String::from_utf8_lossy(&perform.stderr));
    client.0.stdin.take().unwrap().write_all(b"done\n").unwrap();
    let seen = client.output(Duration::from_secs(60));
    let report = rx.recv_timeout(Duration::from_secs(5)).unwrap_or_default();
    eprintln!("{distro}: {report}");
    let log = std::fs::read_to_string(&client_log).unwrap_or_default();
    assert!(seen.status.success(), "the ROS 2 side: {report}\n{log}");
    (serde_json::from_str(&report).unwrap(), out)
}

#[test]
fn a_ros2_machine_sees_the_harmonic_phrase_in_rmw_zenohs_format() {
    let _one = system_tests::one_stack();
    let bins = registered_twin_bins("ros2-bins");
    let (jazzy, out) = seen_from_ros2("cang-hai-xiao-h7.toml", "jazzy", "/", 0, &bins);
    let t = &metrics(&out).trials[0];
    assert_eq!((t.events, t.correct, t.extra), (25, 25, 0), "{t:?}");
    let gate = t.gate_latency_ms.as_ref().expect("a gate latency per harmonic");
    eprintln!("with the bridge: gate p50 {} p99 {} ms over {}", gate.p50, gate.p99, gate.count);
    assert_eq!(jazzy["events"]["correct"], 25, "every scored event on /events: {}", jazzy["events"]);
    assert!(jazzy["events"]["commanded"].as_u64() >= Some(25), "{}", jazzy["events"]);
    std::fs::remove_dir_all(&out).ok();

    // Humble: the same topics, with no type hash anywhere (a short phrase shows it).
    let (humble, out) = seen_from_ros2("examples/stopped-line.toml", "humble", "/lab", 7, &bins);
    assert_eq!(humble["graph"].as_array().map(Vec::len), Some(6), "{humble}");
    std::fs::remove_dir_all(&out).ok();
    std::fs::remove_dir_all(&bins).ok();
}
