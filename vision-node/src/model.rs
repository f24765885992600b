//! The instrument's model seen by the camera: where the rig's strings and hui fall in the image
//! for a pose of the guqin frame, and the image evidence (ridges, bright spots, what may be
//! trusted) that the pose is fitted to.

use guqin_core::geometry::{GuqinGeometry, GuqinModel, Pose};
use guqin_core::instrument::{HUI_COUNT, STRING_COUNT};
use guqin_core::rig::CameraConfig;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::raster::Raster;

/// The camera and the instrument's nominal shape, in the guqin frame.
pub struct View<'a> {
    pub cam: &'a CameraConfig,
    pub model: &'a GuqinModel,
    /// The rig's strings and hui in the guqin frame.
    pub nominal: GuqinGeometry,
}

impl<'a> View<'a> {
    pub fn new(cam: &'a CameraConfig, model: &'a GuqinModel) -> Self {
        View { cam, model, nominal: GuqinGeometry::nominal(model, Pose { xyz: [0.0; 3], rpy: [0.0; 3] }) }
    }

    /// Image point (continuous coordinates) of a camera-frame point in front of the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        (p.z > 1e-3).then(|| (p.x / p.z * self.cam.fx + self.cam.cx, p.y / p.z * self.cam.fy + self.cam.cy))
    }

    /// The camera ray through image point (u, v), with unit z (its parameter is the depth).
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cam.cx) / self.cam.fx, (v - self.cam.cy) / self.cam.fy, 1.0)
    }

    /// Where the ray through (u, v) meets the surface `z = height(x, y)` of the guqin frame
    /// `cam_from_guqin`, in that frame (fixed-point iteration from z = 0: the surfaces here are
    /// nearly flat against the camera's steep rays).
    pub fn meet(
        &self,
        cam_from_guqin: &Isometry3<f64>,
        u: f64,
        v: f64,
        height: impl Fn(f64, f64) -> f64,
    ) -> Point3<f64> {
        let g = cam_from_guqin.inverse();
        let (o, r) = (g * Point3::origin(), g * self.ray(u, v));
        let mut s = -o.z / r.z;
        for _ in 0..4 {
            let p = o + r * s;
            s = (height(p.x, p.y) - o.z) / r.z;
        }
        o + r * s
    }

    /// Board-top height of the model at (x, y).
    pub fn top(&self, x: f64, y: f64) -> f64 {
        self.model.board_top(x, y)
    }

    /// String `i` (0-based; -1 and 7 are the places one spacing beyond the outer strings) of
    /// the model at fraction `t` of the sounding length, guqin frame.
    pub fn string_at(&self, i: i32, t: f64) -> Point3<f64> {
        let m = self.model;
        let k = f64::from(i) - 3.0;
        let spacing = m.spacing_yueshan + t * (m.spacing_longyin - m.spacing_yueshan);
        let height = m.height_yueshan + t * (m.height_longyin - m.height_yueshan);
        Point3::new(t * m.sounding_length, k * spacing, height)
    }

    /// The model's hui `k` (0-based), guqin frame.
    pub fn hui(&self, k: usize) -> Point3<f64> {
        self.nominal.hui[k]
    }

    /// The model's board outline (head corners, then tail corners) on its top, guqin frame.
    pub fn outline(&self) -> [Point3<f64>; 4] {
        let m = self.model;
        let [x0, x1] = m.board_x;
        let (h0, h1) = (m.board_width_at(x0) / 2.0, m.board_width_at(x1) / 2.0);
        [(x0, -h0), (x0, h0), (x1, h1), (x1, -h1)].map(|(x, y)| Point3::new(x, y, m.board_top(x, y)))
    }
}

pub const STRINGS: i32 = STRING_COUNT as i32;
pub const HUI: usize = HUI_COUNT;

/// `pose` moved within the guqin's own plane: by `dx`, `dy` and a turn `yaw` about the middle
/// of the sounding length (where a turn moves the strings least).
pub fn in_plane(pose: &Isometry3<f64>, model: &GuqinModel, dx: f64, dy: f64, yaw: f64) -> Isometry3<f64> {
    let c = Vector3::new(model.sounding_length / 2.0, 0.0, 0.0);
    let turn =
        Translation3::from(c) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * Translation3::from(-c);
    pose * Translation3::new(dx, dy, 0.0) * turn
}

/// What the image says, pixel by pixel, full frame.
pub struct Evidence {
    /// Thin bright lines (the gray image's white top-hat, a few pixels wide).
    pub ridge: Raster<f32>,
    /// Small bright discs (the gray image's white top-hat, hui-sized).
    pub spot: Raster<f32>,
    /// Pixels that may be trusted: not covered by something nearer than the strings (an arm),
    /// not saturated (a highlight).
    pub usable: Raster<bool>,
}

impl Evidence {
    /// Bilinear value of `r` at continuous image point (u, v), where the four pixels around it
    /// are usable.
    pub fn sample(&self, r: &Raster<f32>, u: f64, v: f64) -> Option<f32> {
        let (x, y) = (u - 0.5, v - 0.5);
        let (x0, y0) = (x.floor() as i64, y.floor() as i64);
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let px = |dx: i64, dy: i64| match (r.get(x0 + dx, y0 + dy), self.usable.get(x0 + dx, y0 + dy)) {
            (Some(value), Some(true)) => Some(value),
            _ => None,
        };
        let (a, b, c, d) = (px(0, 0)?, px(1, 0)?, px(0, 1)?, px(1, 1)?);
        Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
    }

    /// How much a thin line at (u, v) stands out of its sides `side` pixels away along the
    /// unit image direction `across`.
    pub fn line_contrast(&self, u: f64, v: f64, across: (f64, f64), side: f64) -> Option<f32> {
        let centre = self.sample(&self.ridge, u, v)?;
        let a = self.sample(&self.ridge, u + across.0 * side, v + across.1 * side)?;
        let b = self.sample(&self.ridge, u - across.0 * side, v - across.1 * side)?;
        Some(centre - 0.5 * (a + b))
    }
}

/// The median of `v` (reordered), if any.
pub fn median(v: &mut [f32]) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f32::total_cmp).1)
}
