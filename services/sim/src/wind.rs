//! Wind: a steady mean plus optional gusts, a first-order Gauss-Markov process per NED axis
//! (the discrete Dryden-like form g_{k+1} = a g_k + σ √(1 − a²) N(0, 1), a = e^{−Δt/τ}),
//! deterministic from a seed (its own ChaCha8 stream). The model feeds the linear drag in `quad`.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindConfig {
    /// Steady wind, NED (m/s): the velocity of the air.
    pub mean_ned: [f64; 3],
    /// Gust standard deviation per axis (m/s); 0 = no gusts.
    pub gust_sigma: [f64; 3],
    /// Gust correlation time (s).
    pub gust_tau: f64,
}

impl Default for WindConfig {
    fn default() -> Self {
        WindConfig {
            mean_ned: [0.0; 3],
            gust_sigma: [0.0; 3],
            gust_tau: 2.0,
        }
    }
}

impl WindConfig {
    pub fn is_valid(&self) -> bool {
        self.mean_ned.iter().all(|x| x.is_finite())
            && self.gust_sigma.iter().all(|x| x.is_finite() && *x >= 0.0)
            && self.gust_tau.is_finite()
            && self.gust_tau > 0.0
    }
}

#[derive(Debug, Clone)]
pub struct Wind {
    cfg: WindConfig,
    rng: ChaCha8Rng,
    gust: Vector3<f64>,
}

impl Wind {
    pub fn new(cfg: WindConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(4);
        Wind {
            cfg,
            rng,
            gust: Vector3::zeros(),
        }
    }

    /// Advance the gusts by `dt` and return the wind velocity (NED, m/s).
    pub fn step(&mut self, dt: f64) -> Vector3<f64> {
        let a = (-dt / self.cfg.gust_tau).exp();
        let b = (1.0 - a * a).max(0.0).sqrt();
        for i in 0..3 {
            let s = self.cfg.gust_sigma[i];
            if s > 0.0 {
                let n: f64 = self.rng.sample(StandardNormal);
                self.gust[i] = a * self.gust[i] + s * b * n;
            }
        }
        self.current()
    }

    pub fn current(&self) -> Vector3<f64> {
        Vector3::from(self.cfg.mean_ned) + self.gust
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gusts_have_the_configured_variance_and_are_seeded() {
        let cfg = WindConfig {
            mean_ned: [1.0, 0.0, 0.0],
            gust_sigma: [0.0, 2.0, 0.0],
            gust_tau: 0.5,
        };
        let mut w = Wind::new(cfg.clone(), 9);
        let (mut sum, mut sq, n) = (0.0, 0.0, 200_000);
        for _ in 0..n {
            let v = w.step(0.01);
            assert_eq!(v.x, 1.0);
            assert_eq!(v.z, 0.0);
            sum += v.y;
            sq += v.y * v.y;
        }
        let mean = sum / n as f64;
        let sd = (sq / n as f64 - mean * mean).sqrt();
        assert!(
            mean.abs() < 0.1 && (sd / 2.0 - 1.0).abs() < 0.06,
            "{mean} {sd}"
        );
        let (mut a, mut b) = (Wind::new(cfg.clone(), 1), Wind::new(cfg.clone(), 1));
        let mut c = Wind::new(cfg, 2);
        for _ in 0..10 {
            assert_eq!(a.step(0.01), b.step(0.01));
            c.step(0.01);
        }
        assert_ne!(a.current(), c.current());
    }
}
