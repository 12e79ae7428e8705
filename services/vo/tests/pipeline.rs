//! Algorithm 1 end to end on synthetic flights over a real texture (views
//! rendered with OpenCV's warpPerspective from the true world-to-frame
//! homography, Eq. 3.16).
mod common;
use common::*;
use nalgebra::Vector3;
use opencv::prelude::*;
use vnav_vo::homography::{Mounting, VehiclePose, world_to_frame_homography};
use vnav_vo::quality::frame_stats;
use vnav_vo::pipeline::ReferenceAnchor;
use vnav_vo::{AuxMeasurements, CameraModel, Euler, GrayImage, VisualOdometry, VoConfig, VoStatus};

const W: i32 = 320;
const H: i32 = 240;

fn camera() -> CameraModel {
    CameraModel::from_hfov(W as u32, H as u32, 64f64.to_radians()).unwrap()
}

/// The true pose at frame i of an n-frame flight: 1.6 m north, 0.9 m east,
/// climbing 2.0 → 2.3 m, yawing 0 → 25°, with ±3° roll/pitch oscillations.
fn truth(i: usize, n: usize) -> (Vector3<f64>, Euler) {
    let s = i as f64 / (n - 1) as f64;
    let p = Vector3::new(1.6 * s, 0.9 * s * s, -(2.0 + 0.3 * s));
    let e = Euler::new(0.05 * (6.0 * s).sin(), -0.05 * (4.0 * s).sin(), 25f64.to_radians() * s);
    (p, e)
}

fn frame(scene: &Scene, i: usize, n: usize) -> Vec<u8> {
    let (p, e) = truth(i, n);
    let hw = world_to_frame_homography(&camera().k(), &Mounting::default(), &VehiclePose::from_euler(p, &e));
    bytes(&scene.render(&hw, W, H))
}

fn run(cfg: VoConfig, scene: &Scene, n: usize, fused: bool) -> (f64, f64, f64) {
    let mut vo = VisualOdometry::new(VoConfig { initial_altitude_m: Some(2.0), ..cfg }, camera()).unwrap();
    let (mut sq, mut max_yaw_err, mut dist) = (0.0, 0.0f64, 0.0);
    let mut last = truth(0, n).0;
    let mut final_err = 0.0;
    for i in 0..n {
        let data = frame(scene, i, n);
        let img = GrayImage::packed(&data, W as usize, H as usize).unwrap();
        let (p, e) = truth(i, n);
        let aux = if fused { AuxMeasurements { attitude: Some(e), altitude_m: Some(-p.z), on_ground: false } } else { AuxMeasurements::default() };
        let est = vo.process(&img, i as u64 * 33_333_333, &aux).unwrap();
        assert_eq!(est.status, VoStatus::Ok, "frame {i}: {est:?}");
        let err = (Vector3::from(est.position_ned) - p).norm();
        sq += err * err;
        final_err = err;
        max_yaw_err = max_yaw_err.max((est.attitude.yaw - e.yaw).abs());
        dist += (p - last).norm();
        last = p;
    }
    eprintln!("n={n} dist={dist:.3} m  ATE={:.4} m  final={final_err:.4} m ({:.2} %)  max yaw err={:.3}°", (sq / n as f64).sqrt(), 100.0 * final_err / dist, max_yaw_err.to_degrees());
    ((sq / n as f64).sqrt(), final_err / dist, max_yaw_err)
}

#[test]
fn seed_pipeline_follows_a_synthetic_flight() {
    let scene = Scene::new("gravel.png", 0.006);
    let (ate, final_frac, yaw_err) = run(VoConfig::seed(), &scene, 30, false);
    // 1.9 m flight: millimetre-level trajectory error (truth is exact
    // rendering), final error < 1 % of the distance, yaw within 0.5°.
    assert!(ate < 0.015, "ATE {ate}");
    assert!(final_frac < 0.01, "final {final_frac}");
    assert!(yaw_err < 0.5f64.to_radians());
}

#[test]
fn keyframe_and_fused_and_fast_configs_follow_the_flight() {
    let scene = Scene::new("gravel.png", 0.006);
    let mut fast_prev = VoConfig::fast();
    fast_prev.tracking.keyframe_template = false;
    // 20 frames: 1.3° of yaw and ~12 px of motion a frame, roll/pitch
    // swinging ±3°. Fast tracking with the keyframe as template loses
    // accuracy here (the translating 11×11 window does not model the
    // rotation accumulated since the keyframe; ATE 19 mm measured), and
    // so, adding its per-frame error up to a keyframe at 40 % overlap, does
    // the previous-frame template (16 mm); fused, the tilt errors that
    // become position errors are corrected (1.4 mm).
    for (name, cfg, fused, max_ate, max_final) in [
        ("keyframe", VoConfig::keyframe(), false, 0.015, 0.01),
        ("fused", VoConfig::fused(), true, 0.015, 0.01),
        ("fast", VoConfig::fast(), false, 0.03, 0.025),
        ("fast, previous-frame template", fast_prev, false, 0.025, 0.025),
        ("fast_fused", VoConfig::fast_fused(), true, 0.005, 0.005),
    ] {
        eprint!("{name}: ");
        let (ate, final_frac, _) = run(cfg, &scene, 20, fused);
        assert!(ate < max_ate, "{name} ATE {ate}");
        assert!(final_frac < max_final, "{name} final {final_frac}");
    }
}

#[test]
fn degraded_frames_keep_the_pose_with_zero_velocity() {
    let scene = Scene::new("gravel.png", 0.006);
    let n = 16;
    let mut vo = VisualOdometry::new(VoConfig { initial_altitude_m: Some(2.0), ..VoConfig::seed() }, camera()).unwrap();
    let black = vec![0u8; (W * H) as usize];
    let constant = vec![140u8; (W * H) as usize];
    let mut blurred_src = Mat::default();
    let sharp = Mat::new_rows_cols_with_data(H, W, &frame(&scene, 9, n)).unwrap().try_clone().unwrap();
    opencv::imgproc::gaussian_blur(&sharp, &mut blurred_src, opencv::core::Size::new(0, 0), 4.0, 4.0, opencv::core::BORDER_REFLECT).unwrap();
    let blurred = bytes(&blurred_src);
    let s_sharp = frame_stats(&GrayImage::packed(&bytes(&sharp), W as usize, H as usize).unwrap());
    let s_blur = frame_stats(&GrayImage::packed(&blurred, W as usize, H as usize).unwrap());
    eprintln!("sharpness: sharp {:.3}, blurred σ=4 {:.4}", s_sharp.sharpness, s_blur.sharpness);
    let mut held = None;
    for i in 0..n {
        let data = match i {
            5 => black.clone(),
            6 => constant.clone(),
            7 => blurred.clone(),
            _ => frame(&scene, i, n),
        };
        let est = vo.process(&GrayImage::packed(&data, W as usize, H as usize).unwrap(), i as u64 * 33_333_333, &AuxMeasurements::default()).unwrap();
        match i {
            4 => held = Some(est.position_ned),
            5..=7 => {
                assert_eq!(est.status, VoStatus::Degraded, "frame {i}");
                assert_eq!(est.position_ned, held.unwrap(), "frame {i} moved");
                assert_eq!(est.velocity_body, [0.0; 3]);
            }
            _ => {
                assert_eq!(est.status, VoStatus::Ok, "frame {i}: {est:?}");
                let (p, _) = truth(i, n);
                // After the gap the next good frame is matched against frame 4: no jump.
                assert!((Vector3::from(est.position_ned) - p).norm() < 0.05, "frame {i}: {:?} vs {p}", est.position_ned);
            }
        }
    }
}

#[test]
fn no_altitude_means_lost_until_one_arrives() {
    let scene = Scene::new("gravel.png", 0.006);
    let mut vo = VisualOdometry::new(VoConfig::seed(), camera()).unwrap();
    let data = frame(&scene, 0, 10);
    let img = GrayImage::packed(&data, W as usize, H as usize).unwrap();
    let e = vo.process(&img, 0, &AuxMeasurements::default()).unwrap();
    assert_eq!(e.status, VoStatus::Lost);
    let e = vo.process(&img, 1, &AuxMeasurements { altitude_m: Some(2.0), ..Default::default() }).unwrap();
    assert_eq!(e.status, VoStatus::Ok);
    assert!((e.position_ned[2] + 2.0).abs() < 1e-12);
    // Wrong frame size is an error, not a panic.
    assert!(vo.process(&GrayImage::packed(&data[..100], 10, 10).unwrap(), 2, &AuxMeasurements::default()).is_err());
    assert!(GrayImage::packed(&data[..10], 10, 10).is_err());
}

#[test]
fn fusion_corrects_a_wrong_initial_altitude() {
    // ζ given 20 % too high (2.4 m for 2.0 m) and no measurement with the
    // first frame: the seed's pipeline scales every displacement by 1.2;
    // with fusion the altitude sensor (from frame 1 on) pulls z back and,
    // through the re-anchored homography, the scale of the motion with it.
    let scene = Scene::new("gravel.png", 0.006);
    let n = 24;
    let mut finals = Vec::new();
    let mut fused_cfg = VoConfig::fused();
    // 24 frames to converge in: the pull of 0.3 per frame. The default 0.1
    // is tuned for the sonar's noise when ζ is right from the first frame
    // (`vnav bench vo`) and takes about three times as long (0.13 m here).
    fused_cfg.fusion.altitude_weight = 0.3;
    let mut fast_cfg = VoConfig::fast_fused();
    fast_cfg.fusion.altitude_weight = 0.3;
    // A keyframe not re-anchored on every fused frame
    // (`ReferenceAnchor::Keyframe`): the altitude correction has to reach
    // the scale through the fusion's own state and the next keyframes.
    let mut fixed_cfg = fast_cfg.clone();
    fixed_cfg.fusion.reference_anchor = ReferenceAnchor::Keyframe;
    for cfg in [VoConfig::seed(), fused_cfg, fast_cfg, fixed_cfg] {
        let fused = cfg.fusion.enabled;
        let mut vo = VisualOdometry::new(VoConfig { initial_altitude_m: Some(2.4), ..cfg }, camera()).unwrap();
        let mut err = 0.0;
        for i in 0..n {
            let data = frame(&scene, i, n);
            let (p, e) = truth(i, n);
            let aux = if fused && i > 0 { AuxMeasurements { attitude: Some(e), altitude_m: Some(-p.z), on_ground: false } } else { AuxMeasurements::default() };
            let est = vo.process(&GrayImage::packed(&data, W as usize, H as usize).unwrap(), i as u64 * 33_333_333, &aux).unwrap();
            assert_eq!(est.status, VoStatus::Ok, "frame {i}");
            err = (Vector3::from(est.position_ned) - p).norm();
        }
        finals.push(err);
    }
    eprintln!("final error with ζ 20 % off: seed {:.3} m, fused {:.3} m, fast_fused {:.3} m, keyframe-anchored {:.3} m", finals[0], finals[1], finals[2], finals[3]);
    // Seed: ≈ 0.2·(1.6, 0.9, 2.3 m) ≈ 0.58 m off; fused: a few centimetres.
    assert!(finals[0] > 0.4);
    assert!(finals[1] < 0.1 && finals[1] < 0.2 * finals[0]);
    assert!(finals[2] < 0.1 && finals[2] < 0.2 * finals[0]);
    // Keyframe-anchored, the scale is corrected more slowly: a keyframe's
    // altitude error holds for its life (0.125 m measured).
    assert!(finals[3] < 0.3 * finals[0], "{}", finals[3]);
}

#[test]
fn altitude_from_a_chessboard_pattern() {
    // 10×7 squares of 6 cm (9×6 inner corners) on the ground, seen from
    // 1.5 m with 4° roll and 3° pitch: ζ from the homography within 1 %.
    let sq_px = 40;
    let (bw, bh) = (12 * sq_px, 9 * sq_px); // one white square of margin
    let mut board = vec![255u8; (bw * bh) as usize];
    for y in 0..bh {
        for x in 0..bw {
            let (cx, cy) = (x / sq_px - 1, y / sq_px - 1);
            if (0..10).contains(&cx) && (0..7).contains(&cy) && (cx + cy) % 2 == 0 {
                board[(y * bw + x) as usize] = 0;
            }
        }
    }
    let board = Mat::new_rows_cols_with_data(bh, bw, &board).unwrap().try_clone().unwrap();
    let cam = CameraModel::from_hfov(640, 480, 64f64.to_radians()).unwrap();
    let m_per_px = 0.06 / sq_px as f64;
    // board pixel (u, v) -> plane (north, east): centred below the camera
    let plane_from_board = nalgebra::Matrix3::new(0.0, -m_per_px, bh as f64 / 2.0 * m_per_px, m_per_px, 0.0, -(bw as f64) / 2.0 * m_per_px, 0.0, 0.0, 1.0);
    let pose = VehiclePose::from_euler(Vector3::new(0.02, -0.03, -1.5), &Euler::new(0.07, 0.05, 0.3));
    let hw = world_to_frame_homography(&cam.k(), &Mounting::default(), &pose);
    let img = warp_border(&board, &(hw * plane_from_board), 640, 480, opencv::core::BORDER_CONSTANT, 255.0);
    let data = bytes(&img);
    let fix = vnav_vo::pattern::chessboard_altitude(&GrayImage::packed(&data, 640, 480).unwrap(), (9, 6), 0.06, &cam).unwrap().expect("board found");
    eprintln!("chessboard: ζ {:.4} m (Eq. 3.18 fronto-parallel: {:.4} m), {} corners", fix.altitude_m, fix.eq318_altitude_m, fix.corners);
    assert!((fix.altitude_m - 1.5).abs() < 0.015, "{}", fix.altitude_m);
    assert!((fix.eq318_altitude_m - 1.5).abs() < 0.15);
    // No board in a texture frame.
    let scene = Scene::new("gravel.png", 0.006);
    let tex = bytes(&scene.render(&hw, 640, 480));
    assert!(vnav_vo::pattern::chessboard_altitude(&GrayImage::packed(&tex, 640, 480).unwrap(), (9, 6), 0.06, &cam).unwrap().is_none());
}

#[test]
fn deferred_keyframes_give_the_same_estimates() {
    // The service publishes a pose before describing a new keyframe
    // (`process_deferring` + `finish_reference`): the estimates must be those of `process`.
    let scene = Scene::new("gravel.png", 0.006);
    let n = 20;
    let cfg = VoConfig { initial_altitude_m: Some(2.0), ..VoConfig::fast_fused() };
    let (mut plain, mut deferring) = (VisualOdometry::new(cfg.clone(), camera()).unwrap(), VisualOdometry::new(cfg, camera()).unwrap());
    let mut finished = 0;
    for i in 0..n {
        let data = frame(&scene, i, n);
        let img = GrayImage::packed(&data, W as usize, H as usize).unwrap();
        let (p, e) = truth(i, n);
        let aux = AuxMeasurements { attitude: Some(e), altitude_m: Some(-p.z), on_ground: false };
        let a = plain.process(&img, i as u64 * 33_333_333, &aux).unwrap();
        let b = deferring.process_deferring(&img, i as u64 * 33_333_333, &aux).unwrap();
        assert_eq!(a, b, "frame {i}");
        // Every other keyframe is left for the next frame's start to finish.
        if i % 2 == 0 && deferring.finish_reference().unwrap() {
            assert!(b.new_reference && i > 0, "frame {i}: a pending keyframe that the estimate did not announce");
            finished += 1;
        }
    }
    assert!(finished > 0, "the flight made no keyframe after the first: the test does not test deferral");
}

/// A vertical flight at `rate` m/s, 30 frames/s, between `from` and `to` metres (a take-off's
/// climb, a landing's descent), on fast_fused with the IMU and altitude sensor: every frame's
/// status and the largest position error.
fn vertical(cfg: VoConfig, scene: &Scene, from: f64, to: f64, rate: f64) -> (Vec<VoStatus>, f64) {
    let n = ((to - from).abs() / rate * 30.0) as usize + 1;
    let z = |i: usize| from + (to - from) * i as f64 / (n - 1) as f64;
    let mut vo = VisualOdometry::new(VoConfig { initial_altitude_m: Some(from), ..cfg }, camera()).unwrap();
    let (mut statuses, mut worst) = (Vec::new(), 0.0f64);
    for i in 0..n {
        let p = Vector3::new(0.2 * i as f64 / n as f64, 0.0, -z(i));
        let e = Euler::new(0.0, 0.0, 0.0);
        let hw = world_to_frame_homography(&camera().k(), &Mounting::default(), &VehiclePose::from_euler(p, &e));
        let data = bytes(&scene.render(&hw, W, H));
        let aux = AuxMeasurements { attitude: Some(e), altitude_m: Some(z(i)), on_ground: false };
        let est = vo.process(&GrayImage::packed(&data, W as usize, H as usize).unwrap(), i as u64 * 33_333_333, &aux).unwrap();
        statuses.push(est.status);
        if est.status == VoStatus::Ok {
            worst = worst.max((Vector3::from(est.position_ned) - p).norm());
        }
    }
    (statuses, worst)
}

#[test]
fn a_climb_and_a_descent_renew_the_keyframe_instead_of_failing_against_it() {
    let scene = Scene::new("gravel.png", 0.003);
    for (name, from, to) in [("climb", 0.3, 1.5), ("descent", 1.5, 0.3)] {
        let (st, worst) = vertical(VoConfig::fast_fused(), &scene, from, to, 1.0);
        let bad = st.iter().filter(|s| **s != VoStatus::Ok).count();
        eprintln!("{name}: {} frames, {bad} not Ok, worst error {worst:.3} m", st.len());
        assert_eq!(bad, 0, "{name}: {st:?}");
        assert!(worst < 0.05, "{name}: worst error {worst}");
    }
    // The scale rule is what keeps the climb: the keyframe stays wholly in view as it shrinks,
    // so the overlap rule never renews it, and the frames fail against it.
    let mut without = VoConfig::fast_fused();
    without.keyframe.max_scale = f64::INFINITY;
    let (st, _) = vertical(without, &scene, 0.3, 1.5, 1.0);
    let bad = st.iter().filter(|s| **s != VoStatus::Ok).count();
    eprintln!("climb without the scale rule: {bad} of {} frames not Ok", st.len());
    assert!(bad > 0, "the climb without the scale rule: {st:?}");
}

#[test]
fn on_the_ground_the_pose_is_held_without_looking_at_the_frame() {
    let scene = Scene::new("gravel.png", 0.006);
    let n = 12;
    let mut vo = VisualOdometry::new(VoConfig { initial_altitude_m: Some(2.0), ..VoConfig::fast_fused() }, camera()).unwrap();
    let mut held = None;
    for i in 0..n {
        let (p, e) = truth(i, n);
        let on_ground = (4..8).contains(&i);
        let aux = AuxMeasurements { attitude: Some(e), altitude_m: Some(-p.z), on_ground };
        let est = vo.process(&GrayImage::packed(&frame(&scene, i, n), W as usize, H as usize).unwrap(), i as u64 * 33_333_333, &aux).unwrap();
        if i == 3 {
            held = Some(est.position_ned);
        }
        if on_ground {
            assert_eq!((est.status, est.reason), (VoStatus::Degraded, Some(vnav_vo::DegradeReason::OnGround)), "frame {i}");
            assert_eq!(est.position_ned, held.unwrap());
            assert_eq!(est.velocity_body, [0.0; 3]);
        } else {
            // Airborne again: matched against the last keyframe, no jump.
            assert_eq!(est.status, VoStatus::Ok, "frame {i}: {est:?}");
            assert!((Vector3::from(est.position_ned) - p).norm() < 0.05, "frame {i}");
        }
    }
}

#[test]
fn after_tracking_falls_back_the_next_frames_are_tracked_again() {
    // Level flight at 2 m: east 12 px a frame, then a jump of 60 px (frames lost on the way)
    // and west from there. Tracking cannot follow the jump; matching against the keyframe
    // can. The frames after it must be tracked again, not matched every frame from then on.
    let scene = Scene::new("gravel.png", 0.006);
    let px = 2.0 / camera().k()[(0, 0)];
    let east = |i: usize| -> f64 {
        let i = i as f64;
        if i <= 6.0 { 12.0 * i } else { 12.0 * 6.0 + 60.0 - 12.0 * (i - 7.0) }
    };
    let mut vo = VisualOdometry::new(VoConfig { initial_altitude_m: Some(2.0), ..VoConfig::fast_fused() }, camera()).unwrap();
    let mut fell_back = Vec::new();
    for i in 0..16 {
        let p = Vector3::new(0.0, east(i) * px, -2.0);
        let e = Euler::new(0.0, 0.0, 0.0);
        let hw = world_to_frame_homography(&camera().k(), &Mounting::default(), &VehiclePose::from_euler(p, &e));
        let data = bytes(&scene.render(&hw, W, H));
        let aux = AuxMeasurements { attitude: Some(e), altitude_m: Some(2.0), on_ground: false };
        let est = vo.process(&GrayImage::packed(&data, W as usize, H as usize).unwrap(), i as u64 * 33_333_333, &aux).unwrap();
        assert_eq!(est.status, VoStatus::Ok, "frame {i}: {est:?}");
        assert!((Vector3::from(est.position_ned) - p).norm() < 0.03, "frame {i}: {:?} vs {p}", est.position_ned);
        fell_back.push(est.tracking_fell_back);
    }
    eprintln!("fell back: {fell_back:?}");
    assert!(fell_back[7], "the jump was tracked? {fell_back:?}");
    assert!(fell_back[9..].iter().all(|f| !f), "tracking did not resume after the fall back: {fell_back:?}");
}
