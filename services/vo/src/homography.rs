//! World-to-frame homographies and the pose they encode (Sec. 3.4,
//! Eq. 3.14-3.24).
//!
//! Frames. World: local NED with the ground plane 𝒫 at `z = 0`; the vehicle
//! starts at `(0, 0, −ζ)` (altitude ζ = −z). Camera: OpenCV's (x right, y
//! down the image, z along the optical axis). Body: FRD. A world point
//! `X_w` maps to the camera as `X_c = R_cw (X_w − p)` where `p` is the camera
//! (= vehicle, lever arm ignored) position and `R_cw = R_cb R_bw`:
//! `R_bw = R_xyz(φ, θ, ψ)` of Eq. 3.26 and `R_cb` the camera mounting
//! ([`Mounting`]).
//!
//! For points of 𝒫 (`z_w = 0`) Eq. 3.15-3.16 give
//! `ⁱH_w = K [r₁ r₂ t]` with `t = −R_cw p`, which maps plane coordinates
//! `(x_n, y_e, 1)` to pixels.
//!
//! The seed's Eq. 3.17 writes `⁰H_w = diag(1, 1, ζ)`: that is this formula
//! for `K = I` (normalised image coordinates) and a camera whose axes are
//! the world axes (`R_cw = I`, i.e. a camera x axis pointing north and y east
//! at start, mounting = identity) at `p = (0, 0, −ζ)`, because then
//! `t = (0, 0, ζ)`. In pixels and with a real mounting the homography is
//! `K R_cb`-rotated: [`world_to_frame_homography`] computes it in general.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::VoError;
use crate::euler::{Euler, euler_from_rotation, rotation_from_euler};

/// How the downward camera is bolted to the body: the rotation `R_cb` that
/// takes body (FRD) vectors into camera (OpenCV) vectors, stored row-major.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mounting {
    pub camera_from_body: [[f64; 3]; 3],
}

impl Default for Mounting {
    /// Downward camera with the top of the image towards the nose:
    /// camera x = body y (right), camera y = −body x (image down = aft),
    /// camera z = body z (down). Right-handed (det = +1).
    fn default() -> Self {
        Self { camera_from_body: [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]] }
    }
}

impl Mounting {
    /// Camera axes = body axes (camera x forward, y right, z down): with it
    /// and `K = I`, Eq. 3.17 is literally the seed's `diag(1, 1, ζ)`.
    pub fn identity() -> Self {
        Self { camera_from_body: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] }
    }

    /// `R_cb` as a matrix.
    pub fn r_cb(&self) -> Matrix3<f64> {
        let m = &self.camera_from_body;
        Matrix3::new(m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2])
    }

    /// Checks that the matrix is a proper rotation.
    pub fn validate(&self) -> Result<(), VoError> {
        let r = self.r_cb();
        if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6 {
            return Err(VoError::InvalidInput("mounting is not a proper rotation".into()));
        }
        Ok(())
    }
}

/// Vehicle pose: NED position (m) and world→body rotation `R_bw`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehiclePose {
    pub position: Vector3<f64>,
    pub r_bw: Matrix3<f64>,
}

impl VehiclePose {
    pub fn from_euler(position: Vector3<f64>, e: &Euler) -> Self {
        Self { position, r_bw: rotation_from_euler(e) }
    }
    pub fn euler(&self) -> Euler {
        euler_from_rotation(&self.r_bw)
    }
    pub fn altitude(&self) -> f64 {
        -self.position.z
    }
}

/// Camera pose as `X_c = R_cw X_w + t` (Eq. 3.14).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    pub r_cw: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl CameraPose {
    /// Camera centre in the world `p = −R_cwᵀ t`.
    pub fn centre(&self) -> Vector3<f64> {
        -self.r_cw.transpose() * self.t
    }
    pub fn from_vehicle(v: &VehiclePose, m: &Mounting) -> Self {
        let r_cw = m.r_cb() * v.r_bw;
        Self { r_cw, t: -r_cw * v.position }
    }
    /// Vehicle pose of a camera pose: `R_bw = R_cbᵀ R_cw`, `p = −R_cwᵀ t`.
    pub fn to_vehicle(&self, m: &Mounting) -> VehiclePose {
        VehiclePose { position: self.centre(), r_bw: m.r_cb().transpose() * self.r_cw }
    }
}

/// Eq. 3.16: `ⁱH_w = K [r₁ r₂ t]` for a camera pose (scaled to `h₃₃ = 1`
/// when possible).
pub fn homography_from_camera(k: &Matrix3<f64>, cam: &CameraPose) -> Matrix3<f64> {
    let mut m = Matrix3::zeros();
    m.set_column(0, &cam.r_cw.column(0));
    m.set_column(1, &cam.r_cw.column(1));
    m.set_column(2, &cam.t);
    crate::dlt::normalise_scale(&(k * m))
}

/// World-to-frame homography of a vehicle pose (Eq. 3.16 with the mounting).
pub fn world_to_frame_homography(k: &Matrix3<f64>, m: &Mounting, pose: &VehiclePose) -> Matrix3<f64> {
    homography_from_camera(k, &CameraPose::from_vehicle(pose, m))
}

/// Eq. 3.17: the initial world-to-frame homography `⁰H_w` from the initial
/// altitude ζ (m, > 0), the vehicle at `(0, 0, −ζ)` with attitude `att`
/// (level and north-facing in the seed; the IMU's when fused).
pub fn initial_homography(k: &Matrix3<f64>, m: &Mounting, zeta: f64, att: &Euler) -> Result<Matrix3<f64>, VoError> {
    if !(zeta.is_finite() && zeta > 0.0) {
        return Err(VoError::InvalidInput(format!("initial altitude must be > 0 m, got {zeta}")));
    }
    Ok(world_to_frame_homography(k, m, &VehiclePose::from_euler(Vector3::new(0.0, 0.0, -zeta), att)))
}

/// Eq. 3.18: distance to a pattern of known size by the pinhole model,
/// `d_r = f h_r / y_img` (the seed's minus sign is the image inversion of the
/// pinhole drawing; sizes are taken as magnitudes here). `f` and `y_img` in
/// pixels, `h_r` in metres. For a downward camera over a level pattern this
/// is the initial altitude ζ.
pub fn altitude_from_pattern(f_px: f64, real_size_m: f64, image_size_px: f64) -> Result<f64, VoError> {
    if !(f_px > 0.0 && real_size_m > 0.0 && image_size_px > 0.0 && (f_px * real_size_m / image_size_px).is_finite()) {
        return Err(VoError::InvalidInput("pattern sizes and focal length must be > 0".into()));
    }
    Ok(f_px * real_size_m / image_size_px)
}

/// Altitude above a level ground from an ultrasonic range measured along
/// the body z axis: `h = r cos φ cos θ` (the range of a tilted vehicle is
/// `h / (cos φ cos θ)`; at the 26° a 2 m/s turn reaches, 10 % too long,
/// which would become a 10 % scale error of ζ and of the fused altitude).
pub fn altitude_from_range(range_m: f64, att: &Euler) -> f64 {
    range_m * att.roll.cos() * att.pitch.cos()
}

/// The optical axis in world (NED) axes: `R_cwᵀ e₃`.
fn optical_axis(pose: &VehiclePose, m: &Mounting) -> Vector3<f64> {
    (m.r_cb() * pose.r_bw).transpose() * Vector3::z()
}

/// Where the optical axis meets the ground plane z = 0, when it points
/// down enough (more than ~6° below the horizon) to meet it nearby.
pub fn optical_axis_ground_point(pose: &VehiclePose, m: &Mounting) -> Option<Vector3<f64>> {
    let d = optical_axis(pose, m);
    (d.z > 0.1 && pose.position.z < 0.0).then(|| pose.position + d * (-pose.position.z / d.z))
}

/// Moves the camera along its optical axis (attitude and altitude kept)
/// so that the axis meets the ground at `g`.
pub fn place_on_optical_axis(pose: &mut VehiclePose, m: &Mounting, g: &Vector3<f64>) {
    let d = optical_axis(pose, m);
    if d.z > 0.1 && pose.position.z < 0.0 {
        pose.position = g + d * (pose.position.z / d.z);
    }
}

/// Eq. 3.19, one step: `ⁱH_w = ⁱH_{i−1} · ⁱ⁻¹H_w` (re-scaled to `h₃₃ = 1`
/// so long chains neither overflow nor underflow).
pub fn chain(h_frame_to_frame: &Matrix3<f64>, h_world: &Matrix3<f64>) -> Matrix3<f64> {
    crate::dlt::normalise_scale(&(h_frame_to_frame * h_world))
}

/// Eq. 3.23-3.24: the nearest rotation `U Vᵀ` (Frobenius), with the sign
/// fixed so `det = +1`.
pub fn reorthonormalise(r: &Matrix3<f64>) -> Result<Matrix3<f64>, VoError> {
    let svd = r.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(VoError::Degenerate("SVD of R failed"));
    };
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Ok(u * d * vt)
}

/// Eq. 3.20-3.22: decomposes a world-to-frame homography into the camera
/// pose, with `K⁻¹` applied first (`[r₁ r₂ t] = λ K⁻¹ H`).
///
/// λ is taken as `2 / (‖K⁻¹h₁‖ + ‖K⁻¹h₂‖)` (Eq. 3.22 says both norms are
/// equal; with noise they are not, and the mean splits the difference).
/// The sign of λ is chosen so the camera is above the plane: the camera
/// height is `−p_z = r₃·t`, which flips sign with λ.
pub fn decompose(k_inv: &Matrix3<f64>, h: &Matrix3<f64>) -> Result<CameraPose, VoError> {
    let m = k_inv * h;
    let (n1, n2) = (m.column(0).norm(), m.column(1).norm());
    if !(n1 > 1e-12 && n2 > 1e-12 && (n1 / n2).is_finite()) {
        return Err(VoError::Degenerate("homography has a null column"));
    }
    // A plane homography of a real camera has ‖r₁‖ = ‖r₂‖ and r₁ ⟂ r₂; a large
    // violation is not a view of a plane (bad chain or bad fit).
    let ratio = n1 / n2;
    if !(0.5..2.0).contains(&ratio) {
        return Err(VoError::Degenerate("homography columns differ in norm: not a plane view"));
    }
    let mut lambda = 2.0 / (n1 + n2);
    let r1 = m.column(0) * lambda;
    let r2 = m.column(1) * lambda;
    let r3 = r1.cross(&r2);
    let t = m.column(2) * lambda;
    if r3.dot(&t) < 0.0 {
        lambda = -lambda;
    }
    let r1 = m.column(0) * lambda;
    let r2 = m.column(1) * lambda;
    let r3 = r1.cross(&r2);
    let t = m.column(2) * lambda;
    let r = Matrix3::from_columns(&[r1, r2, r3]);
    let r = reorthonormalise(&r)?;
    Ok(CameraPose { r_cw: r, t })
}

/// Vehicle pose from a world-to-frame homography (Eq. 3.20-3.24 + mounting).
pub fn vehicle_pose_from_homography(k_inv: &Matrix3<f64>, m: &Mounting, h: &Matrix3<f64>) -> Result<VehiclePose, VoError> {
    Ok(decompose(k_inv, h)?.to_vehicle(m))
}

/// Body-frame velocities (u, v, w) from two positions Δt apart
/// (`getVelocities(T, Δt)` of Algorithm 1): the NED displacement over Δt,
/// rotated into the body frame of the newer pose.
pub fn body_velocity(prev: &Vector3<f64>, cur: &Vector3<f64>, r_bw: &Matrix3<f64>, dt_s: f64) -> Vector3<f64> {
    if !(dt_s > 0.0 && dt_s.is_finite()) {
        return Vector3::zeros();
    }
    r_bw * ((cur - prev) / dt_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_is_placed_back_on_the_axis_through_its_ground_point() {
        let m = Mounting::default();
        let p = VehiclePose::from_euler(Vector3::new(1.0, 2.0, -1.5), &Euler::new(0.0, 0.0, 0.4));
        let g = optical_axis_ground_point(&p, &m).unwrap();
        assert!((g - Vector3::new(1.0, 2.0, 0.0)).norm() < 1e-12, "level: straight below");
        // Pitched nose-up 10°: the belly, and the downward axis, face forward.
        let mut q = VehiclePose::from_euler(Vector3::new(1.0, 2.0, -2.0), &Euler::new(0.0, 10f64.to_radians(), 0.0));
        let g = optical_axis_ground_point(&q, &m).unwrap();
        assert!((g.x - (1.0 + 2.0 * 10f64.to_radians().tan())).abs() < 1e-12 && (g.y - 2.0).abs() < 1e-12 && g.z.abs() < 1e-12, "{g}");
        // Level again with the point kept: the camera moves over it.
        q.r_bw = rotation_from_euler(&Euler::default());
        place_on_optical_axis(&mut q, &m, &g);
        assert!((q.position - Vector3::new(g.x, 2.0, -2.0)).norm() < 1e-12, "{}", q.position);
        // Looking at the horizon: no ground point.
        let h = VehiclePose::from_euler(Vector3::new(0.0, 0.0, -2.0), &Euler::new(0.0, 89f64.to_radians(), 0.0));
        assert!(optical_axis_ground_point(&h, &m).is_none());
    }

    #[test]
    fn a_tilted_range_is_projected_onto_the_vertical() {
        let level = altitude_from_range(2.0, &Euler::default());
        assert!((level - 2.0).abs() < 1e-12);
        // 2 m above ground, rolled 20° and pitched −10°: the beam is longer.
        let att = Euler::new(20f64.to_radians(), -10f64.to_radians(), 0.7);
        let r = 2.0 / (att.roll.cos() * att.pitch.cos());
        assert!((altitude_from_range(r, &att) - 2.0).abs() < 1e-12);
    }
    use crate::dlt::transfer;
    use nalgebra::Point2;

    fn k() -> Matrix3<f64> {
        Matrix3::new(500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, 0.0, 1.0)
    }

    #[test]
    fn seed_eq_3_17_is_the_normalised_identity_mounting_case() {
        let h = initial_homography(&Matrix3::identity(), &Mounting::identity(), 2.5, &Euler::default()).unwrap();
        let seed = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.5);
        assert!((h - seed / 2.5).abs().max() < 1e-12);
    }

    #[test]
    fn initial_homography_projects_ground_points_by_hand() {
        // Level, north-facing at 2 m with the default mounting: a ground point
        // 1 m north (ahead) lies at camera (x, y, z) = (0, −1, 2) → pixel
        // (320, 240 − 510/2) = (320, −15); 1 m east → (320 + 250, 240).
        let h = initial_homography(&k(), &Mounting::default(), 2.0, &Euler::default()).unwrap();
        let a = transfer(&h, &Point2::new(1.0, 0.0)).unwrap();
        let b = transfer(&h, &Point2::new(0.0, 1.0)).unwrap();
        assert!((a - Point2::new(320.0, -15.0)).norm() < 1e-9, "{a}");
        assert!((b - Point2::new(570.0, 240.0)).norm() < 1e-9, "{b}");
    }

    #[test]
    fn decomposition_recovers_known_r_and_t() {
        let m = Mounting::default();
        let pose = VehiclePose::from_euler(Vector3::new(3.0, -1.5, -2.2), &Euler::new(0.08, -0.12, 2.3));
        let h = world_to_frame_homography(&k(), &m, &pose);
        // Arbitrary scale and sign of H must not matter.
        for s in [1.0, -3.7, 1e-3] {
            let cam = decompose(&k().try_inverse().unwrap(), &(h * s)).unwrap();
            let truth = CameraPose::from_vehicle(&pose, &m);
            assert!((cam.r_cw - truth.r_cw).abs().max() < 1e-9);
            assert!((cam.t - truth.t).norm() < 1e-9);
            let v = cam.to_vehicle(&m);
            assert!((v.position - pose.position).norm() < 1e-9);
            let e = v.euler();
            assert!((e.roll - 0.08).abs() < 1e-9 && (e.pitch + 0.12).abs() < 1e-9 && (e.yaw - 2.3).abs() < 1e-9);
        }
    }

    #[test]
    fn reorthonormalisation_of_a_perturbed_rotation() {
        let r = rotation_from_euler(&Euler::new(0.2, 0.1, -0.4));
        let noisy = r + Matrix3::new(0.01, -0.004, 0.0, 0.003, 0.0, 0.006, -0.002, 0.005, -0.01);
        let ro = reorthonormalise(&noisy).unwrap();
        assert!((ro.transpose() * ro - Matrix3::identity()).abs().max() < 1e-12);
        assert!((ro.determinant() - 1.0).abs() < 1e-12);
        assert!((ro - r).abs().max() < 0.02);
    }

    #[test]
    fn chaining_follows_a_translation() {
        // Moving 0.5 m north at 2 m altitude shifts the image by f·0.5/2 px.
        let m = Mounting::default();
        let p0 = VehiclePose::from_euler(Vector3::new(0.0, 0.0, -2.0), &Euler::default());
        let p1 = VehiclePose::from_euler(Vector3::new(0.5, 0.0, -2.0), &Euler::default());
        let h0 = world_to_frame_homography(&k(), &m, &p0);
        let h1 = world_to_frame_homography(&k(), &m, &p1);
        let f2f = h1 * h0.try_inverse().unwrap();
        // Ground moves towards the image bottom (+y) by 510·0.25 = 127.5 px.
        let c = transfer(&f2f, &Point2::new(320.0, 240.0)).unwrap();
        assert!((c - Point2::new(320.0, 367.5)).norm() < 1e-9, "{c}");
        let hc = chain(&f2f, &h0);
        let v = vehicle_pose_from_homography(&k().try_inverse().unwrap(), &m, &hc).unwrap();
        assert!((v.position - p1.position).norm() < 1e-9);
    }

    #[test]
    fn pattern_altitude_eq_3_18() {
        // f = 500 px, a 0.4 m pattern imaged 100 px tall -> 2 m.
        assert!((altitude_from_pattern(500.0, 0.4, 100.0).unwrap() - 2.0).abs() < 1e-12);
        assert!(altitude_from_pattern(500.0, 0.4, 0.0).is_err());
    }

    #[test]
    fn velocities_in_body_frame() {
        // Heading east (ψ = 90°), moving 1 m east in 0.5 s: u = 2 m/s forward.
        let r = rotation_from_euler(&Euler::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        let v = body_velocity(&Vector3::zeros(), &Vector3::new(0.0, 1.0, 0.0), &r, 0.5);
        assert!((v - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
    }
}
