//! `VisualOdometry`: the seed's Algorithm 1 as a step function, with the
//! switchable extensions (keyframes, fusion, fast tracking).
//!
//! Per frame: frame checks → illumination correction (Eq. 3.1-3.2) →
//! undistortion → SIFT + FREAK → symmetric ratio matching (Eq. 3.5) →
//! RANSAC homography (Eq. 3.6, Algorithm 2) → chaining (Eq. 3.19) →
//! decomposition (Eq. 3.20-3.24) → Euler angles (Eq. 3.27-3.33) →
//! velocities. Any failed check keeps the last pose with V = 0 and flags the
//! frame degraded; the reference frame is then kept, so the next good frame
//! is matched against the last good one (never a jump).

use nalgebra::{Matrix3, Point2, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::{CameraModel, Undistorter};
use crate::dlt::transfer;
use crate::euler::{Euler, rotation_from_euler, wrap_pi};
use crate::features::{DetectorKind, DetectorParams, Detector, Features, detect_describe, mat_from_gray};
use crate::freak::{Freak, Keypoint};
use crate::homography::{Mounting, VehiclePose, body_velocity, chain, optical_axis_ground_point, place_on_optical_axis, vehicle_pose_from_homography, world_to_frame_homography};
use crate::illumination::{Gamma, correct_illumination};
use crate::matching::{MatchParams, match_symmetric};
use crate::quality::{FrameCheckParams, FrameDefect, check_frame, frame_stats};
use crate::ransac::{RansacParams, ransac_homography_for};
use crate::tracking::{Pyramid, TrackerParams, Warp, track_points_warped};
use crate::{GrayImage, VoError};

/// Keyframe matching (beyond the seed): match against a keyframe until the
/// overlap or the inlier count falls, instead of chaining every
/// frame-to-frame homography (each chained product adds its error; against
/// a keyframe the error grows only once per keyframe).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct KeyframeParams {
    pub enabled: bool,
    /// New keyframe when the keyframe's area still seen falls below this.
    pub min_overlap: f64,
    /// New keyframe when inliers fall below this fraction of the inliers of
    /// the first match against the keyframe.
    pub min_inlier_fraction: f64,
    /// New keyframe when inliers fall below this count.
    pub min_inliers: usize,
    /// New keyframe when the frame's scale against the keyframe (the square root of the local
    /// area change at the image centre) leaves [1/max_scale, max_scale]: a climb or a descent.
    /// The overlap misses a climb (the keyframe stays wholly in view as it shrinks), and a
    /// descent reaches the estimate checks' `max_scale_change` (1.5) before the overlap falls
    /// to 0.4; either way every frame would then fail against the old keyframe until `Lost`
    /// (a take-off's climb through 1 m, the last 0.5 m of a landing).
    pub max_scale: f64,
}

impl Default for KeyframeParams {
    fn default() -> Self {
        Self { enabled: false, min_overlap: 0.6, min_inlier_fraction: 0.5, min_inliers: 40, max_scale: 1.25 }
    }
}

/// Fusion of the IMU attitude and the altitude sensor (beyond the seed):
/// complementary blending of the VO estimate towards the measurements,
/// after which the world-to-frame homography is rebuilt from the fused pose
/// (Eq. 3.16), so the correction also stops the drift of the chain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FusionParams {
    pub enabled: bool,
    /// Weight of the IMU roll and pitch (0 = VO only, 1 = IMU only). High,
    /// although the measurement is noisy (0.5° in `vnav bench vo`): the
    /// homography's tilt is the weakly observed part of its motion, and
    /// trusting it more did worse (rectangle ATE 0.105 m at 0.9, 0.120 m at
    /// 0.2, 0.201 m at 0.05; 1.0 as 0.9).
    pub attitude_weight: f64,
    /// Weight of the IMU yaw (magnetometer-aided yaw drifts and suffers
    /// from interference, so it is trusted less than roll/pitch). The
    /// image's own yaw (rotation about the optical axis) is precise and
    /// drifts slowly, while each keyframe freezes the yaw error of the frame
    /// it was made at and turns it into a cross-track error of everything
    /// after: 0.02 per frame (a time constant of ≈ 1.7 s at 30 Hz) averages
    /// the measurement's noise (1° in `vnav bench vo`) down to ≈ 0.1° and
    /// took the rectangle flight's ATE from 0.105 m (weight 0.1) to 0.095 m;
    /// 0 (no correction) let the VO's yaw drift: 0.179 m.
    pub yaw_weight: f64,
    /// Weight of the altitude sensor on z. Altitude error is scale error of
    /// every displacement measured from the keyframe: 0.1 per frame averages
    /// the sonar's ≈ 1.6 cm noise over ~10 frames (ATE 0.092 m on the
    /// rectangle with the yaw weight above, 0.095 m with 0.3; the random
    /// flight 0.152 m with 0.02 / 0.1, 0.180 m with 0.1 / 0.3).
    /// (`vnav bench vo --configs fast_fused`.)
    pub altitude_weight: f64,
    /// Keep the ground point on the optical axis when correcting (moves the
    /// position with the tilt correction); off = position kept.
    pub keep_axis_point: bool,
    /// How the reference's world homography follows the fused frames.
    pub reference_anchor: ReferenceAnchor,
    /// Take the kept ground point from the frame's world homography itself
    /// (`ⁱH_w⁻¹` of the pixel) rather than from the pose decomposed from it.
    /// They differ when the chained homography is not exactly a camera's
    /// (the keyframe's tilt error composed with the measured motion), and
    /// the decomposed pose's point then moves with every frame's attitude
    /// noise: on the random flight its error random-walks 3.8 mm a frame
    /// (rms), the map's 0.4 mm (`vnav bench vo`, fast_fused:
    /// ATE rectangle 0.092 → 0.032 m, square_wave 0.096 → 0.066 m, random
    /// 0.152 → 0.092 m, indoor 0.045 → 0.044 m).
    pub point_from_map: bool,
}

/// How a fused frame re-anchors the reference it was matched against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceAnchor {
    /// `ʳH_w = (ⁱH_r)⁻¹ ⁱH_w` of the latest fused frame: each frame's
    /// correction reaches the next through the reference, which makes the
    /// chain one of frame-to-frame steps again (random flight ATE 0.152 m,
    /// 0.092 m with `point_from_map`).
    #[default]
    Latest,
    /// Not re-anchored: the reference keeps the homography it was made with,
    /// so a frame's ground point is measured against its keyframe and the
    /// error grows once per keyframe, not once per frame; the fused attitude
    /// and altitude are carried from frame to frame by the VO's own motion
    /// since the last frame (a complementary filter with its own state).
    /// With `point_from_map`, ATE rectangle / square_wave / random / indoor
    /// 0.068 / 0.110 / 0.060 / 0.040 m against `Latest`'s 0.032 / 0.066 /
    /// 0.092 / 0.044 m (`vnav bench vo`, fast_fused); without
    /// `point_from_map` random 0.546 m.
    Keyframe,
}

impl Default for FusionParams {
    fn default() -> Self {
        Self { enabled: false, attitude_weight: 0.9, yaw_weight: 0.02, altitude_weight: 0.1, keep_axis_point: true, reference_anchor: ReferenceAnchor::Latest, point_from_map: false }
    }
}

/// Fast configuration: keypoints of the keyframe tracked from frame to
/// frame with pyramidal Lucas-Kanade instead of detecting and describing
/// every frame; SIFT (+ FREAK for the bookkeeping) only on keyframes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrackingParams {
    pub enabled: bool,
    pub tracker: TrackerParams,
    /// Keypoints of a keyframe that are tracked (strongest first).
    pub max_tracks: usize,
    /// Template of the tracks: the keyframe (true: a track's error does
    /// not accumulate from frame to frame) or the previous frame (false:
    /// more robust to fast rotation, whose appearance change a translating
    /// 11×11 window does not model, but each frame adds its error).
    pub keyframe_template: bool,
    /// Sample each track's window through the local warp (Jacobian) of the
    /// predicted keyframe → frame homography, so the window follows the
    /// zoom of climbs and the rotation of yaw (with `keyframe_template`).
    /// Off: measured worse on the rectangle flight (ATE 0.159 m against
    /// 0.092 m, `vnav bench vo`, fast_fused), where the
    /// translating window sees no zoom or yaw to follow.
    pub warp_window: bool,
}

impl Default for TrackingParams {
    fn default() -> Self {
        Self { enabled: false, tracker: TrackerParams::default(), max_tracks: 300, keyframe_template: true, warp_window: false }
    }
}

/// Checks on the estimate of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EstimateChecks {
    pub min_inliers: usize,
    /// Algorithm 1's `isEquiPixDistance(50 % q)`: at least this fraction
    /// of the matches must agree on one motion (be RANSAC inliers).
    pub min_inlier_ratio: f64,
    pub max_rms_px: f64,
    /// Largest accepted frame-to-reference scale change (area ratio ≤ s²).
    pub max_scale_change: f64,
    /// Largest accepted speed (m/s) between two estimates: a faster move is
    /// a wrong homography, not the vehicle.
    pub max_speed_mps: f64,
    /// Largest accepted angular rate (rad/s).
    pub max_rate_rps: f64,
    /// Consecutive degraded frames after which the status is `Lost` and
    /// the next good frame re-initialises from the held pose.
    pub lost_after: u32,
}

impl Default for EstimateChecks {
    fn default() -> Self {
        Self { min_inliers: 15, min_inlier_ratio: 0.5, max_rms_px: 2.5, max_scale_change: 1.5, max_speed_mps: 15.0, max_rate_rps: 6.0, lost_after: 30 }
    }
}

/// Configuration (serde, every field defaulted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VoConfig {
    /// Illumination correction on/off (Sec. 3.2).
    pub illumination: bool,
    pub gamma: Gamma,
    /// Undistort frames when the camera has distortion coefficients.
    pub undistort: bool,
    pub detector: DetectorParams,
    pub matching: MatchParams,
    pub ransac: RansacParams,
    pub frame_checks: FrameCheckParams,
    pub checks: EstimateChecks,
    pub mounting: Mounting,
    /// ζ of Eq. 3.17 when no altitude measurement comes with the first frame.
    pub initial_altitude_m: Option<f64>,
    pub keyframe: KeyframeParams,
    pub fusion: FusionParams,
    pub tracking: TrackingParams,
}

impl Default for VoConfig {
    fn default() -> Self {
        Self::seed()
    }
}

impl VoConfig {
    /// The seed's plain pipeline: frame-to-frame chaining, no fusion.
    pub fn seed() -> Self {
        Self {
            illumination: true,
            gamma: Gamma::Auto,
            undistort: true,
            detector: DetectorParams::default(),
            matching: MatchParams::default(),
            ransac: RansacParams::default(),
            frame_checks: FrameCheckParams::default(),
            checks: EstimateChecks::default(),
            mounting: Mounting::default(),
            initial_altitude_m: None,
            keyframe: KeyframeParams::default(),
            fusion: FusionParams::default(),
            tracking: TrackingParams::default(),
        }
    }
    /// Seed + keyframe matching.
    pub fn keyframe() -> Self {
        let mut c = Self::seed();
        c.keyframe.enabled = true;
        c
    }
    /// Seed + keyframes + IMU/altitude fusion.
    pub fn fused() -> Self {
        let mut c = Self::keyframe();
        c.fusion.enabled = true;
        c
    }
    /// Keyframes with frame-to-frame Lucas-Kanade tracking; Shi-Tomasi
    /// corners + FREAK on keyframes only (the ≤ 10 ms configuration).
    pub fn fast() -> Self {
        let mut c = Self::keyframe();
        c.tracking.enabled = true;
        c.detector.kind = DetectorKind::ShiTomasi;
        c.detector.max_features = 400;
        c.keyframe.min_inliers = 60;
        // Tracks survive down to a smaller overlap than descriptor matches,
        // and every keyframe adds its error to the chain: fewer keyframes
        // (overlap 0.4) took the rectangle flight's ATE from 0.142 m to
        // 0.105 m (`vnav bench vo`, fast_fused).
        c.keyframe.min_overlap = 0.4;
        c
    }
    /// [`VoConfig::fast`] + IMU/altitude fusion: the configuration to fly
    /// on (tracking keeps it within a frame period, fusion stops the
    /// attitude → altitude → scale drift of the chain).
    pub fn fast_fused() -> Self {
        let mut c = Self::fast();
        c.fusion.enabled = true;
        // The kept ground point from the frame's homography (ATE rectangle /
        // square_wave / random / indoor 0.092 / 0.096 / 0.152 / 0.045 m without
        // it → see `FusionParams::point_from_map`; `vnav bench vo`). The SIFT
        // presets keep the fusion without it, which their measured figures are of.
        c.fusion.point_from_map = true;
        c
    }
    /// As [`VoConfig::fast`] but keyframes detected with SIFT at half
    /// resolution (keeps the seed's detector; slower keyframes).
    pub fn fast_sift() -> Self {
        let mut c = Self::fast();
        c.detector.kind = DetectorKind::Sift;
        c.detector.downscale = 0.5;
        c
    }
}

/// The named configurations (`mode` in `deploy/config/vo.toml`, `--config`
/// of `vnav eval vo`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The seed's plain pipeline ([`VoConfig::seed`]).
    Seed,
    /// Seed + keyframe matching ([`VoConfig::keyframe`]).
    Keyframe,
    /// Keyframes + IMU/altitude fusion ([`VoConfig::fused`]).
    #[default]
    Fused,
    /// Keyframes + Lucas-Kanade tracking ([`VoConfig::fast`]).
    Fast,
    /// Fast with SIFT keyframes at half size ([`VoConfig::fast_sift`]).
    FastSift,
    /// Fast + IMU/altitude fusion ([`VoConfig::fast_fused`]).
    FastFused,
}

impl Mode {
    pub const ALL: [Mode; 6] = [Mode::Seed, Mode::Keyframe, Mode::Fused, Mode::Fast, Mode::FastSift, Mode::FastFused];

    pub fn name(self) -> &'static str {
        match self {
            Mode::Seed => "seed",
            Mode::Keyframe => "keyframe",
            Mode::Fused => "fused",
            Mode::Fast => "fast",
            Mode::FastSift => "fast_sift",
            Mode::FastFused => "fast_fused",
        }
    }

    /// The preset configuration of this mode.
    pub fn config(self) -> VoConfig {
        match self {
            Mode::Seed => VoConfig::seed(),
            Mode::Keyframe => VoConfig::keyframe(),
            Mode::Fused => VoConfig::fused(),
            Mode::Fast => VoConfig::fast(),
            Mode::FastSift => VoConfig::fast_sift(),
            Mode::FastFused => VoConfig::fast_fused(),
        }
    }

    /// Whether the mode uses the IMU attitude / altitude of `vehicle/state`
    /// beyond the initial ζ.
    pub fn fuses(self) -> bool {
        self.config().fusion.enabled
    }
}

impl std::str::FromStr for Mode {
    type Err = VoError;
    fn from_str(s: &str) -> Result<Self, VoError> {
        Mode::ALL
            .into_iter()
            .find(|m| m.name() == s.trim().to_ascii_lowercase().replace('-', "_"))
            .ok_or_else(|| VoError::InvalidInput(format!("unknown VO mode `{s}` (seed | keyframe | fused | fast | fast_sift | fast_fused)")))
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Optional measurements that come with a frame (from `vehicle/state`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AuxMeasurements {
    /// IMU attitude (roll, pitch, yaw) in radians, NED/FRD.
    pub attitude: Option<Euler>,
    /// Altitude above ground (m, > 0), from ultrasound / baro / lidar.
    pub altitude_m: Option<f64>,
    /// The autopilot says the vehicle is on the ground (landed). The camera then sees the
    /// floor from its legs' height: nothing to estimate, and the vehicle does not move. The
    /// pose is held (`Degraded`, [`DegradeReason::OnGround`]) without looking at the frame,
    /// where working it cost 2-4 × a good frame's time for the same answer.
    #[serde(default)]
    pub on_ground: bool,
}

/// Status of an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VoStatus {
    Ok,
    /// The frame failed a check: last pose held, V = 0.
    Degraded,
    /// Not initialised, or degraded for `lost_after` frames.
    Lost,
}

/// Why a frame was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DegradeReason {
    Frame(FrameDefect),
    TooFewFeatures,
    TooFewMatches,
    TooFewInliers,
    ReprojectionError,
    DegenerateHomography,
    PoseJump,
    NoAltitude,
    /// [`AuxMeasurements::on_ground`].
    OnGround,
}

/// Quality figures of an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Quality {
    pub features: u32,
    pub matches: u32,
    pub inliers: u32,
    /// RMS one-way transfer error of the inliers (px).
    pub reprojection_error_px: f64,
}

/// The output of one step (what `vo/pose` carries).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VoEstimate {
    pub stamp_ns: u64,
    /// NED position (m), origin on the ground below the start point.
    pub position_ned: [f64; 3],
    pub attitude: Euler,
    /// Body-frame velocity (u, v, w) in m/s.
    pub velocity_body: [f64; 3],
    pub quality: Quality,
    pub status: VoStatus,
    pub reason: Option<DegradeReason>,
    /// This frame became the new reference (keyframe or initialisation).
    pub new_reference: bool,
    /// Tracking (`tracking.enabled`) lost this frame and detection with matching against
    /// the keyframe found it instead.
    pub tracking_fell_back: bool,
}

/// A reference frame: its features and its world-to-frame homography.
struct Reference {
    features: Features,
    h_world: Matrix3<f64>,
    /// Inliers of the first match against it (keyframe refresh rule).
    first_inliers: Option<usize>,
    /// Tracking: keyframe point index, current position in the last frame.
    tracks: Vec<(usize, Point2<f32>)>,
    /// Tracking: homography reference → last accepted frame.
    h_last: Matrix3<f64>,
}

/// A keyframe decided on but not yet described ([`VisualOdometry::process_deferring`]): the
/// frame as the pipeline saw it (corrected, undistorted) and its world-to-frame homography.
struct PendingReference {
    mat: Mat,
    data: Vec<u8>,
    width: usize,
    height: usize,
    h_world: Matrix3<f64>,
    pyramid: Option<Pyramid>,
}

/// What a successful frame-to-reference step found.
struct StepFit {
    h: Matrix3<f64>,
    matches: usize,
    inliers: usize,
    rms: f64,
    features: usize,
}

/// Homography-based visual odometry (Algorithm 1).
pub struct VisualOdometry {
    config: VoConfig,
    camera: CameraModel,
    k: Matrix3<f64>,
    k_inv: Matrix3<f64>,
    undistorter: Option<Undistorter>,
    detector: Detector,
    freak: Freak,
    reference: Option<Reference>,
    previous: Option<Reference>,
    pose: Option<VehiclePose>,
    last_stamp: Option<u64>,
    degraded_run: u32,
    frame_index: u64,
    buf: Vec<u8>,
    /// Tracking: the pyramid of the tracks' template, the keyframe's (so a
    /// track's error does not random-walk from frame to frame) or, with
    /// `keyframe_template` off, the previous frame's.
    key_pyramid: Option<Pyramid>,
    /// Tracking: image motion last frame → this frame, the prediction for
    /// the next (constant velocity in the image).
    step_motion: Matrix3<f64>,
    /// A new keyframe whose feature detection waits for [`VisualOdometry::finish_reference`].
    pending: Option<PendingReference>,
    /// Fusion with [`ReferenceAnchor::Keyframe`]: the last frame's pose as
    /// measured against its reference (the VO's) and as fused.
    fusion_state: Option<(VehiclePose, VehiclePose)>,
}

fn pts(kps: &[Keypoint], idx: impl Iterator<Item = usize>) -> Vec<Point2<f64>> {
    idx.map(|i| Point2::new(kps[i].x as f64, kps[i].y as f64)).collect()
}

impl VisualOdometry {
    pub fn new(config: VoConfig, camera: CameraModel) -> Result<Self, VoError> {
        camera.validate()?;
        config.mounting.validate()?;
        if let Some(z) = config.initial_altitude_m
            && !(z.is_finite() && z > 0.0)
        {
            return Err(VoError::InvalidInput(format!("initial altitude {z} must be > 0")));
        }
        let k = camera.k();
        let k_inv = k.try_inverse().ok_or_else(|| VoError::InvalidInput("singular intrinsic matrix".into()))?;
        let undistorter = if config.undistort && camera.is_distorted() { Some(Undistorter::new(&camera)?) } else { None };
        let detector = Detector::new(config.detector)?;
        Ok(Self {
            config,
            camera,
            k,
            k_inv,
            undistorter,
            detector,
            freak: Freak::new(),
            reference: None,
            previous: None,
            pose: None,
            last_stamp: None,
            degraded_run: 0,
            frame_index: 0,
            buf: Vec::new(),
            key_pyramid: None,
            step_motion: Matrix3::identity(),
            pending: None,
            fusion_state: None,
        })
    }

    pub fn config(&self) -> &VoConfig {
        &self.config
    }
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }
    /// The current pose estimate, once initialised.
    pub fn pose(&self) -> Option<VehiclePose> {
        self.pose
    }

    /// Sets ζ of Eq. 3.17 for the next initialisation (e.g. from a pattern,
    /// Eq. 3.18, via [`crate::homography::altitude_from_pattern`]).
    pub fn set_initial_altitude(&mut self, zeta_m: f64) -> Result<(), VoError> {
        if !(zeta_m.is_finite() && zeta_m > 0.0) {
            return Err(VoError::InvalidInput(format!("altitude {zeta_m} must be > 0")));
        }
        self.config.initial_altitude_m = Some(zeta_m);
        Ok(())
    }

    /// Forgets the references and holds `pose`: the next good frame initialises from it, as
    /// after `Lost` (Eq. 3.17 with the held pose; measured altitude and, fused, the IMU
    /// attitude when there are). A restarted service resumes this way from its last pose.
    pub fn resume_from(&mut self, pose: VehiclePose) {
        self.reset();
        self.pose = Some(pose);
    }

    /// Forgets everything: the next frame initialises at `(0, 0, −ζ)`.
    pub fn reset(&mut self) {
        self.reference = None;
        self.previous = None;
        self.pose = None;
        self.last_stamp = None;
        self.degraded_run = 0;
        self.key_pyramid = None;
        self.step_motion = Matrix3::identity();
        self.pending = None;
        self.fusion_state = None;
    }

    fn hold(&mut self, stamp_ns: u64, reason: DegradeReason, quality: Quality) -> VoEstimate {
        self.degraded_run = self.degraded_run.saturating_add(1);
        let lost = self.pose.is_none() || self.degraded_run >= self.config.checks.lost_after;
        if lost && self.pose.is_some() {
            // Re-initialise from the held pose at the next good frame.
            self.reference = None;
            self.previous = None;
            self.key_pyramid = None;
            self.step_motion = Matrix3::identity();
            self.fusion_state = None;
        }
        let p = self.pose.unwrap_or(VehiclePose { position: Vector3::zeros(), r_bw: Matrix3::identity() });
        VoEstimate {
            stamp_ns,
            position_ned: p.position.into(),
            attitude: p.euler(),
            velocity_body: [0.0; 3],
            quality,
            status: if lost { VoStatus::Lost } else { VoStatus::Degraded },
            reason: Some(reason),
            new_reference: false,
            tracking_fell_back: false,
        }
    }

    /// One step of Algorithm 1 on an 8-bit gray frame.
    ///
    /// Errors only for bad input (buffer size, frame size different from the
    /// camera's) or OpenCV failures; unusable frames are not errors but
    /// `Degraded` estimates.
    pub fn process(&mut self, frame: &GrayImage<'_>, stamp_ns: u64, aux: &AuxMeasurements) -> Result<VoEstimate, VoError> {
        let e = self.process_frame(frame, stamp_ns, aux, false)?;
        self.finish_reference()?;
        Ok(e)
    }

    /// As [`VisualOdometry::process`], but when this frame becomes the new keyframe of the
    /// tracking configurations, its feature detection (the slow part of such a frame) is left
    /// for [`VisualOdometry::finish_reference`]: the estimate can be published first, and the
    /// keyframe is finished in the time before the next frame. The estimates are the same as
    /// `process`'s; a pending keyframe is finished at the next frame's start at the latest.
    pub fn process_deferring(&mut self, frame: &GrayImage<'_>, stamp_ns: u64, aux: &AuxMeasurements) -> Result<VoEstimate, VoError> {
        self.process_frame(frame, stamp_ns, aux, true)
    }

    /// Detects and describes the features of a keyframe left pending by
    /// [`VisualOdometry::process_deferring`] and makes it the reference. True when there was one.
    pub fn finish_reference(&mut self) -> Result<bool, VoError> {
        let Some(p) = self.pending.take() else { return Ok(false) };
        let img = GrayImage { data: &p.data, width: p.width, height: p.height, stride: p.width };
        let features = detect_describe(&mut self.detector, &self.freak, &p.mat, &img)?;
        self.set_keyframe(features, p.h_world);
        self.key_pyramid = p.pyramid;
        Ok(true)
    }

    /// Makes `features` (with ʳH_w `h_world`) the reference, its strongest keypoints the tracks.
    fn set_keyframe(&mut self, features: Features, h_world: Matrix3<f64>) {
        let tracks = features.keypoints.iter().enumerate().take(self.config.tracking.max_tracks).map(|(i, k)| (i, Point2::new(k.x, k.y))).collect();
        self.reference = Some(Reference { features, h_world, first_inliers: None, tracks, h_last: Matrix3::identity() });
        self.previous = None;
    }

    fn process_frame(&mut self, frame: &GrayImage<'_>, stamp_ns: u64, aux: &AuxMeasurements, defer: bool) -> Result<VoEstimate, VoError> {
        self.finish_reference()?;
        frame.validate()?;
        if frame.width != self.camera.width as usize || frame.height != self.camera.height as usize {
            return Err(VoError::InvalidInput(format!(
                "frame {}×{} but camera {}×{}",
                frame.width, frame.height, self.camera.width, self.camera.height
            )));
        }
        if let Some(a) = aux.altitude_m
            && !(a.is_finite())
        {
            return Err(VoError::InvalidInput("altitude measurement is not finite".into()));
        }
        self.frame_index += 1;
        let mut quality = Quality::default();

        if aux.on_ground && self.pose.is_some() {
            return Ok(self.hold(stamp_ns, DegradeReason::OnGround, quality));
        }
        // Frame checks (black / textureless / blurred).
        if let Some(d) = check_frame(&frame_stats(frame), &self.config.frame_checks) {
            return Ok(self.hold(stamp_ns, DegradeReason::Frame(d), quality));
        }

        // CorrectIllumin (Eq. 3.1-3.2) and ImageUndistortion.
        let mut buf = std::mem::take(&mut self.buf);
        if self.config.illumination {
            correct_illumination(frame.data, frame.width, frame.height, frame.stride, self.config.gamma, &mut buf);
        } else {
            buf.clear();
            for row in frame.data.chunks(frame.stride).take(frame.height) {
                buf.extend_from_slice(&row[..frame.width]);
            }
        }
        let (w, h) = (frame.width, frame.height);
        let mut mat = mat_from_gray(&GrayImage { data: &buf, width: w, height: h, stride: w })?;
        if let Some(u) = &self.undistorter {
            let mut und = Mat::default();
            u.undistort(&mat, &mut und)?;
            mat = und;
        }
        self.buf = buf;
        let data = mat.data_bytes()?.to_vec();
        let img = GrayImage { data: &data, width: w, height: h, stride: w };
        let result = self.step(&mat, &img, stamp_ns, aux, &mut quality, defer);
        result.map(|r| r.unwrap_or_else(|reason| self.hold(stamp_ns, reason, quality)))
    }

    fn initial_pose(&self, aux: &AuxMeasurements) -> Option<VehiclePose> {
        let fused = self.config.fusion.enabled;
        match self.pose {
            None => {
                let zeta = aux.altitude_m.filter(|a| *a > 0.0).or(self.config.initial_altitude_m)?;
                let att = if fused { aux.attitude.unwrap_or_default() } else { Euler::default() };
                // The seed's ⁰H_w: level camera, yaw 0 (the world x axis is
                // the initial heading); with fusion the IMU's attitude.
                Some(VehiclePose::from_euler(Vector3::new(0.0, 0.0, -zeta), &att))
            }
            Some(p) => {
                // Re-initialisation after `Lost`: held position, measured
                // altitude when there is one.
                let mut q = p;
                if let Some(a) = aux.altitude_m.filter(|a| *a > 0.0) {
                    q.position.z = -a;
                }
                if fused && let Some(att) = aux.attitude {
                    q.r_bw = rotation_from_euler(&att);
                }
                Some(q)
            }
        }
    }

    fn step(&mut self, mat: &Mat, img: &GrayImage<'_>, stamp_ns: u64, aux: &AuxMeasurements, quality: &mut Quality, defer: bool) -> Result<Result<VoEstimate, DegradeReason>, VoError> {
        let tracking = self.config.tracking.enabled && self.config.keyframe.enabled;
        let mut pyramid = if tracking { Some(Pyramid::new(img, self.config.tracking.tracker.levels)) } else { None };

        // Initialisation: ⁰H_w (Eq. 3.17) on the first usable frame.
        if self.reference.is_none() {
            let Some(pose) = self.initial_pose(aux) else { return Ok(Err(DegradeReason::NoAltitude)) };
            let features = detect_describe(&mut self.detector, &self.freak, mat, img)?;
            quality.features = features.keypoints.len() as u32;
            if features.keypoints.len() < self.config.checks.min_inliers {
                return Ok(Err(DegradeReason::TooFewFeatures));
            }
            let h_world = world_to_frame_homography(&self.k, &self.config.mounting, &pose);
            self.set_keyframe(features, h_world);
            self.key_pyramid = pyramid;
            self.step_motion = Matrix3::identity();
            self.pose = Some(pose);
            self.fusion_state = Some((pose, pose));
            self.last_stamp = Some(stamp_ns);
            self.degraded_run = 0;
            return Ok(Ok(VoEstimate {
                stamp_ns,
                position_ned: pose.position.into(),
                attitude: pose.euler(),
                velocity_body: [0.0; 3],
                quality: *quality,
                status: VoStatus::Ok,
                reason: None,
                new_reference: true,
                tracking_fell_back: false,
            }));
        }

        // Frame-to-reference homography.
        let mut cur_features: Option<Features> = None;
        let mut used_previous = false;
        let mut tracking_fell_back = false;
        let fit = if tracking {
            let fit = self.fit_tracked(pyramid.as_ref().unwrap(), quality);
            match fit {
                Ok(f) => Ok(f),
                Err(e) => {
                    // Tracking failed: fall back to detection and matching
                    // against the keyframe.
                    let f = detect_describe(&mut self.detector, &self.freak, mat, img)?;
                    let r = self.fit_matched(self.reference.as_ref().unwrap(), &f, quality).map_err(|_| e);
                    cur_features = Some(f);
                    tracking_fell_back = true;
                    r
                }
            }
        } else {
            let f = detect_describe(&mut self.detector, &self.freak, mat, img)?;
            quality.features = f.keypoints.len() as u32;
            let mut r = self.fit_matched(self.reference.as_ref().unwrap(), &f, quality);
            if r.is_err()
                && let Some(prev) = &self.previous
            {
                // Keyframe lost: the last good frame is the fallback.
                if let Ok(fp) = self.fit_matched(prev, &f, quality) {
                    r = Ok(fp);
                    used_previous = true;
                }
            }
            cur_features = Some(f);
            r
        };
        let fit = match fit {
            Ok(f) => f,
            Err(reason) => return Ok(Err(reason)),
        };
        quality.matches = fit.matches as u32;
        quality.inliers = fit.inliers as u32;
        quality.reprojection_error_px = fit.rms;
        quality.features = fit.features as u32;

        // Eq. 3.19 chaining and Eq. 3.20-3.24 decomposition.
        let base = if used_previous { self.previous.as_ref().unwrap() } else { self.reference.as_ref().unwrap() };
        let h_world = chain(&fit.h, &base.h_world);
        let Ok(mut pose) = vehicle_pose_from_homography(&self.k_inv, &self.config.mounting, &h_world) else {
            return Ok(Err(DegradeReason::DegenerateHomography));
        };
        let last = self.pose.unwrap();
        let dt = self.last_stamp.map(|t| stamp_ns.saturating_sub(t) as f64 * 1e-9).unwrap_or(0.0);
        // Never a jump: a move faster than the vehicle can fly is a bad fit.
        let slack_dt = dt.max(0.02) + 0.05 * self.degraded_run as f64 * dt.max(0.02);
        let dp = (pose.position - last.position).norm();
        let da = (pose.r_bw * last.r_bw.transpose()).trace().clamp(-1.0, 3.0);
        let dang = ((da - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
        if dp > self.config.checks.max_speed_mps * slack_dt + 0.05 || dang > self.config.checks.max_rate_rps * slack_dt + 0.02 || pose.altitude() <= 0.0 {
            return Ok(Err(DegradeReason::PoseJump));
        }

        // Fusion (beyond the seed).
        let raw = pose;
        let mut h_world = h_world;
        if self.config.fusion.enabled {
            let fp = &self.config.fusion;
            let mut changed = false;
            // What the image fixes best is the ground point on the optical
            // axis; tilt trades against translation (a pitch error δθ of
            // the decomposition comes with a position error ≈ ζ δθ). So the
            // correction keeps that point and moves the camera along the
            // corrected axis: correcting the tilt then also corrects the
            // position error that came with it.
            let centre = if fp.point_from_map {
                let pp = Point2::new(self.camera.cx, self.camera.cy);
                h_world.try_inverse().and_then(|hi| transfer(&hi, &pp)).map(|q| Vector3::new(q.x, q.y, 0.0))
            } else {
                optical_axis_ground_point(&pose, &self.config.mounting)
            };
            if fp.reference_anchor == ReferenceAnchor::Keyframe
                && let Some((raw_prev, fused_prev)) = self.fusion_state
            {
                // The VO's motion since the last frame, applied to the last
                // fused pose: attitude and altitude corrections persist from
                // frame to frame although the reference is not re-anchored.
                // (A frame matched against the previous frame, whose
                // homography is the fused one, moved from the fused pose.)
                let from = if used_previous { fused_prev } else { raw_prev };
                pose.r_bw = pose.r_bw * from.r_bw.transpose() * fused_prev.r_bw;
                pose.position.z = fused_prev.position.z + (pose.position.z - from.position.z);
                changed = true;
            }
            if let Some(att) = aux.attitude {
                let e = pose.euler();
                let blend = |v: f64, m: f64, w: f64| wrap_pi(v + w * wrap_pi(m - v));
                let fused = Euler::new(blend(e.roll, att.roll, fp.attitude_weight), blend(e.pitch, att.pitch, fp.attitude_weight), blend(e.yaw, att.yaw, fp.yaw_weight));
                pose.r_bw = rotation_from_euler(&fused);
                changed = true;
            }
            if let Some(a) = aux.altitude_m.filter(|a| *a > 0.0) {
                pose.position.z += fp.altitude_weight * (-a - pose.position.z);
                changed = true;
            }
            if changed && fp.keep_axis_point
                && let Some(g) = centre
            {
                place_on_optical_axis(&mut pose, &self.config.mounting, &g);
            }
            if changed {
                // Re-anchor the chain on the fused pose (Eq. 3.16) ...
                h_world = world_to_frame_homography(&self.k, &self.config.mounting, &pose);
                // ... and the reference it was chained from, so the next
                // frames matched against it inherit the correction:
                // ʳH_w = (ⁱH_r)⁻¹ ⁱH_w.
                if fp.reference_anchor == ReferenceAnchor::Latest
                    && let Some(inv) = fit.h.try_inverse()
                {
                    let base = if used_previous { self.previous.as_mut() } else { self.reference.as_mut() };
                    if let Some(b) = base {
                        b.h_world = chain(&inv, &h_world);
                    }
                }
            }
        }

        let v = body_velocity(&last.position, &pose.position, &pose.r_bw, dt);
        self.pose = Some(pose);
        self.last_stamp = Some(stamp_ns);
        self.degraded_run = 0;

        // Reference update.
        let mut new_reference = false;
        if self.config.keyframe.enabled {
            let kf = &self.config.keyframe;
            let overlap = self.overlap(&fit.h);
            let first = *self.reference.as_mut().unwrap().first_inliers.get_or_insert(fit.inliers);
            let refresh = used_previous
                || tracking_fell_back
                || fit.inliers < kf.min_inliers
                || (fit.inliers as f64) < kf.min_inlier_fraction * first as f64
                || overlap < kf.min_overlap
                || self.centre_area_scale(&fit.h).is_none_or(|a| !(1.0 / (kf.max_scale * kf.max_scale)..=kf.max_scale * kf.max_scale).contains(&a));
            if refresh && cur_features.is_none() && tracking && self.config.tracking.keyframe_template {
                // Tracked frame: its detection is the keyframe's only extra work, done now or
                // (`defer`) after the estimate has gone out.
                new_reference = true;
                self.pending = Some(PendingReference { mat: mat.try_clone()?, data: img.data.to_vec(), width: img.width, height: img.height, h_world, pyramid: pyramid.take() });
                if !defer {
                    self.finish_reference()?;
                }
            } else if refresh {
                let features = match cur_features.take() {
                    Some(f) => f,
                    None => detect_describe(&mut self.detector, &self.freak, mat, img)?,
                };
                self.set_keyframe(features, h_world);
                new_reference = true;
                if tracking_fell_back {
                    // The motion prediction came from the frames tracking lost, and only a
                    // tracked frame renews it: kept, it would put every next guess where the
                    // tracks are not, and every frame would fall back again (at 3-4 × the
                    // time of a tracked frame, for the rest of the flight).
                    self.step_motion = Matrix3::identity();
                }
            } else if let Some(f) = cur_features.take() {
                self.previous = Some(Reference { features: f, h_world, first_inliers: None, tracks: Vec::new(), h_last: Matrix3::identity() });
            }
        } else {
            // Seed: F_{i−1} ← F_i.
            let features = cur_features.take().unwrap_or_default();
            self.reference = Some(Reference { features, h_world, first_inliers: None, tracks: Vec::new(), h_last: Matrix3::identity() });
            new_reference = true;
        }
        // A new reference is anchored on the fused pose: the next frame moves from it.
        self.fusion_state = Some((if new_reference { pose } else { raw }, pose));
        if tracking && pyramid.is_some() && (new_reference || !self.config.tracking.keyframe_template) {
            self.key_pyramid = pyramid;
        }
        let e = pose.euler();
        Ok(Ok(VoEstimate {
            stamp_ns,
            position_ned: pose.position.into(),
            attitude: e,
            velocity_body: v.into(),
            quality: *quality,
            status: VoStatus::Ok,
            reason: None,
            new_reference,
            tracking_fell_back,
        }))
    }

    /// Fraction of a grid over the reference image that `h` maps inside the
    /// current image (the overlap of the keyframe rule).
    fn overlap(&self, h: &Matrix3<f64>) -> f64 {
        let (w, hh) = (self.camera.width as f64, self.camera.height as f64);
        let mut inside = 0;
        let n = 10;
        for i in 0..n {
            for j in 0..n {
                let p = Point2::new((i as f64 + 0.5) * w / n as f64, (j as f64 + 0.5) * hh / n as f64);
                if let Some(q) = transfer(h, &p)
                    && q.x >= 0.0
                    && q.y >= 0.0
                    && q.x < w
                    && q.y < hh
                {
                    inside += 1;
                }
            }
        }
        inside as f64 / (n * n) as f64
    }

    /// The fewest inliers of `n` correspondences [`Self::check_fit`] accepts: RANSAC need not
    /// look for models with fewer ([`ransac_homography_for`]).
    fn useful_inliers(&self, n: usize) -> usize {
        let c = &self.config.checks;
        c.min_inliers.max((c.min_inlier_ratio * n as f64).ceil() as usize)
    }

    fn check_fit(&self, h: &Matrix3<f64>, n: usize, inliers: usize, rms: f64) -> Result<(), DegradeReason> {
        let c = &self.config.checks;
        if inliers < c.min_inliers || (inliers as f64) < c.min_inlier_ratio * n as f64 {
            return Err(DegradeReason::TooFewInliers);
        }
        if rms > c.max_rms_px {
            return Err(DegradeReason::ReprojectionError);
        }
        // Degenerate homography: local area scale at the image centre must
        // be a plausible change of altitude / tilt, not a fold or collapse.
        let s2 = c.max_scale_change * c.max_scale_change;
        if !self.centre_area_scale(h).is_some_and(|det| det > 1.0 / s2 && det < s2) {
            return Err(DegradeReason::DegenerateHomography);
        }
        Ok(())
    }

    /// The local area scale of `h` at the image centre (the Jacobian's determinant), `None`
    /// when it is not finite.
    fn centre_area_scale(&self, h: &Matrix3<f64>) -> Option<f64> {
        let (cx, cy) = (self.camera.cx, self.camera.cy);
        let w = h[(2, 0)] * cx + h[(2, 1)] * cy + h[(2, 2)];
        let det = h.determinant() / w.powi(3);
        det.is_finite().then_some(det)
    }

    fn fit_matched(&self, reference: &Reference, cur: &Features, quality: &mut Quality) -> Result<StepFit, DegradeReason> {
        if cur.keypoints.len() < self.config.checks.min_inliers {
            return Err(DegradeReason::TooFewFeatures);
        }
        let m = match_symmetric(&reference.features.descriptors, &cur.descriptors, &self.config.matching);
        quality.matches = m.len() as u32;
        if m.len() < self.config.checks.min_inliers {
            return Err(DegradeReason::TooFewMatches);
        }
        let from = pts(&reference.features.keypoints, m.iter().map(|x| x.query));
        let to = pts(&cur.keypoints, m.iter().map(|x| x.train));
        let mut rp = self.config.ransac;
        rp.seed = rp.seed.wrapping_add(self.frame_index);
        let r = ransac_homography_for(&from, &to, &rp, self.useful_inliers(m.len())).map_err(|_| DegradeReason::TooFewInliers)?;
        quality.inliers = r.inlier_count as u32;
        quality.reprojection_error_px = r.rms_error_px;
        self.check_fit(&r.h, m.len(), r.inlier_count, r.rms_error_px)?;
        Ok(StepFit { h: r.h, matches: m.len(), inliers: r.inlier_count, rms: r.rms_error_px, features: cur.keypoints.len() })
    }

    fn fit_tracked(&mut self, pyr: &Pyramid, quality: &mut Quality) -> Result<StepFit, DegradeReason> {
        let Some(key) = self.key_pyramid.as_ref() else { return Err(DegradeReason::TooFewMatches) };
        let reference = self.reference.as_ref().unwrap();
        // Keyframe → this frame directly (template = keyframe), starting
        // from the last position moved by the last frame-to-frame motion.
        let key_pts: Vec<Point2<f32>> = if self.config.tracking.keyframe_template {
            reference.tracks.iter().map(|t| reference.features.keypoints[t.0]).map(|k| Point2::new(k.x, k.y)).collect()
        } else {
            reference.tracks.iter().map(|t| t.1).collect()
        };
        let guesses: Vec<Point2<f32>> = reference
            .tracks
            .iter()
            .map(|t| transfer(&self.step_motion, &Point2::new(t.1.x as f64, t.1.y as f64)).map_or(t.1, |q| Point2::new(q.x as f32, q.y as f32)))
            .collect();
        // The predicted keyframe → frame homography's local warp per track.
        let warps: Option<Vec<Warp>> = (self.config.tracking.warp_window && self.config.tracking.keyframe_template).then(|| {
            let hp = self.step_motion * reference.h_last;
            key_pts.iter().map(|k| homography_jacobian(&hp, k.x as f64, k.y as f64)).collect()
        });
        let tracked = track_points_warped(key, pyr, &key_pts, Some(&guesses), warps.as_deref(), &self.config.tracking.tracker);
        let mut kept = Vec::with_capacity(tracked.len());
        for (t, p) in reference.tracks.iter().zip(tracked) {
            if let Some(p) = p {
                kept.push((t.0, p));
            }
        }
        let n = kept.len();
        quality.matches = n as u32;
        quality.features = n as u32;
        if n < self.config.checks.min_inliers {
            return Err(DegradeReason::TooFewMatches);
        }
        let from = pts(&reference.features.keypoints, kept.iter().map(|t| t.0));
        let to: Vec<Point2<f64>> = kept.iter().map(|t| Point2::new(t.1.x as f64, t.1.y as f64)).collect();
        let mut rp = self.config.ransac;
        rp.seed = rp.seed.wrapping_add(self.frame_index);
        let r = ransac_homography_for(&from, &to, &rp, self.useful_inliers(n)).map_err(|_| DegradeReason::TooFewInliers)?;
        quality.inliers = r.inlier_count as u32;
        quality.reprojection_error_px = r.rms_error_px;
        self.check_fit(&r.h, n, r.inlier_count, r.rms_error_px)?;
        // Commit; drop the tracks RANSAC rejected: they drifted or hit a
        // non-planar point, and would only slow the next frames.
        let reference = self.reference.as_mut().unwrap();
        reference.tracks = kept.into_iter().zip(&r.inliers).filter(|(_, i)| **i).map(|(t, _)| t).collect();
        if let Some(inv) = reference.h_last.try_inverse() {
            self.step_motion = r.h * inv;
        }
        reference.h_last = r.h;
        Ok(StepFit { h: r.h, matches: n, inliers: r.inlier_count, rms: r.rms_error_px, features: n })
    }
}

/// The Jacobian of `h` at (x, y): how offsets around the point map, as a
/// [`Warp`]; identity when `h` is singular there.
fn homography_jacobian(h: &Matrix3<f64>, x: f64, y: f64) -> Warp {
    let w = h[(2, 0)] * x + h[(2, 1)] * y + h[(2, 2)];
    if w.abs() < 1e-9 {
        return [1.0, 0.0, 0.0, 1.0];
    }
    let u = (h[(0, 0)] * x + h[(0, 1)] * y + h[(0, 2)]) / w;
    let v = (h[(1, 0)] * x + h[(1, 1)] * y + h[(1, 2)]) / w;
    let j = [(h[(0, 0)] - u * h[(2, 0)]) / w, (h[(0, 1)] - u * h[(2, 1)]) / w, (h[(1, 0)] - v * h[(2, 0)]) / w, (h[(1, 1)] - v * h[(2, 1)]) / w];
    if j.iter().all(|a| a.is_finite()) { j.map(|a| a as f32) } else { [1.0, 0.0, 0.0, 1.0] }
}

// The service moves the estimator into its worker thread.
const _: fn() = || {
    fn send<T: Send>() {}
    send::<VisualOdometry>();
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_round_trips_through_json_and_fills_defaults() {
        let c = VoConfig::fused();
        let j = serde_json::to_string(&c).unwrap();
        let back: VoConfig = serde_json::from_str(&j).unwrap();
        assert_eq!(back, c);
        // A partial config takes the seed's defaults for the rest.
        let p: VoConfig = serde_json::from_str(r#"{"keyframe": {"enabled": true}, "matching": {"ratio": 0.7}}"#).unwrap();
        assert!(p.keyframe.enabled && !p.fusion.enabled);
        assert_eq!(p.matching.ratio, 0.7);
        assert_eq!(p.ransac, RansacParams::default());
    }

    #[test]
    fn homography_jacobian_is_the_local_linear_map() {
        let h = Matrix3::new(1.1, -0.2, 5.0, 0.15, 0.95, -3.0, 1e-4, -2e-4, 1.0);
        let (x, y) = (120.0, 80.0);
        let j = homography_jacobian(&h, x, y);
        let at = |x: f64, y: f64| transfer(&h, &Point2::new(x, y)).unwrap();
        let (p, px, py) = (at(x, y), at(x + 1e-3, y), at(x, y + 1e-3));
        for (a, b) in [(j[0], (px.x - p.x) / 1e-3), (j[1], (py.x - p.x) / 1e-3), (j[2], (px.y - p.y) / 1e-3), (j[3], (py.y - p.y) / 1e-3)] {
            assert!((a as f64 - b).abs() < 1e-4, "{a} vs {b}");
        }
        assert_eq!(homography_jacobian(&Matrix3::identity(), 3.0, 4.0), [1.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn rejects_bad_construction_input() {
        let cam = CameraModel::from_hfov(64, 48, 1.0).unwrap();
        let mut c = VoConfig::seed();
        c.initial_altitude_m = Some(-1.0);
        assert!(VisualOdometry::new(c, cam.clone()).is_err());
        let mut c = VoConfig::seed();
        c.mounting.camera_from_body = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
        assert!(VisualOdometry::new(c, cam).is_err());
    }
}
