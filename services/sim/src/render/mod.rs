//! Rendered cameras of the simulator: the downward camera over a
//! textured ground plane and the frontal camera with textured obstacles, both from the
//! true pose, with the camera model of Appendix B (pinhole Eq. B.2-B.3, distortion Eq. B.4,
//! extrinsics Eq. B.5-B.6). Pure Rust, no OpenCV, single-threaded.
//!
//! Modules, one job each:
//! - [`distortion`]: Eq. B.4 (OpenCV order k1, k2, p1, p2, k3), `distort` / `undistort`;
//! - [`camera`]: intrinsics from a field of view, projection, mountings and poses, the
//!   per-pixel ray table, OpenCV calibration YAML (byte-identical to OpenCV 4.6's writer);
//! - [`texture`]: PNG/JPEG decoding, mirror-tiled mip pyramids, fixed-point bilinear;
//! - [`ground`]: the per-pixel ground homography (row-incremental without distortion,
//!   ray table with it) and the background;
//! - [`obstacle`]: obstacle primitives (panels, boxes, pillars, trees, walls, textureless
//!   walls) and their ray intersection, used by both cameras; `raycast`: the nearest-hit
//!   search of a row's obstacle spans, part by part, and the shading of the hits;
//! - [`effects`]: exposure gain drift, illumination gradient, vignetting, noise,
//!   quantisation;
//! - [`world`]: the serde world description; [`scene`]: the loaded, renderable scene;
//! - [`renderer`]: the frame loop, [`DownCamera`] and [`FrontCamera`];
//! - [`timing`]: the timing run of `vnav bench sim`.
//!
//! Decisions where the seed is silent (a real drone's expectations):
//! - Camera axes are OpenCV's (x right, y down, z optical axis); pixel centres at integer
//!   coordinates. The downward camera's image top looks forward (body +x), its image x is
//!   body right; the frontal camera looks along body +x. See [`camera`].
//! - The ground is the plane z = 0 (NED) unless the world sets `z`; texture columns run
//!   east and rows south; the texture tiles by mirroring (no seams) at the world's
//!   metres-per-texel. Minification uses a mip pyramid (level per pixel from the exact
//!   homography Jacobian), so high or grazing views do not alias.
//! - Lighting is ambient + one directional light (no cast shadows); the outdoor preset is
//!   a 50° sun, indoor mostly ambient. Outdoors the background is a sky gradient, indoors a
//!   flat grey.
//! - Both cameras see everything: the downward camera sees an obstacle it flies over, the
//!   frontal camera sees the ground and the horizon.
//! - Pixel noise is read + shot noise; the exposure gain drifts (mean-reverting) and a
//!   slow illumination gradient wanders; all of it is deterministic from the camera's seed
//!   and the order of frames rendered.
//! - Motion blur averages sub-poses over the exposure (box shutter) when enabled.
//! - Frames are 8-bit gray (BT.601 luma) or BGR, written into a caller buffer with any
//!   row stride (shared memory in place).
//! - Speed (one core, the target ≤ 3 ms for a 640x480 downward frame): the ground
//!   is rendered in chunks of 16 pixels (homography in one branch-free, vectorised loop, mip
//!   level once per chunk, unchecked fixed-point bilinear fetches), sky chunks likewise, and
//!   the exposure pass reads its noise from a table instead of hashing per pixel.
//! - Obstacles may move at constant velocity ([`Scene::at_time`]); the simulator swaps the
//!   cameras' scene per frame ([`CameraRenderer::set_scene`]).

pub mod camera;
pub mod distortion;
pub mod effects;
pub mod ground;
pub mod obstacle;
mod raycast;
pub mod renderer;
pub mod scene;
pub mod texture;
pub mod timing;
pub mod world;

#[cfg(test)]
mod tests;

pub use camera::{BodyPose, CameraMount, CameraPose, Intrinsics, PinholeCamera, RayTable};
pub use distortion::Distortion;
pub use effects::{FrameEffects, Photometric, PhotometricConfig};
pub use obstacle::{Mapping, Obstacle, Surface};
pub use renderer::{CameraConfig, CameraRenderer, DownCamera, FrameStats, FrontCamera, MountConfig, PixelFormat};
pub use scene::{Background, GroundLayer, Lighting, Scene};
pub use texture::{MipTexture, Texture};
pub use world::{BackgroundSpec, GroundSpec, LightingPreset, LightingSpec, ObstacleSpec, ShapeSpec, World};

/// Errors of the renderer (bad configuration, unreadable textures, wrong buffers).
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot decode image: {0}")]
    Decode(String),
    #[error("output buffer: {0}")]
    BadBuffer(String),
}

/// Directory of the textures shipped with the crate (`services/sim/assets`).
pub fn asset_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets")
}
