//! Where RGB-D frames come from: the twin's (or any camera node's) `vision/frame` queryable, or
//! a frame folder a lab records from its own camera (`guqin_core::frame_folder`).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use guqin_core::frame_folder::{self, FrameFolderError};
use guqin_core::protocol::{BinaryMessage, FrameRequest, RgbdFrame, encode};
use guqin_core::rig::Waited;
use thiserror::Error;
use transport::Bus;

#[derive(Debug, Error)]
pub enum SourceError {
    #[error(transparent)]
    Folder(#[from] FrameFolderError),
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
}

impl FrameSource for FileSource {
    fn frame(&mut self) -> Result<RgbdFrame, SourceError> {
        Ok(frame_folder::read(&self.dir)?)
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
