//! Keypoints through the lens model: from the distorted image to the ideal
//! pinhole image of the same intrinsics (Appendix B, Eq. B.4 inverted).
//!
//! Not in the seed, which measured its ratios on the raw image. The frontal
//! camera's wide-angle lens has barrel distortion (the simulator's k1 =
//! −0.25, the AR.Drone-like lens): it squeezes the image more the further a
//! point is from the axis, so a surface expanding by `s` about the centre
//! spreads by less than `s` in the raw image, and its keypoints, which move
//! outwards into the squeezed part, grow by less than `s` too. At the ROI's
//! edge (31° off axis) this takes 4-8 % off the excess `s − 1`, so Eq. 4.7
//! fired only at about 0.93 of the detection distance and the focus of
//! expansion was pulled towards the centre. On the undistorted points the
//! expansion of a surface is the one scale of the surface model
//! ([`crate::surface`]) again, and thresholds mean the distance they stand for.
//!
//! Positions are undistorted by OpenCV's `undistortPoints` (its iterative
//! inverse of Eq. B.4) into pixels of the same camera matrix; a keypoint's
//! size is scaled by the local areal magnification of that map, `√|det J|`,
//! measured from the same map one pixel to the right and below.

use opencv::calib3d;
use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;

use crate::ObstacleError;
use crate::expansion::SizedPoint;
use crate::roi::CameraIntrinsics;

/// Whether the camera has any distortion to undo.
pub fn is_distorted(camera: &CameraIntrinsics) -> bool {
    camera.distortion.iter().any(|&k| k != 0.0)
}

/// The keypoints in the undistorted pinhole image (same `fx, fy, cx, cy`).
/// Without distortion coefficients, the keypoints themselves.
pub fn undistort_keypoints(camera: &CameraIntrinsics, keypoints: &[SizedPoint]) -> Result<Vec<SizedPoint>, ObstacleError> {
    if !is_distorted(camera) || keypoints.is_empty() {
        return Ok(keypoints.to_vec());
    }
    let k = Mat::from_slice_2d(&[[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]])?;
    let d = Mat::from_slice(&camera.distortion)?;
    // Each keypoint and its neighbours one pixel right and one pixel down.
    let mut src = Vector::<Point2f>::with_capacity(3 * keypoints.len());
    for p in keypoints {
        let (x, y) = (p.x as f32, p.y as f32);
        src.push(Point2f::new(x, y));
        src.push(Point2f::new(x + 1.0, y));
        src.push(Point2f::new(x, y + 1.0));
    }
    let mut dst = Vector::<Point2f>::new();
    calib3d::undistort_points(&src, &mut dst, &k, &d, &opencv::core::no_array(), &k)?;
    let dst = dst.to_vec();
    Ok(keypoints
        .iter()
        .zip(dst.chunks_exact(3))
        .map(|(p, q)| {
            let (o, r, b) = (q[0], q[1], q[2]);
            let det = ((r.x - o.x) * (b.y - o.y) - (b.x - o.x) * (r.y - o.y)) as f64;
            SizedPoint::new(o.x as f64, o.y as f64, p.size * det.abs().sqrt())
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eq. B.4 (radial k1, k2 and tangential p1, p2) from ideal to distorted pixels.
    fn distort(c: &CameraIntrinsics, u: f64, v: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = c.distortion;
        let (x, y) = ((u - c.cx) / c.fx, (v - c.cy) / c.fy);
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (c.cx + c.fx * xd, c.cy + c.fy * yd)
    }

    fn barrel() -> CameraIntrinsics {
        CameraIntrinsics { distortion: [-0.25, 0.07, 1e-3, -5e-4, 0.0], ..CameraIntrinsics::from_diagonal_fov(640, 360, 92.0).unwrap() }
    }

    #[test]
    fn undistorted_positions_invert_the_lens() {
        let c = barrel();
        for &(u, v) in &[(320.0, 180.0), (450.0, 100.0), (200.0, 300.0), (560.0, 330.0)] {
            let (ud, vd) = distort(&c, u, v);
            let q = undistort_keypoints(&c, &[SizedPoint::new(ud, vd, 4.0)]).unwrap()[0];
            assert!((q.x - u).abs() < 0.05 && (q.y - v).abs() < 0.05, "({u}, {v}) → ({ud}, {vd}) → ({}, {})", q.x, q.y);
        }
        // No distortion: the points unchanged.
        let p = SizedPoint::new(100.0, 50.0, 3.0);
        assert_eq!(undistort_keypoints(&CameraIntrinsics::from_diagonal_fov(640, 360, 92.0).unwrap(), &[p]).unwrap(), vec![p]);
    }

    #[test]
    fn barrel_expansion_is_undone() {
        // A surface scaled by 1.3 about the axis, seen through the barrel
        // lens: raw image positions and sizes expand by less; the undistorted
        // ones by 1.3 again (sizes within 1 %).
        let c = barrel();
        let (u1, v1) = (c.cx + 150.0, c.cy + 80.0);
        let (u2, v2) = (c.cx + 1.3 * 150.0, c.cy + 1.3 * 80.0);
        // A keypoint's size in the raw image: a small ideal disc's size times the
        // local areal magnification of the lens there.
        let raw = |u: f64, v: f64, size: f64| {
            let (o, r, b) = (distort(&c, u, v), distort(&c, u + 0.1, v), distort(&c, u, v + 0.1));
            let det = ((r.0 - o.0) * (b.1 - o.1) - (b.0 - o.0) * (r.1 - o.1)) / 0.01;
            SizedPoint::new(o.0, o.1, size * det.sqrt())
        };
        let (a, b) = (raw(u1, v1, 4.0), raw(u2, v2, 5.2));
        let raw_scale = (b.x - c.cx).hypot(b.y - c.cy) / (a.x - c.cx).hypot(a.y - c.cy);
        assert!(raw_scale < 1.27 && b.size / a.size < 1.25, "the lens hides expansion: {raw_scale} {}", b.size / a.size);
        let q = undistort_keypoints(&c, &[a, b]).unwrap();
        let scale = (q[1].x - c.cx).hypot(q[1].y - c.cy) / (q[0].x - c.cx).hypot(q[0].y - c.cy);
        assert!((scale - 1.3).abs() < 1e-3, "{scale}");
        assert!((q[1].size / q[0].size - 1.3).abs() < 0.013, "{}", q[1].size / q[0].size);
    }
}
