//! The `vnav-camera` service's configuration (`deploy/config/camera-down.toml`).

use serde::{Deserialize, Serialize};

use crate::image::PixelFormat;
use crate::pacing::PacingConfig;
use crate::source::{DeviceSettings, SourceSpec};

/// Which camera of the vehicle the frames are: sets the topic and the header's camera id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraSide {
    /// `camera/down/frame` (VO's camera).
    #[default]
    Down,
    /// `camera/front/frame` (obstacle detection's camera).
    Front,
}

impl CameraSide {
    pub fn topic(self) -> vnav_schemas::Topic<vnav_schemas::Frame> {
        match self {
            CameraSide::Down => vnav_schemas::topics::CAMERA_DOWN,
            CameraSide::Front => vnav_schemas::topics::CAMERA_FRONT,
        }
    }
    pub fn camera_id(self) -> vnav_schemas::CameraId {
        match self {
            CameraSide::Down => vnav_schemas::CameraId::Down,
            CameraSide::Front => vnav_schemas::CameraId::Front,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraServiceConfig {
    /// `/dev/video0` or `0` (V4L2 camera), a video file, or an EuRoC folder (root, `mav0`
    /// or camera folder); `device:`, `video:`, `euroc:<folder>[#camN]` force the kind.
    /// Relative paths are taken from the working directory (the repository root under
    /// `vnav launch`).
    pub source: String,
    pub camera: CameraSide,
    /// `gray8` or `bgr8`: what is published, converted from whatever the source gives.
    pub format: PixelFormat,
    /// Requested capture size and rate of a camera device (the driver may pick the nearest).
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub fps: Option<f64>,
    /// Pacing of file sources (a camera paces itself).
    pub pacing: PacingConfig,
    /// Wait before a file's first frame so subscribers have connected (ms).
    pub start_delay_ms: u64,
}

impl Default for CameraServiceConfig {
    fn default() -> Self {
        CameraServiceConfig {
            source: "/dev/video0".into(),
            camera: CameraSide::Down,
            format: PixelFormat::Gray8,
            width: None,
            height: None,
            fps: None,
            pacing: PacingConfig::default(),
            start_delay_ms: 300,
        }
    }
}

impl CameraServiceConfig {
    pub fn source_spec(&self) -> SourceSpec {
        SourceSpec::parse(&self.source)
    }
    pub fn device_settings(&self) -> DeviceSettings {
        DeviceSettings { width: self.width, height: self.height, fps: self.fps }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_deploy_example_parses() {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/config/camera-down.toml")).unwrap();
        let c: CameraServiceConfig = toml::from_str(&text).unwrap();
        assert_eq!(c.camera, CameraSide::Down);
        assert_eq!(c.camera.topic().name(), "camera/down/frame");
        c.pacing.validate().unwrap();
        assert!(toml::from_str::<CameraServiceConfig>("sorce = \"x\"").is_err(), "typos are errors");
        let d: CameraServiceConfig = toml::from_str("").unwrap();
        assert_eq!(d, CameraServiceConfig::default());
    }
}
