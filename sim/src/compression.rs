//! What a camera's color stream loses to JPEG-style compression: YCbCr with its chroma halved
//! each way (4:2:0), 8x8 blocks through the DCT, quantised with the JPEG standard's tables
//! (ITU-T T.81 Annex K) at libjpeg's quality scaling, and back.

/// The standard luminance and chrominance quantisation tables (T.81 K.1, K.2), row-major.
const LUMA: [f64; 64] = [
    16., 11., 10., 16., 24., 40., 51., 61., 12., 12., 14., 19., 26., 58., 60., 55., 14., 13., 16., 24., 40., 57., 69.,
    56., 14., 17., 22., 29., 51., 87., 80., 62., 18., 22., 37., 56., 68., 109., 103., 77., 24., 35., 55., 64., 81.,
    104., 113., 92., 49., 64., 78., 87., 103., 121., 120., 101., 72., 92., 95., 98., 112., 100., 103., 99.,
];
const CHROMA: [f64; 64] = [
    17., 18., 24., 47., 99., 99., 99., 99., 18., 21., 26., 66., 99., 99., 99., 99., 24., 26., 56., 99., 99., 99., 99.,
    99., 47., 66., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99.,
    99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99., 99.,
];

/// libjpeg's scaling of the tables by quality (1-100).
fn scaled(table: &[f64; 64], quality: u8) -> [f64; 64] {
    let q = f64::from(quality.clamp(1, 100));
    let s = if q < 50.0 { 5000.0 / q } else { 200.0 - 2.0 * q };
    table.map(|t| ((t * s + 50.0) / 100.0).floor().clamp(1.0, 255.0))
}

/// The 8-point DCT-II basis, orthonormal: `BASIS[k][n]`.
fn basis() -> [[f64; 8]; 8] {
    std::array::from_fn(|k| {
        let c = if k == 0 { (1.0f64 / 8.0).sqrt() } else { (2.0f64 / 8.0).sqrt() };
        std::array::from_fn(|n| c * (std::f64::consts::PI * (2 * n + 1) as f64 * k as f64 / 16.0).cos())
    })
}

/// One plane (`w` x `h`, values 0-255) through 8x8 DCT blocks quantised by `table`, in place;
/// edge blocks repeat the last row and column.
fn quantise_plane(plane: &mut [f64], w: usize, h: usize, table: &[f64; 64], b: &[[f64; 8]; 8]) {
    for by in (0..h).step_by(8) {
        for bx in (0..w).step_by(8) {
            let mut block = [[0.0; 8]; 8];
            for (y, row) in block.iter_mut().enumerate() {
                for (x, v) in row.iter_mut().enumerate() {
                    *v = plane[(by + y).min(h - 1) * w + (bx + x).min(w - 1)] - 128.0;
                }
            }
            // Rows, then columns; quantise; back the same way.
            let rows: [[f64; 8]; 8] =
                std::array::from_fn(|y| std::array::from_fn(|k| (0..8).map(|n| b[k][n] * block[y][n]).sum()));
            let mut coef: [[f64; 8]; 8] =
                std::array::from_fn(|k| std::array::from_fn(|x| (0..8).map(|n| b[k][n] * rows[n][x]).sum()));
            for (k, row) in coef.iter_mut().enumerate() {
                for (l, c) in row.iter_mut().enumerate() {
                    let q = table[k * 8 + l];
                    *c = (*c / q).round() * q;
                }
            }
            let cols: [[f64; 8]; 8] =
                std::array::from_fn(|y| std::array::from_fn(|x| (0..8).map(|k| b[k][y] * coef[k][x]).sum()));
            for (y, row) in cols.iter().enumerate().filter(|(y, _)| by + y < h) {
                for x in (0..8).filter(|x| bx + x < w) {
                    plane[(by + y) * w + bx + x] = (0..8).map(|k| b[k][x] * row[k]).sum::<f64>() + 128.0;
                }
            }
        }
    }
}

/// An 8-bit RGB image (`w` x `h`) as it comes out of a JPEG round trip at `quality`.
pub fn jpeg_round_trip(rgb: &[u8], w: usize, h: usize, quality: u8) -> Vec<u8> {
    let n = w * h;
    let (mut y, mut cb, mut cr) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for i in 0..n {
        let [r, g, bl] = [0, 1, 2].map(|c| f64::from(rgb[i * 3 + c]));
        y[i] = 0.299 * r + 0.587 * g + 0.114 * bl;
        cb[i] = 128.0 - 0.168_736 * r - 0.331_264 * g + 0.5 * bl;
        cr[i] = 128.0 + 0.5 * r - 0.418_688 * g - 0.081_312 * bl;
    }
    // Chroma at half resolution each way: the mean of every 2x2.
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let half = |full: &[f64]| -> Vec<f64> {
        (0..cw * ch)
            .map(|i| {
                let (cx, cy) = (i % cw * 2, i / cw * 2);
                let px = [(0, 0), (1, 0), (0, 1), (1, 1)]
                    .map(|(dx, dy)| full[(cy + dy).min(h - 1) * w + (cx + dx).min(w - 1)]);
                px.iter().sum::<f64>() / 4.0
            })
            .collect()
    };
    let (mut cb2, mut cr2) = (half(&cb), half(&cr));
    let b = basis();
    quantise_plane(&mut y, w, h, &scaled(&LUMA, quality), &b);
    let chroma = scaled(&CHROMA, quality);
    quantise_plane(&mut cb2, cw, ch, &chroma, &b);
    quantise_plane(&mut cr2, cw, ch, &chroma, &b);
    let mut out = vec![0u8; n * 3];
    for i in 0..n {
        let j = (i / w / 2) * cw + (i % w) / 2;
        let (yy, u, v) = (y[i], cb2[j] - 128.0, cr2[j] - 128.0);
        let rgb = [yy + 1.402 * v, yy - 0.344_136 * u - 0.714_136 * v, yy + 1.772 * u];
        for c in 0..3 {
            out[i * 3 + c] = rgb[c].round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_areas_survive_and_detail_is_lost_more_at_lower_quality() {
        let (w, h) = (32, 16);
        // A flat brown with a one-pixel bright line down column 9.
        let img: Vec<u8> =
            (0..w * h).flat_map(|i| if i % w == 9 { [220u8, 210, 180] } else { [60u8, 40, 30] }).collect();
        let err = |q: u8| {
            let out = jpeg_round_trip(&img, w, h, q);
            let diff = |i: usize| (i32::from(out[i]) - i32::from(img[i])).abs();
            let flat = (0..3).map(|c| diff((5 * w + 28) * 3 + c)).max().unwrap();
            (flat, (0..img.len()).map(diff).sum::<i32>())
        };
        let ((flat90, all90), (flat30, all30)) = (err(90), err(30));
        assert!(flat90 <= 4 && flat30 <= 12, "flat {flat90} {flat30}");
        assert!(all30 > all90 && all90 > 0, "the image's loss at 30 ({all30}) against 90 ({all90})");
    }
}
