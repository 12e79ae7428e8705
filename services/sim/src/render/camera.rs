//! The pinhole camera of Appendix B: intrinsics K (Eq. B.2, B.3), distortion (Eq. B.4, in
//! [`super::distortion`]), extrinsics [R | T] (Eq. B.5) from the body pose and the camera's
//! mounting, the full projection q_p = K [R | T] Q_w (Eq. B.6), the per-pixel table of
//! undistorted rays the renderers use, and the OpenCV calibration YAML writer.
//!
//! Camera frame: OpenCV's (x right in the image, y down in the image, z along the optical
//! axis). Pixel centres are at integer coordinates (OpenCV's convention), so a centred
//! principal point is `((W-1)/2, (H-1)/2)`.
//!
//! Mountings (body frame FRD):
//! - downward camera: optical axis = body +z (down), image x = body +y (right),
//!   image y = body -x (backwards), i.e. the top of the image looks forward. Flying
//!   forward moves the ground texture down the image.
//! - frontal camera: optical axis = body +x (forward), image x = body +y (right),
//!   image y = body +z (down).
//!
//! Each mounting may add a rotation (e.g. a tilted front camera) and an offset from the
//! body origin (the centre of mass).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::RenderError;
use super::distortion::Distortion;

/// Intrinsic parameters of Eq. B.2/B.3 (pixels) and the image size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// Square pixels, centred principal point, from the horizontal field of view:
    /// `fx = (W/2) / tan(hfov/2)` (the image spans `W` pixels edge to edge).
    pub fn from_hfov(width: u32, height: u32, hfov_rad: f64) -> Result<Self, RenderError> {
        check_size(width, height)?;
        if !(hfov_rad > 0.0 && hfov_rad < std::f64::consts::PI - 1e-6) {
            return Err(RenderError::InvalidConfig(format!("horizontal field of view {hfov_rad} rad must be in (0, pi)")));
        }
        let f = (width as f64 / 2.0) / (hfov_rad / 2.0).tan();
        Ok(Self::centred(width, height, f))
    }

    /// Square pixels, centred principal point, from the diagonal field of view (the way
    /// camera data sheets quote it, e.g. the AR.Drone 2.0's 64° bottom and 92° front cameras).
    pub fn from_diagonal_fov(width: u32, height: u32, dfov_rad: f64) -> Result<Self, RenderError> {
        check_size(width, height)?;
        if !(dfov_rad > 0.0 && dfov_rad < std::f64::consts::PI - 1e-6) {
            return Err(RenderError::InvalidConfig(format!("diagonal field of view {dfov_rad} rad must be in (0, pi)")));
        }
        let diag = (width as f64).hypot(height as f64);
        let f = (diag / 2.0) / (dfov_rad / 2.0).tan();
        Ok(Self::centred(width, height, f))
    }

    fn centred(width: u32, height: u32, f: f64) -> Self {
        Intrinsics { fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0, width, height }
    }

    /// The calibration matrix K of Eq. B.2 (without the zero fourth column).
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Horizontal field of view (rad).
    pub fn hfov(&self) -> f64 {
        2.0 * ((self.width as f64 / 2.0) / self.fx).atan()
    }

    /// Same camera at another resolution (the field of view kept), e.g. to benchmark a
    /// preset at 320x240, 640x480 and 1280x720.
    pub fn rescaled(&self, width: u32, height: u32) -> Result<Self, RenderError> {
        check_size(width, height)?;
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Ok(Intrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            width,
            height,
        })
    }
}

fn check_size(width: u32, height: u32) -> Result<(), RenderError> {
    if width == 0 || height == 0 || width > 8192 || height > 8192 {
        return Err(RenderError::InvalidConfig(format!("image size {width}x{height} must be within 1..=8192")));
    }
    Ok(())
}

/// Pinhole camera with lens distortion: the complete intrinsic model of Appendix B.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    pub intrinsics: Intrinsics,
    pub distortion: Distortion,
}

impl PinholeCamera {
    pub fn new(intrinsics: Intrinsics, distortion: Distortion) -> Self {
        PinholeCamera { intrinsics, distortion }
    }

    /// Eq. B.2 + B.4: point in the camera frame -> distorted pixel. `None` behind the camera.
    pub fn project(&self, p_c: &Vector3<f64>) -> Option<(f64, f64)> {
        if p_c.z <= 1e-9 {
            return None;
        }
        let (xd, yd) = self.distortion.distort(p_c.x / p_c.z, p_c.y / p_c.z);
        let k = &self.intrinsics;
        Some((k.fx * xd + k.cx, k.fy * yd + k.cy))
    }

    /// Eq. B.6: world point -> pixel for a camera pose.
    pub fn project_world(&self, pose: &CameraPose, q_w: &Vector3<f64>) -> Option<(f64, f64)> {
        self.project(&pose.world_to_camera(q_w))
    }

    /// Pixel -> undistorted normalised image point (x_u, y_u), i.e. the ray (x_u, y_u, 1)
    /// in the camera frame. `None` outside the lens' invertible region.
    pub fn pixel_to_normalised(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let k = &self.intrinsics;
        self.distortion.undistort((u - k.cx) / k.fx, (v - k.cy) / k.fy)
    }

    /// OpenCV's calibration file (`cv::FileStorage` YAML, as `calibrateCamera` samples write
    /// it): `image_width`, `image_height`, `camera_matrix` (3x3) and
    /// `distortion_coefficients` (1x5, k1 k2 p1 p2 k3), matrices as `!!opencv-matrix` with
    /// doubles. Byte-identical to what OpenCV 4.6 writes for the same values (the number
    /// spelling and the line wrapping at column 71 included), so VO reads it with FileStorage.
    pub fn to_opencv_yaml(&self) -> String {
        let k = &self.intrinsics;
        let mut s = String::from("%YAML:1.0\n---\n");
        s.push_str(&format!("image_width: {}\n", k.width));
        s.push_str(&format!("image_height: {}\n", k.height));
        let km = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0];
        write_opencv_matrix(&mut s, "camera_matrix", 3, 3, &km);
        write_opencv_matrix(&mut s, "distortion_coefficients", 1, 5, &self.distortion.to_opencv());
        s
    }
}

/// OpenCV FileStorage's column past which a flow sequence wraps (`wrap_margin` in
/// persistence.cpp): an item goes to a new line when the line, with the item, would pass it.
const OPENCV_WRAP_MARGIN: usize = 71;

fn write_opencv_matrix(s: &mut String, name: &str, rows: usize, cols: usize, data: &[f64]) {
    s.push_str(&format!("{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n"));
    let mut line = String::from("   data: [");
    for (i, v) in data.iter().enumerate() {
        let item = opencv_double(*v);
        if i > 0 {
            line.push(',');
            if line.len() + item.len() > OPENCV_WRAP_MARGIN {
                s.push_str(&line);
                s.push('\n');
                line = String::from("       ");
                line.push_str(&item);
                continue;
            }
        }
        line.push(' ');
        line.push_str(&item);
    }
    s.push_str(&line);
    s.push_str(" ]\n");
}

/// How OpenCV's `icvDoubleToString` spells a double: an integral value as `"%d."`, anything
/// else as C's `"%.16e"` (two-digit exponent at least), non-finite as `.Nan` / `.Inf`.
pub fn opencv_double(v: f64) -> String {
    if v.is_nan() {
        return ".Nan".into();
    }
    if v.is_infinite() {
        return if v > 0.0 { ".Inf".into() } else { "-.Inf".into() };
    }
    if v.round() == v && v.abs() < 2.147e9 {
        return format!("{}.", v as i64);
    }
    // Rust's `{:e}` gives "3.1950000000000000e2": rewrite the exponent the C way.
    let r = format!("{v:.16e}");
    let (mant, exp) = r.split_once('e').unwrap_or((&r, "0"));
    let e: i32 = exp.parse().unwrap_or(0);
    let sign = if e < 0 { '-' } else { '+' };
    format!("{mant}e{sign}{:02}", e.abs())
}

/// Pose of the vehicle body in the world: position of the body origin (NED, m) and the
/// attitude as the rotation body -> world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    pub position: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

impl BodyPose {
    /// From Euler angles roll φ, pitch θ, yaw ψ (rad). Eq. 3.25-3.26 give the world -> body
    /// matrix R_xyz = R_x(φ) R_y(θ) R_z(ψ); the body -> world rotation is its transpose,
    /// which is nalgebra's `from_euler_angles(φ, θ, ψ)` = R_z(ψ) R_y(θ) R_x(φ) (active).
    pub fn from_euler(position: Vector3<f64>, roll: f64, pitch: f64, yaw: f64) -> Self {
        BodyPose { position, attitude: UnitQuaternion::from_euler_angles(roll, pitch, yaw) }
    }
}

/// Where a camera sits on the body: rotation camera -> body and the optical centre's
/// offset in the body frame (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMount {
    pub body_from_camera: Rotation3<f64>,
    pub offset_body: Vector3<f64>,
}

impl CameraMount {
    /// Downward camera: columns are the camera axes in FRD (x_c = right, y_c = back,
    /// z_c = down).
    pub fn downward() -> Self {
        let m = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        CameraMount { body_from_camera: Rotation3::from_matrix_unchecked(m), offset_body: Vector3::zeros() }
    }

    /// Frontal camera: x_c = right, y_c = down, z_c = forward.
    pub fn frontal() -> Self {
        let m = Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        CameraMount { body_from_camera: Rotation3::from_matrix_unchecked(m), offset_body: Vector3::zeros() }
    }

    /// Adds a mounting error / deliberate tilt: body-frame rotation by roll, pitch, yaw
    /// (rad, same convention as the body attitude) applied after the nominal mounting,
    /// and the optical centre's offset from the body origin (m, FRD). A frontal camera
    /// pitched down by 10° is `frontal().adjusted(0, -10°, 0, ..)`.
    pub fn adjusted(self, roll: f64, pitch: f64, yaw: f64, offset_body: Vector3<f64>) -> Self {
        let extra = Rotation3::from_euler_angles(roll, pitch, yaw);
        CameraMount { body_from_camera: extra * self.body_from_camera, offset_body }
    }

    /// The camera's pose in the world for a body pose (the extrinsics of Eq. B.5).
    pub fn camera_pose(&self, body: &BodyPose) -> CameraPose {
        let r_wb = body.attitude.to_rotation_matrix();
        CameraPose {
            world_from_camera: r_wb * self.body_from_camera,
            position: body.position + r_wb * self.offset_body,
        }
    }
}

/// Camera pose in the world: rotation camera -> world (columns = camera axes in NED) and
/// optical centre (NED, m). Eq. B.5's [R | T] is `R = world_from_cameraᵀ`,
/// `T = -R · position`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    pub world_from_camera: Rotation3<f64>,
    pub position: Vector3<f64>,
}

impl CameraPose {
    /// Camera at `position` looking straight down (NED +z), image top towards north
    /// (`heading` = 0) or rotated by `heading` (rad, about down): the downward camera of a
    /// level vehicle at yaw `heading`.
    pub fn looking_down(position: Vector3<f64>, heading: f64) -> Self {
        CameraMount::downward().camera_pose(&BodyPose::from_euler(position, 0.0, 0.0, heading))
    }

    /// Camera at `position` looking horizontally along `heading` (rad from north): the
    /// frontal camera of a level vehicle.
    pub fn looking_forward(position: Vector3<f64>, heading: f64) -> Self {
        CameraMount::frontal().camera_pose(&BodyPose::from_euler(position, 0.0, 0.0, heading))
    }

    /// Eq. B.5: q_c = R Q_w + T.
    pub fn world_to_camera(&self, q_w: &Vector3<f64>) -> Vector3<f64> {
        self.world_from_camera.inverse() * (q_w - self.position)
    }

    /// Pose at fraction `s` in [0, 1] between `self` and `other` (slerp + lerp): the
    /// sub-poses of an exposure for motion blur.
    pub fn interpolate(&self, other: &CameraPose, s: f64) -> CameraPose {
        let qa = UnitQuaternion::from_rotation_matrix(&self.world_from_camera);
        let qb = UnitQuaternion::from_rotation_matrix(&other.world_from_camera);
        let q = qa.try_slerp(&qb, s, 1e-9).unwrap_or(if s < 0.5 { qa } else { qb });
        CameraPose { world_from_camera: q.to_rotation_matrix(), position: self.position.lerp(&other.position, s) }
    }
}

/// Undistorted normalised ray (x, y, 1) of every pixel, computed once per camera (the
/// Newton inversion of Eq. B.4 is far too slow per frame), plus the ray bounds of each row
/// and column used to cull obstacles conservatively. Invalid pixels (beyond the lens'
/// invertible region) hold NaN and render black.
#[derive(Debug, Clone)]
pub struct RayTable {
    pub width: usize,
    pub height: usize,
    /// Interleaved (x, y) per pixel, row-major.
    pub xy: Vec<f32>,
    /// Per row: (min y, max y) over the row's valid pixels.
    pub row_y: Vec<(f32, f32)>,
    /// Per column: (min x, max x) over the column's valid pixels.
    pub col_x: Vec<(f32, f32)>,
    /// Per row: every pixel valid and x non-decreasing along the row (true of any lens whose
    /// distortion is monotonic over the image), so the columns whose x falls in an interval
    /// are found by bisection ([`RayTable::row_columns`]).
    pub row_sorted: Vec<bool>,
}

impl RayTable {
    #[allow(clippy::needless_range_loop)]
    pub fn new(cam: &PinholeCamera) -> Self {
        let (w, h) = (cam.intrinsics.width as usize, cam.intrinsics.height as usize);
        let mut xy = vec![f32::NAN; 2 * w * h];
        let mut row_y = vec![(f32::INFINITY, f32::NEG_INFINITY); h];
        let mut col_x = vec![(f32::INFINITY, f32::NEG_INFINITY); w];
        for v in 0..h {
            for u in 0..w {
                if let Some((x, y)) = cam.pixel_to_normalised(u as f64, v as f64) {
                    let (x, y) = (x as f32, y as f32);
                    let i = 2 * (v * w + u);
                    xy[i] = x;
                    xy[i + 1] = y;
                    row_y[v] = (row_y[v].0.min(y), row_y[v].1.max(y));
                    col_x[u] = (col_x[u].0.min(x), col_x[u].1.max(x));
                }
            }
        }
        let row_sorted = (0..h)
            .map(|v| {
                let x = |u: usize| xy[2 * (v * w + u)];
                (0..w).all(|u| !x(u).is_nan()) && (1..w).all(|u| x(u - 1) <= x(u))
            })
            .collect();
        RayTable { width: w, height: h, xy, row_y, col_x, row_sorted }
    }

    /// Columns `(first, last)` of row `v` whose x may lie in `[x0, x1]` (empty when first >
    /// last): exact by bisection on a sorted row, else every column whose x range over the
    /// image reaches the interval.
    pub fn row_columns(&self, v: usize, x0: f32, x1: f32) -> (usize, usize) {
        let w = self.width;
        if self.row_sorted[v] {
            let row = &self.xy[2 * v * w..2 * (v + 1) * w];
            // First column with x >= x0 and one past the last with x <= x1.
            let bisect = |pred: &dyn Fn(f32) -> bool| {
                let (mut lo, mut hi) = (0usize, w);
                while lo < hi {
                    let mid = (lo + hi) / 2;
                    if pred(row[2 * mid]) { lo = mid + 1 } else { hi = mid }
                }
                lo
            };
            let first = bisect(&|x| x < x0);
            let end = bisect(&|x| x <= x1);
            return if end == 0 { (1, 0) } else { (first, end - 1) };
        }
        self.columns(x0, x1)
    }

    /// Columns `(first, last)` of the image that may see an x in `[x0, x1]` (empty when first
    /// > last): those whose x range over all rows reaches the interval.
    pub fn columns(&self, x0: f32, x1: f32) -> (usize, usize) {
        let first = self.col_x.iter().position(|c| c.1 >= x0).unwrap_or(self.width);
        match self.col_x.iter().rposition(|c| c.0 <= x1) {
            Some(last) => (first, last),
            None => (1, 0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fov_gives_pinhole_focal_length() {
        let k = Intrinsics::from_hfov(640, 480, 90f64.to_radians()).unwrap();
        assert!((k.fx - 320.0).abs() < 1e-9 && (k.cx - 319.5).abs() < 1e-12 && (k.cy - 239.5).abs() < 1e-12);
        assert!((k.hfov() - 90f64.to_radians()).abs() < 1e-12);
        // 64° diagonal over 320x240: diag 400 px, f = 200 / tan 32°.
        let d = Intrinsics::from_diagonal_fov(320, 240, 64f64.to_radians()).unwrap();
        assert!((d.fx - 200.0 / 32f64.to_radians().tan()).abs() < 1e-9);
        assert!(Intrinsics::from_hfov(0, 10, 1.0).is_err());
        assert!(Intrinsics::from_hfov(10, 10, 4.0).is_err());
    }

    #[test]
    fn mounts_point_the_optical_axis_as_documented() {
        let body = BodyPose::from_euler(Vector3::new(0.0, 0.0, -2.0), 0.0, 0.0, 0.0);
        let down = CameraMount::downward().camera_pose(&body);
        let z = down.world_from_camera * Vector3::z();
        let x = down.world_from_camera * Vector3::x();
        let y = down.world_from_camera * Vector3::y();
        assert!((z - Vector3::z()).norm() < 1e-12, "down camera looks down");
        assert!((x - Vector3::y()).norm() < 1e-12, "image x = east at yaw 0");
        assert!((y + Vector3::x()).norm() < 1e-12, "image y = south at yaw 0");
        let front = CameraMount::frontal().camera_pose(&body);
        assert!((front.world_from_camera * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((front.world_from_camera * Vector3::y() - Vector3::z()).norm() < 1e-12);
        // Yaw 90°: the frontal camera looks east.
        let east = CameraMount::frontal().camera_pose(&BodyPose::from_euler(Vector3::zeros(), 0.0, 0.0, std::f64::consts::FRAC_PI_2));
        assert!((east.world_from_camera * Vector3::z() - Vector3::y()).norm() < 1e-12);
        // Pitching the body nose-up by 10° raises the frontal optical axis (NED: negative z).
        let up = CameraMount::frontal().camera_pose(&BodyPose::from_euler(Vector3::zeros(), 0.0, 0.1745, 0.0));
        assert!((up.world_from_camera * Vector3::z()).z < -0.17);
    }

    #[test]
    fn projection_is_eq_b6() {
        let cam = PinholeCamera::new(Intrinsics::from_hfov(640, 480, 90f64.to_radians()).unwrap(), Distortion::NONE);
        // Down camera 2 m above the origin, point 0.5 m east on the ground:
        // camera x = 0.5, z = 2 -> u = 320 * 0.25 + 319.5.
        let pose = CameraPose::looking_down(Vector3::new(0.0, 0.0, -2.0), 0.0);
        let (u, v) = cam.project_world(&pose, &Vector3::new(0.0, 0.5, 0.0)).unwrap();
        assert!((u - 399.5).abs() < 1e-9 && (v - 239.5).abs() < 1e-9);
        // 1 m north is up in the image.
        let (_, v) = cam.project_world(&pose, &Vector3::new(1.0, 0.0, 0.0)).unwrap();
        assert!((v - (239.5 - 160.0)).abs() < 1e-9);
        assert!(cam.project_world(&pose, &Vector3::new(0.0, 0.0, -5.0)).is_none());
    }

    #[test]
    fn opencv_yaml_is_byte_identical_to_opencv_4_6() {
        // Expected text written by OpenCV 4.6 cv::FileStorage for these very values.
        let cam = PinholeCamera::new(
            Intrinsics { fx: 320.0, fy: 320.0, cx: 319.5, cy: 239.5, width: 640, height: 480 },
            Distortion::from_opencv([-0.28, 0.07, 1.2e-3, -8e-4, 0.0]),
        );
        let expected = [
            "%YAML:1.0",
            "---",
            "image_width: 640",
            "image_height: 480",
            "camera_matrix: !!opencv-matrix",
            "   rows: 3",
            "   cols: 3",
            "   dt: d",
            "   data: [ 320., 0., 3.1950000000000000e+02, 0., 320.,",
            "       2.3950000000000000e+02, 0., 0., 1. ]",
            "distortion_coefficients: !!opencv-matrix",
            "   rows: 1",
            "   cols: 5",
            "   dt: d",
            "   data: [ -2.8000000000000003e-01, 7.0000000000000007e-02,",
            "       1.1999999999999999e-03, -8.0000000000000004e-04, 0. ]",
            "",
        ]
        .join("\n");
        assert_eq!(cam.to_opencv_yaml(), expected);
        let cam2 = PinholeCamera::new(
            Intrinsics { fx: 554.2562584220407, fy: 554.2562584220407, cx: 319.5, cy: 239.5, width: 1280, height: 720 },
            Distortion::NONE,
        );
        let y = cam2.to_opencv_yaml();
        assert!(y.contains("   data: [ 5.5425625842204067e+02, 0., 3.1950000000000000e+02, 0.,\n       5.5425625842204067e+02, 2.3950000000000000e+02, 0., 0., 1. ]\n"), "{y}");
        assert!(y.contains("   data: [ 0., 0., 0., 0., 0. ]\n"));
    }

    #[test]
    fn opencv_number_spelling() {
        assert_eq!(opencv_double(0.0), "0.");
        assert_eq!(opencv_double(-3.0), "-3.");
        assert_eq!(opencv_double(639.5), "6.3950000000000000e+02");
        // C printf("%.16e") spellings, checked against glibc
        assert_eq!(opencv_double(1.5e-120), "1.5000000000000001e-120");
        assert_eq!(opencv_double(1e300), "1.0000000000000001e+300");
        assert_eq!(opencv_double(-0.001), "-1.0000000000000000e-03");
    }

    #[test]
    fn ray_table_inverts_projection() {
        let cam = PinholeCamera::new(
            Intrinsics::from_hfov(64, 48, 80f64.to_radians()).unwrap(),
            Distortion { k1: -0.2, k2: 0.05, p1: 1e-3, p2: 5e-4, k3: 0.0 },
        );
        let t = RayTable::new(&cam);
        for (u, v) in [(0usize, 0usize), (63, 47), (31, 20), (5, 40)] {
            let i = 2 * (v * 64 + u);
            let p = Vector3::new(t.xy[i] as f64, t.xy[i + 1] as f64, 1.0);
            let (pu, pv) = cam.project(&p).unwrap();
            assert!((pu - u as f64).abs() < 1e-3 && (pv - v as f64).abs() < 1e-3, "{u},{v} -> {pu},{pv}");
        }
        assert!(t.row_y[0].0 < t.row_y[47].0 && t.col_x[0].1 < t.col_x[63].0);
    }

    #[test]
    fn row_columns_are_exactly_the_pixels_inside_an_x_interval() {
        let cam = PinholeCamera::new(
            Intrinsics::from_hfov(64, 48, 90f64.to_radians()).unwrap(),
            Distortion { k1: -0.25, k2: 0.07, p1: 0.0, p2: 0.0, k3: 0.0 },
        );
        let mut t = RayTable::new(&cam);
        assert!(t.row_sorted.iter().all(|s| *s), "a monotonic barrel lens has sorted rows");
        let x = |t: &RayTable, v: usize, u: usize| t.xy[2 * (v * 64 + u)];
        for v in [0usize, 10, 47] {
            for (x0, x1) in [(-0.3f32, 0.2f32), (-5.0, -4.0), (0.9, 5.0), (-5.0, 5.0), (0.1, 0.1)] {
                let inside: Vec<usize> = (0..64).filter(|&u| (x0..=x1).contains(&x(&t, v, u))).collect();
                let (a, b) = t.row_columns(v, x0, x1);
                match (inside.first(), inside.last()) {
                    (Some(f), Some(l)) => assert_eq!((a, b), (*f, *l), "row {v} [{x0}, {x1}]"),
                    _ => assert!(a > b, "row {v} [{x0}, {x1}]: {a} {b}"),
                }
            }
        }
        // An unsorted row falls back to the column bounds: a superset of the exact columns.
        t.row_sorted[10] = false;
        let (a, b) = t.row_columns(10, -0.3, 0.2);
        assert!((0..64).filter(|&u| (-0.3..=0.2).contains(&x(&t, 10, u))).all(|u| a <= u && u <= b));
    }
}
