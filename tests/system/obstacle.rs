//! The obstacle detection service (`vnav-obstacle`) as a process: rendered
//! frontal frames (vnav-sim FrontCamera) of an approach towards a textured
//! panel go in on camera/front/frame with the speed on vehicle/state, and
//! obstacle/state must say "detected" before the panel is closer than 0.5 m
//! and not while it is farther than 3 m; a textureless wall is "cannot see";
//! a missing calibration is a clear error exit.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use vnav_bus::Node;
use vnav_schemas::messages::{ObstacleState, VehicleState};
use vnav_schemas::{CameraId, FrameHeader, PixelFormat, topics};
use vnav_sim::render::{BodyPose, CameraConfig, FrontCamera, GroundLayer, Mapping, MipTexture, Obstacle, Scene, Surface, Texture, asset_dir};
use vnav_tests::{Proc, cmd, unique_vehicle};

const W: u32 = 640;
const H: u32 = 360;

fn camera(scene: Scene) -> FrontCamera {
    let mut c = CameraConfig::front_default();
    c.width = W;
    c.height = H;
    c.seed = 5;
    FrontCamera::new(&c, Arc::new(scene)).unwrap()
}

fn texture(name: &str) -> Arc<MipTexture> {
    Arc::new(MipTexture::new(&Texture::from_path(&asset_dir().join(name)).unwrap()))
}

fn ground() -> Scene {
    Scene::new(GroundLayer { texture: texture("grass.png"), m_per_px: 0.005, origin_ne: [0.0, 0.0], z: 0.0 })
}

/// Writes the camera's calibration and a service config; returns the config path.
fn service_config(tag: &str, cam: &FrontCamera) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vnav-obstacle-test-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let yaml = dir.join("front.yaml");
    std::fs::write(&yaml, cam.to_opencv_yaml()).unwrap();
    let toml = dir.join("obstacle.toml");
    std::fs::write(&toml, format!("calibration = \"{}\"\n[detector]\nrule = \"speed_adaptive\"\n", yaml.display())).unwrap();
    toml
}

fn start(vehicle: &str, config: &PathBuf) -> Proc {
    let mut c = cmd("vnav-obstacle", vehicle);
    c.arg("--config").arg(config);
    let mut p = Proc::spawn(c, "vnav-obstacle");
    assert!(p.wait_stderr(Duration::from_secs(30), "subscribed"), "vnav-obstacle did not start: {:?}", p.stderr());
    std::thread::sleep(Duration::from_millis(200));
    p
}

/// Publishes rendered frames, one at a time, each after a vehicle/state with
/// forward speed `speed`; `pose(k)` gives (body pose, surface distance) of
/// frame k. Returns (distance, state) for every obstacle/state answered.
fn fly(vehicle: &str, cam: &mut FrontCamera, frames: usize, speed: f64, pose: impl Fn(usize) -> (BodyPose, f64)) -> Vec<(f64, ObstacleState)> {
    let mut node = Node::with("obstacle-test", vehicle, None, 0).unwrap();
    let fp = node.frame_publisher(&topics::CAMERA_FRONT).unwrap();
    let sp = node.publisher(&topics::VEHICLE_STATE).unwrap();
    let sub = node.subscribe(&topics::OBSTACLE_STATE).unwrap();
    let mut buf = vec![0u8; (W * H) as usize];
    let mut got = Vec::new();
    let mut answered = 0usize;
    for k in 0..frames {
        let (body, dist) = pose(k);
        cam.render_body(&body, &mut buf, W as usize).unwrap();
        let stamp = 1_000_000_000 + (k as u64) * 33_333_333;
        let state = VehicleState { local_velocity: Some([speed, 0.0, 0.0]), ..Default::default() };
        sp.publish(&state).unwrap();
        let seq = k as u64 + 1;
        fp.publish(&FrameHeader::raw(seq, stamp, CameraId::Front, PixelFormat::Gray8, W, H), |px| px.copy_from_slice(&buf)).unwrap();
        // Lock-step: wait for this frame's answer (none while the detector
        // has no reference frame yet: only a short wait until the first one).
        let wait = if answered == 0 { Duration::from_millis(400) } else { Duration::from_secs(3) };
        let t0 = Instant::now();
        'wait: while t0.elapsed() < wait {
            while let Some(s) = sub.recv().unwrap() {
                if s.frame_seq == seq {
                    answered += 1;
                    got.push((dist, s));
                    break 'wait;
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    got
}

#[test]
fn approach_to_a_textured_panel_is_detected_in_time() {
    let v = unique_vehicle("obs");
    let mut scene = ground();
    let x_panel = 4.2;
    let photo = Surface::Textured { texture: texture("astronaut.png"), mapping: Mapping::Fit, tint: [1.0; 3] };
    scene.obstacles.push(Obstacle::panel(Vector3::new(x_panel, 0.05, 0.0), 0.0, 0.6, 1.8, photo));
    let mut cam = camera(scene);
    let cfg = service_config("panel", &cam);
    let mut svc = start(&v, &cfg);
    let speed = 1.0;
    let frames = ((x_panel - 0.35) / speed * 30.0) as usize;
    let got = fly(&v, &mut cam, frames, speed, |k| {
        let x = speed * k as f64 / 30.0;
        (BodyPose::from_euler(Vector3::new(x, 0.0, -1.2), 0.0, 0.0, 0.0), x_panel - x)
    });
    assert!(svc.is_running(), "service died: {:?}", svc.stderr());
    let far: Vec<_> = got.iter().filter(|(d, _)| *d > 3.0).collect();
    assert!(far.len() >= 10, "too few answers while far: {} of {} ({:?})", far.len(), got.len(), svc.stderr());
    assert!(far.iter().all(|(_, s)| !s.detected), "detected while > 3 m away: {:?}", far.iter().filter(|(_, s)| s.detected).map(|(d, _)| d).collect::<Vec<_>>());
    let first = got.iter().find(|(_, s)| s.detected).map(|(d, s)| (*d, s.clone()));
    let (d, s) = first.unwrap_or_else(|| panic!("never detected; ratios {:?}", got.iter().map(|(d, s)| (*d, s.ratio_mkp, s.ratio_c)).collect::<Vec<_>>()));
    assert!(d >= 0.5, "first detected only {d:.2} m away");
    assert_eq!((s.image_width, s.image_height), (W, H));
    assert!(s.hull_current.len() >= 3 && s.ratio_c >= 1.0 && s.processing_ms > 0.0, "{s:?}");
    // The panel is in the middle of the image: the hull lies inside it.
    let xs: Vec<f32> = s.hull_current.iter().map(|p| p[0]).collect();
    assert!(xs.iter().all(|x| (100.0..540.0).contains(x)), "hull {xs:?}");
}

#[test]
fn textureless_wall_is_cannot_see() {
    let v = unique_vehicle("obw");
    let mut scene = ground();
    scene.obstacles.push(Obstacle::panel(Vector3::new(1.0, 0.0, 0.0), 0.0, 8.0, 3.0, Surface::Flat { rgb: [170, 170, 165] }));
    let mut cam = camera(scene);
    let cfg = service_config("wall", &cam);
    let mut svc = start(&v, &cfg);
    // Hovering 1 m in front of it.
    let got = fly(&v, &mut cam, 30, 0.0, |_| (BodyPose::from_euler(Vector3::new(0.0, 0.0, -1.2), 0.0, 0.0, 0.0), 1.0));
    assert!(svc.is_running(), "service died: {:?}", svc.stderr());
    assert!(got.len() >= 5, "only {} answers: {:?}", got.len(), svc.stderr());
    assert!(got.iter().all(|(_, s)| s.cannot_see && !s.detected), "{:?}", got.iter().map(|(_, s)| (s.cannot_see, s.detected)).collect::<Vec<_>>());
}

#[test]
fn missing_calibration_is_a_clear_error() {
    let v = unique_vehicle("obc");
    let dir = std::env::temp_dir().join(format!("vnav-obstacle-test-nocal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let toml = dir.join("obstacle.toml");
    std::fs::write(&toml, "calibration = \"/nonexistent/front.yaml\"\n").unwrap();
    let mut c = cmd("vnav-obstacle", &v);
    c.arg("--config").arg(&toml);
    let mut p = Proc::spawn(c, "vnav-obstacle");
    let status = p.wait_exit(Duration::from_secs(20)).expect("did not exit");
    assert!(!status.success());
    std::thread::sleep(Duration::from_millis(200)); // the last stderr lines
    assert!(p.stderr().iter().any(|l| l.contains("/nonexistent/front.yaml")), "{:?}", p.stderr());
}
