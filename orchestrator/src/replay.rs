//! `guqin replay`: a recorded session back on the bus. Every message of a `guqin/...` channel
//! goes out on its own key with its recorded payload, at its recorded pace (times `speed`); the
//! Foxglove channels, derived from those, are not replayed. With an output folder the replay
//! also listens to the audio it republishes and writes each trial's `trial-N.wav` as the live
//! run did, so `guqin eval` can score the replayed run.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use guqin_core::clock::{Epoch, Stamp};
use guqin_core::protocol::{PcmFrame, PerformStart, Schedule, decode};
use transport::{Bus, BusArgs};

use crate::record::BINARY_ENCODING;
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

fn read(path: &Path) -> anyhow::Result<Vec<Recorded>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).with_context(|| format!("{}: not an MCAP file", path.display()))? {
        let m = m.with_context(|| format!("{}: a damaged record", path.display()))?;
        if guqin_core::protocol::keys::is_system_key(&m.channel.topic) {
            out.push(Recorded {
                topic: m.channel.topic.clone(),
                log_time: m.log_time,
                binary: m.channel.message_encoding == BINARY_ENCODING,
                data: m.data.into_owned(),
            });
        }
    }
    out.sort_by_key(|m| m.log_time);
    Ok(out)
}

pub fn replay(opts: &ReplayOptions) -> anyhow::Result<Replayed> {
    let messages = read(&opts.session)?;
    let Some(first) = messages.first().map(|m| m.log_time) else {
        bail!("{}: no guqin messages recorded", opts.session.display())
    };
    let bus = Bus::observer(&BusArgs {
        rig: opts.rig.clone(),
        connect: opts.connect.clone(),
        listen: opts.listen.clone(),
        ..BusArgs::default()
    })?;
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
