//! FREAK, the Fast Retina Keypoint descriptor (Alahi, Ortiz, Vandergheynst,
//! CVPR 2012), written from the paper (Sec. 3.3 of the seed pairs it with
//! SIFT keypoints; Debian's OpenCV has no xfeatures2d, so it is ours).
//!
//! * Retina sampling pattern (paper Sec. 4.1, Fig. 4): 43 receptive fields,
//!   7 concentric rings of 6 points plus the centre (the brief's "8 rings"
//!   counts the centre as one), consecutive rings staggered by 30°, with
//!   radii growing exponentially-like from the fovea outwards and each field
//!   smoothed with a kernel whose size is half its ring radius, so the outer
//!   fields overlap (the paper's key design point). Layout in the units of
//!   the published reference implementation: outer radius 2/3, inner
//!   radius 2/24, the rings spaced 6, 5, 4, 3, 2 steps of
//!   (2/3 − 2/24)/21 from the outside in, σ = radius/2, scaled by 22 px at
//!   keypoint size 7 px and linearly with the keypoint size above it.
//! * Smoothing: each field's Gaussian is approximated by the mean over a
//!   box of side 2σ read from an integral image (as the reference
//!   implementation does): O(1) per field whatever its size, which is what
//!   makes FREAK cheap; fields with σ < 0.5 px are bilinear samples.
//! * Orientation (Sec. 4.4): `O = 1/M Σ (I(P_r1) − I(P_r2)) (P_r1 − P_r2)/‖P_r1 − P_r2‖`
//!   over the M = 45 pairs of fields symmetric about the centre (opposite
//!   and every-other points of the 4 outer rings, opposite points of the
//!   3 inner rings), read on the un-rotated pattern.
//! * Descriptor: the pattern rotated by the orientation, one bit per
//!   selected pair, `1` when `I(P_r1) > I(P_r2)` (Eq. 2 of the paper).
//! * Pair selection (Sec. 4.2): the 512 pairs are chosen from all 903 by the
//!   paper's greedy procedure ([`select_pairs`]): columns sorted by variance,
//!   then kept when their correlation with every kept column is below a
//!   threshold raised until 512 are found. The committed table
//!   (`freak_pairs.rs`) was trained by that procedure on SIFT keypoints of
//!   the crate's test images (the ignored test `train_freak_pairs`
//!   regenerates it). Because it is variance-ordered, the first 128 bits
//!   are the coarse, most informative part: the matcher's coarse-to-fine
//!   cascade (Sec. 4.3) reads them first (see `matching`).

use serde::{Deserialize, Serialize};

use crate::GrayImage;

/// Number of receptive fields.
pub const NB_POINTS: usize = 43;
/// Number of all field pairs, 43·42/2.
pub const NB_ALL_PAIRS: usize = NB_POINTS * (NB_POINTS - 1) / 2;
/// Bits in a descriptor.
pub const NB_PAIRS: usize = 512;
/// Number of orientation pairs.
pub const NB_ORIENTATION_PAIRS: usize = 45;
/// Bytes per descriptor row.
pub const DESCRIPTOR_BYTES: usize = NB_PAIRS / 8;
/// Keypoint size (px) at which the pattern has its base scale.
pub const SMALLEST_KEYPOINT_SIZE: f32 = 7.0;
/// Largest pattern scale (the reference's 4 octaves).
pub const MAX_SCALE: f32 = 16.0;

/// A FREAK descriptor: 512 bits, Hamming-comparable.
pub type Descriptor = [u8; DESCRIPTOR_BYTES];

/// A keypoint in pixels (`size` is the diameter, as OpenCV's KeyPoint).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Keypoint {
    pub x: f32,
    pub y: f32,
    pub size: f32,
    /// Orientation in radians (image coordinates, FREAK's own once described).
    pub angle: f32,
    pub response: f32,
}

/// Integral image with a zero first row/column, `(w+1)×(h+1)`.
pub struct IntegralImage {
    pub width: usize,
    pub height: usize,
    sum: Vec<u32>,
}

impl IntegralImage {
    pub fn new(img: &GrayImage<'_>) -> Self {
        let (w, h) = (img.width, img.height);
        let mut sum = vec![0u32; (w + 1) * (h + 1)];
        for y in 0..h {
            let row = &img.data[y * img.stride..y * img.stride + w];
            let mut acc = 0u32;
            for x in 0..w {
                acc += row[x] as u32;
                sum[(y + 1) * (w + 1) + x + 1] = sum[y * (w + 1) + x + 1] + acc;
            }
        }
        Self { width: w, height: h, sum }
    }

    /// Sum over `[x0, x1) × [y0, y1)` (caller keeps it inside the image).
    #[inline]
    fn box_sum(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> u32 {
        let w = self.width + 1;
        self.sum[y1 * w + x1] + self.sum[y0 * w + x0] - self.sum[y0 * w + x1] - self.sum[y1 * w + x0]
    }
}

#[derive(Debug, Clone, Copy)]
struct Field {
    x: f32,
    y: f32,
    sigma: f32,
}

/// The FREAK extractor.
#[derive(Debug, Clone)]
pub struct Freak {
    pattern: [Field; NB_POINTS],
    pattern_scale: f32,
    base_size: f32,
    pairs: Vec<(u8, u8)>,
    orientation_pairs: [(u8, u8); NB_ORIENTATION_PAIRS],
}

impl Default for Freak {
    fn default() -> Self {
        Self::new()
    }
}

/// Index of the pair (i, j), i > j, in the list of all 903 pairs.
pub fn all_pair_index(i: usize, j: usize) -> usize {
    i * (i - 1) / 2 + j
}

/// The pair (i, j), i > j, of an index into all 903 pairs.
pub fn all_pair(index: usize) -> (u8, u8) {
    let mut i = 1;
    while all_pair_index(i + 1, 0) <= index {
        i += 1;
    }
    (i as u8, (index - all_pair_index(i, 0)) as u8)
}

impl Freak {
    /// FREAK with the committed trained pair table.
    pub fn new() -> Self {
        Self::with_pairs(crate::freak_pairs::SELECTED_PAIRS.iter().map(|&k| all_pair(k as usize)).collect())
    }

    /// FREAK with a custom list of 512 pairs.
    pub fn with_pairs(pairs: Vec<(u8, u8)>) -> Self {
        assert_eq!(pairs.len(), NB_PAIRS, "FREAK needs {NB_PAIRS} pairs");
        let big_r = 2.0 / 3.0f64;
        let small_r = 2.0 / 24.0f64;
        let unit = (big_r - small_r) / 21.0;
        let radius = [big_r, big_r - 6.0 * unit, big_r - 11.0 * unit, big_r - 15.0 * unit, big_r - 18.0 * unit, big_r - 20.0 * unit, small_r, 0.0];
        let sigma = [radius[0] / 2.0, radius[1] / 2.0, radius[2] / 2.0, radius[3] / 2.0, radius[4] / 2.0, radius[5] / 2.0, radius[6] / 2.0, radius[6] / 2.0];
        let mut pattern = [Field { x: 0.0, y: 0.0, sigma: 0.0 }; NB_POINTS];
        let mut k = 0;
        for ring in 0..8 {
            let n = if ring < 7 { 6 } else { 1 };
            // Staggered rings: odd rings turned by half a step.
            let beta = std::f64::consts::PI / n as f64 * (ring % 2) as f64;
            for p in 0..n {
                let a = p as f64 * 2.0 * std::f64::consts::PI / n as f64 + beta;
                pattern[k] = Field { x: (radius[ring] * a.cos()) as f32, y: (radius[ring] * a.sin()) as f32, sigma: sigma[ring] as f32 };
                k += 1;
            }
        }
        // 45 orientation pairs, symmetric about the centre.
        let mut op = [(0u8, 0u8); NB_ORIENTATION_PAIRS];
        let mut m = 0;
        for ring in 0..4u8 {
            let b = ring * 6;
            for (i, j) in [(0, 3), (1, 4), (2, 5), (0, 2), (1, 3), (2, 4), (3, 5), (4, 0), (5, 1)] {
                op[m] = (b + i, b + j);
                m += 1;
            }
        }
        for ring in 4..7u8 {
            let b = ring * 6;
            for (i, j) in [(0, 3), (1, 4), (2, 5)] {
                op[m] = (b + i, b + j);
                m += 1;
            }
        }
        Self { pattern, pattern_scale: 22.0, base_size: SMALLEST_KEYPOINT_SIZE, pairs, orientation_pairs: op }
    }

    /// The keypoint diameter at which the pattern has its base size
    /// (default 7 px, the reference implementation's). Keypoints smaller
    /// than it all get the base pattern, which makes the descriptor
    /// scale-invariant only above it; SIFT's keypoints are mostly 2-7 px,
    /// so a base of 2.5 px makes FREAK follow SIFT's scale (scale 50 %:
    /// 0.2 % → 16 % matched on gravel) at the cost of larger border margins
    /// and ~3 points less at 30° rotation (see the crate docs).
    pub fn with_base_size(mut self, size_px: f32) -> Self {
        if size_px.is_finite() && size_px > 0.5 {
            self.base_size = size_px;
        }
        self
    }

    /// Pattern scale factor for a keypoint diameter.
    fn scale_of(&self, size: f32) -> f32 {
        (size / self.base_size).clamp(1.0, MAX_SCALE) * self.pattern_scale
    }

    /// Border (px) the pattern needs around a keypoint of this size.
    pub fn margin(&self, size: f32) -> f32 {
        // outer radius 2/3 + its σ 1/3 = 1 pattern unit, +1 px for rounding.
        self.scale_of(size) + 1.0
    }

    /// Smoothed intensity of one field at image position (x, y), radius σ.
    #[inline]
    fn field_intensity(ii: &IntegralImage, img: &GrayImage<'_>, x: f32, y: f32, sigma: f32) -> f32 {
        if sigma < 0.5 {
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            let (xi, yi) = (x0 as usize, y0 as usize);
            let p = |xx: usize, yy: usize| img.data[yy * img.stride + xx] as f32;
            return (1.0 - fx) * (1.0 - fy) * p(xi, yi) + fx * (1.0 - fy) * p(xi + 1, yi) + (1.0 - fx) * fy * p(xi, yi + 1) + fx * fy * p(xi + 1, yi + 1);
        }
        let x0 = (x - sigma + 0.5).floor().max(0.0) as usize;
        let y0 = (y - sigma + 0.5).floor().max(0.0) as usize;
        let x1 = ((x + sigma + 0.5).floor() as usize).clamp(x0 + 1, ii.width);
        let y1 = ((y + sigma + 0.5).floor() as usize).clamp(y0 + 1, ii.height);
        ii.box_sum(x0, y0, x1, y1) as f32 / ((x1 - x0) * (y1 - y0)) as f32
    }

    fn sample(&self, ii: &IntegralImage, img: &GrayImage<'_>, kp: &Keypoint, angle: f32, out: &mut [f32; NB_POINTS]) {
        let s = self.scale_of(kp.size);
        let (sn, cs) = angle.sin_cos();
        for (k, f) in self.pattern.iter().enumerate() {
            let (px, py) = (f.x * s, f.y * s);
            let x = kp.x + cs * px - sn * py;
            let y = kp.y + sn * px + cs * py;
            out[k] = Self::field_intensity(ii, img, x, y, f.sigma * s);
        }
    }

    /// Orientation of Sec. 4.4 (radians, image coordinates).
    pub fn orientation(&self, ii: &IntegralImage, img: &GrayImage<'_>, kp: &Keypoint) -> f32 {
        let mut v = [0f32; NB_POINTS];
        self.sample(ii, img, kp, 0.0, &mut v);
        let (mut ox, mut oy) = (0f32, 0f32);
        for &(i, j) in &self.orientation_pairs {
            let (pi, pj) = (&self.pattern[i as usize], &self.pattern[j as usize]);
            let (dx, dy) = (pi.x - pj.x, pi.y - pj.y);
            let n = (dx * dx + dy * dy).sqrt();
            let d = v[i as usize] - v[j as usize];
            ox += d * dx / n;
            oy += d * dy / n;
        }
        oy.atan2(ox)
    }

    fn fits(&self, img: &GrayImage<'_>, kp: &Keypoint) -> bool {
        let m = self.margin(kp.size);
        kp.x.is_finite() && kp.y.is_finite() && kp.x >= m && kp.y >= m && kp.x + m < img.width as f32 && kp.y + m < img.height as f32
    }

    /// Describes the keypoints that fit in the image. Returns the indices of
    /// the described keypoints, their descriptors, and writes FREAK's
    /// orientation into `keypoints[i].angle`.
    pub fn compute(&self, img: &GrayImage<'_>, keypoints: &mut [Keypoint]) -> (Vec<usize>, Vec<Descriptor>) {
        let ii = IntegralImage::new(img);
        self.compute_with_integral(&ii, img, keypoints)
    }

    /// As [`Freak::compute`] with a precomputed integral image.
    pub fn compute_with_integral(&self, ii: &IntegralImage, img: &GrayImage<'_>, keypoints: &mut [Keypoint]) -> (Vec<usize>, Vec<Descriptor>) {
        let mut idx = Vec::with_capacity(keypoints.len());
        let mut desc = Vec::with_capacity(keypoints.len());
        let mut v = [0f32; NB_POINTS];
        for (k, kp) in keypoints.iter_mut().enumerate() {
            if !self.fits(img, kp) {
                continue;
            }
            let angle = self.orientation(ii, img, kp);
            kp.angle = angle;
            self.sample(ii, img, kp, angle, &mut v);
            let mut d = [0u8; DESCRIPTOR_BYTES];
            for (b, &(i, j)) in self.pairs.iter().enumerate() {
                if v[i as usize] > v[j as usize] {
                    d[b >> 3] |= 1 << (b & 7);
                }
            }
            idx.push(k);
            desc.push(d);
        }
        (idx, desc)
    }

    /// All 903 pair bits of each fitting keypoint (for [`select_pairs`]).
    pub fn compute_all_pairs(&self, img: &GrayImage<'_>, keypoints: &[Keypoint]) -> Vec<Vec<bool>> {
        let ii = IntegralImage::new(img);
        let mut out = Vec::new();
        let mut v = [0f32; NB_POINTS];
        for kp in keypoints {
            if !self.fits(img, kp) {
                continue;
            }
            let angle = self.orientation(&ii, img, kp);
            self.sample(&ii, img, kp, angle, &mut v);
            let mut bits = vec![false; NB_ALL_PAIRS];
            for i in 1..NB_POINTS {
                for j in 0..i {
                    bits[all_pair_index(i, j)] = v[i] > v[j];
                }
            }
            out.push(bits);
        }
        out
    }
}

/// The paper's pair selection (Sec. 4.2) over a training matrix whose rows
/// are keypoints and columns the 903 pair bits. Returns `n` pair indices,
/// in selection (= decreasing variance) order.
pub fn select_pairs(rows: &[Vec<bool>], n: usize) -> Vec<u16> {
    let m = rows.len();
    let words = m.div_ceil(64);
    // Column-major bit sets for fast co-occurrence counts.
    let mut cols = vec![vec![0u64; words]; NB_ALL_PAIRS];
    for (r, row) in rows.iter().enumerate() {
        for (c, &b) in row.iter().enumerate().take(NB_ALL_PAIRS) {
            if b {
                cols[c][r / 64] |= 1 << (r % 64);
            }
        }
    }
    let ones: Vec<f64> = cols.iter().map(|c| c.iter().map(|w| w.count_ones() as f64).sum()).collect();
    let mean: Vec<f64> = ones.iter().map(|&o| o / m.max(1) as f64).collect();
    let mut order: Vec<usize> = (0..NB_ALL_PAIRS).filter(|&c| mean[c] > 0.0 && mean[c] < 1.0).collect();
    // Highest variance first: mean closest to 0.5.
    order.sort_by(|&a, &b| (mean[a] - 0.5).abs().total_cmp(&(mean[b] - 0.5).abs()).then(a.cmp(&b)));
    let corr = |a: usize, b: usize| -> f64 {
        let both: u32 = cols[a].iter().zip(&cols[b]).map(|(x, y)| (x & y).count_ones()).sum();
        let (ma, mb) = (mean[a], mean[b]);
        let cov = both as f64 / m as f64 - ma * mb;
        cov / (ma * (1.0 - ma) * mb * (1.0 - mb)).sqrt()
    };
    let mut thr = 0.2;
    loop {
        let mut sel: Vec<usize> = Vec::with_capacity(n);
        for &c in &order {
            if sel.len() == n {
                break;
            }
            if sel.iter().all(|&s| corr(c, s).abs() < thr) {
                sel.push(c);
            }
        }
        if sel.len() >= n || thr >= 1.0 {
            // Top up (only when the training set is degenerate).
            for &c in &order {
                if sel.len() == n {
                    break;
                }
                if !sel.contains(&c) {
                    sel.push(c);
                }
            }
            return sel.into_iter().map(|c| c as u16).collect();
        }
        thr += 0.05;
    }
}

/// Hamming distance of two descriptors.
#[inline]
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    let mut d = 0;
    for k in 0..DESCRIPTOR_BYTES / 8 {
        let x = u64::from_le_bytes(a[8 * k..8 * k + 8].try_into().unwrap());
        let y = u64::from_le_bytes(b[8 * k..8 * k + 8].try_into().unwrap());
        d += (x ^ y).count_ones();
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pattern_layout() {
        let f = Freak::new();
        // Outer ring radius 2/3, centre at 0, ring 1 staggered by 30°.
        let r0 = (f.pattern[0].x.powi(2) + f.pattern[0].y.powi(2)).sqrt();
        assert!((r0 - 2.0 / 3.0).abs() < 1e-6);
        assert!((f.pattern[6].y.atan2(f.pattern[6].x) - std::f32::consts::PI / 6.0).abs() < 1e-6);
        assert_eq!((f.pattern[42].x, f.pattern[42].y), (0.0, 0.0));
        // Every orientation pair is symmetric about the centre or the
        // every-other pair of a ring (equal radii).
        for &(i, j) in &f.orientation_pairs {
            let ri = (f.pattern[i as usize].x.powi(2) + f.pattern[i as usize].y.powi(2)).sqrt();
            let rj = (f.pattern[j as usize].x.powi(2) + f.pattern[j as usize].y.powi(2)).sqrt();
            assert!((ri - rj).abs() < 1e-6);
        }
        let mut seen = std::collections::HashSet::new();
        for &(i, j) in &f.pairs {
            assert!(i > j && (i as usize) < NB_POINTS);
            assert!(seen.insert((i, j)), "duplicate pair");
        }
    }

    #[test]
    fn pair_index_round_trip() {
        for k in 0..NB_ALL_PAIRS {
            let (i, j) = all_pair(k);
            assert_eq!(all_pair_index(i as usize, j as usize), k);
        }
        assert_eq!(all_pair(NB_ALL_PAIRS - 1), (42, 41));
    }

    #[test]
    fn orientation_points_up_a_vertical_ramp() {
        // Intensity grows with y: the orientation vector is +y (π/2).
        let (w, h) = (120usize, 120usize);
        let data: Vec<u8> = (0..w * h).map(|i| ((i / w) * 2) as u8).collect();
        let img = GrayImage { data: &data, width: w, height: h, stride: w };
        let f = Freak::new();
        let ii = IntegralImage::new(&img);
        let a = f.orientation(&ii, &img, &Keypoint { x: 60.0, y: 60.0, size: 7.0, ..Default::default() });
        assert!((a - std::f32::consts::FRAC_PI_2).abs() < 0.02, "{a}");
    }

    #[test]
    fn selection_prefers_variance_and_drops_a_duplicated_column() {
        // Random balanced columns, except: column 0 is always 1 (zero
        // variance, never useful), column 2 duplicates column 1 (correlation
        // 1), column 3 is 1 in 10 % of rows (low variance, sorted last).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let rows: Vec<Vec<bool>> = (0..2000)
            .map(|_| {
                let mut r: Vec<bool> = (0..NB_ALL_PAIRS).map(|_| rng.random_bool(0.5)).collect();
                r[0] = true;
                r[2] = r[1];
                r[3] = rng.random_bool(0.1);
                r
            })
            .collect();
        let sel = select_pairs(&rows, 512);
        assert_eq!(sel.len(), 512);
        assert!(!sel.contains(&0));
        assert!(!(sel.contains(&1) && sel.contains(&2)));
        assert!(!sel.contains(&3), "a 10 % column must lose against 900 balanced ones");
    }

    #[test]
    fn hamming_counts_bits() {
        let a = [0u8; DESCRIPTOR_BYTES];
        let mut b = [0u8; DESCRIPTOR_BYTES];
        b[0] = 0b1011;
        b[63] = 0x80;
        assert_eq!(hamming(&a, &b), 4);
    }
}
