//! The camera renderer: one frame = geometry (ground homography spans + ray-cast obstacle
//! spans) into an 8.8 fixed-point radiance buffer, averaged over sub-poses for motion
//! blur, then the photometric effects into the caller's 8-bit buffer.
//!
//! The downward and frontal cameras are the same renderer with different mountings and
//! presets ([`DownCamera`], [`FrontCamera`]): the downward camera also sees an obstacle it
//! flies over, the frontal camera also sees the ground. Obstacles are culled per frame by
//! projecting their bounding boxes to a normalised-image rectangle; only the pixels of a row
//! whose ray falls inside a visible obstacle's rectangle (found by bisection on the row's
//! rays) are ray cast (`raycast.rs`), the rest take the ground fast path.

use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::RenderError;
use super::camera::{BodyPose, CameraMount, CameraPose, Intrinsics, PinholeCamera, RayTable};
use super::distortion::Distortion;
use super::effects::{Photometric, PhotometricConfig, expose};
use super::obstacle::{NEAR, PreparedShape};
use super::raycast::{ActiveObstacle, CastFrame, RowCaster};
use super::ground::{GroundFrame, span_pinhole, span_table};
use super::scene::{FrameLight, Scene};

/// Output pixel layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// 8-bit gray (BT.601 luma), 1 byte per pixel.
    #[default]
    Gray8,
    /// 8-bit BGR (OpenCV order), 3 bytes per pixel.
    Bgr8,
}

impl PixelFormat {
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Bgr8 => 3,
        }
    }
}

/// Mounting of a camera on the body relative to its nominal orientation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct MountConfig {
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
    /// Optical centre in the body frame (FRD, m).
    pub offset_m: [f64; 3],
}

/// A camera's full configuration (TOML-friendly).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraConfig {
    pub width: u32,
    pub height: u32,
    /// Diagonal field of view (deg), used unless `intrinsics` is given.
    #[serde(default)]
    pub diagonal_fov_deg: Option<f64>,
    /// Horizontal field of view (deg), used unless `intrinsics` or the diagonal is given.
    #[serde(default)]
    pub horizontal_fov_deg: Option<f64>,
    /// Explicit K (its width/height must match).
    #[serde(default)]
    pub intrinsics: Option<Intrinsics>,
    #[serde(default)]
    pub distortion: Distortion,
    #[serde(default)]
    pub format: PixelFormat,
    #[serde(default)]
    pub mount: MountConfig,
    #[serde(default)]
    pub photometric: PhotometricConfig,
    /// Frame rate (Hz): the time step of the photometric drifts.
    #[serde(default = "default_rate")]
    pub frame_rate_hz: f64,
    #[serde(default)]
    pub seed: u64,
}

fn default_rate() -> f64 {
    30.0
}

impl CameraConfig {
    /// Downward camera like the AR.Drone 2.0's bottom camera: 64° diagonal field of view
    /// (the README's figure), here at 640x480, a mild barrel lens.
    pub fn down_default() -> Self {
        CameraConfig {
            width: 640,
            height: 480,
            diagonal_fov_deg: Some(64.0),
            horizontal_fov_deg: None,
            intrinsics: None,
            distortion: Distortion { k1: -0.08, k2: 0.01, p1: 0.0, p2: 0.0, k3: 0.0 },
            format: PixelFormat::Gray8,
            mount: MountConfig::default(),
            photometric: PhotometricConfig::default(),
            frame_rate_hz: 30.0,
            seed: 1,
        }
    }

    /// Frontal camera like the AR.Drone 2.0's: 92° diagonal, wide-angle barrel lens.
    pub fn front_default() -> Self {
        CameraConfig {
            diagonal_fov_deg: Some(92.0),
            distortion: Distortion { k1: -0.25, k2: 0.07, p1: 0.0, p2: 0.0, k3: 0.0 },
            seed: 2,
            ..Self::down_default()
        }
    }

    /// An ideal pinhole camera (no distortion, perfect sensor), for tests and ground truth.
    pub fn ideal(width: u32, height: u32, horizontal_fov_deg: f64) -> Self {
        CameraConfig {
            width,
            height,
            diagonal_fov_deg: None,
            horizontal_fov_deg: Some(horizontal_fov_deg),
            intrinsics: None,
            distortion: Distortion::NONE,
            format: PixelFormat::Gray8,
            mount: MountConfig::default(),
            photometric: PhotometricConfig::ideal(),
            frame_rate_hz: 30.0,
            seed: 0,
        }
    }

    pub fn intrinsics(&self) -> Result<Intrinsics, RenderError> {
        if let Some(k) = self.intrinsics {
            if k.width != self.width || k.height != self.height {
                return Err(RenderError::InvalidConfig("intrinsics size differs from width/height".into()));
            }
            if !(k.fx > 0.0 && k.fy > 0.0 && k.fx.is_finite() && k.fy.is_finite()) {
                return Err(RenderError::InvalidConfig("fx and fy must be > 0".into()));
            }
            return Ok(k);
        }
        match (self.diagonal_fov_deg, self.horizontal_fov_deg) {
            (Some(d), _) => Intrinsics::from_diagonal_fov(self.width, self.height, d.to_radians()),
            (None, Some(h)) => Intrinsics::from_hfov(self.width, self.height, h.to_radians()),
            (None, None) => Err(RenderError::InvalidConfig("camera needs intrinsics or a field of view".into())),
        }
    }
}

/// Per-frame statistics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameStats {
    /// Obstacles whose bounding box was in view this frame.
    pub obstacles_in_view: usize,
    /// Pixels that went through ray casting (per sub-pose).
    pub ray_cast_pixels: usize,
    /// Exposure gain applied.
    pub gain: f32,
}

/// The renderer shared by both cameras.
pub struct CameraRenderer {
    camera: PinholeCamera,
    mount: CameraMount,
    format: PixelFormat,
    rays: RayTable,
    photometric: Photometric,
    frame_dt: f32,
    scene: Arc<Scene>,
    radiance: Vec<u16>,
    accum: Vec<u32>,
    /// Per-row scratch: obstacle spans, obstacles with their columns, the ray caster.
    spans: Vec<(usize, usize)>,
    cols: Vec<(usize, usize, usize)>,
    caster: RowCaster,
}

impl CameraRenderer {
    pub fn new(config: &CameraConfig, nominal: CameraMount, scene: Arc<Scene>) -> Result<Self, RenderError> {
        let k = config.intrinsics()?;
        if !config.distortion.to_opencv().iter().all(|c| c.is_finite()) {
            return Err(RenderError::InvalidConfig("distortion coefficients must be finite".into()));
        }
        if !(config.frame_rate_hz > 0.0 && config.frame_rate_hz.is_finite()) {
            return Err(RenderError::InvalidConfig("frame_rate_hz must be > 0".into()));
        }
        let camera = PinholeCamera::new(k, config.distortion);
        let m = &config.mount;
        let mount = nominal.adjusted(
            m.roll_deg.to_radians(),
            m.pitch_deg.to_radians(),
            m.yaw_deg.to_radians(),
            Vector3::new(m.offset_m[0], m.offset_m[1], m.offset_m[2]),
        );
        let n = (k.width * k.height) as usize * config.format.bytes_per_pixel();
        Ok(CameraRenderer {
            rays: RayTable::new(&camera),
            camera,
            mount,
            format: config.format,
            photometric: Photometric::new(config.photometric, config.seed)?,
            frame_dt: (1.0 / config.frame_rate_hz) as f32,
            scene,
            radiance: vec![0; n],
            accum: Vec::new(),
            spans: Vec::new(),
            cols: Vec::new(),
            caster: RowCaster::default(),
        })
    }

    pub fn model(&self) -> &PinholeCamera {
        &self.camera
    }
    pub fn mount(&self) -> &CameraMount {
        &self.mount
    }
    pub fn format(&self) -> PixelFormat {
        self.format
    }
    pub fn width(&self) -> usize {
        self.camera.intrinsics.width as usize
    }
    pub fn height(&self) -> usize {
        self.camera.intrinsics.height as usize
    }
    /// Bytes of one packed row.
    pub fn min_stride(&self) -> usize {
        self.width() * self.format.bytes_per_pixel()
    }
    /// Bytes needed for a frame with row stride `stride`.
    pub fn frame_len(&self, stride: usize) -> usize {
        stride * (self.height() - 1) + self.min_stride()
    }
    pub fn to_opencv_yaml(&self) -> String {
        self.camera.to_opencv_yaml()
    }
    pub fn scene(&self) -> &Arc<Scene> {
        &self.scene
    }
    /// Replaces the scene (moving obstacles: [`Scene::at_time`]).
    pub fn set_scene(&mut self, scene: Arc<Scene>) {
        self.scene = scene;
    }
    /// Scripted exposure change (e.g. lights dimmed): multiplies the configured gain.
    pub fn set_scripted_gain(&mut self, gain: f32) {
        self.photometric.scripted_gain = gain.max(0.0);
    }
    /// The camera's world pose for a body pose.
    pub fn camera_pose(&self, body: &BodyPose) -> CameraPose {
        self.mount.camera_pose(body)
    }

    /// Renders the frame seen from `pose` into `out` (rows `stride` bytes apart).
    pub fn render(&mut self, pose: &CameraPose, out: &mut [u8], stride: usize) -> Result<FrameStats, RenderError> {
        self.render_exposure(pose, pose, out, stride)
    }

    /// Renders a frame whose exposure spans the poses `open` .. `close`: with
    /// `motion_blur_samples` = n > 1 the image is the average of n sub-poses evenly spread
    /// over the span (box shutter), else the pose halfway.
    pub fn render_exposure(&mut self, open: &CameraPose, close: &CameraPose, out: &mut [u8], stride: usize) -> Result<FrameStats, RenderError> {
        self.check_out(out.len(), stride)?;
        let n = self.photometric.config.motion_blur_samples.max(1) as usize;
        let mut stats = FrameStats::default();
        if n == 1 {
            let mid = open.interpolate(close, 0.5);
            stats = self.geometry(&mid);
        } else {
            self.accum.clear();
            self.accum.resize(self.radiance.len(), 0);
            for i in 0..n {
                let s = (i as f64 + 0.5) / n as f64;
                let st = self.geometry(&open.interpolate(close, s));
                stats.obstacles_in_view = stats.obstacles_in_view.max(st.obstacles_in_view);
                stats.ray_cast_pixels = stats.ray_cast_pixels.max(st.ray_cast_pixels);
                for (a, r) in self.accum.iter_mut().zip(&self.radiance) {
                    *a += *r as u32;
                }
            }
            let half = n as u32 / 2;
            for (r, a) in self.radiance.iter_mut().zip(&self.accum) {
                *r = ((*a + half) / n as u32) as u16;
            }
        }
        let fx = self.photometric.next_frame(self.frame_dt);
        stats.gain = fx.gain;
        let (w, h) = (self.width(), self.height());
        match self.format {
            PixelFormat::Gray8 => expose::<1>(&self.photometric.config, &fx, &self.radiance, w, h, out, stride),
            PixelFormat::Bgr8 => expose::<3>(&self.photometric.config, &fx, &self.radiance, w, h, out, stride),
        }
        Ok(stats)
    }

    fn check_out(&self, len: usize, stride: usize) -> Result<(), RenderError> {
        if stride < self.min_stride() {
            return Err(RenderError::BadBuffer(format!("stride {stride} < row size {}", self.min_stride())));
        }
        let need = self.frame_len(stride);
        if len < need {
            return Err(RenderError::BadBuffer(format!("buffer of {len} bytes, the frame needs {need}")));
        }
        Ok(())
    }

    /// Geometry pass into `self.radiance`.
    fn geometry(&mut self, pose: &CameraPose) -> FrameStats {
        match self.format {
            PixelFormat::Gray8 => self.geometry_c::<1>(pose),
            PixelFormat::Bgr8 => self.geometry_c::<3>(pose),
        }
    }

    fn geometry_c<const C: usize>(&mut self, pose: &CameraPose) -> FrameStats {
        let scene = self.scene.clone();
        let k = self.camera.intrinsics;
        let (w, h) = (self.width(), self.height());
        let gf = GroundFrame::new(&scene.ground, pose, &k, &scene.lighting);
        let tex = &*scene.ground.texture;
        let bg = &scene.background;
        let lut = !self.camera.distortion.is_zero();
        let active = self.cull(&scene, pose);
        let r32: Matrix3<f32> = pose.world_from_camera.matrix().cast::<f32>();
        let l = &scene.lighting;
        let light = FrameLight {
            ambient: l.ambient,
            diffuse: l.diffuse,
            to_sun: l.to_sun.cast::<f32>(),
            focal: (0.5 * (k.fx + k.fy)) as f32,
        };
        let mut stats = FrameStats { obstacles_in_view: active.len(), ..Default::default() };
        let frame = CastFrame { scene: &scene, active: &active, ground: &gf, light: &light, r: &r32 };
        let (mut spans, mut cols) = (std::mem::take(&mut self.spans), std::mem::take(&mut self.cols));
        for v in 0..h {
            let row = &mut self.radiance[C * v * w..C * (v + 1) * w];
            let xy = &self.rays.xy[2 * v * w..2 * (v + 1) * w];
            // Obstacles whose rectangle this row crosses, the row's columns inside it, and
            // those columns merged into spans.
            spans.clear();
            cols.clear();
            let (ry0, ry1) = self.rays.row_y[v];
            for (i, a) in active.iter().enumerate() {
                if ry1 >= a.bounds[2] && ry0 <= a.bounds[3] {
                    let (c0, c1) = self.rays.row_columns(v, a.bounds[0], a.bounds[1]);
                    if c0 <= c1 {
                        spans.push((c0, c1));
                        cols.push((i, c0, c1));
                    }
                }
            }
            merge_spans(&mut spans);
            // Ground and background between the spans on the chunked fast path.
            let mut u = 0;
            for &(s0, s1) in spans.iter().chain(std::iter::once(&(w, w))) {
                if u < s0 {
                    if lut {
                        span_table::<C>(tex, &gf, bg, xy, u, s0, row);
                    } else {
                        span_pinhole::<C>(tex, &gf, bg, &k, v, u, s0, row);
                    }
                }
                u = s1 + 1;
            }
            if !spans.is_empty() {
                self.caster.cast::<C>(&frame, &cols, &spans, xy, row);
                stats.ray_cast_pixels += spans.iter().map(|(s0, s1)| s1 + 1 - s0).sum::<usize>();
            }
        }
        (self.spans, self.cols) = (spans, cols);
        stats
    }

    /// Obstacles whose bounding box projects into the image, with their prepared parts.
    fn cull(&self, scene: &Scene, pose: &CameraPose) -> Vec<ActiveObstacle> {
        let inv = pose.world_from_camera.inverse();
        let (w, h) = (self.width(), self.height());
        // Normalised bounds of the whole image (from the ray table).
        let img = [self.rays.col_x[0].0, self.rays.col_x[w - 1].1, self.rays.row_y[0].0, self.rays.row_y[h - 1].1];
        let mut out = Vec::new();
        for (oi, o) in scene.obstacles.iter().enumerate() {
            let (lo, hi) = (o.aabb_min, o.aabb_max);
            let b = match clipped_bounds(&inv, &pose.position, &lo, &hi) {
                Some(b) => b,
                None => continue, // entirely behind the camera
            };
            if b[1] < img[0] || b[0] > img[1] || b[3] < img[2] || b[2] > img[3] {
                continue;
            }
            let parts: Vec<(usize, PreparedShape)> =
                o.parts.iter().enumerate().filter_map(|(pi, p)| PreparedShape::prepare(&p.shape, &pose.position).map(|s| (pi, s))).collect();
            if parts.is_empty() {
                continue;
            }
            // Some column's rays must fall inside [x0, x1].
            let (lo_u, hi_u) = self.rays.columns(b[0], b[1]);
            if lo_u > hi_u {
                continue;
            }
            out.push(ActiveObstacle { parts, obstacle: oi, bounds: b });
        }
        out
    }
}

/// Normalised-image bounds (x0, x1, y0, y1) of the part of the world box [lo, hi] in front
/// of the near plane: its in-front corners plus the points where its 12 edges cross the
/// near plane (the projection of the clipped box is the hull of those). `None` when the
/// whole box is behind. A box straddling the camera plane (a wall taller than the flight
/// altitude seen by the downward camera) thus gets a finite, usually off-image, rectangle
/// instead of the whole image.
fn clipped_bounds(inv: &nalgebra::Rotation3<f64>, o: &Vector3<f64>, lo: &Vector3<f64>, hi: &Vector3<f64>) -> Option<[f32; 4]> {
    let near = NEAR as f64;
    let corners: [Vector3<f64>; 8] = std::array::from_fn(|i| {
        let p = Vector3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        );
        inv * (p - o)
    });
    let mut b = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
    let mut add = |c: &Vector3<f64>| {
        let (x, y) = (c.x / c.z, c.y / c.z);
        b = [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)];
    };
    let mut any = false;
    for (i, c) in corners.iter().enumerate() {
        if c.z >= near {
            add(c);
            any = true;
        }
        for bit in [1, 2, 4] {
            let j = i | bit;
            if j == i {
                continue;
            }
            let d = &corners[j];
            if (c.z >= near) != (d.z >= near) {
                let s = (near - c.z) / (d.z - c.z);
                add(&(c + (d - c) * s));
            }
        }
    }
    // An edge crossing needs an endpoint in front, so no corner in front = nothing.
    any.then(|| b.map(|v| v as f32))
}

/// Sorts inclusive pixel spans and merges overlapping or touching ones.
fn merge_spans(spans: &mut Vec<(usize, usize)>) {
    if spans.len() < 2 {
        return;
    }
    spans.sort_unstable();
    let mut j = 0;
    for i in 1..spans.len() {
        if spans[i].0 <= spans[j].1 + 1 {
            spans[j].1 = spans[j].1.max(spans[i].1);
        } else {
            j += 1;
            spans[j] = spans[i];
        }
    }
    spans.truncate(j + 1);
}

macro_rules! camera_kind {
    ($(#[$doc:meta])* $name:ident, $mount:expr, $preset:ident) => {
        $(#[$doc])*
        pub struct $name(pub CameraRenderer);

        impl $name {
            /// Camera with `config` over `scene`.
            pub fn new(config: &CameraConfig, scene: Arc<Scene>) -> Result<Self, RenderError> {
                Ok($name(CameraRenderer::new(config, $mount, scene)?))
            }
            /// The preset configuration of this camera.
            pub fn default_config() -> CameraConfig {
                CameraConfig::$preset()
            }
            /// Renders what the camera sees from `pose` into `out` (rows `stride` bytes apart).
            pub fn render(&mut self, pose: &CameraPose, out: &mut [u8], stride: usize) -> Result<FrameStats, RenderError> {
                self.0.render(pose, out, stride)
            }
            /// Renders for a body pose (the mounting applied).
            pub fn render_body(&mut self, body: &BodyPose, out: &mut [u8], stride: usize) -> Result<FrameStats, RenderError> {
                let pose = self.0.camera_pose(body);
                self.0.render(&pose, out, stride)
            }
            /// Renders an exposure spanning two poses (motion blur if configured).
            pub fn render_exposure(&mut self, open: &CameraPose, close: &CameraPose, out: &mut [u8], stride: usize) -> Result<FrameStats, RenderError> {
                self.0.render_exposure(open, close, out, stride)
            }
            /// The camera's world pose for a body pose: what goes on `sim/truth` with the frame.
            pub fn camera_pose(&self, body: &BodyPose) -> CameraPose {
                self.0.camera_pose(body)
            }
            pub fn model(&self) -> &PinholeCamera {
                self.0.model()
            }
            pub fn format(&self) -> PixelFormat {
                self.0.format()
            }
            pub fn width(&self) -> usize {
                self.0.width()
            }
            pub fn height(&self) -> usize {
                self.0.height()
            }
            pub fn min_stride(&self) -> usize {
                self.0.min_stride()
            }
            pub fn frame_len(&self, stride: usize) -> usize {
                self.0.frame_len(stride)
            }
            /// The camera's calibration as OpenCV YAML.
            pub fn to_opencv_yaml(&self) -> String {
                self.0.to_opencv_yaml()
            }
            pub fn set_scripted_gain(&mut self, gain: f32) {
                self.0.set_scripted_gain(gain)
            }
            /// Replaces the scene (moving obstacles).
            pub fn set_scene(&mut self, scene: Arc<Scene>) {
                self.0.set_scene(scene)
            }
        }
    };
}

camera_kind!(
    /// Downward camera (optical axis = body +z, image top = forward).
    DownCamera,
    CameraMount::downward(),
    down_default
);
camera_kind!(
    /// Frontal camera (optical axis = body +x).
    FrontCamera,
    CameraMount::frontal(),
    front_default
);
