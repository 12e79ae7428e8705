//! Angle arithmetic.

use std::f64::consts::{PI, TAU};

/// `a` wrapped to (−π, π]. An angle already in that interval comes back bit for bit
/// (`a % τ` is exact for |a| < τ), so wrapping a wrapped angle changes nothing.
pub fn wrap_pi(a: f64) -> f64 {
    let mut x = a % TAU;
    if x > PI {
        x -= TAU;
    } else if x <= -PI {
        x += TAU;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_the_half_open_interval() {
        assert_eq!(wrap_pi(0.0), 0.0);
        assert!((wrap_pi(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_pi(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert!((wrap_pi(PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(7.0 * TAU + 0.25) - 0.25).abs() < 1e-9);
        for a in [-3.0, -1e-300, -0.1, 0.7, 3.1] {
            assert_eq!(wrap_pi(a).to_bits(), a.to_bits());
        }
        for i in -100..100 {
            let w = wrap_pi(i as f64 * 0.37);
            assert!(w > -PI && w <= PI, "{w}");
        }
    }
}
