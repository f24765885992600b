//! One RGB-D frame as a folder, what a lab records from its own camera and what the twin's
//! camera writes: `color.png` (8-bit RGB, any PNG colour type), `depth.png` (16-bit grey,
//! millimetres, 0 = no reading) and `camera.json` (the camera's pose in the rig's world frame
//! and its pinhole intrinsics, as the rig's `[camera]` table).

use std::path::Path;

use thiserror::Error;

use crate::clock::Stamp;
use crate::protocol::RgbdFrame;
use crate::rig::CameraConfig;

pub const COLOR: &str = "color.png";
pub const DEPTH: &str = "depth.png";
pub const CAMERA: &str = "camera.json";

#[derive(Debug, Error)]
pub enum FrameFolderError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: not a camera description: {message}")]
    Camera { path: String, message: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FrameFolderError + '_ {
    move |source| FrameFolderError::Io { path: path.display().to_string(), source }
}

/// Reads the frame in `dir` (its stamp is zero: a folder has no performance clock).
pub fn read(dir: &Path) -> Result<RgbdFrame, FrameFolderError> {
    let read = |name: &str| {
        let path = dir.join(name);
        std::fs::read(&path).map_err(io(&path))
    };
    let camera_path = dir.join(CAMERA);
    let camera: CameraConfig = serde_json::from_slice(&read(CAMERA)?)
        .map_err(|e| FrameFolderError::Camera { path: camera_path.display().to_string(), message: e.to_string() })?;
    Ok(RgbdFrame { t_ns: Stamp::default(), camera, color_png: read(COLOR)?, depth_png: read(DEPTH)? })
}

/// Writes `frame` into `dir`, creating it.
pub fn write(dir: &Path, frame: &RgbdFrame) -> Result<(), FrameFolderError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let camera = serde_json::to_vec_pretty(&frame.camera).expect("a camera serialises");
    for (name, bytes) in [(COLOR, &frame.color_png), (DEPTH, &frame.depth_png), (CAMERA, &camera)] {
        let path = dir.join(name);
        std::fs::write(&path, bytes).map_err(io(&path))?;
    }
    Ok(())
}
