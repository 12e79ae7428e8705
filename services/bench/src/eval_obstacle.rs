//! `vnav eval obstacle <folder>`: the obstacle detector (vnav-obstacle) over a
//! recorded frontal sequence in the EuRoC layout (`mav0/cam0/data.csv` +
//! `mav0/cam0/data/*.png`), one CSV row per evaluated frame. This is how
//! anyone scores the detector on footage we have never seen.
//!
//! The folder may be the sequence root, its `mav0`, or the camera folder
//! itself. The calibration is `--calib` or the first of `calibration.yaml`,
//! `camera.yaml`, `calib.yaml`, `sensor.yaml` (EuRoC's own) found in the
//! camera folder, `mav0` or the root. A recording has no speed of its own:
//! `--speed` gives the forward speed (m/s); without it the detector assumes
//! its configured approach speed (1 m/s), as when hovering.
//!
//! CSV columns: `timestamp_ns,detected,cannot_see,ratio_mkp,ratio_c,
//! very_close,free_l_px,free_r_px,free_u_px,free_d_px,processing_ms` (flags
//! 0/1; free-zone sizes τ of Eq. 4.9, 0 when there is no hull).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use opencv::imgcodecs;
use opencv::prelude::*;
use vnav_common::stats::rounded_rank;
use vnav_obstacle::{Detection, ObstacleConfig, ObstacleDetector, Rule, intrinsics_from_yaml};

/// `vnav eval obstacle`.
#[derive(clap::Args, Debug, Clone)]
pub struct Options {
    /// Sequence folder (holding mav0/cam0/data.csv, or a cam0 folder).
    pub folder: PathBuf,
    /// OpenCV calibration YAML (default: beside the images).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// CSV output (default: stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Forward speed (m/s); default: the detector's assumed approach speed.
    #[arg(long)]
    pub speed: Option<f64>,
    /// speed_adaptive | seed
    #[arg(long, value_parser = parse_rule)]
    pub rule: Option<Rule>,
    /// Detector config TOML (vnav_obstacle::ObstacleConfig, e.g. the [detector] table of deploy/config/obstacle.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// The camera folder (holding `data.csv` and `data/`).
fn camera_dir(folder: &Path) -> Result<PathBuf> {
    for d in [folder.join("mav0/cam0"), folder.join("cam0"), folder.to_path_buf()] {
        if d.join("data.csv").is_file() {
            return Ok(d);
        }
    }
    bail!("{}: no mav0/cam0/data.csv, cam0/data.csv or data.csv (EuRoC layout expected)", folder.display())
}

fn find_calibration(cam_dir: &Path, folder: &Path) -> Option<PathBuf> {
    let dirs = [cam_dir.to_path_buf(), folder.join("mav0"), folder.to_path_buf()];
    for name in ["calibration.yaml", "camera.yaml", "calib.yaml", "sensor.yaml"] {
        for d in &dirs {
            if d.join(name).is_file() {
                return Some(d.join(name));
            }
        }
    }
    None
}

/// `(timestamp_ns, image path)` rows of a EuRoC `data.csv`.
pub fn read_index(cam_dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let csv_path = cam_dir.join("data.csv");
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(true)
        .from_path(&csv_path)
        .with_context(|| format!("cannot read {}", csv_path.display()))?;
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let rec = rec.with_context(|| format!("{} row {}", csv_path.display(), i + 1))?;
        if rec.len() < 2 {
            bail!("{} row {}: want `timestamp,filename`", csv_path.display(), i + 1);
        }
        let t: u64 = rec[0].parse().with_context(|| format!("{} row {}: timestamp `{}`", csv_path.display(), i + 1, &rec[0]))?;
        rows.push((t, cam_dir.join("data").join(&rec[1])));
    }
    rows.sort_by_key(|r| r.0);
    Ok(rows)
}

pub fn csv_header() -> &'static str {
    "timestamp_ns,detected,cannot_see,ratio_mkp,ratio_c,very_close,free_l_px,free_r_px,free_u_px,free_d_px,processing_ms"
}

pub fn csv_row(d: &Detection) -> String {
    let z = d.free_zones.map(|z| [z.tau_l, z.tau_r, z.tau_u, z.tau_d]).unwrap_or([0.0; 4]);
    format!(
        "{},{},{},{:.4},{:.4},{},{:.1},{:.1},{:.1},{:.1},{:.3}",
        d.stamp_ns, d.detected as u8, d.cannot_see as u8, d.ratio_mkp, d.ratio_c, d.very_close as u8, z[0], z[1], z[2], z[3], d.processing_ms
    )
}

pub fn run(o: &Options) -> Result<()> {
    opencv::core::set_num_threads(1)?;
    let cam_dir = camera_dir(&o.folder)?;
    let calib = match &o.calib {
        Some(p) => p.clone(),
        None => find_calibration(&cam_dir, &o.folder)
            .with_context(|| format!("no calibration beside {} (calibration.yaml, camera.yaml, calib.yaml or sensor.yaml): pass --calib", cam_dir.display()))?,
    };
    let text = std::fs::read_to_string(&calib).with_context(|| format!("cannot read calibration {}", calib.display()))?;
    let calibrated = intrinsics_from_yaml(&text).with_context(|| format!("bad calibration {}", calib.display()))?;
    let mut cfg = detector_config(o.config.as_deref())?;
    if let Some(r) = o.rule {
        cfg = if r == Rule::Seed && o.config.is_none() { ObstacleConfig::seed() } else { ObstacleConfig { rule: r, ..cfg } };
    }
    let index = read_index(&cam_dir)?;
    if index.is_empty() {
        bail!("{}: no frames", cam_dir.join("data.csv").display());
    }
    let mut camera = calibrated;
    let mut det = ObstacleDetector::new(camera, cfg)?;
    let mut out: Box<dyn Write> = match &o.out {
        Some(p) => Box::new(std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?)),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    writeln!(out, "{}", csv_header())?;
    let (mut rows, mut detected, mut cannot_see) = (0usize, 0usize, 0usize);
    let mut ms = Vec::new();
    for (t, path) in &index {
        let img = imgcodecs::imread(&path.to_string_lossy().to_string(), imgcodecs::IMREAD_GRAYSCALE).with_context(|| format!("reading {}", path.display()))?;
        if img.empty() {
            bail!("cannot read image {}", path.display());
        }
        let (w, h) = (img.cols() as u32, img.rows() as u32);
        if (w, h) != (camera.width, camera.height) {
            camera = calibrated.rescaled(w, h).with_context(|| format!("{}", path.display()))?;
            det = ObstacleDetector::new(camera, cfg)?;
            eprintln!("images are {w}x{h}, calibration {}x{}: intrinsics rescaled", calibrated.width, calibrated.height);
        }
        // imread gives a continuous 8-bit Mat: rows are `w` bytes apart.
        if !img.is_continuous() || img.typ() != opencv::core::CV_8UC1 {
            bail!("{}: unexpected image layout", path.display());
        }
        if let Some(d) = det.process(img.data_bytes()?, w as usize, h as usize, w as usize, *t, o.speed)? {
            writeln!(out, "{}", csv_row(&d))?;
            rows += 1;
            detected += d.detected as usize;
            cannot_see += d.cannot_see as usize;
            ms.push(d.processing_ms);
        }
    }
    out.flush()?;
    // Index round((n−1)/2) of the sorted times, i.e. n/2; 0 without a frame.
    let med = if ms.is_empty() { 0.0 } else { rounded_rank(&ms, 0.5) };
    eprintln!(
        "{} frames, {rows} evaluated: {detected} detected, {cannot_see} cannot see; median {med:.1} ms per frame; calibration {}",
        index.len(),
        calib.display()
    );
    Ok(())
}

/// `--rule` values.
pub fn parse_rule(s: &str) -> Result<Rule, String> {
    match s {
        "speed_adaptive" | "adaptive" => Ok(Rule::SpeedAdaptive),
        "seed" => Ok(Rule::Seed),
        _ => Err(format!("unknown rule `{s}` (speed_adaptive | seed)")),
    }
}

/// The detector config from a TOML file (`vnav_obstacle::ObstacleConfig`,
/// e.g. the `[detector]` table of deploy/config/obstacle.toml), or the
/// library's defaults without one.
pub fn detector_config(path: Option<&std::path::Path>) -> Result<ObstacleConfig> {
    let Some(p) = path else { return Ok(ObstacleConfig::default()) };
    let t = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
    toml::from_str(&t).with_context(|| format!("bad detector config {}", p.display()))
}
