//! The closed loop: `vnav fly` flies a short mission in lock-step on VO alone —
//! camera → VO → controller → gateway → the simulator's MAVLink autopilot — takes off, follows
//! the waypoints, lands within tolerance of the goal (against the simulator's truth) and
//! writes its summary and plot.

use std::net::{TcpListener, UdpSocket};
use std::path::PathBuf;
use std::time::Duration;

use vnav_tests::{Proc, cmd, unique_vehicle};

pub(crate) fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub(crate) fn out_dir() -> PathBuf {
    std::env::temp_dir().join(format!("vnav-fly-{}", unique_vehicle("out")))
}

/// `vnav fly deploy/missions/hop.toml` on its own bus domain and ports, output in `out`.
pub(crate) fn fly_hop(vehicle: &str, out: &std::path::Path, lockstep: bool) -> Proc {
    fly("deploy/missions/hop.toml", vehicle, out, lockstep)
}

/// `vnav fly <mission>` (a path from the repository root) on its own bus domain and ports.
pub(crate) fn fly(mission: &str, vehicle: &str, out: &std::path::Path, lockstep: bool) -> Proc {
    let mavlink = UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let link = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut c = cmd("vnav", vehicle);
    // The simulator writes its cameras' calibration under the run dir: not into the repository.
    c.env("VNAV_RUN_DIR", out);
    c.current_dir(repo()).args(["fly", mission, "--out"]).arg(out);
    if lockstep {
        c.arg("--lockstep");
    }
    c.args(["--mavlink-port", &mavlink.to_string(), "--link-port", &link.to_string()]);
    Proc::spawn(c, "vnav fly")
}

#[test]
fn a_lockstep_mission_on_vo_alone_lands_at_the_goal() {
    let (v, out) = (unique_vehicle("fly"), out_dir());
    let mut p = fly_hop(&v, &out, true);
    let status = p.wait_exit(Duration::from_secs(600)).unwrap_or_else(|| panic!("vnav fly did not finish in 10 min: {:?}", p.stderr()));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap_or_else(|e| {
        panic!("no summary.json ({e}); exit {status:?}; stderr: {:?}", p.stderr())
    }))
    .unwrap();
    let tail: Vec<String> = p.stderr().iter().rev().take(40).cloned().collect();
    assert!(summary["landed"].as_bool().unwrap(), "{summary}\n{tail:#?}");
    let err = summary["final_error_m"].as_f64().unwrap();
    assert!(err <= 0.5, "landed {err:.2} m from the goal: {summary}");
    // It flew the mission (3 m + 2 m), not a hop on the spot.
    let d = summary["distance_m"].as_f64().unwrap();
    assert!((4.5..12.0).contains(&d), "distance {d}: {summary}");
    assert!(summary["vo_final_error_xy_m"].as_f64().unwrap() < 0.5, "{summary}");
    assert_eq!(summary["obstacles_hit"].as_u64(), Some(0));
    assert!(summary["success"].as_bool().unwrap(), "{summary}");
    assert!(status.success(), "exit {status:?} for a successful flight");
    let svg = std::fs::read_to_string(out.join("flight.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("VO estimate"), "plot");
    let _ = std::fs::remove_dir_all(&out);
}

/// The pid in a launcher line `launch: started controller (pid 1234)` /
/// `launch: restarted controller (pid 1234, …`.
pub(crate) fn pid_in(line: &str) -> Option<i32> {
    let rest = &line[line.find("(pid ")? + 5..];
    rest.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

#[test]
fn a_controller_killed_mid_flight_means_hover_then_the_flight_resumes_without_a_jump() {
    use vnav_bus::Node;
    use vnav_schemas::{ControlMode, topics};

    let (v, out) = (unique_vehicle("flk"), out_dir());
    // Real time: the gateway's 200 ms staleness rule runs on the wall clock.
    let mut p = fly_hop(&v, &out, false);
    let node = Node::with("flykill", &v, None, 0).unwrap();
    let commands = node.subscribe(&topics::CONTROLLER_COMMAND).unwrap();

    // Wait until the controller is tracking the mission.
    let t0 = std::time::Instant::now();
    let mut tracking = 0;
    while tracking < 30 {
        assert!(t0.elapsed() < Duration::from_secs(240), "never tracking: {:?}", p.stderr().iter().rev().take(30).collect::<Vec<_>>());
        while let Some(c) = commands.recv().unwrap() {
            tracking = if c.mode == ControlMode::Track { tracking + 1 } else { 0 };
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let pid = p.stderr().iter().find(|l| l.contains("launch: started controller")).and_then(|l| pid_in(l)).expect("the controller's pid");
    let before: Vec<_> = std::iter::from_fn(|| commands.recv().unwrap()).collect();
    let last = before.last().cloned();
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let killed = std::time::Instant::now();

    // Hover within 200 ms (+ ticks and the log's way through the launcher): either the
    // gateway's own hover when the stream goes stale, or, when the launcher's restart beats
    // the 200 ms, the restarted controller's first commands, which hover until it has a
    // fresh pose of its own. Both are level with ϑ = 0.
    // The restarted controller counts from 1 again; anything newer than `last` is the dead one's.
    let restarted = |c: &vnav_schemas::ControllerCommand| last.as_ref().is_none_or(|l| c.stamp.seq < l.stamp.seq);
    let mut after = Vec::new();
    let mut hover_after = None;
    while killed.elapsed() < Duration::from_secs(5) && hover_after.is_none() {
        after.extend(std::iter::from_fn(|| commands.recv().unwrap()).filter(|c| restarted(c)));
        let gateway_hover = p.stderr().iter().any(|l| l.contains("hovering (level, holding altitude)"));
        // (A restarted controller that already has its pose ramps from hover: level.)
        let level = |c: &vnav_schemas::ControllerCommand| c.mode == ControlMode::Hover || (c.nav.roll.abs() < 0.05 && c.nav.pitch.abs() < 0.05);
        if gateway_hover || after.first().is_some_and(level) {
            hover_after = Some(killed.elapsed());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let hover_after = hover_after.unwrap_or_else(|| panic!("no hover after the kill: {:?}", p.stderr().iter().rev().take(20).collect::<Vec<_>>()));
    assert!(hover_after < Duration::from_millis(600), "hover {hover_after:?} after the kill");
    assert!(p.wait_stderr(Duration::from_secs(10), "restarted controller"), "the launcher did not restart the controller");

    // The restarted controller starts from hover, takes the flight up where it is (tracking
    // again) and ramps: no jump in the commanded tilt.
    let t1 = std::time::Instant::now();
    while !(after.len() >= 40 && after.iter().any(|c| c.mode == ControlMode::Track)) && t1.elapsed() < Duration::from_secs(30) {
        after.extend(std::iter::from_fn(|| commands.recv().unwrap()).filter(|c| restarted(c)));
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(after.iter().any(|c| c.mode == ControlMode::Track), "the restarted controller never tracked: {} commands", after.len());
    let first = &after[0];
    assert!(first.nav.roll.abs() < 0.05 && first.nav.pitch.abs() < 0.05, "first command after restart {first:?} (before the kill: {last:?})");
    for w in after.windows(2) {
        let (a, b) = (&w[0].nav, &w[1].nav);
        assert!((a.roll - b.roll).abs() < 0.08 && (a.pitch - b.pitch).abs() < 0.08, "setpoint jump {a:?} -> {b:?}");
    }

    // And the mission still completes.
    let status = p.wait_exit(Duration::from_secs(600)).expect("vnav fly did not finish");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["success"].as_bool().unwrap() && status.success(), "{summary}");
    let _ = std::fs::remove_dir_all(&out);
}
