//! Vision: RGB-D frames in, instrument geometry out (paper eq. 2-3), by fitting the rig's model
//! of the instrument to the evidence of depth, edges and color together: the board's arched top
//! to depth (`board`), the seven strings' pattern across and the thirteen hui along (`search`,
//! over the `model`'s projection), then each string and hui refined where the model puts it
//! (`strings`, `hui`) and all of it lifted into the guqin frame with uncertainties and checked
//! against the model (`frame`); where the evidence does not bear a geometry, a refusal with
//! the reason. `overlay` draws what was found.

pub mod board;
pub mod frame;
pub mod hui;
pub mod model;
pub mod node;
pub mod overlay;
pub mod raster;
pub mod search;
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
    #[error(
        "the strings do not stand out where the model fits them (the weakest {weakest:.1}, one spacing beyond them \
         {beyond:.1}): the pattern may sit a string over"
    )]
    Ambiguous { weakest: f32, beyond: f32 },
    #[error("string {string} is seen over only {seen_percent:.0} % of its length (covered, or lost in a highlight)")]
    StringUnseen { string: usize, seen_percent: f64 },
    #[error("string {string} lies {px:.1} px from where the fitted model puts it")]
    StringOff { string: usize, px: f64 },
    #[error("string {string}: too few depth readings above the board to place it")]
    StringHeight { string: usize },
    #[error(
        "found {found} of the 13 hui where the model puts them, too few or too close together to place the strings' length"
    )]
    HuiCount { found: usize },
    #[error("the hui do not fit their fractions of the sounding length (worst by {worst_mm:.1} mm)")]
    HuiFit { worst_mm: f64 },
    #[error("{what} lies {mm:.1} mm from where the rig's model of the instrument puts it")]
    OffModel { what: String, mm: f64 },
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
    /// The board's outline where the fitted model puts it.
    pub board: [(f64, f64); 4],
    /// String 1 first.
    pub strings: [strings::ImageLine; STRING_COUNT],
    /// Hui 1 first; none where a hui was not found (covered, or in a highlight).
    pub hui: [Option<hui::HuiBlob>; HUI_COUNT],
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

/// Ridges and hui stand this many robust standard deviations above the board's top-hat level.
const RIDGE_SIGMAS: f32 = 5.0;
const SPOT_SIGMAS: f32 = 8.0;
/// Something this far over the board's top (m) covers what is behind it: more than a string
/// stands; and the pixels this close to it (px) are not trusted either (its edge in depth).
const COVER_M: f64 = 0.025;
const COVER_MARGIN_PX: i32 = 5;
/// A pixel this bright (gray) is saturated; an area of them wider than this (px) is a highlight.
const SATURATED: f64 = 248.0;
const HIGHLIGHT_PX: i32 = 9;

/// A morphological operation with a square kernel of side `size`.
fn morphology(src: &Mat, dst: &mut Mat, op: i32, size: i32) -> Result<(), VisionError> {
    let kernel = imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(size, size), Point::new(-1, -1))?;
    imgproc::morphology_ex(
        src,
        dst,
        op,
        &kernel,
        Point::new(-1, -1),
        1,
        opencv::core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    Ok(())
}

/// The image evidence, with the pixels covered by something over the board (from depth at
/// `pose`) or saturated marked unusable.
fn evidence(
    view: &model::View,
    color: &Mat,
    depth: &Raster<u16>,
    pose: &nalgebra::Isometry3<f64>,
) -> Result<model::Evidence, VisionError> {
    let mut gray = Mat::default();
    imgproc::cvt_color(color, &mut gray, imgproc::COLOR_RGB2GRAY, 0)?;
    let g = pose.inverse();
    let (w, h) = (depth.width, depth.height);
    let over: Vec<bool> = (0..w * h)
        .map(|i| {
            let d = depth.data[i];
            d > 0 && {
                let q = g * board::back_project(view.cam, i % w, i / w, f64::from(d) / 1000.0);
                q.z - view.top(q.x, q.y) > COVER_M
            }
        })
        .collect();
    // Saturated areas larger than a hui: the highlights (a hui or a string may saturate alone).
    let mut saturated = Mat::default();
    imgproc::threshold(&gray, &mut saturated, SATURATED, 255.0, imgproc::THRESH_BINARY)?;
    let mut highlight = Mat::default();
    morphology(&saturated, &mut highlight, imgproc::MORPH_OPEN, HIGHLIGHT_PX)?;
    let highlight = Raster::<bool>::from_mat(&highlight)?;
    let mut covered = Mat::default();
    morphology(
        &Raster { width: w, height: h, data: over }.to_mat()?,
        &mut covered,
        imgproc::MORPH_DILATE,
        2 * COVER_MARGIN_PX + 1,
    )?;
    let covered = Raster::<bool>::from_mat(&covered)?;
    let usable = Raster {
        width: w,
        height: h,
        data: covered.data.iter().zip(&highlight.data).map(|(a, b)| !*a && !*b).collect(),
    };
    Ok(model::Evidence { ridge: top_hat(&gray, 7)?, spot: top_hat(&gray, 11)?, usable })
}

/// The robust level and spread of `r` over the usable pixels on the model's board at `pose`.
fn board_level(
    view: &model::View,
    ev: &model::Evidence,
    r: &Raster<f32>,
    pose: &nalgebra::Isometry3<f64>,
) -> Option<(f32, f32)> {
    let mut values = Vec::new();
    for v in (0..r.height).step_by(3) {
        for u in (0..r.width).step_by(3) {
            let q = view.meet(pose, u as f64 + 0.5, v as f64 + 0.5, |x, y| view.top(x, y));
            if ev.usable.at(u, v) && view.model.on_board(q.x, q.y) {
                values.push(r.at(u, v));
            }
        }
    }
    raster::robust_level(&mut values)
}

/// Locates the instrument in `frame`, starting from where the rig places it.
pub fn locate(frame: &RgbdFrame, rig: &Rig) -> Result<Located, VisionError> {
    let cam = &frame.camera;
    let color = decode_color(&frame.color_png)?;
    check_size("color", (color.cols() as usize, color.rows() as usize), cam)?;
    let depth = decode_depth(&frame.depth_png)?;
    check_size("depth", (depth.width, depth.height), cam)?;
    let view = model::View::new(cam, &rig.guqin.model);
    let placed = cam.pose.iso().inverse() * rig.guqin.pose.iso();
    let (reach_m, reach_rad) = (board::PLACEMENT_M, board::PLACEMENT_RAD);
    let untrusted =
        || board::BoardError::NotFound("no pixel of the board can be trusted (covered or saturated)".into());
    // The top's height and tilt, the place in its plane, then both again from there.
    let mut board = board::fit(&view, &depth, &placed)?;
    let mut pose = board.cam_from_guqin;
    let mut reach = (reach_m, reach_rad);
    let mut lit = 0;
    for _ in 0..2 {
        let ev = evidence(&view, &color, &depth, &pose)?;
        pose = search::across(&view, &ev, &pose, reach.0, reach.1)?;
        let (level, sigma) = board_level(&view, &ev, &ev.spot, &pose).ok_or_else(untrusted)?;
        (pose, lit) = search::along(&view, &ev, &pose, reach.0, level + SPOT_SIGMAS * sigma.max(0.5));
        board = board::fit(&view, &depth, &pose)?;
        pose = board.cam_from_guqin;
        reach = (0.004, 0.01);
    }
    tracing::debug!(inliers = board.inliers, rms_mm = board.rms_m * 1e3, share = board.share, lit, "board and model");
    let ev = evidence(&view, &color, &depth, &pose)?;
    let (level, sigma) = board_level(&view, &ev, &ev.ridge, &pose).ok_or_else(untrusted)?;
    let lines = strings::refine_all(&view, &ev, &pose, level + RIDGE_SIGMAS * sigma.max(0.5))?;
    let (level, sigma) = board_level(&view, &ev, &ev.spot, &pose).ok_or_else(untrusted)?;
    let blobs = hui::find(&view, &ev, &pose, level + SPOT_SIGMAS * sigma.max(0.5));
    let geometry = frame::assemble(&view, &board, &depth, &pose, &lines, &blobs)?;
    let corner = |p: &nalgebra::Point3<f64>| view.project(&(pose * p)).unwrap_or((0.0, 0.0));
    let features = Features { board: view.outline().map(|p| corner(&p)), strings: lines, hui: blobs };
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
        sim::camera::render(
            &rig.camera,
            &rig.guqin.model,
            &geometry,
            &mut sim::camera::Imaging::new(3, sim::realism::Realism::Ideal),
            Stamp(0),
        )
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

    /// Twin frames of perturbed instruments (default perturbations) through the camera of
    /// `look`, located and compared with the truth; or why not.
    fn accuracy(
        seeds: std::ops::Range<u64>,
        look: impl Fn(u64) -> sim::camera::Look,
    ) -> Vec<(u64, Result<guqin_core::geometry::GeometryAccuracy, VisionError>)> {
        let rig = Rig::default_rig().unwrap();
        seeds
            .map(|seed| {
                let world =
                    sim::world::World::new(&rig, &sim::world::WorldConfig { seed, ..Default::default() }).unwrap();
                let truth = world.geometry();
                let mut imaging = sim::camera::Imaging::with_look(seed, look(seed));
                let frame = sim::camera::render(&rig.camera, &rig.guqin.model, truth, &mut imaging, Stamp(0)).unwrap();
                (seed, locate(&frame, &rig).map(|found| found.geometry.accuracy(truth)))
            })
            .collect()
    }

    /// Within the bounds vision promises: strings 0.5 mm RMS, hui 1.0 mm, pose 0.3 deg.
    fn within(a: &guqin_core::geometry::GeometryAccuracy) -> bool {
        a.string_rms_mm <= 0.5 && a.hui_max_mm <= 1.0 && a.pose_deg <= 0.3
    }

    /// Prints every seed's figures; returns how many were within the bounds and how many were
    /// refused, and panics on a geometry returned outside them.
    fn tally(
        name: &str,
        results: &[(u64, Result<guqin_core::geometry::GeometryAccuracy, VisionError>)],
    ) -> (usize, usize) {
        let (mut ok, mut refused) = (0, 0);
        for (seed, r) in results {
            match r {
                Ok(a) => {
                    eprintln!(
                        "{name} seed {seed:>4}: strings {:.3} mm rms, hui {:.3} mm max, pose {:.4} deg",
                        a.string_rms_mm, a.hui_max_mm, a.pose_deg
                    );
                    assert!(
                        within(a),
                        "{name} seed {seed}: a geometry outside the bounds returned without a word: {a:?}"
                    );
                    ok += 1;
                }
                Err(e) => {
                    eprintln!("{name} seed {seed:>4}: refused: {e}");
                    refused += 1;
                }
            }
        }
        eprintln!("{name}: {ok} of {} within the bounds, {refused} refused", results.len());
        (ok, refused)
    }

    #[test]
    fn perturbed_instruments_through_the_ideal_camera_are_located_within_the_bounds() {
        let (ok, _) = tally("ideal", &accuracy(0..20, |_| sim::camera::Look::ideal()));
        assert_eq!(ok, 20);
    }

    /// The lab camera over seeds the vision was not tuned on (it was developed on seeds 1-10),
    /// and the same seeds under other lighting: a dimmer room, a stronger lamp on shinier
    /// lacquer, and a lower-quality stream.
    #[test]
    fn perturbed_instruments_through_the_lab_camera_are_located_or_refused_never_wrong() {
        let (ok, _) = tally("lab", &accuracy(1000..1020, |_| sim::camera::Look::lab()));
        assert!(ok >= 19, "{ok} of 20 within the bounds");
        let other = |seed: u64| sim::camera::Look {
            gloss: 1.5,
            shininess: 60.0,
            lighting_spread: 0.35,
            board_rgb: [34.0, 22.0, 17.0],
            jpeg_quality: Some(60 + (seed % 3) as u8 * 10),
            ..sim::camera::Look::lab()
        };
        let (ok, _) = tally("lab, other lighting", &accuracy(2000..2010, other));
        assert!(ok >= 9, "{ok} of 10 within the bounds");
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
        let mut imaging = sim::camera::Imaging::new(3, sim::realism::Realism::Ideal);
        imaging.hidden = vec![guqin_core::instrument::StringId::new(3).unwrap()];
        let frame = sim::camera::render(&rig.camera, &rig.guqin.model, &geometry, &mut imaging, Stamp(0)).unwrap();
        let err = locate(&frame, &rig).unwrap_err();
        assert!(matches!(err, VisionError::StringUnseen { string: 3, .. }), "{err}");
    }

    #[test]
    fn a_stray_white_mark_beside_the_hui_does_not_decide_where_they_are() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let frame = painted(&rig, |img: &mut Mat, project: &dyn Fn(nalgebra::Point3<f64>) -> Point| {
            let between = nalgebra::center(&g.hui[3], &g.hui[4]);
            imgproc::circle(img, project(between), 2, opencv::core::Scalar::all(245.0), -1, imgproc::LINE_8, 0)
                .unwrap();
        });
        let found = locate(&frame, &rig).unwrap();
        assert!(within(&found.geometry.accuracy(&g)), "{:?}", found.geometry.accuracy(&g));
    }

    #[test]
    fn a_frame_without_a_guqin_is_refused() {
        let rig = Rig::default_rig().unwrap();
        // The instrument moved out of the camera's view: only the table is seen.
        let mut g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        g.world_from_guqin.xyz[0] += 5.0;
        let frame = sim::camera::render(
            &rig.camera,
            &rig.guqin.model,
            &g,
            &mut sim::camera::Imaging::new(1, sim::realism::Realism::Ideal),
            Stamp(0),
        )
        .unwrap();
        let err = locate(&frame, &rig).unwrap_err();
        assert!(matches!(err, VisionError::Board(board::BoardError::NotFound(_))), "{err}");
        assert!(err.to_string().starts_with("no board in view"), "{err}");
    }
}
