//! The overhead RGB-D camera: renders board, strings and hui from the true instrument pose into
//! a color PNG and a 16-bit depth PNG in millimetres.

use guqin_core::geometry::GuqinGeometry;
use guqin_core::protocol::RgbdFrame;
use guqin_core::geometry::GuqinModel;
use guqin_core::rig::CameraConfig;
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

/// Renders one frame of the true instrument (`geometry`, with its true pose).
pub fn render(
    cam: &CameraConfig,
    model: &GuqinModel,
    geometry: &GuqinGeometry,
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
            depth[i] = (z_cam * 1000.0).round().clamp(0.0, 65535.0) as u16;
        }
    }
    let depth_be: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    Ok(RgbdFrame {
        t_ns,
        camera: *cam,
        color_png: encode_png(&color, w, h, png::ColorType::Rgb, png::BitDepth::Eight)?,
        depth_png: encode_png(&depth_be, w, h, png::ColorType::Grayscale, png::BitDepth::Sixteen)?,
    })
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
