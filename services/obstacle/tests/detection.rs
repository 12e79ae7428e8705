//! Algorithm 3 end to end on synthetic frontal-camera pairs made from real
//! photographs (testdata/): an obstacle scaled by 1.3 about the image centre
//! is detected, a translated or rotated one is not, the free zones follow the
//! obstacle's placement, a textureless or dark view cannot see.
mod common;

use common::*;
use opencv::core::Mat;
use vnav_obstacle::{Detection, FeatureParams, ObstacleConfig, ObstacleDetector, Rule};

const S: u64 = 1_000_000_000;

/// Runs the pair `a` (t = 0) → `b` (t = `dt` s) through a fresh detector.
fn pair(cfg: ObstacleConfig, a: &Mat, b: &Mat, dt: f64, speed: Option<f64>) -> Detection {
    let mut det = ObstacleDetector::new(camera(), cfg).unwrap();
    let (w, h) = (W as usize, H as usize);
    assert!(det.process(&bytes(a), w, h, w, S, speed).unwrap().is_none());
    det.process(&bytes(b), w, h, w, S + (dt * 1e9) as u64, speed)
        .unwrap()
        .expect("a reference frame dt old")
}

/// The obstacle's bounding box (x0, y0, x1, y1) when rendered `w` px wide at (cx, cy).
fn bbox(scene: &Scene, cx: f64, cy: f64, w: f64) -> (f64, f64, f64, f64) {
    use opencv::prelude::*;
    let h = w * scene.photo.rows() as f64 / scene.photo.cols() as f64;
    (cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0)
}

fn inside(d: &Detection, b: (f64, f64, f64, f64), tol: f64) -> bool {
    d.hull_current
        .iter()
        .all(|p| p.x >= b.0 - tol && p.x <= b.2 + tol && p.y >= b.1 - tol && p.y <= b.3 + tol)
}

#[test]
fn obstacle_scaled_by_1_3_is_detected_without_the_background() {
    for photo in ["astronaut.png", "coffee.png"] {
        let sc = Scene::new(photo);
        let (a, b) = (sc.render(320.0, 180.0, 150.0, 0.0), sc.render(320.0, 180.0, 195.0, 0.0));
        // 1.3× in 0.25 s at 1 m/s: the obstacle is 0.25/0.3 = 0.83 m away,
        // inside the 1 m detection distance. Thresholds for that age and
        // speed: s ≥ 1 + 0.25/1.0, ratio(C) ≥ 1.25² = 1.5625.
        let d = pair(ObstacleConfig::default(), &a, &b, 0.25, Some(1.0));
        assert!(d.detected && !d.cannot_see && !d.very_close, "{photo}: {d:#?}");
        assert!((d.thresholds.c - 1.5625).abs() < 1e-9 && (d.interval_s - 0.25).abs() < 1e-9);
        assert!((d.scale - 1.3).abs() < 0.03, "{photo}: scale {}", d.scale);
        assert!((d.ratio_c - 1.69).abs() < 0.12, "{photo}: ratio(C) {}", d.ratio_c);
        assert!((d.ratio_mkp - 1.3).abs() < 0.12, "{photo}: ratio(mkp) {}", d.ratio_mkp);
        assert!(d.hull_points >= 12, "{photo}: {} hull points", d.hull_points);
        let foe = d.focus_of_expansion.unwrap();
        assert!((foe.x - 320.0).abs() < 12.0 && (foe.y - 180.0).abs() < 12.0, "{photo}: FOE {foe:?}");
        assert!((d.distance_m.unwrap() - 0.833).abs() < 0.1, "{photo}: {:?}", d.distance_m);
        // The hull lies on the obstacle, not on the wall behind it (silhouette
        // keypoints may be centred a few pixels outside the photo's edge).
        assert!(inside(&d, bbox(&sc, 320.0, 180.0, 195.0), 8.0), "{photo}: {:?}", d.hull_current);
        // The same pair 0.35 s apart means 1.17 m: not yet (the wanted
        // interval is 0.304 s; the thresholds follow the real age).
        let far = pair(ObstacleConfig::default(), &a, &b, 0.35, Some(1.0));
        assert!(!far.detected && (far.scale - 1.3).abs() < 0.03, "{photo}: {far:#?}");
    }
}

#[test]
fn approaching_wall_detected_by_both_rules() {
    let sc = Scene::new("astronaut.png");
    let a = sc.render(320.0, 180.0, 150.0, 0.0);
    // The whole view expands by 1.4 about the centre.
    let b = warp_whole(&a, 1.4, 0.0);
    let d = pair(ObstacleConfig::default(), &a, &b, 0.25, Some(1.0));
    assert!(d.detected, "{d:#?}");
    assert!((d.scale - 1.4).abs() < 0.03 && (d.ratio_c - 1.96).abs() < 0.15, "{} {}", d.scale, d.ratio_c);
    // The seed's rule as written, 120 ms apart: ratios 1.4 and 1.96 pass 1.2 / 1.7.
    let s = pair(ObstacleConfig::seed(), &a, &b, 0.12, None);
    assert_eq!(s.rule, Rule::Seed);
    assert!(s.detected && s.ratio_mkp >= 1.2 && s.ratio_c >= 1.7, "{s:#?}");
}

#[test]
fn translated_or_rotated_pairs_are_not_detected() {
    let sc = Scene::new("coffee.png");
    let a = sc.render(320.0, 180.0, 160.0, 0.0);
    let moved = sc.render(350.0, 175.0, 160.0, 0.0);
    let rotated = warp_whole(&a, 1.0, 10.0);
    let rotated_obstacle = sc.render(320.0, 180.0, 160.0, 15.0);
    for (name, b) in [("translated", &moved), ("rotated view", &rotated), ("rotated obstacle", &rotated_obstacle)] {
        for cfg in [ObstacleConfig::default(), ObstacleConfig::seed()] {
            let d = pair(cfg, &a, b, if cfg.rule == Rule::Seed { 0.12 } else { 0.3 }, Some(1.0));
            assert!(!d.detected && !d.cannot_see, "{name} {:?}: {d:#?}", cfg.rule);
            assert!(d.ratio_c < 1.3, "{name} {:?}: ratio(C) {}", cfg.rule, d.ratio_c);
        }
    }
}

#[test]
fn free_zones_follow_the_obstacle_placement() {
    // Obstacle left of centre and high in the ROI (ROI x 134..506, y 76..284).
    let sc = Scene::new("astronaut.png");
    let (cx, cy) = (250.0, 150.0);
    let a = sc.render(cx, cy, 100.0, 0.0);
    let b = sc.render(cx, cy, 130.0, 0.0);
    let d = pair(ObstacleConfig::default(), &a, &b, 0.25, Some(1.0));
    assert!(d.detected, "{d:#?}");
    let (o, z, roi) = (d.outer.unwrap(), d.free_zones.unwrap(), d.roi);
    let bx = bbox(&sc, cx, cy, 130.0);
    assert!(inside(&d, bx, 8.0), "{:?}", d.hull_current);
    // Outer points near the obstacle's edges (keypoints sit a little inside).
    assert!(o.left.x >= bx.0 - 8.0 && o.left.x <= bx.0 + 25.0, "{o:?} {bx:?}");
    assert!(o.right.x <= bx.2 + 8.0 && o.right.x >= bx.2 - 25.0, "{o:?} {bx:?}");
    assert!(o.up.y >= bx.1 - 8.0 && o.up.y <= bx.1 + 25.0, "{o:?} {bx:?}");
    assert!(o.down.y <= bx.3 + 8.0 && o.down.y >= bx.3 - 25.0, "{o:?} {bx:?}");
    // Eq. 4.9 against the ROI's edges.
    assert!((z.tau_l - (o.left.x - roi.x as f64)).abs() < 1e-9);
    assert!((z.tau_r - (roi.x_end() as f64 - o.right.x)).abs() < 1e-9);
    assert!((z.tau_u - (o.up.y - roi.y as f64)).abs() < 1e-9);
    assert!((z.tau_d - (roi.y_end() as f64 - o.down.y)).abs() < 1e-9);
    // Left of centre and high: the right and down zones are the large ones.
    assert!(z.tau_r > z.tau_l + 100.0 && z.tau_d > z.tau_u + 50.0, "{z:?}");
}

#[test]
fn only_an_obstacle_on_a_collision_course_is_detected() {
    // The obstacle grows by 1.3 about a point 200 px right of it (its focus
    // of expansion): it is passing the vehicle on the left, not in the path.
    let sc = Scene::new("astronaut.png");
    let (foe, cx, w) = (480.0, 280.0, 100.0);
    let a = sc.render(cx, 180.0, w, 0.0);
    let b = sc.render(foe + 1.3 * (cx - foe), 180.0, 1.3 * w, 0.0);
    let d = pair(ObstacleConfig::default(), &a, &b, 0.25, Some(1.0));
    let e = d.focus_of_expansion.expect("an expanding surface");
    assert!((e.x - foe).abs() < 30.0 && (e.y - 180.0).abs() < 30.0, "FOE {e:?}");
    assert!(!d.detected && !d.in_path && (d.scale - 1.3).abs() < 0.05, "{d:#?}");
    // Without the path gate the same expansion passes Eq. 4.7.
    let open = ObstacleConfig { path_gate: false, ..ObstacleConfig::default() };
    let d = pair(open, &a, &b, 0.25, Some(1.0));
    assert!(d.detected && d.in_path, "{d:#?}");
}

#[test]
fn an_older_reference_gives_a_second_chance() {
    // t = 0: the obstacle 100 px wide; t = 0.15 s: 125 px; t = 0.45 s:
    // 150 px. At 1 m/s the wanted interval is 0.304 s: the frame at 0.15 s
    // is the first reference, s = 1.2 < 1 + 0.30 but over half that excess,
    // so the frame 0.45 s old (1.5 × the interval) is compared too: s = 1.5
    // ≥ 1 + 0.45, the obstacle is 0.9 m away.
    let sc = Scene::new("coffee.png");
    let frames = [(0.0, 100.0), (0.15, 125.0), (0.45, 150.0)];
    let run = |cfg: ObstacleConfig| {
        let mut det = ObstacleDetector::new(camera(), cfg).unwrap();
        let (w, h) = (W as usize, H as usize);
        let mut last = None;
        for &(t, width) in &frames {
            last = det.process(&bytes(&sc.render(320.0, 180.0, width, 0.0)), w, h, w, S + (t * 1e9) as u64, Some(1.0)).unwrap();
        }
        last.expect("a detection at 0.45 s")
    };
    let d = run(ObstacleConfig::default());
    assert!(d.detected && (d.interval_s - 0.45).abs() < 1e-9 && (d.scale - 1.5).abs() < 0.05, "{d:#?}");
    let single = run(ObstacleConfig { second_reference_factor: 0.0, ..ObstacleConfig::default() });
    assert!(!single.detected && (single.interval_s - 0.3).abs() < 1e-9 && (single.scale - 1.2).abs() < 0.05, "{single:#?}");
}

#[test]
fn agreement_over_frames_delays_the_report() {
    // 100 px at t = 0, 130 px at 0.25 s, 140 px at 0.333 s: both later
    // frames pass Eq. 4.7 against the first (thresholds for their age).
    let sc = Scene::new("astronaut.png");
    let frames = [(0.0, 100.0), (0.25, 130.0), (1.0 / 3.0, 140.0)];
    let run = |confirm_frames: usize| -> Vec<(bool, usize)> {
        let mut det = ObstacleDetector::new(camera(), ObstacleConfig { confirm_frames, ..ObstacleConfig::default() }).unwrap();
        let (w, h) = (W as usize, H as usize);
        frames
            .iter()
            .filter_map(|&(t, width)| det.process(&bytes(&sc.render(320.0, 180.0, width, 0.0)), w, h, w, S + (t * 1e9) as u64, Some(1.0)).unwrap())
            .map(|d| (d.detected, d.passes_in_a_row))
            .collect()
    };
    assert_eq!(run(1), vec![(true, 1), (true, 2)]);
    assert_eq!(run(2), vec![(false, 1), (true, 2)]);
}

#[test]
fn textureless_or_dark_view_cannot_see() {
    let flat = uniform(128.0);
    for cfg in [ObstacleConfig::default(), ObstacleConfig::seed()] {
        let d = pair(cfg, &flat, &flat, 0.3, Some(1.0));
        assert!(d.cannot_see && !d.detected && d.keypoints_current < cfg.min_keypoints, "{d:#?}");
    }
    let sc = Scene::new("astronaut.png");
    let dark_a = dim(&sc.render(320.0, 180.0, 150.0, 0.0), 0.02);
    let dark_b = dim(&sc.render(320.0, 180.0, 195.0, 0.0), 0.02);
    let d = pair(ObstacleConfig::default(), &dark_a, &dark_b, 0.25, Some(1.0));
    assert!(d.cannot_see && !d.detected, "{d:#?}");
}

/// A face in its own shadow (the sun behind the obstacle, a dark object
/// against the sky): CLAHE before SIFT keeps it detectable; without it most
/// keypoints fall under SIFT's absolute contrast threshold.
#[test]
fn equalisation_keeps_a_shadowed_obstacle_visible() {
    let sc = Scene::new("astronaut.png");
    let a = dim(&sc.render(320.0, 180.0, 150.0, 0.0), 0.12);
    let b = dim(&sc.render(320.0, 180.0, 195.0, 0.0), 0.12);
    let with = pair(ObstacleConfig::default(), &a, &b, 0.25, Some(1.0));
    let plain = ObstacleConfig {
        features: FeatureParams { clahe_clip: 0.0, ..FeatureParams::default() },
        ..ObstacleConfig::default()
    };
    let without = pair(plain, &a, &b, 0.25, Some(1.0));
    assert!(with.detected && !with.cannot_see, "{with:#?}");
    assert!(
        with.hull_points > 2 * without.hull_points,
        "hull points with CLAHE {}, without {}",
        with.hull_points,
        without.hull_points
    );
}

#[test]
fn very_close_when_expansion_means_under_half_a_metre() {
    let sc = Scene::new("astronaut.png");
    let a = sc.render(320.0, 180.0, 150.0, 0.0);
    // 1.7× in 0.25 s at 1 m/s: 0.36 m away (very-close thresholds for this
    // age: s ≥ 1 + 0.25/0.5 = 1.5 → ratio(C) ≥ 2.25).
    let b = warp_whole(&a, 1.7, 0.0);
    let d = pair(ObstacleConfig::default(), &a, &b, 0.25, Some(1.0));
    assert!(d.detected && d.very_close, "{d:#?}");
    assert!((d.thresholds.very_close_c - 2.25).abs() < 1e-9);
    // 1.3× is detected but not very close.
    let c = warp_whole(&a, 1.3, 0.0);
    let e = pair(ObstacleConfig::default(), &a, &c, 0.25, Some(1.0));
    assert!(e.detected && !e.very_close, "{e:#?}");
}

#[test]
fn the_interval_follows_the_speed() {
    // Frames every 1/30 s; cheap textureless frames (only timing is tested).
    let f = bytes(&uniform(100.0));
    let (w, h) = (W as usize, H as usize);
    for (cfg, speed, wanted) in [
        (ObstacleConfig::default(), Some(1.0), 0.3038),
        (ObstacleConfig::default(), Some(2.0), 0.1519),
        (ObstacleConfig::default(), None, 0.3038), // hover / unknown: the assumed 1 m/s
        (ObstacleConfig::default(), Some(0.1), 0.3038),
        (ObstacleConfig::default(), Some(0.25), 1.0), // 1.215 s clamped to max_interval_s
        (ObstacleConfig::seed(), Some(2.0), 0.12),
    ] {
        let mut det = ObstacleDetector::new(camera(), cfg).unwrap();
        assert!((det.wanted_interval_s(speed) - wanted).abs() < 1e-3, "{speed:?}");
        let mut first = None;
        for i in 0..45u64 {
            let r = det.process(&f, w, h, w, S + i * S / 30, speed).unwrap();
            if let Some(d) = r {
                first.get_or_insert(i);
                assert!(
                    d.interval_s >= wanted * 0.75 - 1e-9 && (d.interval_s - wanted).abs() <= wanted * 0.25 + 1e-9,
                    "{} vs {wanted}",
                    d.interval_s
                );
                if i > 40 {
                    assert!((d.interval_s - wanted).abs() <= 0.5 / 30.0 + 1e-9, "{} vs {wanted}", d.interval_s);
                }
                assert!(d.cannot_see);
            }
        }
        // None until a frame 0.75·wanted old exists.
        let expect_first = (wanted * 0.75 * 30.0 - 1e-9).ceil() as u64;
        assert_eq!(first, Some(expect_first), "{speed:?}");
        // Time going backwards (a replay restarting) empties the ring.
        assert!(det.process(&f, w, h, w, S, speed).unwrap().is_none());
    }
}

#[test]
fn bad_input_is_an_error() {
    let mut det = ObstacleDetector::new(camera(), ObstacleConfig::default()).unwrap();
    let f = vec![0u8; 640 * 360];
    assert!(det.process(&f, 320, 240, 320, 0, None).is_err());
    assert!(det.process(&f[..1000], 640, 360, 640, 0, None).is_err());
    assert!(det.process(&f, 640, 360, 100, 0, None).is_err());
    let bad = ObstacleConfig {
        max_interval_s: 0.01,
        ..ObstacleConfig::default()
    };
    assert!(ObstacleDetector::new(camera(), bad).is_err());
    let bad = ObstacleConfig {
        matching: vnav_obstacle::MatchParams { ratio: 0.0, symmetric: true },
        ..ObstacleConfig::default()
    };
    assert!(ObstacleDetector::new(camera(), bad).is_err());
}

#[test]
fn detector_and_detection_can_move_between_threads() {
    fn send<T: Send>() {}
    send::<ObstacleDetector>();
    send::<Detection>();
    let mut d = pair(ObstacleConfig::default(), &uniform(90.0), &uniform(90.0), 0.3, None);
    // The measured time is a random float that serde_json's shortest
    // round-trip may miss by one bit; the rest is deterministic.
    d.processing_ms = 1.5;
    let json = serde_json::to_string(&d).unwrap();
    let back: Detection = serde_json::from_str(&json).unwrap();
    // (serde_json may round the last bit of a float: compare re-encoded.)
    assert_eq!(serde_json::to_string(&back).unwrap(), json);
    assert_eq!((back.cannot_see, back.roi, back.stamp_ns), (true, d.roi, d.stamp_ns));
}

/// `img` (an ideal pinhole frame of `cam` without distortion) as the barrel
/// lens of `cam` images it: each raw pixel samples the ideal pixel its ray goes to.
fn through_lens(img: &Mat, cam: &vnav_obstacle::CameraIntrinsics) -> Mat {
    use opencv::core::{Point2f, Vector};
    use opencv::prelude::*;
    use opencv::{calib3d, imgproc};
    let k = Mat::from_slice_2d(&[[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]]).unwrap();
    let dist = Mat::from_slice(&cam.distortion).unwrap();
    let raw: Vector<Point2f> = (0..H).flat_map(|y| (0..W).map(move |x| Point2f::new(x as f32, y as f32))).collect();
    let mut ideal = Vector::<Point2f>::new();
    calib3d::undistort_points(&raw, &mut ideal, &k, &dist, &opencv::core::no_array(), &k).unwrap();
    let mut map = Mat::new_rows_cols_with_default(H, W, opencv::core::CV_32FC2, opencv::core::Scalar::all(0.0)).unwrap();
    for (i, p) in ideal.iter().enumerate() {
        *map.at_2d_mut::<opencv::core::Vec2f>(i as i32 / W, i as i32 % W).unwrap() = opencv::core::Vec2f::from([p.x, p.y]);
    }
    let mut out = Mat::default();
    imgproc::remap(img, &mut out, &map, &Mat::default(), imgproc::INTER_LINEAR, opencv::core::BORDER_REFLECT, opencv::core::Scalar::all(0.0)).unwrap();
    out
}

#[test]
fn expansion_is_measured_through_the_lens() {
    // A view expanding by 1.3 about the axis (a wall approached), seen
    // through the simulator's barrel lens (k1 −0.25, k2 0.07).
    let cam = vnav_obstacle::CameraIntrinsics { distortion: [-0.25, 0.07, 0.0, 0.0, 0.0], ..camera() };
    let a = Scene::new("astronaut.png").render(320.0, 180.0, 150.0, 0.0);
    let (a, b) = (through_lens(&a, &cam), through_lens(&warp_whole(&a, 1.3, 0.0), &cam));
    let run = |undistort: bool| {
        let mut det = ObstacleDetector::new(cam, ObstacleConfig { undistort, ..ObstacleConfig::default() }).unwrap();
        let (w, h) = (W as usize, H as usize);
        assert!(det.process(&bytes(&a), w, h, w, S, Some(1.0)).unwrap().is_none());
        det.process(&bytes(&b), w, h, w, S + S / 4, Some(1.0)).unwrap().unwrap()
    };
    let (on, off) = (run(true), run(false));
    // On undistorted keypoints the scale is the surface's; on the raw image
    // the lens hides part of the excess.
    assert!((on.scale - 1.3).abs() < 0.02, "undistorted: scale {}", on.scale);
    assert!(off.scale < on.scale - 0.01, "raw {} vs undistorted {}", off.scale, on.scale);
    assert!(on.detected && on.hull_points >= 12, "{on:#?}");
    // The reported hull stays in image pixels, inside the ROI.
    let r = on.roi;
    assert!(on.hull_current.iter().all(|p| p.x >= r.x as f64 - 1.0 && p.x <= r.x_end() as f64 + 1.0 && p.y >= r.y as f64 - 1.0 && p.y <= r.y_end() as f64 + 1.0));
}
