//! The seven strings in the image: each refined from where the fitted model puts it, by the
//! ridge's centroid in every cut across it where the evidence can be trusted, and a line fit
//! through those; a string seen over too little of its length is refused, not guessed.

use guqin_core::instrument::STRING_COUNT;
use nalgebra::Isometry3;

use crate::VisionError;
use crate::model::{Evidence, View};
use crate::raster::{LineFit, fit_line};

/// A string counts as seen where its cuts cover at least this share of its length in the image,
/// spread over at least `MIN_EXTENT` of it.
const MIN_SEEN: f64 = 0.25;
const MIN_EXTENT: f64 = 0.5;
/// The refined line is at most this far (pixels, at its middle) from where the model put it.
const MAX_SHIFT_PX: f64 = 1.5;
/// Ridge refinements (cuts along the line, then a line fit).
const REFINEMENTS: usize = 2;
/// A cut reaches this share of the local string spacing either side of the line.
const CUT_SHARE: f64 = 0.45;

/// A string's centerline in the image, continuous coordinates: minor = a + b major, where the
/// major axis is u for strings closer to horizontal than vertical.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageLine {
    pub along_u: bool,
    pub fit: LineFit,
    /// The centroids' extent along the major axis.
    pub major: [f64; 2],
}

impl ImageLine {
    /// The image point (u, v) at major coordinate `m`.
    pub fn point(&self, m: f64) -> (f64, f64) {
        let n = self.fit.at(m);
        if self.along_u { (m, n) } else { (n, m) }
    }
    /// Major coordinate of image point (u, v).
    pub fn major_of(&self, u: f64, v: f64) -> f64 {
        if self.along_u { u } else { v }
    }
    /// The same line in an image whose pixel (0, 0) is this one's (-du, -dv).
    pub fn shifted(&self, du: f64, dv: f64) -> ImageLine {
        let (dm, dn) = if self.along_u { (du, dv) } else { (dv, du) };
        let mut fit = self.fit;
        fit.a += dn - fit.b * dm;
        fit.x_mean += dm;
        ImageLine { along_u: self.along_u, fit, major: self.major.map(|m| m + dm) }
    }
    /// Signed distance of (u, v) from the line along the minor axis, pixels.
    pub fn minor_offset(&self, u: f64, v: f64) -> f64 {
        let (m, n) = if self.along_u { (u, v) } else { (v, u) };
        n - self.fit.at(m)
    }
}

/// The image line of model string `i` (0-based) with the guqin frame at `pose`, over its
/// sounding length.
pub fn predicted(view: &View, pose: &Isometry3<f64>, i: i32) -> Option<ImageLine> {
    let (a, b) = (view.project(&(pose * view.string_at(i, 0.0)))?, view.project(&(pose * view.string_at(i, 1.0)))?);
    let along_u = (b.0 - a.0).abs() >= (b.1 - a.1).abs();
    let (ma, na, mb, nb) = if along_u { (a.0, a.1, b.0, b.1) } else { (a.1, a.0, b.1, b.0) };
    let slope = (nb - na) / (mb - ma);
    let fit =
        LineFit { a: na - slope * ma, b: slope, n: 2, rms: 0.0, mean_se: 0.0, slope_se: 0.0, x_mean: (ma + mb) / 2.0 };
    Some(ImageLine { along_u, fit, major: [ma.min(mb), ma.max(mb)] })
}

/// The seven strings (string 1 first), each refined from where `pose` puts it; `threshold` is
/// the ridge height a cut's peak must reach.
pub fn refine_all(
    view: &View,
    evidence: &Evidence,
    pose: &Isometry3<f64>,
    threshold: f32,
) -> Result<[ImageLine; STRING_COUNT], VisionError> {
    let mut lines = Vec::with_capacity(STRING_COUNT);
    for i in 0..STRING_COUNT as i32 {
        let model =
            predicted(view, pose, i).ok_or(VisionError::StringUnseen { string: i as usize + 1, seen_percent: 0.0 })?;
        // Half the local spacing: the distance to the neighbour string at the middle.
        let neighbour = predicted(view, pose, if i == 0 { 1 } else { i - 1 }).expect("projects as string i does");
        let mid = (model.major[0] + model.major[1]) / 2.0;
        let half = (CUT_SHARE * (neighbour.fit.at(mid) - model.fit.at(mid)).abs()).floor().max(2.0) as i64;
        let mut line = model;
        let mut seen = 0.0;
        for _ in 0..REFINEMENTS {
            let (refined, share) = refine(evidence, threshold, &line, half, &model);
            seen = share;
            line = refined.ok_or(VisionError::StringUnseen { string: i as usize + 1, seen_percent: seen * 100.0 })?;
        }
        let length = model.major[1] - model.major[0];
        let extent = (line.major[1] - line.major[0]) / length;
        if seen < MIN_SEEN || extent < MIN_EXTENT {
            return Err(VisionError::StringUnseen { string: i as usize + 1, seen_percent: seen * 100.0 });
        }
        let shift = (line.fit.at(mid) - model.fit.at(mid)).abs();
        if shift > MAX_SHIFT_PX {
            return Err(VisionError::StringOff { string: i as usize + 1, px: shift });
        }
        lines.push(line);
    }
    Ok(lines.try_into().expect("seven lines"))
}

/// One pass: the ridge's centroid in every cut across `line` (a column for strings along u, a
/// row otherwise), `half` pixels either side, within `model`'s sounding extent, where every
/// pixel of the cut is usable and its peak stands above `threshold` inside the cut; then a line
/// fit (none with too few cuts for one). Also the share of the extent that had such a cut.
fn refine(ev: &Evidence, threshold: f32, line: &ImageLine, half: i64, model: &ImageLine) -> (Option<ImageLine>, f64) {
    let ridge = &ev.ridge;
    let at = |m: i64, n: i64| {
        let (u, v) = if line.along_u { (m, n) } else { (n, m) };
        match (ridge.get(u, v), ev.usable.get(u, v)) {
            (Some(r), Some(true)) => Some(r),
            _ => None,
        }
    };
    let (lo, hi) = (model.major[0].ceil() as i64, model.major[1].floor() as i64);
    let mut centroids = Vec::new();
    for m in lo..hi {
        let centre = line.fit.at(m as f64 + 0.5).floor() as i64;
        let cut: Option<Vec<(f64, f32)>> =
            (centre - half..=centre + half).map(|n| at(m, n).map(|r| (n as f64 + 0.5, r))).collect();
        let Some(cut) = cut else { continue };
        let (k, peak) =
            cut.iter().enumerate().fold((0, f32::NEG_INFINITY), |b, (k, c)| if c.1 > b.1 { (k, c.1) } else { b });
        let base = cut.iter().map(|c| c.1).fold(f32::INFINITY, f32::min);
        // A peak at the cut's end belongs to something beside the string.
        if peak - base <= threshold || k == 0 || k == cut.len() - 1 {
            continue;
        }
        let (sw, swn) = cut.iter().fold((0.0, 0.0), |(sw, swn), (n, r)| {
            let w = f64::from((r - base - 0.5 * (peak - base)).max(0.0));
            (sw + w, swn + w * n)
        });
        if sw > 0.0 {
            centroids.push((m as f64 + 0.5, swn / sw));
        }
    }
    let seen = centroids.len() as f64 / (hi - lo).max(1) as f64;
    let Some(fit) = fit_line(&centroids, 3) else { return (None, seen) };
    let kept: Vec<f64> = centroids.iter().filter(|p| (p.1 - fit.at(p.0)).abs() <= 3.0 * fit.rms).map(|p| p.0).collect();
    let major = kept.iter().fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], m| [lo.min(*m), hi.max(*m)]);
    (Some(ImageLine { along_u: line.along_u, fit, major }), seen)
}
