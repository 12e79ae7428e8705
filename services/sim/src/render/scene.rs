//! A renderable scene: textured ground plane, lighting, background and obstacles, built
//! from a [`World`] and an asset folder (textures decoded once, shared between obstacles
//! and cameras through `Arc`).

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use nalgebra::Vector3;

use super::RenderError;
use super::obstacle::{Mapping, Obstacle, Surface};
use super::texture::{MipTexture, Texture};
use super::world::{BackgroundSpec, LightingPreset, LightingSpec, ShapeSpec, World};

/// Infinite textured ground plane z = `z` (NED).
#[derive(Debug, Clone)]
pub struct GroundLayer {
    pub texture: Arc<MipTexture>,
    /// Metres per texel.
    pub m_per_px: f64,
    /// North/east (m) of texel (0, 0)'s centre; texture rows run south, columns east.
    pub origin_ne: [f64; 2],
    pub z: f64,
}

/// Ambient + one directional light. Radiance = albedo × (ambient + diffuse max(0, n·l)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    pub ambient: f32,
    pub diffuse: f32,
    /// Unit vector towards the light (NED).
    pub to_sun: Vector3<f64>,
}

impl Lighting {
    /// Sun at `elevation` above the horizon, from `azimuth` (rad from north, east positive).
    pub fn directional(ambient: f32, diffuse: f32, elevation: f64, azimuth: f64) -> Self {
        let (se, ce) = elevation.sin_cos();
        let (sa, ca) = azimuth.sin_cos();
        Lighting { ambient, diffuse, to_sun: Vector3::new(ce * ca, ce * sa, -se) }
    }

    /// Outdoor: sun 50° high in the south-east; the ambient share is skylight. Chosen so a
    /// sunlit horizontal surface has radiance factor 0.35 + 0.65 sin 50° ≈ 0.85 (headroom
    /// for gain drift before saturation).
    pub fn outdoor() -> Self {
        Self::directional(0.35, 0.65, 50f64.to_radians(), 135f64.to_radians())
    }

    /// Indoor: diffuse ceiling lighting, mostly ambient, a weak overhead light.
    pub fn indoor() -> Self {
        Self::directional(0.7, 0.25, 80f64.to_radians(), 0.0)
    }

    pub fn from_spec(spec: &LightingSpec) -> Self {
        let base = match spec.preset {
            LightingPreset::Outdoor => (0.35, 0.65, 50.0, 135.0),
            LightingPreset::Indoor => (0.7, 0.25, 80.0, 0.0),
        };
        Self::directional(
            spec.ambient.unwrap_or(base.0),
            spec.diffuse.unwrap_or(base.1),
            spec.sun_elevation_deg.unwrap_or(base.2).to_radians(),
            spec.sun_azimuth_deg.unwrap_or(base.3).to_radians(),
        )
    }

    /// Radiance factor of a surface with normal `n` (unit, towards the viewer).
    pub fn factor(&self, n: &Vector3<f64>) -> f32 {
        self.ambient + self.diffuse * (n.dot(&self.to_sun).max(0.0) as f32)
    }
}

/// What a ray that hits nothing sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Background {
    Sky { horizon: [u8; 3], zenith: [u8; 3] },
    Flat([u8; 3]),
}

impl Background {
    pub fn outdoor() -> Self {
        Background::Sky { horizon: [205, 215, 225], zenith: [95, 140, 205] }
    }
    pub fn indoor() -> Self {
        Background::Flat([85, 85, 90])
    }
}

/// Lighting constants for one frame's per-pixel shading (f32).
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrameLight {
    pub ambient: f32,
    pub diffuse: f32,
    pub to_sun: Vector3<f32>,
    /// Mean focal length (px), for texture footprints.
    pub focal: f32,
}

impl FrameLight {
    #[inline(always)]
    pub fn tint_gray(&self, t: &[f32; 3]) -> f32 {
        0.299 * t[0] + 0.587 * t[1] + 0.114 * t[2]
    }
}

/// Everything the cameras render.
#[derive(Debug, Clone)]
pub struct Scene {
    pub ground: GroundLayer,
    pub lighting: Lighting,
    pub background: Background,
    pub obstacles: Vec<Obstacle>,
    /// Constant velocity of each obstacle (NED, m/s; same index), `None` = static.
    pub velocities: Vec<Option<Vector3<f64>>>,
}

impl Scene {
    /// Ground only, outdoor light and sky.
    pub fn new(ground: GroundLayer) -> Self {
        Scene { ground, lighting: Lighting::outdoor(), background: Background::outdoor(), obstacles: Vec::new(), velocities: Vec::new() }
    }

    /// True when some obstacle moves.
    pub fn is_dynamic(&self) -> bool {
        self.velocities.iter().any(|v| v.is_some_and(|v| v != Vector3::zeros()))
    }

    /// The scene at simulated time `t_s`: every moving obstacle displaced by velocity · t
    /// from where the world file put it (static obstacles are shared, textures too).
    pub fn at_time(&self, t_s: f64) -> Scene {
        let mut s = self.clone();
        for (o, v) in s.obstacles.iter_mut().zip(&self.velocities) {
            if let Some(v) = v {
                *o = o.translated(v * t_s);
            }
        }
        s
    }

    /// Builds the scene of a world file; textures are read from `asset_dir` (each file
    /// once). Errors name the file or the obstacle that is wrong.
    pub fn from_world(world: &World, asset_dir: &Path) -> Result<Self, RenderError> {
        let mut cache: HashMap<String, Arc<MipTexture>> = HashMap::new();
        let mut load = |name: &str| -> Result<Arc<MipTexture>, RenderError> {
            if let Some(t) = cache.get(name) {
                return Ok(t.clone());
            }
            let t = Arc::new(MipTexture::new(&Texture::from_path(&asset_dir.join(name))?));
            cache.insert(name.to_string(), t.clone());
            Ok(t)
        };
        let g = &world.ground;
        if !(g.m_per_px > 0.0 && g.m_per_px.is_finite()) {
            return Err(RenderError::InvalidConfig(format!("ground m_per_px {} must be > 0", g.m_per_px)));
        }
        let ground = GroundLayer { texture: load(&g.texture)?, m_per_px: g.m_per_px, origin_ne: g.origin_ne, z: g.z };
        let lighting = Lighting::from_spec(&world.lighting);
        let background = match world.background {
            Some(BackgroundSpec::Sky { horizon, zenith }) => Background::Sky { horizon, zenith },
            Some(BackgroundSpec::Flat { colour }) => Background::Flat(colour),
            None => match world.lighting.preset {
                LightingPreset::Outdoor => Background::outdoor(),
                LightingPreset::Indoor => Background::indoor(),
            },
        };
        let mut obstacles = Vec::with_capacity(world.obstacles.len());
        for (i, o) in world.obstacles.iter().enumerate() {
            let bad = |m: String| RenderError::InvalidConfig(format!("obstacle {i} ({:?}): {m}", o.shape));
            let base = Vector3::new(o.position[0], o.position[1], o.position[2]);
            if !base.iter().all(|v| v.is_finite()) {
                return Err(bad("position must be finite".into()));
            }
            let yaw = o.yaw_deg.to_radians();
            let mapping = match o.m_per_px {
                Some(m) if m > 0.0 => Mapping::Tile { m_per_px: m as f32 },
                Some(m) => return Err(bad(format!("m_per_px {m} must be > 0"))),
                None => Mapping::Fit,
            };
            let tint = o.tint.unwrap_or([1.0, 1.0, 1.0]);
            let mut surface = |tex: &Option<String>, colour: Option<[u8; 3]>, default: [u8; 3]| -> Result<Surface, RenderError> {
                Ok(match tex {
                    Some(name) => Surface::Textured { texture: load(name)?, mapping, tint },
                    None => Surface::Flat { rgb: colour.unwrap_or(default) },
                })
            };
            let positive = |vals: &[f64]| vals.iter().all(|v| *v > 0.0 && v.is_finite());
            let obstacle = match &o.shape {
                ShapeSpec::Panel { width, height } | ShapeSpec::Wall { width, height } => {
                    if !positive(&[*width, *height]) {
                        return Err(bad("width and height must be > 0".into()));
                    }
                    Obstacle::panel(base, yaw, *width, *height, surface(&o.texture, o.colour, [150, 150, 150])?)
                }
                ShapeSpec::TexturelessWall { width, height } => {
                    if !positive(&[*width, *height]) {
                        return Err(bad("width and height must be > 0".into()));
                    }
                    Obstacle::panel(base, yaw, *width, *height, Surface::Flat { rgb: o.colour.unwrap_or([170, 170, 165]) })
                }
                ShapeSpec::Box { length, width, height } => {
                    if !positive(&[*length, *width, *height]) {
                        return Err(bad("length, width and height must be > 0".into()));
                    }
                    Obstacle::cuboid(base, yaw, *length, *width, *height, surface(&o.texture, o.colour, [160, 130, 90])?)
                }
                ShapeSpec::Pillar { radius, height } => {
                    if !positive(&[*radius, *height]) {
                        return Err(bad("radius and height must be > 0".into()));
                    }
                    Obstacle::pillar(base, *radius, *height, surface(&o.texture, o.colour, [180, 180, 180])?)
                }
                ShapeSpec::Tree { height, trunk_radius, crown_radius, trunk_texture, trunk_colour } => {
                    if !positive(&[*height, *trunk_radius, *crown_radius]) {
                        return Err(bad("height, trunk_radius and crown_radius must be > 0".into()));
                    }
                    let crown = surface(&o.texture, o.colour, [60, 110, 45])?;
                    let trunk = match trunk_texture {
                        Some(name) => Surface::Textured { texture: load(name)?, mapping: Mapping::Fit, tint: [1.0; 3] },
                        None => Surface::Flat { rgb: trunk_colour.unwrap_or([95, 70, 45]) },
                    };
                    Obstacle::tree(base, *height, *trunk_radius, *crown_radius, trunk, crown)
                }
            };
            obstacles.push(obstacle);
        }
        let velocities = world.obstacles.iter().map(|o| o.velocity.map(Vector3::from)).collect();
        Ok(Scene { ground, lighting, background, obstacles, velocities })
    }
}
