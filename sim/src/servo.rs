//! A robot joint controller as the twin plays it: transport latency, first-order servo lag,
//! tracking noise, joint limits; on `lab`, a control step, a network with jitter and late
//! packets, and encoder quantisation.

use std::collections::VecDeque;

use guqin_core::rng::SeededRng;
use guqin_core::robot::{ARM_DOF, JointLimit, JointVector};
use guqin_core::score::Extended;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoParams {
    /// Command transport latency, s.
    pub latency_s: f64,
    /// First-order lag time constant, s.
    pub tau_s: f64,
    /// Standard deviation of the measured joint noise, rad.
    pub noise_rad: f64,
}

impl Default for ServoParams {
    fn default() -> Self {
        ServoParams { latency_s: 0.003, tau_s: 0.020, noise_rad: 2e-5 }
    }
}

#[derive(Debug, Clone)]
pub struct Servo {
    params: ServoParams,
    limits: [JointLimit; ARM_DOF],
    q: JointVector,
    target: JointVector,
    fingers: Extended,
    /// Setpoints on their way: joints, fingers, or both.
    pending: VecDeque<(f64, Option<JointVector>, Option<Extended>)>,
    noise: SeededRng,
    /// Commands that asked for a position outside the limits (clamped).
    pub clamped: u64,
    /// The controller takes setpoints only at multiples of this, s (0: every step).
    period_s: f64,
    network: Option<Network>,
    encoder_rad: f64,
    /// When the last packet arrives (TCP keeps order: none arrives before it).
    last_arrival: f64,
}

/// The network between an executor and its controller: extra delay per packet (exponential,
/// `mean_s`), and a packet late by up to `late_s` with probability `late_probability`.
#[derive(Debug, Clone)]
pub struct Network {
    pub mean_s: f64,
    pub late_probability: f64,
    pub late_s: f64,
    pub rng: SeededRng,
}

impl Network {
    fn delay(&mut self) -> f64 {
        let jitter = -self.mean_s * (1.0 - self.rng.uniform()).ln();
        let late = if self.rng.uniform() < self.late_probability { self.late_s * self.rng.uniform() } else { 0.0 };
        jitter + late
    }
}

impl Servo {
    pub fn new(params: ServoParams, limits: [JointLimit; ARM_DOF], start: JointVector, noise: SeededRng) -> Self {
        Servo {
            params,
            limits,
            q: start,
            target: start,
            fingers: Extended::NONE,
            pending: VecDeque::new(),
            noise,
            clamped: 0,
            period_s: 0.0,
            network: None,
            encoder_rad: 0.0,
            last_arrival: f64::NEG_INFINITY,
        }
    }

    /// The same controller on a rig: setpoints taken every `period_s`, through `network`,
    /// joints read to `encoder_rad`.
    pub fn on_rig(self, period_s: f64, network: Option<Network>, encoder_rad: f64) -> Self {
        Servo { period_s, network, encoder_rad, ..self }
    }

    /// When a packet that left at `t` is at the controller.
    fn arrival(&mut self, t: f64) -> f64 {
        let delay = self.params.latency_s + self.network.as_mut().map_or(0.0, Network::delay);
        self.last_arrival = (t + delay).max(self.last_arrival);
        self.last_arrival
    }

    /// A setpoint that reached the controller's network interface at time `t` (s).
    pub fn command(&mut self, t: f64, q: JointVector, fingers: Extended) {
        let at = self.arrival(t);
        self.pending.push_back((at, Some(q), Some(fingers)));
    }

    /// Joints alone, from a controller's own protocol.
    pub fn joints(&mut self, t: f64, q: JointVector) {
        let at = self.arrival(t);
        self.pending.push_back((at, Some(q), None));
    }

    /// The hand's fingers alone.
    pub fn hand(&mut self, t: f64, fingers: Extended) {
        let at = self.arrival(t);
        self.pending.push_back((at, None, Some(fingers)));
    }

    /// Stops where the arm is (a protective stop, stopj): what was on its way is dropped.
    pub fn halt(&mut self) {
        self.pending.retain(|(_, q, _)| q.is_none());
        self.target = self.q;
    }

    /// The position the servo is driving to.
    pub fn target(&self) -> JointVector {
        self.target
    }

    /// Advances the controller to time `t` by `dt`.
    pub fn step(&mut self, t: f64, dt: f64) {
        // A controller with a step reads its socket at its ticks: what arrived since the last
        // tick is taken at the tick at or before `t`.
        let taken_by = if self.period_s > 0.0 { (t / self.period_s + 1e-9).floor() * self.period_s } else { t };
        while self.pending.front().is_some_and(|(at, _, _)| *at <= taken_by) {
            let (_, q, fingers) = self.pending.pop_front().expect("checked");
            for (i, l) in self.limits.iter().enumerate().filter(|_| q.is_some()) {
                let q = q.expect("filtered");
                let c = q[i].clamp(l.lower, l.upper);
                if c != q[i] {
                    self.clamped += 1;
                }
                self.target[i] = c;
            }
            if let Some(f) = fingers {
                self.fingers = f;
            }
        }
        let a = 1.0 - (-dt / self.params.tau_s).exp();
        for i in 0..ARM_DOF {
            self.q[i] += (self.target[i] - self.q[i]) * a;
        }
    }

    /// True joint positions.
    pub fn q(&self) -> JointVector {
        self.q
    }
    /// The fingers the hand has out.
    pub fn fingers(&self) -> Extended {
        self.fingers
    }
    /// What the encoders report.
    pub fn measured(&mut self) -> JointVector {
        let (n, res) = (self.params.noise_rad, self.encoder_rad);
        let quantised = |q: f64| if res > 0.0 { (q / res).round() * res } else { q };
        std::array::from_fn(|i| quantised(self.q[i] + n * self.noise.normal()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> [JointLimit; ARM_DOF] {
        [JointLimit { lower: -1.0, upper: 1.0, velocity: 3.0 }; ARM_DOF]
    }

    #[test]
    fn step_response_has_latency_then_first_order_lag() {
        let p = ServoParams { latency_s: 0.003, tau_s: 0.02, noise_rad: 0.0 };
        let mut s = Servo::new(p, limits(), [0.0; 6], SeededRng::new(1));
        s.command(0.0, [0.5; 6], Extended::NONE);
        let dt = 0.001;
        let mut t = 0.0;
        for _ in 0..2 {
            t += dt;
            s.step(t, dt);
        }
        assert_eq!(s.q()[0], 0.0, "nothing moves before the latency");
        while t < 0.003 + 0.02 - 1e-9 {
            t += dt;
            s.step(t, dt);
        }
        let frac = s.q()[0] / 0.5;
        assert!((frac - (1.0 - (-1.0f64).exp())).abs() < 0.05, "one time constant: {frac}");
    }

    #[test]
    fn on_a_rig_setpoints_wait_for_the_control_step_keep_their_order_and_joints_read_in_counts() {
        let p = ServoParams { latency_s: 0.0, tau_s: 0.001, noise_rad: 0.0 };
        let network = Network { mean_s: 0.0002, late_probability: 0.5, late_s: 0.008, rng: SeededRng::new(3) };
        let mut s = Servo::new(p, limits(), [0.0; 6], SeededRng::new(1)).on_rig(0.008, Some(network), 1e-3);
        s.command(0.0005, [0.5; 6], Extended::NONE);
        let mut moved_at = None;
        for k in 1..=40 {
            let t = k as f64 * 0.001;
            s.step(t, 0.001);
            if moved_at.is_none() && s.q()[0] > 0.0 {
                moved_at = Some(k);
            }
        }
        let k = moved_at.expect("the setpoint was taken");
        assert_eq!(k % 8, 0, "taken at a tick of the 8 ms step, not at {k} ms");
        // Packets never overtake: each arrives no earlier than the one before it.
        let arrivals: Vec<f64> = (0..200).map(|i| s.arrival(i as f64 * 0.002)).collect();
        assert!(arrivals.windows(2).all(|w| w[1] >= w[0]));
        assert!(arrivals.iter().enumerate().any(|(i, a)| a - i as f64 * 0.002 > 0.002), "some are late");
        let q = s.measured()[0];
        assert!(((q / 1e-3).round() * 1e-3 - q).abs() < 1e-12, "{q} is a whole number of counts");
    }

    #[test]
    fn limits_are_enforced_and_counted() {
        let mut s = Servo::new(ServoParams::default(), limits(), [0.0; 6], SeededRng::new(1));
        s.command(0.0, [2.0, 0.0, 0.0, 0.0, 0.0, -3.0], Extended::NONE);
        for i in 1..1000 {
            s.step(i as f64 * 0.001, 0.001);
        }
        assert!(s.q()[0] <= 1.0 && s.q()[5] >= -1.0);
        assert_eq!(s.clamped, 2);
    }
}
