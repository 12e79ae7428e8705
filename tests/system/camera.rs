//! Camera ingest as a process: `vnav-camera` on an EuRoC folder (one corrupt image in it)
//! publishes every good frame with its pixels and recorded intervals intact, skips the bad
//! one with one error line, and ends cleanly; paced by a consumer in lock-step; a missing
//! camera is one clear error and exit status 1.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use vnav_schemas::{Stamp, VoPose, topics};
use vnav_tests::{Proc, cmd, unique_vehicle};

const W: u32 = 64;
const H: u32 = 48;
const PERIOD_NS: u64 = 50_000_000;
const T0: u64 = 1_403_636_579_763_555_584;

fn pixel(k: u64, i: usize) -> u8 {
    ((i * 3 + k as usize * 37) % 256) as u8
}

/// An EuRoC folder of `n` gray 64×48 PNGs 50 ms apart; frame `corrupt` truncated.
fn euroc_folder(tag: &str, n: u64, corrupt: u64) -> PathBuf {
    let root = std::env::temp_dir().join(format!("vnav-sys-camera-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let data = root.join("mav0/cam0/data");
    std::fs::create_dir_all(&data).unwrap();
    let mut csv = String::from("#timestamp [ns],filename\n");
    for k in 0..n {
        let t = T0 + k * PERIOD_NS;
        let img = image::GrayImage::from_fn(W, H, |x, y| image::Luma([pixel(k, (y * W + x) as usize)]));
        let path = data.join(format!("{t}.png"));
        img.save(&path).unwrap();
        if k == corrupt {
            let b = std::fs::read(&path).unwrap();
            std::fs::write(&path, &b[..b.len() / 3]).unwrap();
        }
        csv.push_str(&format!("{t},{t}.png\n"));
    }
    std::fs::write(root.join("mav0/cam0/data.csv"), csv).unwrap();
    root
}

fn camera(vehicle: &str, source: &Path, config: &str) -> Proc {
    let cfg = source.join("camera.toml");
    std::fs::write(&cfg, config).unwrap();
    let mut c = cmd("vnav-camera", vehicle);
    c.arg("--config").arg(&cfg).arg("--source").arg(source);
    Proc::spawn(c, "camera")
}

#[test]
fn euroc_folder_frames_on_the_bus_corrupt_one_skipped() {
    let v = unique_vehicle("cam");
    let root = euroc_folder("rt", 6, 3);
    let bus = vnav_bus::Bus::new(&format!("test-cam-{}", std::process::id()), &v).unwrap();
    let frames = vnav_bus::FrameSubscriber::new(&bus, &topics::CAMERA_DOWN, Default::default()).unwrap();
    let started = vnav_bus::clock::monotonic_ns();
    let mut cam = camera(&v, &root, "source = \"unused\"\nstart_delay_ms = 800\n[pacing]\nmode = \"real_time\"\n");
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while got.len() < 5 && Instant::now() < deadline {
        let _ = frames.raw().wait(Duration::from_millis(100));
        while let Some(f) = frames.recv().unwrap() {
            let h = *f.header();
            assert_eq!((h.width, h.height, h.stride, h.format), (W, H, W, vnav_schemas::PixelFormat::Gray8));
            assert_eq!(h.camera, vnav_schemas::CameraId::Down);
            let bad = f.pixels().iter().enumerate().position(|(i, p)| *p != pixel(h.seq, i));
            assert_eq!(bad, None, "frame {} pixel corrupted", h.seq);
            got.push((h.seq, h.stamp_ns, vnav_bus::clock::monotonic_ns()));
        }
    }
    let status = cam.wait_exit(Duration::from_secs(10)).expect("camera did not end after the last frame");
    assert!(status.success(), "{:?}", cam.stderr());
    let seqs: Vec<u64> = got.iter().map(|g| g.0).collect();
    assert_eq!(seqs, vec![0, 1, 2, 4, 5], "frame 3 is corrupt: skipped, the others in order");
    // Recorded intervals kept exactly; the first stamp is the monotonic time at start.
    for g in &got {
        assert_eq!(g.1 - got[0].1, g.0 * PERIOD_NS);
    }
    assert!(got[0].1 > started && got[0].1 <= got[0].2, "first stamp {} not in [{started}, {}]", got[0].1, got[0].2);
    // Real time: frame 5 is published 5 recorded periods (250 ms) after frame 0's stamp, so
    // it cannot arrive sooner (receive times only add the subscriber's own delays, which a busy
    // machine makes long: the bound is on the stamp of the first, not on its arrival).
    let span = got[4].2 - got[0].1;
    assert!((240_000_000..1_500_000_000).contains(&span), "frame 5 arrived {span} ns after frame 0's stamp");
    let errors: Vec<String> = cam.stderr().iter().filter(|l| l.contains("ERROR")).cloned().collect();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(errors[0].contains("frame 3 of") && errors[0].contains(&format!("{}.png", T0 + 3 * PERIOD_NS)), "{}", errors[0]);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn lock_step_waits_for_the_consumer() {
    let v = unique_vehicle("cls");
    // Recorded 1 s apart: in lock-step the recorded pace does not matter.
    let root = euroc_folder("ls", 4, 99);
    let csv = root.join("mav0/cam0/data.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut fixed = String::new();
    for l in text.lines() {
        if let Some((t, _)) = l.split_once(',').filter(|_| !l.starts_with('#')) {
            let k = (t.parse::<u64>().unwrap() - T0) / PERIOD_NS;
            fixed.push_str(&format!("{},{t}.png\n", T0 + k * 1_000_000_000));
        } else {
            fixed.push_str(&format!("{l}\n"));
        }
    }
    std::fs::write(&csv, fixed).unwrap();
    let bus = vnav_bus::Bus::new(&format!("test-cls-{}", std::process::id()), &v).unwrap();
    let frames = vnav_bus::FrameSubscriber::new(&bus, &topics::CAMERA_DOWN, Default::default()).unwrap();
    let poses = vnav_bus::Publisher::new(&bus, &topics::VO_POSE).unwrap();
    let mut cam = camera(
        &v,
        &root,
        "source = \"unused\"\nstart_delay_ms = 800\n[pacing]\nmode = \"as_fast_as_consumed\"\nconsumers = [\"vo/pose\"]\ntimeout_ms = 5000\n",
    );
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while got.len() < 4 && Instant::now() < deadline {
        let _ = frames.raw().wait(Duration::from_millis(50));
        while let Some(f) = frames.recv().unwrap() {
            let h = *f.header();
            got.push((h.seq, h.stamp_ns, Instant::now()));
            // Answer after 300 ms: the next frame must not come before the answer.
            std::thread::sleep(Duration::from_millis(300));
            assert!(frames.recv().unwrap().is_none(), "frame published before the consumer answered {}", h.seq);
            poses.publish(&VoPose { stamp: Stamp { seq: h.seq, stamp_ns: h.stamp_ns }, frame_seq: h.seq, ..Default::default() }).unwrap();
        }
    }
    let status = cam.wait_exit(Duration::from_secs(10)).expect("camera did not end");
    assert!(status.success(), "{:?}", cam.stderr());
    assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), vec![0, 1, 2, 3]);
    for g in &got {
        assert_eq!(g.1 - got[0].1, g.0 * 1_000_000_000, "stamps keep the recorded 1 s intervals");
    }
    // Three recorded seconds went by in about 3 × 300 ms of consumer time.
    let span = got[3].2 - got[0].2;
    assert!(span >= Duration::from_millis(900) && span < Duration::from_millis(2500), "{span:?}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn missing_camera_is_one_clear_error_and_exit_1() {
    let v = unique_vehicle("cmiss");
    let mut c = cmd("vnav-camera", &v);
    c.args(["--source", "/dev/video97"]);
    let mut cam = Proc::spawn(c, "camera");
    let status = cam.wait_exit(Duration::from_secs(10)).expect("camera did not exit");
    assert_eq!(status.code(), Some(1));
    let errors: Vec<String> = cam.stderr().iter().filter(|l| l.contains("ERROR")).cloned().collect();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(errors[0].contains("camera /dev/video97 does not exist"), "{}", errors[0]);
}
