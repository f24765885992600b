//! The twin's loudspeaker: its sound on the default audio output through cpal, for runs that
//! listen through a real audio input as a rig does (the twin then publishes no `audio/pcm`).

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};

/// The twin's sample rate.
const RATE: u32 = crate::strings::SAMPLE_RATE;
/// The output's period (s); its buffer holds two. A host that freezes whole stops the twin and
/// the sound server together; on waking the server plays the frozen span out of this buffer at
/// once, so the buffer must hold more than the longest freeze (230 ms seen on a shared VM) or
/// the sound has a gap, heard as a false onset where it resumes.
const PERIOD_S: f64 = 0.25;
/// Sound held back before the output starts (s): on waking, the output asks for the frozen
/// span before the twin has synthesised it again.
const PRIME_S: f64 = 0.25;
/// More queued than this beyond the priming (s) means the output alone stalled: the oldest
/// samples are dropped so the sound stays on time.
const SLACK_S: f64 = 0.5;

/// The samples between the twin and the output: silent until `prime` samples are queued, then
/// played in order; run dry, it pads with silence and primes again.
pub struct Playout {
    queue: VecDeque<f32>,
    prime: usize,
    max: usize,
    primed: bool,
    underruns: usize,
}

impl Playout {
    pub fn new(prime: usize, slack: usize) -> Playout {
        Playout { queue: VecDeque::new(), prime, max: prime + slack, primed: false, underruns: 0 }
    }

    pub fn push(&mut self, samples: &[f64]) {
        self.queue.extend(samples.iter().map(|x| *x as f32));
        if self.queue.len() > self.max {
            let excess = self.queue.len() - self.prime;
            self.queue.drain(..excess);
        }
    }

    /// Fills `out` (interleaved, `channels` per frame; mono copied to each).
    pub fn pull(&mut self, out: &mut [f32], channels: usize) {
        let frames = out.len() / channels;
        self.primed |= self.queue.len() >= self.prime + frames;
        if !self.primed {
            out.fill(0.0);
            return;
        }
        if self.queue.len() < frames {
            self.primed = false;
            self.underruns += 1;
        }
        for frame in out.chunks_mut(channels) {
            frame.fill(self.queue.pop_front().unwrap_or(0.0));
        }
    }

    /// How often the output ran dry after it started.
    pub fn underruns(&self) -> usize {
        self.underruns
    }
}

pub struct Speaker {
    playout: Arc<Mutex<Playout>>,
    underruns: usize,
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
        let frames = |s: f64| (s * f64::from(RATE)) as usize;
        let playout = Arc::new(Mutex::new(Playout::new(frames(PRIME_S), frames(SLACK_S))));
        let p = playout.clone();
        let wanted = frames(PERIOD_S) as u32;
        let period = match supported.buffer_size() {
            cpal::SupportedBufferSize::Range { min, max } => wanted.clamp(*min, *max),
            cpal::SupportedBufferSize::Unknown => wanted,
        };
        let period_s = f64::from(period) / f64::from(RATE);
        if period < wanted {
            tracing::warn!(device = %name, period_s, "the output's longest period is short: a freeze of the host longer than it is heard as a gap");
        }
        let config = cpal::StreamConfig { buffer_size: cpal::BufferSize::Fixed(period), ..supported.into() };
        let stream = device
            .build_output_stream::<f32, _, _>(
                config,
                move |out: &mut [f32], _| p.lock().expect("playout").pull(out, channels),
                |e| tracing::warn!(error = %e, "speaker"),
                None,
            )
            .with_context(|| format!("{name}: opening the output with a {period_s} s period"))?;
        stream.play().with_context(|| format!("{name}: starting the output"))?;
        tracing::info!(device = %name, period_s, prime_s = PRIME_S, "twin sound on the default output");
        Ok(Speaker { playout, underruns: 0, device: name, _stream: stream })
    }

    pub fn device(&self) -> &str {
        &self.device
    }

    /// Queues samples at the twin's rate.
    pub fn play(&mut self, samples: &[f64]) {
        let mut p = self.playout.lock().expect("playout");
        p.push(samples);
        if p.underruns() > self.underruns {
            self.underruns = p.underruns();
            tracing::warn!(underruns = self.underruns, "the speaker ran dry: a gap in the sound");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Playout;

    #[test]
    fn silent_until_primed_then_in_order_and_primed_again_after_running_dry() {
        let mut p = Playout::new(4, 100);
        let mut out = [9.0_f32; 4]; // two stereo frames
        p.push(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        p.pull(&mut out, 2);
        assert_eq!(out, [0.0; 4], "5 queued is under the priming (4) and a pull (2)");
        p.push(&[6.0]);
        p.pull(&mut out, 2);
        assert_eq!(out, [1.0, 1.0, 2.0, 2.0]);
        p.pull(&mut out, 2);
        p.pull(&mut out, 2);
        assert_eq!(out, [5.0, 5.0, 6.0, 6.0]);
        assert_eq!(p.underruns(), 0);
        p.push(&[7.0]);
        p.pull(&mut out, 2);
        assert_eq!(out, [7.0, 7.0, 0.0, 0.0]);
        assert_eq!(p.underruns(), 1);
        p.push(&[8.0; 3]);
        p.pull(&mut out, 2);
        assert_eq!(out, [0.0; 4], "priming again");
    }

    #[test]
    fn an_output_that_stalled_alone_drops_the_oldest_down_to_the_priming() {
        let mut p = Playout::new(2, 3);
        p.push(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        p.push(&[6.0]);
        let mut out = [0.0_f32; 2];
        p.pull(&mut out, 1);
        assert_eq!(out, [0.0; 2], "2 left, under the priming and a pull");
        p.push(&[7.0, 8.0]);
        p.pull(&mut out, 1);
        assert_eq!(out, [5.0, 6.0]);
    }
}
