//! Windowed magnitude spectra, shared by onset detection and pitch analysis.

use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

/// A Hann-windowed FFT: `len` samples, zero-padded to `fft_len`.
pub struct Spectrum {
    window: Vec<f32>,
    fft: Arc<dyn Fft<f32>>,
    buf: Vec<Complex<f32>>,
    norm: f32,
}

impl Spectrum {
    pub fn new(len: usize, fft_len: usize) -> Self {
        let window: Vec<f32> = (0..len)
            .map(|i| 0.5 - 0.5 * (2.0 * std::f32::consts::PI * i as f32 / len as f32).cos())
            .collect();
        let norm = 2.0 / window.iter().sum::<f32>();
        let n = fft_len.max(len);
        Spectrum { window, fft: FftPlanner::new().plan_fft_forward(n), buf: vec![Complex::default(); n], norm }
    }

    pub fn fft_len(&self) -> usize {
        self.buf.len()
    }

    /// Magnitudes of bins 0..n/2 (a sinusoid of amplitude a reads a at its peak). Samples
    /// beyond `frame` count as zero.
    pub fn magnitudes(&mut self, frame: &[f32], out: &mut Vec<f32>) {
        for (i, c) in self.buf.iter_mut().enumerate() {
            let x = if i < self.window.len() { frame.get(i).copied().unwrap_or(0.0) * self.window[i] } else { 0.0 };
            *c = Complex::new(x, 0.0);
        }
        self.fft.process(&mut self.buf);
        out.clear();
        out.extend(self.buf[..self.buf.len() / 2].iter().map(|c| c.norm() * self.norm));
    }
}
