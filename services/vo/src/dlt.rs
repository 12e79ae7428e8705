//! Normalised Direct Linear Transform for the planar homography
//! (Eq. 3.7-3.13).
//!
//! Each correspondence `q_{i-1} ↔ q_i` gives the two rows `a_xᵀ`, `a_yᵀ` of
//! Eq. 3.10; stacked they form the `2n×9` matrix `A` of Eq. 3.12 and `h` is the
//! right singular vector of the smallest singular value σ₉ (Eq. 3.13).
//! Points are first normalised (Hartley: centroid to the origin, mean
//! distance √2) so that `A` is well conditioned; without it the pixel
//! magnitudes (~10²) and their products (~10⁵) make the SVD solution drift.

use nalgebra::{DMatrix, Matrix3, Point2, SMatrix, SVector};

use crate::VoError;

/// Similarity `T` that moves the centroid to the origin and scales the mean
/// distance to √2.
pub fn normalising_transform(pts: &[Point2<f64>]) -> Result<Matrix3<f64>, VoError> {
    let n = pts.len() as f64;
    let (mut cx, mut cy) = (0.0, 0.0);
    for p in pts {
        cx += p.x;
        cy += p.y;
    }
    cx /= n;
    cy /= n;
    let mean_d = pts
        .iter()
        .map(|p| ((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    if !(mean_d.is_finite() && mean_d > 1e-12) {
        return Err(VoError::Degenerate("coincident points"));
    }
    let s = std::f64::consts::SQRT_2 / mean_d;
    Ok(Matrix3::new(s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0))
}

/// Applies a homography to a point (with the homogeneous division of Eq. 3.7).
/// Returns `None` for a point mapped to infinity.
#[inline]
pub fn transfer(h: &Matrix3<f64>, p: &Point2<f64>) -> Option<Point2<f64>> {
    let w = h[(2, 0)] * p.x + h[(2, 1)] * p.y + h[(2, 2)];
    if w.abs() < 1e-12 {
        return None;
    }
    Some(Point2::new(
        (h[(0, 0)] * p.x + h[(0, 1)] * p.y + h[(0, 2)]) / w,
        (h[(1, 0)] * p.x + h[(1, 1)] * p.y + h[(1, 2)]) / w,
    ))
}

fn apply(t: &Matrix3<f64>, p: &Point2<f64>) -> Point2<f64> {
    Point2::new(t[(0, 0)] * p.x + t[(0, 2)], t[(1, 1)] * p.y + t[(1, 2)])
}

/// Scales `h` so that `h₃₃ = 1` when possible, else to unit Frobenius norm.
pub fn normalise_scale(h: &Matrix3<f64>) -> Matrix3<f64> {
    if h[(2, 2)].abs() > 1e-12 {
        h / h[(2, 2)]
    } else {
        h / h.norm()
    }
}

/// Homography `H` with `q_i ~ H q_{i-1}` (Eq. 3.7) from `n ≥ 4`
/// correspondences, least squares in the algebraic error via SVD
/// (Eq. 3.11-3.13), on normalised coordinates.
pub fn homography_dlt(from: &[Point2<f64>], to: &[Point2<f64>]) -> Result<Matrix3<f64>, VoError> {
    if from.len() != to.len() {
        return Err(VoError::InvalidInput("correspondence lists differ in length".into()));
    }
    let n = from.len();
    if n < 4 {
        return Err(VoError::TooFewPoints { needed: 4, got: n });
    }
    let t1 = normalising_transform(from)?;
    let t2 = normalising_transform(to)?;
    // nalgebra's SVD is thin: with fewer rows than 9 the null vector would be
    // missing from Vᵀ, so pad A with zero rows up to 9 (this changes nothing
    // in the solution space).
    let rows = (2 * n).max(9);
    let mut a = DMatrix::<f64>::zeros(rows, 9);
    for k in 0..n {
        let p = apply(&t1, &from[k]);
        let q = apply(&t2, &to[k]);
        let (x, y, xi, yi) = (p.x, p.y, q.x, q.y);
        // Eq. 3.10: a_x and a_y.
        let ax = [x, y, 1.0, 0.0, 0.0, 0.0, -x * xi, -y * xi, -xi];
        let ay = [0.0, 0.0, 0.0, x, y, 1.0, -x * yi, -y * yi, -yi];
        for c in 0..9 {
            a[(2 * k, c)] = ax[c];
            a[(2 * k + 1, c)] = ay[c];
        }
    }
    let svd = a.svd(false, true);
    let vt = svd.v_t.ok_or(VoError::Degenerate("SVD failed"))?;
    // Eq. 3.13: the singular vector of the smallest singular value σ₉.
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or(VoError::Degenerate("SVD failed"))?;
    let h = vt.row(imin);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let t2_inv = t2.try_inverse().ok_or(VoError::Degenerate("normalisation"))?;
    let hm = t2_inv * hn * t1;
    if !hm.iter().all(|v| v.is_finite()) || hm.norm() < 1e-15 {
        return Err(VoError::Degenerate("non-finite homography"));
    }
    Ok(normalise_scale(&hm))
}

/// Homography from exactly 4 correspondences by solving the 8×8 system of
/// Eq. 3.8 with `h₃₃ = 1` (normalised coordinates). Used for RANSAC's minimal
/// samples where it is ~10× faster than the SVD and gives the same exact fit.
pub fn homography_minimal(from: &[Point2<f64>; 4], to: &[Point2<f64>; 4]) -> Result<Matrix3<f64>, VoError> {
    let t1 = normalising_transform(from)?;
    let t2 = normalising_transform(to)?;
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for k in 0..4 {
        let p = apply(&t1, &from[k]);
        let q = apply(&t2, &to[k]);
        let (x, y, xi, yi) = (p.x, p.y, q.x, q.y);
        let r = 2 * k;
        a.row_mut(r).copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -x * xi, -y * xi]);
        b[r] = xi;
        a.row_mut(r + 1).copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -x * yi, -y * yi]);
        b[r + 1] = yi;
    }
    let lu = a.lu();
    let h = lu.solve(&b).ok_or(VoError::Degenerate("singular minimal sample"))?;
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0);
    let t2_inv = t2.try_inverse().ok_or(VoError::Degenerate("normalisation"))?;
    let hm = t2_inv * hn * t1;
    if !hm.iter().all(|v| v.is_finite()) {
        return Err(VoError::Degenerate("non-finite homography"));
    }
    Ok(normalise_scale(&hm))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Matrix3<f64>, b: &Matrix3<f64>, tol: f64) -> bool {
        (normalise_scale(a) - normalise_scale(b)).abs().max() < tol
    }

    #[test]
    fn unit_square_to_hand_made_quadrilateral() {
        // Hand-derived: H maps (0,0)->(1,2), (1,0)->(3,2), (0,1)->(1,5),
        // (1,1)->(4.2,5.9) for H = [[a,0,1],[0,b,2],[g,h,1]] ... instead use a
        // known H and its hand-computed images:
        // H = [[2,0,1],[0,3,2],[0.1,0.2,1]]
        // (0,0) -> (1,2)/1 ; (1,0) -> (3,2)/1.1 ; (0,1) -> (1,5)/1.2 ;
        // (1,1) -> (3,5)/1.3 ; (2,1) -> (5,5)/1.4
        let h_true = Matrix3::new(2.0, 0.0, 1.0, 0.0, 3.0, 2.0, 0.1, 0.2, 1.0);
        let from = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(0.0, 1.0),
            Point2::new(1.0, 1.0),
            Point2::new(2.0, 1.0),
        ];
        let to = [
            Point2::new(1.0, 2.0),
            Point2::new(3.0 / 1.1, 2.0 / 1.1),
            Point2::new(1.0 / 1.2, 5.0 / 1.2),
            Point2::new(3.0 / 1.3, 5.0 / 1.3),
            Point2::new(5.0 / 1.4, 5.0 / 1.4),
        ];
        let h = homography_dlt(&from, &to).unwrap();
        assert!(close(&h, &h_true, 1e-9), "{h}");
        let hm = homography_minimal(&[from[0], from[1], from[2], from[3]], &[to[0], to[1], to[2], to[3]]).unwrap();
        assert!(close(&hm, &h_true, 1e-9), "{hm}");
    }

    #[test]
    fn pure_translation_in_pixels() {
        // Shift by (+12.5, -7): H = [[1,0,12.5],[0,1,-7],[0,0,1]].
        let from: Vec<_> = [(10.0, 10.0), (600.0, 20.0), (620.0, 470.0), (15.0, 460.0), (320.0, 240.0)]
            .iter()
            .map(|&(x, y)| Point2::new(x, y))
            .collect();
        let to: Vec<_> = from.iter().map(|p| Point2::new(p.x + 12.5, p.y - 7.0)).collect();
        let h = homography_dlt(&from, &to).unwrap();
        assert!(close(&h, &Matrix3::new(1.0, 0.0, 12.5, 0.0, 1.0, -7.0, 0.0, 0.0, 1.0), 1e-9));
    }

    #[test]
    fn rejects_too_few_and_collinear_points() {
        let p = [Point2::new(0.0, 0.0), Point2::new(1.0, 1.0), Point2::new(2.0, 2.0)];
        assert!(matches!(homography_dlt(&p, &p), Err(VoError::TooFewPoints { .. })));
        let c = [Point2::new(0.0, 0.0), Point2::new(1.0, 1.0), Point2::new(2.0, 2.0), Point2::new(3.0, 3.0)];
        assert!(homography_minimal(&c, &c).is_err());
    }
}
