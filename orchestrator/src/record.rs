//! The session recording: every sample under `guqin/{rig}/**` into `session.mcap` as it
//! arrives, in zstd chunks closed at least every `FLUSH_EVERY` (a crash loses at most the last
//! one). Each key is a channel carrying its payload unchanged (JSON messages as `json` with the
//! message's schema, binary frames as `gqb1`), so a replay can put it back on the bus; beside
//! them, Foxglove's well-known schemas: `/audio` (foxglove.RawAudio), `/log` (foxglove.Log),
//! `/tf` (foxglove.FrameTransforms of both arms' links, from FK of the measured joints) and
//! `/scene` (foxglove.SceneUpdate: the guqin body and its strings).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context;
use base64::Engine;
use guqin_core::clock::{Clock, MonotonicClock, Stamp};
use guqin_core::geometry::{GuqinGeometry, GuqinModel};
use guqin_core::protocol::codec::{peek, split_binary};
use guqin_core::protocol::{ArmState, BinaryMessage, PcmFrame, Side, decode};
use guqin_core::rig::Rig;
use guqin_core::robot::ArmModel;
use mcap::records::MessageHeader;
use nalgebra::{Isometry3, UnitQuaternion};
use serde_json::{Value, json};
use transport::Bus;

/// Chunks are closed and written out at least this often.
const FLUSH_EVERY: Duration = Duration::from_millis(100);
/// Topic names of the Foxglove channels.
pub const AUDIO_TOPIC: &str = "/audio";
pub const LOG_TOPIC: &str = "/log";
pub const TF_TOPIC: &str = "/tf";
pub const SCENE_TOPIC: &str = "/scene";
/// Message encoding of our binary frames (`GQB1 | header length | JSON header | payload`).
pub const BINARY_ENCODING: &str = "gqb1";
/// Payloads that were not messages, under `/undecodable/<key>`, as they came.
pub const UNDECODABLE_TOPIC: &str = "/undecodable";
const RAW_ENCODING: &str = "application/octet-stream";

/// Severity of a `/log` line (foxglove.Log levels).
#[derive(Debug, Clone, Copy)]
pub enum Level {
    Info = 2,
    Warning = 3,
    Error = 4,
}

enum Entry {
    Sample { key: String, payload: Vec<u8>, at: Stamp },
    Log { level: Level, message: String, at: Stamp },
    // Boxed: a geometry is far larger than the samples that make up most of the stream.
    Scene { geometry: Box<GuqinGeometry>, at: Stamp },
}

/// Records the bus into a file until dropped or finished.
pub struct Recorder {
    entries: mpsc::Sender<Option<Entry>>,
    thread: Option<std::thread::JoinHandle<anyhow::Result<u64>>>,
    _sub: transport::Subscription,
}

impl Recorder {
    pub fn start(bus: &Bus, path: &Path, rig: &Rig) -> anyhow::Result<Recorder> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("guqin")
            .create(BufWriter::new(file))
            .context("starting the MCAP recording")?;
        let (tx, rx) = mpsc::channel::<Option<Entry>>();
        let samples = tx.clone();
        let sub = bus.on_raw(&bus.keys().all(), move |key, payload| {
            let _ = samples.send(Some(Entry::Sample { key: key.to_owned(), payload, at: MonotonicClock.now() }));
        })?;
        let arms = [(Side::Right, rig.arm_model(Side::Right)?), (Side::Left, rig.arm_model(Side::Left)?)];
        let bases = [rig.arm(Side::Right).base.iso(), rig.arm(Side::Left).base.iso()];
        let writer = Writer {
            mcap: writer,
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            sequence: 0,
            arms,
            bases,
            model: rig.guqin.model.clone(),
        };
        let thread = std::thread::spawn(move || writer.run(rx));
        Ok(Recorder { entries: tx, thread: Some(thread), _sub: sub })
    }

    /// A line on `/log`.
    pub fn log(&self, level: Level, message: impl Into<String>) {
        let _ = self.entries.send(Some(Entry::Log { level, message: message.into(), at: MonotonicClock.now() }));
    }

    /// The instrument on `/scene`.
    pub fn scene(&self, geometry: &GuqinGeometry) {
        let _ =
            self.entries.send(Some(Entry::Scene { geometry: Box::new(geometry.clone()), at: MonotonicClock.now() }));
    }

    /// Writes what is queued and the summary; returns the number of messages recorded.
    pub fn finish(mut self) -> anyhow::Result<u64> {
        self.stop()
    }

    fn stop(&mut self) -> anyhow::Result<u64> {
        let _ = self.entries.send(None);
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| anyhow::anyhow!("the recorder panicked"))?,
            None => Ok(0),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Err(e) = self.stop() {
            eprintln!("session recording: {e:#}");
        }
    }
}

struct Writer {
    mcap: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<String, u16>,
    schemas: BTreeMap<String, u16>,
    sequence: u32,
    arms: [(Side, ArmModel); 2],
    bases: [Isometry3<f64>; 2],
    model: GuqinModel,
}

impl Writer {
    fn run(mut self, rx: mpsc::Receiver<Option<Entry>>) -> anyhow::Result<u64> {
        let mut count = 0u64;
        let mut flushed = Instant::now();
        loop {
            match rx.recv_timeout(FLUSH_EVERY) {
                Ok(Some(entry)) => {
                    count += self.write(entry)?;
                }
                Ok(None) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
            if flushed.elapsed() >= FLUSH_EVERY {
                self.mcap.flush()?;
                flushed = Instant::now();
            }
        }
        // What arrived before the stop.
        while let Ok(Some(entry)) = rx.try_recv() {
            count += self.write(entry)?;
        }
        self.mcap.finish()?;
        Ok(count)
    }

    /// Writes one entry (and what is derived from it); returns the messages written.
    fn write(&mut self, entry: Entry) -> anyhow::Result<u64> {
        match entry {
            Entry::Sample { key, payload, at } => {
                let mut n = 0;
                // What is not a message is kept as it came, on a channel of its own, so that the
                // JSON channels stay JSON for every reader.
                let binary = payload.starts_with(b"GQB1");
                let message = if binary { split_binary(&payload).is_ok() } else { peek(&payload).is_ok() };
                if !message {
                    let channel = self.channel(&format!("{UNDECODABLE_TOPIC}/{key}"), None, RAW_ENCODING)?;
                    self.put(channel, &payload, at)?;
                    return Ok(1);
                }
                if binary {
                    if key.ends_with("/audio/pcm")
                        && let Ok(frame) = PcmFrame::from_bytes(&payload)
                    {
                        self.json(AUDIO_TOPIC, "foxglove.RawAudio", RAW_AUDIO, &raw_audio(&frame), at)?;
                        n += 1;
                    }
                    let channel = self.channel(&key, None, BINARY_ENCODING)?;
                    self.put(channel, &payload, at)?;
                    return Ok(n + 1);
                }
                // A JSON message: its schema is named after its type tag.
                let kind = peek(&payload).map(|h| h.kind).unwrap_or_else(|_| "undecodable".to_owned());
                if kind == "arm_state"
                    && let Ok(state) = decode::<ArmState>(&payload)
                {
                    let tf = self.transforms(&state, at);
                    self.json(TF_TOPIC, "foxglove.FrameTransforms", FRAME_TRANSFORMS, &tf, at)?;
                    n += 1;
                }
                let name = format!("guqin.{kind}");
                let schema = own_schema(&name);
                let channel = self.channel(&key, Some((&name, &schema)), "json")?;
                self.put(channel, &payload, at)?;
                Ok(n + 1)
            }
            Entry::Log { level, message, at } => {
                let msg = json!({"timestamp": time(at), "level": level as u8, "message": message, "name": "guqin", "file": "", "line": 0});
                self.json(LOG_TOPIC, "foxglove.Log", LOG, &msg, at)?;
                Ok(1)
            }
            Entry::Scene { geometry, at } => {
                let update = scene(&geometry, &self.model, at);
                self.json(SCENE_TOPIC, "foxglove.SceneUpdate", SCENE_UPDATE, &update, at)?;
                Ok(1)
            }
        }
    }

    fn json(&mut self, topic: &str, schema: &str, schema_json: &str, msg: &Value, at: Stamp) -> anyhow::Result<()> {
        let channel = self.channel(topic, Some((schema, schema_json)), "json")?;
        self.put(channel, &serde_json::to_vec(msg)?, at)
    }

    fn channel(&mut self, topic: &str, schema: Option<(&str, &str)>, encoding: &str) -> anyhow::Result<u16> {
        if let Some(c) = self.channels.get(topic) {
            return Ok(*c);
        }
        let schema_id = match schema {
            Some((name, text)) => match self.schemas.get(name) {
                Some(id) => *id,
                None => {
                    let id = self.mcap.add_schema(name, "jsonschema", text.as_bytes())?;
                    self.schemas.insert(name.to_owned(), id);
                    id
                }
            },
            None => 0,
        };
        let id = self.mcap.add_channel(schema_id, topic, encoding, &BTreeMap::new())?;
        self.channels.insert(topic.to_owned(), id);
        Ok(id)
    }

    fn put(&mut self, channel: u16, payload: &[u8], at: Stamp) -> anyhow::Result<()> {
        self.sequence += 1;
        let t = at.0.max(0) as u64;
        let header = MessageHeader { channel_id: channel, sequence: self.sequence, log_time: t, publish_time: t };
        self.mcap.write_to_known_channel(&header, payload)?;
        Ok(())
    }

    /// Every link frame of one arm at its measured joints: world -> base -> joints.
    fn transforms(&self, state: &ArmState, at: Stamp) -> Value {
        let i = usize::from(state.side == Side::Left);
        let (side, model) = &self.arms[i];
        let base_frame = format!("{side}_base");
        let mut transforms = vec![transform("world", &base_frame, &self.bases[i], at)];
        let mut parent = base_frame;
        let mut previous = Isometry3::identity();
        for (name, frame) in model.link_frames(&state.q_meas) {
            let child = format!("{side}_{name}");
            transforms.push(transform(&parent, &child, &(previous.inverse() * frame), at));
            previous = frame;
            parent = child;
        }
        json!({ "transforms": transforms })
    }
}

fn time(at: Stamp) -> Value {
    let t = at.0.max(0);
    json!({"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000})
}

fn transform(parent: &str, child: &str, iso: &Isometry3<f64>, at: Stamp) -> Value {
    let (t, q): (_, &UnitQuaternion<f64>) = (iso.translation.vector, &iso.rotation);
    json!({
        "timestamp": time(at), "parent_frame_id": parent, "child_frame_id": child,
        "translation": {"x": t.x, "y": t.y, "z": t.z},
        "rotation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w},
    })
}

fn raw_audio(frame: &PcmFrame) -> Value {
    let bytes: Vec<u8> = frame.samples.iter().flat_map(|s| s.to_le_bytes()).collect();
    json!({
        "timestamp": time(frame.header.t_ns),
        "data": base64::engine::general_purpose::STANDARD.encode(bytes),
        "format": "pcm-s16",
        "sample_rate": frame.header.sample_rate,
        "number_of_channels": 1,
    })
}

/// The guqin body as a cube and each string as a line, in the world frame.
fn scene(g: &GuqinGeometry, m: &GuqinModel, at: Stamp) -> Value {
    let world = g.world_from_guqin.iso();
    let point = |p: nalgebra::Point3<f64>| {
        let w = world * p;
        json!({"x": w.x, "y": w.y, "z": w.z})
    };
    let q = world.rotation;
    let strings: Vec<Value> = g.strings.iter().map(|s| json!({
        "type": 0, "pose": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
        "thickness": 0.0015, "scale_invariant": false, "points": [point(s.yueshan), point(s.longyin)],
        "color": {"r": 0.9, "g": 0.85, "b": 0.7, "a": 1.0}, "colors": [], "indices": [],
    })).collect();
    let (x0, x1) = (m.board_x[0], m.board_x[1]);
    let centre = point(nalgebra::Point3::new((x0 + x1) / 2.0, 0.0, -m.board_thickness / 2.0));
    json!({
        "deletions": [],
        "entities": [{
            "timestamp": time(at), "frame_id": "world", "id": "guqin", "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": false, "metadata": [], "arrows": [], "spheres": [], "cylinders": [], "triangles": [],
            "texts": [], "models": [],
            "cubes": [{
                "pose": {"position": centre, "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}},
                "size": {"x": x1 - x0, "y": m.board_width, "z": m.board_thickness},
                "color": {"r": 0.45, "g": 0.27, "b": 0.15, "a": 1.0},
            }],
            "lines": strings,
        }],
    })
}

/// The schema of one of our JSON messages: an object with the `type` tag and schema version
/// every message carries (the fields are those of the Rust type the name gives).
fn own_schema(name: &str) -> String {
    let kind = name.trim_start_matches("guqin.");
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": name,
        "type": "object",
        "properties": {"type": {"const": kind}, "schema": {"type": "integer"}},
        "required": ["type", "schema"],
    })
    .to_string()
}

/// The `timestamp` property of Foxglove's schemas ({sec, nsec}), as a literal for `concat!`.
macro_rules! time_schema {
    () => {
        r#""timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"#
    };
}

const RAW_AUDIO: &str = concat!(
    r#"{"title":"foxglove.RawAudio","description":"A single block of an audio bitstream","type":"object","properties":{"#,
    time_schema!(),
    r#""data":{"type":"string","contentEncoding":"base64"},"format":{"type":"string"},"#,
    r#""sample_rate":{"type":"integer","minimum":0},"number_of_channels":{"type":"integer","minimum":0}}}"#
);

const LOG: &str = concat!(
    r#"{"title":"foxglove.Log","description":"A log message","type":"object","properties":{"#,
    time_schema!(),
    r#""level":{"type":"integer","oneOf":[{"const":0},{"const":1},{"const":2},{"const":3},{"const":4},{"const":5}]},"#,
    r#""message":{"type":"string"},"name":{"type":"string"},"file":{"type":"string"},"line":{"type":"integer","minimum":0}}}"#
);

const FRAME_TRANSFORMS: &str = concat!(
    r#"{"title":"foxglove.FrameTransforms","description":"An array of FrameTransform messages","type":"object","properties":{"transforms":{"type":"array","items":{"#,
    r#""title":"foxglove.FrameTransform","type":"object","properties":{"#,
    time_schema!(),
    r#""parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"#,
    r#""translation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"#,
    r#""rotation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}}"#
);

const SCENE_UPDATE: &str = concat!(
    r#"{"title":"foxglove.SceneUpdate","description":"An update to the entities displayed in a 3D scene","type":"object","properties":{"#,
    r#""deletions":{"type":"array","items":{"type":"object"}},"#,
    r#""entities":{"type":"array","items":{"title":"foxglove.SceneEntity","type":"object","properties":{"#,
    r#""timestamp":{"type":"object"},"frame_id":{"type":"string"},"id":{"type":"string"},"lifetime":{"type":"object"},"#,
    r#""frame_locked":{"type":"boolean"},"metadata":{"type":"array"},"arrows":{"type":"array"},"cubes":{"type":"array"},"#,
    r#""spheres":{"type":"array"},"cylinders":{"type":"array"},"lines":{"type":"array"},"triangles":{"type":"array"},"#,
    r#""texts":{"type":"array"},"models":{"type":"array"}}}}}}"#
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_foxglove_schemas_are_json_with_their_titles() {
        for (s, title) in [
            (RAW_AUDIO, "foxglove.RawAudio"),
            (LOG, "foxglove.Log"),
            (FRAME_TRANSFORMS, "foxglove.FrameTransforms"),
            (SCENE_UPDATE, "foxglove.SceneUpdate"),
        ] {
            let v: Value = serde_json::from_str(s).unwrap_or_else(|e| panic!("{title}: {e}"));
            assert_eq!(v["title"], title);
        }
    }
}
