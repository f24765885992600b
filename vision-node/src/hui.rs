//! The thirteen hui in the image: each looked for as a small bright disc (the gray image's
//! white top-hat, at full resolution where a compressed stream halves the color's) a few
//! pixels around where the fitted model puts it, and located by its intensity-weighted centroid; one hidden or lost in
//! a highlight is left out, not replaced by something else bright.

use guqin_core::instrument::HUI_COUNT;
use nalgebra::Isometry3;

use crate::model::{Evidence, View};

/// A hui is looked for this many pixels around its predicted centre.
const SEARCH_PX: i64 = 4;
/// Its centroid takes the pixels this close to it (a hui is up to 3 px in radius, string 7
/// is 12 px away), found again this many times from the brightest pixel.
const BLOB_PX: i64 = 5;
const CENTRINGS: usize = 3;
/// A background that changes across the window by more than this share of the hui's peak
/// (the halo of a highlight) would pull the centroid: such a hui is left out.
const MAX_TILT: f64 = 0.6;

/// A hui's centre in the image, continuous coordinates, and its blob's area.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HuiBlob {
    pub u: f64,
    pub v: f64,
    pub area_px: i32,
}

/// Where the model puts hui `k` (0-based) with the guqin frame at `pose`.
pub fn predicted(view: &View, pose: &Isometry3<f64>, k: usize) -> Option<(f64, f64)> {
    view.project(&(pose * view.hui(k)))
}

/// The hui found near where `pose` puts them (hui 1 first): the brightest usable pixel of the
/// spot image within `SEARCH_PX`, if it stands above `threshold`, and the centroid around it.
pub fn find(view: &View, ev: &Evidence, pose: &Isometry3<f64>, threshold: f32) -> [Option<HuiBlob>; HUI_COUNT] {
    std::array::from_fn(|k| {
        let (pu, pv) = predicted(view, pose, k)?;
        let (cu, cv) = (pu.floor() as i64, pv.floor() as i64);
        let value = |u: i64, v: i64| match (ev.spot.get(u, v), ev.usable.get(u, v)) {
            (Some(s), Some(true)) => Some(s),
            _ => None,
        };
        let mut best: Option<(i64, i64, f32)> = None;
        for v in cv - SEARCH_PX..=cv + SEARCH_PX {
            for u in cu - SEARCH_PX..=cu + SEARCH_PX {
                if let Some(s) = value(u, v)
                    && best.is_none_or(|b| s > b.2)
                {
                    best = Some((u, v, s));
                }
            }
        }
        let (bu, bv, peak) = best.filter(|b| b.2 > threshold)?;
        // The centroid of what stands above half the peak over the window's own background (a
        // plane through its border, so that a highlight's slope beside the hui does not pull it),
        // in a window centred on it in turn.
        let (mut cu, mut cv) = (bu as f64 + 0.5, bv as f64 + 0.5);
        let (mut sw, mut area) = (0.0, 0);
        for _ in 0..CENTRINGS {
            let (ou, ov) = (cu.floor() as i64, cv.floor() as i64);
            // Every pixel of the window usable (a hui half covered or beside a highlight would
            // have its centroid pulled), its background nearly flat.
            let window: Vec<(i64, i64, f64)> = (ov - BLOB_PX..=ov + BLOB_PX)
                .flat_map(|v| (ou - BLOB_PX..=ou + BLOB_PX).map(move |u| (u, v)))
                .filter_map(|(u, v)| value(u, v).map(|s| (u - ou, v - ov, f64::from(s))))
                .collect();
            let border: Vec<&(i64, i64, f64)> =
                window.iter().filter(|(du, dv, _)| du.abs() == BLOB_PX || dv.abs() == BLOB_PX).collect();
            let background = plane(&border)?;
            let tilt = (background(BLOB_PX, 0) - background(-BLOB_PX, 0)).abs()
                + (background(0, BLOB_PX) - background(0, -BLOB_PX)).abs();
            if tilt > MAX_TILT * f64::from(peak) {
                return None;
            }
            let lifted: Vec<(i64, i64, f64)> =
                window.iter().map(|&(du, dv, s)| (du, dv, s - background(du, dv))).collect();
            let top = lifted.iter().map(|p| p.2).fold(f64::NEG_INFINITY, f64::max);
            let (mut w_sum, mut su, mut sv, mut n) = (0.0, 0.0, 0.0, 0);
            for &(du, dv, s) in &lifted {
                let w = s - 0.5 * top;
                if w > 0.0 {
                    let (u, v) = ((ou + du) as f64 + 0.5, (ov + dv) as f64 + 0.5);
                    (w_sum, su, sv, n) = (w_sum + w, su + w * u, sv + w * v, n + 1);
                }
            }
            if w_sum <= 0.0 || top < 0.5 * f64::from(peak) {
                return None;
            }
            (cu, cv, sw, area) = (su / w_sum, sv / w_sum, w_sum, n);
        }
        let (su, sv) = (cu * sw, cv * sw);
        Some(HuiBlob { u: su / sw, v: sv / sw, area_px: area })
    })
}

/// The least-squares plane s = a + b du + c dv through `points`, if they span one.
fn plane(points: &[&(i64, i64, f64)]) -> Option<impl Fn(i64, i64) -> f64> {
    let mut m = nalgebra::Matrix3::zeros();
    let mut rhs = nalgebra::Vector3::zeros();
    for (du, dv, s) in points {
        let j = nalgebra::Vector3::new(1.0, *du as f64, *dv as f64);
        m += j * j.transpose();
        rhs += j * *s;
    }
    let p = m.try_inverse()? * rhs;
    Some(move |du: i64, dv: i64| p.x + p.y * du as f64 + p.z * dv as f64)
}
