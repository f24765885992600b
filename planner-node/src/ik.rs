//! Inverse kinematics by damped least squares on the URDF model, seeded from the previous
//! solution so that a phrase stays on one branch.

use guqin_core::robot::{ARM_DOF, ArmModel, JointVector};
use nalgebra::{Isometry3, SMatrix, SVector, Vector3};

const MAX_ITERATIONS: usize = 200;
const POSITION_TOLERANCE: f64 = 1e-10;
const ORIENTATION_TOLERANCE: f64 = 1e-9;

/// Joint positions that put the flange at `target` (in the arm's base frame), starting from
/// `seed`; `None` when the iteration does not converge within the joint limits.
pub fn solve(model: &ArmModel, target: &Isometry3<f64>, seed: &JointVector) -> Option<JointVector> {
    let mut q = *seed;
    let mut damping = 1e-3;
    let mut err_norm = f64::INFINITY;
    for _ in 0..MAX_ITERATIONS {
        let frames = model.link_frames(&q);
        let flange = frames.last()?.1;
        let dp = target.translation.vector - flange.translation.vector;
        let dr = (target.rotation * flange.rotation.inverse()).scaled_axis();
        if dp.norm() < POSITION_TOLERANCE && dr.norm() < ORIENTATION_TOLERANCE {
            return model.within_limits(&q).then_some(q);
        }
        let e = SVector::<f64, 6>::from_iterator(dp.iter().chain(dr.iter()).copied());
        let j = jacobian(model, &q);
        let jjt = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * damping * damping;
        let dq = j.transpose() * jjt.try_inverse()? * e;
        let mut next = q;
        for i in 0..ARM_DOF {
            let l = model.limits[i];
            next[i] = (q[i] + dq[i]).clamp(l.lower, l.upper);
        }
        let n = e.norm();
        // Levenberg-Marquardt style: trust more when the error falls.
        damping = if n < err_norm { (damping * 0.5).max(1e-6) } else { (damping * 4.0).min(1.0) };
        err_norm = n;
        q = next;
    }
    None
}

/// Geometric Jacobian of the flange (linear rows first) at `q`.
pub fn jacobian(model: &ArmModel, q: &JointVector) -> SMatrix<f64, 6, ARM_DOF> {
    let frames = model.link_frames(q);
    let p_end = frames.last().map(|f| f.1.translation.vector).unwrap_or_default();
    let joints = model.moving_frames(q);
    let mut j = SMatrix::<f64, 6, ARM_DOF>::zeros();
    for (i, (origin, axis)) in joints.iter().enumerate() {
        let lin: Vector3<f64> = axis.cross(&(p_end - origin));
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(axis);
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::protocol::Side;
    use guqin_core::rig::Rig;
    use guqin_core::rng::SeededRng;

    #[test]
    fn fk_of_ik_returns_the_target_near_a_seed() {
        let rig = Rig::default_rig().unwrap();
        let mut rng = SeededRng::new(3);
        for side in [Side::Left, Side::Right] {
            let m = rig.arm_model(side).unwrap();
            let home = rig.arm(side).home;
            for _ in 0..200 {
                let truth: JointVector = std::array::from_fn(|i| home[i] + rng.symmetric(0.3));
                if !m.within_limits(&truth) {
                    continue;
                }
                let target = m.fk(&truth);
                let q = solve(&m, &target, &home).expect("reachable target near the seed");
                let got = m.fk(&q);
                assert!((got.translation.vector - target.translation.vector).norm() < 1e-9);
                assert!(got.rotation.angle_to(&target.rotation) < 1e-8);
            }
        }
    }
}
