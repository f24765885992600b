//! The soundboard: from depth, the nearer of the two depth populations (board against table,
//! split by Otsu's threshold) and a least-squares plane through it with the strings, hui and
//! edge pixels rejected as outliers (the plane's normal is the board normal); from color, the
//! board's outline in the image, where the plane's pixels have the wood's saturated color.

use guqin_core::rig::CameraConfig;
use nalgebra::{Matrix3, Point3, Unit, Vector3};
use opencv::core::{Mat, Point, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use thiserror::Error;

use crate::raster::Raster;

/// Pixels farther than this many standard deviations from the plane are dropped and the plane
/// fitted again.
const OUTLIER_SIGMAS: f64 = 2.5;
const REFITS: usize = 3;
/// Below this share of the image the nearer population is not a board.
const MIN_BOARD_SHARE: f64 = 0.02;
/// A board stands at least this far in front of what is behind it, mm; two populations closer
/// than that are one surface's noise.
const MIN_RELIEF_MM: f64 = 20.0;

/// The board region is eroded by this many pixels, so that its edge against the table does not
/// read as a ridge.
const EDGE_MARGIN_PX: i32 = 6;

#[derive(Debug, Error, PartialEq)]
pub enum BoardError {
    #[error("depth image is {got} pixels, the camera says {want}")]
    Size { got: usize, want: usize },
    #[error("no board in view: {0}")]
    NotFound(String),
}

/// The board plane in the camera frame: `normal . X = offset_m`, normal towards the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Board {
    pub normal: Unit<Vector3<f64>>,
    pub offset_m: f64,
    /// Pixels on the plane after outlier rejection, and their RMS distance to it.
    pub inliers: usize,
    pub rms_m: f64,
    /// Whether each pixel is on the board plane (row-major).
    pub mask: Vec<bool>,
}

impl Board {
    /// Where the camera ray through image point (u, v) meets the plane `height_m` above the
    /// board, camera frame, metres (continuous image coordinates: pixel (i, j) covers
    /// [i, i + 1) x [j, j + 1)).
    pub fn intersect(&self, cam: &CameraConfig, u: f64, v: f64, height_m: f64) -> Point3<f64> {
        let ray = Vector3::new((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0);
        Point3::from(ray * ((self.offset_m + height_m) / self.normal.dot(&ray)))
    }
    /// Height of a camera-frame point above the board, metres.
    pub fn height(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) - self.offset_m
    }
}

/// The board's outline in the image.
#[derive(Debug, Clone)]
pub struct Region {
    /// Corners of the smallest rectangle around it, continuous image coordinates.
    pub corners: [(f64, f64); 4],
    /// Its long side, pixels.
    pub length_px: f64,
    /// Its interior, `EDGE_MARGIN_PX` in from the outline.
    pub interior: Raster<bool>,
}

/// The board in the color image (BGR): pixels on the depth plane that have the wood's color
/// (more saturated than table, strings and hui; Otsu's split of the saturation), closed over
/// the strings and hui, the largest connected part.
pub fn region(color: &Mat, board: &Board) -> Result<Region, crate::VisionError> {
    let mut hsv = Mat::default();
    imgproc::cvt_color(color, &mut hsv, imgproc::COLOR_BGR2HSV, 0)?;
    let mut saturation = Mat::default();
    opencv::core::extract_channel(&hsv, &mut saturation, 1)?;
    let mut wood = Mat::default();
    imgproc::threshold(&saturation, &mut wood, 0.0, 255.0, imgproc::THRESH_BINARY | imgproc::THRESH_OTSU)?;
    let (w, h) = (color.cols() as usize, color.rows() as usize);
    let plane = Raster { width: w, height: h, data: board.mask.clone() }.to_mat()?;
    let mut both = Mat::default();
    opencv::core::bitwise_and(&wood, &plane, &mut both, &opencv::core::no_array())?;
    let kernel = |d: i32| imgproc::get_structuring_element(imgproc::MORPH_ELLIPSE, Size::new(d, d), Point::new(-1, -1));
    let mut closed = Mat::default();
    imgproc::morphology_ex(&both, &mut closed, imgproc::MORPH_CLOSE, &kernel(9)?, Point::new(-1, -1), 1, opencv::core::BORDER_CONSTANT, imgproc::morphology_default_border_value()?)?;
    let mut contours = Vector::<Vector<Point>>::new();
    imgproc::find_contours(&closed, &mut contours, imgproc::RETR_EXTERNAL, imgproc::CHAIN_APPROX_SIMPLE, Point::new(0, 0))?;
    let mut best: Option<(f64, Vector<Point>)> = None;
    for c in contours {
        let area = imgproc::contour_area(&c, false)?;
        if best.as_ref().is_none_or(|(a, _)| area > *a) {
            best = Some((area, c));
        }
    }
    let share = best.as_ref().map_or(0.0, |(a, _)| a / (w * h) as f64);
    let Some((_, outline)) = best.filter(|_| share >= MIN_BOARD_SHARE) else {
        return Err(BoardError::NotFound(format!("no wood-colored region on the board plane ({:.1} % of the image)", share * 100.0)).into());
    };
    let rect = imgproc::min_area_rect(&outline)?;
    let mut pts = [opencv::core::Point2f::default(); 4];
    rect.points(&mut pts)?;
    let mut filled = Mat::zeros(h as i32, w as i32, opencv::core::CV_8UC1)?.to_mat()?;
    imgproc::fill_poly(&mut filled, &Vector::<Vector<Point>>::from_iter([outline]), opencv::core::Scalar::all(255.0), imgproc::LINE_8, 0, Point::new(0, 0))?;
    let mut interior = Mat::default();
    imgproc::erode(&filled, &mut interior, &kernel(2 * EDGE_MARGIN_PX + 1)?, Point::new(-1, -1), 1, opencv::core::BORDER_CONSTANT, imgproc::morphology_default_border_value()?)?;
    Ok(Region {
        corners: pts.map(|p| (f64::from(p.x) + 0.5, f64::from(p.y) + 0.5)),
        length_px: f64::from(rect.size.width.max(rect.size.height)),
        interior: Raster::<bool>::from_mat(&interior)?,
    })
}

/// Camera-frame point of pixel (u, v) at depth `z` metres.
pub(crate) fn back_project(cam: &CameraConfig, u: usize, v: usize, z: f64) -> Point3<f64> {
    Point3::new((u as f64 + 0.5 - cam.cx) / cam.fx * z, (v as f64 + 0.5 - cam.cy) / cam.fy * z, z)
}

/// Otsu's threshold over the valid depths (millimetres): the split that best separates two
/// populations.
fn otsu(depth: &[u16]) -> Option<u16> {
    let valid: Vec<u16> = depth.iter().copied().filter(|d| *d > 0).collect();
    let (lo, hi) = (*valid.iter().min()?, *valid.iter().max()?);
    if hi <= lo {
        return None;
    }
    let bins = usize::from(hi - lo) + 1;
    let mut hist = vec![0f64; bins];
    for d in &valid {
        hist[usize::from(d - lo)] += 1.0;
    }
    let total = valid.len() as f64;
    let sum_all: f64 = hist.iter().enumerate().map(|(i, c)| i as f64 * c).sum();
    let (mut w0, mut sum0, mut best, mut split) = (0.0, 0.0, f64::NEG_INFINITY, 0);
    for (i, c) in hist.iter().enumerate() {
        w0 += c;
        sum0 += i as f64 * c;
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let between = w0 * w1 * (sum0 / w0 - (sum_all - sum0) / w1).powi(2);
        if between > best {
            best = between;
            split = i;
        }
    }
    Some(lo + split as u16)
}

/// Least-squares plane through points: (unit normal towards the camera, offset).
fn plane(points: &[Point3<f64>]) -> Option<(Unit<Vector3<f64>>, f64)> {
    let n = points.len() as f64;
    let centre = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let cov = points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p.coords - centre;
        a + d * d.transpose()
    });
    let eig = cov.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    let mut normal = eig.eigenvectors.column(k).into_owned();
    // Towards the camera, which looks along +z.
    if normal.dot(&centre) > 0.0 {
        normal = -normal;
    }
    let normal = Unit::try_new(normal, 1e-12)?;
    Some((normal, normal.dot(&centre)))
}

/// Finds the board in a depth image (millimetres, row-major, 0 = no reading).
pub fn fit(cam: &CameraConfig, depth_mm: &[u16]) -> Result<Board, BoardError> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    if depth_mm.len() != w * h {
        return Err(BoardError::Size { got: depth_mm.len(), want: w * h });
    }
    let split = otsu(depth_mm).ok_or_else(|| BoardError::NotFound("the depth image is flat or empty".into()))?;
    let mut mask: Vec<bool> = depth_mm.iter().map(|d| *d > 0 && *d <= split).collect();
    let share = mask.iter().filter(|m| **m).count() as f64 / mask.len() as f64;
    if share < MIN_BOARD_SHARE {
        return Err(BoardError::NotFound(format!("only {:.1} % of the image is nearer than the background", share * 100.0)));
    }
    let mean = |near: bool| {
        let (sum, n) = depth_mm.iter().zip(&mask).filter(|(d, m)| **d > 0 && **m == near).fold((0.0, 0usize), |(s, n), (d, _)| (s + f64::from(*d), n + 1));
        sum / n.max(1) as f64
    };
    let relief = mean(false) - mean(true);
    if relief < MIN_RELIEF_MM {
        return Err(BoardError::NotFound(format!("nothing stands out of the background (the nearer pixels are only {relief:.1} mm nearer)")));
    }
    let point = |i: usize| back_project(cam, i % w, i / w, f64::from(depth_mm[i]) / 1000.0);
    let mut fitted = None;
    for _ in 0..=REFITS {
        let pts: Vec<Point3<f64>> = (0..mask.len()).filter(|i| mask[*i]).map(point).collect();
        let Some((normal, offset)) = plane(&pts) else { break };
        let rms = (pts.iter().map(|p| (normal.dot(&p.coords) - offset).powi(2)).sum::<f64>() / pts.len() as f64).sqrt();
        fitted = Some((normal, offset, pts.len(), rms));
        for (i, m) in mask.iter_mut().enumerate() {
            if *m && (normal.dot(&point(i).coords) - offset).abs() > OUTLIER_SIGMAS * rms {
                *m = false;
            }
        }
    }
    let (normal, offset_m, inliers, rms_m) = fitted.ok_or_else(|| BoardError::NotFound("no plane through the nearer pixels".into()))?;
    Ok(Board { normal, offset_m, inliers, rms_m, mask })
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::rig::Rig;
    use sim::world::{World, WorldConfig};

    /// The twin's depth image of a perturbed instrument, and the true board plane in the
    /// camera frame.
    fn twin(seed: u64) -> (CameraConfig, Vec<u16>, Unit<Vector3<f64>>, f64) {
        let rig = Rig::default_rig().unwrap();
        let world = World::new(&rig, &WorldConfig { seed, ..WorldConfig::default() }).unwrap();
        let g = world.geometry().clone();
        let frame = sim::camera::render(&rig.camera, &rig.guqin.model, &g, &mut sim::camera::Imaging::new(seed), 0).unwrap();
        let cam_from_guqin = rig.camera.pose.iso().inverse() * g.world_from_guqin.iso();
        let normal = Unit::new_normalize(cam_from_guqin.rotation * Vector3::z());
        let offset = normal.dot(&cam_from_guqin.translation.vector);
        (rig.camera, crate::decode_depth(&frame.depth_png).unwrap(), normal, offset)
    }

    #[test]
    fn the_board_plane_of_perturbed_twin_instruments() {
        let (mut worst_deg, mut worst_mm) = (0.0f64, 0.0f64);
        for seed in 1..=5 {
            let (cam, depth, normal, offset) = twin(seed);
            let b = fit(&cam, &depth).unwrap();
            let deg = b.normal.angle(&normal).to_degrees();
            let mm = (b.offset_m - offset).abs() * 1e3;
            (worst_deg, worst_mm) = (worst_deg.max(deg), worst_mm.max(mm));
            assert!(b.inliers > 100_000, "seed {seed}: {} inliers", b.inliers);
        }
        eprintln!("board plane over 5 seeds: normal within {worst_deg:.4} deg, offset within {worst_mm:.3} mm");
        assert!(worst_deg < 0.05 && worst_mm < 0.5, "{worst_deg} deg, {worst_mm} mm");
    }

    #[test]
    fn no_board_and_wrong_sizes_are_errors() {
        let (cam, depth, _, _) = twin(1);
        let flat = vec![1000u16; depth.len()];
        assert!(matches!(fit(&cam, &flat), Err(BoardError::NotFound(_))));
        assert_eq!(fit(&cam, &depth[..100]), Err(BoardError::Size { got: 100, want: depth.len() }));
    }
}
