//! The quadcopter model of Appendix A, integrated with fixed-step RK4.
//!
//! # Frames and the sign changes from the seed
//! The seed draws its body frame with z up (Fig. A.2, A.15: thrust along +z). vnav uses body FRD
//! (x forward, y right, z down) and world NED (the project's conventions), which is the seed frame turned
//! 180° about x. The physical vehicle and its motor numbering are kept, so in FRD:
//!
//! * plus (Fig. A.2): motor 1 front, 2 left, 3 back, 4 right (motors numbered counter-clockwise
//!   seen from above, as the seed's y-axis along motor 2 implies);
//! * cross (Fig. A.3): motor 1 front-right, 2 front-left, 3 back-left, 4 back-right;
//! * motors 1 and 3 turn counter-clockwise seen from above, 2 and 4 clockwise.
//!
//! A rotation by 180° about x keeps ΣT and τ_φ and negates τ_θ and τ_ψ, so the FRD mixers are
//! `diag(1, 1, −1, −1)` times the seed's A.11 / A.12 (tested). Thrust acts along −z_b (A.15 with the
//! sign flipped); g^i = (0, 0, +g) in NED (A.29). The gyroscopic torques, derived from
//! −ω × h_rotors, come out exactly as A.13 / A.14 in FRD (tested), without the π/30 factor since
//! rotor speeds are in rad/s here. The DCM A.24 is the aerospace Z-Y-X sequence and holds in NED
//! unchanged.
//!
//! # States
//! Position in NED (A.30), velocity in body axes (U, V, W of A.28), body rates P, Q, R (A.18),
//! the four rotor speeds (first-order motors of A.1.2), and the attitude as a unit quaternion
//! (body → NED). The seed's Euler kinematics A.22/A.26 are singular at θ = ±90° (the seed says so
//! under A.27); the quaternion kinematics q̇ = ½ q ⊗ (0, ω) are equivalent elsewhere (tested
//! against H(ε) of A.26) and never singular, so a flip or a crash does not break the simulator.
//!
//! # What the seed neglects and we add
//! A linear frame drag −D (v_b − v_wind,b) (end of A.1.5 names it as neglected), and ground
//! contact: the ground is the plane z = `ground_z`; the vehicle cannot pass it, and while the net
//! force pushes it into the ground it rests there level (landing gear), with no sliding and no
//! rotation (static friction). It lifts off as soon as the thrust exceeds the weight.

use crate::vehicle::{FrameKind, GRAVITY, Vehicle, VehicleError};
use nalgebra::{Matrix3, Matrix4, Quaternion, SVector, UnitQuaternion, Vector3, Vector4};
use std::f64::consts::FRAC_1_SQRT_2;

/// σ_i of Eq. A.10 in FRD: sign of each rotor's reaction torque about body z (down).
/// Motors 1 and 3 spin counter-clockwise seen from above, so their reaction yaws the body
/// clockwise seen from above, i.e. positive ψ in FRD.
pub const REACTION_SIGN: [f64; 4] = [1.0, -1.0, 1.0, -1.0];

/// Motor positions in body FRD (m), see the module docs for the numbering.
pub fn motor_positions(frame: FrameKind, arm_length: f64) -> [Vector3<f64>; 4] {
    match frame {
        FrameKind::Plus => {
            let d = arm_length;
            [
                Vector3::new(d, 0.0, 0.0),
                Vector3::new(0.0, -d, 0.0),
                Vector3::new(-d, 0.0, 0.0),
                Vector3::new(0.0, d, 0.0),
            ]
        }
        FrameKind::Cross => {
            // d_× = d_+ sin 45° (Eq. A.12): the lever of each motor about the body x and y axes.
            let d = arm_length * FRAC_1_SQRT_2;
            [
                Vector3::new(d, d, 0.0),
                Vector3::new(d, -d, 0.0),
                Vector3::new(-d, -d, 0.0),
                Vector3::new(-d, d, 0.0),
            ]
        }
    }
}

/// The "initial matrix" of Eq. A.11 (plus) / A.12 (cross) in FRD, and its inverse used by the
/// autopilot for control allocation.
#[derive(Debug, Clone, PartialEq)]
pub struct Mixer {
    pub frame: FrameKind,
    matrix: Matrix4<f64>,
    inverse: Matrix4<f64>,
}

impl Mixer {
    /// Build the mixer from the geometry: each rotor's thrust −c_T ω² e_z at r_i gives
    /// r_i × F = c_T ω² (−y_i, x_i, 0) (Eq. A.8, A.9), and its reaction torque σ_i c_Q ω² about z
    /// (Eq. A.10).
    pub fn new(
        frame: FrameKind,
        arm_length: f64,
        c_t: f64,
        c_q: f64,
    ) -> Result<Self, VehicleError> {
        for (name, value) in [
            ("arm_length", arm_length),
            ("rotor.c_t", c_t),
            ("rotor.c_q", c_q),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(VehicleError::Invalid {
                    name,
                    value,
                    why: "must be finite and > 0",
                });
            }
        }
        let r = motor_positions(frame, arm_length);
        let mut m = Matrix4::zeros();
        for i in 0..4 {
            m[(0, i)] = c_t;
            m[(1, i)] = -r[i].y * c_t;
            m[(2, i)] = r[i].x * c_t;
            m[(3, i)] = REACTION_SIGN[i] * c_q;
        }
        // Invertible for any positive d, c_T, c_Q (the rows are orthogonal).
        let inverse = m.try_inverse().ok_or(VehicleError::Invalid {
            name: "mixer",
            value: arm_length,
            why: "singular mixer",
        })?;
        Ok(Mixer {
            frame,
            matrix: m,
            inverse,
        })
    }

    pub fn for_vehicle(v: &Vehicle) -> Result<Self, VehicleError> {
        Self::new(v.frame, v.arm_length, v.rotor.c_t, v.rotor.c_q)
    }

    /// The 4×4 matrix mapping (ω₁², …, ω₄²) to (ΣT, τ_φ, τ_θ, τ_ψ).
    pub fn matrix(&self) -> &Matrix4<f64> {
        &self.matrix
    }

    /// Its inverse: (ΣT, τ_φ, τ_θ, τ_ψ) to (ω₁², …, ω₄²).
    pub fn inverse_matrix(&self) -> &Matrix4<f64> {
        &self.inverse
    }

    /// Eq. A.11/A.12: wrench (ΣT, τ_φ, τ_θ, τ_ψ) from squared rotor speeds.
    pub fn wrench(&self, omega_sq: &Vector4<f64>) -> Vector4<f64> {
        self.matrix * omega_sq
    }

    /// Inverse mixer (allocation): squared rotor speeds for a wanted wrench (may be negative or
    /// above the motors' range: saturation is the caller's job).
    pub fn allocate(&self, wrench: &Vector4<f64>) -> Vector4<f64> {
        self.inverse * wrench
    }
}

/// Eq. A.13 / A.14 (FRD, rad/s): gyroscopic torques on roll and pitch from the rotors' angular
/// momentum h = J_m Σ(−σ_i ω_i) e_z, i.e. −ω × h. Yaw gets none.
pub fn gyroscopic_torque(j_m: f64, rates: &Vector3<f64>, motor_speed: &[f64; 4]) -> Vector3<f64> {
    let w = motor_speed;
    let (p, q) = (rates.x, rates.y);
    Vector3::new(
        j_m * q * (w[0] - w[1] + w[2] - w[3]),
        j_m * p * (-w[0] + w[1] - w[2] + w[3]),
        0.0,
    )
}

/// Eq. A.24: the DCM C_{b|i} taking NED vectors into body axes, from (φ, θ, ψ).
pub fn dcm_body_from_inertial(euler: &Vector3<f64>) -> Matrix3<f64> {
    let (sf, cf) = euler.x.sin_cos();
    let (st, ct) = euler.y.sin_cos();
    let (sp, cp) = euler.z.sin_cos();
    Matrix3::new(
        ct * cp,
        ct * sp,
        -st,
        -cf * sp + sf * st * cp,
        cf * cp + sf * st * sp,
        sf * ct,
        sf * sp + cf * st * cp,
        -sf * cp + cf * st * sp,
        cf * ct,
    )
}

/// Eq. A.26: H(ε), with ε̇ = H(ε) ω (Eq. A.27). Singular at θ = ±90°.
pub fn euler_rate_matrix(euler: &Vector3<f64>) -> Matrix3<f64> {
    let (sf, cf) = euler.x.sin_cos();
    let (tt, ct) = (euler.y.tan(), euler.y.cos());
    Matrix3::new(1.0, tt * sf, tt * cf, 0.0, cf, -sf, 0.0, sf / ct, cf / ct)
}

/// Attitude quaternion (body → NED) from roll φ, pitch θ, yaw ψ (Z-Y-X, Eq. 3.25-3.27 / A.23).
pub fn quaternion_from_euler(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

/// (φ, θ, ψ) of an attitude quaternion (body → NED).
pub fn euler_from_quaternion(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (r, p, y) = q.euler_angles();
    Vector3::new(r, p, y)
}

/// Full state of the rigid body and its motors.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadState {
    /// Centre of mass in local NED (m), Eq. A.30.
    pub position: Vector3<f64>,
    /// Velocity in body axes (U, V, W) (m/s), Eq. A.28.
    pub velocity_body: Vector3<f64>,
    /// Attitude, body FRD → NED (C_{i|b}).
    pub attitude: UnitQuaternion<f64>,
    /// Body rates (P, Q, R) (rad/s), Eq. A.18.
    pub rates: Vector3<f64>,
    /// Rotor speeds ω₁..ω₄ (rad/s).
    pub motor_speed: [f64; 4],
    /// True while resting on the ground (contact force carrying the weight).
    pub on_ground: bool,
}

impl QuadState {
    /// Resting on the ground at `position` (its z is the ground height), level, heading `yaw`,
    /// motors stopped.
    pub fn at_rest(position: Vector3<f64>, yaw: f64) -> Self {
        QuadState {
            position,
            velocity_body: Vector3::zeros(),
            attitude: quaternion_from_euler(0.0, 0.0, yaw),
            rates: Vector3::zeros(),
            motor_speed: [0.0; 4],
            on_ground: true,
        }
    }

    /// Airborne at `position`, level, still, with every rotor at `omega` (rad/s).
    pub fn in_air(position: Vector3<f64>, yaw: f64, omega: f64) -> Self {
        QuadState {
            motor_speed: [omega; 4],
            on_ground: false,
            ..Self::at_rest(position, yaw)
        }
    }

    /// Velocity in NED, C_{i|b} V^b (Eq. A.30).
    pub fn velocity_ned(&self) -> Vector3<f64> {
        self.attitude * self.velocity_body
    }

    /// Euler angles (φ, θ, ψ).
    pub fn euler(&self) -> Vector3<f64> {
        euler_from_quaternion(&self.attitude)
    }

    /// Altitude = −z (NED).
    pub fn altitude(&self) -> f64 {
        -self.position.z
    }
}

/// Time derivative of the state (everything except the contact flag).
#[derive(Debug, Clone, PartialEq)]
pub struct StateDerivative {
    pub position: Vector3<f64>,
    pub velocity_body: Vector3<f64>,
    pub attitude: Quaternion<f64>,
    pub rates: Vector3<f64>,
    pub motor_speed: [f64; 4],
}

/// What a step reports besides the new state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput {
    /// Specific force (what an ideal accelerometer measures) in body FRD, averaged over the step:
    /// C_{b|i} ((v₁ − v₀)/dt − g^i). Includes the ground's contact force.
    pub specific_force_body: Vector3<f64>,
}

type Flat = SVector<f64, 17>;

/// The Appendix A dynamics for one vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadModel {
    pub mass: f64,
    pub inertia: Matrix3<f64>,
    inertia_inv: Matrix3<f64>,
    pub mixer: Mixer,
    pub j_m: f64,
    pub motor_time_constant: f64,
    pub omega_max: f64,
    pub drag: Vector3<f64>,
    /// z (NED, m) of the ground plane.
    pub ground_z: f64,
    pub gravity: f64,
}

impl QuadModel {
    pub fn new(v: &Vehicle) -> Result<Self, VehicleError> {
        v.validate()?;
        let inertia = Matrix3::from_diagonal(&Vector3::from(v.inertia));
        Ok(QuadModel {
            mass: v.mass,
            inertia,
            inertia_inv: Matrix3::from_diagonal(&Vector3::new(
                1.0 / v.inertia[0],
                1.0 / v.inertia[1],
                1.0 / v.inertia[2],
            )),
            mixer: Mixer::for_vehicle(v)?,
            j_m: v.rotor.j_m,
            motor_time_constant: v.motor.time_constant,
            omega_max: v.motor.omega_max,
            drag: Vector3::from(v.drag.linear),
            ground_z: 0.0,
            gravity: GRAVITY,
        })
    }

    /// Body force F^b (thrust A.15 along −z_b, plus frame drag) and moment M^b (A.16/A.17: mixer
    /// torques + gyroscopic A.13/A.14).
    pub fn forces_and_moments(
        &self,
        s: &QuadState,
        wind_ned: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let w = &s.motor_speed;
        let w2 = Vector4::new(w[0] * w[0], w[1] * w[1], w[2] * w[2], w[3] * w[3]);
        let wrench = self.mixer.wrench(&w2);
        let air_b = s.velocity_body - s.attitude.inverse_transform_vector(wind_ned);
        let force = Vector3::new(0.0, 0.0, -wrench[0]) - self.drag.component_mul(&air_b);
        let moment = Vector3::new(wrench[1], wrench[2], wrench[3])
            + gyroscopic_torque(self.j_m, &s.rates, w);
        (force, moment)
    }

    /// The state equations A.18 (rates), A.28 (body velocity), A.30 (position), quaternion
    /// kinematics (in place of A.22), and the first-order motors of A.1.2.
    pub fn derivative(
        &self,
        s: &QuadState,
        omega_cmd: &[f64; 4],
        wind_ned: &Vector3<f64>,
    ) -> StateDerivative {
        let (force, moment) = self.forces_and_moments(s, wind_ned);
        let g_b = s
            .attitude
            .inverse_transform_vector(&Vector3::new(0.0, 0.0, self.gravity)); // A.29
        let v = &s.velocity_body;
        let w = &s.rates;
        let v_dot = force / self.mass + g_b - w.cross(v); // A.28
        let w_dot = self.inertia_inv * (moment - w.cross(&(self.inertia * w))); // A.18
        let p_dot = s.attitude * v; // A.30
        let q_dot = s.attitude.quaternion() * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5;
        let mut m_dot = [0.0; 4];
        for i in 0..4 {
            let target = clamp_omega(omega_cmd[i], self.omega_max);
            m_dot[i] = (target - s.motor_speed[i]) / self.motor_time_constant;
        }
        StateDerivative {
            position: p_dot,
            velocity_body: v_dot,
            attitude: q_dot,
            rates: w_dot,
            motor_speed: m_dot,
        }
    }

    /// Advance `s` by `dt` with classic RK4, wind held constant over the step; then ground contact.
    /// `omega_cmd` are the rotors' commanded steady-state speeds ω_ss (rad/s), clamped to
    /// [0, ω_max]; non-finite commands count as 0 (motor off).
    pub fn step(
        &self,
        s: &mut QuadState,
        omega_cmd: &[f64; 4],
        wind_ned: &Vector3<f64>,
        dt: f64,
    ) -> StepOutput {
        let v0 = s.velocity_ned();
        let on_ground = s.on_ground;
        let x0 = to_flat(s);
        let f = |x: &Flat| -> Flat {
            let st = from_flat(x, on_ground);
            flat_derivative(&self.derivative(&st, omega_cmd, wind_ned))
        };
        let k1 = f(&x0);
        let k2 = f(&(x0 + k1 * (dt / 2.0)));
        let k3 = f(&(x0 + k2 * (dt / 2.0)));
        let k4 = f(&(x0 + k3 * dt));
        let x1 = x0 + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
        *s = from_flat(&x1, on_ground);
        for m in &mut s.motor_speed {
            *m = m.max(0.0);
        }
        self.contact(s);
        let a = (s.velocity_ned() - v0) / dt;
        let f_w = a - Vector3::new(0.0, 0.0, self.gravity);
        StepOutput {
            specific_force_body: s.attitude.inverse_transform_vector(&f_w),
        }
    }

    /// Ground contact (see module docs).
    fn contact(&self, s: &mut QuadState) {
        const EPS: f64 = 1e-9;
        let mut v = s.velocity_ned();
        if s.position.z > self.ground_z {
            s.position.z = self.ground_z;
            if v.z > 0.0 {
                v.z = 0.0;
            }
        }
        let touching = s.position.z >= self.ground_z - EPS;
        let (force_b, _) = self.forces_and_moments(s, &Vector3::zeros());
        let net_down = (s.attitude * force_b).z + self.mass * self.gravity;
        if touching && net_down >= 0.0 && v.z >= -EPS {
            let yaw = s.euler().z;
            s.attitude = quaternion_from_euler(0.0, 0.0, yaw);
            s.velocity_body = Vector3::zeros();
            s.rates = Vector3::zeros();
            s.on_ground = true;
        } else {
            s.velocity_body = s.attitude.inverse_transform_vector(&v);
            s.on_ground = false;
        }
    }

    /// Total mechanical energy: ½ m |v|² + ½ ωᵀ J ω + m g h with h = −z (NED). Rotor kinetic
    /// energy is left out. Used to check the integrator.
    pub fn mechanical_energy(&self, s: &QuadState) -> f64 {
        let v = s.velocity_body;
        0.5 * self.mass * v.dot(&v) + 0.5 * s.rates.dot(&(self.inertia * s.rates))
            - self.mass * self.gravity * s.position.z
    }
}

fn clamp_omega(w: f64, max: f64) -> f64 {
    if w.is_finite() {
        w.clamp(0.0, max)
    } else {
        0.0
    }
}

fn to_flat(s: &QuadState) -> Flat {
    let q = s.attitude.quaternion();
    let m = &s.motor_speed;
    Flat::from_column_slice(&[
        s.position.x,
        s.position.y,
        s.position.z,
        s.velocity_body.x,
        s.velocity_body.y,
        s.velocity_body.z,
        q.w,
        q.i,
        q.j,
        q.k,
        s.rates.x,
        s.rates.y,
        s.rates.z,
        m[0],
        m[1],
        m[2],
        m[3],
    ])
}

fn from_flat(x: &Flat, on_ground: bool) -> QuadState {
    QuadState {
        position: Vector3::new(x[0], x[1], x[2]),
        velocity_body: Vector3::new(x[3], x[4], x[5]),
        attitude: UnitQuaternion::from_quaternion(Quaternion::new(x[6], x[7], x[8], x[9])),
        rates: Vector3::new(x[10], x[11], x[12]),
        motor_speed: [x[13], x[14], x[15], x[16]],
        on_ground,
    }
}

fn flat_derivative(d: &StateDerivative) -> Flat {
    let q = &d.attitude;
    let m = &d.motor_speed;
    Flat::from_column_slice(&[
        d.position.x,
        d.position.y,
        d.position.z,
        d.velocity_body.x,
        d.velocity_body.y,
        d.velocity_body.z,
        q.w,
        q.i,
        q.j,
        q.k,
        d.rates.x,
        d.rates.y,
        d.rates.z,
        m[0],
        m[1],
        m[2],
        m[3],
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_drag(mut v: Vehicle) -> Vehicle {
        v.drag.linear = [0.0; 3];
        v
    }

    const DT: f64 = 0.002;
    const CALM: Vector3<f64> = Vector3::new(0.0, 0.0, 0.0);

    #[test]
    fn mixers_match_seed_a11_a12_and_invert() {
        let (d, ct, cq) = (0.3, 2e-5, 4e-7);
        // Eq. A.11 (plus) and A.12 (cross) exactly as printed in the seed (body z up).
        #[rustfmt::skip]
        let plus_seed = Matrix4::new(
            ct, ct, ct, ct,
            0.0, d * ct, 0.0, -d * ct,
            -d * ct, 0.0, d * ct, 0.0,
            -cq, cq, -cq, cq);
        let dx = d * (45f64).to_radians().sin();
        #[rustfmt::skip]
        let cross_seed = Matrix4::new(
            ct, ct, ct, ct,
            -dx * ct, dx * ct, dx * ct, -dx * ct,
            -dx * ct, -dx * ct, dx * ct, dx * ct,
            -cq, cq, -cq, cq);
        let frd = Matrix4::from_diagonal(&Vector4::new(1.0, 1.0, -1.0, -1.0));
        for (frame, seed) in [(FrameKind::Plus, plus_seed), (FrameKind::Cross, cross_seed)] {
            let m = Mixer::new(frame, d, ct, cq).unwrap();
            assert!((m.matrix() - frd * seed).abs().max() < 1e-18, "{frame:?}");
            assert!(
                (m.matrix() * m.inverse_matrix() - Matrix4::identity())
                    .abs()
                    .max()
                    < 1e-9
            );
            let w = Vector4::new(1.0e5, 2.0e5, 3.0e5, 4.0e5);
            assert!((m.allocate(&m.wrench(&w)) - w).abs().max() < 1e-6);
        }
        assert!(Mixer::new(FrameKind::Plus, 0.0, ct, cq).is_err());
    }

    #[test]
    fn mixer_signs_are_frd() {
        let m = Mixer::new(FrameKind::Cross, 0.2, 1e-5, 2e-7).unwrap();
        // Right-hand motors (1 and 4 on a cross) faster: right side up = roll left = negative φ.
        let w = m.wrench(&Vector4::new(2.0, 1.0, 1.0, 2.0));
        assert!(w[1] < 0.0 && w[2].abs() < 1e-20);
        // Front motors (1, 2) faster: nose up = positive θ.
        assert!(m.wrench(&Vector4::new(2.0, 2.0, 1.0, 1.0))[2] > 0.0);
    }

    #[test]
    fn hover_thrust_equals_weight_and_stays_put() {
        let v = no_drag(Vehicle::f450());
        let model = QuadModel::new(&v).unwrap();
        // Hand value: ω_h = √(m g / (4 c_T)) = √(1.5 · 9.80665 / (4 · 1.07e-5)).
        let wh = (1.5 * 9.80665 / (4.0 * 1.07e-5f64)).sqrt();
        assert!((v.hover_omega() - wh).abs() < 1e-9);
        let mut s = QuadState::in_air(Vector3::new(1.0, 2.0, -5.0), 0.7, wh);
        let (f, m) = model.forces_and_moments(&s, &CALM);
        assert!((f.z + v.mass * GRAVITY).abs() < 1e-9 && m.norm() < 1e-12);
        for _ in 0..2500 {
            model.step(&mut s, &[wh; 4], &CALM, DT);
        }
        assert!(
            (s.position - Vector3::new(1.0, 2.0, -5.0)).norm() < 1e-6,
            "{:?}",
            s.position
        );
        assert!(s.velocity_ned().norm() < 1e-6 && !s.on_ground);
    }

    #[test]
    fn free_fall_at_g_until_ground() {
        let model = QuadModel::new(&no_drag(Vehicle::ar_drone())).unwrap();
        let mut s = QuadState::in_air(Vector3::new(0.0, 0.0, -20.0), 0.0, 0.0);
        let mut t = 0.0;
        for _ in 0..500 {
            let out = model.step(&mut s, &[0.0; 4], &CALM, DT);
            t += DT;
            // An accelerometer in free fall reads zero.
            assert!(out.specific_force_body.norm() < 1e-9);
        }
        // z(t) = z₀ + ½ g t², v = g t.
        assert!((s.position.z - (-20.0 + 0.5 * GRAVITY * t * t)).abs() < 1e-9);
        assert!((s.velocity_ned().z - GRAVITY * t).abs() < 1e-9);
        // Hits the ground after √(2 h / g) and stays there.
        let mut t_hit = None;
        for _ in 0..1500 {
            model.step(&mut s, &[0.0; 4], &CALM, DT);
            t += DT;
            if s.on_ground && t_hit.is_none() {
                t_hit = Some(t);
            }
        }
        let expect = (2.0 * 20.0 / GRAVITY).sqrt();
        assert!(
            (t_hit.unwrap() - expect).abs() <= DT + 1e-9,
            "{t_hit:?} vs {expect}"
        );
        assert_eq!(s.position.z, 0.0);
        assert_eq!(s.velocity_ned(), Vector3::zeros());
    }

    #[test]
    fn resting_on_ground_reads_minus_g_and_does_not_sink() {
        let model = QuadModel::new(&Vehicle::ar_drone()).unwrap();
        let mut s = QuadState::at_rest(Vector3::new(0.0, 0.0, 0.0), 0.3);
        let idle = [100.0; 4];
        let mut out = None;
        for _ in 0..500 {
            out = Some(model.step(&mut s, &idle, &CALM, DT));
        }
        assert!(s.on_ground && s.position.z == 0.0);
        let f = out.unwrap().specific_force_body;
        assert!(
            (f - Vector3::new(0.0, 0.0, -GRAVITY)).norm() < 1e-9,
            "{f:?}"
        );
        // Full throttle lifts it off.
        for _ in 0..250 {
            model.step(&mut s, &[520.0; 4], &CALM, DT);
        }
        assert!(!s.on_ground && s.position.z < -0.1);
    }

    #[test]
    fn pure_yaw_torque_gives_tau_over_jzz() {
        let v = no_drag(Vehicle::ar_drone());
        let model = QuadModel::new(&v).unwrap();
        let wh = v.hover_omega();
        // ω₁ = ω₃ = a, ω₂ = ω₄ = b with a² + b² = 2 ω_h² keeps ΣT = m g and τ_φ = τ_θ = 0;
        // τ_ψ = c_Q (a² − b² + a² − b²) = 2 c_Q (a² − b²) (A.10, FRD sign).
        let (a2, b2) = (wh * wh * 1.2, wh * wh * 0.8);
        let (a, b) = (a2.sqrt(), b2.sqrt());
        let tau = 2.0 * v.rotor.c_q * (a2 - b2);
        let alpha = tau / v.inertia[2];
        let cmd = [a, b, a, b];
        let mut s = QuadState::in_air(Vector3::new(0.0, 0.0, -3.0), 0.0, 0.0);
        s.motor_speed = cmd;
        let n = 100;
        for _ in 0..n {
            model.step(&mut s, &cmd, &CALM, DT);
        }
        let t = n as f64 * DT;
        assert!(
            (s.rates.z - alpha * t).abs() < 1e-9 * alpha.max(1.0),
            "{} vs {}",
            s.rates.z,
            alpha * t
        );
        assert!((s.euler().z - 0.5 * alpha * t * t).abs() < 1e-9);
        assert!(s.rates.xy().norm() < 1e-12 && (s.position.z + 3.0).abs() < 1e-9);
        assert!(
            alpha > 0.0,
            "motors 1 and 3 faster yaw the nose right (positive ψ)"
        );
    }

    #[test]
    fn gyroscopic_torque_is_minus_omega_cross_h() {
        let j_m = 3e-5;
        let rates = Vector3::new(0.4, -0.7, 0.2);
        let w = [300.0, 320.0, 310.0, 290.0];
        // h = J_m Σ(−σ_i ω_i) e_z (motors 1, 3 spin about −z_b).
        let h = Vector3::new(0.0, 0.0, j_m * (-w[0] + w[1] - w[2] + w[3]));
        let expected = -rates.cross(&h);
        assert!((gyroscopic_torque(j_m, &rates, &w) - expected).norm() < 1e-15);
        // Eq. A.13 as printed, π/30 dropped (rad/s): J_m Q (ω₁ − ω₂ + ω₃ − ω₄).
        assert!(
            (gyroscopic_torque(j_m, &rates, &w).x
                - j_m * rates.y * (300.0 - 320.0 + 310.0 - 290.0))
                .abs()
                < 1e-15
        );
    }

    #[test]
    fn dcm_and_euler_kinematics_match_a24_a26() {
        let e = Vector3::new(0.3, -0.2, 1.1);
        let q = quaternion_from_euler(e.x, e.y, e.z);
        let c_bi = dcm_body_from_inertial(&e);
        assert!(
            (q.to_rotation_matrix().matrix().transpose() - c_bi)
                .abs()
                .max()
                < 1e-12
        );
        assert!((euler_from_quaternion(&q) - e).norm() < 1e-12);
        // Quaternion kinematics reproduce ε̇ = H(ε) ω (A.27) by a central difference.
        let w = Vector3::new(0.5, -0.3, 0.8);
        let h = 1e-6;
        let step = |sign: f64| {
            let qd = q.quaternion() * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5;
            euler_from_quaternion(&UnitQuaternion::from_quaternion(
                q.quaternion() + qd * (sign * h),
            ))
        };
        let e_dot = (step(1.0) - step(-1.0)) / (2.0 * h);
        assert!(
            (e_dot - euler_rate_matrix(&e) * w).norm() < 1e-6,
            "{e_dot:?}"
        );
    }

    #[test]
    fn rk4_conserves_energy_and_momentum() {
        // Torque-free asymmetric body tumbling (the intermediate-axis case is the hardest) in free
        // fall: mechanical energy and |J ω| in the world must hold.
        let mut v = no_drag(Vehicle::ar_drone());
        v.rotor.j_m = 0.0;
        let model = QuadModel::new(&v).unwrap();
        let mut s = QuadState::in_air(Vector3::new(0.0, 0.0, -1000.0), 0.0, 0.0);
        s.rates = Vector3::new(0.1, 3.0, 0.2);
        s.velocity_body = Vector3::new(1.0, -2.0, 0.5);
        let rot = |s: &QuadState| 0.5 * s.rates.dot(&(model.inertia * s.rates));
        let (e0, r0) = (model.mechanical_energy(&s), rot(&s));
        let l0 = s.attitude * (model.inertia * s.rates);
        for _ in 0..2500 {
            model.step(&mut s, &[0.0; 4], &CALM, DT);
        }
        let (e1, r1) = (model.mechanical_energy(&s), rot(&s));
        let l1 = s.attitude * (model.inertia * s.rates);
        // It really tumbled (the intermediate axis is unstable) …
        assert!(
            s.rates.x.abs() > 0.5 || s.rates.z.abs() > 0.5,
            "{:?}",
            s.rates
        );
        // … yet rotational energy, total energy and world angular momentum hold.
        assert!(
            ((r1 - r0) / r0).abs() < 1e-7,
            "rotational energy {r0} → {r1}"
        );
        assert!(((e1 - e0) / e0).abs() < 1e-10, "energy {e0} → {e1}");
        assert!(
            (l1 - l0).norm() / l0.norm() < 1e-6,
            "momentum {l0:?} → {l1:?}"
        );
    }

    #[test]
    fn motors_are_first_order() {
        let v = Vehicle::f450();
        let model = QuadModel::new(&v).unwrap();
        let mut s = QuadState::at_rest(Vector3::zeros(), 0.0);
        let n = (v.motor.time_constant / DT).round() as usize;
        for _ in 0..n {
            model.step(&mut s, &[400.0; 4], &CALM, DT);
        }
        // After one time constant: 1 − e⁻¹ of the step.
        let expect = 400.0 * (1.0 - (-1.0f64).exp());
        assert!(
            (s.motor_speed[0] - expect).abs() < 1e-3,
            "{}",
            s.motor_speed[0]
        );
        // Commands beyond the range are clamped; NaN means off.
        model.step(&mut s, &[1e9, -5.0, f64::NAN, 400.0], &CALM, DT);
        let d = model.derivative(&s, &[1e9, -5.0, f64::NAN, 400.0], &CALM);
        assert!(
            (d.motor_speed[0] - (v.motor.omega_max - s.motor_speed[0]) / v.motor.time_constant)
                .abs()
                < 1e-9
        );
        assert!(d.motor_speed[1] < 0.0 && d.motor_speed[2] < 0.0);
    }

    #[test]
    fn drag_gives_terminal_velocity_in_wind() {
        // Hovering in a steady 3 m/s east wind, the craft drifts until it moves with the air.
        let v = Vehicle::ar_drone();
        let model = QuadModel::new(&v).unwrap();
        let wh = v.hover_omega();
        let mut s = QuadState::in_air(Vector3::new(0.0, 0.0, -10.0), 0.0, wh);
        let wind = Vector3::new(0.0, 3.0, 0.0);
        for _ in 0..10_000 {
            model.step(&mut s, &[wh; 4], &wind, DT);
        }
        assert!(
            (s.velocity_ned() - wind).norm() < 1e-3,
            "{:?}",
            s.velocity_ned()
        );
    }
}
