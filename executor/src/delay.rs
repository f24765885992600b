//! The arm's command-to-motion delay as the executor sees it: the lag at which its own commands
//! best explain the joints measured back (least squares over a performance), to set beside the
//! rig file's `timing.actuator_latency_s` that the schedule assumes.

use std::collections::VecDeque;

use guqin_core::robot::JointVector;

/// Lags tried: 0 to this many milliseconds, every millisecond.
const MAX_LAG_MS: usize = 80;
/// Measurements it takes before it says anything.
const MIN_MEASUREMENTS: usize = 200;

#[derive(Debug, Clone)]
pub struct Delay {
    /// The latest commands (command time, s after T0; joints), oldest first, one per tick.
    commands: VecDeque<(f64, JointVector)>,
    period_s: f64,
    /// Squared error of the measurements against the commands `k` ms before them.
    sse: [f64; MAX_LAG_MS + 1],
    taken: usize,
    last_measured: f64,
}

impl Delay {
    /// For commands sent every `period_s`.
    pub fn new(period_s: f64) -> Self {
        Delay {
            commands: VecDeque::new(),
            period_s,
            sse: [0.0; MAX_LAG_MS + 1],
            taken: 0,
            last_measured: f64::NEG_INFINITY,
        }
    }

    /// The command of the tick at `t`.
    pub fn commanded(&mut self, t: f64, q: JointVector) {
        self.commands.push_back((t, q));
        let keep = MAX_LAG_MS as f64 * 1e-3 + 4.0 * self.period_s;
        while self.commands.front().is_some_and(|(c, _)| *c < t - keep) {
            self.commands.pop_front();
        }
    }

    /// A measurement of the joints at `t` (the same measurement again is ignored).
    pub fn measured(&mut self, t: f64, q: &JointVector) {
        let Some(&(first, _)) = self.commands.front() else { return };
        if t <= self.last_measured || t - MAX_LAG_MS as f64 * 1e-3 < first {
            return;
        }
        // The command `k` ms before, between the ticks as the arm's servo takes it (a nearest
        // tick would leave every lag within a tick's period equally good: at 200 Hz the
        // estimate could only say 5 ms, 10 ms, ...).
        let last = self.commands.len() - 1;
        for (k, sse) in self.sse.iter_mut().enumerate() {
            let x = ((t - k as f64 * 1e-3 - first) / self.period_s).max(0.0);
            let i = (x.floor() as usize).min(last);
            let (a, b, w) = (&self.commands[i].1, &self.commands[(i + 1).min(last)].1, x - x.floor());
            *sse += (0..q.len()).map(|j| (q[j] - (a[j] + (b[j] - a[j]) * w)).powi(2)).sum::<f64>();
        }
        self.taken += 1;
        self.last_measured = t;
    }

    /// The lag that explains the measurements best, s, and how many measurements it rests on;
    /// None until the arm has moved enough for the lags to differ (the best leaves less than
    /// half the worst's error).
    pub fn estimate(&self) -> Option<(f64, usize)> {
        let (k, best) = self.sse.iter().copied().enumerate().min_by(|a, b| a.1.total_cmp(&b.1))?;
        let worst = self.sse.iter().copied().fold(0.0, f64::max);
        if self.taken < MIN_MEASUREMENTS || best >= 0.5 * worst {
            return None;
        }
        // Between the milliseconds: the vertex of the parabola through the best and its neighbours.
        let offset = match (k.checked_sub(1).map(|j| self.sse[j]), self.sse.get(k + 1)) {
            (Some(a), Some(&c)) if a + c - 2.0 * best > 0.0 => 0.5 * (a - c) / (a + c - 2.0 * best),
            _ => 0.0,
        };
        Some(((k as f64 + offset) * 1e-3, self.taken))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motion(t: f64) -> JointVector {
        std::array::from_fn(|j| 0.3 * (2.0 * std::f64::consts::PI * (0.7 + 0.1 * j as f64) * t).sin())
    }

    #[test]
    fn a_delayed_arm_is_found_delayed_by_its_delay_and_a_still_one_is_not_judged() {
        let mut d = Delay::new(0.001);
        let mut noise = guqin_core::rng::SeededRng::new(5);
        for k in 0..3000 {
            let t = k as f64 * 0.001;
            d.commanded(t, motion(t));
            let measured = motion(t - 0.0274).map(|q| q + 1e-4 * noise.normal());
            d.measured(t, &measured);
            d.measured(t, &measured);
        }
        let (lag, n) = d.estimate().unwrap();
        assert!((lag - 0.0274).abs() < 0.0005, "{lag}");
        assert_eq!(n, 3000 - 80, "each measurement once, from when the commands reach back far enough");

        // Commands at 200 Hz (the Elfin's stream) and 125 Hz (a CB3's), measurements every 2 ms:
        // found to well within a tick.
        for period_ms in [5, 8] {
            let mut ticks = Delay::new(period_ms as f64 * 1e-3);
            for k in 0..3000 {
                let t = k as f64 * 0.001;
                if k % period_ms == 0 {
                    ticks.commanded(t, motion(t));
                }
                if k % 2 == 0 {
                    ticks.measured(t, &motion(t - 0.0274).map(|q| q + 1e-4 * noise.normal()));
                }
            }
            let (lag, _) = ticks.estimate().unwrap();
            assert!((lag - 0.0274).abs() < 0.001, "{period_ms} ms ticks: {lag}");
        }

        let mut still = Delay::new(0.001);
        for k in 0..3000 {
            let t = k as f64 * 0.001;
            still.commanded(t, [0.1; 6]);
            still.measured(t, &[0.1 + 1e-5; 6]);
        }
        assert_eq!(still.estimate(), None);
    }
}
