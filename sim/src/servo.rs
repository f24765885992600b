//! A robot joint controller as the twin plays it: transport latency, first-order servo lag,
//! tracking noise, joint limits.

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
        }
    }

    /// A setpoint that reached the controller's network interface at time `t` (s).
    pub fn command(&mut self, t: f64, q: JointVector, fingers: Extended) {
        self.pending.push_back((t + self.params.latency_s, Some(q), Some(fingers)));
    }

    /// Joints alone, from a controller's own protocol.
    pub fn joints(&mut self, t: f64, q: JointVector) {
        self.pending.push_back((t + self.params.latency_s, Some(q), None));
    }

    /// The hand's fingers alone.
    pub fn hand(&mut self, t: f64, fingers: Extended) {
        self.pending.push_back((t + self.params.latency_s, None, Some(fingers)));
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
        while self.pending.front().is_some_and(|(at, _, _)| *at <= t) {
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
        let n = self.params.noise_rad;
        std::array::from_fn(|i| self.q[i] + n * self.noise.normal())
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
