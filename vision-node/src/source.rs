//! Where RGB-D frames come from: the twin's (or any camera node's) `vision/frame` queryable, or
//! files a lab records from its own camera. A frame folder holds `color.png` (8-bit RGB),
//! `depth.png` (16-bit, millimetres, 0 = no reading) and `camera.json` (the camera's pose in the
//! rig's world frame and its pinhole intrinsics, as the rig's `[camera]` table).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use guqin_core::clock::Stamp;
use guqin_core::protocol::{BinaryMessage, FrameRequest, RgbdFrame, encode};
use guqin_core::rig::{CameraConfig, Waited};
use thiserror::Error;
use transport::Bus;

#[derive(Debug, Error)]
pub enum SourceError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: not a camera description: {message}")]
    Camera { path: String, message: String },
    #[error("no frame from {key}: {message}")]
    Bus { key: String, message: String },
}

/// A supplier of RGB-D frames (taken on the node's looking thread).
pub trait FrameSource: Send {
    /// The next frame (for a file source, always the same one).
    fn frame(&mut self) -> Result<RgbdFrame, SourceError>;
    /// Where frames come from, for logs.
    fn describe(&self) -> String;
}

/// A recorded frame in a folder (see the module documentation).
pub struct FileSource {
    dir: PathBuf,
}

impl FileSource {
    pub fn new(dir: &Path) -> Self {
        FileSource { dir: dir.to_owned() }
    }

    /// Writes `frame` as a frame folder (what a lab's capture tool produces).
    pub fn write(dir: &Path, frame: &RgbdFrame) -> Result<(), SourceError> {
        let io = |name: &str| {
            let path = dir.join(name);
            move |source| SourceError::Io { path: path.display().to_string(), source }
        };
        std::fs::create_dir_all(dir).map_err(io(""))?;
        std::fs::write(dir.join("color.png"), &frame.color_png).map_err(io("color.png"))?;
        std::fs::write(dir.join("depth.png"), &frame.depth_png).map_err(io("depth.png"))?;
        let camera = serde_json::to_vec_pretty(&frame.camera).expect("a camera serialises");
        std::fs::write(dir.join("camera.json"), camera).map_err(io("camera.json"))
    }
}

impl FrameSource for FileSource {
    fn frame(&mut self) -> Result<RgbdFrame, SourceError> {
        let read = |name: &str| {
            let path = self.dir.join(name);
            std::fs::read(&path).map_err(|source| SourceError::Io { path: path.display().to_string(), source })
        };
        let camera_path = self.dir.join("camera.json");
        let camera: CameraConfig = serde_json::from_slice(&read("camera.json")?)
            .map_err(|e| SourceError::Camera { path: camera_path.display().to_string(), message: e.to_string() })?;
        Ok(RgbdFrame { t_ns: Stamp::default(), camera, color_png: read("color.png")?, depth_png: read("depth.png")? })
    }

    fn describe(&self) -> String {
        format!("frame files in {}", self.dir.display())
    }
}

/// Frames asked of `vision/frame` on the bus.
pub struct BusSource {
    bus: Arc<Bus>,
    timeout: Duration,
}

impl BusSource {
    pub fn new(bus: Arc<Bus>, timeout: Duration) -> Self {
        BusSource { bus, timeout }
    }
}

impl FrameSource for BusSource {
    fn frame(&mut self) -> Result<RgbdFrame, SourceError> {
        let key = self.bus.keys().vision_frame();
        let fail = |message: String| SourceError::Bus { key: key.to_string(), message };
        let asked = std::time::Instant::now();
        let bytes =
            self.bus.query_bytes(&key, encode(&FrameRequest {}), self.timeout).map_err(|e| fail(e.to_string()))?;
        if let Some(slow) = Waited::new("frame_s", self.timeout.as_secs_f64(), asked.elapsed()).slow() {
            tracing::warn!("slow: a camera frame came in {slow}");
        }
        RgbdFrame::from_bytes(&bytes).map_err(|e| fail(e.to_string()))
    }

    fn describe(&self) -> String {
        self.bus.keys().vision_frame().to_string()
    }
}
