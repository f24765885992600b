//! The overhead RGB-D camera: renders board, strings and hui from the true instrument pose into
//! a color PNG and a 16-bit depth PNG in millimetres.

use guqin_core::clock::Stamp;
use guqin_core::geometry::GuqinGeometry;
use guqin_core::geometry::GuqinModel;
use guqin_core::instrument::StringId;
use guqin_core::protocol::RgbdFrame;
use guqin_core::rig::CameraConfig;
use guqin_core::rng::SeededRng;
use nalgebra::{Point3, Vector3};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum CameraError {
    #[error("png encoding: {0}")]
    Png(#[from] png::EncodingError),
}

const TABLE_RGB: [u8; 3] = [70, 72, 78];
const BOARD_RGB: [u8; 3] = [96, 52, 30];
const STRING_RGB: [u8; 3] = [226, 214, 182];
const HUI_RGB: [u8; 3] = [245, 245, 240];
const STRING_RADIUS: f64 = 0.0006;
const HUI_RADIUS: f64 = 0.0035;

/// Depth noise at 1 m, mm (growing with the square of the distance, as for time-of-flight).
const DEPTH_NOISE_MM_AT_1M: f64 = 1.0;
/// Color noise, levels (0-255).
const COLOR_NOISE: f64 = 2.0;
/// Lighting varies across the image by up to this fraction.
const LIGHTING_SPREAD: f64 = 0.15;

/// The imperfections of one camera: lighting drawn once from the seed, noise for every frame,
/// and strings it does not see (occluded).
pub struct Imaging {
    lighting: [f64; 3],
    noise: SeededRng,
    pub hidden: Vec<StringId>,
}

impl Imaging {
    pub fn new(seed: u64) -> Self {
        let mut light = SeededRng::stream(seed, "lighting");
        let lighting = [
            1.0 + light.symmetric(LIGHTING_SPREAD / 3.0),
            light.symmetric(LIGHTING_SPREAD),
            light.symmetric(LIGHTING_SPREAD),
        ];
        Imaging { lighting, noise: SeededRng::stream(seed, "camera noise"), hidden: Vec::new() }
    }
}

/// Renders one frame of the true instrument (`geometry`, with its true pose) in perspective:
/// color integrated over each pixel's area where strings and hui are, lighting that varies
/// across the image, a 3x3 blur, color noise; depth of the nearest surface that covers enough
/// of the pixel, with noise.
pub fn render(
    cam: &CameraConfig,
    model: &GuqinModel,
    geometry: &GuqinGeometry,
    imaging: &mut Imaging,
    t_ns: Stamp,
) -> Result<RgbdFrame, CameraError> {
    let world_from_cam = cam.pose.iso();
    let guqin_from_cam = geometry.world_from_guqin.iso().inverse() * world_from_cam;
    let (o_w, o_g) = (world_from_cam * Point3::origin(), guqin_from_cam * Point3::origin());
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut color = vec![0f64; w * h * 3];
    let mut depth = vec![0u16; w * h];
    for v in 0..h {
        for u in 0..w {
            let ray = |du: f64, dv: f64| {
                Vector3::new((u as f64 + du - cam.cx) / cam.fx, (v as f64 + dv - cam.cy) / cam.fy, 1.0)
            };
            // Ray with unit camera-z component, so the ray parameter is the depth along z_cam.
            let ray_cam = ray(0.5, 0.5);
            let (ray_w, ray_g) = (world_from_cam * ray_cam, guqin_from_cam * ray_cam);
            // The table is the world plane z = 0.
            let mut z_cam = if ray_w.z < 0.0 { -o_w.z / ray_w.z } else { 0.0 };
            let mut rgb = TABLE_RGB.map(f64::from);
            if let Some(centre) = surface(model, geometry, &imaging.hidden, o_g, ray_g) {
                z_cam = centre.depth;
                rgb = centre.rgb.map(f64::from);
                // A sensor pixel integrates light over its area: where strings and hui, smaller
                // than or close to a pixel, cross it, it is averaged over SUPERSAMPLE^2 points.
                // Its depth is that of the nearest surface covering at least
                // DEPTH_MIN_COVERAGE of it (the strongest return), so a thin string reads in
                // depth where it crosses enough of a pixel.
                if centre.near_edge {
                    let n = SUPERSAMPLE as f64;
                    let (mut sum, mut string_depths) = ([0.0; 3], Vec::new());
                    for i in 0..SUPERSAMPLE {
                        for j in 0..SUPERSAMPLE {
                            let r = guqin_from_cam * ray((i as f64 + 0.5) / n, (j as f64 + 0.5) / n);
                            let sub = surface(model, geometry, &imaging.hidden, o_g, r);
                            let c = sub.as_ref().map_or(TABLE_RGB, |s| s.rgb);
                            sum.iter_mut().zip(c).for_each(|(a, b)| *a += f64::from(b) / (n * n));
                            string_depths.extend(sub.filter(|s| s.string).map(|s| s.depth));
                        }
                    }
                    rgb = sum;
                    if string_depths.len() as f64 >= DEPTH_MIN_COVERAGE * n * n {
                        z_cam = string_depths.iter().sum::<f64>() / string_depths.len() as f64;
                    }
                }
            }
            let i = v * w + u;
            color[i * 3..i * 3 + 3].copy_from_slice(&rgb);
            let sigma = DEPTH_NOISE_MM_AT_1M * z_cam * z_cam;
            depth[i] = (z_cam * 1000.0 + sigma * imaging.noise.normal()).round().clamp(0.0, 65535.0) as u16;
        }
    }
    let color = develop(&color, w, h, imaging);
    let depth_be: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    Ok(RgbdFrame {
        t_ns,
        camera: *cam,
        color_png: encode_png(&color, w, h, png::ColorType::Rgb, png::BitDepth::Eight)?,
        depth_png: encode_png(&depth_be, w, h, png::ColorType::Grayscale, png::BitDepth::Sixteen)?,
    })
}

/// Subsamples per pixel side where a string or hui edge crosses the pixel.
const SUPERSAMPLE: usize = 4;
/// A depth pixel reads a string that covers at least this share of it.
const DEPTH_MIN_COVERAGE: f64 = 0.3;
/// A pixel on the board is within this of a string or hui edge, metres (half a pixel diagonal at
/// the board's distance, with margin).
const EDGE_REACH: f64 = 0.0012;

/// What the camera sees along the ray `o + s ray` (guqin frame; `s` is the depth along the
/// camera's z): a string where the ray passes within its radius of the centerline (in
/// perspective, at the string's height), else the board's top surface with its hui; nothing
/// off the board.
struct Surface {
    rgb: [u8; 3],
    depth: f64,
    string: bool,
    /// Whether a string or hui edge is within a pixel's reach.
    near_edge: bool,
}

fn surface(
    model: &GuqinModel,
    geometry: &GuqinGeometry,
    hidden: &[StringId],
    o: Point3<f64>,
    ray: Vector3<f64>,
) -> Option<Surface> {
    let s = -o.z / ray.z;
    let p = o + ray * s;
    if s <= 0.0 || p.x < model.board_x[0] || p.x > model.board_x[1] || p.y.abs() > model.board_width / 2.0 {
        return None;
    }
    let mut out = Surface { rgb: BOARD_RGB, depth: s, string: false, near_edge: false };
    for c in &geometry.hui {
        let d = (c.x - p.x).hypot(c.y - p.y);
        out.near_edge |= (d - HUI_RADIUS).abs() < EDGE_REACH;
        if d < HUI_RADIUS {
            out.rgb = HUI_RGB;
        }
    }
    for (line, _) in geometry.strings.iter().zip(StringId::all()).filter(|(_, s)| !hidden.contains(s)) {
        // Closest approach of the ray and the centerline.
        let d = line.longyin - line.yueshan;
        let w0 = o - line.yueshan;
        let (a, b, c, dd, e) = (ray.dot(&ray), ray.dot(&d), d.dot(&d), ray.dot(&w0), d.dot(&w0));
        let den = a * c - b * b;
        let (s, t) = ((b * e - c * dd) / den, (a * e - b * dd) / den);
        let r = ((o + ray * s) - line.at(t)).norm();
        if t > 0.0 && t < 1.0 && s > 0.0 {
            out.near_edge |= r < STRING_RADIUS + EDGE_REACH;
            if r < STRING_RADIUS && s < out.depth {
                out.rgb = STRING_RGB;
                out.depth = s;
                out.string = true;
            }
        }
    }
    Some(out)
}

/// What the sensor makes of the scene: 3x3 box blur, lighting gradient, noise.
fn develop(sharp: &[f64], w: usize, h: usize, imaging: &mut Imaging) -> Vec<u8> {
    let [gain, gx, gy] = imaging.lighting;
    let mut out = vec![0u8; sharp.len()];
    for v in 0..h {
        for u in 0..w {
            let light = gain + gx * (u as f64 / w as f64 - 0.5) + gy * (v as f64 / h as f64 - 0.5);
            for c in 0..3 {
                let mut sum = 0.0;
                let mut n = 0.0;
                for dv in v.saturating_sub(1)..=(v + 1).min(h - 1) {
                    for du in u.saturating_sub(1)..=(u + 1).min(w - 1) {
                        sum += sharp[(dv * w + du) * 3 + c];
                        n += 1.0;
                    }
                }
                let x = sum / n * light + COLOR_NOISE * imaging.noise.normal();
                out[(v * w + u) * 3 + c] = x.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

fn encode_png(
    data: &[u8],
    w: usize,
    h: usize,
    color: png::ColorType,
    depth: png::BitDepth,
) -> Result<Vec<u8>, CameraError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(color);
        enc.set_depth(depth);
        enc.set_compression(png::Compression::Fast);
        let mut wr = enc.write_header()?;
        wr.write_image_data(data)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::rig::Rig;

    #[test]
    fn frame_has_the_camera_size_and_sees_the_board_at_its_depth() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let f = render(&rig.camera, &rig.guqin.model, &g, &mut Imaging::new(1), Stamp(5)).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(&f.depth_png));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (1280, 720));
        // Beside the strings, 45 px from the image centre across them, the camera sees the board
        // (camera 1.0 m up, board surface at 0.10 m); at the centre, string 4 (9 mm higher there).
        let mm_at = |u: usize, v: usize| {
            let i = (v * 1280 + u) * 2;
            f64::from(u16::from_be_bytes([buf[i], buf[i + 1]]))
        };
        let (board, string) = (mm_at(640, 405), mm_at(640, 360));
        assert!((board - 900.0).abs() < 4.0, "board at {board} mm");
        assert!((string - 891.0).abs() < 4.0, "string 4 at {string} mm");
        let decoder = png::Decoder::new(std::io::Cursor::new(&f.color_png));
        let info = decoder.read_info().unwrap().info().clone();
        assert_eq!((info.width, info.height, info.color_type), (1280, 720, png::ColorType::Rgb));
    }
}
