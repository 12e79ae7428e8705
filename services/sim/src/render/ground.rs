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

/// Pixels per chunk. A chunk's homography is computed in one branch-free loop the compiler
/// vectorises (no per-pixel test), its texels fetched in a second loop; the mip level is
/// chosen once per chunk from its middle pixel (along 16 pixels the footprint changes by far
/// less than the factor 2 between levels, except at grazing angles where the chunk is near
/// the horizon and mostly sky). A chunk with any pixel off the ground (background, invalid
/// ray) takes the per-pixel path.
const CHUNK: usize = 16;

/// Shades the chunk `dst[C·u0 ..]` of `n` ground pixels from homogeneous (X, Y, W).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn shade_chunk<const C: usize>(tex: &MipTexture, gf: &GroundFrame, xs: &[f32; CHUNK], ys: &[f32; CHUNK], ws: &[f32; CHUNK], n: usize, u0: usize, dst: &mut [u16]) {
    let w_mid = ws[n / 2];
    let level = mip_level_area(gf.area_k / (w_mid * w_mid * w_mid), tex.max_level());
    let lv = &tex.gray[level];
    let (sc, off) = (lv.scale, lv.offset);
    let mut fx = [0i32; CHUNK];
    let mut fy = [0i32; CHUNK];
    for i in 0..CHUNK {
        // Whole chunk (a short last chunk computes a few unused lanes): no trip-count branch.
        let inv = 1.0 / ws[i];
        fx[i] = (xs[i] * inv * sc + off) as i32;
        fy[i] = (ys[i] * inv * sc + off) as i32;
    }
    let light = gf.light_fix;
    let out = &mut dst[C * u0..C * (u0 + n)];
    if C == 1 {
        for (i, o) in out.iter_mut().enumerate() {
            *o = ((lv.sample_fixed(fx[i], fy[i])[0] * light) >> 8).min(65535) as u16;
        }
    } else {
        match &tex.rgb {
            Some(levels) => {
                let lv = &levels[level.min(levels.len() - 1)];
                for i in 0..n {
                    let rgb = lv.sample_fixed(fx[i], fy[i]);
                    for c in 0..C {
                        out[C * i + c] = ((rgb[c] * light) >> 8).min(65535) as u16;
                    }
                }
            }
            None => {
                for i in 0..n {
                    let g = ((lv.sample_fixed(fx[i], fy[i])[0] * light) >> 8).min(65535) as u16;
                    for c in 0..C {
                        out[C * i + c] = g;
                    }
                }
            }
        }
    }
}

/// Gray background of a chunk that sees no ground: [`background`] per pixel, branch-free
/// (the BT.601 luma of the sky gradient is the gradient of the lumas).
#[inline(always)]
fn sky_chunk_gray(bg: &Background, ws: &[f32; CHUNK], xy: &[f32], n: usize, out: &mut [u16]) {
    let luma = |c: [u8; 3]| 0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32;
    match *bg {
        Background::Flat(c) => out.fill(((luma(c) * 256.0) as u32).min(65535) as u16),
        Background::Sky { horizon, zenith } => {
            let (h, z) = (luma(horizon), luma(zenith));
            for i in 0..n {
                let (x, y) = (xy[2 * i], xy[2 * i + 1]);
                let e = (-ws[i] / (x * x + y * y + 1.0).sqrt()).clamp(0.0, 1.0);
                out[i] = (((h + (z - h) * e) * 256.0) as u32).min(65535) as u16;
            }
        }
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
    let (mut xs, mut ys, mut ws) = ([0f32; CHUNK], [0f32; CHUNK], [1f32; CHUNK]);
    let mut u = u0;
    while u < u1 {
        let n = (u1 - u).min(CHUNK);
        for i in 0..CHUNK {
            let uf = (u + i) as f32;
            xs[i] = base[0] + uf * step[0];
            ys[i] = base[1] + uf * step[1];
            ws[i] = base[2] + uf * step[2];
        }
        if ws[..n].iter().all(|w| *w > gf.w_min) {
            shade_chunk::<C>(tex, gf, &xs, &ys, &ws, n, u, dst);
        } else {
            for i in 0..n {
                let w = ws[i];
                if w > gf.w_min {
                    let (tx, ty, level) = gf.texel(xs[i], ys[i], w, max_level);
                    let mut o = [0u32; C];
                    if C == 1 {
                        o[0] = (tex.sample_gray(level, tx, ty) * gf.light_fix) >> 8;
                    } else {
                        let rgb = tex.sample_rgb(level, tx, ty);
                        for c in 0..C {
                            o[c] = (rgb[c] * gf.light_fix) >> 8;
                        }
                    }
                    store::<C>(dst, u + i, o);
                } else {
                    let x = x0 + (u + i) as f32 * ifx;
                    store::<C>(dst, u + i, background::<C>(bg, w, (x * x + y * y + 1.0).sqrt()));
                }
            }
        }
        u += n;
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
    let (mut xs, mut ys, mut ws) = ([0f32; CHUNK], [0f32; CHUNK], [1f32; CHUNK]);
    let mut u = u0;
    while u < u1 {
        let n = (u1 - u).min(CHUNK);
        let row = &xy[2 * u..2 * (u + n)];
        for i in 0..n {
            let (x, y) = (row[2 * i], row[2 * i + 1]);
            xs[i] = g[0][0] * x + g[0][1] * y + g[0][2];
            ys[i] = g[1][0] * x + g[1][1] * y + g[1][2];
            ws[i] = g[2][0] * x + g[2][1] * y + g[2][2];
        }
        // An invalid ray (NaN) fails both tests.
        if ws[..n].iter().all(|w| *w > gf.w_min) {
            shade_chunk::<C>(tex, gf, &xs, &ys, &ws, n, u, dst);
        } else if C == 1 && ws[..n].iter().all(|w| *w <= gf.w_min) {
            sky_chunk_gray(bg, &ws, row, n, &mut dst[u..u + n]);
        } else {
            for i in 0..n {
                let (x, y) = (row[2 * i], row[2 * i + 1]);
                if x.is_nan() {
                    store::<C>(dst, u + i, [0; C]);
                } else if ws[i] > gf.w_min {
                    store::<C>(dst, u + i, ground_sample::<C>(tex, gf, xs[i], ys[i], ws[i]));
                } else {
                    store::<C>(dst, u + i, background::<C>(bg, ws[i], (x * x + y * y + 1.0).sqrt()));
                }
            }
        }
        u += n;
    }
}
