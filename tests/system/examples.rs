//! The examples of `examples/` are documentation that runs: the minimal service answers poses
//! on a real bus and stops cleanly on SIGTERM, and the minimal lock-step flight reaches its goal,
//! the same way every time, and says so in its exit status when it does not.

use std::process::Command;
use std::time::{Duration, Instant};

use vnav_schemas::{ControlMode, ControllerCommand, ServiceState, topics};
use vnav_tests::{Proc, bin, cmd, unique_vehicle};

use crate::fly::repo;

#[test]
fn minimal_service_answers_every_pose_and_stops_cleanly() {
    let v = unique_vehicle("exs");
    let bus = vnav_bus::Bus::new(&format!("test-ex-{}", std::process::id()), &v).unwrap();
    // Commands are not replayed to late joiners: subscribe before the service publishes.
    let commands = vnav_bus::Subscriber::<ControllerCommand>::new(&bus, &topics::CONTROLLER_COMMAND, Default::default()).unwrap();
    let health = vnav_bus::Subscriber::new(&bus, &topics::health("example-minimal"), Default::default()).unwrap();
    let mut service = Proc::spawn(cmd("vnav-example-minimal-service", &v), "minimal-service");
    assert!(service.wait_stderr(Duration::from_secs(20), "started"), "the service did not start: {:?}", service.stderr());
    // Poses at 20 Hz, at 1 m altitude (z = −1), seq from 0.
    let mut c = cmd("vnav-testpeer", &v);
    c.args(["pub-pose", "0", "20"]);
    let poses = Proc::spawn(c, "pub-pose");
    poses.expect_ready();

    let mut got: Vec<ControllerCommand> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(15);
    while got.len() < 10 && Instant::now() < deadline {
        while let Some(m) = commands.recv().unwrap() {
            got.push(m);
        }
        commands.raw().wait(Duration::from_millis(100)).unwrap();
    }
    assert!(got.len() >= 10, "{} commands in 15 s: {:?}", got.len(), service.stderr());
    for m in &got {
        // 1 m up, holding 1.5 m at 0.5 m/s per metre: climb at 0.25 m/s, level, hovering.
        assert!((m.nav.climb_rate - 0.25).abs() < 1e-12, "climb rate {}: {m:?}", m.nav.climb_rate);
        assert_eq!((m.nav.roll, m.nav.pitch, m.nav.yaw), (0.0, 0.0, 0.0), "{m:?}");
        assert_eq!(m.mode, ControlMode::Hover, "{m:?}");
    }
    // One command per pose, in order: the service's count and the poses' seq step together.
    for w in got.windows(2) {
        assert_eq!(w[1].stamp.seq, w[0].stamp.seq + 1, "a command is missing: {:?} then {:?}", w[0], w[1]);
        assert_eq!(w[1].source_seq, w[0].source_seq + 1, "a pose went unanswered: {:?} then {:?}", w[0], w[1]);
    }

    // The heartbeat that `Node::run` publishes: running, no error.
    let beat = health.latest().unwrap().expect("no heartbeat on health/example-minimal");
    assert_eq!((beat.service.as_str(), beat.state, beat.last_error.as_deref()), ("example-minimal", ServiceState::Running, None), "{beat:?}");

    // SIGTERM ends the event loop and the service exits 0.
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(service.child.id() as i32, libc::SIGTERM) };
    let status = service.wait_exit(Duration::from_secs(5)).expect("the service did not stop within 5 s of SIGTERM");
    assert!(status.success(), "exit {status:?}: {:?}", service.stderr());
    let err = service.stderr();
    assert!(err.iter().any(|l| l.contains("stop requested")), "{err:?}");
    assert!(!err.iter().any(|l| l.contains("ERROR")), "{err:?}");
}

/// Runs the lock-step flight example from the repository root; its exit status and stdout.
fn lockstep_flight(args: &[&str]) -> (std::process::ExitStatus, Vec<String>, Vec<String>) {
    let mut c = Command::new(bin("vnav-example-lockstep-flight"));
    c.current_dir(repo()).args(args);
    let mut p = Proc::spawn(c, "lockstep-flight");
    let status = p.wait_exit(Duration::from_secs(300)).expect("the lock-step flight did not finish in 5 min");
    let mut out = Vec::new();
    while let Some(l) = p.line(Duration::from_secs(1)) {
        out.push(l);
    }
    (status, out, p.stderr().to_vec())
}

fn value<'a>(out: &'a [String], prefix: &str) -> &'a str {
    out.iter().find_map(|l| l.strip_prefix(prefix)).unwrap_or_else(|| panic!("no line `{prefix}…` in {out:?}")).trim()
}

#[test]
fn lockstep_flight_reaches_the_goal_deterministically() {
    let (status, out, err) = lockstep_flight(&["deploy/scenarios/hop.toml"]);
    assert!(status.success(), "exit {status:?}: {out:?} {err:?}");
    assert!(value(&out, "scenario hop:").starts_with("3 waypoints"), "{out:?}");
    // The goal is the last waypoint of the hop, (−3, 2, −1.5).
    let end: Vec<f64> = value(&out, "final position (NED, m):").split_whitespace().map(|x| x.parse().unwrap()).collect();
    let miss = ((end[0] + 3.0).powi(2) + (end[1] - 2.0).powi(2) + (end[2] + 1.5).powi(2)).sqrt();
    assert!(miss < 0.15, "ended at {end:?}, {miss:.3} m from the goal: {out:?}");
    let said: f64 = value(&out, "distance to the goal:").trim_end_matches(" m").parse().unwrap();
    assert!((said - miss).abs() < 0.002, "says {said} m, is {miss} m: {out:?}");
    // Took off, flew 3 m and 2 m at up to 5 m/s, and settled: seconds, not the 120 s timeout.
    let t: f64 = value(&out, "scenario hop: 3 waypoints,").trim_end_matches(" s simulated").parse().unwrap();
    assert!((2.0..60.0).contains(&t), "{t} s: {out:?}");
    // Lock-step and seeded: the same flight, to the printed digit.
    let (_, again, _) = lockstep_flight(&["deploy/scenarios/hop.toml"]);
    assert_eq!(out, again);
}

#[test]
fn lockstep_flight_fails_when_the_goal_is_out_of_reach() {
    // 1 km away: more than the 120 s of simulated time the example allows at 5 m/s.
    let dir = std::env::temp_dir().join(unique_vehicle("exfar"));
    std::fs::create_dir_all(&dir).unwrap();
    let far = dir.join("far.toml");
    std::fs::write(
        &far,
        "[scenario]\nname = \"far\"\n[vehicle]\npreset = \"ardrone2\"\n[world.ground]\ntexture = \"grass.png\"\nm_per_px = 0.004\n\
         [mission]\nwaypoints = [[0.0, 0.0, -1.5], [1000.0, 0.0, -1.5]]\n",
    )
    .unwrap();
    let (status, out, err) = lockstep_flight(&[far.to_str().unwrap()]);
    assert!(!status.success(), "a flight that cannot reach its goal exited 0: {out:?}");
    let said: f64 = value(&out, "distance to the goal:").trim_end_matches(" m").parse().unwrap();
    assert!(said > 100.0, "{out:?}");
    assert!(err.iter().any(|l| l.contains("did not reach the goal")), "{err:?}");

    // A scenario that is not there: an error naming the file, not a flight.
    let missing = dir.join("missing.toml");
    let (status, out, err) = lockstep_flight(&[missing.to_str().unwrap()]);
    assert!(!status.success() && out.is_empty(), "{out:?}");
    assert!(err.iter().any(|l| l.contains("missing.toml")), "{err:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
