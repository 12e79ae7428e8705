//! Yaw *angle* set-point from the controller's yaw *rate* (the bus's
//! `Nav.yaw` is an angle, MAVLink SET_ATTITUDE_TARGET takes a quaternion).
//!
//! ψ_sp ← ψ_sp + ψ̇·dt, kept on a leash of `max_lead_rad` around the
//! measured heading so an autopilot that turns slower than asked never
//! leaves the set-point running away; ψ̇ = 0 holds ψ_sp (the heading is held
//! exactly, Algorithm 5's "ψ ← 0" meaning "stop turning"). With no measured
//! heading yet the set-point is `None`: the caller must send "hold the
//! current heading" (hover), never an invented angle.

use vnav_common::angle::wrap_pi;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawIntegrator {
    pub max_lead_rad: f64,
    setpoint: Option<f64>,
}

impl YawIntegrator {
    pub fn new(max_lead_rad: f64) -> Self {
        Self { max_lead_rad, setpoint: None }
    }

    /// Forget the set-point (next step starts from the measured heading).
    pub fn reset(&mut self) {
        self.setpoint = None;
    }

    pub fn setpoint(&self) -> Option<f64> {
        self.setpoint
    }

    /// One step: `measured` heading (rad), commanded `rate` (rad/s), `dt` (s).
    pub fn step(&mut self, measured: f64, rate: f64, dt: f64) -> f64 {
        let base = self.setpoint.unwrap_or(measured);
        let rate = if rate.is_finite() { rate } else { 0.0 };
        let want = base + rate * dt.max(0.0);
        let lead = wrap_pi(want - measured).clamp(-self.max_lead_rad, self.max_lead_rad);
        let sp = wrap_pi(measured + lead);
        self.setpoint = Some(sp);
        sp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrates_holds_and_leashes() {
        let mut y = YawIntegrator::new(0.5);
        // First step starts at the measured heading: no jump.
        assert!((y.step(1.0, 0.0, 0.02) - 1.0).abs() < 1e-12);
        // 0.5 rad/s for 0.4 s with the vehicle following: +0.2 rad.
        let mut sp = 0.0;
        for _ in 0..20 {
            sp = y.step(1.0, 0.5, 0.02);
        }
        assert!((sp - 1.2).abs() < 1e-9, "{sp}");
        // Rate 0 holds the set-point.
        assert!((y.step(1.1, 0.0, 0.02) - 1.2).abs() < 1e-9);
        // A vehicle that does not turn: the lead stops at 0.5 rad.
        for _ in 0..200 {
            sp = y.step(1.0, 1.0, 0.02);
        }
        assert!((sp - 1.5).abs() < 1e-9, "{sp}");
        // Wraps through ±π.
        let mut y = YawIntegrator::new(0.5);
        y.step(3.1, 0.0, 0.02);
        let sp = y.step(3.1, 1.0, 0.1);
        assert!((sp - wrap_pi(3.2)).abs() < 1e-9 && sp < 0.0);
    }
}
