//! Vision: RGB-D frames in, instrument geometry out (paper eq. 2-3). The board plane from depth
//! and its outline from color (`board`), the seven strings as sub-pixel ridge lines
//! (`strings`), the thirteen hui as blobs (`hui`), then all of it lifted into the guqin frame
//! with uncertainties (`frame`); `overlay` draws what was found.

pub mod board;
pub mod frame;
pub mod hui;
pub mod overlay;
pub mod raster;
pub mod source;
pub mod strings;

use guqin_core::geometry::GuqinGeometry;
use guqin_core::instrument::{HUI_COUNT, STRING_COUNT};
use guqin_core::protocol::RgbdFrame;
use guqin_core::rig::Rig;
use opencv::core::{Mat, Point, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use thiserror::Error;

use raster::Raster;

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
    #[error("found {found} strings on the board, expected 7")]
    StringCount { found: usize },
    #[error("a string's ridge was lost while refining it")]
    RidgeLost,
    #[error("string line {line} of 7 (counted across the image): too few depth readings above the board to place it")]
    StringHeight { line: usize },
    #[error("found {found} hui beside the strings, expected 13")]
    HuiCount { found: usize },
    #[error("the hui do not fit their fractions of the sounding length (worst by {worst_mm:.1} mm)")]
    HuiFit { worst_mm: f64 },
}

/// What vision found in one frame: the geometry, and the image features it came from.
#[derive(Debug, Clone)]
pub struct Located {
    pub geometry: GuqinGeometry,
    pub features: Features,
}

/// The features in the image, continuous pixel coordinates.
#[derive(Debug, Clone)]
pub struct Features {
    pub board: [(f64, f64); 4],
    pub strings: [strings::ImageLine; STRING_COUNT],
    pub hui: [hui::HuiBlob; HUI_COUNT],
}

/// An image of the camera's size `w` x `h`, decoded.
fn decode(png: &[u8], which: &'static str, flags: i32, w: u32, h: u32) -> Result<Mat, VisionError> {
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
fn millimetres(img: Mat) -> Result<Vec<u16>, VisionError> {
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

/// The white top-hat of one image: what stands out brighter than its surroundings within
/// `size` pixels.
fn top_hat(img: &Mat, size: i32) -> Result<Raster<f32>, VisionError> {
    let mut f = Mat::default();
    img.convert_to(&mut f, opencv::core::CV_32F, 1.0, 0.0)?;
    let kernel = imgproc::get_structuring_element(imgproc::MORPH_ELLIPSE, Size::new(size, size), Point::new(-1, -1))?;
    let mut out = Mat::default();
    imgproc::morphology_ex(&f, &mut out, imgproc::MORPH_TOPHAT, &kernel, Point::new(-1, -1), 1, opencv::core::BORDER_REPLICATE, imgproc::morphology_default_border_value()?)?;
    Ok(Raster::<f32>::from_mat(&out)?)
}

/// Ridges stand this many robust standard deviations above the board's top-hat level.
const RIDGE_SIGMAS: f32 = 6.0;

/// Locates the instrument in `frame`.
pub fn locate(frame: &RgbdFrame, rig: &Rig) -> Result<Located, VisionError> {
    let cam = &frame.camera;
    let color = decode(&frame.color_png, "color", opencv::imgcodecs::IMREAD_COLOR, cam.width, cam.height)?;
    let depth_mm = millimetres(decode(&frame.depth_png, "depth", opencv::imgcodecs::IMREAD_ANYDEPTH, cam.width, cam.height)?)?;
    let plane = board::fit(cam, &depth_mm)?;
    tracing::debug!(inliers = plane.inliers, rms_mm = plane.rms_m * 1e3, "board plane");
    let region = board::region(&color, &plane)?;
    let mut gray = Mat::default();
    imgproc::cvt_color(&color, &mut gray, imgproc::COLOR_BGR2GRAY, 0)?;
    // Strings are thin and warm, hui small and white: one top-hat each, of the gray image and
    // of the blue channel.
    let ridge = top_hat(&gray, 7)?;
    let (level, sigma) = raster::robust_level(&ridge, &region.interior).ok_or(VisionError::StringCount { found: 0 })?;
    let lines = strings::find(&ridge, &region.interior, level + RIDGE_SIGMAS * sigma.max(0.5), region.length_px)?;
    let mut blue = Mat::default();
    opencv::core::extract_channel(&color, &mut blue, 0)?;
    let blobs = hui::find(&top_hat(&blue, 11)?, &region.interior, &lines)?;
    let depth = Raster { width: cam.width as usize, height: cam.height as usize, data: depth_mm };
    let geometry = frame::assemble(cam, &rig.guqin.model, &plane, &depth, &lines, &blobs)?;
    Ok(Located { geometry, features: Features { board: region.corners, strings: lines, hui: blobs } })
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
        locate(&read, &rig).unwrap();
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

    /// Twin frames of perturbed instruments (default perturbations), located and compared with
    /// the truth.
    fn accuracy(seeds: std::ops::Range<u64>) -> Vec<guqin_core::geometry::GeometryAccuracy> {
        let rig = Rig::default_rig().unwrap();
        seeds
            .map(|seed| {
                let world = sim::world::World::new(&rig, &sim::world::WorldConfig { seed, ..Default::default() }).unwrap();
                let truth = world.geometry();
                let frame = sim::camera::render(&rig.camera, &rig.guqin.model, truth, &mut sim::camera::Imaging::new(seed), 0).unwrap();
                let found = locate(&frame, &rig).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
                found.geometry.accuracy(truth)
            })
            .collect()
    }

    #[test]
    fn fifty_perturbed_instruments_are_located_within_the_bounds() {
        let acc = accuracy(0..50);
        for (i, a) in acc.iter().enumerate() {
            eprintln!("seed {i:>2}: strings {:.3} mm rms, hui {:.3} mm max, pose {:.4} deg", a.string_rms_mm, a.hui_max_mm, a.pose_deg);
        }
        let worst = |f: fn(&guqin_core::geometry::GeometryAccuracy) -> f64| acc.iter().map(f).fold(0.0, f64::max);
        let (s, h, p) = (worst(|a| a.string_rms_mm), worst(|a| a.hui_max_mm), worst(|a| a.pose_deg));
        eprintln!("worst over {} seeds: strings {s:.3} mm rms, hui {h:.3} mm, pose {p:.4} deg", acc.len());
        assert!(s <= 0.5 && h <= 1.0 && p <= 0.3, "strings {s} mm, hui {h} mm, pose {p} deg");
    }

    /// A twin frame with something painted over its color image (BGR) in the board's color.
    fn painted(rig: &Rig, paint: impl Fn(&mut Mat, &dyn Fn(nalgebra::Point3<f64>) -> Point)) -> RgbdFrame {
        let frame = twin_frame(rig);
        let mut color = opencv::imgcodecs::imdecode(&Vector::<u8>::from_slice(&frame.color_png), opencv::imgcodecs::IMREAD_COLOR).unwrap();
        let cam_from_world = rig.camera.pose.iso().inverse();
        let world_from_guqin = rig.guqin.pose.iso();
        let project = |p: nalgebra::Point3<f64>| {
            let c = cam_from_world * (world_from_guqin * p);
            Point::new((c.x / c.z * rig.camera.fx + rig.camera.cx) as i32, (c.y / c.z * rig.camera.fy + rig.camera.cy) as i32)
        };
        paint(&mut color, &project);
        let mut png = Vector::<u8>::new();
        opencv::imgcodecs::imencode(".png", &color, &mut png, &Vector::new()).unwrap();
        RgbdFrame { color_png: png.to_vec(), ..frame }
    }

    #[test]
    fn a_frame_with_a_string_hidden_is_refused() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let frame = painted(&rig, |img: &mut Mat, project: &dyn Fn(nalgebra::Point3<f64>) -> Point| {
            let s = g.strings[2];
            let wood = opencv::core::Scalar::new(30.0, 52.0, 96.0, 0.0);
            imgproc::line(img, project(s.yueshan), project(s.longyin), wood, 5, imgproc::LINE_8, 0).unwrap();
        });
        let err = locate(&frame, &rig).unwrap_err();
        assert!(matches!(err, VisionError::StringCount { found: 6 }), "{err}");
    }

    #[test]
    fn a_stray_white_mark_beside_the_hui_is_refused() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let frame = painted(&rig, |img: &mut Mat, project: &dyn Fn(nalgebra::Point3<f64>) -> Point| {
            let between = nalgebra::center(&g.hui[3], &g.hui[4]);
            imgproc::circle(img, project(between), 2, opencv::core::Scalar::all(245.0), -1, imgproc::LINE_8, 0).unwrap();
        });
        let err = locate(&frame, &rig).unwrap_err();
        assert!(matches!(err, VisionError::HuiCount { found: 14 }), "{err}");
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
