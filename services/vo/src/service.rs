//! What the `vnav-vo` service does between the bus and [`VisualOdometry`]
//! (no bus here, so it is testable): its config file, the frame-size
//! adaptation of the calibration, and the latest measurements of
//! `vehicle/state` that go with each frame.
//!
//! Config (`deploy/config/vo.toml`):
//!
//! ```toml
//! calibration = "deploy/config/down_camera.yaml"  # OpenCV YAML, required
//! mode = "fast_fused"     # seed | keyframe | fused | fast | fast_sift | fast_fused
//! opencv_threads = 1      # 0 = OpenCV's default
//! altitude = "auto"       # sonar | baro | auto (sonar when in range, else baro)
//! [vo]                    # overrides of the mode's preset (any VoConfig field)
//! matching = { ratio = 0.8 }
//! ```
//!
//! Decisions: `[vo]` is merged over the mode's preset field by field, so a
//! file that only sets `mode = "fast"` gets the whole fast preset. When a
//! frame's size differs from the calibration's (a link that downscales),
//! the intrinsics are scaled per axis ([`CameraModel::resized`]) and the
//! estimator is rebuilt for the new size (logged once per size); a size
//! change in flight therefore restarts the estimate at the held position's
//! altitude — frames of a fixed link do not change size.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::euler::Euler;
use crate::homography::{VehiclePose, altitude_from_range};
use crate::pipeline::{AuxMeasurements, Mode, VisualOdometry, VoConfig, VoEstimate};
use crate::{CameraModel, GrayImage, VoError};

/// Which altitude sensor gives ζ (and the fused altitude).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AltitudeSource {
    Sonar,
    Baro,
    /// Sonar when it has a range, else the barometer.
    #[default]
    Auto,
}

/// The service's TOML config.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    /// OpenCV calibration YAML of the downward camera (path relative to the
    /// working directory, the repository root under `vnav launch`).
    pub calibration: Option<PathBuf>,
    pub mode: Mode,
    /// OpenCV's worker threads: 1 keeps a frame on one core (the figures of
    /// the benchmark are per core) and leaves the other cores to the other
    /// services.
    pub opencv_threads: Option<i32>,
    pub altitude: AltitudeSource,
    /// Altitudes below this (m) count as no measurement: on the ground before take-off the
    /// barometer reads a few centimetres of noise, and ζ (Eq. 3.17) from there would give the
    /// whole flight a wrong scale. The estimate starts once the vehicle is this high.
    pub min_altitude_m: Option<f64>,
    /// Overrides of the mode's preset.
    pub vo: toml::Table,
}

impl ServiceConfig {
    /// The mode's preset with `[vo]` merged over it.
    pub fn vo_config(&self) -> Result<VoConfig, VoError> {
        merge_config(self.mode.config(), &self.vo)
    }
}

/// `preset` with the fields of `overrides` replaced (recursively).
pub fn merge_config(preset: VoConfig, overrides: &toml::Table) -> Result<VoConfig, VoError> {
    if overrides.is_empty() {
        return Ok(preset);
    }
    let toml::Value::Table(mut t) = toml::Value::try_from(&preset).map_err(|e| VoError::InvalidInput(format!("config: {e}")))? else {
        return Err(VoError::InvalidInput("config: the preset is not a table".into()));
    };
    vnav_common::toml_merge::merge(&mut t, overrides);
    toml::Value::Table(t).try_into().map_err(|e| VoError::InvalidInput(format!("[vo]: {e}")))
}

/// The service's state between frames.
pub struct VoService {
    config: VoConfig,
    calibration: CameraModel,
    altitude_source: AltitudeSource,
    vo: Option<VisualOdometry>,
    aux: AuxMeasurements,
    fuse: bool,
    min_altitude_m: f64,
    logged_sizes: Vec<(usize, usize)>,
    /// A pose to resume from at the next frame (a restarted service).
    resume: Option<VehiclePose>,
}

/// What `vehicle/state` tells the VO.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StateSample {
    pub attitude: Euler,
    pub altitude_sonar_m: Option<f64>,
    pub altitude_baro_m: Option<f64>,
    /// The autopilot's landed state ([`crate::AuxMeasurements::on_ground`]).
    pub landed: bool,
}

impl VoService {
    pub fn new(config: VoConfig, calibration: CameraModel, altitude_source: AltitudeSource) -> Result<Self, VoError> {
        calibration.validate()?;
        let fuse = config.fusion.enabled;
        // Fail now, not at the first frame, on a config the estimator refuses.
        let vo = VisualOdometry::new(config.clone(), calibration.clone())?;
        Ok(Self { config, calibration, altitude_source, vo: Some(vo), aux: AuxMeasurements::default(), fuse, min_altitude_m: 0.0, logged_sizes: Vec::new(), resume: None })
    }

    /// See [`ServiceConfig::min_altitude_m`].
    pub fn with_min_altitude(mut self, m: f64) -> Self {
        self.min_altitude_m = m.max(0.0);
        self
    }

    /// Latest `vehicle/state`: the altitude always (ζ of the first frame,
    /// re-initialisation, fusion), the IMU attitude when fusing.
    pub fn on_state(&mut self, s: &StateSample) {
        let min = self.min_altitude_m;
        let valid = |a: Option<f64>| a.filter(|a| a.is_finite() && *a > 0.0 && *a >= min);
        let a = s.attitude;
        let level = a.roll.is_finite() && a.pitch.is_finite();
        // The sonar measures along the body z axis: projected on the
        // vertical with the state's attitude (a baro altitude is vertical).
        let sonar = valid(s.altitude_sonar_m).map(|r| if level { altitude_from_range(r, &a) } else { r });
        self.aux.altitude_m = match self.altitude_source {
            AltitudeSource::Sonar => sonar,
            AltitudeSource::Baro => valid(s.altitude_baro_m),
            AltitudeSource::Auto => sonar.or(valid(s.altitude_baro_m)),
        };
        self.aux.on_ground = s.landed;
        self.aux.attitude = if self.fuse && a.roll.is_finite() && a.pitch.is_finite() && a.yaw.is_finite() { Some(a) } else { None };
    }

    /// Resume from a pose (NED position, attitude) instead of the origin: the next frame
    /// initialises there (see [`VisualOdometry::resume_from`]). For a service restarted
    /// mid-flight, with its last published pose.
    pub fn resume_from(&mut self, position_ned: [f64; 3], attitude: Euler) {
        self.resume = Some(VehiclePose::from_euler(position_ned.into(), &attitude));
    }

    pub fn aux(&self) -> &AuxMeasurements {
        &self.aux
    }

    /// One frame. Returns the estimate and, the first time a frame of a new
    /// size arrives, a message to log.
    pub fn on_frame(&mut self, frame: &GrayImage<'_>, stamp_ns: u64) -> Result<(VoEstimate, Option<String>), VoError> {
        let mut note = None;
        let size = (frame.width, frame.height);
        let cur = self.vo.as_ref().map(|v| (v.camera().width as usize, v.camera().height as usize));
        if cur != Some(size) {
            let cam = self.calibration.resized(frame.width as u32, frame.height as u32)?;
            let mut vo = VisualOdometry::new(self.config.clone(), cam.clone())?;
            if let Some(p) = self.vo.as_ref().and_then(|v| v.pose()) {
                // Keep going from the held altitude when no sensor gives one.
                let _ = vo.set_initial_altitude(p.altitude());
            }
            if !self.logged_sizes.contains(&size) {
                self.logged_sizes.push(size);
                note = Some(format!(
                    "frames are {}×{}, calibration {}×{}: intrinsics scaled to fx {:.2} fy {:.2} cx {:.2} cy {:.2}",
                    size.0, size.1, self.calibration.width, self.calibration.height, cam.fx, cam.fy, cam.cx, cam.cy
                ));
            }
            self.vo = Some(vo);
        }
        if let Some(p) = self.resume.take() {
            self.vo.as_mut().unwrap().resume_from(p);
        }
        // The keyframe's detection waits for `finish`, after the pose has gone out.
        let mut est = self.vo.as_mut().unwrap().process_deferring(frame, stamp_ns, &self.aux)?;
        // Fused: a frame that fails the checks keeps the last pose (Algorithm 1), but the
        // altitude is measured, so it follows the sensor. A held z far from the real altitude
        // (the camera seeing nothing during a fast climb) would have the controller climb or
        // sink for as long as the frames fail.
        if self.fuse
            && est.status != crate::pipeline::VoStatus::Ok
            && let Some(a) = self.aux.altitude_m
        {
            est.position_ned[2] = -a;
        }
        Ok((est, note))
    }

    /// The work of the last frame left until its pose was published (a new keyframe's
    /// features). Call after publishing; the next `on_frame` does it first otherwise.
    pub fn finish(&mut self) -> Result<(), VoError> {
        if let Some(vo) = self.vo.as_mut() {
            vo.finish_reference()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_merges_overrides_over_the_mode_preset() {
        let c: ServiceConfig = toml::from_str("calibration = \"c.yaml\"\nmode = \"fast\"\n[vo]\ninitial_altitude_m = 1.5\nmatching = { ratio = 0.7 }\n").unwrap();
        let v = c.vo_config().unwrap();
        let mut want = VoConfig::fast();
        want.initial_altitude_m = Some(1.5);
        want.matching.ratio = 0.7;
        assert_eq!(v, want);
        let bad: ServiceConfig = toml::from_str("mode = \"seed\"\n[vo]\nmatching = { ratio = \"high\" }\n").unwrap();
        assert!(bad.vo_config().is_err());
        assert!(toml::from_str::<ServiceConfig>("mode = \"warp\"\n").is_err());
        assert!(toml::from_str::<ServiceConfig>("modes = \"seed\"\n").is_err(), "unknown keys are refused");
    }

    #[test]
    fn altitude_source_and_fusion_pick_the_measurements() {
        let cam = CameraModel::from_hfov(64, 48, 1.0).unwrap();
        let mut s = VoService::new(VoConfig::fused(), cam.clone(), AltitudeSource::Auto).unwrap();
        let att = Euler::new(0.1, -0.2, 0.3);
        s.on_state(&StateSample { attitude: att, altitude_sonar_m: None, altitude_baro_m: Some(2.5), landed: false });
        assert_eq!(s.aux().altitude_m, Some(2.5));
        assert_eq!(s.aux().attitude, Some(att));
        s.on_state(&StateSample { attitude: att, altitude_sonar_m: Some(1.2), altitude_baro_m: Some(2.5), landed: false });
        // The sonar's range along the tilted body z, projected on the vertical.
        assert!((s.aux().altitude_m.unwrap() - 1.2 * 0.1f64.cos() * 0.2f64.cos()).abs() < 1e-12);
        let mut s = VoService::new(VoConfig::seed(), cam, AltitudeSource::Sonar).unwrap();
        s.on_state(&StateSample { attitude: att, altitude_sonar_m: Some(-1.0), altitude_baro_m: Some(2.5), landed: false });
        assert_eq!(s.aux().altitude_m, None, "invalid sonar, baro not selected");
        assert_eq!(s.aux().attitude, None, "the seed pipeline does not fuse");
    }

    #[test]
    fn altitudes_below_the_minimum_are_no_measurement() {
        let cam = CameraModel::from_hfov(64, 48, 1.0).unwrap();
        let mut s = VoService::new(VoConfig::seed(), cam, AltitudeSource::Auto).unwrap().with_min_altitude(0.3);
        let att = Euler::default();
        // On the ground: sonar below its range, barometer noise of a few cm.
        s.on_state(&StateSample { attitude: att, altitude_sonar_m: None, altitude_baro_m: Some(0.04), landed: false });
        assert_eq!(s.aux().altitude_m, None);
        s.on_state(&StateSample { attitude: att, altitude_sonar_m: Some(0.45), altitude_baro_m: Some(0.5), landed: false });
        assert_eq!(s.aux().altitude_m, Some(0.45));
    }

    #[test]
    fn a_downscaled_frame_scales_the_intrinsics_once() {
        let cam = CameraModel { width: 640, height: 480, fx: 600.0, fy: 610.0, cx: 319.5, cy: 239.5, distortion: vec![] };
        let mut s = VoService::new(VoConfig { initial_altitude_m: Some(2.0), ..VoConfig::seed() }, cam, AltitudeSource::Auto).unwrap();
        let px = vec![0u8; 320 * 240];
        let img = GrayImage::packed(&px, 320, 240).unwrap();
        let (_, note) = s.on_frame(&img, 1).unwrap();
        let note = note.expect("logged");
        assert!(note.contains("fx 300.00 fy 305.00 cx 159.50 cy 119.50"), "{note}");
        let (_, again) = s.on_frame(&img, 2).unwrap();
        assert!(again.is_none());
    }

    #[test]
    fn a_resumed_service_initialises_at_the_pose_it_resumes_from() {
        // A texture of 8-px blocks: corners everywhere.
        let (w, h) = (320usize, 240usize);
        let mut state = 0x2545_f491u32;
        let blocks: Vec<u8> = (0..(w / 8) * (h / 8))
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                (state >> 24) as u8
            })
            .collect();
        let px: Vec<u8> = (0..w * h).map(|i| blocks[(i / w / 8) * (w / 8) + (i % w) / 8]).collect();
        let img = GrayImage::packed(&px, w, h).unwrap();
        // The calibration is 640×480: the first frame rebuilds the estimator, the resume stays.
        let cam = CameraModel { width: 640, height: 480, fx: 600.0, fy: 600.0, cx: 319.5, cy: 239.5, distortion: vec![] };
        let level = StateSample { attitude: Euler::default(), altitude_sonar_m: Some(1.5), altitude_baro_m: None, landed: false };
        let first = |resume: bool| {
            let mut s = VoService::new(VoConfig::seed(), cam.clone(), AltitudeSource::Auto).unwrap();
            s.on_state(&level);
            if resume {
                s.resume_from([3.0, -2.0, -1.4], Euler::new(0.0, 0.0, 0.5));
            }
            s.on_frame(&img, 1).unwrap().0
        };
        let fresh = first(false);
        assert_eq!(fresh.status, crate::pipeline::VoStatus::Ok);
        assert!(fresh.position_ned[0].abs() < 1e-9 && fresh.position_ned[1].abs() < 1e-9, "{:?}", fresh.position_ned);
        let resumed = first(true);
        assert_eq!(resumed.status, crate::pipeline::VoStatus::Ok);
        assert!((resumed.position_ned[0] - 3.0).abs() < 1e-9 && (resumed.position_ned[1] + 2.0).abs() < 1e-9, "{:?}", resumed.position_ned);
        // The measured altitude wins over the held one; the heading is kept.
        assert!((resumed.position_ned[2] + 1.5).abs() < 1e-9, "{:?}", resumed.position_ned);
        assert!((resumed.attitude.yaw - 0.5).abs() < 1e-9, "{:?}", resumed.attitude);
    }
}
