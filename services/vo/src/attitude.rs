//! Attitude from raw IMU samples, for the fused configuration when a
//! recorded sequence (`vnav eval vo`, EuRoC `imu0/`) has no attitude of its
//! own. It assumes the IMU axes are the body FRD axes, as a flight
//! controller's are. In flight the VO fuses the autopilot's attitude from
//! `vehicle/state` instead: this filter takes the specific force for
//! gravity, so it is off by the tilt of any sustained acceleration (up to
//! 8° in the 2 m/s turns of `vnav bench vo`).

use nalgebra::{UnitQuaternion, Vector3};

use crate::euler::{Euler, wrap_pi};

/// Complementary attitude filter (Mahony-style without the integral term):
/// gyro integration, roll/pitch pulled towards the gravity direction of the
/// accelerometer with gain `k_acc` (1/s). Yaw is gyro only: no
/// magnetometer in the EuRoC layout, so it starts at 0 (the VO's own
/// convention, world x = initial heading).
#[derive(Debug, Clone)]
pub struct AttitudeFilter {
    q: UnitQuaternion<f64>,
    last_ns: Option<u64>,
    pub k_acc: f64,
}

impl Default for AttitudeFilter {
    fn default() -> Self {
        Self { q: UnitQuaternion::identity(), last_ns: None, k_acc: 1.0 }
    }
}

impl AttitudeFilter {
    /// Feeds one IMU sample: time, gyro (rad/s) and specific force (m/s²)
    /// in body FRD axes (specific force ≈ −g when still).
    pub fn update(&mut self, stamp_ns: u64, gyro: [f64; 3], accel: [f64; 3]) {
        let a = Vector3::from(accel);
        let Some(last) = self.last_ns else {
            // First sample: level from the accelerometer, yaw 0.
            if a.norm() > 1.0 {
                let roll = (-a.y).atan2(-a.z);
                let pitch = a.x.atan2((a.y * a.y + a.z * a.z).sqrt());
                self.q = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
            }
            self.last_ns = Some(stamp_ns);
            return;
        };
        let dt = stamp_ns.saturating_sub(last) as f64 * 1e-9;
        self.last_ns = Some(stamp_ns);
        if !(dt > 0.0 && dt < 0.5) {
            return;
        }
        let mut w = Vector3::from(gyro);
        let an = a.norm();
        if an > 0.5 * 9.81 && an < 1.5 * 9.81 {
            // The specific force of a still vehicle points up: measured "up"
            // in the body against the predicted one (world −z seen from the
            // body); the cross product is the rate that closes the gap.
            let up_meas = a / an;
            let up_pred = self.q.inverse() * Vector3::new(0.0, 0.0, -1.0);
            w += self.k_acc * up_meas.cross(&up_pred);
        }
        self.q *= UnitQuaternion::from_scaled_axis(w * dt);
    }

    /// Roll, pitch, yaw (Eq. 3.25-3.27).
    pub fn euler(&self) -> Euler {
        let (r, p, y) = self.q.euler_angles();
        Euler::new(r, p, wrap_pi(y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attitude_filter_finds_the_tilt_and_integrates_yaw() {
        // Still, rolled by 10°: specific force = R_bw·(0, 0, −g).
        let roll = 10f64.to_radians();
        let g = 9.81;
        let acc = [0.0, -g * roll.sin(), -g * roll.cos()];
        let mut f = AttitudeFilter::default();
        // Yawing at 0.5 rad/s about body z (≈ world down at this tilt) for 2 s.
        for k in 0..=400u64 {
            f.update(k * 5_000_000, [0.0, 0.0, 0.0], acc);
        }
        let e = f.euler();
        assert!((e.roll - roll).abs() < 1e-3, "{e:?}");
        assert!(e.pitch.abs() < 1e-3 && e.yaw.abs() < 1e-3, "{e:?}");
        let mut f = AttitudeFilter::default();
        for k in 0..=400u64 {
            f.update(k * 5_000_000, [0.0, 0.0, 0.5], [0.0, 0.0, -g]);
        }
        assert!((f.euler().yaw - 1.0).abs() < 1e-3, "{:?}", f.euler());
    }
}
