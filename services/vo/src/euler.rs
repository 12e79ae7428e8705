//! Euler angles of Eq. 3.25-3.33 (roll φ about x, pitch θ about y, yaw ψ about
//! z), with the seed's gimbal-lock handling.
//!
//! `R_xyz = R_x(φ) R_y(θ) R_z(ψ)` (Eq. 3.26) with the frame-rotation
//! matrices of Eq. 3.25; it is the direction-cosine matrix that takes NED
//! world vectors into the FRD body frame (MAVLink's convention).

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Seed's empirical threshold ε on `c_θ` (Sec. 3.4) below which roll and
/// yaw are indistinguishable (gimbal lock).
pub const GIMBAL_LOCK_EPS: f64 = 1.9073e-6;

/// Roll φ, pitch θ, yaw ψ in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Euler {
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

impl Euler {
    pub fn new(roll: f64, pitch: f64, yaw: f64) -> Self {
        Self { roll, pitch, yaw }
    }
}

/// Eq. 3.25 `R_x(φ)`.
pub fn rot_x(phi: f64) -> Matrix3<f64> {
    let (s, c) = phi.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, s, 0.0, -s, c)
}
/// Eq. 3.25 `R_y(θ)`.
pub fn rot_y(theta: f64) -> Matrix3<f64> {
    let (s, c) = theta.sin_cos();
    Matrix3::new(c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c)
}
/// Eq. 3.25 `R_z(ψ)`.
pub fn rot_z(psi: f64) -> Matrix3<f64> {
    let (s, c) = psi.sin_cos();
    Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Eq. 3.26: `R_xyz = R_x(φ) R_y(θ) R_z(ψ)` (world NED → body FRD).
pub fn rotation_from_euler(e: &Euler) -> Matrix3<f64> {
    rot_x(e.roll) * rot_y(e.pitch) * rot_z(e.yaw)
}

/// Euler angles from a rotation matrix (Eq. 3.27-3.33).
///
/// Normal case (`c_θ ≥ ε`): φ and θ from Eq. 3.27, then ψ from the residual
/// rotation `(R_x R_y)ᵀ R = R_z(ψ)` (Eq. 3.31-3.33), which keeps ψ consistent
/// with the φ, θ actually extracted instead of reading it off `r₁₂, r₁₁`
/// independently. Gimbal lock (`c_θ < ε`, Eq. 3.28-3.30): ψ is set to 0 and
/// the combined roll/yaw rotation is carried entirely by φ = atan2(−r₃₂, r₂₂).
pub fn euler_from_rotation(r: &Matrix3<f64>) -> Euler {
    let c_theta = (r[(0, 0)].powi(2) + r[(0, 1)].powi(2)).sqrt();
    let theta = (-r[(0, 2)]).atan2(c_theta);
    if c_theta < GIMBAL_LOCK_EPS {
        // Eq. 3.29-3.30.
        let phi = (-r[(2, 1)]).atan2(r[(1, 1)]);
        return Euler::new(phi, theta, 0.0);
    }
    // Eq. 3.27.
    let phi = r[(1, 2)].atan2(r[(2, 2)]);
    // Eq. 3.33.
    let (s_phi, c_phi) = phi.sin_cos();
    let psi = (s_phi * r[(2, 0)] - c_phi * r[(1, 0)]).atan2(c_phi * r[(1, 1)] - s_phi * r[(2, 1)]);
    Euler::new(phi, theta, psi)
}

/// Angles wrapped to (−π, π] (here for the crates that took it from the VO).
pub use vnav_common::angle::wrap_pi;

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn eq_3_26_entries_by_hand() {
        let e = Euler::new(0.3, -0.2, 1.1);
        let r = rotation_from_euler(&e);
        let (sf, cf) = e.roll.sin_cos();
        let (st, ct) = e.pitch.sin_cos();
        let (sp, cp) = e.yaw.sin_cos();
        let hand = Matrix3::new(
            ct * cp, ct * sp, -st,
            sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct,
            cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct,
        );
        assert!((r - hand).abs().max() < 1e-15);
    }

    #[test]
    fn round_trip_away_from_lock() {
        for &(a, b, c) in &[(0.1, 0.2, 0.3), (-2.5, 1.2, -3.0), (3.0, -1.4, 2.0), (0.0, 0.0, -1.7)] {
            let e = Euler::new(a, b, c);
            let x = euler_from_rotation(&rotation_from_euler(&e));
            assert!((x.roll - a).abs() < 1e-12 && (x.pitch - b).abs() < 1e-12 && (x.yaw - c).abs() < 1e-12, "{x:?}");
        }
    }

    #[test]
    fn gimbal_lock_pitch_up_and_down() {
        // θ = ±90°: only φ∓ψ (θ=+90°: φ−ψ; θ=−90°: φ+ψ) is observable; the
        // extraction sets ψ = 0 and must rebuild the same matrix.
        for &(theta, phi, psi, combined) in &[(FRAC_PI_2, 0.7, 0.2, 0.5), (-FRAC_PI_2, 0.7, 0.2, 0.9)] {
            let r = rotation_from_euler(&Euler::new(phi, theta, psi));
            let x = euler_from_rotation(&r);
            assert_eq!(x.yaw, 0.0);
            assert!((x.pitch - theta).abs() < 1e-6);
            assert!((x.roll - combined).abs() < 1e-9, "{x:?}");
            assert!((rotation_from_euler(&x) - r).abs().max() < 1e-9);
        }
    }

    #[test]
    fn just_outside_lock_threshold_stays_consistent() {
        // c_θ slightly above ε: the Eq. 3.33 path must still rebuild R.
        let theta = FRAC_PI_2 - 1e-5;
        let r = rotation_from_euler(&Euler::new(0.4, theta, -0.3));
        let x = euler_from_rotation(&r);
        assert!((rotation_from_euler(&x) - r).abs().max() < 1e-9);
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
    }
}
