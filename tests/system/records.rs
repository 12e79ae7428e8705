//! `vnav record` → `vnav replay`: identical messages; a recorder killed
//! mid-write leaves a readable file.

use std::time::Duration;

use vnav_tests::{Proc, cmd, unique_vehicle};

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("vnav-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn record_replay_round_trip_is_identical() {
    let v = unique_vehicle("rr");
    let file = tmp("rr.mcap");
    let mut rec = cmd("vnav", &v);
    rec.args(["record", "-o"]).arg(&file).args(["vo/pose", "camera/down/frame", "--duration", "4"]);
    let mut rec = Proc::spawn(rec, "record");
    std::thread::sleep(Duration::from_millis(700));
    let mut p = cmd("vnav-testpeer", &v);
    p.args(["pub-pose", "50", "50"]);
    let mut poses = Proc::spawn(p, "pub-pose");
    let mut f = cmd("vnav-testpeer", &v);
    f.args(["pub-frames", "camera/down/frame", "0", "20", "20"]);
    let mut frames = Proc::spawn(f, "pub-frames");
    assert!(poses.wait_exit(Duration::from_secs(10)).is_some_and(|s| s.success()));
    assert!(frames.wait_exit(Duration::from_secs(10)).is_some_and(|s| s.success()));
    assert!(rec.wait_exit(Duration::from_secs(10)).is_some_and(|s| s.success()), "recorder failed: {:?}", rec.stderr());

    // Replay into subscribers in other processes: every pose and every frame, intact.
    let v2 = unique_vehicle("rr2");
    let mut s = cmd("vnav-testpeer", &v2);
    s.args(["sub-pose", "50"]);
    let sub_pose = Proc::spawn(s, "sub-pose");
    sub_pose.expect_ready();
    let mut s = cmd("vnav-testpeer", &v2);
    s.args(["sub-frames", "camera/down/frame", "20"]);
    let mut sub_frames = Proc::spawn(s, "sub-frames");
    sub_frames.expect_ready();
    let mut r = cmd("vnav", &v2);
    r.args(["replay"]).arg(&file).arg("--fast");
    let mut replay = Proc::spawn(r, "replay");
    assert!(replay.wait_exit(Duration::from_secs(20)).is_some_and(|s| s.success()), "{:?}", replay.stderr());
    assert!(sub_frames.wait_exit(Duration::from_secs(10)).is_some_and(|s| s.success()), "frames not intact after replay");
    let mut seqs = Vec::new();
    while let Some(l) = sub_pose.line(Duration::from_millis(500)) {
        if let Some(s) = l.strip_prefix("pose ") {
            seqs.push(s.parse::<u64>().unwrap());
        }
    }
    assert_eq!(seqs, (0..50).collect::<Vec<_>>(), "replayed poses differ from the recorded ones");
}

#[test]
fn recording_killed_mid_write_stays_readable() {
    let v = unique_vehicle("rk");
    let file = tmp("killed.mcap");
    let mut f = cmd("vnav-testpeer", &v);
    f.args(["pub-frames", "camera/down/frame", "0", "0", "100"]);
    let _frames = Proc::spawn(f, "pub-frames");
    let mut rec = cmd("vnav", &v);
    rec.args(["record", "-o"]).arg(&file).args(["camera/down/frame"]);
    let mut rec = Proc::spawn(rec, "record");
    std::thread::sleep(Duration::from_secs(3));
    rec.kill9();
    assert!(std::fs::metadata(&file).unwrap().len() > 0, "recorder wrote nothing before the kill");

    let v2 = unique_vehicle("rk2");
    let mut s = cmd("vnav-testpeer", &v2);
    s.args(["sub-frames", "camera/down/frame", "0"]);
    let sub = Proc::spawn(s, "sub-frames");
    sub.expect_ready();
    let mut r = cmd("vnav", &v2);
    r.args(["replay"]).arg(&file).arg("--fast");
    let mut replay = Proc::spawn(r, "replay");
    assert!(replay.wait_exit(Duration::from_secs(20)).is_some_and(|s| s.success()), "{:?}", replay.stderr());
    assert!(replay.stderr().iter().any(|l| l.contains("ends early")), "replay should say the file was cut off");
    let mut n = 0;
    while sub.line(Duration::from_millis(500)).is_some_and(|l| l.starts_with("ok ")) {
        n += 1;
    }
    assert!(n >= 5, "only {n} frames readable from the killed recording");
}
