//! The renderer's timing run (`vnav bench sim`, `examples/render_frames.rs`): both cameras
//! flying over a textured ground towards a person panel, a box, a pillar, a tree and a wall,
//! one frame per 1/30 s, timed around the render call on this thread.
//!
//! Wall time and on-CPU time (the thread's CPU clock) are both kept: on a shared machine the
//! wall time also counts the time the thread waited for a core, the CPU time does not.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use nalgebra::Vector3;
use vnav_common::stats::rounded_rank_sorted;

use super::camera::BodyPose;
use super::renderer::{CameraConfig, DownCamera, FrontCamera};
use super::scene::Scene;
use super::world::World;
use super::RenderError;

/// The timing world: everything the frontal camera meets on the obstacle benchmark's
/// flights (textured panel, box, pillar and tree, and a wide wall at 20 m behind them).
pub const TIMING_WORLD: &str = r#"
[ground]
texture = "grass.png"
m_per_px = 0.004
[[obstacles]]
kind = "panel"
width = 0.6
height = 1.8
position = [4.0, -0.5, 0.0]
texture = "astronaut.png"
[[obstacles]]
kind = "box"
length = 1.0
width = 1.0
height = 1.0
position = [6.0, 1.5, 0.0]
texture = "coffee.png"
[[obstacles]]
kind = "pillar"
radius = 0.3
height = 3.0
position = [8.0, 0.5, 0.0]
texture = "brick.png"
m_per_px = 0.004
[[obstacles]]
kind = "tree"
height = 4.0
trunk_radius = 0.15
crown_radius = 1.2
position = [12.0, -2.5, 0.0]
texture = "grass.png"
m_per_px = 0.005
tint = [0.55, 0.9, 0.45]
[[obstacles]]
kind = "wall"
width = 20.0
height = 4.0
position = [20.0, 0.0, 0.0]
texture = "brick.png"
m_per_px = 0.005
"#;

/// Frames rendered before timing starts (caches, page faults of the buffers).
pub const WARM_UP_FRAMES: usize = 5;

/// [`TIMING_WORLD`] with the textures of `assets`.
pub fn timing_scene(assets: &Path) -> Result<Scene, RenderError> {
    Scene::from_world(&World::from_toml(TIMING_WORLD)?, assets)
}

/// Body pose of frame `i`: flying north at 2 m/s, 30 Hz, about 1.5 m up, with a little
/// wobble in every axis (so consecutive frames differ the way a flight's do).
pub fn timing_pose(i: usize) -> BodyPose {
    let t = i as f64 / 30.0;
    BodyPose::from_euler(
        Vector3::new(2.0 * t, 0.3 * (0.5 * t).sin(), -1.5 - 0.2 * (0.3 * t).sin()),
        0.03 * (1.1 * t).sin(),
        -0.05 + 0.02 * (0.7 * t).cos(),
        0.1 * (0.2 * t).sin(),
    )
}

/// Per-frame times (ms) of one camera and size, sorted ascending.
#[derive(Debug, Clone, Default)]
pub struct FrameTimes {
    pub wall_ms: Vec<f64>,
    pub cpu_ms: Vec<f64>,
    /// Mean pixels ray cast per frame (obstacle rectangles).
    pub ray_cast_pixels: f64,
}

impl FrameTimes {
    /// Percentile `p` (0..=1) of the sorted wall times: the value at rank round((n−1)·p);
    /// NaN when empty.
    pub fn wall_p(&self, p: f64) -> f64 {
        rounded_rank_sorted(&self.wall_ms, p)
    }
    pub fn cpu_p(&self, p: f64) -> f64 {
        rounded_rank_sorted(&self.cpu_ms, p)
    }
}

/// Time this thread has spent on a CPU (ns): CLOCK_THREAD_CPUTIME_ID.
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime only writes into the struct we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Renders `frames` frames (after [`WARM_UP_FRAMES`]) of the camera preset (`front` or
/// downward) resized to `width` x `height` along [`timing_pose`], and times each.
pub fn time_camera(scene: &Arc<Scene>, front: bool, width: u32, height: u32, frames: usize) -> Result<FrameTimes, RenderError> {
    let mut cfg = if front { CameraConfig::front_default() } else { CameraConfig::down_default() };
    cfg.width = width;
    cfg.height = height;
    let mut cam = if front { FrontCamera::new(&cfg, scene.clone())?.0 } else { DownCamera::new(&cfg, scene.clone())?.0 };
    let stride = cam.min_stride();
    let mut out = vec![0u8; cam.frame_len(stride)];
    let mut t = FrameTimes { wall_ms: Vec::with_capacity(frames), cpu_ms: Vec::with_capacity(frames), ray_cast_pixels: 0.0 };
    let mut cast = 0usize;
    for i in 0..frames + WARM_UP_FRAMES {
        let pose = cam.camera_pose(&timing_pose(i));
        let (t0, c0) = (Instant::now(), thread_cpu_ns());
        let stats = cam.render(&pose, &mut out, stride)?;
        let (dw, dc) = (t0.elapsed().as_secs_f64() * 1e3, thread_cpu_ns().saturating_sub(c0) as f64 * 1e-6);
        if i >= WARM_UP_FRAMES {
            t.wall_ms.push(dw);
            t.cpu_ms.push(dc);
            cast += stats.ray_cast_pixels;
        }
    }
    std::hint::black_box(&out);
    t.wall_ms.sort_by(f64::total_cmp);
    t.cpu_ms.sort_by(f64::total_cmp);
    t.ray_cast_pixels = cast as f64 / frames.max(1) as f64;
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_is_the_rounded_rank() {
        let t = FrameTimes { wall_ms: vec![1.0, 2.0, 3.0, 4.0, 5.0], cpu_ms: vec![], ray_cast_pixels: 0.0 };
        assert_eq!((t.wall_p(0.5), t.wall_p(0.99), t.wall_p(0.0)), (3.0, 5.0, 1.0));
        assert!(t.cpu_p(0.5).is_nan());
    }

    #[test]
    fn times_every_frame_of_a_small_camera() {
        let scene = Arc::new(timing_scene(&super::super::asset_dir()).unwrap());
        let t = time_camera(&scene, true, 64, 48, 3).unwrap();
        assert_eq!((t.wall_ms.len(), t.cpu_ms.len()), (3, 3));
        assert!(t.wall_ms.iter().all(|m| *m > 0.0) && t.wall_ms.windows(2).all(|w| w[0] <= w[1]));
        // The frontal camera looks at the obstacles: some pixels are ray cast.
        assert!(t.ray_cast_pixels > 0.0);
    }
}
