//! # vnav-obstacle: monocular obstacle detection by size expansion (Ch. 4)
//!
//! DOCS-PLACEHOLDER

pub mod detector;
pub mod expansion;
pub mod features;
pub mod roi;
pub mod surface;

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
