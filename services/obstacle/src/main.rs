//! `vnav-obstacle`: the obstacle detection service (Ch. 4, Algorithm 3).
//!
//! Subscribes `camera/front/frame` (the latest frame, zero-copy; Gray8 as is,
//! Bgr8/Rgb8 converted to BT.601 luma), `vehicle/state` and `vo/pose` (the
//! speed along the camera axis for the speed-adaptive interval), publishes
//! `obstacle/state` per evaluated frame. Config `deploy/config/obstacle.toml`:
//!
//! ```toml
//! calibration = "deploy/config/front_camera.yaml"  # OpenCV calibration YAML (required)
//! speed_timeout_s = 0.5    # a speed older than this is unknown (the detector assumes 1 m/s)
//! [detector]               # vnav_obstacle::ObstacleConfig, every field optional
//! rule = "speed_adaptive"  # or "seed"
//! ```
//!
//! Frames of another size than the calibration are accepted when they are
//! the calibrated image scaled (same aspect ratio): the intrinsics are
//! rescaled once and the detector rebuilt, with one log line.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use vnav_bus::node::Input;
use vnav_bus::{Event, Flow, Node, clock::monotonic_ns};
use vnav_obstacle::{CameraIntrinsics, Detection, ObstacleConfig, ObstacleDetector, intrinsics_from_yaml};
use vnav_schemas::frame::{LumaWeights, to_gray};
use vnav_schemas::{PixelFormat, topics};
use vnav_schemas::messages::{FreeZones, ObstacleState, OuterPoints, Stamp, VehicleState, VoPose, VoStatus};

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ServiceConfig {
    /// The frontal camera's OpenCV calibration YAML (relative paths from the
    /// working directory, the repository root under the launcher).
    calibration: Option<PathBuf>,
    /// A speed sample older than this (s) no longer counts.
    speed_timeout_s: f64,
    detector: ObstacleConfig,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self { calibration: None, speed_timeout_s: 0.5, detector: ObstacleConfig::default() }
    }
}

/// Speed along the camera axis (m/s) from the vehicle's NED velocity and
/// attitude: the body x axis in NED is (cosθ cosψ, cosθ sinψ, −sinθ).
fn forward_speed_from_state(s: &VehicleState) -> Option<f64> {
    let v = s.local_velocity?;
    let (th, psi) = (s.attitude.pitch, s.attitude.yaw);
    let f = [th.cos() * psi.cos(), th.cos() * psi.sin(), -th.sin()];
    let u = v[0] * f[0] + v[1] * f[1] + v[2] * f[2];
    u.is_finite().then_some(u)
}

/// The latest speed and when it arrived.
#[derive(Default)]
struct Speed {
    value: Option<(f64, u64)>,
}

impl Speed {
    fn set(&mut self, v: Option<f64>) {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            self.value = Some((v, monotonic_ns()));
        }
    }
    fn get(&self, timeout_s: f64) -> Option<f64> {
        self.value.filter(|&(_, t)| (monotonic_ns().saturating_sub(t)) as f64 * 1e-9 <= timeout_s).map(|(v, _)| v)
    }
}

fn px(p: vnav_obstacle::Point2) -> [f32; 2] {
    [p.x as f32, p.y as f32]
}

/// `obstacle/state` of one evaluated frame.
fn to_state(seq: u64, frame_seq: u64, d: &Detection, cam: &CameraIntrinsics) -> ObstacleState {
    ObstacleState {
        stamp: Stamp { seq, stamp_ns: d.stamp_ns },
        frame_seq,
        detected: d.detected,
        cannot_see: d.cannot_see,
        very_close: d.very_close,
        ratio_mkp: d.ratio_mkp,
        ratio_c: d.ratio_c,
        hull_previous: d.hull_previous.iter().copied().map(px).collect(),
        hull_current: d.hull_current.iter().copied().map(px).collect(),
        outer: d.outer.map(|o| OuterPoints { left: px(o.left), right: px(o.right), up: px(o.up), down: px(o.down) }).unwrap_or_default(),
        free_zones: d
            .free_zones
            .map(|z| FreeZones { left: z.tau_l as f32, right: z.tau_r as f32, up: z.tau_u as f32, down: z.tau_d as f32 })
            .unwrap_or_default(),
        image_width: cam.width,
        image_height: cam.height,
        processing_ms: d.processing_ms,
    }
}

/// The service's inputs.
#[derive(Clone, Copy)]
enum In {
    Frame,
    State,
    Pose,
}

fn main() -> Result<()> {
    // The ≤ 10 ms budget is per core, and OpenCV's pool would fight the
    // other services for the drone's cores.
    opencv::core::set_num_threads(1).context("opencv set_num_threads")?;
    let mut node = Node::init("obstacle")?;
    let cfg: ServiceConfig = node.config()?;
    let Some(path) = cfg.calibration.clone() else {
        bail!("obstacle config needs `calibration = \"<frontal camera OpenCV YAML>\"`");
    };
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read the frontal camera calibration {}", path.display()))?;
    let calibrated = intrinsics_from_yaml(&text).with_context(|| format!("bad calibration {}", path.display()))?;
    let mut camera = calibrated;
    let mut detector = ObstacleDetector::new(camera, cfg.detector).context("obstacle detector")?;
    let frames = node.subscribe_frames(&topics::CAMERA_FRONT)?;
    let states = node.subscribe(&topics::VEHICLE_STATE)?;
    let poses = node.subscribe(&topics::VO_POSE)?;
    let out = node.publisher(&topics::OBSTACLE_STATE)?;
    tracing::info!(
        "subscribed; camera {}x{} fx {:.1} (diagonal FOV {:.1}°), ROI {:?}, rule {:?}",
        camera.width,
        camera.height,
        camera.fx,
        camera.diagonal_fov_deg(),
        detector.roi(),
        cfg.detector.rule
    );

    let mut speed = Speed::default();
    let mut gray = Vec::new();
    let mut seq = 0u64;

    node.run(&[(In::Frame, &frames as &dyn Input), (In::State, &states), (In::Pose, &poses)], None, |event, _status| {
        match event {
            Event::Input(In::Frame) => {
                let Some(f) = frames.latest()? else { return Ok(Flow::Continue) };
                let h = *f.header();
                let (w, ht) = (h.width, h.height);
                if (w, ht) != (camera.width, camera.height) {
                    // A downscaling camera ingest: same lens, fewer pixels.
                    camera = calibrated.rescaled(w, ht)?;
                    detector = ObstacleDetector::new(camera, cfg.detector)?;
                    tracing::warn!("frames are {w}x{ht}, calibration {}x{}: intrinsics rescaled", calibrated.width, calibrated.height);
                }
                let (pixels, stride): (&[u8], usize) = match h.format {
                    PixelFormat::Gray8 => (f.pixels(), h.stride as usize),
                    _ => {
                        to_gray(&h, f.pixels(), LumaWeights::BT601_Q8, &mut gray)?;
                        (gray.as_slice(), w as usize)
                    }
                };
                let d = detector.process(pixels, w as usize, ht as usize, stride, h.stamp_ns, speed.get(cfg.speed_timeout_s))?;
                if let Some(d) = d {
                    seq += 1;
                    out.publish(&to_state(seq, h.seq, &d, &camera))?;
                }
            }
            Event::Input(In::State) => {
                while let Some(s) = states.recv()? {
                    speed.set(forward_speed_from_state(&s));
                }
            }
            Event::Input(In::Pose) => {
                while let Some(p) = poses.recv()? {
                    let p: VoPose = p;
                    // Body-frame u is along the frontal camera's axis. A
                    // degraded pose carries V = 0 by Algorithm 1: not a speed.
                    if p.status == VoStatus::Ok {
                        speed.set(Some(p.velocity[0]));
                    }
                }
            }
            Event::Tick => {}
        }
        Ok(Flow::Continue)
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_speed_projects_the_ned_velocity_on_the_body_axis() {
        let mut s = VehicleState::default();
        s.attitude.yaw = std::f64::consts::FRAC_PI_2; // facing east
        s.local_velocity = Some([0.3, 1.2, 0.0]);
        assert!((forward_speed_from_state(&s).unwrap() - 1.2).abs() < 1e-12);
        s.local_velocity = None;
        assert!(forward_speed_from_state(&s).is_none());
    }

    #[test]
    fn bgr_to_gray_uses_bt601_weights() {
        let h = vnav_schemas::FrameHeader::raw(0, 0, vnav_schemas::CameraId::Front, PixelFormat::Bgr8, 2, 1);
        let mut g = Vec::new();
        to_gray(&h, &[255, 0, 0, 0, 0, 255], LumaWeights::BT601_Q8, &mut g).unwrap();
        assert_eq!(g, vec![29, 77]); // pure blue, pure red
    }
}
