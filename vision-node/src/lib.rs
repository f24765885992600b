//! Vision: RGB-D frames in, instrument geometry out. This first version checks that a frame of
//! the expected size arrives and publishes the rig's nominal geometry; localisation from the
//! image replaces it.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::RgbdFrame;
use guqin_core::rig::Rig;
use opencv::core::Vector;
use opencv::prelude::*;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum VisionError {
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("{which} image does not decode")]
    Undecodable { which: &'static str },
    #[error("{which} image is {got_w}x{got_h}, the camera says {want_w}x{want_h}")]
    WrongSize { which: &'static str, got_w: i32, got_h: i32, want_w: u32, want_h: u32 },
}

fn check(png: &[u8], which: &'static str, flags: i32, w: u32, h: u32) -> Result<(), VisionError> {
    let img = opencv::imgcodecs::imdecode(&Vector::<u8>::from_slice(png), flags)?;
    if img.empty() {
        return Err(VisionError::Undecodable { which });
    }
    if img.cols() != w as i32 || img.rows() != h as i32 {
        return Err(VisionError::WrongSize { which, got_w: img.cols(), got_h: img.rows(), want_w: w, want_h: h });
    }
    Ok(())
}

/// The instrument geometry seen in `frame`.
pub fn locate(frame: &RgbdFrame, rig: &Rig) -> Result<GuqinGeometry, VisionError> {
    let (w, h) = (frame.camera.width, frame.camera.height);
    check(&frame.color_png, "color", opencv::imgcodecs::IMREAD_COLOR, w, h)?;
    check(&frame.depth_png, "depth", opencv::imgcodecs::IMREAD_ANYDEPTH, w, h)?;
    Ok(GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose))
}
