//! The seven strings in the image: bright ridges on the board (a white top-hat of the gray
//! image), line candidates from HoughLinesP clustered into strings, each string refined to
//! sub-pixel by a line fit through the ridge's centroid in every cut across it.

use guqin_core::instrument::STRING_COUNT;
use opencv::core::{Vec4i, Vector};
use opencv::imgproc;

use crate::VisionError;
use crate::raster::{LineFit, Raster, fit_line};

/// Cuts across a string look this many pixels either side of its predicted centre: less than
/// half the narrowest string spacing (6.7 px at the longyin on the default rig).
const CUT_HALF_WIDTH: i64 = 3;
/// A Hough segment whose ends lie this close to a string's line is on that string, pixels: less
/// than half the narrowest string spacing.
const SAME_LINE_PX: f64 = 3.0;
/// A string's segments cover at least this share of the board's length.
const MIN_STRING_SHARE: f64 = 0.3;
/// Ridge refinements (cuts along the line, then a line fit).
const REFINEMENTS: usize = 3;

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

/// The seven strings, ordered by their position across the board (minor axis, increasing).
/// `along_u`: the board (and so every string) is closer to horizontal than vertical in the image.
pub fn find(
    ridge: &Raster<f32>,
    interior: &Raster<bool>,
    threshold: f32,
    board_length_px: f64,
    along_u: bool,
) -> Result<[ImageLine; STRING_COUNT], VisionError> {
    let segments = hough(ridge, interior, threshold, board_length_px, along_u)?;
    let min_length = MIN_STRING_SHARE * board_length_px;
    let strings: Vec<Cluster> = cluster(&segments, along_u).into_iter().filter(|c| c.length >= min_length).collect();
    if strings.len() != STRING_COUNT {
        return Err(VisionError::StringCount { found: strings.len() });
    }
    let mut lines = Vec::with_capacity(STRING_COUNT);
    for c in strings {
        let major = c.points.iter().fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], p| [lo.min(p.0), hi.max(p.0)]);
        let mut line = ImageLine { along_u, fit: c.fit, major };
        for _ in 0..REFINEMENTS {
            line = refine(ridge, interior, threshold, &line)?;
        }
        lines.push(line);
    }
    let centre = |l: &ImageLine| l.fit.at((l.major[0] + l.major[1]) / 2.0);
    lines.sort_by(|a, b| centre(a).total_cmp(&centre(b)));
    Ok(lines.try_into().expect("seven lines"))
}

/// A Hough segment, continuous image coordinates.
#[derive(Debug, Clone, Copy)]
struct Segment {
    a: (f64, f64),
    b: (f64, f64),
}

impl Segment {
    fn length(&self) -> f64 {
        (self.b.0 - self.a.0).hypot(self.b.1 - self.a.1)
    }
    /// (major, minor) points along it every pixel, so that long segments weigh more.
    fn samples(&self, along_u: bool) -> impl Iterator<Item = (f64, f64)> + '_ {
        let n = self.length().ceil().max(1.0) as usize;
        (0..=n).map(move |k| {
            let t = k as f64 / n as f64;
            let (u, v) = (self.a.0 + t * (self.b.0 - self.a.0), self.a.1 + t * (self.b.1 - self.a.1));
            if along_u { (u, v) } else { (v, u) }
        })
    }
}

/// HoughLinesP on the ridge's crest: pixels above `threshold` that are no lower than their two
/// neighbours across the strings (a third of the ridge's pixels, so a third of the votes).
fn hough(
    ridge: &Raster<f32>,
    interior: &Raster<bool>,
    threshold: f32,
    board_length_px: f64,
    along_u: bool,
) -> Result<Vec<Segment>, VisionError> {
    let (w, h) = (ridge.width, ridge.height);
    let step = if along_u { w } else { 1 };
    let crest = (0..w * h)
        .map(|i| {
            let r = ridge.data[i];
            let (u, v) = (i % w, i / w);
            let inner = if along_u { v > 0 && v + 1 < h } else { u > 0 && u + 1 < w };
            interior.data[i] && r > threshold && inner && r >= ridge.data[i - step] && r >= ridge.data[i + step]
        })
        .collect();
    let binary = Raster { width: w, height: h, data: crest };
    let mut found = Vector::<Vec4i>::new();
    let min_length = (0.1 * board_length_px).max(20.0);
    imgproc::hough_lines_p(&binary.to_mat()?, &mut found, 1.0, std::f64::consts::PI / 360.0, 40, min_length, 8.0)?;
    Ok(found
        .iter()
        .map(|s| Segment {
            a: (f64::from(s[0]) + 0.5, f64::from(s[1]) + 0.5),
            b: (f64::from(s[2]) + 0.5, f64::from(s[3]) + 0.5),
        })
        .collect())
}

/// Segments on one line, and the line fitted through them.
struct Cluster {
    points: Vec<(f64, f64)>,
    fit: LineFit,
    length: f64,
}

/// Segments grouped into lines, longest first: a segment joins the first line whose fit passes
/// within `SAME_LINE_PX` of both its ends (the fit sharpens as segments join), or starts one.
fn cluster(segments: &[Segment], along_u: bool) -> Vec<Cluster> {
    let mut order: Vec<&Segment> = segments.iter().collect();
    order.sort_by(|a, b| b.length().total_cmp(&a.length()));
    let mut clusters: Vec<Cluster> = Vec::new();
    for s in order {
        let ends = [s.a, s.b].map(|(u, v)| if along_u { (u, v) } else { (v, u) });
        let near = |c: &Cluster| ends.iter().all(|(m, n)| (n - c.fit.at(*m)).abs() < SAME_LINE_PX);
        let samples: Vec<(f64, f64)> = s.samples(along_u).collect();
        match clusters.iter_mut().find(|c| near(c)) {
            Some(c) => {
                c.points.extend(samples);
                c.length += s.length();
                if let Some(f) = fit_line(&c.points, 0) {
                    c.fit = f;
                }
            }
            None => {
                if let Some(fit) = fit_line(&samples, 0) {
                    clusters.push(Cluster { points: samples, fit, length: s.length() });
                }
            }
        }
    }
    // A line started by a short, skewed segment may sit beside its string's: merge lines that
    // stay within `SAME_LINE_PX` of each other over the extent of both.
    'merging: loop {
        for i in 0..clusters.len() {
            for j in i + 1..clusters.len() {
                let (a, b) = (&clusters[i], &clusters[j]);
                let (lo, hi) = a
                    .points
                    .iter()
                    .chain(&b.points)
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
                if [lo, hi].iter().all(|m| (a.fit.at(*m) - b.fit.at(*m)).abs() < SAME_LINE_PX) {
                    let b = clusters.swap_remove(j);
                    let a = &mut clusters[i];
                    a.points.extend(b.points);
                    a.length += b.length;
                    if let Some(f) = fit_line(&a.points, 0) {
                        a.fit = f;
                    }
                    continue 'merging;
                }
            }
        }
        break clusters;
    }
}

/// One pass: the ridge's centroid in every cut across the predicted line (a column for strings
/// along u, a row otherwise) where the ridge stands above `threshold`, then a line fit.
fn refine(
    ridge: &Raster<f32>,
    interior: &Raster<bool>,
    threshold: f32,
    line: &ImageLine,
) -> Result<ImageLine, VisionError> {
    let extent = if line.along_u { ridge.width } else { ridge.height };
    let at = |m: i64, n: i64| {
        if line.along_u { (ridge.get(m, n), interior.get(m, n)) } else { (ridge.get(n, m), interior.get(n, m)) }
    };
    let mut centroids = Vec::new();
    for m in 0..extent as i64 {
        let predicted = line.fit.at(m as f64 + 0.5);
        let centre = predicted.floor() as i64;
        let cut: Option<Vec<(f64, f32)>> = (centre - CUT_HALF_WIDTH..=centre + CUT_HALF_WIDTH)
            .map(|n| match at(m, n) {
                (Some(r), Some(true)) => Some((n as f64 + 0.5, r)),
                _ => None,
            })
            .collect();
        let Some(cut) = cut else { continue };
        let peak = cut.iter().map(|c| c.1).fold(f32::NEG_INFINITY, f32::max);
        if peak <= threshold {
            continue;
        }
        let base = cut.iter().map(|c| c.1).fold(f32::INFINITY, f32::min);
        let (sw, swn) = cut.iter().fold((0.0, 0.0), |(sw, swn), (n, r)| {
            let w = f64::from(r - base);
            (sw + w, swn + w * n)
        });
        centroids.push((m as f64 + 0.5, swn / sw));
    }
    let fit = fit_line(&centroids, 3).ok_or(VisionError::RidgeLost)?;
    let kept: Vec<f64> = centroids.iter().filter(|p| (p.1 - fit.at(p.0)).abs() <= 3.0 * fit.rms).map(|p| p.0).collect();
    let major = kept.iter().fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], m| [lo.min(*m), hi.max(*m)]);
    Ok(ImageLine { along_u: line.along_u, fit, major })
}
