//! Camera model and undistortion (Algorithm 1's `ImageUndistortion`,
//! Appendix B pinhole + radial/tangential model).
//!
//! Intrinsics come from OpenCV's calibration YAML (`camera_matrix`,
//! `distortion_coefficients`, `image_width`, `image_height`), parsed with
//! OpenCV's own `FileStorage` from a string (no file I/O here), or are given
//! in memory. Undistortion keeps the same `K` for the output image, so the
//! homography decomposition uses `K` unchanged; the remap tables are
//! computed once (`initUndistortRectifyMap`, fixed-point maps) and each frame
//! costs one `remap`.

use nalgebra::Matrix3;
use opencv::core::{self, Mat, MatTraitConst, Size};
use opencv::prelude::*;
use opencv::{calib3d, imgproc};
use serde::{Deserialize, Serialize};

use crate::VoError;

/// Pinhole intrinsics with OpenCV distortion coefficients
/// `(k1, k2, p1, p2[, k3[, k4, k5, k6]])`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub distortion: Vec<f64>,
}

impl CameraModel {
    /// An undistorted pinhole camera with the given horizontal field of view.
    pub fn from_hfov(width: u32, height: u32, hfov_rad: f64) -> Result<Self, VoError> {
        if width == 0 || height == 0 || !(hfov_rad > 0.0 && hfov_rad < std::f64::consts::PI) {
            return Err(VoError::InvalidInput("bad camera size or field of view".into()));
        }
        let f = width as f64 / 2.0 / (hfov_rad / 2.0).tan();
        Ok(Self { width, height, fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0, distortion: vec![] })
    }

    /// The intrinsic matrix `C` (Eq. 3.14).
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    pub fn validate(&self) -> Result<(), VoError> {
        let ok = self.width > 0
            && self.height > 0
            && self.fx > 0.0
            && self.fy > 0.0
            && [self.fx, self.fy, self.cx, self.cy].iter().all(|v| v.is_finite())
            && self.distortion.iter().all(|v| v.is_finite())
            && matches!(self.distortion.len(), 0 | 4 | 5 | 8 | 12 | 14);
        if ok { Ok(()) } else { Err(VoError::InvalidInput(format!("invalid camera model {self:?}"))) }
    }

    /// True when there is a non-zero distortion coefficient.
    pub fn is_distorted(&self) -> bool {
        self.distortion.iter().any(|&d| d != 0.0)
    }

    /// Parses OpenCV's calibration YAML (as written by `cv::FileStorage` /
    /// `calibrateCamera` samples) from a string.
    pub fn from_opencv_yaml(text: &str) -> Result<Self, VoError> {
        let body = if text.trim_start().starts_with("%YAML") { text.to_string() } else { format!("%YAML:1.0\n{text}") };
        let fs = core::FileStorage::new(&body, core::FileStorage_READ | core::FileStorage_MEMORY, "")
            .map_err(|e| VoError::Calibration(format!("not an OpenCV YAML: {e}")))?;
        let node = |name: &str| -> Result<core::FileNode, VoError> {
            let n = fs.get(name).map_err(|e| VoError::Calibration(e.to_string()))?;
            if n.empty().unwrap_or(true) || n.is_none().unwrap_or(true) {
                return Err(VoError::Calibration(format!("missing `{name}`")));
            }
            Ok(n)
        };
        let mat_values = |name: &str| -> Result<Vec<f64>, VoError> {
            let m = node(name)?.mat().map_err(|e| VoError::Calibration(format!("`{name}`: {e}")))?;
            let mut m64 = Mat::default();
            m.convert_to(&mut m64, core::CV_64F, 1.0, 0.0).map_err(|e| VoError::Calibration(e.to_string()))?;
            let v = m64.data_typed::<f64>().map_err(|e| VoError::Calibration(e.to_string()))?.to_vec();
            Ok(v)
        };
        let k = mat_values("camera_matrix")?;
        if k.len() != 9 {
            return Err(VoError::Calibration("camera_matrix is not 3×3".into()));
        }
        let distortion = mat_values("distortion_coefficients").unwrap_or_default();
        let int = |name: &str| -> Result<u32, VoError> {
            let v = node(name)?.to_i32().map_err(|e| VoError::Calibration(e.to_string()))?;
            u32::try_from(v).map_err(|_| VoError::Calibration(format!("`{name}` negative")))
        };
        let cam = Self { width: int("image_width")?, height: int("image_height")?, fx: k[0], fy: k[4], cx: k[2], cy: k[5], distortion };
        cam.validate()?;
        Ok(cam)
    }

    /// The same camera for an image resized by `s` (pixel centres kept).
    pub fn scaled(&self, s: f64) -> Self {
        Self {
            width: (self.width as f64 * s).round() as u32,
            height: (self.height as f64 * s).round() as u32,
            fx: self.fx * s,
            fy: self.fy * s,
            cx: (self.cx + 0.5) * s - 0.5,
            cy: (self.cy + 0.5) * s - 0.5,
            distortion: self.distortion.clone(),
        }
    }
}

impl CameraModel {
    /// The same camera for an image resized to `width`×`height` (each axis
    /// scaled on its own, pixel centres kept): a link that downscales frames
    /// changes K, not the lens.
    pub fn resized(&self, width: u32, height: u32) -> Result<Self, VoError> {
        if width == 0 || height == 0 {
            return Err(VoError::InvalidInput("resized to an empty image".into()));
        }
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        let cam = Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            distortion: self.distortion.clone(),
        };
        cam.validate()?;
        Ok(cam)
    }
}

/// Precomputed undistortion maps for one camera.
pub struct Undistorter {
    map1: Mat,
    map2: Mat,
}

impl Undistorter {
    pub fn new(cam: &CameraModel) -> Result<Self, VoError> {
        cam.validate()?;
        let k = cam.k();
        let km = Mat::from_slice_2d(&[
            [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
            [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
            [k[(2, 0)], k[(2, 1)], k[(2, 2)]],
        ])?;
        let d = Mat::from_slice(&cam.distortion)?.try_clone()?;
        let mut map1 = Mat::default();
        let mut map2 = Mat::default();
        calib3d::init_undistort_rectify_map(
            &km,
            &d,
            &core::no_array(),
            &km,
            Size::new(cam.width as i32, cam.height as i32),
            core::CV_16SC2,
            &mut map1,
            &mut map2,
        )?;
        Ok(Self { map1, map2 })
    }

    /// Undistorts `src` into `dst` (same size, same `K`).
    pub fn undistort(&self, src: &impl core::ToInputArray, dst: &mut Mat) -> Result<(), VoError> {
        imgproc::remap(src, dst, &self.map1, &self.map2, imgproc::INTER_LINEAR, core::BORDER_CONSTANT, core::Scalar::all(0.0))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const YAML: &str = "%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 5.3591573396163199e+02, 0., 3.4228315473308373e+02, 0.,
       5.3591573396163199e+02, 2.3557082909788173e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -2.6637260909660682e-01, -3.8588898922304653e-02,
       1.7831947042852964e-03, -2.8122100441115472e-04,
       2.3839153080878486e-01 ]
";

    #[test]
    fn parses_opencv_calibration_yaml() {
        let c = CameraModel::from_opencv_yaml(YAML).unwrap();
        assert_eq!((c.width, c.height), (640, 480));
        assert!((c.fx - 535.915_733_961_632).abs() < 1e-9);
        assert!((c.cy - 235.57082909788173).abs() < 1e-9);
        assert_eq!(c.distortion.len(), 5);
        assert!((c.distortion[0] + 0.266_372_609_096_606_8).abs() < 1e-12);
        assert!(CameraModel::from_opencv_yaml("foo: 1").is_err());
    }

    #[test]
    fn undistortion_moves_a_corner_pixel_outward_for_barrel_distortion() {
        // Barrel distortion (k1 < 0) pulls the image in; undistorting pushes
        // content away from the centre, so a bright dot near the corner of
        // the distorted image ends up farther from the principal point.
        let mut cam = CameraModel::from_hfov(160, 120, 1.2).unwrap();
        cam.distortion = vec![-0.3, 0.0, 0.0, 0.0, 0.0];
        let u = Undistorter::new(&cam).unwrap();
        let mut img = vec![0u8; 160 * 120];
        for y in 18..22 {
            for x in 23..27 {
                img[y * 160 + x] = 255;
            }
        }
        let src = Mat::new_rows_cols_with_data(120, 160, &img).unwrap();
        let mut dst = Mat::default();
        u.undistort(&src, &mut dst).unwrap();
        let d = dst.data_bytes().unwrap();
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for y in 0..120 {
            for x in 0..160 {
                let v = d[y * 160 + x] as f64;
                sx += v * x as f64;
                sy += v * y as f64;
                n += v;
            }
        }
        let (mx, my) = (sx / n, sy / n);
        let r_after = ((mx - cam.cx).powi(2) + (my - cam.cy).powi(2)).sqrt();
        let r_before = ((24.5 - cam.cx).powi(2) + (19.5 - cam.cy).powi(2)).sqrt();
        assert!(r_after > r_before + 2.0, "{r_before} -> {r_after}");
    }
}
