//! An optional room: a Schroeder reverberator (four parallel combs into two all-passes) mixed
//! with the dry microphone signal.

use crate::strings::SAMPLE_RATE;

/// Comb delays (ms) that do not share factors, and the all-pass delays (ms).
const COMBS_MS: [f64; 4] = [29.7, 37.1, 41.1, 43.7];
const ALLPASS_MS: [f64; 2] = [5.0, 1.7];
const ALLPASS_GAIN: f64 = 0.7;

struct Delay {
    buf: Vec<f64>,
    at: usize,
}

impl Delay {
    fn new(ms: f64) -> Self {
        Delay { buf: vec![0.0; ((ms / 1e3) * f64::from(SAMPLE_RATE)).round().max(1.0) as usize], at: 0 }
    }
    fn out(&self) -> f64 {
        self.buf[self.at]
    }
    fn push(&mut self, x: f64) {
        self.buf[self.at] = x;
        self.at = (self.at + 1) % self.buf.len();
    }
}

pub struct Reverb {
    combs: Vec<(Delay, f64)>,
    allpasses: Vec<Delay>,
    wet: f64,
}

impl Reverb {
    /// A room with reverberation time `t60_s` and a wet share `wet` (0..1).
    pub fn new(t60_s: f64, wet: f64) -> Self {
        let combs = COMBS_MS.iter().map(|ms| (Delay::new(*ms), 10f64.powf(-3.0 * ms / 1e3 / t60_s))).collect();
        Reverb { combs, allpasses: ALLPASS_MS.iter().map(|ms| Delay::new(*ms)).collect(), wet }
    }

    pub fn process(&mut self, samples: &mut [f64]) {
        for x in samples.iter_mut() {
            let mut y: f64 = self
                .combs
                .iter_mut()
                .map(|(d, g)| {
                    let o = d.out();
                    d.push(*x + o * *g);
                    o
                })
                .sum::<f64>()
                / self.combs.len() as f64;
            for a in &mut self.allpasses {
                let o = a.out();
                let v = y + ALLPASS_GAIN * o;
                a.push(v);
                y = o - ALLPASS_GAIN * v;
            }
            *x = (1.0 - self.wet) * *x + self.wet * y;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_impulse_rings_on_and_dies_away_at_the_room_time() {
        let mut r = Reverb::new(0.5, 0.5);
        let mut x = vec![0.0; SAMPLE_RATE as usize];
        x[0] = 1.0;
        r.process(&mut x);
        let energy = |a: usize, b: usize| x[a..b].iter().map(|v| v * v).sum::<f64>();
        let (early, late) = (energy(2_000, 6_000), energy(26_000, 30_000));
        assert!(early > 0.0 && late > 0.0, "the room rings");
        // 0.5 s of T60 between the two windows: 60 dB down, within a few dB.
        let db = 10.0 * (early / late).log10();
        assert!((45.0..75.0).contains(&db), "{db} dB");
    }
}
