use super::*;
use vnav_schemas::{Euler, FreeZones as MsgZones, MissionAction, ObstacleState as MsgObstacle};

const MS: u64 = 1_000_000;
/// One tick at 50 Hz (ns).
const TICK: u64 = 20 * MS;

fn truth_cfg() -> ServiceConfig {
    ServiceConfig { pose_source: PoseSource::SimTruth, ..Default::default() }
}

fn wp(x: f64, y: f64, z: f64, yaw: f64) -> vnav_schemas::Waypoint {
    vnav_schemas::Waypoint { x, y, z, yaw }
}

fn path(mission_id: u64, path_id: u64, planner: &str, waypoints: Vec<vnav_schemas::Waypoint>) -> PlannerPath {
    PlannerPath { mission_id, path_id, waypoints, planner: planner.into(), ..Default::default() }
}

fn mission(mission_id: u64, action: MissionAction) -> MissionCommand {
    MissionCommand { mission_id, action, ..Default::default() }
}

fn obstacle(detected: bool, zones: f32) -> MsgObstacle {
    MsgObstacle {
        detected,
        free_zones: MsgZones { left: zones, right: zones, up: zones, down: zones },
        outer: vnav_schemas::OuterPoints { left: [280.0, 240.0], right: [360.0, 240.0], up: [320.0, 200.0], down: [320.0, 280.0] },
        ..Default::default()
    }
}

fn texts(out: &Output) -> Vec<&str> {
    out.reports.iter().map(|r| r.text.as_str()).collect()
}

/// A service fed the simulator's truth: the vehicle sits at `position` with heading `yaw`
/// (what a test sets), a pose every tick, stamped with the receive time.
struct Flight {
    s: ControllerService,
    t: u64,
    seq: u64,
    position: [f64; 3],
    velocity: [f64; 3],
    yaw: f64,
}

impl Flight {
    fn new(cfg: ServiceConfig, position: [f64; 3]) -> Self {
        Self::at(cfg, position, 0.0)
    }

    fn at(cfg: ServiceConfig, position: [f64; 3], yaw: f64) -> Self {
        let mut f = Self { s: ControllerService::new(cfg).unwrap(), t: 1_000 * MS, seq: 0, position, velocity: [0.0; 3], yaw };
        // A state topic's historic sample: not live yet.
        f.pose();
        f
    }

    fn truth(&mut self) -> SimTruth {
        self.seq += 1;
        SimTruth {
            stamp: Stamp { seq: self.seq, stamp_ns: self.t },
            position: self.position,
            velocity: self.velocity,
            attitude: Euler { roll: 0.0, pitch: 0.0, yaw: self.yaw },
            rates: [0.0; 3],
        }
    }

    /// A pose arrives now.
    fn pose(&mut self) -> Output {
        let m = self.truth();
        self.s.on_truth(self.t, &m);
        self.s.inputs_done(self.t)
    }

    /// 20 ms on: a pose, then the tick; the tick's command.
    fn step(&mut self) -> ControllerCommand {
        self.t += TICK;
        assert!(self.pose().command.is_none(), "stepping on the tick: a pose alone is no step");
        self.s.tick(self.t).command.expect("a command every tick")
    }

    /// 20 ms on without a pose: the tick's output.
    fn tick_only(&mut self) -> Output {
        self.t += TICK;
        self.s.tick(self.t)
    }

    fn path(&mut self, p: &PlannerPath) -> Output {
        self.s.on_path(self.t, p);
        self.s.inputs_done(self.t)
    }

    fn mission(&mut self, mission_id: u64, action: MissionAction) -> Output {
        self.s.on_mission(&mission(mission_id, action));
        self.s.inputs_done(self.t)
    }

    fn obstacle(&mut self, o: &MsgObstacle) {
        self.s.on_obstacle(self.t, o);
        assert!(self.s.inputs_done(self.t).command.is_none());
    }

    fn follower_waypoints(&self) -> Option<Vec<(f64, f64, f64)>> {
        self.s.controller().follower().map(|f| f.waypoints()[f.current_index()..].iter().map(|w| (w.x, w.y, w.z)).collect())
    }
}

#[test]
fn a_historic_sample_alone_is_not_fresh() {
    let pose = PoseEstimate { position: [0.0; 3], attitude: [0.0; 3], velocity: [0.0; 3], fresh: true };
    let mut t = PoseTracker::default();
    t.push(PoseSample { seq: 7, stamp_ns: 0, received_ns: 1_000, pose });
    assert!(t.fresh(1_000, 200_000_000).is_none());
    t.push(PoseSample { seq: 7, stamp_ns: 0, received_ns: 2_000, pose });
    assert!(t.fresh(2_000, 200_000_000).is_none());
    t.push(PoseSample { seq: 8, stamp_ns: 0, received_ns: 3_000, pose });
    assert!(t.fresh(3_000, 200_000_000).is_some());
    // Stale after the timeout.
    assert!(t.fresh(3_000 + 200_000_001, 200_000_000).is_none());
}

#[test]
fn a_detection_on_a_planned_path_holds_for_the_replan_then_falls_back() {
    let seen = Some(ObstacleState { detected: true, ..Default::default() });
    let clear = Some(ObstacleState::default());
    let ms = 1_000_000u64;
    // Detected: brake and hold (very close), waiting.
    let (o, r) = Replan::Idle.filter(seen, 1000 * ms, 2000 * ms);
    assert!(o.unwrap().very_close);
    assert_eq!(r, Replan::Waiting { since: 1000 * ms });
    // Still no replan after the wait: the controller's own avoidance.
    let (o, r2) = r.filter(seen, 2500 * ms, 2000 * ms);
    assert!(o.unwrap().very_close);
    let (o, r3) = r2.filter(seen, 3100 * ms, 2000 * ms);
    assert!(o.unwrap().detected && !o.unwrap().very_close);
    assert_eq!(r3, Replan::Own);
    assert_eq!(r3.filter(clear, 3200 * ms, 2000 * ms).1, Replan::Idle);
    // A replan's grace: detections are ignored until it runs out.
    let g = Replan::Grace { until: 5000 * ms };
    let (o, g2) = g.filter(seen, 4000 * ms, 2000 * ms);
    assert!(!o.unwrap().detected && g2 == g);
    assert_eq!(g.filter(clear, 5000 * ms, 2000 * ms).1, Replan::Idle);
    assert!(matches!(g.filter(seen, 5001 * ms, 2000 * ms).1, Replan::Waiting { .. }));
    // A false alarm that goes away ends the wait.
    assert_eq!(Replan::Waiting { since: 0 }.filter(clear, 10 * ms, 2000 * ms).1, Replan::Idle);
}

#[test]
fn body_velocity_to_ned() {
    // Heading east (ψ = π/2), level: forward u = 1 is +east.
    let v = body_to_ned([1.0, 0.0, 0.0], 0.0, 0.0, std::f64::consts::FRAC_PI_2);
    assert!(v[0].abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12 && v[2].abs() < 1e-12);
    // Right v = 1 while heading north is +east.
    let v = body_to_ned([0.0, 1.0, 0.0], 0.0, 0.0, 0.0);
    assert!((v[1] - 1.0).abs() < 1e-12);
}

#[test]
fn a_bad_rate_is_refused() {
    assert!(ControllerService::new(ServiceConfig { rate_hz: 0.0, ..Default::default() }).is_err());
    assert!(ControllerService::new(ServiceConfig { rate_hz: f64::NAN, ..Default::default() }).is_err());
}

#[test]
fn hover_with_the_held_heading_until_a_live_pose_and_again_when_it_goes_stale() {
    let mut f = Flight::at(truth_cfg(), [0.0, 0.0, -1.0], 0.3);
    f.path(&path(1, 1, "waypoints", vec![wp(10.0, 0.0, -1.0, 0.0)]));
    // Only the historic sample: hover, on the last pose's heading (no vehicle/state yet).
    let out = f.tick_only();
    let c = out.command.unwrap();
    assert_eq!(c.mode, ControlMode::Hover);
    assert_eq!((c.nav.roll, c.nav.pitch, c.nav.climb_rate, c.nav.yaw), (0.0, 0.0, 0.0, 0.3));
    assert_eq!(c.stamp, Stamp { seq: 1, stamp_ns: f.t });
    assert_eq!(c.source_seq, 1);
    // The autopilot's heading wins over the pose's.
    f.s.on_vehicle(f.t, &VehicleState { attitude: Euler { roll: 0.0, pitch: 0.0, yaw: 0.7 }, ..Default::default() });
    assert_eq!(f.tick_only().command.unwrap().nav.yaw, 0.7);
    // A live pose: tracking, the yaw set-point starts at the measured heading.
    let c = f.step();
    assert_eq!(c.mode, ControlMode::Track);
    assert!((c.nav.yaw - 0.3).abs() < 0.01, "{c:?}");
    assert!(c.nav.pitch < 0.0, "forward to the waypoint ahead: {c:?}");
    assert_eq!(c.source_seq, f.seq);
    // No pose for longer than pose_timeout_ms: hover on the autopilot's heading.
    for _ in 0..10 {
        assert_eq!(f.tick_only().command.unwrap().mode, ControlMode::Track);
    }
    let mut c = f.tick_only().command.unwrap();
    while c.mode == ControlMode::Track {
        c = f.tick_only().command.unwrap();
    }
    assert_eq!(c.mode, ControlMode::Hover);
    assert_eq!(c.nav.yaw, 0.7);
    // Ramped, not jumped, back to level.
    assert!(c.nav.pitch < 0.0 && c.nav.pitch > -0.35, "{c:?}");
}

#[test]
fn a_pose_of_the_other_source_is_ignored_and_vo_velocity_is_rotated() {
    let mut s = ControllerService::new(truth_cfg()).unwrap();
    let vo = VoPose { stamp: Stamp { seq: 5, stamp_ns: 1 }, ..Default::default() };
    s.on_vo_pose(10, &vo);
    assert_eq!(s.tick(20).command.unwrap().source_seq, 0);

    let mut s = ControllerService::new(ServiceConfig::default()).unwrap();
    for (seq, t) in [(1, 10 * MS), (2, 20 * MS)] {
        let vo = VoPose {
            stamp: Stamp { seq, stamp_ns: t },
            position: [0.0, 0.0, -1.0],
            attitude: Euler { roll: 0.0, pitch: 0.0, yaw: std::f64::consts::FRAC_PI_2 },
            // Forward 1 m/s, heading east.
            velocity: [1.0, 0.0, 0.0],
            ..Default::default()
        };
        s.on_vo_pose(t, &vo);
        assert!(s.inputs_done(t).command.is_none());
    }
    assert_eq!(s.poses.last.as_ref().map(|p| p.seq), Some(2));
    let v = s.poses.fresh(20 * MS, 200 * MS).unwrap().velocity;
    assert!(v[0].abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12, "{v:?}");
    // Hovering on that pose (no path): brake the eastward speed, roll left.
    let c = s.tick(30 * MS).command.unwrap();
    assert_eq!(c.mode, ControlMode::Hover);
    assert_eq!(c.source_seq, 2);
    // VO Lost is not fresh.
    s.on_vo_pose(40 * MS, &VoPose { stamp: Stamp { seq: 3, stamp_ns: 40 * MS }, status: VoStatus::Lost, ..Default::default() });
    s.inputs_done(40 * MS);
    assert!(s.poses.fresh(40 * MS, 200 * MS).is_none());
}

#[test]
fn pause_holds_position_and_resume_continues_where_it_was() {
    let mut f = Flight::new(truth_cfg(), [0.0, 0.0, -1.0]);
    let p = path(3, 1, "waypoints", vec![wp(0.0, 0.0, -1.0, 0.0), wp(5.0, 0.0, -1.0, 0.0), wp(5.0, 5.0, -1.0, 0.0)]);
    assert_eq!(texts(&f.path(&p)), ["path 1 (waypoints): 3 waypoints"]);
    // On the first waypoint: early switching, the second is the target.
    let c = f.step();
    assert_eq!((c.mode, c.waypoint_index), (ControlMode::Track, 1));
    f.position = [1.0, 0.0, -1.0];
    f.step();
    // Pause: no path, hold the position found (hover mode, waypoint index 0).
    assert_eq!(texts(&f.mission(3, MissionAction::Pause)), ["mission command Pause"]);
    assert_eq!(f.follower_waypoints(), None);
    let c = f.step();
    assert_eq!((c.mode, c.waypoint_index), (ControlMode::Hover, 0));
    for i in 0..50 {
        let c = f.step();
        assert_eq!((c.mode, c.waypoint_index), (ControlMode::Hover, 0));
        // At the hold point: no tilt asked, once ramped down from the tracking.
        assert!(i < 10 || (c.nav.pitch.abs() < 1e-3 && c.nav.roll.abs() < 1e-3), "{c:?}");
    }
    // Resume: the remaining waypoints, target first; the checkpoint follows.
    f.mission(3, MissionAction::Resume);
    assert_eq!(f.follower_waypoints(), Some(vec![(5.0, 0.0, -1.0), (5.0, 5.0, -1.0)]));
    f.t += TICK;
    f.pose();
    let out = f.s.tick(f.t);
    let c = out.command.unwrap();
    assert_eq!((c.mode, c.waypoint_index), (ControlMode::Track, 0));
    assert!(c.nav.pitch < 0.0, "on to (5, 0) ahead: {c:?}");
    let rest = out.checkpoint.expect("the rest after the resume");
    assert_eq!((rest.mission_id, rest.path_id, rest.planner.as_str()), (3, 1, "rest"));
    assert_eq!(rest.waypoints, vec![wp(5.0, 0.0, -1.0, 0.0), wp(5.0, 5.0, -1.0, 0.0)]);
    // A Resume without a Pause changes nothing.
    f.mission(3, MissionAction::Resume);
    assert_eq!(f.follower_waypoints(), Some(vec![(5.0, 0.0, -1.0), (5.0, 5.0, -1.0)]));
}

#[test]
fn abort_lands_where_it_is_and_forgets_the_mission() {
    let mut f = Flight::new(truth_cfg(), [2.0, 3.0, -1.5]);
    f.path(&path(7, 1, "sa", vec![wp(10.0, 3.0, -1.5, 0.0)]));
    assert_eq!(f.step().mode, ControlMode::Track);
    f.mission(7, MissionAction::Pause);
    f.mission(7, MissionAction::Abort);
    assert_eq!(f.follower_waypoints(), Some(vec![(2.0, 3.0, -1.5)]));
    let c = f.step();
    assert_eq!(c.mode, ControlMode::Land);
    assert!(c.nav.climb_rate < 0.0, "descending: {c:?}");
    // The mission is gone: no Resume (the paused rest is forgotten too), no late path of it.
    let out = f.mission(7, MissionAction::Resume);
    assert_eq!(out.reports[1], Report { level: Level::Warn, text: "Resume of the aborted mission 7 ignored".into() });
    assert_eq!(texts(&f.path(&path(7, 2, "sa", vec![wp(0.0, 0.0, -1.0, 0.0)]))), ["path 2 of the aborted mission 7: not flown"]);
    assert_eq!(f.follower_waypoints(), Some(vec![(2.0, 3.0, -1.5)]));
    assert_eq!(f.step().mode, ControlMode::Land);
    // The next mission flies.
    f.path(&path(8, 1, "sa", vec![wp(10.0, 3.0, -1.5, 0.0)]));
    assert_eq!(f.step().mode, ControlMode::Track);
}

#[test]
fn land_before_a_pose_lands_at_the_first_one() {
    let mut s = ControllerService::new(truth_cfg()).unwrap();
    s.on_mission(&mission(1, MissionAction::Land));
    assert!(s.controller().follower().is_none());
    let c = s.tick(10 * MS).command.unwrap();
    assert_eq!(c.mode, ControlMode::Hover);
    let t = SimTruth { stamp: Stamp { seq: 1, stamp_ns: 20 * MS }, position: [4.0, -1.0, -2.0], ..Default::default() };
    s.on_truth(20 * MS, &t);
    assert!(s.inputs_done(20 * MS).command.is_none());
    let f = s.controller().follower().expect("a landing path");
    assert_eq!(f.waypoints(), [Waypoint { x: 4.0, y: -1.0, z: -2.0, psi: 0.0 }]);
}

#[test]
fn a_restarted_service_takes_the_checkpointed_path_up_at_its_target() {
    let p = path(4, 9, "sa", vec![wp(0.0, 0.0, -1.0, 0.0), wp(4.0, 0.0, -1.0, 0.0), wp(8.0, 0.0, -1.0, 0.0)]);
    let mut f = Flight::new(truth_cfg(), [0.0, 0.0, -1.0]);
    f.path(&p);
    f.t += TICK;
    f.pose();
    let out = f.s.tick(f.t);
    assert_eq!(out.command.unwrap().waypoint_index, 1);
    let rest = out.checkpoint.expect("the first checkpoint");
    // Only when the target changes.
    assert!(f.s.tick(f.t + TICK).checkpoint.is_none());
    // What the main saves and loads: the bus's wire format.
    let bytes = vnav_schemas::encode(&rest, 0);
    let (_, loaded) = vnav_schemas::decode::<PlannerPath>(&bytes).unwrap();
    assert_eq!(loaded, rest);

    let mut g = Flight::new(truth_cfg(), [1.0, 0.0, -1.0]);
    g.s.restore(loaded.clone());
    // Another path of the mission is flown from its start.
    g.path(&path(4, 8, "sa", vec![wp(0.0, 0.0, -1.0, 0.0), wp(4.0, 0.0, -1.0, 0.0)]));
    assert_eq!(g.follower_waypoints(), Some(vec![(0.0, 0.0, -1.0), (4.0, 0.0, -1.0)]));

    let mut g = Flight::new(truth_cfg(), [1.0, 0.0, -1.0]);
    g.s.restore(loaded);
    let out = g.path(&p);
    assert_eq!(texts(&out), ["path 9 (sa): 3 waypoints", "restart: path 9 taken up at waypoint (4.00, 0.00), 2 to go"]);
    assert_eq!(g.follower_waypoints(), Some(vec![(4.0, 0.0, -1.0), (8.0, 0.0, -1.0)]));
    let c = g.step();
    assert_eq!((c.mode, c.waypoint_index), (ControlMode::Track, 0));
    // The same path again (a restarted planner) is nothing new.
    assert!(g.path(&p).reports.is_empty());
    assert_eq!(g.follower_waypoints(), Some(vec![(4.0, 0.0, -1.0), (8.0, 0.0, -1.0)]));
}

#[test]
fn the_vehicle_altitude_overrides_the_pose_z_while_fresh() {
    let climb = |source: AltitudeSource, state_age: u64| {
        let mut f = Flight::new(ServiceConfig { altitude_source: source, ..truth_cfg() }, [0.0, 0.0, -1.0]);
        f.path(&path(1, 1, "waypoints", vec![wp(10.0, 0.0, -1.0, 0.0)]));
        f.s.on_vehicle(f.t, &VehicleState { altitude_sonar_m: Some(2.0), altitude_baro_m: Some(5.0), ..Default::default() });
        f.t += state_age;
        (0..10).map(|_| f.step().nav.climb_rate).last().unwrap()
    };
    // The pose says 1 m, on the waypoint's altitude: no climb.
    assert!(climb(AltitudeSource::Pose, 0).abs() < 1e-3);
    // The sonar says 2 m: descend.
    assert!(climb(AltitudeSource::Vehicle, 0) < -0.1);
    // A vehicle/state older than pose_timeout_ms: the pose's z again.
    assert!(climb(AltitudeSource::Vehicle, 400 * MS).abs() < 1e-3);
    // The sonar when it has a range, else the barometer.
    let sensed = |sonar: Option<f64>, baro: Option<f64>| {
        let mut f = Flight::new(truth_cfg(), [0.0, 0.0, -1.0]);
        f.path(&path(1, 1, "waypoints", vec![wp(10.0, 0.0, -1.0, 0.0)]));
        f.s.on_vehicle(f.t, &VehicleState { altitude_sonar_m: sonar, altitude_baro_m: baro, ..Default::default() });
        (0..10).map(|_| f.step().nav.climb_rate).last().unwrap()
    };
    assert!(sensed(Some(0.5), Some(5.0)) > 0.1);
    assert!(sensed(None, Some(5.0)) < -0.1);
    assert!(sensed(Some(f64::NAN), Some(5.0)) < -0.1);
    assert!(sensed(None, None).abs() < 1e-3);
}

#[test]
fn step_on_pose_steps_per_pose_with_its_stamp_and_on_the_tick_only_when_stale() {
    let cfg = ServiceConfig { step_on: StepOn::Pose, ..truth_cfg() };
    let mut s = ControllerService::new(cfg).unwrap();
    let truth = |seq: u64, stamp_ns: u64| SimTruth { stamp: Stamp { seq, stamp_ns }, position: [0.0, 0.0, -1.0], ..Default::default() };
    // Stale (nothing yet): hover on the tick, stamped with the tick's time.
    let c = s.tick(5 * MS).command.unwrap();
    assert_eq!((c.mode, c.stamp.stamp_ns), (ControlMode::Hover, 5 * MS));
    // The historic sample: not live, not a step.
    s.on_truth(6 * MS, &truth(1, 777));
    assert!(s.inputs_done(6 * MS).command.is_none());
    // Live: a step per pose, stamped with the pose's (simulated) time, whatever the wall clock.
    s.on_truth(7 * MS, &truth(2, 1_000_000 * MS));
    let c = s.inputs_done(7 * MS).command.unwrap();
    assert_eq!(c.stamp, Stamp { seq: 2, stamp_ns: 1_000_000 * MS });
    assert_eq!(c.source_seq, 2);
    // Two poses in one wake-up: one step, on the newer.
    s.on_truth(8 * MS, &truth(3, 1_000_020 * MS));
    s.on_truth(8 * MS, &truth(4, 1_000_040 * MS));
    let c = s.inputs_done(8 * MS).command.unwrap();
    assert_eq!((c.stamp.seq, c.stamp.stamp_ns, c.source_seq), (3, 1_000_040 * MS, 4));
    // Ticks while fresh: no step.
    assert!(s.tick(9 * MS).command.is_none());
    // Other inputs: no step.
    s.on_obstacle(9 * MS, &obstacle(false, 0.0));
    assert!(s.inputs_done(9 * MS).command.is_none());
    // Stale again: the tick hovers.
    let c = s.tick(300 * MS).command.unwrap();
    assert_eq!((c.mode, c.stamp.stamp_ns), (ControlMode::Hover, 300 * MS));

    // Stepping on the tick: the tick's time, poses are no step.
    let mut s = ControllerService::new(truth_cfg()).unwrap();
    s.on_truth(6 * MS, &truth(1, 777));
    s.on_truth(7 * MS, &truth(2, 888));
    assert!(s.inputs_done(7 * MS).command.is_none());
    let c = s.tick(10 * MS).command.unwrap();
    assert_eq!((c.stamp.stamp_ns, c.source_seq), (10 * MS, 2));
}

#[test]
fn a_detection_on_a_planned_path_waits_for_the_replan_then_leaves_it_to_the_planner() {
    let mut f = Flight::new(truth_cfg(), [0.0, 0.0, -1.0]);
    f.path(&path(5, 1, "sa", vec![wp(20.0, 0.0, -1.0, 0.0)]));
    for _ in 0..5 {
        f.step();
    }
    // A detection with no way round: brake and hold, waiting for the planner.
    f.obstacle(&obstacle(true, 0.0));
    f.t += TICK;
    f.pose();
    let since = f.t;
    let out = f.s.tick(f.t);
    assert_eq!(texts(&out), [format!("obstacle on the planned path: Waiting {{ since: {since} }}")]);
    assert_eq!(out.command.unwrap().mode, ControlMode::Hover);
    // The replan (same mission, new path id): the detections are the planner's for
    // replan_grace_ms, the new path is tracked through them.
    f.path(&path(5, 2, "sa", vec![wp(0.0, 10.0, -1.0, 0.0)]));
    assert_eq!(f.s.replan, Replan::Grace { until: since + 4000 * MS });
    for _ in 0..10 {
        f.obstacle(&obstacle(true, 0.0));
        let c = f.step();
        assert_eq!(c.mode, ControlMode::Track, "{c:?}");
        assert!(c.nav.roll > 0.0, "to the right, to (0, 10): {c:?}");
    }
}

#[test]
fn no_replan_within_the_wait_means_the_controllers_own_avoidance() {
    let cfg = ServiceConfig { replan_wait_ms: 100, ..truth_cfg() };
    let mut f = Flight::new(cfg, [0.0, 0.0, -1.0]);
    f.path(&path(5, 1, "sa", vec![wp(20.0, 0.0, -1.0, 0.0)]));
    f.step();
    let mut states = Vec::new();
    for _ in 0..10 {
        f.obstacle(&obstacle(true, 200.0));
        f.t += TICK;
        f.pose();
        let out = f.s.tick(f.t);
        states.extend(out.reports.into_iter().map(|r| r.text));
        assert!(out.command.is_some());
    }
    assert_eq!(states.len(), 2, "{states:?}");
    assert!(states[0].starts_with("obstacle on the planned path: Waiting"), "{states:?}");
    assert_eq!(states[1], "obstacle on the planned path: Own");
    assert_eq!(f.s.replan, Replan::Own);
    // Clear: back to idle.
    f.obstacle(&obstacle(false, 200.0));
    f.step();
    assert_eq!(f.s.replan, Replan::Idle);
}

#[test]
fn old_obstacles_are_ignored_and_a_waypoint_list_is_the_controllers_own() {
    let mut f = Flight::new(truth_cfg(), [0.0, 0.0, -1.0]);
    f.path(&path(5, 1, "waypoints", vec![wp(20.0, 0.0, -1.0, 0.0)]));
    f.step();
    // A waypoint list: no replan states, the detection is the controller's at once (no way
    // round: hover).
    f.obstacle(&obstacle(true, 0.0));
    f.t += TICK;
    f.pose();
    let out = f.s.tick(f.t);
    assert!(out.reports.is_empty());
    assert_eq!(out.command.unwrap().mode, ControlMode::Hover);
    assert_eq!(f.s.replan, Replan::Idle);
    // Older than obstacle_timeout_ms (300): ignored, tracking again.
    for _ in 0..15 {
        f.step();
    }
    assert_eq!(f.step().mode, ControlMode::Track);
}
