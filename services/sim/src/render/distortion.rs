//! Lens distortion of Appendix B (Eq. B.4): radial (k1, k2, k3) and tangential (p1, p2),
//! in OpenCV's coefficient order `(k1, k2, p1, p2, k3)`.
//!
//! The seed's Eq. B.4 prints the tangential term of `y_d` as `p1 (r² + 2 x_u²)`; that is a
//! typo against the Brown-Conrady model OpenCV implements (`p1 (r² + 2 y_u²)`). We follow
//! OpenCV, because VO reads our calibration through OpenCV and the two must agree.
//! Points are normalised image coordinates (`x = X_c / Z_c`, `y = Y_c / Z_c`), so the
//! centre of distortion `(x_c, y_c)` of Eq. B.4 is the origin.

use serde::{Deserialize, Serialize};

/// Iterations of Newton's method in [`Distortion::undistort`]; it converges quadratically,
/// so this is a guard against points far outside the lens' valid field, not a tuning knob.
const UNDISTORT_MAX_ITERS: usize = 30;
/// Residual (in normalised units) at which undistortion stops: far below 1e-6.
const UNDISTORT_TOL: f64 = 1e-14;

/// Radial/tangential distortion coefficients (Eq. B.4), OpenCV order k1, k2, p1, p2, k3.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    #[serde(default)]
    pub k3: f64,
}

impl Distortion {
    /// No distortion (ideal pinhole, Eq. B.2 only).
    pub const NONE: Distortion = Distortion { k1: 0.0, k2: 0.0, p1: 0.0, p2: 0.0, k3: 0.0 };

    /// From OpenCV's 5-vector `[k1, k2, p1, p2, k3]`.
    pub fn from_opencv(c: [f64; 5]) -> Self {
        Distortion { k1: c[0], k2: c[1], p1: c[2], p2: c[3], k3: c[4] }
    }

    /// OpenCV's 5-vector `[k1, k2, p1, p2, k3]`.
    pub fn to_opencv(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// True when every coefficient is zero: rendering then uses the row-incremental
    /// homography instead of the per-pixel ray table.
    pub fn is_zero(&self) -> bool {
        self.to_opencv().iter().all(|c| *c == 0.0)
    }

    /// Eq. B.4: undistorted normalised point -> distorted normalised point.
    pub fn distort(&self, xu: f64, yu: f64) -> (f64, f64) {
        let r2 = xu * xu + yu * yu;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = xu * radial + 2.0 * self.p1 * xu * yu + self.p2 * (r2 + 2.0 * xu * xu);
        let yd = yu * radial + self.p1 * (r2 + 2.0 * yu * yu) + 2.0 * self.p2 * xu * yu;
        (xd, yd)
    }

    /// Jacobian of [`Self::distort`] at `(xu, yu)`: `[[dxd/dxu, dxd/dyu], [dyd/dxu, dyd/dyu]]`.
    pub fn jacobian(&self, xu: f64, yu: f64) -> [[f64; 2]; 2] {
        let r2 = xu * xu + yu * yu;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d(radial)/d(r2)
        let dradial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2);
        let (p1, p2) = (self.p1, self.p2);
        let dxdx = radial + xu * dradial * 2.0 * xu + 2.0 * p1 * yu + p2 * 6.0 * xu;
        let dxdy = xu * dradial * 2.0 * yu + 2.0 * p1 * xu + p2 * 2.0 * yu;
        let dydx = yu * dradial * 2.0 * xu + p1 * 2.0 * xu + 2.0 * p2 * yu;
        let dydy = radial + yu * dradial * 2.0 * yu + p1 * 6.0 * yu + 2.0 * p2 * xu;
        [[dxdx, dxdy], [dydx, dydy]]
    }

    /// Inverse of Eq. B.4 (which has no closed form): distorted -> undistorted normalised
    /// point by Newton's method started at the distorted point. Returns `None` when it does
    /// not converge (a point outside the region where the polynomial is invertible, e.g.
    /// beyond the fold of a strong barrel lens).
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        if self.is_zero() {
            return Some((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..UNDISTORT_MAX_ITERS {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < UNDISTORT_TOL && ey.abs() < UNDISTORT_TOL {
                return Some((x, y));
            }
            let j = self.jacobian(x, y);
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if !det.is_finite() || det.abs() < 1e-12 {
                return None;
            }
            // Past the fold the model maps outward points inward: reject, as OpenCV's
            // rendering of such rays would be meaningless.
            if det < 0.0 {
                return None;
            }
            x -= (j[1][1] * ex - j[0][1] * ey) / det;
            y -= (-j[1][0] * ex + j[0][0] * ey) / det;
            if !x.is_finite() || !y.is_finite() {
                return None;
            }
        }
        let (fx, fy) = self.distort(x, y);
        ((fx - xd).abs() < 1e-9 && (fy - yd).abs() < 1e-9).then_some((x, y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens() -> Distortion {
        // A typical small-drone wide lens (barrel), values of the order OpenCV calibrates.
        Distortion { k1: -0.28, k2: 0.07, p1: 1.2e-3, p2: -8e-4, k3: -0.005 }
    }

    #[test]
    fn distort_matches_hand_computed_brown_conrady() {
        let d = lens();
        let (x, y) = (0.3, -0.2);
        let r2: f64 = 0.09 + 0.04; // 0.13
        let radial = 1.0 - 0.28 * r2 + 0.07 * r2 * r2 - 0.005 * r2 * r2 * r2;
        let xd = x * radial + 2.0 * 1.2e-3 * x * y + (-8e-4) * (r2 + 2.0 * x * x);
        let yd = y * radial + 1.2e-3 * (r2 + 2.0 * y * y) + 2.0 * (-8e-4) * x * y;
        let (gx, gy) = d.distort(x, y);
        assert!((gx - xd).abs() < 1e-15 && (gy - yd).abs() < 1e-15);
        // Barrel: a point is pulled towards the centre.
        assert!(gx.hypot(gy) < x.hypot(y));
    }

    #[test]
    fn undistort_round_trips_below_1e6() {
        let d = lens();
        let mut worst: f64 = 0.0;
        for i in -20..=20 {
            for j in -15..=15 {
                // normalised coords over a ~70 deg x 55 deg field
                let (xu, yu) = (i as f64 * 0.035, j as f64 * 0.035);
                let (xd, yd) = d.distort(xu, yu);
                let (x2, y2) = d.undistort(xd, yd).expect("converges inside the field");
                worst = worst.max((x2 - xu).abs()).max((y2 - yu).abs());
            }
        }
        assert!(worst < 1e-6, "worst round-trip error {worst}");
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let d = lens();
        let (x, y) = (0.25, 0.4);
        let j = d.jacobian(x, y);
        let h = 1e-7;
        let (ax, ay) = d.distort(x + h, y);
        let (bx, by) = d.distort(x - h, y);
        let (cx, cy) = d.distort(x, y + h);
        let (ex, ey) = d.distort(x, y - h);
        let num = [[(ax - bx) / (2.0 * h), (cx - ex) / (2.0 * h)], [(ay - by) / (2.0 * h), (cy - ey) / (2.0 * h)]];
        for r in 0..2 {
            for c in 0..2 {
                assert!((num[r][c] - j[r][c]).abs() < 1e-6, "J[{r}][{c}] {} vs {}", j[r][c], num[r][c]);
            }
        }
    }

    #[test]
    fn undistort_rejects_points_beyond_the_fold() {
        // Strong barrel: r_d(r) = r (1 - 0.5 r^2) peaks at r = sqrt(2/3), r_d = 0.544.
        let d = Distortion { k1: -0.5, ..Distortion::NONE };
        assert!(d.undistort(0.6, 0.0).is_none());
        let (x, _) = d.undistort(0.5, 0.0).unwrap();
        assert!((d.distort(x, 0.0).0 - 0.5).abs() < 1e-12);
    }
}
