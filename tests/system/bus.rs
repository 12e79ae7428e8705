//! The iceoryx2 bus between processes: contents intact, kill -9 on either side.

use std::time::Duration;

use vnav_tests::{Proc, cmd, unique_vehicle};

fn peer(vehicle: &str, args: &[&str], name: &str) -> Proc {
    let mut c = cmd("vnav-testpeer", vehicle);
    c.args(args);
    let p = Proc::spawn(c, name);
    p.expect_ready();
    p
}

#[test]
fn frames_cross_processes_intact() {
    let v = unique_vehicle("f");
    let mut sub = peer(&v, &["sub-frames", "camera/down/frame", "40"], "sub");
    let _publ = peer(&v, &["pub-frames", "camera/down/frame", "0", "0", "100"], "pub");
    let status = sub.wait_exit(Duration::from_secs(20)).expect("subscriber did not finish");
    assert!(status.success(), "subscriber found a corrupted frame: {:?}", sub.stderr());
}

#[test]
fn kill9_publisher_then_restart() {
    let v = unique_vehicle("kp");
    let mut sub = peer(&v, &["sub-frames", "camera/down/frame", "0"], "sub");
    let mut a = peer(&v, &["pub-frames", "camera/down/frame", "0", "0", "100"], "pub-a");
    assert!(sub.wait_for(Duration::from_secs(5), |l| l.starts_with("ok ")).is_some(), "no frame from the first publisher");
    a.kill9();
    // The restarted publisher numbers its frames from 100000 on.
    let mut c = cmd("vnav-testpeer", &v);
    c.args(["pub-frames", "camera/down/frame", "100000", "0", "100"]);
    let mut b = Proc::spawn(c, "pub-b");
    b.expect_ready();
    let got = sub.wait_for(Duration::from_secs(5), |l| l.strip_prefix("ok ").and_then(|s| s.parse::<u64>().ok()).is_some_and(|s| s >= 100000));
    let (_, took) = got.expect("subscriber never received from the restarted publisher");
    assert!(took < Duration::from_secs(1), "recovery took {took:?}");
    assert!(b.is_running(), "restarted publisher died: {:?}", b.stderr());
    assert!(sub.is_running(), "subscriber died: {:?}", sub.stderr());
    let errs: Vec<_> = b.stderr().iter().filter(|l| l.contains("ERROR") || l.to_lowercase().contains("stale")).cloned().collect();
    assert!(errs.is_empty(), "restarted publisher reported: {errs:?}");
}

#[test]
fn kill9_subscriber_then_restart() {
    let v = unique_vehicle("ks");
    let mut publ = peer(&v, &["pub-frames", "camera/down/frame", "0", "0", "100"], "pub");
    let mut a = peer(&v, &["sub-frames", "camera/down/frame", "0"], "sub-a");
    assert!(a.wait_for(Duration::from_secs(5), |l| l.starts_with("ok ")).is_some());
    a.kill9();
    std::thread::sleep(Duration::from_millis(300));
    assert!(publ.is_running(), "publisher died after its subscriber was killed: {:?}", publ.stderr());
    let mut c = cmd("vnav-testpeer", &v);
    c.args(["sub-frames", "camera/down/frame", "0"]);
    let mut b = Proc::spawn(c, "sub-b");
    b.expect_ready();
    let (_, took) = b.wait_for(Duration::from_secs(5), |l| l.starts_with("ok ")).expect("restarted subscriber got nothing");
    assert!(took < Duration::from_secs(1), "recovery took {took:?}");
    assert!(publ.is_running());
    let errs: Vec<_> = b.stderr().iter().filter(|l| l.contains("ERROR")).cloned().collect();
    assert!(errs.is_empty(), "restarted subscriber reported: {errs:?}");
}

#[test]
fn late_joiner_gets_the_last_state() {
    let v = unique_vehicle("lj");
    // The publisher sends three poses and then only lives on: state topics
    // keep the last sample for subscribers that join later.
    let _publ = peer(&v, &["pub-pose", "3", "100", "linger"], "pub");
    std::thread::sleep(Duration::from_millis(300));
    let sub = peer(&v, &["sub-pose", "1"], "late");
    let (line, _) = sub.wait_for(Duration::from_secs(3), |l| l.starts_with("pose ")).expect("late joiner got no state");
    assert_eq!(line, "pose 2", "late joiner should get the newest sample");
}
