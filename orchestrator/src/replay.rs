//! `guqin replay`: a recorded session back on the bus. Every message of a `guqin/...` channel
//! goes out on its own key with its recorded payload, at its recorded pace (times `speed`), and
//! the audio, kept only on `/audio`, goes out as the `audio/pcm` frames it was made from; the
//! other Foxglove channels, derived from those, are not replayed. With an output folder the replay
//! also listens to the audio it republishes and writes each trial's `trial-N.wav` as the live
//! run did, so `guqin eval` can score the replayed run.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use guqin_core::clock::{Epoch, Stamp};
use guqin_core::protocol::{BinaryMessage, PcmFrame, PerformStart, Schedule, decode};
use transport::{Bus, BusArgs};

use crate::record::{AUDIO_TOPIC, BINARY_ENCODING, pcm_of};
use crate::spool::PcmBuffer;
use run::scoring::trial_window;

pub struct ReplayOptions {
    pub session: PathBuf,
    pub rig: String,
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    /// Pace against the recording: 1 is real time, 0 as fast as the bus takes it.
    pub speed: f64,
    pub out: Option<PathBuf>,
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

/// The messages to put back, in log-time order: the `guqin/...` channels as they are, and
/// `/audio` as `audio/pcm` frames on `audio_key`.
fn read(path: &Path, audio_key: &str) -> anyhow::Result<Vec<Recorded>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    let mut next_sample = 0;
    for m in mcap::MessageStream::new(&bytes).with_context(|| format!("{}: not an MCAP file", path.display()))? {
        let m = m.with_context(|| format!("{}: a damaged record", path.display()))?;
        let topic = &m.channel.topic;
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
    let messages = read(&opts.session, &bus.keys().audio_pcm())?;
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
        bus.put_recorded(&m.topic, &m.data, m.binary)?;
        if schedule_key == m.topic.as_str() {
            schedule = decode(&m.data).ok();
        } else if start_key == m.topic.as_str()
            && let (Ok(start), Some(s)) = (decode::<PerformStart>(&m.data), &schedule)
        {
            trials.push(trial_window(s, Epoch(start.epoch_ns)));
        }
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
