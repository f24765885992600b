//! The audio node on the bus: a source's blocks through the `Listener`, every acoustic event
//! put on `audio/event`, the schedule to listen for taken from the bus.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use guqin_core::protocol::{FrameRequest, Node, PcmFrame, PcmHeader, Schedule, ScheduleWindow};
use transport::{Bus, BusError, ClockClient};

use crate::analysis::SAMPLE_RATE;
use crate::listener::Listener;
use crate::source::{MicSource, Next, Source, SourceError, TwinSource, WavSource};

#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
pub enum From {
    /// The twin's `audio/pcm` stream.
    Twin,
    /// An audio input device through cpal (`--device`, or the default input).
    Mic,
    /// A WAV file (`--wav`), played out in real time.
    Wav,
}

/// What the node listens to, and what it keeps of it.
#[derive(clap::Args, Debug, Clone)]
pub struct ListenArgs {
    #[arg(long, value_enum, default_value = "twin")]
    pub source: From,
    /// Input device by name (with --source mic); default: the system's default input.
    #[arg(long)]
    pub device: Option<String>,
    /// The recording to play (with --source wav).
    #[arg(long, required_if_eq("source", "wav"))]
    pub wav: Option<PathBuf>,
    /// Also write everything heard, at 48 kHz, to this WAV file when the node stops.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Stop after this many seconds (default: run until stopped, or to the end of --wav).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Publish what the input hears on audio/pcm, as the rig's microphone stream (with
    /// --source mic or wav; the twin's own stream is already there).
    #[arg(long)]
    pub publish: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Wav(#[from] guqin_core::wav::WavError),
    #[error("--source wav needs --wav FILE")]
    NoWav,
}

/// Opens the source `args` name; a real input is stamped on the performance clock, so its
/// events line up with the arms'.
fn open(bus: &Arc<Bus>, args: &ListenArgs) -> Result<Box<dyn Source>, NodeError> {
    let clock = || ClockClient::spawn(bus.clone(), Duration::from_millis(250)).clock();
    Ok(match args.source {
        From::Twin => Box::new(TwinSource::subscribe(bus)?),
        From::Mic => Box::new(MicSource::open(args.device.as_deref(), clock())?),
        From::Wav => Box::new(WavSource::open(args.wav.as_deref().ok_or(NodeError::NoWav)?, clock())?),
    })
}

/// Listens until `stop`, the end of the source or `--seconds`.
pub fn serve(bus: Arc<Bus>, args: &ListenArgs, stop: Arc<AtomicBool>) -> Result<(), NodeError> {
    let keys = bus.keys().clone();
    let mut source = open(&bus, args)?;
    let schedules = bus.subscribe::<Schedule>(&keys.schedule())?;
    let windows = bus.subscribe::<ScheduleWindow>(&keys.schedule_window())?;
    let mut listener = Listener::default();
    let take = |listener: &mut Listener, s: &Schedule| -> Result<(), BusError> {
        let ack = listener.take(s);
        if let Some(reason) = &ack.refused {
            tracing::warn!(schedule = s.id, %reason, "schedule refused");
        }
        bus.put_reliable(&keys.ack(Node::Audio), &ack)
    };
    // A node started after the schedule went out asks for it.
    if let Ok(s) = bus.query(&keys.schedule_service(), &FrameRequest {}, Duration::from_millis(300)) {
        take(&mut listener, &s)?;
    }
    let mut heard: Vec<f32> = Vec::new();
    let mut published = 0u64;
    let end = args.seconds.map(|s| Instant::now() + Duration::from_secs_f64(s));
    tracing::info!("audio node listening to {}", source.describe());
    while !stop.load(Ordering::Relaxed) && end.is_none_or(|e| Instant::now() < e) {
        for s in schedules.drain() {
            take(&mut listener, &s)?;
        }
        for w in windows.drain() {
            let Some(ack) = listener.extend(&w) else {
                tracing::warn!(
                    schedule = w.schedule_id,
                    window = w.index,
                    "window ahead of its turn; left for its re-put"
                );
                continue;
            };
            if let Some(reason) = &ack.refused {
                tracing::warn!(schedule = w.schedule_id, window = w.index, %reason, "schedule window refused");
            }
            bus.put_reliable(&keys.ack(Node::Audio), &ack)?;
        }
        let block = match source.next(Duration::from_millis(50))? {
            Next::Block(b) => b,
            Next::Idle => continue,
            Next::End => break,
        };
        if args.record.is_some() {
            heard.extend_from_slice(&block.samples);
        }
        if args.publish && args.source != From::Twin {
            let header = PcmHeader {
                sample_rate: SAMPLE_RATE,
                start_sample: published,
                t_ns: block.t,
                count: block.samples.len(),
            };
            let samples = block.samples.iter().map(|x| guqin_core::wav::to_pcm16(f64::from(*x))).collect();
            bus.put_binary(&keys.audio_pcm(), &PcmFrame { header, samples })?;
            published += block.samples.len() as u64;
        }
        for ev in listener.hear(&block) {
            bus.put(&keys.audio_event(), &ev)?;
        }
    }
    if let Some(path) = &args.record {
        let pcm: Vec<i16> = heard.iter().map(|x| guqin_core::wav::to_pcm16(f64::from(*x))).collect();
        guqin_core::wav::write_mono_i16(path, &pcm)?;
        tracing::info!("wrote {} ({:.1} s heard)", path.display(), pcm.len() as f64 / f64::from(SAMPLE_RATE));
    }
    Ok(())
}
