//! The frontal camera's intrinsics from its calibration file (OpenCV's
//! calibration YAML, `camera_matrix`,
//! `distortion_coefficients`, `image_width`, `image_height`). Parsed from a
//! string with OpenCV's own `FileStorage` (no file I/O here).
//!
//! A EuRoC `sensor.yaml` (`resolution: [w, h]`, `intrinsics: [fu, fv, cu,
//! cv]`) is accepted too, so a recorded EuRoC-layout sequence can be scored
//! with the calibration it ships with. The distortion coefficients (OpenCV's
//! `k1 k2 p1 p2 [k3]`, EuRoC's `radial-tangential` ones) are kept: the
//! expansion is measured on undistorted keypoints ([`crate::lens`]). Other
//! lens models (EuRoC's `equidistant`) are read as no distortion.

use opencv::core::{self, FileNode, Mat};
use opencv::prelude::*;

use crate::ObstacleError;
use crate::roi::CameraIntrinsics;

fn bad(m: impl Into<String>) -> ObstacleError {
    ObstacleError::InvalidInput(format!("calibration: {}", m.into()))
}

/// Parses an OpenCV calibration YAML (or a EuRoC `sensor.yaml`).
pub fn intrinsics_from_yaml(text: &str) -> Result<CameraIntrinsics, ObstacleError> {
    // FileStorage wants the `%YAML:1.0` directive; EuRoC's files and hand
    // written ones often lack it.
    let body = if text.trim_start().starts_with("%YAML") { text.to_string() } else { format!("%YAML:1.0\n---\n{text}") };
    let fs = core::FileStorage::new(&body, core::FileStorage_READ | core::FileStorage_MEMORY, "").map_err(|e| bad(format!("not an OpenCV YAML: {e}")))?;
    let node = |name: &str| -> Option<FileNode> {
        let n = fs.get(name).ok()?;
        if n.empty().unwrap_or(true) || n.is_none().unwrap_or(true) { None } else { Some(n) }
    };
    let seq = |n: &FileNode| -> Result<Vec<f64>, ObstacleError> {
        if n.is_seq().unwrap_or(false) {
            let len = n.size().map_err(|e| bad(e.to_string()))?;
            (0..len as i32).map(|i| n.at(i).and_then(|x| x.real()).map_err(|e| bad(e.to_string()))).collect()
        } else {
            let m = n.mat().map_err(|e| bad(e.to_string()))?;
            let mut m64 = Mat::default();
            m.convert_to(&mut m64, core::CV_64F, 1.0, 0.0).map_err(|e| bad(e.to_string()))?;
            Ok(m64.data_typed::<f64>().map_err(|e| bad(e.to_string()))?.to_vec())
        }
    };
    let cam = if let Some(k) = node("camera_matrix") {
        let k = seq(&k)?;
        if k.len() != 9 {
            return Err(bad("camera_matrix is not 3×3"));
        }
        let int = |name: &str| -> Result<u32, ObstacleError> {
            let v = node(name).ok_or_else(|| bad(format!("missing `{name}`")))?.to_i32().map_err(|e| bad(e.to_string()))?;
            u32::try_from(v).map_err(|_| bad(format!("`{name}` negative")))
        };
        let distortion = match node("distortion_coefficients") {
            Some(d) => distortion(&seq(&d)?)?,
            None => [0.0; 5],
        };
        CameraIntrinsics { fx: k[0], fy: k[4], cx: k[2], cy: k[5], width: int("image_width")?, height: int("image_height")?, distortion }
    } else if let (Some(i), Some(r)) = (node("intrinsics"), node("resolution")) {
        let (i, r) = (seq(&i)?, seq(&r)?);
        if i.len() != 4 || r.len() != 2 || r.iter().any(|v| !(*v >= 1.0 && *v < 1e5)) {
            return Err(bad("EuRoC sensor.yaml needs intrinsics [fu, fv, cu, cv] and resolution [w, h]"));
        }
        let radtan = node("distortion_model").and_then(|m| m.to_string().ok()).is_none_or(|m| m == "radial-tangential" || m == "plumb_bob");
        let distortion = match node("distortion_coefficients") {
            Some(d) if radtan => distortion(&seq(&d)?)?,
            _ => [0.0; 5],
        };
        CameraIntrinsics { fx: i[0], fy: i[1], cx: i[2], cy: i[3], width: r[0] as u32, height: r[1] as u32, distortion }
    } else {
        return Err(bad("neither `camera_matrix` (OpenCV) nor `intrinsics` + `resolution` (EuRoC) found"));
    };
    cam.validate()?;
    Ok(cam)
}

/// `k1 k2 p1 p2 [k3]` from OpenCV's 4, 5 or more coefficients (the rational
/// and thin-prism terms beyond k3 must be zero: not modelled).
fn distortion(d: &[f64]) -> Result<[f64; 5], ObstacleError> {
    if d.len() < 4 || d[5.min(d.len())..].iter().any(|&k| k != 0.0) || d.iter().any(|k| !k.is_finite()) {
        return Err(bad(format!("distortion_coefficients {d:?}: want finite k1 k2 p1 p2 [k3]")));
    }
    let mut out = [0.0; 5];
    out[..d.len().min(5)].copy_from_slice(&d[..d.len().min(5)]);
    Ok(out)
}

impl CameraIntrinsics {
    /// The same camera for frames resized to `width`×`height` (a camera
    /// ingest that downscales), when the aspect ratio is kept within 1 %.
    pub fn rescaled(&self, width: u32, height: u32) -> Result<Self, ObstacleError> {
        let (sx, sy) = (width as f64 / self.width as f64, height as f64 / self.height as f64);
        if width == 0 || height == 0 || (sx / sy - 1.0).abs() > 0.01 {
            return Err(ObstacleError::InvalidInput(format!(
                "frame {width}x{height} is not the calibrated {}x{} scaled",
                self.width, self.height
            )));
        }
        // Pixel centres at integer coordinates: (c + 0.5)·s − 0.5.
        // The distortion acts on normalised coordinates: unchanged.
        Ok(Self { fx: self.fx * sx, fy: self.fy * sy, cx: (self.cx + 0.5) * sx - 0.5, cy: (self.cy + 0.5) * sy - 0.5, width, height, distortion: self.distortion })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPENCV: &str = "%YAML:1.0
---
image_width: 640
image_height: 360
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 3.1e+02, 0., 3.2e+02, 0., 3.05e+02, 1.8e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.25, 0.07, 0., 0., 0. ]
";

    const EUROC: &str = "# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
";

    #[test]
    fn parses_opencv_and_euroc_calibrations() {
        let c = intrinsics_from_yaml(OPENCV).unwrap();
        assert_eq!((c.width, c.height, c.fx, c.fy, c.cx, c.cy), (640, 360, 310.0, 305.0, 320.0, 180.0));
        let e = intrinsics_from_yaml(EUROC).unwrap();
        assert_eq!(c.distortion, [-0.25, 0.07, 0.0, 0.0, 0.0]);
        assert_eq!((e.width, e.height, e.fx, e.fy, e.cx, e.cy), (752, 480, 458.654, 457.296, 367.215, 248.375));
        assert_eq!(e.distortion, [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0]);
        assert_eq!(intrinsics_from_yaml(&EUROC.replace("radial-tangential", "equidistant")).unwrap().distortion, [0.0; 5]);
        assert!(intrinsics_from_yaml(&OPENCV.replace("-0.25, 0.07, 0., 0., 0.", "-0.25, 0.07")).is_err());
        assert!(intrinsics_from_yaml("foo: 1").is_err());
        assert!(intrinsics_from_yaml(&OPENCV.replace("image_width: 640\n", "")).is_err());
        assert!(intrinsics_from_yaml(&OPENCV.replace("3.1e+02", "-3.1e+02")).is_err());
    }

    #[test]
    fn rescaling_keeps_the_field_of_view() {
        let c = CameraIntrinsics::from_diagonal_fov(1280, 720, 92.0).unwrap();
        let h = c.rescaled(640, 360).unwrap();
        assert!((h.diagonal_fov_deg() - 92.0).abs() < 0.05, "{}", h.diagonal_fov_deg());
        assert!((h.cx - 319.75).abs() < 1e-9 && (h.fx - c.fx / 2.0).abs() < 1e-9);
        assert!(c.rescaled(640, 480).is_err());
    }
}
