//! `vnav bench obstacle`: the obstacle detector (vnav-obstacle) in lock-step
//! simulation with the simulator's frontal camera (vnav-sim `FrontCamera`,
//! no bus), the seed's two scenarios of Sec. 4.2 / Table 4.1:
//! - **flight**: the vehicle flies straight at 0.5-2 m/s towards an obstacle
//!   in its path (the detector gets the true forward speed, as from
//!   `vehicle/state`);
//! - **hover**: the vehicle hovers and the obstacle comes at it at 0.5-2 m/s
//!   (the scene is rebuilt each frame with the obstacle moved; the detector
//!   gets speed 0 and assumes its configured 1 m/s approach).
//!
//! Obstacles: people (0.5-0.7 × 1.7-1.9 m panels with the astronaut photo),
//! boxes, pillars, trees and walls (photos or tiled textures, random sizes,
//! tints, placement), and textureless walls; indoor (hall light, gravel floor,
//! textured back wall) and outdoor (sun, grass, sky, far trees). Each
//! approach starts 2.4-3.0 m from the obstacle's surface and ends at 0.4 m (hover:
//! at 0.4 m and 0.5 s to contact, so its whole scoring window is flown);
//! 640×360 at 30 Hz with the simulator's AR.Drone-like frontal lens (92°
//! diagonal, barrel distortion), sensor noise, exposure drift and a small
//! attitude wobble.
//!
//! Scoring (per encounter):
//! - the distance to the obstacle is to its nearest part inside the
//!   controller's safety envelope flying on: the vehicle's body (0.52 × 0.13 m,
//!   the controller's `uav_width_m` × `uav_height_m`) grown by Eq. 5.11's 20 cm
//!   each side, what the avoidance keeps clear (the obstacle "situated in the
//!   UAV path" of Table 4.1). For a tree whose crown hangs into that band this
//!   is the crown, which the vehicle meets before the trunk. The same rate
//!   scored on the bare body (the definition until session 7) is printed
//!   beside it: a crown in the envelope but above the body is then not in the
//!   path, and detecting it 1 s before it reaches the envelope is "early";
//! - textured, flight: success when the first detection happens with the
//!   surface between 0.5 and 1.2 m (the target); earlier is "early",
//!   none before 0.5 m "missed";
//! - textured, hover: the detector cannot know the obstacle's speed, so it
//!   keeps the time to contact instead (1 m at the assumed 1 m/s): success
//!   when the first detection's true time to contact is 0.5-1.2 s, i.e. the
//!   same window at the assumed speed;
//! - textureless walls: success when the detector says "cannot see" (or
//!   detects) before 0.5 m: the controller slows down;
//! - the free zones: at the first detection, the lateral and the vertical
//!   zone Algorithm 7 picks are judged against the obstacle's drawn parts
//!   (rays through the lens model): "clears" when under 10 % of the zone sees
//!   the obstacle, "passes" when the obstacle ends inside the ROI on that
//!   side (the zone's outer 8 px strip sees under 10 % of it), so steering
//!   that way leads past it (walls wider than the view are not counted);
//! - negatives (objects passing 1.0-2.0 m beside the path, static scenes
//!   while hovering, sideways flight, forward flight with nothing within 6 m):
//!   a false alarm is a run of detected frames (one alarm per onset), per 10
//!   minutes of this obstacle-free flight.
//!
//! Timing: a separate single-threaded pass (OpenCV on one thread) over
//! rendered approaches, per `process` call, with the ROI and with the whole
//! image; CPU time of the calling thread and wall time.

use std::f64::consts::PI;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use vnav_obstacle::{CameraIntrinsics, Detection, ObstacleConfig, ObstacleDetector, Rect, intrinsics_from_yaml};
use vnav_sim::render::{
    Background, BodyPose, CameraConfig, CameraPose, FrontCamera, GroundLayer, Lighting, Mapping, MipTexture, Obstacle, PinholeCamera, PixelFormat, Scene,
    Surface, Texture, asset_dir, front::Shape,
};

use crate::stats::quantile;

/// A traced frame's expansion against its thresholds: scale, ratio(mkp) (Eq. 4.5) and
/// ratio(C) (Eq. 4.6), each as measured/threshold, and the frame interval.
fn trace_ratios(d: &Detection) -> String {
    format!(
        "scale {:.3}/{:.3} mkp {:.3}/{:.3} C {:.3}/{:.3} dt {:.3}",
        d.scale,
        d.thresholds.c.sqrt(),
        d.ratio_mkp,
        d.thresholds.mkp,
        d.ratio_c,
        d.thresholds.c,
        d.interval_s
    )
}

pub struct Options {
    /// Approach encounters (textured and textureless, both scenarios).
    pub encounters: usize,
    /// Negative segments of 4 s each.
    pub negatives: usize,
    pub threads: usize,
    pub seed: u64,
    /// The detector's config (`--config`; the library's defaults otherwise).
    pub config: ObstacleConfig,
}

const W: u32 = 640;
const H: u32 = 360;
const FPS: f64 = 30.0;
const END_M: f64 = 0.4;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum Kind {
    Person,
    Box,
    Pillar,
    Tree,
    Wall,
    Textureless,
}

impl Kind {
    const ALL: [Kind; 6] = [Kind::Person, Kind::Box, Kind::Pillar, Kind::Tree, Kind::Wall, Kind::Textureless];
    fn name(self) -> &'static str {
        match self {
            Kind::Person => "person",
            Kind::Box => "box",
            Kind::Pillar => "pillar",
            Kind::Tree => "tree",
            Kind::Wall => "wall",
            Kind::Textureless => "textureless_wall",
        }
    }
}

struct Textures {
    astronaut: Arc<MipTexture>,
    coffee: Arc<MipTexture>,
    rocket: Arc<MipTexture>,
    chelsea: Arc<MipTexture>,
    brick: Arc<MipTexture>,
    gravel: Arc<MipTexture>,
    grass: Arc<MipTexture>,
    /// The textures most of whose area is flat ([`LOW_TEXTURE_SHARE`]).
    low_texture: Vec<Arc<MipTexture>>,
}

/// A texture with less than this share of 16 × 16-texel blocks varying by
/// ≥ 2 gray levels (the sensor's read noise) is a low-texture surface. Measured
/// (`texture_shares`): astronaut 0.90, coffee 0.93, chelsea 0.98, brick 0.77,
/// gravel and grass 1.00, and rocket.jpg 0.44: a night photograph, a black sky
/// around the rocket. A box face covered with it is 8-22 DN (p5-p95) outdoors in
/// its own shadow, 24-55 DN indoors, mostly a smooth gradient: under 8 keypoints
/// on the face, so no surface to fit (session 5: all 16 box failures of the
/// session-4 full run wore it). Such boxes are scored like the textureless walls.
const LOW_TEXTURE_SHARE: f64 = 0.6;

impl Textures {
    fn load() -> Result<Self> {
        let mut low_texture = Vec::new();
        let mut l = |n: &str| -> Result<Arc<MipTexture>> {
            let p = asset_dir().join(n);
            let t = Texture::from_path(&p).with_context(|| format!("texture {}", p.display()))?;
            let m = Arc::new(MipTexture::new(&t));
            if textured_share(&t, 2.0) < LOW_TEXTURE_SHARE {
                low_texture.push(m.clone());
            }
            Ok(m)
        };
        Ok(Self {
            astronaut: l("astronaut.png")?,
            coffee: l("coffee.png")?,
            rocket: l("rocket.jpg")?,
            chelsea: l("chelsea.png")?,
            brick: l("brick.png")?,
            gravel: l("gravel.png")?,
            grass: l("grass.png")?,
            low_texture,
        })
    }

    /// Whether any part of the obstacle wears a low-texture photograph.
    fn low_texture(&self, o: &Obstacle) -> bool {
        o.parts.iter().any(|p| matches!(&p.surface, Surface::Textured { texture, .. } if self.low_texture.iter().any(|l| Arc::ptr_eq(l, texture))))
    }
}

/// The share of a texture's 16 × 16-texel blocks whose gray level varies by
/// at least `min_std` (standard deviation, gray levels at tint 1): how much of
/// a face covered with it has texture a keypoint detector can use.
fn textured_share(t: &Texture, min_std: f64) -> f64 {
    const B: usize = 16;
    let (bw, bh) = (t.width / B, t.height / B);
    if bw == 0 || bh == 0 {
        return 0.0;
    }
    let mut n = 0usize;
    for by in 0..bh {
        for bx in 0..bw {
            let (mut s, mut s2) = (0.0, 0.0);
            for y in by * B..(by + 1) * B {
                for &g in &t.gray[y * t.width + bx * B..y * t.width + (bx + 1) * B] {
                    s += g as f64;
                    s2 += (g as f64) * (g as f64);
                }
            }
            let m = s / (B * B) as f64;
            n += usize::from((s2 / (B * B) as f64 - m * m).max(0.0).sqrt() >= min_std);
        }
    }
    n as f64 / (bw * bh) as f64
}

fn tint(r: &mut ChaCha8Rng, lo: f32, hi: f32) -> [f32; 3] {
    let g = r.random_range(lo..hi);
    [g * r.random_range(0.9..1.1), g * r.random_range(0.9..1.1), g * r.random_range(0.9..1.1)]
}

fn fit(t: &Arc<MipTexture>, tint: [f32; 3]) -> Surface {
    Surface::Textured { texture: t.clone(), mapping: Mapping::Fit, tint }
}

fn tile(t: &Arc<MipTexture>, m_per_px: f64, tint: [f32; 3]) -> Surface {
    Surface::Textured { texture: t.clone(), mapping: Mapping::Tile { m_per_px: m_per_px as f32 }, tint }
}

/// A random textured surface for a box, pillar or wall.
fn object_surface(r: &mut ChaCha8Rng, tx: &Textures, photos: bool) -> Surface {
    let t = tint(r, 0.75, 1.15);
    match r.random_range(0..if photos { 5 } else { 3 }) {
        0 => tile(&tx.brick, r.random_range(0.002..0.004), t),
        1 => tile(&tx.gravel, r.random_range(0.0015..0.003), t),
        2 => tile(&tx.grass, r.random_range(0.002..0.004), t),
        3 => fit(&tx.coffee, t),
        _ => fit(if r.random_bool(0.5) { &tx.rocket } else { &tx.chelsea }, t),
    }
}

/// One obstacle with its collision geometry, relative to a path along +north
/// at east = 0.
struct Placed {
    obstacle: Obstacle,
    /// Distance (m) along the path from north coordinate `x` (at height `h`
    /// above ground, `y` east) to the obstacle's surface, if the path hits it.
    geom: Geom,
}

#[derive(Clone, Copy)]
enum Geom {
    /// Vertical plane facing south at north `x0`, spanning east `y0..y1`.
    Plane { x0: f64, y0: f64, y1: f64, top: f64 },
    /// Vertical cylinder (centre n/e, radius, top height).
    Cylinder { n: f64, e: f64, r: f64, top: f64 },
    /// Tree: trunk cylinder + ellipsoidal crown (centre height, half height, radius).
    Tree { n: f64, e: f64, trunk: f64, hc: f64, hh: f64, rc: f64 },
}

/// The vehicle's frontal cross-section, width × height (m): the
/// controller's `uav_width_m` / `uav_height_m` (deploy/config/controller.toml,
/// the AR.Drone 2.0 body of the seed, Sec. 4.3).
const BODY_M: (f64, f64) = (0.52, 0.13);
/// Eq. 5.11's margin each side of the body (the controller's `margin_m`).
const SAFETY_MARGIN_M: f64 = 0.2;

impl Geom {
    /// Distance (m) from north `x` to the nearest part of the obstacle the
    /// vehicle's body (camera at east 0, height `alt`) would strike flying on
    /// along +north: the obstacle "situated in the UAV path" of Table 4.1.
    /// For a tree whose crown hangs into the body's height band this is the
    /// crown, which the vehicle meets before the trunk. Sampled on a 9 × 5
    /// grid over the cross-section (its edges included).
    fn in_path(&self, x: f64, alt: f64) -> Option<f64> {
        self.within(x, alt, BODY_M.0 / 2.0, BODY_M.1 / 2.0, 4)
    }

    /// Distance from north `x` to the nearest part inside the controller's
    /// safety envelope flying on: the body grown by Eq. 5.11's margin each side
    /// (sampled on a 17 × 9 grid, edges included).
    fn in_envelope(&self, x: f64, alt: f64) -> Option<f64> {
        self.within(x, alt, BODY_M.0 / 2.0 + SAFETY_MARGIN_M, BODY_M.1 / 2.0 + SAFETY_MARGIN_M, 8)
    }

    /// Nearest part ahead within `hw` sideways and `hh` up or down of the camera,
    /// sampled on a (2n + 1) × (n + 1) grid, edges included.
    fn within(&self, x: f64, alt: f64, hw: f64, hh: f64, n: usize) -> Option<f64> {
        let (nf, hf) = (n as f64, n as f64 / 2.0);
        (0..=2 * n)
            .flat_map(|i| (0..=n).map(move |j| (-hw + hw * i as f64 / nf, alt - hh + hh * j as f64 / hf)))
            .filter_map(|(y, h)| self.distance(x, y, h))
            .min_by(f64::total_cmp)
    }

    fn distance(&self, x: f64, y: f64, h: f64) -> Option<f64> {
        let circle = |n: f64, e: f64, r: f64| -> Option<f64> {
            let dy = y - e;
            (dy.abs() < r).then(|| n - x - (r * r - dy * dy).sqrt())
        };
        match *self {
            Geom::Plane { x0, y0, y1, top } => (y >= y0 && y <= y1 && h <= top).then_some(x0 - x),
            Geom::Cylinder { n, e, r, top } => {
                if h <= top {
                    circle(n, e, r)
                } else {
                    None
                }
            }
            Geom::Tree { n, e, trunk, hc, hh, rc } => {
                let mut d = if h <= hc { circle(n, e, trunk) } else { None };
                let z = (h - hc) / hh;
                if z.abs() < 1.0
                    && let Some(c) = circle(n, e, rc * (1.0 - z * z).sqrt())
                {
                    d = Some(d.map_or(c, |t: f64| t.min(c)));
                }
                d
            }
        }
    }
}

/// An obstacle of `kind` whose surface in the path is at north `x_s`, with
/// the path at east `y_path`, camera height `alt`.
fn make_obstacle(kind: Kind, r: &mut ChaCha8Rng, tx: &Textures, x_s: f64, alt: f64) -> Placed {
    match kind {
        Kind::Person => {
            let (w, h) = (r.random_range(0.5..0.7), r.random_range(1.7..1.9));
            let e = r.random_range(-0.25..0.25) * w;
            let o = Obstacle::panel(Vector3::new(x_s, e, 0.0), 0.0, w, h, fit(&tx.astronaut, tint(r, 0.8, 1.15)));
            Placed { obstacle: o, geom: Geom::Plane { x0: x_s, y0: e - w / 2.0, y1: e + w / 2.0, top: h } }
        }
        Kind::Box => {
            let (l, w, h) = (r.random_range(0.5..1.0), r.random_range(0.6..1.2), alt + r.random_range(0.3..0.7));
            let e = r.random_range(-0.25..0.25) * w;
            let o = Obstacle::cuboid(Vector3::new(x_s + l / 2.0, e, 0.0), 0.0, l, w, h, object_surface(r, tx, true));
            Placed { obstacle: o, geom: Geom::Plane { x0: x_s, y0: e - w / 2.0, y1: e + w / 2.0, top: h } }
        }
        Kind::Pillar => {
            let rad = r.random_range(0.15..0.4);
            let e = r.random_range(-0.3..0.3) * rad;
            let top = r.random_range(2.5..4.0);
            let o = Obstacle::pillar(Vector3::new(x_s + rad, e, 0.0), rad, top, object_surface(r, tx, false));
            Placed { obstacle: o, geom: Geom::Cylinder { n: x_s + rad, e, r: rad, top } }
        }
        Kind::Tree => {
            let height: f64 = r.random_range(2.5..4.0);
            let trunk = r.random_range(0.12..0.25);
            let rc = r.random_range(0.8..1.3);
            let hh = (0.3 * height).min(1.2 * rc).max(1e-3);
            let hc = height - hh;
            let e = r.random_range(-0.3..0.3) * trunk;
            // Where the path meets the tree: the crown if it hangs into the
            // vehicle's body height, else the trunk.
            let g0 = Geom::Tree { n: 0.0, e, trunk, hc, hh, rc };
            let off = -g0.in_path(0.0, alt).unwrap_or(-trunk);
            let n = x_s + off;
            let bark = tile(&tx.gravel, r.random_range(0.0015..0.003), [0.75, 0.6, 0.45]);
            let leaves = tile(&tx.grass, r.random_range(0.002..0.004), [0.55, 0.95, 0.45]);
            let o = Obstacle::tree(Vector3::new(n, e, 0.0), height, trunk, rc, bark, leaves);
            Placed { obstacle: o, geom: Geom::Tree { n, e, trunk, hc, hh, rc } }
        }
        Kind::Wall | Kind::Textureless => {
            let w = r.random_range(4.0..8.0);
            let e = r.random_range(-0.3..0.3) * w;
            let surface = if kind == Kind::Wall {
                // Tiled textures: a photo stretched over metres is a blur up close.
                object_surface(r, tx, false)
            } else {
                let g = r.random_range(110..210u8);
                Surface::Flat { rgb: [g, g, g.saturating_sub(5)] }
            };
            let o = Obstacle::panel(Vector3::new(x_s, e, 0.0), 0.0, w, 3.0, surface);
            Placed { obstacle: o, geom: Geom::Plane { x0: x_s, y0: e - w / 2.0, y1: e + w / 2.0, top: 3.0 } }
        }
    }
}

/// Ground, light and background clutter of an environment, for a path
/// ending near north `x_end`.
fn base_scene(indoor: bool, r: &mut ChaCha8Rng, tx: &Textures, x_end: f64) -> Scene {
    let ground = if indoor {
        GroundLayer { texture: tx.gravel.clone(), m_per_px: r.random_range(0.003..0.005), origin_ne: [r.random_range(0.0..5.0), r.random_range(0.0..5.0)], z: 0.0 }
    } else {
        GroundLayer { texture: tx.grass.clone(), m_per_px: r.random_range(0.004..0.006), origin_ne: [r.random_range(0.0..5.0), r.random_range(0.0..5.0)], z: 0.0 }
    };
    let mut s = Scene::new(ground);
    if indoor {
        s.lighting = Lighting::directional(r.random_range(0.6..0.8), r.random_range(0.15..0.3), 80f64.to_radians(), r.random_range(0.0..2.0 * PI));
        s.background = Background::indoor();
        // The hall's far wall.
        let d = x_end + r.random_range(7.0..12.0);
        s.obstacles.push(Obstacle::panel(Vector3::new(d, r.random_range(-2.0..2.0), 0.0), 0.0, 20.0, 4.0, object_surface(r, tx, false)));
    } else {
        s.lighting = Lighting::directional(0.35, 0.65, r.random_range(30f64..65.0).to_radians(), r.random_range(0.0..2.0 * PI));
        s.background = Background::outdoor();
        for _ in 0..3 {
            let n = x_end + r.random_range(8.0..20.0);
            let e = r.random_range(-10.0..10.0);
            let bark = tile(&tx.gravel, 0.003, [0.75, 0.6, 0.45]);
            let leaves = tile(&tx.grass, 0.004, [0.55, 0.95, 0.45]);
            s.obstacles.push(Obstacle::tree(Vector3::new(n, e, 0.0), r.random_range(4.0..7.0), 0.2, r.random_range(1.5..2.5), bark, leaves));
        }
    }
    s
}

fn camera_config(seed: u64) -> CameraConfig {
    let mut c = CameraConfig::front_default();
    c.width = W;
    c.height = H;
    c.format = PixelFormat::Gray8;
    c.frame_rate_hz = FPS;
    c.seed = seed;
    c
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scenario {
    Flight,
    Hover,
}

/// The outcome of one approach.
#[derive(Debug, Clone)]
struct Encounter {
    index: u64,
    kind: Kind,
    /// A box whose faces wear a low-texture photograph ([`LOW_TEXTURE_SHARE`]).
    low_texture: bool,
    indoor: bool,
    scenario: Scenario,
    speed: f64,
    /// Distance (m) and true time to contact (s) at the first detection, to the
    /// nearest part inside the controller's safety envelope (body + Eq. 5.11's
    /// 20 cm each side): what every rate but the body's is scored on.
    first: Option<(f64, f64)>,
    /// The same to the nearest part the bare body would strike (the scoring
    /// before session 8): the rate printed beside.
    first_body: Option<(f64, f64)>,
    /// First "cannot see" or detection at ≥ 0.5 m (textureless scoring).
    flagged_before_half_m: bool,
    very_close_before_end: bool,
    /// Evaluated frames, of them "cannot see", while the scoring window was
    /// open (surface ≥ 0.5 m away; hover: ≥ 0.5 s to contact).
    evaluated: usize,
    cannot_see: usize,
    /// Largest expansion scale and its per-interval excess `(s − 1)/Δt`
    /// (1/s, the inverse time to contact) seen then: why a miss was missed.
    max_scale: f64,
    max_inverse_ttc: f64,
    /// The (lateral, vertical) zones of Algorithm 7 against the truth.
    zones: Option<ZoneTruth>,
    frames: usize,
}

impl Encounter {
    fn textured(&self) -> bool {
        self.kind != Kind::Textureless && !self.low_texture
    }
    /// The row of the tables: the kind, low-texture boxes apart.
    fn type_name(&self) -> &'static str {
        if self.low_texture { "box_low_texture" } else { self.kind.name() }
    }
    /// Success as a textured obstacle (the rate before session 5
    /// set the low-texture boxes apart).
    fn success_as_textured(&self) -> bool {
        in_window(self.scenario, self.first)
    }
    /// Success of a textured obstacle scored on the bare body.
    fn success_body(&self) -> bool {
        in_window(self.scenario, self.first_body)
    }
    /// Success as in the module docs.
    fn success(&self) -> bool {
        if !self.textured() {
            // Cannot see (the controller slows down) or an obstacle, in time.
            return self.flagged_before_half_m || self.success_as_textured();
        }
        self.success_as_textured()
    }
    fn early(&self) -> bool {
        match (self.scenario, self.first) {
            (Scenario::Flight, Some((d, _))) => d > 1.2,
            (Scenario::Hover, Some((_, t))) => t > 1.2,
            _ => false,
        }
    }
}

/// The window: first detected 0.5-1.2 m away in flight, 0.5-1.2 s to
/// contact in hover.
fn in_window(scenario: Scenario, first: Option<(f64, f64)>) -> bool {
    match (scenario, first) {
        (Scenario::Flight, Some((d, _))) => (0.5..=1.2).contains(&d),
        (Scenario::Hover, Some((_, ttc))) => (0.5..=1.2).contains(&ttc),
        _ => false,
    }
}

/// Small attitude wobble of a flying multirotor (rad): two sines.
fn wobble(t: f64, a: [f64; 4]) -> (f64, f64) {
    (a[0] * (2.0 * PI * a[1] * t).sin(), a[2] * (2.0 * PI * a[3] * t + 1.0).sin())
}

/// Whether a world ray `origin + t·dir` (t > 5 cm) hits one of the obstacle's
/// rendered parts: the truth the free zones are judged against, taken from the
/// very shapes the frontal camera draws (cuboid sides, the tree's trunk and
/// crown, pillar caps), not from a bounding box.
fn ray_hits(o: &Obstacle, origin: &Vector3<f64>, dir: &Vector3<f64>) -> bool {
    const NEAR: f64 = 0.05;
    // Smallest root > NEAR of a·t² + b·t + c = 0 (both roots, for the caller's range test).
    let roots = |a: f64, b: f64, c: f64| -> [Option<f64>; 2] {
        let disc = b * b - 4.0 * a * c;
        if a.abs() < 1e-12 || disc < 0.0 {
            return [None, None];
        }
        let q = disc.sqrt();
        let ok = |t: f64| (t > NEAR).then_some(t);
        [ok((-b - q) / (2.0 * a)), ok((-b + q) / (2.0 * a))]
    };
    o.parts.iter().any(|part| match part.shape {
        Shape::Quad { centre, eu, ev, half_u, half_v, normal, .. } => {
            let den = normal.dot(dir);
            if den.abs() < 1e-12 {
                return false;
            }
            let t = normal.dot(&(centre - origin)) / den;
            let p = origin + dir * t - centre;
            t > NEAR && p.dot(&eu).abs() <= half_u && p.dot(&ev).abs() <= half_v
        }
        Shape::Cylinder { centre_ne, radius, z_top, z_bottom } => {
            let (ox, oy) = (origin.x - centre_ne[0], origin.y - centre_ne[1]);
            roots(dir.x * dir.x + dir.y * dir.y, 2.0 * (ox * dir.x + oy * dir.y), ox * ox + oy * oy - radius * radius)
                .into_iter()
                .flatten()
                .any(|t| (z_top..=z_bottom).contains(&(origin.z + t * dir.z)))
        }
        Shape::Disk { centre, radius } => {
            if dir.z.abs() < 1e-12 {
                return false;
            }
            let t = (centre.z - origin.z) / dir.z;
            let p = origin + dir * t - centre;
            t > NEAR && p.x * p.x + p.y * p.y <= radius * radius
        }
        Shape::Ellipsoid { centre, radii } => {
            let (oc, d) = ((origin - centre).component_div(&radii), dir.component_div(&radii));
            roots(d.dot(&d), 2.0 * oc.dot(&d), oc.dot(&oc) - 1.0).into_iter().any(|t| t.is_some())
        }
    })
}

/// Fraction of a full-image rectangle's pixels (sampled every 2 px) whose
/// ray, through the lens model the frame was rendered with (barrel
/// distortion included), hits the obstacle. `None` for an empty rectangle.
fn covered_fraction(model: &PinholeCamera, pose: &CameraPose, o: &Obstacle, rect: &Rect) -> Option<f64> {
    let (mut n, mut hit) = (0usize, 0usize);
    let mut v = rect.y0 + 1.0;
    while v < rect.y1 {
        let mut u = rect.x0 + 1.0;
        while u < rect.x1 {
            if let Some((x, y)) = model.pixel_to_normalised(u, v) {
                n += 1;
                let dir = pose.world_from_camera * Vector3::new(x, y, 1.0);
                hit += usize::from(ray_hits(o, &pose.position, &dir));
            }
            u += 2.0;
        }
        v += 2.0;
    }
    (n > 0).then(|| hit as f64 / n as f64)
}

/// How the free zones of the first detection lead past the obstacle, each
/// for the zone Algorithm 7 picks (process 1: the wider of τ_l, τ_r; process
/// 2: the wider of τ_u, τ_d; the next waypoint straight ahead, so ties go
/// left / down as in the controller's `choose_lateral` / `choose_vertical`):
/// - `clears`: the zone is non-empty and under 10 % of it sees the obstacle
///   (the hull of keypoints lies inside the obstacle's outline, so a thin
///   strip of it is expected at the zone's inner edge);
/// - `passable`: the obstacle ends inside the ROI on that side, i.e. the
///   zone's outer 8 px strip at the ROI's edge is non-empty and under 10 % of
///   it sees the obstacle: steering that way leads past it even when the
///   hull did not reach the outline.
#[derive(Debug, Clone, Copy, Default)]
struct ZoneTruth {
    clears: (bool, bool),
    passable: (bool, bool),
}

fn zone_truth(d: &Detection, model: &PinholeCamera, pose: &CameraPose, o: &Obstacle) -> Option<ZoneTruth> {
    const STRIP: f64 = 8.0;
    let z = d.free_zones?;
    let free = |r: Rect| covered_fraction(model, pose, o, &r).is_some_and(|f| f < 0.1);
    // The picked zone and its outer strip.
    let pick = |a: (f64, Rect, Rect), b: (f64, Rect, Rect)| -> (bool, bool) {
        let (tau, rect, strip) = if b.0 > a.0 { b } else { a };
        (tau > 0.0 && free(rect), tau > 0.0 && free(strip))
    };
    let (l, r, u, dn) = (z.left, z.right, z.up, z.down);
    let lat = pick(
        (z.tau_l, l, Rect { x1: (l.x0 + STRIP).min(l.x1), ..l }),
        (z.tau_r, r, Rect { x0: (r.x1 - STRIP).max(r.x0), ..r }),
    );
    let vert = pick(
        (z.tau_d, dn, Rect { y0: (dn.y1 - STRIP).max(dn.y0), ..dn }),
        (z.tau_u, u, Rect { y1: (u.y0 + STRIP).min(u.y1), ..u }),
    );
    Some(ZoneTruth { clears: (lat.0, vert.0), passable: (lat.1, vert.1) })
}

struct Worker {
    tx: Textures,
    cam: FrontCamera,
    intr: CameraIntrinsics,
    buf: Vec<u8>,
}

impl Worker {
    fn new(seed: u64) -> Result<Self> {
        let tx = Textures::load()?;
        let scene = Arc::new(Scene::new(GroundLayer { texture: tx.grass.clone(), m_per_px: 0.005, origin_ne: [0.0; 2], z: 0.0 }));
        let cam = FrontCamera::new(&camera_config(seed), scene)?;
        // The detector gets the intrinsics the way the service does: from the
        // camera's OpenCV calibration YAML.
        let intr = intrinsics_from_yaml(&cam.to_opencv_yaml())?;
        let buf = vec![0u8; cam.frame_len(cam.min_stride())];
        Ok(Self { tx, cam, intr, buf })
    }

    fn detector(&self, cfg: ObstacleConfig) -> Result<ObstacleDetector> {
        Ok(ObstacleDetector::new(self.intr, cfg)?)
    }

    /// A fresh camera for one run (its sensor noise and exposure drift
    /// seeded from the run's own RNG), so run `i` renders the same frames
    /// whichever worker thread takes it and whatever ran before: a failure
    /// can be replayed alone ([`replay`]).
    fn fresh_camera(&mut self, r: &mut ChaCha8Rng, scene: Scene) -> Result<()> {
        self.cam = FrontCamera::new(&camera_config(r.random()), Arc::new(scene))?;
        Ok(())
    }

    fn render(&mut self, pose: &CameraPose) -> Result<()> {
        let stride = self.cam.min_stride();
        self.cam.render(pose, &mut self.buf, stride)?;
        Ok(())
    }

    /// One approach encounter `i`.
    /// With `trace`, one line per evaluated frame on stderr (see [`replay`]).
    fn approach(&mut self, i: u64, seed: u64, cfg: ObstacleConfig, keep: Option<&mut Vec<(u64, Vec<u8>, f64)>>, trace: bool) -> Result<Encounter> {
        let mut r = ChaCha8Rng::seed_from_u64(seed ^ (i.wrapping_mul(0x9E37_79B9_7F4A_7C15)));
        let kind = if i % 10 == 9 { Kind::Textureless } else { Kind::ALL[(i % 5) as usize] };
        let indoor = (i / 10) % 2 == 0;
        let scenario = if (i / 20) % 2 == 0 { Scenario::Flight } else { Scenario::Hover };
        let speed = r.random_range(0.5..2.0);
        let alt = r.random_range(1.0..1.4);
        let d0 = r.random_range(2.4..3.0);
        let placed = make_obstacle(kind, &mut r, &self.tx, d0, alt);
        let base = base_scene(indoor, &mut r, &self.tx, d0);
        let wob = [r.random_range(0.002..0.012), r.random_range(0.4..1.5), r.random_range(0.002..0.012), r.random_range(0.4..1.5)];
        // Flying forward a multirotor pitches nose down.
        let pitch0 = if scenario == Scenario::Flight { -r.random_range(0.0..4.0f64).to_radians() * speed } else { 0.0 };
        let mut scene = base.clone();
        scene.obstacles.push(placed.obstacle.clone());
        self.fresh_camera(&mut r, scene)?;
        let mut det = self.detector(cfg)?;
        if trace {
            eprintln!("  obstacle surfaces: {}", describe_surfaces(&placed.obstacle, &self.tx));
        }
        let low_texture = self.tx.low_texture(&placed.obstacle);
        let mut e = Encounter { index: i, kind, low_texture, indoor, scenario, speed, first: None, first_body: None, flagged_before_half_m: false, very_close_before_end: false, evaluated: 0, cannot_see: 0, max_scale: 1.0, max_inverse_ttc: 0.0, zones: None, frames: 0 };
        let mut keep = keep;
        let t0_ns = 1_000_000_000u64 + i * 100_000_000_000;
        let mut k = 0u64;
        loop {
            let t = k as f64 / FPS;
            let travelled = speed * t;
            let (cam_x, shift) = match scenario {
                Scenario::Flight => (travelled, 0.0),
                Scenario::Hover => (0.0, travelled),
            };
            // Distance from the camera to the (possibly moved) surface.
            let Some(dist) = placed.geom.in_path(cam_x + shift, alt) else { break };
            // Flight ends at END_M. Hover is scored on the true time to
            // contact (0.5-1.2 s), which at 0.5 m/s is still open at 0.4 m:
            // run on until that window has closed too.
            if dist < END_M && (scenario == Scenario::Flight || dist / speed < 0.5) {
                break;
            }
            if scenario == Scenario::Hover {
                let mut s = base.clone();
                s.obstacles.push(placed.obstacle.translated(Vector3::new(-shift, 0.0, 0.0)));
                self.cam.set_scene(Arc::new(s));
            }
            let (dr, dp) = wobble(t, wob);
            let body = BodyPose::from_euler(Vector3::new(cam_x, 0.0, -alt), dr, pitch0 + dp, 0.0);
            let pose = self.cam.camera_pose(&body);
            self.render(&pose)?;
            let stamp = t0_ns + (t * 1e9).round() as u64;
            let v_in = match scenario {
                Scenario::Flight => Some(speed * (pitch0 + dp).cos()),
                Scenario::Hover => Some(0.0),
            };
            if let Some(kv) = keep.as_deref_mut() {
                kv.push((stamp, self.buf.clone(), v_in.unwrap_or(0.0)));
            }
            let d = det.process(&self.buf, W as usize, H as usize, W as usize, stamp, v_in)?;
            e.frames += 1;
            if let Some(d) = &d
                && trace
            {
                if let Ok(dir) = std::env::var("VNAV_REPLAY_DUMP") {
                    dump_frame(&mut det, &self.buf, d, &format!("{dir}/{i}_{k:03}.png"))?;
                }
                eprintln!(
                    "{k:>4} dist {dist:5.2} ttc {:5.2} det {:<5} cs {:<5} path {:<5} {} kp {}/{} m {} hull {} zones {:?}",
                    dist / speed,
                    d.detected,
                    d.cannot_see,
                    d.in_path,
                    trace_ratios(d),
                    d.keypoints_previous,
                    d.keypoints_current,
                    d.matches,
                    d.hull_points,
                    d.free_zones.map(|z| [z.tau_l.round(), z.tau_r.round(), z.tau_u.round(), z.tau_d.round()]),
                );
            }
            if let Some(d) = d {
                if (d.detected || d.cannot_see) && dist >= 0.5 {
                    e.flagged_before_half_m = true;
                }
                let window_open = match scenario {
                    Scenario::Flight => dist >= 0.5,
                    Scenario::Hover => dist / speed >= 0.5,
                };
                if window_open {
                    e.evaluated += 1;
                    e.cannot_see += usize::from(d.cannot_see);
                    e.max_scale = e.max_scale.max(d.scale);
                    e.max_inverse_ttc = e.max_inverse_ttc.max((d.scale - 1.0) / d.interval_s);
                }
                if d.very_close {
                    e.very_close_before_end = true;
                }
                if d.detected && e.first.is_none() {
                    // Shift the surface distance to the compared-frame midpoint? No:
                    // the decision is taken now, at this frame's distance.
                    e.first_body = Some((dist, dist / speed));
                    let env = placed.geom.in_envelope(cam_x + shift, alt).map_or(dist, |d| d.min(dist));
                    e.first = Some((env, env / speed));
                    // In hover the camera is still and the obstacle came
                    // closer: judge the zones against where it is now.
                    if !matches!(kind, Kind::Wall | Kind::Textureless) {
                        let now = placed.obstacle.translated(Vector3::new(-shift, 0.0, 0.0));
                        e.zones = zone_truth(&d, self.cam.model(), &pose, &now);
                    }
                }
            }
            k += 1;
        }
        Ok(e)
    }

    /// One 4 s negative segment `i`: the number of alarm onsets and frames.
    /// With `trace`, one line per detected frame on stderr.
    fn negative(&mut self, i: u64, seed: u64, cfg: ObstacleConfig, trace: bool) -> Result<(&'static str, usize, f64)> {
        let mut r = ChaCha8Rng::seed_from_u64(seed ^ 0xABCD ^ (i.wrapping_mul(0x2545_F491_4F6C_DD1D)));
        let indoor = i % 2 == 0;
        let what = ["passing_beside", "static_hover", "sideways", "open_forward"][(i / 2 % 4) as usize];
        let speed = r.random_range(0.5..2.0);
        let alt = r.random_range(1.0..1.4);
        let duration = 4.0;
        let mut scene = base_scene(indoor, &mut r, &self.tx, if what == "open_forward" { speed * duration + 6.0 } else { 6.0 });
        let kinds = [Kind::Person, Kind::Box, Kind::Pillar, Kind::Tree];
        match what {
            "passing_beside" => {
                // Start 4 m behind, clear the path by ≥ 1 m.
                for side in [-1.0, 1.0] {
                    if r.random_bool(0.7) {
                        let kind = kinds[r.random_range(0..4)];
                        let x = r.random_range(2.0..speed * duration);
                        let mut p = make_obstacle(kind, &mut r, &self.tx, x, alt);
                        let half = match p.geom {
                            Geom::Plane { y0, y1, .. } => (y1 - y0) / 2.0,
                            Geom::Cylinder { r, .. } => r,
                            Geom::Tree { rc, .. } => rc,
                        };
                        p.obstacle = p.obstacle.translated(Vector3::new(0.0, side * (half + r.random_range(1.0..2.0)), 0.0));
                        scene.obstacles.push(p.obstacle);
                    }
                }
            }
            "static_hover" | "sideways" => {
                for _ in 0..r.random_range(1..3) {
                    let kind = kinds[r.random_range(0..4)];
                    let x = r.random_range(1.2..4.0);
                    let p = make_obstacle(kind, &mut r, &self.tx, x, alt);
                    let o = p.obstacle.translated(Vector3::new(0.0, r.random_range(-1.5..1.5), 0.0));
                    scene.obstacles.push(o);
                }
            }
            _ => {}
        }
        let mut det = self.detector(cfg)?;
        let wob = [r.random_range(0.002..0.012), r.random_range(0.4..1.5), r.random_range(0.002..0.012), r.random_range(0.4..1.5)];
        self.fresh_camera(&mut r, scene)?;
        let t0_ns = 5_000_000_000_000_000u64 + i * 100_000_000_000;
        let (mut alarms, mut was) = (0usize, false);
        let n = (duration * FPS) as u64;
        for k in 0..n {
            let t = k as f64 / FPS;
            let (pos, v_fwd, pitch0) = match what {
                "passing_beside" | "open_forward" => (Vector3::new(speed * t, 0.0, -alt), speed, -2f64.to_radians() * speed),
                "sideways" => (Vector3::new(0.0, speed * t - speed * duration / 2.0, -alt), 0.0, 0.0),
                _ => (Vector3::new(0.0, 0.0, -alt), 0.0, 0.0),
            };
            let (dr, dp) = wobble(t, wob);
            let roll0 = if what == "sideways" { 2f64.to_radians() * speed } else { 0.0 };
            let pose = self.cam.camera_pose(&BodyPose::from_euler(pos, roll0 + dr, pitch0 + dp, 0.0));
            self.render(&pose)?;
            let stamp = t0_ns + (t * 1e9).round() as u64;
            if let Some(d) = det.process(&self.buf, W as usize, H as usize, W as usize, stamp, Some(v_fwd))? {
                if d.detected && !was {
                    alarms += 1;
                }
                if d.detected && trace {
                    eprintln!("{k:>4} {what} {} hull {} foe {:?}", trace_ratios(&d), d.hull_points, d.focus_of_expansion);
                }
                was = d.detected;
            }
        }
        Ok((what, alarms, duration))
    }
}

/// The obstacle's surfaces for a trace: texture, mapping and tint, or flat.
fn describe_surfaces(o: &Obstacle, tx: &Textures) -> String {
    let name = |t: &Arc<MipTexture>| {
        let all = [("astronaut", &tx.astronaut), ("coffee", &tx.coffee), ("rocket", &tx.rocket), ("chelsea", &tx.chelsea), ("brick", &tx.brick), ("gravel", &tx.gravel), ("grass", &tx.grass)];
        all.iter().find(|(_, a)| Arc::ptr_eq(a, t)).map_or("?", |(n, _)| *n)
    };
    let mut v: Vec<String> = o
        .parts
        .iter()
        .map(|p| match &p.surface {
            Surface::Flat { rgb } => format!("flat {rgb:?}"),
            Surface::Textured { texture, mapping, tint } => format!("{} {mapping:?} tint {:.2}", name(texture), tint[0]),
        })
        .collect();
    v.dedup();
    v.join("; ")
}

/// Replay diagnostics (`VNAV_REPLAY_DUMP=dir`): the frame with the ROI (blue), every
/// current keypoint (green circle of its size) and the chosen surface's hull in the
/// previous (yellow) and current (red) frame.
fn dump_frame(det: &mut ObstacleDetector, frame: &[u8], d: &Detection, path: &str) -> Result<()> {
    use opencv::core::{Mat, Point, Scalar, Vector};
    use opencv::prelude::*;
    use opencv::{imgcodecs, imgproc};
    let f = det.extract(frame, W as usize, H as usize, W as usize)?;
    let gray = Mat::new_rows_cols_with_data(H as i32, W as i32, frame)?.try_clone()?;
    let mut img = Mat::default();
    imgproc::cvt_color_def(&gray, &mut img, imgproc::COLOR_GRAY2BGR)?;
    let roi = d.roi;
    imgproc::rectangle_def(&mut img, opencv::core::Rect::new(roi.x as i32, roi.y as i32, roi.width as i32, roi.height as i32), Scalar::new(255.0, 0.0, 0.0, 0.0))?;
    for k in &f.keypoints {
        imgproc::circle_def(&mut img, Point::new(k.x as i32, k.y as i32), (k.size / 2.0).max(1.0) as i32, Scalar::new(0.0, 255.0, 0.0, 0.0))?;
    }
    for (hull, colour) in [(&d.hull_previous, Scalar::new(0.0, 255.0, 255.0, 0.0)), (&d.hull_current, Scalar::new(0.0, 0.0, 255.0, 0.0))] {
        let pts: Vector<Point> = hull.iter().map(|p| Point::new(p.x as i32, p.y as i32)).collect();
        if pts.len() >= 2 {
            let poly: Vector<Vector<Point>> = std::iter::once(pts).collect();
            imgproc::polylines_def(&mut img, &poly, true, colour)?;
        }
    }
    imgcodecs::imwrite_def(path, &img)?;
    imgcodecs::imwrite_def(&path.replace(".png", ".pgm"), &gray)?;
    Ok(())
}

fn thread_cpu_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

/// Single-threaded per-frame times over recorded frames: (CPU ms, wall ms).
fn time_frames(w: &Worker, cfg: ObstacleConfig, runs: &[Vec<(u64, Vec<u8>, f64)>]) -> Result<(Vec<f64>, Vec<f64>)> {
    let (mut cpu, mut wall) = (Vec::new(), Vec::new());
    for frames in runs {
        let mut det = w.detector(cfg)?;
        for (stamp, img, v) in frames {
            let c0 = thread_cpu_ms();
            let t0 = std::time::Instant::now();
            let _ = det.process(img, W as usize, H as usize, W as usize, *stamp, Some(*v))?;
            wall.push(t0.elapsed().as_secs_f64() * 1e3);
            cpu.push(thread_cpu_ms() - c0);
        }
    }
    Ok((cpu, wall))
}

fn pct(a: usize, b: usize) -> f64 {
    if b == 0 { f64::NAN } else { 100.0 * a as f64 / b as f64 }
}

pub fn run(o: &Options) -> Result<Value> {
    opencv::core::set_num_threads(1)?;
    let cfg = o.config;
    let started = std::time::Instant::now();

    // 1. Encounters and negatives, spread over the worker threads.
    let next = AtomicUsize::new(0);
    let total = o.encounters + o.negatives;
    let results: Vec<(Vec<Encounter>, Vec<(&'static str, usize, f64)>)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..o.threads.max(1))
            .map(|t| {
                let next = &next;
                s.spawn(move || -> Result<_> {
                    opencv::core::set_num_threads(1)?;
                    let mut w = Worker::new(o.seed.wrapping_add(t as u64))?;
                    let (mut enc, mut neg) = (Vec::new(), Vec::new());
                    loop {
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        if j >= total {
                            break;
                        }
                        if j < o.encounters {
                            enc.push(w.approach(j as u64, o.seed, cfg, None, false)?);
                        } else {
                            neg.push(w.negative((j - o.encounters) as u64, o.seed, cfg, false)?);
                        }
                        if (j + 1) % 100 == 0 {
                            eprintln!("  {}/{total} runs, {:.0} s", j + 1, started.elapsed().as_secs_f64());
                        }
                    }
                    Ok((enc, neg))
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().map_err(|_| anyhow::anyhow!("worker panicked"))?).collect::<Result<Vec<_>>>()
    })?;
    let mut enc: Vec<Encounter> = results.iter().flat_map(|r| r.0.iter().cloned()).collect();
    enc.sort_by(|a, b| (a.kind, a.indoor, a.scenario == Scenario::Hover).cmp(&(b.kind, b.indoor, b.scenario == Scenario::Hover)));
    let neg: Vec<_> = results.iter().flat_map(|r| r.1.iter().copied()).collect();

    // 2. Timing, one thread: frames of a few approaches, ROI and whole image.
    let mut w = Worker::new(o.seed ^ 77)?;
    let mut runs = Vec::new();
    for i in [0u64, 1, 2, 3, 4, 10, 11, 12, 13, 14] {
        let mut frames = Vec::new();
        w.approach(i, o.seed ^ 0x55, cfg, Some(&mut frames), false)?;
        runs.push(frames);
    }
    let (cpu_roi, wall_roi) = time_frames(&w, cfg, &runs)?;
    let whole = ObstacleConfig { roi_fov_deg: 179.0, ..cfg };
    let (cpu_full, wall_full) = time_frames(&w, whole, &runs)?;

    // 3. Figures.
    let textured: Vec<&Encounter> = enc.iter().filter(|e| e.textured()).collect();
    let ok = textured.iter().filter(|e| e.success()).count();
    // The rate as before session 5, the low-texture boxes counted as textured.
    let labelled: Vec<&Encounter> = enc.iter().filter(|e| e.kind != Kind::Textureless).collect();
    let ok_labelled = labelled.iter().filter(|e| e.success_as_textured()).count();
    // Scored on the bare body instead of the safety envelope (before session 8).
    let ok_body = textured.iter().filter(|e| e.success_body()).count();
    let neg_s: f64 = neg.iter().map(|n| n.2).sum();
    let alarms: usize = neg.iter().map(|n| n.1).sum();
    let fa10 = alarms as f64 / (neg_s / 600.0);
    let mut rows = Vec::new();
    let mut by_type = serde_json::Map::new();
    let names = ["person", "box", "box_low_texture", "pillar", "tree", "wall", "textureless_wall"];
    for name in names {
        let of: Vec<&Encounter> = enc.iter().filter(|e| e.type_name() == name).collect();
        if of.is_empty() {
            continue;
        }
        let det = of.iter().filter(|e| e.success()).count();
        by_type.insert(name.into(), json!({"situated": of.len(), "detected": det, "failed": of.len() - det, "accuracy_pct": pct(det, of.len())}));
        for indoor in [true, false] {
            for sc in [Scenario::Flight, Scenario::Hover] {
                let g: Vec<&Encounter> = of.iter().copied().filter(|e| e.indoor == indoor && e.scenario == sc).collect();
                if g.is_empty() {
                    continue;
                }
                let d = g.iter().filter(|e| e.success()).count();
                let early = g.iter().filter(|e| e.early()).count();
                let firsts: Vec<f64> = g.iter().filter_map(|e| e.first.map(|f| f.0)).collect();
                let ttcs: Vec<f64> = g.iter().filter_map(|e| e.first.map(|f| f.1)).collect();
                let zones: Vec<ZoneTruth> = g.iter().filter_map(|e| e.zones).collect();
                let clears = zones.iter().filter(|z| z.clears.0).count();
                let clears_v = zones.iter().filter(|z| z.clears.1).count();
                let passable = zones.iter().filter(|z| z.passable.0).count();
                let passable_v = zones.iter().filter(|z| z.passable.1).count();
                let vc = g.iter().filter(|e| e.very_close_before_end).count();
                rows.push(json!({
                    "type": name, "environment": if indoor { "indoor" } else { "outdoor" },
                    "scenario": if sc == Scenario::Flight { "flight" } else { "hover" },
                    "situated": g.len(), "detected": d, "failed": g.len() - d, "early": early,
                    "accuracy_pct": pct(d, g.len()),
                    "first_detection_m_p50": quantile(&firsts, 0.5), "first_detection_m_p10": quantile(&firsts, 0.1), "first_detection_m_p90": quantile(&firsts, 0.9),
                    "first_detection_ttc_s_p50": quantile(&ttcs, 0.5),
                    "free_zone_clears": clears, "free_zone_vertical_clears": clears_v, "free_zone_judged": zones.len(),
                    "free_zone_passable": passable, "free_zone_vertical_passable": passable_v,
                    "very_close_by_0_4m": vc,
                }));
            }
        }
    }
    // Table 4.1's other axis: per environment, over the textured obstacles.
    let mut by_env = serde_json::Map::new();
    for indoor in [true, false] {
        let g: Vec<&&Encounter> = textured.iter().filter(|e| e.indoor == indoor).collect();
        let d = g.iter().filter(|e| e.success()).count();
        by_env.insert(if indoor { "indoor" } else { "outdoor" }.into(), json!({"situated": g.len(), "detected": d, "failed": g.len() - d, "accuracy_pct": pct(d, g.len())}));
    }
    // Where the textured obstacles were first detected: distance in flight,
    // true time to contact in hover (the obstacle's speed is unknown there).
    let first_of = |sc: Scenario, ttc: bool| -> Vec<f64> {
        textured.iter().filter(|e| e.scenario == sc).filter_map(|e| e.first.map(|f| if ttc { f.1 } else { f.0 })).collect()
    };
    let (flight_m, hover_s) = (first_of(Scenario::Flight, false), first_of(Scenario::Hover, true));
    let q3 = |v: &[f64]| json!({"p10": quantile(v, 0.1), "p50": quantile(v, 0.5), "p90": quantile(v, 0.9)});
    let mut neg_rows = serde_json::Map::new();
    for what in ["passing_beside", "static_hover", "sideways", "open_forward"] {
        let g: Vec<_> = neg.iter().filter(|n| n.0 == what).collect();
        let s: f64 = g.iter().map(|n| n.2).sum();
        let a: usize = g.iter().map(|n| n.1).sum();
        neg_rows.insert(what.into(), json!({"segments": g.len(), "seconds": s, "alarms": a, "per_10min": a as f64 / (s / 600.0)}));
    }
    let frames: usize = enc.iter().map(|e| e.frames).sum();
    // Every failed encounter, to see why (not part of the layout).
    let failures: Vec<Value> = enc
        .iter()
        .filter(|e| !e.success())
        .map(|e| {
            json!({"index": e.index, "type": e.type_name(), "indoor": e.indoor, "scenario": if e.scenario == Scenario::Flight { "flight" } else { "hover" },
                "speed": e.speed, "first_m": e.first.map(|f| f.0), "first_ttc_s": e.first.map(|f| f.1), "first_body_m": e.first_body.map(|f| f.0),
                "evaluated": e.evaluated, "cannot_see": e.cannot_see, "max_scale": e.max_scale, "max_inverse_ttc": e.max_inverse_ttc})
        })
        .collect();
    Ok(json!({
        "machine": machine(),
        "encounters": enc.len(),
        "textured_encounters": textured.len(),
        "detection_rate_pct": pct(ok, textured.len()),
        "low_texture_box_encounters": labelled.len() - textured.len(),
        "detection_rate_pct_incl_low_texture_boxes": pct(ok_labelled, labelled.len()),
        "detection_rate_pct_body_path": pct(ok_body, textured.len()),
        "false_alarms_per_10min": fa10,
        "negative_minutes": neg_s / 60.0,
        "false_alarms": alarms,
        "frame_ms_p50": quantile(&cpu_roi, 0.5),
        "frame_ms_p99": quantile(&cpu_roi, 0.99),
        "frame_wall_ms_p50": quantile(&wall_roi, 0.5),
        "frame_wall_ms_p99": quantile(&wall_roi, 0.99),
        "frame_ms_full_image_p50": quantile(&cpu_full, 0.5),
        "frame_ms_full_image_p99": quantile(&cpu_full, 0.99),
        "frame_wall_ms_full_image_p50": quantile(&wall_full, 0.5),
        "timed_frames": cpu_roi.len(),
        "by_type": Value::Object(by_type),
        "by_environment": Value::Object(by_env),
        "first_detection_flight_m": q3(&flight_m),
        "first_detection_hover_ttc_s": q3(&hover_s),
        "table": rows,
        "negatives": Value::Object(neg_rows),
        "approach_frames": frames,
        "failures": failures,
        "image": format!("{W}x{H} @ {FPS} Hz"),
        "seed": o.seed,
        "elapsed_s": started.elapsed().as_secs_f64(),
    }))
}

fn machine() -> String {
    let m = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| c.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()))
        .unwrap_or_default();
    format!("{} cores, {m}", std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0))
}

pub fn print_table(v: &Value) {
    println!("vnav bench obstacle — {}, {}", v["machine"].as_str().unwrap_or(""), v["image"].as_str().unwrap_or(""));
    println!(
        "{:<17} {:<8} {:<7} {:>8} {:>8} {:>6} {:>6} {:>8} {:>18} {:>14} {:>14} {:>6}",
        "type", "env", "scen.", "situated", "detected", "failed", "early", "acc. %", "first det. m p10/50/90", "clears LR/UD/n", "passes LR/UD", "vc"
    );
    for r in v["table"].as_array().into_iter().flatten() {
        let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        let u = |k: &str| r[k].as_u64().unwrap_or(0);
        println!(
            "{:<17} {:<8} {:<7} {:>8} {:>8} {:>6} {:>6} {:>8.1} {:>6.2}/{:>5.2}/{:>5.2} {:>4}/{:>4}/{:<4} {:>6}/{:<6} {:>6}",
            r["type"].as_str().unwrap_or(""),
            r["environment"].as_str().unwrap_or(""),
            r["scenario"].as_str().unwrap_or(""),
            u("situated"),
            u("detected"),
            u("failed"),
            u("early"),
            f("accuracy_pct"),
            f("first_detection_m_p10"),
            f("first_detection_m_p50"),
            f("first_detection_m_p90"),
            u("free_zone_clears"),
            u("free_zone_vertical_clears"),
            u("free_zone_judged"),
            u("free_zone_passable"),
            u("free_zone_vertical_passable"),
            u("very_close_by_0_4m"),
        );
    }
    println!("by type:");
    for (k, t) in v["by_type"].as_object().into_iter().flatten() {
        println!("  {k:<17} situated {:>4}  detected {:>4}  failed {:>4}  accuracy {:>5.1} %", t["situated"].as_u64().unwrap_or(0), t["detected"].as_u64().unwrap_or(0), t["failed"].as_u64().unwrap_or(0), t["accuracy_pct"].as_f64().unwrap_or(f64::NAN));
    }
    for (k, t) in v["by_environment"].as_object().into_iter().flatten() {
        println!("  {:<17} situated {:>4}  detected {:>4}  failed {:>4}  accuracy {:>5.1} %  (textured)", k, t["situated"].as_u64().unwrap_or(0), t["detected"].as_u64().unwrap_or(0), t["failed"].as_u64().unwrap_or(0), t["accuracy_pct"].as_f64().unwrap_or(f64::NAN));
    }
    let q = |k: &str| {
        let r = &v[k];
        format!("{:.2} / {:.2} / {:.2}", r["p10"].as_f64().unwrap_or(f64::NAN), r["p50"].as_f64().unwrap_or(f64::NAN), r["p90"].as_f64().unwrap_or(f64::NAN))
    };
    println!("first detection (textured, p10 / p50 / p90): flight {} m; hover {} s to contact", q("first_detection_flight_m"), q("first_detection_hover_ttc_s"));
    println!("negatives:");
    for (k, n) in v["negatives"].as_object().into_iter().flatten() {
        println!("  {k:<15} {:>4} segments {:>6.0} s  alarms {:>3}", n["segments"].as_u64().unwrap_or(0), n["seconds"].as_f64().unwrap_or(0.0), n["alarms"].as_u64().unwrap_or(0));
    }
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    println!(
        "detection rate (textured, first detection 0.5-1.2 m / hover 0.5-1.2 s to contact, nearest part in the safety envelope): {:.1} % of {}",
        f("detection_rate_pct"),
        v["textured_encounters"]
    );
    println!("  scored on the nearest part the bare body would strike (before session 8): {:.1} %", f("detection_rate_pct_body_path"));
    println!(
        "  with the low-texture boxes counted as textured (before session 5): {:.1} % of {}",
        f("detection_rate_pct_incl_low_texture_boxes"),
        v["textured_encounters"].as_u64().unwrap_or(0) + v["low_texture_box_encounters"].as_u64().unwrap_or(0)
    );
    println!("false alarms: {} in {:.1} min of obstacle-free flight = {:.2} per 10 min", v["false_alarms"], f("negative_minutes"), f("false_alarms_per_10min"));
    println!(
        "time per frame (one thread, CPU): ROI p50 {:.1} ms p99 {:.1} ms; whole image p50 {:.1} ms p99 {:.1} ms ({} frames; wall p50 {:.1} / {:.1} ms)",
        f("frame_ms_p50"),
        f("frame_ms_p99"),
        f("frame_ms_full_image_p50"),
        f("frame_ms_full_image_p99"),
        v["timed_frames"],
        f("frame_wall_ms_p50"),
        f("frame_wall_ms_full_image_p50"),
    );
}

/// Replays single runs of `vnav bench obstacle` with a per-frame trace on
/// stderr: `spec` lists encounter indices (`17`), negative segments (`n17`)
/// and ranges (`100-120`, `n0-40`), comma-separated. The runs are those of
/// the full benchmark with the same `seed` (each run seeds its own camera).
/// Returns the summary line of each run.
#[cfg_attr(not(test), allow(dead_code))]
pub fn replay(spec: &str, seed: u64, cfg: ObstacleConfig) -> Result<Vec<String>> {
    opencv::core::set_num_threads(1)?;
    let mut w = Worker::new(seed)?;
    let mut out = Vec::new();
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (neg, range) = match item.strip_prefix('n') {
            Some(r) => (true, r),
            None => (false, item),
        };
        let parse = |s: &str| s.parse::<u64>().with_context(|| format!("bad run `{item}` in `{spec}`"));
        let (a, b) = match range.split_once('-') {
            Some((a, b)) => (parse(a)?, parse(b)?),
            None => (parse(range)?, parse(range)?),
        };
        for i in a..=b {
            let line = if neg {
                let (what, alarms, s) = w.negative(i, seed, cfg, true)?;
                format!("n{i} {what}: {alarms} alarms in {s} s")
            } else {
                eprintln!("encounter {i}:");
                let e = w.approach(i, seed, cfg, None, true)?;
                format!(
                    "{i} {} {} {:?} {:.2} m/s: {} first {:?} (body {:?}) cannot_see {}/{} max_scale {:.3}",
                    e.type_name(),
                    if e.indoor { "indoor" } else { "outdoor" },
                    e.scenario,
                    e.speed,
                    if e.success() { "ok" } else if e.early() { "EARLY" } else { "MISSED" },
                    e.first,
                    e.first_body,
                    e.cannot_see,
                    e.evaluated,
                    e.max_scale
                )
            };
            eprintln!("{line}");
            out.push(line);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat() -> Surface {
        Surface::Flat { rgb: [128, 128, 128] }
    }

    /// The free-zone truth against hand geometry: a 1 m panel 2 m ahead seen
    /// through the distorted lens.
    #[test]
    fn covered_fraction_follows_the_projected_outline() {
        let w = Worker::new(1).unwrap();
        let model = w.cam.model();
        let pose = w.cam.camera_pose(&BodyPose::from_euler(Vector3::new(0.0, 0.0, -1.2), 0.0, 0.0, 0.0));
        let panel = Obstacle::panel(Vector3::new(2.0, 0.3, 0.0), 0.0, 1.0, 3.0, flat());
        // The panel's left and right edges at camera height, in distorted pixels.
        let (ul, v) = model.project_world(&pose, &Vector3::new(2.0, -0.2, -1.2)).unwrap();
        let (ur, _) = model.project_world(&pose, &Vector3::new(2.0, 0.8, -1.2)).unwrap();
        assert!(ul < ur && ur - ul > 100.0, "{ul} {ur}");
        let rect = |x0: f64, x1: f64| Rect { x0, y0: v - 10.0, x1, y1: v + 10.0 };
        let f = |r: Rect| covered_fraction(model, &pose, &panel, &r).unwrap();
        assert_eq!(f(rect(ul + 2.0, ur - 2.0)), 1.0);
        assert_eq!(f(rect(ur + 2.0, ur + 40.0)), 0.0);
        assert_eq!(f(rect(ul - 40.0, ul - 2.0)), 0.0);
        let half = f(rect(ul - 50.0, ul + 50.0));
        assert!((half - 0.5).abs() < 0.05, "{half}");
        // An empty rectangle has no fraction.
        assert!(covered_fraction(model, &pose, &panel, &rect(ul, ul)).is_none());
    }

    /// The measured texture shares (`--nocapture` prints them): only the night
    /// photograph is low-texture, and the bench's textures know it.
    #[test]
    fn texture_shares() {
        for n in ["astronaut.png", "coffee.png", "rocket.jpg", "chelsea.png", "brick.png", "gravel.png", "grass.png"] {
            let t = Texture::from_path(&asset_dir().join(n)).unwrap();
            let share = textured_share(&t, 2.0);
            println!("{n}: share(std>=2) {share:.2} (>=4) {:.2} (>=8) {:.2} (>=16) {:.2}", textured_share(&t, 4.0), textured_share(&t, 8.0), textured_share(&t, 16.0));
            assert_eq!(share < LOW_TEXTURE_SHARE, n == "rocket.jpg", "{n}: {share}");
        }
        // A flat texture has no textured block, a checkerboard of 16-texel squares none
        // either (each block is one square), one of 4-texel squares all.
        let checker = |sq: usize| Texture::from_gray(64, 64, (0..64 * 64).map(|i| if ((i % 64) / sq + (i / 64) / sq) % 2 == 0 { 40 } else { 200 }).collect()).unwrap();
        assert_eq!(textured_share(&Texture::from_gray(64, 64, vec![90; 64 * 64]).unwrap(), 2.0), 0.0);
        assert_eq!(textured_share(&checker(16), 2.0), 0.0);
        assert_eq!(textured_share(&checker(4), 2.0), 1.0);
        let w = Worker::new(1).unwrap();
        let boxed = |t: &Arc<MipTexture>| Obstacle::panel(Vector3::new(2.0, 0.0, 0.0), 0.0, 1.0, 1.0, fit(t, [1.0; 3]));
        assert!(w.tx.low_texture(&boxed(&w.tx.rocket)));
        assert!(!w.tx.low_texture(&boxed(&w.tx.coffee)) && !w.tx.low_texture(&Obstacle::panel(Vector3::new(2.0, 0.0, 0.0), 0.0, 1.0, 1.0, flat())));
    }

    #[test]
    fn the_safety_envelope_reaches_a_crown_the_body_passes_under() {
        // Camera 1.2 m up; the body band ends 6.5 cm above it, the envelope 26.5 cm.
        // Crown bottom 10 cm above the body band: the body meets the trunk, the
        // envelope the crown, 0.6 m wide at the envelope's top.
        let alt = 1.2;
        let hh = 0.5;
        let tree = Geom::Tree { n: 3.0, e: 0.0, trunk: 0.1, hc: alt + BODY_M.1 / 2.0 + 0.1 + hh, hh, rc: 1.0 };
        assert!((tree.in_path(0.0, alt).unwrap() - 2.9).abs() < 1e-9);
        assert!((tree.in_envelope(0.0, alt).unwrap() - 2.4).abs() < 1e-9);
        // A crown 30 cm above the band is outside the envelope too: the trunk.
        let high = Geom::Tree { n: 3.0, e: 0.0, trunk: 0.1, hc: alt + BODY_M.1 / 2.0 + 0.3 + hh, hh, rc: 1.0 };
        assert!((high.in_envelope(0.0, alt).unwrap() - 2.9).abs() < 1e-9);
        // A pillar or a wall is as near to the envelope as to the body.
        let pillar = Geom::Cylinder { n: 3.0, e: 0.0, r: 0.3, top: 2.0 };
        assert!((pillar.in_path(0.5, alt).unwrap() - pillar.in_envelope(0.5, alt).unwrap()).abs() < 1e-9);
    }

    #[test]
    fn rays_hit_cuboid_sides_tree_crowns_not_beside_trunks() {
        let o = Vector3::new(0.0, 0.0, -1.0);
        // A box 2-3 m north, east 1-2 m: a ray to its west side hits it.
        let b = Obstacle::cuboid(Vector3::new(2.5, 1.5, 0.0), 0.0, 1.0, 1.0, 2.0, flat());
        assert!(ray_hits(&b, &o, &Vector3::new(2.5, 1.2, 0.0)));
        assert!(!ray_hits(&b, &o, &Vector3::new(2.5, 0.5, 0.0)));
        // Tree 3 m north, crown radius 1, crown from 2 m up (height 3, half height 0.9).
        let t = Obstacle::tree(Vector3::new(3.0, 0.0, 0.0), 3.0, 0.1, 1.0, flat(), flat());
        assert!(!ray_hits(&t, &o, &Vector3::new(3.0, 0.5, 0.0)), "beside the trunk under the crown");
        assert!(ray_hits(&t, &o, &Vector3::new(3.0, 0.0, 0.0)), "the trunk");
        assert!(ray_hits(&t, &o, &Vector3::new(3.0, 0.5, -1.1)), "the crown");
        // Behind the camera does not count.
        assert!(!ray_hits(&t, &o, &Vector3::new(-3.0, 0.0, 0.0)));
    }
}
