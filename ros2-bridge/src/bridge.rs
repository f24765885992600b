//! The bridge's own Zenoh session toward a ROS 2 router, its node in the graph, and its
//! publishers: samples with rmw_zenoh's attachment, liveliness tokens, and for transient-local
//! topics the cache a late subscriber queries.
//!
//! The cache speaks zenoh-ext's AdvancedPublisher protocol (which rmw_zenoh's transient-local
//! subscribers query) with Zenoh's stable API: a liveliness token and a queryable on
//! `<key>/@adv/pub/<zid>/uhlc/_`, answering with the last samples on `<key>`. zenoh-ext's own
//! publisher needs Zenoh's `unstable` and `internal` features, which would change the Zenoh build
//! of every crate of the workspace.

use std::collections::VecDeque;
use std::marker::PhantomData;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

use thiserror::Error;
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::query::{Query, Queryable};

use crate::graph::{Distro, Endpoint, NameError, NodeName, Qos, attachment, gid};
use crate::msgs::RosMessage;

/// Where the bridge joins ROS 2, and as what (`guqin perform --ros2 ...`).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct Settings {
    /// The ROS 2 router (rmw_zenohd) the bridge joins as a client (repeatable).
    #[arg(id = "ros2_router", long = "ros2-router", value_name = "ENDPOINT", default_value = "tcp/localhost:7447")]
    pub router: Vec<String>,
    /// ROS_DOMAIN_ID of the ROS 2 side: the first part of every key.
    #[arg(id = "ros2_domain", long = "ros2-domain", value_name = "ID", env = "ROS_DOMAIN_ID", default_value_t = 0)]
    pub domain: u32,
    /// Namespace of the bridge's node and topics (`/`: the root).
    #[arg(id = "ros2_namespace", long = "ros2-namespace", value_name = "NS", default_value = "/")]
    pub namespace: String,
    /// The ROS 2 distro on the other side (Humble and Jazzy do not interoperate).
    #[arg(id = "ros2_distro", long = "ros2-distro", value_name = "DISTRO", value_enum, default_value = "jazzy")]
    pub distro: Distro,
    /// A Zenoh configuration for the bridge's session (JSON5: TLS, credentials);
    /// --ros2-router overrides its endpoints.
    #[arg(id = "ros2_config", long = "ros2-config", value_name = "FILE")]
    pub config: Option<PathBuf>,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            router: vec!["tcp/localhost:7447".into()],
            domain: 0,
            namespace: "/".into(),
            distro: Distro::Jazzy,
            config: None,
        }
    }
}

#[derive(Debug, Error)]
pub enum Ros2Error {
    #[error(transparent)]
    Name(#[from] NameError),
    #[error("the Zenoh configuration of the ROS 2 session: {0}")]
    Config(String),
    #[error("cannot reach the ROS 2 router at {router}: {message}")]
    Router { router: String, message: String },
    #[error("ROS 2 {what}: {message}")]
    Zenoh { what: String, message: String },
}

fn zenoh_error(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> Ros2Error {
    let what = what.into();
    move |e| Ros2Error::Zenoh { what, message: e.to_string() }
}

/// The node name the bridge appears as in `ros2 node list`.
pub const NODE: &str = "guqin";

/// Nanoseconds since the Unix epoch now (the attachment's source time).
pub fn unix_now_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// The bridge's session and node; publishers are made from it.
pub struct Bridge {
    session: zenoh::Session,
    node: NodeName,
    distro: Distro,
    zid: String,
    next_entity: u32,
    _token: LivelinessToken,
}

/// The node's id in the graph; its publishers count on from it.
const NODE_ID: u32 = 0;

impl Bridge {
    /// Joins the ROS 2 router as a client, as rmw_zenoh's router expects its sessions: with
    /// timestamps (the transient-local caches need them), and no scouting. Fails at once when
    /// no router answers.
    pub fn open(settings: &Settings) -> Result<Bridge, Ros2Error> {
        let node = NodeName::new(settings.domain, &settings.namespace, NODE)?;
        let config_error = |e: zenoh::Error| Ros2Error::Config(e.to_string());
        let mut c = match &settings.config {
            Some(path) => zenoh::Config::from_file(path).map_err(config_error)?,
            None => zenoh::Config::default(),
        };
        let endpoints = format!("[{}]", settings.router.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>().join(","));
        c.insert_json5("mode", r#""client""#).map_err(config_error)?;
        c.insert_json5("connect/endpoints", &endpoints).map_err(config_error)?;
        c.insert_json5("scouting/multicast/enabled", "false").map_err(config_error)?;
        c.insert_json5("timestamping/enabled", r#"{ "router": true, "peer": true, "client": true }"#)
            .map_err(config_error)?;
        let session = zenoh::open(c)
            .wait()
            .map_err(|e| Ros2Error::Router { router: settings.router.join(", "), message: e.to_string() })?;
        let zid = session.zid().to_string();
        let token = session
            .liveliness()
            .declare_token(node.node_token(&zid, NODE_ID))
            .wait()
            .map_err(zenoh_error("the node's liveliness token"))?;
        Ok(Bridge { session, node, distro: settings.distro, zid, next_entity: NODE_ID + 1, _token: token })
    }

    /// A publisher of `M` on the node's topic `topic` (relative, e.g. `joint_states`).
    pub fn publisher<M: RosMessage>(&mut self, topic: &str, qos: Qos) -> Result<Publisher<M>, Ros2Error> {
        let endpoint = Endpoint::new(&self.node, topic, M::TYPE, self.distro, qos)?;
        let key = endpoint.data_key(self.node.domain());
        let entity = self.next_entity;
        self.next_entity += 1;
        let token_key = self.node.publisher_token(&self.zid, NODE_ID, entity, &endpoint);
        let what = endpoint.topic.clone();
        let token = self.session.liveliness().declare_token(&token_key).wait().map_err(zenoh_error(&what))?;
        let history = match qos.transient_local {
            true => Some(History::declare(&self.session, &key, &self.zid, qos.depth as usize)?),
            false => None,
        };
        Ok(Publisher {
            session: self.session.clone(),
            key,
            topic: what,
            gid: gid(&token_key),
            sequence: 0,
            history,
            _token: token,
            _message: PhantomData,
        })
    }

    pub fn close(self) {
        let _ = self.session.close().wait();
    }
}

/// One topic's publisher.
pub struct Publisher<M> {
    session: zenoh::Session,
    key: String,
    topic: String,
    gid: [u8; 16],
    sequence: i64,
    history: Option<History>,
    _token: LivelinessToken,
    _message: PhantomData<fn(M)>,
}

impl<M: RosMessage> Publisher<M> {
    /// Puts `msg`, numbered on from the last; under congestion it is dropped, as rmw_zenoh drops
    /// a keep-last sample, rather than hold up the caller.
    pub fn publish(&mut self, msg: &M) -> Result<(), Ros2Error> {
        self.sequence += 1;
        let payload = msg.to_cdr();
        let attachment = attachment(self.sequence, unix_now_ns(), &self.gid);
        if let Some(h) = &self.history {
            h.keep(&payload, &attachment);
        }
        self.session
            .put(&self.key, payload)
            .attachment(attachment.to_vec())
            .wait()
            .map_err(zenoh_error(self.topic.clone()))
    }

    /// The data key the samples go on.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// Samples kept: their payloads and attachments.
type Kept = Arc<Mutex<VecDeque<(Vec<u8>, [u8; 33])>>>;

/// A transient-local topic's last samples and what makes them reachable.
struct History {
    kept: Kept,
    depth: usize,
    _queryable: Queryable<()>,
    _token: LivelinessToken,
}

impl History {
    fn declare(session: &zenoh::Session, key: &str, zid: &str, depth: usize) -> Result<History, Ros2Error> {
        let cache = format!("{key}/@adv/pub/{zid}/uhlc/_");
        let kept: Kept = Arc::default();
        let (k, reply_on) = (kept.clone(), key.to_owned());
        let queryable = session
            .declare_queryable(&cache)
            .callback(move |q: Query| {
                let samples: Vec<_> = k.lock().unwrap_or_else(|e| e.into_inner()).iter().cloned().collect();
                for (payload, attachment) in samples {
                    if let Err(e) = q.reply(&reply_on, payload).attachment(attachment.to_vec()).wait() {
                        tracing::warn!(key = %reply_on, error = %e, "a late subscriber's history query went unanswered");
                    }
                }
            })
            .wait()
            .map_err(zenoh_error(format!("the cache of {key}")))?;
        let token = session.liveliness().declare_token(&cache).wait().map_err(zenoh_error(format!("{key}'s cache")))?;
        Ok(History { kept, depth: depth.max(1), _queryable: queryable, _token: token })
    }

    fn keep(&self, payload: &[u8], attachment: &[u8; 33]) {
        let mut kept = self.kept.lock().unwrap_or_else(|e| e.into_inner());
        if kept.len() == self.depth {
            kept.pop_front();
        }
        kept.push_back((payload.to_vec(), *attachment));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unreachable_router_is_a_named_error() {
        // A port nothing listens on: bound, then released.
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let settings = Settings { router: vec![format!("tcp/127.0.0.1:{port}")], ..Settings::default() };
        let e = Bridge::open(&settings).err().expect("no router there");
        assert!(matches!(e, Ros2Error::Router { .. }), "{e}");
        assert!(e.to_string().contains(&format!("tcp/127.0.0.1:{port}")), "{e}");
    }

    #[test]
    fn a_bad_namespace_is_refused_before_any_connection() {
        let settings = Settings { namespace: "9lab".into(), ..Settings::default() };
        assert!(matches!(Bridge::open(&settings), Err(Ros2Error::Name(_))));
    }
}
