//! The local stack: every node as a child process on explicit loopback endpoints, watched
//! until it is up, and stopped (SIGTERM, then SIGKILL) when the stack is dropped, also on error
//! or Ctrl-C. Children also die with the orchestrator (PR_SET_PDEATHSIG).

use std::fs::File;
use std::net::TcpListener;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use guqin_core::protocol::Node;
use transport::{AliveEvent, AliveWatch};

/// Free loopback ports, one per endpoint, held until the children take them.
pub fn free_ports(n: usize) -> anyhow::Result<Vec<u16>> {
    let listeners: Vec<TcpListener> =
        (0..n).map(|_| TcpListener::bind("127.0.0.1:0")).collect::<Result<_, _>>().context("finding free ports")?;
    listeners.iter().map(|l| Ok(l.local_addr()?.port())).collect()
}

/// A loopback address (127.x.y.z) on which the controllers' fixed ports (RTDE 30004, the
/// dashboard 29999, the primary interface 30001, Han's 10003) are all free.
pub fn free_loopback() -> anyhow::Result<std::net::Ipv4Addr> {
    let pid = std::process::id();
    for k in 0..200u32 {
        let n = pid.wrapping_mul(2_654_435_761).wrapping_add(k.wrapping_mul(40_503));
        let at = std::net::Ipv4Addr::new(127, 2 + (n % 250) as u8, (n >> 8) as u8, 1 + (n >> 16) as u8 % 250);
        let free = [30004, 29999, 30001, 10003].iter().all(|p| std::net::TcpListener::bind((at, *p)).is_ok());
        if free {
            return Ok(at);
        }
    }
    bail!("no loopback address with the controllers' ports free")
}

pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

struct Member {
    node: Node,
    child: Child,
    log: PathBuf,
}

pub struct Stack {
    members: Vec<Member>,
}

/// Where the node binaries are: beside this executable unless told otherwise.
pub fn bin_dir(explicit: Option<&Path>) -> anyhow::Result<PathBuf> {
    match explicit {
        Some(p) => Ok(p.to_owned()),
        None => Ok(std::env::current_exe()?.parent().context("executable has no directory")?.to_owned()),
    }
}

impl Stack {
    /// Starts `nodes`, each listening on its own port and connecting to `hub`.
    pub fn launch(
        nodes: &[Node],
        bins: &Path,
        hub: &str,
        rig: &str,
        extra: impl Fn(Node) -> Vec<String>,
        log_dir: &Path,
    ) -> anyhow::Result<Stack> {
        std::fs::create_dir_all(log_dir)?;
        let ports = free_ports(nodes.len())?;
        let mut stack = Stack { members: Vec::new() };
        for (node, port) in nodes.iter().zip(ports) {
            let exe = bins.join(node.binary());
            if !exe.exists() {
                bail!("{node}: binary {} not found (build with `cargo build --workspace`)", exe.display());
            }
            let log = log_dir.join(format!("{node}.log"));
            let out = File::create(&log)?;
            let mut cmd = Command::new(&exe);
            cmd.args(["--rig", rig, "--connect", hub, "--listen", &endpoint(port)])
                .args(extra(*node))
                .stdin(Stdio::null())
                .stdout(out.try_clone()?)
                .stderr(out);
            // SAFETY: prctl is async-signal-safe; it only asks the kernel to signal this child
            // when its parent dies.
            unsafe {
                cmd.pre_exec(|| {
                    libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                    Ok(())
                });
            }
            let child = cmd.spawn().with_context(|| format!("{node}: cannot start {}", exe.display()))?;
            stack.members.push(Member { node: *node, child, log });
        }
        Ok(stack)
    }

    /// A child that has exited, with its status and the end of its log.
    pub fn exited(&mut self) -> Option<(Node, String)> {
        self.members.iter_mut().find_map(|m| {
            let status = m.child.try_wait().ok().flatten()?;
            let tail = std::fs::read_to_string(&m.log).unwrap_or_default();
            // The error's own lines, not the backtrace a node prints after them.
            let error = tail.lines().take_while(|l| !l.starts_with("Stack backtrace:") && l.trim_start() != "0:");
            let error = error.take_while(|l| !l.trim_start().starts_with("0: "));
            let last: Vec<&str> = error.collect::<Vec<_>>().into_iter().rev().take(5).collect();
            let last: Vec<&str> = last.into_iter().rev().collect();
            Some((m.node, format!("{status}; last lines of {}:\n{}", m.log.display(), last.join("\n"))))
        })
    }

    fn stop(&mut self) {
        for m in &mut self.members {
            if m.child.try_wait().ok().flatten().is_none() {
                // SAFETY: sending a signal to our own child's pid.
                unsafe { libc::kill(m.child.id() as i32, libc::SIGTERM) };
            }
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        for m in &mut self.members {
            while m.child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
            if m.child.try_wait().ok().flatten().is_none() {
                let _ = m.child.kill();
                let _ = m.child.wait();
            }
        }
    }
}

impl Drop for Stack {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Waits until every node in `nodes` has its liveliness token up. A child that exits first, or
/// a node still missing at the deadline, is named in the error. Returns how long it took.
pub fn wait_alive(
    watch: &AliveWatch,
    nodes: &[Node],
    timeout: Duration,
    mut stack: Option<&mut Stack>,
    cancelled: &dyn Fn() -> bool,
) -> anyhow::Result<Duration> {
    let started = Instant::now();
    let deadline = started + timeout;
    let mut up: Vec<Node> = Vec::new();
    while nodes.iter().any(|n| !up.contains(n)) {
        if cancelled() {
            bail!("interrupted while waiting for the nodes");
        }
        if let Some((node, why)) = stack.as_deref_mut().and_then(Stack::exited) {
            bail!("{node} exited before it came up: {why}");
        }
        if Instant::now() > deadline {
            let missing: Vec<&str> = nodes.iter().filter(|n| !up.contains(n)).map(|n| n.name()).collect();
            bail!(
                "not up after {} s (waits.nodes_up_s in the rig file, or --node-timeout): {}",
                timeout.as_secs_f64(),
                missing.join(", ")
            );
        }
        match watch.recv_timeout(Duration::from_millis(100)) {
            Some(AliveEvent::Up(n)) if !up.contains(&n) => up.push(n),
            Some(AliveEvent::Gone(n)) => up.retain(|x| *x != n),
            _ => {}
        }
    }
    Ok(started.elapsed())
}
