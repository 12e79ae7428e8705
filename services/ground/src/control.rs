//! Mission control: what the operator asks for in the dashboard, checked before anything
//! goes out. A map is loaded with the planner's own loader (vnav-planner, the ROS
//! map_server YAML + PGM the planner reads) and a start or goal must lie in a free cell of
//! it, safety boundary applied (Sec. 5.1.1), as the planner itself requires; a waypoint
//! mission must parse and be finite. Anything else is an [`InputError`] with a sentence
//! for the operator, and nothing is published.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use vnav_planner::{Cell, OccupancyGrid};
use vnav_schemas::{MapRef, MissionAction, MissionCommand, MissionPlan, Stamp, Waypoint};

/// A request from the dashboard (JSON over the WebSocket, tagged by `op`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum Request {
    /// Plan on a map: `yaml` is the map's YAML on the ground PC (relative paths from the
    /// dashboard's working directory); `start` (north, east) defaults to where the UAV is.
    LoadMap { yaml: String, start: Option<[f64; 2]>, goal: [f64; 2], altitude_m: Option<f64> },
    /// A mission file's text (`vnav fly`'s `[mission]` format, or its keys at top level):
    /// `waypoints = [[n, e, d], …]`, or `map` + `goal` (+ `start`), and `altitude_m`.
    LoadMission { text: String },
    /// start | pause | resume | land | abort.
    Command { action: String },
}

/// Why an operator's request was refused: one sentence for the dashboard and the log.
#[derive(Clone, Debug, PartialEq)]
pub struct InputError(pub String);

impl std::error::Error for InputError {}

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

fn err<T>(msg: impl Into<String>) -> Result<T, InputError> {
    Err(InputError(msg.into()))
}

/// What the checks need from the config.
#[derive(Clone, Debug)]
pub struct Limits {
    pub safety_distance_m: f64,
    pub default_altitude_m: f64,
    /// Relative map paths are taken from here (the dashboard's working directory).
    pub base_dir: PathBuf,
}

/// The mission as a file gives it (extra keys of `vnav fly`'s format, such as `setup` or
/// `scenario`, are the simulation's business and ignored here).
#[derive(Debug, Deserialize)]
struct MissionText {
    #[serde(default)]
    name: Option<String>,
    altitude_m: Option<f64>,
    map: Option<String>,
    start: Option<[f64; 2]>,
    goal: Option<[f64; 2]>,
    #[serde(default)]
    waypoints: Vec<[f64; 3]>,
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn wp(p: [f64; 3]) -> Waypoint {
    Waypoint { x: p[0], y: p[1], z: p[2], yaw: 0.0 }
}

/// Checks that `which` (north, east) is a cell the planner may plan from or to.
fn check_point(map: &OccupancyGrid, which: &str, p: [f64; 2], yaml: &str) -> Result<(), InputError> {
    if !finite(&p) {
        return err(format!("the {which} ({}, {}) is not a number", p[0], p[1]));
    }
    let Some(c) = map.world_to_cell(p) else {
        let (o, r) = (map.origin(), map.resolution());
        return err(format!(
            "the {which} ({:.2}, {:.2}) is outside the map {yaml} (north {:.2}..{:.2}, east {:.2}..{:.2})",
            p[0],
            p[1],
            o[0],
            o[0] + map.width() as f64 * r,
            o[1],
            o[1] + map.height() as f64 * r
        ));
    };
    match map.cell(c) {
        Some(Cell::Free) => Ok(()),
        Some(Cell::Safety) => err(format!(
            "the {which} ({:.2}, {:.2}) is within the {} m safety distance of an obstacle on {yaml}",
            p[0],
            p[1],
            map.safety_distance()
        )),
        Some(cell) => err(format!("the {which} ({:.2}, {:.2}) is in an obstacle on {yaml} ({cell:?} cell)", p[0], p[1])),
        None => err(format!("the {which} is outside the map {yaml}")),
    }
}

fn altitude(a: Option<f64>, limits: &Limits) -> Result<f64, InputError> {
    let a = a.unwrap_or(limits.default_altitude_m);
    if !(a.is_finite() && a > 0.0) {
        return err(format!("the altitude must be a positive number of metres (got {a})"));
    }
    Ok(a)
}

/// A map mission: the map loads, start (if given) and goal are free cells of it.
pub fn map_plan(
    yaml: &str,
    start: Option<[f64; 2]>,
    goal: [f64; 2],
    altitude_m: Option<f64>,
    limits: &Limits,
    mission_id: u64,
) -> Result<MissionPlan, InputError> {
    let yaml = yaml.trim();
    if yaml.is_empty() {
        return err("no map given: name the map's YAML file");
    }
    let alt = altitude(altitude_m, limits)?;
    let path = if Path::new(yaml).is_absolute() { PathBuf::from(yaml) } else { limits.base_dir.join(yaml) };
    let map = OccupancyGrid::load(&path, limits.safety_distance_m).map_err(|e| InputError(format!("map {yaml}: {e}")))?;
    if let Some(s) = start {
        check_point(&map, "start", s, yaml)?;
    }
    check_point(&map, "goal", goal, yaml)?;
    // The planner reads the map itself: send the path it was checked at.
    let abs = std::fs::canonicalize(&path).unwrap_or(path);
    let z = -alt;
    Ok(MissionPlan {
        stamp: Stamp { seq: 0, stamp_ns: 0 },
        mission_id,
        map: Some(MapRef { yaml_path: abs.display().to_string() }),
        start: start.map(|s| wp([s[0], s[1], z])),
        goal: Some(wp([goal[0], goal[1], z])),
        waypoints: vec![],
        altitude_m: alt,
    })
}

/// A mission file's text: a waypoint list, or a map with a goal (checked as [`map_plan`]).
pub fn mission_plan(text: &str, limits: &Limits, mission_id: u64) -> Result<(String, MissionPlan), InputError> {
    let table: toml::Table = toml::from_str(text).map_err(|e: toml::de::Error| InputError(format!("the mission does not parse: {}", e.message())))?;
    let inner = match table.get("mission") {
        Some(toml::Value::Table(t)) => t.clone(),
        Some(_) => return err("the mission's [mission] must be a table"),
        None => table,
    };
    let m: MissionText =
        toml::Value::Table(inner).try_into().map_err(|e: toml::de::Error| InputError(format!("the mission is not readable: {}", e.message())))?;
    let name = m.name.clone().unwrap_or_else(|| "mission".into());
    match (&m.map, m.goal, m.waypoints.is_empty()) {
        (Some(map), Some(goal), true) => Ok((name, map_plan(map, m.start, goal, m.altitude_m, limits, mission_id)?)),
        (Some(_), None, true) => err("a mission with a map needs a goal = [north, east]"),
        (Some(_), _, false) => err("give either a map with a goal or waypoints, not both"),
        (None, Some(_), _) => err("a goal needs a map to plan on (or give waypoints instead)"),
        (None, None, true) => err("nothing to fly: give waypoints = [[north, east, down], …] or a map with a goal"),
        (None, None, false) => {
            let alt = altitude(m.altitude_m, limits)?;
            if let Some(w) = m.waypoints.iter().find(|w| !finite(&w[..])) {
                return err(format!("waypoint {w:?} is not finite"));
            }
            if m.waypoints.iter().any(|w| w[2] > 0.0) {
                return err("a waypoint's down coordinate must be ≤ 0 (NED: altitude = -down)");
            }
            let plan = MissionPlan {
                stamp: Stamp::default(),
                mission_id,
                map: None,
                start: None,
                goal: None,
                waypoints: m.waypoints.iter().map(|w| wp(*w)).collect(),
                altitude_m: alt,
            };
            Ok((name, plan))
        }
    }
}

/// A button: the command for `mission_id` (0 when the dashboard loaded none). Start needs
/// a path from the planner: without one the vehicle would take off and hover.
pub fn command(action: &str, mission_id: u64, plan_seen: bool) -> Result<MissionCommand, InputError> {
    let action = match action {
        "start" => MissionAction::Start,
        "pause" => MissionAction::Pause,
        "resume" => MissionAction::Resume,
        "land" => MissionAction::Land,
        "abort" => MissionAction::Abort,
        other => return err(format!("unknown command {other:?} (start, pause, resume, land, abort)")),
    };
    if action == MissionAction::Start && !plan_seen {
        return err("no path from the planner yet: load a map or a mission first");
    }
    Ok(MissionCommand { stamp: Stamp::default(), mission_id, action })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo() -> PathBuf {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
    }

    fn limits() -> Limits {
        Limits { safety_distance_m: 1.0, default_altitude_m: 1.5, base_dir: repo() }
    }

    /// A free point of the hall map and one inside its shelving (found, not assumed).
    fn hall_points() -> ([f64; 2], [f64; 2]) {
        let map = OccupancyGrid::load(repo().join("deploy/maps/hall.yaml"), 1.0).unwrap();
        let mut free = None;
        let mut blocked = None;
        for iy in 0..map.height() {
            for ix in 0..map.width() {
                match map.base_cell((ix, iy)) {
                    Some(Cell::Occupied) if blocked.is_none() && ix > 0 && iy > 0 => blocked = Some(map.cell_centre((ix, iy))),
                    _ if map.cell((ix, iy)) == Some(Cell::Free) && free.is_none() => free = Some(map.cell_centre((ix, iy))),
                    _ => {}
                }
            }
        }
        (free.unwrap(), blocked.unwrap())
    }

    #[test]
    fn a_good_map_mission_becomes_a_plan_on_the_checked_map() {
        let (free, _) = hall_points();
        let p = map_plan("deploy/maps/hall.yaml", None, free, Some(2.0), &limits(), 5).unwrap();
        assert_eq!(p.mission_id, 5);
        let yaml = &p.map.as_ref().unwrap().yaml_path;
        assert!(Path::new(yaml).is_absolute() && yaml.ends_with("deploy/maps/hall.yaml"), "{yaml}");
        assert_eq!(p.goal.unwrap().z, -2.0);
        assert_eq!(p.altitude_m, 2.0);
        assert!(p.waypoints.is_empty() && p.start.is_none());
    }

    #[test]
    fn bad_maps_and_points_say_what_is_wrong() {
        let (free, blocked) = hall_points();
        let l = limits();
        let e = map_plan("deploy/maps/nosuch.yaml", None, free, None, &l, 1).unwrap_err().0;
        assert!(e.contains("nosuch.yaml") && e.contains("cannot read"), "{e}");
        let e = map_plan("deploy/maps/hall.yaml", None, [1000.0, 3.0], None, &l, 1).unwrap_err().0;
        assert!(e.contains("goal") && e.contains("outside the map"), "{e}");
        let e = map_plan("deploy/maps/hall.yaml", Some(blocked), free, None, &l, 1).unwrap_err().0;
        assert!(e.contains("start") && e.contains("obstacle"), "{e}");
        let e = map_plan("deploy/maps/hall.yaml", None, free, Some(-1.0), &l, 1).unwrap_err().0;
        assert!(e.contains("altitude"), "{e}");
        let e = map_plan(" ", None, free, None, &l, 1).unwrap_err().0;
        assert!(e.contains("no map"), "{e}");

        // A corrupt map: the YAML names a PGM that is not one.
        let dir = std::env::temp_dir().join(format!("vnav-ground-map-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("bad.pgm"), b"P5\n10 10\n255\nshort").unwrap();
        std::fs::write(dir.join("bad.yaml"), "image: bad.pgm\nresolution: 0.5\norigin: [0, 0, 0]\n").unwrap();
        let e = map_plan(dir.join("bad.yaml").to_str().unwrap(), None, [1.0, 1.0], None, &l, 1).unwrap_err().0;
        assert!(e.contains("bad.yaml") && e.contains("image"), "{e}");
        std::fs::write(dir.join("worse.yaml"), "image: [not, a, name\n").unwrap();
        let e = map_plan(dir.join("worse.yaml").to_str().unwrap(), None, [1.0, 1.0], None, &l, 1).unwrap_err().0;
        assert!(e.contains("YAML"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn mission_files_parse_in_both_layouts() {
        let l = limits();
        let hop = std::fs::read_to_string(repo().join("deploy/missions/hop.toml")).unwrap();
        let (name, p) = mission_plan(&hop, &l, 3).unwrap();
        assert_eq!(name, "hop");
        assert_eq!(p.waypoints.len(), 3);
        assert_eq!((p.waypoints[2].x, p.waypoints[2].y, p.waypoints[2].z), (-3.0, 2.0, -1.5));
        assert!(p.map.is_none());

        let (_, p) = mission_plan("waypoints = [[0, 0, -1], [1, 0, -1]]\naltitude_m = 1.0", &l, 4).unwrap();
        assert_eq!((p.waypoints.len(), p.altitude_m, p.mission_id), (2, 1.0, 4));

        let (free, _) = hall_points();
        let text = format!("[mission]\nname = 'h'\nmap = 'deploy/maps/hall.yaml'\ngoal = [{}, {}]\n", free[0], free[1]);
        let (_, p) = mission_plan(&text, &l, 4).unwrap();
        assert!(p.map.is_some());
    }

    #[test]
    fn unreadable_missions_are_refused() {
        let l = limits();
        let e = |t: &str| mission_plan(t, &l, 1).unwrap_err().0;
        assert!(e("waypoints = [[0, 0").contains("does not parse"));
        assert!(e("waypoints = [[0, 0]]").contains("not readable"));
        assert!(e("waypoints = 'north'").contains("not readable"));
        assert!(e("altitude_m = 2.0").contains("nothing to fly"));
        assert!(e("goal = [1.0, 2.0]").contains("needs a map"));
        assert!(e("map = 'deploy/maps/hall.yaml'").contains("needs a goal"));
        assert!(e("waypoints = [[0, 0, nan]]").contains("not finite"));
        assert!(e("waypoints = [[0, 0, 1.5]]").contains("down"));
        assert!(e("waypoints = [[0, 0, -1]]\naltitude_m = 0").contains("altitude"));
        assert!(e("map = 'deploy/maps/hall.yaml'\ngoal = [-50.0, 1.0]").contains("outside the map"));
    }

    #[test]
    fn commands() {
        assert_eq!(command("abort", 7, false).unwrap().action, MissionAction::Abort);
        assert_eq!(command("land", 0, false).unwrap().mission_id, 0);
        assert!(command("start", 7, false).unwrap_err().0.contains("no path"));
        assert_eq!(command("start", 7, true).unwrap().action, MissionAction::Start);
        assert!(command("fly", 7, true).unwrap_err().0.contains("unknown command"));
        let r: Request = serde_json::from_str(r#"{"op":"load_map","yaml":"m.yaml","start":null,"goal":[1,2],"altitude_m":null}"#).unwrap();
        assert_eq!(r, Request::LoadMap { yaml: "m.yaml".into(), start: None, goal: [1.0, 2.0], altitude_m: None });
        assert!(serde_json::from_str::<Request>(r#"{"op":"launch_missiles"}"#).is_err());
    }
}
