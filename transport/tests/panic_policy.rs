//! A node's panic, in any thread, ends the process at once with status 101 and the panic's
//! message in its log. The test runs itself again as the panicking node.

use std::process::Command;

const CHILD: &str = "GUQIN_PANIC_POLICY_CHILD";

#[test]
fn a_panic_in_any_thread_of_a_node_exits_101_with_its_message_logged() {
    if std::env::var_os(CHILD).is_some() {
        transport::init_logging();
        transport::panic_policy("arm-left", true);
        let worker = std::thread::Builder::new().name("gate".into()).spawn(|| panic!("tactile lock lost")).unwrap();
        let _ = worker.join();
        // Never reached: the policy ends the process in the panicking thread.
        std::process::exit(0);
    }
    let me = std::env::current_exe().unwrap();
    let out = Command::new(me)
        .args(["--exact", "a_panic_in_any_thread_of_a_node_exits_101_with_its_message_logged", "--nocapture"])
        .env(CHILD, "1")
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(101), "{log}");
    assert!(log.contains("arm-left panicked: tactile lock lost"), "{log}");
    assert!(log.contains("thread=gate") && log.contains("panic_policy.rs"), "{log}");
}
