//! Typed access to a Zenoh session.

use std::marker::PhantomData;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use guqin_core::protocol::keys::{Service, Topic};
use guqin_core::protocol::{BinaryMessage, DecodeError, Keys, Message, Node, decode, encode};
use thiserror::Error;
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::sample::{Sample, SampleKind};

/// Where a node finds the rest of the rig. Every binary flattens this into its command line.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct BusArgs {
    /// Rig name: the key space is guqin/{rig}/**.
    #[arg(long, default_value = "default")]
    pub rig: String,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/10.0.0.2:7447.
    #[arg(long = "connect")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7448.
    #[arg(long = "listen")]
    pub listen: Vec<String>,
    /// A Zenoh configuration file (JSON5, e.g. config/<host role>.json5); --connect and
    /// --listen override its endpoints.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// User/password file (lines `user:password`) for a router with authentication: the
    /// session logs in as its node's name (an observer as `monitor`).
    #[arg(long)]
    pub credentials: Option<PathBuf>,
}

#[derive(Debug, Error)]
pub enum BusError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Key(#[from] guqin_core::protocol::keys::BadRigName),
    #[error("no reply on {key} within {timeout:?}")]
    Timeout { key: String, timeout: Duration },
    #[error("{key} answered with an error: {message}")]
    Refused { key: String, message: String },
    #[error("{key}: undecodable reply: {source}")]
    Decode { key: String, source: DecodeError },
    #[error("credentials {path}: {message}")]
    Credentials { path: String, message: String },
}

fn z<E: std::fmt::Display>(e: E) -> BusError {
    BusError::Zenoh(e.to_string())
}

/// A session on the bus: a node's, with its liveliness token held for as long as it lives, or
/// an observer's (a monitor), which announces nothing.
pub struct Bus {
    session: zenoh::Session,
    keys: Keys,
    decode_errors: Arc<AtomicU64>,
    _token: Option<LivelinessToken>,
}

impl Bus {
    /// Joins the rig as `node`.
    pub fn open(node: Node, args: &BusArgs) -> Result<Bus, BusError> {
        let mut bus = Self::session(args, node.name())?;
        let token = bus.session.liveliness().declare_token(bus.keys.alive(node)).wait().map_err(z)?;
        bus._token = Some(token);
        Ok(bus)
    }

    /// Joins the rig without being one of its nodes (no liveliness token).
    pub fn observer(args: &BusArgs) -> Result<Bus, BusError> {
        Self::session(args, MONITOR)
    }

    /// A session on `args`' endpoints, logged in as `user` when there are credentials.
    fn session(args: &BusArgs, user: &str) -> Result<Bus, BusError> {
        let keys = Keys::new(&args.rig)?;
        let mut c = match &args.config {
            Some(path) => zenoh::Config::from_file(path).map_err(z)?,
            None => zenoh::Config::default(),
        };
        let json_list =
            |v: &[String]| format!("[{}]", v.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>().join(","));
        if args.config.is_none() {
            c.insert_json5("mode", r#""peer""#).map_err(z)?;
            c.insert_json5("scouting/multicast/enabled", "false").map_err(z)?;
        }
        if !args.listen.is_empty() {
            c.insert_json5("listen/endpoints", &json_list(&args.listen)).map_err(z)?;
        }
        if !args.connect.is_empty() {
            c.insert_json5("connect/endpoints", &json_list(&args.connect)).map_err(z)?;
        }
        if let Some(path) = &args.credentials {
            let password = password_of(path, user)?;
            c.insert_json5("transport/auth/usrpwd/user", &format!("{user:?}")).map_err(z)?;
            c.insert_json5("transport/auth/usrpwd/password", &format!("{password:?}")).map_err(z)?;
        }
        let session = zenoh::open(c).wait().map_err(z)?;
        Ok(Bus { session, keys, decode_errors: Arc::new(AtomicU64::new(0)), _token: None })
    }

    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    pub fn put<M: Message>(&self, topic: &Topic<M>, msg: &M) -> Result<(), BusError> {
        self.session.put(topic.as_str(), encode(msg)).encoding(Encoding::APPLICATION_JSON).wait().map_err(z)
    }

    /// A put that must not be dropped under congestion (control messages: schedule, start,
    /// abort, acknowledgements).
    pub fn put_reliable<M: Message>(&self, topic: &Topic<M>, msg: &M) -> Result<(), BusError> {
        self.session
            .put(topic.as_str(), encode(msg))
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(z)
    }

    /// Puts bytes recorded earlier, as they were (a replay); blocks rather than drop.
    pub fn put_recorded(&self, key: &str, payload: &[u8], binary: bool) -> Result<(), BusError> {
        let encoding = if binary { Encoding::APPLICATION_OCTET_STREAM } else { Encoding::APPLICATION_JSON };
        self.session
            .put(key, payload.to_vec())
            .encoding(encoding)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(z)
    }

    /// Puts a binary stream's frame (audio); blocks rather than drop, since a lost frame of
    /// audio becomes silence and then a false onset where the sound resumes.
    pub fn put_binary<B: BinaryMessage>(&self, topic: &Topic<B>, msg: &B) -> Result<(), BusError> {
        self.session
            .put(topic.as_str(), msg.to_bytes())
            .encoding(Encoding::APPLICATION_OCTET_STREAM)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(z)
    }

    /// Every sample on `key` (raw), into a queue of `capacity`.
    pub fn subscribe_raw(
        &self,
        key: &str,
        capacity: usize,
    ) -> Result<Subscriber<FifoChannelHandler<Sample>>, BusError> {
        self.session.declare_subscriber(key).with(zenoh::handlers::FifoChannel::new(capacity)).wait().map_err(z)
    }

    /// Decoded messages of one type on `topic`.
    pub fn subscribe<M: Message>(&self, topic: &Topic<M>) -> Result<Inbox<M>, BusError> {
        Ok(Inbox { sub: self.subscribe_raw(topic, 4096)?, errors: self.decode_errors.clone(), _m: PhantomData })
    }

    /// Calls `f` on the Zenoh thread for every decoded message of one type on `key`. `f` must be
    /// quick: it runs on the session's executor.
    pub fn on<M, F>(&self, topic: &Topic<M>, f: F) -> Result<Subscriber<()>, BusError>
    where
        M: Message + Send + 'static,
        F: Fn(M, &str) + Send + Sync + 'static,
    {
        let errors = self.decode_errors.clone();
        self.session
            .declare_subscriber(topic.as_str())
            .callback(move |s: Sample| match decode::<M>(&s.payload().to_bytes()) {
                Ok(m) => f(m, s.key_expr().as_str()),
                Err(e) => count(&errors, s.key_expr().as_str(), &e),
            })
            .wait()
            .map_err(z)
    }

    /// Calls `f` with the key and payload of every sample on `key`, whatever it holds (for
    /// recorders and monitors); quick, like `on`.
    pub fn on_raw<F>(&self, key: &str, f: F) -> Result<Subscriber<()>, BusError>
    where
        F: Fn(&str, Vec<u8>) + Send + Sync + 'static,
    {
        self.session
            .declare_subscriber(key)
            .callback(move |s: Sample| f(s.key_expr().as_str(), s.payload().to_bytes().into_owned()))
            .wait()
            .map_err(z)
    }

    /// Like `on`, for binary messages.
    pub fn on_binary<B, F>(&self, topic: &Topic<B>, f: F) -> Result<Subscriber<()>, BusError>
    where
        B: BinaryMessage + Send + 'static,
        F: Fn(B) + Send + Sync + 'static,
    {
        let errors = self.decode_errors.clone();
        self.session
            .declare_subscriber(topic.as_str())
            .callback(move |s: Sample| match B::from_bytes(&s.payload().to_bytes()) {
                Ok(m) => f(m),
                Err(e) => count(&errors, s.key_expr().as_str(), &e),
            })
            .wait()
            .map_err(z)
    }

    /// Asks `service` and waits for the first reply.
    pub fn query<Q: Message, R: Message>(
        &self,
        service: &Service<Q, R>,
        request: &Q,
        timeout: Duration,
    ) -> Result<R, BusError> {
        let bytes = self.query_bytes(service, encode(request), timeout)?;
        decode(&bytes).map_err(|source| BusError::Decode { key: service.to_string(), source })
    }

    /// Asks `key` with a raw payload; the first reply's raw bytes.
    pub fn query_bytes(&self, key: &str, payload: Vec<u8>, timeout: Duration) -> Result<Vec<u8>, BusError> {
        let replies = self
            .session
            .get(key)
            .payload(payload)
            .encoding(Encoding::APPLICATION_JSON)
            .timeout(timeout)
            .wait()
            .map_err(z)?;
        // The first reply answers; none by the timeout (or the channel closing) is a timeout.
        // Zenoh ends the query itself at `timeout`; waiting a little longer lets its ending, not
        // a race with it, decide.
        match replies.recv_timeout(timeout + Duration::from_millis(200)) {
            Ok(Some(reply)) => match reply.into_result() {
                Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                // A router or peer between us and the queryable gives up with this error reply
                // when the queryable is slower than the timeout: a timeout, not a refusal.
                Err(e) if *e.encoding() != Encoding::TEXT_PLAIN && *e.payload().to_bytes() == *b"Timeout" => {
                    Err(BusError::Timeout { key: key.to_owned(), timeout })
                }
                Err(e) => Err(BusError::Refused {
                    key: key.to_owned(),
                    message: String::from_utf8_lossy(&e.payload().to_bytes()).into_owned(),
                }),
            },
            Ok(None) | Err(_) => Err(BusError::Timeout { key: key.to_owned(), timeout }),
        }
    }

    /// A queryable whose queries are handled on the caller's own thread (`Served::recv`).
    pub fn serve<Q, R>(&self, service: &Service<Q, R>) -> Result<Served, BusError> {
        let q = self.session.declare_queryable(service.as_str()).complete(true).wait().map_err(z)?;
        Ok(Served { q, errors: self.decode_errors.clone() })
    }

    /// A queryable answered on the session's own thread by `answer`, for replies that must not
    /// wait for a worker to wake (the clock server). `answer` must be quick.
    pub fn answer<Q, R, F>(&self, service: &Service<Q, R>, answer: F) -> Result<Queryable<()>, BusError>
    where
        Q: Message + Send + 'static,
        R: Message,
        F: Fn(Q) -> R + Send + Sync + 'static,
    {
        let errors = self.decode_errors.clone();
        self.session
            .declare_queryable(service.as_str())
            .complete(true)
            .callback(move |query: Query| {
                let payload = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let _ = match decode::<Q>(&payload) {
                    Ok(q) => query
                        .reply(query.key_expr().clone(), encode(&answer(q)))
                        .encoding(Encoding::APPLICATION_JSON)
                        .wait(),
                    Err(e) => {
                        count(&errors, query.key_expr().as_str(), &e);
                        query.reply_err(e.to_string()).wait()
                    }
                };
            })
            .wait()
            .map_err(z)
    }

    /// Watches the liveliness tokens of every node of the rig.
    pub fn watch_alive(&self) -> Result<AliveWatch, BusError> {
        let sub =
            self.session.liveliness().declare_subscriber(self.keys.alive_all()).history(true).wait().map_err(z)?;
        Ok(AliveWatch { sub, keys: self.keys.clone() })
    }

    pub fn close(self) {
        let _ = self.session.close().wait();
    }
}

fn count(errors: &AtomicU64, key: &str, e: &DecodeError) {
    let n = errors.fetch_add(1, Ordering::Relaxed) + 1;
    if n <= 10 || n.is_power_of_two() {
        tracing::warn!(key, error = %e, count = n, "dropped an undecodable message");
    }
}

/// A typed subscription; undecodable samples are counted and skipped.
pub struct Inbox<M> {
    sub: Subscriber<FifoChannelHandler<Sample>>,
    errors: Arc<AtomicU64>,
    _m: PhantomData<M>,
}

impl<M: Message> Inbox<M> {
    fn decoded(&self, s: Sample) -> Option<M> {
        decode::<M>(&s.payload().to_bytes()).map_err(|e| count(&self.errors, s.key_expr().as_str(), &e)).ok()
    }
    /// Waits up to `timeout` for the next decodable message.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<M> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let s = self.sub.recv_timeout(left).ok().flatten()?;
            if let Some(m) = self.decoded(s) {
                return Some(m);
            }
        }
    }
    /// Everything queued now.
    pub fn drain(&self) -> Vec<M> {
        std::iter::from_fn(|| self.sub.try_recv().ok().flatten()).filter_map(|s| self.decoded(s)).collect()
    }
}

/// A query waiting for its answer.
pub struct Incoming {
    query: Query,
}

impl Incoming {
    pub fn key(&self) -> &str {
        self.query.key_expr().as_str()
    }
    pub fn payload(&self) -> Vec<u8> {
        self.query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default()
    }
    pub fn request<Q: Message>(&self) -> Result<Q, DecodeError> {
        decode(&self.payload())
    }
    pub fn reply<R: Message>(&self, msg: &R) -> Result<(), BusError> {
        self.reply_bytes(encode(msg), Encoding::APPLICATION_JSON)
    }
    pub fn reply_binary<B: BinaryMessage>(&self, msg: &B) -> Result<(), BusError> {
        self.reply_bytes(msg.to_bytes(), Encoding::APPLICATION_OCTET_STREAM)
    }
    fn reply_bytes(&self, bytes: Vec<u8>, encoding: Encoding) -> Result<(), BusError> {
        self.query.reply(self.query.key_expr().clone(), bytes).encoding(encoding).wait().map_err(z)
    }
    pub fn reply_err(&self, message: &str) -> Result<(), BusError> {
        // Plain text, unlike the routing's own "Timeout" error reply (see `query_bytes`).
        self.query.reply_err(message.to_owned()).encoding(Encoding::TEXT_PLAIN).wait().map_err(z)
    }
}

/// Queries arriving at a queryable.
pub struct Served {
    q: Queryable<FifoChannelHandler<Query>>,
    errors: Arc<AtomicU64>,
}

impl Served {
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Incoming> {
        self.q.recv_timeout(timeout).ok().flatten().map(|query| Incoming { query })
    }
    /// Counts a query whose payload did not decode (the caller replies with an error).
    pub fn count_bad(&self, key: &str, e: &DecodeError) {
        count(&self.errors, key, e);
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AliveEvent {
    Up(Node),
    Gone(Node),
}

/// Liveliness of the rig's nodes.
pub struct AliveWatch {
    sub: Subscriber<FifoChannelHandler<Sample>>,
    keys: Keys,
}

impl AliveWatch {
    pub fn recv_timeout(&self, timeout: Duration) -> Option<AliveEvent> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let s = self.sub.recv_timeout(left).ok().flatten()?;
            if let Some(node) = self.keys.node_of_alive(s.key_expr().as_str()) {
                return Some(match s.kind() {
                    SampleKind::Put => AliveEvent::Up(node),
                    SampleKind::Delete => AliveEvent::Gone(node),
                });
            }
        }
    }
}

/// The read-only user an observer (`guqin monitor`) logs in as.
pub const MONITOR: &str = "monitor";

/// `user`'s password in the credentials file at `path`.
pub fn password_of(path: &std::path::Path, user: &str) -> Result<String, BusError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| BusError::Credentials { path: shown.clone(), message: e.to_string() })?;
    text.lines()
        .filter_map(|l| l.split_once(':'))
        .find(|(u, _)| u.trim() == user)
        .map(|(_, p)| p.trim().to_owned())
        .ok_or(BusError::Credentials { path: shown, message: format!("no password for {user}") })
}
