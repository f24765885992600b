//! From the fitted model and the refined features to the instrument: string heights from depth,
//! strings lifted to 3D, the guqin frame (z the board's normal from the fitted top, x the
//! strings' mean direction, y towards the hui, the origin on the board's top under the strings'
//! midline at the yueshan, found by fitting the hui to their fractions), everything expressed
//! in it with uncertainties, and the checks that refuse a geometry the evidence does not bear.

use guqin_core::geometry::{GeometryUncertainty, GuqinGeometry, Pose, StringLine};
use guqin_core::instrument::{HUI_COUNT, STRING_COUNT, hui_fraction};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::VisionError;
use crate::board::{Board, back_project};
use crate::hui::HuiBlob;
use crate::model::View;
use crate::raster::{LineFit, Raster, fit_line};
use crate::strings::ImageLine;

/// A depth reading this far above the board's top, metres, is a string's (the default rig's
/// strings stand 4.5-13.5 mm high; the depth noise is 1-2 mm).
const STRING_HEIGHT_M: [f64; 2] = [0.0025, 0.030];
/// Fewer height readings than this along a string cannot place it.
const MIN_HEIGHT_READINGS: usize = 20;
/// A hui farther than this from where the fractions put it means the blobs are not the hui;
/// one farther than `HUI_OUTLIER_M` is left out while enough others remain.
const HUI_FIT_M: f64 = 0.003;
const HUI_OUTLIER_M: f64 = 0.001;
/// Fewer hui than this, or found over less of the sounding length than `MIN_HUI_SPAN`, cannot
/// place the instrument along its strings.
const MIN_HUI: usize = 6;
const MIN_HUI_SPAN: f64 = 0.3;
/// Found over this much of the sounding length, the hui set their line's slope themselves.
const HUI_SLOPE_SPAN: f64 = 0.6;
/// The strings and the hui line may differ from the rig's model by this much across, metres,
/// before the geometry is taken for a wrong one (a string's spacing is 10-14 mm).
const MODEL_TOLERANCE_M: f64 = 0.004;

/// One string in the working frame: its height and its lateral position against x.
struct Lifted {
    z: LineFit,
    y: LineFit,
}

/// Lifts the features into the guqin frame. `pose` is the fitted model's frame (its height
/// and tilt from `board`), `strings` string 1 first, `hui` hui 1 first (none where not found).
pub fn assemble(
    view: &View,
    board: &Board,
    depth_mm: &Raster<u16>,
    pose: &Isometry3<f64>,
    strings: &[ImageLine; STRING_COUNT],
    hui: &[Option<HuiBlob>; HUI_COUNT],
) -> Result<GuqinGeometry, VisionError> {
    let model = view.model;
    let len = model.sounding_length;
    let lifted: Vec<Lifted> = strings
        .iter()
        .enumerate()
        .map(|(i, line)| lift(view, pose, depth_mm, line).ok_or(VisionError::StringHeight { string: i + 1 }))
        .collect::<Result<_, _>>()?;
    // The hui on the board's top, and along x where the fractions put the yueshan.
    let fractions: [f64; HUI_COUNT] = std::array::from_fn(|k| hui_fraction(k as u8 + 1).expect("13 hui"));
    let mut found: Vec<(f64, Point3<f64>)> = hui
        .iter()
        .zip(fractions)
        .filter_map(|(b, f)| b.map(|b| (f, view.meet(pose, b.u, b.v, |x, y| view.top(x, y)))))
        .collect();
    // The yaw correction from the strings' mean direction, then the hui in the turned frame.
    let yaw = (lifted.iter().map(|l| l.y.b).sum::<f64>() / STRING_COUNT as f64).atan();
    let turned = |p: &Point3<f64>| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw) * p;
    // Where the fractions put the yueshan, without the hui that disagree most along or across
    // (a blob half covered, or something bright beside a hidden hui) while enough remain:
    // across, against the model's hui line moved to the hui's median offset from it.
    let nominal_y = |f: f64| {
        let spacing = model.spacing_yueshan + f * (model.spacing_longyin - model.spacing_yueshan);
        3.0 * spacing + model.hui_inset
    };
    let (x0, residuals) = loop {
        let local: Vec<(f64, Point3<f64>)> = found.iter().map(|(f, p)| (*f, turned(p))).collect();
        let x0 = local.iter().map(|(f, p)| p.x - f * len).sum::<f64>() / local.len().max(1) as f64;
        let residuals: Vec<f64> = local.iter().map(|(f, p)| p.x - x0 - f * len).collect();
        let mut offsets: Vec<f32> = local.iter().map(|(f, p)| (p.y - nominal_y(*f)) as f32).collect();
        let offset = f64::from(crate::model::median(&mut offsets).unwrap_or(0.0));
        let disagreement = |k: usize| residuals[k].abs().max((local[k].1.y - nominal_y(local[k].0) - offset).abs());
        let worst = (0..found.len()).max_by(|a, b| disagreement(*a).total_cmp(&disagreement(*b)));
        if let Some(k) = worst.filter(|k| disagreement(*k) > HUI_OUTLIER_M && found.len() > MIN_HUI) {
            found.remove(k);
            continue;
        }
        break (x0, residuals);
    };
    let span = found.last().zip(found.first()).map_or(0.0, |(l, f)| l.0 - f.0);
    if found.len() < MIN_HUI || span < MIN_HUI_SPAN {
        return Err(VisionError::HuiCount { found: found.len() });
    }
    let worst = residuals.iter().fold(0.0f64, |w, r| w.max(r.abs()));
    if worst > HUI_FIT_M {
        return Err(VisionError::HuiFit { worst_mm: worst * 1e3 });
    }
    // The midline: the strings' mean lateral position where they cross x0 (turned frame).
    let crossing = |l: &Lifted| {
        let (a, b) = (turned(&Point3::new(0.0, l.y.at(0.0), 0.0)), turned(&Point3::new(len, l.y.at(len), 0.0)));
        a.y + (b.y - a.y) * (x0 - a.x) / (b.x - a.x)
    };
    let y_mid = lifted.iter().map(crossing).sum::<f64>() / STRING_COUNT as f64;
    let origin_turned = Point3::new(x0, y_mid, 0.0);
    let origin = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * origin_turned;
    let origin = Point3::new(origin.x, origin.y, view.top(origin.x, origin.y));
    let shift = Translation3::from(origin.coords) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    let cam_from_guqin = pose * shift;
    let final_from_work = shift.inverse();

    let mut uncertainty = GeometryUncertainty::default();
    let strings_g: [StringLine; STRING_COUNT] = std::array::from_fn(|i| {
        let l = &lifted[i];
        let (a, b) = (
            final_from_work * Point3::new(0.0, l.y.at(0.0), l.z.at(0.0)),
            final_from_work * Point3::new(len, l.y.at(len), l.z.at(len)),
        );
        let at_x = |xg: f64| a + (b - a) * ((xg - a.x) / (b.x - a.x));
        let px_m = (pose * nalgebra::center(&a, &b)).z / view.cam.fx;
        uncertainty.string_mm[i] = (rms_se(&strings[i].fit, strings[i].major) * px_m).hypot(l.z.mean_se) * 1e3;
        StringLine { yueshan: at_x(0.0), longyin: at_x(len) }
    });
    // Hui on the board's top at their fractions; across, the line through the measured ones
    // where they spread over enough of the length to set its slope, else the model's line moved
    // to them (a short span's slope, extrapolated to the far hui, would be worse than none).
    let across: Vec<(f64, f64)> = found.iter().map(|(f, p)| (*f, (final_from_work * p).y)).collect();
    let across = if span >= HUI_SLOPE_SPAN {
        fit_line(&across, 0)
    } else {
        let offsets: Vec<(f64, f64)> = across.iter().map(|(f, y)| (*f, y - nominal_y(*f))).collect();
        offset_only(&offsets).map(|o| LineFit { a: o.a + nominal_y(0.0), b: nominal_y(1.0) - nominal_y(0.0), ..o })
    }
    .ok_or(VisionError::HuiFit { worst_mm: f64::NAN })?;
    let along_se =
        (residuals.iter().map(|r| r * r).sum::<f64>() / (found.len() - 1) as f64).sqrt() / (found.len() as f64).sqrt();
    let hui_g: [Point3<f64>; HUI_COUNT] = std::array::from_fn(|k| {
        uncertainty.hui_mm[k] = along_se.hypot(across.se_at(fractions[k])) * 1e3;
        let (x, y) = (fractions[k] * len, across.at(fractions[k]));
        Point3::new(x, y, model.board_top(x, y))
    });
    // Against the rig's model: every string and the hui line where its spacing puts them.
    let nominal = &view.nominal;
    for (i, (s, m)) in strings_g.iter().zip(&nominal.strings).enumerate() {
        let off = (s.at(0.5).y - m.at(0.5).y).abs();
        if off > MODEL_TOLERANCE_M {
            return Err(VisionError::OffModel { what: format!("string {}", i + 1), mm: off * 1e3 });
        }
    }
    let hui_off = hui_g.iter().zip(&nominal.hui).map(|(h, m)| (h.y - m.y).abs()).fold(0.0, f64::max);
    if hui_off > MODEL_TOLERANCE_M {
        return Err(VisionError::OffModel { what: "the hui line".into(), mm: hui_off * 1e3 });
    }
    // Pose: the strings' mean direction (yaw) and the fitted top's tilt.
    let yaw_se = lifted.iter().map(|l| l.y.slope_se.powi(2)).sum::<f64>().sqrt() / STRING_COUNT as f64;
    let tilt_se = board.rms_m / (board.inliers as f64).sqrt() / (0.3 * len);
    uncertainty.pose_deg = yaw_se.hypot(tilt_se).to_degrees();

    let world_from_guqin = view.cam.pose.iso() * cam_from_guqin;
    Ok(GuqinGeometry {
        world_from_guqin: Pose::from_iso(&world_from_guqin),
        strings: strings_g,
        hui: hui_g,
        board_normal: Vector3::z(),
        uncertainty: Some(uncertainty),
    })
}

/// The mean of the points' y as a line of no slope, with its standard error.
fn offset_only(points: &[(f64, f64)]) -> Option<LineFit> {
    let n = points.len();
    if n < 2 {
        return None;
    }
    let mean = points.iter().map(|p| p.1).sum::<f64>() / n as f64;
    let rms = (points.iter().map(|p| (p.1 - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let x_mean = points.iter().map(|p| p.0).sum::<f64>() / n as f64;
    Some(LineFit { a: mean, b: 0.0, n, rms, mean_se: rms / (n as f64).sqrt(), slope_se: 0.0, x_mean })
}

/// RMS over the line's extent of the standard error of a fitted line.
fn rms_se(fit: &LineFit, [lo, hi]: [f64; 2]) -> f64 {
    let spread = (hi - lo).powi(2) / 12.0 + ((lo + hi) / 2.0 - fit.x_mean).powi(2);
    (fit.mean_se.powi(2) + fit.slope_se.powi(2) * spread).sqrt()
}

/// A string in the working frame `pose`: its height against x from depth (in every cut the
/// reading nearest the camera within a pixel of the line, if it stands a string's height over
/// the board's top), then its lateral position against x where the image line's rays meet that
/// height.
fn lift(view: &View, pose: &Isometry3<f64>, depth_mm: &Raster<u16>, line: &ImageLine) -> Option<Lifted> {
    let g = pose.inverse();
    let mut readings = Vec::new();
    for m in line.major[0].floor() as i64..line.major[1].ceil() as i64 {
        let centre = line.fit.at(m as f64 + 0.5).floor() as i64;
        let best = (centre - 1..=centre + 1)
            .filter_map(|n| {
                let (u, v) = if line.along_u { (m, n) } else { (n, m) };
                let d = depth_mm.get(u, v).filter(|d| *d > 0)?;
                let q = g * back_project(view.cam, u as usize, v as usize, f64::from(d) / 1000.0);
                let h = q.z - view.top(q.x, q.y);
                (h > STRING_HEIGHT_M[0] && h < STRING_HEIGHT_M[1]).then_some(q)
            })
            .max_by(|a, b| a.z.total_cmp(&b.z));
        if let Some(q) = best {
            readings.push((q.x, q.z));
        }
    }
    if readings.len() < MIN_HEIGHT_READINGS {
        return None;
    }
    let z = fit_line(&readings, 3)?;
    let lateral: Vec<(f64, f64)> = (0..=40)
        .map(|k| {
            let m = line.major[0] + (line.major[1] - line.major[0]) * f64::from(k) / 40.0;
            let (u, v) = line.point(m);
            let p = view.meet(pose, u, v, |x, _| z.at(x));
            (p.x, p.y)
        })
        .collect();
    // The lateral line is exact geometry through the image line: its slope's error is the
    // image line's.
    let y = LineFit { slope_se: line.fit.slope_se, ..fit_line(&lateral, 0)? };
    Some(Lifted { z, y })
}
