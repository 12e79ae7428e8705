//! The renderer against reference frames: `tests/data/*.png` are 320x240 frames of the timing
//! world (`vnav_sim::render::timing`) on an ideal sensor, rendered by the plain per-pixel
//! search (every pixel of an obstacle rectangle tries every visible part in turn), which the
//! span sweep of `render/raycast.rs` must reproduce. A changed renderer must still draw the
//! same picture: within 1 grey level per pixel on average, with the obstacles where
//! they were (few values far off).

use std::path::Path;
use std::sync::Arc;

use vnav_sim::render::timing::{timing_pose, timing_scene};
use vnav_sim::render::{CameraConfig, DownCamera, FrontCamera, PhotometricConfig, PixelFormat, Scene, asset_dir};

fn render(scene: &Arc<Scene>, front: bool, format: PixelFormat, frame: usize) -> Vec<u8> {
    let mut cfg = if front { CameraConfig::front_default() } else { CameraConfig::down_default() };
    (cfg.width, cfg.height, cfg.format, cfg.photometric) = (320, 240, format, PhotometricConfig::ideal());
    let mut cam = if front { FrontCamera::new(&cfg, scene.clone()).unwrap().0 } else { DownCamera::new(&cfg, scene.clone()).unwrap().0 };
    let stride = cam.min_stride();
    let mut out = vec![0u8; cam.frame_len(stride)];
    cam.render(&cam.camera_pose(&timing_pose(frame)), &mut out, stride).unwrap();
    out
}

/// The reference as the renderer's bytes (gray, or BGR from the PNG's RGB).
fn reference(name: &str) -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name);
    let img = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    match img {
        image::DynamicImage::ImageLuma8(g) => g.into_raw(),
        other => other.to_rgb8().into_raw().chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]).collect(),
    }
}

#[test]
fn frames_match_the_renderer_before_its_speed_work() {
    let scene = Arc::new(timing_scene(&asset_dir()).unwrap());
    for (name, front, format, frame) in [
        ("front_gray_30.png", true, PixelFormat::Gray8, 30),
        ("front_gray_90.png", true, PixelFormat::Gray8, 90),
        ("front_gray_150.png", true, PixelFormat::Gray8, 150),
        ("front_bgr_30.png", true, PixelFormat::Bgr8, 30),
        ("down_gray_90.png", false, PixelFormat::Gray8, 90),
    ] {
        let (now, then) = (render(&scene, front, format, frame), reference(name));
        assert_eq!(now.len(), then.len(), "{name}");
        let diff: Vec<u32> = now.iter().zip(&then).map(|(a, b)| a.abs_diff(*b) as u32).collect();
        let mean = diff.iter().sum::<u32>() as f64 / diff.len() as f64;
        let far = diff.iter().filter(|d| **d > 16).count() as f64 / diff.len() as f64;
        println!("{name}: mean |difference| {mean:.3} grey levels, {:.3} % of values off by > 16", 100.0 * far);
        assert!(mean <= 1.0, "{name}: mean difference {mean:.3} grey levels");
        assert!(far < 0.005, "{name}: {:.3} % of values off by more than 16 levels", 100.0 * far);
    }
}
