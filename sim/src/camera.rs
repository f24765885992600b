//! The overhead RGB-D camera: renders the instrument (its arched, tapering board, strings and
//! hui), the table and, on a rig, an arm in view, from the true instrument pose into a color PNG
//! and a 16-bit depth PNG in millimetres, as the ideal twin's camera or as a real RGB-D sensor
//! sees a real qin (`Look`).

use guqin_core::clock::Stamp;
use guqin_core::geometry::GuqinGeometry;
use guqin_core::geometry::GuqinModel;
use guqin_core::instrument::{HUI_COUNT, STRING_COUNT, StringId};
use guqin_core::protocol::RgbdFrame;
use guqin_core::rig::CameraConfig;
use guqin_core::rng::SeededRng;
use nalgebra::{Isometry3, Point3, Vector3};
use thiserror::Error;

use crate::realism::Realism;

#[derive(Debug, Error)]
pub enum CameraError {
    #[error("png encoding: {0}")]
    Png(#[from] png::EncodingError),
}

/// What the scene and the sensor look like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    /// The board's color; its grain (relative brightness variation along the wood) and its
    /// crackle (old lacquer's cracks across the board: their mean spacing along it, m; 0: none).
    pub board_rgb: [f64; 3],
    pub grain: f64,
    pub crackle_spacing_m: f64,
    /// String diameters of string 1 and string 7 (the others between), m; their color.
    pub string_diameter_m: [f64; 2],
    pub string_rgb: [f64; 3],
    /// Hui radius at hui 1 and 13 and at hui 7 (the others between), m; the pearl's color and
    /// its shimmer (relative variation from hui to hui).
    pub hui_radius_m: [f64; 2],
    pub hui_rgb: [f64; 3],
    pub pearl: f64,
    pub table_rgb: [f64; 3],
    /// The room's lamp on the glossy lacquer: its highlight's strength (0: a matte scene lit
    /// evenly) and the lacquer's shininess (Phong exponent).
    pub gloss: f64,
    pub shininess: f64,
    /// Lighting falls off across the image by up to this fraction.
    pub lighting_spread: f64,
    /// Depth noise at 1 m (growing with the square of the distance, as for time-of-flight and
    /// stereo), mm.
    pub depth_noise_mm_at_1m: f64,
    /// Share of depth pixels lost on the dark lacquer (in patches), in the lamp's highlights,
    /// and at depth edges (where the rest read between the two sides).
    pub dark_holes: f64,
    pub glossy_holes: f64,
    pub edge_holes: f64,
    /// Color noise at mid gray, levels (shot noise: grows with the square root of the level).
    pub color_noise: f64,
    /// The color stream's JPEG quality, or none (lossless).
    pub jpeg_quality: Option<u8>,
    /// An arm reaching over the board from the player's side, where both arms stand.
    pub arm_in_view: bool,
}

impl Look {
    /// The ideal twin's camera: a matte board of one color, strings and hui of one size, even
    /// lighting, every depth pixel read.
    pub fn ideal() -> Self {
        Look {
            board_rgb: [96.0, 52.0, 30.0],
            grain: 0.0,
            crackle_spacing_m: 0.0,
            string_diameter_m: [0.0012; 2],
            string_rgb: [226.0, 214.0, 182.0],
            hui_radius_m: [0.0035; 2],
            hui_rgb: [245.0, 245.0, 240.0],
            pearl: 0.0,
            table_rgb: [70.0, 72.0, 78.0],
            gloss: 0.0,
            shininess: 1.0,
            lighting_spread: 0.15,
            depth_noise_mm_at_1m: 1.0,
            dark_holes: 0.0,
            glossy_holes: 0.0,
            edge_holes: 0.0,
            color_noise: 2.0,
            jpeg_quality: None,
            arm_in_view: false,
        }
    }

    /// A real RGB-D sensor over a real qin (sizes and sources in the twin chapter).
    pub fn lab() -> Self {
        Look {
            // Black-brown lacquer, its wood grain showing through by +-12 %, cracked across
            // every 12 mm or so (the "snake belly" crackle of an old qin).
            board_rgb: [44.0, 29.0, 22.0],
            grain: 0.12,
            crackle_spacing_m: 0.012,
            // Silk strings from about 1.5 mm (string 1) to 0.7 mm (string 7), aged yellowish.
            string_diameter_m: [0.0015, 0.0007],
            string_rgb: [214.0, 196.0, 150.0],
            // Mother-of-pearl hui, largest at hui 7 (9 mm across), 5 mm at the ends.
            hui_radius_m: [0.0025, 0.0045],
            hui_rgb: [236.0, 234.0, 226.0],
            pearl: 0.08,
            // A light wooden lab table.
            table_rgb: [150.0, 136.0, 118.0],
            gloss: 1.0,
            shininess: 30.0,
            lighting_spread: 0.25,
            // RealSense D4xx / Azure Kinect class: 1-2 mm at 1 m; holes on dark and glossy
            // surfaces and at edges, as those sensors' documentation describes them.
            depth_noise_mm_at_1m: 1.5,
            dark_holes: 0.15,
            glossy_holes: 0.7,
            edge_holes: 0.6,
            color_noise: 3.0,
            jpeg_quality: Some(80),
            arm_in_view: true,
        }
    }

    pub fn of(realism: Realism) -> Self {
        match realism {
            Realism::Ideal => Look::ideal(),
            Realism::Lab => Look::lab(),
        }
    }
}

/// A capsule: the segment `a`-`b` (world frame) grown by `radius`.
#[derive(Debug, Clone, Copy)]
struct Capsule {
    a: Point3<f64>,
    b: Point3<f64>,
    radius: f64,
}

const ARM_RGB: [f64; 3] = [178.0, 186.0, 194.0];

/// The imperfections of one camera: its look, the lighting and the arm in view drawn once from
/// the seed, noise for every frame, and strings it does not see (occluded).
pub struct Imaging {
    look: Look,
    lighting: [f64; 3],
    /// The lamp's position (world frame) and the ambient share of the light.
    lamp: Point3<f64>,
    ambient: f64,
    /// Where the arm is over the instrument (guqin frame, metres): the hand's point and its
    /// height above the board.
    hand: (f64, f64, f64),
    texture: u64,
    noise: SeededRng,
    pub hidden: Vec<StringId>,
}

impl Imaging {
    pub fn new(seed: u64, realism: Realism) -> Self {
        Imaging::with_look(seed, Look::of(realism))
    }

    pub fn with_look(seed: u64, look: Look) -> Self {
        let mut light = SeededRng::stream(seed, "lighting");
        let s = look.lighting_spread;
        let lighting = [1.0 + light.symmetric(s / 3.0), light.symmetric(s), light.symmetric(s)];
        // A ceiling lamp 1.6-2.2 m up, anywhere over the table's length and either side.
        let lamp = Point3::new(light.symmetric(0.8) + 0.5, light.symmetric(0.9), 1.6 + light.uniform() * 0.6);
        let ambient = 0.35 + light.uniform() * 0.25;
        let mut arm = SeededRng::stream(seed, "arm in view");
        let hand = (0.25 + arm.uniform() * 0.65, arm.symmetric(0.03), 0.03 + arm.uniform() * 0.05);
        Imaging {
            look,
            lighting,
            lamp,
            ambient,
            hand,
            texture: SeededRng::stream(seed, "lacquer").next_u64(),
            noise: SeededRng::stream(seed, "camera noise"),
            hidden: Vec::new(),
        }
    }

    /// The arm over the board: a hand above (x, y) descending from a forearm that rises
    /// towards the player's side, world frame.
    fn arm(&self, world_from_guqin: &Isometry3<f64>) -> Vec<Capsule> {
        if !self.look.arm_in_view {
            return Vec::new();
        }
        let (x, y, h) = self.hand;
        let p = |x: f64, y: f64, z: f64| world_from_guqin * Point3::new(x, y, z);
        let (hand, wrist, elbow) = (p(x, y, h), p(x + 0.02, y + 0.10, h + 0.06), p(x + 0.08, y + 0.45, h + 0.35));
        vec![Capsule { a: hand, b: wrist, radius: 0.03 }, Capsule { a: wrist, b: elbow, radius: 0.045 }]
    }
}

/// What a ray meets, nearest first.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Table,
    Board,
    Hui,
    String,
    Arm,
}

/// What the camera sees along one ray: the surface's kind, its albedo, its depth along the
/// camera's z, its normal (world frame), and whether a string or hui edge is within a pixel.
#[derive(Debug, Clone, Copy)]
struct Hit {
    kind: Kind,
    albedo: [f64; 3],
    depth: f64,
    normal: Vector3<f64>,
    glossy: bool,
    near_edge: bool,
}

/// The scene in the frames the renderer works in.
struct Scene<'a> {
    model: &'a GuqinModel,
    geometry: &'a GuqinGeometry,
    imaging: &'a Imaging,
    world_from_guqin: Isometry3<f64>,
    arm: Vec<Capsule>,
    string_radius: [f64; STRING_COUNT],
    hui_radius: [f64; HUI_COUNT],
    hui_tint: [[f64; 3]; HUI_COUNT],
}

impl<'a> Scene<'a> {
    fn new(model: &'a GuqinModel, geometry: &'a GuqinGeometry, imaging: &'a Imaging) -> Self {
        let look = &imaging.look;
        let world_from_guqin = geometry.world_from_guqin.iso();
        let mut tint = SeededRng::stream(imaging.texture, "pearl");
        Scene {
            model,
            geometry,
            imaging,
            world_from_guqin,
            arm: imaging.arm(&world_from_guqin),
            string_radius: std::array::from_fn(|i| {
                let t = i as f64 / (STRING_COUNT - 1) as f64;
                (look.string_diameter_m[0] + t * (look.string_diameter_m[1] - look.string_diameter_m[0])) / 2.0
            }),
            hui_radius: std::array::from_fn(|k| {
                let t = 1.0 - (k as f64 - 6.0).abs() / 6.0;
                look.hui_radius_m[0] + t * (look.hui_radius_m[1] - look.hui_radius_m[0])
            }),
            hui_tint: std::array::from_fn(|_| {
                let shift = [tint.symmetric(1.0), tint.symmetric(1.0), tint.symmetric(1.0)];
                std::array::from_fn(|c| look.hui_rgb[c] * (1.0 + look.pearl * shift[c]))
            }),
        }
    }

    /// The nearest surface along the camera ray `o_w + s ray_w` (world) = `o_g + s ray_g`
    /// (guqin frame); `s` is the depth along the camera's z.
    fn trace(&self, o_w: Point3<f64>, ray_w: Vector3<f64>, o_g: Point3<f64>, ray_g: Vector3<f64>) -> Hit {
        let look = &self.imaging.look;
        let mut hit = Hit {
            kind: Kind::Table,
            albedo: look.table_rgb,
            // The table is the world plane z = 0.
            depth: if ray_w.z < 0.0 { -o_w.z / ray_w.z } else { 1e3 },
            normal: Vector3::z(),
            glossy: false,
            near_edge: false,
        };
        if let Some(b) = self.board(o_g, ray_g) {
            hit = b;
        }
        for c in &self.arm {
            if let Some(s) = capsule_hit(c, o_w, ray_w)
                && s < hit.depth
            {
                let p = o_w + ray_w * s;
                let axis = c.b - c.a;
                let t = ((p - c.a).dot(&axis) / axis.norm_squared()).clamp(0.0, 1.0);
                let normal = (p - (c.a + axis * t)).normalize();
                hit = Hit { kind: Kind::Arm, albedo: ARM_RGB, depth: s, normal, glossy: false, near_edge: false };
            }
        }
        hit
    }

    /// The board's top with its hui and the strings over it, where the ray meets it.
    fn board(&self, o: Point3<f64>, ray: Vector3<f64>) -> Option<Hit> {
        let model = self.model;
        // The arched top by fixed-point iteration from the centre line's plane: the arch is
        // shallow against the camera's steep rays.
        let mut s = -o.z / ray.z;
        for _ in 0..4 {
            let p = o + ray * s;
            s = (model.board_top(p.x, p.y) - o.z) / ray.z;
        }
        let p = o + ray * s;
        if s <= 0.0 || !model.on_board(p.x, p.y) {
            return None;
        }
        let w = model.board_width_at(p.x);
        let slope = -model.board_crown * 8.0 * p.y / (w * w);
        let normal_g = Vector3::new(0.0, -slope, 1.0).normalize();
        let mut out = Hit {
            kind: Kind::Board,
            albedo: lacquer(self.imaging.look, self.imaging.texture, p.x, p.y),
            depth: s,
            normal: self.world_from_guqin * normal_g,
            glossy: true,
            near_edge: false,
        };
        for ((c, r), tint) in self.geometry.hui.iter().zip(&self.hui_radius).zip(&self.hui_tint) {
            let d = (c.x - p.x).hypot(c.y - p.y);
            out.near_edge |= (d - r).abs() < EDGE_REACH;
            if d < *r {
                (out.kind, out.albedo) = (Kind::Hui, *tint);
            }
        }
        for ((line, id), r) in self.geometry.strings.iter().zip(StringId::all()).zip(&self.string_radius) {
            if self.imaging.hidden.contains(&id) {
                continue;
            }
            // Closest approach of the ray and the centerline.
            let d = line.longyin - line.yueshan;
            let w0 = o - line.yueshan;
            let (a, b, c, dd, e) = (ray.dot(&ray), ray.dot(&d), d.dot(&d), ray.dot(&w0), d.dot(&w0));
            let den = a * c - b * b;
            let (s, t) = ((b * e - c * dd) / den, (a * e - b * dd) / den);
            let dist = ((o + ray * s) - line.at(t)).norm();
            if t > 0.0 && t < 1.0 && s > 0.0 {
                out.near_edge |= dist < r + EDGE_REACH;
                if dist < *r && s < out.depth {
                    (out.kind, out.albedo, out.depth, out.glossy) =
                        (Kind::String, self.imaging.look.string_rgb, s, false);
                    out.normal = self.world_from_guqin * Vector3::z();
                }
            }
        }
        Some(out)
    }

    /// The light a surface sends to the camera at world point `p`: ambient and diffuse from the
    /// lamp on its albedo, and on glossy lacquer the lamp's highlight; also how strong that is.
    fn shade(&self, hit: &Hit, p: Point3<f64>, camera: Point3<f64>) -> ([f64; 3], f64) {
        let look = &self.imaging.look;
        if look.gloss == 0.0 {
            return (hit.albedo, 0.0);
        }
        let l = (self.imaging.lamp - p).normalize();
        let v = (camera - p).normalize();
        let diffuse = self.imaging.ambient + (1.0 - self.imaging.ambient) * hit.normal.dot(&l).max(0.0);
        let gloss = match hit.kind {
            Kind::Board => look.gloss,
            Kind::Hui => 0.5 * look.gloss,
            _ => 0.0,
        };
        let specular = gloss * hit.normal.dot(&(l + v).normalize()).max(0.0).powf(look.shininess);
        // Lit so that the lacquer sits in the sensor's lower range, as auto-exposure leaves it
        // beside bright strings and a highlight.
        (hit.albedo.map(|a| 1.3 * a * diffuse + 255.0 * specular), specular)
    }
}

/// The lacquer's color at (x, y) on the board: its base color, the grain along the wood, and
/// the cracks across it.
fn lacquer(look: Look, texture: u64, x: f64, y: f64) -> [f64; 3] {
    let mut k = 1.0;
    if look.grain > 0.0 {
        // Grain: long along the board, fine across it.
        k += look.grain * (2.0 * value_noise(texture, x / 0.08, y / 0.0015) - 1.0);
        k += 0.5 * look.grain * (2.0 * value_noise(texture ^ 1, x / 0.02, y / 0.004) - 1.0);
    }
    if look.crackle_spacing_m > 0.0 {
        // A crack across the board every `crackle_spacing_m` or so, wandering as it goes, a few
        // tenths of a millimetre wide and lighter where the lacquer lifts.
        let wander = (value_noise(texture ^ 2, x / 0.05, y / 0.03) - 0.5) * look.crackle_spacing_m;
        let u = (x + wander) / look.crackle_spacing_m;
        let cell = u.floor();
        let jitter = value_noise(texture ^ 3, cell, y / 0.05) * 0.5;
        let d = ((u - cell - jitter).abs() * look.crackle_spacing_m).min(look.crackle_spacing_m);
        if d < 0.0004 && value_noise(texture ^ 4, cell, y / 0.02) > 0.3 {
            k *= 1.35;
        }
    }
    look.board_rgb.map(|c| c * k)
}

/// Smooth value noise in [0, 1) on the integer lattice of (x, y), from `seed`.
fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let lattice = |i: f64, j: f64| {
        let h = (i as i64 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as i64 as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ seed;
        SeededRng::new(h).uniform()
    };
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (smooth(fx), smooth(fy));
    let top = lattice(x0, y0) + sx * (lattice(x0 + 1.0, y0) - lattice(x0, y0));
    let bottom = lattice(x0, y0 + 1.0) + sx * (lattice(x0 + 1.0, y0 + 1.0) - lattice(x0, y0 + 1.0));
    top + sy * (bottom - top)
}

/// The depth along the ray (`s`) at which it enters capsule `c`, if it does.
fn capsule_hit(c: &Capsule, o: Point3<f64>, ray: Vector3<f64>) -> Option<f64> {
    let d = c.b - c.a;
    let w0 = o - c.a;
    let (a, b, cc, dd, e) = (ray.dot(&ray), ray.dot(&d), d.dot(&d), ray.dot(&w0), d.dot(&w0));
    let den = a * cc - b * b;
    let t = ((a * e - b * dd) / den).clamp(0.0, 1.0);
    // The ray's closest approach to the axis point at t, then the entry point.
    let q = c.a + d * t;
    let s = (q - o).dot(&ray) / a;
    let dist = ((o + ray * s) - q).norm();
    (dist < c.radius && s > 0.0).then(|| s - (c.radius * c.radius - dist * dist).sqrt() / a.sqrt())
}

/// Subsamples per pixel side where a string or hui edge crosses the pixel.
const SUPERSAMPLE: usize = 4;
/// A depth pixel reads a string that covers at least this share of it.
const DEPTH_MIN_COVERAGE: f64 = 0.3;
/// A pixel on the board is within this of a string or hui edge, metres (half a pixel diagonal at
/// the board's distance, with margin).
const EDGE_REACH: f64 = 0.0012;
/// Neighbouring depths this far apart are an edge (the board's outline, the arm's), metres: more
/// than a string stands above the board.
const DEPTH_EDGE_M: f64 = 0.02;

/// Renders one frame of the true instrument (`geometry`, with its true pose) in perspective:
/// color integrated over each pixel's area where strings and hui are, shaded by the room's lamp,
/// blurred by the optics, with noise and the stream's compression; depth of the nearest surface
/// that covers enough of the pixel, with noise and the sensor's holes.
pub fn render(
    cam: &CameraConfig,
    model: &GuqinModel,
    geometry: &GuqinGeometry,
    imaging: &mut Imaging,
    t_ns: Stamp,
) -> Result<RgbdFrame, CameraError> {
    let scene = Scene::new(model, geometry, imaging);
    let world_from_cam = cam.pose.iso();
    let guqin_from_cam = scene.world_from_guqin.inverse() * world_from_cam;
    let (o_w, o_g) = (world_from_cam * Point3::origin(), guqin_from_cam * Point3::origin());
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut color = vec![0f64; w * h * 3];
    let mut depth_m = vec![0f64; w * h];
    let mut kind = vec![Kind::Table; w * h];
    let mut highlight = vec![0f64; w * h];
    for v in 0..h {
        for u in 0..w {
            // Rays with unit camera-z component, so the ray parameter is the depth along z_cam.
            let ray = |du: f64, dv: f64| {
                Vector3::new((u as f64 + du - cam.cx) / cam.fx, (v as f64 + dv - cam.cy) / cam.fy, 1.0)
            };
            let at = |r: Vector3<f64>| {
                let hit = scene.trace(o_w, world_from_cam * r, o_g, guqin_from_cam * r);
                let (rgb, spec) = scene.shade(&hit, o_w + (world_from_cam * r) * hit.depth, o_w);
                (hit, rgb, spec)
            };
            let (centre, mut rgb, spec) = at(ray(0.5, 0.5));
            let mut z = centre.depth;
            // A sensor pixel integrates light over its area: where strings and hui, smaller
            // than or close to a pixel, cross it, it is averaged over SUPERSAMPLE^2 points. Its
            // depth is that of the nearest surface covering at least DEPTH_MIN_COVERAGE of it
            // (the strongest return), so a thin string reads in depth where it crosses enough
            // of a pixel.
            if centre.near_edge {
                let n = SUPERSAMPLE as f64;
                let (mut sum, mut string_depths) = ([0.0; 3], Vec::new());
                for i in 0..SUPERSAMPLE {
                    for j in 0..SUPERSAMPLE {
                        let (sub, c, _) = at(ray((i as f64 + 0.5) / n, (j as f64 + 0.5) / n));
                        sum.iter_mut().zip(c).for_each(|(a, b)| *a += b / (n * n));
                        if sub.kind == Kind::String {
                            string_depths.push(sub.depth);
                        }
                    }
                }
                rgb = sum;
                if string_depths.len() as f64 >= DEPTH_MIN_COVERAGE * n * n {
                    z = string_depths.iter().sum::<f64>() / string_depths.len() as f64;
                }
            }
            let i = v * w + u;
            color[i * 3..i * 3 + 3].copy_from_slice(&rgb);
            (depth_m[i], kind[i], highlight[i]) = (z, centre.kind, spec);
        }
    }
    let look = imaging.look;
    let depth = sense_depth(&depth_m, &kind, &highlight, w, h, look, imaging);
    let mut color = develop(&color, w, h, imaging);
    if let Some(q) = look.jpeg_quality {
        color = crate::compression::jpeg_round_trip(&color, w, h, q);
    }
    let depth_be: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    Ok(RgbdFrame {
        t_ns,
        camera: *cam,
        color_png: encode_png(&color, w, h, png::ColorType::Rgb, png::BitDepth::Eight)?,
        depth_png: encode_png(&depth_be, w, h, png::ColorType::Grayscale, png::BitDepth::Sixteen)?,
    })
}

/// What the depth sensor makes of the true depths (metres): noise growing with distance, and
/// holes on the dark lacquer (in patches), in the highlights and at depth edges, where the
/// pixels not lost read between the two sides (flying pixels). Millimetres, 0 = no reading.
fn sense_depth(
    depth_m: &[f64],
    kind: &[Kind],
    highlight: &[f64],
    w: usize,
    h: usize,
    look: Look,
    imaging: &mut Imaging,
) -> Vec<u16> {
    let mut out = vec![0u16; w * h];
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let mut z = depth_m[i];
            let neighbours = [
                (u > 0).then(|| i - 1),
                (u + 1 < w).then(|| i + 1),
                (v > 0).then(|| i - w),
                (v + 1 < h).then(|| i + w),
            ];
            let far = neighbours.into_iter().flatten().map(|j| depth_m[j]).fold(z, f64::max);
            let near_edge =
                far - z > DEPTH_EDGE_M || neighbours.into_iter().flatten().any(|j| z - depth_m[j] > DEPTH_EDGE_M);
            let r = imaging.noise.uniform();
            let lost = if near_edge {
                if r < look.edge_holes {
                    true
                } else {
                    // Between the two sides, by a share drawn from what is left of `r`.
                    let f = (r - look.edge_holes) / (1.0 - look.edge_holes).max(1e-9);
                    let other =
                        neighbours.into_iter().flatten().map(|j| depth_m[j]).find(|d| (d - z).abs() > DEPTH_EDGE_M);
                    if let Some(o) = other {
                        z += f * 0.5 * (o - z);
                    }
                    false
                }
            } else {
                match kind[i] {
                    Kind::Board => {
                        let patch = value_noise(imaging.texture ^ 5, u as f64 / 24.0, v as f64 / 24.0);
                        r < look.dark_holes * 2.0 * patch * patch
                    }
                    Kind::Hui => r < look.glossy_holes * 0.5,
                    _ => false,
                }
            } || (highlight[i] > 0.3 && imaging.noise.uniform() < look.glossy_holes);
            if !lost {
                let sigma = look.depth_noise_mm_at_1m * z * z;
                out[i] = (z * 1000.0 + sigma * imaging.noise.normal()).round().clamp(0.0, 65535.0) as u16;
            }
        }
    }
    out
}

/// What the sensor makes of the scene: 3x3 box blur, lighting falling off across the image,
/// shot noise, clipping.
fn develop(sharp: &[f64], w: usize, h: usize, imaging: &mut Imaging) -> Vec<u8> {
    let [gain, gx, gy] = imaging.lighting;
    let noise = imaging.look.color_noise;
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
                let level = (sum / n * light).max(0.0);
                let x = level + noise * (level / 128.0).sqrt().max(0.5) * imaging.noise.normal();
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

    fn decode(png_bytes: &[u8]) -> (png::OutputInfo, Vec<u8>) {
        let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        (info, buf)
    }

    #[test]
    fn frame_has_the_camera_size_and_sees_the_board_at_its_depth() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let f = render(&rig.camera, &rig.guqin.model, &g, &mut Imaging::new(1, Realism::Ideal), Stamp(5)).unwrap();
        let (info, buf) = decode(&f.depth_png);
        assert_eq!((info.width, info.height), (1280, 720));
        // Beside the strings, 45 px from the image centre across them, the camera sees the board
        // (camera 1.0 m up, board surface at 0.10 m, lower there on its arch); at the centre,
        // string 4 (9 mm higher there).
        let mm_at = |u: usize, v: usize| {
            let i = (v * 1280 + u) * 2;
            f64::from(u16::from_be_bytes([buf[i], buf[i + 1]]))
        };
        let (board, string) = (mm_at(640, 405), mm_at(640, 360));
        let arch_mm = -rig.guqin.model.board_top(0.53, 45.0 * 0.9 / 605.0) * 1e3;
        assert!(arch_mm > 4.0, "{arch_mm}");
        assert!((board - 900.0 - arch_mm).abs() < 4.0, "board at {board} mm");
        assert!((string - 891.0).abs() < 4.0, "string 4 at {string} mm");
        let (info, _) = decode(&f.color_png);
        assert_eq!((info.width, info.height, info.color_type), (1280, 720, png::ColorType::Rgb));
    }

    #[test]
    fn the_lab_camera_loses_depth_on_the_lacquer_and_sees_an_arm_nearer_than_the_board() {
        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        let share = |realism: Realism| {
            let f = render(&rig.camera, &rig.guqin.model, &g, &mut Imaging::new(2, realism), Stamp(0)).unwrap();
            let (_, buf) = decode(&f.depth_png);
            let mm: Vec<u16> = buf.chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect();
            let holes = mm.iter().filter(|d| **d == 0).count() as f64 / mm.len() as f64;
            let arm = mm.iter().filter(|d| **d > 0 && **d < 850).count() as f64 / mm.len() as f64;
            (holes, arm)
        };
        let ((ideal_holes, ideal_arm), (lab_holes, lab_arm)) = (share(Realism::Ideal), share(Realism::Lab));
        assert_eq!((ideal_holes, ideal_arm), (0.0, 0.0));
        assert!(lab_holes > 0.01 && lab_holes < 0.3, "{lab_holes}");
        assert!(lab_arm > 0.01, "{lab_arm}");
    }
}
