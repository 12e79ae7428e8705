//! Pyramidal Lucas-Kanade point tracking (Bouguet's formulation) for the
//! fast configuration: keyframe keypoints are followed from frame to frame
//! instead of detecting SIFT and describing FREAK on every frame.
//!
//! Written here because the workspace's OpenCV bindings do not enable the
//! `video` module that holds `calcOpticalFlowPyrLK`. Pyramid levels are 2×2
//! box reductions; gradients are central differences of the previous frame
//! (the template), so each iteration only resamples the new frame.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::GrayImage;

/// Tracker parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrackerParams {
    /// Pyramid levels (1 = no pyramid).
    pub levels: usize,
    /// Half window: the window is `(2·half_window + 1)²`.
    pub half_window: usize,
    pub max_iterations: usize,
    /// Convergence: update smaller than this (px).
    pub epsilon: f32,
    /// Minimum eigenvalue of the structure tensor per window pixel
    /// (grey levels²): flat windows cannot be tracked.
    pub min_eigen: f32,
    /// Largest mean absolute residual (grey levels) of a kept track.
    pub max_residual: f32,
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self { levels: 3, half_window: 5, max_iterations: 10, epsilon: 0.03, min_eigen: 1.0, max_residual: 24.0 }
    }
}

struct Level {
    w: usize,
    h: usize,
    img: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
}

/// An image pyramid with gradients.
pub struct Pyramid {
    levels: Vec<Level>,
}

fn gradients(img: &[f32], w: usize, h: usize) -> (Vec<f32>, Vec<f32>) {
    let mut gx = vec![0f32; w * h];
    let mut gy = vec![0f32; w * h];
    for y in 1..h.saturating_sub(1) {
        let r = y * w;
        for x in 1..w - 1 {
            gx[r + x] = 0.5 * (img[r + x + 1] - img[r + x - 1]);
            gy[r + x] = 0.5 * (img[r + w + x] - img[r - w + x]);
        }
    }
    (gx, gy)
}

impl Pyramid {
    pub fn new(img: &GrayImage<'_>, levels: usize) -> Self {
        let (w, h) = (img.width, img.height);
        let mut base = Vec::with_capacity(w * h);
        for y in 0..h {
            base.extend(img.data[y * img.stride..y * img.stride + w].iter().map(|&p| p as f32));
        }
        let (gx, gy) = gradients(&base, w, h);
        let mut out = vec![Level { w, h, img: base, gx, gy }];
        for _ in 1..levels.max(1) {
            let p = out.last().unwrap();
            let (nw, nh) = (p.w / 2, p.h / 2);
            if nw < 16 || nh < 16 {
                break;
            }
            let mut im = vec![0f32; nw * nh];
            for y in 0..nh {
                for x in 0..nw {
                    let i = 2 * y * p.w + 2 * x;
                    im[y * nw + x] = 0.25 * (p.img[i] + p.img[i + 1] + p.img[i + p.w] + p.img[i + p.w + 1]);
                }
            }
            let (gx, gy) = gradients(&im, nw, nh);
            out.push(Level { w: nw, h: nh, img: im, gx, gy });
        }
        Self { levels: out }
    }
}

/// Bilinear sample with the coordinates clamped into the image (border
/// replication), so windows may overhang the border at coarse levels.
#[inline]
fn bilinear(img: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, w as f32 - 1.001);
    let y = y.clamp(0.0, h as f32 - 1.001);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let i = y0 as usize * w + x0 as usize;
    let a = img[i] + fx * (img[i + 1] - img[i]);
    let b = img[i + w] + fx * (img[i + w + 1] - img[i + w]);
    a + fy * (b - a)
}

/// Samples the `(2r+1)²` window centred on (cx, cy). All window pixels
/// share one fractional offset, so the bilinear weights are computed once;
/// windows overhanging the border fall back to clamped sampling.
fn sample_window(img: &[f32], w: usize, h: usize, cx: f32, cy: f32, r: usize, out: &mut [f32]) {
    let (x0, y0) = (cx - r as f32, cy - r as f32);
    let n = 2 * r + 1;
    if x0 >= 0.0 && y0 >= 0.0 && x0 + (n as f32) < w as f32 - 1.0 && y0 + (n as f32) < h as f32 - 1.0 {
        let (fx0, fy0) = (x0.floor(), y0.floor());
        let (fx, fy) = (x0 - fx0, y0 - fy0);
        let (w00, w01, w10, w11) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
        let (bx, by) = (fx0 as usize, fy0 as usize);
        for j in 0..n {
            let r0 = &img[(by + j) * w + bx..(by + j) * w + bx + n + 1];
            let r1 = &img[(by + j + 1) * w + bx..(by + j + 1) * w + bx + n + 1];
            let o = &mut out[j * n..(j + 1) * n];
            for i in 0..n {
                o[i] = w00 * r0[i] + w01 * r0[i + 1] + w10 * r1[i] + w11 * r1[i + 1];
            }
        }
    } else {
        for j in 0..n {
            for i in 0..n {
                out[j * n + i] = bilinear(img, w, h, x0 + i as f32, y0 + j as f32);
            }
        }
    }
}

/// Tracks `points` (pixels of `prev`) into `next`; `None` for lost points.
pub fn track_points(prev: &Pyramid, next: &Pyramid, points: &[Point2<f32>], p: &TrackerParams) -> Vec<Option<Point2<f32>>> {
    track_points_from(prev, next, points, None, p)
}

/// As [`track_points`], starting each search at `guesses[i]` (pixels of
/// `next`, e.g. predicted by the last frame-to-frame motion) instead of at
/// the point itself: the pyramid then only has to absorb the prediction's
/// error, not the whole image motion (tens of pixels per frame at 2 m/s
/// and 1.5 m, more than a 3-level 11×11 pyramid reliably covers).
pub fn track_points_from(prev: &Pyramid, next: &Pyramid, points: &[Point2<f32>], guesses: Option<&[Point2<f32>]>, p: &TrackerParams) -> Vec<Option<Point2<f32>>> {
    track_points_warped(prev, next, points, guesses, None, p)
}

/// A 2×2 local warp `[a00, a01, a10, a11]` (row-major): template offsets
/// → offsets in the new frame.
pub type Warp = [f32; 4];

/// Samples the window of `next` centred on (cx, cy) along the warped
/// offsets `A·(i − r, j − r)`.
fn sample_warped(img: &[f32], w: usize, h: usize, cx: f32, cy: f32, r: usize, a: &Warp, out: &mut [f32]) {
    let n = 2 * r + 1;
    for j in 0..n {
        let oy = j as f32 - r as f32;
        for i in 0..n {
            let ox = i as f32 - r as f32;
            out[j * n + i] = bilinear(img, w, h, cx + a[0] * ox + a[1] * oy, cy + a[2] * ox + a[3] * oy);
        }
    }
}

/// As [`track_points_from`], with the window of the new frame sampled
/// through a local warp per point (e.g. the Jacobian of the predicted
/// keyframe → frame homography): a translating window cannot follow the
/// zoom of a climb or the rotation of a yaw between the keyframe and the
/// frame, and its centre then slips; with the predicted warp only the
/// translation is left to estimate. The Gauss-Newton step is solved in
/// template axes (template gradients, as in the plain tracker) and mapped
/// through the warp: `d = A·d_t`.
pub fn track_points_warped(
    prev: &Pyramid,
    next: &Pyramid,
    points: &[Point2<f32>],
    guesses: Option<&[Point2<f32>]>,
    warps: Option<&[Warp]>,
    p: &TrackerParams,
) -> Vec<Option<Point2<f32>>> {
    let nl = prev.levels.len().min(next.levels.len());
    let hw = p.half_window;
    let r = hw as isize;
    let npx = (2 * hw + 1) * (2 * hw + 1);
    let mut cur = vec![0f32; npx];
    let mut tpl = vec![0f32; npx];
    let mut tgx = vec![0f32; npx];
    let mut tgy = vec![0f32; npx];
    points
        .iter()
        .enumerate()
        .map(|(i, pt)| {
            // Initial displacement in the coarsest level's pixels.
            let top = 1.0 / (1u32 << (nl.max(1) - 1)) as f32;
            let mut g = guesses.and_then(|gs| gs.get(i)).map_or((0f32, 0f32), |q| ((q.x - pt.x) * top, (q.y - pt.y) * top));
            let mut residual = 0f32;
            // Identity warps take the fast shared-weight sampler.
            let warp = warps.and_then(|ws| ws.get(i)).filter(|a| (a[0] - 1.0).abs() + a[1].abs() + a[2].abs() + (a[3] - 1.0).abs() > 1e-3);
            for l in (0..nl).rev() {
                let (lp, ln) = (&prev.levels[l], &next.levels[l]);
                let s = 1.0 / (1u32 << l) as f32;
                let (px, py) = ((pt.x + 0.5) * s - 0.5, (pt.y + 0.5) * s - 0.5);
                if px < 0.0 || py < 0.0 || px > lp.w as f32 - 1.0 || py > lp.h as f32 - 1.0 {
                    return None;
                }
                // Template and its structure tensor G.
                sample_window(&lp.img, lp.w, lp.h, px, py, hw, &mut tpl);
                sample_window(&lp.gx, lp.w, lp.h, px, py, hw, &mut tgx);
                sample_window(&lp.gy, lp.w, lp.h, px, py, hw, &mut tgy);
                let (mut gxx, mut gxy, mut gyy) = (0f32, 0f32, 0f32);
                for k in 0..npx {
                    gxx += tgx[k] * tgx[k];
                    gxy += tgx[k] * tgy[k];
                    gyy += tgy[k] * tgy[k];
                }
                let det = gxx * gyy - gxy * gxy;
                let tr = gxx + gyy;
                let min_eig = 0.5 * (tr - (tr * tr - 4.0 * det).max(0.0).sqrt()) / npx as f32;
                if min_eig < p.min_eigen || det.abs() < 1e-6 {
                    return None;
                }
                let mut d = (0f32, 0f32);
                for _ in 0..p.max_iterations {
                    let (qx, qy) = (px + g.0 + d.0, py + g.1 + d.1);
                    if !(qx >= -(r as f32) && qy >= -(r as f32) && qx <= (ln.w + hw) as f32 && qy <= (ln.h + hw) as f32) {
                        return None;
                    }
                    match warp {
                        Some(a) => sample_warped(&ln.img, ln.w, ln.h, qx, qy, hw, a, &mut cur),
                        None => sample_window(&ln.img, ln.w, ln.h, qx, qy, hw, &mut cur),
                    }
                    let (mut bx, mut by) = (0f32, 0f32);
                    let mut res = 0f32;
                    for k in 0..npx {
                        let e = tpl[k] - cur[k];
                        bx += e * tgx[k];
                        by += e * tgy[k];
                        res += e.abs();
                    }
                    residual = res / npx as f32;
                    let (tx, ty) = ((gyy * bx - gxy * by) / det, (gxx * by - gxy * bx) / det);
                    let (ux, uy) = match warp {
                        Some(a) => (a[0] * tx + a[1] * ty, a[2] * tx + a[3] * ty),
                        None => (tx, ty),
                    };
                    d.0 += ux;
                    d.1 += uy;
                    if ux * ux + uy * uy < p.epsilon * p.epsilon {
                        break;
                    }
                }
                g = if l > 0 { (2.0 * (g.0 + d.0), 2.0 * (g.1 + d.1)) } else { (g.0 + d.0, g.1 + d.1) };
            }
            let q = Point2::new(pt.x + g.0, pt.y + g.1);
            let (w0, h0) = (next.levels[0].w as f32, next.levels[0].h as f32);
            let inside = q.x >= 0.0 && q.y >= 0.0 && q.x <= w0 - 1.0 && q.y <= h0 - 1.0;
            (residual <= p.max_residual && inside).then_some(q)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracks_a_subpixel_shift_of_a_smooth_pattern() {
        // I(x, y) = 128 + 60 sin(x/7) cos(y/9); next frame shifted by
        // (+3.4, −2.2): a point at p must be found at p + (3.4, −2.2).
        let (w, h) = (160usize, 120usize);
        let f = |x: f32, y: f32| 128.0 + 60.0 * (x / 7.0).sin() * (y / 9.0).cos();
        let a: Vec<u8> = (0..w * h).map(|i| f((i % w) as f32, (i / w) as f32).round() as u8).collect();
        let b: Vec<u8> = (0..w * h).map(|i| f((i % w) as f32 - 3.4, (i / w) as f32 + 2.2).round() as u8).collect();
        let pa = Pyramid::new(&GrayImage::packed(&a, w, h).unwrap(), 3);
        let pb = Pyramid::new(&GrayImage::packed(&b, w, h).unwrap(), 3);
        let pts = [Point2::new(60.0f32, 50.0), Point2::new(80.3, 30.8)];
        let out = track_points(&pa, &pb, &pts, &TrackerParams::default());
        for (p, q) in pts.iter().zip(out) {
            let q = q.expect("tracked");
            assert!((q.x - p.x - 3.4).abs() < 0.1 && (q.y - p.y + 2.2).abs() < 0.1, "{p} -> {q}");
        }
        // A guess near the answer gives the same answer; one 40 px off
        // (beyond the pyramid's reach from the point itself) still converges
        // when the guess is within reach.
        let far: Vec<u8> = (0..w * h).map(|i| f((i % w) as f32 - 40.4, (i / w) as f32 + 2.2).round() as u8).collect();
        let pfar = Pyramid::new(&GrayImage::packed(&far, w, h).unwrap(), 3);
        let p0 = [Point2::new(40.0f32, 50.0)];
        let guess = [Point2::new(79.0f32, 48.5)];
        let q = track_points_from(&pa, &pfar, &p0, Some(&guess), &TrackerParams::default())[0].expect("tracked from the guess");
        assert!((q.x - 80.4).abs() < 0.1 && (q.y - 47.8).abs() < 0.1, "{q}");
        // Zoomed by 1.25 about (80, 60) and rotated by 10°: a translating
        // window slips, the warped window (the true Jacobian) follows.
        let (c, sn) = (10f32.to_radians().cos(), 10f32.to_radians().sin());
        let z = 1.25f32;
        let zoom: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32 - 80.0, (i / w) as f32 - 60.0);
                // Inverse map: new pixel → template pixel.
                f(80.0 + (c * x + sn * y) / z, 60.0 + (-sn * x + c * y) / z).round() as u8
            })
            .collect();
        let pz = Pyramid::new(&GrayImage::packed(&zoom, w, h).unwrap(), 3);
        let p1 = [Point2::new(70.0f32, 55.0)];
        let (dx, dy) = (p1[0].x - 80.0, p1[0].y - 60.0);
        let truth = Point2::new(80.0 + z * (c * dx - sn * dy), 60.0 + z * (sn * dx + c * dy));
        let a: Warp = [z * c, -z * sn, z * sn, z * c];
        let guess = [Point2::new(truth.x + 0.8, truth.y - 0.6)];
        let warped = track_points_warped(&pa, &pz, &p1, Some(&guess), Some(&[a]), &TrackerParams::default())[0].expect("tracked with the warp");
        assert!((warped - truth).norm() < 0.1, "{warped} vs {truth}");
        // A flat image cannot be tracked.
        let flat = vec![100u8; w * h];
        let pf = Pyramid::new(&GrayImage::packed(&flat, w, h).unwrap(), 3);
        assert!(track_points(&pf, &pf, &pts, &TrackerParams::default())[0].is_none());
    }
}
