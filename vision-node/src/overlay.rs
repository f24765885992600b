//! The debug overlay: the color frame with the board outline, the seven string lines and the
//! thirteen hui drawn where vision found them, as a PNG for the run folder.

use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use crate::{Located, VisionError};

/// The frame's color image with `found` drawn on it (or, when nothing was found, `why` written
/// across it), PNG-encoded.
pub fn draw(color_png: &[u8], found: Result<&Located, &str>) -> Result<Vec<u8>, VisionError> {
    let mut img = crate::decode_color(color_png)?;
    let px = |(u, v): (f64, f64)| Point::new(u.floor() as i32, v.floor() as i32);
    let (yellow, green, red) =
        (Scalar::new(255.0, 220.0, 0.0, 0.0), Scalar::new(60.0, 255.0, 60.0, 0.0), Scalar::new(255.0, 60.0, 60.0, 0.0));
    let text = |img: &mut Mat, s: &str, at: Point, color: Scalar| {
        imgproc::put_text(img, s, at, imgproc::FONT_HERSHEY_SIMPLEX, 0.45, color, 1, imgproc::LINE_AA, false)
    };
    match found {
        Ok(located) => {
            let f = &located.features;
            if let Some(u) = located.geometry.uncertainty {
                text(&mut img, &u.summary(), Point::new(20, 30), yellow)?;
            }
            let outline: Vector<Point> = f.board.iter().map(|c| px(*c)).collect();
            imgproc::polylines(
                &mut img,
                &Vector::<Vector<Point>>::from_iter([outline]),
                true,
                yellow,
                1,
                imgproc::LINE_AA,
                0,
            )?;
            // Labels at alternate ends, so that 7 px apart they do not overlap.
            for (i, line) in f.strings.iter().enumerate() {
                let (a, b) = (line.point(line.major[0]), line.point(line.major[1]));
                imgproc::line(&mut img, px(a), px(b), green, 1, imgproc::LINE_AA, 0)?;
                let at = if i % 2 == 0 { px(a) - Point::new(14, -4) } else { px(b) + Point::new(4, 4) };
                text(&mut img, &(i + 1).to_string(), at, green)?;
            }
            // Hui numbers beyond the hui, away from the strings.
            let seven = &f.strings[f.strings.len() - 1];
            for (k, h) in f.hui.iter().enumerate().filter_map(|(k, h)| h.map(|h| (k, h))) {
                imgproc::circle(&mut img, px((h.u, h.v)), 5, red, 1, imgproc::LINE_AA, 0)?;
                let away = 16.0 * seven.minor_offset(h.u, h.v).signum();
                let at = if seven.along_u { (h.u - 6.0, h.v + away + 4.0) } else { (h.u + away - 6.0, h.v + 4.0) };
                text(&mut img, &(k + 1).to_string(), px(at), red)?;
            }
        }
        Err(why) => text(&mut img, why, Point::new(20, 30), red)?,
    }
    let mut bgr = Mat::default();
    imgproc::cvt_color(&img, &mut bgr, imgproc::COLOR_RGB2BGR, 0)?;
    let mut png = Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", &bgr, &mut png, &Vector::new())?;
    Ok(png.to_vec())
}
