//! Textures: decoding photographs (PNG/JPEG via the `image` crate) into 8-bit gray and RGB
//! buffers, and the sampling structure the renderers use: a mip pyramid whose every level
//! is stored already mirror-tiled (2W x 2H, plus one wrap row and column), so that seamless
//! mirrored tiling of an unbounded plane costs one floor per axis and bilinear filtering
//! never branches on the tile edge.
//!
//! Texel convention: texel `i` has its centre at continuous coordinate `i`.
//! Gray is BT.601 luma (0.299 R + 0.587 G + 0.114 B), the weights OpenCV's `cvtColor` uses,
//! so a gray frame and the gray of a BGR frame agree with what VO computes.

use std::path::Path;

use super::RenderError;

/// A decoded image: gray always, RGB too (equal to gray for a gray source).
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    pub width: usize,
    pub height: usize,
    /// Row-major gray, `width * height`.
    pub gray: Vec<u8>,
    /// Row-major interleaved RGB, `3 * width * height`.
    pub rgb: Vec<u8>,
    /// False when the source had no colour (RGB is gray replicated).
    pub is_colour: bool,
}

/// BT.601 luma in 8 bits (fixed-point, rounded).
pub fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((299 * r as u32 + 587 * g as u32 + 114 * b as u32 + 500) / 1000) as u8
}

impl Texture {
    /// Decodes PNG or JPEG bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, RenderError> {
        let img = image::load_from_memory(bytes).map_err(|e| RenderError::Decode(e.to_string()))?;
        let is_colour = img.color().has_color();
        let rgb = img.to_rgb8();
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        Self::from_rgb(w, h, rgb.into_raw(), is_colour)
    }

    /// Reads and decodes an image file.
    pub fn from_path(path: &Path) -> Result<Self, RenderError> {
        let bytes = std::fs::read(path).map_err(|e| RenderError::Io { path: path.display().to_string(), source: e })?;
        Self::from_bytes(&bytes).map_err(|e| match e {
            RenderError::Decode(m) => RenderError::Decode(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// From interleaved RGB.
    pub fn from_rgb(width: usize, height: usize, rgb: Vec<u8>, is_colour: bool) -> Result<Self, RenderError> {
        if width == 0 || height == 0 || rgb.len() != 3 * width * height {
            return Err(RenderError::InvalidConfig(format!("texture {width}x{height} with {} RGB bytes", rgb.len())));
        }
        let gray = rgb.chunks_exact(3).map(|p| luma(p[0], p[1], p[2])).collect();
        Ok(Texture { width, height, gray, rgb, is_colour })
    }

    /// From gray.
    pub fn from_gray(width: usize, height: usize, gray: Vec<u8>) -> Result<Self, RenderError> {
        if width == 0 || height == 0 || gray.len() != width * height {
            return Err(RenderError::InvalidConfig(format!("texture {width}x{height} with {} gray bytes", gray.len())));
        }
        let rgb = gray.iter().flat_map(|g| [*g, *g, *g]).collect();
        Ok(Texture { width, height, gray, rgb, is_colour: false })
    }

    /// Gray as f32 in [0, 1] (for analysis and tests).
    pub fn gray_f32(&self) -> Vec<f32> {
        self.gray.iter().map(|g| *g as f32 / 255.0).collect()
    }

    /// Halves the texture (2x2 box filter, odd edges replicate): the next mip level.
    fn half(&self) -> Texture {
        let (w2, h2) = (self.width.div_ceil(2).max(1), self.height.div_ceil(2).max(1));
        let mut rgb = vec![0u8; 3 * w2 * h2];
        for y in 0..h2 {
            let (y0, y1) = ((2 * y).min(self.height - 1), (2 * y + 1).min(self.height - 1));
            for x in 0..w2 {
                let (x0, x1) = ((2 * x).min(self.width - 1), (2 * x + 1).min(self.width - 1));
                for c in 0..3 {
                    let s = self.rgb[3 * (y0 * self.width + x0) + c] as u32
                        + self.rgb[3 * (y0 * self.width + x1) + c] as u32
                        + self.rgb[3 * (y1 * self.width + x0) + c] as u32
                        + self.rgb[3 * (y1 * self.width + x1) + c] as u32;
                    rgb[3 * (y * w2 + x) + c] = ((s + 2) / 4) as u8;
                }
            }
        }
        let gray = if self.is_colour {
            rgb.chunks_exact(3).map(|p| luma(p[0], p[1], p[2])).collect()
        } else {
            rgb.chunks_exact(3).map(|p| p[0]).collect()
        };
        Texture { width: w2, height: h2, gray, rgb, is_colour: self.is_colour }
    }
}

/// One mip level, stored mirror-tiled with `C` channels: `(2W + 1) x (2H + 1)` texels,
/// the last row/column repeating the first, so `x0 + 1` never needs wrapping. W and H are
/// powers of two (see [`MipTexture::new`]), so reducing a coordinate into the mirror
/// period is a bit mask on its fixed-point value.
#[derive(Debug, Clone)]
pub struct MirrorLevel<const C: usize> {
    pub data: Vec<u8>,
    /// Texel stride of a row (= 2W + 1).
    pub stride: usize,
    /// Masks of the mirror periods 2W - 1, 2H - 1.
    pub mask_x: i32,
    pub mask_y: i32,
    /// 2^-level x 256: level-0 texel coordinate x maps to `x * scale + offset` in this
    /// level's 8.8 fixed point (texel centres stay centres: level-L texel 0 sits over
    /// level-0 texels 0..2^L).
    pub scale: f32,
    pub offset: f32,
}

impl<const C: usize> MirrorLevel<C> {
    fn new(w: usize, h: usize, src: &[u8], level: u32) -> Self {
        debug_assert!(w.is_power_of_two() && h.is_power_of_two());
        let (mw, mh) = (2 * w, 2 * h);
        let stride = mw + 1;
        let mut data = vec![0u8; C * stride * (mh + 1)];
        for y in 0..=mh {
            let sy = mirror_index(y % mh, h);
            for x in 0..=mw {
                let sx = mirror_index(x % mw, w);
                let d = C * (y * stride + x);
                let s = C * (sy * w + sx);
                data[d..d + C].copy_from_slice(&src[s..s + C]);
            }
        }
        let sc = 0.5f32.powi(level as i32);
        MirrorLevel { data, stride, mask_x: mw as i32 - 1, mask_y: mh as i32 - 1, scale: sc * 256.0, offset: (0.5 * sc - 0.5) * 256.0 }
    }

    /// Bilinear sample at level-0 texel coordinates `(x, y)` (any real value: the plane is
    /// tiled by mirroring). Returns each channel as value x 256 (0..=65280), i.e. 8.8 fixed
    /// point, so later gain and noise do not re-quantise. Two float -> int conversions per
    /// sample; floor, fraction and the mirror reduction are integer shifts and masks.
    #[inline(always)]
    pub fn sample(&self, x: f32, y: f32) -> [u32; C] {
        // Saturating casts: coordinates beyond ±8M texels (or NaN) give a valid texel.
        let fx = (x * self.scale + self.offset) as i32;
        let fy = (y * self.scale + self.offset) as i32;
        self.sample_fixed(fx, fy)
    }

    /// Bilinear sample at this level's 8.8 fixed-point coordinates (`x * scale + offset`
    /// truncated): any i32 is valid (the mirror period is a mask).
    #[inline(always)]
    pub fn sample_fixed(&self, fx: i32, fy: i32) -> [u32; C] {
        let ix = ((fx >> 8) & self.mask_x) as usize;
        let iy = ((fy >> 8) & self.mask_y) as usize;
        let wx = (fx & 255) as u32;
        let wy = (fy & 255) as u32;
        let i00 = C * (iy * self.stride + ix);
        let i10 = i00 + C * self.stride;
        // ix ≤ 2W - 1 and iy ≤ 2H - 1 (masks), and the level stores 2W + 1 columns and 2H + 1
        // rows, so i10 + 2C - 1 is inside `data` (checked in debug builds).
        debug_assert!(i10 + 2 * C <= self.data.len());
        let d = &self.data;
        let mut out = [0u32; C];
        for (c, o) in out.iter_mut().enumerate() {
            // SAFETY: in bounds by the mask argument above.
            let (a, b, p, q) = unsafe {
                (
                    *d.get_unchecked(i00 + c) as u32,
                    *d.get_unchecked(i00 + C + c) as u32,
                    *d.get_unchecked(i10 + c) as u32,
                    *d.get_unchecked(i10 + C + c) as u32,
                )
            };
            let top = a * (256 - wx) + b * wx;
            let bot = p * (256 - wx) + q * wx;
            *o = (top * (256 - wy) + bot * wy) >> 8;
        }
        out
    }
}

/// Index into a texture of size `n` for a position `m` in one mirror period `[0, 2n)`.
fn mirror_index(m: usize, n: usize) -> usize {
    if m < n { m } else { 2 * n - 1 - m }
}

/// A texture ready for rendering: mirror-tiled mip pyramid in gray, and in RGB for colour
/// sources (gray sources answer RGB requests with their gray level).
///
/// The source is resampled (bilinear) to power-of-two sides, the nearest in log scale
/// (512 stays 512, 1469 becomes 2048, 1274 becomes 1024), so tiling is a bit mask. Texel
/// coordinates given to the samplers are in the resampled texture; `scale_x`/`scale_y`
/// convert from source texels (what a world's `m_per_px` refers to).
#[derive(Debug, Clone)]
pub struct MipTexture {
    /// Resampled (power-of-two) size.
    pub width: usize,
    pub height: usize,
    /// Resampled texels per source texel along x and y.
    pub scale_x: f64,
    pub scale_y: f64,
    pub gray: Vec<MirrorLevel<1>>,
    pub rgb: Option<Vec<MirrorLevel<3>>>,
    /// Mean gray (0..=255): what the texture looks like from very far away.
    pub mean_gray: f32,
}

/// Nearest power of two in log scale, at most 4096.
fn pow2_side(n: usize) -> usize {
    let lo = (n.max(1)).next_power_of_two();
    let lo = if lo > n { lo / 2 } else { lo }.max(1);
    let hi = lo * 2;
    let side = if (n as f64 / lo as f64) < (hi as f64 / n as f64) { lo } else { hi };
    side.min(4096)
}

/// Bilinear resize (edge texels clamped), texel centres mapped onto texel centres.
fn resize(tex: &Texture, w: usize, h: usize) -> Texture {
    if w == tex.width && h == tex.height {
        return tex.clone();
    }
    let mut rgb = vec![0u8; 3 * w * h];
    let (sx, sy) = (tex.width as f64 / w as f64, tex.height as f64 / h as f64);
    for y in 0..h {
        let fy = ((y as f64 + 0.5) * sy - 0.5).clamp(0.0, (tex.height - 1) as f64);
        let y0 = fy.floor() as usize;
        let y1 = (y0 + 1).min(tex.height - 1);
        let b = fy - y0 as f64;
        for x in 0..w {
            let fx = ((x as f64 + 0.5) * sx - 0.5).clamp(0.0, (tex.width - 1) as f64);
            let x0 = fx.floor() as usize;
            let x1 = (x0 + 1).min(tex.width - 1);
            let a = fx - x0 as f64;
            for c in 0..3 {
                let p = |xx: usize, yy: usize| tex.rgb[3 * (yy * tex.width + xx) + c] as f64;
                let v = (1.0 - b) * ((1.0 - a) * p(x0, y0) + a * p(x1, y0)) + b * ((1.0 - a) * p(x0, y1) + a * p(x1, y1));
                rgb[3 * (y * w + x) + c] = v.round() as u8;
            }
        }
    }
    let gray = if tex.is_colour { rgb.chunks_exact(3).map(|p| luma(p[0], p[1], p[2])).collect() } else { rgb.chunks_exact(3).map(|p| p[0]).collect() };
    Texture { width: w, height: h, gray, rgb, is_colour: tex.is_colour }
}

impl MipTexture {
    pub fn new(tex: &Texture) -> Self {
        let (w, h) = (pow2_side(tex.width), pow2_side(tex.height));
        let base = resize(tex, w, h);
        let mut gray = Vec::new();
        let mut rgb = tex.is_colour.then(Vec::new);
        let mut level = base;
        let mut l = 0u32;
        loop {
            gray.push(MirrorLevel::<1>::new(level.width, level.height, &level.gray, l));
            if let Some(r) = rgb.as_mut() {
                r.push(MirrorLevel::<3>::new(level.width, level.height, &level.rgb, l));
            }
            if (level.width <= 1 && level.height <= 1) || gray.len() >= 16 {
                break;
            }
            level = level.half();
            l += 1;
        }
        let mean_gray = tex.gray.iter().map(|g| *g as f64).sum::<f64>() as f32 / tex.gray.len() as f32;
        MipTexture {
            width: w,
            height: h,
            scale_x: w as f64 / tex.width as f64,
            scale_y: h as f64 / tex.height as f64,
            gray,
            rgb,
            mean_gray,
        }
    }

    /// Coarsest level index.
    pub fn max_level(&self) -> usize {
        self.gray.len() - 1
    }

    /// Gray sample (8.8 fixed point) at level-0 texel coordinates.
    #[inline(always)]
    pub fn sample_gray(&self, level: usize, x: f32, y: f32) -> u32 {
        self.gray[level.min(self.gray.len() - 1)].sample(x, y)[0]
    }

    /// RGB sample (8.8 fixed point each) at level-0 texel coordinates.
    #[inline(always)]
    pub fn sample_rgb(&self, level: usize, x: f32, y: f32) -> [u32; 3] {
        match &self.rgb {
            Some(r) => r[level.min(r.len() - 1)].sample(x, y),
            None => {
                let g = self.sample_gray(level, x, y);
                [g, g, g]
            }
        }
    }
}

/// Mip level for a footprint of `texels_per_pixel` (linear): round(log2), read from the
/// f32's bits (exponent + linear mantissa ≈ log2 · 2^23, error < 0.09 level), no float
/// conversion or libm call in the pixel loop.
#[inline(always)]
pub fn mip_level_linear(texels_per_pixel: f32, max_level: usize) -> usize {
    let l = (texels_per_pixel.max(1e-30).to_bits() as i32 - (127 << 23) + (1 << 22)) >> 23;
    (l.max(0) as usize).min(max_level)
}

/// Same from a footprint area (texels² per pixel): round(0.5 log2 area).
#[inline(always)]
pub fn mip_level_area(texels2_per_pixel: f32, max_level: usize) -> usize {
    let l = (texels2_per_pixel.max(1e-30).to_bits() as i32 - (127 << 23) + (1 << 23)) >> 24;
    (l.max(0) as usize).min(max_level)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> Texture {
        let g = (0..w * h).map(|i| ((i % w) * 10 + (i / w) * 3) as u8).collect();
        Texture::from_gray(w, h, g).unwrap()
    }

    #[test]
    fn samples_texel_centres_exactly_and_interpolates_between() {
        let t = MipTexture::new(&ramp(8, 4));
        assert_eq!(t.sample_gray(0, 3.0, 2.0), (30 + 6) * 256);
        // halfway between texels (3,2) and (4,2): 36 and 46 -> 41
        assert_eq!(t.sample_gray(0, 3.5, 2.0), 41 * 256);
        // quarter in both axes: bilinear of 36, 46, 39, 49 -> 36 + 2.5 + 0.75
        let v = t.sample_gray(0, 3.25, 2.25) as f32 / 256.0;
        assert!((v - 39.25).abs() < 0.01, "{v}");
    }

    #[test]
    fn tiling_is_mirrored_and_seamless() {
        let t = MipTexture::new(&ramp(8, 4));
        // x = -1 mirrors to texel 0 (the edge texel repeats), x = 8 mirrors to 7, 9 to 6.
        assert_eq!(t.sample_gray(0, -1.0, 0.0), t.sample_gray(0, 0.0, 0.0));
        assert_eq!(t.sample_gray(0, 8.0, 0.0), 70 * 256);
        assert_eq!(t.sample_gray(0, 9.0, 0.0), 60 * 256);
        // period 16: far away the same pattern
        assert_eq!(t.sample_gray(0, 5.25 + 16.0 * 1000.0, 1.75 - 8.0 * 77.0), t.sample_gray(0, 5.25, 1.75));
        // continuity across the mirror edge: values just either side of 7.5 agree.
        let a = t.sample_gray(0, 7.49, 1.0) as i32;
        let b = t.sample_gray(0, 7.51, 1.0) as i32;
        assert!((a - b).abs() <= 256, "{a} {b}");
    }

    #[test]
    fn mip_levels_average() {
        let t = MipTexture::new(&ramp(8, 4));
        assert_eq!(t.gray.len(), 4); // 8x4, 4x2, 2x1, 1x1
        // level 1 texel 0 = mean of (0,0),(1,0),(0,1),(1,1) = (0+10+3+13)/4 = 6.5 -> 7,
        // centred over level-0 coordinate (0.5, 0.5)
        assert_eq!(t.sample_gray(1, 0.5, 0.5), 7 * 256);
        assert_eq!(mip_level_linear(1.0, 9), 0);
        assert_eq!(mip_level_linear(2.0, 9), 1);
        assert_eq!(mip_level_linear(5.0, 9), 2);
        assert_eq!(mip_level_linear(6.5, 9), 3);
        assert_eq!(mip_level_area(16.0, 9), 2);
        assert_eq!(mip_level_area(1e9, 3), 3);
    }

    #[test]
    fn non_power_of_two_textures_are_resampled_with_scale_factors() {
        assert_eq!((pow2_side(512), pow2_side(1469), pow2_side(1274), pow2_side(300), pow2_side(1)), (512, 2048, 1024, 256, 1));
        // 6x3 horizontal ramp 0, 50, ..., 250 -> 8x4: texel centres map onto texel centres,
        // so resampled texel 3.5 (between 3 and 4) is source texel (3.5+0.5)*6/8-0.5 = 2.5.
        let g: Vec<u8> = (0..18).map(|i| (i % 6 * 50) as u8).collect();
        let t = MipTexture::new(&Texture::from_gray(6, 3, g).unwrap());
        assert_eq!((t.width, t.height), (8, 4));
        assert!((t.scale_x - 8.0 / 6.0).abs() < 1e-12);
        let v = t.sample_gray(0, 3.5, 1.0) as f32 / 256.0;
        assert!((v - 125.0).abs() < 1.5, "{v}");
    }

    #[test]
    fn decodes_png_bytes_and_rejects_garbage() {
        let mut png = Vec::new();
        let img = image::RgbImage::from_fn(4, 2, |x, y| image::Rgb([(x * 60) as u8, (y * 100) as u8, 10]));
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        let t = Texture::from_bytes(&png).unwrap();
        assert_eq!((t.width, t.height, t.is_colour), (4, 2, true));
        assert_eq!(&t.rgb[3 * 5..3 * 6], &[60, 100, 10]);
        assert_eq!(t.gray[5], luma(60, 100, 10));
        assert_eq!(luma(255, 255, 255), 255);
        assert!(matches!(Texture::from_bytes(b"not an image"), Err(RenderError::Decode(_))));
        assert!(matches!(Texture::from_path(Path::new("/nonexistent/x.png")), Err(RenderError::Io { .. })));
    }
}
