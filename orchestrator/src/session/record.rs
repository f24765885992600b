//! The session recording: every sample under `guqin/{rig}/**` into `session.mcap` as it
//! arrives, in zstd chunks closed at least every `FLUSH_EVERY` (a crash loses at most the last
//! one). Each key is a channel carrying its payload unchanged (JSON messages as `json` with the
//! message's schema, binary frames as `gqb1`), so a replay can put it back on the bus; beside
//! them, Foxglove's well-known messages (the SDK's types, protobuf): `/audio`
//! (foxglove.RawAudio), `/log` (foxglove.Log), `/tf` (foxglove.FrameTransforms of both arms'
//! links, from FK of the measured joints), `/joint_states` (foxglove.JointStates: the measured
//! joints), `/scene` (foxglove.SceneUpdate: the guqin's body, strings and hui, and the
//! fingertips), `/robot_description` (the arms' URDF, `std_msgs/String` as JSON, where the app's
//! 3D panel looks for a robot) and `/markers` (foxglove.SceneUpdate: the events on the strings,
//! commanded and heard as they come, then by their outcome once a trial is scored); the
//! commanded and heard events also go on `/log`. The scene and the robot are sent again every
//! `SCENE_EVERY` and `ROBOT_EVERY`, for a viewer that connects late. With `--ros2` the same data
//! goes to the ROS 2 topics too (`view::ros2`), from this thread.
//!
//! The audio is kept once: the `audio/pcm` frames go to `/audio` only, which carries all a replay
//! needs to put them back (`pcm_of`). The SDK's own MCAP writer is not used because a replay needs
//! each message's log time as it arrived, and our channels' payloads as they came.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context;
use audio::eval::EventOutcome;
use foxglove::Encode;
use foxglove::schemas::{
    FrameTransform, FrameTransforms, JointState, JointStates, Log, RawAudio, SceneUpdate, Vector3,
};
use guqin_core::clock::{Clock, MonotonicClock, Stamp};
use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::codec::{peek, split_binary};
use guqin_core::protocol::{
    AcousticEvent, AcousticKind, ArmEvent, ArmEventKind, ArmState, BinaryMessage, Message, PcmFrame, PcmHeader, Phase,
    Schedule, Side, decode,
};
use guqin_core::rig::Rig;
use guqin_core::robot::ArmModel;
use mcap::records::MessageHeader;
use nalgebra::{Isometry3, UnitQuaternion};
use serde_json::json;
use transport::Bus;

use crate::view::ros2::{self, Feed, Frame};
use crate::view::scene::{self, quaternion, time};
use crate::view::server::Viewer;

/// Chunks are closed and written out at least this often.
const FLUSH_EVERY: Duration = Duration::from_millis(100);
/// The scene and the robot are sent again this often.
const SCENE_EVERY: Duration = Duration::from_secs(1);
const ROBOT_EVERY: Duration = Duration::from_secs(5);
/// Topic names of the Foxglove channels.
pub const AUDIO_TOPIC: &str = "/audio";
pub const LOG_TOPIC: &str = "/log";
pub const TF_TOPIC: &str = "/tf";
pub const SCENE_TOPIC: &str = "/scene";
pub const JOINTS_TOPIC: &str = "/joint_states";
pub const ROBOT_TOPIC: &str = "/robot_description";
pub const MARKERS_TOPIC: &str = "/markers";
/// The schema the app's 3D panel reads a URDF from: a string field `data`.
const ROBOT_SCHEMA: &str = "std_msgs/String";
/// Message encoding of our binary frames (`GQB1 | header length | JSON header | payload`).
pub const BINARY_ENCODING: &str = "gqb1";
/// Payloads that were not messages, under `/undecodable/<key>`, as they came.
pub const UNDECODABLE_TOPIC: &str = "/undecodable";
pub const RAW_ENCODING: &str = "application/octet-stream";

/// Severity of a `/log` line (foxglove.Log levels).
#[derive(Debug, Clone, Copy)]
pub enum Level {
    Info = 2,
    Warning = 3,
    Error = 4,
}

enum Entry {
    Sample {
        key: String,
        payload: Vec<u8>,
        at: Stamp,
    },
    Log {
        level: Level,
        message: String,
        at: Stamp,
    },
    // Boxed: a geometry or a schedule is far larger than the samples that make up most of the
    // stream.
    Scene {
        geometry: Box<GuqinGeometry>,
        at: Stamp,
    },
    /// The schedule the arms play next, whose events the markers show.
    Plan(Box<Schedule>),
    /// A trial starts: the last one's markers go.
    Trial {
        at: Stamp,
    },
    /// A trial is scored.
    Outcomes {
        outcomes: Vec<EventOutcome>,
        at: Stamp,
    },
}

/// Records the bus into a file until dropped or finished.
pub struct Recorder {
    entries: mpsc::Sender<Option<Entry>>,
    thread: Option<std::thread::JoinHandle<anyhow::Result<u64>>>,
    _sub: transport::Subscription,
}

impl Recorder {
    /// Records into `path`; each channel recorded is also served to `viewer`'s clients (the
    /// binary and undecodable ones excepted), and the arms, the instrument, the log and the
    /// events are published on ROS 2 topics through `ros2`.
    pub fn start(
        bus: &Bus,
        path: &Path,
        rig: &Rig,
        viewer: Option<Viewer>,
        ros2: Option<ros2_bridge::Bridge>,
    ) -> anyhow::Result<Recorder> {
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
        let urdf = scene::urdf(rig)?;
        let ros2 = ros2.map(|b| Feed::start(b, urdf.clone(), ros2::bases(rig))).transpose()?;
        let robot = json!({ "data": urdf }).to_string();
        let writer = Writer {
            mcap: writer,
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            sequence: 0,
            arms,
            bases,
            rig: rig.clone(),
            robot,
            geometry: None,
            schedule: None,
            scene_sent: None,
            robot_sent: None,
            viewer,
            ros2,
        };
        let thread = std::thread::spawn(move || writer.run(rx));
        Ok(Recorder { entries: tx, thread: Some(thread), _sub: sub })
    }

    /// A line on `/log`.
    pub fn log(&self, level: Level, message: impl Into<String>) {
        let _ = self.entries.send(Some(Entry::Log { level, message: message.into(), at: MonotonicClock.now() }));
    }

    /// The instrument on `/scene` (and the arms on `/robot_description`), from now on.
    pub fn scene(&self, geometry: &GuqinGeometry) {
        let _ =
            self.entries.send(Some(Entry::Scene { geometry: Box::new(geometry.clone()), at: MonotonicClock.now() }));
    }

    /// The schedule whose events the markers show.
    pub fn plan(&self, schedule: &Schedule) {
        let _ = self.entries.send(Some(Entry::Plan(Box::new(schedule.clone()))));
    }

    /// A trial starts: the markers of the one before go.
    pub fn trial(&self) {
        let _ = self.entries.send(Some(Entry::Trial { at: MonotonicClock.now() }));
    }

    /// A scored trial's outcomes, as markers on the strings.
    pub fn outcomes(&self, outcomes: &[EventOutcome]) {
        let _ = self.entries.send(Some(Entry::Outcomes { outcomes: outcomes.to_vec(), at: MonotonicClock.now() }));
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
    rig: Rig,
    /// The `/robot_description` message.
    robot: String,
    geometry: Option<GuqinGeometry>,
    schedule: Option<Schedule>,
    /// When the scene and the robot were last sent (None: due).
    scene_sent: Option<Instant>,
    robot_sent: Option<Instant>,
    viewer: Option<Viewer>,
    ros2: Option<Feed>,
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
            count += self.again(MonotonicClock.now())?;
            if flushed.elapsed() >= FLUSH_EVERY {
                self.mcap.flush()?;
                flushed = Instant::now();
            }
            if let Some(viewer) = &mut self.viewer {
                viewer.release();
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
                        self.typed(AUDIO_TOPIC, &raw_audio(&frame), at)?;
                        return Ok(1);
                    }
                    let channel = self.channel(&key, None, BINARY_ENCODING)?;
                    self.put(channel, &payload, at)?;
                    return Ok(1);
                }
                // A JSON message: its schema is named after its type tag.
                let kind = peek(&payload).map(|h| h.kind).unwrap_or_else(|_| "undecodable".to_owned());
                if kind == "arm_state"
                    && let Ok(state) = decode::<ArmState>(&payload)
                {
                    let (base, links) = self.frames(&state);
                    let tf = FrameTransforms {
                        transforms: std::iter::once(&base).chain(&links).map(|f| transform(f, at)).collect(),
                    };
                    self.typed(TF_TOPIC, &tf, at)?;
                    let joints = self.joints(&state, at);
                    if let Some(feed) = &mut self.ros2 {
                        let names = joints.joints.iter().map(|j| j.name.clone()).collect();
                        feed.arm(names, &state.q_meas, &links, at);
                    }
                    self.typed(JOINTS_TOPIC, &joints, at)?;
                    n += 2;
                }
                n += self.markers(&kind, &payload, at)?;
                let name = format!("guqin.{kind}");
                let schema = own_schema(&name);
                let channel = self.channel(&key, Some((&name, "jsonschema", schema.as_bytes())), "json")?;
                self.put(channel, &payload, at)?;
                Ok(n + 1)
            }
            Entry::Log { level, message, at } => {
                if let Some(feed) = &mut self.ros2 {
                    let level = match level {
                        Level::Info => ros2_bridge::LogLevel::Info,
                        Level::Warning => ros2_bridge::LogLevel::Warn,
                        Level::Error => ros2_bridge::LogLevel::Error,
                    };
                    feed.log(level, &message, at);
                }
                let log = Log {
                    timestamp: Some(time(at)),
                    level: level as i32,
                    message,
                    name: "guqin".into(),
                    ..Log::default()
                };
                self.typed(LOG_TOPIC, &log, at)?;
                Ok(1)
            }
            Entry::Scene { geometry, at } => {
                if let Some(feed) = &mut self.ros2 {
                    feed.located(&geometry.world_from_guqin.iso(), at);
                }
                self.geometry = Some(*geometry);
                (self.scene_sent, self.robot_sent) = (None, None);
                self.again(at)
            }
            Entry::Plan(schedule) => {
                self.schedule = Some(*schedule);
                Ok(0)
            }
            Entry::Trial { at } => {
                self.typed(MARKERS_TOPIC, &SceneUpdate { deletions: vec![scene::clear(at)], entities: vec![] }, at)?;
                Ok(1)
            }
            Entry::Outcomes { outcomes, at } => {
                if let Some(feed) = &mut self.ros2 {
                    feed.scored(&outcomes, at);
                }
                let (Some(g), Some(s)) = (&self.geometry, &self.schedule) else { return Ok(0) };
                let update = scene::outcomes(g, &self.rig, &s.events, &outcomes, at);
                self.typed(MARKERS_TOPIC, &update, at)?;
                Ok(1)
            }
        }
    }

    /// The scene and the robot at `at`, each if it is due (once the instrument is located).
    fn again(&mut self, at: Stamp) -> anyhow::Result<u64> {
        let Some(g) = &self.geometry else { return Ok(0) };
        let due = |sent: Option<Instant>, every: Duration| sent.is_none_or(|t| t.elapsed() >= every);
        let mut n = 0;
        if due(self.scene_sent, SCENE_EVERY) {
            let mut entities = vec![scene::instrument(g, &self.rig.guqin.model, at)];
            entities.extend(scene::fingertips(&self.rig, &self.arms, at)?);
            self.typed(SCENE_TOPIC, &SceneUpdate { deletions: vec![], entities }, at)?;
            self.scene_sent = Some(Instant::now());
            n += 1;
        }
        if due(self.robot_sent, ROBOT_EVERY) {
            let schema = robot_schema();
            let channel = self.channel(ROBOT_TOPIC, Some((ROBOT_SCHEMA, "jsonschema", schema.as_bytes())), "json")?;
            let robot = self.robot.clone();
            self.put(channel, robot.as_bytes(), at)?;
            self.robot_sent = Some(Instant::now());
            n += 1;
        }
        Ok(n)
    }

    /// The markers (and `/log` lines) of a commanded pluck or a heard note; the number of
    /// messages written.
    fn markers(&mut self, kind: &str, payload: &[u8], at: Stamp) -> anyhow::Result<u64> {
        self.ros2_event(kind, payload, at);
        let Some(g) = &self.geometry else { return Ok(0) };
        let (update, line) = if kind == ArmEvent::TYPE
            && let Ok(e) = decode::<ArmEvent>(payload)
            && e.side == Side::Right
            && e.kind == (ArmEventKind::Phase { phase: Phase::Pluck })
            && let Some(event) = e.event.and_then(|i| self.schedule.as_ref()?.events.iter().find(|s| s.index == i))
        {
            let strings: Vec<String> = event.notes().map(|(s, a, _)| format!("string {s} {}", a.mode_name())).collect();
            let line = format!("event {}: pluck {}", event.index, strings.join(" with "));
            (scene::commanded(g, &self.rig, event, at), line)
        } else if kind == AcousticEvent::TYPE
            && let Ok(a) = decode::<AcousticEvent>(payload)
        {
            let how = if a.kind == AcousticKind::Slide { "slid to" } else { "heard" };
            let on = a.string.map_or("no string".to_owned(), |s| format!("string {s}"));
            let line = format!("{how} {:.1} Hz on {on}", a.f0_hz);
            match a.string {
                Some(s) => (scene::heard(g, &self.rig, s, at), line),
                None => {
                    self.write(Entry::Log { level: Level::Info, message: line, at })?;
                    return Ok(1);
                }
            }
        } else {
            return Ok(0);
        };
        self.typed(MARKERS_TOPIC, &update, at)?;
        self.write(Entry::Log { level: Level::Info, message: line, at })?;
        Ok(2)
    }

    /// A commanded pluck or a heard note on the ROS 2 `/events` topic.
    fn ros2_event(&mut self, kind: &str, payload: &[u8], at: Stamp) {
        let Some(feed) = &mut self.ros2 else { return };
        if kind == ArmEvent::TYPE
            && let Ok(e) = decode::<ArmEvent>(payload)
            && e.side == Side::Right
            && e.kind == (ArmEventKind::Phase { phase: Phase::Pluck })
            && let Some(event) = e.event.and_then(|i| self.schedule.as_ref()?.events.iter().find(|s| s.index == i))
        {
            feed.commanded(event, at);
        } else if kind == AcousticEvent::TYPE
            && let Ok(a) = decode::<AcousticEvent>(payload)
        {
            feed.heard(&a, at);
        }
    }

    /// One of Foxglove's well-known messages, in the SDK's encoding under its schema.
    fn typed<M: Encode>(&mut self, topic: &str, msg: &M, at: Stamp) -> anyhow::Result<()> {
        let schema = M::get_schema().with_context(|| format!("{topic}: a Foxglove type without a schema"))?;
        let channel =
            self.channel(topic, Some((&schema.name, &schema.encoding, &schema.data)), &M::get_message_encoding())?;
        let mut bytes = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
        msg.encode(&mut bytes).map_err(|e| anyhow::anyhow!("encoding {topic}: {e}"))?;
        self.put(channel, &bytes, at)
    }

    fn channel(&mut self, topic: &str, schema: Option<(&str, &str, &[u8])>, encoding: &str) -> anyhow::Result<u16> {
        if let Some(c) = self.channels.get(topic) {
            return Ok(*c);
        }
        let schema_id = match schema {
            Some((name, schema_encoding, data)) => match self.schemas.get(name) {
                Some(id) => *id,
                None => {
                    let id = self.mcap.add_schema(name, schema_encoding, data)?;
                    self.schemas.insert(name.to_owned(), id);
                    id
                }
            },
            None => 0,
        };
        let id = self.mcap.add_channel(schema_id, topic, encoding, &BTreeMap::new())?;
        self.channels.insert(topic.to_owned(), id);
        if let Some(viewer) = self.viewer.as_mut().filter(|_| ![BINARY_ENCODING, RAW_ENCODING].contains(&encoding)) {
            viewer.advertise(id, topic, schema, encoding)?;
        }
        Ok(id)
    }

    fn put(&mut self, channel: u16, payload: &[u8], at: Stamp) -> anyhow::Result<()> {
        self.sequence += 1;
        let t = at.0.max(0) as u64;
        let header = MessageHeader { channel_id: channel, sequence: self.sequence, log_time: t, publish_time: t };
        self.mcap.write_to_known_channel(&header, payload)?;
        if let Some(viewer) = &mut self.viewer {
            viewer.log(channel, payload, at);
        }
        Ok(())
    }

    /// One arm's measured joints, each named `{side}_{joint}`.
    fn joints(&self, state: &ArmState, at: Stamp) -> JointStates {
        let (side, model) = &self.arms[usize::from(state.side == Side::Left)];
        let joints = model
            .joint_names
            .iter()
            .zip(state.q_meas)
            .map(|(name, q)| JointState {
                name: scene::link_frame(*side, name),
                position: Some(q),
                ..JointState::default()
            })
            .collect();
        JointStates { timestamp: Some(time(at)), joints }
    }

    /// One arm at its measured joints: its base in the world, and each link frame in the one
    /// before it, from the base.
    fn frames(&self, state: &ArmState) -> (Frame, Vec<Frame>) {
        let i = usize::from(state.side == Side::Left);
        let (side, model) = &self.arms[i];
        let base_frame = scene::base_frame(*side);
        let base = Frame { parent: "world".into(), child: base_frame.clone(), pose: self.bases[i] };
        let mut links = Vec::new();
        let mut parent = base_frame;
        let mut previous = Isometry3::identity();
        for (name, frame) in model.link_frames(&state.q_meas) {
            let child = scene::link_frame(*side, name);
            links.push(Frame { parent: parent.clone(), child: child.clone(), pose: previous.inverse() * frame });
            previous = frame;
            parent = child;
        }
        (base, links)
    }
}

fn transform(f: &Frame, at: Stamp) -> FrameTransform {
    let (t, q): (_, &UnitQuaternion<f64>) = (f.pose.translation.vector, &f.pose.rotation);
    FrameTransform {
        timestamp: Some(time(at)),
        parent_frame_id: f.parent.clone(),
        child_frame_id: f.child.clone(),
        translation: Some(Vector3 { x: t.x, y: t.y, z: t.z }),
        rotation: Some(quaternion(q)),
    }
}

fn raw_audio(frame: &PcmFrame) -> RawAudio {
    let bytes: Vec<u8> = frame.samples.iter().flat_map(|s| s.to_le_bytes()).collect();
    RawAudio {
        timestamp: Some(time(frame.header.t_ns)),
        data: bytes.into(),
        format: "pcm-s16".into(),
        sample_rate: frame.header.sample_rate,
        number_of_channels: 1,
    }
}

/// The `audio/pcm` frame a recorded `/audio` message was made from. The recording does not keep
/// `start_sample`, so the caller numbers the samples on from `start_sample` (the frames of one
/// recording follow one another without loss: the recorder blocks rather than drop).
pub fn pcm_of(raw_audio: &[u8], start_sample: u64) -> anyhow::Result<PcmFrame> {
    let audio = <RawAudio as foxglove::Decode>::decode(raw_audio).context("a damaged /audio message")?;
    if audio.format != "pcm-s16" || audio.number_of_channels != 1 || audio.data.len() % 2 != 0 {
        anyhow::bail!(
            "an /audio message of {} channel(s) in {:?} ({} bytes): not the mono pcm-s16 this system records",
            audio.number_of_channels,
            audio.format,
            audio.data.len()
        );
    }
    let samples: Vec<i16> = audio.data.chunks_exact(2).map(|c| i16::from_le_bytes([c[0], c[1]])).collect();
    let t = audio.timestamp.unwrap_or_default();
    let header = PcmHeader {
        sample_rate: audio.sample_rate,
        start_sample,
        t_ns: Stamp(i64::from(t.sec()) * 1_000_000_000 + i64::from(t.nsec())),
        count: samples.len(),
    };
    Ok(PcmFrame { header, samples })
}

/// The schema of the `/robot_description` message: the URDF in `data`.
fn robot_schema() -> String {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": ROBOT_SCHEMA,
        "type": "object",
        "properties": {"data": {"type": "string"}},
        "required": ["data"],
    })
    .to_string()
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

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(start_sample: u64, t_ns: i64, samples: Vec<i16>) -> PcmFrame {
        PcmFrame {
            header: PcmHeader { sample_rate: 48_000, start_sample, t_ns: Stamp(t_ns), count: samples.len() },
            samples,
        }
    }

    fn encoded(frame: &PcmFrame) -> Vec<u8> {
        let mut bytes = Vec::new();
        raw_audio(frame).encode(&mut bytes).unwrap();
        bytes
    }

    #[test]
    fn a_recorded_audio_message_gives_back_its_frame_numbered_on_from_the_caller() {
        let f = frame(4_800, 1_234_567_891, vec![0, 1, -1, i16::MAX, i16::MIN]);
        let back = pcm_of(&encoded(&f), 9).unwrap();
        assert_eq!(back, PcmFrame { header: PcmHeader { start_sample: 9, ..f.header }, ..f });
    }

    #[test]
    fn a_damaged_or_foreign_audio_message_is_refused_by_name() {
        let mut stereo = raw_audio(&frame(0, 0, vec![1, 2]));
        stereo.number_of_channels = 2;
        let mut bytes = Vec::new();
        stereo.encode(&mut bytes).unwrap();
        let e = pcm_of(&bytes, 0).unwrap_err().to_string();
        assert!(e.contains("2 channel(s)"), "{e}");
        let e = format!("{:#}", pcm_of(&[0xff, 0xff, 0xff], 0).unwrap_err());
        assert!(e.contains("damaged /audio"), "{e}");
    }
}
