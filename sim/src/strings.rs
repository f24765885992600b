//! Seven vibrating strings by modal synthesis at 48 kHz: partials up to ~8 kHz with slight
//! inharmonicity and frequency-dependent decay, excited by plucks, damped by touches, shortened
//! by presses. Each string holds one vibration: a new pluck replaces what it was sounding.

use std::f64::consts::PI;

use guqin_core::instrument::STRING_COUNT;

pub use guqin_core::wav::SAMPLE_RATE;
const MAX_PARTIAL_HZ: f64 = 8_000.0;
/// Inharmonicity coefficient B in f_k = k f0 sqrt(1 + B k^2).
const INHARMONICITY: f64 = 4e-5;
/// Decay rate sigma(f) = D0 + D1 f + D2 f^2 (1/s): T60 ~ 9 s at 65 Hz, ~2 s at 1 kHz.
const DECAY: [f64; 3] = [0.6, 0.002, 1.2e-6];
/// Extra decay per raw tactile unit of contact force, at a full-displacement point (1/s).
const TOUCH_DAMPING_PER_UNIT: f64 = 5.0;
/// A fingertip pressing a string down, or lifting off a pressed string, absorbs most of its
/// vibration: amplitudes are scaled by this at that moment.
const PRESS_ABSORPTION: f64 = 0.05;
/// Modes quieter than this are dropped.
const SILENT: f64 = 1e-7;

#[derive(Debug, Clone)]
struct Mode {
    k: u32,
    /// Complex amplitude; the sound is its imaginary part.
    re: f64,
    im: f64,
    /// Per-sample rotator (decay and frequency), recomputed when the string's state changes.
    wr: f64,
    wi: f64,
}

/// A resting fingertip on the string.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touch {
    /// Fraction of the full sounding length from the yueshan.
    pub fraction: f64,
    /// Contact force in raw tactile units.
    pub force: f64,
}

#[derive(Debug, Clone)]
pub struct VibratingString {
    f0: f64,
    /// Sounding fraction: 1 when open, x while pressed at x.
    stop: f64,
    touch: Option<Touch>,
    modes: Vec<Mode>,
    dirty: bool,
}

impl VibratingString {
    pub fn new(f0: f64) -> Self {
        VibratingString { f0, stop: 1.0, touch: None, modes: Vec::new(), dirty: false }
    }

    /// The fundamental the open or pressed string sounds now.
    pub fn sounding_f0(&self) -> f64 {
        self.f0 / self.stop
    }

    /// The pitch a pluck sounds now: with a fingertip resting on a node of the sounding part,
    /// the lowest partial with a node there (the harmonic); otherwise the fundamental.
    pub fn sounding_pitch(&self) -> f64 {
        let node = self.touch.map(|t| t.fraction / self.stop).filter(|x| *x < 1.0);
        node.and_then(|x| (1..=16).find(|k| (f64::from(*k) * PI * x).sin().abs() < 0.1))
            .map_or(self.sounding_f0(), |k| self.partial_hz(k))
    }

    fn partial_hz(&self, k: u32) -> f64 {
        let k = f64::from(k);
        k * self.sounding_f0() * (1.0 + INHARMONICITY * k * k).sqrt()
    }

    /// Plucked at `fraction` of the full length with amplitude `amp` (full scale 1).
    pub fn pluck(&mut self, fraction: f64, amp: f64) {
        // Modal amplitudes of a triangular displacement (sin(k pi xp) / k^2: the comb of the
        // pluck position), weighted by sqrt(k) for what the bridge passes to the board.
        let xp = (fraction / self.stop).clamp(1e-3, 0.999);
        self.modes.clear();
        let mut k = 1;
        while self.partial_hz(k) < MAX_PARTIAL_HZ {
            let a = amp * (f64::from(k) * PI * xp).sin() / f64::from(k).powf(1.5) / (PI * xp).sin().max(0.05);
            if a.abs() > SILENT {
                // A displacement released from rest starts at full amplitude in cosine phase.
                self.modes.push(Mode { k, re: a, im: 0.0, wr: 1.0, wi: 0.0 });
            }
            k += 1;
        }
        self.dirty = true;
    }

    pub fn set_touch(&mut self, touch: Option<Touch>) {
        if self.touch != touch {
            self.touch = touch;
            self.dirty = true;
        }
    }

    /// Pressed to the board at `fraction` (None: released, the open string sounds).
    pub fn set_stop(&mut self, fraction: Option<f64>) {
        let stop = fraction.unwrap_or(1.0).clamp(0.05, 1.0);
        if stop != self.stop {
            if (stop == 1.0) != (self.stop == 1.0) {
                for m in &mut self.modes {
                    m.re *= PRESS_ABSORPTION;
                    m.im *= PRESS_ABSORPTION;
                }
            }
            self.stop = stop;
            self.dirty = true;
        }
    }

    fn update_rotators(&mut self) {
        let dt = 1.0 / f64::from(SAMPLE_RATE);
        for i in 0..self.modes.len() {
            let k = self.modes[i].k;
            let f = self.partial_hz(k);
            let mut sigma = DECAY[0] + DECAY[1] * f + DECAY[2] * f * f;
            if let Some(t) = self.touch {
                // Only the sounding part vibrates; a touch beyond the stop does nothing.
                let x = t.fraction / self.stop;
                if x < 1.0 {
                    sigma += TOUCH_DAMPING_PER_UNIT * t.force * (f64::from(k) * PI * x).sin().abs();
                }
            }
            let r = (-sigma * dt).exp();
            let (s, c) = (2.0 * PI * f * dt).sin_cos();
            let m = &mut self.modes[i];
            m.wr = r * c;
            m.wi = r * s;
        }
        self.dirty = false;
    }

    /// Adds `out.len()` samples of this string to `out`.
    pub fn render_into(&mut self, out: &mut [f64]) {
        if self.modes.is_empty() {
            return;
        }
        if self.dirty {
            self.update_rotators();
        }
        // LANES modes at a time: independent recurrences the CPU can overlap and vectorise.
        const LANES: usize = 4;
        let mut chunks = self.modes.chunks_exact_mut(LANES);
        for c in &mut chunks {
            let wr: [f64; LANES] = std::array::from_fn(|j| c[j].wr);
            let wi: [f64; LANES] = std::array::from_fn(|j| c[j].wi);
            let mut re: [f64; LANES] = std::array::from_fn(|j| c[j].re);
            let mut im: [f64; LANES] = std::array::from_fn(|j| c[j].im);
            for o in out.iter_mut() {
                let mut sum = 0.0;
                for j in 0..LANES {
                    let nr = re[j] * wr[j] - im[j] * wi[j];
                    im[j] = re[j] * wi[j] + im[j] * wr[j];
                    re[j] = nr;
                    sum += nr;
                }
                *o += sum;
            }
            for (j, m) in c.iter_mut().enumerate() {
                m.re = re[j];
                m.im = im[j];
            }
        }
        for m in chunks.into_remainder() {
            let (wr, wi) = (m.wr, m.wi);
            let (mut re, mut im) = (m.re, m.im);
            for o in out.iter_mut() {
                let nr = re * wr - im * wi;
                im = re * wi + im * wr;
                re = nr;
                *o += re;
            }
            m.re = re;
            m.im = im;
        }
        self.modes.retain(|m| m.re.abs() + m.im.abs() > SILENT);
    }

    /// Amplitude of partial k now (0 when silent), for tests and analysis.
    pub fn partial_amplitude(&self, k: u32) -> f64 {
        self.modes.iter().find(|m| m.k == k).map_or(0.0, |m| m.re.hypot(m.im))
    }
}

/// A resonant band-pass filter (RBJ biquad, constant peak gain).
#[derive(Debug, Clone)]
struct Resonance {
    b0: f64,
    b2: f64,
    a1: f64,
    a2: f64,
    gain: f64,
    x1: f64,
    x2: f64,
    y1: f64,
    y2: f64,
}

impl Resonance {
    fn new(freq: f64, q: f64, gain: f64) -> Self {
        let w = 2.0 * PI * freq / f64::from(SAMPLE_RATE);
        let alpha = w.sin() / (2.0 * q);
        let a0 = 1.0 + alpha;
        Resonance {
            b0: alpha / a0,
            b2: -alpha / a0,
            a1: -2.0 * w.cos() / a0,
            a2: (1.0 - alpha) / a0,
            gain,
            x1: 0.0,
            x2: 0.0,
            y1: 0.0,
            y2: 0.0,
        }
    }
    fn process(&mut self, x: f64) -> f64 {
        let y = self.b0 * x + self.b2 * self.x2 - self.a1 * self.y1 - self.a2 * self.y2;
        (self.x2, self.x1) = (self.x1, x);
        (self.y2, self.y1) = (self.y1, y);
        self.gain * y
    }
}

/// The seven strings and the soundboard.
#[derive(Debug, Clone)]
pub struct Instrument {
    pub strings: Vec<VibratingString>,
    body: Vec<Resonance>,
}

impl Instrument {
    /// `tuning_hz`: the open fundamentals the strings actually have (drift included).
    pub fn new(tuning_hz: [f64; STRING_COUNT]) -> Self {
        Instrument {
            strings: tuning_hz.iter().map(|f| VibratingString::new(*f)).collect(),
            // A few soundboard modes of a guqin-sized box.
            body: vec![
                Resonance::new(190.0, 8.0, 0.25),
                Resonance::new(420.0, 10.0, 0.2),
                Resonance::new(1150.0, 6.0, 0.1),
            ],
        }
    }

    /// Renders the strings through the body into `out` (overwritten), full scale 1.
    pub fn render(&mut self, out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        for s in &mut self.strings {
            s.render_into(out);
        }
        for o in out.iter_mut() {
            let dry = *o;
            let wet: f64 = self.body.iter_mut().map(|r| r.process(dry)).sum();
            *o = dry + wet;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn render(s: &mut VibratingString, seconds: f64) -> Vec<f64> {
        let mut out = vec![0.0; (seconds * f64::from(SAMPLE_RATE)) as usize];
        s.render_into(&mut out);
        out
    }

    #[test]
    fn a_pluck_sounds_and_decays_low_strings_last_longer() {
        let mut low = VibratingString::new(65.41);
        let mut high = VibratingString::new(146.83);
        low.pluck(0.08, 0.3);
        high.pluck(0.08, 0.3);
        let a = render(&mut low, 3.0);
        let b = render(&mut high, 3.0);
        let rms = |x: &[f64]| (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
        let n = SAMPLE_RATE as usize / 10;
        assert!(rms(&a[..n]) > 0.01);
        assert!(rms(&a[a.len() - n..]) > rms(&b[b.len() - n..]), "low string sustains longer");
        assert!(rms(&a[a.len() - n..]) < rms(&a[..n]) / 3.0, "and still decays");
    }

    #[test]
    fn touch_at_half_damps_odd_partials_and_spares_the_octave() {
        let mut s = VibratingString::new(98.0);
        s.pluck(0.08, 0.3);
        s.set_touch(Some(Touch { fraction: 0.5, force: 12.0 }));
        render(&mut s, 0.1);
        let a1 = s.partial_amplitude(1);
        let a2 = s.partial_amplitude(2);
        assert!(a2 > 10.0 * a1, "octave {a2} vs fundamental {a1}");
    }

    #[test]
    fn press_shortens_the_string() {
        let mut s = VibratingString::new(146.83);
        s.set_stop(Some(0.56));
        assert!((s.sounding_f0() - 146.83 / 0.56).abs() < 1e-9);
        s.set_stop(None);
        assert_eq!(s.sounding_f0(), 146.83);
    }
}

#[cfg(test)]
mod spectral_tests {
    use super::*;
    use guqin_core::instrument::{HuiPosition, Tuning, cents, hui_fraction};

    /// Amplitude of the component at `f` in `x` (Hann-windowed Goertzel).
    fn amplitude(x: &[f64], f: f64) -> f64 {
        let n = x.len() as f64;
        let w = 2.0 * PI * f / f64::from(SAMPLE_RATE);
        let (mut re, mut im) = (0.0, 0.0);
        for (i, v) in x.iter().enumerate() {
            let h = 0.5 - 0.5 * (2.0 * PI * i as f64 / n).cos();
            re += v * h * (w * i as f64).cos();
            im -= v * h * (w * i as f64).sin();
        }
        2.0 * re.hypot(im) / (n / 2.0)
    }

    /// Touch at hui 7, pluck, hold for `hold_s` after the pluck, release; then listen.
    fn hold_at_hui_7(f0: f64, hold_s: f64) -> (f64, f64) {
        let mut inst = Instrument::new([f0; 7]);
        let s = &mut inst.strings[0];
        s.set_touch(Some(Touch { fraction: hui_fraction(7).unwrap(), force: 12.5 }));
        s.pluck(0.08, 0.2);
        let mut held = vec![0.0; (hold_s * f64::from(SAMPLE_RATE)) as usize];
        inst.render(&mut held);
        inst.strings[0].set_touch(None);
        let mut after = vec![0.0; SAMPLE_RATE as usize / 2];
        inst.render(&mut after);
        let tail = &after[after.len() / 4..];
        (amplitude(tail, f0), amplitude(tail, 2.0 * f0))
    }

    #[test]
    fn hold_sweep_at_hui_7_on_every_string() {
        for f0 in Tuning::zheng_diao().0 {
            let (f1, f2) = hold_at_hui_7(f0, 0.001);
            assert!(f1 > f2, "{f0} Hz, 1 ms touch: the open fundamental dominates ({f1} vs octave {f2})");
            for hold in [0.100, 0.150] {
                let (f1, f2) = hold_at_hui_7(f0, hold);
                let db = 20.0 * (f2 / f1).log10();
                assert!(db >= 20.0, "{f0} Hz, {hold} s: octave only {db:.1} dB above the fundamental");
            }
        }
    }

    #[test]
    fn stopped_at_hui_7_6_sounds_f0_over_0_56() {
        let f0 = Tuning::zheng_diao().0[6];
        let x = HuiPosition::new(7.6).unwrap().fraction();
        let mut inst = Instrument::new([f0; 7]);
        inst.strings[0].set_stop(Some(x));
        inst.strings[0].pluck(0.08, 0.2);
        let mut out = vec![0.0; SAMPLE_RATE as usize];
        inst.render(&mut out);
        let want = f0 / 0.56;
        // The loudest frequency within +-30 cents, in 0.1-cent steps.
        let heard = (-300..=300)
            .map(|c| want * 2f64.powf(f64::from(c) / 12_000.0))
            .max_by(|a, b| amplitude(&out, *a).total_cmp(&amplitude(&out, *b)))
            .unwrap();
        assert!(cents(heard, want).abs() < 2.0, "{heard} Hz vs {want} Hz");
    }
}
