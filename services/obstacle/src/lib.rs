//! # vnav-obstacle: monocular obstacle detection by size expansion (Ch. 4)
//!
//! The seed's Algorithm 3 on the frontal camera: the 62° diagonal ROI of the
//! 92° image (Fig. 4.4, [`roi`]), SIFT keypoints and descriptors, brute-force
//! matching with the distance-ratio filter (Algorithm 4, Eq. 4.1,
//! [`features`]), the growing matches (Eq. 4.2), their convex hulls (Eq.
//! 4.3) and shoelace areas (Eq. 4.4), ratio(mkp) and ratio(C) (Eq. 4.5-4.6),
//! the collision state (Eq. 4.7), the outer points and collision-free zones
//! (Eq. 4.8-4.9) and "very close" (Sec. 5.3) ([`expansion`]), run frame by
//! frame by [`ObstacleDetector::process`] ([`detector`]). Pure computation:
//! frames in, [`Detection`]s out, no I/O.
//!
//! ## Two rules
//!
//! [`Rule::Seed`] is the algorithm as written: frames 120 ms apart, every
//! growing match in the hull, the plain mean of Eq. 4.5, thresholds 1.2/1.7
//! (very close 1.5/2). Its thresholds only hold at the seed's speed: a
//! surface expanding by `s` over `Δt` at closing speed `v` is
//! `Z = v·Δt/(s − 1)` away, and ratio(C) = s² ≥ 1.7 at 120 ms means
//! `Z ≤ 0.39·v`: at 0.5-1 m/s it fires at 20-40 cm, too late.
//!
//! [`Rule::SpeedAdaptive`] (default) keeps Eq. 4.7 and changes three things:
//! - **Interval from the speed.** `Δt = D·(√1.7 − 1)/v` with the detection
//!   distance `D` = 1.0 m, clamped to 0.05-1 s, so 1.2/1.7 mean "the obstacle is
//!   at D" at any speed, i.e. a time to contact of `D/v`. Frames are kept in
//!   a ring by time stamp; the one whose age is nearest `Δt` (at least
//!   0.75·Δt) is the reference, and the thresholds are re-derived for its
//!   real age (`s_th − 1 = v·age/D`, ratio(mkp)'s threshold scaled by the
//!   same excess), so frame timing jitter does not bias the decision. The
//!   very-close thresholds are derived the same way for 0.5 m (Sec. 5.3: "less
//!   than 50 cm").
//! - **One approaching surface.** A sequential RANSAC ([`surface`]) fits
//!   `p₂ = s·p₁ + t` (one scale about a common focus of expansion, plus the
//!   shift of a small camera rotation) with sizes agreeing with `s`; the
//!   background comes out as its own model near `s = 1`, wrong matches fit
//!   no model. The fastest-expanding model with ≥ 8 points is the obstacle;
//!   Eq. 4.2 and the hulls use only its points.
//! - **Robust statistics.** Eq. 4.5 is a 20 % trimmed mean.
//! - **On a collision course** (`path_gate`). The seed decides from the area
//!   ratio "and the position of the UAV" (Sec. 4.1); an obstacle the vehicle
//!   will hit expands about the point it will hit, so the surface's focus of
//!   expansion must lie within its points' box grown by the vehicle's half
//!   size (0.26 × 0.065 m, the controller's `uav_width_m` / `uav_height_m`)
//!   seen at the detection distance, plus 15 px for the FOE's noise. The
//!   fastest-expanding surface that passes is the obstacle. A tree crown the
//!   vehicle passes under, an object passing beside, a near object sliding
//!   across the view in sideways flight expand about a point off them.
//! - **Through the lens** (`undistort`). The keypoints are
//!   undistorted with the calibration's distortion coefficients before the
//!   surface fit, Eq. 4.2-4.7 and the path gate ([`lens`]): the barrel lens
//!   hid 4-8 % of the expansion excess, so Eq. 4.7 fired at about 0.9 of the
//!   detection distance (flight: first detection median 0.87-0.93 m instead
//!   of 1 m), and late enough to miss a wall whose rendered texture runs out
//!   at 0.6 m. Reported hulls and free zones stay in image pixels.
//! - **A second reference** (`second_reference_factor` 1.5). When the frame
//!   at the wanted interval did not fire but its surface expanded by at
//!   least half the needed excess, the frame 1.5 ×
//!   as old is compared too, with thresholds for its age (the same distance):
//!   an independent second chance when the first reference was poor.
//!
//! The benchmark figures (`vnav bench obstacle`) are in `services/bench/results/README.md`.
//!
//! Both rules equalise the ROI with CLAHE (clip limit 2, 4 × 2 tiles) before
//! SIFT ([`FeatureParams::clahe_clip`], 0 turns it off). SIFT's contrast
//! threshold is absolute, so an obstacle whose face is in its own shadow
//! (outdoors with the sun behind it) or dark against a bright sky kept too few
//! matched keypoints for a surface of ≥ 8 points: in `vnav bench obstacle`
//! (120 encounters, seed 1) the detection rate went from 88.0 % to 98.1 %,
//! outdoor hover approaches from 50 % to 83-100 % per type, with the
//! textureless walls still all "cannot see" (the clip limit bounds the gain,
//! and so the noise amplification, on flat surfaces), for about 0.5 ms a frame.
//! The full runs with these rules are in `services/bench/results/README.md`.
//!
//! ## Decisions where the seed is silent
//!
//! - Speed: the caller passes the vehicle's speed along the camera axis
//!   (from `vehicle/state` or `vo/pose`). Unknown, or below 0.2 m/s (hover:
//!   the seed's second scenario, the obstacle moves at a speed we cannot
//!   measure), the interval assumes a 1 m/s approach
//!   ([`Detection::speed_assumed`]); [`Detection::time_to_contact_s`] needs no
//!   speed at all and is reported always.
//! - "Cannot see": fewer than 15 keypoints in either frame's ROI or fewer
//!   than 8 ratio-filtered matches (textureless wall, darkness, motion blur, a
//!   scene change) sets [`Detection::cannot_see`] instead of reporting "no
//!   obstacle", so the controller can slow down.
//! - Outer points and free zones are reported whenever the current hull has
//!   ≥ 3 vertices (for display); act on them only when `detected`. Zone
//!   sizes are measured to the ROI's edges (Eq. 4.9's 0 and `ROI_w`, `ROI_h`),
//!   rectangles are in full-image pixels; a hull overflowing the ROI gives
//!   zero-size zones on that side.
//! - A time stamp not after the previous one (a replay restarting) empties
//!   the ring; so does [`ObstacleDetector::reset`].
//! - Eq. 4.1's ratio, measured on noisy (σ = 3) approach pairs with a known
//!   transform (two photographs, scale 1.15 and 1.3): 0.28 (the seed) keeps
//!   40 matches per pair, 0.6 % wrong; 0.5: 61, 3.3 %; 0.6: 71, 5.7 %; 0.7:
//!   78, 6.1 %; 0.8: 82, 8.5 %; 0.9: 91, 14 %. Correct matches grow little
//!   past 0.7 while wrong ones keep growing; the surface fit rejects the
//!   wrong ones and more correct matches cover more of the obstacle, so the
//!   default is 0.7, the knee
//!   (`cargo test --release -p vnav-obstacle --test measure -- --ignored --nocapture`).
//!   Mutual best matches are required (the seed's `MatchSymKeypoints`).
//!
//! ## Speed
//!
//! OpenCV's SIFT doubles its input, so its cost follows the pixels: the ROI
//! (34 % of the image) is resized by 0.5 before SIFT (the doubling brings it
//! back to native resolution; positions and sizes are mapped back to full
//! image pixels), at most 400 features, and each frame is detected once and
//! matched from the ring. Release build, one thread
//! (`opencv::core::set_num_threads(1)`, which the service should call: the
//! ≤ 10 ms target is per core), 640×360, CPU time per `process` call on a
//! machine shared with other builds (plain SIFT on a 640×480 frame measured
//! 44-56 ms there against 37-39 ms idle): median 7.9-8.8 ms, p99 14-18 ms;
//! the same with the whole image 25 ms, with the ROI at full resolution
//! 28-35 ms. On rendered approaches (two photographs over a brick wall, σ = 3
//! noise, 0.5/1/2 m/s, centred and off-centre) the default rule first fires
//! at 0.93-1.00 m in 12 of 12, the distance from the expansion has a median
//! error of 0.8 % below 2 m; the seed's rule at 120 ms fires at 0.43-0.73 m
//! at 1-2 m/s and never at 0.5 m/s. No alarm in 4 × 10 s of negatives
//! (hover, sideways, forward towards a wall 5 m away, an obstacle passing).
//!
//! OpenCV's thread count is process-wide, so the library does not set it.

pub mod calibration;
pub mod detector;
pub mod expansion;
pub mod features;
pub mod lens;
pub mod roi;
pub mod surface;

pub use calibration::intrinsics_from_yaml;
pub use detector::{Detection, ObstacleConfig, ObstacleDetector, Rule};
pub use expansion::{FreeZones, KeypointMatch, OuterPoints, Point2, Rect, SizedPoint, Thresholds};
pub use features::{FeatureParams, FrameFeatures, MatchParams};
pub use roi::{CameraIntrinsics, Roi};
pub use surface::SurfaceParams;

/// Errors for bad input.
#[derive(Debug, thiserror::Error)]
pub enum ObstacleError {
    #[error("invalid input: {0}")]
    InvalidInput(String),
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
}
