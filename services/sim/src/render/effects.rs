//! Sensor and exposure effects applied after the geometry: exposure gain that drifts
//! (auto-exposure hunting, clouds), a slow illumination gradient across the image,
//! vignetting, and sensor noise (read noise + shot noise), then quantisation to 8 bits.
//!
//! Determinism: one ChaCha8 stream per camera (seeded from the config) draws every random
//! quantity of a frame, in a fixed order; per-pixel noise is read from a fixed table of
//! normal samples at per-row offsets keyed by a ChaCha draw per frame (a hash per pixel
//! would cost more than the whole ground render; see [`expose`]).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::RenderError;

/// Photometric model of a camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PhotometricConfig {
    /// Read noise, standard deviation in gray levels (DN).
    pub read_noise_dn: f32,
    /// Shot noise: variance added per DN of signal (DN), i.e. σ² = read² + shot · signal.
    pub shot_noise_dn: f32,
    /// Exposure gain (1 = the scene's radiance as is).
    pub gain: f32,
    /// Log-gain random walk, standard deviation per √s (mean-reverting towards 0).
    pub gain_drift_per_sqrt_s: f32,
    /// Mean-reversion time constant of the gain drift (s).
    pub gain_drift_tau_s: f32,
    /// Illumination gradient: maximum relative brightness change edge to centre.
    pub gradient_max: f32,
    /// Gradient random walk per √s (each of its x and y components).
    pub gradient_drift_per_sqrt_s: f32,
    /// Vignetting: relative brightness loss at the image corners (0 = none).
    pub vignetting: f32,
    /// Exposure time (s): the span of the sub-poses averaged for motion blur.
    pub exposure_s: f32,
    /// Sub-poses averaged per frame (1 = no motion blur).
    pub motion_blur_samples: u32,
}

impl Default for PhotometricConfig {
    fn default() -> Self {
        PhotometricConfig {
            read_noise_dn: 2.0,
            shot_noise_dn: 0.05,
            gain: 1.0,
            gain_drift_per_sqrt_s: 0.03,
            gain_drift_tau_s: 5.0,
            gradient_max: 0.15,
            gradient_drift_per_sqrt_s: 0.02,
            vignetting: 0.15,
            exposure_s: 0.01,
            motion_blur_samples: 1,
        }
    }
}

impl PhotometricConfig {
    /// A perfect sensor: no noise, no drift, no gradient, no vignetting, no blur.
    pub fn ideal() -> Self {
        PhotometricConfig {
            read_noise_dn: 0.0,
            shot_noise_dn: 0.0,
            gain: 1.0,
            gain_drift_per_sqrt_s: 0.0,
            gain_drift_tau_s: 5.0,
            gradient_max: 0.0,
            gradient_drift_per_sqrt_s: 0.0,
            vignetting: 0.0,
            exposure_s: 0.0,
            motion_blur_samples: 1,
        }
    }

    pub fn validate(&self) -> Result<(), RenderError> {
        let ok = self.read_noise_dn >= 0.0
            && self.shot_noise_dn >= 0.0
            && self.gain > 0.0
            && self.gain.is_finite()
            && self.gain_drift_per_sqrt_s >= 0.0
            && self.gain_drift_tau_s > 0.0
            && (0.0..1.0).contains(&self.gradient_max)
            && self.gradient_drift_per_sqrt_s >= 0.0
            && (0.0..1.0).contains(&self.vignetting)
            && self.exposure_s >= 0.0
            && (1..=64).contains(&self.motion_blur_samples);
        if ok { Ok(()) } else { Err(RenderError::InvalidConfig(format!("photometric parameters out of range: {self:?}"))) }
    }
}

/// The effect parameters drawn for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameEffects {
    pub gain: f32,
    /// Relative brightness slope per half image width / height.
    pub gradient: [f32; 2],
    pub noise_key: u64,
}

/// Per-camera photometric state (the drifting quantities and the random stream).
#[derive(Debug, Clone)]
pub struct Photometric {
    pub config: PhotometricConfig,
    rng: ChaCha8Rng,
    log_gain: f32,
    gradient: [f32; 2],
    /// Gain set from outside (a scripted light change), multiplies the configured gain.
    pub scripted_gain: f32,
}

impl Photometric {
    pub fn new(config: PhotometricConfig, seed: u64) -> Result<Self, RenderError> {
        config.validate()?;
        Ok(Photometric { config, rng: ChaCha8Rng::seed_from_u64(seed), log_gain: 0.0, gradient: [0.0; 2], scripted_gain: 1.0 })
    }

    /// Advances the drifts by `dt` (s) and draws this frame's effects. Ornstein-Uhlenbeck
    /// on the log-gain (so the gain stays positive and returns to the nominal exposure),
    /// bounded random walk on the gradient.
    pub fn next_frame(&mut self, dt: f32) -> FrameEffects {
        let c = &self.config;
        let dt = dt.max(0.0);
        let n1: f32 = StandardNormal.sample(&mut self.rng);
        let n2: f32 = StandardNormal.sample(&mut self.rng);
        let n3: f32 = StandardNormal.sample(&mut self.rng);
        self.log_gain += -self.log_gain * dt / c.gain_drift_tau_s + c.gain_drift_per_sqrt_s * dt.sqrt() * n1;
        let step = c.gradient_drift_per_sqrt_s * dt.sqrt();
        for (g, n) in self.gradient.iter_mut().zip([n2, n3]) {
            *g = (*g + step * n).clamp(-c.gradient_max, c.gradient_max);
        }
        let noise_key = self.rng.random::<u64>();
        FrameEffects { gain: c.gain * self.scripted_gain * self.log_gain.exp(), gradient: self.gradient, noise_key }
    }
}

#[inline(always)]
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Approximately N(0, 1) from one 64-bit draw (sum of four 16-bit uniforms).
#[cfg(test)]
#[inline(always)]
fn gauss(bits: u64) -> f32 {
    let s = (bits & 0xffff) + ((bits >> 16) & 0xffff) + ((bits >> 32) & 0xffff) + (bits >> 48);
    // mean 4 * 32767.5, sd sqrt(4 * (65536² - 1) / 12) = 37837.23
    (s as f32 - 131_070.0) * (1.0 / 37_837.23)
}

/// Standard normal samples the pixel noise reads from (2^17, drawn once from a fixed
/// ChaCha8 stream). Each row of each frame starts at its own offset, drawn from the frame's
/// `noise_key`, and reads the table contiguously: the per-pixel cost is one load (a hash per
/// pixel costs more than the ground render), and contiguous reads let the exposure loop
/// vectorise. Two rows of a frame share noise only if their offsets coincide (about one
/// pair per 480-row frame, never the same pair twice).
const NOISE_LEN: usize = 1 << 17;

fn noise_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut rng = ChaCha8Rng::seed_from_u64(0x6e6f_6973_6500_0001);
        (0..NOISE_LEN).map(|_| StandardNormal.sample(&mut rng)).collect()
    })
}

/// Turns the 8.8 fixed-point radiance (`C` channels, RGB order) into 8-bit output: gain ×
/// (1 + gradient) × vignetting, plus noise of σ² = read² + shot · signal (signal in DN,
/// clamped to 0..=255), rounded and saturated. `C = 3` writes BGR (OpenCV's order). `out`
/// rows start every `stride` bytes.
#[allow(clippy::too_many_arguments)]
pub fn expose<const C: usize>(
    cfg: &PhotometricConfig,
    fx: &FrameEffects,
    radiance: &[u16],
    width: usize,
    height: usize,
    out: &mut [u8],
    stride: usize,
) {
    let (cx, cy) = ((width as f32 - 1.0) * 0.5, (height as f32 - 1.0) * 0.5);
    let (ix, iy) = (1.0 / (width as f32 * 0.5), 1.0 / (height as f32 * 0.5));
    // Vignetting 1 - k r² with r normalised to 1 at the corners.
    let k = cfg.vignetting * 0.5;
    let noisy = cfg.read_noise_dn > 0.0 || cfg.shot_noise_dn > 0.0;
    let (read2, shot) = (cfg.read_noise_dn * cfg.read_noise_dn, cfg.shot_noise_dn);
    // Per column: x offset and x² of the vignetting (the row terms are added per row).
    let mut col_dx = vec![0f32; width];
    let mut col_sq = vec![0f32; width];
    for u in 0..width {
        col_dx[u] = u as f32 - cx;
        let x = col_dx[u] * ix;
        col_sq[u] = x * x;
    }
    let table = noise_table();
    let row_len = C * width;
    let span = NOISE_LEN.saturating_sub(row_len).max(1) as u64;
    let mut state = fx.noise_key;
    let scale = fx.gain * (1.0 / 256.0);
    let mut vals = vec![0f32; row_len];
    for v in 0..height {
        let y = (v as f32 - cy) * iy;
        let row_base = scale * (1.0 + fx.gradient[1] * y);
        let row_gx = scale * fx.gradient[0] * ix;
        let ky = 1.0 - k * y * y;
        let src = &radiance[v * row_len..(v + 1) * row_len];
        // Pass 1: radiance x gain (branch-free, vectorised).
        for u in 0..width {
            let g = (row_base + row_gx * col_dx[u]) * (ky - k * col_sq[u]);
            for c in 0..C {
                vals[C * u + c] = src[C * u + c] as f32 * g;
            }
        }
        // Pass 2: noise from the row's stretch of the table (one draw per row).
        if noisy {
            let start = (splitmix64(&mut state) % span) as usize;
            let noise = &table[start..start + row_len.min(NOISE_LEN)];
            for (val, n) in vals.iter_mut().zip(noise) {
                *val += (read2 + shot * val.clamp(0.0, 255.0)).sqrt() * n;
            }
        }
        let dst = &mut out[v * stride..v * stride + row_len];
        if C == 1 {
            for (d, val) in dst.iter_mut().zip(&vals) {
                *d = (val + 0.5) as u8; // float -> int casts saturate
            }
        } else {
            // RGB -> BGR.
            for (d, p) in dst.chunks_exact_mut(C).zip(vals.chunks_exact(C)) {
                for c in 0..C {
                    d[C - 1 - c] = (p[c] + 0.5) as u8;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_has_unit_variance_and_zero_mean() {
        let mut s = 42u64;
        let n = 200_000;
        let (mut m, mut v) = (0f64, 0f64);
        for _ in 0..n {
            let g = gauss(splitmix64(&mut s)) as f64;
            m += g;
            v += g * g;
        }
        m /= n as f64;
        v = v / n as f64 - m * m;
        assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.02, "mean {m} var {v}");
    }

    #[test]
    fn ideal_exposure_is_identity_and_noise_has_configured_sigma() {
        let (w, h) = (64, 32);
        let rad: Vec<u16> = (0..w * h).map(|i| ((i % 200) as u16) * 256).collect();
        let mut out = vec![0u8; w * h];
        let mut p = Photometric::new(PhotometricConfig::ideal(), 1).unwrap();
        let fx = p.next_frame(1.0 / 30.0);
        expose::<1>(&p.config, &fx, &rad, w, h, &mut out, w);
        assert!(out.iter().enumerate().all(|(i, v)| *v as usize == i % 200));

        let cfg = PhotometricConfig { read_noise_dn: 4.0, ..PhotometricConfig::ideal() };
        let flat = vec![100u16 * 256; w * h];
        let mut p = Photometric::new(cfg, 7).unwrap();
        let fx = p.next_frame(0.0);
        expose::<1>(&cfg, &fx, &flat, w, h, &mut out, w);
        let n = out.len() as f64;
        let mean = out.iter().map(|v| *v as f64).sum::<f64>() / n;
        let var = out.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n;
        // rounding adds 1/12 DN² of variance
        assert!((mean - 100.0).abs() < 0.3 && (var.sqrt() - (16.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.25, "{mean} {var}");
    }

    #[test]
    fn gain_gradient_and_vignetting_shape_a_flat_field() {
        let (w, h) = (41, 21);
        let flat = vec![100u16 * 256; w * h];
        let cfg = PhotometricConfig { gain: 1.5, vignetting: 0.2, ..PhotometricConfig::ideal() };
        let mut p = Photometric::new(cfg, 3).unwrap();
        let fx = p.next_frame(0.0);
        let mut out = vec![0u8; w * h];
        expose::<1>(&cfg, &fx, &flat, w, h, &mut out, w);
        assert_eq!(out[10 * w + 20], 150, "centre = gain x radiance");
        // corners lose `vignetting` (r = 1 there up to the half-pixel)
        let corner = out[0] as f32;
        assert!((corner - 150.0 * 0.8).abs() <= 2.0, "{corner}");
        // a gradient brightens one side, darkens the other
        let g = FrameEffects { gain: 1.0, gradient: [0.1, 0.0], noise_key: 0 };
        let c0 = PhotometricConfig::ideal();
        expose::<1>(&c0, &g, &flat, w, h, &mut out, w);
        assert!(out[10 * w] < 100 && out[10 * w + w - 1] > 100 && out[10 * w + 20] == 100);
        // saturation instead of wrap-around
        let g = FrameEffects { gain: 4.0, gradient: [0.0, 0.0], noise_key: 0 };
        expose::<1>(&c0, &g, &flat, w, h, &mut out, w);
        assert!(out.iter().all(|v| *v == 255));
    }

    #[test]
    fn drift_is_deterministic_and_bounded() {
        let cfg = PhotometricConfig { gain_drift_per_sqrt_s: 0.2, gradient_drift_per_sqrt_s: 0.5, ..PhotometricConfig::default() };
        let mut a = Photometric::new(cfg, 11).unwrap();
        let mut b = Photometric::new(cfg, 11).unwrap();
        let mut c = Photometric::new(cfg, 12).unwrap();
        let mut differs = false;
        for _ in 0..300 {
            let (fa, fb, fc) = (a.next_frame(0.033), b.next_frame(0.033), c.next_frame(0.033));
            assert_eq!(fa, fb);
            differs |= fa != fc;
            assert!(fa.gradient.iter().all(|g| g.abs() <= cfg.gradient_max));
            assert!(fa.gain > 0.0);
        }
        assert!(differs);
        assert!(Photometric::new(PhotometricConfig { gain: -1.0, ..cfg }, 0).is_err());
    }
}
