//! The soundboard in depth: the rig's model of the board's arched top fitted to the depth
//! pixels near where the rig places it, its height and tilt (three of the pose's six numbers)
//! by robust least squares; pixels far from the model (the table, an arm, the strings, holes)
//! take no part.

use guqin_core::rig::CameraConfig;
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use thiserror::Error;

use crate::model::View;
use crate::raster::Raster;

/// The rig may place the instrument up to this far (m) and this much turned (rad) from where
/// it truly is; depth pixels farther than `NEAR_M` from the board's model at that pose do not
/// count as board.
pub const PLACEMENT_M: f64 = 0.04;
pub const PLACEMENT_RAD: f64 = 0.09;
const NEAR_M: f64 = 0.03;
/// Pixels farther than this many robust standard deviations from the surface are dropped.
const OUTLIER_SIGMAS: f64 = 3.0;
const ITERATIONS: usize = 6;
/// The surface is fitted through every this many pixels in each direction.
const STRIDE: usize = 2;
/// Less than this share of the board's expected pixels at its depth is no board.
const MIN_BOARD_SHARE: f64 = 0.15;

#[derive(Debug, Error, PartialEq)]
pub enum BoardError {
    #[error("depth image is {got} pixels, the camera says {want}")]
    Size { got: usize, want: usize },
    #[error("no board in view: {0}")]
    NotFound(String),
}

/// The board's top as fitted: the guqin frame's height and tilt in the camera frame (its
/// in-plane position and turn as they came in), and how well the depth fits.
#[derive(Debug, Clone, PartialEq)]
pub struct Board {
    pub cam_from_guqin: Isometry3<f64>,
    /// Depth pixels on the surface after outlier rejection, their RMS distance from it (m), and
    /// the share of the board's expected pixels that they are.
    pub inliers: usize,
    pub rms_m: f64,
    pub share: f64,
}

/// Camera-frame point of pixel (u, v) at depth `z` metres.
pub(crate) fn back_project(cam: &CameraConfig, u: usize, v: usize, z: f64) -> Point3<f64> {
    Point3::new((u as f64 + 0.5 - cam.cx) / cam.fx * z, (v as f64 + 0.5 - cam.cy) / cam.fy * z, z)
}

/// Fits the board's top to a depth image (millimetres, row-major, 0 = no reading), starting from
/// `pose` (the rig's placement, or a better estimate).
pub fn fit(view: &View, depth_mm: &Raster<u16>, pose: &Isometry3<f64>) -> Result<Board, BoardError> {
    let cam = view.cam;
    let (w, h) = (cam.width as usize, cam.height as usize);
    if depth_mm.data.len() != w * h {
        return Err(BoardError::Size { got: depth_mm.data.len(), want: w * h });
    }
    let model = view.model;
    // The depth pixels near the model where `pose` puts it (camera frame).
    let g = pose.inverse();
    let mut expected = 0usize;
    let mut pts: Vec<Point3<f64>> = Vec::new();
    for v in (0..h).step_by(STRIDE) {
        for u in (0..w).step_by(STRIDE) {
            let q = view.meet(pose, u as f64 + 0.5, v as f64 + 0.5, |x, y| view.top(x, y));
            if !model.on_board(q.x, q.y) {
                continue;
            }
            expected += 1;
            let d = depth_mm.at(u, v);
            if d == 0 {
                continue;
            }
            let p = back_project(cam, u, v, f64::from(d) / 1000.0);
            let q = g * p;
            if (q.z - view.top(q.x, q.y)).abs() < NEAR_M {
                pts.push(p);
            }
        }
    }
    let share = pts.len() as f64 / expected.max(1) as f64;
    if expected == 0 || share < MIN_BOARD_SHARE {
        return Err(BoardError::NotFound(format!(
            "only {:.0} % of the board's area reads in depth where the rig places it",
            share * 100.0
        )));
    }
    // Gauss-Newton on the frame's height c, roll a and pitch b: turned by small angles (a, b)
    // and raised by c, a point's height in the frame becomes z - c - a y + b x.
    let mut cam_from_guqin = *pose;
    let (mut sigma, mut kept) = (NEAR_M, pts.len());
    for _ in 0..ITERATIONS {
        let g = cam_from_guqin.inverse();
        let local: Vec<(Point3<f64>, f64)> = pts
            .iter()
            .map(|p| {
                let q = g * p;
                (q, q.z - view.top(q.x, q.y))
            })
            .collect();
        let mut dev: Vec<f64> = local.iter().map(|(_, r)| r.abs()).collect();
        let mid = dev.len() / 2;
        sigma = (1.4826 * *dev.select_nth_unstable_by(mid, f64::total_cmp).1).max(1e-4);
        let (mut m, mut rhs, mut n) = (Matrix3::zeros(), Vector3::zeros(), 0usize);
        for (q, r) in local.iter().filter(|(_, r)| r.abs() <= OUTLIER_SIGMAS * sigma) {
            let j = Vector3::new(-q.y, q.x, -1.0);
            m += j * j.transpose();
            rhs -= j * *r;
            n += 1;
        }
        let Some(step) = m.try_inverse().map(|inv| inv * rhs) else { break };
        cam_from_guqin = cam_from_guqin
            * Translation3::new(0.0, 0.0, step.z)
            * UnitQuaternion::from_euler_angles(step.x, step.y, 0.0);
        kept = n;
        if step.norm() < 1e-7 {
            break;
        }
    }
    Ok(Board { cam_from_guqin, inliers: kept, rms_m: sigma, share })
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::clock::Stamp;
    use guqin_core::rig::Rig;
    use sim::world::{World, WorldConfig};

    /// The twin's depth image of a perturbed instrument through the camera of `realism`, and
    /// the true guqin frame in the camera's.
    fn twin(seed: u64, realism: sim::realism::Realism) -> (Rig, Raster<u16>, Isometry3<f64>) {
        let rig = Rig::default_rig().unwrap();
        let world = World::new(&rig, &WorldConfig { seed, ..WorldConfig::default() }).unwrap();
        let g = world.geometry().clone();
        let mut imaging = sim::camera::Imaging::new(seed, realism);
        let frame = sim::camera::render(&rig.camera, &rig.guqin.model, &g, &mut imaging, Stamp(0)).unwrap();
        let truth = rig.camera.pose.iso().inverse() * g.world_from_guqin.iso();
        (rig, crate::decode_depth(&frame.depth_png).unwrap(), truth)
    }

    /// From the true place in the board's plane, but 5 mm high and tilted by a degree each way.
    #[test]
    fn the_board_top_of_perturbed_twin_instruments() {
        for realism in [sim::realism::Realism::Ideal, sim::realism::Realism::Lab] {
            let (mut worst_deg, mut worst_mm) = (0.0f64, 0.0f64);
            for seed in 1..=5 {
                let (rig, depth, truth) = twin(seed, realism);
                let view = View::new(&rig.camera, &rig.guqin.model);
                let start =
                    truth * Translation3::new(0.0, 0.0, 0.005) * UnitQuaternion::from_euler_angles(0.017, -0.017, 0.0);
                let b = fit(&view, &depth, &start).unwrap();
                // The fitted frame's normal and its height over the true frame's origin.
                let (n_fit, n_true) = (b.cam_from_guqin.rotation * Vector3::z(), truth.rotation * Vector3::z());
                let deg = n_fit.angle(&n_true).to_degrees();
                let origin = b.cam_from_guqin.inverse() * (truth * Point3::origin());
                let mm = (origin.z - view.top(origin.x, origin.y)).abs() * 1e3;
                (worst_deg, worst_mm) = (worst_deg.max(deg), worst_mm.max(mm));
                assert!(b.share > 0.5, "seed {seed}: {} of the board", b.share);
            }
            eprintln!(
                "{}: board top over 5 seeds: normal within {worst_deg:.4} deg, height within {worst_mm:.3} mm",
                realism.name()
            );
            assert!(worst_deg < 0.05 && worst_mm < 0.5, "{worst_deg} deg, {worst_mm} mm");
        }
    }

    #[test]
    fn no_board_and_wrong_sizes_are_errors() {
        let (rig, depth, _) = twin(1, sim::realism::Realism::Ideal);
        let view = View::new(&rig.camera, &rig.guqin.model);
        let placed = rig.camera.pose.iso().inverse() * rig.guqin.pose.iso();
        let flat = Raster { data: vec![1000u16; depth.data.len()], ..depth.clone() };
        assert!(matches!(fit(&view, &flat, &placed), Err(BoardError::NotFound(_))));
        let short = Raster { data: depth.data[..100].to_vec(), ..depth };
        assert_eq!(fit(&view, &short, &placed), Err(BoardError::Size { got: 100, want: 1280 * 720 }));
    }
}
