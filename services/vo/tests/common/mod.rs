#![allow(dead_code)]
use opencv::core::{Mat, Point2f, Scalar, Size};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

pub fn testdata(name: &str) -> String {
    format!("{}/testdata/{name}", env!("CARGO_MANIFEST_DIR"))
}

pub fn load_gray(name: &str) -> Mat {
    let m = imgcodecs::imread(testdata(name), imgcodecs::IMREAD_GRAYSCALE).unwrap();
    assert!(!m.empty(), "missing {name}");
    m
}

pub fn bytes(m: &Mat) -> Vec<u8> {
    m.data_bytes().unwrap().to_vec()
}

/// Rotation by `deg` (anticlockwise on screen) about the image centre,
/// keeping the size; returns the image and the 3×3 homography.
pub fn rotate(m: &Mat, deg: f64, scale: f64) -> (Mat, nalgebra::Matrix3<f64>) {
    let c = Point2f::new(m.cols() as f32 / 2.0, m.rows() as f32 / 2.0);
    let r = imgproc::get_rotation_matrix_2d(c, deg, scale).unwrap();
    let mut out = Mat::default();
    imgproc::warp_affine(m, &mut out, &r, m.size().unwrap(), imgproc::INTER_LINEAR, opencv::core::BORDER_REFLECT, Scalar::all(0.0)).unwrap();
    let g = |i, j| *r.at_2d::<f64>(i, j).unwrap();
    let h = nalgebra::Matrix3::new(g(0, 0), g(0, 1), g(0, 2), g(1, 0), g(1, 1), g(1, 2), 0.0, 0.0, 1.0);
    (out, h)
}

pub fn resize(m: &Mat, s: f64) -> (Mat, nalgebra::Matrix3<f64>) {
    let mut out = Mat::default();
    let sz = Size::new((m.cols() as f64 * s).round() as i32, (m.rows() as f64 * s).round() as i32);
    imgproc::resize(m, &mut out, sz, 0.0, 0.0, imgproc::INTER_AREA).unwrap();
    let sx = sz.width as f64 / m.cols() as f64;
    let sy = sz.height as f64 / m.rows() as f64;
    // pixel-centre convention
    let h = nalgebra::Matrix3::new(sx, 0.0, 0.5 * sx - 0.5, 0.0, sy, 0.5 * sy - 0.5, 0.0, 0.0, 1.0);
    (out, h)
}

pub fn warp(m: &Mat, h: &nalgebra::Matrix3<f64>, w: i32, hh: i32) -> Mat {
    warp_border(m, h, w, hh, opencv::core::BORDER_REFLECT, 0.0)
}

pub fn warp_border(m: &Mat, h: &nalgebra::Matrix3<f64>, w: i32, hh: i32, border: i32, value: f64) -> Mat {
    let hm = Mat::from_slice_2d(&[[h[(0, 0)], h[(0, 1)], h[(0, 2)]], [h[(1, 0)], h[(1, 1)], h[(1, 2)]], [h[(2, 0)], h[(2, 1)], h[(2, 2)]]]).unwrap();
    let mut out = Mat::default();
    imgproc::warp_perspective(m, &mut out, &hm, Size::new(w, hh), imgproc::INTER_LINEAR, border, Scalar::all(value)).unwrap();
    out
}

/// Adds zero-mean Gaussian noise of variance `var` on the [0, 1] scale
/// (the seed's σ² = 0.1), seeded.
pub fn gaussian_noise(m: &Mat, var: f64, seed: u64) -> Mat {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = Normal::new(0.0, var.sqrt() * 255.0).unwrap();
    let mut out = m.try_clone().unwrap();
    for p in out.data_bytes_mut().unwrap() {
        *p = (*p as f64 + n.sample(&mut rng)).round().clamp(0.0, 255.0) as u8;
    }
    out
}

/// Ground scene for synthetic flights: a texture mirrored 2×2 laid on the
/// NED ground plane (z = 0), `m_per_px` metres per texture pixel, its centre
/// at the world origin, texture rows going south (north up), columns east.
pub struct Scene {
    pub tex: Mat,
    pub m_per_px: f64,
}

impl Scene {
    pub fn new(name: &str, m_per_px: f64) -> Self {
        let t = load_gray(name);
        let mut row = Mat::default();
        let mut flipped = Mat::default();
        opencv::core::flip(&t, &mut flipped, 1).unwrap();
        let mut v = opencv::core::Vector::<Mat>::new();
        v.push(t.try_clone().unwrap());
        v.push(flipped);
        opencv::core::hconcat(&v, &mut row).unwrap();
        let mut rowf = Mat::default();
        opencv::core::flip(&row, &mut rowf, 0).unwrap();
        let mut v2 = opencv::core::Vector::<Mat>::new();
        v2.push(row);
        v2.push(rowf);
        let mut tex = Mat::default();
        opencv::core::vconcat(&v2, &mut tex).unwrap();
        Self { tex, m_per_px }
    }

    /// Plane (north, east, 1) of a texture pixel (u, v, 1).
    pub fn plane_from_tex(&self) -> nalgebra::Matrix3<f64> {
        let (w, h) = (self.tex.cols() as f64, self.tex.rows() as f64);
        let s = self.m_per_px;
        // north = (h/2 − v)·s, east = (u − w/2)·s
        nalgebra::Matrix3::new(0.0, -s, h / 2.0 * s, s, 0.0, -w / 2.0 * s, 0.0, 0.0, 1.0)
    }

    /// Renders the view of a camera whose world-to-frame homography is `h_w`.
    pub fn render(&self, h_w: &nalgebra::Matrix3<f64>, w: i32, h: i32) -> Mat {
        warp(&self.tex, &(h_w * self.plane_from_tex()), w, h)
    }
}
