//! audio-node: hears the twin's `audio/pcm` stream, a microphone or a WAV file, and publishes
//! every acoustic event on `audio/event`, with the string candidates of the current schedule.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::Context;
use audio::analysis::{Analyzer, Listening, SAMPLE_RATE};
use audio::source::{MicSource, Next, Source, TwinSource, WavSource};
use clap::{Parser, ValueEnum};
use guqin_core::protocol::*;
use transport::{ClockClient, NodeArgs, NodeStart};

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum From {
    /// The twin's `audio/pcm` stream.
    Twin,
    /// An audio input device through cpal (`--device`, or the default input).
    Mic,
    /// A WAV file (`--wav`), played out in real time.
    Wav,
}

#[derive(Parser)]
#[command(about = "Audio node: PCM in, acoustic events (onset, string, f0, loudness, SNR) out")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    #[arg(long, value_enum, default_value = "twin")]
    source: From,
    /// Input device by name (with --source mic); default: the system's default input.
    #[arg(long)]
    device: Option<String>,
    /// The recording to play (with --source wav).
    #[arg(long, required_if_eq("source", "wav"))]
    wav: Option<PathBuf>,
    /// Also write everything heard, at 48 kHz, to this WAV file when the node stops.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Stop after this many seconds (default: run until stopped, or to the end of --wav).
    #[arg(long)]
    seconds: Option<f64>,
    /// Publish what the input hears on audio/pcm, as the rig's microphone stream (with
    /// --source mic or wav; the twin's own stream is already there).
    #[arg(long)]
    publish: bool,
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("audio-node: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let NodeStart { bus, rig: _, stop } = transport::start(Node::Audio, &cli.node)?;
    let keys = bus.keys().clone();
    // A real input is stamped on the performance clock, so its events line up with the arms'.
    let clock = || ClockClient::spawn(bus.clone(), Duration::from_millis(250)).clock();
    let mut source: Box<dyn Source> = match cli.source {
        From::Twin => Box::new(TwinSource::subscribe(&bus)?),
        From::Mic => Box::new(MicSource::open(cli.device.as_deref(), clock())?),
        From::Wav => Box::new(WavSource::open(cli.wav.as_deref().context("--source wav needs --wav FILE")?, clock())?),
    };
    let schedules = bus.subscribe::<Schedule>(&keys.schedule())?;
    // A schedule names the pitches to listen for; it is acknowledged, or refused if invalid.
    let take = |s: &Schedule| -> anyhow::Result<Option<Analyzer>> {
        let ack = ScheduleAck::of(Node::Audio, s);
        bus.put_reliable(&keys.ack(Node::Audio), &ack)?;
        if let Some(reason) = &ack.refused {
            tracing::warn!(schedule = s.id, %reason, "schedule refused");
            return Ok(None);
        }
        Ok(Some(Analyzer::new(Listening::of(&s.tuning, s.events.iter().map(|e| (e.string, e.articulation, e.t_k))))))
    };
    let mut analyzer: Option<Analyzer> = None;
    if let Ok(s) =
        bus.query::<FrameRequest, Schedule>(&keys.schedule_service(), &FrameRequest {}, Duration::from_millis(300))
    {
        analyzer = take(&s)?;
    }
    // The analyser's sample count, and the performance time of the newest block's first sample.
    let mut analysed = 0u64;
    let mut heard: Vec<f32> = Vec::new();
    let mut published = 0u64;
    let end = cli.seconds.map(|s| Instant::now() + Duration::from_secs_f64(s));
    tracing::info!("audio node listening to {}", source.describe());
    while !stop.load(Ordering::Relaxed) && end.is_none_or(|e| Instant::now() < e) {
        for s in schedules.drain() {
            if let Some(a) = take(&s)? {
                analyzer = Some(a);
                analysed = 0;
            }
        }
        let block = match source.next(Duration::from_millis(50))? {
            Next::Block(b) => b,
            Next::Idle => continue,
            Next::End => break,
        };
        if cli.record.is_some() {
            heard.extend_from_slice(&block.samples);
        }
        if cli.publish && cli.source != From::Twin {
            let header = PcmHeader {
                sample_rate: SAMPLE_RATE,
                start_sample: published,
                t_ns: block.t_ns,
                count: block.samples.len(),
            };
            let samples = block.samples.iter().map(|x| guqin_core::wav::to_pcm16(f64::from(*x))).collect();
            bus.put_binary(&keys.audio_pcm(), &PcmFrame { header, samples })?;
            published += block.samples.len() as u64;
        }
        let Some(a) = analyzer.as_mut() else { continue };
        let anchor = (analysed, block.t_ns);
        analysed += block.samples.len() as u64;
        for d in a.push(&block.samples) {
            let dt_ns = (d.onset_sample as i64 - anchor.0 as i64) * 1_000_000_000 / i64::from(SAMPLE_RATE);
            let ev = AcousticEvent {
                t_on_ns: anchor.1 + dt_ns,
                string: d.string,
                f0_hz: d.f0,
                confidence: d.confidence,
                loudness_dbfs: d.loudness_dbfs,
                snr_db: d.snr_db,
            };
            bus.put(&keys.audio_event(), &ev)?;
        }
    }
    if let Some(path) = &cli.record {
        let pcm: Vec<i16> = heard.iter().map(|x| guqin_core::wav::to_pcm16(f64::from(*x))).collect();
        guqin_core::wav::write_mono_i16(path, &pcm)?;
        tracing::info!("wrote {} ({:.1} s heard)", path.display(), pcm.len() as f64 / f64::from(SAMPLE_RATE));
    }
    Ok(())
}
