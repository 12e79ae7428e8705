//! The obstacle detector (Algorithm 3): one frame in, one collision state
//! out, comparing the frame with a past frame a chosen interval older.
//!
//! Each frame's ROI is detected and described once and kept in a small ring
//! (by time stamp); a frame is compared with the ring entry whose age is
//! closest to the wanted interval. The interval is the seed's fixed one
//! (`Rule::Seed`, 120 ms) or follows the speed (`Rule::SpeedAdaptive`, see
//! the crate docs).

use std::collections::VecDeque;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::ObstacleError;
use crate::expansion::{
    FreeZones, KeypointMatch, OuterPoints, Point2, SizeAverage, SizedPoint, Thresholds, collision_state, convex_hull, free_zones, growing_matches, outer_points, ratio_c,
    ratio_mkp, very_close,
};
use crate::lens::{is_distorted, undistort_keypoints};
use crate::features::{FeatureExtractor, FeatureParams, FrameFeatures, MatchParams, Matcher};
use crate::roi::{CameraIntrinsics, Roi, diagonal_fov_roi};
use crate::surface::{Surface, SurfaceParams, approaching_surfaces};

/// Which decision rule is applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// The seed as written: frames `seed_interval_s` apart, every growing
    /// match in the hull, plain mean of Eq. 4.5, fixed thresholds of Eq. 4.7
    /// and Sec. 5.3.
    Seed,
    /// The default: the interval follows the speed so the thresholds mean the
    /// same distance (the same time to contact at that speed); the hull and
    /// ratios come from the one approaching surface; trimmed means.
    #[default]
    SpeedAdaptive,
}

/// Detector configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ObstacleConfig {
    pub rule: Rule,
    /// Diagonal FOV of the ROI (Fig. 4.4: 62°).
    pub roi_fov_deg: f64,
    pub features: FeatureParams,
    pub matching: MatchParams,
    pub surface: SurfaceParams,
    /// The seed's ratio thresholds (Eq. 4.7, Sec. 5.3). `Rule::Seed` uses them
    /// as they are; `Rule::SpeedAdaptive` maps them to the interval actually
    /// used.
    pub thresholds: Thresholds,
    /// `Rule::Seed`: time between the compared frames (the seed's frames came
    /// every 120 ms).
    pub seed_interval_s: f64,
    /// `Rule::SpeedAdaptive`: distance at which Eq. 4.7 is to fire (m).
    pub detection_distance_m: f64,
    /// `Rule::SpeedAdaptive`: distance the very-close thresholds stand for
    /// (Sec. 5.3: "less than 50 cm").
    pub very_close_distance_m: f64,
    /// Speed assumed when none is given or the vehicle hovers: then the
    /// obstacle moves, at a speed the vehicle cannot measure (m/s).
    pub assumed_approach_speed_mps: f64,
    /// Below this own speed the vehicle counts as hovering (m/s).
    pub hover_speed_mps: f64,
    /// Bounds of the adaptive interval (s); the ring keeps `max_interval_s`.
    pub min_interval_s: f64,
    pub max_interval_s: f64,
    /// A reference frame may be this fraction younger than the wanted
    /// interval (the adaptive thresholds are corrected for the real age).
    pub interval_tolerance: f64,
    /// Fewer keypoints in either frame's ROI: `cannot_see`.
    pub min_keypoints: usize,
    /// Fewer ratio-filtered matches: `cannot_see`.
    pub min_matches: usize,
    /// `Rule::SpeedAdaptive`: fraction trimmed at each end in Eq. 4.5.
    pub size_trim: f64,
    /// Most frames kept in the ring.
    pub max_ring_frames: usize,
    /// `Rule::SpeedAdaptive`: a second reference frame this many times older
    /// than the wanted interval (0 = none), compared when the first did not
    /// fire but saw the surface expanding (see `second_reference_gate`). Its
    /// thresholds are re-derived for its age, so it tests the same distance;
    /// it gives a second, independent chance when the first reference frame
    /// was poor (blur, a lighting step, a surface fit that split the obstacle).
    pub second_reference_factor: f64,
    /// Compare the second reference only when the first one's expansion
    /// excess `scale − 1` reached this fraction of the excess its threshold
    /// needs (keeps the cost off the frames with nothing approaching).
    pub second_reference_gate: f64,
    /// `Rule::SpeedAdaptive`: only a surface on a collision course counts.
    /// The seed decides from the area ratio "and the position of the UAV"
    /// (Sec. 4.1): an obstacle in the path expands about the point the
    /// vehicle will hit, so its focus of expansion lies on it. The FOE must
    /// lie inside the bounding box of the surface's hull grown by the
    /// vehicle's half-size (`path_half_size_m`, width and height) seen at the
    /// detection distance, plus `foe_tolerance_px` for the FOE's noise (a
    /// camera rotation during the interval shifts it by shift/(s − 1)).
    /// A tree crown well above the vehicle, an object passing beside, a
    /// near object sliding across the view in sideways flight: no collision.
    pub path_gate: bool,
    /// Half width and half height (m) of what must not be struck: the
    /// controller's safety envelope, its `uav_width_m` / `uav_height_m`
    /// halved (AR.Drone 2.0, 0.52 × 0.13 m) plus Eq. 5.11's `margin_m`
    /// (0.2 m) each side. With the bare body (0.26 × 0.065 m) a crown hanging 10-20 cm above the body was no obstacle until the
    /// trunk below it was 1 s away, when the crown was already within 0.2-0.4
    /// m of the envelope (`vnav bench obstacle`, hover at 0.5-0.8 m/s).
    pub path_half_size_m: [f64; 2],
    pub foe_tolerance_px: f64,
    /// `Rule::SpeedAdaptive`: report an obstacle only when this many
    /// evaluated frames in a row passed Eq. 4.7 (1 = every passing frame):
    /// agreement over frames against one-frame coincidences, at the cost of
    /// `confirm_frames − 1` frames of delay.
    pub confirm_frames: usize,
    /// `Rule::SpeedAdaptive`: measure the expansion on keypoints undistorted
    /// through the camera's lens model ([`crate::lens`]); the seed's rule
    /// and the reported hulls and free zones stay in image pixels.
    pub undistort: bool,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        Self {
            rule: Rule::SpeedAdaptive,
            roi_fov_deg: 62.0,
            features: FeatureParams::default(),
            matching: MatchParams::default(),
            surface: SurfaceParams::default(),
            thresholds: Thresholds::SEED,
            seed_interval_s: 0.12,
            detection_distance_m: 1.0,
            very_close_distance_m: 0.5,
            assumed_approach_speed_mps: 1.0,
            hover_speed_mps: 0.2,
            undistort: true,
            min_interval_s: 0.05,
            max_interval_s: 1.0,
            interval_tolerance: 0.25,
            min_keypoints: 15,
            min_matches: 8,
            size_trim: 0.2,
            max_ring_frames: 64,
            second_reference_factor: 1.5,
            second_reference_gate: 0.5,
            path_gate: true,
            path_half_size_m: [0.46, 0.265],
            foe_tolerance_px: 15.0,
            confirm_frames: 1,
        }
    }
}

impl ObstacleConfig {
    /// The seed's algorithm as written (`Rule::Seed`, 120 ms, ratio 0.28).
    pub fn seed() -> Self {
        Self {
            rule: Rule::Seed,
            matching: MatchParams { ratio: 0.28, symmetric: true },
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), ObstacleError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let ok = pos(self.seed_interval_s)
            && pos(self.detection_distance_m)
            && pos(self.very_close_distance_m)
            && pos(self.assumed_approach_speed_mps)
            && self.hover_speed_mps >= 0.0
            && pos(self.min_interval_s)
            && self.max_interval_s >= self.min_interval_s
            && (0.0..1.0).contains(&self.interval_tolerance)
            && (0.0..0.5).contains(&self.size_trim)
            && self.max_ring_frames >= 2
            && self.second_reference_factor.is_finite()
            && (self.second_reference_factor == 0.0 || self.second_reference_factor > 1.0)
            && self.second_reference_gate.is_finite()
            && self.path_half_size_m.iter().all(|h| h.is_finite() && *h >= 0.0)
            && self.foe_tolerance_px.is_finite()
            && self.foe_tolerance_px >= 0.0
            && self.confirm_frames >= 1
            && self.thresholds.c > 1.0
            && self.thresholds.very_close_c > 1.0;
        if ok {
            Ok(())
        } else {
            Err(ObstacleError::InvalidInput(format!("bad obstacle config {self:?}")))
        }
    }
}

/// One evaluated frame (`obstacle/state`). Pixel coordinates are full-image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub stamp_ns: u64,
    /// The earlier frame compared with.
    pub reference_stamp_ns: u64,
    /// Their time apart (s).
    pub interval_s: f64,
    pub rule: Rule,
    /// Eq. 4.7 collision state.
    pub detected: bool,
    /// Too few keypoints or matches to judge (textureless, dark, blurred):
    /// not the same as "no obstacle".
    pub cannot_see: bool,
    /// Sec. 5.3: hover now.
    pub very_close: bool,
    /// Evaluated frames in a row, this one included, that passed Eq. 4.7
    /// (`detected` needs `confirm_frames` of them).
    pub passes_in_a_row: usize,
    /// Eq. 4.5 (1 when nothing expands).
    pub ratio_mkp: f64,
    /// Eq. 4.6 (1 when there is no hull).
    pub ratio_c: f64,
    /// The thresholds applied to this frame.
    pub thresholds: Thresholds,
    pub keypoints_previous: usize,
    pub keypoints_current: usize,
    /// Matches passing Eq. 4.1 (and the symmetric test).
    pub matches: usize,
    /// Of those, growing (Eq. 4.2).
    pub growing: usize,
    /// Points the hulls were built from.
    pub hull_points: usize,
    /// Linear expansion of the obstacle: the surface fit's scale
    /// (`Rule::SpeedAdaptive`) or √ratio(C) (`Rule::Seed`).
    pub scale: f64,
    /// Where the obstacle's image expands from (adaptive rule; in the
    /// undistorted image when it undistorts).
    pub focus_of_expansion: Option<Point2>,
    /// The focus of expansion lies on the surface (within the vehicle's
    /// half-size): a collision course (`path_gate`; always true otherwise).
    pub in_path: bool,
    /// `interval / (scale − 1)`: needs no speed.
    pub time_to_contact_s: Option<f64>,
    /// `speed · time_to_contact` with the speed used for the interval.
    pub distance_m: Option<f64>,
    /// The speed the interval and distance were computed with (m/s).
    pub speed_mps: f64,
    /// True when `speed_mps` is `assumed_approach_speed_mps`.
    pub speed_assumed: bool,
    /// The hulls of Eq. 4.3 in image pixels (ratio(C) is their area ratio
    /// in the undistorted image when the adaptive rule undistorts).
    pub hull_previous: Vec<Point2>,
    pub hull_current: Vec<Point2>,
    /// `P_l, P_r, P_u, P_d` of the current hull (when it has ≥ 3 vertices).
    pub outer: Option<OuterPoints>,
    /// Eq. 4.8-4.9 around the current hull (when `outer` is known).
    pub free_zones: Option<FreeZones>,
    pub roi: Roi,
    /// Wall time of this `process` call: ROI copy, SIFT, matching, decision.
    pub processing_ms: f64,
}

struct Stored {
    stamp_ns: u64,
    features: FrameFeatures,
}

/// The detector of Algorithm 3 with its ring of past frames.
pub struct ObstacleDetector {
    config: ObstacleConfig,
    camera: CameraIntrinsics,
    roi: Roi,
    extractor: FeatureExtractor,
    matcher: Matcher,
    ring: VecDeque<Stored>,
    /// Evaluated frames in a row that passed Eq. 4.7.
    passes: usize,
}

impl ObstacleDetector {
    pub fn new(camera: CameraIntrinsics, config: ObstacleConfig) -> Result<Self, ObstacleError> {
        config.validate()?;
        let roi = diagonal_fov_roi(&camera, config.roi_fov_deg)?;
        Ok(Self {
            extractor: FeatureExtractor::new(config.features, roi)?,
            matcher: Matcher::new(config.matching)?,
            config,
            camera,
            roi,
            ring: VecDeque::new(),
            passes: 0,
        })
    }

    pub fn config(&self) -> &ObstacleConfig {
        &self.config
    }
    pub fn camera(&self) -> &CameraIntrinsics {
        &self.camera
    }
    pub fn roi(&self) -> Roi {
        self.roi
    }

    /// Forgets the past frames (e.g. after a camera gap).
    pub fn reset(&mut self) {
        self.ring.clear();
        self.passes = 0;
    }

    /// The speed the interval is computed with, and whether it is assumed.
    fn effective_speed(&self, speed_mps: Option<f64>) -> (f64, bool) {
        match speed_mps {
            Some(v) if v.is_finite() && v >= self.config.hover_speed_mps && v > 0.0 => (v, false),
            _ => (self.config.assumed_approach_speed_mps, true),
        }
    }

    /// The wanted time between the compared frames (s) at this speed.
    pub fn wanted_interval_s(&self, speed_mps: Option<f64>) -> f64 {
        match self.config.rule {
            Rule::Seed => self.config.seed_interval_s,
            Rule::SpeedAdaptive => {
                let (v, _) = self.effective_speed(speed_mps);
                // Eq. 4.7's ratio(C) = s² reaches c when the surface is at
                // v·Δt / (√c − 1): pick Δt so that this is the detection distance.
                (self.config.detection_distance_m * (self.config.thresholds.c.sqrt() - 1.0) / v).clamp(self.config.min_interval_s, self.config.max_interval_s)
            }
        }
    }

    /// The thresholds for two frames `age_s` apart at speed `v`.
    pub fn thresholds_for(&self, age_s: f64, v: f64) -> Thresholds {
        let t = self.config.thresholds;
        match self.config.rule {
            Rule::Seed => t,
            Rule::SpeedAdaptive => {
                // Expected linear expansion excess s − 1 = v·Δt/Z at distance Z;
                // the seed's ratio(mkp) thresholds scale with the same excess.
                let map = |mkp: f64, c: f64, z: f64| {
                    let e = v * age_s / z;
                    (1.0 + e / (c.sqrt() - 1.0) * (mkp - 1.0), (1.0 + e) * (1.0 + e))
                };
                let (mkp, c) = map(t.mkp, t.c, self.config.detection_distance_m);
                let (vmkp, vc) = map(t.very_close_mkp, t.very_close_c, self.config.very_close_distance_m);
                Thresholds {
                    mkp,
                    c,
                    very_close_mkp: vmkp,
                    very_close_c: vc,
                }
            }
        }
    }

    /// One step of Algorithm 3 on a gray frame (`height` rows of `width`
    /// bytes, `stride` apart) taken at `stamp_ns`, the vehicle's speed along
    /// the camera axis if known. `Ok(None)` until a past frame about the
    /// wanted interval old is in the ring. A stamp not after the previous one
    /// (a replay restarting) empties the ring.
    pub fn process(
        &mut self,
        frame: &[u8],
        width: usize,
        height: usize,
        stride: usize,
        stamp_ns: u64,
        speed_mps: Option<f64>,
    ) -> Result<Option<Detection>, ObstacleError> {
        let t0 = Instant::now();
        if width != self.camera.width as usize || height != self.camera.height as usize {
            return Err(ObstacleError::InvalidInput(format!(
                "frame {width}x{height}, camera is {}x{}",
                self.camera.width, self.camera.height
            )));
        }
        let current = self.extract(frame, width, height, stride)?;
        if self.ring.back().is_some_and(|s| s.stamp_ns >= stamp_ns) {
            self.reset();
        }
        let wanted = self.wanted_interval_s(speed_mps);
        let result = match self.nearest_reference(stamp_ns, wanted) {
            Some((stored, age)) => {
                let first = self.evaluate(&stored.features, stored.stamp_ns, &current, stamp_ns, age, speed_mps)?;
                let mut d = self.second_chance(first, &current, stamp_ns, wanted, speed_mps)?;
                // Agreement over frames: `evaluate` judged this pair alone.
                self.passes = if d.detected { self.passes + 1 } else { 0 };
                d.passes_in_a_row = self.passes;
                if self.config.rule == Rule::SpeedAdaptive && self.passes < self.config.confirm_frames {
                    d.detected = false;
                    d.very_close = false;
                }
                Some(d)
            }
            None => None,
        };
        self.ring.push_back(Stored { stamp_ns, features: current });
        let keep_ns = ((self.config.max_interval_s * (1.0 + self.config.interval_tolerance) + 0.1) * 1e9) as u64;
        while self.ring.len() > self.config.max_ring_frames || self.ring.front().is_some_and(|s| stamp_ns - s.stamp_ns > keep_ns) {
            self.ring.pop_front();
        }
        Ok(result.map(|mut d| {
            d.processing_ms = t0.elapsed().as_secs_f64() * 1e3;
            d
        }))
    }

    /// The ring entry whose age is nearest `wanted` (at least
    /// `(1 − interval_tolerance)·wanted` old) and its age (s).
    fn nearest_reference(&self, stamp_ns: u64, wanted: f64) -> Option<(&Stored, f64)> {
        let min_age = wanted * (1.0 - self.config.interval_tolerance);
        self.ring
            .iter()
            .map(|s| (s, (stamp_ns - s.stamp_ns) as f64 * 1e-9))
            .filter(|&(_, age)| age >= min_age)
            .min_by(|a, b| (a.1 - wanted).abs().total_cmp(&(b.1 - wanted).abs()))
    }

    /// `Rule::SpeedAdaptive`: when the first reference did not fire but its
    /// surface expanded by at least `second_reference_gate` of the needed
    /// excess, compare an older reference too (`second_reference_factor` ×
    /// the wanted interval, thresholds for its own age) and report it if it
    /// fires.
    fn second_chance(&self, first: Detection, current: &FrameFeatures, stamp_ns: u64, wanted: f64, speed_mps: Option<f64>) -> Result<Detection, ObstacleError> {
        let c = &self.config;
        if c.rule != Rule::SpeedAdaptive || c.second_reference_factor == 0.0 || first.detected || first.cannot_see {
            return Ok(first);
        }
        let needed = first.thresholds.c.sqrt() - 1.0;
        if first.scale - 1.0 < c.second_reference_gate * needed {
            return Ok(first);
        }
        let Some((stored, age)) = self.nearest_reference(stamp_ns, wanted * c.second_reference_factor) else { return Ok(first) };
        // Only a genuinely different, older frame is a second chance.
        if stored.stamp_ns >= first.reference_stamp_ns {
            return Ok(first);
        }
        let second = self.evaluate(&stored.features, stored.stamp_ns, current, stamp_ns, age, speed_mps)?;
        Ok(if second.detected { second } else { first })
    }

    /// Compares two frames' features (`age_s` apart).
    pub fn evaluate(
        &self,
        previous: &FrameFeatures,
        previous_stamp_ns: u64,
        current: &FrameFeatures,
        stamp_ns: u64,
        age_s: f64,
        speed_mps: Option<f64>,
    ) -> Result<Detection, ObstacleError> {
        let (v, assumed) = self.effective_speed(speed_mps);
        let thresholds = self.thresholds_for(age_s, v);
        let mut d = Detection {
            stamp_ns,
            reference_stamp_ns: previous_stamp_ns,
            interval_s: age_s,
            rule: self.config.rule,
            detected: false,
            cannot_see: false,
            very_close: false,
            passes_in_a_row: 0,
            ratio_mkp: 1.0,
            ratio_c: 1.0,
            thresholds,
            keypoints_previous: previous.keypoints.len(),
            keypoints_current: current.keypoints.len(),
            matches: 0,
            growing: 0,
            hull_points: 0,
            scale: 1.0,
            focus_of_expansion: None,
            in_path: true,
            time_to_contact_s: None,
            distance_m: None,
            speed_mps: v,
            speed_assumed: assumed,
            hull_previous: Vec::new(),
            hull_current: Vec::new(),
            outer: None,
            free_zones: None,
            roi: self.roi,
            processing_ms: 0.0,
        };
        if d.keypoints_previous < self.config.min_keypoints || d.keypoints_current < self.config.min_keypoints {
            d.cannot_see = true;
            return Ok(d);
        }
        let pairs = self.matcher.match_pairs(previous, current)?;
        d.matches = pairs.len();
        if pairs.len() < self.config.min_matches {
            d.cannot_see = true;
            return Ok(d);
        }
        let pick = |a: &[SizedPoint], b: &[SizedPoint]| -> Vec<KeypointMatch> { pairs.iter().map(|&(p, c)| KeypointMatch { previous: a[p], current: b[c] }).collect() };
        // In image pixels (the reported hulls and free zones), and as
        // measured (undistorted for the adaptive rule, see `crate::lens`).
        let matches = pick(&previous.keypoints, &current.keypoints);
        let measured = if self.measures_undistorted() { pick(&previous.undistorted, &current.undistorted) } else { matches.clone() };
        let grows = |i: &usize| growing_matches(&measured[*i..=*i]).len() == 1;
        d.growing = (0..measured.len()).filter(grows).count();
        let (kept, average): (Vec<usize>, SizeAverage) = match self.config.rule {
            Rule::Seed => ((0..measured.len()).filter(grows).collect(), SizeAverage::Mean),
            Rule::SpeedAdaptive => {
                // Fit on all matches (so the background is found and removed
                // as its own surface), then Eq. 4.2 on the approaching one.
                // The fastest-expanding surface on a collision course (or
                // the fastest one, reported but not an obstacle).
                let surfaces = approaching_surfaces(&measured, &self.config.surface);
                let on_course = |s: &Surface| !self.config.path_gate || self.on_collision_course(s, &measured);
                let chosen = surfaces.iter().find(|s| on_course(s)).map(|s| (s, true)).or(surfaces.first().map(|s| (s, false)));
                let kept = match chosen {
                    Some((s, in_path)) => {
                        d.scale = s.scale;
                        d.focus_of_expansion = s.focus_of_expansion();
                        d.in_path = in_path;
                        s.inliers.iter().copied().filter(grows).collect()
                    }
                    None => Vec::new(),
                };
                (kept, SizeAverage::Trimmed(self.config.size_trim))
            }
        };
        d.hull_points = kept.len();
        let kept_measured: Vec<KeypointMatch> = kept.iter().map(|&i| measured[i]).collect();
        if let Some(r) = ratio_mkp(&kept_measured, average) {
            d.ratio_mkp = r;
        }
        let hull = |m: &[KeypointMatch], current: bool| convex_hull(&m.iter().map(|k| if current { k.current.point() } else { k.previous.point() }).collect::<Vec<_>>());
        if let Some(r) = ratio_c(&hull(&kept_measured, false), &hull(&kept_measured, true)) {
            d.ratio_c = r;
        }
        let kept_image: Vec<KeypointMatch> = kept.iter().map(|&i| matches[i]).collect();
        d.hull_previous = hull(&kept_image, false);
        d.hull_current = hull(&kept_image, true);
        if self.config.rule == Rule::Seed {
            d.scale = d.ratio_c.sqrt();
        }
        if d.scale > 1.0 && d.hull_points >= 3 {
            let ttc = age_s / (d.scale - 1.0);
            d.time_to_contact_s = Some(ttc);
            d.distance_m = Some(v * ttc);
        }
        if d.hull_current.len() >= 3 {
            d.outer = outer_points(&d.hull_current);
            d.free_zones = d.outer.as_ref().map(|o| free_zones(o, &self.roi));
        }
        d.detected = d.hull_points >= 3 && d.in_path && collision_state(d.ratio_mkp, d.ratio_c, &thresholds);
        d.very_close = d.detected && very_close(d.ratio_mkp, d.ratio_c, &thresholds);
        Ok(d)
    }

    /// `path_gate`: whether the surface's focus of expansion lies within its
    /// points' bounding box (current frame) grown by the vehicle's half-size
    /// at the detection distance and the FOE tolerance.
    fn on_collision_course(&self, s: &Surface, matches: &[KeypointMatch]) -> bool {
        let Some(e) = s.focus_of_expansion() else { return false };
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for &i in &s.inliers {
            let p = matches[i].current;
            (x0, y0, x1, y1) = (x0.min(p.x), y0.min(p.y), x1.max(p.x), y1.max(p.y));
        }
        let c = &self.config;
        let mx = self.camera.fx * c.path_half_size_m[0] / c.detection_distance_m + c.foe_tolerance_px;
        let my = self.camera.fy * c.path_half_size_m[1] / c.detection_distance_m + c.foe_tolerance_px;
        e.x >= x0 - mx && e.x <= x1 + mx && e.y >= y0 - my && e.y <= y1 + my
    }

    /// Detects and describes one frame's ROI without touching the ring
    /// (for evaluation tools that pair frames themselves).
    pub fn extract(&mut self, frame: &[u8], width: usize, height: usize, stride: usize) -> Result<FrameFeatures, ObstacleError> {
        let mut f = self.extractor.extract(frame, width, height, stride)?;
        if self.measures_undistorted() {
            f.undistorted = undistort_keypoints(&self.camera, &f.keypoints)?;
        }
        Ok(f)
    }

    /// The adaptive rule measures on undistorted keypoints (`undistort`).
    fn measures_undistorted(&self) -> bool {
        self.config.rule == Rule::SpeedAdaptive && self.config.undistort && is_distorted(&self.camera)
    }
}
