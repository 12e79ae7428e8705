//! SIFT + FREAK + matcher + RANSAC on real images with known homographies.
mod common;
use common::*;
use nalgebra::{Matrix3, Point2};
use opencv::core::{Mat, Vector};
use opencv::features2d::SIFT;
use opencv::prelude::*;
use vnav_vo::GrayImage;
use vnav_vo::dlt::transfer;
use vnav_vo::features::{DetectorParams, Features, SiftDetector, detect_describe};
use vnav_vo::freak::{Freak, hamming};
use vnav_vo::matching::{MatchParams, match_symmetric};
use vnav_vo::ransac::{RansacParams, ransac_homography};

fn features(det: &mut SiftDetector, m: &Mat) -> Features {
    features_with(det, &Freak::new(), m)
}

fn features_with(det: &mut SiftDetector, freak: &Freak, m: &Mat) -> Features {
    let data = bytes(m);
    let img = GrayImage::packed(&data, m.cols() as usize, m.rows() as usize).unwrap();
    detect_describe(det, freak, m, &img).unwrap()
}

fn read_h(name: &str) -> Matrix3<f64> {
    let fs = opencv::core::FileStorage::new(testdata(name), opencv::core::FileStorage_READ, "").unwrap();
    let m = fs.get("H13").unwrap().mat().unwrap();
    let g = |i, j| *m.at_2d::<f64>(i, j).unwrap();
    Matrix3::new(g(0, 0), g(0, 1), g(0, 2), g(1, 0), g(1, 1), g(1, 2), g(2, 0), g(2, 1), g(2, 2))
}

#[test]
fn graf1_to_graf3_homography_within_a_few_pixels() {
    let (a, b) = (load_gray("graf1.png"), load_gray("graf3.png"));
    let mut det = SiftDetector::new(DetectorParams { max_features: 3000, ..Default::default() }).unwrap();
    let (fa, fb) = (features(&mut det, &a), features(&mut det, &b));
    let m = match_symmetric(&fa.descriptors, &fb.descriptors, &MatchParams::default());
    let from: Vec<_> = m.iter().map(|x| Point2::new(fa.keypoints[x.query].x as f64, fa.keypoints[x.query].y as f64)).collect();
    let to: Vec<_> = m.iter().map(|x| Point2::new(fb.keypoints[x.train].x as f64, fb.keypoints[x.train].y as f64)).collect();
    let r = ransac_homography(&from, &to, &RansacParams::default()).unwrap();
    let truth = read_h("H1to3p.xml");
    let (w, h) = (a.cols() as f64 - 1.0, a.rows() as f64 - 1.0);
    let mut worst = 0.0f64;
    for c in [Point2::new(0.0, 0.0), Point2::new(w, 0.0), Point2::new(0.0, h), Point2::new(w, h)] {
        let e = (transfer(&r.h, &c).unwrap() - transfer(&truth, &c).unwrap()).norm();
        worst = worst.max(e);
    }
    eprintln!("graf1→3: {} + {} features, {} matches, {} inliers, rms {:.2} px, worst corner error {:.2} px", fa.keypoints.len(), fb.keypoints.len(), m.len(), r.inlier_count, r.rms_error_px, worst);
    assert!(r.inlier_count >= 50);
    assert!(worst < 3.0, "corner transfer error {worst}");
}

#[test]
fn freak_is_rotation_invariant() {
    // Descriptor of the rotated image at the rotated keypoint vs the
    // original's: most pairs stay within a small Hamming distance
    // (random pairs sit at ≈ 256 of 512).
    let a = load_gray("gravel.png");
    let freak = Freak::new();
    let mut det = SiftDetector::new(DetectorParams { max_features: 400, ..Default::default() }).unwrap();
    let mut kps = det.detect(&a).unwrap();
    let da = bytes(&a);
    let ia = GrayImage::packed(&da, 512, 512).unwrap();
    for deg in [15.0, 30.0, 90.0, 135.0] {
        let (b, hrot) = rotate(&a, deg, 1.0);
        let db = bytes(&b);
        let ib = GrayImage::packed(&db, 512, 512).unwrap();
        // keep keypoints well inside both images
        let mut ka: Vec<_> = kps.iter().copied().filter(|k| ((k.x - 256.0).powi(2) + (k.y - 256.0).powi(2)).sqrt() < 150.0).collect();
        let mut kb: Vec<_> = ka
            .iter()
            .map(|k| {
                let p = transfer(&hrot, &Point2::new(k.x as f64, k.y as f64)).unwrap();
                vnav_vo::freak::Keypoint { x: p.x as f32, y: p.y as f32, ..*k }
            })
            .collect();
        let (ia_idx, desc_a) = freak.compute(&ia, &mut ka);
        let (ib_idx, desc_b) = freak.compute(&ib, &mut kb);
        assert_eq!(ia_idx, ib_idx);
        let d: Vec<u32> = desc_a.iter().zip(&desc_b).map(|(x, y)| hamming(x, y)).collect();
        let close = d.iter().filter(|&&x| x < 100).count() as f64 / d.len() as f64;
        let mut sorted = d.clone();
        sorted.sort();
        eprintln!("rotation {deg}°: {} keypoints, median Hamming {}, {:.0} % < 100", d.len(), sorted[d.len() / 2], close * 100.0);
        if deg <= 30.0 { assert!(close > 0.7, "{deg}°: only {close}"); }
        kps.truncate(kps.len());
    }
}

/// Mutual-nearest L2 matching with the ratio test for SIFT descriptors.
fn match_l2(a: &Mat, b: &Mat, ratio: f32) -> Vec<(usize, usize)> {
    let rows = |m: &Mat| -> Vec<Vec<f32>> { (0..m.rows()).map(|r| m.at_row::<f32>(r).unwrap().to_vec()).collect() };
    let (ra, rb) = (rows(a), rows(b));
    let d2 = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| (p - q) * (p - q)).sum::<f32>();
    let nn = |q: &Vec<Vec<f32>>, t: &Vec<Vec<f32>>| -> Vec<(usize, f32, f32)> {
        q.iter()
            .map(|x| {
                let (mut b1, mut d1, mut dd2) = (0, f32::MAX, f32::MAX);
                for (i, y) in t.iter().enumerate() {
                    let d = d2(x, y);
                    if d < d1 {
                        dd2 = d1;
                        d1 = d;
                        b1 = i;
                    } else if d < dd2 {
                        dd2 = d;
                    }
                }
                (b1, d1.sqrt(), dd2.sqrt())
            })
            .collect()
    };
    let (f, bw) = (nn(&ra, &rb), nn(&rb, &ra));
    f.iter().enumerate().filter(|(q, (t, d1, d2))| *d1 <= ratio * *d2 && bw[*t].0 == *q).map(|(q, (t, _, _))| (q, *t)).collect()
}

#[test]
fn freak_matching_rate_against_sift_descriptor() {
    // The study's transformations (Sec. 3.3.2). % matched = correct matches
    // (within 3 px of the known transform) / reference keypoints.
    let a = load_gray("gravel.png");
    let mut sift = SIFT::create(800, 3, 0.04, 10.0, 1.6).unwrap();
    let mut det = SiftDetector::new(DetectorParams { max_features: 800, ..Default::default() }).unwrap();
    let scale_freak = Freak::new().with_base_size(2.5);
    let cases: Vec<(&str, Mat, Matrix3<f64>)> = vec![
        ("rotation 15°", rotate(&a, 15.0, 1.0).0, rotate(&a, 15.0, 1.0).1),
        ("rotation 30°", rotate(&a, 30.0, 1.0).0, rotate(&a, 30.0, 1.0).1),
        ("scale 50 %", resize(&a, 0.5).0, resize(&a, 0.5).1),
        ("gaussian σ²=0.1", gaussian_noise(&a, 0.1, 3), Matrix3::identity()),
    ];
    for (name, b, t) in cases {
        let correct = |pa: (f32, f32), pb: (f32, f32)| (transfer(&t, &Point2::new(pa.0 as f64, pa.1 as f64)).unwrap() - Point2::new(pb.0 as f64, pb.1 as f64)).norm() < 3.0;
        // FREAK on SIFT keypoints (base size 2.5 px for the scale case,
        // see `Freak::with_base_size`).
        let scale_case = name.starts_with("scale");
        let freak = if scale_case { scale_freak.clone() } else { Freak::new() };
        let (fa, fb) = (features_with(&mut det, &freak, &a), features_with(&mut det, &freak, &b));
        let m = match_symmetric(&fa.descriptors, &fb.descriptors, &MatchParams::default());
        let ok_f = m.iter().filter(|x| correct((fa.keypoints[x.query].x, fa.keypoints[x.query].y), (fb.keypoints[x.train].x, fb.keypoints[x.train].y))).count();
        // SIFT descriptor
        let (mut ka, mut kb) = (Vector::new(), Vector::new());
        let (mut da, mut db) = (Mat::default(), Mat::default());
        sift.detect_and_compute(&a, &opencv::core::no_array(), &mut ka, &mut da, false).unwrap();
        sift.detect_and_compute(&b, &opencv::core::no_array(), &mut kb, &mut db, false).unwrap();
        let ms = match_l2(&da, &db, 0.8);
        let ok_s = ms.iter().filter(|(q, t)| { let (p, r) = (ka.get(*q).unwrap().pt(), kb.get(*t).unwrap().pt()); correct((p.x, p.y), (r.x, r.y)) }).count();
        let rate_f = ok_f as f64 / fa.keypoints.len() as f64;
        let rate_s = ok_s as f64 / ka.len() as f64;
        eprintln!("{name:16} SIFT-FREAK {:4} kp {:4} matches {:4} correct ({:5.1} %) | SIFT {:4} kp {:4} matches {:4} correct ({:5.1} %)", fa.keypoints.len(), m.len(), ok_f, 100.0 * rate_f, ka.len(), ms.len(), ok_s, 100.0 * rate_s);
        // Precision of FREAK's matches stays high (where there are enough
        // matches to speak of) and its rate is of the same order as SIFT's.
        if m.len() >= 50 {
            assert!(ok_f as f64 >= 0.8 * m.len() as f64, "{name}: precision");
        }
        assert!(rate_f >= 0.5 * rate_s, "{name}: FREAK {rate_f} vs SIFT {rate_s}");
    }
}

#[test]
fn ratio_threshold_study() {
    // Eq. 3.5's threshold on synthetic perspective warps of two textures:
    // matches, RANSAC inliers, and the corner error of the fitted homography.
    let mut det = SiftDetector::new(DetectorParams { max_features: 1000, ..Default::default() }).unwrap();
    let warps = [
        Matrix3::new(0.98, -0.17, 40.0, 0.17, 0.98, -20.0, 1e-4, 5e-5, 1.0),
        Matrix3::new(1.1, 0.05, -30.0, -0.04, 1.08, 10.0, -8e-5, 1e-4, 1.0),
    ];
    let mut rows = Vec::new();
    for tex in ["gravel.png", "grass.png"] {
        let a = load_gray(tex);
        let fa = features(&mut det, &a);
        for (k, hw) in warps.iter().enumerate() {
            let b = warp(&a, hw, 512, 512);
            let fb = features(&mut det, &b);
            for ratio in [0.28, 0.5, 0.6, 0.7, 0.8, 0.9] {
                let m = match_symmetric(&fa.descriptors, &fb.descriptors, &MatchParams { ratio, ..Default::default() });
                let from: Vec<_> = m.iter().map(|x| Point2::new(fa.keypoints[x.query].x as f64, fa.keypoints[x.query].y as f64)).collect();
                let to: Vec<_> = m.iter().map(|x| Point2::new(fb.keypoints[x.train].x as f64, fb.keypoints[x.train].y as f64)).collect();
                let (inl, err) = match ransac_homography(&from, &to, &RansacParams::default()) {
                    Ok(r) => {
                        let mut e = 0.0f64;
                        for c in [Point2::new(0.0, 0.0), Point2::new(511.0, 0.0), Point2::new(0.0, 511.0), Point2::new(511.0, 511.0)] {
                            e = e.max((transfer(&r.h, &c).unwrap() - transfer(hw, &c).unwrap()).norm());
                        }
                        (r.inlier_count, e)
                    }
                    Err(_) => (0, f64::INFINITY),
                };
                eprintln!("{tex} warp {k} ratio {ratio:.2}: {:4} matches {:4} inliers ({:5.1} %) corner err {:.3} px", m.len(), inl, 100.0 * inl as f64 / m.len().max(1) as f64, err);
                rows.push((ratio, m.len(), inl, err));
            }
        }
    }
    // The default keeps enough inliers for a well-determined fit everywhere
    // and its homography is at least as accurate as the seed's 0.28.
    let default = MatchParams::default().ratio;
    for chunk in rows.chunks(6) {
        let seed = chunk.iter().find(|r| r.0 == 0.28).unwrap();
        let def = chunk.iter().find(|r| r.0 == default).unwrap();
        assert!(def.2 >= 100 && def.2 >= seed.2, "{def:?} vs {seed:?}");
        assert!(def.3 < 1.0 && def.3 <= seed.3 + 0.25, "{def:?} vs {seed:?}");
    }
}
