//! Keypoint detection with OpenCV's SIFT (Sec. 3.3) (or Shi-Tomasi corners for
//! the fast configuration's keyframes) and the SIFT-FREAK pair
//! of the seed (`Detect_DescribeKeypoints` of Algorithm 1).
//!
//! SIFT's orientation assignment emits several keypoints at one location
//! (one per dominant gradient direction). FREAK computes its own
//! orientation, so such duplicates would give identical descriptors that
//! the ratio filter (Eq. 3.5) then rejects as ambiguous: they are merged
//! before describing.
//!
//! Speed: OpenCV's SIFT doubles the input image before building its
//! pyramid, so its cost follows the pixel count (≈ 40 ms at 640×480 here).
//! `downscale` detects on a resized copy and scales the keypoints back;
//! FREAK still samples the full-resolution image.

use opencv::core::{Mat, Ptr, Size, Vector};
use opencv::features2d::SIFT;
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::freak::{Descriptor, Freak, Keypoint};
use crate::{GrayImage, VoError};

/// Which detector finds the keypoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DetectorKind {
    /// OpenCV SIFT (the seed's detector).
    Sift,
    /// Shi-Tomasi corners (`goodFeaturesToTrack`): the corners Lucas-Kanade
    /// tracks best, ~10× cheaper than SIFT; no scale, so keypoints get
    /// FREAK's base size. Used by the fast configuration on keyframes.
    ShiTomasi,
}

/// Detector parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DetectorParams {
    pub kind: DetectorKind,
    /// Keep the strongest N keypoints (0 = all), SIFT's `nfeatures`.
    pub max_features: usize,
    /// Detect on the image resized by this factor (≤ 1).
    pub downscale: f64,
    pub contrast_threshold: f64,
    pub edge_threshold: f64,
    pub n_octave_layers: i32,
    pub sigma: f64,
    /// Shi-Tomasi: minimum corner distance (px, full resolution).
    pub min_distance: f64,
    /// Shi-Tomasi: quality level relative to the best corner.
    pub quality_level: f64,
}

impl Default for DetectorParams {
    fn default() -> Self {
        Self { kind: DetectorKind::Sift, max_features: 1000, downscale: 1.0, contrast_threshold: 0.04, edge_threshold: 10.0, n_octave_layers: 3, sigma: 1.6, min_distance: 8.0, quality_level: 0.01 }
    }
}

/// A copy of a gray image as an OpenCV `Mat` (CV_8UC1).
pub fn mat_from_gray(img: &GrayImage<'_>) -> Result<Mat, VoError> {
    img.validate()?;
    let mut m = Mat::new_rows_cols_with_default(img.height as i32, img.width as i32, opencv::core::CV_8UC1, 0.into())?;
    let dst = m.data_bytes_mut()?;
    for y in 0..img.height {
        dst[y * img.width..(y + 1) * img.width].copy_from_slice(&img.data[y * img.stride..y * img.stride + img.width]);
    }
    Ok(m)
}

/// Keypoint detector (SIFT or Shi-Tomasi).
pub struct Detector {
    sift: Ptr<SIFT>,
    params: DetectorParams,
}

impl Detector {
    pub fn new(params: DetectorParams) -> Result<Self, VoError> {
        if !(params.downscale > 0.0 && params.downscale <= 1.0) {
            return Err(VoError::InvalidInput("downscale must be in (0, 1]".into()));
        }
        let sift = SIFT::create(params.max_features as i32, params.n_octave_layers, params.contrast_threshold, params.edge_threshold, params.sigma)?;
        Ok(Self { sift, params })
    }

    pub fn params(&self) -> &DetectorParams {
        &self.params
    }

    /// Detects keypoints in `img` (CV_8UC1), in full-resolution pixels,
    /// duplicates merged, strongest first.
    pub fn detect(&mut self, img: &Mat) -> Result<Vec<Keypoint>, VoError> {
        let mut kps = Vector::<opencv::core::KeyPoint>::new();
        let s = self.params.downscale;
        let mut small = Mat::default();
        let src: &Mat = if s < 1.0 {
            let sz = Size::new(((img.cols() as f64) * s).round() as i32, ((img.rows() as f64) * s).round() as i32);
            imgproc::resize(img, &mut small, sz, 0.0, 0.0, imgproc::INTER_AREA)?;
            &small
        } else {
            img
        };
        let inv = 1.0 / s as f32;
        if self.params.kind == DetectorKind::ShiTomasi {
            let mut corners = Vector::<opencv::core::Point2f>::new();
            let max = if self.params.max_features == 0 { 5000 } else { self.params.max_features as i32 };
            imgproc::good_features_to_track_def(src, &mut corners, max, self.params.quality_level, (self.params.min_distance * s).max(1.0))?;
            let n = corners.len() as f32;
            // Strongest first already; response = rank so ordering survives.
            return Ok(corners
                .iter()
                .enumerate()
                .map(|(i, p)| Keypoint { x: (p.x + 0.5) * inv - 0.5, y: (p.y + 0.5) * inv - 0.5, size: crate::freak::SMALLEST_KEYPOINT_SIZE, angle: 0.0, response: n - i as f32 })
                .collect());
        }
        self.sift.detect(src, &mut kps, &opencv::core::no_array())?;
        let mut out: Vec<Keypoint> = kps
            .iter()
            .map(|k| {
                let p = k.pt();
                // pixel centres: (x + 0.5)/s − 0.5
                Keypoint { x: (p.x + 0.5) * inv - 0.5, y: (p.y + 0.5) * inv - 0.5, size: k.size() * inv, angle: k.angle().to_radians(), response: k.response() }
            })
            .collect();
        out.sort_by(|a, b| b.response.total_cmp(&a.response));
        Ok(dedupe(out))
    }
}

/// Merges keypoints closer than 0.5 px with similar size (SIFT's
/// multi-orientation duplicates), keeping the first (strongest).
pub fn dedupe(kps: Vec<Keypoint>) -> Vec<Keypoint> {
    let mut seen = std::collections::HashSet::with_capacity(kps.len());
    kps.into_iter()
        .filter(|k| seen.insert(((k.x * 2.0).round() as i32, (k.y * 2.0).round() as i32, (k.size * 2.0).round() as i32)))
        .collect()
}

/// Detected and described features of one frame.
#[derive(Debug, Clone, Default)]
pub struct Features {
    pub keypoints: Vec<Keypoint>,
    pub descriptors: Vec<Descriptor>,
}

/// SIFT detection + FREAK description on a gray image.
pub fn detect_describe(det: &mut Detector, freak: &Freak, mat: &Mat, img: &GrayImage<'_>) -> Result<Features, VoError> {
    let mut kps = det.detect(mat)?;
    let (idx, descriptors) = freak.compute(img, &mut kps);
    let keypoints = idx.into_iter().map(|i| kps[i]).collect();
    Ok(Features { keypoints, descriptors })
}

/// The seed's detector under its historical name.
pub type SiftDetector = Detector;
