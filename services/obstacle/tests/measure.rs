//! Measurements behind the defaults (run in release):
//! `cargo test --release -p vnav-obstacle --test measure -- --ignored --nocapture`
mod common;

use common::*;
use opencv::prelude::*;
use vnav_obstacle::features::{FeatureExtractor, Matcher};
use vnav_obstacle::roi::diagonal_fov_roi;
use vnav_obstacle::{MatchParams, ObstacleConfig, ObstacleDetector, Rule};

const F_PX: f64 = 354.6; // focal length of the 92° camera at 640×360
const OBSTACLE_W_M: f64 = 0.6;

/// CPU time of this thread (ms): the one-core cost, unaffected by other
/// processes competing for the cores.
fn cpu_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The frame with Gaussian sensor noise (σ = 3 grey levels), as bytes.
fn noisy(m: &opencv::core::Mat, seed: i32) -> Vec<u8> {
    let mut n = opencv::core::Mat::new_rows_cols_with_default(H, W, opencv::core::CV_16SC1, 0.into()).unwrap();
    opencv::core::set_rng_seed(seed).unwrap();
    opencv::core::randn(&mut n, &opencv::core::Scalar::all(0.0), &opencv::core::Scalar::all(3.0)).unwrap();
    let mut f = opencv::core::Mat::default();
    m.convert_to(&mut f, opencv::core::CV_16SC1, 1.0, 0.0).unwrap();
    let mut sum = opencv::core::Mat::default();
    opencv::core::add(&f, &n, &mut sum, &opencv::core::no_array(), -1).unwrap();
    let mut out = opencv::core::Mat::default();
    sum.convert_to(&mut out, opencv::core::CV_8UC1, 1.0, 0.0).unwrap();
    bytes(&out)
}

/// Noisy frames of an approach at `v` m/s from 3 m, 30 Hz: (distance, frame).
fn approach(scene: &Scene, v: f64, cx: f64, cy: f64) -> Vec<(f64, Vec<u8>)> {
    let mut out = Vec::new();
    let mut t = 0.0;
    loop {
        let z = 3.0 - v * t;
        if z < 0.35 {
            break;
        }
        out.push((z, noisy(&scene.render(cx, cy, F_PX * OBSTACLE_W_M / z, 0.0), out.len() as i32)));
        t += 1.0 / 30.0;
    }
    out
}

fn run(cfg: ObstacleConfig, frames: &[(f64, Vec<u8>)], v: f64) -> (Option<f64>, Vec<f64>) {
    run_err(cfg, frames, v, &mut Vec::new())
}

/// Also collects |estimated − true distance| / true distance below 2 m.
fn run_err(cfg: ObstacleConfig, frames: &[(f64, Vec<u8>)], v: f64, err: &mut Vec<f64>) -> (Option<f64>, Vec<f64>) {
    let mut det = ObstacleDetector::new(camera(), cfg).unwrap();
    let mut first = None;
    let mut times = Vec::new();
    for (i, (z, f)) in frames.iter().enumerate() {
        let stamp = (i as f64 / 30.0 * 1e9) as u64;
        let c0 = cpu_ms();
        let r = det.process(f, W as usize, H as usize, W as usize, stamp, Some(v)).unwrap();
        let c1 = cpu_ms();
        if let Some(d) = r {
            times.push(c1 - c0);
            if let (Some(e), true) = (d.distance_m, *z < 2.0) {
                err.push((e - z).abs() / z);
            }
            if d.detected && first.is_none() {
                first = Some(*z);
            }
        }
    }
    (first, times)
}

#[test]
#[ignore]
fn measure() {
    // One core: OpenCV's own threads off (the service does the same).
    opencv::core::set_num_threads(1).unwrap();
    let cam = camera();
    let scenes = [Scene::new("astronaut.png"), Scene::new("coffee.png")];

    // 1. Distance ratio (Eq. 4.1): correct/wrong matches on pairs with a
    //    known transform (obstacle 150 px wide scaled by 1.15 and 1.3 about
    //    the image centre over the static wall).
    println!("ratio sweep: ratio, matches, wrong (>3 px from truth), per pair averaged");
    let roi = diagonal_fov_roi(&cam, 62.0).unwrap();
    let mut ex = FeatureExtractor::new(Default::default(), roi).unwrap();
    for ratio in [0.28, 0.4, 0.5, 0.6, 0.7, 0.75, 0.8, 0.9] {
        let m = Matcher::new(MatchParams { ratio, symmetric: true }).unwrap();
        let (mut n, mut wrong, mut pairs) = (0usize, 0usize, 0usize);
        for sc in &scenes {
            for s in [1.15, 1.3] {
                let (w1, c) = (150.0, (320.0, 180.0));
                let a = sc.render(c.0, c.1, w1, 0.0);
                let b = sc.render(c.0, c.1, w1 * s, 0.0);
                let fa = ex.extract(&noisy(&a, 1), W as usize, H as usize, W as usize).unwrap();
                let fb = ex.extract(&noisy(&b, 2), W as usize, H as usize, W as usize).unwrap();
                let h1 = w1 * sc.photo.rows() as f64 / sc.photo.cols() as f64;
                for k in m.match_frames(&fa, &fb).unwrap() {
                    let p = k.previous;
                    let inside = (p.x - c.0).abs() < w1 / 2.0 && (p.y - c.1).abs() < h1 / 2.0;
                    let (ex_, ey) = if inside { (c.0 + s * (p.x - c.0), c.1 + s * (p.y - c.1)) } else { (p.x, p.y) };
                    n += 1;
                    if (k.current.x - ex_).hypot(k.current.y - ey) > 3.0 {
                        wrong += 1;
                    }
                }
                pairs += 1;
            }
        }
        println!(
            "  {ratio:.2}: {:.1} matches/pair, {:.1} % wrong",
            n as f64 / pairs as f64,
            100.0 * wrong as f64 / n.max(1) as f64
        );
    }

    // 2. Approach sequences: first detection distance, and time per frame.
    for (name, cfg) in [
        ("adaptive (default)", ObstacleConfig::default()),
        ("seed rule 120 ms, ratio 0.28", ObstacleConfig::seed()),
        (
            "seed rule 120 ms, ratio 0.7",
            ObstacleConfig {
                rule: Rule::Seed,
                ..ObstacleConfig::default()
            },
        ),
        (
            "seed rule 400 ms, ratio 0.7",
            ObstacleConfig {
                rule: Rule::Seed,
                seed_interval_s: 0.4,
                ..ObstacleConfig::default()
            },
        ),
    ] {
        let mut all_t = Vec::new();
        let mut err = Vec::new();
        let mut line = String::new();
        for (si, sc) in scenes.iter().enumerate() {
            for v in [0.5, 1.0, 2.0] {
                for (cx, cy) in [(320.0, 180.0), (270.0, 160.0)] {
                    let frames = approach(sc, v, cx, cy);
                    let (first, t) = run_err(cfg, &frames, v, &mut err);
                    all_t.extend(t);
                    line += &format!(
                        " [{}{} v{v}: {}]",
                        ["astro", "coffee"][si],
                        if cx == 320.0 { "" } else { "-off" },
                        first.map_or("none".into(), |z| format!("{z:.2} m"))
                    );
                }
            }
        }
        let (p50, p99) = (pct(&mut all_t, 0.5), pct(&mut all_t, 0.99));
        println!(
            "{name}: CPU ms/frame p50 {p50:.2} p99 {p99:.2}; distance from expansion (z < 2 m): median error {:.1} %, p90 {:.1} %\n  first detection:{line}",
            100.0 * pct(&mut err, 0.5),
            100.0 * pct(&mut err, 0.9)
        );
    }

    // 2b. Negatives: no alarm expected. Frames carry sensor noise (σ = 3).
    for (name, cfg) in [
        ("adaptive (default)", ObstacleConfig::default()),
        ("seed rule 120 ms, ratio 0.28", ObstacleConfig::seed()),
    ] {
        let mut report = String::new();
        for (case, speed) in [
            ("hover, static scene", None),
            ("sideways 0.5 m/s (obstacle slides 5 px/frame)", Some(0.05)),
            ("forward 1 m/s, wall at 5 m", Some(1.0)),
            ("hover, obstacle passes 10 px/frame", None),
        ] {
            let mut det = ObstacleDetector::new(cam, cfg).unwrap();
            let (mut evaluated, mut alarms, mut blind) = (0, 0, 0);
            for i in 0..300 {
                let t = i as f64 / 30.0;
                let img = match case.chars().next().unwrap() {
                    _ if case.starts_with("hover, static") => scenes[0].render(320.0, 180.0, 150.0, 0.0),
                    _ if case.starts_with("sideways") => scenes[1].render(150.0 + (5.0 * i as f64) % 340.0, 180.0, 150.0, 0.0),
                    _ if case.starts_with("forward") => warp_whole(&scenes[0].render(320.0, 180.0, 150.0, 0.0), 5.0 / (5.0 - (t % 3.0)), 0.0),
                    _ => scenes[0].render(100.0 + (10.0 * i as f64) % 440.0, 170.0, 160.0, 0.0),
                };
                let stamp = (t * 1e9) as u64;
                if let Some(d) = det.process(&noisy(&img, i), W as usize, H as usize, W as usize, stamp, speed).unwrap() {
                    evaluated += 1;
                    alarms += d.detected as usize;
                    blind += d.cannot_see as usize;
                }
            }
            report += &format!("\n  {case}: {alarms} alarms, {blind} cannot-see in {evaluated} frames (10 s)");
        }
        println!("negatives, {name}:{report}");
    }

    // 3. Time per frame with the whole image and without the downscale.
    let frames = approach(&scenes[0], 1.0, 320.0, 180.0);
    for (name, cfg) in [
        (
            "whole image (ROI 100°)",
            ObstacleConfig {
                roi_fov_deg: 100.0,
                ..ObstacleConfig::default()
            },
        ),
        (
            "ROI, downscale 1.0",
            ObstacleConfig {
                features: vnav_obstacle::FeatureParams {
                    downscale: 1.0,
                    ..Default::default()
                },
                ..ObstacleConfig::default()
            },
        ),
        (
            "ROI, downscale 1.0, 1000 features",
            ObstacleConfig {
                features: vnav_obstacle::FeatureParams {
                    downscale: 1.0,
                    max_features: 1000,
                    ..Default::default()
                },
                ..ObstacleConfig::default()
            },
        ),
    ] {
        let (first, mut t) = run(cfg, &frames, 1.0);
        println!(
            "{name}: CPU ms/frame p50 {:.2} p99 {:.2}, first detection {first:?}",
            pct(&mut t, 0.5),
            pct(&mut t, 0.99)
        );
    }
}

#[test]
#[ignore]
fn profile() {
    use vnav_obstacle::surface::approaching_surface;
    let cam = camera();
    let sc = Scene::new("astronaut.png");
    let a = bytes(&sc.render(320.0, 180.0, 200.0, 0.0));
    let b = bytes(&sc.render(320.0, 180.0, 250.0, 0.0));
    let roi = diagonal_fov_roi(&cam, 62.0).unwrap();
    println!("roi {roi:?}, opencv threads {}", opencv::core::get_num_threads().unwrap());
    opencv::core::set_num_threads(1).unwrap();
    // Reference: plain SIFT detection on a full 640×480 frame (37-39 ms on
    // an idle machine), to scale the figures below by the machine's load.
    {
        use opencv::core::{KeyPoint, Size, Vector};
        let mut big = opencv::core::Mat::default();
        opencv::imgproc::resize(
            &sc.render(320.0, 180.0, 200.0, 0.0),
            &mut big,
            Size::new(640, 480),
            0.0,
            0.0,
            opencv::imgproc::INTER_LINEAR,
        )
        .unwrap();
        let mut sift = opencv::features2d::SIFT::create(1000, 3, 0.04, 10.0, 1.6).unwrap();
        let mut t = Vec::new();
        for _ in 0..10 {
            let mut kps = Vector::<KeyPoint>::new();
            let c0 = cpu_ms();
            sift.detect(&big, &mut kps, &opencv::core::no_array()).unwrap();
            t.push(cpu_ms() - c0);
        }
        println!("reference: SIFT detect on full 640x480: p50 {:.1} ms CPU", pct(&mut t, 0.5));
    }
    for (ds, nf, layers) in [(0.5, 400, 3), (0.5, 250, 3), (0.5, 400, 2), (0.6, 400, 3), (0.4, 400, 3)] {
        let mut ex = FeatureExtractor::new(
            vnav_obstacle::FeatureParams {
                downscale: ds,
                max_features: nf,
                n_octave_layers: layers,
                ..Default::default()
            },
            roi,
        )
        .unwrap();
        let m = Matcher::new(MatchParams::default()).unwrap();
        let fa = ex.extract(&a, 640, 360, 640).unwrap();
        let (mut te, mut tm, mut tf) = (Vec::new(), Vec::new(), Vec::new());
        let mut nm = 0;
        for _ in 0..30 {
            let t0 = cpu_ms();
            let fb = ex.extract(&b, 640, 360, 640).unwrap();
            let t1 = cpu_ms();
            let mm = m.match_frames(&fa, &fb).unwrap();
            let t2 = cpu_ms();
            let s = approaching_surface(&mm, &Default::default());
            let t3 = cpu_ms();
            nm = mm.len();
            std::hint::black_box(s);
            te.push(t1 - t0);
            tm.push(t2 - t1);
            tf.push(t3 - t2);
        }
        println!(
            "downscale {ds} nfeat {nf} layers {layers}: kp {} / {}, matches {nm}; extract p50 {:.2} ms, match {:.2} ms, fit {:.2} ms",
            fa.keypoints.len(),
            ex.extract(&b, 640, 360, 640).unwrap().keypoints.len(),
            pct(&mut te, 0.5),
            pct(&mut tm, 0.5),
            pct(&mut tf, 0.5)
        );
    }
}
