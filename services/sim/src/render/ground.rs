//! The textured ground plane seen by a camera: the exact per-pixel homography from the
//! normalised image plane to ground texels (Eq. B.7-B.8 read backwards: for a plane,
//! K [r1 r2 T] is a homography, and so is its inverse), mip-mapped bilinear sampling, and
//! the background for rays that never reach the ground.
//!
//! For a camera at `o` (NED) with rotation camera -> world `R`, the ray of normalised point
//! (x, y) is `d = R (x, y, 1)` and meets the plane z = z_g at `o + (h / d_z) d` with
//! `h = z_g - o_z` the height above ground. In texels (columns east, rows south):
//!
//! ```text
//! col · d_z = ((o_E - E0) d_z + h d_E) / s
//! row · d_z = ((N0 - o_N) d_z - h d_N) / s
//! ```
//!
//! which is linear in d, hence in (x, y, 1): one 3x3 matrix G per frame. Without lens
//! distortion (x, y) is affine in the pixel, so along a row G·(x, y, 1) only needs one
//! multiply-add per component and one division per pixel; with distortion (x, y) comes
//! from the camera's precomputed [`super::camera::RayTable`].

use nalgebra::{Matrix3, Vector3};

use super::camera::{CameraPose, Intrinsics};
use super::scene::{Background, GroundLayer, Lighting};
use super::texture::{MipTexture, mip_level_area};

/// Rays meeting the ground farther than this (m, along the optical axis) see the
/// background: beyond it a ground texel is far below a pixel and the plane is haze.
pub const FAR_M: f64 = 2000.0;

/// One frame's ground mapping.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GroundFrame {
    /// Normalised (x, y, 1) -> homogeneous texel (col w, row w, w); w = d_z.
    pub g: [[f32; 3]; 3],
    /// Smallest w that still hits the ground nearer than [`FAR_M`].
    pub w_min: f32,
    /// Height above ground (m), > 0.
    pub h: f32,
    /// |det G| / (fx fy): texel area of a pixel is `area_k / w³`.
    pub area_k: f32,
    /// Lighting of the horizontal ground, 8.8 fixed point.
    pub light_fix: u32,
}

impl GroundFrame {
    pub fn new(ground: &GroundLayer, pose: &CameraPose, k: &Intrinsics, lighting: &Lighting) -> Self {
        let r = pose.world_from_camera.matrix();
        let o = pose.position;
        // A camera on or under the ground is kept 1 mm above it (a crashed drone still
        // gets a picture: the texture right under the lens).
        let h = (ground.z - o.z).max(1e-3);
        let s = ground.m_per_px;
        let (e0, n0) = (ground.origin_ne[1], ground.origin_ne[0]);
        let rn = r.row(0);
        let re = r.row(1);
        let rd = r.row(2);
        // Texels of the resampled power-of-two texture (see MipTexture::new).
        let row0 = (rd * (o.y - e0) + re * h) * (ground.texture.scale_x / s);
        let row1 = (rd * (n0 - o.x) - rn * h) * (ground.texture.scale_y / s);
        let gm = Matrix3::from_rows(&[row0, row1, rd.into_owned()]);
        let det = gm.determinant().abs();
        let mut g = [[0f32; 3]; 3];
        for (i, gr) in g.iter_mut().enumerate() {
            for (j, v) in gr.iter_mut().enumerate() {
                *v = gm[(i, j)] as f32;
            }
        }
        let light = lighting.factor(&Vector3::new(0.0, 0.0, -1.0));
        GroundFrame {
            g,
            w_min: (h / FAR_M) as f32,
            h: h as f32,
            area_k: (det / (k.fx * k.fy)) as f32,
            light_fix: (light * 256.0).round() as u32,
        }
    }

    /// Texel coordinates and mip level of the ground point of homogeneous (X, Y, W).
    #[inline(always)]
    pub fn texel(&self, x: f32, y: f32, w: f32, max_level: usize) -> (f32, f32, usize) {
        let inv = 1.0 / w;
        let level = mip_level_area(self.area_k * inv * inv * inv, max_level);
        (x * inv, y * inv, level)
    }
}

/// Shaded ground sample (8.8 fixed point per channel).
#[inline(always)]
pub(crate) fn ground_sample<const C: usize>(tex: &MipTexture, gf: &GroundFrame, x: f32, y: f32, w: f32) -> [u32; C] {
    let (tx, ty, level) = gf.texel(x, y, w, tex.max_level());
    let mut o = [0u32; C];
    if C == 1 {
        o[0] = (tex.sample_gray(level, tx, ty) * gf.light_fix) >> 8;
    } else {
        let rgb = tex.sample_rgb(level, tx, ty);
        for c in 0..C {
            o[c] = (rgb[c] * gf.light_fix) >> 8;
        }
    }
    o
}

/// Background radiance for a ray whose world direction has down component `dz` and
/// length `norm` (8.8 fixed point).
#[inline(always)]
pub(crate) fn background<const C: usize>(bg: &Background, dz: f32, norm: f32) -> [u32; C] {
    let rgb = match *bg {
        Background::Flat(c) => [c[0] as f32, c[1] as f32, c[2] as f32],
        Background::Sky { horizon, zenith } => {
            let e = (-dz / norm).clamp(0.0, 1.0);
            let mut c = [0f32; 3];
            for i in 0..3 {
                c[i] = horizon[i] as f32 + (zenith[i] as f32 - horizon[i] as f32) * e;
            }
            c
        }
    };
    let mut o = [0u32; C];
    if C == 1 {
        o[0] = ((0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]) * 256.0) as u32;
    } else {
        for c in 0..C {
            o[c] = (rgb[c] * 256.0) as u32;
        }
    }
    o
}

#[inline(always)]
fn store<const C: usize>(dst: &mut [u16], u: usize, v: [u32; C]) {
    for c in 0..C {
        dst[C * u + c] = v[c].min(65535) as u16;
    }
}

/// Renders pixels `u0..u1` of row `v` that see only ground or background, from the
/// affine pixel -> normalised map (no distortion): the row-incremental homography.
#[allow(clippy::too_many_arguments)]
pub(crate) fn span_pinhole<const C: usize>(
    tex: &MipTexture,
    gf: &GroundFrame,
    bg: &Background,
    k: &Intrinsics,
    v: usize,
    u0: usize,
    u1: usize,
    dst: &mut [u16],
) {
    let g = &gf.g;
    let y = ((v as f64 - k.cy) / k.fy) as f32;
    let (ifx, x0) = ((1.0 / k.fx) as f32, (-k.cx / k.fx) as f32);
    // X(u) = X0 + u dX, etc.: the homography along the row.
    let mut base = [0f32; 3];
    let mut step = [0f32; 3];
    for i in 0..3 {
        base[i] = g[i][0] * x0 + g[i][1] * y + g[i][2];
        step[i] = g[i][0] * ifx;
    }
    let max_level = tex.max_level();
    for u in u0..u1 {
        let uf = u as f32;
        let w = base[2] + uf * step[2];
        if w > gf.w_min {
            let (tx, ty, level) = gf.texel(base[0] + uf * step[0], base[1] + uf * step[1], w, max_level);
            let mut o = [0u32; C];
            if C == 1 {
                o[0] = (tex.sample_gray(level, tx, ty) * gf.light_fix) >> 8;
            } else {
                let rgb = tex.sample_rgb(level, tx, ty);
                for c in 0..C {
                    o[c] = (rgb[c] * gf.light_fix) >> 8;
                }
            }
            store::<C>(dst, u, o);
        } else {
            let x = x0 + uf * ifx;
            store::<C>(dst, u, background::<C>(bg, w, (x * x + y * y + 1.0).sqrt()));
        }
    }
}

/// Same from the per-pixel ray table (lens distortion). `xy` is the row's (x, y) pairs.
pub(crate) fn span_table<const C: usize>(
    tex: &MipTexture,
    gf: &GroundFrame,
    bg: &Background,
    xy: &[f32],
    u0: usize,
    u1: usize,
    dst: &mut [u16],
) {
    let g = &gf.g;
    for u in u0..u1 {
        let (x, y) = (xy[2 * u], xy[2 * u + 1]);
        if x.is_nan() {
            store::<C>(dst, u, [0; C]);
            continue;
        }
        let w = g[2][0] * x + g[2][1] * y + g[2][2];
        if w > gf.w_min {
            let px = g[0][0] * x + g[0][1] * y + g[0][2];
            let py = g[1][0] * x + g[1][1] * y + g[1][2];
            store::<C>(dst, u, ground_sample::<C>(tex, gf, px, py, w));
        } else {
            store::<C>(dst, u, background::<C>(bg, w, (x * x + y * y + 1.0).sqrt()));
        }
    }
}
