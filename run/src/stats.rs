//! The statistics the experiments report: mean and standard deviation, an affine fit.

/// Mean and sample standard deviation; None for no values.
pub fn mean_sd(v: &[f64]) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 { v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    Some((m, var.sqrt()))
}

/// Least squares t_hat = a t_ref + b: (a, b, R^2, residual RMS).
pub fn affine_fit(points: &[(f64, f64)]) -> Option<(f64, f64, f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx == 0.0 || syy == 0.0 {
        return None;
    }
    let a = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
    let b = my - a * mx;
    let ss_res: f64 = points.iter().map(|p| (p.1 - a * p.0 - b).powi(2)).sum();
    Some((a, b, 1.0 - ss_res / syy, (ss_res / n).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_affine_fit_recovers_a_stretch() {
        let pts: Vec<(f64, f64)> = (0..20)
            .map(|i| (f64::from(i) * 0.6, 1.8 * f64::from(i) * 0.6 + 0.25 + if i % 2 == 0 { 0.001 } else { -0.001 }))
            .collect();
        let (a, b, r2, rmse) = affine_fit(&pts).unwrap();
        assert!(
            (a - 1.8).abs() < 1e-3 && (b - 0.25).abs() < 2e-3 && r2 > 0.9999 && (rmse - 0.001).abs() < 2e-4,
            "{a} {b} {r2} {rmse}"
        );
        assert!(affine_fit(&pts[..1]).is_none());
    }
}
