//! A viewer that speaks Foxglove's WebSocket protocol, as the Foxglove app does: it subscribes to
//! every channel the server advertises and keeps what each sends. The protocol was published as
//! `foxglove.websocket.v1`; the SDK's server (0.30) negotiates it as `foxglove.sdk.v1`, and the
//! viewer offers both.

use std::collections::BTreeMap;
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];
/// Server-to-client binary opcode of a message on a subscribed channel.
const MESSAGE_DATA: u8 = 0x01;

/// One advertised channel and what came on it.
#[derive(Debug, Clone, Default)]
pub struct Channel {
    pub topic: String,
    pub encoding: String,
    pub schema_name: String,
    /// (log time ns, payload) of every message received.
    pub messages: Vec<(u64, Vec<u8>)>,
}

/// What a viewer received, by topic.
pub type Seen = BTreeMap<String, Channel>;

/// A viewer connected to a server, reading on a thread of its own (or, `stalled`, subscribing
/// and then never reading again).
pub struct Viewer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Seen>>,
}

impl Viewer {
    /// Connects to the server on loopback `port`, trying until `limit` (it may not be up yet).
    pub fn connect(port: u16, limit: Duration, stalled: bool) -> Result<Viewer, String> {
        let started = Instant::now();
        let mut ws = loop {
            let mut request = format!("ws://127.0.0.1:{port}").into_client_request().map_err(|e| e.to_string())?;
            request.headers_mut().insert("Sec-WebSocket-Protocol", SUBPROTOCOLS.join(", ").parse().unwrap());
            match tungstenite::connect(request) {
                Ok((ws, response)) => {
                    let agreed = response.headers().get("Sec-WebSocket-Protocol").and_then(|v| v.to_str().ok());
                    if !agreed.is_some_and(|a| SUBPROTOCOLS.contains(&a)) {
                        return Err(format!("the server agreed to subprotocol {agreed:?}"));
                    }
                    break ws;
                }
                Err(e) if started.elapsed() > limit => return Err(format!("no Foxglove server on {port}: {e}")),
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        };
        if let MaybeTlsStream::Plain(s) = ws.get_mut() {
            s.set_read_timeout(Some(Duration::from_millis(200))).map_err(|e| e.to_string())?;
        }
        let stop = Arc::new(AtomicBool::new(false));
        let done = stop.clone();
        let thread = std::thread::spawn(move || read(&mut ws, &done, stalled));
        Ok(Viewer { stop, thread: Some(thread) })
    }

    /// Disconnects and returns what it received.
    pub fn finish(mut self) -> Seen {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().map(|t| t.join().unwrap()).unwrap_or_default()
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Subscribes to every channel advertised and keeps its messages until `stop`; a `stalled`
/// viewer stops reading after its first subscription (and keeps the connection open).
fn read(ws: &mut WebSocket<MaybeTlsStream<TcpStream>>, stop: &AtomicBool, stalled: bool) -> Seen {
    let mut channels: BTreeMap<u64, Channel> = BTreeMap::new();
    let mut subscriptions: BTreeMap<u32, u64> = BTreeMap::new();
    while !stop.load(Ordering::Relaxed) {
        if stalled && !subscriptions.is_empty() {
            std::thread::sleep(Duration::from_millis(50));
            continue;
        }
        match ws.read() {
            Ok(Message::Text(text)) => {
                let Ok(v) = serde_json::from_str::<Value>(text.as_str()) else { continue };
                let mut subscribe = Vec::new();
                let mut to = |id: u64, subscriptions: &mut BTreeMap<u32, u64>| {
                    let sub = subscriptions.len() as u32 + 1;
                    subscriptions.insert(sub, id);
                    subscribe.push(json!({"id": sub, "channelId": id}));
                };
                // The SDK's server (0.30) sends a channel's advertisement before it records the
                // channel as advertised to the client, so a subscription that comes back fast
                // can find it unknown: it is asked for again.
                let unknown = v["message"].as_str().and_then(|m| m.strip_prefix("Unknown channel ID: "));
                if v["op"] == "status"
                    && let Some(id) =
                        unknown.and_then(|id| id.parse::<u64>().ok()).filter(|id| channels.contains_key(id))
                {
                    std::thread::sleep(Duration::from_millis(5));
                    to(id, &mut subscriptions);
                }
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().into_iter().flatten() {
                        let id = c["id"].as_u64().unwrap_or_default();
                        // A channel advertised as the viewer connects can come twice.
                        if channels.contains_key(&id) {
                            continue;
                        }
                        let text = |k: &str| c[k].as_str().unwrap_or_default().to_owned();
                        let channel = Channel {
                            topic: text("topic"),
                            encoding: text("encoding"),
                            schema_name: text("schemaName"),
                            messages: Vec::new(),
                        };
                        channels.insert(id, channel);
                        to(id, &mut subscriptions);
                    }
                }
                if subscribe.is_empty() {
                    continue;
                }
                let msg = json!({"op": "subscribe", "subscriptions": subscribe}).to_string();
                if ws.send(Message::Text(msg.into())).is_err() {
                    break;
                }
            }
            Ok(Message::Binary(b)) if b.len() >= 13 && b[0] == MESSAGE_DATA => {
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                if let Some(c) = subscriptions.get(&sub).and_then(|id| channels.get_mut(id)) {
                    c.messages.push((t, b[13..].to_vec()));
                }
            }
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(_) => break,
        }
    }
    let _ = ws.close(None);
    channels.into_values().map(|c| (c.topic.clone(), c)).collect()
}
