//! The scenario files under `deploy/scenarios/`: each parses, its world loads with the shipped
//! textures, and the seed's flights have the seed's path lengths (Figs. 3.22-3.24, 5.16, 5.18).

use std::path::PathBuf;

use vnav_sim::render::{Scene, asset_dir};
use vnav_sim::scenario::Scenario;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios")
}

fn load(name: &str) -> Scenario {
    let p = dir().join(format!("{name}.toml"));
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    Scenario::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn altitudes(s: &Scenario) -> (f64, f64) {
    let alt: Vec<f64> = s.mission.waypoints.iter().map(|w| -w[2]).collect();
    (alt.iter().cloned().fold(f64::INFINITY, f64::min), alt.iter().cloned().fold(f64::NEG_INFINITY, f64::max))
}

#[test]
fn every_scenario_parses_and_its_world_loads() {
    let mut n = 0;
    for e in std::fs::read_dir(dir()).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let s = Scenario::from_toml_str(&std::fs::read_to_string(&p).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        Scene::from_world(&s.world, &asset_dir()).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(!s.mission.waypoints.is_empty(), "{}", p.display());
        // The vehicle starts where the mission starts: there, or on the ground below it (a
        // mission flown with a take-off, deploy/missions/*.toml).
        let (st, w0) = (s.sim.start_position, s.mission.waypoints[0]);
        assert_eq!([st[0], st[1]], [w0[0], w0[1]], "{}", p.display());
        assert!(st[2] == w0[2] || st[2] == s.world.ground.z, "{}: starts at z {} (mission z {})", p.display(), st[2], w0[2]);
        if let Some(l) = s.mission.path_length_m {
            assert!((s.mission.path_length() - l).abs() < 0.01, "{}: path {} m, stated {l} m", p.display(), s.mission.path_length());
        }
        n += 1;
    }
    assert!(n >= 9, "{n} scenarios");
}

#[test]
fn the_seeds_flights_have_the_seeds_lengths_and_altitudes() {
    for (name, metres) in [
        ("outdoor-rectangle", 117.6),
        ("outdoor-square-wave", 124.9),
        ("outdoor-random", 132.3),
        ("waypoint-diamond", 53.9),
        ("waypoint-square", 20.5),
    ] {
        let s = load(name);
        assert_eq!(s.mission.path_length_m, Some(metres), "{name}");
        assert!((s.mission.path_length() - metres).abs() < 0.01, "{name}: {}", s.mission.path_length());
        let (lo, hi) = altitudes(&s);
        assert!(lo >= 1.0 && hi <= 4.0, "{name}: {lo}..{hi} m");
    }
    // The rectangle returns to its start; the open square ends near it, not on it.
    let r = load("outdoor-rectangle");
    assert_eq!(r.mission.waypoints.first(), r.mission.waypoints.last());
    let q = load("waypoint-square");
    let (a, b) = (q.mission.waypoints[0], *q.mission.waypoints.last().unwrap());
    let gap = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    assert!(gap > 0.5 && gap < 3.0, "{gap}");
    // Indoor free flight reaches, and stays below, 2.5 m.
    let (_, hi) = altitudes(&load("indoor-free-flight"));
    assert!((hi - 2.5).abs() < 1e-9);
}

#[test]
fn obstacle_flights_are_at_two_metres_per_second() {
    for name in ["straight-person", "straight-textureless-wall"] {
        let s = load(name);
        assert_eq!(s.mission.speed_m_s, 2.0, "{name}");
        // The track runs through an obstacle.
        let (a, b) = (s.mission.waypoints[0], s.mission.waypoints[1]);
        assert!(s.world.obstacles.iter().any(|o| o.position[1].abs() < 0.5 && o.position[0] > a[0] && o.position[0] < b[0]), "{name}");
    }
    let s = load("hover-approaching");
    assert_eq!(s.mission.waypoints.len(), 1);
    let o = &s.world.obstacles[0];
    let v = o.velocity.expect("moving obstacle");
    // Approaching the hover point at 2 m/s.
    let to_drone = [-o.position[0], -o.position[1]];
    let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
    assert!((speed - 2.0).abs() < 1e-9 && v[0] * to_drone[0] + v[1] * to_drone[1] > 0.0);
    // The scene moves it: after 3 s it is 6 m nearer.
    let scene = Scene::from_world(&s.world, &asset_dir()).unwrap();
    assert!(scene.is_dynamic());
    let later = scene.at_time(3.0);
    assert!((later.obstacles[0].aabb_min.x - (scene.obstacles[0].aabb_min.x - 6.0)).abs() < 1e-9);
}
