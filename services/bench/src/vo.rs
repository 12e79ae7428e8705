//! `vnav bench vo [--json PATH] [--resolution WxH] [--flights a,b] [--configs a,b] [--out DIR]`:
//! the seed's flights in lock-step simulation, no bus.
//!
//! Per flight: vnav-sim's quadcopter (AR.Drone preset, Appendix A physics,
//! sensors with their noise) flies the waypoints on the autopilot's
//! position setpoints (a carrot moving along the polyline at the cruise
//! speed, braking into and accelerating out of every waypoint at
//! [`CARROT_ACCEL`], with velocity feed-forward: ideal control, the
//! benchmark is about the VO); the `DownCamera` (AR.Drone-like 64° diagonal, mild barrel lens,
//! sensor noise and exposure drift) renders a frame from the true pose at
//! 30 Hz; each configuration's VO estimates from the same frames. ζ comes
//! from the simulated ultrasonic range at the first frame; the fused
//! configurations also get the sonar altitude and the attitude, as
//! `vehicle/state` gives them in the closed loop: the autopilot's attitude
//! (the simulator's MAVLink `ATTITUDE` is its true attitude; here with
//! the error of an autopilot's estimator added, white σ = 0.5° on roll and
//! pitch, 1° on yaw, seeded) and the sonar's range along the body z axis
//! projected on the vertical with that attitude
//! ([`vnav_vo::homography::altitude_from_range`]). (A complementary filter
//! on the raw simulated IMU, `vnav_vo::attitude::AttitudeFilter`, is off by up
//! to 8° in the 2 m/s turns, where the specific force is not gravity; fused
//! with that, the VO is worse than without fusion.) Figures: estimate against the true body
//! position at the frame, in the common world frame (the flights start at
//! yaw 0 above the origin, which is the VO's world), no alignment.
//!
//! Flights (defined here, not as `deploy/scenarios/*.toml`; lengths are those
//! of the seed's flights):
//! * `rectangle`: 34.8 m × 24 m at 2 m (117.6 m), grass, 2 m/s;
//! * `square_wave`: 5 teeth of 10 m × 2.49 m at 1.5 m (124.9 m), grass, 2 m/s;
//! * `random`: seeded random legs at 1-4 m, cut to 132.3 m, grass, 2 m/s;
//! * `indoor`: free flight 0.8-2.5 m with yaw changes, gravel floor,
//!   indoor light, 1 m/s.
//!
//! Time per frame is `VisualOdometry::process` alone on one core
//! (`opencv::core::set_num_threads(1)`), the first frame excluded.
//!
//! Diagnostics (environment, so the command line stays as documented):
//! `VNAV_BENCH_VO_CAMERA=ideal` renders with the ideal pinhole camera (no
//! lens distortion, perfect sensor) instead of the AR.Drone-like one;
//! `VNAV_BENCH_VO_TRACE=DIR` writes `DIR/<flight>_<config>.csv` per frame
//! (stamp, truth x y z roll pitch yaw, estimate x y z roll pitch yaw,
//! status, inliers, sonar, new_reference); `VNAV_BENCH_VO_ATT_NOISE=s` scales the
//! attitude measurement's noise; `VNAV_BENCH_VO_OVERRIDES='<toml>'` merges
//! VoConfig fields over every preset, as `[vo]` of `deploy/config/vo.toml`
//! does (e.g. `fusion = { altitude_weight = 0.1 }`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use vnav_sim::autopilot::{OffboardSetpoint, PositionTarget, YawTarget};
use vnav_sim::render::{BodyPose, CameraConfig, DownCamera, LightingPreset, LightingSpec, Scene, World};
use vnav_sim::render::world::GroundSpec;
use vnav_sim::vehicle::Vehicle;
use vnav_sim::{Sim, SimConfig};
use rand_distr::{Distribution, Normal};
use vnav_vo::euler::wrap_pi;
use vnav_vo::homography::altitude_from_range;
use vnav_common::stats::rounded_rank;
use vnav_vo::metrics::{Alignment, TrajectoryFigures, trajectory_figures};
use vnav_vo::{AuxMeasurements, CameraModel, GrayImage, Mode, VisualOdometry};

use crate::report;


/// A flight: waypoints (NED, m) with a yaw (rad) each, cruise speed, world.
#[derive(Debug, Clone)]
pub struct Flight {
    pub name: &'static str,
    pub waypoints: Vec<([f64; 3], f64)>,
    pub speed: f64,
    pub world: World,
}

fn ground(texture: &str, m_per_px: f64, indoor: bool) -> World {
    World {
        ground: GroundSpec { texture: texture.into(), m_per_px, origin_ne: [0.0, 0.0], z: 0.0 },
        lighting: LightingSpec { preset: if indoor { LightingPreset::Indoor } else { LightingPreset::Outdoor }, ..Default::default() },
        background: None,
        obstacles: Vec::new(),
    }
}

pub fn path_length(w: &[([f64; 3], f64)]) -> f64 {
    w.windows(2).map(|p| (Vector3::from(p[1].0) - Vector3::from(p[0].0)).norm()).sum()
}

pub fn flight(name: &str) -> Result<Flight> {
    let outdoor = ground("grass.png", 0.005, false);
    Ok(match name {
        "rectangle" => {
            let z = -2.0;
            let w = vec![([0.0, 0.0, z], 0.0), ([34.8, 0.0, z], 0.0), ([34.8, 24.0, z], 0.0), ([0.0, 24.0, z], 0.0), ([0.0, 0.0, z], 0.0)];
            Flight { name: "rectangle", waypoints: w, speed: 2.0, world: outdoor }
        }
        "square_wave" => {
            let z = -1.5;
            let mut w = vec![([0.0, 0.0, z], 0.0)];
            let (mut x, mut y) = (0.0, 0.0);
            for _ in 0..5 {
                for (dx, dy) in [(10.0, 0.0), (0.0, 2.49), (-10.0, 0.0), (0.0, 2.49)] {
                    x += dx;
                    y += dy;
                    w.push(([x, y, z], 0.0));
                }
            }
            Flight { name: "square_wave", waypoints: w, speed: 2.0, world: outdoor }
        }
        "random" => {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1323);
            let mut w = vec![([0.0, 0.0, -2.0], 0.0)];
            let target = 132.3;
            while path_length(&w) < target {
                let last = w.last().unwrap().0;
                let heading: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                let len: f64 = rng.random_range(4.0..10.0);
                // Stay within a 40 m box around the start.
                let mut p = [last[0] + len * heading.cos(), last[1] + len * heading.sin(), -rng.random_range(1.0..4.0)];
                p[0] = p[0].clamp(-20.0, 20.0);
                p[1] = p[1].clamp(-20.0, 20.0);
                w.push((p, 0.0));
            }
            // Cut the last leg so the path is exactly the seed's length.
            let over = path_length(&w) - target;
            let n = w.len();
            let (a, b) = (Vector3::from(w[n - 2].0), Vector3::from(w[n - 1].0));
            let l = (b - a).norm();
            w[n - 1].0 = (a + (b - a) * ((l - over) / l)).into();
            Flight { name: "random", waypoints: w, speed: 2.0, world: outdoor }
        }
        "indoor" => {
            let d = |x: f64| x.to_radians();
            let w = vec![
                ([0.0, 0.0, -1.0], 0.0),
                ([6.0, 0.0, -1.5], 0.0),
                ([6.0, 5.0, -2.5], d(30.0)),
                ([1.0, 5.0, -2.0], d(30.0)),
                ([3.0, 2.0, -0.8], d(-20.0)),
                ([8.0, 2.5, -1.2], d(-20.0)),
                ([8.0, -1.0, -1.8], 0.0),
                ([0.0, 0.0, -1.0], 0.0),
            ];
            Flight { name: "indoor", waypoints: w, speed: 1.0, world: ground("gravel.png", 0.004, true) }
        }
        _ => bail!("unknown flight `{name}` (rectangle, square_wave, random, indoor)"),
    })
}

/// The carrot's acceleration (m/s²): it slows into every waypoint and
/// speeds up out of it, as a pilot flies the seed's polygons. 2 m/s² asks
/// for ≈ 12° of tilt (a calm flight); an instant 90° turn at 2 m/s made the
/// simulated autopilot tilt up to its 34° limit at every corner.
pub const CARROT_ACCEL: f64 = 2.0;

/// Carrot on the polyline at arc length `s`: position, unit direction, yaw,
/// the distance left to the segment's end, and whether the path is done.
fn carrot(w: &[([f64; 3], f64)], s: f64) -> (Vector3<f64>, Vector3<f64>, f64, f64, bool) {
    let mut acc = 0.0;
    for p in w.windows(2) {
        let (a, b) = (Vector3::from(p[0].0), Vector3::from(p[1].0));
        let l = (b - a).norm();
        if l > 1e-9 && s <= acc + l {
            let f = (s - acc) / l;
            return (a + (b - a) * f, (b - a) / l, p[0].1 + f * (p[1].1 - p[0].1), acc + l - s, false);
        }
        acc += l;
    }
    let last = w.last().unwrap();
    (Vector3::from(last.0), Vector3::zeros(), last.1, 0.0, true)
}

/// One simulated frame: what the VO gets and the truth.
pub struct SimFrame {
    pub stamp_ns: u64,
    pub pixels: Vec<u8>,
    pub truth: [f64; 3],
    pub truth_euler: [f64; 3],
    /// The altitude sensor: the sonar range projected on the vertical.
    pub sonar: Option<f64>,
    /// The attitude `vehicle/state` reports.
    pub attitude: vnav_vo::Euler,
}

/// Flies `f` and renders the downward camera at 30 Hz and `w`×`h`, handing
/// each frame with the camera's OpenCV calibration YAML to `on_frame`
/// (streamed: a flight is thousands of frames). Returns the frame count.
pub fn simulate(f: &Flight, w: u32, h: u32, ideal_camera: bool, mut on_frame: impl FnMut(&str, &SimFrame) -> Result<()>) -> Result<usize> {
    let start = f.waypoints[0];
    let cfg = SimConfig { start_position: start.0, start_yaw: start.1, ..Default::default() };
    let mut sim = Sim::new(Vehicle::ar_drone(), cfg, 7)?;
    let scene = Arc::new(Scene::from_world(&f.world, &vnav_sim::render::asset_dir())?);
    let mut cam_cfg = if ideal_camera { CameraConfig::ideal(w, h, 53.0) } else { CameraConfig { width: w, height: h, ..CameraConfig::down_default() } };
    cam_cfg.frame_rate_hz = 30.0;
    let mut cam = DownCamera::new(&cam_cfg, scene)?;
    let yaml = cam.to_opencv_yaml();
    let stride = cam.min_stride();
    let period_ns = 1_000_000_000u64 / 30;
    let mut noise = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    // `VNAV_BENCH_VO_ATT_NOISE=s` or `=tilt,yaw` scales the attitude noise (diagnostic: what of
    // the error it makes).
    let scale = std::env::var("VNAV_BENCH_VO_ATT_NOISE").unwrap_or_default();
    let mut s_att = scale.split(',').map(|v| v.trim().parse::<f64>().unwrap_or(1.0));
    let s_tilt = s_att.next().unwrap_or(1.0);
    let s_yaw = s_att.next().unwrap_or(s_tilt);
    let (n_tilt, n_yaw) = (Normal::new(0.0, s_tilt * 0.5f64.to_radians())?, Normal::new(0.0, s_yaw * 1f64.to_radians())?);
    let mut frames = 0usize;
    let mut px = vec![0u8; cam.frame_len(stride)];
    let mut s_along = 0.0;
    let mut speed = 0.0f64;
    let t_settle = 1_000_000_000u64; // hover 1 s before starting the path
    let mut done_since: Option<u64> = None;
    let sp = |p: Vector3<f64>, v: Vector3<f64>, yaw: f64| {
        OffboardSetpoint::Local(PositionTarget { position: [Some(p.x), Some(p.y), Some(p.z)], velocity: [Some(v.x), Some(v.y), Some(v.z)], yaw: YawTarget::Angle(yaw) })
    };
    let p0 = Vector3::from(start.0);
    let t_now = sim.time_ns();
    sim.autopilot_mut().set_offboard_setpoint(sp(p0, Vector3::zeros(), start.1), t_now)?;
    sim.autopilot_mut().enter_offboard(t_now)?;
    let mut k = 0u64;
    loop {
        let t_frame = t_settle + k * period_ns;
        // Physics at dt up to the frame's instant, setpoints every step.
        while sim.time_ns() < t_frame {
            let now = sim.time_ns();
            let (p, dir, yaw, left, end) = carrot(&f.waypoints, s_along);
            // Trapezoidal speed: accelerate, cruise, brake into the waypoint
            // (a creep of 5 cm/s so the carrot always reaches it).
            if now >= t_settle && !end {
                speed = (speed + CARROT_ACCEL * sim.dt()).min(f.speed).min((2.0 * CARROT_ACCEL * left).sqrt().max(0.05));
            } else {
                speed = 0.0;
            }
            let v = dir * speed;
            sim.autopilot_mut().set_offboard_setpoint(sp(p, v, yaw), now)?;
            sim.step();
            s_along += speed * sim.dt();
            if end && done_since.is_none() {
                done_since = Some(now);
            }
        }
        let truth = sim.truth();
        let body = BodyPose { position: truth.position, attitude: truth.attitude };
        cam.render_body(&body, &mut px, stride)?;
        let e = truth.euler;
        let attitude = vnav_vo::Euler::new(e.x + n_tilt.sample(&mut noise), e.y + n_tilt.sample(&mut noise), wrap_pi(e.z + n_yaw.sample(&mut noise)));
        let frame = SimFrame {
            stamp_ns: t_frame,
            pixels: std::mem::take(&mut px),
            truth: truth.position.into(),
            truth_euler: truth.euler.into(),
            sonar: sim.sensors().sonar.range.map(|r| altitude_from_range(r, &attitude)),
            attitude,
        };
        on_frame(&yaml, &frame)?;
        px = frame.pixels;
        frames += 1;
        k += 1;
        // Stop 1 s after the carrot reached the end (the vehicle settles).
        if done_since.is_some_and(|t| sim.time_ns() > t + 1_000_000_000) {
            break;
        }
        if k > 200_000 {
            bail!("flight {} does not end", f.name);
        }
    }
    Ok(frames)
}

/// One configuration's VO over a stream of simulated frames.
pub struct Runner {
    pub mode: Mode,
    trace: Option<std::io::BufWriter<std::fs::File>>,
    fuse: bool,
    vo: VisualOdometry,
    pub frame_ms: Vec<f64>,
    pub estimate: Vec<[f64; 3]>,
    pub truth: Vec<[f64; 3]>,
    pub not_ok: usize,
}

impl Runner {
    pub fn new(mode: Mode, camera: &CameraModel, flight: &str) -> Result<Self> {
        let mut cfg = mode.config();
        if let Ok(text) = std::env::var("VNAV_BENCH_VO_OVERRIDES") {
            let table: toml::Table = toml::from_str(&text).context("VNAV_BENCH_VO_OVERRIDES")?;
            cfg = vnav_vo::service::merge_config(cfg, &table)?;
        }
        let fuse = cfg.fusion.enabled;
        let trace = match std::env::var_os("VNAV_BENCH_VO_TRACE") {
            Some(dir) => {
                let p = Path::new(&dir).join(format!("{flight}_{}.csv", mode.name()));
                std::fs::create_dir_all(&dir)?;
                let mut w = std::io::BufWriter::new(std::fs::File::create(&p).with_context(|| p.display().to_string())?);
                use std::io::Write;
                writeln!(w, "stamp_ns,tx,ty,tz,troll,tpitch,tyaw,ex,ey,ez,eroll,epitch,eyaw,status,inliers,sonar,new_reference")?;
                Some(w)
            }
            None => None,
        };
        Ok(Self { mode, trace, fuse, vo: VisualOdometry::new(cfg, camera.clone())?, frame_ms: Vec::new(), estimate: Vec::new(), truth: Vec::new(), not_ok: 0 })
    }

    pub fn step(&mut self, f: &SimFrame) -> Result<()> {
        let first = self.estimate.is_empty();
        // ζ from the sonar on the first frame for every configuration
        // (Eq. 3.17); later measurements only when fusing.
        let aux = if self.fuse || first { AuxMeasurements { attitude: self.fuse.then_some(f.attitude), altitude_m: f.sonar, on_ground: false } } else { AuxMeasurements::default() };
        let cam = self.vo.camera();
        let img = GrayImage::packed(&f.pixels, cam.width as usize, cam.height as usize)?;
        let t0 = Instant::now();
        let e = self.vo.process(&img, f.stamp_ns, &aux)?;
        if !first {
            self.frame_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        if e.status != vnav_vo::VoStatus::Ok {
            self.not_ok += 1;
        }
        if let Some(w) = &mut self.trace {
            use std::io::Write;
            let (t, p, a, b) = (f.truth, e.position_ned, f.truth_euler, e.attitude);
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{:?},{},{},{}",
                f.stamp_ns, t[0], t[1], t[2], a[0], a[1], a[2], p[0], p[1], p[2], b.roll, b.pitch, b.yaw, e.status, e.quality.inliers, f.sonar.unwrap_or(f64::NAN), e.new_reference as u8
            )?;
        }
        self.estimate.push(e.position_ned);
        self.truth.push(f.truth);
        Ok(())
    }

    pub fn figures(&self) -> Result<TrajectoryFigures> {
        Ok(trajectory_figures(&self.estimate, &self.truth, Alignment::None)?)
    }
}

fn plot(path: &Path, flight: &str, truth: &[[f64; 3]], runs: &[(Mode, Vec<[f64; 3]>)]) -> Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (800, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let all = truth.iter().chain(runs.iter().flat_map(|r| r.1.iter()));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in all {
        x0 = x0.min(p[1]);
        x1 = x1.max(p[1]);
        y0 = y0.min(p[0]);
        y1 = y1.max(p[0]);
    }
    let pad = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
    let mut ch = ChartBuilder::on(&root)
        .caption(format!("{flight}: truth vs VO estimate (north up, east right, m)"), ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d((x0 - pad)..(x1 + pad), (y0 - pad)..(y1 + pad))?;
    ch.configure_mesh().x_desc("east (m)").y_desc("north (m)").draw()?;
    ch.draw_series(LineSeries::new(truth.iter().map(|p| (p[1], p[0])), BLACK.stroke_width(2)))?.label("truth").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLACK));
    let colours = [RED, BLUE, GREEN, MAGENTA, CYAN];
    for (i, (m, e)) in runs.iter().enumerate() {
        let c = colours[i % colours.len()];
        ch.draw_series(LineSeries::new(e.iter().map(|p| (p[1], p[0])), c))?.label(m.name()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], c));
    }
    ch.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}

/// `vnav bench vo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(long, default_value = "640x480")]
    pub resolution: String,
    /// Comma-separated subset of rectangle,square_wave,random,indoor.
    #[arg(long, value_delimiter = ',', default_value = "rectangle,square_wave,random,indoor")]
    pub flights: Vec<String>,
    /// Comma-separated subset of seed,keyframe,fused,fast,fast_sift.
    #[arg(long, value_delimiter = ',', default_value = "seed,keyframe,fused,fast")]
    pub configs: Vec<Mode>,
    /// Folder for the truth-vs-estimate plots.
    #[arg(long, default_value = "bench-vo")]
    pub out: PathBuf,
}

/// The table is printed while the flights run; then the JSON and "wrote PATH".
pub fn main(a: &Args) -> Result<()> {
    let o = Options { json: a.json.clone(), resolution: parse_resolution(&a.resolution)?, flights: a.flights.clone(), configs: a.configs.clone(), out: a.out.clone() };
    run(&o)?;
    Ok(())
}

/// Per flight, per configuration (`Mode::name`).
#[derive(Debug, Default, Serialize)]
#[serde(transparent)]
pub struct VoBench {
    pub flights: BTreeMap<String, BTreeMap<String, VoFigures>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct VoFigures {
    pub ate_rmse_m: f64,
    pub distance_m: f64,
    pub final_error_m: f64,
    pub final_error_pct: f64,
    /// `VisualOdometry::process` per frame (the first excluded), round((n−1)·q) rank.
    pub frame_ms_p50: f64,
    pub frame_ms_p99: f64,
    pub frames: usize,
    pub mean_xy_drift_m: f64,
    pub mean_z_drift_m: f64,
    pub not_ok_frames: usize,
    /// `WxH`.
    pub resolution: String,
}

pub struct Options {
    pub json: Option<PathBuf>,
    pub resolution: (u32, u32),
    pub flights: Vec<String>,
    pub configs: Vec<Mode>,
    pub out: PathBuf,
}

pub fn parse_resolution(s: &str) -> Result<(u32, u32)> {
    let (a, b) = s.split_once(['x', 'X']).context("resolution is WxH, e.g. 640x480")?;
    Ok((a.trim().parse()?, b.trim().parse()?))
}

pub fn run(o: &Options) -> Result<VoBench> {
    opencv::core::set_num_threads(1)?;
    std::fs::create_dir_all(&o.out)?;
    let (w, h) = o.resolution;
    let mut out = VoBench::default();
    println!("vnav bench vo — {w}×{h}, one core, {}", report::machine_cores());
    println!("{:<12} {:<9} {:>8} {:>8} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6}", "flight", "config", "dist m", "final m", "final %", "ATE m", "xy m", "z m", "p50 ms", "p99 ms", "notok");
    for name in &o.flights {
        let f = flight(name)?;
        let t0 = Instant::now();
        let mut runners: Vec<Runner> = Vec::new();
        let ideal = std::env::var("VNAV_BENCH_VO_CAMERA").is_ok_and(|v| v == "ideal");
        let n = simulate(&f, w, h, ideal, |yaml, frame| {
            if runners.is_empty() {
                let camera = CameraModel::from_opencv_yaml(yaml)?;
                runners = o.configs.iter().map(|&m| Runner::new(m, &camera, name)).collect::<Result<_>>()?;
            }
            runners.iter_mut().try_for_each(|r| r.step(frame))
        })?;
        eprintln!("{name}: {n} frames in {:.1} s", t0.elapsed().as_secs_f64());
        let truth = runners.first().map(|r| r.truth.clone()).unwrap_or_default();
        let mut per = BTreeMap::new();
        let mut runs = Vec::new();
        for r in runners {
            let m = r.mode;
            let fg = r.figures()?;
            let (p50, p99) = (rounded_rank(&r.frame_ms, 0.5), rounded_rank(&r.frame_ms, 0.99));
            println!(
                "{:<12} {:<9} {:>8.1} {:>8.3} {:>9.3} {:>8.3} {:>8.3} {:>8.3} {:>8.2} {:>8.2} {:>6}",
                name, m.name(), fg.distance_m, fg.final_error_m, fg.final_error_pct, fg.ate_rmse_m, fg.mean_xy_drift_m, fg.mean_z_drift_m, p50, p99, r.not_ok
            );
            per.insert(
                m.name().to_string(),
                VoFigures {
                    final_error_pct: fg.final_error_pct,
                    ate_rmse_m: fg.ate_rmse_m,
                    mean_xy_drift_m: fg.mean_xy_drift_m,
                    mean_z_drift_m: fg.mean_z_drift_m,
                    frame_ms_p50: p50,
                    frame_ms_p99: p99,
                    distance_m: fg.distance_m,
                    final_error_m: fg.final_error_m,
                    frames: fg.frames,
                    not_ok_frames: r.not_ok,
                    resolution: format!("{w}x{h}"),
                },
            );
            runs.push((m, r.estimate));
        }
        let svg = o.out.join(format!("{name}_{w}x{h}.svg"));
        plot(&svg, name, &truth, &runs)?;
        out.flights.insert(name.clone(), per);
    }
    if let Some(p) = &o.json {
        report::write_json(&out, p)?;
        println!("wrote {}", p.display());
    }
    println!("plots in {}", o.out.display());
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flights_have_the_seed_lengths() {
        for (n, l) in [("rectangle", 117.6), ("square_wave", 124.9), ("random", 132.3)] {
            let f = flight(n).unwrap();
            assert!((path_length(&f.waypoints) - l).abs() < 1e-6, "{n}: {}", path_length(&f.waypoints));
            assert!(f.waypoints.iter().all(|w| -w.0[2] >= 1.0 - 1e-9 && -w.0[2] <= 4.0 + 1e-9), "{n} altitude within 1-4 m");
        }
        let i = flight("indoor").unwrap();
        assert!(i.waypoints.iter().all(|w| -w.0[2] <= 2.5));
        assert!(flight("loop").is_err());
        assert_eq!(parse_resolution("320x240").unwrap(), (320, 240));
    }
}
