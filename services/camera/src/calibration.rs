//! Camera calibration from chessboard views (Appendix B.2): the board's inner corners are
//! found (`findChessboardCorners`) and refined to sub-pixel accuracy (`cornerSubPix`) —
//! the seed's "grid corners of the chessboard pattern", found automatically instead of by
//! hand — the board is the plane Z = 0 (Eq. B.7) with corners `square` metres apart, and
//! OpenCV's `calibrateCamera` estimates K (Eq. B.2) and the distortion k1 k2 p1 p2 k3
//! (Eq. B.4): Zhang's closed-form initial estimate (Eq. B.8-B.20) followed by the
//! maximum-likelihood (Levenberg-Marquardt) refinement the seed describes.
//!
//! [`zhang_initial_intrinsics`] is the closed form of Eq. B.14-B.20 written out, used to
//! check OpenCV's answer against the seed's equations (and available to callers who want
//! an initial guess without OpenCV's solver).
//!
//! At least three views with the board found are required: with n ≥ 3 the system
//! V b = 0 (Eq. B.16) has a unique solution up to scale.

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, SVD};
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_COUNT, TermCriteria_EPS, Vector};
use opencv::prelude::*;

use crate::calib::CameraCalibration;
use crate::image::{Image, PixelFormat};

#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("board {0:?}: give the inner corners as COLSxROWS, e.g. 9x6 (each ≥ 2)")]
    BadBoard(String),
    #[error("square size {0} m: it must be > 0")]
    BadSquare(f64),
    #[error("no images to calibrate from{0}")]
    NoImages(String),
    #[error("no {cols}x{rows} chessboard found in any of the {tried} images (check --board: it counts inner corners, not squares)")]
    NoChessboard { cols: u32, rows: u32, tried: usize },
    #[error("the chessboard was found in only {found} of {tried} images; calibration needs at least 3 views")]
    TooFewViews { found: usize, tried: usize },
    #[error("{name} is {w}x{h}, the other images are {w0}x{h0}: all views must come from one camera at one resolution")]
    SizeMismatch { name: String, w: u32, h: u32, w0: u32, h0: u32 },
    #[error("cannot read {path}: {why}")]
    Read { path: String, why: String },
    #[error("OpenCV: {0}")]
    OpenCv(String),
}

fn cv(e: opencv::Error) -> CalibrationError {
    CalibrationError::OpenCv(e.message)
}

/// A chessboard: inner corners per row (`cols`) and per column (`rows`), square size (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    pub cols: u32,
    pub rows: u32,
    pub square_m: f64,
}

impl Board {
    /// From `"9x6"` and the square size in metres.
    pub fn parse(dims: &str, square_m: f64) -> Result<Board, CalibrationError> {
        let bad = || CalibrationError::BadBoard(dims.to_string());
        let (c, r) = dims.trim().split_once(['x', 'X']).ok_or_else(bad)?;
        let cols: u32 = c.trim().parse().map_err(|_| bad())?;
        let rows: u32 = r.trim().parse().map_err(|_| bad())?;
        if cols < 2 || rows < 2 {
            return Err(bad());
        }
        if !(square_m.is_finite() && square_m > 0.0) {
            return Err(CalibrationError::BadSquare(square_m));
        }
        Ok(Board { cols, rows, square_m })
    }

    fn size(&self) -> Size {
        Size::new(self.cols as i32, self.rows as i32)
    }

    /// Corners on the board plane Z = 0 (Eq. B.7), row by row as OpenCV orders them (m).
    pub fn object_points(&self) -> Vec<[f32; 3]> {
        let s = self.square_m as f32;
        (0..self.rows).flat_map(|r| (0..self.cols).map(move |c| [c as f32 * s, r as f32 * s, 0.0])).collect()
    }
}

/// The refined inner corners of `board` in a gray image, or `None` when the board is not
/// (entirely) in view.
pub fn find_corners(gray: &Image, board: &Board) -> Result<Option<Vec<[f32; 2]>>, CalibrationError> {
    use opencv::calib3d::{CALIB_CB_ADAPTIVE_THRESH, CALIB_CB_FAST_CHECK, CALIB_CB_NORMALIZE_IMAGE, find_chessboard_corners};
    let img = if gray.format == PixelFormat::Gray8 {
        gray.to_mat()
    } else {
        Image::from_mat(&gray.to_mat().map_err(CalibrationError::OpenCv)?, PixelFormat::Gray8).and_then(|g| g.to_mat())
    }
    .map_err(CalibrationError::OpenCv)?;
    let mut corners = Vector::<Point2f>::new();
    let flags = CALIB_CB_ADAPTIVE_THRESH | CALIB_CB_NORMALIZE_IMAGE | CALIB_CB_FAST_CHECK;
    let found = find_chessboard_corners(&img, board.size(), &mut corners, flags).map_err(cv)?;
    if !found || corners.len() != (board.cols * board.rows) as usize {
        return Ok(None);
    }
    // The OpenCV tutorial's refinement: 11x11 window, 30 iterations or 0.001 px.
    let criteria = TermCriteria::new(TermCriteria_EPS + TermCriteria_COUNT, 30, 0.001).map_err(cv)?;
    opencv::imgproc::corner_sub_pix(&img, &mut corners, Size::new(11, 11), Size::new(-1, -1), criteria).map_err(cv)?;
    Ok(Some(corners.iter().map(|p| [p.x, p.y]).collect()))
}

/// The board found in one view.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    pub name: String,
    pub corners: Vec<[f32; 2]>,
}

/// What a calibration gives.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationReport {
    /// K, distortion, size, RMS, views and board (ready for `to_opencv_yaml`).
    pub calibration: CameraCalibration,
    /// RMS reprojection error over all corners (px).
    pub rms: f64,
    /// Each used view and its RMS reprojection error (px).
    pub per_view: Vec<(String, f64)>,
    /// Images where the board was not found.
    pub rejected: Vec<String>,
    /// Zhang's closed-form estimate (fx, fy, cx, cy) from the same views, before
    /// distortion and refinement (Eq. B.14-B.20).
    pub closed_form: Option<[f64; 4]>,
}

/// Finds the board in every image and calibrates. Images are `(name, image)`; gray or BGR.
pub fn calibrate(images: &[(String, Image)], board: &Board) -> Result<CalibrationReport, CalibrationError> {
    if images.is_empty() {
        return Err(CalibrationError::NoImages(String::new()));
    }
    let (w0, h0) = (images[0].1.width, images[0].1.height);
    let mut views = Vec::new();
    let mut rejected = Vec::new();
    for (name, img) in images {
        if (img.width, img.height) != (w0, h0) {
            return Err(CalibrationError::SizeMismatch { name: name.clone(), w: img.width, h: img.height, w0, h0 });
        }
        match find_corners(img, board)? {
            Some(corners) => views.push(View { name: name.clone(), corners }),
            None => rejected.push(name.clone()),
        }
    }
    if views.is_empty() {
        return Err(CalibrationError::NoChessboard { cols: board.cols, rows: board.rows, tried: images.len() });
    }
    if views.len() < 3 {
        return Err(CalibrationError::TooFewViews { found: views.len(), tried: images.len() });
    }
    let mut report = calibrate_views(&views, board, w0, h0)?;
    report.rejected = rejected;
    Ok(report)
}

/// `calibrateCamera` on corners already found.
pub fn calibrate_views(views: &[View], board: &Board, width: u32, height: u32) -> Result<CalibrationReport, CalibrationError> {
    let obj: Vector<Point3f> = board.object_points().iter().map(|p| Point3f::new(p[0], p[1], p[2])).collect();
    let mut object_points = Vector::<Vector<Point3f>>::new();
    let mut image_points = Vector::<Vector<Point2f>>::new();
    for v in views {
        object_points.push(obj.clone());
        image_points.push(v.corners.iter().map(|c| Point2f::new(c[0], c[1])).collect());
    }
    let mut k = Mat::default();
    let mut dist = Mat::default();
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let (mut sd_in, mut sd_ex, mut per_view) = (Mat::default(), Mat::default(), Mat::default());
    let rms = opencv::calib3d::calibrate_camera_extended_def(
        &object_points,
        &image_points,
        Size::new(width as i32, height as i32),
        &mut k,
        &mut dist,
        &mut rvecs,
        &mut tvecs,
        &mut sd_in,
        &mut sd_ex,
        &mut per_view,
    )
    .map_err(cv)?;
    let to_vec = |m: &Mat| -> Result<Vec<f64>, CalibrationError> {
        let mut d = Mat::default();
        m.convert_to(&mut d, opencv::core::CV_64F, 1.0, 0.0).map_err(cv)?;
        let d = d.reshape(1, 1).map_err(cv)?.try_clone().map_err(cv)?;
        Ok(d.data_typed::<f64>().map_err(cv)?.to_vec())
    };
    let kv = to_vec(&k)?;
    let camera_matrix: [f64; 9] = kv.as_slice().try_into().map_err(|_| CalibrationError::OpenCv("camera matrix is not 3x3".into()))?;
    let errs = to_vec(&per_view)?;
    let calibration = CameraCalibration {
        image_width: width,
        image_height: height,
        camera_matrix,
        distortion: to_vec(&dist)?,
        rms_reprojection_error: Some(rms),
        nr_of_frames: Some(views.len() as u32),
        board: Some((board.cols, board.rows, board.square_m)),
    };
    let closed_form = homographies(views, board).ok().and_then(|hs| zhang_initial_intrinsics(&hs));
    Ok(CalibrationReport {
        calibration,
        rms,
        per_view: views.iter().zip(errs).map(|(v, e)| (v.name.clone(), e)).collect(),
        rejected: Vec::new(),
        closed_form,
    })
}

/// The homography board plane (x_w, y_w) → image of each view (Eq. B.8), row-major.
pub fn homographies(views: &[View], board: &Board) -> Result<Vec<[f64; 9]>, CalibrationError> {
    let plane: Vector<Point2f> = board.object_points().iter().map(|p| Point2f::new(p[0], p[1])).collect();
    views
        .iter()
        .map(|v| {
            let img: Vector<Point2f> = v.corners.iter().map(|c| Point2f::new(c[0], c[1])).collect();
            let h = opencv::calib3d::find_homography(&plane, &img, &mut Mat::default(), 0, 3.0).map_err(cv)?;
            let mut d = Mat::default();
            h.convert_to(&mut d, opencv::core::CV_64F, 1.0, 0.0).map_err(cv)?;
            let s = d.data_typed::<f64>().map_err(cv)?;
            s.try_into().map_err(|_| CalibrationError::OpenCv("homography is not 3x3".into()))
        })
        .collect()
}

/// Zhang's closed-form intrinsics from n ≥ 3 plane homographies (Eq. B.14-B.20): each H
/// gives the two constraints of Eq. B.15 on b = (B11, B12, B22, B13, B23, B33) (Eq. B.13);
/// b is the right singular vector of V (Eq. B.16) with the smallest singular value, and
/// K follows from Eq. B.17-B.20 with λ = B33 − (B13² + c_y (B12 B13 − B11 B23)) / B11
/// (Zhang 2000, which the seed's λ stands for). Skew γ is taken as zero (Eq. B.12).
/// Returns (fx, fy, cx, cy), or `None` for a degenerate set (e.g. parallel views).
pub fn zhang_initial_intrinsics(hs: &[[f64; 9]]) -> Option<[f64; 4]> {
    if hs.len() < 3 {
        return None;
    }
    // Column i of H is (H[0][i], H[1][i], H[2][i]) = h_i (1-based in the seed).
    let v_ij = |h: &[f64; 9], i: usize, j: usize| -> [f64; 6] {
        let hi = [h[i], h[3 + i], h[6 + i]];
        let hj = [h[j], h[3 + j], h[6 + j]];
        [
            hi[0] * hj[0],
            hi[0] * hj[1] + hi[1] * hj[0],
            hi[1] * hj[1],
            hi[2] * hj[0] + hi[0] * hj[2],
            hi[2] * hj[1] + hi[1] * hj[2],
            hi[2] * hj[2],
        ]
    };
    let mut v = DMatrix::<f64>::zeros(2 * hs.len(), 6);
    for (n, h) in hs.iter().enumerate() {
        let norm = h.iter().map(|x| x * x).sum::<f64>().sqrt();
        let h = h.map(|x| x / norm);
        let v12 = v_ij(&h, 0, 1);
        let v11 = v_ij(&h, 0, 0);
        let v22 = v_ij(&h, 1, 1);
        for c in 0..6 {
            v[(2 * n, c)] = v12[c];
            v[(2 * n + 1, c)] = v11[c] - v22[c];
        }
    }
    let svd = SVD::new(v, false, true);
    let vt = svd.v_t?;
    let (i_min, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut b: Vec<f64> = vt.row(i_min).iter().copied().collect();
    if b[0] < 0.0 {
        b.iter_mut().for_each(|x| *x = -*x); // b is defined up to scale: make B11 > 0
    }
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let den = b11 * b22 - b12 * b12;
    if den.abs() < 1e-300 || b11 <= 0.0 {
        return None;
    }
    let cy = (b12 * b13 - b11 * b23) / den; // Eq. B.20
    let lambda = b33 - (b13 * b13 + cy * (b12 * b13 - b11 * b23)) / b11;
    let fx2 = lambda / b11;
    let fy2 = lambda * b11 / den;
    if !(fx2 > 0.0 && fy2 > 0.0) {
        return None;
    }
    let fx = fx2.sqrt(); // Eq. B.17
    let fy = fy2.sqrt(); // Eq. B.18
    let cx = -b13 * fx2 / lambda; // Eq. B.19
    Some([fx, fy, cx, cy])
}

/// The images named by `input`: a folder (its .png/.jpg/.jpeg/.bmp/.tif/.tiff/.pgm/.ppm
/// files), a glob with `*`/`?` in the file name (`shots/left*.jpg`), or one file. Sorted.
pub fn image_paths(input: &str) -> Result<Vec<PathBuf>, CalibrationError> {
    const EXT: [&str; 8] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff", "pgm", "ppm"];
    let p = Path::new(input);
    let list = |dir: &Path, keep: &dyn Fn(&str) -> bool| -> Result<Vec<PathBuf>, CalibrationError> {
        let rd = std::fs::read_dir(dir).map_err(|e| CalibrationError::Read { path: dir.display().to_string(), why: e.to_string() })?;
        let mut v: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|f| f.is_file() && f.file_name().and_then(|n| n.to_str()).is_some_and(keep))
            .collect();
        v.sort();
        Ok(v)
    };
    if p.is_dir() {
        let v = list(p, &|n: &str| n.rsplit_once('.').is_some_and(|(_, e)| EXT.contains(&e.to_ascii_lowercase().as_str())))?;
        if v.is_empty() {
            return Err(CalibrationError::NoImages(format!(" in {input}")));
        }
        return Ok(v);
    }
    let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if name.contains(['*', '?']) {
        let dir = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let v = list(dir, &|n: &str| wildcard(name.as_bytes(), n.as_bytes()))?;
        if v.is_empty() {
            return Err(CalibrationError::NoImages(format!(": nothing matches {input}")));
        }
        return Ok(v);
    }
    if p.is_file() {
        return Ok(vec![p.to_path_buf()]);
    }
    Err(CalibrationError::Read { path: input.to_string(), why: "no such file or folder".into() })
}

/// `*` and `?` matching of a whole name.
fn wildcard(pat: &[u8], s: &[u8]) -> bool {
    match (pat.first(), s.first()) {
        (None, None) => true,
        (Some(b'*'), _) => wildcard(&pat[1..], s) || (!s.is_empty() && wildcard(pat, &s[1..])),
        (Some(b'?'), Some(_)) => wildcard(&pat[1..], &s[1..]),
        (Some(a), Some(b)) if a == b => wildcard(&pat[1..], &s[1..]),
        _ => false,
    }
}

/// Reads the images of `inputs` (see [`image_paths`]) as gray.
pub fn load_images(inputs: &[String]) -> Result<Vec<(String, Image)>, CalibrationError> {
    let mut out = Vec::new();
    for input in inputs {
        for p in image_paths(input)? {
            let bytes = std::fs::read(&p).map_err(|e| CalibrationError::Read { path: p.display().to_string(), why: e.to_string() })?;
            let img = Image::decode(&bytes, PixelFormat::Gray8).map_err(|why| CalibrationError::Read { path: p.display().to_string(), why })?;
            out.push((p.display().to_string(), img));
        }
    }
    if out.is_empty() {
        return Err(CalibrationError::NoImages(String::new()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chessboard_dir() -> String {
        concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/chessboard").to_string()
    }

    #[test]
    fn board_parsing_and_plane() {
        let b = Board::parse("9x6", 0.025).unwrap();
        assert_eq!((b.cols, b.rows), (9, 6));
        let o = b.object_points();
        assert_eq!(o.len(), 54);
        assert_eq!(o[1], [0.025, 0.0, 0.0]);
        assert_eq!(o[9], [0.0, 0.025, 0.0]);
        assert!(Board::parse("9", 0.025).is_err());
        assert!(Board::parse("1x6", 0.025).is_err());
        assert!(matches!(Board::parse("9x6", 0.0), Err(CalibrationError::BadSquare(_))));
        assert!(wildcard(b"left*.jpg", b"left01.jpg") && !wildcard(b"left?.jpg", b"left01.jpg") && wildcard(b"*", b""));
    }

    #[test]
    fn zhang_closed_form_recovers_a_known_camera() {
        // Synthetic views of a plane: H = K [r1 r2 t] (Eq. B.8) for three tilted poses.
        let (fx, fy, cx, cy) = (530.0, 520.0, 320.0, 240.0);
        let k = nalgebra::Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0);
        let hs: Vec<[f64; 9]> = [(0.3, 0.1, 0.0), (-0.2, 0.35, 0.4), (0.1, -0.3, -0.5), (0.4, 0.4, 1.0)]
            .iter()
            .map(|&(a, b, c)| {
                let r = nalgebra::Rotation3::from_euler_angles(a, b, c);
                let t = nalgebra::Vector3::new(-0.1, 0.05, 0.8);
                let m = nalgebra::Matrix3::from_columns(&[r.matrix().column(0).into(), r.matrix().column(1).into(), t]);
                let h = k * m * 3.7; // any scale
                std::array::from_fn(|i| h[(i / 3, i % 3)])
            })
            .collect();
        let [efx, efy, ecx, ecy] = zhang_initial_intrinsics(&hs).unwrap();
        for (e, t) in [(efx, fx), (efy, fy), (ecx, cx), (ecy, cy)] {
            assert!((e - t).abs() < 1e-6 * t, "{e} vs {t}");
        }
        assert!(zhang_initial_intrinsics(&hs[..2]).is_none());
    }

    #[test]
    fn calibrates_the_opencv_sample_views() {
        let images = load_images(&[chessboard_dir()]).unwrap();
        assert_eq!(images.len(), 13);
        let board = Board::parse("9x6", 0.025).unwrap();
        let r = calibrate(&images, &board).unwrap();
        let c = &r.calibration;
        assert!(r.rms < 1.0, "RMS {}", r.rms);
        assert_eq!(r.per_view.len() + r.rejected.len(), 13);
        assert!(r.per_view.len() >= 10, "board found in {} views", r.per_view.len());
        assert!(r.per_view.iter().all(|(_, e)| *e < 1.5), "{:?}", r.per_view);
        // These OpenCV samples: fx ≈ fy ≈ 530-540 px, principal point near the centre.
        assert!((520.0..550.0).contains(&c.fx()) && (520.0..550.0).contains(&c.fy()), "fx {} fy {}", c.fx(), c.fy());
        assert!((c.fx() / c.fy() - 1.0).abs() < 0.02);
        assert!((c.cx() - 319.5).abs() < 30.0 && (c.cy() - 239.5).abs() < 30.0, "cx {} cy {}", c.cx(), c.cy());
        assert_eq!((c.image_width, c.image_height), (640, 480));
        assert_eq!(c.distortion.len(), 5);
        // Barrel lens (k1 < 0), as these views show.
        assert!(c.distortion[0] < 0.0, "{:?}", c.distortion);
        // The seed's closed form (no distortion, no refinement) lands within 10 %.
        let [zfx, zfy, ..] = r.closed_form.unwrap();
        assert!((zfx / c.fx() - 1.0).abs() < 0.1 && (zfy / c.fy() - 1.0).abs() < 0.1, "closed form {zfx} {zfy}");
        // The YAML OpenCV reads back.
        let y = c.to_opencv_yaml().unwrap();
        let back = CameraCalibration::from_opencv_yaml(&y).unwrap();
        assert_eq!(back.rms_reprojection_error, Some(r.rms));
        assert!((back.fx() - c.fx()).abs() < 1e-9);
    }

    #[test]
    fn no_chessboard_is_a_clear_error() {
        // Views of the tree video: a real scene with no chessboard in it.
        let v = crate::source::VideoSource::open(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/tree.avi")), PixelFormat::Gray8).unwrap();
        let images: Vec<(String, Image)> = v.step_by(10).take(4).map(|f| f.unwrap()).map(|f| (format!("tree{}", f.index), f.image)).collect();
        let board = Board::parse("9x6", 0.025).unwrap();
        let e = calibrate(&images, &board).unwrap_err();
        assert_eq!(e.to_string(), "no 9x6 chessboard found in any of the 4 images (check --board: it counts inner corners, not squares)");
        // Only two good views: too few.
        let all = load_images(&[format!("{}/left0?.jpg", chessboard_dir())]).unwrap();
        assert_eq!(all.len(), 9);
        let two: Vec<_> = all.into_iter().filter(|(n, _)| n.ends_with("left01.jpg") || n.ends_with("left02.jpg")).collect();
        assert!(matches!(calibrate(&two, &board), Err(CalibrationError::TooFewViews { found: 2, tried: 2 })));
        // A wrong board size finds nothing.
        assert!(matches!(calibrate(&two, &Board::parse("10x7", 0.03).unwrap()), Err(CalibrationError::NoChessboard { tried: 2, .. })));
        let empty = std::env::temp_dir().join(format!("vnav-calib-empty-{}", std::process::id()));
        std::fs::create_dir_all(&empty).unwrap();
        let e = load_images(&[empty.display().to_string()]).unwrap_err();
        assert_eq!(e.to_string(), format!("no images to calibrate from in {}", empty.display()));
        std::fs::remove_dir_all(&empty).unwrap();
    }
}
