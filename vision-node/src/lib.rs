//! Vision: RGB-D frames in, instrument geometry out (paper eq. 2-3). The board plane from depth
//! and its outline from color (`board`), the seven strings as sub-pixel ridge lines
//! (`strings`), the thirteen hui as blobs (`hui`), then all of it lifted into the guqin frame
//! with uncertainties (`frame`); `overlay` draws what was found.

pub mod board;
pub mod frame;
pub mod hui;
pub mod node;
pub mod overlay;
pub mod raster;
pub mod source;
pub mod strings;

use guqin_core::geometry::GuqinGeometry;
use guqin_core::instrument::{HUI_COUNT, STRING_COUNT};
use guqin_core::protocol::RgbdFrame;
use guqin_core::rig::Rig;
use opencv::core::{Mat, Point, Size};
use opencv::imgproc;
use opencv::prelude::*;
use thiserror::Error;

use raster::Raster;

#[derive(Debug, Error)]
pub enum VisionError {
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("{which} image does not decode: {reason}")]
    Undecodable { which: &'static str, reason: String },
    #[error("{which} image is {got_w}x{got_h}, the camera says {want_w}x{want_h}")]
    WrongSize { which: &'static str, got_w: i32, got_h: i32, want_w: u32, want_h: u32 },
    #[error(transparent)]
    Board(#[from] board::BoardError),
    #[error("found {found} strings on the board, expected 7")]
    StringCount { found: usize },
    #[error("a string's ridge was lost while refining it")]
    RidgeLost,
    #[error("string {string}: too few depth readings above the board to place it")]
    StringHeight { string: usize },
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
    /// String 1 first.
    pub strings: [strings::ImageLine; STRING_COUNT],
    /// Hui 1 first.
    pub hui: [hui::HuiBlob; HUI_COUNT],
}

/// A PNG's pixels as 8-bit (color) or as stored (depth), with its size.
fn decode_png(
    png: &[u8],
    which: &'static str,
    transformations: png::Transformations,
) -> Result<(png::OutputInfo, Vec<u8>), VisionError> {
    let undecodable = |e: png::DecodingError| VisionError::Undecodable { which, reason: e.to_string() };
    let mut decoder = png::Decoder::new(std::io::Cursor::new(png));
    decoder.set_transformations(transformations);
    let mut reader = decoder.read_info().map_err(undecodable)?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(undecodable)?;
    buf.truncate(info.buffer_size());
    Ok((info, buf))
}

/// A color PNG (8 or 16 bit; gray, RGB, with or without alpha) as an 8-bit RGB image.
pub fn decode_color(png: &[u8]) -> Result<Mat, VisionError> {
    let (info, buf) = decode_png(png, "color", png::Transformations::normalize_to_color8())?;
    let rgb: Vec<u8> = match info.color_type {
        png::ColorType::Rgb => buf,
        png::ColorType::Rgba => buf.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        png::ColorType::Grayscale => buf.iter().flat_map(|g| [*g; 3]).collect(),
        png::ColorType::GrayscaleAlpha => buf.chunks_exact(2).flat_map(|p| [p[0]; 3]).collect(),
        png::ColorType::Indexed => {
            return Err(VisionError::Undecodable { which: "color", reason: "palette left unexpanded".into() });
        }
    };
    Ok(Mat::from_slice(&rgb)?.reshape(3, info.height as i32)?.try_clone()?)
}

/// A 16-bit grayscale depth PNG as millimetres.
pub fn decode_depth(png: &[u8]) -> Result<Raster<u16>, VisionError> {
    let (info, buf) = decode_png(png, "depth", png::Transformations::IDENTITY)?;
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
        let reason = format!("{:?} {:?}-bit, not 16-bit grayscale millimetres", info.color_type, info.bit_depth as u8);
        return Err(VisionError::Undecodable { which: "depth", reason });
    }
    let data = buf.chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect();
    Ok(Raster { width: info.width as usize, height: info.height as usize, data })
}

/// An error unless an image is `got` = (width, height) where the camera says `want`.
fn check_size(
    which: &'static str,
    got: (usize, usize),
    cam: &guqin_core::rig::CameraConfig,
) -> Result<(), VisionError> {
    if got != (cam.width as usize, cam.height as usize) {
        return Err(VisionError::WrongSize {
            which,
            got_w: got.0 as i32,
            got_h: got.1 as i32,
            want_w: cam.width,
            want_h: cam.height,
        });
    }
    Ok(())
}

/// The white top-hat of the 8-bit `img` (what stands out brighter than its surroundings within
/// a `size` pixels square).
fn top_hat(img: &Mat, size: i32) -> Result<Raster<f32>, VisionError> {
    let kernel = imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(size, size), Point::new(-1, -1))?;
    let mut hat = Mat::default();
    imgproc::morphology_ex(
        img,
        &mut hat,
        imgproc::MORPH_TOPHAT,
        &kernel,
        Point::new(-1, -1),
        1,
        opencv::core::BORDER_REPLICATE,
        imgproc::morphology_default_border_value()?,
    )?;
    Ok(Raster::<f32>::from_mat(&hat)?)
}

/// Ridges stand this many robust standard deviations above the board's top-hat level.
const RIDGE_SIGMAS: f32 = 6.0;

/// Locates the instrument in `frame`.
pub fn locate(frame: &RgbdFrame, rig: &Rig) -> Result<Located, VisionError> {
    let cam = &frame.camera;
    let color = decode_color(&frame.color_png)?;
    check_size("color", (color.cols() as usize, color.rows() as usize), cam)?;
    let depth = decode_depth(&frame.depth_png)?;
    check_size("depth", (depth.width, depth.height), cam)?;
    let plane = board::fit(cam, &depth.data)?;
    tracing::debug!(inliers = plane.inliers, rms_mm = plane.rms_m * 1e3, "board plane");
    // From here on only the board's bounding box: a smaller image from the same camera, its
    // principal point shifted.
    let r = plane.bbox;
    let (du, dv) = (f64::from(r.x), f64::from(r.y));
    let cam = guqin_core::rig::CameraConfig {
        width: r.width as u32,
        height: r.height as u32,
        cx: cam.cx - du,
        cy: cam.cy - dv,
        ..*cam
    };
    let color = Mat::roi(&color, r)?.try_clone()?;
    let depth = depth.crop(r);
    let region = board::region(&color, &plane.mask.crop(r))?;
    let mut gray = Mat::default();
    imgproc::cvt_color(&color, &mut gray, imgproc::COLOR_RGB2GRAY, 0)?;
    // Strings are thin and warm, hui small and white: one top-hat each, of the gray image and
    // of the blue channel.
    let ridge = top_hat(&gray, 7)?;
    let (level, sigma) = raster::robust_level(&mut raster::masked(&ridge, &region.interior))
        .ok_or(VisionError::StringCount { found: 0 })?;
    let mut lines = strings::find(
        &ridge,
        &region.interior,
        level + RIDGE_SIGMAS * sigma.max(0.5),
        region.length_px,
        region.along_u,
    )?;
    let mut blue = Mat::default();
    opencv::core::extract_channel(&color, &mut blue, 2)?;
    let (mut blobs, side) = hui::find(&top_hat(&blue, 11)?, &region.interior, &lines)?;
    // String 7 is the one nearest the hui (the player's side).
    if side < 0.0 {
        lines.reverse();
    }
    let geometry = frame::assemble(&cam, &rig.guqin.model, &plane, &depth, &lines, &mut blobs)?;
    let features = Features {
        board: region.corners.map(|(u, v)| (u + du, v + dv)),
        strings: lines.map(|l| l.shifted(du, dv)),
        hui: blobs.map(|b| hui::HuiBlob { u: b.u + du, v: b.v + dv, ..b }),
    };
    Ok(Located { geometry, features })
}

#[cfg(test)]
mod tests {
    use super::source::{FileSource, FrameSource, SourceError};
    use super::*;
    use guqin_core::clock::Stamp;
    use guqin_core::frame_folder::FrameFolderError;
    use opencv::core::Vector;

    fn twin_frame(rig: &Rig) -> RgbdFrame {
        let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        sim::camera::render(&rig.camera, &rig.guqin.model, &geometry, &mut sim::camera::Imaging::new(3), Stamp(0))
            .unwrap()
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
        guqin_core::frame_folder::write(&dir, &frame).unwrap();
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
        guqin_core::frame_folder::write(&dir, &frame).unwrap();
        std::fs::remove_file(dir.join("depth.png")).unwrap();
        assert!(
            matches!(FileSource::new(&dir).frame(), Err(SourceError::Folder(FrameFolderError::Io { path, .. })) if path.ends_with("depth.png"))
        );
        std::fs::write(dir.join("camera.json"), "{\"width\": 1280}").unwrap();
        assert!(matches!(FileSource::new(&dir).frame(), Err(SourceError::Folder(FrameFolderError::Camera { .. }))));
        // A depth image of the wrong size against the intrinsics.
        let small = opencv::core::Mat::zeros(360, 640, opencv::core::CV_16UC1).unwrap().to_mat().unwrap();
        let mut png = Vector::<u8>::new();
        opencv::imgcodecs::imencode(".png", &small, &mut png, &Vector::new()).unwrap();
        let wrong = RgbdFrame { depth_png: png.to_vec(), ..frame.clone() };
        let err = locate(&wrong, &rig).unwrap_err();
        assert!(matches!(err, VisionError::WrongSize { which: "depth", got_w: 640, got_h: 360, .. }), "{err}");
        let mut garbled = frame;
        garbled.depth_png.truncate(100);
        assert!(matches!(locate(&garbled, &rig), Err(VisionError::Undecodable { which: "depth", .. })));
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Twin frames of perturbed instruments (default perturbations), located and compared with
    /// the truth.
    fn accuracy(seeds: std::ops::Range<u64>) -> Vec<guqin_core::geometry::GeometryAccuracy> {
        let rig = Rig::default_rig().unwrap();
        seeds
            .map(|seed| {
                let world =
                    sim::world::World::new(&rig, &sim::world::WorldConfig { seed, ..Default::default() }).unwrap();
                let truth = world.geometry();
                let frame = sim::camera::render(
                    &rig.camera,
                    &rig.guqin.model,
                    truth,
                    &mut sim::camera::Imaging::new(seed),
                    Stamp(0),
                )
                .unwrap();
                let found = locate(&frame, &rig).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
                found.geometry.accuracy(truth)
            })
            .collect()
    }

    #[test]
    fn fifty_perturbed_instruments_are_located_within_the_bounds() {
        let acc = accuracy(0..50);
        for (i, a) in acc.iter().enumerate() {
            eprintln!(
                "seed {i:>2}: strings {:.3} mm rms, hui {:.3} mm max, pose {:.4} deg",
                a.string_rms_mm, a.hui_max_mm, a.pose_deg
            );
        }
        let worst = |f: fn(&guqin_core::geometry::GeometryAccuracy) -> f64| acc.iter().map(f).fold(0.0, f64::max);
        let (s, h, p) = (worst(|a| a.string_rms_mm), worst(|a| a.hui_max_mm), worst(|a| a.pose_deg));
        eprintln!("worst over {} seeds: strings {s:.3} mm rms, hui {h:.3} mm, pose {p:.4} deg", acc.len());
        assert!(s <= 0.5 && h <= 1.0 && p <= 0.3, "strings {s} mm, hui {h} mm, pose {p} deg");
    }

    /// A twin frame with something painted over its color image (RGB).
    fn painted(rig: &Rig, paint: impl Fn(&mut Mat, &dyn Fn(nalgebra::Point3<f64>) -> Point)) -> RgbdFrame {
        let frame = twin_frame(rig);
        let mut color = decode_color(&frame.color_png).unwrap();
        let cam_from_world = rig.camera.pose.iso().inverse();
        let world_from_guqin = rig.guqin.pose.iso();
        let project = |p: nalgebra::Point3<f64>| {
            let c = cam_from_world * (world_from_guqin * p);
            Point::new(
                (c.x / c.z * rig.camera.fx + rig.camera.cx) as i32,
                (c.y / c.z * rig.camera.fy + rig.camera.cy) as i32,
            )
        };
        paint(&mut color, &project);
        let mut png = Vector::<u8>::new();
        let mut bgr = Mat::default();
        imgproc::cvt_color(&color, &mut bgr, imgproc::COLOR_RGB2BGR, 0).unwrap();
        opencv::imgcodecs::imencode(".png", &bgr, &mut png, &Vector::new()).unwrap();
        RgbdFrame { color_png: png.to_vec(), ..frame }
    }

    #[test]
    fn a_frame_with_a_string_hidden_is_refused() {
        let rig = Rig::default_rig().unwrap();
        let geometry = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let mut imaging = sim::camera::Imaging::new(3);
        imaging.hidden = vec![guqin_core::instrument::StringId::new(3).unwrap()];
        let frame = sim::camera::render(&rig.camera, &rig.guqin.model, &geometry, &mut imaging, Stamp(0)).unwrap();
        let err = locate(&frame, &rig).unwrap_err();
        assert!(matches!(err, VisionError::StringCount { found: 6 }), "{err}");
    }

    #[test]
    fn a_stray_white_mark_beside_the_hui_is_refused() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let frame = painted(&rig, |img: &mut Mat, project: &dyn Fn(nalgebra::Point3<f64>) -> Point| {
            let between = nalgebra::center(&g.hui[3], &g.hui[4]);
            imgproc::circle(img, project(between), 2, opencv::core::Scalar::all(245.0), -1, imgproc::LINE_8, 0)
                .unwrap();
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
        let frame = sim::camera::render(&rig.camera, &rig.guqin.model, &g, &mut sim::camera::Imaging::new(1), Stamp(0))
            .unwrap();
        let err = locate(&frame, &rig).unwrap_err();
        assert!(matches!(err, VisionError::Board(board::BoardError::NotFound(_))), "{err}");
        assert!(err.to_string().starts_with("no board in view"), "{err}");
    }
}
