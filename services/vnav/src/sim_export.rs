//! `vnav sim export <scenario> <folder>`: flies a scenario's mission in the simulator,
//! lock-step and without the bus (the `vnav-sim` library directly), and writes the flight as
//! an EuRoC sequence:
//!
//! ```text
//! <folder>/mav0/cam0/data.csv, data/<t>.png      the rendered camera (down by default)
//! <folder>/mav0/cam0/calib.yaml                  its OpenCV calibration (the simulator's writer)
//! <folder>/mav0/cam0/sensor.yaml                 the same in EuRoC's camera description
//! <folder>/mav0/imu0/data.csv                    IMU samples (body FRD, noise and bias included)
//! <folder>/mav0/state_groundtruth_estimate0/data.csv   true pose, velocity, IMU biases
//! ```
//!
//! so a flight can be shared, replayed by `vnav-camera` (an EuRoC source) and scored by the
//! evaluators. Frames: R = local NED, S = body FRD (see `vnav_camera::euroc`). Timestamps are
//! the simulation clock (ns from the start of the simulation); a frame's stamp is the middle
//! of its exposure (physics runs half an exposure ahead so motion blur sees both ends).
//!
//! The flight: the vehicle starts as the scenario says (`[sim] start_position`: on the
//! ground it is armed and lifted by the first setpoint, in the air it is hovering), flies to
//! the first waypoint, hovers `hover_s`, then follows the waypoint polyline at
//! `mission.speed_m_s` with position setpoints (a carrot moving along the path, its velocity
//! as feed-forward, streamed at 50 Hz like an offboard companion computer) and the mission's
//! yaw rule, and ends 2 s after reaching the last waypoint. Deterministic from the scenario's
//! seed (`--seed` overrides it): the same command writes the same bytes.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use vnav_camera::euroc::{EurocWriter, GroundTruthRow, ImuRow};
use vnav_camera::image::{Image, PixelFormat};
use vnav_sim::autopilot::{NavMode, OffboardSetpoint, PositionTarget, YawTarget};
use vnav_sim::render::{BodyPose, CameraConfig, CameraRenderer, DownCamera, FrontCamera, Scene};
use vnav_sim::scenario::Scenario;
use vnav_sim::{Sim, TruePose};

/// Which camera to export.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportCamera {
    Down,
    Front,
}

#[derive(Clone, Debug)]
pub struct ExportOptions {
    pub camera: ExportCamera,
    /// Override of the scenario's seed.
    pub seed: Option<u64>,
    /// Stop after this much simulated time (s) even if the mission is not flown.
    pub max_duration_s: Option<f64>,
    /// Texture folder (default: the simulator's assets).
    pub assets: Option<PathBuf>,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions { camera: ExportCamera::Down, seed: None, max_duration_s: None, assets: None }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct ExportSummary {
    pub frames: usize,
    pub imu_rows: usize,
    pub sim_seconds: f64,
    /// Length of the flown track (m), from the ground truth.
    pub flown_m: f64,
    /// The mission's polyline length (m).
    pub mission_m: f64,
    pub mission_complete: bool,
}

/// Setpoint stream period (s): 50 Hz.
const SETPOINT_PERIOD_S: f64 = 0.02;
/// Settled at a waypoint: within this distance (m).
const SETTLED_M: f64 = 0.15;
/// Time allowed to reach the first waypoint (s).
const APPROACH_TIMEOUT_S: f64 = 30.0;
/// Hover after the last waypoint (s).
const TAIL_S: f64 = 2.0;

/// The carrot on the mission polyline: position and velocity at time `t` after the start of
/// the path, and the heading of the leg it is on.
struct PathFollower {
    /// (x, y, z, ψ) per waypoint.
    wps: Vec<[f64; 4]>,
    /// Cumulative arc length at each waypoint.
    s: Vec<f64>,
    speed: f64,
}

impl PathFollower {
    fn new(wps: Vec<[f64; 4]>, speed: f64) -> Self {
        let mut s = vec![0.0];
        for w in wps.windows(2) {
            let d = (Vector3::new(w[1][0], w[1][1], w[1][2]) - Vector3::new(w[0][0], w[0][1], w[0][2])).norm();
            s.push(s.last().unwrap() + d);
        }
        PathFollower { wps, s, speed }
    }

    fn length(&self) -> f64 {
        *self.s.last().unwrap_or(&0.0)
    }

    /// (position, velocity, yaw, finished) at `t` seconds along.
    fn at(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, f64, bool) {
        let p = |i: usize| Vector3::new(self.wps[i][0], self.wps[i][1], self.wps[i][2]);
        let d = (t * self.speed).max(0.0);
        let last = self.wps.len() - 1;
        if d >= self.length() {
            return (p(last), Vector3::zeros(), self.wps[last][3], true);
        }
        let i = self.s.partition_point(|&x| x <= d).saturating_sub(1).min(last - 1);
        let seg = self.s[i + 1] - self.s[i];
        let u = if seg > 0.0 { (d - self.s[i]) / seg } else { 1.0 };
        let dir = if seg > 0.0 { (p(i + 1) - p(i)) / seg } else { Vector3::zeros() };
        (p(i) + (p(i + 1) - p(i)) * u, dir * self.speed, self.wps[i][3], false)
    }
}

/// Flies `scenario` and writes it under `folder`.
pub fn export(scenario: &Scenario, folder: &Path, opts: &ExportOptions) -> Result<ExportSummary> {
    let mut scenario = scenario.clone();
    if let Some(s) = opts.seed {
        scenario.scenario.seed = s;
    }
    if scenario.mission.waypoints.is_empty() {
        bail!("the scenario has no [mission] waypoints to fly");
    }
    let seed = scenario.scenario.seed;
    let vehicle = scenario.vehicle()?;
    let mut sim = Sim::new(vehicle, scenario.sim.clone(), seed).context("simulation config")?;
    let assets = opts.assets.clone().unwrap_or_else(vnav_sim::render::asset_dir);
    let base_scene = Arc::new(Scene::from_world(&scenario.world, &assets).with_context(|| format!("world (textures in {})", assets.display()))?);
    let (cc, mut renderer): (CameraConfig, CameraRenderer) = match opts.camera {
        ExportCamera::Down => {
            let cc = scenario.down_camera().context("the scenario disables the downward camera")?;
            (cc, DownCamera::new(&cc, base_scene.clone())?.0)
        }
        ExportCamera::Front => {
            let cc = scenario.front_camera().context("the scenario disables the frontal camera")?;
            (cc, FrontCamera::new(&cc, base_scene.clone())?.0)
        }
    };
    let format = match renderer.format() {
        vnav_sim::render::PixelFormat::Gray8 => PixelFormat::Gray8,
        vnav_sim::render::PixelFormat::Bgr8 => PixelFormat::Bgr8,
    };
    let (w, h) = (renderer.width() as u32, renderer.height() as u32);
    let stride = renderer.min_stride();
    let mut pixels = vec![0u8; renderer.frame_len(stride)];

    let mut out = EurocWriter::create(folder)?;
    out.write_calibration(&renderer.to_opencv_yaml(), cc.frame_rate_hz)?;

    let dt_ns = sim.dt_ns();
    let period_ns = 1e9 / cc.frame_rate_hz;
    let half_ns = (cc.photometric.exposure_s as f64 * 1e9 / 2.0).round() as u64;
    let blur = cc.photometric.motion_blur_samples > 1;
    let mut ring: VecDeque<TruePose> = VecDeque::from([sim.truth()]);
    let ring_cap = (2 * half_ns / dt_ns) as usize + 4;
    let pose_at = |ring: &VecDeque<TruePose>, t: u64| -> BodyPose {
        let first = ring.front().map(|p| p.stamp_ns).unwrap_or(0);
        let i = ((t.saturating_sub(first)) / dt_ns) as usize;
        let p = &ring[i.min(ring.len() - 1)];
        BodyPose { position: p.position, attitude: p.attitude }
    };

    let start_yaw = scenario.sim.start_yaw;
    let follower = PathFollower::new(scenario.mission.with_yaw(start_yaw), scenario.mission.speed_m_s);
    let wp0 = follower.at(0.0).0;
    let yaw0 = follower.at(0.0).2;
    let max_ns = opts.max_duration_s.map(|d| (d.max(0.0) * 1e9) as u64);
    let sp_period_ns = (SETPOINT_PERIOD_S * 1e9) as u64;

    // Phases: approach the first waypoint, hover, follow the path, tail hover.
    enum Phase {
        Approach,
        Hover { until: u64 },
        Follow { t0: u64 },
        Tail { until: u64 },
    }
    let mut phase = Phase::Approach;
    let mut next_sp = 0u64;
    let mut k = 1u64; // frame instants k · period (none at t = 0)
    let mut frames = 0usize;
    let mut imu_rows = 0usize;
    let mut flown = 0.0;
    let mut last_p = sim.truth().position;
    let mut complete = false;

    loop {
        let now = sim.time_ns();
        if max_ns.is_some_and(|m| now >= m) {
            break;
        }
        // Setpoints at 50 Hz.
        if now >= next_sp {
            next_sp = now + sp_period_ns;
            let here = sim.truth().position;
            let (p, v, yaw) = match phase {
                Phase::Approach => {
                    if (here - wp0).norm() < SETTLED_M && sim.truth().velocity_ned.norm() < 0.1 {
                        phase = Phase::Hover { until: now + (scenario.mission.hover_s.max(0.0) * 1e9) as u64 };
                    } else if now as f64 * 1e-9 > APPROACH_TIMEOUT_S {
                        bail!("the vehicle did not reach the first waypoint {wp0:?} within {APPROACH_TIMEOUT_S} s (at {here:?})");
                    }
                    (wp0, Vector3::zeros(), yaw0)
                }
                Phase::Hover { until } => {
                    if now >= until {
                        phase = Phase::Follow { t0: now };
                    }
                    (wp0, Vector3::zeros(), yaw0)
                }
                Phase::Follow { t0 } => {
                    let (p, v, yaw, done) = follower.at((now - t0) as f64 * 1e-9);
                    // Settled at the end, or given up waiting 20 s after the carrot arrived (wind).
                    let late = (now - t0) as f64 * 1e-9 > follower.length() / follower.speed + 20.0;
                    if done && ((here - p).norm() < SETTLED_M || late) {
                        complete = (here - p).norm() < SETTLED_M;
                        phase = Phase::Tail { until: now + (TAIL_S * 1e9) as u64 };
                    }
                    (p, v, yaw)
                }
                Phase::Tail { until } => {
                    if now >= until {
                        break;
                    }
                    let (p, _, yaw, _) = follower.at(f64::INFINITY);
                    (p, Vector3::zeros(), yaw)
                }
            };
            let mut target = PositionTarget::position(p, yaw);
            target.velocity = [Some(v.x), Some(v.y), Some(v.z)];
            target.yaw = YawTarget::Angle(yaw);
            let ap = sim.autopilot_mut();
            ap.set_offboard_setpoint(OffboardSetpoint::Local(target), now).context("setpoint")?;
            if ap.nav_mode() != NavMode::Offboard {
                ap.enter_offboard(now).context("entering offboard")?;
            }
            if !ap.is_armed() {
                ap.arm().context("arming")?;
            }
        }
        // Physics.
        let imu_sample = sim.step();
        let truth = sim.truth();
        flown += (truth.position - last_p).norm();
        last_p = truth.position;
        if ring.len() == ring_cap {
            ring.pop_front();
        }
        ring.push_back(truth.clone());
        if imu_sample {
            let imu = sim.sensors().imu;
            out.write_imu(&ImuRow { stamp_ns: imu.stamp_ns, gyro: imu.gyro, accel: imu.accel })?;
            let (bg, ba) = sim.imu_biases();
            let q = truth.attitude.quaternion();
            out.write_ground_truth(&GroundTruthRow {
                stamp_ns: truth.stamp_ns,
                position: truth.position.into(),
                attitude_wxyz: [q.w, q.i, q.j, q.k],
                velocity: Some(truth.velocity_ned.into()),
                gyro_bias: Some(bg.into()),
                accel_bias: Some(ba.into()),
            })?;
            imu_rows += 1;
        }
        // Frames: instant t is rendered once physics is half an exposure past it.
        let t = (k as f64 * period_ns).round() as u64;
        if sim.time_ns() >= t + half_ns {
            if base_scene.is_dynamic() {
                renderer.set_scene(Arc::new(base_scene.at_time(t as f64 * 1e-9)));
            }
            if blur {
                let a = renderer.camera_pose(&pose_at(&ring, t.saturating_sub(half_ns)));
                let b = renderer.camera_pose(&pose_at(&ring, t + half_ns));
                renderer.render_exposure(&a, &b, &mut pixels, stride)?;
            } else {
                let c = renderer.camera_pose(&pose_at(&ring, t));
                renderer.render(&c, &mut pixels, stride)?;
            }
            let img = Image::from_strided(w, h, format, stride, &pixels).map_err(anyhow::Error::msg)?;
            out.write_frame(t, &img)?;
            frames += 1;
            k += 1;
        }
    }
    let sim_seconds = sim.time_ns() as f64 * 1e-9;
    out.finish()?;
    Ok(ExportSummary { frames, imu_rows, sim_seconds, flown_m: flown, mission_m: follower.length(), mission_complete: complete })
}

/// `vnav sim …`: simulator tools without the bus.
#[derive(clap::Subcommand, Debug)]
pub enum SimCmd {
    /// Fly a scenario lock-step and write it as an EuRoC sequence (camera, IMU, ground truth, calibration).
    Export(ExportArgs),
}

/// `vnav sim export`.
#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    pub scenario: PathBuf,
    pub folder: PathBuf,
    #[arg(long, value_enum, default_value = "down")]
    pub camera: ExportCamera,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Stop after this much simulated time (s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Texture folder (default services/sim/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
}

pub fn main(cmd: SimCmd) -> Result<()> {
    match cmd {
        SimCmd::Export(a) => run(&a.scenario, &a.folder, &ExportOptions { camera: a.camera, seed: a.seed, max_duration_s: a.duration, assets: a.assets }),
    }
}

/// `vnav sim export SCENARIO FOLDER`: export, and one line on what was written.
pub fn run(scenario: &Path, folder: &Path, opts: &ExportOptions) -> Result<()> {
    let s = vnav_sim::scenario::load(scenario)?;
    let started = std::time::Instant::now();
    let r = export(&s, folder, opts)?;
    let wall = started.elapsed().as_secs_f64();
    println!(
        "{}: {} frames, {} IMU/ground-truth rows, {:.1} s simulated in {:.1} s ({:.1}x real time); flew {:.1} m of a {:.1} m mission{}",
        folder.display(),
        r.frames,
        r.imu_rows,
        r.sim_seconds,
        wall,
        r.sim_seconds / wall.max(1e-9),
        r.flown_m,
        r.mission_m,
        if r.mission_complete { "" } else { " (stopped before the end: --duration)" }
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use vnav_camera::EurocSequence;

    const SCENARIO: &str = r#"
        [scenario]
        name = "export-test"
        seed = 11
        [vehicle]
        preset = "ardrone2"
        [sim]
        start_position = [0.0, 0.0, -1.5]
        [world.ground]
        texture = "grass.png"
        m_per_px = 0.004
        [cameras.down]
        width = 160
        height = 120
        diagonal_fov_deg = 64.0
        frame_rate_hz = 10.0
        [cameras.front]
        enabled = false
        width = 160
        height = 120
        diagonal_fov_deg = 92.0
        [mission]
        speed_m_s = 1.0
        waypoints = [[0.0, 0.0, -1.5], [2.0, 0.0, -1.5], [2.0, 1.0, -1.5]]
    "#;

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vnav-export-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn exports_a_flight_as_euroc_and_reads_back() {
        let s = Scenario::from_toml_str(SCENARIO).unwrap();
        let dir = temp("a");
        let r = export(&s, &dir, &ExportOptions::default()).unwrap();
        assert!(r.mission_complete, "{r:?}");
        assert!((r.mission_m - 3.0).abs() < 1e-12);
        // 3 m at 1 m/s plus settling and the 2 s tail.
        assert!(r.sim_seconds > 5.0 && r.sim_seconds < 15.0, "{r:?}");
        // The track is at least the polyline; the square corner costs an overshoot.
        assert!(r.flown_m > 2.95 && r.flown_m < 4.5, "flew {} m", r.flown_m);
        let seq = EurocSequence::open(&dir).unwrap();
        assert_eq!(seq.frames.len(), r.frames);
        // 10 Hz frames on the simulation clock, the first at 100 ms.
        assert_eq!(r.frames as f64, (r.sim_seconds * 10.0 - 0.005 * 10.0).floor());
        for (i, f) in seq.frames.iter().enumerate() {
            assert_eq!(f.stamp_ns, (i as u64 + 1) * 100_000_000);
        }
        // IMU at 250 Hz, ground truth with it.
        assert_eq!(seq.imu.len(), r.imu_rows);
        assert_eq!(seq.ground_truth.len(), r.imu_rows);
        assert!((seq.imu.len() as f64 - r.sim_seconds * 250.0).abs() <= 2.0);
        let hover = &seq.imu[10];
        assert!((hover.accel[2] + 9.80665).abs() < 0.5, "hovering accelerometer reads -g on z: {:?}", hover.accel);
        // It ends at the last waypoint, facing east (the last leg's heading, ψ = 90°).
        let end = seq.ground_truth.last().unwrap();
        assert!((Vector3::from(end.position) - Vector3::new(2.0, 1.0, -1.5)).norm() < 0.1, "{:?}", end.position);
        let q = end.attitude_wxyz;
        let yaw = (2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]));
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 0.05, "yaw {yaw}");
        // The calibration is the renderer's.
        let c = seq.calibration.clone().unwrap();
        let cam = DownCamera::new(&s.down_camera().unwrap(), Arc::new(Scene::from_world(&s.world, &vnav_sim::render::asset_dir()).unwrap())).unwrap();
        let k = cam.model().intrinsics;
        assert_eq!((c.image_width, c.image_height, c.fx(), c.cx()), (160, 120, k.fx, k.cx));
        // The camera ingest reads it: every frame decodes, 160x120 gray, textured.
        let frames: Vec<_> = vnav_camera::source::EurocSource::from_sequence(&seq, PixelFormat::Gray8).map(|f| f.unwrap()).collect();
        assert_eq!(frames.len(), r.frames);
        let img = &frames[frames.len() / 2].image;
        assert_eq!((img.width, img.height), (160, 120));
        let mean = img.data.iter().map(|&p| p as f64).sum::<f64>() / img.data.len() as f64;
        let var = img.data.iter().map(|&p| (p as f64 - mean).powi(2)).sum::<f64>() / img.data.len() as f64;
        assert!(var > 50.0, "a textured ground, not a flat image (variance {var})");
        // The vehicle moved north: consecutive frames differ.
        assert_ne!(frames[20].image, frames[30].image);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn deterministic_from_the_seed() {
        let s = Scenario::from_toml_str(SCENARIO).unwrap();
        let opts = ExportOptions { max_duration_s: Some(1.5), ..Default::default() };
        let (a, b, c) = (temp("d1"), temp("d2"), temp("d3"));
        export(&s, &a, &opts).unwrap();
        export(&s, &b, &opts).unwrap();
        export(&s, &c, &ExportOptions { seed: Some(12), ..opts.clone() }).unwrap();
        let read = |d: &Path, p: &str| std::fs::read(d.join(p)).unwrap();
        for p in ["mav0/cam0/data.csv", "mav0/imu0/data.csv", "mav0/state_groundtruth_estimate0/data.csv", "mav0/cam0/data/1000000000.png"] {
            assert_eq!(read(&a, p), read(&b, p), "{p} differs between two runs");
        }
        assert_ne!(read(&a, "mav0/imu0/data.csv"), read(&c, "mav0/imu0/data.csv"), "another seed, other noise");
        for d in [a, b, c] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }

    #[test]
    fn follower_walks_the_polyline() {
        let f = PathFollower::new(vec![[0.0, 0.0, -1.0, 0.0], [3.0, 0.0, -1.0, 0.0], [3.0, 4.0, -1.0, 1.0]], 2.0);
        assert_eq!(f.length(), 7.0);
        let (p, v, yaw, done) = f.at(1.0);
        assert_eq!((p, v, yaw, done), (Vector3::new(2.0, 0.0, -1.0), Vector3::new(2.0, 0.0, 0.0), 0.0, false));
        let (p, v, ..) = f.at(2.5);
        assert!((p - Vector3::new(3.0, 2.0, -1.0)).norm() < 1e-12 && (v - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-12);
        assert!(f.at(10.0).3);
    }
}
