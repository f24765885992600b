//! A sounding note's pitch over time: its f0 every `HOP_S`, found near the pitch the score
//! expects at that instant (so that another string ringing, or the note's own octave, is not
//! taken for it). Time domain: the lag that best repeats the signal over a window of a few
//! periods (the difference function of YIN), refined between samples, so that a glide is
//! followed sample-accurately rather than smeared over a spectral window. Pure.

use guqin_core::instrument::cents;

/// One f0 every this many seconds.
pub const HOP_S: f64 = 0.005;
/// The window holds this many periods of the expected pitch.
const PERIODS: f64 = 1.5;
/// The lag is searched this far either side of the expected pitch, cents.
const SEARCH_CENTS: f64 = 350.0;
/// A frame whose best lag leaves more than this share of its energy unrepeated is not pitched.
const APERIODIC_MAX: f64 = 0.25;

/// The f0 at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pitch {
    /// Seconds from the first sample.
    pub t: f64,
    pub f0_hz: f64,
    /// Share of the window's energy the period leaves unexplained (0: a perfect repetition).
    pub aperiodicity: f64,
}

/// The f0 of `x` (mono at `rate` Hz) at every `HOP_S` from `from_s` to `to_s`, searched near
/// `expected(t)` Hz. Frames without a clear period near it are left out.
pub fn track(x: &[f32], rate: f64, from_s: f64, to_s: f64, expected: impl Fn(f64) -> f64) -> Vec<Pitch> {
    let mut out = Vec::new();
    let steps = ((to_s - from_s) / HOP_S).floor().max(-1.0) as i64;
    for k in 0..=steps {
        let t = from_s + k as f64 * HOP_S;
        if let Some(p) = pitch_at(x, rate, t, expected(t)) {
            out.push(p);
        }
    }
    out
}

/// The f0 near `expected_hz` of the window of `x` centred on `t` s.
pub fn pitch_at(x: &[f32], rate: f64, t: f64, expected_hz: f64) -> Option<Pitch> {
    if !(expected_hz.is_finite() && expected_hz > 0.0) {
        return None;
    }
    let period = rate / expected_hz;
    let spread = 2f64.powf(SEARCH_CENTS / 1200.0);
    let (lo, hi) = ((period / spread).floor().max(2.0) as usize, (period * spread).ceil() as usize + 1);
    let w = (PERIODS * period).ceil() as usize;
    let centre = (t * rate).round() as i64;
    let reach = (w + hi).div_ceil(2) as i64 + 1;
    let (first, last) = (centre - reach, centre + reach);
    if first < 0 || last as usize >= x.len() {
        return None;
    }
    // Each lag compares two windows whose midpoint is t, so a glide is measured where it is.
    let diff = |lag: usize| -> f64 {
        let a = (centre - ((w + lag) / 2) as i64) as usize;
        x[a..a + w].iter().zip(&x[a + lag..a + lag + w]).map(|(p, q)| f64::from(p - q).powi(2)).sum()
    };
    let a = (centre - (w / 2) as i64) as usize;
    let energy: f64 = x[a..a + w].iter().map(|v| f64::from(*v).powi(2)).sum();
    if energy <= 1e-18 {
        return None;
    }
    let (best, d) = (lo..=hi).map(|lag| (lag, diff(lag))).min_by(|a, b| a.1.total_cmp(&b.1))?;
    if best == lo || best == hi {
        // At the edge of the search: the period is not there.
        return None;
    }
    let aperiodicity = d / (2.0 * energy);
    if aperiodicity > APERIODIC_MAX {
        return None;
    }
    // The minimum between samples: a parabola through the best lag and its neighbours.
    let (a, b, c) = (diff(best - 1), d, diff(best + 1));
    let den = a - 2.0 * b + c;
    let shift = if den > 0.0 { (0.5 * (a - c) / den).clamp(-0.5, 0.5) } else { 0.0 };
    Some(Pitch { t, f0_hz: rate / (best as f64 + shift), aperiodicity })
}

/// The swing of a contour about its mean, in cents of `reference`: (rate in Hz from its mean
/// crossings, peak-to-peak width as twice the RMS deviation times sqrt 2).
pub fn vibrato(contour: &[Pitch], reference: f64) -> Option<(f64, f64)> {
    if contour.len() < 8 {
        return None;
    }
    let c: Vec<f64> = contour.iter().map(|p| cents(p.f0_hz, reference)).collect();
    let mean = c.iter().sum::<f64>() / c.len() as f64;
    let rms = (c.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / c.len() as f64).sqrt();
    // Upward crossings of the mean, each between two samples, interpolated in time.
    let ups: Vec<f64> = contour
        .windows(2)
        .zip(c.windows(2))
        .filter(|(_, v)| v[0] < mean && v[1] >= mean)
        .map(|(p, v)| p[0].t + (p[1].t - p[0].t) * (mean - v[0]) / (v[1] - v[0]))
        .collect();
    if ups.len() < 2 {
        return None;
    }
    let rate = (ups.len() - 1) as f64 / (ups[ups.len() - 1] - ups[0]);
    Some((rate, 2.0 * std::f64::consts::SQRT_2 * rms))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const RATE: f64 = 48_000.0;

    /// Six decaying partials whose f0 follows `f0(t)`, integrated in phase sample by sample.
    fn synth(secs: f64, f0: impl Fn(f64) -> f64) -> Vec<f32> {
        let mut phase = 0.0;
        (0..(secs * RATE) as usize)
            .map(|i| {
                let t = i as f64 / RATE;
                phase += 2.0 * PI * f0(t) / RATE;
                let v: f64 = (1..=6).map(|k| (k as f64 * phase).sin() / k as f64).sum();
                (0.2 * v * (-t).exp()) as f32
            })
            .collect()
    }

    #[test]
    fn a_known_glide_is_followed_within_a_few_cents_at_every_instant() {
        // Hui 10 to hui 9 of a 110 Hz string in 0.15 s (minimum jerk), held either side.
        let (a, b) = (110.0 * 4.0 / 3.0, 110.0 * 1.5);
        let ease = |s: f64| {
            let s = s.clamp(0.0, 1.0);
            s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        };
        let f0 = move |t: f64| a + (b - a) * ease((t - 0.3) / 0.15);
        let x = synth(0.8, f0);
        let contour = track(&x, RATE, 0.05, 0.75, f0);
        assert!(contour.len() >= 139, "{} of 141 frames pitched", contour.len());
        let (worst, when) = contour
            .iter()
            .map(|p| (cents(p.f0_hz, f0(p.t)).abs(), p.t))
            .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a });
        eprintln!("worst {worst:.2} cents at {when:.3} s");
        assert!(worst < 5.0, "worst {worst:.2} cents at {when:.3} s");
    }

    #[test]
    fn vibrato_rate_and_width_are_measured() {
        let f0 = |t: f64| 200.0 * 2f64.powf(25.0 / 1200.0 * (2.0 * PI * 5.0 * t).sin());
        let x = synth(1.2, f0);
        let contour = track(&x, RATE, 0.1, 1.1, |_| 200.0);
        let (rate, width) = vibrato(&contour, 200.0).unwrap();
        assert!((rate - 5.0).abs() < 0.1, "rate {rate}");
        assert!((width - 50.0).abs() < 3.0, "width {width}");
    }

    #[test]
    fn silence_and_noise_have_no_pitch() {
        let silent = vec![0.0f32; 48_000];
        assert!(track(&silent, RATE, 0.1, 0.9, |_| 200.0).is_empty());
        let mut rng = guqin_core::rng::SeededRng::new(7);
        let noise: Vec<f32> = (0..48_000).map(|_| (rng.uniform() - 0.5) as f32).collect();
        assert!(track(&noise, RATE, 0.1, 0.9, |_| 200.0).len() < 5);
    }
}
