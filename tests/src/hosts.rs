//! Hosts on one machine: a network namespace per host, each with one veth link to a bridge in a
//! switch namespace of its own, all on 10.77.0.0/24 inside the namespaces (the machine's own
//! network is untouched, and a second run makes namespaces of other names). Needs root.

use std::path::Path;
use std::process::{Command, Stdio};

use crate::Guard;

/// The hosts of one test; dropping it deletes their namespaces (and with them the links).
pub struct Hosts {
    prefix: String,
    names: Vec<String>,
}

/// Why the namespaces cannot be made here, if they cannot.
pub fn unavailable() -> Option<String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Some("not root".into());
    }
    match Command::new("ip").arg("-V").output() {
        Ok(o) if o.status.success() => None,
        _ => Some("no `ip` (iproute2)".into()),
    }
}

fn ip(args: &[&str]) {
    let o = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("ip {}: {e}", args.join(" ")));
    assert!(o.status.success(), "ip {}: {}", args.join(" "), String::from_utf8_lossy(&o.stderr));
}

impl Hosts {
    /// Hosts named `names` (short words), the i-th at 10.77.0.(i+1).
    pub fn new(names: &[&str]) -> Hosts {
        // Interface names are at most 15 characters: keep the prefix short and unique.
        let prefix = format!("gq{}", std::process::id() % 100_000);
        let mut hosts = Hosts { prefix: prefix.clone(), names: Vec::new() };
        let switch = hosts.ns("sw");
        ip(&["netns", "add", &switch]);
        hosts.names.push("sw".into());
        ip(&["-n", &switch, "link", "add", "br0", "type", "bridge"]);
        ip(&["-n", &switch, "link", "set", "br0", "up"]);
        for (i, name) in names.iter().enumerate() {
            let ns = hosts.ns(name);
            ip(&["netns", "add", &ns]);
            hosts.names.push((*name).to_owned());
            let (inner, outer) = (format!("{prefix}{i}a"), format!("{prefix}{i}b"));
            ip(&["link", "add", &inner, "netns", &ns, "type", "veth", "peer", "name", &outer, "netns", &switch]);
            ip(&["-n", &switch, "link", "set", &outer, "master", "br0"]);
            ip(&["-n", &switch, "link", "set", &outer, "up"]);
            ip(&["-n", &ns, "addr", "add", &format!("{}/24", Hosts::address(i)), "dev", &inner]);
            ip(&["-n", &ns, "link", "set", &inner, "up"]);
            ip(&["-n", &ns, "link", "set", "lo", "up"]);
        }
        hosts
    }

    /// The address of the i-th host.
    pub fn address(i: usize) -> String {
        format!("10.77.0.{}", i + 1)
    }

    fn ns(&self, name: &str) -> String {
        format!("{}{name}", self.prefix)
    }

    fn index(&self, host: &str) -> usize {
        self.names.iter().skip(1).position(|n| n == host).unwrap_or_else(|| panic!("no host {host}"))
    }

    /// Starts a workspace binary on `host`, its output into `log`.
    pub fn spawn(&self, host: &str, bin: &str, args: &[&str], log: &Path) -> Guard {
        let file = std::fs::File::create(log).unwrap();
        let exe = crate::bin_dir().join(bin);
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns(host)])
            .arg(exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(file.try_clone().unwrap())
            .stderr(file);
        Guard(c.spawn().unwrap())
    }

    /// Takes `host`'s link down (or up again) at the switch, as a pulled cable would.
    pub fn link(&self, host: &str, up: bool) {
        let outer = format!("{}{}b", self.prefix, self.index(host));
        ip(&["-n", &self.ns("sw"), "link", "set", &outer, if up { "up" } else { "down" }]);
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for name in &self.names {
            let _ = Command::new("ip").args(["netns", "del", &self.ns(name)]).status();
        }
    }
}
