//! Vehicle presets: the physical parameters of Appendix A (mass, arm length d, inertia J^b of
//! Eq. A.2, lumped rotor coefficients c_T / c_Q of Eq. A.4-A.5, rotor inertia J_m of Eq. A.13,
//! the first-order motor of Sec. A.1.2 with the throttle regression of Eq. A.6) plus a linear
//! frame drag the seed neglects (end of Sec. A.1.5) but a real airframe has.
//!
//! Presets are serde structs, loadable from TOML (`presets/ardrone2.toml`, `presets/f450.toml`
//! hold exactly the values of [`Vehicle::ar_drone`] and [`Vehicle::f450`]).
//!
//! Units: SI throughout, rotor speeds in rad/s (the seed's RPM only appears in Eq. A.6 and the
//! π/30 factor of Eq. A.13-A.14, which we therefore drop).

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Standard gravity (m/s²), the |g^i| of Eq. A.29.
pub const GRAVITY: f64 = 9.80665;

/// Quadcopter configuration (Fig. A.2 and A.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrameKind {
    /// Plus (+): body x along the arm of motor 1 (Fig. A.2).
    Plus,
    /// Cross (×): body axes rotated 45° in yaw, x between motors 1 and 2 (Fig. A.3).
    Cross,
}

/// Lumped rotor aerodynamics (Eq. A.4, A.5) and rotating inertia (Eq. A.13).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotorParams {
    /// c_T: thrust T = c_T ω² (N per (rad/s)²), Eq. A.4.
    pub c_t: f64,
    /// c_Q: reaction torque Q = c_Q ω² (N·m per (rad/s)²), Eq. A.5.
    pub c_q: f64,
    /// J_m: inertia of one motor's rotating parts (rotor bell + propeller), kg·m².
    pub j_m: f64,
    /// Propeller diameter in metres (documentation; also used for the A.1.1 estimate).
    pub prop_diameter: f64,
}

/// First-order motor (Sec. A.1.2) and the throttle → speed regression of Eq. A.6.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Time constant τ_m of ω̇ = (ω_ss − ω)/τ_m, seconds.
    pub time_constant: f64,
    /// Speed an armed, idling motor spins at (rad/s).
    pub omega_idle: f64,
    /// Highest reachable steady-state speed (rad/s).
    pub omega_max: f64,
    /// c_R of Eq. A.6: rad/s per throttle percent.
    pub c_r: f64,
    /// b of Eq. A.6: intercept (rad/s).
    pub b: f64,
}

/// Linear aerodynamic drag of the frame, F = −D v_air in body axes (N per m/s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DragParams {
    /// D_x, D_y, D_z (body FRD axes).
    pub linear: [f64; 3],
}

/// One airframe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    pub name: String,
    pub frame: FrameKind,
    /// Total mass m (kg), Eq. A.28.
    pub mass: f64,
    /// d_+: hub centre to motor axis (m). For a cross frame d_× = d_+ sin 45° (Eq. A.12).
    pub arm_length: f64,
    /// Diagonal of J^b (Eq. A.2): J_xx, J_yy, J_zz in kg·m².
    pub inertia: [f64; 3],
    pub rotor: RotorParams,
    pub motor: MotorParams,
    pub drag: DragParams,
}

#[derive(Debug, Error, PartialEq)]
pub enum VehicleError {
    #[error("vehicle TOML does not parse: {0}")]
    Toml(String),
    #[error("vehicle parameter `{name}` = {value} is invalid: {why}")]
    Invalid {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
}

fn positive(name: &'static str, value: f64) -> Result<(), VehicleError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(VehicleError::Invalid {
            name,
            value,
            why: "must be finite and > 0",
        })
    }
}

fn non_negative(name: &'static str, value: f64) -> Result<(), VehicleError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(VehicleError::Invalid {
            name,
            value,
            why: "must be finite and >= 0",
        })
    }
}

impl Vehicle {
    /// A Parrot AR.Drone 2.0-like indoor quad (cross frame, indoor hull).
    ///
    /// Mass 0.42 kg with indoor hull; motor axes 0.18 m from the centre; inertia from published
    /// AR.Drone identification (J ≈ diag(2.24, 2.99, 4.80)·10⁻³ kg·m²); c_T chosen so it hovers
    /// at ≈ 358 rad/s (≈ 3400 rpm at the rotor) and reaches a thrust/weight of ≈ 2.1 at
    /// 520 rad/s, as the geared AR.Drone motors do; c_Q/c_T = 0.02 m (8" class props).
    pub fn ar_drone() -> Self {
        Vehicle {
            name: "ardrone2".into(),
            frame: FrameKind::Cross,
            mass: 0.42,
            arm_length: 0.18,
            inertia: [2.24e-3, 2.99e-3, 4.80e-3],
            rotor: RotorParams {
                c_t: 8.05e-6,
                c_q: 1.61e-7,
                j_m: 1.0e-5,
                prop_diameter: 0.2,
            },
            motor: MotorParams {
                time_constant: 0.06,
                omega_idle: 100.0,
                omega_max: 520.0,
                c_r: 4.5,
                b: 70.0,
            },
            drag: DragParams {
                linear: [0.18, 0.18, 0.25],
            },
        }
    }

    /// A DJI F450-like outdoor quad: 1.5 kg, 0.225 m arms, 10" (1045) props on 920 kV motors, 3S.
    ///
    /// Inertia from the A.1.1 component method (4 × 80 g motor+ESC+prop at the arm tips, 4 × 40 g
    /// arms, 0.9 kg hub + battery box): J ≈ diag(0.012, 0.012, 0.0225) kg·m². c_T = 1.07·10⁻⁵
    /// gives ≈ 8.5 N per motor at 890 rad/s (8500 rpm) and hover at ≈ 586 rad/s.
    pub fn f450() -> Self {
        Vehicle {
            name: "f450".into(),
            frame: FrameKind::Cross,
            mass: 1.5,
            arm_length: 0.225,
            inertia: [0.012, 0.012, 0.0225],
            rotor: RotorParams {
                c_t: 1.07e-5,
                c_q: 1.7e-7,
                j_m: 8.0e-5,
                prop_diameter: 0.254,
            },
            motor: MotorParams {
                time_constant: 0.05,
                omega_idle: 150.0,
                omega_max: 890.0,
                c_r: 8.0,
                b: 90.0,
            },
            drag: DragParams {
                linear: [0.25, 0.25, 0.3],
            },
        }
    }

    /// Parse and validate a vehicle from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, VehicleError> {
        let v: Vehicle = toml::from_str(text).map_err(|e| VehicleError::Toml(e.to_string()))?;
        v.validate()?;
        Ok(v)
    }

    /// Serialise to TOML (the preset files' layout).
    pub fn to_toml_string(&self) -> String {
        // Serialising a plain struct of numbers/strings cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Check every parameter is physically meaningful.
    pub fn validate(&self) -> Result<(), VehicleError> {
        positive("mass", self.mass)?;
        positive("arm_length", self.arm_length)?;
        positive("inertia.xx", self.inertia[0])?;
        positive("inertia.yy", self.inertia[1])?;
        positive("inertia.zz", self.inertia[2])?;
        positive("rotor.c_t", self.rotor.c_t)?;
        positive("rotor.c_q", self.rotor.c_q)?;
        non_negative("rotor.j_m", self.rotor.j_m)?;
        non_negative("rotor.prop_diameter", self.rotor.prop_diameter)?;
        positive("motor.time_constant", self.motor.time_constant)?;
        non_negative("motor.omega_idle", self.motor.omega_idle)?;
        positive("motor.omega_max", self.motor.omega_max)?;
        if self.motor.omega_idle >= self.motor.omega_max {
            return Err(VehicleError::Invalid {
                name: "motor.omega_idle",
                value: self.motor.omega_idle,
                why: "must be below motor.omega_max",
            });
        }
        if !self.motor.c_r.is_finite() || !self.motor.b.is_finite() {
            return Err(VehicleError::Invalid {
                name: "motor.c_r/b",
                value: self.motor.c_r,
                why: "must be finite",
            });
        }
        for (i, d) in self.drag.linear.iter().enumerate() {
            non_negative(["drag.x", "drag.y", "drag.z"][i], *d)?;
        }
        if self.max_thrust() <= self.weight() {
            return Err(VehicleError::Invalid {
                name: "motor.omega_max",
                value: self.motor.omega_max,
                why: "4 c_T ω_max² must exceed the weight m g, or the vehicle cannot fly",
            });
        }
        Ok(())
    }

    /// Weight m g (N).
    pub fn weight(&self) -> f64 {
        self.mass * GRAVITY
    }

    /// Collective thrust at full speed, 4 c_T ω_max² (Eq. A.7).
    pub fn max_thrust(&self) -> f64 {
        4.0 * self.rotor.c_t * self.motor.omega_max * self.motor.omega_max
    }

    /// The rotor speed that hovers: Σ T = 4 c_T ω² = m g ⇒ ω = √(m g / (4 c_T)).
    pub fn hover_omega(&self) -> f64 {
        (self.weight() / (4.0 * self.rotor.c_t)).sqrt()
    }

    /// The arm lever of the mixer: d_+ for plus, d_× = d_+ sin 45° for cross (Eq. A.11/A.12).
    pub fn lever_arm(&self) -> f64 {
        match self.frame {
            FrameKind::Plus => self.arm_length,
            FrameKind::Cross => self.arm_length * std::f64::consts::FRAC_1_SQRT_2,
        }
    }

    /// Eq. A.6: steady-state speed for a throttle percentage (0-100). Zero throttle is a
    /// stopped motor (the regression only holds once the ESC spins the motor), and the result
    /// is clamped to [0, ω_max].
    pub fn throttle_to_omega(&self, throttle_pct: f64) -> f64 {
        if !throttle_pct.is_finite() || throttle_pct <= 0.0 {
            return 0.0;
        }
        (throttle_pct * self.motor.c_r + self.motor.b).clamp(0.0, self.motor.omega_max)
    }

    /// Inverse of Eq. A.6: throttle percentage (0-100) for a steady-state speed.
    pub fn omega_to_throttle(&self, omega: f64) -> f64 {
        if omega <= 0.0 || self.motor.c_r == 0.0 {
            return 0.0;
        }
        ((omega - self.motor.b) / self.motor.c_r).clamp(0.0, 100.0)
    }
}

/// One component of the A.1.1 inertia estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InertiaComponent {
    /// A point mass (motor, ESC) at a body position (m).
    Point { mass: f64, position: [f64; 3] },
    /// A solid box (hub, battery) centred at `position` with edge lengths `size` (x, y, z).
    Box {
        mass: f64,
        position: [f64; 3],
        size: [f64; 3],
    },
    /// A thin rod (arm) from `from` to `to`.
    Rod {
        mass: f64,
        from: [f64; 3],
        to: [f64; 3],
    },
}

/// Sec. A.1.1: the inertia matrix from simplified constant-density components, each moved to
/// the centre of mass with the parallel axis theorem, summed. Returns the full 3×3 J^b
/// (diagonal for a symmetric quad, Eq. A.2).
pub fn inertia_from_components(parts: &[InertiaComponent]) -> nalgebra::Matrix3<f64> {
    use nalgebra::{Matrix3, Vector3};
    // Parallel axis: J_o = J_c + m (|r|² I − r rᵀ).
    let shift = |m: f64, r: Vector3<f64>| m * (Matrix3::identity() * r.dot(&r) - r * r.transpose());
    let mut j = Matrix3::zeros();
    for p in parts {
        match *p {
            InertiaComponent::Point { mass, position } => j += shift(mass, Vector3::from(position)),
            InertiaComponent::Box {
                mass,
                position,
                size,
            } => {
                let [a, b, c] = size;
                let jc = Matrix3::from_diagonal(&Vector3::new(
                    mass * (b * b + c * c) / 12.0,
                    mass * (a * a + c * c) / 12.0,
                    mass * (a * a + b * b) / 12.0,
                ));
                j += jc + shift(mass, Vector3::from(position));
            }
            InertiaComponent::Rod { mass, from, to } => {
                let (a, b) = (Vector3::from(from), Vector3::from(to));
                let axis = b - a;
                let len2 = axis.dot(&axis);
                // Thin rod about its centre: m L²/12 (I − û ûᵀ).
                let jc = if len2 > 0.0 {
                    let u = axis / len2.sqrt();
                    mass * len2 / 12.0 * (Matrix3::identity() - u * u.transpose())
                } else {
                    Matrix3::zeros()
                };
                j += jc + shift(mass, (a + b) * 0.5);
            }
        }
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;

    fn preset(path: &str) -> String {
        std::fs::read_to_string(format!("{}/presets/{path}", env!("CARGO_MANIFEST_DIR"))).unwrap()
    }

    #[test]
    fn preset_files_parse_to_the_constructors() {
        assert_eq!(
            Vehicle::from_toml_str(&preset("ardrone2.toml")).unwrap(),
            Vehicle::ar_drone()
        );
        assert_eq!(
            Vehicle::from_toml_str(&preset("f450.toml")).unwrap(),
            Vehicle::f450()
        );
    }

    #[test]
    fn toml_round_trip_and_bad_input() {
        let v = Vehicle::f450();
        assert_eq!(Vehicle::from_toml_str(&v.to_toml_string()).unwrap(), v);
        assert!(matches!(
            Vehicle::from_toml_str("mass = "),
            Err(VehicleError::Toml(_))
        ));
        let mut bad = Vehicle::ar_drone();
        bad.mass = -1.0;
        assert!(matches!(
            Vehicle::from_toml_str(&bad.to_toml_string()),
            Err(VehicleError::Invalid { name: "mass", .. })
        ));
        let mut weak = Vehicle::ar_drone();
        weak.motor.omega_max = 300.0; // 4·8.05e-6·300² = 2.9 N < 4.12 N
        assert!(weak.validate().is_err());
    }

    #[test]
    fn presets_are_flyable_with_realistic_margins() {
        for v in [Vehicle::ar_drone(), Vehicle::f450()] {
            v.validate().unwrap();
            let tw = v.max_thrust() / v.weight();
            assert!((1.8..3.0).contains(&tw), "{}: thrust/weight {tw}", v.name);
        }
    }

    #[test]
    fn throttle_regression_a6() {
        let v = Vehicle::f450();
        // ω_ss = 50 % · 8 + 90 = 490 rad/s.
        assert!((v.throttle_to_omega(50.0) - 490.0).abs() < 1e-12);
        assert!((v.omega_to_throttle(490.0) - 50.0).abs() < 1e-12);
        assert_eq!(v.throttle_to_omega(0.0), 0.0);
        assert_eq!(v.throttle_to_omega(200.0), v.motor.omega_max);
    }

    #[test]
    fn inertia_components_parallel_axis() {
        // Four 0.1 kg point motors at d = 0.2 on a plus frame: J_xx = J_yy = 2 m d², J_zz = 4 m d².
        let (m, d) = (0.1, 0.2);
        let parts = [
            InertiaComponent::Point {
                mass: m,
                position: [d, 0.0, 0.0],
            },
            InertiaComponent::Point {
                mass: m,
                position: [0.0, -d, 0.0],
            },
            InertiaComponent::Point {
                mass: m,
                position: [-d, 0.0, 0.0],
            },
            InertiaComponent::Point {
                mass: m,
                position: [0.0, d, 0.0],
            },
        ];
        let j = inertia_from_components(&parts);
        assert!((j[(0, 0)] - 2.0 * m * d * d).abs() < 1e-15);
        assert!((j[(1, 1)] - 2.0 * m * d * d).abs() < 1e-15);
        assert!((j[(2, 2)] - 4.0 * m * d * d).abs() < 1e-15);
        assert!(j[(0, 1)].abs() < 1e-15);
        // A rod of length L about its end on the perpendicular axis: m L² / 3.
        let rod = inertia_from_components(&[InertiaComponent::Rod {
            mass: 0.3,
            from: [0.0; 3],
            to: [0.5, 0.0, 0.0],
        }]);
        assert!((rod[(2, 2)] - 0.3 * 0.25 / 3.0).abs() < 1e-15);
        assert!(rod[(0, 0)].abs() < 1e-15);
        // The F450 preset is what the component method gives for its parts (within 10 %).
        let tip = 0.225 * std::f64::consts::FRAC_1_SQRT_2;
        let mut parts = vec![InertiaComponent::Box {
            mass: 0.9,
            position: [0.0; 3],
            size: [0.15, 0.15, 0.06],
        }];
        for (sx, sy) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
            parts.push(InertiaComponent::Point {
                mass: 0.08,
                position: [sx * tip, sy * tip, 0.0],
            });
            parts.push(InertiaComponent::Rod {
                mass: 0.04,
                from: [0.0; 3],
                to: [sx * tip, sy * tip, 0.0],
            });
        }
        let j = inertia_from_components(&parts);
        let f = Vehicle::f450();
        for i in 0..3 {
            assert!(
                (j[(i, i)] / f.inertia[i] - 1.0).abs() < 0.1,
                "axis {i}: {} vs {}",
                j[(i, i)],
                f.inertia[i]
            );
        }
    }
}
