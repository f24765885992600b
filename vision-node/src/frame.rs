//! From image features to the instrument: string heights from depth, strings lifted to 3D with
//! the board plane, the guqin frame (z the board normal, x the strings' mean direction, y
//! towards the hui, the origin on the board under the strings' midline at the yueshan, found
//! by fitting the hui to their fractions), and everything expressed in it with uncertainties.

use guqin_core::geometry::{GeometryUncertainty, GuqinGeometry, GuqinModel, Pose, StringLine};
use guqin_core::instrument::{HUI_COUNT, STRING_COUNT, hui_fraction};
use guqin_core::rig::CameraConfig;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::VisionError;
use crate::board::{Board, back_project};
use crate::hui::HuiBlob;
use crate::raster::{LineFit, Raster, fit_line};
use crate::strings::ImageLine;

/// A depth reading this far above the board, metres, is a string's (the default rig's strings
/// stand 4.5-13.5 mm high; the depth noise is below 1 mm).
const STRING_HEIGHT_M: [f64; 2] = [0.0025, 0.030];
/// Fewer height readings than this along a string cannot place it.
const MIN_HEIGHT_READINGS: usize = 20;
/// A hui farther than this from where the fractions put it means the blobs are not the hui.
const HUI_FIT_M: f64 = 0.003;

/// Lifts the image features into the guqin frame; `strings` are in string order (string 1, the
/// farthest from the hui, first). Puts `hui` in order too (hui 1, nearest the yueshan, first).
pub fn assemble(
    cam: &CameraConfig,
    model: &GuqinModel,
    board: &Board,
    depth_mm: &Raster<u16>,
    strings: &[ImageLine; STRING_COUNT],
    hui: &mut [HuiBlob; HUI_COUNT],
) -> Result<GuqinGeometry, VisionError> {
    // Each string in 3D, camera frame: its ends and the height profile that placed them.
    let mut lines3 = Vec::with_capacity(STRING_COUNT);
    for (i, line) in strings.iter().enumerate() {
        let heights = height_profile(cam, board, depth_mm, line).ok_or(VisionError::StringHeight { string: i + 1 })?;
        let end = |m: f64| {
            let (u, v) = line.point(m);
            board.intersect(cam, u, v, heights.at(m))
        };
        lines3.push((end(line.major[0]), end(line.major[1]), heights));
    }
    let z = board.normal.into_inner();
    let flat = |d: Vector3<f64>| (d - z * z.dot(&d)).normalize();
    let first = flat(lines3[0].1 - lines3[0].0);
    let mut x = lines3
        .iter()
        .map(|(a, b, _)| flat(b - a))
        .map(|d| if d.dot(&first) < 0.0 { -d } else { d })
        .sum::<Vector3<f64>>()
        .normalize();
    let on_board = |p: Point3<f64>| p - z * board.height(&p);
    let hui3: Vec<Point3<f64>> = hui.iter().map(|b| board.intersect(cam, b.u, b.v, 0.0)).collect();
    let mid = Point3::from(
        lines3.iter().map(|(a, b, _)| on_board(nalgebra::center(a, b)).coords).sum::<Vector3<f64>>()
            / STRING_COUNT as f64,
    );
    let hui_mid = Point3::from(hui3.iter().map(|p| p.coords).sum::<Vector3<f64>>() / HUI_COUNT as f64);
    if z.cross(&x).dot(&(hui_mid - mid)) < 0.0 {
        x = -x;
    }
    let y = z.cross(&x);
    // The midline: the mean of the strings' lateral positions where they cross x = 0 at `mid`.
    let lateral = |(a, b, _): &(Point3<f64>, Point3<f64>, LineFit)| {
        let (a, b) = (on_board(*a), on_board(*b));
        let t = x.dot(&(mid - a)) / x.dot(&(b - a));
        y.dot(&(a + (b - a) * t - mid))
    };
    let midline = mid + y * (lines3.iter().map(lateral).sum::<f64>() / STRING_COUNT as f64);
    // Along the midline, the hui at their fractions of the sounding length put the yueshan.
    let len = model.sounding_length;
    let mut along: Vec<(f64, Point3<f64>, HuiBlob)> =
        hui3.iter().zip(hui.iter()).map(|(p, b)| (x.dot(&(p - midline)), *p, *b)).collect();
    along.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (h, (_, _, b)) in hui.iter_mut().zip(&along) {
        *h = *b;
    }
    let fractions: Vec<f64> = (1..=HUI_COUNT as u8).map(|k| hui_fraction(k).expect("13 hui")).collect();
    let x0 = along.iter().zip(&fractions).map(|((a, ..), f)| a - f * len).sum::<f64>() / HUI_COUNT as f64;
    let residuals: Vec<f64> = along.iter().zip(&fractions).map(|((a, ..), f)| a - x0 - f * len).collect();
    let worst = residuals.iter().fold(0.0f64, |w, r| w.max(r.abs()));
    if worst > HUI_FIT_M {
        return Err(VisionError::HuiFit { worst_mm: worst * 1e3 });
    }
    let origin = on_board(midline + x * x0);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let cam_from_guqin =
        Isometry3::from_parts(Translation3::from(origin.coords), UnitQuaternion::from_rotation_matrix(&rotation));
    let guqin_from_cam = cam_from_guqin.inverse();

    let mut uncertainty = GeometryUncertainty::default();
    let strings_g: [StringLine; STRING_COUNT] = std::array::from_fn(|i| {
        let (a, b, heights) = &lines3[i];
        let (a, b) = (guqin_from_cam * a, guqin_from_cam * b);
        let at_x = |xg: f64| a + (b - a) * ((xg - a.x) / (b.x - a.x));
        let px_m = nalgebra::center(&lines3[i].0, &lines3[i].1).z / cam.fx;
        let major = strings[i].major;
        uncertainty.string_mm[i] = (rms_se(&strings[i].fit, major) * px_m).hypot(rms_se(heights, major)) * 1e3;
        StringLine { yueshan: at_x(0.0), longyin: at_x(len) }
    });
    // Hui on the board at their fractions; across, the line through the measured ones.
    let across: Vec<(f64, f64)> =
        along.iter().zip(&fractions).map(|((_, p, _), f)| (*f, (guqin_from_cam * p).y)).collect();
    let across = fit_line(&across, 0).ok_or(VisionError::HuiFit { worst_mm: f64::NAN })?;
    let along_se =
        (residuals.iter().map(|r| r * r).sum::<f64>() / (HUI_COUNT - 1) as f64).sqrt() / (HUI_COUNT as f64).sqrt();
    let hui_g: [Point3<f64>; HUI_COUNT] = std::array::from_fn(|k| {
        uncertainty.hui_mm[k] = along_se.hypot(across.se_at(fractions[k])) * 1e3;
        Point3::new(fractions[k] * len, across.at(fractions[k]), 0.0)
    });
    // Pose: the strings' mean direction (yaw) and the plane's normal (tilt).
    let yaw_se = strings.iter().map(|l| l.fit.slope_se.powi(2)).sum::<f64>().sqrt() / STRING_COUNT as f64;
    let tilt_se = board.rms_m / (board.inliers as f64).sqrt() / (0.3 * len);
    uncertainty.pose_deg = yaw_se.hypot(tilt_se).to_degrees();

    let world_from_guqin = cam.pose.iso() * cam_from_guqin;
    Ok(GuqinGeometry {
        world_from_guqin: Pose::from_iso(&world_from_guqin),
        strings: strings_g,
        hui: hui_g,
        board_normal: Vector3::z(),
        uncertainty: Some(uncertainty),
    })
}

/// RMS over the line's extent of the standard error of a fitted line.
fn rms_se(fit: &LineFit, [lo, hi]: [f64; 2]) -> f64 {
    let spread = (hi - lo).powi(2) / 12.0 + ((lo + hi) / 2.0 - fit.x_mean).powi(2);
    (fit.mean_se.powi(2) + fit.slope_se.powi(2) * spread).sqrt()
}

/// A string's height above the board along its image line (metres against the major
/// coordinate): in every cut, the depth pixel nearest the camera within a pixel of the line.
fn height_profile(cam: &CameraConfig, board: &Board, depth_mm: &Raster<u16>, line: &ImageLine) -> Option<LineFit> {
    let mut readings = Vec::new();
    for m in line.major[0].floor() as i64..line.major[1].ceil() as i64 {
        let centre = line.fit.at(m as f64 + 0.5).floor() as i64;
        let best = (centre - 1..=centre + 1)
            .filter_map(|n| {
                let (u, v) = if line.along_u { (m, n) } else { (n, m) };
                let d = depth_mm.get(u, v).filter(|d| *d > 0)?;
                Some(board.height(&back_project(cam, u as usize, v as usize, f64::from(d) / 1000.0)))
            })
            .fold(f64::NEG_INFINITY, f64::max);
        if best > STRING_HEIGHT_M[0] && best < STRING_HEIGHT_M[1] {
            readings.push((m as f64 + 0.5, best));
        }
    }
    (readings.len() >= MIN_HEIGHT_READINGS).then(|| fit_line(&readings, 3)).flatten()
}
