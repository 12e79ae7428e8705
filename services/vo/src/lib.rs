//! # vnav-vo: homography-based monocular visual odometry (Ch. 3)
//!
//! The seed's Algorithm 1 as a library: a [`VisualOdometry`] struct whose
//! [`VisualOdometry::process`] step takes one 8-bit gray frame (+ optional
//! IMU attitude / altitude) and returns a [`VoEstimate`] (NED position,
//! Euler attitude, body velocity (u, v, w), quality, status). No I/O, no bus.
//!
//! | module | job | seed |
//! |---|---|---|
//! | [`quality`] | black / textureless / blurred frame checks | Algorithm 1 |
//! | [`illumination`] | histogram equalisation + gamma | Eq. 3.1-3.2 |
//! | [`camera`] | intrinsics, OpenCV calibration YAML, undistortion | App. B |
//! | [`features`] | OpenCV SIFT (or Shi-Tomasi) keypoints + FREAK | Sec. 3.3 |
//! | [`freak`] | FREAK descriptor written from the paper | Sec. 3.3 |
//! | [`matching`] | symmetric Hamming kNN, ratio filter, cascade | Eq. 3.5 |
//! | [`dlt`] | normalised DLT homography via SVD | Eq. 3.7-3.13 |
//! | [`ransac`] | RANSAC/MSAC, symmetric transfer error | Eq. 3.6, Alg. 2 |
//! | [`homography`] | ⁰H_w, chaining, decomposition, mounting, velocities | Eq. 3.14-3.24 |
//! | [`euler`] | Euler angles with gimbal-lock handling | Eq. 3.25-3.33 |
//! | [`pattern`] | ζ from a chessboard (homography) and Eq. 3.18 | Eq. 3.18 |
//! | [`tracking`] | pyramidal Lucas-Kanade (fast configuration) | beyond |
//! | [`pipeline`] | Algorithm 1, keyframes, fusion, configs | Alg. 1 |
//! | [`attitude`] | complementary attitude filter on raw IMU samples | tools |
//! | [`metrics`] | trajectory figures: ATE, drift, final error | benchmark |
//! | [`service`] | the `vnav-vo` service: config, frame-size adaptation, state | service |
//!
//! ## Frames and the world-to-frame homography
//!
//! World = local NED, metres, the ground plane 𝒫 at z = 0 and the origin on
//! the ground below the first frame, so the vehicle starts at (0, 0, −ζ)
//! and altitude = −z. Body FRD. Camera = OpenCV axes (x right,
//! y down the image, z optical axis). The mounting `R_cb` is a parameter
//! ([`homography::Mounting`]); the default is a downward camera with the top
//! of the image towards the nose: camera x = body y, camera y = −body x,
//! camera z = body z. The camera is assumed at the body origin (lever arm
//! ignored: centimetres against metres of altitude).
//!
//! `ⁱH_w = K [r₁ r₂ t]` (Eq. 3.16) with `R_cw = R_cb R_bw`, `t = −R_cw p`.
//! The seed's `⁰H_w = diag(1, 1, ζ)` (Eq. 3.17) is this formula in
//! normalised image coordinates (K = I) with camera axes = world axes; here
//! it is computed in pixels with the real K and mounting. Decomposition
//! (Eq. 3.20-3.22) applies K⁻¹ first; λ = 2/(‖K⁻¹h₁‖ + ‖K⁻¹h₂‖), its sign
//! chosen so the camera is above the plane (r₃·t > 0); R is re-orthonormalised
//! by SVD (Eq. 3.23-3.24, det fixed to +1); the vehicle attitude is
//! `R_bw = R_cbᵀ R_cw`, read as Euler angles by Eq. 3.27-3.33 (ε = 1.9073e-6).
//!
//! ## Decisions where the seed is silent or garbled
//!
//! * Eq. 3.1 is implemented in its standard form (OpenCV's `equalizeHist`);
//!   constant images are left alone. Gamma (Eq. 3.2) defaults to `Auto`:
//!   γ = ln(mean)/ln(0.5) so the equalised mean maps to mid-grey (≈ 1 on
//!   ordinary frames, acts on saturated ones); `Fixed(γ)` is available.
//! * Undistortion remaps the image with precomputed maps and the same K.
//! * SIFT: strongest 1000 keypoints, multi-orientation duplicates merged
//!   (FREAK computes its own orientation, duplicates would be ambiguous).
//! * FREAK: 43 fields (7 rings × 6 + centre), box-filter (integral image)
//!   approximation of each field's Gaussian, orientation from 45 symmetric
//!   pairs, 512 pairs chosen by the paper's greedy decorrelation procedure
//!   trained on 41 393 SIFT keypoints of the test images
//!   (`tests/freak_train.rs` → `src/freak_pairs.rs`; many coincide with the
//!   published table). Pattern base = keypoint size 7 px (the reference's).
//! * Ratio threshold (Eq. 3.5): default **0.8**, chosen by measurement
//!   (`tests/real_images.rs::ratio_threshold_study`, perspective warps of
//!   gravel/grass, 512×512, 1000 SIFT): at the seed's 0.28 only 19-42
//!   matches survive (corner error 0.14-0.52 px); 0.5 → 215-281 matches;
//!   0.7 → 318-389 matches, 97-100 % inliers; 0.8 → 344-412 matches,
//!   329-410 inliers, 95.6-99.5 % inliers, corner error 0.09-0.12 px;
//!   0.9 adds ~20 inliers but inlier ratio falls to 93 %. 0.8 keeps the most
//!   inliers while the inlier ratio stays ≥ 95 % (few RANSAC iterations).
//!   Matches are mutual nearest neighbours and ≤ 160 of 512 bits apart.
//! * RANSAC: MSAC score of Algorithm 2, threshold 3 px, p = 0.999,
//!   adaptive N ≤ 2000 and never more than a model the checks below would
//!   accept needs (≥ 50 % inliers: N ≤ 108), collinear samples rejected, ChaCha8 seeded
//!   (seed + frame index, so a run is reproducible), refit on inliers twice.
//! * Velocities (u, v, w): NED displacement / Δt rotated into the body frame.
//! * Checks (all configurable): frame mean < 8 (black), std < 4
//!   (textureless), normalised Laplacian energy < 0.02 (blurred: sharp
//!   gravel ≈ 1.7, σ = 4 px blur ≈ 0.015); fewer than 15 inliers or an inlier ratio
//!   below 50 % (Algorithm 1's `isEquiPixDistance(50 %)`); RMS > 2.5 px; area scale change > 1.5² (degenerate H);
//!   a move faster than 15 m/s or 6 rad/s (never a jump). A failed frame
//!   holds the last pose with V = 0, status `Degraded`, and keeps the
//!   reference frame, so the next good frame is matched against the last
//!   good one. After 30 degraded frames the status is `Lost` and the next
//!   good frame re-initialises at the held position (altitude from the
//!   sensor when given).
//! * Initialisation needs ζ: the altitude measurement of the first frame,
//!   else `VoConfig::initial_altitude_m` (or [`VisualOdometry::set_initial_altitude`]
//!   with ζ from a pattern, [`homography::altitude_from_pattern`], Eq. 3.18);
//!   without either the estimate is `Lost` / `NoAltitude`. The seed's ⁰H_w
//!   is level with yaw 0 (world x = initial heading); with fusion the IMU
//!   attitude is used, so the world is the IMU's NED.
//!
//! ## Beyond the seed (each switchable; `VoConfig::seed()` is the plain pipeline)
//!
//! * `keyframe`: match against a keyframe (world homography kept) until
//!   overlap < 60 %, inliers < 40 or < 50 % of the first match, or the scale
//!   against it leaves 1/1.25…1.25 (a climb or a descent); falls back
//!   to the previous frame when the keyframe match fails.
//! * `fusion`: complementary blend towards IMU roll/pitch (0.9), yaw (0.1)
//!   and altitude (0.3), keeping the ground point on the optical axis (the
//!   camera moves along the corrected axis: a tilt error of the
//!   decomposition comes with a position error ≈ ζ·δθ, and correcting one
//!   corrects the other); then the current and the reference world
//!   homographies are rebuilt from the fused pose, so the correction stops
//!   the drift of the chain (a 20 % wrong ζ: final error 0.59 m → 0.04 m).
//!   Without it the chain's tilt error turns into altitude drift when
//!   moving (dz ≈ δθ·dx), and the altitude error into scale: that, not the
//!   camera model, was the several-% error on the rendered flights.
//!   A sonar range is projected on the vertical first
//!   ([`homography::altitude_from_range`], `r cos φ cos θ`).
//!   `fast_fused` takes the kept ground point from the frame's homography,
//!   `ⁱH_w⁻¹` of the principal point, not from the pose decomposed from it
//!   ([`pipeline::FusionParams::point_from_map`]). Switchable, not a preset's:
//!   a keyframe that keeps its homography for its life while the fusion
//!   carries attitude and altitude from frame to frame
//!   ([`pipeline::ReferenceAnchor::Keyframe`]).
//! * `tracking` (`VoConfig::fast()`): keyframe corners (Shi-Tomasi, ≤ 400,
//!   300 tracked) found in every frame by our own pyramidal Lucas-Kanade
//!   (3 levels, 11×11 window; the workspace's OpenCV has no `video`
//!   module, so no `calcOpticalFlowPyrLK`) with the keyframe as template
//!   (a track's error does not random-walk from frame to frame), each
//!   search started at the last position moved by the last frame-to-frame
//!   homography (≈ 30 px a frame at 2 m/s and 1.5 m, beyond the pyramid's
//!   reach from zero); homography keyframe → frame from the tracks by the
//!   same RANSAC; FREAK + detection only on keyframes.
//!   `VoConfig::fast_sift()` does the same with SIFT at half resolution;
//!   `VoConfig::fast_fused()` is `fast` + fusion, the configuration to fly.
//!
//! ## Service and tools
//!
//! * `vnav-vo` (`src/main.rs`, [`service`]): `camera/down/frame` (latest,
//!   pixels in place; colour/JPEG converted to gray) + `vehicle/state`
//!   (sonar/baro altitude, IMU attitude when fusing) → `vo/pose` per frame
//!   with the frame's seq and stamp. Config `deploy/config/vo.toml`.
//! * `vnav eval vo` scores any EuRoC-layout sequence (read by
//!   `vnav_camera::euroc`, the one EuRoC reader; IMU attitude by [`attitude`];
//!   [`metrics`] with a rigid alignment: a recording's world frame is its
//!   own); `vnav bench vo` flies the seed's flights in lock-step simulation
//!   ([`metrics`] without alignment: the VO's world is the simulator's).
//! * [`Mode`] names the presets (`seed | keyframe | fused | fast | fast_sift | fast_fused`).

//! ## Measured
//!
//! The figures of `vnav bench vo` and of `tests/bench.rs` (accuracy and time per frame of
//! each configuration) are in `services/bench/results/README.md`.

pub mod attitude;
pub mod camera;
pub mod dlt;
pub mod euler;
pub mod features;
pub mod freak;
mod freak_pairs;
pub mod homography;
pub mod illumination;
pub mod matching;
pub mod metrics;
pub mod pattern;
pub mod pipeline;
pub mod quality;
pub mod ransac;
pub mod service;
pub mod tracking;

pub use pipeline::{AuxMeasurements, DegradeReason, Mode, Quality, VisualOdometry, VoConfig, VoEstimate, VoStatus};
pub use camera::CameraModel;
pub use euler::Euler;

/// Errors for bad input or failed numerical steps.
#[derive(Debug, thiserror::Error)]
pub enum VoError {
    #[error("invalid input: {0}")]
    InvalidInput(String),
    #[error("too few points: needed {needed}, got {got}")]
    TooFewPoints { needed: usize, got: usize },
    #[error("degenerate configuration: {0}")]
    Degenerate(&'static str),
    #[error("calibration: {0}")]
    Calibration(String),
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// An 8-bit gray image borrowed from a frame buffer: `height` rows of
/// `width` pixels, `stride` bytes apart.
#[derive(Debug, Clone, Copy)]
pub struct GrayImage<'a> {
    pub data: &'a [u8],
    pub width: usize,
    pub height: usize,
    pub stride: usize,
}

impl<'a> GrayImage<'a> {
    /// Wraps a buffer, checking its size.
    pub fn new(data: &'a [u8], width: usize, height: usize, stride: usize) -> Result<Self, VoError> {
        let img = Self { data, width, height, stride };
        img.validate()?;
        Ok(img)
    }

    /// A tightly packed image.
    pub fn packed(data: &'a [u8], width: usize, height: usize) -> Result<Self, VoError> {
        Self::new(data, width, height, width)
    }

    pub fn validate(&self) -> Result<(), VoError> {
        if self.width == 0 || self.height == 0 {
            return Err(VoError::InvalidInput("empty image".into()));
        }
        if self.stride < self.width {
            return Err(VoError::InvalidInput(format!("stride {} < width {}", self.stride, self.width)));
        }
        let need = self.stride * (self.height - 1) + self.width;
        if self.data.len() < need {
            return Err(VoError::InvalidInput(format!("buffer of {} bytes, {}×{} stride {} needs {need}", self.data.len(), self.width, self.height, self.stride)));
        }
        Ok(())
    }
}
