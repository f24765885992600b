//! The system across hosts: four network namespaces made by the test (operator, sensing, left
//! arm, right arm), each on its own address behind a bridge, running the deployment `guqin
//! deploy` writes (a router with authentication and access control on the operator's host,
//! every node a client logging in with its own name). Needs root; skipped with a message
//! otherwise.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use guqin_core::clock::{Clock, MonotonicClock};
use guqin_core::protocol::{ArmEvent, ArmEventKind, Side};
use serde_json::Value;
use system_tests::hosts::{Hosts, unavailable};
use system_tests::{Guard, metrics, read_mcap, scores, tempdir, wait_for_text};

const HOSTS: [&str; 4] = ["operator", "sensing", "left", "right"];

/// The deployment's files and every node, up.
struct Deployment {
    dir: PathBuf,
    _nodes: Vec<Guard>,
    hosts: Hosts,
}

impl Deployment {
    fn start(tag: &str) -> Option<Deployment> {
        if let Some(why) = unavailable() {
            eprintln!("SKIPPED: the multi-host test needs network namespaces ({why}); run the tests as root");
            return None;
        }
        let hosts = Hosts::new(&HOSTS);
        let dir = tempdir(tag);
        let router = format!("tcp/{}:7447", Hosts::address(0));
        let config = dir.join("config");
        let (o, _) = system_tests::run(
            "guqin",
            &[
                "deploy",
                "--router",
                &router,
                "--listen",
                &router,
                "--new-credentials",
                "--out",
                config.to_str().unwrap(),
            ],
            Duration::from_secs(20),
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let path = |f: &str| config.join(f).to_string_lossy().into_owned();
        let creds = path("credentials.txt");
        let log = |n: &str| dir.join(format!("{n}.log"));
        let mut nodes = vec![hosts.spawn(
            "operator",
            "guqin",
            &["router", "--config", &path("router.json5"), "--credentials", &creds],
            &log("router"),
        )];
        assert!(wait_for_text(&log("router"), "router", Duration::from_secs(15)), "the router did not come up");
        let node = |host: &str, role: &str, bin: &str, extra: &[&str]| {
            let cfg = path(&format!("{role}.json5"));
            let mut args = vec!["--config", cfg.as_str(), "--credentials", creds.as_str()];
            args.extend(extra);
            hosts.spawn(host, bin, &args, &log(bin))
        };
        // The arms registered exactly, as in the loopback tests of the pipeline's mechanics.
        nodes.push(node(
            "sensing",
            "sensing",
            "sim-world",
            &["--realism", "ideal", "--seed", "1", "--registration-mm", "0"],
        ));
        nodes.push(node("sensing", "sensing", "vision-node", &[]));
        nodes.push(node("sensing", "sensing", "audio-node", &[]));
        nodes.push(node("operator", "operator", "planner-node", &[]));
        nodes.push(node("left", "arm-left", "arm-left", &[]));
        nodes.push(node("right", "arm-right", "arm-right", &[]));
        Some(Deployment { dir, _nodes: nodes, hosts })
    }

    /// `guqin perform` on the operator's host.
    fn perform(&self, score: &Path, trials: usize, out: &Path) -> Guard {
        let (cfg, creds) = (self.dir.join("config/operator.json5"), self.dir.join("config/credentials.txt"));
        let trials = trials.to_string();
        let args = [
            "perform",
            score.to_str().unwrap(),
            "--realism",
            "ideal",
            "--config",
            cfg.to_str().unwrap(),
            "--credentials",
            creds.to_str().unwrap(),
            "--trials",
            &trials,
            "--out",
            out.to_str().unwrap(),
        ];
        self.hosts.spawn("operator", "guqin", &args, &self.dir.join("guqin.log"))
    }

    fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("guqin.log")).unwrap_or_default()
    }
}

#[test]
fn the_open_phrase_plays_across_four_hosts_as_on_loopback() {
    let _one = system_tests::one_stack();
    let Some(d) = Deployment::start("hosts") else { return };
    let out = d.dir.join("run");
    let o = d.perform(&scores().join("cang-hai-xiao-open.toml"), 2, &out).output(Duration::from_secs(180));
    assert!(o.status.success(), "{}", d.log());
    let m = metrics(&out);
    for t in &m.trials {
        assert_eq!((t.correct, t.extra, t.gated_out), (25, 0, 0), "{t:?}");
        let rmse = t.rmse_t_ms.unwrap();
        assert!(rmse < 10.0, "onset RMSE {rmse} ms");
        eprintln!(
            "across hosts: trial {}: 25/25, onset RMSE {rmse:.2} ms, audio events {} ms late (p50)",
            t.trial,
            t.audio_event_latency_ms.as_ref().map_or(f64::NAN, |l| l.p50)
        );
    }
    std::fs::remove_dir_all(&d.dir).ok();
}

#[test]
fn a_host_whose_link_goes_down_mid_phrase_is_cut_off_and_both_arms_stop() {
    let _one = system_tests::one_stack();
    let Some(d) = Deployment::start("link-down") else { return };
    let out = d.dir.join("run");
    let guqin = d.perform(&scores().join("cang-hai-xiao-h7.toml"), 1, &out);
    let deadline = Instant::now() + Duration::from_secs(120);
    while !d.log().contains("[trial 1/1] event  5") {
        assert!(Instant::now() < deadline, "the run never got going: {}", d.log());
        std::thread::sleep(Duration::from_millis(50));
    }
    let down = MonotonicClock.now().0;
    d.hosts.link("right", false);
    let o = guqin.output(Duration::from_secs(60));
    assert!(!o.status.success(), "the run went on without the right arm: {}", d.log());
    assert!(d.log().contains("arm-right fell silent mid-phrase"), "{}", d.log());
    let abort: run::records::Abort = run::records::read(&out.join("abort.json"), "abort").unwrap();
    assert_eq!(abort.node.as_deref(), Some("arm-right"), "{abort:?}");

    // The right arm, alone, stopped on its own watchdog; the left arm on the abort.
    let right_log = std::fs::read_to_string(d.dir.join("arm-right.log")).unwrap();
    assert!(right_log.contains("clock ticks stopped"), "{right_log}");
    let k = guqin_core::protocol::Keys::new("default").unwrap();
    let (abort_key, left_events, right_state) =
        (k.perform_abort().to_string(), k.arm_event(Side::Left).to_string(), k.arm_state(Side::Right).to_string());
    let mcap = read_mcap(&out.join("session.mcap"), &[&abort_key, &left_events, &right_state]);
    let at = |topic: &str| -> Vec<(i64, Value)> {
        mcap["messages"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| m["topic"] == topic)
            .map(|m| (m["log_time"].as_i64().unwrap(), m["data"].clone()))
            .collect()
    };
    let aborted = at(&abort_key).first().expect("the abort is recorded").0;
    let left_stop = at(&left_events).into_iter().find(|(_, e)| {
        matches!(serde_json::from_value::<ArmEvent>(e.clone()).map(|e| e.kind), Ok(ArmEventKind::SafetyStop { .. }))
    });
    eprintln!(
        "link down -> abort {:.1} ms, -> left arm stop {:?} ms",
        (aborted - down) as f64 / 1e6,
        left_stop.as_ref().map(|(t, _)| (t - down) / 1_000_000)
    );
    assert!(aborted - down < 300_000_000, "aborted {} ms after the link went down", (aborted - down) / 1_000_000);
    let (stopped, _) = left_stop.expect("the left arm stopped");
    assert!(
        stopped - down < 300_000_000,
        "the left arm stopped {} ms after the link went down",
        (stopped - down) / 1_000_000
    );
    // Nothing from before the fault is lost: the right arm's states arrive without a hole up
    // to the moment its link went (a hole in their own stamps: a stall of the host delays them,
    // it does not lose them).
    let states = at(&right_state);
    let before: Vec<i64> = states.iter().filter(|(t, _)| *t < down).map(|(_, s)| s["t_ns"].as_i64().unwrap()).collect();
    let gap = before.windows(2).map(|w| w[1] - w[0]).max().unwrap();
    assert!(gap < 100_000_000, "a {} ms hole in the right arm's states before the fault", gap / 1_000_000);
    assert!(down - states.last().unwrap().0 < 100_000_000);
    std::fs::remove_dir_all(&d.dir).ok();
}
