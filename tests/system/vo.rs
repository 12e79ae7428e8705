//! The visual odometry service (`vnav-vo`) as a process: frames rendered by
//! vnav-sim's DownCamera along a short straight path go in on
//! camera/down/frame, the altitude on vehicle/state; vo/pose must answer
//! with the frame's seq and a trajectory within tolerance of the truth. A
//! missing calibration is a clear error exit.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use vnav_bus::Node;
use vnav_schemas::messages::{VehicleState, VoPose, VoStatus};
use vnav_schemas::{CameraId, FrameHeader, PixelFormat, topics};
use vnav_sim::render::{BodyPose, CameraConfig, DownCamera, GroundLayer, MipTexture, Scene, Texture, asset_dir};
use vnav_tests::{Proc, cmd, unique_vehicle};

const W: u32 = 320;
const H: u32 = 240;

fn camera() -> DownCamera {
    let tex = Arc::new(MipTexture::new(&Texture::from_path(&asset_dir().join("gravel.png")).unwrap()));
    let scene = Scene::new(GroundLayer { texture: tex, m_per_px: 0.004, origin_ne: [0.0, 0.0], z: 0.0 });
    DownCamera::new(&CameraConfig::ideal(W, H, 60.0), Arc::new(scene)).unwrap()
}

fn service_config(tag: &str, calibration: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vnav-vo-test-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let toml = dir.join("vo.toml");
    std::fs::write(&toml, format!("calibration = \"{calibration}\"\nmode = \"keyframe\"\nopencv_threads = 1\n")).unwrap();
    toml
}

/// Truth of frame k: 1.2 m north and 0.5 m east over 45 frames at 2 m.
fn truth(k: usize) -> Vector3<f64> {
    let s = k as f64 / 44.0;
    Vector3::new(1.2 * s, 0.5 * s, -2.0)
}

#[test]
fn rendered_frames_give_poses_with_their_seq_along_the_truth() {
    let v = unique_vehicle("vo");
    let mut cam = camera();
    let dir = std::env::temp_dir().join(format!("vnav-vo-test-cal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let yaml = dir.join("down.yaml");
    std::fs::write(&yaml, cam.to_opencv_yaml()).unwrap();
    let cfg = service_config("ok", &yaml.to_string_lossy());
    let mut c = cmd("vnav-vo", &v);
    c.arg("--config").arg(&cfg);
    let mut svc = Proc::spawn(c, "vnav-vo");
    assert!(svc.wait_stderr(Duration::from_secs(30), "subscribed"), "vnav-vo did not start: {:?}", svc.stderr());
    std::thread::sleep(Duration::from_millis(300));

    let mut node = Node::with("vo-test", &v, None, 0).unwrap();
    let fp = node.frame_publisher(&topics::CAMERA_DOWN).unwrap();
    let sp = node.publisher(&topics::VEHICLE_STATE).unwrap();
    let sub = node.subscribe(&topics::VO_POSE).unwrap();
    // The altitude sensor's ζ (Eq. 3.17) before the first frame.
    sp.publish(&VehicleState { altitude_sonar_m: Some(2.0), ..Default::default() }).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut buf = vec![0u8; (W * H) as usize];
    let mut got: Vec<VoPose> = Vec::new();
    let n = 45;
    for k in 0..n {
        cam.render_body(&BodyPose::from_euler(truth(k), 0.0, 0.0, 0.0), &mut buf, W as usize).unwrap();
        sp.publish(&VehicleState { altitude_sonar_m: Some(2.0), ..Default::default() }).unwrap();
        let seq = 100 + k as u64;
        let stamp = 1_000_000_000 + k as u64 * 33_333_333;
        fp.publish(&FrameHeader::raw(seq, stamp, CameraId::Down, PixelFormat::Gray8, W, H), |px| px.copy_from_slice(&buf)).unwrap();
        // Lock-step: wait for this frame's pose.
        let t0 = Instant::now();
        'wait: while t0.elapsed() < Duration::from_secs(5) {
            while let Some(p) = sub.recv().unwrap() {
                if p.frame_seq == seq {
                    got.push(p);
                    break 'wait;
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    assert!(svc.is_running(), "service died: {:?}", svc.stderr());
    assert!(got.len() >= n - 2, "only {} of {n} frames answered: {:?}", got.len(), svc.stderr());
    let mut sq = 0.0;
    for p in &got {
        let k = (p.frame_seq - 100) as usize;
        assert_eq!(p.status, VoStatus::Ok, "frame {k}: {p:?}");
        assert_eq!(p.stamp.stamp_ns, 1_000_000_000 + k as u64 * 33_333_333, "the pose carries its frame's time");
        assert!(p.processing_ms > 0.0);
        let e = (Vector3::from(p.position) - truth(k)).norm();
        sq += e * e;
        assert!(e < 0.05, "frame {k}: {:?} vs {}", p.position, truth(k));
    }
    let ate = (sq / got.len() as f64).sqrt();
    assert!(ate < 0.02, "ATE {ate}");
    let last = got.last().unwrap();
    assert!(last.velocity[0] > 0.5 && last.velocity[0] < 1.3, "u = {} m/s (truth 0.82)", last.velocity[0]);
}

/// A short stream recorded with `vnav record`, injected
/// with `vnav replay --fast` into a running vnav-vo, gives a trajectory
/// within tolerance of its truth (frames the VO skipped while busy are
/// simply not answered: it takes the latest frame).
#[test]
fn replayed_recording_gives_the_trajectory() {
    let v = unique_vehicle("vor");
    let mut cam = camera();
    let dir = std::env::temp_dir().join(format!("vnav-vo-test-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let yaml = dir.join("down.yaml");
    std::fs::write(&yaml, cam.to_opencv_yaml()).unwrap();
    let file = dir.join("flight.mcap");
    let mut rec = cmd("vnav", &v);
    rec.args(["record", "-o"]).arg(&file).args(["camera/down/frame", "vehicle/state", "--duration", "5"]);
    let mut rec = Proc::spawn(rec, "record");
    std::thread::sleep(Duration::from_millis(800));
    {
        let mut node = Node::with("vo-rec-test", &v, None, 0).unwrap();
        let fp = node.frame_publisher(&topics::CAMERA_DOWN).unwrap();
        let sp = node.publisher(&topics::VEHICLE_STATE).unwrap();
        let mut buf = vec![0u8; (W * H) as usize];
        for k in 0..45 {
            cam.render_body(&BodyPose::from_euler(truth(k), 0.0, 0.0, 0.0), &mut buf, W as usize).unwrap();
            sp.publish(&VehicleState { altitude_sonar_m: Some(2.0), ..Default::default() }).unwrap();
            fp.publish(&FrameHeader::raw(100 + k as u64, 1_000_000_000 + k as u64 * 33_333_333, CameraId::Down, PixelFormat::Gray8, W, H), |px| px.copy_from_slice(&buf)).unwrap();
            std::thread::sleep(Duration::from_millis(33));
        }
    }
    assert!(rec.wait_exit(Duration::from_secs(15)).is_some_and(|s| s.success()), "recorder failed: {:?}", rec.stderr());

    let v2 = unique_vehicle("vor2");
    let cfg = service_config("rec", &yaml.to_string_lossy());
    let mut c = cmd("vnav-vo", &v2);
    c.arg("--config").arg(&cfg);
    let mut svc = Proc::spawn(c, "vnav-vo");
    assert!(svc.wait_stderr(Duration::from_secs(30), "subscribed"), "vnav-vo did not start: {:?}", svc.stderr());
    let node = Node::with("vo-rec-sub", &v2, None, 0).unwrap();
    let sub = node.subscribe(&topics::VO_POSE).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut r = cmd("vnav", &v2);
    r.args(["replay"]).arg(&file).arg("--fast");
    let mut replay = Proc::spawn(r, "replay");
    assert!(replay.wait_exit(Duration::from_secs(30)).is_some_and(|s| s.success()), "{:?}", replay.stderr());
    let mut got: Vec<VoPose> = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        while let Some(p) = sub.recv().unwrap() {
            got.push(p);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(svc.is_running(), "service died: {:?}", svc.stderr());
    assert!(got.len() >= 5, "only {} poses: {:?}", got.len(), svc.stderr());
    for p in &got {
        let k = (p.frame_seq - 100) as usize;
        assert!(k < 45, "unknown frame_seq {}", p.frame_seq);
        assert_eq!(p.status, VoStatus::Ok, "frame {k}: {p:?}");
        let e = (Vector3::from(p.position) - truth(k)).norm();
        assert!(e < 0.05, "frame {k}: {:?} vs {}", p.position, truth(k));
    }
    assert!(got.windows(2).all(|w| w[1].frame_seq > w[0].frame_seq), "poses in frame order");
}

#[test]
fn missing_calibration_is_a_clear_error() {
    let v = unique_vehicle("voc");
    let cfg = service_config("nocal", "/nonexistent/down.yaml");
    let mut c = cmd("vnav-vo", &v);
    c.arg("--config").arg(&cfg);
    let mut p = Proc::spawn(c, "vnav-vo");
    let status = p.wait_exit(Duration::from_secs(20)).expect("did not exit");
    assert!(!status.success());
    let err = p.stderr().join("\n");
    assert!(err.contains("calibration") && err.contains("/nonexistent/down.yaml"), "{err}");
}
