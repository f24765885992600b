//! Single-channel images as plain row-major vectors, for the per-pixel work OpenCV has no call
//! for, and back.

use opencv::core::{CV_8UC1, CV_32FC1, Mat, Scalar};
use opencv::prelude::*;

/// A single-channel image, row-major; pixel (u, v) covers [u, u + 1) x [v, v + 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Raster<T> {
    pub width: usize,
    pub height: usize,
    pub data: Vec<T>,
}

impl<T: Copy> Raster<T> {
    pub fn at(&self, u: usize, v: usize) -> T {
        self.data[v * self.width + u]
    }
    /// The pixel at integer coordinates, if inside the image.
    pub fn get(&self, u: i64, v: i64) -> Option<T> {
        (u >= 0 && v >= 0 && (u as usize) < self.width && (v as usize) < self.height)
            .then(|| self.at(u as usize, v as usize))
    }
}

impl<T: Copy> Raster<T> {
    /// The pixels inside `r` (which must lie inside the image).
    pub fn crop(&self, r: opencv::core::Rect) -> Raster<T> {
        let (x, y, w, h) = (r.x as usize, r.y as usize, r.width as usize, r.height as usize);
        let data =
            (y..y + h).flat_map(|v| self.data[v * self.width + x..v * self.width + x + w].iter().copied()).collect();
        Raster { width: w, height: h, data }
    }
}

impl Raster<f32> {
    pub fn from_mat(m: &Mat) -> opencv::Result<Self> {
        let mut f = Mat::default();
        m.convert_to(&mut f, CV_32FC1, 1.0, 0.0)?;
        Ok(Raster { width: f.cols() as usize, height: f.rows() as usize, data: f.data_typed::<f32>()?.to_vec() })
    }
}

impl Raster<bool> {
    pub fn from_mat(m: &Mat) -> opencv::Result<Self> {
        let copy;
        let m = if m.is_continuous() {
            m
        } else {
            copy = m.try_clone()?;
            &copy
        };
        Ok(Raster {
            width: m.cols() as usize,
            height: m.rows() as usize,
            data: m.data_typed::<u8>()?.iter().map(|x| *x > 0).collect(),
        })
    }
    /// As an 8-bit mask, 255 where true.
    pub fn to_mat(&self) -> opencv::Result<Mat> {
        let mut m = Mat::new_rows_cols_with_default(self.height as i32, self.width as i32, CV_8UC1, Scalar::all(0.0))?;
        for (d, s) in m.data_bytes_mut()?.iter_mut().zip(&self.data) {
            *d = if *s { 255 } else { 0 };
        }
        Ok(m)
    }
}

/// The values where `mask` holds.
pub fn masked(values: &Raster<f32>, mask: &Raster<bool>) -> Vec<f32> {
    values.data.iter().zip(&mask.data).filter(|(_, m)| **m).map(|(x, _)| *x).collect()
}

/// The median and a robust standard deviation (1.4826 MAD) of `v` (reordered).
pub fn robust_level(v: &mut [f32]) -> Option<(f32, f32)> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let median = *v.select_nth_unstable_by(mid, f32::total_cmp).1;
    let mut dev: Vec<f32> = v.iter().map(|x| (x - median).abs()).collect();
    let mad = *dev.select_nth_unstable_by(mid, f32::total_cmp).1;
    Some((median, 1.4826 * mad))
}

/// The value below which the fraction `q` of `v` (reordered) lie.
pub fn quantile(v: &mut [f32], q: f64) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    Some(*v.select_nth_unstable_by(k, f32::total_cmp).1)
}

/// Least-squares line y = a + b x with standard errors, refitted `passes` times without the points
/// farther than 3 residual standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    pub a: f64,
    pub b: f64,
    /// Points kept and their RMS residual.
    pub n: usize,
    pub rms: f64,
    /// Standard error of the fitted value at the points' mean x, and of the slope.
    pub mean_se: f64,
    pub slope_se: f64,
    pub x_mean: f64,
}

impl LineFit {
    pub fn at(&self, x: f64) -> f64 {
        self.a + self.b * x
    }
    /// Standard error of the fitted value at `x`.
    pub fn se_at(&self, x: f64) -> f64 {
        self.mean_se.hypot(self.slope_se * (x - self.x_mean))
    }
}

pub fn fit_line(points: &[(f64, f64)], passes: usize) -> Option<LineFit> {
    let mut keep: Vec<(f64, f64)> = points.to_vec();
    let mut fit = None;
    for _ in 0..=passes {
        let n = keep.len();
        if n < 3 {
            return fit;
        }
        let nf = n as f64;
        let xm = keep.iter().map(|p| p.0).sum::<f64>() / nf;
        let ym = keep.iter().map(|p| p.1).sum::<f64>() / nf;
        let sxx: f64 = keep.iter().map(|p| (p.0 - xm).powi(2)).sum();
        if sxx <= 0.0 {
            return fit;
        }
        let b = keep.iter().map(|p| (p.0 - xm) * (p.1 - ym)).sum::<f64>() / sxx;
        let a = ym - b * xm;
        let rms = (keep.iter().map(|p| (p.1 - a - b * p.0).powi(2)).sum::<f64>() / (nf - 2.0)).sqrt();
        let f = LineFit { a, b, n, rms, mean_se: rms / nf.sqrt(), slope_se: rms / sxx.sqrt(), x_mean: xm };
        fit = Some(f);
        let before = keep.len();
        keep.retain(|p| (p.1 - f.at(p.0)).abs() <= 3.0 * rms);
        if keep.len() == before {
            break;
        }
    }
    fit
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_fit_drops_outliers_and_reports_its_errors() {
        let mut pts: Vec<(f64, f64)> =
            (0..100).map(|i| (f64::from(i), 2.0 + 0.5 * f64::from(i) + if i % 2 == 0 { 0.1 } else { -0.1 })).collect();
        pts.push((50.0, 100.0));
        let f = fit_line(&pts, 3).unwrap();
        assert_eq!(f.n, 100);
        assert!((f.a - 2.0).abs() < 0.01 && (f.b - 0.5).abs() < 1e-3, "{f:?}");
        assert!((f.rms - 0.1).abs() < 0.01 && f.mean_se < 0.011 && f.slope_se < 1e-3);
    }
}
