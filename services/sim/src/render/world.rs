//! The world description a scenario file carries (serde, TOML-friendly): ground texture
//! and scale, lighting preset, background, obstacles. Only data here; [`super::scene`]
//! turns it into something renderable.
//!
//! Obstacle conventions (NED, metres):
//! - `position` is the centre of the obstacle's base (its footprint on the ground plane
//!   when `z` equals the ground's z, normally 0).
//! - `yaw_deg` turns the obstacle about the down axis. At yaw 0 a panel or wall spans
//!   east-west and its picture faces south, i.e. it is seen upright and unmirrored by a
//!   drone flying north towards it; yaw 90° makes it face west (seen by a drone flying
//!   east).
//! - `velocity` (optional, NED m/s) moves the obstacle at constant velocity from simulated
//!   time 0 ([`super::Scene::at_time`]).
//! - Surfaces: `texture` (file name in the asset folder) or `colour` (RGB, 0-255).
//!   A texture with `m_per_px` is tiled at that scale; without it it is stretched to fit
//!   the face (a photograph on a panel).

use serde::{Deserialize, Serialize};

/// Whole environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct World {
    pub ground: GroundSpec,
    #[serde(default)]
    pub lighting: LightingSpec,
    /// What rays that miss everything see; default: sky outdoors, flat grey indoors.
    #[serde(default)]
    pub background: Option<BackgroundSpec>,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
}

impl World {
    pub fn from_toml(text: &str) -> Result<Self, super::RenderError> {
        toml::from_str(text).map_err(|e| super::RenderError::InvalidConfig(format!("world: {e}")))
    }
}

/// Textured ground plane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundSpec {
    /// Image file in the asset folder (mirror-tiled without bound).
    pub texture: String,
    /// Ground size of one texel (m). Texture rows run south, columns east.
    pub m_per_px: f64,
    /// North/east (m) of texel (0, 0)'s centre.
    #[serde(default)]
    pub origin_ne: [f64; 2],
    /// Ground plane height as NED z (m), 0 by default.
    #[serde(default)]
    pub z: f64,
}

/// Lighting presets (ambient + one directional light), with optional overrides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LightingPreset {
    /// Sun at 50° elevation: strong directional light, moderate ambient (sky).
    #[default]
    Outdoor,
    /// Ceiling lights: mostly ambient, weak light from overhead.
    Indoor,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LightingSpec {
    #[serde(default)]
    pub preset: LightingPreset,
    pub ambient: Option<f32>,
    pub diffuse: Option<f32>,
    pub sun_elevation_deg: Option<f64>,
    pub sun_azimuth_deg: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BackgroundSpec {
    /// Vertical gradient from the horizon colour to the zenith colour.
    Sky { horizon: [u8; 3], zenith: [u8; 3] },
    /// One colour (an indoor hall's far walls and ceiling).
    Flat { colour: [u8; 3] },
}

/// One obstacle: its shape and where it stands, and its surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleSpec {
    #[serde(flatten)]
    pub shape: ShapeSpec,
    /// Base centre, NED (m).
    pub position: [f64; 3],
    #[serde(default)]
    pub yaw_deg: f64,
    /// Texture file (asset folder).
    #[serde(default)]
    pub texture: Option<String>,
    /// Flat colour (RGB); used when there is no texture (and for textureless walls).
    #[serde(default)]
    pub colour: Option<[u8; 3]>,
    /// Tiling scale of the texture (m per texel); absent = stretch to fit.
    #[serde(default)]
    pub m_per_px: Option<f64>,
    /// Colour multiplier applied to the texture (e.g. green for a gray foliage texture).
    #[serde(default)]
    pub tint: Option<[f32; 3]>,
    /// Constant velocity (NED, m/s) from simulated time 0: an obstacle approaching a
    /// hovering drone. `position` is where it stands at t = 0.
    #[serde(default)]
    pub velocity: Option<[f64; 3]>,
}

/// Obstacle shapes (the `kind` key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ShapeSpec {
    /// Thin vertical panel, e.g. a person-sized photo (0.6 x 1.8 m).
    Panel { width: f64, height: f64 },
    /// Box: `length` along its local north, `width` along local east, `height`.
    Box { length: f64, width: f64, height: f64 },
    /// Vertical cylinder.
    Pillar { radius: f64, height: f64 },
    /// Trunk cylinder and an ellipsoidal crown on top; the obstacle's texture/colour is
    /// the crown's, the trunk has its own.
    Tree {
        height: f64,
        trunk_radius: f64,
        crown_radius: f64,
        #[serde(default)]
        trunk_texture: Option<String>,
        #[serde(default)]
        trunk_colour: Option<[u8; 3]>,
    },
    /// Large textured vertical panel.
    Wall { width: f64, height: f64 },
    /// Large vertical panel of one flat colour (no texture: a VO / obstacle-detection
    /// worst case).
    TexturelessWall { width: f64, height: f64 },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_world_file() {
        let w = World::from_toml(
            r#"
            [ground]
            texture = "grass.png"
            m_per_px = 0.004

            [lighting]
            preset = "indoor"
            ambient = 0.8

            [[obstacles]]
            kind = "panel"
            width = 0.6
            height = 1.8
            position = [8, 0, 0]
            texture = "astronaut.png"

            [[obstacles]]
            kind = "textureless_wall"
            width = 10.0
            height = 3.0
            position = [20.0, -5.0, 0.0]
            yaw_deg = 90
            colour = [180, 180, 170]

            [[obstacles]]
            kind = "tree"
            height = 5.0
            trunk_radius = 0.15
            crown_radius = 1.5
            position = [5.0, 5.0, 0.0]
            texture = "grass.png"
            m_per_px = 0.01
            tint = [0.5, 0.9, 0.4]
            "#,
        )
        .unwrap();
        assert_eq!(w.lighting.preset, LightingPreset::Indoor);
        assert_eq!(w.lighting.ambient, Some(0.8));
        assert_eq!(w.obstacles.len(), 3);
        assert_eq!(w.obstacles[0].shape, ShapeSpec::Panel { width: 0.6, height: 1.8 });
        assert_eq!(w.obstacles[0].position, [8.0, 0.0, 0.0]);
        assert_eq!(w.obstacles[1].yaw_deg, 90.0);
        assert!(matches!(w.obstacles[2].shape, ShapeSpec::Tree { trunk_texture: None, .. }));
        // round trip through TOML
        let again = World::from_toml(&toml::to_string(&w).unwrap()).unwrap();
        assert_eq!(again, w);
        assert!(World::from_toml("[ground]\ntexture = 3").is_err());
    }
}
