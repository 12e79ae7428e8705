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

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Frames of an approach at `v` m/s from 3 m, 30 Hz; returns (distance, frame).
fn approach(scene: &Scene, v: f64, cx: f64, cy: f64) -> Vec<(f64, Vec<u8>)> {
    let mut out = Vec::new();
    let mut t = 0.0;
    loop {
        let z = 3.0 - v * t;
        if z < 0.35 {
            break;
        }
        out.push((z, bytes(&scene.render(cx, cy, F_PX * OBSTACLE_W_M / z, 0.0))));
        t += 1.0 / 30.0;
    }
    out
}

fn run(cfg: ObstacleConfig, frames: &[(f64, Vec<u8>)], v: f64) -> (Option<f64>, Vec<f64>) {
    let mut det = ObstacleDetector::new(camera(), cfg).unwrap();
    let mut first = None;
    let mut times = Vec::new();
    for (i, (z, f)) in frames.iter().enumerate() {
        let stamp = (i as f64 / 30.0 * 1e9) as u64;
        if let Some(d) = det.process(f, W as usize, H as usize, W as usize, stamp, Some(v)).unwrap() {
            times.push(d.processing_ms);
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
                let fa = ex.extract(&bytes(&a), W as usize, H as usize, W as usize).unwrap();
                let fb = ex.extract(&bytes(&b), W as usize, H as usize, W as usize).unwrap();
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
        println!("  {ratio:.2}: {:.1} matches/pair, {:.1} % wrong", n as f64 / pairs as f64, 100.0 * wrong as f64 / n.max(1) as f64);
    }

    // 2. Approach sequences: first detection distance, and time per frame.
    for (name, cfg) in [
        ("adaptive (default)", ObstacleConfig::default()),
        ("seed rule 120 ms, ratio 0.28", ObstacleConfig::seed()),
        ("seed rule 120 ms, ratio 0.75", ObstacleConfig { rule: Rule::Seed, ..ObstacleConfig::default() }),
        ("seed rule 400 ms, ratio 0.75", ObstacleConfig { rule: Rule::Seed, seed_interval_s: 0.4, ..ObstacleConfig::default() }),
    ] {
        let mut all_t = Vec::new();
        let mut line = String::new();
        for (si, sc) in scenes.iter().enumerate() {
            for v in [0.5, 1.0, 2.0] {
                for (cx, cy) in [(320.0, 180.0), (270.0, 160.0)] {
                    let frames = approach(sc, v, cx, cy);
                    let (first, t) = run(cfg, &frames, v);
                    all_t.extend(t);
                    line += &format!(" [{}{} v{v}: {}]", ["astro", "coffee"][si], if cx == 320.0 { "" } else { "-off" }, first.map_or("none".into(), |z| format!("{z:.2} m")));
                }
            }
        }
        let (p50, p99) = (pct(&mut all_t, 0.5), pct(&mut all_t, 0.99));
        println!("{name}: ms/frame p50 {p50:.2} p99 {p99:.2}\n  first detection:{line}");
    }

    // 3. Time per frame with the whole image and without the downscale.
    let frames = approach(&scenes[0], 1.0, 320.0, 180.0);
    for (name, cfg) in [
        ("whole image (ROI 100°)", ObstacleConfig { roi_fov_deg: 100.0, ..ObstacleConfig::default() }),
        ("ROI, downscale 1.0", ObstacleConfig { features: vnav_obstacle::FeatureParams { downscale: 1.0, ..Default::default() }, ..ObstacleConfig::default() }),
        ("ROI, downscale 1.0, 1000 features", ObstacleConfig { features: vnav_obstacle::FeatureParams { downscale: 1.0, max_features: 1000, ..Default::default() }, ..ObstacleConfig::default() }),
    ] {
        let (first, mut t) = run(cfg, &frames, 1.0);
        println!("{name}: ms/frame p50 {:.2} p99 {:.2}, first detection {first:?}", pct(&mut t, 0.5), pct(&mut t, 0.99));
    }
}
