//! `vnav features <image-folder> [--out DIR]`: the feature study of the
//! seed's Sec. 3.3 (Tables 3.1-3.6) on any folder of images.
//!
//! Methods: SIFT (OpenCV detector + descriptor), SIFT-FREAK (OpenCV SIFT
//! keypoints, vnav-vo's FREAK), ORB, AKAZE, BRISK. SURF / SURF-FREAK need
//! OpenCV's contrib `xfeatures2d`, which Debian's build (and so the
//! workspace's bindings) lacks: they are reported absent.
//!
//! Transformations (each with its known homography H, reference → transformed):
//! Gaussian noise σ² = 0.1, salt-and-pepper 20 %, speckle σ² = 0.04 (the
//! MATLAB `imnoise` definitions the seed used, on the [0, 1] scale; H = I),
//! rotation 15° and 30° about the centre (black border), scale 50 %.
//!
//! Figures per method and transformation (averaged over the images):
//! features per frame, time per frame (detection + description, ms), time
//! per feature t_f = T/N (Eq. 3.3), % matched = symmetric ratio-test
//! matches (Eq. 3.5, 0.8) / reference features, % correct = matches whose
//! transferred reference point lands within 3 px, average detection error =
//! mean ‖H·x_ref − x_t‖ over the matches (px; false positives make it
//! large), and the feature-count deviation τ = (1/N) Σ (x_o − x_t)/x_o
//! (Eq. 3.4) over the N images.
//!
//! `--max-side PX` shrinks every image whose longer side exceeds PX (area
//! interpolation) before the study. Large images are slow here because
//! the matching is brute force (Eq. 3.5 with kNN both ways), so its cost
//! grows with the square of the keypoint count, i.e. the fourth power of
//! the side: SIFT found ≈ 4 200 keypoints per 512×512 texture, and a
//! 1469×1274 satellite map has 7× the pixels, so (by that density) ≈ 7× the
//! keypoints and ≈ 50× the matching time per transformation.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use nalgebra::Matrix3;
use opencv::core::{DMatch, KeyPoint, Mat, Point2f, Ptr, Scalar, Size, Vector};
use opencv::features2d::{AKAZE, BFMatcher, BRISK, Feature2DTrait, ORB, SIFT};
use opencv::prelude::*;
use opencv::{core, imgcodecs, imgproc};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use vnav_vo::freak::{Freak, Keypoint};
use vnav_vo::{GrayImage, features::dedupe};

pub const METHODS: [&str; 5] = ["SIFT", "SIFT-FREAK", "ORB", "AKAZE", "BRISK"];
pub const TRANSFORMS: [&str; 6] = ["gaussian", "salt_pepper", "speckle", "rot15", "rot30", "scale50"];
/// Distance ratio of Eq. 3.5 (vnav-vo's measured default).
const RATIO: f32 = 0.8;
/// A match is correct when H·x_ref lands within this of x_t (px).
const CORRECT_PX: f64 = 3.0;

/// Figures of one method on one transformation (averages over images).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Cell {
    pub method: String,
    pub transform: String,
    pub images: usize,
    pub ref_features: f64,
    pub features: f64,
    pub ref_ms: f64,
    pub frame_ms: f64,
    pub feature_ms: f64,
    pub matched_pct: f64,
    pub correct_pct: f64,
    pub detection_error_px: f64,
    pub tau: f64,
}

struct Detected {
    pts: Vec<Point2f>,
    desc: Mat,
    binary: bool,
    ms: f64,
}

fn detect(method: &str, img: &Mat, freak: &Freak) -> Result<Detected> {
    let t0 = Instant::now();
    let mut kps = Vector::<KeyPoint>::new();
    let mut desc = Mat::default();
    let binary = method != "SIFT";
    match method {
        "SIFT" => {
            let mut s = SIFT::create_def()?;
            s.detect_and_compute(img, &core::no_array(), &mut kps, &mut desc, false)?;
        }
        "SIFT-FREAK" => {
            let mut s = SIFT::create_def()?;
            s.detect(img, &mut kps, &core::no_array())?;
            let mut k: Vec<Keypoint> = kps
                .iter()
                .map(|k| Keypoint { x: k.pt().x, y: k.pt().y, size: k.size(), angle: k.angle().to_radians(), response: k.response() })
                .collect();
            k.sort_by(|a, b| b.response.total_cmp(&a.response));
            let mut k = dedupe(k);
            let data = img.data_bytes()?;
            let g = GrayImage::packed(data, img.cols() as usize, img.rows() as usize)?;
            let (idx, d) = freak.compute(&g, &mut k);
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let pts = idx.iter().map(|&i| Point2f::new(k[i].x, k[i].y)).collect();
            let rows: Vec<&[u8]> = d.iter().map(|r| r.as_slice()).collect();
            let desc = if rows.is_empty() { Mat::default() } else { Mat::from_slice_2d(&rows)? };
            return Ok(Detected { pts, desc, binary: true, ms });
        }
        "ORB" => {
            let mut o: Ptr<ORB> = ORB::create(5000, 1.2, 8, 31, 0, 2, opencv::features2d::ORB_ScoreType::HARRIS_SCORE, 31, 20)?;
            o.detect_and_compute(img, &core::no_array(), &mut kps, &mut desc, false)?;
        }
        "AKAZE" => {
            let mut a = AKAZE::create_def()?;
            a.detect_and_compute(img, &core::no_array(), &mut kps, &mut desc, false)?;
        }
        "BRISK" => {
            let mut b = BRISK::create_def()?;
            b.detect_and_compute(img, &core::no_array(), &mut kps, &mut desc, false)?;
        }
        m => bail!("unknown method {m}"),
    }
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    Ok(Detected { pts: kps.iter().map(|k| k.pt()).collect(), desc, binary, ms })
}

/// Symmetric kNN matching with the distance-ratio filter (Eq. 3.5):
/// (query index, train index) of mutual best matches passing the ratio.
fn match_symmetric(a: &Mat, b: &Mat, binary: bool) -> Result<Vec<(usize, usize)>> {
    if a.rows() < 2 || b.rows() < 2 {
        return Ok(Vec::new());
    }
    let m = BFMatcher::create(if binary { core::NORM_HAMMING } else { core::NORM_L2 }, false)?;
    let knn = |q: &Mat, t: &Mat| -> Result<Vec<Option<usize>>> {
        let mut out = Vector::<Vector<DMatch>>::new();
        m.knn_train_match(q, t, &mut out, 2, &core::no_array(), false)?;
        Ok(out
            .iter()
            .map(|v| {
                if v.len() < 2 {
                    return None;
                }
                let (m0, m1) = (v.get(0).ok()?, v.get(1).ok()?);
                (m0.distance < RATIO * m1.distance).then_some(m0.train_idx as usize)
            })
            .collect())
    };
    let ab = knn(a, b)?;
    let ba = knn(b, a)?;
    Ok(ab.iter().enumerate().filter_map(|(i, j)| j.filter(|&j| ba.get(j).copied().flatten() == Some(i)).map(|j| (i, j))).collect())
}

/// Applies transformation `t` to `img`: the image and H (reference → it).
pub fn transform(img: &Mat, t: &str, seed: u64) -> Result<(Mat, Matrix3<f64>)> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = img.try_clone()?;
    let id = Matrix3::identity();
    match t {
        "gaussian" => {
            let n = Normal::new(0.0, 0.1f64.sqrt() * 255.0)?;
            for p in out.data_bytes_mut()? {
                *p = (*p as f64 + n.sample(&mut rng)).round().clamp(0.0, 255.0) as u8;
            }
            Ok((out, id))
        }
        "salt_pepper" => {
            for p in out.data_bytes_mut()? {
                if rng.random::<f64>() < 0.2 {
                    *p = if rng.random::<bool>() { 255 } else { 0 };
                }
            }
            Ok((out, id))
        }
        "speckle" => {
            // imnoise 'speckle': J = I + n·I, n uniform, zero mean, variance 0.04.
            let a = (3.0f64 * 0.04).sqrt();
            for p in out.data_bytes_mut()? {
                let n = rng.random_range(-a..a);
                *p = (*p as f64 * (1.0 + n)).round().clamp(0.0, 255.0) as u8;
            }
            Ok((out, id))
        }
        "rot15" | "rot30" => {
            let deg = if t == "rot15" { 15.0 } else { 30.0 };
            let c = Point2f::new((img.cols() as f32 - 1.0) / 2.0, (img.rows() as f32 - 1.0) / 2.0);
            let r = imgproc::get_rotation_matrix_2d(c, deg, 1.0)?;
            imgproc::warp_affine(img, &mut out, &r, img.size()?, imgproc::INTER_LINEAR, core::BORDER_CONSTANT, Scalar::all(0.0))?;
            let g = |i, j| -> Result<f64> { Ok(*r.at_2d::<f64>(i, j)?) };
            Ok((out, Matrix3::new(g(0, 0)?, g(0, 1)?, g(0, 2)?, g(1, 0)?, g(1, 1)?, g(1, 2)?, 0.0, 0.0, 1.0)))
        }
        "scale50" => {
            let sz = Size::new((img.cols() as f64 * 0.5).round() as i32, (img.rows() as f64 * 0.5).round() as i32);
            imgproc::resize(img, &mut out, sz, 0.0, 0.0, imgproc::INTER_AREA)?;
            let (sx, sy) = (sz.width as f64 / img.cols() as f64, sz.height as f64 / img.rows() as f64);
            // Pixel centres: x' = (x + 0.5)·s − 0.5.
            Ok((out, Matrix3::new(sx, 0.0, 0.5 * sx - 0.5, 0.0, sy, 0.5 * sy - 0.5, 0.0, 0.0, 1.0)))
        }
        _ => bail!("unknown transformation {t}"),
    }
}

fn apply(h: &Matrix3<f64>, p: Point2f) -> (f64, f64) {
    let v = h * nalgebra::Vector3::new(p.x as f64, p.y as f64, 1.0);
    (v.x / v.z, v.y / v.z)
}

/// Images of a folder (png, jpg, jpeg, pgm, ppm, bmp, tif), sorted.
pub fn list_images(folder: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(folder)
        .with_context(|| format!("cannot read {}", folder.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().and_then(|e| e.to_str()).is_some_and(|e| ["png", "jpg", "jpeg", "pgm", "ppm", "bmp", "tif", "tiff"].contains(&e.to_ascii_lowercase().as_str())))
        .collect();
    v.sort();
    if v.is_empty() {
        bail!("no images in {}", folder.display());
    }
    Ok(v)
}

/// Reads `path` as grey, shrunk (area interpolation) so its longer side is
/// at most `max_side` when given.
pub fn load_gray(path: &Path, max_side: Option<u32>) -> Result<Mat> {
    let img = imgcodecs::imread(&*path.to_string_lossy(), imgcodecs::IMREAD_GRAYSCALE)?;
    if img.empty() {
        bail!("cannot decode {}", path.display());
    }
    let side = img.cols().max(img.rows());
    let img = match max_side {
        Some(0) => bail!("--max-side must be > 0"),
        Some(m) if side > m as i32 => {
            let s = m as f64 / side as f64;
            let sz = Size::new(((img.cols() as f64 * s).round() as i32).max(1), ((img.rows() as f64 * s).round() as i32).max(1));
            let mut out = Mat::default();
            imgproc::resize(&img, &mut out, sz, 0.0, 0.0, imgproc::INTER_AREA)?;
            out
        }
        _ => img,
    };
    Ok(if img.is_continuous() { img } else { img.try_clone()? })
}

/// Runs the study over `images` (each shrunk to `max_side`, see [`load_gray`]).
pub fn study(images: &[PathBuf], max_side: Option<u32>, progress: bool) -> Result<Vec<Cell>> {
    let freak = Freak::new();
    let bar = if progress { indicatif::ProgressBar::new((images.len() * METHODS.len() * (TRANSFORMS.len() + 1)) as u64) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} {msg} ({eta})").unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()));
    let mut acc: Vec<Cell> = Vec::new();
    for m in METHODS {
        for t in std::iter::once("reference").chain(TRANSFORMS) {
            acc.push(Cell { method: m.into(), transform: t.into(), ..Default::default() });
        }
    }
    for (ii, path) in images.iter().enumerate() {
        let img = load_gray(path, max_side)?;
        let transformed: Vec<(Mat, Matrix3<f64>)> = TRANSFORMS.iter().enumerate().map(|(k, t)| transform(&img, t, 1000 * ii as u64 + k as u64)).collect::<Result<_>>()?;
        for (mi, m) in METHODS.iter().enumerate() {
            bar.set_message(format!("{} {m}", path.file_name().unwrap_or_default().to_string_lossy()));
            let r = detect(m, &img, &freak)?;
            let base = mi * (TRANSFORMS.len() + 1);
            let nref = r.pts.len() as f64;
            {
                let c = &mut acc[base];
                c.images += 1;
                c.ref_features += nref;
                c.features += nref;
                c.ref_ms += r.ms;
                c.frame_ms += r.ms;
                c.feature_ms += if nref > 0.0 { r.ms / nref } else { 0.0 };
            }
            bar.inc(1);
            for (ti, (timg, h)) in transformed.iter().enumerate() {
                let d = detect(m, timg, &freak)?;
                let matches = match_symmetric(&r.desc, &d.desc, r.binary)?;
                let (mut err, mut correct) = (0.0, 0usize);
                for &(i, j) in &matches {
                    let (x, y) = apply(h, r.pts[i]);
                    let e = ((x - d.pts[j].x as f64).powi(2) + (y - d.pts[j].y as f64).powi(2)).sqrt();
                    err += e;
                    if e <= CORRECT_PX {
                        correct += 1;
                    }
                }
                let n = d.pts.len() as f64;
                let c = &mut acc[base + 1 + ti];
                c.images += 1;
                c.ref_features += nref;
                c.features += n;
                c.ref_ms += r.ms;
                c.frame_ms += d.ms;
                c.feature_ms += if n > 0.0 { d.ms / n } else { 0.0 };
                c.matched_pct += if nref > 0.0 { 100.0 * matches.len() as f64 / nref } else { 0.0 };
                c.correct_pct += if matches.is_empty() { 0.0 } else { 100.0 * correct as f64 / matches.len() as f64 };
                c.detection_error_px += if matches.is_empty() { 0.0 } else { err / matches.len() as f64 };
                // Eq. 3.4 term of this image.
                c.tau += if nref > 0.0 { (nref - n) / nref } else { 0.0 };
                bar.inc(1);
            }
        }
    }
    bar.finish_and_clear();
    for c in &mut acc {
        let n = c.images.max(1) as f64;
        c.ref_features /= n;
        c.features /= n;
        c.ref_ms /= n;
        c.frame_ms /= n;
        c.feature_ms /= n;
        c.matched_pct /= n;
        c.correct_pct /= n;
        c.detection_error_px /= n;
        c.tau /= n;
        if c.transform == "reference" {
            c.matched_pct = 100.0;
            c.correct_pct = 100.0;
        }
    }
    Ok(acc)
}

pub fn markdown(cells: &[Cell], images: usize, max_side: Option<u32>) -> String {
    let size = max_side.map_or(String::new(), |m| format!(", longer side shrunk to ≤ {m} px"));
    let mut s = format!(
        "# Feature study (seed Sec. 3.3) — {images} image(s){size}\n\nSURF / SURF-FREAK: absent (OpenCV built without xfeatures2d).\n\n\
         | method | transform | features | time/frame ms | time/feature ms | matched % | correct % | det. error px | τ |\n|---|---|---|---|---|---|---|---|---|\n"
    );
    for c in cells {
        s.push_str(&format!(
            "| {} | {} | {:.0} | {:.1} | {:.4} | {:.1} | {:.1} | {:.2} | {:+.3} |\n",
            c.method, c.transform, c.features, c.frame_ms, c.feature_ms, c.matched_pct, c.correct_pct, c.detection_error_px, c.tau
        ));
    }
    s
}

fn write_csv(cells: &[Cell], path: &Path) -> Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    for c in cells {
        w.serialize(c)?;
    }
    w.flush()?;
    Ok(())
}

fn plot(cells: &[Cell], path: &Path) -> Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(500);
    let colours = [RED, BLUE, GREEN, MAGENTA, BLACK];
    for (area, title, get, ymax) in [
        (&left, "correct matches (% of matches)", (|c: &Cell| c.correct_pct) as fn(&Cell) -> f64, 100.0),
        (&right, "time per frame (ms)", (|c: &Cell| c.frame_ms) as fn(&Cell) -> f64, cells.iter().map(|c| c.frame_ms).fold(1.0, f64::max) * 1.1),
    ] {
        let mut ch = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(0f64..(TRANSFORMS.len() as f64 + 0.5), 0f64..ymax)?;
        ch.configure_mesh()
            .x_labels(TRANSFORMS.len() + 1)
            .x_label_formatter(&|x| {
                let i = x.round() as usize;
                if i == 0 { "ref".into() } else { TRANSFORMS.get(i - 1).map(|s| s.to_string()).unwrap_or_default() }
            })
            .draw()?;
        for (mi, m) in METHODS.iter().enumerate() {
            let col = colours[mi % colours.len()];
            let pts: Vec<(f64, f64)> = cells.iter().filter(|c| c.method == *m).enumerate().map(|(i, c)| (i as f64, get(c))).collect();
            ch.draw_series(LineSeries::new(pts.clone(), col))?.label(*m).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], col));
            ch.draw_series(pts.iter().map(|p| Circle::new(*p, 3, col.filled())))?;
        }
        ch.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    }
    root.present()?;
    Ok(())
}

/// `vnav features`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Folder of images.
    pub folder: PathBuf,
    /// Output folder for features.{md,csv,svg} (default: current folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Shrink images whose longer side exceeds this many pixels (brute-force matching grows with the square of the keypoint count).
    #[arg(long)]
    pub max_side: Option<u32>,
}

pub fn main(a: &Args) -> Result<()> {
    run(&a.folder, a.out.as_deref(), a.max_side)
}

/// The `vnav features` command.
pub fn run(folder: &Path, out: Option<&Path>, max_side: Option<u32>) -> Result<()> {
    opencv::core::set_num_threads(1)?;
    let images = list_images(folder)?;
    let cells = study(&images, max_side, true)?;
    let md = markdown(&cells, images.len(), max_side);
    println!("{md}");
    let dir = out.map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
    std::fs::create_dir_all(&dir)?;
    std::fs::write(dir.join("features.md"), &md)?;
    write_csv(&cells, &dir.join("features.csv"))?;
    plot(&cells, &dir.join("features.svg"))?;
    println!("wrote {}/features.{{md,csv,svg}}", dir.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker() -> Mat {
        // A textured synthetic image: blobs of random size and grey.
        let mut m = Mat::new_rows_cols_with_default(240, 320, core::CV_8UC1, Scalar::all(90.0)).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..150 {
            let c = opencv::core::Point::new(rng.random_range(0..320), rng.random_range(0..240));
            imgproc::circle(&mut m, c, rng.random_range(2..12), Scalar::all(rng.random_range(0..255) as f64), -1, imgproc::LINE_AA, 0).unwrap();
        }
        m
    }

    #[test]
    fn transformations_have_the_stated_statistics_and_homographies() {
        let img = Mat::new_rows_cols_with_default(200, 200, core::CV_8UC1, Scalar::all(128.0)).unwrap();
        let (sp, h) = transform(&img, "salt_pepper", 1).unwrap();
        assert_eq!(h, Matrix3::identity());
        let d = sp.data_bytes().unwrap();
        let frac = d.iter().filter(|&&p| p == 0 || p == 255).count() as f64 / d.len() as f64;
        assert!((frac - 0.2).abs() < 0.01, "{frac}");
        let (g, _) = transform(&img, "gaussian", 1).unwrap();
        let var = g.data_bytes().unwrap().iter().map(|&p| (p as f64 / 255.0 - 128.0 / 255.0).powi(2)).sum::<f64>() / 40000.0;
        // σ² = 0.1 before clipping to [0, 1]; clipping at ±0.5 removes a little.
        assert!(var > 0.07 && var < 0.1, "{var}");
        let (_, h) = transform(&img, "scale50", 1).unwrap();
        assert_eq!(apply(&h, Point2f::new(199.5, 199.5)), (99.5, 99.5));
        let (_, h) = transform(&img, "rot30", 1).unwrap();
        let (x, y) = apply(&h, Point2f::new(99.5, 99.5));
        assert!((x - 99.5).abs() < 1e-9 && (y - 99.5).abs() < 1e-9, "centre fixed");
    }

    #[test]
    fn max_side_shrinks_only_larger_images() {
        let dir = std::env::temp_dir().join(format!("vnav-features-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.png");
        imgcodecs::imwrite(&*p.to_string_lossy(), &checker(), &Vector::new()).unwrap();
        let size = |m: Option<u32>| load_gray(&p, m).map(|i| (i.cols(), i.rows()));
        assert_eq!(size(None).unwrap(), (320, 240));
        assert_eq!(size(Some(160)).unwrap(), (160, 120));
        assert_eq!(size(Some(512)).unwrap(), (320, 240));
        assert!(size(Some(0)).is_err());
        assert!(load_gray(&dir.join("missing.png"), None).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn sift_freak_matches_a_rotated_image_correctly() {
        let img = checker();
        let cells = {
            let freak = Freak::new();
            let r = detect("SIFT-FREAK", &img, &freak).unwrap();
            let (t, h) = transform(&img, "rot15", 0).unwrap();
            let d = detect("SIFT-FREAK", &t, &freak).unwrap();
            let m = match_symmetric(&r.desc, &d.desc, true).unwrap();
            let correct = m.iter().filter(|&&(i, j)| {
                let (x, y) = apply(&h, r.pts[i]);
                ((x - d.pts[j].x as f64).powi(2) + (y - d.pts[j].y as f64).powi(2)).sqrt() < CORRECT_PX
            });
            (r.pts.len(), m.len(), correct.count())
        };
        assert!(cells.1 > cells.0 / 4, "{cells:?}");
        assert!(cells.2 as f64 > 0.9 * cells.1 as f64, "{cells:?}");
    }
}
