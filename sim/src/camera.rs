//! The overhead RGB-D camera: renders board, strings and hui from the true instrument pose into
//! a color PNG and a 16-bit depth PNG in millimetres.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::RgbdFrame;
use guqin_core::geometry::GuqinModel;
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

/// The imperfections of one camera: lighting drawn once from the seed, noise for every frame.
pub struct Imaging {
    lighting: [f64; 3],
    noise: SeededRng,
}

impl Imaging {
    pub fn new(seed: u64) -> Self {
        let mut light = SeededRng::stream(seed, "lighting");
        let lighting = [1.0 + light.symmetric(LIGHTING_SPREAD / 3.0), light.symmetric(LIGHTING_SPREAD), light.symmetric(LIGHTING_SPREAD)];
        Imaging { lighting, noise: SeededRng::stream(seed, "camera noise") }
    }
}

/// Renders one frame of the true instrument (`geometry`, with its true pose): lighting that
/// varies across the image, a 3x3 blur, color noise and depth noise.
pub fn render(
    cam: &CameraConfig,
    model: &GuqinModel,
    geometry: &GuqinGeometry,
    imaging: &mut Imaging,
    t_ns: i64,
) -> Result<RgbdFrame, CameraError> {
    let world_from_cam = cam.pose.iso();
    let guqin_from_cam = geometry.world_from_guqin.iso().inverse() * world_from_cam;
    let (o_w, o_g) = (world_from_cam * Point3::origin(), guqin_from_cam * Point3::origin());
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut color = vec![0u8; w * h * 3];
    let mut depth = vec![0u16; w * h];
    let half_w = model.board_width / 2.0;
    for v in 0..h {
        for u in 0..w {
            // Ray with unit camera-z component, so the ray parameter is the depth along z_cam.
            let ray_cam = Vector3::new((u as f64 + 0.5 - cam.cx) / cam.fx, (v as f64 + 0.5 - cam.cy) / cam.fy, 1.0);
            let (ray_w, ray_g) = (world_from_cam * ray_cam, guqin_from_cam * ray_cam);
            let mut rgb = TABLE_RGB;
            // The table is the world plane z = 0.
            let mut z_cam = if ray_w.z < 0.0 { -o_w.z / ray_w.z } else { 0.0 };
            // The board's top surface is the guqin plane z = 0.
            let s = -o_g.z / ray_g.z;
            let p = o_g + ray_g * s;
            if s > 0.0 && p.x >= model.board_x[0] && p.x <= model.board_x[1] && p.y.abs() <= half_w {
                rgb = BOARD_RGB;
                z_cam = s;
                if geometry.hui.iter().any(|c| (c.x - p.x).hypot(c.y - p.y) < HUI_RADIUS) {
                    rgb = HUI_RGB;
                }
                for line in &geometry.strings {
                    let d = line.longyin - line.yueshan;
                    let t = (p - line.yueshan).dot(&d) / d.norm_squared();
                    let c = line.at(t);
                    if t > 0.0 && t < 1.0 && (c.x - p.x).hypot(c.y - p.y) < STRING_RADIUS {
                        rgb = STRING_RGB;
                        z_cam = (c.z - o_g.z) / ray_g.z;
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

/// What the sensor makes of the scene: 3x3 box blur, lighting gradient, noise.
fn develop(sharp: &[u8], w: usize, h: usize, imaging: &mut Imaging) -> Vec<u8> {
    let [gain, gx, gy] = imaging.lighting;
    let mut out = vec![0u8; sharp.len()];
    for v in 0..h {
        for u in 0..w {
            let light = gain + gx * (u as f64 / w as f64 - 0.5) + gy * (v as f64 / h as f64 - 0.5);
            for c in 0..3 {
                let mut sum = 0u32;
                let mut n = 0u32;
                for dv in v.saturating_sub(1)..=(v + 1).min(h - 1) {
                    for du in u.saturating_sub(1)..=(u + 1).min(w - 1) {
                        sum += u32::from(sharp[(dv * w + du) * 3 + c]);
                        n += 1;
                    }
                }
                let x = f64::from(sum) / f64::from(n) * light + COLOR_NOISE * imaging.noise.normal();
                out[(v * w + u) * 3 + c] = x.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

fn encode_png(data: &[u8], w: usize, h: usize, color: png::ColorType, depth: png::BitDepth) -> Result<Vec<u8>, CameraError> {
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
        let f = render(&rig.camera, &rig.guqin.model, &g, &mut Imaging::new(1), 5).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(&f.depth_png));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (1280, 720));
        // The image centre looks at the board: camera 1.0 m up, board surface at 0.10 m.
        let (cx, cy) = (640usize, 360usize);
        let i = (cy * 1280 + cx) * 2;
        let mm = u16::from_be_bytes([buf[i], buf[i + 1]]);
        assert!((f64::from(mm) - 900.0).abs() < 5.0, "{mm} mm");
        let decoder = png::Decoder::new(std::io::Cursor::new(&f.color_png));
        let info = decoder.read_info().unwrap().info().clone();
        assert_eq!((info.width, info.height, info.color_type), (1280, 720, png::ColorType::Rgb));
    }
}
