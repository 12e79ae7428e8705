//! The EuRoC MAV dataset layout (ASL format), read and written:
//!
//! ```text
//! <root>/mav0/cam0/data.csv                       #timestamp [ns],filename
//! <root>/mav0/cam0/data/<timestamp>.png
//! <root>/mav0/cam0/sensor.yaml                    EuRoC's camera description (optional)
//! <root>/mav0/cam0/calib.yaml                     OpenCV calibration YAML (vnav's; optional)
//! <root>/mav0/imu0/data.csv                       #timestamp [ns],w_RS_S_x [rad s^-1],..,a_RS_S_z [m s^-2]
//! <root>/mav0/state_groundtruth_estimate0/data.csv
//!     #timestamp, p_RS_R_x [m], p_RS_R_y, p_RS_R_z, q_RS_w [], q_RS_x, q_RS_y, q_RS_z,
//!     v_RS_R_x [m s^-1], v_RS_R_y, v_RS_R_z, b_w_RS_S_x [rad s^-1], .., b_a_RS_S_z [m s^-2]
//! ```
//!
//! [`EurocSequence::open`] accepts the root (holding `mav0/`), `mav0/` itself, or a camera
//! folder (holding `data.csv`); only the camera's `data.csv` is required. The reader lists
//! frames (it does not decode them: that is [`crate::source`]'s job, so one bad image costs
//! one frame), IMU rows and ground-truth rows. Lines are `,`-separated with optional spaces
//! and `\r\n` endings (as in the published sequences); `#` starts a comment/header line.
//!
//! Frames in vnav exports: R = the world frame (local NED), S = the vehicle body (FRD), so
//! `p_RS_R` is the NED position and `q_RS` the body → NED rotation; IMU rows are the body
//! rates and specific force in FRD. A real EuRoC sequence uses its own frames (Vicon / Leica
//! world, IMU body): consumers comparing trajectories should align them (e.g. Umeyama), as
//! every EuRoC evaluation does.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::calib::{CalibError, CameraCalibration};
use crate::image::Image;

#[derive(Debug, thiserror::Error)]
pub enum EurocError {
    #[error("{0} does not exist")]
    NotFound(String),
    #[error("{0} is not an EuRoC sequence: no mav0/cam0/data.csv, cam0/data.csv or data.csv in it")]
    NotASequence(String),
    #[error("{path}:{line}: {msg}")]
    Csv { path: String, line: usize, msg: String },
    #[error("{path}: {msg}")]
    Yaml { path: String, msg: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Calibration(#[from] CalibError),
    #[error("writer: {0}")]
    Write(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> EurocError + '_ {
    move |source| EurocError::Io { path: path.display().to_string(), source }
}

/// One camera frame listed in `data.csv`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameEntry {
    /// Exposure timestamp (ns, the sequence's clock).
    pub stamp_ns: u64,
    /// The image file (`<cam>/data/<filename>`).
    pub path: PathBuf,
}

/// One IMU sample: body rates (rad/s) and specific force (m/s²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuRow {
    pub stamp_ns: u64,
    pub gyro: [f64; 3],
    pub accel: [f64; 3],
}

/// One ground-truth row: position p_RS_R (m), attitude q_RS (w, x, y, z), and when present
/// velocity v_RS_R (m/s) and the IMU biases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruthRow {
    pub stamp_ns: u64,
    pub position: [f64; 3],
    /// Unit quaternion (w, x, y, z), body → world.
    pub attitude_wxyz: [f64; 4],
    pub velocity: Option<[f64; 3]>,
    pub gyro_bias: Option<[f64; 3]>,
    pub accel_bias: Option<[f64; 3]>,
}

impl GroundTruthRow {
    /// The pose at `t_ns` between `a` and `b` (linear position, normalised-lerp attitude,
    /// which for rows 5 ms apart is slerp to 1e-6).
    pub fn interpolate(a: &GroundTruthRow, b: &GroundTruthRow, t_ns: u64) -> GroundTruthRow {
        let span = b.stamp_ns.saturating_sub(a.stamp_ns) as f64;
        let s = if span > 0.0 { (t_ns.saturating_sub(a.stamp_ns) as f64 / span).clamp(0.0, 1.0) } else { 0.0 };
        let lerp3 = |x: [f64; 3], y: [f64; 3]| [x[0] + s * (y[0] - x[0]), x[1] + s * (y[1] - x[1]), x[2] + s * (y[2] - x[2])];
        let qa = a.attitude_wxyz;
        let mut qb = b.attitude_wxyz;
        if qa.iter().zip(&qb).map(|(x, y)| x * y).sum::<f64>() < 0.0 {
            qb = qb.map(|v| -v); // same rotation, shorter way
        }
        let mut q = [0.0; 4];
        for i in 0..4 {
            q[i] = qa[i] + s * (qb[i] - qa[i]);
        }
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let q = if n > 0.0 { q.map(|v| v / n) } else { qa };
        let opt = |x: Option<[f64; 3]>, y: Option<[f64; 3]>| match (x, y) {
            (Some(x), Some(y)) => Some(lerp3(x, y)),
            _ => None,
        };
        GroundTruthRow {
            stamp_ns: t_ns,
            position: lerp3(a.position, b.position),
            attitude_wxyz: q,
            velocity: opt(a.velocity, b.velocity),
            gyro_bias: opt(a.gyro_bias, b.gyro_bias),
            accel_bias: opt(a.accel_bias, b.accel_bias),
        }
    }
}

/// EuRoC's `sensor.yaml` of a camera (the fields vnav uses).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct EurocCameraSensor {
    #[serde(default)]
    pub rate_hz: Option<f64>,
    pub resolution: [u32; 2],
    #[serde(default)]
    pub camera_model: Option<String>,
    /// fu, fv, cu, cv.
    pub intrinsics: [f64; 4],
    #[serde(default)]
    pub distortion_model: Option<String>,
    #[serde(default)]
    pub distortion_coefficients: Vec<f64>,
}

impl EurocCameraSensor {
    /// As an OpenCV calibration (radial-tangential k1 k2 p1 p2 → OpenCV order, k3 = 0).
    pub fn to_calibration(&self) -> CameraCalibration {
        let [fx, fy, cx, cy] = self.intrinsics;
        let mut c = CameraCalibration::pinhole(self.resolution[0], self.resolution[1], fx, fy, cx, cy);
        let mut d = self.distortion_coefficients.clone();
        d.resize(d.len().max(5), 0.0);
        c.distortion = d;
        c
    }
}

/// A sequence on disk.
#[derive(Debug, Clone)]
pub struct EurocSequence {
    /// The `mav0` folder (or the folder holding the camera folder).
    pub mav0: PathBuf,
    /// The camera folder (holding `data.csv` and `data/`).
    pub cam_dir: PathBuf,
    /// Frames in timestamp order.
    pub frames: Vec<FrameEntry>,
    /// `imu0/data.csv` rows (empty when absent).
    pub imu: Vec<ImuRow>,
    /// `state_groundtruth_estimate0/data.csv` rows (empty when absent).
    pub ground_truth: Vec<GroundTruthRow>,
    /// `cam0/calib.yaml` (OpenCV), else `cam0/sensor.yaml` (EuRoC), when present.
    pub calibration: Option<CameraCalibration>,
}

impl EurocSequence {
    /// Opens `folder` with camera `cam0`.
    pub fn open(folder: impl AsRef<Path>) -> Result<Self, EurocError> {
        Self::open_camera(folder, "cam0")
    }

    /// Opens `folder` (root, `mav0` or the camera folder itself) with camera `cam`.
    pub fn open_camera(folder: impl AsRef<Path>, cam: &str) -> Result<Self, EurocError> {
        let folder = folder.as_ref();
        if !folder.exists() {
            return Err(EurocError::NotFound(folder.display().to_string()));
        }
        let (mav0, cam_dir) = if folder.join("mav0").join(cam).join("data.csv").is_file() {
            (folder.join("mav0"), folder.join("mav0").join(cam))
        } else if folder.join(cam).join("data.csv").is_file() {
            (folder.to_path_buf(), folder.join(cam))
        } else if folder.join("data.csv").is_file() {
            (folder.parent().map(Path::to_path_buf).unwrap_or_else(|| folder.to_path_buf()), folder.to_path_buf())
        } else {
            return Err(EurocError::NotASequence(folder.display().to_string()));
        };
        let frames = read_frames(&cam_dir)?;
        let imu_csv = mav0.join("imu0").join("data.csv");
        let imu = if imu_csv.is_file() { read_imu(&imu_csv)? } else { Vec::new() };
        let gt_csv = mav0.join("state_groundtruth_estimate0").join("data.csv");
        let ground_truth = if gt_csv.is_file() { read_ground_truth(&gt_csv)? } else { Vec::new() };
        let calibration = if cam_dir.join("calib.yaml").is_file() {
            Some(CameraCalibration::from_file(&cam_dir.join("calib.yaml"))?)
        } else if cam_dir.join("sensor.yaml").is_file() {
            Some(read_sensor_yaml(&cam_dir.join("sensor.yaml"))?.to_calibration())
        } else {
            None
        };
        Ok(EurocSequence { mav0, cam_dir, frames, imu, ground_truth, calibration })
    }

    /// Ground truth interpolated at `t_ns`; `None` outside the rows' time span.
    pub fn ground_truth_at(&self, t_ns: u64) -> Option<GroundTruthRow> {
        let gt = &self.ground_truth;
        let i = gt.partition_point(|r| r.stamp_ns < t_ns);
        if i < gt.len() && gt[i].stamp_ns == t_ns {
            return Some(gt[i]);
        }
        if i == 0 || i >= gt.len() {
            return None;
        }
        Some(GroundTruthRow::interpolate(&gt[i - 1], &gt[i], t_ns))
    }
}

/// Splits a CSV line into trimmed fields; `None` for blank and `#` lines.
fn fields(line: &str) -> Option<Vec<&str>> {
    let l = line.trim();
    if l.is_empty() || l.starts_with('#') {
        return None;
    }
    Some(l.split(',').map(str::trim).collect())
}

fn read_lines(path: &Path) -> Result<String, EurocError> {
    fs::read_to_string(path).map_err(io_err(path))
}

fn csv_err(path: &Path, line: usize, msg: impl Into<String>) -> EurocError {
    EurocError::Csv { path: path.display().to_string(), line, msg: msg.into() }
}

fn parse_stamp(path: &Path, line: usize, s: &str) -> Result<u64, EurocError> {
    s.parse::<u64>().map_err(|_| csv_err(path, line, format!("timestamp {s:?} is not an integer number of ns")))
}

fn parse_f64s(path: &Path, line: usize, f: &[&str]) -> Result<Vec<f64>, EurocError> {
    f.iter().map(|s| s.parse::<f64>().map_err(|_| csv_err(path, line, format!("{s:?} is not a number")))).collect()
}

fn check_increasing(path: &Path, line: usize, prev: Option<u64>, t: u64) -> Result<(), EurocError> {
    match prev {
        Some(p) if t <= p => Err(csv_err(path, line, format!("timestamp {t} does not increase (previous {p})"))),
        _ => Ok(()),
    }
}

/// `<cam>/data.csv` → frames (paths under `<cam>/data/`).
pub fn read_frames(cam_dir: &Path) -> Result<Vec<FrameEntry>, EurocError> {
    let csv = cam_dir.join("data.csv");
    let text = read_lines(&csv)?;
    let mut out: Vec<FrameEntry> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let Some(f) = fields(line) else { continue };
        if f.len() < 2 || f[1].is_empty() {
            return Err(csv_err(&csv, i + 1, "expected `timestamp,filename`"));
        }
        let t = parse_stamp(&csv, i + 1, f[0])?;
        check_increasing(&csv, i + 1, out.last().map(|e| e.stamp_ns), t)?;
        out.push(FrameEntry { stamp_ns: t, path: cam_dir.join("data").join(f[1]) });
    }
    Ok(out)
}

/// `imu0/data.csv` → rows.
pub fn read_imu(csv: &Path) -> Result<Vec<ImuRow>, EurocError> {
    let text = read_lines(csv)?;
    let mut out: Vec<ImuRow> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let Some(f) = fields(line) else { continue };
        if f.len() < 7 {
            return Err(csv_err(csv, i + 1, format!("expected 7 columns, got {}", f.len())));
        }
        let t = parse_stamp(csv, i + 1, f[0])?;
        check_increasing(csv, i + 1, out.last().map(|r| r.stamp_ns), t)?;
        let v = parse_f64s(csv, i + 1, &f[1..7])?;
        out.push(ImuRow { stamp_ns: t, gyro: [v[0], v[1], v[2]], accel: [v[3], v[4], v[5]] });
    }
    Ok(out)
}

/// `state_groundtruth_estimate0/data.csv` → rows (8 columns at least; 11 with velocity,
/// 17 with biases).
pub fn read_ground_truth(csv: &Path) -> Result<Vec<GroundTruthRow>, EurocError> {
    let text = read_lines(csv)?;
    let mut out: Vec<GroundTruthRow> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let Some(f) = fields(line) else { continue };
        if f.len() < 8 {
            return Err(csv_err(csv, i + 1, format!("expected at least 8 columns (timestamp, p xyz, q wxyz), got {}", f.len())));
        }
        let t = parse_stamp(csv, i + 1, f[0])?;
        check_increasing(csv, i + 1, out.last().map(|r| r.stamp_ns), t)?;
        let v = parse_f64s(csv, i + 1, &f[1..f.len().min(17)])?;
        let q = [v[3], v[4], v[5], v[6]];
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !(n > 0.5 && n < 1.5) {
            return Err(csv_err(csv, i + 1, format!("quaternion {q:?} is not a unit quaternion")));
        }
        let tri = |k: usize| (v.len() >= k + 3).then(|| [v[k], v[k + 1], v[k + 2]]);
        out.push(GroundTruthRow {
            stamp_ns: t,
            position: [v[0], v[1], v[2]],
            attitude_wxyz: q.map(|x| x / n),
            velocity: tri(7),
            gyro_bias: tri(10),
            accel_bias: tri(13),
        });
    }
    Ok(out)
}

pub fn read_sensor_yaml(path: &Path) -> Result<EurocCameraSensor, EurocError> {
    let text = read_lines(path)?;
    serde_yaml_ng::from_str(&text).map_err(|e| EurocError::Yaml { path: path.display().to_string(), msg: e.to_string() })
}

/// Writes a sequence: `EurocWriter::create(root)` makes `root/mav0/{cam0/data, imu0,
/// state_groundtruth_estimate0}`; frames are PNG files named `<stamp>.png`. Rows are
/// buffered; call [`EurocWriter::finish`] to flush (dropping it flushes too, ignoring
/// errors).
pub struct EurocWriter {
    pub mav0: PathBuf,
    pub cam_dir: PathBuf,
    cam_csv: BufWriter<fs::File>,
    imu_csv: BufWriter<fs::File>,
    gt_csv: BufWriter<fs::File>,
    last_frame: Option<u64>,
    frames: usize,
}

impl EurocWriter {
    /// Creates the layout under `root` (which may exist; existing files are overwritten).
    pub fn create(root: impl AsRef<Path>) -> Result<Self, EurocError> {
        let mav0 = root.as_ref().join("mav0");
        let cam_dir = mav0.join("cam0");
        for d in [cam_dir.join("data"), mav0.join("imu0"), mav0.join("state_groundtruth_estimate0")] {
            fs::create_dir_all(&d).map_err(io_err(&d))?;
        }
        let open = |p: PathBuf, header: &str| -> Result<BufWriter<fs::File>, EurocError> {
            let f = fs::File::create(&p).map_err(io_err(&p))?;
            let mut w = BufWriter::new(f);
            writeln!(w, "{header}").map_err(io_err(&p))?;
            Ok(w)
        };
        Ok(EurocWriter {
            cam_csv: open(cam_dir.join("data.csv"), "#timestamp [ns],filename")?,
            imu_csv: open(
                mav0.join("imu0").join("data.csv"),
                "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]",
            )?,
            gt_csv: open(
                mav0.join("state_groundtruth_estimate0").join("data.csv"),
                "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]",
            )?,
            mav0,
            cam_dir,
            last_frame: None,
            frames: 0,
        })
    }

    /// Writes frame `image` taken at `stamp_ns` as `data/<stamp_ns>.png` (lossless).
    pub fn write_frame(&mut self, stamp_ns: u64, image: &Image) -> Result<PathBuf, EurocError> {
        if let Some(p) = self.last_frame
            && stamp_ns <= p
        {
            return Err(EurocError::Write(format!("frame timestamp {stamp_ns} does not increase (previous {p})")));
        }
        let png = image.encode_png().map_err(EurocError::Write)?;
        let name = format!("{stamp_ns}.png");
        let path = self.cam_dir.join("data").join(&name);
        fs::write(&path, png).map_err(io_err(&path))?;
        let csv = self.cam_dir.join("data.csv");
        writeln!(self.cam_csv, "{stamp_ns},{name}").map_err(io_err(&csv))?;
        self.last_frame = Some(stamp_ns);
        self.frames += 1;
        Ok(path)
    }

    pub fn write_imu(&mut self, row: &ImuRow) -> Result<(), EurocError> {
        let [gx, gy, gz] = row.gyro;
        let [ax, ay, az] = row.accel;
        writeln!(self.imu_csv, "{},{gx:?},{gy:?},{gz:?},{ax:?},{ay:?},{az:?}", row.stamp_ns).map_err(io_err(&self.mav0.join("imu0")))
    }

    /// Writes a row; absent velocity and biases are written as zeros (EuRoC has 17 columns).
    pub fn write_ground_truth(&mut self, row: &GroundTruthRow) -> Result<(), EurocError> {
        let p = row.position;
        let q = row.attitude_wxyz;
        let v = row.velocity.unwrap_or([0.0; 3]);
        let bw = row.gyro_bias.unwrap_or([0.0; 3]);
        let ba = row.accel_bias.unwrap_or([0.0; 3]);
        let mut line = row.stamp_ns.to_string();
        for x in p.iter().chain(&q).chain(&v).chain(&bw).chain(&ba) {
            line.push_str(&format!(",{x:?}"));
        }
        writeln!(self.gt_csv, "{line}").map_err(io_err(&self.mav0.join("state_groundtruth_estimate0")))
    }

    /// Writes `cam0/calib.yaml` (OpenCV text as given, e.g. the simulator's) and the
    /// matching EuRoC `cam0/sensor.yaml`.
    pub fn write_calibration(&mut self, opencv_yaml: &str, rate_hz: f64) -> Result<(), EurocError> {
        let c = CameraCalibration::from_opencv_yaml(opencv_yaml)?;
        let p = self.cam_dir.join("calib.yaml");
        fs::write(&p, opencv_yaml).map_err(io_err(&p))?;
        let d = &c.distortion;
        let sensor = format!(
            "# General sensor definitions.\nsensor_type: camera\ncomment: vnav camera (written by vnav)\n\n\
             # Sensor extrinsics wrt. the body-frame (identity: see calib.yaml and the exporter's docs).\n\
             T_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\n\n\
             # Camera specific definitions.\nrate_hz: {rate_hz:?}\nresolution: [{}, {}]\ncamera_model: pinhole\n\
             intrinsics: [{:?}, {:?}, {:?}, {:?}] #fu, fv, cu, cv\ndistortion_model: radial-tangential\n\
             distortion_coefficients: [{:?}, {:?}, {:?}, {:?}]\n",
            c.image_width,
            c.image_height,
            c.fx(),
            c.fy(),
            c.cx(),
            c.cy(),
            d[0],
            d[1],
            d[2],
            d[3],
        );
        let p = self.cam_dir.join("sensor.yaml");
        fs::write(&p, sensor).map_err(io_err(&p))
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Flushes every CSV.
    pub fn finish(mut self) -> Result<(), EurocError> {
        self.flush()
    }

    fn flush(&mut self) -> Result<(), EurocError> {
        let m = self.mav0.clone();
        self.cam_csv.flush().map_err(io_err(&m))?;
        self.imu_csv.flush().map_err(io_err(&m))?;
        self.gt_csv.flush().map_err(io_err(&m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::PixelFormat;

    pub(crate) fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vnav-camera-{tag}-{}-{:?}", std::process::id(), std::thread::current().id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn writer_reader_round_trip() {
        let root = temp_dir("roundtrip");
        let mut w = EurocWriter::create(&root).unwrap();
        let mut images = Vec::new();
        for k in 0..3u64 {
            let data: Vec<u8> = (0..8 * 5).map(|i| (i as u64 * 5 + k * 40) as u8).collect();
            let img = Image::new(8, 5, PixelFormat::Gray8, data).unwrap();
            let t = 1_403_636_579_763_555_584 + k * 50_000_000;
            w.write_frame(t, &img).unwrap();
            images.push((t, img));
        }
        assert!(w.write_frame(1, &images[0].1).is_err(), "non-increasing stamp refused");
        let imu = ImuRow { stamp_ns: 1_403_636_579_758_555_392, gyro: [-0.1, 0.2, 1e-9], accel: [0.01, -0.02, -9.80665] };
        w.write_imu(&imu).unwrap();
        let gt = GroundTruthRow {
            stamp_ns: 1_403_636_579_763_555_584,
            position: [1.5, -2.25, -3.0],
            attitude_wxyz: [0.5f64.sqrt(), 0.0, 0.0, 0.5f64.sqrt()],
            velocity: Some([0.1, 0.2, 0.3]),
            gyro_bias: Some([1e-3, 2e-3, 3e-3]),
            accel_bias: Some([-0.1, 0.0, 0.1]),
        };
        let gt2 = GroundTruthRow { stamp_ns: gt.stamp_ns + 100_000_000, position: [2.5, -2.25, -3.0], attitude_wxyz: [1.0, 0.0, 0.0, 0.0], ..gt };
        w.write_ground_truth(&gt).unwrap();
        w.write_ground_truth(&gt2).unwrap();
        let yaml = crate::calib::CameraCalibration::pinhole(8, 5, 10.0, 11.0, 3.5, 2.0).to_opencv_yaml().unwrap();
        w.write_calibration(&yaml, 20.0).unwrap();
        w.finish().unwrap();

        for folder in [root.clone(), root.join("mav0"), root.join("mav0/cam0")] {
            let s = EurocSequence::open(&folder).unwrap();
            assert_eq!(s.frames.len(), 3);
            for ((t, img), e) in images.iter().zip(&s.frames) {
                assert_eq!(e.stamp_ns, *t);
                let back = Image::decode(&fs::read(&e.path).unwrap(), PixelFormat::Gray8).unwrap();
                assert_eq!(&back, img);
            }
            assert_eq!(s.imu, vec![imu]);
            assert_eq!(s.ground_truth, vec![gt, gt2]);
            let c = s.calibration.unwrap();
            assert_eq!((c.fx(), c.fy(), c.cx(), c.cy(), c.image_width), (10.0, 11.0, 3.5, 2.0, 8));
        }
        let s = EurocSequence::open(&root).unwrap();
        // Halfway: x = 2.0, attitude halfway between yaw 90° and 0° = yaw 45°.
        let mid = s.ground_truth_at(gt.stamp_ns + 50_000_000).unwrap();
        assert!((mid.position[0] - 2.0).abs() < 1e-12);
        let yaw = 2.0 * mid.attitude_wxyz[3].atan2(mid.attitude_wxyz[0]);
        assert!((yaw - std::f64::consts::FRAC_PI_4).abs() < 1e-9, "{yaw}");
        assert!(s.ground_truth_at(gt.stamp_ns - 1).is_none());
        // sensor.yaml alone (a real EuRoC camera) is read too.
        fs::remove_file(root.join("mav0/cam0/calib.yaml")).unwrap();
        let c = EurocSequence::open(&root).unwrap().calibration.unwrap();
        assert_eq!((c.fx(), c.fy(), c.cx(), c.cy(), c.image_height), (10.0, 11.0, 3.5, 2.0, 5));
        fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn reads_published_euroc_lines_and_rejects_bad_ones() {
        let root = temp_dir("parse");
        let cam = root.join("mav0/cam0");
        fs::create_dir_all(cam.join("data")).unwrap();
        // As in MH_01_easy: CRLF, a header, no spaces.
        fs::write(cam.join("data.csv"), "#timestamp [ns],filename\r\n1403636579763555584,1403636579763555584.png\r\n1403636579813555456,1403636579813555456.png\r\n").unwrap();
        let gt = root.join("mav0/state_groundtruth_estimate0");
        fs::create_dir_all(&gt).unwrap();
        fs::write(gt.join("data.csv"), "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n1403636580838555648,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,-0.027876,0.033207,0.800006,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593\n").unwrap();
        let s = EurocSequence::open(&root).unwrap();
        assert_eq!(s.frames[1].stamp_ns, 1_403_636_579_813_555_456);
        assert_eq!(s.frames[1].path, cam.join("data/1403636579813555456.png"));
        assert!(s.imu.is_empty() && s.calibration.is_none());
        let g = &s.ground_truth[0];
        assert_eq!(g.position, [4.688319, -1.786938, 0.783338]);
        assert_eq!(g.velocity, Some([-0.027876, 0.033207, 0.800006]));
        assert_eq!(g.accel_bias, Some([-0.025266, 0.136696, 0.075593]));
        // Errors name the file and the line.
        fs::write(cam.join("data.csv"), "#timestamp [ns],filename\n17,a.png\n12,b.png\n").unwrap();
        let e = EurocSequence::open(&root).unwrap_err().to_string();
        assert!(e.contains("data.csv:3") && e.contains("does not increase"), "{e}");
        fs::write(cam.join("data.csv"), "1.5e9,a.png\n").unwrap();
        assert!(EurocSequence::open(&root).unwrap_err().to_string().contains(":1: timestamp"));
        assert!(matches!(EurocSequence::open(root.join("nope")), Err(EurocError::NotFound(_))));
        assert!(matches!(EurocSequence::open(cam.join("data")), Err(EurocError::NotASequence(_))));
        fs::remove_dir_all(&root).unwrap();
    }
}
