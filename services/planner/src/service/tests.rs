use vnav_schemas::{MapRef, MissionPlan, Waypoint};

use super::*;
use crate::PlannerKind;

fn wp(x: f64, y: f64, z: f64) -> Waypoint {
    Waypoint { x, y, z, yaw: 0.0 }
}

fn config() -> ServiceConfig {
    let mut c = ServiceConfig::default();
    c.sa.iterations_per_temperature = 12; // keeps the debug-build tests fast
    c
}

fn service() -> PlannerService {
    PlannerService::new(config()).unwrap()
}

/// 20 × 21 cells of 1 m, a wall at north = 10 with gaps around east = 5 and east = 15.
fn wall_map() -> OccupancyGrid {
    let rows: Vec<String> = (0..21)
        .rev()
        .map(|y| (0..20).map(|x| if x == 10 && !(3..=7).contains(&y) && !(13..=17).contains(&y) { '#' } else { '.' }).collect())
        .collect();
    OccupancyGrid::from_ascii(&rows.join("\n"), 1.0, 1.0).unwrap()
}

fn mission(id: u64, start: Option<[f64; 2]>, goal: Option<[f64; 2]>, waypoints: &[[f64; 2]]) -> MissionPlan {
    MissionPlan {
        mission_id: id,
        map: Some(MapRef { yaml_path: "wall.yaml".into() }),
        start: start.map(|s| wp(s[0], s[1], -1.5)),
        goal: goal.map(|g| wp(g[0], g[1], -1.5)),
        waypoints: waypoints.iter().map(|w| wp(w[0], w[1], -1.5)).collect(),
        altitude_m: 1.5,
        ..Default::default()
    }
}

fn path_of(out: MissionOutput) -> PlannerPath {
    match out {
        MissionOutput::Path(p) => p,
        other => panic!("expected a path, got {other:?}"),
    }
}

/// The planned mission 1 of the wall map: (2.5, 5.5) → (17.5, 5.5) through the lower gap.
fn flying_mission_1(svc: &mut PlannerService) -> PlannerPath {
    path_of(svc.on_mission(&mission(1, Some([2.5, 5.5]), Some([17.5, 5.5]), &[]), Some(wall_map()), 1_000).unwrap())
}

fn error_line(e: ServiceError) -> String {
    format!("{:#}", anyhow::Error::from(e))
}

#[test]
fn a_mission_on_a_map_gives_a_path_with_a_new_id() {
    let mut svc = service();
    let p = flying_mission_1(&mut svc);
    assert_eq!((p.path_id, p.mission_id, p.planner.as_str()), (1, 1, "sa"));
    assert_eq!(p.stamp, Stamp { seq: 1, stamp_ns: 1_000 });
    let (first, last) = (p.waypoints[0], *p.waypoints.last().unwrap());
    assert_eq!([first.x, first.y, last.x, last.y], [2.5, 5.5, 17.5, 5.5]);
    assert!(p.waypoints.iter().all(|w| w.z == -1.5), "altitude_m sets z");
    assert!((p.length_m - 15.0).abs() < 1e-9, "straight through the lower gap: {}", p.length_m);
    // The same path as the library's planner with the same SA seed, ψ as yaw.
    let direct = crate::plan(&wall_map(), [2.5, 5.5, -1.5], [17.5, 5.5, -1.5], PlannerKind::Sa, &PlannerConfig { sa: config().sa }).unwrap();
    let expected: Vec<Waypoint> = direct.waypoints.iter().map(|w| Waypoint { x: w.x, y: w.y, z: w.z, yaw: w.psi }).collect();
    assert_eq!(p.waypoints, expected);
    assert_eq!(svc.mission_id(), Some(1));
    // The next mission, the next id.
    let q = path_of(svc.on_mission(&mission(2, Some([2.5, 15.5]), Some([17.5, 15.5]), &[]), Some(wall_map()), 2_000).unwrap());
    assert_eq!((q.path_id, q.mission_id, q.stamp.seq), (2, 2, 2));
}

#[test]
fn legs_are_joined_through_the_waypoints() {
    let mut svc = PlannerService::new(ServiceConfig { planner: PlannerKind::Optimal, ..config() }).unwrap();
    let m = mission(1, Some([2.5, 5.5]), Some([17.5, 5.5]), &[[5.5, 15.5]]);
    let p = path_of(svc.on_mission(&m, Some(wall_map()), 0).unwrap());
    assert_eq!(p.planner, "optimal");
    assert!(p.waypoints.iter().any(|w| (w.x, w.y) == (5.5, 15.5)), "through the waypoint: {:?}", p.waypoints);
    assert_eq!(p.waypoints.iter().filter(|w| (w.x, w.y) == (5.5, 15.5)).count(), 1, "the joint appears once");
    for w in p.waypoints.windows(2) {
        assert!(wall_map().segment_clear([w[0].x, w[0].y], [w[1].x, w[1].y]), "{:?} → {:?}", w[0], w[1]);
    }
    assert_eq!(svc.targets().len(), 2);
}

#[test]
fn a_detection_adds_a_cell_and_replans_round_it() {
    let mut svc = service();
    flying_mission_1(&mut svc);
    assert!(svc.on_detection(5_000).is_none(), "no pose yet: nothing to project");
    // Flying north (yaw 0) towards the lower gap; the obstacle is 1 m ahead.
    svc.on_pose(PoseSource::VoPose, [7.5, 5.5, -1.5], 0.0);
    let r = svc.on_detection(5_000).expect("a new occupied cell replans");
    assert_eq!(r.cell, [8.5, 5.5]);
    assert_eq!(r.to_string(), "obstacle at (8.5, 5.5): replanning from (7.5, 5.5)");
    let map = svc.map().unwrap();
    assert_eq!(map.cell((8, 5)), Some(Cell::Occupied));
    let p = r.path.unwrap();
    assert_eq!((p.path_id, p.mission_id, p.stamp), (2, 1, Stamp { seq: 2, stamp_ns: 5_000 }));
    // The pose is in the new cell's safety ring: the replan starts at the nearest free
    // centre, (6.5, 5.5), and the path at the pose (the leg's own start is not repeated),
    // then goes round through the upper gap.
    assert_eq!(map.cell((7, 5)), Some(Cell::Safety));
    assert_eq!([p.waypoints[0].x, p.waypoints[0].y, p.waypoints[0].z], [7.5, 5.5, -1.5]);
    let leg = crate::plan(map, [6.5, 5.5, -1.5], [17.5, 5.5, -1.5], PlannerKind::Sa, &PlannerConfig { sa: config().sa }).unwrap();
    let rest: Vec<[f64; 2]> = p.waypoints[1..].iter().map(|w| [w.x, w.y]).collect();
    assert_eq!(rest, leg.waypoints[1..].iter().map(|w| [w.x, w.y]).collect::<Vec<_>>());
    let (w0, w1) = (p.waypoints[0], p.waypoints[1]);
    assert!((w0.yaw - (w1.y - w0.y).atan2(w1.x - w0.x)).abs() < 1e-12, "the prefix faces the first leg");
    assert!(p.waypoints.iter().any(|w| w.y > 12.0), "round through the upper gap: {:?}", p.waypoints);
    let last = p.waypoints.last().unwrap();
    assert_eq!([last.x, last.y], [17.5, 5.5]);
    for w in p.waypoints[1..].windows(2) {
        assert!(map.segment_clear([w[0].x, w[0].y], [w[1].x, w[1].y]), "{:?} → {:?}", w[0], w[1]);
    }
    // The same cell again changes nothing: no replan.
    assert!(svc.on_detection(6_000).is_none());
    // Another cell: another path, same mission.
    svc.on_pose(PoseSource::VoPose, [6.5, 12.5, -1.5], std::f64::consts::FRAC_PI_2);
    let q = svc.on_detection(7_000).unwrap().path.unwrap();
    assert_eq!((q.path_id, q.mission_id), (3, 1));
}

#[test]
fn a_detection_without_a_planned_mission_does_nothing() {
    let mut svc = service();
    svc.on_pose(PoseSource::VoPose, [7.5, 5.5, -1.5], 0.0);
    assert!(svc.on_detection(0).is_none());
    let m = MissionPlan { mission_id: 4, waypoints: vec![wp(0.0, 0.0, -1.0), wp(3.0, 4.0, -1.0)], ..Default::default() };
    path_of(svc.on_mission(&m, None, 0).unwrap());
    assert!(svc.on_detection(0).is_none(), "a pass-through mission has no map to replan on");
}

#[test]
fn a_blocked_replan_start_is_an_error() {
    let mut svc = PlannerService::new(ServiceConfig { escape_radius_m: 0.5, ..config() }).unwrap();
    flying_mission_1(&mut svc);
    svc.on_pose(PoseSource::VoPose, [7.5, 5.5, -1.5], 0.0);
    let r = svc.on_detection(0).unwrap();
    let e = error_line(r.path.unwrap_err());
    assert_eq!(e, "replan: no free cell within 0.5 m of (7.5, 5.5)");
    // No path id was used up.
    let p = path_of(svc.on_mission(&mission(2, Some([2.5, 15.5]), Some([17.5, 15.5]), &[]), Some(wall_map()), 0).unwrap());
    assert_eq!(p.path_id, 2);
}

#[test]
fn a_bad_map_gives_an_error_and_no_path() {
    let mut m = mission(2, Some([1.0, 1.0]), Some([5.0, 5.0]), &[]);
    m.map = Some(MapRef { yaml_path: "/nonexistent/map.yaml".into() });
    let e = error_line(load_mission_map(&m, 1.0).unwrap_err());
    assert!(e.starts_with("mission 2: map /nonexistent/map.yaml: cannot read map file /nonexistent/map.yaml"), "{e}");
    let mut svc = service();
    let e = svc.on_mission(&m, None, 0).unwrap_err();
    assert!(matches!(e, ServiceError::MapNotLoaded { mission_id: 2, .. }), "{e}");
    assert_eq!(svc.mission_id(), None);
}

#[test]
fn a_bad_start_or_goal_gives_an_error_and_keeps_the_mission() {
    let mut svc = service();
    flying_mission_1(&mut svc);
    // Goal in the wall.
    let e = error_line(svc.on_mission(&mission(3, Some([2.5, 5.5]), Some([10.5, 0.5]), &[]), Some(wall_map()), 0).unwrap_err());
    assert_eq!(e, "mission 3: map wall.yaml: goal point (10.50, 0.50) is in an obstacle (Occupied cell)");
    // Start in the wall's safety boundary.
    let e = error_line(svc.on_mission(&mission(3, Some([9.5, 0.5]), Some([17.5, 5.5]), &[]), Some(wall_map()), 0).unwrap_err());
    assert!(e.starts_with("mission 3: map wall.yaml: start point (9.50, 0.50) is within the 1 m safety distance"), "{e}");
    // Outside the map.
    let e = error_line(svc.on_mission(&mission(3, Some([2.5, 5.5]), Some([30.0, 5.5]), &[]), Some(wall_map()), 0).unwrap_err());
    assert!(e.contains("outside the map"), "{e}");
    // Unreachable: the gaps closed.
    let mut closed = wall_map();
    closed.add_occupied_cells(&[(10, 5), (10, 15)]);
    let e = svc.on_mission(&mission(3, Some([2.5, 5.5]), Some([17.5, 5.5]), &[]), Some(closed), 0).unwrap_err();
    assert!(matches!(&e, ServiceError::Leg { mission_id: 3, leg: 1, source, .. } if matches!(**source, PlanError::Unreachable { .. })), "{e}");
    assert_eq!(error_line(e), "mission 3: leg 1 (2.5, 5.5) → (17.5, 5.5): goal (17.50, 5.50) cannot be reached from the start");
    // Mission 1 is still the one flown, and no path id was used up.
    assert_eq!(svc.mission_id(), Some(1));
    svc.on_pose(PoseSource::VoPose, [7.5, 5.5, -1.5], 0.0);
    let p = svc.on_detection(0).unwrap().path.unwrap();
    assert_eq!((p.path_id, p.mission_id), (2, 1));
}

#[test]
fn a_mission_needs_a_map_or_waypoints_a_target_and_a_start() {
    let mut svc = service();
    let none = MissionPlan { mission_id: 5, ..Default::default() };
    assert_eq!(error_line(svc.on_mission(&none, None, 0).unwrap_err()), "mission 5: neither a map nor waypoints");
    let no_target = mission(6, Some([2.5, 5.5]), None, &[]);
    assert_eq!(error_line(svc.on_mission(&no_target, Some(wall_map()), 0).unwrap_err()), "mission 6: a map but no goal or waypoints");
    let no_start = mission(7, None, Some([17.5, 5.5]), &[]);
    assert_eq!(error_line(svc.on_mission(&no_start, Some(wall_map()), 0).unwrap_err()), "mission 7: no start and no pose yet");
    // A pose from the source not configured is not the pose.
    svc.on_pose(PoseSource::SimTruth, [2.5, 15.5, -1.5], 0.0);
    assert!(matches!(svc.on_mission(&no_start, Some(wall_map()), 0), Err(ServiceError::NoStart { .. })));
    // From the configured one, the mission starts there.
    svc.on_pose(PoseSource::VoPose, [2.5, 15.5, -1.5], 0.0);
    let p = path_of(svc.on_mission(&no_start, Some(wall_map()), 0).unwrap());
    assert_eq!([p.waypoints[0].x, p.waypoints[0].y], [2.5, 15.5]);
    assert_eq!(p.path_id, 1, "errors use up no path id");
}

#[test]
fn reached_waypoints_are_dropped_from_replans() {
    let mut svc = PlannerService::new(ServiceConfig { pose_source: PoseSource::SimTruth, ..config() }).unwrap();
    let m = mission(1, Some([2.5, 5.5]), Some([17.5, 5.5]), &[[5.5, 8.5], [5.5, 12.5]]);
    path_of(svc.on_mission(&m, Some(wall_map()), 0).unwrap());
    assert_eq!(svc.targets().len(), 3);
    svc.on_pose(PoseSource::VoPose, [5.5, 8.5, -1.5], 0.0);
    assert_eq!(svc.targets().len(), 3, "not the configured pose source");
    svc.on_pose(PoseSource::SimTruth, [5.2, 8.0, -1.5], 0.0);
    assert_eq!(svc.targets(), &[[5.5, 12.5, -1.5], [17.5, 5.5, -1.5]]);
    // The goal is never dropped.
    svc.on_pose(PoseSource::SimTruth, [5.5, 12.5, -1.5], 0.0);
    svc.on_pose(PoseSource::SimTruth, [17.5, 5.0, -1.5], 0.0);
    assert_eq!(svc.targets(), &[[17.5, 5.5, -1.5]]);
}

#[test]
fn a_resumed_service_flies_on_with_its_checkpoint() {
    let checkpoint = PlannerPath { stamp: Stamp { seq: 9, stamp_ns: 1 }, path_id: 7, mission_id: 1, ..Default::default() };
    let mut svc = service();
    svc.resume(&checkpoint);
    let out = svc.on_mission(&mission(1, Some([2.5, 5.5]), Some([17.5, 5.5]), &[]), Some(wall_map()), 0).unwrap();
    assert_eq!(out, MissionOutput::FlyingOn { mission_id: 1, path_id: 7 });
    // The mission's state is rebuilt for replans; the ids go on after the unpublished plan.
    svc.on_pose(PoseSource::VoPose, [7.5, 5.5, -1.5], 0.0);
    let p = svc.on_detection(0).unwrap().path.unwrap();
    assert_eq!((p.path_id, p.stamp.seq, p.mission_id), (9, 11, 1));
    // Only the first mission is checked against the checkpoint.
    let again = svc.on_mission(&mission(1, Some([2.5, 5.5]), Some([17.5, 5.5]), &[]), Some(wall_map()), 0).unwrap();
    assert_eq!(path_of(again).path_id, 10);

    let mut other = service();
    other.resume(&checkpoint);
    let p = path_of(other.on_mission(&mission(2, Some([2.5, 5.5]), Some([17.5, 5.5]), &[]), Some(wall_map()), 0).unwrap());
    assert_eq!((p.path_id, p.stamp.seq), (8, 10), "another mission is published, after the checkpoint's ids");
}

#[test]
fn pass_through_fills_heading_and_altitude() {
    let mut s = service();
    let m = MissionPlan {
        mission_id: 4,
        waypoints: vec![Waypoint { x: 0.0, y: 0.0, z: 0.0, yaw: 0.0 }, Waypoint { x: 0.0, y: 3.0, z: 0.0, yaw: 0.0 }],
        altitude_m: 1.5,
        ..Default::default()
    };
    let p = path_of(s.on_mission(&m, None, 42).unwrap());
    assert_eq!((p.planner.as_str(), p.path_id, p.mission_id, p.stamp.stamp_ns), ("waypoints", 1, 4, 42));
    assert!((p.length_m - 3.0).abs() < 1e-12);
    assert!(p.waypoints.iter().all(|w| w.z == -1.5));
    assert!((p.waypoints[0].yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert!((p.waypoints[1].yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    // A yaw given is kept; without altitude_m the z given is kept.
    let m = MissionPlan { waypoints: vec![Waypoint { x: 0.0, y: 0.0, z: -1.0, yaw: 1.0 }, wp(3.0, 4.0, -1.0)], ..Default::default() };
    let p = path_of(s.on_mission(&m, None, 0).unwrap());
    assert_eq!((p.waypoints[0].yaw, p.waypoints[0].z), (1.0, -1.0));
    assert!((p.length_m - 5.0).abs() < 1e-12);
}

#[test]
fn escape_point_finds_the_nearest_free_cell() {
    // 1 m cells, obstacle at column 5: columns 4-6 are occupied/safety.
    let mut rows = [".........."; 5];
    rows[2] = ".....#....";
    let map = OccupancyGrid::from_ascii(&rows.join("\n"), 1.0, 1.0).unwrap();
    // (4.5, 2.5) is in the safety ring of (5, 2); the nearest free centre is 1 m west or a corner.
    let q = escape_point(&map, [4.5, 2.5], 3.0).unwrap();
    assert!(map.world_to_cell(q).and_then(|c| map.cell(c)) == Some(Cell::Free));
    assert!(((q[0] - 4.5).hypot(q[1] - 2.5) - 1.0).abs() < 1e-9, "{q:?}");
    // A free point is its own escape.
    assert_eq!(escape_point(&map, [0.5, 0.5], 3.0), Some([0.5, 0.5]));
    // Nothing free within the radius.
    assert_eq!(escape_point(&map, [5.5, 2.5], 0.5), None);
}

#[test]
fn a_bad_sa_config_is_refused() {
    let mut c = ServiceConfig::default();
    c.sa.alpha = 1.5;
    let e = PlannerService::new(c).err().expect("alpha > 1 is refused");
    assert!(matches!(e, ServiceError::Config(_)));
    assert!(e.to_string().starts_with("bad [sa] config: "), "{e}");
}

#[test]
fn the_deploy_config_parses() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/config/planner.toml")).unwrap();
    let c: ServiceConfig = toml::from_str(&text).unwrap();
    assert_eq!(c, ServiceConfig::default(), "the file spells out the defaults");
    let c: ServiceConfig = toml::from_str("pose_source = \"sim/truth\"\nplanner = \"optimal\"").unwrap();
    assert_eq!((c.pose_source, c.planner), (PoseSource::SimTruth, PlannerKind::Optimal));
    assert!(toml::from_str::<ServiceConfig>("detection_ahead = 1.0").is_err(), "unknown keys are refused");
}

#[test]
fn the_indoor_map_mission_of_the_system_test() {
    let yaml = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/maps/indoor.yaml");
    let mut m = mission(1, Some([2.5, 2.5]), Some([21.5, 13.5]), &[]);
    m.map = Some(MapRef { yaml_path: yaml.into() });
    let map = load_mission_map(&m, 1.0).unwrap().unwrap();
    let mut svc = service();
    let p = path_of(svc.on_mission(&m, Some(map.clone()), 0).unwrap());
    let direct = (21.5f64 - 2.5).hypot(13.5 - 2.5);
    assert!(p.length_m > direct + 0.1 && p.waypoints.len() > 2, "the indoor map forces a detour");
    for w in p.waypoints.windows(2) {
        assert!(map.segment_clear([w[0].x, w[0].y], [w[1].x, w[1].y]), "{:?} → {:?}", w[0], w[1]);
    }
}
