//! Seven vibrating strings by modal synthesis at 48 kHz: partials up to ~8 kHz with slight
//! inharmonicity and frequency-dependent decay, excited by plucks, damped by touches, shortened
//! by presses, and (on a rig) set ringing by each other through the bridge. Each string holds
//! one vibration: a new pluck replaces what it was sounding.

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
/// How close (Hz) a free string's partial must lie to a plucked string's to ring with it: the
/// half-power width of a low partial's resonance (its decay rate over pi, 0.2-0.6 Hz) or so.
const SYMPATHY_WIDTH_HZ: f64 = 0.5;
/// Extra decay while a pressed fingertip slides along the string (1/s): the friction of the
/// press. A slide of 0.15 s costs 2 dB; one of two seconds leaves the string all but silent.
const SLIDE_DAMPING: f64 = 1.5;
/// A press moving more than this share of the string from one step to the next slides (5 mm/s
/// at the world's 1 ms step).
const SLIDE_MIN_STEP: f64 = 5e-6;
/// How much more a light press damps a slide: at the threshold of a press the slide damps
/// `1 + LIGHT_SLIDE_FACTOR` times as much as at a full press.
const LIGHT_SLIDE_FACTOR: f64 = 4.0;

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
    /// Extra decay of a slide under way (1/s), 0 while the stop rests.
    friction: f64,
    modes: Vec<Mode>,
    dirty: bool,
}

impl VibratingString {
    pub fn new(f0: f64) -> Self {
        VibratingString { f0, stop: 1.0, touch: None, friction: 0.0, modes: Vec::new(), dirty: false }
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

    /// Tuned to `f0` (the open string), ringing on: a string whose tension drifts.
    pub fn retune(&mut self, f0: f64) {
        if f0 != self.f0 {
            self.f0 = f0;
            self.dirty = true;
        }
    }

    /// Adds `amp` to partial `k`, in the phase a pluck starts it in.
    fn excite(&mut self, k: u32, amp: f64) {
        match self.modes.iter_mut().find(|m| m.k == k) {
            Some(m) => m.re += amp,
            None => self.modes.push(Mode { k, re: amp, im: 0.0, wr: 1.0, wi: 0.0 }),
        }
        self.dirty = true;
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

    /// Pressed to the board at `fraction` (None: released, the open string sounds). A press that
    /// moves from one step to the next is a slide: the partials glide with the sounding length,
    /// the string rings on, and the press's friction damps it, the more the lighter the press
    /// (`lightness` 0 at a full press, 1 at the threshold of one).
    pub fn set_stop(&mut self, fraction: Option<f64>, lightness: f64) {
        let stop = fraction.unwrap_or(1.0).clamp(0.05, 1.0);
        // A press settling on its place (the servo's lag) creeps by far less than a slide moves.
        let sliding = (stop - self.stop).abs() > SLIDE_MIN_STEP && stop < 1.0 && self.stop < 1.0;
        let friction =
            if sliding { SLIDE_DAMPING * (1.0 + LIGHT_SLIDE_FACTOR * lightness.clamp(0.0, 1.0)) } else { 0.0 };
        if friction != self.friction {
            self.friction = friction;
            self.dirty = true;
        }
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
            let mut sigma = DECAY[0] + DECAY[1] * f + DECAY[2] * f * f + self.friction;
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

    /// Sympathetic resonance: passes `share` of string `from`'s partials (amplitude) to every
    /// other string free to ring (open and untouched), at each of its own partials that lies
    /// within a resonance's width of one of them. An octave apart, string 6 sounds with string 1.
    pub fn sympathise(&mut self, from: usize, share: f64) {
        let source = &self.strings[from];
        let partials: Vec<(f64, f64)> =
            source.modes.iter().map(|m| (source.partial_hz(m.k), m.re.hypot(m.im) * share)).collect();
        for (i, s) in self.strings.iter_mut().enumerate() {
            if i == from || s.touch.is_some() || s.stop < 1.0 {
                continue;
            }
            let mut k = 1;
            while s.partial_hz(k) < MAX_PARTIAL_HZ {
                let f = s.partial_hz(k);
                let a: f64 = partials.iter().map(|(g, a)| a / (1.0 + ((f - g) / SYMPATHY_WIDTH_HZ).powi(2))).sum();
                if a > SILENT {
                    s.excite(k, a);
                }
                k += 1;
            }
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
    fn a_touch_off_the_node_damps_the_harmonic_too_the_more_the_further_off() {
        let octave_over_fundamental = |fraction: f64| {
            let mut s = VibratingString::new(98.0);
            s.pluck(0.08, 0.3);
            s.set_touch(Some(Touch { fraction, force: 12.0 }));
            render(&mut s, 0.1);
            (s.partial_amplitude(2), s.partial_amplitude(2) / s.partial_amplitude(1))
        };
        // 3 and 6 mm off the node of a 1.1 m string: the octave weaker, over the fundamental too.
        let on = octave_over_fundamental(0.5);
        let [off, further] = [0.003, 0.006].map(|mm| octave_over_fundamental(0.5 + mm / 1.1));
        assert!(off.0 < on.0 && off.1 < on.1, "on the node {on:?}, off it {off:?}");
        assert!(further.0 < off.0 && further.1 < off.1, "3 mm off {off:?}, 6 mm {further:?}");
    }

    #[test]
    fn a_plucked_string_sets_its_octave_ringing_and_not_a_touched_one() {
        let mut inst = Instrument::new([65.41, 73.42, 87.31, 98.0, 110.0, 130.81, 146.83]);
        inst.strings[0].pluck(0.08, 0.3);
        inst.sympathise(0, 0.01);
        // String 6 (c, 130.81 Hz) an octave over string 1 (C, 65.41 Hz): its fundamental on
        // string 1's second partial; string 2 (D) coincides with nothing low.
        let (octave, second) = (inst.strings[5].partial_amplitude(1), inst.strings[1].partial_amplitude(1));
        assert!(octave > 1e-4 && octave < 0.01 * inst.strings[0].partial_amplitude(2) * 1.01, "{octave}");
        assert!(second < octave / 100.0, "{second} against {octave}");
        let mut touched = Instrument::new([65.41, 73.42, 87.31, 98.0, 110.0, 130.81, 146.83]);
        touched.strings[5].set_touch(Some(Touch { fraction: 0.5, force: 12.0 }));
        touched.strings[0].pluck(0.08, 0.3);
        touched.sympathise(0, 0.01);
        assert_eq!(touched.strings[5].partial_amplitude(1), 0.0);
    }

    #[test]
    fn a_string_retuned_while_it_rings_sounds_its_new_pitch() {
        let mut s = VibratingString::new(98.0);
        s.pluck(0.08, 0.3);
        render(&mut s, 0.05);
        s.retune(98.0 * 2f64.powf(3.0 / 1200.0));
        assert!((s.sounding_f0() - 98.17).abs() < 0.01 && s.partial_amplitude(1) > 0.0);
    }

    #[test]
    fn press_shortens_the_string() {
        let mut s = VibratingString::new(146.83);
        s.set_stop(Some(0.56), 0.0);
        assert!((s.sounding_f0() - 146.83 / 0.56).abs() < 1e-9);
        s.set_stop(None, 0.0);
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
        inst.strings[0].set_stop(Some(x), 0.0);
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

#[cfg(test)]
mod slide_tests {
    use super::*;
    use audio::contour::track;
    use guqin_core::instrument::{HuiPosition, StringId, Tuning, cents};

    const STEPS_PER_S: usize = 1000;

    /// String 5 of zheng diao plucked stopped at hui 10, then slid to hui 9 over 0.15 s from
    /// 0.3 s (minimum jerk), stepped as the world steps; `release` lets go at that time.
    fn slide(release: Option<f64>) -> (Vec<f32>, f64, impl Fn(f64) -> f64) {
        let open = Tuning::zheng_diao().open(StringId::new(5).unwrap());
        let (a, b) = (HuiPosition::new(10.0).unwrap().fraction(), HuiPosition::new(9.0).unwrap().fraction());
        let at = move |t: f64| {
            let s = ((t - 0.3) / 0.15).clamp(0.0, 1.0);
            a + (b - a) * s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        };
        let mut string = VibratingString::new(open);
        string.set_stop(Some(a), 0.0);
        string.pluck(0.08, 0.2);
        let step = SAMPLE_RATE as usize / STEPS_PER_S;
        let mut out = Vec::new();
        for k in 0..STEPS_PER_S {
            let t = k as f64 / STEPS_PER_S as f64;
            let pressed = release.is_none_or(|r| t < r);
            string.set_stop(pressed.then(|| at(t)), 0.0);
            let mut buf = vec![0.0; step];
            string.render_into(&mut buf);
            out.extend(buf.iter().map(|v| *v as f32));
        }
        (out, open, at)
    }

    #[test]
    fn a_slide_from_hui_10_to_hui_9_glides_the_pitch_with_the_finger_at_every_instant() {
        let (x, open, at) = slide(None);
        let pitch = |t: f64| open / at(t);
        assert!((pitch(0.0) / open - 4.0 / 3.0).abs() < 1e-12 && (pitch(0.9) / open - 1.5).abs() < 1e-12);
        // The step's position holds for its millisecond: the pitch sounds it half a step late.
        let sounding = |t: f64| pitch(t - 0.0005);
        let contour = track(&x, f64::from(SAMPLE_RATE), 0.05, 0.9, sounding);
        assert!(contour.len() >= 165, "{} of 171 frames pitched", contour.len());
        let worst = contour.iter().map(|p| cents(p.f0_hz, sounding(p.t)).abs()).fold(0.0, f64::max);
        assert!(worst < 2.0, "worst {worst:.2} cents off the finger's position");
    }

    #[test]
    fn a_slide_let_go_halfway_falls_to_the_open_string_and_all_but_silence() {
        let (x, open, at) = slide(Some(0.375));
        let rate = f64::from(SAMPLE_RATE);
        let rms = |from: f64, to: f64| {
            let s = &x[(from * rate) as usize..(to * rate) as usize];
            (s.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / s.len() as f64).sqrt()
        };
        let drop = 20.0 * (rms(0.33, 0.37) / rms(0.38, 0.42)).log10();
        assert!(drop > 20.0, "{drop:.1} dB quieter after the release");
        assert!(track(&x, rate, 0.45, 0.9, |t| open / at(t)).is_empty(), "no stopped pitch after the release");
        let heard = track(&x, rate, 0.45, 0.9, |_| open);
        assert!(heard.len() > 60 && heard.iter().all(|p| cents(p.f0_hz, open).abs() < 5.0), "the open string rings");
    }

    #[test]
    fn a_slow_or_light_slide_dies_out_faster_than_the_string_alone() {
        let decay = |sliding: bool, lightness: f64| {
            let mut s = VibratingString::new(110.0);
            s.set_stop(Some(0.75), 0.0);
            s.pluck(0.08, 0.2);
            for k in 0..2000 {
                let x = if sliding { 0.75 - 0.1 * k as f64 / 2000.0 } else { 0.75 };
                s.set_stop(Some(x), lightness);
                let mut buf = vec![0.0; 48];
                s.render_into(&mut buf);
            }
            s.partial_amplitude(1)
        };
        let (rest, slid, light) = (decay(false, 0.0), decay(true, 0.0), decay(true, 1.0));
        assert!(slid < rest * 0.1, "two seconds of sliding: {slid} against {rest} at rest");
        assert!(light < slid * 0.01, "a light press: {light} against {slid}");
    }
}
