//! `vnav plan`: plan on a ROS map_server map from the command line (the
//! example maps are also the planner benchmark's, `vnav bench planner`).
//!
//! `vnav plan <map.yaml> --start X,Y --goal X,Y [--planner sa|optimal]
//! [--altitude M] [--json PATH]` prints the waypoints (x, y, z, ψ in NED),
//! the path length, the optimal (Theta*) length and the planning time.
//! `vnav plan --write-examples DIR` writes the indoor and outdoor example
//! maps (`deploy/maps/`) from the pictures in [`EXAMPLES`].

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use serde::Serialize;
use vnav_planner::{OccupancyGrid, PlannerConfig, PlannerKind, map::DEFAULT_SAFETY_DISTANCE_M};

/// A seed-like example map: name, picture (first line = largest east, like
/// the PGM; `#` obstacle), start and goal (north, east) for the benchmark.
pub struct Example {
    pub name: &'static str,
    pub picture: &'static str,
    pub start: [f64; 2],
    pub goal: [f64; 2],
}

/// Indoor: a 24 × 16 m hall with walls, a partition with a door and
/// furniture (Fig. 5.1's kind of grid; the seed's indoor flights were up to
/// 2.5 m high in a lab). Outdoor: a 60 × 40 m yard with buildings, a row of
/// trees and a fence with a gap (the scale of the seed's 117-132 m flights).
pub const EXAMPLES: [Example; 2] = [
    Example {
        name: "indoor",
        picture: "
########################
#......................#
#..##..................#
#..##............###...#
#...........#....###...#
#...........#..........#
#.....####..#..........#
#.....####.............#
#..................#...#
#..................#...#
#..######...#......#...#
#...........#..........#
#...............####...#
#......................#
#......................#
########################",
        start: [2.5, 2.5],
        goal: [21.5, 13.5],
    },
    Example {
        name: "outdoor",
        picture: "
............................................................
............................................................
....######.................#.............#..........###.....
....######.................#.............#..........###.....
....######.................#.............#..........###.....
....######.................#.............#..................
...........................#.............#..................
...........................#.............#..................
..............#..#..#..#...#.............#......########....
...........................#.............#......########....
...........................#.............#......########....
...........................#.............#......########....
.........................................#..................
.........................................#..................
.........................................#..................
...........########......................#.........#........
...........########......................#.........#........
...........########................................#........
...........########...............................##........
...........########.........................................
...........########.........................................
.........................................#..................
...........................#.............#.......####.......
...........................#.............#.......####.......
...#......#................#.............#.......####.......
...#......#................#.............#..................
...#......#................#.............#..................
...#......#................#.............#..................
...........................#.............#......#..#..#.....
...........................#.............#..................
...........................#......######.#..................
...........................#......######.#..................
...............#####.......#......######.#..................
...............#####.......#......######.#..................
...........................#.............#..................
...........................#.............#..................
...........................#.............#..................
...........................#.............#..................
............................................................
............................................................",
        start: [2.5, 2.5],
        goal: [57.5, 37.5],
    },
];

pub fn example_grid(e: &Example) -> Result<OccupancyGrid> {
    OccupancyGrid::from_ascii(e.picture, 1.0, DEFAULT_SAFETY_DISTANCE_M).map_err(|err| anyhow!("example {}: {err}", e.name))
}

/// Write every example as `<dir>/<name>.yaml` + `<name>.pgm`.
pub fn write_examples(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for e in &EXAMPLES {
        let g = example_grid(e)?;
        let (yaml, pgm) = g.to_pgm_yaml(&format!("{}.pgm", e.name))?;
        let header = format!(
            "# vnav example map '{}' ({}x{} cells of {} m; map x = north, y = east).\n# Written by `vnav plan --write-examples`; benchmark start {:?}, goal {:?}.\n",
            e.name,
            g.width(),
            g.height(),
            g.resolution(),
            e.start,
            e.goal
        );
        std::fs::write(dir.join(format!("{}.yaml", e.name)), header + &yaml)?;
        std::fs::write(dir.join(format!("{}.pgm", e.name)), pgm)?;
        println!("wrote {}/{}.yaml (+ .pgm)", dir.display(), e.name);
    }
    Ok(())
}

fn parse_xy(s: &str) -> Result<[f64; 2]> {
    let mut it = s.split(',').map(|v| v.trim().parse::<f64>());
    match (it.next(), it.next(), it.next()) {
        (Some(Ok(x)), Some(Ok(y)), None) if x.is_finite() && y.is_finite() => Ok([x, y]),
        _ => bail!("'{s}' is not X,Y (metres, north,east)"),
    }
}

#[derive(Serialize)]
struct PlanReport {
    map: String,
    planner: String,
    start: [f64; 2],
    goal: [f64; 2],
    /// (x, y, z, ψ) NED.
    waypoints: Vec<[f64; 4]>,
    length_m: f64,
    optimal_length_m: f64,
    length_ratio: f64,
    time_ms: f64,
}

/// `vnav plan`: plan a path on a ROS map_server map (or write the example maps).
#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    /// The map's YAML file.
    pub map: Option<PathBuf>,
    /// Start X,Y (north,east metres).
    #[arg(long, allow_hyphen_values = true)]
    pub start: Option<String>,
    /// Goal X,Y (north,east metres).
    #[arg(long, allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// sa | optimal
    #[arg(long, default_value = "sa")]
    pub planner: String,
    /// Flight altitude (m, z = -altitude).
    #[arg(long, default_value_t = 1.5)]
    pub altitude: f64,
    /// Safety distance around obstacles (m).
    #[arg(long, default_value_t = 1.0)]
    pub safety: f64,
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the indoor/outdoor example maps into this folder instead.
    #[arg(long)]
    pub write_examples: Option<PathBuf>,
}

/// `vnav plan`: write the examples, or plan from `--start` to `--goal` on the map.
pub fn run(a: &PlanArgs) -> Result<()> {
    match (&a.write_examples, &a.map, &a.start, &a.goal) {
        (Some(dir), _, _, _) => write_examples(dir),
        (None, Some(map), Some(start), Some(goal)) => plan(map, start, goal, a),
        _ => bail!("usage: vnav plan <map.yaml> --start X,Y --goal X,Y [--planner sa|optimal] [--json PATH]"),
    }
}

fn plan(map_path: &Path, start: &str, goal: &str, a: &PlanArgs) -> Result<()> {
    let kind: PlannerKind = a.planner.parse()?;
    let (start, goal) = (parse_xy(start)?, parse_xy(goal)?);
    let map = OccupancyGrid::load(map_path, a.safety)?;
    let z = -a.altitude;
    let cfg = PlannerConfig::default();
    let path = vnav_planner::plan(&map, [start[0], start[1], z], [goal[0], goal[1], z], kind, &cfg)?;
    let optimal = vnav_planner::plan(&map, [start[0], start[1], z], [goal[0], goal[1], z], PlannerKind::Optimal, &cfg)?;
    let time_ms = path.planning_time.as_secs_f64() * 1e3;
    println!("map {} ({}x{} cells of {} m), planner {}", map_path.display(), map.width(), map.height(), map.resolution(), a.planner);
    println!("{:>4} {:>9} {:>9} {:>7} {:>8}", "#", "x (N) m", "y (E) m", "z m", "ψ deg");
    for (k, w) in path.waypoints.iter().enumerate() {
        println!("{k:>4} {:>9.2} {:>9.2} {:>7.2} {:>8.1}", w.x, w.y, w.z, w.psi.to_degrees());
    }
    let ratio = path.length_m / optimal.length_m.max(1e-9);
    println!("length {:.2} m, optimal {:.2} m (ratio {ratio:.4}), time {time_ms:.1} ms", path.length_m, optimal.length_m);
    if let Some(p) = &a.json {
        let r = PlanReport {
            map: map_path.display().to_string(),
            planner: a.planner.clone(),
            start,
            goal,
            waypoints: path.waypoints.iter().map(|w| [w.x, w.y, w.z, w.psi]).collect(),
            length_m: path.length_m,
            optimal_length_m: optimal.length_m,
            length_ratio: ratio,
            time_ms,
        };
        std::fs::write(p, serde_json::to_string_pretty(&r)?)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn examples_parse_and_are_solvable() {
        for e in &EXAMPLES {
            let g = example_grid(e).unwrap();
            let cfg = PlannerConfig::default();
            let p = vnav_planner::plan(&g, [e.start[0], e.start[1], -1.5], [e.goal[0], e.goal[1], -1.5], PlannerKind::Optimal, &cfg);
            let p = p.unwrap_or_else(|err| panic!("{}: {err}", e.name));
            let direct = (e.goal[0] - e.start[0]).hypot(e.goal[1] - e.start[1]);
            assert!(p.length_m > direct, "{}: obstacles should force a detour", e.name);
        }
    }

    #[test]
    fn committed_maps_match_the_examples() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/maps");
        for e in &EXAMPLES {
            let g = OccupancyGrid::load(dir.join(format!("{}.yaml", e.name)), DEFAULT_SAFETY_DISTANCE_M).unwrap();
            assert_eq!(g, example_grid(e).unwrap(), "{} differs: rerun vnav plan --write-examples deploy/maps", e.name);
        }
    }

    #[test]
    fn parse_xy_rejects_garbage() {
        assert_eq!(parse_xy("1.5, -2").unwrap(), [1.5, -2.0]);
        assert!(parse_xy("1").is_err() && parse_xy("a,b").is_err() && parse_xy("1,2,3").is_err());
    }
}
