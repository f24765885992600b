//! Vision: RGB-D frames in, instrument geometry out. So far a frame must have the camera's size
//! and show a board (a plane nearer than the background, `board`); the strings and hui are not
//! yet measured, so the geometry is still the rig's nominal one.

pub mod board;
pub mod source;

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
    #[error(transparent)]
    Board(#[from] board::BoardError),
}

/// An image of the camera's size `w` x `h`, decoded.
fn decode(png: &[u8], which: &'static str, flags: i32, w: u32, h: u32) -> Result<opencv::core::Mat, VisionError> {
    let img = opencv::imgcodecs::imdecode(&Vector::<u8>::from_slice(png), flags)?;
    if img.empty() {
        return Err(VisionError::Undecodable { which });
    }
    if img.cols() != w as i32 || img.rows() != h as i32 {
        return Err(VisionError::WrongSize { which, got_w: img.cols(), got_h: img.rows(), want_w: w, want_h: h });
    }
    Ok(img)
}

/// A decoded 16-bit depth image as millimetres, row-major.
fn millimetres(img: opencv::core::Mat) -> Result<Vec<u16>, VisionError> {
    if img.typ() != opencv::core::CV_16UC1 {
        return Err(VisionError::Undecodable { which: "depth" });
    }
    let img = if img.is_continuous() { img } else { img.try_clone()? };
    Ok(img.data_typed::<u16>()?.to_vec())
}

/// A 16-bit depth PNG of any size as millimetres, row-major.
pub fn decode_depth(png: &[u8]) -> Result<Vec<u16>, VisionError> {
    let img = opencv::imgcodecs::imdecode(&Vector::<u8>::from_slice(png), opencv::imgcodecs::IMREAD_ANYDEPTH)?;
    if img.empty() {
        return Err(VisionError::Undecodable { which: "depth" });
    }
    millimetres(img)
}

/// The instrument geometry seen in `frame`.
pub fn locate(frame: &RgbdFrame, rig: &Rig) -> Result<GuqinGeometry, VisionError> {
    let (w, h) = (frame.camera.width, frame.camera.height);
    decode(&frame.color_png, "color", opencv::imgcodecs::IMREAD_COLOR, w, h)?;
    let depth = millimetres(decode(&frame.depth_png, "depth", opencv::imgcodecs::IMREAD_ANYDEPTH, w, h)?)?;
    let board = board::fit(&frame.camera, &depth)?;
    tracing::debug!(inliers = board.inliers, rms_mm = board.rms_m * 1e3, "board plane");
    Ok(GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose))
}

#[cfg(test)]
mod tests {
    use super::source::{FileSource, FrameSource, SourceError};
    use super::*;

    fn twin_frame(rig: &Rig) -> RgbdFrame {
        let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        sim::camera::render(&rig.camera, &rig.guqin.model, &geometry, &mut sim::camera::Imaging::new(3), 0).unwrap()
    }

    fn scratch(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("guqin-vision-{}-{tag}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        d
    }

    #[test]
    fn a_frame_folder_reads_back_as_the_frame_written() {
        let rig = Rig::default_rig().unwrap();
        let frame = twin_frame(&rig);
        let dir = scratch("roundtrip");
        FileSource::write(&dir, &frame).unwrap();
        let read = FileSource::new(&dir).frame().unwrap();
        assert_eq!((read.camera, &read.color_png, &read.depth_png), (frame.camera, &frame.color_png, &frame.depth_png));
        assert!(locate(&read, &rig).is_ok());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn bad_frame_folders_are_typed_errors() {
        let rig = Rig::default_rig().unwrap();
        let frame = twin_frame(&rig);
        let dir = scratch("bad");
        FileSource::write(&dir, &frame).unwrap();
        std::fs::remove_file(dir.join("depth.png")).unwrap();
        assert!(matches!(FileSource::new(&dir).frame(), Err(SourceError::Io { path, .. }) if path.ends_with("depth.png")));
        std::fs::write(dir.join("camera.json"), "{\"width\": 1280}").unwrap();
        assert!(matches!(FileSource::new(&dir).frame(), Err(SourceError::Camera { .. })));
        // A depth image of the wrong size against the intrinsics.
        let small = opencv::core::Mat::zeros(360, 640, opencv::core::CV_16UC1).unwrap().to_mat().unwrap();
        let mut png = Vector::<u8>::new();
        opencv::imgcodecs::imencode(".png", &small, &mut png, &Vector::new()).unwrap();
        let wrong = RgbdFrame { depth_png: png.to_vec(), ..frame.clone() };
        let err = locate(&wrong, &rig).unwrap_err();
        assert!(matches!(err, VisionError::WrongSize { which: "depth", got_w: 640, got_h: 360, .. }), "{err}");
        let mut garbled = frame;
        garbled.depth_png.truncate(100);
        assert!(matches!(locate(&garbled, &rig), Err(VisionError::Undecodable { which: "depth" }) | Err(VisionError::OpenCv(_))));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_frame_without_a_guqin_is_refused() {
        let rig = Rig::default_rig().unwrap();
        // The instrument moved out of the camera's view: only the table is seen.
        let mut g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        g.world_from_guqin.xyz[0] += 5.0;
        let frame = sim::camera::render(&rig.camera, &rig.guqin.model, &g, &mut sim::camera::Imaging::new(1), 0).unwrap();
        let err = locate(&frame, &rig).unwrap_err();
        assert!(matches!(err, VisionError::Board(board::BoardError::NotFound(_))), "{err}");
        assert!(err.to_string().starts_with("no board in view"), "{err}");
    }
}
