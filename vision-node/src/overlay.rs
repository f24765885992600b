//! The debug overlay: the color frame with the board outline, the seven string lines and the
//! thirteen hui drawn where vision found them, as a PNG for the run folder.

use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use crate::{Features, VisionError};

/// The frame's color image with `found` drawn on it (or, when nothing was found, `why` written
/// across it), PNG-encoded.
pub fn draw(color_png: &[u8], found: Result<&Features, &str>) -> Result<Vec<u8>, VisionError> {
    let mut img = opencv::imgcodecs::imdecode(&Vector::<u8>::from_slice(color_png), opencv::imgcodecs::IMREAD_COLOR)?;
    let px = |(u, v): (f64, f64)| Point::new(u.floor() as i32, v.floor() as i32);
    let (yellow, green, red) = (Scalar::new(0.0, 220.0, 255.0, 0.0), Scalar::new(60.0, 255.0, 60.0, 0.0), Scalar::new(60.0, 60.0, 255.0, 0.0));
    let text = |img: &mut Mat, s: &str, at: Point, color: Scalar| imgproc::put_text(img, s, at, imgproc::FONT_HERSHEY_SIMPLEX, 0.45, color, 1, imgproc::LINE_AA, false);
    match found {
        Ok(f) => {
            let outline: Vector<Point> = f.board.iter().map(|c| px(*c)).collect();
            imgproc::polylines(&mut img, &Vector::<Vector<Point>>::from_iter([outline]), true, yellow, 1, imgproc::LINE_AA, 0)?;
            for (i, line) in f.strings.iter().enumerate() {
                let (a, b) = (line.point(line.major[0]), line.point(line.major[1]));
                imgproc::line(&mut img, px(a), px(b), green, 1, imgproc::LINE_AA, 0)?;
                text(&mut img, &(i + 1).to_string(), px(a) - Point::new(14, -4), green)?;
            }
            for (k, h) in f.hui.iter().enumerate() {
                imgproc::circle(&mut img, px((h.u, h.v)), 5, red, 1, imgproc::LINE_AA, 0)?;
                text(&mut img, &(k + 1).to_string(), px((h.u, h.v)) + Point::new(-6, 20), red)?;
            }
        }
        Err(why) => text(&mut img, why, Point::new(20, 30), red)?,
    }
    let mut png = Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", &img, &mut png, &Vector::new())?;
    Ok(png.to_vec())
}
