//! PID pieces: the single loop of Eq. 5.12-5.13 / Algorithm 8 (with output
//! clamping) and the cascaded position controller that is the comparison
//! for the fuzzy one (position → velocity → acceleration → attitude).

use serde::{Deserialize, Serialize};

/// Gains and limits of one loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Output clamp ±limit (Algorithm 8's min/max).
    pub limit: f64,
    /// Integral clamp ±i_limit (anti-windup).
    pub i_limit: f64,
}

/// u = kp·err + ki·Σerr·dt + kd·(err − err_prev)/dt (Eq. 5.12), clamped.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    pub gains: PidGains,
    integral: f64,
    prev: Option<f64>,
}

impl Pid {
    pub fn new(gains: PidGains) -> Self {
        Self { gains, integral: 0.0, prev: None }
    }

    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.prev = None;
    }

    pub fn update(&mut self, err: f64, dt: f64) -> f64 {
        let g = self.gains;
        if !err.is_finite() || dt.is_nan() || dt <= 0.0 {
            return 0.0;
        }
        self.integral = (self.integral + err * dt).clamp(-g.i_limit, g.i_limit);
        // No derivative kick on the first sample after a reset.
        let d = self.prev.map_or(0.0, |p| (err - p) / dt);
        self.prev = Some(err);
        (g.kp * err + g.ki * self.integral + g.kd * d).clamp(-g.limit, g.limit)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CascadeConfig {
    /// Position error (m) → velocity set-point (m/s), limit = max speed.
    pub position: PidGains,
    /// Velocity error (m/s) → acceleration (m/s²).
    pub velocity: PidGains,
    /// Largest tilt (rad).
    pub max_tilt: f64,
    /// Altitude error (m) → climb rate (m/s).
    pub altitude: PidGains,
    /// Yaw error (rad) → yaw rate (rad/s).
    pub yaw: PidGains,
}

impl Default for CascadeConfig {
    fn default() -> Self {
        Self {
            position: PidGains { kp: 0.9, ki: 0.0, kd: 0.0, limit: 1.0, i_limit: 0.0 },
            velocity: PidGains { kp: 2.0, ki: 0.3, kd: 0.0, limit: 3.0, i_limit: 1.0 },
            max_tilt: 0.30,
            altitude: PidGains { kp: 1.2, ki: 0.1, kd: 0.0, limit: 1.0, i_limit: 0.5 },
            yaw: PidGains { kp: 1.5, ki: 0.0, kd: 0.0, limit: 1.2, i_limit: 0.0 },
        }
    }
}

const G: f64 = 9.80665;

/// Cascaded PID on the heading frame (forward, right): errors and
/// velocities in, (roll, pitch, yaw rate, climb rate) out.
#[derive(Debug, Clone)]
pub struct CascadedPid {
    cfg: CascadeConfig,
    pos_f: Pid,
    pos_r: Pid,
    vel_f: Pid,
    vel_r: Pid,
    alt: Pid,
    yaw: Pid,
}

impl CascadedPid {
    pub fn new(cfg: CascadeConfig) -> Self {
        Self {
            cfg,
            pos_f: Pid::new(cfg.position),
            pos_r: Pid::new(cfg.position),
            vel_f: Pid::new(cfg.velocity),
            vel_r: Pid::new(cfg.velocity),
            alt: Pid::new(cfg.altitude),
            yaw: Pid::new(cfg.yaw),
        }
    }

    pub fn reset(&mut self) {
        for p in [&mut self.pos_f, &mut self.pos_r, &mut self.vel_f, &mut self.vel_r, &mut self.alt, &mut self.yaw] {
            p.reset();
        }
    }

    /// Horizontal: `err` = (forward, right) position error, `vel` = (forward,
    /// right) velocity; returns (roll, pitch). Pitch − accelerates forward,
    /// roll + to the right (FRD).
    pub fn attitude(&mut self, err: [f64; 2], vel: [f64; 2], dt: f64) -> (f64, f64) {
        let vf = self.pos_f.update(err[0], dt);
        let vr = self.pos_r.update(err[1], dt);
        self.attitude_for_velocity([vf, vr], vel, dt)
    }

    /// Velocity set-point (forward, right) → (roll, pitch).
    pub fn attitude_for_velocity(&mut self, v_set: [f64; 2], vel: [f64; 2], dt: f64) -> (f64, f64) {
        let af = self.vel_f.update(v_set[0] - vel[0], dt);
        let ar = self.vel_r.update(v_set[1] - vel[1], dt);
        let t = self.cfg.max_tilt;
        let pitch = (-(af / G).atan()).clamp(-t, t);
        let roll = (ar / G).atan().clamp(-t, t);
        (roll, pitch)
    }

    pub fn climb_rate(&mut self, altitude_err: f64, dt: f64) -> f64 {
        self.alt.update(altitude_err, dt)
    }

    pub fn yaw_rate(&mut self, yaw_err: f64, dt: f64) -> f64 {
        self.yaw.update(yaw_err, dt)
    }

    pub fn config(&self) -> &CascadeConfig {
        &self.cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pid_follows_eq_5_12_and_clamps() {
        let mut p = Pid::new(PidGains { kp: 2.0, ki: 0.5, kd: 0.1, limit: 10.0, i_limit: 100.0 });
        // First step: 2·1 + 0.5·(1·0.1) + 0 (no derivative on the first sample).
        assert!((p.update(1.0, 0.1) - 2.05).abs() < 1e-12);
        // Second: err 0.5: 1.0 + 0.5·(0.1 + 0.05) + 0.1·(0.5 - 1)/0.1 = 1.0 + 0.075 - 0.5.
        assert!((p.update(0.5, 0.1) - 0.575).abs() < 1e-12);
        let mut c = Pid::new(PidGains { kp: 100.0, ki: 0.0, kd: 0.0, limit: 1.5, i_limit: 0.0 });
        assert_eq!(c.update(3.0, 0.02), 1.5);
        assert_eq!(c.update(-3.0, 0.02), -1.5);
        assert_eq!(c.update(f64::NAN, 0.02), 0.0);
    }

    #[test]
    fn cascade_signs() {
        let mut c = CascadedPid::new(CascadeConfig::default());
        let (roll, pitch) = c.attitude([2.0, -1.0], [0.0, 0.0], 0.02);
        assert!(pitch < 0.0 && roll < 0.0, "ahead → pitch forward, left → roll left");
        assert!(pitch >= -0.30 && roll >= -0.30);
    }
}
