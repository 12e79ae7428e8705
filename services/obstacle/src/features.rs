//! SIFT keypoints and descriptors on the ROI (`Detect Keypoints` of
//! Algorithm 3, Sec. 4.1.1) and the brute-force matcher with the distance
//! ratio filter (Algorithm 4, `MatchSymKeypoints`, Eq. 4.1).
//!
//! Speed (the budget: ≤ 10 ms per 640×360 frame on one core). OpenCV's SIFT
//! doubles its input before building the pyramid, so its cost follows the
//! pixel count. Three measures keep it in budget:
//! - only the ROI is copied and described (≈ 34 % of the pixels at 62°/92°);
//! - the ROI is resized by `downscale` (default 0.5) before SIFT: with the
//!   internal doubling this still samples the ROI at its native resolution,
//!   and keypoint positions and sizes are mapped back to full-image pixels, so
//!   the size ratios of Eq. 4.5 are unchanged;
//! - each frame is detected and described once; the detector keeps the
//!   result in its ring and matches later frames against it.
//!
//! `max_features` keeps the strongest responses (SIFT's `nfeatures`), which
//! bounds the N² brute-force matching.

use opencv::core::{KeyPoint, Mat, Ptr, Size, Vector};
use opencv::features2d::SIFT;
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::ObstacleError;
use crate::expansion::{KeypointMatch, SizedPoint};
use crate::roi::Roi;

/// SIFT parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FeatureParams {
    /// Keep the strongest N keypoints (0 = all).
    pub max_features: usize,
    /// Resize the ROI by this factor (0, 1] before SIFT.
    pub downscale: f64,
    pub n_octave_layers: i32,
    pub contrast_threshold: f64,
    pub edge_threshold: f64,
    pub sigma: f64,
    /// Contrast-limited adaptive histogram equalisation of the (resized) ROI
    /// before SIFT, with this clip limit (0 = off): a dark obstacle against
    /// a bright sky, or a face in its own shadow, otherwise keeps too few
    /// keypoints above SIFT's absolute contrast threshold. The clip limit
    /// bounds the gain (and so the noise amplification) on flat surfaces.
    pub clahe_clip: f64,
    /// CLAHE tiles across the ROI's width (rows follow the aspect ratio).
    pub clahe_tiles: i32,
}

impl Default for FeatureParams {
    fn default() -> Self {
        Self {
            max_features: 400,
            downscale: 0.5,
            n_octave_layers: 3,
            contrast_threshold: 0.03,
            edge_threshold: 10.0,
            sigma: 1.6,
            clahe_clip: 2.0,
            clahe_tiles: 4,
        }
    }
}

/// Matching parameters (Algorithm 4, Eq. 4.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MatchParams {
    /// Eq. 4.1: keep a match when best distance / second-best distance ≤
    /// `ratio` (the seed: 0.28; default chosen by measurement, see lib docs).
    pub ratio: f64,
    /// `MatchSymKeypoints`: also require the match to be the best one in the
    /// other direction (mutual nearest neighbours).
    pub symmetric: bool,
}

impl Default for MatchParams {
    fn default() -> Self {
        Self { ratio: 0.7, symmetric: true }
    }
}

/// The keypoints (full-image pixels, size = SIFT diameter) and descriptors
/// (`N×128` CV_32F, row `i` for keypoint `i`) of one frame's ROI.
pub struct FrameFeatures {
    pub keypoints: Vec<SizedPoint>,
    /// The same keypoints in the undistorted pinhole image
    /// ([`crate::lens::undistort_keypoints`]); equal to `keypoints` unless
    /// the detector undistorts them.
    pub undistorted: Vec<SizedPoint>,
    pub descriptors: Mat,
}

impl std::fmt::Debug for FrameFeatures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameFeatures").field("keypoints", &self.keypoints.len()).finish()
    }
}

/// Copies the ROI of a gray frame (`height` rows of `width` pixels, `stride`
/// bytes apart) into a CV_8UC1 `Mat`.
pub fn roi_mat(frame: &[u8], width: usize, height: usize, stride: usize, roi: &Roi) -> Result<Mat, ObstacleError> {
    if width == 0 || height == 0 || stride < width {
        return Err(ObstacleError::InvalidInput(format!("bad frame geometry {width}x{height} stride {stride}")));
    }
    let need = (height - 1) * stride + width;
    if frame.len() < need {
        return Err(ObstacleError::InvalidInput(format!("frame buffer {} bytes, need {need}", frame.len())));
    }
    if roi.x_end() as usize > width || roi.y_end() as usize > height {
        return Err(ObstacleError::InvalidInput(format!("ROI {roi:?} outside {width}x{height} frame")));
    }
    let (rx, rw) = (roi.x as usize, roi.width as usize);
    let mut m = Mat::new_rows_cols_with_default(roi.height as i32, roi.width as i32, opencv::core::CV_8UC1, 0.into())?;
    let dst = m.data_bytes_mut()?;
    for (r, y) in (roi.y as usize..roi.y_end() as usize).enumerate() {
        dst[r * rw..(r + 1) * rw].copy_from_slice(&frame[y * stride + rx..y * stride + rx + rw]);
    }
    Ok(m)
}

/// SIFT on the ROI.
pub struct FeatureExtractor {
    sift: Ptr<SIFT>,
    clahe: Option<Ptr<imgproc::CLAHE>>,
    params: FeatureParams,
    roi: Roi,
}

impl FeatureExtractor {
    pub fn new(params: FeatureParams, roi: Roi) -> Result<Self, ObstacleError> {
        if !(params.downscale > 0.0 && params.downscale <= 1.0) {
            return Err(ObstacleError::InvalidInput(format!("downscale {} outside (0, 1]", params.downscale)));
        }
        if params.n_octave_layers < 1 || params.sigma.is_nan() || params.sigma <= 0.0 {
            return Err(ObstacleError::InvalidInput("SIFT needs ≥ 1 octave layer and sigma > 0".into()));
        }
        let sift = SIFT::create(
            params.max_features as i32,
            params.n_octave_layers,
            params.contrast_threshold,
            params.edge_threshold,
            params.sigma,
        )?;
        if !(params.clahe_clip >= 0.0 && params.clahe_clip.is_finite()) || params.clahe_tiles < 1 {
            return Err(ObstacleError::InvalidInput(format!("CLAHE clip {} / tiles {} invalid", params.clahe_clip, params.clahe_tiles)));
        }
        let clahe = if params.clahe_clip > 0.0 {
            let tx = params.clahe_tiles;
            let ty = ((tx as f64 * roi.height as f64 / roi.width.max(1) as f64).round() as i32).max(1);
            Some(imgproc::create_clahe(params.clahe_clip, Size::new(tx, ty))?)
        } else {
            None
        };
        Ok(Self { sift, clahe, params, roi })
    }

    pub fn roi(&self) -> Roi {
        self.roi
    }

    /// Detects and describes the ROI of a gray frame.
    pub fn extract(&mut self, frame: &[u8], width: usize, height: usize, stride: usize) -> Result<FrameFeatures, ObstacleError> {
        let roi_img = roi_mat(frame, width, height, stride, &self.roi)?;
        self.extract_roi(&roi_img)
    }

    /// Detects and describes an already cut ROI image (CV_8UC1, ROI size).
    pub fn extract_roi(&mut self, roi_img: &Mat) -> Result<FrameFeatures, ObstacleError> {
        let s = self.params.downscale;
        let mut small = Mat::default();
        let src: &Mat = if s < 1.0 {
            let sz = Size::new(
                ((roi_img.cols() as f64) * s).round().max(1.0) as i32,
                ((roi_img.rows() as f64) * s).round().max(1.0) as i32,
            );
            imgproc::resize(roi_img, &mut small, sz, 0.0, 0.0, imgproc::INTER_AREA)?;
            &small
        } else {
            roi_img
        };
        let mut equalised = Mat::default();
        let src: &Mat = match self.clahe.as_mut() {
            Some(c) => {
                c.apply(src, &mut equalised)?;
                &equalised
            }
            None => src,
        };
        let mut kps = Vector::<KeyPoint>::new();
        let mut descriptors = Mat::default();
        self.sift
            .detect_and_compute(src, &opencv::core::no_array(), &mut kps, &mut descriptors, false)?;
        let (sx, sy) = (roi_img.cols() as f64 / src.cols() as f64, roi_img.rows() as f64 / src.rows() as f64);
        let keypoints: Vec<SizedPoint> = kps
            .iter()
            .map(|k| {
                let p = k.pt();
                // Pixel centres: full = roi origin + (small + 0.5)·scale − 0.5.
                SizedPoint::new(
                    self.roi.x as f64 + (p.x as f64 + 0.5) * sx - 0.5,
                    self.roi.y as f64 + (p.y as f64 + 0.5) * sy - 0.5,
                    k.size() as f64 * 0.5 * (sx + sy),
                )
            })
            .collect();
        Ok(FrameFeatures { undistorted: keypoints.clone(), keypoints, descriptors })
    }
}

/// Brute-force L2 matcher with the ratio filter (Algorithm 4, Eq. 4.1).
pub struct Matcher {
    params: MatchParams,
}

impl Matcher {
    pub fn new(params: MatchParams) -> Result<Self, ObstacleError> {
        if !(params.ratio > 0.0 && params.ratio <= 1.0) {
            return Err(ObstacleError::InvalidInput(format!("distance ratio {} outside (0, 1]", params.ratio)));
        }
        Ok(Self { params })
    }

    pub fn params(&self) -> &MatchParams {
        &self.params
    }

    /// Matches of `current` keypoints to `previous` ones that pass the
    /// ratio filter (and the symmetric test).
    pub fn match_frames(&self, previous: &FrameFeatures, current: &FrameFeatures) -> Result<Vec<KeypointMatch>, ObstacleError> {
        Ok(self
            .match_pairs(previous, current)?
            .into_iter()
            .map(|(p, c)| KeypointMatch { previous: previous.keypoints[p], current: current.keypoints[c] })
            .collect())
    }

    /// The same matches as `(previous, current)` keypoint indices.
    ///
    /// One distance matrix serves both directions: each current keypoint's
    /// two nearest previous ones (Eq. 4.1) and, for the symmetric test, each
    /// previous keypoint's nearest current one. `cv::batchDistance` is what
    /// `BFMatcher` computes its distances with, and ties go to the lower index
    /// as there, so the matches are those of `knnMatch(k = 2)` plus a reverse
    /// `match`, for half the distance computations (the matcher's main cost).
    pub fn match_pairs(&self, previous: &FrameFeatures, current: &FrameFeatures) -> Result<Vec<(usize, usize)>, ObstacleError> {
        let (np, nc) = (previous.keypoints.len(), current.keypoints.len());
        if np < 2 || nc < 2 {
            return Ok(Vec::new());
        }
        if previous.descriptors.rows() as usize != np || current.descriptors.rows() as usize != nc {
            return Err(ObstacleError::InvalidInput(format!(
                "descriptors {}/{} rows for {np}/{nc} keypoints",
                previous.descriptors.rows(),
                current.descriptors.rows()
            )));
        }
        let mut dist = Mat::default();
        // K = 0: the whole matrix, no index output.
        opencv::core::batch_distance(
            &current.descriptors,
            &previous.descriptors,
            &mut dist,
            opencv::core::CV_32F,
            &mut opencv::core::no_array(),
            opencv::core::NORM_L2,
            0,
            &opencv::core::no_array(),
            0,
            false,
        )?;
        let d: &[f32] = dist.data_typed()?;
        if d.len() != nc * np {
            return Err(ObstacleError::InvalidInput(format!("distance matrix {} for {nc}x{np}", d.len())));
        }
        // Reverse nearest (first minimum in index order, as `match` keeps it).
        let mut reverse_best = vec![usize::MAX; np];
        if self.params.symmetric {
            let mut best = vec![f32::MAX; np];
            for (qi, row) in d.chunks_exact(np).enumerate() {
                for (ti, &v) in row.iter().enumerate() {
                    if v < best[ti] {
                        best[ti] = v;
                        reverse_best[ti] = qi;
                    }
                }
            }
        }
        let mut out = Vec::with_capacity(nc);
        for (qi, row) in d.chunks_exact(np).enumerate() {
            // The two nearest, ties to the lower index (`knnMatch`'s insertion).
            let (mut d1, mut t1, mut d2) = (f32::MAX, usize::MAX, f32::MAX);
            for (ti, &v) in row.iter().enumerate() {
                if v < d1 {
                    (d2, d1, t1) = (d1, v, ti);
                } else if v < d2 {
                    d2 = v;
                }
            }
            // Eq. 4.1: the distance ratio of the best to the second-best.
            if t1 == usize::MAX || d2 == f32::MAX || d2 <= 0.0 || (d1 / d2) as f64 > self.params.ratio {
                continue;
            }
            if self.params.symmetric && reverse_best[t1] != qi {
                continue;
            }
            out.push((t1, qi));
        }
        Ok(out)
    }
}
