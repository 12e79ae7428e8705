//! A worker: one thread's textures, frontal camera and detector, flying the approach
//! encounters and the negative segments (each run seeded from its index alone), and the
//! single-threaded timing pass.

use std::sync::Arc;

use anyhow::Result;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vnav_obstacle::{CameraIntrinsics, Detection, ObstacleConfig, ObstacleDetector, intrinsics_from_yaml};
use vnav_sim::render::{BodyPose, CameraPose, FrontCamera, GroundLayer, MipTexture, Obstacle, Scene, Surface};

use super::rays::zone_truth;
use super::scene::{Geom, Kind, Textures, base_scene, camera_config, make_obstacle, wobble};
use super::score::{Encounter, Scenario};
use super::{END_M, FPS, H, W};

/// A traced frame's expansion against its thresholds: scale, ratio(mkp) (Eq. 4.5) and
/// ratio(C) (Eq. 4.6), each as measured/threshold, and the frame interval.
pub(super) fn trace_ratios(d: &Detection) -> String {
    format!(
        "scale {:.3}/{:.3} mkp {:.3}/{:.3} C {:.3}/{:.3} dt {:.3}",
        d.scale,
        d.thresholds.c.sqrt(),
        d.ratio_mkp,
        d.thresholds.mkp,
        d.ratio_c,
        d.thresholds.c,
        d.interval_s
    )
}

pub(super) struct Worker {
    pub(super) tx: Textures,
    pub(super) cam: FrontCamera,
    pub(super) intr: CameraIntrinsics,
    pub(super) buf: Vec<u8>,
}

impl Worker {
    pub(super) fn new(seed: u64) -> Result<Self> {
        let tx = Textures::load()?;
        let scene = Arc::new(Scene::new(GroundLayer { texture: tx.grass.clone(), m_per_px: 0.005, origin_ne: [0.0; 2], z: 0.0 }));
        let cam = FrontCamera::new(&camera_config(seed), scene)?;
        // The detector gets the intrinsics the way the service does: from the
        // camera's OpenCV calibration YAML.
        let intr = intrinsics_from_yaml(&cam.to_opencv_yaml())?;
        let buf = vec![0u8; cam.frame_len(cam.min_stride())];
        Ok(Self { tx, cam, intr, buf })
    }

    pub(super) fn detector(&self, cfg: ObstacleConfig) -> Result<ObstacleDetector> {
        Ok(ObstacleDetector::new(self.intr, cfg)?)
    }

    /// A fresh camera for one run (its sensor noise and exposure drift
    /// seeded from the run's own RNG), so run `i` renders the same frames
    /// whichever worker thread takes it and whatever ran before: a failure
    /// can be replayed alone ([`replay`]).
    pub(super) fn fresh_camera(&mut self, r: &mut ChaCha8Rng, scene: Scene) -> Result<()> {
        self.cam = FrontCamera::new(&camera_config(r.random()), Arc::new(scene))?;
        Ok(())
    }

    pub(super) fn render(&mut self, pose: &CameraPose) -> Result<()> {
        let stride = self.cam.min_stride();
        self.cam.render(pose, &mut self.buf, stride)?;
        Ok(())
    }

    /// One approach encounter `i`.
    /// With `trace`, one line per evaluated frame on stderr (see [`replay`]).
    pub(super) fn approach(&mut self, i: u64, seed: u64, cfg: ObstacleConfig, keep: Option<&mut Vec<(u64, Vec<u8>, f64)>>, trace: bool) -> Result<Encounter> {
        let mut r = ChaCha8Rng::seed_from_u64(seed ^ (i.wrapping_mul(0x9E37_79B9_7F4A_7C15)));
        let kind = if i % 10 == 9 { Kind::Textureless } else { Kind::ALL[(i % 5) as usize] };
        let indoor = (i / 10) % 2 == 0;
        let scenario = if (i / 20) % 2 == 0 { Scenario::Flight } else { Scenario::Hover };
        let speed = r.random_range(0.5..2.0);
        let alt = r.random_range(1.0..1.4);
        let d0 = r.random_range(2.4..3.0);
        let placed = make_obstacle(kind, &mut r, &self.tx, d0, alt);
        let base = base_scene(indoor, &mut r, &self.tx, d0);
        let wob = [r.random_range(0.002..0.012), r.random_range(0.4..1.5), r.random_range(0.002..0.012), r.random_range(0.4..1.5)];
        // Flying forward a multirotor pitches nose down.
        let pitch0 = if scenario == Scenario::Flight { -r.random_range(0.0..4.0f64).to_radians() * speed } else { 0.0 };
        let mut scene = base.clone();
        scene.obstacles.push(placed.obstacle.clone());
        self.fresh_camera(&mut r, scene)?;
        let mut det = self.detector(cfg)?;
        if trace {
            eprintln!("  obstacle surfaces: {}", describe_surfaces(&placed.obstacle, &self.tx));
        }
        let low_texture = self.tx.low_texture(&placed.obstacle);
        let mut e = Encounter { index: i, kind, low_texture, indoor, scenario, speed, first: None, first_body: None, flagged_before_half_m: false, very_close_before_end: false, evaluated: 0, cannot_see: 0, max_scale: 1.0, max_inverse_ttc: 0.0, zones: None, frames: 0 };
        let mut keep = keep;
        let t0_ns = 1_000_000_000u64 + i * 100_000_000_000;
        let mut k = 0u64;
        loop {
            let t = k as f64 / FPS;
            let travelled = speed * t;
            let (cam_x, shift) = match scenario {
                Scenario::Flight => (travelled, 0.0),
                Scenario::Hover => (0.0, travelled),
            };
            // Distance from the camera to the (possibly moved) surface.
            let Some(dist) = placed.geom.in_path(cam_x + shift, alt) else { break };
            // Flight ends at END_M. Hover is scored on the true time to
            // contact (0.5-1.2 s), which at 0.5 m/s is still open at 0.4 m:
            // run on until that window has closed too.
            if dist < END_M && (scenario == Scenario::Flight || dist / speed < 0.5) {
                break;
            }
            if scenario == Scenario::Hover {
                let mut s = base.clone();
                s.obstacles.push(placed.obstacle.translated(Vector3::new(-shift, 0.0, 0.0)));
                self.cam.set_scene(Arc::new(s));
            }
            let (dr, dp) = wobble(t, wob);
            let body = BodyPose::from_euler(Vector3::new(cam_x, 0.0, -alt), dr, pitch0 + dp, 0.0);
            let pose = self.cam.camera_pose(&body);
            self.render(&pose)?;
            let stamp = t0_ns + (t * 1e9).round() as u64;
            let v_in = match scenario {
                Scenario::Flight => Some(speed * (pitch0 + dp).cos()),
                Scenario::Hover => Some(0.0),
            };
            if let Some(kv) = keep.as_deref_mut() {
                kv.push((stamp, self.buf.clone(), v_in.unwrap_or(0.0)));
            }
            let d = det.process(&self.buf, W as usize, H as usize, W as usize, stamp, v_in)?;
            e.frames += 1;
            if let Some(d) = &d
                && trace
            {
                if let Ok(dir) = std::env::var("VNAV_REPLAY_DUMP") {
                    dump_frame(&mut det, &self.buf, d, &format!("{dir}/{i}_{k:03}.png"))?;
                }
                eprintln!(
                    "{k:>4} dist {dist:5.2} ttc {:5.2} det {:<5} cs {:<5} path {:<5} {} kp {}/{} m {} hull {} zones {:?}",
                    dist / speed,
                    d.detected,
                    d.cannot_see,
                    d.in_path,
                    trace_ratios(d),
                    d.keypoints_previous,
                    d.keypoints_current,
                    d.matches,
                    d.hull_points,
                    d.free_zones.map(|z| [z.tau_l.round(), z.tau_r.round(), z.tau_u.round(), z.tau_d.round()]),
                );
            }
            if let Some(d) = d {
                if (d.detected || d.cannot_see) && dist >= 0.5 {
                    e.flagged_before_half_m = true;
                }
                let window_open = match scenario {
                    Scenario::Flight => dist >= 0.5,
                    Scenario::Hover => dist / speed >= 0.5,
                };
                if window_open {
                    e.evaluated += 1;
                    e.cannot_see += usize::from(d.cannot_see);
                    e.max_scale = e.max_scale.max(d.scale);
                    e.max_inverse_ttc = e.max_inverse_ttc.max((d.scale - 1.0) / d.interval_s);
                }
                if d.very_close {
                    e.very_close_before_end = true;
                }
                if d.detected && e.first.is_none() {
                    // Shift the surface distance to the compared-frame midpoint? No:
                    // the decision is taken now, at this frame's distance.
                    e.first_body = Some((dist, dist / speed));
                    let env = placed.geom.in_envelope(cam_x + shift, alt).map_or(dist, |d| d.min(dist));
                    e.first = Some((env, env / speed));
                    // In hover the camera is still and the obstacle came
                    // closer: judge the zones against where it is now.
                    if !matches!(kind, Kind::Wall | Kind::Textureless) {
                        let now = placed.obstacle.translated(Vector3::new(-shift, 0.0, 0.0));
                        e.zones = zone_truth(&d, self.cam.model(), &pose, &now);
                    }
                }
            }
            k += 1;
        }
        Ok(e)
    }

    /// One 4 s negative segment `i`: the number of alarm onsets and frames.
    /// With `trace`, one line per detected frame on stderr.
    pub(super) fn negative(&mut self, i: u64, seed: u64, cfg: ObstacleConfig, trace: bool) -> Result<(&'static str, usize, f64)> {
        let mut r = ChaCha8Rng::seed_from_u64(seed ^ 0xABCD ^ (i.wrapping_mul(0x2545_F491_4F6C_DD1D)));
        let indoor = i % 2 == 0;
        let what = ["passing_beside", "static_hover", "sideways", "open_forward"][(i / 2 % 4) as usize];
        let speed = r.random_range(0.5..2.0);
        let alt = r.random_range(1.0..1.4);
        let duration = 4.0;
        let mut scene = base_scene(indoor, &mut r, &self.tx, if what == "open_forward" { speed * duration + 6.0 } else { 6.0 });
        let kinds = [Kind::Person, Kind::Box, Kind::Pillar, Kind::Tree];
        match what {
            "passing_beside" => {
                // Start 4 m behind, clear the path by ≥ 1 m.
                for side in [-1.0, 1.0] {
                    if r.random_bool(0.7) {
                        let kind = kinds[r.random_range(0..4)];
                        let x = r.random_range(2.0..speed * duration);
                        let mut p = make_obstacle(kind, &mut r, &self.tx, x, alt);
                        let half = match p.geom {
                            Geom::Plane { y0, y1, .. } => (y1 - y0) / 2.0,
                            Geom::Cylinder { r, .. } => r,
                            Geom::Tree { rc, .. } => rc,
                        };
                        p.obstacle = p.obstacle.translated(Vector3::new(0.0, side * (half + r.random_range(1.0..2.0)), 0.0));
                        scene.obstacles.push(p.obstacle);
                    }
                }
            }
            "static_hover" | "sideways" => {
                for _ in 0..r.random_range(1..3) {
                    let kind = kinds[r.random_range(0..4)];
                    let x = r.random_range(1.2..4.0);
                    let p = make_obstacle(kind, &mut r, &self.tx, x, alt);
                    let o = p.obstacle.translated(Vector3::new(0.0, r.random_range(-1.5..1.5), 0.0));
                    scene.obstacles.push(o);
                }
            }
            _ => {}
        }
        let mut det = self.detector(cfg)?;
        let wob = [r.random_range(0.002..0.012), r.random_range(0.4..1.5), r.random_range(0.002..0.012), r.random_range(0.4..1.5)];
        self.fresh_camera(&mut r, scene)?;
        let t0_ns = 5_000_000_000_000_000u64 + i * 100_000_000_000;
        let (mut alarms, mut was) = (0usize, false);
        let n = (duration * FPS) as u64;
        for k in 0..n {
            let t = k as f64 / FPS;
            let (pos, v_fwd, pitch0) = match what {
                "passing_beside" | "open_forward" => (Vector3::new(speed * t, 0.0, -alt), speed, -2f64.to_radians() * speed),
                "sideways" => (Vector3::new(0.0, speed * t - speed * duration / 2.0, -alt), 0.0, 0.0),
                _ => (Vector3::new(0.0, 0.0, -alt), 0.0, 0.0),
            };
            let (dr, dp) = wobble(t, wob);
            let roll0 = if what == "sideways" { 2f64.to_radians() * speed } else { 0.0 };
            let pose = self.cam.camera_pose(&BodyPose::from_euler(pos, roll0 + dr, pitch0 + dp, 0.0));
            self.render(&pose)?;
            let stamp = t0_ns + (t * 1e9).round() as u64;
            if let Some(d) = det.process(&self.buf, W as usize, H as usize, W as usize, stamp, Some(v_fwd))? {
                if d.detected && !was {
                    alarms += 1;
                }
                if d.detected && trace {
                    eprintln!("{k:>4} {what} {} hull {} foe {:?}", trace_ratios(&d), d.hull_points, d.focus_of_expansion);
                }
                was = d.detected;
            }
        }
        Ok((what, alarms, duration))
    }
}

/// The obstacle's surfaces for a trace: texture, mapping and tint, or flat.
pub(super) fn describe_surfaces(o: &Obstacle, tx: &Textures) -> String {
    let name = |t: &Arc<MipTexture>| {
        let all = [("astronaut", &tx.astronaut), ("coffee", &tx.coffee), ("rocket", &tx.rocket), ("chelsea", &tx.chelsea), ("brick", &tx.brick), ("gravel", &tx.gravel), ("grass", &tx.grass)];
        all.iter().find(|(_, a)| Arc::ptr_eq(a, t)).map_or("?", |(n, _)| *n)
    };
    let mut v: Vec<String> = o
        .parts
        .iter()
        .map(|p| match &p.surface {
            Surface::Flat { rgb } => format!("flat {rgb:?}"),
            Surface::Textured { texture, mapping, tint } => format!("{} {mapping:?} tint {:.2}", name(texture), tint[0]),
        })
        .collect();
    v.dedup();
    v.join("; ")
}

/// Replay diagnostics (`VNAV_REPLAY_DUMP=dir`): the frame with the ROI (blue), every
/// current keypoint (green circle of its size) and the chosen surface's hull in the
/// previous (yellow) and current (red) frame.
pub(super) fn dump_frame(det: &mut ObstacleDetector, frame: &[u8], d: &Detection, path: &str) -> Result<()> {
    use opencv::core::{Mat, Point, Scalar, Vector};
    use opencv::prelude::*;
    use opencv::{imgcodecs, imgproc};
    let f = det.extract(frame, W as usize, H as usize, W as usize)?;
    let gray = Mat::new_rows_cols_with_data(H as i32, W as i32, frame)?.try_clone()?;
    let mut img = Mat::default();
    imgproc::cvt_color_def(&gray, &mut img, imgproc::COLOR_GRAY2BGR)?;
    let roi = d.roi;
    imgproc::rectangle_def(&mut img, opencv::core::Rect::new(roi.x as i32, roi.y as i32, roi.width as i32, roi.height as i32), Scalar::new(255.0, 0.0, 0.0, 0.0))?;
    for k in &f.keypoints {
        imgproc::circle_def(&mut img, Point::new(k.x as i32, k.y as i32), (k.size / 2.0).max(1.0) as i32, Scalar::new(0.0, 255.0, 0.0, 0.0))?;
    }
    for (hull, colour) in [(&d.hull_previous, Scalar::new(0.0, 255.0, 255.0, 0.0)), (&d.hull_current, Scalar::new(0.0, 0.0, 255.0, 0.0))] {
        let pts: Vector<Point> = hull.iter().map(|p| Point::new(p.x as i32, p.y as i32)).collect();
        if pts.len() >= 2 {
            let poly: Vector<Vector<Point>> = std::iter::once(pts).collect();
            imgproc::polylines_def(&mut img, &poly, true, colour)?;
        }
    }
    imgcodecs::imwrite_def(path, &img)?;
    imgcodecs::imwrite_def(&path.replace(".png", ".pgm"), &gray)?;
    Ok(())
}

pub(super) fn thread_cpu_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

/// Single-threaded per-frame times over recorded frames: (CPU ms, wall ms).
pub(super) fn time_frames(w: &Worker, cfg: ObstacleConfig, runs: &[Vec<(u64, Vec<u8>, f64)>]) -> Result<(Vec<f64>, Vec<f64>)> {
    let (mut cpu, mut wall) = (Vec::new(), Vec::new());
    for frames in runs {
        let mut det = w.detector(cfg)?;
        for (stamp, img, v) in frames {
            let c0 = thread_cpu_ms();
            let t0 = std::time::Instant::now();
            let _ = det.process(img, W as usize, H as usize, W as usize, *stamp, Some(*v))?;
            wall.push(t0.elapsed().as_secs_f64() * 1e3);
            cpu.push(thread_cpu_ms() - c0);
        }
    }
    Ok((cpu, wall))
}
