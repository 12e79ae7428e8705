//! RANSAC homography (Algorithm 2) scored with the symmetric transfer error
//! (Eq. 3.6).
//!
//! Algorithm 2 as printed keeps a score that adds the error of each inlier
//! and the threshold ε for each outlier (an M-estimator: "MSAC") and keeps
//! the model with the lowest score; its "if colinear" test means "reject
//! collinear samples". Both are implemented as meant. Beyond the printed
//! algorithm: the iteration count N adapts to the best inlier ratio w found
//! so far (`N = log(1−p)/log(1−w⁴)`), the sampler is a seeded ChaCha RNG so a
//! run is reproducible, and the winning model is refitted on all its inliers
//! with the normalised DLT (Eq. 3.7-3.13), twice (refit, re-classify, refit).

use nalgebra::{Matrix3, Point2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::VoError;
use crate::dlt::{homography_dlt, homography_minimal, transfer};

/// RANSAC parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RansacParams {
    /// Inlier threshold ε in pixels on `sqrt(d_transfer²)` of Eq. 3.6.
    pub threshold_px: f64,
    /// Confidence p that at least one sample is outlier-free.
    pub confidence: f64,
    /// Hard cap on the iteration count N.
    pub max_iterations: usize,
    /// Seed of the sampler.
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self { threshold_px: 3.0, confidence: 0.999, max_iterations: 2000, seed: 0x5eed }
    }
}

/// The result of [`ransac_homography`].
#[derive(Debug, Clone)]
pub struct RansacResult {
    /// `q_to ~ H q_from`, scaled to `h₃₃ = 1`.
    pub h: Matrix3<f64>,
    /// One flag per correspondence.
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub inlier_count: usize,
    /// RMS of the one-way transfer distances over the inliers (pixels):
    /// `sqrt(Σ d_transfer² / (2·n_inliers))`.
    pub rms_error_px: f64,
    /// Iterations run.
    pub iterations: usize,
}

/// Symmetric transfer error `d(q_to, H q_from)² + d(q_from, H⁻¹ q_to)²`
/// (Eq. 3.6). `f64::INFINITY` when a point maps to infinity.
#[inline]
pub fn symmetric_transfer_error(
    h: &Matrix3<f64>,
    h_inv: &Matrix3<f64>,
    from: &Point2<f64>,
    to: &Point2<f64>,
) -> f64 {
    match (transfer(h, from), transfer(h_inv, to)) {
        (Some(f), Some(b)) => (f - to).norm_squared() + (b - from).norm_squared(),
        _ => f64::INFINITY,
    }
}

/// Twice the signed area of the triangle (a, b, c).
#[inline]
fn area2(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

/// True when any three of the four points are (nearly) collinear.
pub fn sample_is_degenerate(p: &[Point2<f64>; 4]) -> bool {
    const MIN_AREA2: f64 = 1.0; // px²: triangles thinner than this carry no geometry
    let idx = [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)];
    idx.iter().any(|&(a, b, c)| area2(&p[a], &p[b], &p[c]).abs() < MIN_AREA2)
}

/// Scores a model (MSAC score of Algorithm 2) and fills the inlier flags.
fn score(h: &Matrix3<f64>, from: &[Point2<f64>], to: &[Point2<f64>], eps2: f64, inl: &mut [bool]) -> Option<(f64, usize)> {
    let h_inv = h.try_inverse()?;
    let mut s = 0.0;
    let mut n = 0;
    for k in 0..from.len() {
        let e = symmetric_transfer_error(h, &h_inv, &from[k], &to[k]);
        if e < eps2 {
            s += e;
            n += 1;
            inl[k] = true;
        } else {
            s += eps2;
            inl[k] = false;
        }
    }
    Some((s, n))
}

/// Required iteration count for inlier ratio `w`, sample size 4.
pub fn adaptive_iterations(w: f64, confidence: f64, cap: usize) -> usize {
    if w <= 0.0 {
        return cap;
    }
    let denom = (1.0 - w.powi(4)).ln();
    if denom >= 0.0 || !denom.is_finite() {
        return 1;
    }
    let n = ((1.0 - confidence).ln() / denom).ceil();
    if n.is_finite() { (n as usize).clamp(1, cap) } else { cap }
}

/// RANSAC homography `q_to ~ H q_from` (Algorithm 2 + final refit).
pub fn ransac_homography(
    from: &[Point2<f64>],
    to: &[Point2<f64>],
    params: &RansacParams,
) -> Result<RansacResult, VoError> {
    ransac_homography_for(from, to, params, 0)
}

/// [`ransac_homography`] for a caller that rejects any model with fewer than `useful_inliers`
/// inliers (the estimate checks: at least `min_inliers`, at least `min_inlier_ratio` of the
/// matches). If such a model exists, its inlier ratio is at least w = useful/n, and
/// N(w) = log(1−p)/log(1−w⁴) draws find an all-inlier sample of it with confidence p; so the
/// iteration count never exceeds N(w), whatever the best model so far. Without this a frame
/// the checks reject anyway (few, mostly wrong tracks: take-off, landing, a blur) ran the
/// full `max_iterations` (2000) and cost 3-4 × a good frame.
pub fn ransac_homography_for(
    from: &[Point2<f64>],
    to: &[Point2<f64>],
    params: &RansacParams,
    useful_inliers: usize,
) -> Result<RansacResult, VoError> {
    let n = from.len();
    if to.len() != n {
        return Err(VoError::InvalidInput("correspondence lists differ in length".into()));
    }
    if n < 4 {
        return Err(VoError::TooFewPoints { needed: 4, got: n });
    }
    let eps2 = params.threshold_px * params.threshold_px;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut best: Option<(f64, usize, Matrix3<f64>)> = None;
    let mut inl = vec![false; n];
    let w_useful = useful_inliers.min(n) as f64 / n.max(1) as f64;
    let cap = adaptive_iterations(w_useful, params.confidence, params.max_iterations);
    let mut needed = cap;
    let mut it = 0;
    let mut degenerate_draws = 0usize;
    while it < needed && degenerate_draws < 10 * params.max_iterations {
        // Draw 4 distinct indices.
        let mut s = [0usize; 4];
        let mut k = 0;
        while k < 4 {
            let c = rng.random_range(0..n);
            if !s[..k].contains(&c) {
                s[k] = c;
                k += 1;
            }
        }
        let fs = [from[s[0]], from[s[1]], from[s[2]], from[s[3]]];
        let ts = [to[s[0]], to[s[1]], to[s[2]], to[s[3]]];
        if sample_is_degenerate(&fs) || sample_is_degenerate(&ts) {
            degenerate_draws += 1;
            continue;
        }
        it += 1;
        let Ok(h) = homography_minimal(&fs, &ts) else { continue };
        let Some((sc, cnt)) = score(&h, from, to, eps2, &mut inl) else { continue };
        if best.as_ref().is_none_or(|b| sc < b.0) {
            best = Some((sc, cnt, h));
            needed = adaptive_iterations(cnt as f64 / n as f64, params.confidence, params.max_iterations).min(cap);
        }
    }
    let (_, cnt, mut h) = best.ok_or(VoError::Degenerate("no non-degenerate sample"))?;
    if cnt < 4 {
        return Err(VoError::TooFewPoints { needed: 4, got: cnt });
    }
    score(&h, from, to, eps2, &mut inl);
    // Refit on the inliers (normalised DLT), re-classify, refit once more.
    for _ in 0..2 {
        let (f, t): (Vec<_>, Vec<_>) = (0..n).filter(|&k| inl[k]).map(|k| (from[k], to[k])).unzip();
        if f.len() < 4 {
            break;
        }
        let Ok(hr) = homography_dlt(&f, &t) else { break };
        let mut inl2 = vec![false; n];
        match score(&hr, from, to, eps2, &mut inl2) {
            Some((_, c2)) if c2 >= f.len().saturating_sub(f.len() / 10) => {
                h = hr;
                inl = inl2;
            }
            _ => break,
        }
    }
    let h_inv = h.try_inverse().ok_or(VoError::Degenerate("singular homography"))?;
    let mut sum = 0.0;
    let mut count = 0;
    for k in 0..n {
        if inl[k] {
            sum += symmetric_transfer_error(&h, &h_inv, &from[k], &to[k]);
            count += 1;
        }
    }
    if count < 4 {
        return Err(VoError::TooFewPoints { needed: 4, got: count });
    }
    Ok(RansacResult { h, inliers: inl, inlier_count: count, rms_error_px: (sum / (2.0 * count as f64)).sqrt(), iterations: it })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn symmetric_error_of_a_translation_by_hand() {
        // H shifts by (3, 4); a pair off by (1, 0) from the model has
        // forward error 1² and backward error 1²: d² = 2.
        let h = Matrix3::new(1.0, 0.0, 3.0, 0.0, 1.0, 4.0, 0.0, 0.0, 1.0);
        let hi = h.try_inverse().unwrap();
        let e = symmetric_transfer_error(&h, &hi, &Point2::new(10.0, 10.0), &Point2::new(14.0, 14.0));
        assert!((e - 2.0).abs() < 1e-12);
    }

    #[test]
    fn adaptive_count_matches_formula() {
        // w = 0.5, p = 0.99: log(0.01)/log(1-1/16) = 71.35 -> 72.
        assert_eq!(adaptive_iterations(0.5, 0.99, 10_000), 72);
        assert_eq!(adaptive_iterations(1.0, 0.99, 10_000), 1);
    }

    /// Correspondences: `inliers` of 200 on `h`, the rest random.
    fn mixed(h: &Matrix3<f64>, inliers: usize, seed: u64) -> (Vec<Point2<f64>>, Vec<Point2<f64>>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..200)
            .map(|k| {
                let p = Point2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0));
                let q = if k < inliers { transfer(h, &p).unwrap() } else { Point2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0)) };
                (p, q)
            })
            .unzip()
    }

    #[test]
    fn a_bound_on_useful_models_caps_the_iterations_and_still_finds_one() {
        let h = Matrix3::new(1.02, 0.05, 12.0, -0.04, 0.98, -7.0, 2e-5, 1e-5, 1.0);
        let p = RansacParams::default();
        // 25 % inliers: no model reaches the 50 % the checks ask for. Unbounded, the best
        // model's w = 0.25 asks for N(0.25) = 1765 draws; bounded, N(0.5) = 108 at p = 0.999.
        let (f, t) = mixed(&h, 50, 3);
        assert_eq!(ransac_homography(&f, &t, &p).unwrap().iterations, adaptive_iterations(0.25, 0.999, 2000));
        assert_eq!(adaptive_iterations(0.25, 0.999, 2000), 1765);
        let r = ransac_homography_for(&f, &t, &p, 100).unwrap();
        assert_eq!(r.iterations, adaptive_iterations(0.5, 0.999, 2000));
        assert_eq!(r.iterations, 108);
        // 60 % inliers: the useful model is still found, with all its inliers.
        let (f, t) = mixed(&h, 120, 4);
        let r = ransac_homography_for(&f, &t, &p, 100).unwrap();
        assert!((120..=123).contains(&r.inlier_count), "{}", r.inlier_count);
        assert!(r.iterations <= 108);
    }

    #[test]
    fn recovers_homography_with_40_percent_outliers_and_is_deterministic() {
        let h_true = Matrix3::new(0.95, -0.2, 30.0, 0.18, 1.02, -12.0, 1e-4, -5e-5, 1.0);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.5).unwrap();
        let mut from = Vec::new();
        let mut to = Vec::new();
        for k in 0..200 {
            let p = Point2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0));
            let q = if k % 5 < 2 {
                Point2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0))
            } else {
                let t = transfer(&h_true, &p).unwrap();
                Point2::new(t.x + noise.sample(&mut rng), t.y + noise.sample(&mut rng))
            };
            from.push(p);
            to.push(q);
        }
        let r = ransac_homography(&from, &to, &RansacParams::default()).unwrap();
        // 120 true inliers; a random outlier lands within 3 px by chance rarely.
        assert!((118..=125).contains(&r.inlier_count), "{}", r.inlier_count);
        for k in 0..200 {
            if k % 5 >= 2 {
                assert!(r.inliers[k]);
            }
        }
        // Noise σ = 0.5 px per axis: the one-way RMS is ≈ σ·√2 ≈ 0.7 px.
        assert!(r.rms_error_px < 1.0 && r.rms_error_px > 0.4, "{}", r.rms_error_px);
        let c = transfer(&r.h, &Point2::new(320.0, 240.0)).unwrap();
        let ct = transfer(&h_true, &Point2::new(320.0, 240.0)).unwrap();
        assert!((c - ct).norm() < 0.3);
        let r2 = ransac_homography(&from, &to, &RansacParams::default()).unwrap();
        assert_eq!(r.h, r2.h);
        assert_eq!(r.inliers, r2.inliers);
    }
}
