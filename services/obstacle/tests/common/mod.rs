//! Synthetic frontal-camera frames for the tests: an obstacle photograph
//! (testdata/) composited over the brick texture, placed, scaled and rotated
//! with OpenCV's warpAffine.
#![allow(dead_code)]

use opencv::core::{Mat, Scalar, Size};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use vnav_obstacle::CameraIntrinsics;

pub const W: i32 = 640;
pub const H: i32 = 360;

pub fn testdata(name: &str) -> String {
    format!("{}/testdata/{name}", env!("CARGO_MANIFEST_DIR"))
}

pub fn load_gray(name: &str) -> Mat {
    let m = imgcodecs::imread(&*testdata(name), imgcodecs::IMREAD_GRAYSCALE).unwrap();
    assert!(!m.empty(), "missing {name}");
    m
}

/// The seed's frontal camera (92° diagonal) at 640×360.
pub fn camera() -> CameraIntrinsics {
    CameraIntrinsics::from_diagonal_fov(W as u32, H as u32, 92.0).unwrap()
}

pub struct Scene {
    pub background: Mat,
    pub photo: Mat,
}

impl Scene {
    /// Brick wall background (640×360) and one obstacle photograph.
    pub fn new(photo: &str) -> Self {
        let brick = load_gray("brick.png");
        let mut big = Mat::default();
        imgproc::resize(&brick, &mut big, Size::new(W, W), 0.0, 0.0, imgproc::INTER_LINEAR).unwrap();
        let background = Mat::roi(&big, opencv::core::Rect::new(0, (W - H) / 2, W, H)).unwrap().try_clone().unwrap();
        Self {
            background,
            photo: load_gray(photo),
        }
    }

    /// The frame with the photo's centre at (cx, cy), `width_px` wide,
    /// rotated by `angle_deg`.
    pub fn render(&self, cx: f64, cy: f64, width_px: f64, angle_deg: f64) -> Mat {
        let k = width_px / self.photo.cols() as f64;
        let m = affine(k, angle_deg, (self.photo.cols() as f64 / 2.0, self.photo.rows() as f64 / 2.0), (cx, cy));
        let mut layer = Mat::default();
        imgproc::warp_affine(
            &self.photo,
            &mut layer,
            &m,
            Size::new(W, H),
            imgproc::INTER_AREA,
            opencv::core::BORDER_CONSTANT,
            Scalar::all(0.0),
        )
        .unwrap();
        let ones = Mat::new_rows_cols_with_default(self.photo.rows(), self.photo.cols(), opencv::core::CV_8UC1, Scalar::all(255.0)).unwrap();
        let mut mask = Mat::default();
        imgproc::warp_affine(
            &ones,
            &mut mask,
            &m,
            Size::new(W, H),
            imgproc::INTER_NEAREST,
            opencv::core::BORDER_CONSTANT,
            Scalar::all(0.0),
        )
        .unwrap();
        let mut out = self.background.try_clone().unwrap();
        layer.copy_to_masked(&mut out, &mask).unwrap();
        out
    }
}

/// 2×3 affine matrix: scale k and rotation about `from` (source), moved to `to`.
pub fn affine(k: f64, angle_deg: f64, from: (f64, f64), to: (f64, f64)) -> Mat {
    let (c, s) = (angle_deg.to_radians().cos() * k, angle_deg.to_radians().sin() * k);
    let rows = [[c, -s, to.0 - (c * from.0 - s * from.1)], [s, c, to.1 - (s * from.0 + c * from.1)]];
    Mat::from_slice_2d(&rows).unwrap()
}

/// The whole frame scaled by k and rotated about the image centre.
pub fn warp_whole(img: &Mat, k: f64, angle_deg: f64) -> Mat {
    let c = (W as f64 / 2.0, H as f64 / 2.0);
    let m = affine(k, angle_deg, c, c);
    let mut out = Mat::default();
    imgproc::warp_affine(
        img,
        &mut out,
        &m,
        Size::new(W, H),
        imgproc::INTER_LINEAR,
        opencv::core::BORDER_REFLECT,
        Scalar::all(0.0),
    )
    .unwrap();
    out
}

pub fn bytes(m: &Mat) -> Vec<u8> {
    m.data_bytes().unwrap().to_vec()
}

pub fn uniform(level: f64) -> Mat {
    Mat::new_rows_cols_with_default(H, W, opencv::core::CV_8UC1, Scalar::all(level)).unwrap()
}

/// Scales the brightness (darkness), keeping 8 bits.
pub fn dim(m: &Mat, gain: f64) -> Mat {
    let mut out = Mat::default();
    m.convert_to(&mut out, opencv::core::CV_8UC1, gain, 0.0).unwrap();
    out
}
