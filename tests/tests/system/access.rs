//! Access control on a deployment's router: `guqin deploy` writes the configuration and fresh
//! credentials, `guqin router` runs it, and sessions log in as nodes (or fail to). Only the
//! orchestrator may start a performance, only each arm may command its own controller, and a
//! client without credentials can neither put nor subscribe.

use std::path::Path;
use std::time::{Duration, Instant};

use guqin_core::protocol::{Node, PerformStart, Side};
use system_tests::{Guard, free_port, spawn_logged, tempdir};
use transport::{Bus, BusArgs};

/// A router with the generated configuration on a free loopback port (TLS with the
/// certificates in `tls`), and its folder.
fn router(tag: &str, tls: Option<&Path>) -> (Guard, std::path::PathBuf, String) {
    let dir = tempdir(tag);
    let endpoint = format!("{}/127.0.0.1:{}", if tls.is_some() { "tls" } else { "tcp" }, free_port());
    let out = dir.to_str().unwrap();
    let mut args = vec!["deploy", "--router", &endpoint, "--listen", &endpoint, "--new-credentials", "--out", out];
    args.extend(tls.iter().flat_map(|t| ["--tls", t.to_str().unwrap()]));
    let (o, _) = system_tests::run("guqin", &args, Duration::from_secs(20));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (config, creds) = (dir.join("router.json5"), dir.join("credentials.txt"));
    let guard = spawn_logged(
        "guqin",
        &["router", "--config", config.to_str().unwrap(), "--credentials", creds.to_str().unwrap()],
        &dir.join("router.log"),
    );
    let port = endpoint.rsplit(':').next().unwrap();
    let deadline = Instant::now() + Duration::from_secs(15);
    while std::net::TcpStream::connect(format!("127.0.0.1:{port}")).is_err() {
        assert!(
            Instant::now() < deadline,
            "the router did not come up: {}",
            std::fs::read_to_string(dir.join("router.log")).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    (guard, dir, endpoint)
}

fn args(dir: &Path, credentials: Option<&Path>) -> BusArgs {
    BusArgs {
        rig: "default".into(),
        config: Some(dir.join("operator.json5")),
        credentials: credentials.map(Path::to_owned),
        ..BusArgs::default()
    }
}

/// Samples that reach `sub` within `wait`.
fn arrived(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    wait: Duration,
) -> usize {
    std::thread::sleep(wait);
    std::iter::from_fn(|| sub.try_recv().ok().flatten()).count()
}

/// Puts `msg` on `key` whatever the key carries: what the router lets through is the question
/// here, not what the key's message is.
fn put_any(bus: &Bus, key: &str, msg: &PerformStart) {
    bus.put_recorded(key, &guqin_core::protocol::encode(msg), false).unwrap();
}

#[test]
fn only_the_orchestrator_starts_only_each_arm_commands_its_controller_and_strangers_do_nothing() {
    let (_router, dir, _) = router("acl", None);
    let creds = dir.join("credentials.txt");
    let open =
        |node: Node| Bus::open(node, &args(&dir, Some(&creds))).unwrap_or_else(|e| panic!("{node} logs in: {e}"));
    let (arm_left, sim, orchestrator, audio, arm_right) =
        (open(Node::ArmLeft), open(Node::Sim), open(Node::Orchestrator), open(Node::Audio), open(Node::ArmRight));
    let keys = arm_left.keys().clone();
    let start = arm_left.subscribe_raw(&keys.perform_start(), 64).unwrap();
    let left_cmd = sim.subscribe_raw(&keys.sim_arm_cmd(Side::Left), 64).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let msg = PerformStart { run_id: "acl".into(), schedule_id: 1, epoch_ns: Default::default() };

    // The permitted puts arrive: the test can tell delivery from its absence.
    put_any(&orchestrator, &keys.perform_start(), &msg);
    put_any(&arm_left, &keys.sim_arm_cmd(Side::Left), &msg);
    assert_eq!(arrived(&start, Duration::from_millis(500)), 1, "the orchestrator starts a performance");
    assert_eq!(arrived(&left_cmd, Duration::ZERO), 1, "the left arm commands its controller");

    // Other logged-in nodes are refused at the router.
    put_any(&audio, &keys.perform_start(), &msg);
    put_any(&arm_right, &keys.perform_start(), &msg);
    put_any(&arm_right, &keys.sim_arm_cmd(Side::Left), &msg);
    put_any(&audio, &keys.sim_arm_cmd(Side::Left), &msg);
    assert_eq!(arrived(&start, Duration::from_millis(500)), 0, "only the orchestrator may put perform/start");
    assert_eq!(arrived(&left_cmd, Duration::ZERO), 0, "only the left arm may command the left controller");

    // Only the audio node says what was heard.
    let heard = orchestrator.subscribe_raw(&keys.audio_event(), 64).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    put_any(&sim, &keys.audio_event(), &msg);
    put_any(&arm_left, &keys.audio_event(), &msg);
    assert_eq!(arrived(&heard, Duration::from_millis(500)), 0, "only the audio node may put audio/event");
    put_any(&audio, &keys.audio_event(), &msg);
    assert_eq!(arrived(&heard, Duration::from_millis(500)), 1);

    // The monitor logs in read-only: it overhears, but its puts are dropped.
    let monitor = Bus::observer(&args(&dir, Some(&creds))).unwrap();
    let overheard = monitor.subscribe_raw(&keys.perform_start(), 64).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    put_any(&monitor, &keys.perform_start(), &msg);
    put_any(&monitor, &keys.sim_arm_cmd(Side::Left), &msg);
    put_any(&orchestrator, &keys.perform_start(), &msg);
    assert_eq!(arrived(&start, Duration::from_millis(500)), 1, "the monitor may not start a performance");
    // Its own put reaches its own subscriber inside its session, never the router.
    assert_eq!(arrived(&overheard, Duration::ZERO), 2, "the monitor hears the orchestrator's start");
    assert_eq!(arrived(&left_cmd, Duration::ZERO), 0, "the monitor may not command a controller");

    // Without credentials, or with a wrong password, no session at all; were one opened, its
    // puts and subscriptions would match no subject and be denied.
    let none = Bus::open(Node::Orchestrator, &args(&dir, None));
    let wrong = dir.join("wrong.txt");
    std::fs::write(&wrong, "orchestrator:not-the-password\n").unwrap();
    let forged = Bus::open(Node::Orchestrator, &args(&dir, Some(&wrong)));
    for (what, stranger) in [("no credentials", none), ("a wrong password", forged)] {
        let stranger = match stranger {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{what}: the router refused the session: {e}");
                continue;
            }
        };
        eprintln!("a session with {what} was opened; its traffic must still be dropped");
        let overheard = stranger.subscribe_raw(&keys.all(), 64).unwrap();
        stranger.put(&keys.perform_start(), &msg).unwrap();
        put_any(&stranger, &keys.sim_arm_cmd(Side::Left), &msg);
        put_any(&stranger, &keys.sim_arm_cmd(Side::Right), &msg);
        put_any(&orchestrator, &keys.perform_start(), &msg);
        assert_eq!(arrived(&start, Duration::from_millis(500)), 1, "{what}: only the orchestrator's start arrives");
        assert_eq!(arrived(&left_cmd, Duration::ZERO), 0, "{what}: the controller is not commanded");
        assert_eq!(arrived(&overheard, Duration::ZERO), 0, "{what}: nothing is overheard");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A certificate authority and the router's certificate for 127.0.0.1 (openssl), in `dir`.
fn certificates(dir: &Path) {
    let openssl = |args: &[&str]| {
        let o = std::process::Command::new("openssl").args(args).current_dir(dir).output().expect("openssl");
        assert!(o.status.success(), "openssl {}: {}", args.join(" "), String::from_utf8_lossy(&o.stderr));
    };
    let ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"];
    openssl(
        &[
            &["req", "-x509"][..],
            &ec,
            &["-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "1", "-subj", "/CN=guqin test CA"],
        ]
        .concat(),
    );
    openssl(
        &[&["req"][..], &ec, &["-keyout", "router-key.pem", "-out", "router.csr", "-subj", "/CN=127.0.0.1"]].concat(),
    );
    std::fs::write(dir.join("san.ext"), "subjectAltName=IP:127.0.0.1\nbasicConstraints=CA:FALSE\n").unwrap();
    openssl(&[
        "x509",
        "-req",
        "-in",
        "router.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca-key.pem",
        "-CAcreateserial",
        "-out",
        "router.pem",
        "-days",
        "1",
        "-extfile",
        "san.ext",
    ]);
}

#[test]
fn over_tls_the_same_rules_hold_and_plain_tcp_is_not_spoken() {
    let certs = tempdir("certs");
    certificates(&certs);
    let (_router, dir, endpoint) = router("tls", Some(&certs));
    let creds = dir.join("credentials.txt");
    let open = |node: Node| {
        Bus::open(node, &args(&dir, Some(&creds))).unwrap_or_else(|e| panic!("{node} logs in over TLS: {e}"))
    };
    let (arm_left, orchestrator, audio) = (open(Node::ArmLeft), open(Node::Orchestrator), open(Node::Audio));
    let keys = arm_left.keys().clone();
    let start = arm_left.subscribe_raw(&keys.perform_start(), 64).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let msg = PerformStart { run_id: "tls".into(), schedule_id: 1, epoch_ns: Default::default() };
    put_any(&orchestrator, &keys.perform_start(), &msg);
    put_any(&audio, &keys.perform_start(), &msg);
    assert_eq!(
        arrived(&start, Duration::from_millis(500)),
        1,
        "the orchestrator's start arrives over TLS, the audio node's does not"
    );
    // A client speaking plain TCP to the TLS port gets no session.
    let plain = BusArgs { connect: vec![endpoint.replace("tls/", "tcp/")], ..args(&dir, Some(&creds)) };
    let tcp = Bus::open(Node::Orchestrator, &plain);
    assert!(tcp.is_err(), "a plain TCP session on the TLS port");
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_dir_all(&certs).ok();
}

#[test]
fn the_shipped_configuration_is_what_guqin_deploy_writes() {
    let dir = tempdir("deploy");
    let (o, _) = system_tests::run("guqin", &["deploy", "--out", dir.to_str().unwrap()], Duration::from_secs(20));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    for f in ["router.json5", "operator.json5", "sensing.json5", "arm-left.json5", "arm-right.json5"] {
        let (a, b) = (std::fs::read_to_string(shipped.join(f)).unwrap(), std::fs::read_to_string(dir.join(f)).unwrap());
        assert_eq!(a, b, "config/{f} differs from `guqin deploy`'s: regenerate it");
    }
    std::fs::remove_dir_all(&dir).ok();
}
