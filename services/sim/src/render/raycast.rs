//! Ray casting of the obstacle spans of one image row (the renderer's slow path).
//!
//! The nearest hit of each pixel is searched part by part rather than pixel by pixel: the
//! rays of the row's spans are computed once, then every visible part sweeps the columns of
//! its obstacle's rectangle keeping a per-pixel nearest ray parameter (the ground's to start
//! with), and a last pass shades each pixel once: the nearest part, else the ground or the
//! background. A part's sweep is a tight loop over one kind of shape (no dispatch per pixel,
//! hits and misses come in runs), which is what makes it faster than testing every part at
//! every pixel; the parts are tried in the same order at each pixel with the same strict
//! `t < t_best` test, so the picture is the one the per-pixel search draws.

use nalgebra::{Matrix3, Vector3};

use super::obstacle::{Hit, Part, PreparedShape, Surface, V3};
use super::ground::{GroundFrame, background, ground_sample};
use super::scene::{FrameLight, Scene};
use super::texture::{luma, mip_level_linear};

/// Obstacle in view for one frame.
pub(crate) struct ActiveObstacle {
    /// Its parts that can be seen from the camera (index in the obstacle, prepared shape).
    pub parts: Vec<(usize, PreparedShape)>,
    /// Index in the scene.
    pub obstacle: usize,
    /// Normalised-image bounds of its box (x0, x1, y0, y1).
    pub bounds: [f32; 4],
}

/// No part hit (yet).
const NO_HIT: u32 = u32::MAX;

/// What one frame's rows share: the scene, its visible obstacles, the ground and the light.
pub(crate) struct CastFrame<'a> {
    pub scene: &'a Scene,
    pub active: &'a [ActiveObstacle],
    pub ground: &'a GroundFrame,
    pub light: &'a FrameLight,
    /// Camera -> world rotation.
    pub r: &'a Matrix3<f32>,
}

/// Per-column scratch of one row, reused from row to row.
#[derive(Default)]
pub(crate) struct RowCaster {
    d: Vec<Vector3<f32>>,
    t_best: Vec<f32>,
    hit: Vec<Hit>,
    owner: Vec<u32>,
}

impl RowCaster {
    /// Ray casts the pixels of `spans` (inclusive column ranges, sorted and disjoint) of a row
    /// whose rays are `xy`, into `row` (`C` channels, 8.8 fixed point). `cols` lists the
    /// obstacles of the row: (index into `f.active`, first and last column of its rectangle,
    /// inside the spans).
    pub fn cast<const C: usize>(&mut self, f: &CastFrame, cols: &[(usize, usize, usize)], spans: &[(usize, usize)], xy: &[f32], row: &mut [u16]) {
        let w = xy.len() / 2;
        if self.d.len() != w {
            let none = Hit { t: 0.0, part: 0, s: 0.0, q: 0.0, normal: Vector3::zeros() };
            *self = RowCaster { d: vec![Vector3::zeros(); w], t_best: vec![0.0; w], hit: vec![none; w], owner: vec![NO_HIT; w] };
        }
        let gf = f.ground;
        for &(s0, s1) in spans {
            for u in s0..=s1 {
                let d = f.r * Vector3::new(xy[2 * u], xy[2 * u + 1], 1.0);
                // The ground's ray parameter bounds the obstacle search (d.z = G row 2 · (x, y, 1)).
                self.t_best[u] = if d.z > gf.w_min { gf.h / d.z } else { f32::INFINITY };
                self.d[u] = d;
                self.owner[u] = NO_HIT;
            }
        }
        for &(ai, c0, c1) in cols {
            let a = &f.active[ai];
            for (pi, shape) in &a.parts {
                // One loop per kind of shape: the match is outside the pixel loop.
                match shape {
                    PreparedShape::Quad { .. } => self.sweep(shape, *pi, a, xy, c0, c1),
                    PreparedShape::Cylinder { .. } => self.sweep(shape, *pi, a, xy, c0, c1),
                    PreparedShape::Disk { .. } => self.sweep(shape, *pi, a, xy, c0, c1),
                    PreparedShape::Ellipsoid { .. } => self.sweep(shape, *pi, a, xy, c0, c1),
                }
            }
        }
        let tex = &*f.scene.ground.texture;
        for &(s0, s1) in spans {
            for u in s0..=s1 {
                let (x, y) = (xy[2 * u], xy[2 * u + 1]);
                let d = &self.d[u];
                let px = if self.owner[u] != NO_HIT {
                    let hit = &self.hit[u];
                    shade::<C>(&f.scene.obstacles[self.owner[u] as usize].parts[hit.part], hit, d, f.light)
                } else if x.is_nan() {
                    [0; C] // no ray
                } else if d.z > gf.w_min {
                    let g = &gf.g;
                    let px = g[0][0] * x + g[0][1] * y + g[0][2];
                    let py = g[1][0] * x + g[1][1] * y + g[1][2];
                    ground_sample::<C>(tex, gf, px, py, d.z)
                } else {
                    background::<C>(&f.scene.background, d.z, d.norm())
                };
                for c in 0..C {
                    row[C * u + c] = px[c].min(65535) as u16;
                }
            }
        }
    }

    /// Nearest hits of one part over columns `c0..=c1` (the pixels whose ray is inside its
    /// obstacle's rectangle).
    #[inline(always)]
    fn sweep(&mut self, shape: &PreparedShape, part: usize, a: &ActiveObstacle, xy: &[f32], c0: usize, c1: usize) {
        let b = &a.bounds;
        let owner = a.obstacle as u32;
        for u in c0..=c1 {
            let (x, y) = (xy[2 * u], xy[2 * u + 1]);
            if x < b[0] || x > b[1] || y < b[2] || y > b[3] {
                continue;
            }
            if let Some(hit) = shape.intersect(&self.d[u], self.t_best[u], part) {
                self.t_best[u] = hit.t;
                self.hit[u] = hit;
                self.owner[u] = owner;
            }
        }
    }
}

/// Shades a hit: albedo from the part's surface (bilinear, mip level from the pixel's
/// footprint), times ambient + diffuse max(0, n·l) with `n` turned towards the camera
/// (panels are two-sided). Returns 8.8 fixed-point channels.
#[inline(always)]
pub(crate) fn shade<const C: usize>(part: &Part, hit: &Hit, d: &V3, light: &FrameLight) -> [u32; C] {
    let mut n = hit.normal;
    let nd = n.dot(d);
    if nd > 0.0 {
        n = -n;
    }
    let l = light.ambient + light.diffuse * n.dot(&light.to_sun).max(0.0);
    let l_fix = (l * 256.0) as u32;
    match &part.surface {
        Surface::Flat { rgb } => {
            let mut o = [0u32; C];
            if C == 1 {
                o[0] = luma(rgb[0], rgb[1], rgb[2]) as u32 * l_fix;
            } else {
                for c in 0..C {
                    o[c] = rgb[c] as u32 * l_fix;
                }
            }
            o
        }
        Surface::Textured { texture, tint, .. } => {
            let m = &part.map;
            let tx = hit.s * m.su + m.ou;
            let ty = hit.q * m.sv + m.ov;
            // Footprint of one pixel on the surface (m): distance / (f cos incidence)
            // = t |d|² / (f |n·d|), no square root needed.
            let foot = hit.t * d.norm_squared() / (light.focal * nd.abs().max(1e-6));
            let level = mip_level_linear(foot / m.texel_m, texture.max_level());
            let mut o = [0u32; C];
            if C == 1 {
                let g = texture.sample_gray(level, tx, ty) as f32;
                o[0] = (g * l * light.tint_gray(tint)) as u32;
            } else {
                let rgb = texture.sample_rgb(level, tx, ty);
                for c in 0..C {
                    o[c] = (rgb[c] as f32 * l * tint[c]) as u32;
                }
            }
            o
        }
    }
}
