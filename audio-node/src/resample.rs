//! Any input rate to the system's 48 kHz, block by block as audio arrives (rubato's FFT
//! resampler), with the resampler's delay removed so onset times stay true.

use rubato::audioadapter_buffers::direct::InterleavedSlice;
use rubato::{Fft, FixedSync, Indexing, Resampler};

use crate::analysis::SAMPLE_RATE;

const CHUNK: usize = 1024;

#[derive(Debug, thiserror::Error)]
pub enum ResampleError {
    #[error("cannot resample from {rate} Hz: {message}")]
    Setup { rate: u32, message: String },
    #[error("resampling failed: {0}")]
    Process(String),
}

/// A mono stream at `rate` in, the same stream at 48 kHz out.
pub struct To48k {
    /// None when the input already runs at 48 kHz.
    inner: Option<Fft<f32>>,
    ratio: f64,
    input: Vec<f32>,
    /// Output samples still to drop: the resampler's delay.
    to_trim: usize,
    taken: u64,
    given: u64,
    out: Vec<f32>,
}

impl To48k {
    pub fn new(rate: u32) -> Result<Self, ResampleError> {
        let setup = |message: String| ResampleError::Setup { rate, message };
        if rate == 0 {
            return Err(setup("the rate is zero".into()));
        }
        let inner = if rate == SAMPLE_RATE {
            None
        } else {
            Some(
                Fft::<f32>::new(rate as usize, SAMPLE_RATE as usize, CHUNK, 1, FixedSync::Input)
                    .map_err(|e| setup(e.to_string()))?,
            )
        };
        let to_trim = inner.as_ref().map_or(0, |r| r.output_delay());
        let out = vec![0.0; inner.as_ref().map_or(0, |r| r.output_frames_max())];
        Ok(To48k {
            inner,
            ratio: f64::from(SAMPLE_RATE) / f64::from(rate),
            input: Vec::new(),
            to_trim,
            taken: 0,
            given: 0,
            out,
        })
    }

    /// Resamples what has come; returns the 48 kHz samples that are ready.
    pub fn push(&mut self, x: &[f32]) -> Result<Vec<f32>, ResampleError> {
        self.taken += x.len() as u64;
        self.process(x)
    }

    /// Resamples without counting `x` as input (the zero padding of `finish`).
    fn process(&mut self, x: &[f32]) -> Result<Vec<f32>, ResampleError> {
        let Some(r) = self.inner.as_mut() else {
            self.given += x.len() as u64;
            return Ok(x.to_vec());
        };
        self.input.extend_from_slice(x);
        let mut ready = Vec::new();
        let mut used = 0;
        while self.input.len() - used >= r.input_frames_next() {
            let n = r.input_frames_next();
            let chunk = &self.input[used..used + n];
            let input = InterleavedSlice::new(chunk, 1, n).map_err(|e| ResampleError::Process(e.to_string()))?;
            let cap = self.out.len();
            let mut output =
                InterleavedSlice::new_mut(&mut self.out, 1, cap).map_err(|e| ResampleError::Process(e.to_string()))?;
            let (_, produced) = r
                .process_into_buffer(&input, &mut output, None::<&Indexing>)
                .map_err(|e| ResampleError::Process(e.to_string()))?;
            let trim = self.to_trim.min(produced);
            self.to_trim -= trim;
            ready.extend_from_slice(&self.out[trim..produced]);
            used += n;
        }
        self.input.drain(..used);
        self.given += ready.len() as u64;
        Ok(ready)
    }

    /// The stream has ended: what is left, so that the output is exactly as long as the input
    /// times the rate ratio.
    pub fn finish(&mut self) -> Result<Vec<f32>, ResampleError> {
        let target = (self.taken as f64 * self.ratio).round() as u64;
        let mut tail = Vec::new();
        if self.inner.is_some() {
            while self.given + (tail.len() as u64) < target {
                tail.extend(self.process(&vec![0.0; CHUNK])?);
            }
        }
        tail.truncate(target.saturating_sub(self.given - tail.len() as u64) as usize);
        Ok(tail)
    }
}

/// A whole recording at 48 kHz.
pub fn to_48k(rate: u32, samples: &[f32]) -> Result<Vec<f32>, ResampleError> {
    let mut r = To48k::new(rate)?;
    let mut out = r.push(samples)?;
    out.extend(r.finish()?);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(rate: u32, f: f64, len: usize, start: usize) -> Vec<f32> {
        (0..len)
            .map(|i| {
                if i < start {
                    0.0
                } else {
                    (2.0 * std::f64::consts::PI * f * (i - start) as f64 / f64::from(rate)).sin() as f32 * 0.5
                }
            })
            .collect()
    }

    #[test]
    fn a_44k1_tone_keeps_its_pitch_length_and_onset() {
        let x = tone(44_100, 440.0, 44_100, 11_025);
        let y = to_48k(44_100, &x).unwrap();
        assert_eq!(y.len(), 48_000);
        let onset = y.iter().position(|v| v.abs() > 0.05).unwrap();
        assert!((onset as i64 - 12_000).abs() <= 24, "onset at {onset}, expected 12000 (0.25 s)");
        // Zero crossings over the steady part give the frequency.
        let steady = &y[20_000..44_000];
        let crossings = steady.windows(2).filter(|w| w[0] <= 0.0 && w[1] > 0.0).count();
        let f = crossings as f64 / (steady.len() as f64 / 48_000.0);
        assert!((f - 440.0).abs() < 1.0, "{f} Hz");
    }

    #[test]
    fn block_by_block_equals_whole() {
        let x = tone(32_000, 220.0, 32_000, 1000);
        let whole = to_48k(32_000, &x).unwrap();
        let mut r = To48k::new(32_000).unwrap();
        let mut blocks: Vec<f32> = x.chunks(333).flat_map(|c| r.push(c).unwrap()).collect();
        blocks.extend(r.finish().unwrap());
        assert_eq!(whole, blocks);
    }

    #[test]
    fn at_48k_it_passes_through_and_a_zero_rate_is_refused() {
        let x = tone(48_000, 100.0, 1000, 0);
        assert_eq!(to_48k(48_000, &x).unwrap(), x);
        assert!(To48k::new(0).is_err());
    }
}
