//! The thirteen hui in the image: small white discs (the blue channel's white top-hat, which
//! the strings' warm color barely reaches), beside the strings on the player's side, each
//! located by its intensity-weighted centroid.

use guqin_core::instrument::{HUI_COUNT, STRING_COUNT};
use opencv::core::Mat;
use opencv::imgproc;
use opencv::prelude::*;

use crate::VisionError;
use crate::raster::{Raster, masked, quantile, robust_level};
use crate::strings::ImageLine;

/// A hui's blob covers between these many pixels (a 7 mm disc at 0.9 m is about 17).
const AREA_PX: [i32; 2] = [4, 400];
/// Its bounding box is at most this elongated.
const MAX_ELONGATION: f64 = 2.5;
/// Hui lie at least this far beyond the outermost string, pixels.
const BEYOND_STRINGS_PX: f64 = 3.0;

/// A hui's centre in the image, continuous coordinates, and its blob's area.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HuiBlob {
    pub u: f64,
    pub v: f64,
    pub area_px: i32,
}

/// The hui, ordered along the strings' major axis: the blobs beyond the outermost string on
/// the side that has more of them (the player's side); and that side, +1 beyond the last of
/// `strings` (in minor order), -1 beyond the first.
pub fn find(
    whiteness: &Raster<f32>,
    interior: &Raster<bool>,
    strings: &[ImageLine; STRING_COUNT],
) -> Result<([HuiBlob; HUI_COUNT], f64), VisionError> {
    let mut values = masked(whiteness, interior);
    let (level, sigma) = robust_level(&mut values).ok_or(VisionError::HuiCount { found: 0 })?;
    let bright = quantile(&mut values, 0.999).unwrap_or(level);
    let threshold = (level + 8.0 * sigma).max(0.5 * bright);
    let binary = Raster {
        width: whiteness.width,
        height: whiteness.height,
        data: whiteness.data.iter().zip(&interior.data).map(|(x, m)| *m && *x > threshold).collect(),
    };
    let (mut labels, mut stats, mut centroids) = (Mat::default(), Mat::default(), Mat::default());
    let n = imgproc::connected_components_with_stats(
        &binary.to_mat()?,
        &mut labels,
        &mut stats,
        &mut centroids,
        8,
        opencv::core::CV_32S,
    )?;
    let labels = labels.data_typed::<i32>()?.to_vec();
    let mut blobs: Vec<HuiBlob> = Vec::new();
    for k in 1..n {
        let stat = |c: i32| stats.at_2d::<i32>(k, c).copied();
        let (w, h, area) =
            (stat(imgproc::CC_STAT_WIDTH)?, stat(imgproc::CC_STAT_HEIGHT)?, stat(imgproc::CC_STAT_AREA)?);
        if area < AREA_PX[0] || area > AREA_PX[1] || f64::from(w.max(h)) > MAX_ELONGATION * f64::from(w.min(h)) {
            continue;
        }
        let (x0, y0) = (stat(imgproc::CC_STAT_LEFT)?, stat(imgproc::CC_STAT_TOP)?);
        let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                let i = y as usize * whiteness.width + x as usize;
                if labels[i] == k {
                    let wgt = f64::from(whiteness.data[i] - threshold);
                    (sw, su, sv) = (sw + wgt, su + wgt * (f64::from(x) + 0.5), sv + wgt * (f64::from(y) + 0.5));
                }
            }
        }
        blobs.push(HuiBlob { u: su / sw, v: sv / sw, area_px: area });
    }
    // Which side of the strings each blob is on, beyond the outermost string there.
    let (first, last) = (&strings[0], &strings[STRING_COUNT - 1]);
    let side = |b: &HuiBlob| {
        if last.minor_offset(b.u, b.v) > BEYOND_STRINGS_PX {
            1.0
        } else if first.minor_offset(b.u, b.v) < -BEYOND_STRINGS_PX {
            -1.0
        } else {
            0.0
        }
    };
    let beyond = |s: f64| blobs.iter().filter(|b| side(b) == s).count();
    let sense = if beyond(1.0) >= beyond(-1.0) { 1.0 } else { -1.0 };
    let mut hui: Vec<HuiBlob> = blobs.iter().filter(|b| side(b) == sense).copied().collect();
    if hui.len() != HUI_COUNT {
        return Err(VisionError::HuiCount { found: hui.len() });
    }
    hui.sort_by(|a, b| first.major_of(a.u, a.v).total_cmp(&first.major_of(b.u, b.v)));
    Ok((hui.try_into().expect("thirteen"), sense))
}
