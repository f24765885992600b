//! Deployment on several hosts: the Zenoh configuration of the router and of each host role,
//! user/password authentication, and access-control rules made from core's table of who puts
//! what; and the router itself.

use std::path::{Path, PathBuf};

use guqin_core::protocol::{Keys, Node};
use serde_json::{Value, json};
use zenoh::Wait;

#[cfg(test)]
use crate::bus::password_of;
use crate::bus::{BusError, MONITOR};

/// Every node of a deployment, in the order their credentials are written.
pub const NODES: [Node; 7] =
    [Node::Orchestrator, Node::Planner, Node::Vision, Node::Audio, Node::Sim, Node::ArmLeft, Node::ArmRight];

/// A machine of the lab and the nodes it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// The operator's machine: orchestrator and planner.
    Operator,
    /// Vision, audio and (without hardware) the twin.
    Sensing,
    /// The left arm's controller host.
    ArmLeft,
    /// The right arm's controller host.
    ArmRight,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::Operator, Role::Sensing, Role::ArmLeft, Role::ArmRight];

    pub fn name(self) -> &'static str {
        match self {
            Role::Operator => "operator",
            Role::Sensing => "sensing",
            Role::ArmLeft => "arm-left",
            Role::ArmRight => "arm-right",
        }
    }

    pub fn nodes(self) -> &'static [Node] {
        match self {
            Role::Operator => &[Node::Orchestrator, Node::Planner],
            Role::Sensing => &[Node::Vision, Node::Audio, Node::Sim],
            Role::ArmLeft => &[Node::ArmLeft],
            Role::ArmRight => &[Node::ArmRight],
        }
    }
}

/// TLS on every link: the certificate authority the hosts trust, and the router's certificate
/// and key (PEM files).
#[derive(Debug, Clone, PartialEq)]
pub struct Tls {
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
}

const EVERYTHING_BUT_PUT: [&str; 7] = [
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
];

/// The router's access control: nothing is allowed unless a rule says so. Each node may put
/// only its own keys (`Keys::puts_of`); every node may subscribe, query, answer and declare
/// liveliness within the rig; `monitor` may only subscribe and query; a session matching no
/// subject (no or unknown credentials) may do nothing at all.
pub fn access_control(keys: &Keys) -> Value {
    let rig = keys.all();
    let mut rules = vec![
        json!({ "id": "deliver", "messages": ["put", "delete"], "flows": ["egress"], "permission": "allow", "key_exprs": [rig] }),
        json!({ "id": "take-part", "messages": EVERYTHING_BUT_PUT, "flows": ["ingress", "egress"], "permission": "allow", "key_exprs": [rig] }),
        json!({ "id": "observe", "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query", "reply"], "flows": ["ingress", "egress"], "permission": "allow", "key_exprs": [rig] }),
    ];
    let mut subjects = vec![json!({ "id": MONITOR, "usernames": [MONITOR] })];
    let mut policies = vec![json!({ "id": MONITOR, "rules": ["deliver", "observe"], "subjects": [MONITOR] })];
    for node in NODES {
        let mut granted = vec!["deliver".to_owned(), "take-part".to_owned()];
        let puts = keys.puts_of(node);
        if !puts.is_empty() {
            let id = format!("put-{}", node.name());
            rules.push(json!({ "id": id, "messages": ["put", "delete"], "flows": ["ingress"], "permission": "allow", "key_exprs": puts }));
            granted.push(id);
        }
        subjects.push(json!({ "id": node.name(), "usernames": [node.name()] }));
        policies.push(json!({ "id": node.name(), "rules": granted, "subjects": [node.name()] }));
    }
    json!({ "enabled": true, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies })
}

fn tls_link(tls: &Tls, router: bool) -> Value {
    let path = |p: &Path| p.display().to_string();
    if router {
        json!({ "tls": { "root_ca_certificate": path(&tls.ca), "listen_certificate": path(&tls.cert), "listen_private_key": path(&tls.key) } })
    } else {
        json!({ "tls": { "root_ca_certificate": path(&tls.ca) } })
    }
}

fn common(mode: &str) -> Value {
    json!({
        "mode": mode,
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "timestamping": { "enabled": { "router": true, "peer": true, "client": true } },
    })
}

/// The router's configuration: listening on `listen`, users from `credentials`, the rig's
/// access control, TLS with `tls`.
pub fn router_config(keys: &Keys, listen: &[String], credentials: &Path, tls: Option<&Tls>) -> Value {
    let mut c = common("router");
    c["listen"] = json!({ "endpoints": listen });
    c["transport"] = json!({ "auth": { "usrpwd": { "dictionary_file": credentials.display().to_string() } } });
    if let Some(tls) = tls {
        c["transport"]["link"] = tls_link(tls, true);
    }
    c["access_control"] = access_control(keys);
    c
}

/// A host's configuration: a client of the router at `router`; each node on it logs in with
/// its own name from `--credentials`.
pub fn host_config(router: &[String], tls: Option<&Tls>) -> Value {
    let mut c = common("client");
    c["connect"] = json!({ "endpoints": router });
    if let Some(tls) = tls {
        c["transport"] = json!({ "link": tls_link(tls, false) });
    }
    c
}

/// A credentials file for `users` with fresh random passwords (lines `user:password`).
pub fn new_credentials(users: &[&str]) -> std::io::Result<String> {
    use std::io::Read;
    let mut random = [0u8; 16];
    let mut out = String::new();
    let mut urandom = std::fs::File::open("/dev/urandom")?;
    for user in users {
        urandom.read_exact(&mut random)?;
        let password: String = random.iter().map(|b| format!("{b:02x}")).collect();
        out += &format!("{user}:{password}\n");
    }
    Ok(out)
}

/// Every user of a deployment: the nodes and the monitor.
pub fn users() -> Vec<&'static str> {
    NODES.iter().map(|n| n.name()).chain([MONITOR]).collect()
}

/// Opens the router: the configuration at `config`, with `listen` endpoints and the
/// `credentials` file in place of the configuration's, if given.
pub fn open_router(config: &Path, listen: &[String], credentials: Option<&Path>) -> Result<zenoh::Session, BusError> {
    let z = |e: zenoh::Error| BusError::Zenoh(e.to_string());
    let mut c = zenoh::Config::from_file(config).map_err(z)?;
    c.insert_json5("mode", r#""router""#).map_err(z)?;
    if !listen.is_empty() {
        c.insert_json5("listen/endpoints", &serde_json::to_string(listen).expect("strings")).map_err(z)?;
    }
    if let Some(path) = credentials {
        c.insert_json5("transport/auth/usrpwd/dictionary_file", &format!("{:?}", path.display().to_string()))
            .map_err(z)?;
    }
    zenoh::open(c).wait().map_err(z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_node_may_put_only_its_own_keys_and_strangers_nothing() {
        let keys = Keys::new("default").unwrap();
        let acl = access_control(&keys);
        assert_eq!(acl["default_permission"], "deny");
        let rule = |id: &str| acl["rules"].as_array().unwrap().iter().find(|r| r["id"] == id).cloned();
        let left = rule("put-arm-left").unwrap();
        assert_eq!(
            left["key_exprs"],
            json!([
                "guqin/default/arm/left/**",
                "guqin/default/ack/arm-left",
                "guqin/default/sim/arm/left/cmd",
                "guqin/default/sim/hand/left/cmd"
            ])
        );
        assert_eq!(
            rule("put-orchestrator").unwrap()["key_exprs"],
            json!([
                "guqin/default/schedule",
                "guqin/default/schedule/window",
                "guqin/default/perform/**",
                "guqin/default/clock/**"
            ])
        );
        assert_eq!(rule("put-audio-node").unwrap()["key_exprs"][0], "guqin/default/audio/event");
        assert!(rule("put-planner-node").is_none(), "the planner only answers");
        // Every put rule is ingress only, and each is granted to its node alone.
        for p in acl["policies"].as_array().unwrap() {
            let puts: Vec<&Value> =
                p["rules"].as_array().unwrap().iter().filter(|r| r.as_str().unwrap().starts_with("put-")).collect();
            assert!(puts.iter().all(|r| r.as_str().unwrap() == format!("put-{}", p["id"].as_str().unwrap())), "{p}");
        }
        assert!(
            !acl["policies"]
                .as_array()
                .unwrap()
                .iter()
                .any(|p| p["id"] == MONITOR && p["rules"].as_array().unwrap().iter().any(|r| r == "take-part"))
        );
    }

    #[test]
    fn passwords_are_found_by_user_and_a_missing_one_is_named() {
        let dir = std::env::temp_dir().join(format!("guqin-creds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("credentials.txt");
        let text = new_credentials(&users()).unwrap();
        std::fs::write(&path, &text).unwrap();
        assert_eq!(text.lines().count(), 8);
        let p = password_of(&path, "arm-left").unwrap();
        assert_eq!(p.len(), 32);
        assert_ne!(p, password_of(&path, "arm-right").unwrap());
        let err = password_of(&path, "intruder").unwrap_err().to_string();
        assert!(err.contains("no password for intruder"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
