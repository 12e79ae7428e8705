//! The simulator as a process: `vnav-sim` in lock-step on a small scenario publishes
//! downward and frontal frames of the configured size with one `sim/truth` per frame instant
//! (same seq, same stamp), waits for its consumer (`vo/pose` answered by this test) before
//! the next downward frame, writes its calibration YAML, and answers a GCS heartbeat on
//! its MAVLink port with its own HEARTBEAT.

use std::collections::HashMap;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{HEARTBEAT_DATA, MavAutopilot, MavMessage, MavType};
use vnav_schemas::{CameraId, SimTruth, Stamp, VoPose, topics};
use vnav_tests::{Proc, cmd, unique_vehicle};

fn assets() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../services/sim/assets")
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

const SCENARIO: &str = r#"
[scenario]
name = "system-test"
seed = 5
[vehicle]
preset = "ardrone2"
[sim]
start_position = [0.0, 0.0, -1.5]
[world.ground]
texture = "grass.png"
m_per_px = 0.004
[[world.obstacles]]
kind = "panel"
width = 0.6
height = 1.8
position = [5.0, 0.0, 0.0]
velocity = [-1.0, 0.0, 0.0]
texture = "astronaut.png"
[cameras.down]
width = 160
height = 120
diagonal_fov_deg = 64.0
frame_rate_hz = 30.0
[cameras.front]
width = 128
height = 96
diagonal_fov_deg = 92.0
frame_rate_hz = 15.0
format = "bgr8"
[clock]
mode = "lockstep"
wait_for = ["vo/pose"]
timeout_s = 5.0
"#;

#[test]
fn lockstep_frames_truth_and_mavlink_heartbeat() {
    let v = unique_vehicle("sim");
    let dir = std::env::temp_dir().join(format!("vnav-sys-sim-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let bus = vnav_bus::Bus::new(&format!("test-sim-{}", std::process::id()), &v).unwrap();
    let down = vnav_bus::FrameSubscriber::new(&bus, &topics::CAMERA_DOWN, Default::default()).unwrap();
    let front = vnav_bus::FrameSubscriber::new(&bus, &topics::CAMERA_FRONT, Default::default()).unwrap();
    let truth = vnav_bus::Subscriber::new(&bus, &topics::SIM_TRUTH, Default::default()).unwrap();
    let answers = vnav_bus::Publisher::new(&bus, &topics::VO_POSE).unwrap();
    let port = free_udp_port();
    let mut c = cmd("vnav-sim", &v);
    c.arg("--scenario")
        .arg(&scenario)
        .arg("--assets")
        .arg(assets())
        .arg("--calib-dir")
        .arg(dir.join("calib"))
        .arg("--mavlink")
        .arg(format!("udpin:127.0.0.1:{port}"));
    let mut sim = Proc::spawn(c, "sim");

    // Frames: answer each downward frame with a VoPose of its seq, count what arrives.
    let mut down_seqs: Vec<(u64, u64)> = Vec::new();
    let mut front_seqs: Vec<(u64, u64)> = Vec::new();
    let mut truths: HashMap<u64, SimTruth> = HashMap::new();
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut held: Option<(u64, Instant)> = None;
    let mut blocked_ok = false;
    while down_seqs.len() < 40 && Instant::now() < deadline {
        while let Some(f) = down.recv().unwrap() {
            let h = *f.header();
            assert_eq!((h.camera, h.width, h.height, h.stride), (CameraId::Down, 160, 120, 160));
            assert_eq!(f.pixels().len(), 160 * 120);
            // A rendered ground, not a blank buffer.
            let (lo, hi) = f.pixels().iter().fold((255u8, 0u8), |(a, b), p| (a.min(*p), b.max(*p)));
            assert!(hi - lo > 20, "flat frame {lo}..{hi}");
            down_seqs.push((h.seq, h.stamp_ns));
            // Hold the answer to frame 10 for 400 ms: lock-step must not move on meanwhile.
            if h.seq == 10 && held.is_none() {
                held = Some((h.seq, Instant::now()));
            } else {
                answers.publish(&VoPose { stamp: Stamp { seq: h.seq, stamp_ns: h.stamp_ns }, frame_seq: h.seq, ..Default::default() }).unwrap();
            }
        }
        while let Some(f) = front.recv().unwrap() {
            let h = *f.header();
            assert_eq!((h.camera, h.width, h.height, h.stride), (CameraId::Front, 128, 96, 128 * 3));
            front_seqs.push((h.seq, h.stamp_ns));
        }
        while let Some(t) = truth.recv().unwrap() {
            truths.insert(t.stamp.seq, t);
        }
        if let Some((seq, since)) = held
            && since.elapsed() > Duration::from_millis(400)
            && !blocked_ok
        {
            assert_eq!(down_seqs.last().unwrap().0, seq, "the simulation went on without an answer");
            blocked_ok = true;
            answers.publish(&VoPose { frame_seq: seq, ..Default::default() }).unwrap();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(blocked_ok, "frame 10 never came: {:?}", down_seqs.last());
    assert!(down_seqs.len() >= 40, "only {} downward frames", down_seqs.len());
    // Every instant at 30 Hz has a downward frame: seqs 1, 2, 3, … and 1/30 s apart in stamps.
    for (i, w) in down_seqs.windows(2).enumerate() {
        assert_eq!(w[1].0, w[0].0 + 1, "gap after frame {i}");
        let dt = w[1].1 - w[0].1;
        assert!((32_000_000..=35_000_000).contains(&dt), "frame interval {dt} ns");
    }
    // The 15 Hz frontal camera shares every second instant.
    assert!(front_seqs.len() >= 15);
    for (seq, stamp) in &front_seqs {
        assert_eq!(seq % 2, 0);
        assert!(down_seqs.contains(&(*seq, *stamp)), "front frame {seq} has no downward twin");
    }
    // One truth per instant, with the frame's stamp; the vehicle hovers at 1.5 m.
    for (seq, stamp) in &down_seqs {
        let t = truths.get(seq).unwrap_or_else(|| panic!("no sim/truth for frame {seq}"));
        assert_eq!(t.stamp.stamp_ns, *stamp);
        assert!((t.position[2] + 1.5).abs() < 0.05, "{:?}", t.position);
    }
    // Calibration YAML of both cameras, in OpenCV's format.
    let yaml = std::fs::read_to_string(dir.join("calib/down.yaml")).unwrap();
    assert!(yaml.starts_with("%YAML:1.0") && yaml.contains("image_width: 160"), "{yaml}");
    assert!(std::fs::read_to_string(dir.join("calib/front.yaml")).unwrap().contains("image_width: 128"));

    // MAVLink: a GCS heartbeat in, the autopilot's HEARTBEAT (PX4, quadrotor) out.
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA { mavtype: MavType::MAV_TYPE_GCS, autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID, ..Default::default() });
    let mut buf = Vec::new();
    mavlink::write_v2_msg(&mut buf, mavlink::MavHeader { system_id: 255, component_id: 190, sequence: 0 }, &hb).unwrap();
    let mut got = None;
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut rx = vec![0u8; 2048];
    while got.is_none() && Instant::now() < deadline {
        sock.send_to(&buf, ("127.0.0.1", port)).unwrap();
        // Keep the lock-step clock going so the 1 Hz heartbeat comes due.
        while let Some(f) = down.recv().unwrap() {
            answers.publish(&VoPose { frame_seq: f.header().seq, ..Default::default() }).unwrap();
        }
        if let Ok((n, _)) = sock.recv_from(&mut rx) {
            for (h, m) in vnav_sim::mav::link::decode_bytes(&rx[..n]).messages {
                if let MavMessage::HEARTBEAT(d) = m {
                    got = Some((h, d));
                }
            }
        }
    }
    let (h, d) = got.expect("no HEARTBEAT from the simulator");
    assert_eq!((h.system_id, h.component_id), (1, 1));
    assert_eq!((d.mavtype, d.autopilot), (MavType::MAV_TYPE_QUADROTOR, MavAutopilot::MAV_AUTOPILOT_PX4));

    sim.terminate();
    assert!(sim.wait_exit(Duration::from_secs(5)).is_some_and(|s| s.success()), "vnav-sim did not stop cleanly");
    let _ = std::fs::remove_dir_all(&dir);
}
