//! Helpers for the multi-process system tests in `tests/`: where the workspace binaries are,
//! children that are stopped when a test ends (also on failure), scratch folders and ports.

pub mod foxglove;
pub mod hosts;
pub mod piece;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Whether this run is `make soak` (`GUQIN_SOAK=1`): the tests with a full scale run at it.
pub fn soak() -> bool {
    std::env::var_os("GUQIN_SOAK").is_some_and(|v| v == "1")
}

/// `quick` in `make test`, `full` in `make soak`: the smallest scale that shows a behaviour, and
/// the scale that measures it.
pub fn at_scale<T>(quick: T, full: T) -> T {
    if soak() { full } else { quick }
}

/// One live stack at a time among the threads of one test process (`cargo test`). Under nextest
/// (`make test`) each test is a process of its own, and the test groups of
/// `.config/nextest.toml` say which may run beside which.
pub fn one_stack() -> std::sync::MutexGuard<'static, ()> {
    static STACK: Mutex<()> = Mutex::new(());
    STACK.lock().unwrap_or_else(|e| e.into_inner())
}

/// The directory with the workspace binaries (`target/<profile>`), beside the test's own.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).unwrap().to_owned();
    assert!(
        dir.join("guqin").exists(),
        "no guqin binary in {}: run `cargo build --workspace --bins` first (make test does)",
        dir.display()
    );
    dir
}

pub fn scores() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scores")
}

/// A fresh scratch folder, unique to this process and call.
pub fn tempdir(tag: &str) -> PathBuf {
    static COUNT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!("guqin-test-{}-{n}-{tag}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `metrics.json` of the run folder `out`, through its type.
pub fn metrics(out: &Path) -> run::Metrics {
    run::RunFolder::new(out).read_metrics().unwrap_or_else(|e| panic!("{e}"))
}

/// `trial-N-events.json` of the run folder `out`, through its type.
pub fn trial_events(out: &Path, trial: usize) -> run::TrialEvents {
    run::records::read(&run::RunFolder::new(out).trial_events(trial), "trial's events")
        .unwrap_or_else(|e| panic!("{e}"))
}

/// A TCP port free on loopback now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Stops the child (SIGTERM, then SIGKILL after 5 s) if the test ends before it does.
pub struct Guard(pub Child);

impl Guard {
    /// Waits for the child to end within `limit` and returns what it printed.
    pub fn output(mut self, limit: Duration) -> Output {
        let started = Instant::now();
        while self.0.try_wait().unwrap().is_none() {
            assert!(started.elapsed() < limit, "child still running after {limit:?}");
            std::thread::sleep(Duration::from_millis(100));
        }
        std::mem::replace(&mut self.0, Command::new("true").spawn().unwrap()).wait_with_output().unwrap()
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            // SIGTERM first so a parent stops its own children.
            unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
            let end = Instant::now() + Duration::from_secs(5);
            while self.0.try_wait().ok().flatten().is_none() && Instant::now() < end {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Stalls processes and all their descendants (SIGSTOP, then SIGCONT `stall` later) every
/// `every`, as a host that freezes whole would; every process is continued when this is dropped.
pub struct Stalls {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<usize>>,
}

impl Stalls {
    pub fn start(roots: &[u32], every: Duration, stall: Duration) -> Stalls {
        use std::sync::atomic::Ordering;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s = stop.clone();
        let roots = roots.to_vec();
        let thread = std::thread::spawn(move || {
            let mut count = 0;
            loop {
                let next = Instant::now() + every;
                while Instant::now() < next {
                    if s.load(Ordering::Relaxed) {
                        return count;
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
                let tree: Vec<i32> = roots.iter().flat_map(|r| process_tree(*r as i32)).collect();
                tree.iter().for_each(|pid| unsafe {
                    libc::kill(*pid, libc::SIGSTOP);
                });
                std::thread::sleep(stall);
                tree.iter().for_each(|pid| unsafe {
                    libc::kill(*pid, libc::SIGCONT);
                });
                count += 1;
            }
        });
        Stalls { stop, thread: Some(thread) }
    }

    /// Stops stalling; how many stalls there were.
    pub fn finish(mut self) -> usize {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread.take().map_or(0, |t| t.join().unwrap_or(0))
    }
}

impl Drop for Stalls {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// `root` and every process descended from it.
fn process_tree(root: i32) -> Vec<i32> {
    let mut tree = vec![root];
    let mut i = 0;
    while i < tree.len() {
        let tasks = std::fs::read_dir(format!("/proc/{}/task", tree[i])).into_iter().flatten().flatten();
        for task in tasks {
            let children = std::fs::read_to_string(task.path().join("children")).unwrap_or_default();
            tree.extend(children.split_whitespace().filter_map(|c| c.parse::<i32>().ok()));
        }
        i += 1;
    }
    tree
}

/// Starts a workspace binary with piped output.
pub fn spawn(bin: &str, args: &[&str], env: &[(&str, &Path)]) -> Guard {
    let mut c = Command::new(bin_dir().join(bin));
    c.args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    // A calibration `guqin calibrate` stores is found by every later run on the machine: each
    // child keeps its own (a fresh, empty one) unless the test hands it one.
    c.env(STATE_DIR_VAR, tempdir("state"));
    for (k, v) in env {
        c.env(k, v);
    }
    Guard(c.spawn().unwrap())
}

/// The variable that moves guqin's calibration store (`guqin_core::primitives::Store`).
pub const STATE_DIR_VAR: &str = guqin_core::primitives::STATE_DIR_VAR;

/// Starts a workspace binary with its output (both streams) into `log`.
pub fn spawn_logged(bin: &str, args: &[&str], log: &Path) -> Guard {
    let file = std::fs::File::create(log).unwrap();
    let mut c = Command::new(bin_dir().join(bin));
    c.args(args).stdin(Stdio::null()).stdout(file.try_clone().unwrap()).stderr(file);
    c.env(STATE_DIR_VAR, tempdir("state"));
    Guard(c.spawn().unwrap())
}

/// Runs a workspace binary to its end, killing it after `limit`.
pub fn run(bin: &str, args: &[&str], limit: Duration) -> (Output, Duration) {
    let started = Instant::now();
    let out = spawn(bin, args, &[]).output(limit);
    (out, started.elapsed())
}

/// A Python with the `mcap` and `mcap-protobuf-support` packages (PyPI), in a venv under ~/.cache
/// made on first use.
pub fn python_with_mcap() -> PathBuf {
    static READY: Mutex<Option<PathBuf>> = Mutex::new(None);
    python_venv(
        &READY,
        "guqin-test-venv",
        &["mcap", "mcap-protobuf-support"],
        "import mcap.reader, mcap_protobuf.decoder",
    )
}

/// A Python with a ROS 2 machine's view of Zenoh without ROS 2 (PyPI): `eclipse-zenoh` at the
/// project's Zenoh version, `rosbags` (ROS 2 type hashes and CDR) and `xxhash` (rmw_zenoh's
/// GIDs), in a venv under ~/.cache made on first use.
pub fn python_with_rosbags() -> PathBuf {
    static READY: Mutex<Option<PathBuf>> = Mutex::new(None);
    python_venv(
        &READY,
        "guqin-ros2-venv",
        &["eclipse-zenoh==1.10.2", "rosbags==0.11.9", "xxhash==4.1.0"],
        "import zenoh, zenoh.ext, rosbags.typesys, xxhash",
    )
}

/// The venv `~/.cache/NAME` with `packages` installed from PyPI on first use (while `check`, a
/// Python statement, fails in it), once a test process; its Python.
fn python_venv(ready: &Mutex<Option<PathBuf>>, name: &str, packages: &[&str], check: &str) -> PathBuf {
    let mut ready = ready.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = ready.as_ref() {
        return p.clone();
    }
    let home = std::env::var_os("HOME").map(PathBuf::from).unwrap_or_else(std::env::temp_dir);
    let venv = home.join(".cache").join(name);
    let python = venv.join("bin/python");
    let has = |py: &Path| Command::new(py).args(["-c", check]).status().is_ok_and(|s| s.success());
    if !has(&python) {
        let ok = Command::new("python3").args(["-m", "venv"]).arg(&venv).status().is_ok_and(|s| s.success())
            && Command::new(venv.join("bin/pip"))
                .args(["install", "--quiet"])
                .args(packages)
                .status()
                .is_ok_and(|s| s.success());
        assert!(ok && has(&python), "could not install the Python packages {packages:?} into {}", venv.display());
    }
    *ready = Some(python.clone());
    python
}

/// `session.mcap` as the Python `mcap` reader sees it: counts per topic, schema names, and the
/// messages of `topics` (`{topic, log_time, data}`).
pub fn read_mcap(path: &Path, topics: &[&str]) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/read_mcap.py");
    let out = Command::new(python_with_mcap()).arg(script).arg(path).args(topics).output().unwrap();
    assert!(out.status.success(), "reading {}: {}", path.display(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The pid of a running workspace binary whose command line contains `marker`.
pub fn pid_of(binary: &str, marker: &str) -> Option<i32> {
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: i32 = e.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<String> = cmdline.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        let is_binary = args.first().is_some_and(|a| Path::new(a).file_name().is_some_and(|n| n == binary));
        (is_binary && args.iter().any(|a| a.contains(marker))).then_some(pid)
    })
}

/// A Python with ur_rtde (PyPI `ur-rtde`, Universal Robots' RTDE client library by SDU
/// Robotics), in a venv under ~/.cache made on first use.
pub fn python_with_ur_rtde() -> PathBuf {
    static READY: Mutex<Option<PathBuf>> = Mutex::new(None);
    python_venv(&READY, "guqin-ur-rtde-venv", &["ur-rtde==1.6.5"], "import rtde_receive")
}

/// A loopback address of this test's own (127.x.y.z) on which the robot controllers' fixed
/// ports (RTDE 30004, dashboard 29999, primary 30001, Han's 10003) are free.
pub fn controller_address() -> std::net::Ipv4Addr {
    static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    loop {
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let pid = std::process::id();
        let at = std::net::Ipv4Addr::new(127, 3 + (pid % 200) as u8, (pid / 200 % 250) as u8, 2 + (n % 250) as u8);
        if [30004, 29999, 30001, 10003].iter().all(|p| std::net::TcpListener::bind((at, *p)).is_ok()) {
            return at;
        }
    }
}

/// Waits until `path` holds `text` (a log line, say), up to `limit`.
pub fn wait_for_text(path: &Path, text: &str, limit: Duration) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if std::fs::read_to_string(path).is_ok_and(|s| s.contains(text)) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

/// The DOM of a page after headless Chromium has loaded it and run its scripts.
pub fn render_headless(page: &Path) -> String {
    let url = format!("file://{}", page.canonicalize().unwrap().display());
    // The DOM is larger than a pipe holds: it goes to a file, read once chromium is done.
    let dom = page.with_extension("dom.html");
    let mut c = Command::new("chromium");
    c.args(["--headless", "--no-sandbox", "--disable-gpu", "--dump-dom", &url])
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&dom).unwrap())
        .stderr(Stdio::null());
    let status = Guard(c.spawn().expect("chromium (scripts/install-deps.sh installs it)"))
        .output(Duration::from_secs(60))
        .status;
    assert!(status.success(), "chromium exited with {status}");
    std::fs::read_to_string(&dom).unwrap()
}

/// How a test bin folder differs from the real one for one node.
pub enum Swap<'a> {
    /// Not there.
    Missing(&'a str),
    /// A program that fails at once.
    Broken(&'a str),
    /// The real node with these arguments first (before a subcommand such as `sim-world render`).
    Extra(&'a str, &'a str),
    /// The real node, but the `k`-th time it is started (from 1) it fails at once.
    FailsOnStart(&'a str, usize),
}

/// A bin folder with every node of the build, one of them swapped.
pub fn bins_with(tag: &str, swap: Swap) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempdir(tag);
    let script = |node: &str, body: String| {
        std::fs::write(dir.join(node), format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(dir.join(node), std::fs::Permissions::from_mode(0o755)).unwrap();
    };
    for node in ["guqin", "sim-world", "vision-node", "audio-node", "planner-node", "arm-left", "arm-right"] {
        match swap {
            Swap::Missing(n) if n == node => {}
            Swap::Broken(n) if n == node => script(node, "echo 'cannot open the controller' >&2\nexit 3".into()),
            Swap::Extra(n, args) if n == node => {
                script(node, format!("exec '{}' {args} \"$@\"", bin_dir().join(node).display()))
            }
            Swap::FailsOnStart(n, k) if n == node => {
                let count = dir.join(format!(".{node}.starts"));
                script(
                    node,
                    format!(
                        "n=$(( $(cat '{c}' 2>/dev/null || echo 0) + 1 ))\necho $n > '{c}'\n\
                         [ $n -eq {k} ] && {{ echo 'the controller dropped out' >&2; exit 3; }}\n\
                         exec '{}' \"$@\"",
                        bin_dir().join(node).display(),
                        c = count.display()
                    ),
                )
            }
            _ => std::os::unix::fs::symlink(bin_dir().join(node), dir.join(node)).unwrap(),
        }
    }
    dir
}

/// A bin folder whose twin registers its arms exactly (`sim-world --registration-mm 0`): for
/// the tests of the pipeline's mechanics. With the default registration error a stroke may
/// reach too deep (catching a neighbour) or the left hand rest too lightly to open the gate
/// until calibration takes the error out, which the calibration tests cover.
pub fn registered_twin_bins(tag: &str) -> PathBuf {
    bins_with(tag, Swap::Extra("sim-world", "--registration-mm 0"))
}

/// The music21 version whose corpus tests/corpus/musicxml/manifest.csv lists.
pub const MUSIC21_VERSION: &str = "10.5.1";

/// A Python with the `music21` package (PyPI, [`MUSIC21_VERSION`]: its corpus of MusicXML files
/// written by notation programs, and its reading of them), in a venv under ~/.cache made on
/// first use.
pub fn python_with_music21() -> PathBuf {
    static READY: Mutex<Option<PathBuf>> = Mutex::new(None);
    let check = format!("import music21, sys; sys.exit(music21.__version__ != '{MUSIC21_VERSION}')");
    python_venv(&READY, "guqin-music21-venv", &[&format!("music21=={MUSIC21_VERSION}")], &check)
}
