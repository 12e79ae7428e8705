//! The region of interest of Algorithm 3 (`DefWrkspc`, Fig. 4.4): the central
//! 62° diagonal field of view of the frontal camera's 92° image.
//!
//! The ROI is computed from the pinhole intrinsics, not cut as a fixed
//! fraction, so it stays the same cone of directions for any camera: a
//! rectangle about the principal point with the image's aspect ratio whose
//! corners lie `fov/2` off the optical axis. With half-extents `a = k·w/2`,
//! `b = k·h/2` the corner ray is `(a/fx, b/fy, 1)`, so
//! `k = tan(fov/2) / hypot(w/(2fx), h/(2fy))`. For the seed's camera
//! (92° diagonal, principal point at the centre) `k = tan 31° / tan 46° ≈ 0.58`.
//! A ROI FOV at least as wide as the image gives the whole image. The ROI is
//! clamped to the image when the principal point is off-centre.
//!
//! Lens distortion is ignored here: the ROI is a detection workspace, a few
//! pixels of distortion at its border do not change which objects are in it.

use serde::{Deserialize, Serialize};

use crate::ObstacleError;

/// Pinhole intrinsics of the frontal camera, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
    /// OpenCV's distortion coefficients `k1, k2, p1, p2, k3` (Eq. B.4; all
    /// zero: an ideal pinhole). The ROI ignores them; the expansion is
    /// measured on undistorted keypoints ([`crate::lens`]).
    #[serde(default)]
    pub distortion: [f64; 5],
}

impl CameraIntrinsics {
    /// Intrinsics of an ideal camera with the given diagonal FOV, principal
    /// point at the image centre and square pixels (e.g. the seed's 92°
    /// AR.Drone frontal camera at 640×360).
    pub fn from_diagonal_fov(width: u32, height: u32, diagonal_fov_deg: f64) -> Result<Self, ObstacleError> {
        if width == 0 || height == 0 || !(diagonal_fov_deg > 0.0 && diagonal_fov_deg < 180.0) {
            return Err(ObstacleError::InvalidInput(format!("bad camera {width}x{height}, fov {diagonal_fov_deg}°")));
        }
        let half_diag = 0.5 * (width as f64).hypot(height as f64);
        let f = half_diag / (0.5 * diagonal_fov_deg.to_radians()).tan();
        Ok(Self {
            fx: f,
            fy: f,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
            width,
            height,
            distortion: [0.0; 5],
        })
    }

    pub fn validate(&self) -> Result<(), ObstacleError> {
        let ok = self.width > 0
            && self.height > 0
            && self.fx.is_finite()
            && self.fy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite()
            && (0.0..=self.width as f64).contains(&self.cx)
            && (0.0..=self.height as f64).contains(&self.cy)
            && self.distortion.iter().all(|k| k.is_finite());
        if ok {
            Ok(())
        } else {
            Err(ObstacleError::InvalidInput(format!("bad intrinsics {self:?}")))
        }
    }

    /// Diagonal FOV (degrees) of the whole image about the principal point
    /// (corner to corner through the axis, for a centred principal point).
    pub fn diagonal_fov_deg(&self) -> f64 {
        2.0 * (0.5 * self.width as f64 / self.fx)
            .hypot(0.5 * self.height as f64 / self.fy)
            .atan()
            .to_degrees()
    }
}

/// The region of interest, in full-image pixel coordinates: columns
/// `x..x+width`, rows `y..y+height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Roi {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl Roi {
    pub fn x_end(&self) -> u32 {
        self.x + self.width
    }
    pub fn y_end(&self) -> u32 {
        self.y + self.height
    }
    /// Whether a full-image point lies inside the ROI.
    pub fn contains(&self, px: f64, py: f64) -> bool {
        px >= self.x as f64 && px < self.x_end() as f64 && py >= self.y as f64 && py < self.y_end() as f64
    }
}

/// The central `roi_fov_deg` diagonal ROI of the image (Fig. 4.4).
pub fn diagonal_fov_roi(cam: &CameraIntrinsics, roi_fov_deg: f64) -> Result<Roi, ObstacleError> {
    cam.validate()?;
    if !(roi_fov_deg > 0.0 && roi_fov_deg < 180.0) {
        return Err(ObstacleError::InvalidInput(format!("ROI FOV {roi_fov_deg}° outside (0, 180)")));
    }
    let (w, h) = (cam.width as f64, cam.height as f64);
    let k = (0.5 * roi_fov_deg.to_radians()).tan() / (0.5 * w / cam.fx).hypot(0.5 * h / cam.fy);
    if k >= 1.0 {
        return Ok(Roi {
            x: 0,
            y: 0,
            width: cam.width,
            height: cam.height,
        });
    }
    let (a, b) = (0.5 * k * w, 0.5 * k * h);
    // Round the edges outward-inclusive to whole pixels, then clamp.
    let x0 = (cam.cx - a).round().clamp(0.0, w);
    let x1 = (cam.cx + a).round().clamp(0.0, w);
    let y0 = (cam.cy - b).round().clamp(0.0, h);
    let y1 = (cam.cy + b).round().clamp(0.0, h);
    if x1 - x0 < 8.0 || y1 - y0 < 8.0 {
        return Err(ObstacleError::InvalidInput(format!(
            "ROI of {roi_fov_deg}° is under 8 px: {:.0}x{:.0}",
            x1 - x0,
            y1 - y0
        )));
    }
    Ok(Roi {
        x: x0 as u32,
        y: y0 as u32,
        width: (x1 - x0) as u32,
        height: (y1 - y0) as u32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Angle (deg) between the optical axis and the ray through pixel (u, v).
    fn off_axis_deg(cam: &CameraIntrinsics, u: f64, v: f64) -> f64 {
        ((u - cam.cx) / cam.fx).hypot((v - cam.cy) / cam.fy).atan().to_degrees()
    }

    #[test]
    fn seed_camera_62_of_92() {
        let cam = CameraIntrinsics::from_diagonal_fov(640, 360, 92.0).unwrap();
        assert!((cam.diagonal_fov_deg() - 92.0).abs() < 1e-9);
        let roi = diagonal_fov_roi(&cam, 62.0).unwrap();
        // k = tan31/tan46 = 0.58028 → 371.4 × 208.9 px centred.
        let k = 31f64.to_radians().tan() / 46f64.to_radians().tan();
        assert!((roi.width as f64 - 640.0 * k).abs() <= 1.0, "{roi:?}");
        assert!((roi.height as f64 - 360.0 * k).abs() <= 1.0, "{roi:?}");
        assert!(((roi.x + roi.x_end()) as f64 / 2.0 - 320.0).abs() <= 0.5);
        assert!(((roi.y + roi.y_end()) as f64 / 2.0 - 180.0).abs() <= 0.5);
        // Its corners are 31° off axis (within a pixel's worth of angle).
        let a = off_axis_deg(&cam, roi.x as f64, roi.y as f64);
        let b = off_axis_deg(&cam, roi.x_end() as f64, roi.y_end() as f64);
        assert!((a - 31.0).abs() < 0.15 && (b - 31.0).abs() < 0.15, "{a} {b}");
    }

    #[test]
    fn anisotropic_off_centre_intrinsics() {
        // fx ≠ fy and an off-centre principal point: the corners are still 31° off axis.
        let cam = CameraIntrinsics {
            fx: 400.0,
            fy: 380.0,
            cx: 330.0,
            cy: 235.0,
            width: 640,
            height: 480,
            distortion: [0.0; 5],
        };
        let roi = diagonal_fov_roi(&cam, 62.0).unwrap();
        let c = off_axis_deg(&cam, roi.x as f64, roi.y as f64);
        let d = off_axis_deg(&cam, roi.x_end() as f64, roi.y_end() as f64);
        assert!((c - 31.0).abs() < 0.15 && (d - 31.0).abs() < 0.15, "{c} {d} {roi:?}");
        // Aspect ratio of the image kept.
        assert!((roi.width as f64 / roi.height as f64 - 640.0 / 480.0).abs() < 0.02);
    }

    #[test]
    fn wide_roi_is_whole_image_and_bad_input_errors() {
        let cam = CameraIntrinsics::from_diagonal_fov(640, 360, 92.0).unwrap();
        assert_eq!(
            diagonal_fov_roi(&cam, 100.0).unwrap(),
            Roi {
                x: 0,
                y: 0,
                width: 640,
                height: 360
            }
        );
        assert!(diagonal_fov_roi(&cam, 0.0).is_err());
        assert!(diagonal_fov_roi(&cam, 0.5).is_err());
        let bad = CameraIntrinsics { fx: -1.0, ..cam };
        assert!(diagonal_fov_roi(&bad, 62.0).is_err());
    }
}
