//! The live view: the Foxglove SDK's WebSocket server (Foxglove's published protocol, which the
//! SDK 0.30 negotiates as `foxglove.sdk.v1`) that the Foxglove app connects to, fed each channel of the session recording as it is
//! written, stamped on the performance clock. It runs on the recorder's thread and the SDK's
//! own, never on a node's real-time path; a viewer that reads too slowly loses the oldest of
//! its own queued messages (`BACKLOG`), never the run's.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use foxglove::websocket::Capability;
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use guqin_core::clock::Stamp;

/// Where `--foxglove` serves by default.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Messages queued for each viewer before its oldest are dropped.
const BACKLOG: usize = 4096;
/// The viewers' clock is moved on at most this often, ns.
const TIME_EVERY_NS: u64 = 50_000_000;
/// A channel's messages are held this long after it is advertised, so that the viewers
/// connected have subscribed to it before its first message goes out (the scene goes out once).
const HOLD: Duration = Duration::from_millis(250);

/// A message held back: its payload and log time, ns.
type Held = (Vec<u8>, u64);

/// A running server and the channels it has advertised.
pub struct Viewer {
    context: Arc<Context>,
    server: Option<WebSocketServerHandle>,
    channels: BTreeMap<u16, Arc<RawChannel>>,
    /// The channels advertised within `HOLD`: when, and their messages held.
    held: BTreeMap<u16, (Instant, Vec<Held>)>,
    time_sent: u64,
}

impl Viewer {
    /// Serves at `addr` (port 0: a free one).
    pub fn start(addr: SocketAddr) -> anyhow::Result<Viewer> {
        let context = Context::new();
        let server = WebSocketServer::new()
            .name("guqin")
            .context(&context)
            .bind(addr.ip().to_string(), addr.port())
            .capabilities([Capability::Time])
            .message_backlog_size(BACKLOG)
            .start_blocking()
            .with_context(|| format!("serving Foxglove at {addr}"))?;
        Ok(Viewer { context, server: Some(server), channels: BTreeMap::new(), held: BTreeMap::new(), time_sent: 0 })
    }

    /// The port it serves on.
    pub fn port(&self) -> u16 {
        self.server.as_ref().map_or(0, |s| s.port())
    }

    /// Advertises recording channel `id` as `topic`.
    pub fn advertise(
        &mut self,
        id: u16,
        topic: &str,
        schema: Option<(&str, &str, &[u8])>,
        encoding: &str,
    ) -> anyhow::Result<()> {
        let schema = schema.map(|(name, schema_encoding, data)| Schema::new(name, schema_encoding, data.to_vec()));
        let channel = ChannelBuilder::new(topic)
            .context(&self.context)
            .message_encoding(encoding)
            .schema(schema)
            .build_raw()
            .with_context(|| format!("advertising {topic} to Foxglove"))?;
        self.channels.insert(id, channel);
        self.held.insert(id, (Instant::now(), Vec::new()));
        Ok(())
    }

    /// Sends what was held for the channels advertised `HOLD` ago or longer.
    pub fn release(&mut self) {
        let due: Vec<u16> = self.held.iter().filter(|(_, h)| h.0.elapsed() >= HOLD).map(|(id, _)| *id).collect();
        for id in due {
            let (Some((_, messages)), Some(channel)) = (self.held.remove(&id), self.channels.get(&id)) else {
                continue;
            };
            for (payload, t) in messages {
                channel.log_with_meta(&payload, PartialMetadata { log_time: Some(t) });
            }
        }
    }

    /// One message of channel `id` (one not advertised is not viewed), at `at`; the viewers'
    /// clock follows.
    pub fn log(&mut self, id: u16, payload: &[u8], at: Stamp) {
        let t = at.0.max(0) as u64;
        self.release();
        if let Some((_, held)) = self.held.get_mut(&id) {
            held.push((payload.to_vec(), t));
        } else if let Some(channel) = self.channels.get(&id) {
            channel.log_with_meta(payload, PartialMetadata { log_time: Some(t) });
        }
        if let Some(server) = self.server.as_ref().filter(|_| t >= self.time_sent + TIME_EVERY_NS) {
            server.broadcast_time(t);
            self.time_sent = t;
        }
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        if let Some(server) = self.server.take() {
            server.stop().wait_blocking();
        }
    }
}
