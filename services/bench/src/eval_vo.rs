//! `vnav eval vo <folder>`: the VO on a recorded sequence in the EuRoC
//! layout, scored against its ground truth when it has one.
//!
//! ```text
//! vnav eval vo <folder> [--calib YAML] [--initial-altitude M]
//!              [--config seed|keyframe|fused|fast|fast_sift|fast_fused] [--out CSV]
//! ```
//!
//! * `<folder>` holds `mav0/` (or is it); frames `mav0/cam0/data.csv` +
//!   `mav0/cam0/data/*`; the OpenCV calibration YAML is `--calib`, else the
//!   first of `mav0/cam0/calib.yaml`, `mav0/cam0/camera.yaml`,
//!   `<folder>/calib.yaml`.
//! * ζ (Eq. 3.17) is `--initial-altitude`, as an altitude sensor gives it
//!   (required: a sequence does not say how high its first frame was).
//! * `mav0/imu0/data.csv`, when present, feeds a complementary attitude
//!   filter (IMU axes taken as body FRD) whose attitude the fused
//!   configuration uses.
//! * CSV out (default `<folder>/vo_estimate.csv`):
//!   `timestamp_ns,x,y,z,roll,pitch,yaw,processing_ms,inliers`.
//! * With `mav0/state_groundtruth_estimate0/data.csv` the figures are
//!   printed: the estimate at each frame against the truth interpolated at
//!   the frame's time, after a rigid alignment (the sequence's world frame
//!   is its own, e.g. EuRoC's z-up Vicon frame; no scale is fitted).
//!
//! The EuRoC reader is `vnav_camera::euroc` (the workspace's one reader,
//! also behind `vnav-camera`'s `euroc:` source and `vnav sim export`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use opencv::prelude::*;
use opencv::imgcodecs;
use serde::Serialize;
use vnav_camera::euroc::{EurocError, EurocSequence};
use vnav_vo::attitude::AttitudeFilter;
use vnav_common::stats::rounded_rank;
use vnav_vo::metrics::{Alignment, TrajectoryFigures, trajectory_figures};
use vnav_vo::{AuxMeasurements, CameraModel, GrayImage, Mode, VisualOdometry, VoStatus};

/// `vnav eval vo`.
#[derive(clap::Args, Debug, Clone)]
pub struct Options {
    /// Sequence folder (holding mav0/cam0/data.csv).
    pub folder: PathBuf,
    /// OpenCV calibration YAML (default: mav0/cam0/calib.yaml).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Altitude of the first frame (m), as an altitude sensor gives it.
    #[arg(long)]
    pub initial_altitude: Option<f64>,
    /// seed | keyframe | fused | fast | fast_sift
    #[arg(long = "config", default_value = "fused")]
    pub mode: Mode,
    /// Estimate CSV (default: <folder>/vo_estimate.csv).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn main(o: &Options) -> Result<()> {
    let r = run(o)?;
    print(o, &r);
    Ok(())
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    pub frames: usize,
    pub degraded: usize,
    pub frame_ms_p50: f64,
    pub frame_ms_p99: f64,
    /// Against the ground truth, when the sequence has one.
    pub figures: Option<TrajectoryFigures>,
    pub csv: PathBuf,
}

pub fn run(o: &Options) -> Result<EvalResult> {
    let seq = match EurocSequence::open(&o.folder) {
        Ok(s) => s,
        Err(e @ (EurocError::NotASequence(_) | EurocError::NotFound(_))) => bail!("{e} (EuRoC layout expected)"),
        Err(e) => return Err(e.into()),
    };
    let calib = match &o.calib {
        Some(c) => c.clone(),
        None => [seq.cam_dir.join("calib.yaml"), seq.cam_dir.join("camera.yaml"), o.folder.join("calib.yaml")]
            .into_iter()
            .find(|p| p.is_file())
            .with_context(|| format!("no calibration: give --calib or put calib.yaml in {}", seq.cam_dir.display()))?,
    };
    let text = std::fs::read_to_string(&calib).with_context(|| format!("cannot read {}", calib.display()))?;
    let camera = CameraModel::from_opencv_yaml(&text).with_context(|| format!("calibration {}", calib.display()))?;
    let Some(zeta) = o.initial_altitude else { bail!("--initial-altitude M is required (the altitude of the first frame)") };
    let (cams, imu) = (&seq.frames, &seq.imu);
    if cams.is_empty() {
        bail!("{} lists no frames", seq.cam_dir.join("data.csv").display());
    }
    let has_truth = !seq.ground_truth.is_empty();
    let mut cfg = o.mode.config();
    cfg.initial_altitude_m = Some(zeta);
    let mut vo: Option<VisualOdometry> = None;
    let mut filter = AttitudeFilter::default();
    let mut imu_i = 0;
    let out = o.out.clone().unwrap_or_else(|| o.folder.join("vo_estimate.csv"));
    let mut w = csv::Writer::from_path(&out).with_context(|| format!("cannot write {}", out.display()))?;
    w.write_record(["timestamp_ns", "x", "y", "z", "roll", "pitch", "yaw", "processing_ms", "inliers"])?;
    let (mut times, mut est, mut tru) = (Vec::new(), Vec::new(), Vec::new());
    let mut degraded = 0;
    let bar = indicatif::ProgressBar::new(cams.len() as u64);
    for c in cams {
        let path = &c.path;
        let img = imgcodecs::imread(&*path.to_string_lossy(), imgcodecs::IMREAD_GRAYSCALE)?;
        if img.empty() {
            bail!("cannot read frame {}", path.display());
        }
        let img = if img.is_continuous() { img } else { img.try_clone()? };
        let (wd, ht) = (img.cols() as u32, img.rows() as u32);
        if vo.as_ref().is_none_or(|v| v.camera().width != wd || v.camera().height != ht) {
            let cam = if (camera.width, camera.height) == (wd, ht) { camera.clone() } else { camera.resized(wd, ht)? };
            if (camera.width, camera.height) != (wd, ht) {
                eprintln!("frames are {wd}×{ht}, calibration {}×{}: intrinsics scaled", camera.width, camera.height);
            }
            vo = Some(VisualOdometry::new(cfg.clone(), cam)?);
        }
        while imu_i < imu.len() && imu[imu_i].stamp_ns <= c.stamp_ns {
            let r = &imu[imu_i];
            filter.update(r.stamp_ns, r.gyro, r.accel);
            imu_i += 1;
        }
        let aux = AuxMeasurements { attitude: (imu_i > 0).then(|| filter.euler()), altitude_m: None, on_ground: false };
        let g = GrayImage::packed(img.data_bytes()?, wd as usize, ht as usize)?;
        let t0 = Instant::now();
        let e = vo.as_mut().unwrap().process(&g, c.stamp_ns, &aux)?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        times.push(ms);
        if e.status != VoStatus::Ok {
            degraded += 1;
        }
        let p = e.position_ned;
        let a = e.attitude;
        w.write_record([c.stamp_ns.to_string(), p[0].to_string(), p[1].to_string(), p[2].to_string(), a.roll.to_string(), a.pitch.to_string(), a.yaw.to_string(), format!("{ms:.3}"), e.quality.inliers.to_string()])?;
        if let Some(t) = seq.ground_truth_at(c.stamp_ns) {
            est.push(p);
            tru.push(t.position);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    w.flush()?;
    let figures = match has_truth {
        true if est.len() >= 3 => Some(trajectory_figures(&est, &tru, Alignment::Rigid)?),
        _ => None,
    };
    Ok(EvalResult { frames: cams.len(), degraded, frame_ms_p50: rounded_rank(&times[1.min(times.len())..], 0.5), frame_ms_p99: rounded_rank(&times[1.min(times.len())..], 0.99), figures, csv: out })
}

pub fn print(o: &Options, r: &EvalResult) {
    println!("vnav eval vo — {} ({}), {} frames, {} not ok, frame ms p50 {:.2} p99 {:.2}", o.folder.display(), o.mode, r.frames, r.degraded, r.frame_ms_p50, r.frame_ms_p99);
    match &r.figures {
        Some(f) => {
            println!("against the ground truth (rigid alignment, {} frames):", f.frames);
            println!("  distance        {:8.3} m", f.distance_m);
            println!("  final error     {:8.3} m  ({:.2} % of the distance)", f.final_error_m, f.final_error_pct);
            println!("  ATE RMSE        {:8.3} m", f.ate_rmse_m);
            println!("  mean xy drift   {:8.3} m", f.mean_xy_drift_m);
            println!("  mean z drift    {:8.3} m", f.mean_z_drift_m);
        }
        None => println!("no ground truth (mav0/state_groundtruth_estimate0/data.csv): no figures"),
    }
    println!("wrote {}", r.csv.display());
}

/// Writes a short EuRoC-layout sequence rendered by the simulator's
/// `DownCamera` (ideal pinhole, `w`×`h`) along `poses` (NED position, yaw)
/// at 30 Hz, with its calibration and ground truth. For tests.
#[cfg(test)]
pub fn write_rendered_sequence(dir: &std::path::Path, w: u32, h: u32, poses: &[([f64; 3], f64)]) -> Result<()> {
    use std::sync::Arc;
    use vnav_camera::euroc::{EurocWriter, GroundTruthRow};
    use vnav_camera::{Image, PixelFormat};
    use vnav_sim::render::{BodyPose, CameraConfig, DownCamera, Scene, World};
    let world = World::from_toml("[ground]\ntexture = \"gravel.png\"\nm_per_px = 0.004\n")?;
    let scene = Arc::new(Scene::from_world(&world, &vnav_sim::render::asset_dir())?);
    let mut cam = DownCamera::new(&CameraConfig::ideal(w, h, 60.0), scene)?;
    let mut out = EurocWriter::create(dir)?;
    out.write_calibration(&cam.to_opencv_yaml(), 30.0)?;
    let mut px = vec![0u8; (w * h) as usize];
    for (i, (p, yaw)) in poses.iter().enumerate() {
        let t = 1_000_000_000 + i as u64 * 33_333_333;
        let body = BodyPose::from_euler(nalgebra::Vector3::from(*p), 0.0, 0.0, *yaw);
        cam.render_body(&body, &mut px, w as usize)?;
        out.write_frame(t, &Image::new(w, h, PixelFormat::Gray8, px.clone()).map_err(anyhow::Error::msg)?)?;
        let q = body.attitude;
        out.write_ground_truth(&GroundTruthRow { stamp_ns: t, position: *p, attitude_wxyz: [q.w, q.i, q.j, q.k], velocity: None, gyro_bias: None, accel_bias: None })?;
    }
    out.finish()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vnav-eval-vo-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn eval_scores_a_rendered_sequence_against_its_truth() {
        let dir = tmp("straight");
        // 40 frames at 30 Hz: 1.3 s at 1.2 m/s north-east, climbing
        // 2.0 → 2.2 m, yawing 0 → 10°.
        let n = 40;
        let poses: Vec<([f64; 3], f64)> = (0..n)
            .map(|i| {
                let s = i as f64 / (n - 1) as f64;
                ([1.4 * s, 0.8 * s, -(2.0 + 0.2 * s)], 10f64.to_radians() * s)
            })
            .collect();
        write_rendered_sequence(&dir, 320, 240, &poses).unwrap();
        let o = Options { folder: dir.clone(), calib: None, initial_altitude: Some(2.0), mode: Mode::Keyframe, out: None };
        let r = run(&o).unwrap();
        print(&o, &r);
        assert_eq!(r.frames, n);
        assert_eq!(r.degraded, 0);
        let f = r.figures.expect("ground truth present");
        let dist = (1.4f64.powi(2) + 0.8f64.powi(2) + 0.2f64.powi(2)).sqrt();
        assert!((f.distance_m - dist).abs() < 1e-6, "{}", f.distance_m);
        // Exact rendering and the right ζ: centimetre-level errors.
        assert!(f.ate_rmse_m < 0.02, "{f:?}");
        assert!(f.final_error_pct < 2.0, "{f:?}");
        // The CSV has one row per frame and the stated columns.
        let text = std::fs::read_to_string(&r.csv).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next().unwrap(), "timestamp_ns,x,y,z,roll,pitch,yaw,processing_ms,inliers");
        let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
        assert_eq!(rows.len(), n);
        let last = &rows[n - 1];
        assert!((last[6] - 10f64.to_radians()).abs() < 0.01, "yaw {}", last[6]);
        assert!((last[3] + 2.2).abs() < 0.03, "z {}", last[3]);
        // A wrong ζ shows up as a scale error the rigid alignment does not forgive.
        let o2 = Options { initial_altitude: Some(2.6), out: Some(dir.join("wrong.csv")), ..o };
        let f2 = run(&o2).unwrap().figures.unwrap();
        assert!(f2.final_error_m > 0.15, "{f2:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_pieces_are_clear_errors() {
        let dir = tmp("missing");
        std::fs::create_dir_all(&dir).unwrap();
        let o = Options { folder: dir.clone(), calib: None, initial_altitude: Some(2.0), mode: Mode::Seed, out: None };
        assert!(run(&o).unwrap_err().to_string().contains("EuRoC layout"));
        write_rendered_sequence(&dir, 64, 48, &[([0.0, 0.0, -2.0], 0.0)]).unwrap();
        std::fs::remove_file(dir.join("mav0/cam0/calib.yaml")).unwrap();
        assert!(run(&o).unwrap_err().to_string().contains("no calibration"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
