//! The soundboard: from depth, the nearer of the two depth populations (board against table,
//! split by Otsu's threshold) and a least-squares plane through it with the strings, hui and
//! edge pixels rejected as outliers (the plane's normal is the board normal); from color, the
//! board's outline in the image, where the plane's pixels have the wood's saturated color.

use guqin_core::rig::CameraConfig;
use nalgebra::{Matrix3, Point3, Unit, Vector3};
use opencv::core::{Mat, Point, Rect, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use thiserror::Error;

use crate::raster::Raster;

/// Pixels farther than this many standard deviations from the plane are dropped and the plane
/// fitted again.
const OUTLIER_SIGMAS: f64 = 2.5;
const REFITS: usize = 3;
/// The plane is fitted through every this many pixels in each direction.
const PLANE_STRIDE: usize = 2;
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
    /// Sampled pixels on the plane after outlier rejection, and their RMS distance to it.
    pub inliers: usize,
    pub rms_m: f64,
    /// Whether each pixel is on the board plane, and the rectangle around those pixels (with a
    /// margin), where the rest of the work is done.
    pub mask: Raster<bool>,
    pub bbox: Rect,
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
    /// Its long side, pixels, and whether that is closer to the image's u axis than to v.
    pub length_px: f64,
    pub along_u: bool,
    /// Its interior, `EDGE_MARGIN_PX` in from the outline.
    pub interior: Raster<bool>,
}

/// The board in the color image (RGB): pixels on the depth plane (`plane`, of the image's
/// size) that have the wood's color (more saturated than table, strings and hui; Otsu's split
/// of the saturation), closed over the strings and hui, the largest connected part.
pub fn region(color: &Mat, plane: &Raster<bool>) -> Result<Region, crate::VisionError> {
    let (w, h) = (color.cols() as usize, color.rows() as usize);
    let mut hsv = Mat::default();
    imgproc::cvt_color(color, &mut hsv, imgproc::COLOR_RGB2HSV, 0)?;
    let mut saturation = Mat::default();
    opencv::core::extract_channel(&hsv, &mut saturation, 1)?;
    let mut wood = Mat::default();
    imgproc::threshold(&saturation, &mut wood, 0.0, 255.0, imgproc::THRESH_BINARY | imgproc::THRESH_OTSU)?;
    let mut both = Mat::default();
    opencv::core::bitwise_and(&wood, &plane.to_mat()?, &mut both, &opencv::core::no_array())?;
    // Square kernels: OpenCV runs them as a row and a column pass.
    let kernel = |d: i32| imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(d, d), Point::new(-1, -1));
    let mut closed = Mat::default();
    imgproc::morphology_ex(
        &both,
        &mut closed,
        imgproc::MORPH_CLOSE,
        &kernel(9)?,
        Point::new(-1, -1),
        1,
        opencv::core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    let mut contours = Vector::<Vector<Point>>::new();
    imgproc::find_contours(
        &closed,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_SIMPLE,
        Point::new(0, 0),
    )?;
    let mut best: Option<(f64, Vector<Point>)> = None;
    for c in contours {
        let area = imgproc::contour_area(&c, false)?;
        if best.as_ref().is_none_or(|(a, _)| area > *a) {
            best = Some((area, c));
        }
    }
    let share = best.as_ref().map_or(0.0, |(a, _)| a / (w * h) as f64);
    let Some((_, outline)) = best.filter(|_| share >= MIN_BOARD_SHARE) else {
        return Err(BoardError::NotFound(format!(
            "no wood-colored region on the board plane ({:.1} % of the image)",
            share * 100.0
        ))
        .into());
    };
    let rect = imgproc::min_area_rect(&outline)?;
    let mut pts = [opencv::core::Point2f::default(); 4];
    rect.points(&mut pts)?;
    let mut filled = Mat::zeros(h as i32, w as i32, opencv::core::CV_8UC1)?.to_mat()?;
    imgproc::fill_poly(
        &mut filled,
        &Vector::<Vector<Point>>::from_iter([outline]),
        opencv::core::Scalar::all(255.0),
        imgproc::LINE_8,
        0,
        Point::new(0, 0),
    )?;
    let mut interior = Mat::default();
    imgproc::erode(
        &filled,
        &mut interior,
        &kernel(2 * EDGE_MARGIN_PX + 1)?,
        Point::new(-1, -1),
        1,
        opencv::core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    Ok(Region {
        corners: pts.map(|p| (f64::from(p.x) + 0.5, f64::from(p.y) + 0.5)),
        length_px: f64::from(rect.size.width.max(rect.size.height)),
        along_u: {
            let side = |a: usize, b: usize| (f64::from(pts[b].x - pts[a].x), f64::from(pts[b].y - pts[a].y));
            let (e1, e2) = (side(0, 1), side(1, 2));
            let long = if e1.0.hypot(e1.1) >= e2.0.hypot(e2.1) { e1 } else { e2 };
            long.0.abs() >= long.1.abs()
        },
        interior: Raster::<bool>::from_mat(&interior)?,
    })
}

/// The smallest rectangle around the true pixels, grown by `margin` and clipped to the image.
fn bounding_box(mask: &Raster<bool>, margin: i32) -> Option<Rect> {
    let (mut lo, mut hi) = ((usize::MAX, usize::MAX), (0, 0));
    for (i, _) in mask.data.iter().enumerate().filter(|(_, m)| **m) {
        let (u, v) = (i % mask.width, i / mask.width);
        lo = (lo.0.min(u), lo.1.min(v));
        hi = (hi.0.max(u), hi.1.max(v));
    }
    if lo.0 > hi.0 {
        return None;
    }
    let (x0, y0) = ((lo.0 as i32 - margin).max(0), (lo.1 as i32 - margin).max(0));
    let (x1, y1) =
        ((hi.0 as i32 + margin).min(mask.width as i32 - 1), (hi.1 as i32 + margin).min(mask.height as i32 - 1));
    Some(Rect::new(x0, y0, x1 - x0 + 1, y1 - y0 + 1))
}

/// Camera-frame point of pixel (u, v) at depth `z` metres.
pub(crate) fn back_project(cam: &CameraConfig, u: usize, v: usize, z: f64) -> Point3<f64> {
    Point3::new((u as f64 + 0.5 - cam.cx) / cam.fx * z, (v as f64 + 0.5 - cam.cy) / cam.fy * z, z)
}

/// The two populations of the valid depths (millimetres) by Otsu's threshold, the split that
/// best separates them.
struct Split {
    at: u16,
    /// Share of the valid pixels at or nearer than the split, and each side's mean depth.
    near_share: f64,
    near_mm: f64,
    far_mm: f64,
}

fn otsu(depth: &[u16]) -> Option<Split> {
    let mut hist = vec![0f64; usize::from(u16::MAX) + 1];
    for d in depth.iter().filter(|d| **d > 0) {
        hist[usize::from(*d)] += 1.0;
    }
    let total: f64 = hist.iter().sum();
    let sum_all: f64 = hist.iter().enumerate().map(|(i, c)| i as f64 * c).sum();
    let (mut w0, mut sum0, mut best) = (0.0, 0.0, None::<(f64, Split)>);
    for (i, c) in hist.iter().enumerate() {
        w0 += c;
        sum0 += i as f64 * c;
        let w1 = total - w0;
        if *c == 0.0 || w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (near, far) = (sum0 / w0, (sum_all - sum0) / w1);
        let between = w0 * w1 * (near - far).powi(2);
        if best.as_ref().is_none_or(|(b, _)| between > *b) {
            best = Some((between, Split { at: i as u16, near_share: w0 / total, near_mm: near, far_mm: far }));
        }
    }
    best.map(|(_, s)| s)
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
    if split.near_share < MIN_BOARD_SHARE {
        return Err(BoardError::NotFound(format!(
            "only {:.1} % of the image is nearer than the background",
            split.near_share * 100.0
        )));
    }
    let relief = split.far_mm - split.near_mm;
    if relief < MIN_RELIEF_MM {
        return Err(BoardError::NotFound(format!(
            "nothing stands out of the background (the nearer pixels are only {relief:.1} mm nearer)"
        )));
    }
    let mut mask: Vec<bool> = depth_mm.iter().map(|d| *d > 0 && *d <= split.at).collect();
    let point = |i: usize| back_project(cam, i % w, i / w, f64::from(depth_mm[i]) / 1000.0);
    // The plane from every PLANE_STRIDE-th pixel each way (plenty for its six numbers), then
    // the mask of every pixel on it.
    let mut sample: Vec<usize> = (0..h)
        .step_by(PLANE_STRIDE)
        .flat_map(|v| (0..w).step_by(PLANE_STRIDE).map(move |u| v * w + u))
        .filter(|i| mask[*i])
        .collect();
    let mut fitted = None;
    for _ in 0..=REFITS {
        let pts: Vec<Point3<f64>> = sample.iter().map(|i| point(*i)).collect();
        let Some((normal, offset)) = plane(&pts) else { break };
        let rms = (pts.iter().map(|p| (normal.dot(&p.coords) - offset).powi(2)).sum::<f64>() / pts.len() as f64).sqrt();
        fitted = Some((normal, offset, pts.len(), rms));
        sample.retain(|i| (normal.dot(&point(*i).coords) - offset).abs() <= OUTLIER_SIGMAS * rms);
    }
    let (normal, offset_m, inliers, rms_m) =
        fitted.ok_or_else(|| BoardError::NotFound("no plane through the nearer pixels".into()))?;
    for (i, m) in mask.iter_mut().enumerate() {
        *m = *m && (normal.dot(&point(i).coords) - offset_m).abs() <= OUTLIER_SIGMAS * rms_m;
    }
    let mask = Raster { width: w, height: h, data: mask };
    let bbox = bounding_box(&mask, 2 * EDGE_MARGIN_PX)
        .ok_or_else(|| BoardError::NotFound("no pixel on the board plane".into()))?;
    Ok(Board { normal, offset_m, inliers, rms_m, mask, bbox })
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::clock::Stamp;
    use guqin_core::rig::Rig;
    use sim::world::{World, WorldConfig};

    /// The twin's depth image of a perturbed instrument, and the true board plane in the
    /// camera frame.
    fn twin(seed: u64) -> (CameraConfig, Vec<u16>, Unit<Vector3<f64>>, f64) {
        let rig = Rig::default_rig().unwrap();
        let world = World::new(&rig, &WorldConfig { seed, ..WorldConfig::default() }).unwrap();
        let g = world.geometry().clone();
        let frame =
            sim::camera::render(&rig.camera, &rig.guqin.model, &g, &mut sim::camera::Imaging::new(seed), Stamp(0))
                .unwrap();
        let cam_from_guqin = rig.camera.pose.iso().inverse() * g.world_from_guqin.iso();
        let normal = Unit::new_normalize(cam_from_guqin.rotation * Vector3::z());
        let offset = normal.dot(&cam_from_guqin.translation.vector);
        (rig.camera, crate::decode_depth(&frame.depth_png).unwrap().data, normal, offset)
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
            assert!(b.inliers > 25_000, "seed {seed}: {} inliers", b.inliers);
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
