//! A camera's calibration in OpenCV's calibration YAML layout:
//! `image_width`, `image_height`, `camera_matrix` (3×3, K of Eq. B.2) and
//! `distortion_coefficients` (k1 k2 p1 p2 k3 of Eq. B.4, OpenCV order), read and written
//! through OpenCV's own `FileStorage` (in memory), so whatever OpenCV or the simulator
//! writes is read, and what is written here OpenCV reads.
//!
//! Optional extras `vnav calibrate` adds (the names of OpenCV's calibration sample):
//! `rms_reprojection_error` (px), `nr_of_frames`, `board_width`, `board_height`,
//! `square_size` (m).

use opencv::core::{FileStorage, FileStorageTrait, FileStorageTraitConst, FileNodeTraitConst, Mat, MatTraitConst};
use opencv::prelude::*;

#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("calibration YAML: {0}")]
    Parse(String),
    #[error("calibration YAML lacks `{0}`")]
    Missing(&'static str),
    #[error("calibration YAML: {0}")]
    Invalid(String),
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// Pinhole intrinsics + distortion (Appendix B).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalibration {
    pub image_width: u32,
    pub image_height: u32,
    /// K row-major: fx 0 cx / 0 fy cy / 0 0 1.
    pub camera_matrix: [f64; 9],
    /// OpenCV order (k1, k2, p1, p2[, k3[, k4, k5, k6]]).
    pub distortion: Vec<f64>,
    /// RMS reprojection error of the calibration (px), when it came from one.
    pub rms_reprojection_error: Option<f64>,
    /// Views used, board inner corners (cols, rows) and square size (m), when known.
    pub nr_of_frames: Option<u32>,
    pub board: Option<(u32, u32, f64)>,
}

fn cv(e: opencv::Error) -> CalibError {
    CalibError::Parse(e.to_string())
}

impl CameraCalibration {
    pub fn fx(&self) -> f64 {
        self.camera_matrix[0]
    }
    pub fn fy(&self) -> f64 {
        self.camera_matrix[4]
    }
    pub fn cx(&self) -> f64 {
        self.camera_matrix[2]
    }
    pub fn cy(&self) -> f64 {
        self.camera_matrix[5]
    }

    /// Plain pinhole camera (no distortion).
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        CameraCalibration {
            image_width: width,
            image_height: height,
            camera_matrix: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            distortion: vec![0.0; 5],
            rms_reprojection_error: None,
            nr_of_frames: None,
            board: None,
        }
    }

    /// Parses OpenCV calibration YAML (or XML) text.
    pub fn from_opencv_yaml(text: &str) -> Result<Self, CalibError> {
        if text.trim().is_empty() {
            return Err(CalibError::Parse("empty text".into()));
        }
        let fs = FileStorage::new(text, opencv::core::FileStorage_READ | opencv::core::FileStorage_MEMORY, "").map_err(cv)?;
        if !fs.is_opened().map_err(cv)? {
            return Err(CalibError::Parse("OpenCV FileStorage cannot parse it".into()));
        }
        let int = |name: &'static str| -> Result<Option<i32>, CalibError> {
            let n = fs.get(name).map_err(cv)?;
            if n.is_none().map_err(cv)? { Ok(None) } else { Ok(Some(n.to_i32().map_err(cv)?)) }
        };
        let real = |name: &'static str| -> Result<Option<f64>, CalibError> {
            let n = fs.get(name).map_err(cv)?;
            if n.is_none().map_err(cv)? { Ok(None) } else { Ok(Some(n.real().map_err(cv)?)) }
        };
        let mat = |name: &'static str| -> Result<Option<Vec<f64>>, CalibError> {
            let n = fs.get(name).map_err(cv)?;
            if n.is_none().map_err(cv)? {
                return Ok(None);
            }
            let m = n.mat().map_err(cv)?;
            if m.empty() {
                return Err(CalibError::Invalid(format!("`{name}` is not a matrix")));
            }
            let mut d = Mat::default();
            m.convert_to(&mut d, opencv::core::CV_64F, 1.0, 0.0).map_err(cv)?;
            let d = d.reshape(1, 1).map_err(cv)?.try_clone().map_err(cv)?;
            Ok(Some(d.data_typed::<f64>().map_err(cv)?.to_vec()))
        };
        let w = int("image_width")?.ok_or(CalibError::Missing("image_width"))?;
        let h = int("image_height")?.ok_or(CalibError::Missing("image_height"))?;
        let k = mat("camera_matrix")?.ok_or(CalibError::Missing("camera_matrix"))?;
        let dist = mat("distortion_coefficients")?.unwrap_or_else(|| vec![0.0; 5]);
        if w <= 0 || h <= 0 {
            return Err(CalibError::Invalid(format!("image size {w}x{h}")));
        }
        let camera_matrix: [f64; 9] = k
            .as_slice()
            .try_into()
            .map_err(|_| CalibError::Invalid(format!("camera_matrix has {} elements, not 9", k.len())))?;
        let c = CameraCalibration {
            image_width: w as u32,
            image_height: h as u32,
            camera_matrix,
            distortion: dist,
            rms_reprojection_error: real("rms_reprojection_error")?.or(real("avg_reprojection_error")?),
            nr_of_frames: int("nr_of_frames")?.map(|n| n.max(0) as u32),
            board: match (int("board_width")?, int("board_height")?, real("square_size")?) {
                (Some(bw), Some(bh), Some(s)) => Some((bw.max(0) as u32, bh.max(0) as u32, s)),
                _ => None,
            },
        };
        c.validate()?;
        Ok(c)
    }

    pub fn from_file(path: &std::path::Path) -> Result<Self, CalibError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibError::Io { path: path.display().to_string(), source })?;
        Self::from_opencv_yaml(&text)
    }

    /// fx, fy > 0, finite numbers, a distortion vector OpenCV accepts (4, 5, 8, 12 or 14).
    pub fn validate(&self) -> Result<(), CalibError> {
        if !(self.fx() > 0.0 && self.fy() > 0.0) || self.camera_matrix.iter().any(|v| !v.is_finite()) {
            return Err(CalibError::Invalid("camera_matrix needs finite fx, fy > 0".into()));
        }
        if ![4, 5, 8, 12, 14].contains(&self.distortion.len()) || self.distortion.iter().any(|v| !v.is_finite()) {
            return Err(CalibError::Invalid(format!("{} distortion coefficients (OpenCV takes 4, 5, 8, 12 or 14 finite values)", self.distortion.len())));
        }
        Ok(())
    }

    /// OpenCV calibration YAML (written by OpenCV's FileStorage).
    pub fn to_opencv_yaml(&self) -> Result<String, CalibError> {
        self.validate()?;
        let mut fs = FileStorage::new(".yaml", opencv::core::FileStorage_WRITE | opencv::core::FileStorage_MEMORY, "").map_err(cv)?;
        fs.write_i32("image_width", self.image_width as i32).map_err(cv)?;
        fs.write_i32("image_height", self.image_height as i32).map_err(cv)?;
        let k = Mat::new_rows_cols_with_data(3, 3, &self.camera_matrix).map_err(cv)?;
        fs.write_mat("camera_matrix", &k).map_err(cv)?;
        let d = Mat::new_rows_cols_with_data(1, self.distortion.len() as i32, &self.distortion).map_err(cv)?;
        fs.write_mat("distortion_coefficients", &d).map_err(cv)?;
        if let Some(e) = self.rms_reprojection_error {
            fs.write_f64("rms_reprojection_error", e).map_err(cv)?;
        }
        if let Some(n) = self.nr_of_frames {
            fs.write_i32("nr_of_frames", n as i32).map_err(cv)?;
        }
        if let Some((bw, bh, s)) = self.board {
            fs.write_i32("board_width", bw as i32).map_err(cv)?;
            fs.write_i32("board_height", bh as i32).map_err(cv)?;
            fs.write_f64("square_size", s).map_err(cv)?;
        }
        fs.release_and_get_string().map_err(cv)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the simulator's writer produces (byte-identical to OpenCV 4.6's).
    const SIM_YAML: &str = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 512., 0., 3.1950000000000000e+02, 0., 512.,\n       2.3950000000000000e+02, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -8.0000000000000002e-02, 1.0000000000000000e-02, 0., 0., 0. ]\n";

    #[test]
    fn reads_the_simulators_yaml_and_round_trips() {
        let c = CameraCalibration::from_opencv_yaml(SIM_YAML).unwrap();
        assert_eq!((c.image_width, c.image_height), (640, 480));
        assert_eq!((c.fx(), c.fy(), c.cx(), c.cy()), (512.0, 512.0, 319.5, 239.5));
        assert_eq!(c.distortion, vec![-0.08, 0.01, 0.0, 0.0, 0.0]);
        assert_eq!(c.rms_reprojection_error, None);
        // Without extras OpenCV writes exactly what the simulator writes.
        assert_eq!(c.to_opencv_yaml().unwrap(), SIM_YAML);
        let mut e = c.clone();
        e.rms_reprojection_error = Some(0.25);
        e.nr_of_frames = Some(13);
        e.board = Some((9, 6, 0.025));
        let y = e.to_opencv_yaml().unwrap();
        assert!(y.contains("rms_reprojection_error: 2.5000000000000000e-01"), "{y}");
        assert_eq!(CameraCalibration::from_opencv_yaml(&y).unwrap(), e);
    }

    #[test]
    fn bad_yaml_is_an_error() {
        assert!(CameraCalibration::from_opencv_yaml("").is_err());
        assert!(matches!(
            CameraCalibration::from_opencv_yaml("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"),
            Err(CalibError::Missing("camera_matrix"))
        ));
        let zero_f = SIM_YAML.replace("[ 512., 0., 3.195", "[ 0., 0., 3.195");
        assert!(matches!(CameraCalibration::from_opencv_yaml(&zero_f), Err(CalibError::Invalid(_))));
    }
}
