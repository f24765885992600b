//! Windowed magnitude spectra, shared by onset detection and pitch analysis.

use std::sync::Arc;

use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};

/// A Hann-windowed real FFT: `len` samples, zero-padded to `fft_len`.
pub struct Spectrum {
    window: Vec<f32>,
    fft: Arc<dyn RealToComplex<f32>>,
    input: Vec<f32>,
    output: Vec<Complex<f32>>,
    norm: f32,
}

impl Spectrum {
    pub fn new(len: usize, fft_len: usize) -> Self {
        let window: Vec<f32> =
            (0..len).map(|i| 0.5 - 0.5 * (2.0 * std::f32::consts::PI * i as f32 / len as f32).cos()).collect();
        let norm = 2.0 / window.iter().sum::<f32>();
        let n = fft_len.max(len);
        let fft = RealFftPlanner::new().plan_fft_forward(n);
        let (input, output) = (fft.make_input_vec(), fft.make_output_vec());
        Spectrum { window, fft, input, output, norm }
    }

    pub fn fft_len(&self) -> usize {
        self.input.len()
    }

    /// Magnitudes of bins 0..min(n/2, `bins`) (a sinusoid of amplitude a reads a at its peak).
    /// Samples beyond `frame` count as zero.
    pub fn magnitudes(&mut self, frame: &[f32], bins: usize, out: &mut Vec<f32>) {
        let used = frame.len().min(self.window.len());
        for ((x, s), w) in self.input.iter_mut().zip(&frame[..used]).zip(&self.window) {
            *x = s * w;
        }
        self.input[used..].iter_mut().for_each(|x| *x = 0.0);
        // The input is scratch for the transform; it is refilled on every call.
        self.fft.process(&mut self.input, &mut self.output).expect("buffers made by the plan");
        out.clear();
        let half = (self.input.len() / 2).min(bins);
        out.extend(self.output[..half].iter().map(|c| (c.re * c.re + c.im * c.im).sqrt() * self.norm));
    }
}

/// An octave this many dB above the fundamental counts as a harmonic left sounding.
pub const HARMONIC_DB: f64 = 10.0;

/// The level of `f` Hz in `x` (48 kHz), dB (Goertzel).
fn level_db(x: &[i16], f: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI * f / f64::from(guqin_core::wav::SAMPLE_RATE);
    let (mut s1, mut s2) = (0.0, 0.0);
    for v in x {
        let s0 = f64::from(*v) + 2.0 * w.cos() * s1 - s2;
        (s2, s1) = (s1, s0);
    }
    let power = s1 * s1 + s2 * s2 - 2.0 * w.cos() * s1 * s2;
    10.0 * (power.max(1e-12) / (x.len().max(1) as f64).powi(2)).log10()
}

/// What the harmonic left: octave over open fundamental, dB, in the window after each pluck.
pub fn octave_over_fundamental(
    schedule: &guqin_core::protocol::Schedule,
    tuning: &guqin_core::instrument::Tuning,
    audio: &[i16],
    start_s: f64,
) -> Vec<f64> {
    let rate = f64::from(guqin_core::wav::SAMPLE_RATE);
    schedule
        .events
        .iter()
        .map(|e| {
            let at = |t: f64| (((t - start_s) * rate).max(0.0) as usize).min(audio.len());
            let window = &audio[at(e.t_k + 0.2)..at(e.t_k + 0.5)];
            let f0 = tuning.open(e.string);
            level_db(window, 2.0 * f0) - level_db(window, f0)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_goertzel_level_tells_an_octave_from_a_fundamental() {
        let tone = |f: f64, a: f64| {
            (0..14_400).map(move |i| a * (2.0 * std::f64::consts::PI * f * f64::from(i) / 48_000.0).sin())
        };
        let mix: Vec<i16> = tone(110.0, 1000.0).zip(tone(220.0, 10_000.0)).map(|(a, b)| (a + b) as i16).collect();
        let d = level_db(&mix, 220.0) - level_db(&mix, 110.0);
        assert!((d - 20.0).abs() < 0.5, "{d} dB");
    }
}
