//! `guqin replay`: a recorded session back on the bus. Every message of a `guqin/...` channel
//! goes out on its own key with its recorded payload, at its recorded pace (times `speed`), and
//! the audio, kept only on `/audio`, goes out as the `audio/pcm` frames it was made from; the
//! other Foxglove channels, derived from those, are not replayed. With an output folder the replay
//! also listens to the audio it republishes and writes each trial's `trial-N.wav` as the live
//! run did, so `guqin eval` can score the replayed run. With `foxglove`, every recorded channel
//! but the binary ones is also served to the Foxglove app as it is replayed (`viewer`), its
//! messages at their recorded log times.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use guqin_core::clock::{Epoch, Stamp};
use guqin_core::protocol::{BinaryMessage, PcmFrame, PerformStart, Schedule, decode};
use transport::{Bus, BusArgs};

use crate::session::record::{AUDIO_TOPIC, BINARY_ENCODING, RAW_ENCODING, pcm_of};
use crate::session::spool::PcmBuffer;
use crate::view::server::Viewer;
use run::scoring::trial_window;

pub struct ReplayOptions {
    pub session: PathBuf,
    pub rig: String,
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    /// Pace against the recording: 1 is real time, 0 as fast as the bus takes it.
    pub speed: f64,
    pub out: Option<PathBuf>,
    /// Serve the replay to the Foxglove app here.
    pub foxglove: Option<std::net::SocketAddr>,
}

/// What a replay sent, and the trial recordings it wrote.
pub struct Replayed {
    pub messages: usize,
    pub wavs: Vec<PathBuf>,
}

struct Recorded {
    topic: String,
    log_time: u64,
    binary: bool,
    data: Vec<u8>,
}

/// A recorded message as a viewer is shown it: its channel, log time and payload.
struct Viewed {
    channel: u16,
    log_time: u64,
    data: Vec<u8>,
}

/// A recorded channel as it is advertised to viewers: topic, schema (name, encoding, data)
/// and message encoding.
type ViewedChannel = (String, Option<(String, String, Vec<u8>)>, String);

/// The messages to put back, in log-time order: the `guqin/...` channels as they are, and
/// `/audio` as `audio/pcm` frames on `audio_key`; where `viewed`, every message of a channel
/// that is not binary into it, and its channels.
fn read(
    path: &Path,
    audio_key: &str,
    mut viewed: Option<(&mut Vec<Viewed>, &mut BTreeMap<u16, ViewedChannel>)>,
) -> anyhow::Result<Vec<Recorded>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    let mut next_sample = 0;
    for m in mcap::MessageStream::new(&bytes).with_context(|| format!("{}: not an MCAP file", path.display()))? {
        let m = m.with_context(|| format!("{}: a damaged record", path.display()))?;
        let topic = &m.channel.topic;
        let encoding = &m.channel.message_encoding;
        if let Some((messages, channels)) =
            viewed.as_mut().filter(|_| ![BINARY_ENCODING, RAW_ENCODING].contains(&encoding.as_str()))
        {
            channels.entry(m.channel.id).or_insert_with(|| {
                let schema = m.channel.schema.as_ref().map(|s| (s.name.clone(), s.encoding.clone(), s.data.to_vec()));
                (topic.clone(), schema, encoding.clone())
            });
            messages.push(Viewed { channel: m.channel.id, log_time: m.log_time, data: m.data.to_vec() });
        }
        if guqin_core::protocol::keys::is_system_key(topic) {
            out.push(Recorded {
                topic: topic.clone(),
                log_time: m.log_time,
                binary: m.channel.message_encoding == BINARY_ENCODING,
                data: m.data.into_owned(),
            });
        } else if topic == AUDIO_TOPIC {
            let frame = pcm_of(&m.data, next_sample)
                .with_context(|| format!("{}: /audio at log time {} ns", path.display(), m.log_time))?;
            next_sample += frame.samples.len() as u64;
            out.push(Recorded {
                topic: audio_key.to_owned(),
                log_time: m.log_time,
                binary: true,
                data: frame.to_bytes(),
            });
        }
    }
    // Stable: messages of one log time keep the order they were recorded in.
    out.sort_by_key(|m| m.log_time);
    Ok(out)
}

pub fn replay(opts: &ReplayOptions) -> anyhow::Result<Replayed> {
    let bus = Bus::observer(&BusArgs {
        rig: opts.rig.clone(),
        connect: opts.connect.clone(),
        listen: opts.listen.clone(),
        ..BusArgs::default()
    })?;
    let (mut views, mut channels) = (Vec::new(), BTreeMap::new());
    let viewed = opts.foxglove.is_some().then_some((&mut views, &mut channels));
    let messages = read(&opts.session, &bus.keys().audio_pcm(), viewed)?;
    views.sort_by_key(|v| v.log_time);
    let mut viewer = opts.foxglove.map(Viewer::start).transpose()?;
    if let Some(v) = &mut viewer {
        eprintln!("foxglove: serving the replay on port {} (layout: foxglove/guqin-layout.json)", v.port());
        for (id, (topic, schema, encoding)) in &channels {
            let schema = schema.as_ref().map(|(n, e, d)| (n.as_str(), e.as_str(), d.as_slice()));
            v.advertise(*id, topic, schema, encoding)?;
        }
    }
    let mut views = views.into_iter().peekable();
    let Some(first) = messages.first().map(|m| m.log_time) else {
        bail!("{}: no guqin messages recorded", opts.session.display())
    };
    let pcm = PcmBuffer::new().context("a spool for the audio stream")?;
    let heard = pcm.clone();
    let _audio = bus.on_binary::<PcmFrame, _>(&bus.keys().audio_pcm(), move |f| heard.insert(f))?;
    let (schedule_key, start_key) = (bus.keys().schedule(), bus.keys().perform_start());
    let mut schedule: Option<Schedule> = None;
    let mut trials: Vec<(Stamp, Stamp)> = Vec::new();
    let started = Instant::now();
    for m in &messages {
        if opts.speed > 0.0 {
            let due = Duration::from_nanos(m.log_time - first).div_f64(opts.speed);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        while let Some(v) = views.next_if(|v| v.log_time <= m.log_time) {
            if let Some(viewer) = &mut viewer {
                viewer.log(v.channel, &v.data, Stamp(v.log_time as i64));
            }
        }
        bus.put_recorded(&m.topic, &m.data, m.binary)?;
        if schedule_key == m.topic.as_str() {
            schedule = decode(&m.data).ok();
        } else if start_key == m.topic.as_str()
            && let (Ok(start), Some(s)) = (decode::<PerformStart>(&m.data), &schedule)
        {
            trials.push(trial_window(s, Epoch(start.epoch_ns)));
        }
    }
    if let Some(mut v) = viewer {
        for rest in views {
            v.log(rest.channel, &rest.data, Stamp(rest.log_time as i64));
        }
        // What is held or queued goes out before the server stops.
        std::thread::sleep(Duration::from_millis(500));
        v.release();
        std::thread::sleep(Duration::from_millis(500));
    }
    let mut wavs = Vec::new();
    if let Some(dir) = &opts.out {
        // What is still in flight arrives before the recordings are cut.
        std::thread::sleep(Duration::from_millis(500));
        std::fs::create_dir_all(dir)?;
        for (i, (from, end)) in trials.iter().enumerate() {
            let path = dir.join(format!("trial-{}.wav", i + 1));
            guqin_core::wav::write_mono_i16(&path, &pcm.recording(*from, *end)?.1)?;
            wavs.push(path);
        }
    }
    Ok(Replayed { messages: messages.len(), wavs })
}
