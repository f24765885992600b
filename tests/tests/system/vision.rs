//! `guqin vision DIR` on frame folders: one the twin's camera wrote (its truth beside it), one
//! with no instrument in view, and one that is not a frame folder.

use std::path::Path;
use std::time::Duration;

use guqin_core::geometry::GuqinGeometry;
use system_tests::{run, tempdir};

fn png(path: &Path, width: u32, height: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) {
    let mut encoder = png::Encoder::new(std::fs::File::create(path).unwrap(), width, height);
    encoder.set_color(color);
    encoder.set_depth(depth);
    encoder.write_header().unwrap().write_image_data(data).unwrap();
}

#[test]
fn a_twin_frame_folder_is_located_and_its_geometry_and_overlay_written() {
    let dir = tempdir("vision-frame");
    let (frame, out) = (dir.join("frame"), dir.join("out"));
    let (o, _) = run("sim-world", &["--seed", "11", "frame", frame.to_str().unwrap()], Duration::from_secs(30));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let truth = frame.join("truth.json");
    let args = ["vision", frame.to_str().unwrap(), "--out", out.to_str().unwrap(), "--truth", truth.to_str().unwrap()];
    let (o, _) = run("guqin", &args, Duration::from_secs(60));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}{}", String::from_utf8_lossy(&o.stderr));
    let found: GuqinGeometry = serde_json::from_slice(&std::fs::read(out.join("geometry.json")).unwrap()).unwrap();
    let truth: GuqinGeometry = serde_json::from_slice(&std::fs::read(truth).unwrap()).unwrap();
    let a = found.accuracy(&truth);
    eprintln!("{stdout}");
    assert!(a.string_rms_mm < 0.5 && a.hui_max_mm < 1.0 && a.pose_deg < 0.3, "{a:?}");
    assert!(stdout.contains(&format!("strings {:.3} mm rms", a.string_rms_mm)), "{stdout}");
    assert!(std::fs::metadata(out.join("vision-overlay.png")).unwrap().len() > 1000);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_folder_with_no_instrument_in_view_or_no_frame_exits_non_zero_saying_why() {
    let dir = tempdir("vision-empty");
    let (frame, out) = (dir.join("frame"), dir.join("out"));
    // The twin's camera description, over an empty table one metre below it.
    let (o, _) = run("sim-world", &["frame", frame.to_str().unwrap()], Duration::from_secs(30));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let camera: serde_json::Value = serde_json::from_slice(&std::fs::read(frame.join("camera.json")).unwrap()).unwrap();
    let (w, h) = (camera["width"].as_u64().unwrap() as u32, camera["height"].as_u64().unwrap() as u32);
    let n = (w * h) as usize;
    let table: Vec<u8> = (0..n).flat_map(|i| [70 + (i % 7) as u8, 72, 78]).collect();
    png(&frame.join("color.png"), w, h, png::ColorType::Rgb, png::BitDepth::Eight, &table);
    let depth: Vec<u8> = (0..n).flat_map(|i| (1000 + (i % 3) as u16).to_be_bytes()).collect();
    png(&frame.join("depth.png"), w, h, png::ColorType::Grayscale, png::BitDepth::Sixteen, &depth);
    let (o, _) =
        run("guqin", &["vision", frame.to_str().unwrap(), "--out", out.to_str().unwrap()], Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("the instrument was not found: no board in view"), "{stderr}");
    assert!(!out.join("geometry.json").exists());
    assert!(out.join("vision-overlay.png").exists(), "the overlay says why");

    let missing = dir.join("no-such-folder");
    let (o, _) = run("guqin", &["vision", missing.to_str().unwrap()], Duration::from_secs(30));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("no-such-folder/camera.json"), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}
