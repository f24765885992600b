//! Closed-form inverse kinematics of the two arms: the UR5 (standard DH, up to 8 branches) and
//! the Elfin 3 (spherical wrist with zero offsets, the OPW form, up to 8 branches), and the
//! 2*pi twins of each joint within its limits.

use std::f64::consts::{PI, TAU};

use guqin_core::robot::{ArmModel, JointVector};
use nalgebra::{Isometry3, Matrix4, Vector3};

/// The arms the planner solves in closed form, recognised by their URDF robot name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kinematics {
    /// Standard DH d1, a2, a3, d4, d5, d6 of the UR family.
    Ur { d1: f64, a2: f64, a3: f64, d4: f64, d5: f64, d6: f64 },
    /// Base height c1, upper arm c2, forearm c3 (to the wrist centre), wrist to flange c4.
    Elfin { c1: f64, c2: f64, c3: f64, c4: f64 },
}

impl Kinematics {
    pub fn of(model: &ArmModel) -> Option<Kinematics> {
        match model.name.as_str() {
            "ur5" => {
                Some(Kinematics::Ur { d1: 0.089159, a2: -0.425, a3: -0.39225, d4: 0.10915, d5: 0.09465, d6: 0.0823 })
            }
            "elfin3" => Some(Kinematics::Elfin { c1: 0.1925, c2: 0.266, c3: 0.324, c4: 0.1565 }),
            _ => None,
        }
    }

    /// Every branch that puts the flange at `target` (base frame), joints wrapped to (-pi, pi],
    /// each with its code: bit 2 the shoulder, bit 1 the elbow, bit 0 the wrist solution.
    pub fn branches(&self, target: &Isometry3<f64>) -> Vec<(u8, JointVector)> {
        match *self {
            Kinematics::Ur { d1, a2, a3, d4, d5, d6 } => ur(target, [d1, a2, a3, d4, d5, d6]),
            Kinematics::Elfin { c1, c2, c3, c4 } => elfin(target, c1, c2, c3, c4),
        }
    }
}

/// The 2*pi twin of `branch` nearest to `near`, joint by joint, within the model's limits;
/// None when some joint has no twin within them.
pub fn nearest_twin(model: &ArmModel, branch: &JointVector, near: &JointVector) -> Option<JointVector> {
    let mut q = *branch;
    for j in 0..6 {
        let l = model.limits[j];
        q[j] = [-TAU, 0.0, TAU]
            .iter()
            .map(|k| branch[j] + k)
            .filter(|v| *v >= l.lower - 1e-12 && *v <= l.upper + 1e-12)
            .min_by(|a, b| (a - near[j]).abs().total_cmp(&(b - near[j]).abs()))?;
    }
    Some(q)
}

fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

/// The UR closed form (Hawkins, "Analytic inverse kinematics for the Universal Robots UR-5/UR-10
/// arms"), on the flange pose in the base frame.
fn ur(target: &Isometry3<f64>, [d1, a2, a3, d4, d5, d6]: [f64; 6]) -> Vec<(u8, JointVector)> {
    let t: Matrix4<f64> = target.to_homogeneous();
    let m = |r: usize, c: usize| t[(r, c)];
    let mut out = Vec::new();
    // Shoulder pan: the wrist-2 axis origin, seen from above, is d4 off the shoulder axis.
    let a = d6 * m(1, 2) - m(1, 3);
    let b = d6 * m(0, 2) - m(0, 3);
    let r2 = a * a + b * b;
    if r2 < d4 * d4 {
        return out;
    }
    let acos1 = (d4 / r2.sqrt()).clamp(-1.0, 1.0).acos();
    let atan1 = (-b).atan2(a);
    for (shoulder, q1) in [acos1 + atan1, -acos1 + atan1].into_iter().enumerate() {
        let (s1, c1) = q1.sin_cos();
        let numer = m(0, 3) * s1 - m(1, 3) * c1 - d4;
        if numer.abs() > d6.abs() + 1e-12 {
            continue;
        }
        let acos5 = (numer / d6).clamp(-1.0, 1.0).acos();
        for (wrist, q5) in [acos5, -acos5].into_iter().enumerate() {
            let (s5, c5) = q5.sin_cos();
            if s5.abs() < 1e-10 {
                continue; // wrist singularity: q6 is free; the planner keeps away from it
            }
            let q6 = (s5.signum() * -(m(0, 1) * s1 - m(1, 1) * c1)).atan2(s5.signum() * (m(0, 0) * s1 - m(1, 0) * c1));
            let (s6, c6) = q6.sin_cos();
            let x04x = -s5 * (m(0, 2) * c1 + m(1, 2) * s1)
                - c5 * (s6 * (m(0, 1) * c1 + m(1, 1) * s1) - c6 * (m(0, 0) * c1 + m(1, 0) * s1));
            let x04y = c5 * (m(2, 0) * c6 - m(2, 1) * s6) - m(2, 2) * s5;
            let p13x = d5 * (s6 * (m(0, 0) * c1 + m(1, 0) * s1) + c6 * (m(0, 1) * c1 + m(1, 1) * s1))
                - d6 * (m(0, 2) * c1 + m(1, 2) * s1)
                + m(0, 3) * c1
                + m(1, 3) * s1;
            let p13y = m(2, 3) - d1 - d6 * m(2, 2) + d5 * (m(2, 1) * c6 + m(2, 0) * s6);
            let c3 = (p13x * p13x + p13y * p13y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
            if c3.abs() > 1.0 + 1e-12 {
                continue;
            }
            let acos3 = c3.clamp(-1.0, 1.0).acos();
            for (elbow, q3) in [acos3, -acos3].into_iter().enumerate() {
                let s3 = q3.sin();
                let (ka, kb) = (a2 + a3 * c3, a3 * s3);
                let q2 = (ka * p13y - kb * p13x).atan2(ka * p13x + kb * p13y);
                let (s23, c23) = (q2 + q3).sin_cos();
                let q4 = (c23 * x04y - s23 * x04x).atan2(x04x * c23 + x04y * s23);
                out.push((code(shoulder, elbow, wrist), [q1, q2, q3, q4, q5, q6].map(wrap)));
            }
        }
    }
    out
}

fn code(shoulder: usize, elbow: usize, wrist: usize) -> u8 {
    (shoulder << 2 | elbow << 1 | wrist) as u8
}

/// The Elfin 3: wrist centre from the flange, shoulder and elbow from a planar two-link arm,
/// then the wrist as Z-Y-Z Euler angles (Rx(-pi/2) Rz(q5) Rx(pi/2) is a turn about y).
fn elfin(target: &Isometry3<f64>, c1: f64, c2: f64, c3: f64, c4: f64) -> Vec<(u8, JointVector)> {
    let rot = target.rotation.to_rotation_matrix();
    let w: Vector3<f64> = target.translation.vector - rot * Vector3::new(0.0, 0.0, c4);
    let mut out = Vec::new();
    let r = w.x.hypot(w.y);
    let y = w.z - c1;
    // W = (cos q1 X, sin q1 X, c1 + Y), X = -(c2 sin q2 + c3 sin(q2 - q3)), Y = c2 cos q2 + c3 cos(q2 - q3).
    for (shoulder, (q1, x)) in [(w.y.atan2(w.x), r), (w.y.atan2(w.x) + PI, -r)].into_iter().enumerate() {
        let a = -x;
        let cos3 = (a * a + y * y - c2 * c2 - c3 * c3) / (2.0 * c2 * c3);
        if cos3.abs() > 1.0 + 1e-12 {
            continue;
        }
        let acos3 = cos3.clamp(-1.0, 1.0).acos();
        for (elbow, q3) in [acos3, -acos3].into_iter().enumerate() {
            let (s3, c3q) = q3.sin_cos();
            let q2 = a.atan2(y) + (c3 * s3).atan2(c2 + c3 * c3q);
            let r03 = elfin_r03(q1, q2, q3);
            let mw = r03.transpose() * rot.matrix();
            let sin5 = mw[(0, 2)].hypot(mw[(1, 2)]);
            if sin5 < 1e-10 {
                continue; // wrist singularity
            }
            for (wrist, sign) in [1.0, -1.0].into_iter().enumerate() {
                let q5 = (sign * sin5).atan2(mw[(2, 2)]);
                let q4 = (sign * mw[(1, 2)]).atan2(sign * mw[(0, 2)]);
                let q6 = (sign * mw[(2, 1)]).atan2(-sign * mw[(2, 0)]);
                out.push((code(shoulder, elbow, wrist), [q1, q2, q3, q4, q5, q6].map(wrap)));
            }
        }
    }
    out
}

/// Orientation of the Elfin 3's frame just before joint 4.
fn elfin_r03(q1: f64, q2: f64, q3: f64) -> nalgebra::Matrix3<f64> {
    use nalgebra::Rotation3;
    let (x, z) = (Vector3::x_axis(), Vector3::z_axis());
    let r = Rotation3::from_axis_angle(&z, q1)
        * Rotation3::from_axis_angle(&x, PI / 2.0)
        * Rotation3::from_axis_angle(&z, q2)
        * Rotation3::from_axis_angle(&z, PI / 2.0)
        * Rotation3::from_axis_angle(&x, PI)
        * Rotation3::from_axis_angle(&z, q3)
        * Rotation3::from_axis_angle(&z, PI / 2.0)
        * Rotation3::from_axis_angle(&x, PI / 2.0);
    *r.matrix()
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::rng::SeededRng;
    use guqin_core::robot::shipped_urdf;

    fn model(name: &str, base: &str) -> ArmModel {
        ArmModel::from_urdf(shipped_urdf(name).unwrap(), base, "flange").unwrap()
    }

    /// FK(IK(x)) = x to 1e-9 m over random reachable poses (FK of random joint vectors), and the
    /// configuration that made each pose is among the branches found.
    fn round_trip(m: &ArmModel, poses: usize) {
        let kin = Kinematics::of(m).unwrap();
        let mut rng = SeededRng::new(42);
        let (mut worst_p, mut worst_r, mut total, mut found_origin) = (0.0f64, 0.0f64, 0usize, 0usize);
        for _ in 0..poses {
            let q: JointVector = std::array::from_fn(|j| {
                let l = m.limits[j];
                let (lo, hi) = (l.lower.max(-PI), l.upper.min(PI));
                lo + (hi - lo) * rng.uniform()
            });
            let target = m.fk(&q);
            let branches = kin.branches(&target);
            assert!(!branches.is_empty(), "{}: no branch for the pose of {q:?}", m.name);
            let mut codes: Vec<u8> = branches.iter().map(|(c, _)| *c).collect();
            codes.dedup();
            assert_eq!(codes.len(), branches.len(), "{}: one code per branch", m.name);
            for (_, b) in &branches {
                let got = m.fk(b);
                worst_p = worst_p.max((got.translation.vector - target.translation.vector).norm());
                worst_r = worst_r.max(got.rotation.angle_to(&target.rotation));
            }
            total += branches.len();
            if branches.iter().any(|(_, b)| b.iter().zip(&q).all(|(x, y)| wrap(x - y).abs() < 1e-6)) {
                found_origin += 1;
            }
        }
        eprintln!(
            "{}: {poses} poses, {total} branches, worst position error {worst_p:e} m, rotation {worst_r:e} rad",
            m.name
        );
        assert!(worst_p < 1e-9 && worst_r < 1e-9, "{}: {worst_p} m, {worst_r} rad", m.name);
        assert_eq!(found_origin, poses, "{}: the generating configuration is always a branch", m.name);
    }

    #[test]
    fn ur5_fk_of_ik_over_100k_poses() {
        round_trip(&model("ur5", "base_link"), 100_000);
    }

    #[test]
    fn elfin3_fk_of_ik_over_100k_poses() {
        round_trip(&model("elfin3", "elfin_base"), 100_000);
    }

    #[test]
    fn the_nearest_two_pi_twin_within_limits() {
        let m = model("ur5", "base_link");
        let kin = Kinematics::of(&m).unwrap();
        let q = [0.3, -1.2, 1.7, -0.5, 1.1, 2.9];
        let (_, branch) = kin
            .branches(&m.fk(&q))
            .into_iter()
            .find(|(_, b)| b.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-6))
            .unwrap();
        let twin = nearest_twin(&m, &branch, &[-5.0, -1.2, 1.7, -0.5, 1.1, 2.9]).unwrap();
        assert!((twin[0] - (0.3 - TAU)).abs() < 1e-9, "q1 - 2 pi is within the UR5's +-2 pi: {twin:?}");
        assert_eq!(&twin[1..], &branch[1..]);
        let elfin = model("elfin3", "elfin_base");
        assert!(
            nearest_twin(&elfin, &[0.0, 3.0, 0.0, 0.0, 0.0, 0.0], &[0.0; 6]).is_none(),
            "3.0 rad is beyond joint 2's 2.35"
        );
        assert!(kin.branches(&Isometry3::translation(5.0, 0.0, 0.0)).is_empty(), "out of reach: no branch");
    }
}
