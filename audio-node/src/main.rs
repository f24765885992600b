//! audio-node: listens to the twin's `audio/pcm` stream and publishes every acoustic event on
//! `audio/event`, with the string candidates of the current schedule.

use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::time::Duration;

use audio::analysis::{Analyzer, SAMPLE_RATE, candidates};
use clap::Parser;
use guqin_core::protocol::*;
use transport::{NodeArgs, NodeStart};

#[derive(Parser)]
#[command(about = "Audio node: PCM in, acoustic events (onset, string, f0, loudness, SNR) out")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let NodeStart { bus, rig: _, stop } = transport::start(Node::Audio, &cli.node)?;
    let keys = bus.keys().clone();
    let (tx, rx) = mpsc::channel::<PcmFrame>();
    let _pcm = bus.on_binary::<PcmFrame, _>(&keys.audio_pcm(), move |f| {
        let _ = tx.send(f);
    })?;
    let schedules = bus.subscribe::<Schedule>(&keys.schedule())?;
    // A schedule names the pitches to listen for; taking one is acknowledged.
    let take = |s: &Schedule| -> anyhow::Result<Analyzer> {
        bus.put_reliable(&keys.ack(Node::Audio), &ScheduleAck { node: Node::Audio, schedule_id: s.id })?;
        Ok(Analyzer::new(candidates(&s.tuning, s.events.iter().map(|e| (e.string, e.articulation)))))
    };
    let mut analyzer: Option<Analyzer> = None;
    // The stream's sample index that is the analyser's sample 0, and the next one expected.
    let mut first_sample: Option<u64> = None;
    let mut next_sample = 0u64;
    if let Ok(s) = bus.query::<FrameRequest, Schedule>(&keys.schedule(), &FrameRequest {}, Duration::from_millis(300)) {
        analyzer = Some(take(&s)?);
    }
    tracing::info!("audio node listening on the twin's stream");
    while !stop.load(Ordering::Relaxed) {
        for s in schedules.drain() {
            analyzer = Some(take(&s)?);
            first_sample = None;
        }
        let Ok(frame) = rx.recv_timeout(Duration::from_millis(50)) else { continue };
        let Some(a) = analyzer.as_mut() else { continue };
        let h = frame.header;
        let first = *first_sample.get_or_insert(h.start_sample);
        if h.start_sample < first {
            continue;
        }
        // A lost frame becomes silence, so sample indices stay true to the stream.
        let gap = h.start_sample.saturating_sub(first + next_sample);
        let mut samples: Vec<f32> = vec![0.0; gap.min(u64::from(SAMPLE_RATE)) as usize];
        samples.extend(frame.samples.iter().map(|s| f32::from(*s) / 32768.0));
        next_sample = h.start_sample - first + frame.samples.len() as u64;
        // This frame's first sample anchors analyser samples to the performance clock.
        let anchor = (h.start_sample - first, h.t_ns);
        for d in a.push(&samples) {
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
    Ok(())
}
