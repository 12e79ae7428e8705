//! `vnav eval vo <folder>`: the VO on a recorded sequence in the EuRoC
//! layout, scored against its ground truth when it has one.
//!
//! ```text
//! vnav eval vo <folder> [--calib YAML] [--initial-altitude M]
//!              [--config seed|keyframe|fused|fast|fast_sift] [--out CSV]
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
//! The EuRoC reader is `vnav_vo::euroc` (vnav-camera's `euroc` module was
//! not there yet when this was written).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use opencv::prelude::*;
use opencv::imgcodecs;
use serde::Serialize;
use vnav_vo::euroc::{AttitudeFilter, parse_cam_csv, parse_imu_csv, parse_truth_csv, truth_position_at};
use vnav_vo::metrics::{Alignment, TrajectoryFigures, percentile, trajectory_figures};
use vnav_vo::{AuxMeasurements, CameraModel, GrayImage, Mode, VisualOdometry, VoStatus};

pub struct Options {
    pub folder: PathBuf,
    pub calib: Option<PathBuf>,
    pub initial_altitude: Option<f64>,
    pub mode: Mode,
    pub out: Option<PathBuf>,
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

fn mav0(folder: &Path) -> Result<PathBuf> {
    for c in [folder.join("mav0"), folder.to_path_buf()] {
        if c.join("cam0/data.csv").is_file() {
            return Ok(c);
        }
    }
    bail!("{}: no mav0/cam0/data.csv (EuRoC layout expected)", folder.display())
}

pub fn run(o: &Options) -> Result<EvalResult> {
    let mav = mav0(&o.folder)?;
    let calib = match &o.calib {
        Some(c) => c.clone(),
        None => [mav.join("cam0/calib.yaml"), mav.join("cam0/camera.yaml"), o.folder.join("calib.yaml")]
            .into_iter()
            .find(|p| p.is_file())
            .with_context(|| format!("no calibration: give --calib or put calib.yaml in {}", mav.join("cam0").display()))?,
    };
    let text = std::fs::read_to_string(&calib).with_context(|| format!("cannot read {}", calib.display()))?;
    let camera = CameraModel::from_opencv_yaml(&text).with_context(|| format!("calibration {}", calib.display()))?;
    let Some(zeta) = o.initial_altitude else { bail!("--initial-altitude M is required (the altitude of the first frame)") };
    let cams = parse_cam_csv(&std::fs::read_to_string(mav.join("cam0/data.csv"))?).context("cam0/data.csv")?;
    if cams.is_empty() {
        bail!("cam0/data.csv lists no frames");
    }
    let imu = match std::fs::read_to_string(mav.join("imu0/data.csv")) {
        Ok(t) => parse_imu_csv(&t).context("imu0/data.csv")?,
        Err(_) => Vec::new(),
    };
    let truth = match std::fs::read_to_string(mav.join("state_groundtruth_estimate0/data.csv")) {
        Ok(t) => Some(parse_truth_csv(&t).context("state_groundtruth_estimate0/data.csv")?),
        Err(_) => None,
    };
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
    for c in &cams {
        let path = mav.join("cam0/data").join(&c.file);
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
            filter.update(&imu[imu_i]);
            imu_i += 1;
        }
        let aux = AuxMeasurements { attitude: (imu_i > 0).then(|| filter.euler()), altitude_m: None };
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
        if let Some(t) = truth.as_ref().and_then(|t| truth_position_at(t, c.stamp_ns)) {
            est.push(p);
            tru.push(t);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    w.flush()?;
    let figures = match &truth {
        Some(_) if est.len() >= 3 => Some(trajectory_figures(&est, &tru, Alignment::Rigid)?),
        _ => None,
    };
    Ok(EvalResult { frames: cams.len(), degraded, frame_ms_p50: percentile(&times[1.min(times.len())..], 0.5), frame_ms_p99: percentile(&times[1.min(times.len())..], 0.99), figures, csv: out })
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
/// at 30 Hz, with its calibration and ground truth. For tests and demos.
pub fn write_rendered_sequence(dir: &Path, w: u32, h: u32, poses: &[([f64; 3], f64)]) -> Result<()> {
    use std::sync::Arc;
    use vnav_sim::render::{BodyPose, CameraConfig, DownCamera, Scene, World};
    use vnav_vo::euroc::{CamEntry, TruthEntry, write_cam_csv, write_truth_csv};
    let world = World::from_toml("[ground]\ntexture = \"gravel.png\"\nm_per_px = 0.004\n")?;
    let scene = Arc::new(Scene::from_world(&world, &vnav_sim::render::asset_dir())?);
    let mut cam = DownCamera::new(&CameraConfig::ideal(w, h, 60.0), scene)?;
    let data = dir.join("mav0/cam0/data");
    std::fs::create_dir_all(&data)?;
    std::fs::create_dir_all(dir.join("mav0/state_groundtruth_estimate0"))?;
    std::fs::write(dir.join("mav0/cam0/calib.yaml"), cam.to_opencv_yaml())?;
    let (mut cams, mut truth) = (Vec::new(), Vec::new());
    let mut px = vec![0u8; (w * h) as usize];
    for (i, (p, yaw)) in poses.iter().enumerate() {
        let t = 1_000_000_000 + i as u64 * 33_333_333;
        let body = BodyPose::from_euler(nalgebra::Vector3::from(*p), 0.0, 0.0, *yaw);
        cam.render_body(&body, &mut px, w as usize)?;
        let m = opencv::core::Mat::new_rows_cols_with_data(h as i32, w as i32, &px)?.try_clone()?;
        let file = format!("{t}.png");
        imgcodecs::imwrite_def(&*data.join(&file).to_string_lossy(), &m)?;
        cams.push(CamEntry { stamp_ns: t, file });
        let q = body.attitude;
        truth.push(TruthEntry { stamp_ns: t, position: *p, quaternion: [q.w, q.i, q.j, q.k] });
    }
    std::fs::write(dir.join("mav0/cam0/data.csv"), write_cam_csv(&cams))?;
    std::fs::write(dir.join("mav0/state_groundtruth_estimate0/data.csv"), write_truth_csv(&truth))?;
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
