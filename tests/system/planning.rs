//! Planner and controller services: a mission from deploy/maps
//! planned around the obstacles; bad maps reported and survived; the
//! controller hovering until a fresh pose, tracking at ~50 Hz, and a
//! kill -9 restart that starts from hover without a jump.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use vnav_bus::Node;
use vnav_planner::OccupancyGrid;
use vnav_schemas::{
    ControlMode, ControllerCommand, Euler, MapRef, MissionPlan, PlannerPath, Stamp, VoPose, Waypoint, topics,
};
use vnav_tests::{Proc, cmd, unique_vehicle};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn wp(x: f64, y: f64, z: f64) -> Waypoint {
    Waypoint { x, y, z, yaw: 0.0 }
}

fn spawn(binary: &str, vehicle: &str, config: Option<&str>) -> Proc {
    let mut c = cmd(binary, vehicle);
    c.current_dir(repo());
    if let Some(cfg) = config {
        c.arg("--config").arg(repo().join(cfg));
    }
    let mut p = Proc::spawn(c, binary);
    assert!(p.wait_stderr(Duration::from_secs(10), "started"), "{binary} did not start: {:?}", p.stderr());
    p
}

fn wait_path(paths: &vnav_bus::Subscriber<PlannerPath>, timeout: Duration) -> Option<PlannerPath> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if let Some(p) = paths.recv().unwrap() {
            return Some(p);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

#[test]
fn planner_plans_around_the_map_and_survives_a_bad_map() {
    let v = unique_vehicle("pl");
    let mut planner = spawn("vnav-planner", &v, Some("deploy/config/planner.toml"));
    let mut node = Node::with("plantest", &v, None, 0).unwrap();
    let plans = node.publisher(&topics::MISSION_PLAN).unwrap();
    let paths = node.subscribe(&topics::PLANNER_PATH).unwrap();
    let health = node.subscribe(&topics::health("planner")).unwrap();
    std::thread::sleep(Duration::from_millis(300));

    let map_path = repo().join("deploy/maps/indoor.yaml");
    let (start, goal) = ([2.5, 2.5], [21.5, 13.5]);
    plans
        .publish(&MissionPlan {
            stamp: Stamp { seq: 1, stamp_ns: 1 },
            mission_id: 1,
            map: Some(MapRef { yaml_path: map_path.display().to_string() }),
            start: Some(wp(start[0], start[1], -1.5)),
            goal: Some(wp(goal[0], goal[1], -1.5)),
            waypoints: vec![],
            altitude_m: 1.5,
        })
        .unwrap();
    let path = wait_path(&paths, Duration::from_secs(10)).expect("no planner/path");
    assert_eq!(path.mission_id, 1);
    assert_eq!(path.planner, "sa");
    let (first, last) = (path.waypoints[0], *path.waypoints.last().unwrap());
    assert!((first.x - start[0]).hypot(first.y - start[1]) < 1e-9 && (last.x - goal[0]).hypot(last.y - goal[1]) < 1e-9);
    assert!(path.waypoints.iter().all(|w| (w.z + 1.5).abs() < 1e-9));
    // Every leg clear of obstacles and their 1 m safety boundary, on the same map.
    let map = OccupancyGrid::load(&map_path, 1.0).unwrap();
    for w in path.waypoints.windows(2) {
        assert!(map.segment_clear([w[0].x, w[0].y], [w[1].x, w[1].y]), "leg {:?} → {:?} crosses an obstacle", w[0], w[1]);
    }
    let direct = (goal[0] - start[0]).hypot(goal[1] - start[1]);
    assert!(path.length_m > direct + 0.1 && path.waypoints.len() > 2, "the indoor map forces a detour");

    // A bad map: one error, nothing published, the service lives on.
    plans
        .publish(&MissionPlan {
            stamp: Stamp { seq: 2, stamp_ns: 2 },
            mission_id: 2,
            map: Some(MapRef { yaml_path: "/nonexistent/map.yaml".into() }),
            start: Some(wp(1.0, 1.0, -1.5)),
            goal: Some(wp(5.0, 5.0, -1.5)),
            waypoints: vec![],
            altitude_m: 1.5,
        })
        .unwrap();
    assert!(planner.wait_stderr(Duration::from_secs(5), "mission 2: map /nonexistent/map.yaml"), "{:?}", planner.stderr());
    let t0 = Instant::now();
    let mut reported = false;
    while t0.elapsed() < Duration::from_secs(3) && !reported {
        while let Some(h) = health.recv().unwrap() {
            reported |= h.last_error.is_some_and(|e| e.contains("mission 2"));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(reported, "heartbeat did not carry the error");
    assert!(wait_path(&paths, Duration::from_millis(300)).is_none(), "a path was published for a bad map");
    // An unreachable goal (inside a wall) is an error too.
    plans
        .publish(&MissionPlan {
            stamp: Stamp { seq: 3, stamp_ns: 3 },
            mission_id: 3,
            map: Some(MapRef { yaml_path: map_path.display().to_string() }),
            start: Some(wp(2.5, 2.5, -1.5)),
            goal: Some(wp(0.5, 0.5, -1.5)),
            waypoints: vec![],
            altitude_m: 1.5,
        })
        .unwrap();
    assert!(planner.wait_stderr(Duration::from_secs(5), "mission 3"), "{:?}", planner.stderr());
    assert!(wait_path(&paths, Duration::from_millis(300)).is_none());
    // Waypoints without a map pass through.
    plans
        .publish(&MissionPlan {
            stamp: Stamp { seq: 4, stamp_ns: 4 },
            mission_id: 4,
            map: None,
            start: None,
            goal: None,
            waypoints: vec![wp(0.0, 0.0, -1.0), wp(3.0, 4.0, -1.0)],
            altitude_m: 0.0,
        })
        .unwrap();
    let p = wait_path(&paths, Duration::from_secs(5)).expect("no pass-through path");
    assert_eq!((p.mission_id, p.planner.as_str(), p.waypoints.len()), (4, "waypoints", 2));
    assert!((p.length_m - 5.0).abs() < 1e-9);
    assert!(planner.is_running());
}

/// Publishes a static pose at 50 Hz for `dur` and collects the commands.
struct Pump {
    poses: vnav_bus::Publisher<VoPose>,
    /// The path publisher: a late-joining (or restarted) controller gets the
    /// path from the topic's history when the publisher updates its
    /// connections, as a service's node does every 100 ms.
    paths: vnav_bus::Publisher<PlannerPath>,
    commands: vnav_bus::Subscriber<ControllerCommand>,
    seq: u64,
}

impl Pump {
    fn run(&mut self, dur: Duration, publish: bool) -> Vec<(Instant, ControllerCommand)> {
        let mut out = Vec::new();
        let t0 = Instant::now();
        while t0.elapsed() < dur {
            self.paths.raw().update_connections();
            if publish {
                self.seq += 1;
                let pose = VoPose {
                    stamp: Stamp { seq: self.seq, stamp_ns: vnav_bus::clock::monotonic_ns() },
                    frame_seq: self.seq,
                    position: [0.0, 0.0, -1.5],
                    attitude: Euler::default(),
                    ..Default::default()
                };
                self.poses.publish(&pose).unwrap();
            }
            while let Some(c) = self.commands.recv().unwrap() {
                out.push((Instant::now(), c));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        out
    }
}

fn is_hover(c: &ControllerCommand) -> bool {
    c.mode == ControlMode::Hover && c.nav.roll == 0.0 && c.nav.pitch == 0.0 && c.nav.climb_rate == 0.0
}

#[test]
fn controller_hovers_until_a_fresh_pose_tracks_at_50hz_and_restarts_without_a_jump() {
    let v = unique_vehicle("ct");
    let mut node = Node::with("ctltest", &v, None, 0).unwrap();
    let poses = node.publisher(&topics::VO_POSE).unwrap();
    let paths = node.publisher(&topics::PLANNER_PATH).unwrap();
    let commands = node.subscribe(&topics::CONTROLLER_COMMAND).unwrap();
    paths
        .publish(&PlannerPath {
            stamp: Stamp { seq: 1, stamp_ns: 1 },
            path_id: 1,
            mission_id: 1,
            waypoints: vec![wp(0.0, 0.0, -1.5), wp(10.0, 0.0, -1.5)],
            length_m: 10.0,
            planner: "test".into(),
        })
        .unwrap();
    let mut pump = Pump { poses, paths, commands, seq: 0 };
    let mut ctl = spawn("vnav-controller", &v, None);

    // No pose: hover, at ~50 Hz.
    let _ = pump.run(Duration::from_millis(300), false);
    let hover = pump.run(Duration::from_secs(1), false);
    assert!((40..=60).contains(&hover.len()), "{} commands in 1 s", hover.len());
    assert!(hover.iter().all(|(_, c)| is_hover(c)), "commands without a pose must be hover");

    // Fresh pose stream: tracking towards the waypoint 10 m north, ramped.
    let track = pump.run(Duration::from_secs(2), true);
    let first = track.iter().position(|(_, c)| c.mode == ControlMode::Track).expect("never tracked");
    assert!(track[..first].iter().all(|(_, c)| is_hover(c)));
    let slew = 2.5 * 0.02 * 1.5; // attitude slew limit per 20 ms period, with tick jitter
    for w in track[first.saturating_sub(1)..].windows(2) {
        assert!((w[1].1.nav.pitch - w[0].1.nav.pitch).abs() <= slew, "pitch jumped: {:?} → {:?}", w[0].1.nav, w[1].1.nav);
    }
    let last = track.last().unwrap().1.clone();
    assert!(last.mode == ControlMode::Track && last.nav.pitch < -0.05, "should pitch forward: {:?}", last.nav);
    let n = track.iter().filter(|(t, _)| t.duration_since(track[0].0) >= Duration::from_millis(500)).count();
    assert!((60..=90).contains(&n), "{n} commands in the last 1.5 s");
    assert!(last.source_seq > 0);

    // kill -9 and restart while the pose keeps coming: hover / small first, no jump.
    ctl.kill9();
    let _ = pump.run(Duration::from_millis(200), true);
    let _ctl2 = spawn("vnav-controller", &v, None);
    // Start-up time of the new process is not bounded on a busy machine: watch 3 s.
    let after = pump.run(Duration::from_secs(3), true);
    assert!(!after.is_empty(), "restarted controller published nothing");
    let c0 = after[0].1.clone();
    assert!(is_hover(&c0) || c0.nav.pitch.abs() <= slew, "first command after restart jumped: {c0:?}");
    for w in after.windows(2) {
        assert!((w[1].1.nav.pitch - w[0].1.nav.pitch).abs() <= slew, "pitch jumped after restart: {:?} → {:?}", w[0].1.nav, w[1].1.nav);
    }
    assert!(after.iter().any(|(_, c)| c.mode == ControlMode::Track), "restarted controller did not resume tracking");
}
