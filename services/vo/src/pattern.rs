//! Initial altitude ζ from a known pattern (Sec. 3.4, Eq. 3.18) for
//! Eq. 3.17 when no altitude sensor is available.
//!
//! The seed's Eq. 3.18 (`d = f h_r / y_img`) holds for a pattern facing the
//! camera. With a chessboard of known square size the plane-to-image
//! homography gives more: the full camera pose over the pattern (Eq. 3.16,
//! decomposed by Eq. 3.20-3.24), whose height above the plane `r₃·t` is ζ
//! even when the camera is tilted. Both are returned; the homography one is
//! the value to use.

use nalgebra::Point2;
use opencv::core::{Size, Vector};

use crate::camera::CameraModel;
use crate::dlt::homography_dlt;
use crate::features::mat_from_gray;
use crate::homography::{CameraPose, altitude_from_pattern, decompose};
use crate::{GrayImage, VoError};

/// A pattern fix.
#[derive(Debug, Clone, Copy)]
pub struct PatternFix {
    /// Height of the camera above the pattern plane (m), from the homography.
    pub altitude_m: f64,
    /// Eq. 3.18 estimate from the imaged length of the first corner row.
    pub eq318_altitude_m: f64,
    /// Camera pose in the pattern frame (x along the corner rows).
    pub camera: CameraPose,
    pub corners: usize,
}

/// Finds a chessboard with `inner = (columns, rows)` inner corners and
/// squares of `square_m` metres in an undistorted frame. `Ok(None)` when no
/// board is seen.
pub fn chessboard_altitude(img: &GrayImage<'_>, inner: (usize, usize), square_m: f64, cam: &CameraModel) -> Result<Option<PatternFix>, VoError> {
    let (cols, rows) = inner;
    if cols < 2 || rows < 2 || !(square_m > 0.0 && square_m.is_finite()) {
        return Err(VoError::InvalidInput("chessboard needs ≥ 2×2 inner corners and a square size > 0".into()));
    }
    let mat = mat_from_gray(img)?;
    let mut corners = Vector::<opencv::core::Point2f>::new();
    let found = opencv::calib3d::find_chessboard_corners_sb_def(&mat, Size::new(cols as i32, rows as i32), &mut corners)?;
    if !found || corners.len() != cols * rows {
        return Ok(None);
    }
    let image: Vec<Point2<f64>> = corners.iter().map(|p| Point2::new(p.x as f64, p.y as f64)).collect();
    let board: Vec<Point2<f64>> = (0..rows).flat_map(|r| (0..cols).map(move |c| Point2::new(c as f64 * square_m, r as f64 * square_m))).collect();
    let h = homography_dlt(&board, &image)?;
    let k_inv = cam.k().try_inverse().ok_or(VoError::Degenerate("singular K"))?;
    let pose = decompose(&k_inv, &h)?;
    let altitude = pose.r_cw.column(2).dot(&pose.t).abs();
    let row_px = (image[cols - 1] - image[0]).norm();
    let eq318 = altitude_from_pattern(0.5 * (cam.fx + cam.fy), (cols - 1) as f64 * square_m, row_px)?;
    Ok(Some(PatternFix { altitude_m: altitude, eq318_altitude_m: eq318, camera: pose, corners: image.len() }))
}
