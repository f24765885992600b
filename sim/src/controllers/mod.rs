//! The twin's arms as real controllers on the network: a UR (RTDE, dashboard, the program's
//! reverse connection) and an Elfin (Han's command protocol), each over one `TwinArm`.

pub mod elfin;
pub mod ur;

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use guqin_core::robot::{ARM_DOF, JointLimit, JointVector};

/// What a controller has of its arm in the twin.
pub trait TwinArm: Send + Sync {
    /// The true joints and the servo's target.
    fn truth(&self) -> (JointVector, JointVector);
    /// A setpoint for the servo, now.
    fn command(&self, q: JointVector);
    /// Stop where the arm is.
    fn halt(&self);
}

/// A joint that went faster than its limit: a protective stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OverSpeed {
    /// 1-based.
    pub joint: usize,
    pub speed: f64,
    pub limit: f64,
}

impl std::fmt::Display for OverSpeed {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "joint {} commanded at {:.2} rad/s, past its {:.2} rad/s", self.joint, self.speed, self.limit)
    }
}

/// The servo's speed check: the setpoints smoothed over the lookahead (as servoj follows them),
/// and the smoothed command's speed held to each joint's limit. A controller's safety system
/// limits joint speed (and position); acceleration is the servo's to follow, not a stop.
#[derive(Debug, Clone)]
pub struct SpeedGuard {
    limits: [JointLimit; ARM_DOF],
    smoothed: JointVector,
    /// The share of the limit past which it stops (quantisation of the stream, not motion).
    pub tolerance: f64,
}

impl SpeedGuard {
    /// A guard for an arm standing at `at`.
    pub fn new(limits: [JointLimit; ARM_DOF], at: JointVector) -> SpeedGuard {
        SpeedGuard { limits, smoothed: at, tolerance: 1.05 }
    }

    /// Takes the setpoint of one step of `dt` s with servoj's `lookahead` s; the smoothed
    /// setpoint, or the joint past its limit. A position outside the limits is not checked
    /// here: the servo clamps it.
    pub fn take(&mut self, q: JointVector, dt: f64, lookahead: f64) -> Result<JointVector, OverSpeed> {
        let prev = self.smoothed;
        let a = 1.0 - (-dt / lookahead.max(dt)).exp();
        let next: JointVector = std::array::from_fn(|j| prev[j] + (q[j] - prev[j]) * a);
        for (j, l) in self.limits.iter().enumerate() {
            let speed = (next[j] - prev[j]).abs() / dt;
            if speed > l.velocity * self.tolerance {
                return Err(OverSpeed { joint: j + 1, speed, limit: l.velocity });
            }
        }
        self.smoothed = next;
        Ok(next)
    }

    /// Starts again from the arm standing at `at`.
    pub fn restart(&mut self, at: JointVector) {
        self.smoothed = at;
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Seconds since a controller booted.
#[derive(Debug, Clone, Copy)]
struct Uptime(Instant);

impl Uptime {
    fn s(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

/// A `TwinArm` over a world without the bus: for tests of the controllers alone.
pub struct Standalone {
    pub world: Arc<Mutex<crate::world::World>>,
    pub side: guqin_core::protocol::Side,
}

impl TwinArm for Standalone {
    fn truth(&self) -> (JointVector, JointVector) {
        lock(&self.world).truth(self.side)
    }
    fn command(&self, q: JointVector) {
        let mut w = lock(&self.world);
        let t = w.time();
        w.command_joints(self.side, t, q);
    }
    fn halt(&self) {
        lock(&self.world).halt(self.side)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A loopback address of this test's own: the controllers' ports are fixed.
    pub(crate) fn loopback() -> std::net::IpAddr {
        static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(1);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let pid = std::process::id();
        std::net::Ipv4Addr::new(127, (1 + pid % 250) as u8, (pid / 250 % 250) as u8, (10 + n) as u8).into()
    }

    fn limits() -> [JointLimit; ARM_DOF] {
        [JointLimit { lower: -6.0, upper: 6.0, velocity: 1.0 }; ARM_DOF]
    }

    #[test]
    fn a_stream_within_the_speed_limit_passes_and_one_past_it_stops() {
        let mut g = SpeedGuard::new(limits(), [0.0; 6]);
        let dt = 0.008;
        for k in 0..200 {
            // 0.9 rad/s on joint 1, with every fifth setpoint late (held, then a double step).
            let held = if k % 5 == 4 { k - 1 } else { k };
            g.take([0.9 * dt * held as f64, 0.0, 0.0, 0.0, 0.0, 0.0], dt, 0.03).unwrap();
        }
        let mut g = SpeedGuard::new(limits(), [0.0; 6]);
        let stopped = (0..200).find_map(|k| g.take([1.3 * dt * k as f64, 0.0, 0.0, 0.0, 0.0, 0.0], dt, 0.03).err());
        let s = stopped.expect("1.3 rad/s against a 1 rad/s limit");
        assert_eq!(s.joint, 1);
        assert!(s.speed > 1.05 && s.speed <= 1.3 + 1e-9, "{s}");
    }
}
