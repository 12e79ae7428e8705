//! Timing of the configurations on a synthetic 640×480 flight (release):
//! `cargo test -p vnav-vo --release --test bench -- --ignored --nocapture`.
mod common;
use common::*;
use nalgebra::Vector3;
use std::time::Instant;
use vnav_vo::homography::{Mounting, VehiclePose, world_to_frame_homography};
use vnav_vo::{AuxMeasurements, CameraModel, Euler, GrayImage, VisualOdometry, VoConfig, VoStatus};

fn truth(i: usize, n: usize) -> (Vector3<f64>, Euler) {
    // 30 Hz, ~1.2 m/s: an L-shaped leg north then east at 2-2.4 m with a
    // 40° yaw change and ±3° roll/pitch oscillation.
    let s = i as f64 / (n - 1) as f64;
    let (x, y) = if s < 0.5 { (6.0 * s, 0.0) } else { (3.0, 6.0 * (s - 0.5)) };
    let p = Vector3::new(x, y, -(2.0 + 0.4 * s));
    let e = Euler::new(0.05 * (9.0 * s).sin(), -0.05 * (7.0 * s).sin(), 40f64.to_radians() * s);
    (p, e)
}

#[test]
#[ignore]
fn bench_configs() {
    for (w, h, noise) in [(640i32, 480i32, 0.0), (640, 480, 0.0006), (320, 240, 0.0)] {
        let cam = CameraModel::from_hfov(w as u32, h as u32, 64f64.to_radians()).unwrap();
        let scene = Scene::new("gravel.png", 0.008);
        let n = 150;
        let frames: Vec<Vec<u8>> = (0..n)
            .map(|i| {
                let (p, e) = truth(i, n);
                let m = scene.render(&world_to_frame_homography(&cam.k(), &Mounting::default(), &VehiclePose::from_euler(p, &e)), w, h);
                // σ² = 0.0006 on [0, 1] ≈ σ 6 grey levels of sensor noise.
                bytes(&if noise > 0.0 { gaussian_noise(&m, noise, i as u64) } else { m })
            })
            .collect();
        let mut dist = 0.0;
        for i in 1..n {
            dist += (truth(i, n).0 - truth(i - 1, n).0).norm();
        }
        for (name, cfg, fused) in [("seed", VoConfig::seed(), false), ("keyframe", VoConfig::keyframe(), false), ("fused", VoConfig::fused(), true), ("fast", VoConfig::fast(), false), ("fast_sift", VoConfig::fast_sift(), false)] {
            let mut vo = VisualOdometry::new(VoConfig { initial_altitude_m: Some(2.0), ..cfg }, cam.clone()).unwrap();
            let mut times = Vec::new();
            let (mut sq, mut fin, mut bad, mut refs) = (0.0, 0.0, 0, 0);
            for (i, f) in frames.iter().enumerate() {
                let (p, e) = truth(i, n);
                let aux = if fused { AuxMeasurements { attitude: Some(e), altitude_m: Some(-p.z), on_ground: false } } else { AuxMeasurements::default() };
                let img = GrayImage::packed(f, w as usize, h as usize).unwrap();
                let t0 = Instant::now();
                let est = vo.process(&img, i as u64 * 33_333_333, &aux).unwrap();
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                if est.status != VoStatus::Ok {
                    bad += 1;
                }
                if est.new_reference {
                    refs += 1;
                }
                let err = (Vector3::from(est.position_ned) - p).norm();
                sq += err * err;
                fin = err;
            }
            let mut sorted = times[1..].to_vec();
            sorted.sort_by(f64::total_cmp);
            let pct = |q: f64| sorted[((sorted.len() - 1) as f64 * q).round() as usize];
            eprintln!(
                "{w}x{h} noise σ²={noise} {name:9}: frame ms p50 {:6.2} p99 {:6.2} max {:6.2} | ATE {:.4} m final {:.4} m ({:.2} % of {dist:.2} m) | not ok {bad} | references {refs}",
                pct(0.5), pct(0.99), sorted[sorted.len() - 1], (sq / n as f64).sqrt(), fin, 100.0 * fin / dist
            );
        }
    }
}

#[test]
#[ignore]
fn bench_stages() {
    use vnav_vo::features::{DetectorParams, SiftDetector, mat_from_gray};
    use vnav_vo::freak::Freak;
    use vnav_vo::tracking::{Pyramid, TrackerParams, track_points};
    let (w, h) = (640i32, 480i32);
    let cam = CameraModel::from_hfov(w as u32, h as u32, 64f64.to_radians()).unwrap();
    let scene = Scene::new("gravel.png", 0.008);
    let fr = |i: usize| {
        let (p, e) = truth(i, 150);
        bytes(&scene.render(&world_to_frame_homography(&cam.k(), &Mounting::default(), &VehiclePose::from_euler(p, &e)), w, h))
    };
    let (a, b) = (fr(10), fr(11));
    let ia = GrayImage::packed(&a, 640, 480).unwrap();
    let ib = GrayImage::packed(&b, 640, 480).unwrap();
    let t = |name: &str, f: &mut dyn FnMut()| {
        f();
        let t0 = Instant::now();
        for _ in 0..10 {
            f();
        }
        eprintln!("{name:32} {:7.3} ms", t0.elapsed().as_secs_f64() * 100.0);
    };
    let mut buf = Vec::new();
    t("illumination", &mut || {
        vnav_vo::illumination::correct_illumination(&a, 640, 480, 640, vnav_vo::illumination::Gamma::Auto, &mut buf);
    });
    t("frame_stats", &mut || {
        vnav_vo::quality::frame_stats(&ia);
    });
    let mat = mat_from_gray(&ia).unwrap();
    t("mat_from_gray", &mut || {
        mat_from_gray(&ia).unwrap();
    });
    for (ds, nf) in [(1.0, 1000), (0.5, 400), (0.5, 0)] {
        let mut det = SiftDetector::new(DetectorParams { downscale: ds, max_features: nf, ..Default::default() }).unwrap();
        let mut n = 0;
        t(&format!("sift detect ds {ds} cap {nf}"), &mut || {
            n = det.detect(&mat).unwrap().len();
        });
        eprintln!("   -> {n} keypoints");
    }
    let mut det = SiftDetector::new(DetectorParams::default()).unwrap();
    let kps = det.detect(&mat).unwrap();
    let freak = Freak::new();
    t("freak 1000 kp", &mut || {
        let mut k = kps.clone();
        freak.compute(&ia, &mut k);
    });
    let mut k1 = kps.clone();
    let (_, d1) = freak.compute(&ia, &mut k1);
    let mb = mat_from_gray(&ib).unwrap();
    let mut k2 = det.detect(&mb).unwrap();
    let (_, d2) = freak.compute(&ib, &mut k2);
    t("match_symmetric ~900x900", &mut || {
        vnav_vo::matching::match_symmetric(&d1, &d2, &Default::default());
    });
    t("pyramid 3 levels", &mut || {
        Pyramid::new(&ia, 3);
    });
    let pa = Pyramid::new(&ia, 3);
    let pb = Pyramid::new(&ib, 3);
    let pts: Vec<_> = kps.iter().take(400).map(|k| nalgebra::Point2::new(k.x, k.y)).collect();
    t("track 400 points", &mut || {
        track_points(&pa, &pb, &pts, &TrackerParams::default());
    });
}
