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
        "--realism",
        "ideal",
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

/// The gate's latency with the bridge on against off, side by side: runs of the H7 phrase in
/// turn (off, on, off, on), each of two trials, the bridge joining a ROS 2 router this test
/// opens on loopback with a subscriber to every key (so that every sample goes out). A
/// measurement (`bench/ros2.sh`), not a bound: the figures go in the book's measurements.
#[test]
#[ignore]
fn the_ros2_bridge_on_against_off_gate_latency() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use zenoh::Wait;
    let _one = system_tests::one_stack();
    let bins = registered_twin_bins("ros2-bench-bins");
    let score = scores().join("cang-hai-xiao-h7.toml");
    let router = format!("tcp/127.0.0.1:{}", free_port());
    let mut c = zenoh::Config::default();
    for (key, value) in [
        ("mode", r#""router""#.to_owned()),
        ("listen/endpoints", format!("[{router:?}]")),
        ("scouting/multicast/enabled", "false".to_owned()),
        ("timestamping/enabled", r#"{ "router": true, "peer": true, "client": true }"#.to_owned()),
    ] {
        c.insert_json5(key, &value).unwrap();
    }
    let ros = zenoh::open(c).wait().expect("the ROS 2 router opens");
    let received = Arc::new(AtomicUsize::new(0));
    let counter = received.clone();
    let _all = ros
        .declare_subscriber("**")
        .callback(move |_| {
            counter.fetch_add(1, Ordering::Relaxed);
        })
        .wait()
        .unwrap();
    for round in 0..4 {
        let bridged = round % 2 == 1;
        let out = tempdir("ros2-bench");
        let hub = free_port().to_string();
        let mut args = vec!["perform", score.to_str().unwrap(), "--trials", "2", "--out", out.to_str().unwrap()];
        args.extend(["--realism", "ideal", "--port", &hub, "--bin-dir", bins.to_str().unwrap()]);
        if bridged {
            args.extend(["--ros2", "--ros2-router", &router]);
        }
        let before = received.load(Ordering::Relaxed);
        let o = spawn("guqin", &args, &[]).output(Duration::from_secs(200));
        assert!(o.status.success(), "perform: {}", String::from_utf8_lossy(&o.stderr));
        for t in &metrics(&out).trials {
            let (g, r) = (t.gate_latency_ms.as_ref().unwrap(), t.query_rtt_ms.as_ref().unwrap());
            eprintln!(
                "bridge {} run {} trial {}: {}/25 correct, {} extra, gate p50 {:.2} p99 {:.2} ms, raw query p50 {:.2} ms",
                if bridged { "on " } else { "off" },
                round + 1,
                t.trial,
                t.correct,
                t.extra,
                g.p50,
                g.p99,
                r.p50
            );
        }
        eprintln!(
            "bridge {} run {}: {} samples at the ROS 2 router",
            if bridged { "on " } else { "off" },
            round + 1,
            received.load(Ordering::Relaxed) - before
        );
        std::fs::remove_dir_all(&out).ok();
    }
    ros.close().wait().ok();
    std::fs::remove_dir_all(&bins).ok();
}

/// An IPv4 address of this host off loopback: a session that connects to it reaches a router
/// through that interface, as a session from another host does.
fn off_loopback_ipv4() -> Option<std::net::Ipv4Addr> {
    let mut list: *mut libc::ifaddrs = std::ptr::null_mut();
    // SAFETY: getifaddrs fills `list`, which is read only while it lives and freed once.
    if unsafe { libc::getifaddrs(&mut list) } != 0 {
        return None;
    }
    let (mut at, mut found) = (list, None);
    while !at.is_null() && found.is_none() {
        // SAFETY: `at` is an entry of the live list; its address, when set, is a sockaddr of
        // its family.
        let entry = unsafe { &*at };
        let up = entry.ifa_flags & libc::IFF_UP as u32 != 0;
        if up && !entry.ifa_addr.is_null() && i32::from(unsafe { (*entry.ifa_addr).sa_family }) == libc::AF_INET {
            let ip = unsafe { &*entry.ifa_addr.cast::<libc::sockaddr_in>() }.sin_addr.s_addr;
            found = Some(std::net::Ipv4Addr::from(u32::from_be(ip))).filter(|ip| !ip.is_loopback());
        }
        at = entry.ifa_next;
    }
    // SAFETY: the list getifaddrs returned, freed once.
    unsafe { libc::freeifaddrs(list) };
    found
}

/// The keys that reach `seen` within `wait`, emptying it.
fn arrived(seen: &std::sync::Mutex<Vec<String>>, wait: Duration) -> Vec<String> {
    std::thread::sleep(wait);
    std::mem::take(&mut *seen.lock().unwrap())
}

/// The access control the deployment chapter gives the ROS 2 machine's router
/// (`config/ros2-router-acl.json5`, as it is) on a router of its own: the bridge, joining from
/// off loopback with its fixed Zenoh id (`config/ros2-bridge.json5`), gets its six topics, its
/// graph tokens and its latched topics' caches through to a ROS 2 node on loopback; from the
/// same session a rig key, another ROS topic, another node's token and a queryable of its own
/// choosing are stopped, and a session with another id gets nothing through at all.
#[test]
fn the_ros2_routers_access_control_lets_the_bridges_keys_through_and_nothing_else() {
    use ros2_bridge::{Bridge, Header, JointState, Log, LogLevel, Qos, Settings, StringMsg, TfMessage, Time};
    use std::sync::{Arc, Mutex};
    use zenoh::Wait;
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    let (acl, bridge_config) = (config.join("ros2-router-acl.json5"), config.join("ros2-bridge.json5"));
    let lan = off_loopback_ipv4().expect("an IPv4 interface besides loopback, which the rules tell the bridge by");
    let dir = tempdir("ros2-acl");
    let port = free_port();
    let (local, remote) = (format!("tcp/127.0.0.1:{port}"), format!("tcp/{lan}:{port}"));
    let log = dir.join("router.log");
    let args = ["router", "--config", acl.to_str().unwrap(), "--listen", &local, "--listen", &remote];
    let _router = system_tests::spawn_logged("guqin", &args, &log);
    let deadline = std::time::Instant::now() + Duration::from_secs(15);
    for addr in [format!("127.0.0.1:{port}"), format!("{lan}:{port}")] {
        while std::net::TcpStream::connect(&addr).is_err() {
            let up = std::time::Instant::now() < deadline;
            assert!(up, "the router did not come up: {}", std::fs::read_to_string(&log).unwrap_or_default());
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    let client = |endpoint: &str, id: Option<&Path>| {
        let mut c = id.map_or_else(zenoh::Config::default, |p| zenoh::Config::from_file(p).unwrap());
        c.insert_json5("mode", r#""client""#).unwrap();
        c.insert_json5("connect/endpoints", &format!("[{endpoint:?}]")).unwrap();
        c.insert_json5("scouting/multicast/enabled", "false").unwrap();
        zenoh::open(c).wait().unwrap()
    };
    let tokens = |s: &zenoh::Session, ke: &str| -> Vec<String> {
        let replies = s.liveliness().get(ke).timeout(Duration::from_secs(2)).wait().unwrap();
        replies.iter().filter_map(|r| r.result().ok().map(|s| s.key_expr().to_string())).collect()
    };
    let replies = |s: &zenoh::Session, ke: &str| -> Vec<(String, Vec<u8>)> {
        let any = zenoh::query::ReplyKeyExpr::Any;
        let replies = s.get(ke).accept_replies(any).timeout(Duration::from_secs(2)).wait().unwrap();
        replies
            .iter()
            .filter_map(|r| r.result().ok().map(|s| (s.key_expr().to_string(), s.payload().to_bytes().to_vec())))
            .collect()
    };

    // The bridge, as `guqin perform --ros2 --ros2-config config/ros2-bridge.json5` opens it.
    let settings =
        Settings { router: vec![remote.clone()], config: Some(bridge_config.clone()), ..Settings::default() };
    let mut bridge = Bridge::open(&settings).expect("the bridge joins the router");
    let volatile = Qos { transient_local: false, depth: 10 };
    let latched = Qos { transient_local: true, depth: 1 };
    let mut joints = bridge.publisher::<JointState>("joint_states", volatile).unwrap();
    let mut tf = bridge.publisher::<TfMessage>("tf", volatile).unwrap();
    let mut tf_static = bridge.publisher::<TfMessage>("tf_static", latched).unwrap();
    let mut robot = bridge.publisher::<StringMsg>("robot_description", latched).unwrap();
    let mut rosout = bridge.publisher::<Log>("rosout", volatile).unwrap();
    let mut events = bridge.publisher::<StringMsg>("events", volatile).unwrap();
    let topics: Vec<String> =
        [joints.key(), tf.key(), tf_static.key(), robot.key(), rosout.key(), events.key()].map(str::to_owned).into();

    // A ROS 2 node on the router's host, subscribed to the bridge's topics and to others.
    let ros = client(&local, None);
    let rig_key = guqin_core::protocol::Keys::new("default").unwrap().arm_state(Side::Left).as_str().to_owned();
    let cmd_vel = format!("0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_{}", "0".repeat(64));
    let seen = Arc::new(Mutex::new(Vec::new()));
    let subscribers: Vec<_> = topics
        .iter()
        .map(String::as_str)
        .chain(["guqin/**", "0/cmd_vel/**"])
        .map(|ke| {
            let seen = seen.clone();
            let put = move |s: zenoh::sample::Sample| seen.lock().unwrap().push(s.key_expr().to_string());
            ros.declare_subscriber(ke).callback(put).wait().unwrap()
        })
        .collect();
    std::thread::sleep(Duration::from_secs(1));

    let stamp = Time::from_unix_ns(ros2_bridge::unix_now_ns());
    let header = Header { stamp, frame_id: String::new() };
    joints
        .publish(&JointState { header: header.clone(), name: vec!["right_joint1".into()], position: vec![0.5] })
        .unwrap();
    tf.publish(&TfMessage::default()).unwrap();
    tf_static.publish(&TfMessage::default()).unwrap();
    robot.publish(&StringMsg { data: "<robot name=\"guqin\"/>".into() }).unwrap();
    let line = Log {
        stamp,
        level: LogLevel::Info,
        name: "guqin".into(),
        msg: "acl".into(),
        file: String::new(),
        function: String::new(),
        line: 0,
    };
    rosout.publish(&line).unwrap();
    events.publish(&StringMsg { data: "{}".into() }).unwrap();
    let mut got = arrived(&seen, Duration::from_secs(1));
    got.sort();
    let mut want = topics.clone();
    want.sort();
    assert_eq!(got, want, "each of the bridge's topics arrives once");

    // Its graph: the node and its six publishers, and the caches' tokens; a late joiner's query
    // of a latched topic is answered from the cache, on the topic's key.
    let zid = "6775716e00000001";
    let graph = tokens(&ros, "@ros2_lv/**");
    assert_eq!(graph.len(), 7, "{graph:?}");
    assert!(graph.iter().all(|t| t.starts_with(&format!("@ros2_lv/0/{zid}/"))), "{graph:?}");
    for latched in [&topics[2], &topics[3]] {
        let cache = tokens(&ros, &format!("{latched}/@adv/**"));
        assert_eq!(cache, [format!("{latched}/@adv/pub/{zid}/uhlc/_")]);
        let kept = replies(&ros, &format!("{latched}/@adv/**"));
        assert_eq!(kept.iter().map(|(k, _)| k).collect::<Vec<_>>(), [latched], "{latched}'s cache");
    }
    drop((joints, tf, tf_static, robot, rosout, events));
    bridge.close();
    std::thread::sleep(Duration::from_millis(500));
    assert!(tokens(&ros, "@ros2_lv/**").is_empty(), "the bridge's tokens go with it");

    // The same id, other keys: stopped; its own topic still arrives after them.
    let same = client(&remote, Some(&bridge_config));
    assert_eq!(same.zid().to_string(), zid);
    same.put(&rig_key, "rig").wait().unwrap();
    same.put(&cmd_vel, "twist").wait().unwrap();
    let impostor = same.liveliness().declare_token("@ros2_lv/0/1234abcd/0/0/NN/%/%/impostor").wait().unwrap();
    let cache = format!("{rig_key}/@adv/pub/{zid}/uhlc/_");
    let queryable =
        same.declare_queryable(&cache).callback(|q| drop(q.reply(q.key_expr().clone(), "kept").wait())).wait();
    std::thread::sleep(Duration::from_millis(500));
    same.put(&topics[0], "joints").wait().unwrap();
    assert_eq!(arrived(&seen, Duration::from_secs(1)), [topics[0].clone()], "only the bridge's own topic");
    assert!(tokens(&ros, "@ros2_lv/**").is_empty(), "another node's token");
    assert!(replies(&ros, &format!("{rig_key}/@adv/**")).is_empty(), "a queryable on a rig key");
    drop((impostor, queryable));
    same.close().wait().unwrap();

    // Another id off loopback: nothing, not even the bridge's topics. The same puts from the
    // ROS host itself arrive: the subject decides, not the key.
    let stranger = client(&remote, None);
    let token = stranger.liveliness().declare_token(format!("@ros2_lv/0/{}/0/0/NN/%/%/guqin", stranger.zid())).wait();
    std::thread::sleep(Duration::from_millis(500));
    for key in [&topics[0], &topics[1], &rig_key] {
        stranger.put(key, "stranger").wait().unwrap();
    }
    assert_eq!(arrived(&seen, Duration::from_secs(1)), Vec::<String>::new(), "a stranger's puts");
    assert!(tokens(&ros, "@ros2_lv/**").is_empty(), "a stranger's token");
    drop(token);
    stranger.close().wait().unwrap();
    let neighbour = client(&local, None);
    std::thread::sleep(Duration::from_millis(500));
    for key in [&topics[0], &rig_key, &cmd_vel] {
        neighbour.put(key, "ros").wait().unwrap();
    }
    assert_eq!(arrived(&seen, Duration::from_secs(1)), [&topics[0], &rig_key, &cmd_vel].map(String::clone));
    neighbour.close().wait().unwrap();
    drop(subscribers);
    ros.close().wait().unwrap();
    std::fs::remove_dir_all(&dir).ok();
}
