//! The one approaching surface: which matches expand together.
//!
//! Not in the seed. The seed builds its hull from every growing match, so
//! background keypoints (whose size grew by noise) and wrong matches inside
//! or around the obstacle pull ratio(C) towards 1 or inflate it at random.
//! A surface approaching the camera (or approached by it) maps its
//! image points about the focus of expansion `e` by one scale factor:
//! `p₂ − e = s (p₁ − e)`, i.e. `p₂ = s·p₁ + t` with `t = (1 − s)·e`; its
//! keypoint sizes grow by the same `s`. A small camera rotation during the
//! interval adds a near-constant shift, absorbed by `t`.
//!
//! Sequential RANSAC finds up to `max_surfaces` such models among the matches
//! (2-match minimal samples, inliers agreeing in position and size), removing
//! each model's inliers before the next; the background normally comes out
//! as a model with `s ≈ 1`. The approaching surface is the model with the
//! largest scale among those with at least `min_points` inliers.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::expansion::{KeypointMatch, Point2};

/// Parameters of the surface fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SurfaceParams {
    /// Position residual allowed at zero image motion (px, full image).
    pub pos_tol_px: f64,
    /// Residual allowed in proportion to the predicted image motion
    /// `|s·p₁ + t − p₁|`: depth relief on the obstacle (a person is not a
    /// plane) spreads `s` a little, which shows most where points move most.
    pub flow_rel_tol: f64,
    /// Allowed |ln(size ratio) − ln s|: SIFT sizes are noisy (≈ ±15 %).
    pub size_log_tol: f64,
    /// Random 2-match samples per model.
    pub iterations: usize,
    /// Fewest inliers for a model to count as a surface.
    pub min_points: usize,
    /// Models extracted one after the other.
    pub max_surfaces: usize,
    /// Minimum distance between the two sampled points (px).
    pub min_sample_separation_px: f64,
    /// RNG seed (runs are reproducible).
    pub seed: u64,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        // Tolerances 2 px + 10 % of the flow (not 3 px + 20 %), 6 points (not
        // 8), 5 surfaces (not 3), so a tree's crown (nearer, expanding
        // faster) comes out apart from its trunk instead of inside the trunk's
        // model (`vnav bench obstacle`: services/bench/results/README.md, obstacle s8).
        Self {
            pos_tol_px: 2.0,
            flow_rel_tol: 0.1,
            size_log_tol: 0.35,
            iterations: 200,
            min_points: 6,
            max_surfaces: 5,
            min_sample_separation_px: 8.0,
            seed: 0x0b57_ac1e,
        }
    }
}

/// One surface: `p₂ = scale·p₁ + translation`, with its inlier indices into
/// the matches given to [`fit_surfaces`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    pub scale: f64,
    pub translation: Point2,
    pub inliers: Vec<usize>,
}

impl Surface {
    /// The focus of expansion `e = t / (1 − s)`; undefined near `s = 1`.
    pub fn focus_of_expansion(&self) -> Option<Point2> {
        let d = 1.0 - self.scale;
        (d.abs() > 0.02).then(|| Point2::new(self.translation.x / d, self.translation.y / d))
    }
}

/// How far a match is from the model, in units of its tolerances: position
/// and size each ≤ 1 for an inlier. `None` for an outlier.
fn misfit(m: &KeypointMatch, s: f64, t: Point2, p: &SurfaceParams) -> Option<f64> {
    let (qx, qy) = (s * m.previous.x + t.x, s * m.previous.y + t.y);
    let flow = (qx - m.previous.x).hypot(qy - m.previous.y);
    let pos = (m.current.x - qx).hypot(m.current.y - qy) / (p.pos_tol_px + p.flow_rel_tol * flow);
    let r = m.size_ratio();
    if r.is_nan() || r <= 0.0 {
        return None;
    }
    let size = (r.ln() - s.ln()).abs() / p.size_log_tol;
    (pos <= 1.0 && size <= 1.0).then_some(pos + size)
}

fn is_inlier(m: &KeypointMatch, s: f64, t: Point2, p: &SurfaceParams) -> bool {
    misfit(m, s, t, p).is_some()
}

/// Least-squares `(s, t)` of `p₂ = s·p₁ + t` over the given matches.
fn least_squares(matches: &[KeypointMatch], idx: &[usize]) -> Option<(f64, Point2)> {
    let n = idx.len() as f64;
    if idx.len() < 2 {
        return None;
    }
    let (mut m1x, mut m1y, mut m2x, mut m2y) = (0.0, 0.0, 0.0, 0.0);
    for &i in idx {
        let m = &matches[i];
        m1x += m.previous.x;
        m1y += m.previous.y;
        m2x += m.current.x;
        m2y += m.current.y;
    }
    let (m1x, m1y, m2x, m2y) = (m1x / n, m1y / n, m2x / n, m2y / n);
    let (mut num, mut den) = (0.0, 0.0);
    for &i in idx {
        let m = &matches[i];
        let (dx, dy) = (m.previous.x - m1x, m.previous.y - m1y);
        num += (m.current.x - m2x) * dx + (m.current.y - m2y) * dy;
        den += dx * dx + dy * dy;
    }
    if den < 1e-9 {
        return None;
    }
    let s = num / den;
    (s > 0.0).then(|| (s, Point2::new(m2x - s * m1x, m2y - s * m1y)))
}

/// Sequential RANSAC for up to `max_surfaces` expansion models, in the
/// order found (largest support first).
pub fn fit_surfaces(matches: &[KeypointMatch], p: &SurfaceParams) -> Vec<Surface> {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let mut remaining: Vec<usize> = (0..matches.len()).collect();
    let mut out = Vec::new();
    let min_points = p.min_points.max(2);
    while out.len() < p.max_surfaces && remaining.len() >= min_points {
        let mut best: Option<(usize, f64, Point2)> = None;
        for _ in 0..p.iterations {
            let a = &matches[remaining[rng.random_range(0..remaining.len())]];
            let b = &matches[remaining[rng.random_range(0..remaining.len())]];
            let (dx, dy) = (a.previous.x - b.previous.x, a.previous.y - b.previous.y);
            let d2 = dx * dx + dy * dy;
            if d2 < p.min_sample_separation_px * p.min_sample_separation_px {
                continue;
            }
            let s = ((a.current.x - b.current.x) * dx + (a.current.y - b.current.y) * dy) / d2;
            if !(0.5..=3.0).contains(&s) {
                continue;
            }
            let t = Point2::new(
                0.5 * (a.current.x + b.current.x - s * (a.previous.x + b.previous.x)),
                0.5 * (a.current.y + b.current.y - s * (a.previous.y + b.previous.y)),
            );
            let count = remaining.iter().filter(|&&i| is_inlier(&matches[i], s, t, p)).count();
            if best.is_none_or(|(c, _, _)| count > c) {
                best = Some((count, s, t));
            }
        }
        let Some((count, mut s, mut t)) = best else { break };
        if count < min_points {
            break;
        }
        // Refine: least squares on the inliers, re-select, twice.
        let mut inliers: Vec<usize> = remaining.iter().copied().filter(|&i| is_inlier(&matches[i], s, t, p)).collect();
        for _ in 0..2 {
            let Some((s2, t2)) = least_squares(matches, &inliers) else { break };
            let next: Vec<usize> = remaining.iter().copied().filter(|&i| is_inlier(&matches[i], s2, t2, p)).collect();
            if next.len() < min_points {
                break;
            }
            (s, t, inliers) = (s2, t2, next);
        }
        remaining.retain(|i| !inliers.contains(i));
        out.push(Surface {
            scale: s,
            translation: t,
            inliers,
        });
    }
    // Sequential extraction hands a match that fits two models (e.g. points
    // near the focus of expansion, where every model barely moves) to the
    // first one found; give each to the model it fits best instead.
    let assigned: Vec<Option<usize>> = (0..matches.len())
        .map(|i| {
            out.iter()
                .enumerate()
                .filter_map(|(k, m)| misfit(&matches[i], m.scale, m.translation, p).map(|f| (k, f)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(k, _)| k)
        })
        .collect();
    for (k, surf) in out.iter_mut().enumerate() {
        surf.inliers = (0..matches.len()).filter(|&i| assigned[i] == Some(k)).collect();
    }
    out.retain(|s| s.inliers.len() >= min_points);
    out
}

/// The approaching surfaces: the models expanding (`scale > 1`) with at
/// least `min_points` inliers, fastest first.
pub fn approaching_surfaces(matches: &[KeypointMatch], p: &SurfaceParams) -> Vec<Surface> {
    let mut v: Vec<Surface> = fit_surfaces(matches, p).into_iter().filter(|s| s.scale > 1.0 && s.inliers.len() >= p.min_points).collect();
    v.sort_by(|a, b| b.scale.total_cmp(&a.scale));
    v
}

/// The approaching surface: the fastest-expanding model (`scale > 1`) with
/// at least `min_points` inliers.
pub fn approaching_surface(matches: &[KeypointMatch], p: &SurfaceParams) -> Option<Surface> {
    approaching_surfaces(matches, p).into_iter().next()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expansion::SizedPoint;

    /// Deterministic pseudo-random grid of points in [x0, x0+w) × [y0, y0+h).
    fn grid(n: usize, x0: f64, y0: f64, w: f64, h: f64, salt: u64) -> Vec<Point2> {
        let mut r = ChaCha8Rng::seed_from_u64(salt);
        (0..n).map(|_| Point2::new(x0 + r.random::<f64>() * w, y0 + r.random::<f64>() * h)).collect()
    }

    fn scaled(pts: &[Point2], s: f64, e: Point2, size: f64) -> Vec<KeypointMatch> {
        pts.iter()
            .map(|q| KeypointMatch {
                previous: SizedPoint::new(q.x, q.y, size),
                current: SizedPoint::new(e.x + s * (q.x - e.x), e.y + s * (q.y - e.y), size * s),
            })
            .collect()
    }

    #[test]
    fn obstacle_separated_from_background_and_outliers() {
        let e = Point2::new(320.0, 180.0);
        // Obstacle: 40 points in a 80×80 box about the centre, s = 1.3.
        let mut m = scaled(&grid(40, 280.0, 140.0, 80.0, 80.0, 1), 1.3, e, 4.0);
        // Background: 60 points all over, s = 1.03, plus a 2 px shift (camera yaw).
        let mut bg = scaled(&grid(60, 150.0, 80.0, 340.0, 200.0, 2), 1.03, e, 4.0);
        for b in &mut bg {
            b.current.x += 2.0;
        }
        m.extend(bg);
        // 15 wrong matches: random pairs, random growing sizes.
        let a = grid(15, 150.0, 80.0, 340.0, 200.0, 3);
        let b = grid(15, 150.0, 80.0, 340.0, 200.0, 4);
        for (i, (p, q)) in a.iter().zip(&b).enumerate() {
            m.push(KeypointMatch {
                previous: SizedPoint::new(p.x, p.y, 3.0),
                current: SizedPoint::new(q.x, q.y, 3.0 + 0.2 * i as f64),
            });
        }
        let s = approaching_surface(&m, &SurfaceParams::default()).expect("surface");
        assert!((s.scale - 1.3).abs() < 1e-6, "{}", s.scale);
        let foe = s.focus_of_expansion().unwrap();
        assert!((foe.x - 320.0).abs() < 1e-3 && (foe.y - 180.0).abs() < 1e-3);
        // Every obstacle point and (almost) nothing else.
        let on = s.inliers.iter().filter(|&&i| i < 40).count();
        assert!(on == 40, "{on} of 40, {} total", s.inliers.len());
        assert!(s.inliers.len() <= 42, "{}", s.inliers.len());
    }

    #[test]
    fn static_scene_is_one_surface_at_scale_one() {
        let pts = grid(80, 100.0, 50.0, 400.0, 250.0, 9);
        let m = scaled(&pts, 1.0, Point2::new(0.0, 0.0), 4.0);
        // One surface holding every point, at scale 1 (to rounding).
        let f = fit_surfaces(&m, &SurfaceParams::default());
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].inliers.len(), 80);
        assert!((f[0].scale - 1.0).abs() < 1e-9 && f[0].focus_of_expansion().is_none());
    }
}
