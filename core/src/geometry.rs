//! Instrument geometry in the guqin frame: string centerlines gamma_s(u), hui, and the per-string
//! local frame R_s = [t, r, n] of the paper's eq. 3.
//!
//! The guqin frame G has its origin on the board surface at the yueshan, midway across the
//! strings; x runs along the strings towards the longyin (player's left), y points towards the
//! player (string 7 side), z is the outward board normal.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::instrument::{HUI_COUNT, STRING_COUNT, StringId, hui_fraction};

/// A rigid pose as written in configuration and messages: translation in metres, then roll,
/// pitch, yaw in radians (URDF convention, R = Rz(yaw) Ry(pitch) Rx(roll)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub xyz: [f64; 3],
    pub rpy: [f64; 3],
}

impl Pose {
    pub fn iso(&self) -> Isometry3<f64> {
        let [x, y, z] = self.xyz;
        let [r, p, yaw] = self.rpy;
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, p, yaw))
    }
    pub fn from_iso(iso: &Isometry3<f64>) -> Self {
        let (r, p, y) = iso.rotation.euler_angles();
        let t = iso.translation.vector;
        Pose { xyz: [t.x, t.y, t.z], rpy: [r, p, y] }
    }
}

/// Nominal shape of the instrument, from the rig file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuqinModel {
    /// Sounding length from the yueshan to the longyin, metres.
    pub sounding_length: f64,
    /// Centre-to-centre string spacing at the yueshan and at the longyin, metres.
    pub spacing_yueshan: f64,
    pub spacing_longyin: f64,
    /// String height above the board at the yueshan and at the longyin, metres.
    pub height_yueshan: f64,
    pub height_longyin: f64,
    /// How far beyond string 7 (towards the player) the hui markers are inlaid, metres.
    pub hui_inset: f64,
    /// Board extent for rendering and collision: x range, width, thickness (metres).
    pub board_x: [f64; 2],
    pub board_width: f64,
    pub board_thickness: f64,
    /// How far the board's top falls from its centre line to its edges (the qin's arched top,
    /// a parabola across), metres; 0 for a flat board.
    #[serde(default)]
    pub board_crown: f64,
    /// The board's width at its tail (the longyin end, `board_x[1]`) when it tapers from
    /// `board_width` at its head; none for a board of one width.
    #[serde(default)]
    pub board_width_tail: Option<f64>,
}

impl GuqinModel {
    /// The board's width at `x` along it (guqin frame), metres.
    pub fn board_width_at(&self, x: f64) -> f64 {
        let tail = self.board_width_tail.unwrap_or(self.board_width);
        let t = ((x - self.board_x[0]) / (self.board_x[1] - self.board_x[0])).clamp(0.0, 1.0);
        self.board_width + t * (tail - self.board_width)
    }
    /// Height of the board's top at (x, y) (guqin frame, z = 0 on its centre line), metres.
    pub fn board_top(&self, x: f64, y: f64) -> f64 {
        -self.board_crown * (2.0 * y / self.board_width_at(x)).powi(2)
    }
    /// Whether (x, y) is over the board.
    pub fn on_board(&self, x: f64, y: f64) -> bool {
        x >= self.board_x[0] && x <= self.board_x[1] && y.abs() <= self.board_width_at(x) / 2.0
    }
}

/// One string's centerline: gamma(u) = yueshan + u (longyin - yueshan), u in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StringLine {
    pub yueshan: Point3<f64>,
    pub longyin: Point3<f64>,
}

impl StringLine {
    pub fn at(&self, u: f64) -> Point3<f64> {
        self.yueshan + (self.longyin - self.yueshan) * u
    }
    pub fn length(&self) -> f64 {
        (self.longyin - self.yueshan).norm()
    }
}

/// The local frame of one string (paper eq. 3) as the columns t, r, n.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StringFrame {
    /// Along the string, yueshan to longyin.
    pub t: Vector3<f64>,
    /// Across the board, towards the player.
    pub r: Vector3<f64>,
    /// Outward board normal, made orthogonal to t so that [t r n] is a rotation.
    pub n: Vector3<f64>,
}

impl StringFrame {
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::from_columns(&[self.t, self.r, self.n])
    }
    /// A point offset from `origin` by delta = (dx, dy, dz) in this frame (paper eq. 4).
    pub fn offset(&self, origin: Point3<f64>, delta: [f64; 3]) -> Point3<f64> {
        origin + self.matrix() * Vector3::from(delta)
    }
}

/// Standard deviations that come with a vision estimate, metres and degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct GeometryUncertainty {
    pub string_mm: [f64; STRING_COUNT],
    pub hui_mm: [f64; HUI_COUNT],
    pub pose_deg: f64,
}

impl GeometryUncertainty {
    /// The largest 1-sigma figures, in one line.
    pub fn summary(&self) -> String {
        let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        format!(
            "1 sigma: strings <= {:.3} mm, hui <= {:.3} mm, pose {:.4} deg",
            worst(&self.string_mm),
            worst(&self.hui_mm),
            self.pose_deg
        )
    }
}

/// Errors of a geometry estimate against the truth (metrics.json's `vision`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeometryAccuracy {
    pub string_rms_mm: f64,
    pub hui_max_mm: f64,
    pub pose_deg: f64,
}

/// What vision knows about the instrument (paper eq. 2), everything in the guqin frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GuqinGeometry {
    /// The guqin frame in the rig's world frame.
    pub world_from_guqin: Pose,
    pub strings: [StringLine; STRING_COUNT],
    pub hui: [Point3<f64>; HUI_COUNT],
    pub board_normal: Vector3<f64>,
    pub uncertainty: Option<GeometryUncertainty>,
}

impl GuqinGeometry {
    /// The geometry the rig file describes, before anything is measured.
    pub fn nominal(model: &GuqinModel, world_from_guqin: Pose) -> Self {
        let len = model.sounding_length;
        let strings = std::array::from_fn(|i| {
            let k = i as f64 - 3.0; // string 4 on the centre line
            StringLine {
                yueshan: Point3::new(0.0, k * model.spacing_yueshan, model.height_yueshan),
                longyin: Point3::new(len, k * model.spacing_longyin, model.height_longyin),
            }
        });
        let hui = std::array::from_fn(|i| {
            let u = hui_fraction(i as u8 + 1).expect("13 hui");
            let spacing = model.spacing_yueshan + u * (model.spacing_longyin - model.spacing_yueshan);
            let y = 3.0 * spacing + model.hui_inset;
            Point3::new(u * len, y, model.board_top(u * len, y))
        });
        GuqinGeometry { world_from_guqin, strings, hui, board_normal: Vector3::z(), uncertainty: None }
    }

    pub fn string(&self, s: StringId) -> &StringLine {
        &self.strings[s.index()]
    }

    /// How far this estimate is from `truth`, in the world frame (what the planner aims with):
    /// string centerlines as the RMS distance of the true centerline, sampled every tenth of
    /// its length, from the estimated line; hui as the largest distance between estimated and
    /// true centre; the pose as the angle of the rotation between the two guqin frames.
    pub fn accuracy(&self, truth: &GuqinGeometry) -> GeometryAccuracy {
        let (est, tru) = (self.world_from_guqin.iso(), truth.world_from_guqin.iso());
        let mut sum = 0.0;
        let mut n = 0.0;
        for (e, t) in self.strings.iter().zip(&truth.strings) {
            let (a, b) = (est * e.yueshan, est * e.longyin);
            let d = (b - a).normalize();
            for k in 0..=10 {
                let p = tru * t.at(f64::from(k) / 10.0);
                let off = p - a;
                sum += (off - d * off.dot(&d)).norm_squared();
                n += 1.0;
            }
        }
        let hui = self.hui.iter().zip(&truth.hui).map(|(e, t)| (est * e - tru * t).norm()).fold(0.0, f64::max);
        GeometryAccuracy {
            string_rms_mm: (sum / n).sqrt() * 1e3,
            hui_max_mm: hui * 1e3,
            pose_deg: est.rotation.angle_to(&tru.rotation).to_degrees(),
        }
    }

    /// The local frame R_s of string `s` (paper eq. 3).
    pub fn frame(&self, s: StringId) -> StringFrame {
        let line = self.string(s);
        let t = (line.longyin - line.yueshan).normalize();
        let n = (self.board_normal - t * self.board_normal.dot(&t)).normalize();
        StringFrame { t, r: n.cross(&t), n }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::Rig;

    fn nominal() -> GuqinGeometry {
        let rig = Rig::default_rig().unwrap();
        GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose)
    }

    #[test]
    fn string_frames_are_right_handed_rotations() {
        let g = nominal();
        for s in StringId::all() {
            let m = g.frame(s).matrix();
            assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
            assert!((m.determinant() - 1.0).abs() < 1e-12);
            let f = g.frame(s);
            assert!(f.t.x > 0.99, "t runs towards the longyin");
            assert!(f.n.z > 0.99, "n is the outward normal");
        }
    }

    #[test]
    fn r_points_towards_the_player_and_string_seven_is_nearest() {
        let g = nominal();
        for s in StringId::all() {
            assert!(g.frame(s).r.y > 0.99);
        }
        let y = |n: u8| g.string(StringId::new(n).unwrap()).at(0.5).y;
        assert!((1..7).all(|n| y(n) < y(n + 1)));
        let gap = y(5) - y(4);
        assert!(gap > 0.005 && gap < 0.020, "strings less than 20 mm apart: {gap}");
    }

    #[test]
    fn hui_lie_beyond_string_seven_at_their_fractions() {
        let g = nominal();
        let len = g.string(StringId::new(4).unwrap()).length();
        assert!((g.hui[6].x - 0.5 * len).abs() < 1e-3);
        let s7 = g.string(StringId::new(7).unwrap());
        for h in &g.hui {
            assert!(h.y > s7.at(h.x / len).y);
        }
    }

    #[test]
    fn frame_offset_moves_along_the_axes() {
        let g = nominal();
        let s = StringId::new(3).unwrap();
        let f = g.frame(s);
        let p = g.string(s).at(0.1);
        let q = f.offset(p, [0.0, 0.0, 0.01]);
        assert!(((q - p) - f.n * 0.01).norm() < 1e-15);
    }

    #[test]
    fn pose_round_trips_through_isometry() {
        let p = Pose { xyz: [0.1, -0.2, 0.3], rpy: [0.1, -0.4, 2.0] };
        let back = Pose::from_iso(&p.iso());
        for i in 0..3 {
            assert!((p.xyz[i] - back.xyz[i]).abs() < 1e-12);
            assert!((p.rpy[i] - back.rpy[i]).abs() < 1e-12);
        }
    }
}
