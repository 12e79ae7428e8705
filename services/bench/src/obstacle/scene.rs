//! The benchmark's scenes: obstacle kinds and their textures, their collision geometry
//! (what is "in the path"), the indoor and outdoor environments, the frontal camera and the
//! attitude wobble.

use std::f64::consts::PI;
use std::sync::Arc;

use anyhow::{Context, Result};
use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use vnav_sim::render::{Background, CameraConfig, GroundLayer, Lighting, Mapping, MipTexture, Obstacle, PixelFormat, Scene, Surface, Texture, asset_dir};

use super::{FPS, H, W};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(super) enum Kind {
    Person,
    Box,
    Pillar,
    Tree,
    Wall,
    Textureless,
}

impl Kind {
    pub(super) const ALL: [Kind; 6] = [Kind::Person, Kind::Box, Kind::Pillar, Kind::Tree, Kind::Wall, Kind::Textureless];
    pub(super) fn name(self) -> &'static str {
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

pub(super) struct Textures {
    pub(super) astronaut: Arc<MipTexture>,
    pub(super) coffee: Arc<MipTexture>,
    pub(super) rocket: Arc<MipTexture>,
    pub(super) chelsea: Arc<MipTexture>,
    pub(super) brick: Arc<MipTexture>,
    pub(super) gravel: Arc<MipTexture>,
    pub(super) grass: Arc<MipTexture>,
    /// The textures most of whose area is flat ([`LOW_TEXTURE_SHARE`]).
    pub(super) low_texture: Vec<Arc<MipTexture>>,
}

/// A texture with less than this share of 16 × 16-texel blocks varying by
/// ≥ 2 gray levels (the sensor's read noise) is a low-texture surface. Measured
/// (`texture_shares`): astronaut 0.90, coffee 0.93, chelsea 0.98, brick 0.77,
/// gravel and grass 1.00, and rocket.jpg 0.44: a night photograph, a black sky
/// around the rocket. A box face covered with it is 8-22 DN (p5-p95) outdoors in
/// its own shadow, 24-55 DN indoors, mostly a smooth gradient: under 8 keypoints
/// on the face, so no surface to fit. Such boxes are scored like the textureless walls.
pub(super) const LOW_TEXTURE_SHARE: f64 = 0.6;

impl Textures {
    pub(super) fn load() -> Result<Self> {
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
    pub(super) fn low_texture(&self, o: &Obstacle) -> bool {
        o.parts.iter().any(|p| matches!(&p.surface, Surface::Textured { texture, .. } if self.low_texture.iter().any(|l| Arc::ptr_eq(l, texture))))
    }
}

/// The share of a texture's 16 × 16-texel blocks whose gray level varies by
/// at least `min_std` (standard deviation, gray levels at tint 1): how much of
/// a face covered with it has texture a keypoint detector can use.
pub(super) fn textured_share(t: &Texture, min_std: f64) -> f64 {
    pub(super) const B: usize = 16;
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

pub(super) fn tint(r: &mut ChaCha8Rng, lo: f32, hi: f32) -> [f32; 3] {
    let g = r.random_range(lo..hi);
    [g * r.random_range(0.9..1.1), g * r.random_range(0.9..1.1), g * r.random_range(0.9..1.1)]
}

pub(super) fn fit(t: &Arc<MipTexture>, tint: [f32; 3]) -> Surface {
    Surface::Textured { texture: t.clone(), mapping: Mapping::Fit, tint }
}

pub(super) fn tile(t: &Arc<MipTexture>, m_per_px: f64, tint: [f32; 3]) -> Surface {
    Surface::Textured { texture: t.clone(), mapping: Mapping::Tile { m_per_px: m_per_px as f32 }, tint }
}

/// A random textured surface for a box, pillar or wall.
pub(super) fn object_surface(r: &mut ChaCha8Rng, tx: &Textures, photos: bool) -> Surface {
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
pub(super) struct Placed {
    pub(super) obstacle: Obstacle,
    /// Distance (m) along the path from north coordinate `x` (at height `h`
    /// above ground, `y` east) to the obstacle's surface, if the path hits it.
    pub(super) geom: Geom,
}

#[derive(Clone, Copy)]
pub(super) enum Geom {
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
pub(super) const BODY_M: (f64, f64) = (0.52, 0.13);
/// Eq. 5.11's margin each side of the body (the controller's `margin_m`).
pub(super) const SAFETY_MARGIN_M: f64 = 0.2;

impl Geom {
    /// Distance (m) from north `x` to the nearest part of the obstacle the
    /// vehicle's body (camera at east 0, height `alt`) would strike flying on
    /// along +north: the obstacle "situated in the UAV path" of Table 4.1.
    /// For a tree whose crown hangs into the body's height band this is the
    /// crown, which the vehicle meets before the trunk. Sampled on a 9 × 5
    /// grid over the cross-section (its edges included).
    pub(super) fn in_path(&self, x: f64, alt: f64) -> Option<f64> {
        self.within(x, alt, BODY_M.0 / 2.0, BODY_M.1 / 2.0, 4)
    }

    /// Distance from north `x` to the nearest part inside the controller's
    /// safety envelope flying on: the body grown by Eq. 5.11's margin each side
    /// (sampled on a 17 × 9 grid, edges included).
    pub(super) fn in_envelope(&self, x: f64, alt: f64) -> Option<f64> {
        self.within(x, alt, BODY_M.0 / 2.0 + SAFETY_MARGIN_M, BODY_M.1 / 2.0 + SAFETY_MARGIN_M, 8)
    }

    /// Nearest part ahead within `hw` sideways and `hh` up or down of the camera,
    /// sampled on a (2n + 1) × (n + 1) grid, edges included.
    pub(super) fn within(&self, x: f64, alt: f64, hw: f64, hh: f64, n: usize) -> Option<f64> {
        let (nf, hf) = (n as f64, n as f64 / 2.0);
        (0..=2 * n)
            .flat_map(|i| (0..=n).map(move |j| (-hw + hw * i as f64 / nf, alt - hh + hh * j as f64 / hf)))
            .filter_map(|(y, h)| self.distance(x, y, h))
            .min_by(f64::total_cmp)
    }

    pub(super) fn distance(&self, x: f64, y: f64, h: f64) -> Option<f64> {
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
pub(super) fn make_obstacle(kind: Kind, r: &mut ChaCha8Rng, tx: &Textures, x_s: f64, alt: f64) -> Placed {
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
pub(super) fn base_scene(indoor: bool, r: &mut ChaCha8Rng, tx: &Textures, x_end: f64) -> Scene {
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

pub(super) fn camera_config(seed: u64) -> CameraConfig {
    let mut c = CameraConfig::front_default();
    c.width = W;
    c.height = H;
    c.format = PixelFormat::Gray8;
    c.frame_rate_hz = FPS;
    c.seed = seed;
    c
}

/// Small attitude wobble of a flying multirotor (rad): two sines.
pub(super) fn wobble(t: f64, a: [f64; 4]) -> (f64, f64) {
    (a[0] * (2.0 * PI * a[1] * t).sin(), a[2] * (2.0 * PI * a[3] * t + 1.0).sin())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::obstacle::worker::Worker;

    fn flat() -> Surface {
        Surface::Flat { rgb: [128, 128, 128] }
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
}
