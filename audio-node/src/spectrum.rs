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
