//! Frame checks that flag a frame as degraded before any feature work
//! (Algorithm 1 only proceeds on usable frames): black, textureless
//! (constant) and blurred images.
//!
//! Statistics are read on every second row and column (a quarter of the
//! pixels: ≈ 0.1 ms at 640×480). Sharpness is the mean squared 4-neighbour
//! Laplacian divided by the intensity variance: dividing by the variance
//! makes it independent of contrast and exposure, so one threshold holds for
//! dark and bright scenes; it falls roughly with the square of the blur
//! width.

use serde::{Deserialize, Serialize};

use crate::GrayImage;

/// Thresholds of the frame checks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FrameCheckParams {
    /// Mean grey level below which a frame is black (lens cap, night).
    pub black_mean: f64,
    /// Intensity standard deviation below which a frame is textureless.
    pub min_std: f64,
    /// Minimum normalised sharpness (see module docs); 0 disables.
    pub min_sharpness: f64,
}

impl Default for FrameCheckParams {
    fn default() -> Self {
        Self { black_mean: 8.0, min_std: 4.0, min_sharpness: 0.02 }
    }
}

/// Statistics of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameStats {
    pub mean: f64,
    pub std: f64,
    pub sharpness: f64,
}

/// Why a frame is unusable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameDefect {
    Black,
    Textureless,
    Blurred,
}

/// Frame statistics on a 2× subsampled grid.
pub fn frame_stats(img: &GrayImage<'_>) -> FrameStats {
    let (w, h, s) = (img.width, img.height, img.stride);
    let (mut sum, mut sum2, mut n) = (0.0f64, 0.0f64, 0.0f64);
    let mut lap2 = 0.0f64;
    let mut nl = 0.0f64;
    for y in (0..h).step_by(2) {
        let row = &img.data[y * s..y * s + w];
        let (mut rs, mut rs2) = (0u64, 0u64);
        for x in (0..w).step_by(2) {
            let v = row[x] as u64;
            rs += v;
            rs2 += v * v;
        }
        sum += rs as f64;
        sum2 += rs2 as f64;
        n += w.div_ceil(2) as f64;
        if y > 0 && y + 1 < h {
            let (up, dn) = (&img.data[(y - 1) * s..(y - 1) * s + w], &img.data[(y + 1) * s..(y + 1) * s + w]);
            let mut acc = 0i64;
            for x in (2..w - 1).step_by(2) {
                let l = row[x - 1] as i64 + row[x + 1] as i64 + up[x] as i64 + dn[x] as i64 - 4 * row[x] as i64;
                acc += l * l;
                nl += 1.0;
            }
            lap2 += acc as f64;
        }
    }
    let mean = sum / n.max(1.0);
    let var = (sum2 / n.max(1.0) - mean * mean).max(0.0);
    let sharpness = if var > 1e-9 && nl > 0.0 { lap2 / nl / var } else { 0.0 };
    FrameStats { mean, std: var.sqrt(), sharpness }
}

/// The first failed check, if any.
pub fn check_frame(stats: &FrameStats, p: &FrameCheckParams) -> Option<FrameDefect> {
    if stats.mean < p.black_mean {
        Some(FrameDefect::Black)
    } else if stats.std < p.min_std {
        Some(FrameDefect::Textureless)
    } else if stats.sharpness < p.min_sharpness {
        Some(FrameDefect::Blurred)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_and_black_frames() {
        let black = vec![2u8; 64 * 48];
        let grey = vec![128u8; 64 * 48];
        let p = FrameCheckParams::default();
        let b = frame_stats(&GrayImage::packed(&black, 64, 48).unwrap());
        assert_eq!(check_frame(&b, &p), Some(FrameDefect::Black));
        let g = frame_stats(&GrayImage::packed(&grey, 64, 48).unwrap());
        assert_eq!(g.std, 0.0);
        assert_eq!(check_frame(&g, &p), Some(FrameDefect::Textureless));
    }

    #[test]
    fn checkerboard_sharpness_by_hand() {
        // 1-px checkerboard 0/200 sampled on the even grid sees only one
        // phase (all 0 or all 200)... so use 2-px stripes in x: columns
        // 0,1 = 0; 2,3 = 200. Even samples alternate 0,200,0,...
        // At an even-x sample the horizontal neighbours are x±1, i.e. the
        // same value on one side and the other value on the other: the
        // Laplacian is ±200, squared 40000; the variance is 100² = 10000;
        // sharpness = 4.
        let w = 64;
        let data: Vec<u8> = (0..w * 48).map(|i| if (i % w) / 2 % 2 == 0 { 0 } else { 200 }).collect();
        let s = frame_stats(&GrayImage::packed(&data, w, 48).unwrap());
        assert!((s.sharpness - 4.0).abs() < 1e-9, "{}", s.sharpness);
        assert!((s.std - 100.0).abs() < 1e-9);
    }
}
