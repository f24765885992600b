//! Serial-arm models read from URDF, and forward kinematics on nalgebra.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Which arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    pub fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }

    /// The peer arm.
    pub fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}

impl std::fmt::Display for Side {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Every arm in this project has six revolute joints.
pub const ARM_DOF: usize = 6;
pub type JointVector = [f64; ARM_DOF];

/// The min-jerk rest-to-rest profile at phase `s` (clamped to 0..1): from 0 to 1 with zero
/// velocity and acceleration at both ends.
pub fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

#[derive(Debug, Error)]
pub enum RobotError {
    #[error("URDF: {0}")]
    Urdf(String),
    #[error("URDF has no chain from {from:?} to {to:?}")]
    NoChain { from: String, to: String },
    #[error("chain from {from:?} to {to:?} has {found} moving joints, expected {ARM_DOF}")]
    WrongDof { from: String, to: String, found: usize },
    #[error("joint {joint:?} is of a type this model does not handle (only revolute and fixed)")]
    UnsupportedJoint { joint: String },
}

/// Position and velocity limits of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimit {
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
}

#[derive(Debug, Clone)]
struct ChainJoint {
    name: String,
    /// Parent link to joint frame at q = 0.
    origin: Isometry3<f64>,
    /// Rotation axis in the joint frame; `None` for a fixed joint.
    axis: Option<Unit<Vector3<f64>>>,
}

/// A six-axis arm from its base link to its flange.
#[derive(Debug, Clone)]
pub struct ArmModel {
    pub name: String,
    chain: Vec<ChainJoint>,
    pub joint_names: Vec<String>,
    pub limits: [JointLimit; ARM_DOF],
}

fn origin_iso(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = *pose.xyz;
    let [r, p, yaw] = *pose.rpy;
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, p, yaw))
}

impl ArmModel {
    /// Reads the chain `base_link` .. `tip_link` from URDF text.
    pub fn from_urdf(xml: &str, base_link: &str, tip_link: &str) -> Result<Self, RobotError> {
        let robot = urdf_rs::read_from_string(xml).map_err(|e| RobotError::Urdf(e.to_string()))?;
        // Walk from the tip up to the base, then reverse.
        let mut joints = Vec::new();
        let mut link = tip_link.to_owned();
        while link != base_link {
            let j = robot
                .joints
                .iter()
                .find(|j| j.child.link == link)
                .ok_or_else(|| RobotError::NoChain { from: base_link.into(), to: tip_link.into() })?;
            joints.push(j);
            link = j.parent.link.clone();
        }
        joints.reverse();

        let mut chain = Vec::new();
        let mut limits = Vec::new();
        let mut joint_names = Vec::new();
        for j in joints {
            let axis = match j.joint_type {
                urdf_rs::JointType::Fixed => None,
                urdf_rs::JointType::Revolute => {
                    let [x, y, z] = *j.axis.xyz;
                    limits.push(JointLimit { lower: j.limit.lower, upper: j.limit.upper, velocity: j.limit.velocity });
                    joint_names.push(j.name.clone());
                    Some(Unit::new_normalize(Vector3::new(x, y, z)))
                }
                _ => return Err(RobotError::UnsupportedJoint { joint: j.name.clone() }),
            };
            chain.push(ChainJoint { name: j.name.clone(), origin: origin_iso(&j.origin), axis });
        }
        let found = limits.len();
        let limits: [JointLimit; ARM_DOF] = limits.try_into().map_err(|_| RobotError::WrongDof {
            from: base_link.into(),
            to: tip_link.into(),
            found,
        })?;
        Ok(ArmModel { name: robot.name, chain, joint_names, limits })
    }

    /// Base-to-flange transform at joint positions `q`.
    pub fn fk(&self, q: &JointVector) -> Isometry3<f64> {
        self.link_frames(q).last().map(|(_, t)| *t).unwrap_or_else(Isometry3::identity)
    }

    /// Every joint of the chain, base to flange: its name, its frame in its parent's at q = 0
    /// and its rotation axis in its own frame (`None` for a fixed joint), as the URDF gives them.
    pub fn joints(&self) -> impl Iterator<Item = (&str, &Isometry3<f64>, Option<&Unit<Vector3<f64>>>)> {
        self.chain.iter().map(|j| (j.name.as_str(), &j.origin, j.axis.as_ref()))
    }

    /// Every joint frame along the chain (after its rotation), base to flange, with its name.
    pub fn link_frames(&self, q: &JointVector) -> Vec<(&str, Isometry3<f64>)> {
        let mut t = Isometry3::identity();
        let mut qi = q.iter();
        self.chain
            .iter()
            .map(|j| {
                t *= j.origin;
                if let Some(axis) = j.axis {
                    let angle = *qi.next().expect("chain has ARM_DOF moving joints");
                    t *= UnitQuaternion::from_axis_angle(&axis, angle);
                }
                (j.name.as_str(), t)
            })
            .collect()
    }

    /// Origin and world axis of every moving joint at `q`, base to flange (for Jacobians).
    pub fn moving_frames(&self, q: &JointVector) -> Vec<(Vector3<f64>, Vector3<f64>)> {
        let mut t = Isometry3::identity();
        let mut qi = q.iter();
        let mut out = Vec::with_capacity(ARM_DOF);
        for j in &self.chain {
            t *= j.origin;
            if let Some(axis) = j.axis {
                out.push((t.translation.vector, t.rotation * axis.into_inner()));
                t *= UnitQuaternion::from_axis_angle(&axis, *qi.next().expect("chain has ARM_DOF moving joints"));
            }
        }
        out
    }

    /// Whether every joint is within its position limits.
    pub fn within_limits(&self, q: &JointVector) -> bool {
        q.iter().zip(&self.limits).all(|(q, l)| *q >= l.lower && *q <= l.upper)
    }
}

/// The URDF files shipped with the project, by robot name.
pub fn shipped_urdf(robot: &str) -> Option<&'static str> {
    match robot {
        "ur5" => Some(include_str!("../../robots/ur5.urdf")),
        "elfin3" => Some(include_str!("../../robots/elfin3.urdf")),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix4;
    use std::f64::consts::FRAC_PI_2;

    /// The UR5 standard DH product, written out independently of URDF.
    fn ur5_dh(q: &JointVector) -> Matrix4<f64> {
        let d = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823];
        let a = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0];
        let alpha = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
        let mut t = Matrix4::identity();
        for i in 0..6 {
            let (st, ct) = q[i].sin_cos();
            let (sa, ca) = alpha[i].sin_cos();
            #[rustfmt::skip]
            let a_i = Matrix4::new(
                ct, -st * ca,  st * sa, a[i] * ct,
                st,  ct * ca, -ct * sa, a[i] * st,
                0.0,      sa,       ca,      d[i],
                0.0,     0.0,      0.0,       1.0,
            );
            t *= a_i;
        }
        t
    }

    /// Elfin 3 from the xacro's joint origins, as 4x4 products (rx, rz elementary rotations).
    fn elfin_chain(q: &JointVector) -> Matrix4<f64> {
        let rx = |a: f64| {
            let (s, c) = a.sin_cos();
            Matrix4::new(1.0, 0.0, 0.0, 0.0, 0.0, c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0)
        };
        let rz = |a: f64| {
            let (s, c) = a.sin_cos();
            Matrix4::new(c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        };
        let tr = |x: f64, y: f64, z: f64| {
            Matrix4::new(1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0)
        };
        let pi = std::f64::consts::PI;
        // URDF rpy = Rz(yaw) Ry(pitch) Rx(roll); here every pitch is zero.
        tr(0.0, 0.0, 0.1925)
            * rz(q[0])
            * rx(FRAC_PI_2)
            * rz(q[1])
            * tr(0.0, 0.266, 0.0)
            * rz(FRAC_PI_2)
            * rx(pi)
            * rz(q[2])
            * rz(FRAC_PI_2)
            * rx(FRAC_PI_2)
            * rz(q[3])
            * tr(0.0, 0.0, 0.324)
            * rx(-FRAC_PI_2)
            * rz(q[4])
            * rx(FRAC_PI_2)
            * rz(q[5])
            * tr(0.0, 0.0, 0.1565)
    }

    fn configurations() -> Vec<JointVector> {
        vec![
            [0.0; 6],
            [0.3, -1.2, 1.7, -0.5, 1.1, 2.9],
            [-2.1, 0.4, -0.9, 2.2, -1.6, 0.01],
            [3.0, -3.0, 2.5, -2.5, 0.7, -0.7],
            [1.234, 0.987, -2.345, 0.123, -0.456, 1.789],
        ]
    }

    fn assert_close(model: &ArmModel, reference: impl Fn(&JointVector) -> Matrix4<f64>) {
        for q in configurations() {
            let got = model.fk(&q).to_homogeneous();
            let want = reference(&q);
            let dp = (got.fixed_view::<3, 1>(0, 3) - want.fixed_view::<3, 1>(0, 3)).norm();
            let dr = (got.fixed_view::<3, 3>(0, 0) - want.fixed_view::<3, 3>(0, 0)).norm();
            assert!(dp < 1e-9 && dr < 1e-9, "{} at {q:?}: position off by {dp} m", model.name);
        }
    }

    #[test]
    fn ur5_fk_matches_dh_table() {
        let m = ArmModel::from_urdf(shipped_urdf("ur5").unwrap(), "base_link", "flange").unwrap();
        assert_close(&m, ur5_dh);
        // Zero pose of the DH UR5: arm stretched along -x.
        let p = m.fk(&[0.0; 6]).translation.vector;
        assert!((p.x - (-0.81725)).abs() < 1e-12 && (p.y - (-0.19145)).abs() < 1e-12);
        assert!((m.limits[0].velocity - std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn elfin3_fk_matches_urdf_numbers() {
        let m = ArmModel::from_urdf(shipped_urdf("elfin3").unwrap(), "elfin_base", "flange").unwrap();
        assert_close(&m, elfin_chain);
        // Zero pose: straight up, 0.1925 + 0.266 + 0.324 + 0.1565.
        let p = m.fk(&[0.0; 6]).translation.vector;
        assert!((p.z - 0.939).abs() < 1e-12 && p.x.abs() < 1e-12 && p.y.abs() < 1e-12);
        assert_eq!(m.limits[1].upper, 2.35);
        assert_eq!(m.limits[4].lower, -2.56);
    }

    #[test]
    fn bad_urdf_and_bad_chains_are_typed_errors() {
        assert!(matches!(ArmModel::from_urdf("<robot", "a", "b"), Err(RobotError::Urdf(_))));
        let ur5 = shipped_urdf("ur5").unwrap();
        assert!(matches!(ArmModel::from_urdf(ur5, "base_link", "nowhere"), Err(RobotError::NoChain { .. })));
        assert!(matches!(
            ArmModel::from_urdf(ur5, "base_link", "elbow_link"),
            Err(RobotError::WrongDof { found: 3, .. })
        ));
    }
}
