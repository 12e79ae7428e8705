//! Obstacles in 3D for ray casting: textured quads (panels, walls, box faces), vertical
//! cylinders (pillars, tree trunks) with caps, ellipsoids (tree crowns). Each obstacle is a
//! group of parts with a world bounding box; per frame the renderer projects the box to
//! skip the obstacle on every pixel whose ray cannot reach it, and only the remaining
//! pixels are ray cast (nearest hit against the ground and the active parts).
//!
//! Per-pixel work is f32 and camera-relative: each frame the parts are re-expressed about
//! the camera's optical centre, so the ray origin is 0 and no large coordinates meet f32.

use std::f32::consts::PI;
use std::sync::Arc;

use nalgebra::Vector3;

use super::texture::MipTexture;

pub(crate) type V3 = Vector3<f32>;

/// Surface of a part.
#[derive(Debug, Clone)]
pub enum Surface {
    /// One colour (RGB 0-255); gray is its BT.601 luma.
    Flat { rgb: [u8; 3] },
    /// Photograph or tiling texture. `tint` multiplies the colour (gray: its luma).
    Textured { texture: Arc<MipTexture>, mapping: Mapping, tint: [f32; 3] },
}

/// How a texture covers a part's surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mapping {
    /// Stretched once over the face (the whole circumference for cylinders/ellipsoids).
    Fit,
    /// Tiled (mirrored) at this many metres per texel.
    Tile { m_per_px: f32 },
}

/// Affine map from a part's metric surface coordinates (s, q) to level-0 texel coordinates.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TexMap {
    pub(crate) su: f32,
    pub(crate) sv: f32,
    pub(crate) ou: f32,
    pub(crate) ov: f32,
    /// Metres per level-0 texel (larger axis), for the mip level.
    pub(crate) texel_m: f32,
}

impl TexMap {
    /// `extent_s`, `extent_q`: surface size for Fit (m); coordinates start at 0.
    fn new(surface: &Surface, extent_s: f32, extent_q: f32) -> Self {
        match surface {
            Surface::Flat { .. } => TexMap { su: 0.0, sv: 0.0, ou: 0.0, ov: 0.0, texel_m: 1.0 },
            Surface::Textured { texture, mapping, .. } => match *mapping {
                Mapping::Fit => {
                    let su = texture.width as f32 / extent_s.max(1e-6);
                    let sv = texture.height as f32 / extent_q.max(1e-6);
                    TexMap { su, sv, ou: -0.5, ov: -0.5, texel_m: (1.0 / su).max(1.0 / sv) }
                }
                Mapping::Tile { m_per_px } => {
                    // m_per_px refers to source texels; the sampler works in resampled ones.
                    let m = m_per_px.max(1e-6);
                    let (su, sv) = (texture.scale_x as f32 / m, texture.scale_y as f32 / m);
                    TexMap { su, sv, ou: 0.0, ov: 0.0, texel_m: (1.0 / su).max(1.0 / sv) }
                }
            },
        }
    }
}

/// Geometric primitive, world frame (NED, f64).
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// Rectangle: centre, unit in-plane axes `eu` (texture right) and `ev` (texture down),
    /// half extents. `one_sided`: only visible from the side its normal `eu × ev`... points
    /// to is decided by `normal` (outward), used to skip back faces of closed boxes.
    Quad { centre: Vector3<f64>, eu: Vector3<f64>, ev: Vector3<f64>, half_u: f64, half_v: f64, normal: Vector3<f64>, one_sided: bool },
    /// Vertical cylinder between NED z `z_top` (< `z_bottom`) and `z_bottom`.
    Cylinder { centre_ne: [f64; 2], radius: f64, z_top: f64, z_bottom: f64 },
    /// Horizontal disk (a cylinder's top cap), visible from above.
    Disk { centre: Vector3<f64>, radius: f64 },
    /// Axis-aligned ellipsoid.
    Ellipsoid { centre: Vector3<f64>, radii: Vector3<f64> },
}

/// Shape + surface + its texture map.
#[derive(Debug, Clone)]
pub struct Part {
    pub shape: Shape,
    pub surface: Surface,
    pub(crate) map: TexMap,
}

impl Part {
    pub fn new(shape: Shape, surface: Surface) -> Self {
        let (es, eq) = match shape {
            Shape::Quad { half_u, half_v, .. } => (2.0 * half_u, 2.0 * half_v),
            Shape::Cylinder { radius, z_top, z_bottom, .. } => (2.0 * std::f64::consts::PI * radius, z_bottom - z_top),
            Shape::Disk { radius, .. } => (2.0 * radius, 2.0 * radius),
            Shape::Ellipsoid { radii, .. } => (2.0 * std::f64::consts::PI * radii.x, 2.0 * radii.z),
        };
        let map = TexMap::new(&surface, es as f32, eq as f32);
        Part { shape, surface, map }
    }

    fn aabb(&self) -> (Vector3<f64>, Vector3<f64>) {
        match self.shape {
            Shape::Quad { centre, eu, ev, half_u, half_v, .. } => {
                let e = eu.abs() * half_u + ev.abs() * half_v;
                (centre - e, centre + e)
            }
            Shape::Cylinder { centre_ne, radius, z_top, z_bottom } => (
                Vector3::new(centre_ne[0] - radius, centre_ne[1] - radius, z_top),
                Vector3::new(centre_ne[0] + radius, centre_ne[1] + radius, z_bottom),
            ),
            Shape::Disk { centre, radius } => (centre - Vector3::new(radius, radius, 0.0), centre + Vector3::new(radius, radius, 0.0)),
            Shape::Ellipsoid { centre, radii } => (centre - radii, centre + radii),
        }
    }
}

/// An obstacle: parts and their common bounding box.
#[derive(Debug, Clone)]
pub struct Obstacle {
    pub parts: Vec<Part>,
    pub aabb_min: Vector3<f64>,
    pub aabb_max: Vector3<f64>,
}

/// Horizontal unit vectors of an obstacle turned by `yaw`: (local north, local east).
fn local_axes(yaw: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (s, c) = yaw.sin_cos();
    (Vector3::new(c, s, 0.0), Vector3::new(-s, c, 0.0))
}

/// Right-hand direction of a viewer looking horizontally along `f` (NED: yaw + 90°).
fn right_of(f: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(-f.y, f.x, 0.0)
}

const DOWN: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);

impl Obstacle {
    pub fn from_parts(parts: Vec<Part>) -> Self {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in &parts {
            let (a, b) = p.aabb();
            lo = lo.inf(&a);
            hi = hi.sup(&b);
        }
        Obstacle { parts, aabb_min: lo, aabb_max: hi }
    }

    /// The obstacle moved by `d` (NED, m): a moving obstacle at some time.
    pub fn translated(&self, d: Vector3<f64>) -> Self {
        let mut o = self.clone();
        for p in &mut o.parts {
            match &mut p.shape {
                Shape::Quad { centre, .. } | Shape::Disk { centre, .. } | Shape::Ellipsoid { centre, .. } => *centre += d,
                Shape::Cylinder { centre_ne, z_top, z_bottom, .. } => {
                    centre_ne[0] += d.x;
                    centre_ne[1] += d.y;
                    *z_top += d.z;
                    *z_bottom += d.z;
                }
            }
        }
        o.aabb_min += d;
        o.aabb_max += d;
        o
    }

    /// Thin two-sided vertical panel standing on `base` (its bottom edge's centre); the
    /// picture faces local south (see [`super::world`]).
    pub fn panel(base: Vector3<f64>, yaw: f64, width: f64, height: f64, surface: Surface) -> Self {
        let (ln, le) = local_axes(yaw);
        let centre = base - DOWN * (height / 2.0);
        let shape = Shape::Quad { centre, eu: le, ev: DOWN, half_u: width / 2.0, half_v: height / 2.0, normal: -ln, one_sided: false };
        Obstacle::from_parts(vec![Part::new(shape, surface)])
    }

    /// Closed box on `base` (bottom face centre): `length` along local north, `width` along
    /// local east. Every face carries the surface, upright when seen from outside.
    pub fn cuboid(base: Vector3<f64>, yaw: f64, length: f64, width: f64, height: f64, surface: Surface) -> Self {
        let (ln, le) = local_axes(yaw);
        let c = base - DOWN * (height / 2.0);
        let (hl, hw, hh) = (length / 2.0, width / 2.0, height / 2.0);
        let mut parts = Vec::with_capacity(6);
        // Four sides: outward normal, half extent along the normal, half width of the face.
        for (n, d, hu) in [(-ln, hl, hw), (ln, hl, hw), (-le, hw, hl), (le, hw, hl)] {
            let eu = right_of(-n);
            parts.push(Part::new(
                Shape::Quad { centre: c + n * d, eu, ev: DOWN, half_u: hu, half_v: hh, normal: n, one_sided: true },
                surface.clone(),
            ));
        }
        // Top (seen from above: image top = local north) and bottom.
        parts.push(Part::new(
            Shape::Quad { centre: c - DOWN * hh, eu: le, ev: -ln, half_u: hw, half_v: hl, normal: -DOWN, one_sided: true },
            surface.clone(),
        ));
        parts.push(Part::new(
            Shape::Quad { centre: c + DOWN * hh, eu: le, ev: ln, half_u: hw, half_v: hl, normal: DOWN, one_sided: true },
            surface,
        ));
        Obstacle::from_parts(parts)
    }

    /// Vertical cylinder standing on `base`, with its top cap.
    pub fn pillar(base: Vector3<f64>, radius: f64, height: f64, surface: Surface) -> Self {
        let z_top = base.z - height;
        Obstacle::from_parts(vec![
            Part::new(Shape::Cylinder { centre_ne: [base.x, base.y], radius, z_top, z_bottom: base.z }, surface.clone()),
            Part::new(Shape::Disk { centre: Vector3::new(base.x, base.y, z_top), radius }, surface),
        ])
    }

    /// Tree: trunk cylinder up into an ellipsoidal crown (horizontal radius
    /// `crown_radius`, vertical semi-axis 0.6 of the crown's share of the height) whose top
    /// is at `height`.
    pub fn tree(base: Vector3<f64>, height: f64, trunk_radius: f64, crown_radius: f64, trunk: Surface, crown: Surface) -> Self {
        // The crown takes the upper 60 % of the tree, or less for a squat wide crown.
        let crown_half_h = (0.3 * height).min(1.2 * crown_radius).max(1e-3);
        let crown_centre = base - DOWN * (height - crown_half_h);
        let trunk_top = base.z - (height - crown_half_h); // ends inside the crown
        Obstacle::from_parts(vec![
            Part::new(Shape::Cylinder { centre_ne: [base.x, base.y], radius: trunk_radius, z_top: trunk_top, z_bottom: base.z }, trunk),
            Part::new(Shape::Ellipsoid { centre: crown_centre, radii: Vector3::new(crown_radius, crown_radius, crown_half_h) }, crown),
        ])
    }
}

/// A part re-expressed about the camera for one frame.
#[derive(Debug, Clone, Copy)]
pub(crate) enum PreparedShape {
    Quad { c: V3, eu: V3, ev: V3, n: V3, n_dot_c: f32, a: f32, b: f32 },
    Cylinder { cn: f32, ce: f32, c0: f32, r: f32, z_top: f32, z_bottom: f32 },
    Disk { c: V3, r2: f32 },
    Ellipsoid { c: V3, inv_r: V3 },
}

/// A hit: ray parameter (= camera depth, rays are (x, y, 1) in the camera frame), the
/// part, metric surface coordinates and the outward normal.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Hit {
    pub t: f32,
    pub part: usize,
    pub s: f32,
    pub q: f32,
    pub normal: V3,
}

/// Nearest-hit search for rays leaving the camera at the origin.
pub(crate) const NEAR: f32 = 0.05;

impl PreparedShape {
    /// Prepares `shape` for a camera at `cam`. `None` when the camera sees its back
    /// (one-sided faces) or sits inside it (the renderer then skips it).
    pub fn prepare(shape: &Shape, cam: &Vector3<f64>) -> Option<Self> {
        let f = |v: Vector3<f64>| v.cast::<f32>();
        match *shape {
            Shape::Quad { centre, eu, ev, half_u, half_v, normal, one_sided } => {
                let c = centre - cam;
                if one_sided && normal.dot(&c) >= 0.0 {
                    return None; // camera behind the outward face
                }
                let n = f(normal);
                let c = f(c);
                Some(PreparedShape::Quad { c, eu: f(eu), ev: f(ev), n, n_dot_c: n.dot(&c), a: half_u as f32, b: half_v as f32 })
            }
            Shape::Cylinder { centre_ne, radius, z_top, z_bottom } => {
                let (cn, ce) = (centre_ne[0] - cam.x, centre_ne[1] - cam.y);
                let c0 = cn * cn + ce * ce - radius * radius;
                if c0 <= 0.0 {
                    return None;
                }
                Some(PreparedShape::Cylinder {
                    cn: cn as f32,
                    ce: ce as f32,
                    c0: c0 as f32,
                    r: radius as f32,
                    z_top: (z_top - cam.z) as f32,
                    z_bottom: (z_bottom - cam.z) as f32,
                })
            }
            Shape::Disk { centre, radius } => {
                let c = centre - cam;
                if c.z <= 0.0 {
                    return None; // camera below the cap: it looks at its underside
                }
                Some(PreparedShape::Disk { c: f(c), r2: (radius * radius) as f32 })
            }
            Shape::Ellipsoid { centre, radii } => {
                let c = centre - cam;
                let inv = Vector3::new(1.0 / radii.x, 1.0 / radii.y, 1.0 / radii.z);
                if c.component_mul(&inv).norm_squared() <= 1.0 {
                    return None;
                }
                Some(PreparedShape::Ellipsoid { c: f(c), inv_r: f(inv) })
            }
        }
    }

    /// Ray `t d` (t > NEAR) against the shape; `Some` only if nearer than `t_best`.
    #[inline(always)]
    pub fn intersect(&self, d: &V3, t_best: f32, part: usize) -> Option<Hit> {
        match *self {
            PreparedShape::Quad { c, eu, ev, n, n_dot_c, a, b } => {
                let den = n.dot(d);
                if den.abs() < 1e-9 {
                    return None;
                }
                let t = n_dot_c / den;
                if !(t > NEAR && t < t_best) {
                    return None;
                }
                let p = d * t - c;
                let s = p.dot(&eu);
                let q = p.dot(&ev);
                if s.abs() > a || q.abs() > b {
                    return None;
                }
                Some(Hit { t, part, s: s + a, q: q + b, normal: n })
            }
            PreparedShape::Cylinder { cn, ce, c0, r, z_top, z_bottom } => {
                let aa = d.x * d.x + d.y * d.y;
                if aa < 1e-12 {
                    return None;
                }
                let bh = -(cn * d.x + ce * d.y); // half of b
                let disc = bh * bh - aa * c0;
                if disc < 0.0 {
                    return None;
                }
                let t = (-bh - disc.sqrt()) / aa;
                if !(t > NEAR && t < t_best) {
                    return None;
                }
                let z = t * d.z;
                if z < z_top || z > z_bottom {
                    return None;
                }
                let (pn, pe) = (t * d.x - cn, t * d.y - ce);
                let ang = fast_atan2(pe, pn); // [-pi, pi]
                Some(Hit { t, part, s: (ang + PI) * r, q: z - z_top, normal: V3::new(pn / r, pe / r, 0.0) })
            }
            PreparedShape::Disk { c, r2 } => {
                if d.z <= 1e-9 {
                    return None;
                }
                let t = c.z / d.z;
                if !(t > NEAR && t < t_best) {
                    return None;
                }
                let (pn, pe) = (t * d.x - c.x, t * d.y - c.y);
                if pn * pn + pe * pe > r2 {
                    return None;
                }
                let r = r2.sqrt();
                Some(Hit { t, part, s: pe + r, q: r - pn, normal: V3::new(0.0, 0.0, -1.0) })
            }
            PreparedShape::Ellipsoid { c, inv_r } => {
                let o = -c.component_mul(&inv_r);
                let dd = d.component_mul(&inv_r);
                let aa = dd.norm_squared();
                let bh = o.dot(&dd);
                let cc = o.norm_squared() - 1.0;
                let disc = bh * bh - aa * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (-bh - disc.sqrt()) / aa;
                if !(t > NEAR && t < t_best) {
                    return None;
                }
                let p = d * t - c;
                let n = p.component_mul(&inv_r).component_mul(&inv_r).normalize();
                let ang = fast_atan2(p.y, p.x);
                let rx = 1.0 / inv_r.x;
                let rz = 1.0 / inv_r.z;
                Some(Hit { t, part, s: (ang + PI) * rx, q: p.z + rz, normal: n })
            }
        }
    }
}

/// atan2 with an 11th-order odd minimax polynomial on [0, 1] (max error ~1e-5 rad): the
/// libm call would dominate the cost of a cylinder pixel.
#[inline(always)]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let mx = ax.max(ay);
    if mx == 0.0 {
        return 0.0;
    }
    let a = ax.min(ay) / mx;
    let s = a * a;
    let mut r = a * (0.999_977_26 + s * (-0.332_623_47 + s * (0.193_543_46 + s * (-0.116_432_87 + s * (0.052_653_32 - s * 0.011_721_2)))));
    if ay > ax {
        r = std::f32::consts::FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 { -r } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_is_accurate() {
        for i in 0..360 {
            let a = (i as f32 - 179.5).to_radians();
            let (s, c) = a.sin_cos();
            for r in [0.01f32, 1.0, 300.0] {
                let e = (fast_atan2(s * r, c * r) - (s * r).atan2(c * r)).abs();
                assert!(e < 1e-5, "{a}: {e}");
            }
        }
    }

    fn flat() -> Surface {
        Surface::Flat { rgb: [100, 100, 100] }
    }

    #[test]
    fn quad_cylinder_ellipsoid_hits_match_geometry() {
        let cam = Vector3::new(0.0, 0.0, -1.0);
        // Panel 10 m north, 2 m wide, 2 m tall standing on the ground: centre at z = -1.
        let p = Obstacle::panel(Vector3::new(10.0, 0.0, 0.0), 0.0, 2.0, 2.0, flat());
        let s = PreparedShape::prepare(&p.parts[0].shape, &cam).unwrap();
        let d = V3::new(1.0, 0.05, 0.0);
        let h = s.intersect(&d, f32::INFINITY, 0).unwrap();
        assert!((h.t - 10.0).abs() < 1e-4);
        assert!((h.s - (1.0 + 0.5)).abs() < 1e-4 && (h.q - 1.0).abs() < 1e-4);
        assert!(s.intersect(&V3::new(1.0, 0.2, 0.0), f32::INFINITY, 0).is_none(), "1 m past the edge");
        assert!(s.intersect(&d, 9.0, 0).is_none(), "farther than the current best");
        // Pillar radius 0.5 at 5 m north: front surface at 4.5 m.
        let pl = Obstacle::pillar(Vector3::new(5.0, 0.0, 0.0), 0.5, 3.0, flat());
        let c = PreparedShape::prepare(&pl.parts[0].shape, &cam).unwrap();
        let h = c.intersect(&V3::new(1.0, 0.0, 0.0), f32::INFINITY, 0).unwrap();
        assert!((h.t - 4.5).abs() < 1e-4 && (h.normal - V3::new(-1.0, 0.0, 0.0)).norm() < 1e-4);
        assert!(c.intersect(&V3::new(1.0, 0.0, -0.5), f32::INFINITY, 0).is_none(), "above the 3 m top (z = -3.25)");
        // Sphere crown radius 1 centred 6 m east at the camera's height.
        let e = Shape::Ellipsoid { centre: Vector3::new(0.0, 6.0, -1.0), radii: Vector3::new(1.0, 1.0, 1.0) };
        let es = PreparedShape::prepare(&e, &cam).unwrap();
        let h = es.intersect(&V3::new(0.0, 1.0, 0.0), f32::INFINITY, 0).unwrap();
        assert!((h.t - 5.0).abs() < 1e-4 && (h.normal - V3::new(0.0, -1.0, 0.0)).norm() < 1e-4);
    }

    #[test]
    fn box_back_faces_are_culled_and_aabb_is_tight() {
        let b = Obstacle::cuboid(Vector3::new(10.0, 0.0, 0.0), 0.3, 2.0, 1.0, 1.5, flat());
        let cam = Vector3::new(0.0, 0.0, -1.0);
        let visible = b.parts.iter().filter(|p| PreparedShape::prepare(&p.shape, &cam).is_some()).count();
        // From the south-west-ish, low: the south face, one side face and the top at most.
        assert!((1..=3).contains(&visible), "{visible}");
        assert!((b.aabb_min.z + 1.5).abs() < 1e-12 && b.aabb_max.z.abs() < 1e-12);
    }
}
