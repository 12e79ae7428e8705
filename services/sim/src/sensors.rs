//! Sensor models: IMU (gyroscope + accelerometer), ultrasonic altimeter, barometer.
//!
//! Every model draws from its own ChaCha8 stream of one seed, so a run is reproducible bit for
//! bit and adding a sensor read does not shift another sensor's noise.
//!
//! * IMU: continuous-time white noise density σ (per √Hz) and bias random walk σ_b (per √Hz,
//!   i.e. per s·√Hz for the bias), discretised at the IMU rate as in Kalibr / the EuRoC
//!   datasets: n_d = σ / √Δt, b_{k+1} = b_k + σ_b √Δt · N(0, 1). The gyro measures body rates,
//!   the accelerometer the specific force f = C_{b|i}(a − g) in FRD (−g on z at rest), averaged
//!   over the IMU period.
//! * Ultrasonic: range along the body z axis to the ground plane, h / (cos φ cos θ); invalid
//!   (`None`) outside [min, max] or beyond the beam half-angle; Gaussian noise growing with range.
//! * Barometer: altitude AMSL = reference + (−z) + drift + noise, drift a slow random walk; the
//!   pressure from the ISA troposphere formula.

use crate::quad::QuadState;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuConfig {
    pub rate_hz: f64,
    /// Gyro white noise density (rad/s/√Hz).
    pub gyro_noise_density: f64,
    /// Gyro bias random walk (rad/s²/√Hz).
    pub gyro_bias_random_walk: f64,
    /// Standard deviation of the initial gyro bias (rad/s).
    pub gyro_bias_initial: f64,
    /// Accelerometer white noise density (m/s²/√Hz).
    pub accel_noise_density: f64,
    /// Accelerometer bias random walk (m/s³/√Hz).
    pub accel_bias_random_walk: f64,
    /// Standard deviation of the initial accelerometer bias (m/s²).
    pub accel_bias_initial: f64,
}

impl Default for ImuConfig {
    /// The ADIS16448 figures published with the EuRoC MAV datasets, at 250 Hz.
    fn default() -> Self {
        ImuConfig {
            rate_hz: 250.0,
            gyro_noise_density: 1.6968e-4,
            gyro_bias_random_walk: 1.9393e-5,
            gyro_bias_initial: 0.003,
            accel_noise_density: 2.0e-3,
            accel_bias_random_walk: 3.0e-3,
            accel_bias_initial: 0.03,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SonarConfig {
    pub rate_hz: f64,
    pub min_range: f64,
    pub max_range: f64,
    /// Noise σ = noise_sigma + noise_per_metre · range (m).
    pub noise_sigma: f64,
    pub noise_per_metre: f64,
    /// Beyond this tilt (rad) the echo is lost.
    pub max_tilt: f64,
}

impl Default for SonarConfig {
    /// An AR.Drone-like ultrasonic altimeter: 0.2-6 m, 25 Hz, ~1 cm + 0.3 % noise.
    fn default() -> Self {
        SonarConfig {
            rate_hz: 25.0,
            min_range: 0.2,
            max_range: 6.0,
            noise_sigma: 0.01,
            noise_per_metre: 0.003,
            max_tilt: 0.45,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaroConfig {
    pub rate_hz: f64,
    /// White noise σ on the altitude (m).
    pub noise_sigma: f64,
    /// Drift random walk (m/√s).
    pub drift_random_walk: f64,
    /// Altitude AMSL of the local origin z = 0 (m).
    pub reference_altitude_amsl: f64,
}

impl Default for BaroConfig {
    /// An MS5611-like barometer: 50 Hz, 0.1 m noise, ~0.1 m drift per 100 s.
    fn default() -> Self {
        BaroConfig {
            rate_hz: 50.0,
            noise_sigma: 0.1,
            drift_random_walk: 0.01,
            reference_altitude_amsl: 0.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    pub imu: ImuConfig,
    pub sonar: SonarConfig,
    pub baro: BaroConfig,
}

impl SensorConfig {
    /// Every noise, bias and drift set to zero (ideal sensors).
    pub fn ideal() -> Self {
        let mut c = SensorConfig::default();
        c.imu.gyro_noise_density = 0.0;
        c.imu.gyro_bias_random_walk = 0.0;
        c.imu.gyro_bias_initial = 0.0;
        c.imu.accel_noise_density = 0.0;
        c.imu.accel_bias_random_walk = 0.0;
        c.imu.accel_bias_initial = 0.0;
        c.sonar.noise_sigma = 0.0;
        c.sonar.noise_per_metre = 0.0;
        c.baro.noise_sigma = 0.0;
        c.baro.drift_random_walk = 0.0;
        c
    }

    pub fn validate(&self) -> Result<(), SensorError> {
        let i = &self.imu;
        let s = &self.sonar;
        let b = &self.baro;
        for (name, v) in [
            ("imu.rate_hz", i.rate_hz),
            ("sonar.rate_hz", s.rate_hz),
            ("baro.rate_hz", b.rate_hz),
            ("sonar.max_range", s.max_range),
            ("sonar.max_tilt", s.max_tilt),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SensorError::Invalid { name, value: v });
            }
        }
        for (name, v) in [
            ("imu.gyro_noise_density", i.gyro_noise_density),
            ("imu.gyro_bias_random_walk", i.gyro_bias_random_walk),
            ("imu.gyro_bias_initial", i.gyro_bias_initial),
            ("imu.accel_noise_density", i.accel_noise_density),
            ("imu.accel_bias_random_walk", i.accel_bias_random_walk),
            ("imu.accel_bias_initial", i.accel_bias_initial),
            ("sonar.min_range", s.min_range),
            ("sonar.noise_sigma", s.noise_sigma),
            ("sonar.noise_per_metre", s.noise_per_metre),
            ("baro.noise_sigma", b.noise_sigma),
            ("baro.drift_random_walk", b.drift_random_walk),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SensorError::Invalid { name, value: v });
            }
        }
        if s.min_range >= s.max_range {
            return Err(SensorError::Invalid {
                name: "sonar.min_range",
                value: s.min_range,
            });
        }
        if !b.reference_altitude_amsl.is_finite() {
            return Err(SensorError::Invalid {
                name: "baro.reference_altitude_amsl",
                value: b.reference_altitude_amsl,
            });
        }
        Ok(())
    }
}

#[derive(Debug, Error, PartialEq)]
pub enum SensorError {
    #[error("sensor parameter `{name}` = {value} is invalid")]
    Invalid { name: &'static str, value: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ImuSample {
    /// Sample time (ns, simulation clock).
    pub stamp_ns: u64,
    /// Body rates + bias + noise (rad/s), FRD.
    pub gyro: [f64; 3],
    /// Specific force + bias + noise (m/s²), FRD.
    pub accel: [f64; 3],
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SonarSample {
    pub stamp_ns: u64,
    /// Measured range (m), `None` when out of range or the echo is lost.
    pub range: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BaroSample {
    pub stamp_ns: u64,
    /// Pressure altitude AMSL (m).
    pub altitude: f64,
    /// Static pressure (Pa), ISA.
    pub pressure_pa: f64,
    /// Air temperature (°C), ISA at that altitude.
    pub temperature_c: f64,
}

/// The latest sample of each sensor (each has its own rate; compare stamps to see what is new).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SensorReadings {
    pub imu: ImuSample,
    pub sonar: SonarSample,
    pub baro: BaroSample,
}

/// ISA troposphere: p = p₀ (1 − L h / T₀)^(g M / (R L)).
pub fn isa_pressure(altitude_amsl: f64) -> f64 {
    101_325.0 * (1.0 - 2.255_77e-5 * altitude_amsl).powf(5.255_88)
}

/// Inverse of [`isa_pressure`].
pub fn isa_altitude(pressure_pa: f64) -> f64 {
    (1.0 - (pressure_pa / 101_325.0).powf(1.0 / 5.255_88)) / 2.255_77e-5
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(normal(rng), normal(rng), normal(rng))
}

/// Sample period in ns (at least 1 ns).
fn period_ns(rate_hz: f64) -> u64 {
    ((1e9 / rate_hz).round() as u64).max(1)
}

/// The three sensors. Call [`SensorSuite::update`] after every physics step.
#[derive(Debug, Clone)]
pub struct SensorSuite {
    cfg: SensorConfig,
    imu_rng: ChaCha8Rng,
    sonar_rng: ChaCha8Rng,
    baro_rng: ChaCha8Rng,
    gyro_bias: Vector3<f64>,
    accel_bias: Vector3<f64>,
    baro_drift: f64,
    force_sum: Vector3<f64>,
    force_time: f64,
    next_imu_ns: u64,
    next_sonar_ns: u64,
    next_baro_ns: u64,
    ground_z: f64,
    readings: SensorReadings,
}

impl SensorSuite {
    /// `ground_z`: the ground plane the sonar sees (NED z, m).
    pub fn new(cfg: SensorConfig, seed: u64, ground_z: f64) -> Result<Self, SensorError> {
        cfg.validate()?;
        let stream = |k: u64| {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            r.set_stream(k);
            r
        };
        let mut imu_rng = stream(1);
        let gyro_bias = normal3(&mut imu_rng) * cfg.imu.gyro_bias_initial;
        let accel_bias = normal3(&mut imu_rng) * cfg.imu.accel_bias_initial;
        Ok(SensorSuite {
            imu_rng,
            sonar_rng: stream(2),
            baro_rng: stream(3),
            gyro_bias,
            accel_bias,
            baro_drift: 0.0,
            force_sum: Vector3::zeros(),
            force_time: 0.0,
            next_imu_ns: 0,
            next_sonar_ns: 0,
            next_baro_ns: 0,
            ground_z,
            readings: SensorReadings::default(),
            cfg,
        })
    }

    pub fn config(&self) -> &SensorConfig {
        &self.cfg
    }

    pub fn readings(&self) -> &SensorReadings {
        &self.readings
    }

    /// True IMU biases now (for evaluation).
    pub fn biases(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.gyro_bias, self.accel_bias)
    }

    /// Feed one physics step that ended at `now_ns`, lasted `dt` s, with the step's mean specific
    /// force (body). Samples whichever sensors are due. Returns true when a new IMU sample was made.
    pub fn update(
        &mut self,
        now_ns: u64,
        dt: f64,
        s: &QuadState,
        specific_force_body: &Vector3<f64>,
    ) -> bool {
        self.force_sum += specific_force_body * dt;
        self.force_time += dt;
        let mut new_imu = false;
        if now_ns >= self.next_imu_ns {
            self.sample_imu(now_ns, s, specific_force_body);
            self.next_imu_ns =
                next_after(self.next_imu_ns, now_ns, period_ns(self.cfg.imu.rate_hz));
            new_imu = true;
        }
        if now_ns >= self.next_sonar_ns {
            self.sample_sonar(now_ns, s);
            self.next_sonar_ns = next_after(
                self.next_sonar_ns,
                now_ns,
                period_ns(self.cfg.sonar.rate_hz),
            );
        }
        if now_ns >= self.next_baro_ns {
            let period = period_ns(self.cfg.baro.rate_hz);
            self.sample_baro(now_ns, period, s);
            self.next_baro_ns = next_after(self.next_baro_ns, now_ns, period);
        }
        new_imu
    }

    fn sample_imu(&mut self, now_ns: u64, s: &QuadState, specific_force_body: &Vector3<f64>) {
        let c = &self.cfg.imu;
        let dt = 1.0 / c.rate_hz;
        let f = if self.force_time > 0.0 {
            self.force_sum / self.force_time
        } else {
            *specific_force_body
        };
        self.force_sum = Vector3::zeros();
        self.force_time = 0.0;
        let rng = &mut self.imu_rng;
        let gyro = s.rates + self.gyro_bias + normal3(rng) * (c.gyro_noise_density / dt.sqrt());
        let accel = f + self.accel_bias + normal3(rng) * (c.accel_noise_density / dt.sqrt());
        self.gyro_bias += normal3(rng) * (c.gyro_bias_random_walk * dt.sqrt());
        self.accel_bias += normal3(rng) * (c.accel_bias_random_walk * dt.sqrt());
        self.readings.imu = ImuSample {
            stamp_ns: now_ns,
            gyro: gyro.into(),
            accel: accel.into(),
        };
    }

    fn sample_sonar(&mut self, now_ns: u64, s: &QuadState) {
        let c = &self.cfg.sonar;
        let height = self.ground_z - s.position.z;
        // Cosine of the angle between the body z axis and the vertical: cos φ cos θ.
        let cos_tilt = (s.attitude * Vector3::z()).z;
        let noise = normal(&mut self.sonar_rng);
        let range = if cos_tilt > c.max_tilt.cos() && height > 0.0 {
            let r = height / cos_tilt;
            let measured = r + noise * (c.noise_sigma + c.noise_per_metre * r);
            (r >= c.min_range && r <= c.max_range).then_some(measured)
        } else {
            None
        };
        self.readings.sonar = SonarSample {
            stamp_ns: now_ns,
            range,
        };
    }

    fn sample_baro(&mut self, now_ns: u64, period_ns: u64, s: &QuadState) {
        let c = &self.cfg.baro;
        let rng = &mut self.baro_rng;
        let dt = period_ns as f64 * 1e-9;
        self.baro_drift += normal(rng) * c.drift_random_walk * dt.sqrt();
        let altitude = c.reference_altitude_amsl - s.position.z
            + self.baro_drift
            + normal(rng) * c.noise_sigma;
        let temperature_c = 15.0 - 0.0065 * altitude;
        self.readings.baro = BaroSample {
            stamp_ns: now_ns,
            altitude,
            pressure_pa: isa_pressure(altitude),
            temperature_c,
        };
    }
}

fn next_after(prev_due: u64, now: u64, period: u64) -> u64 {
    let mut n = prev_due + period;
    if n <= now {
        // Skip missed samples rather than bursting to catch up.
        n = now + period - (now - prev_due) % period;
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quad::quaternion_from_euler;
    use crate::vehicle::GRAVITY;

    const DT: f64 = 0.002;
    const DT_NS: u64 = 2_000_000;

    fn rest() -> QuadState {
        QuadState::at_rest(Vector3::zeros(), 0.0)
    }

    #[test]
    fn imu_at_rest_statistics() {
        let mut cfg = SensorConfig::default();
        cfg.imu.gyro_bias_random_walk = 0.0;
        cfg.imu.accel_bias_random_walk = 0.0;
        let mut s = SensorSuite::new(cfg.clone(), 7, 0.0).unwrap();
        let f = Vector3::new(0.0, 0.0, -GRAVITY);
        let (bg, ba) = s.biases();
        let (mut n, mut sum_a, mut sum_g, mut sq_g) =
            (0.0, Vector3::zeros(), Vector3::zeros(), 0.0);
        let st = rest();
        for k in 0..20_000u64 {
            if s.update(k * DT_NS, DT, &st, &f) {
                let r = s.readings().imu;
                let g = Vector3::from(r.gyro) - bg;
                sum_a += Vector3::from(r.accel);
                sum_g += g;
                sq_g += g.x * g.x;
                n += 1.0;
            }
        }
        // 250 Hz from a 500 Hz physics loop: every other step.
        assert_eq!(n, 10_000.0);
        let mean_a = sum_a / n;
        assert!((mean_a - (f + ba)).norm() < 3e-3, "{mean_a:?}");
        assert!((sum_g / n).norm() < 1e-4);
        // Discrete σ = density · √rate.
        let sigma = cfg.imu.gyro_noise_density * 250f64.sqrt();
        let measured = (sq_g / n).sqrt();
        assert!(
            (measured / sigma - 1.0).abs() < 0.05,
            "{measured} vs {sigma}"
        );
    }

    #[test]
    fn gyro_bias_random_walk_grows_as_sqrt_time() {
        let mut cfg = SensorConfig::ideal();
        cfg.imu.gyro_bias_random_walk = 1e-3;
        // Over T seconds each axis' bias has σ = rw · √T; check the ensemble over seeds.
        let t_steps = 1000u64; // 2 s
        let mut sq = 0.0;
        let runs = 200;
        for seed in 0..runs {
            let mut s = SensorSuite::new(cfg.clone(), seed, 0.0).unwrap();
            for k in 1..=t_steps {
                s.update(k * DT_NS, DT, &rest(), &Vector3::zeros());
            }
            sq += s.biases().0.norm_squared() / 3.0;
        }
        let sigma = (sq / runs as f64).sqrt();
        let expect = 1e-3 * 2f64.sqrt();
        assert!((sigma / expect - 1.0).abs() < 0.15, "{sigma} vs {expect}");
    }

    #[test]
    fn sonar_range_limits_and_tilt() {
        let mut s = SensorSuite::new(SensorConfig::ideal(), 1, 0.0).unwrap();
        let mut st = rest();
        let mut t = 0;
        let mut read = |st: &QuadState, s: &mut SensorSuite| {
            t += 40_000_000;
            s.update(t, 0.04, st, &Vector3::zeros());
            s.readings().sonar.range
        };
        assert_eq!(read(&st, &mut s), None); // on the ground: below 0.2 m
        st.position.z = -2.0;
        assert!((read(&st, &mut s).unwrap() - 2.0).abs() < 1e-12);
        st.attitude = quaternion_from_euler(0.2, 0.1, 0.5);
        let expect = 2.0 / (0.2f64.cos() * 0.1f64.cos());
        assert!((read(&st, &mut s).unwrap() - expect).abs() < 1e-12);
        st.attitude = quaternion_from_euler(0.6, 0.0, 0.0); // beyond the beam
        assert_eq!(read(&st, &mut s), None);
        st.attitude = quaternion_from_euler(0.0, 0.0, 0.0);
        st.position.z = -6.5;
        assert_eq!(read(&st, &mut s), None);
    }

    #[test]
    fn sonar_and_baro_rates() {
        let mut s = SensorSuite::new(SensorConfig::default(), 3, 0.0).unwrap();
        let mut st = rest();
        st.position.z = -3.0;
        let (mut son, mut bar) = (0, 0);
        let (mut last_s, mut last_b) = (u64::MAX, u64::MAX);
        for k in 0..500u64 {
            s.update(k * DT_NS, DT, &st, &Vector3::zeros());
            let r = s.readings();
            if r.sonar.stamp_ns != last_s {
                son += 1;
                last_s = r.sonar.stamp_ns;
            }
            if r.baro.stamp_ns != last_b {
                bar += 1;
                last_b = r.baro.stamp_ns;
            }
        }
        // 1 s: 25 sonar and 50 baro samples.
        assert_eq!((son, bar), (25, 50));
    }

    #[test]
    fn baro_altitude_noise_and_pressure() {
        let mut cfg = SensorConfig::default();
        cfg.baro.drift_random_walk = 0.0;
        cfg.baro.reference_altitude_amsl = 500.0;
        let mut s = SensorSuite::new(cfg, 11, 0.0).unwrap();
        let mut st = rest();
        st.position.z = -10.0;
        let (mut sum, mut sq, mut n) = (0.0, 0.0, 0.0);
        for k in 1..=50_000u64 {
            s.update(k * DT_NS, DT, &st, &Vector3::zeros());
            if k % 10 == 0 {
                let b = s.readings().baro;
                sum += b.altitude;
                sq += (b.altitude - 510.0).powi(2);
                n += 1.0;
                assert!((isa_altitude(b.pressure_pa) - b.altitude).abs() < 1e-6);
            }
        }
        assert!((sum / n - 510.0).abs() < 0.01);
        assert!(((sq / n).sqrt() - 0.1).abs() < 0.01);
        // ISA: 101325 Pa at sea level, ≈ 89875 Pa at 1000 m.
        assert!((isa_pressure(0.0) - 101_325.0).abs() < 1e-9);
        assert!((isa_pressure(1000.0) - 89_875.0).abs() < 5.0);
    }

    #[test]
    fn same_seed_same_noise_other_seed_other_noise() {
        let run = |seed| {
            let mut s = SensorSuite::new(SensorConfig::default(), seed, 0.0).unwrap();
            let mut st = rest();
            st.position.z = -1.0;
            for k in 1..=100u64 {
                s.update(k * DT_NS, DT, &st, &Vector3::new(0.0, 0.0, -GRAVITY));
            }
            *s.readings()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn bad_config_is_an_error() {
        let mut c = SensorConfig::default();
        c.sonar.min_range = 7.0;
        assert!(SensorSuite::new(c, 0, 0.0).is_err());
        let mut c = SensorConfig::default();
        c.imu.rate_hz = f64::NAN;
        assert!(c.validate().is_err());
    }
}
