//! The twin's loudspeaker: its sound on the default audio output through cpal, for runs that
//! listen through a real audio input as a rig does (the twin then publishes no `audio/pcm`).

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};

/// The twin's sample rate.
const RATE: u32 = crate::strings::SAMPLE_RATE;
/// More queued than this (s) means the output has stalled: the oldest samples are dropped so
/// the sound stays on time.
const MAX_QUEUE_S: f64 = 0.2;

pub struct Speaker {
    queue: Arc<Mutex<VecDeque<f32>>>,
    device: String,
    _stream: cpal::Stream,
}

impl Speaker {
    /// The default output at the twin's rate (mono, copied to every channel).
    pub fn open() -> anyhow::Result<Speaker> {
        let device = cpal::default_host().default_output_device().context("the audio host has no default output")?;
        let name = device.description().map(|d| d.name().to_owned()).unwrap_or_else(|_| "default".into());
        let supported = device
            .supported_output_configs()
            .with_context(|| format!("{name}: no output configurations"))?
            .filter(|c| c.sample_format() == cpal::SampleFormat::F32)
            .find_map(|c| c.try_with_sample_rate(RATE))
            .with_context(|| format!("{name}: no 32-bit float output at {RATE} Hz"))?;
        let channels = usize::from(supported.channels().max(1));
        let queue: Arc<Mutex<VecDeque<f32>>> = Arc::default();
        let q = queue.clone();
        let stream = device
            .build_output_stream::<f32, _, _>(
                supported.into(),
                move |out: &mut [f32], _| {
                    let mut q = q.lock().expect("speaker queue");
                    for frame in out.chunks_mut(channels) {
                        frame.fill(q.pop_front().unwrap_or(0.0));
                    }
                },
                |e| tracing::warn!(error = %e, "speaker"),
                None,
            )
            .with_context(|| format!("{name}: opening the output"))?;
        stream.play().with_context(|| format!("{name}: starting the output"))?;
        tracing::info!(device = %name, "twin sound on the default output");
        Ok(Speaker { queue, device: name, _stream: stream })
    }

    pub fn device(&self) -> &str {
        &self.device
    }

    /// Queues samples at the twin's rate.
    pub fn play(&self, samples: &[f64]) {
        let mut q = self.queue.lock().expect("speaker queue");
        q.extend(samples.iter().map(|x| *x as f32));
        let max = (MAX_QUEUE_S * f64::from(RATE)) as usize;
        if q.len() > max {
            let excess = q.len() - max;
            q.drain(..excess);
        }
    }
}
