//! `vnav plan`: plan on a ROS map_server map from the command line, and
//! `vnav bench planner`: SA against Theta* on random and seed-like maps.
//!
//! `vnav plan <map.yaml> --start X,Y --goal X,Y [--planner sa|optimal]
//! [--altitude M] [--json PATH]` prints the waypoints (x, y, z, ψ in NED),
//! the path length, the optimal (Theta*) length and the planning time.
//! `vnav plan --write-examples DIR` writes the indoor and outdoor example
//! maps (`deploy/maps/`) from the pictures in [`EXAMPLES`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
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

pub struct PlanArgs {
    pub map: PathBuf,
    pub start: String,
    pub goal: String,
    pub planner: String,
    pub altitude: f64,
    pub safety: f64,
    pub json: Option<PathBuf>,
}

pub fn plan(a: &PlanArgs) -> Result<()> {
    let kind: PlannerKind = a.planner.parse()?;
    let (start, goal) = (parse_xy(&a.start)?, parse_xy(&a.goal)?);
    let map = OccupancyGrid::load(&a.map, a.safety)?;
    let z = -a.altitude;
    let cfg = PlannerConfig::default();
    let path = vnav_planner::plan(&map, [start[0], start[1], z], [goal[0], goal[1], z], kind, &cfg)?;
    let optimal = vnav_planner::plan(&map, [start[0], start[1], z], [goal[0], goal[1], z], PlannerKind::Optimal, &cfg)?;
    let time_ms = path.planning_time.as_secs_f64() * 1e3;
    println!("map {} ({}x{} cells of {} m), planner {}", a.map.display(), map.width(), map.height(), map.resolution(), a.planner);
    println!("{:>4} {:>9} {:>9} {:>7} {:>8}", "#", "x (N) m", "y (E) m", "z m", "ψ deg");
    for (k, w) in path.waypoints.iter().enumerate() {
        println!("{k:>4} {:>9.2} {:>9.2} {:>7.2} {:>8.1}", w.x, w.y, w.z, w.psi.to_degrees());
    }
    let ratio = path.length_m / optimal.length_m.max(1e-9);
    println!("length {:.2} m, optimal {:.2} m (ratio {ratio:.4}), time {time_ms:.1} ms", path.length_m, optimal.length_m);
    if let Some(p) = &a.json {
        let r = PlanReport {
            map: a.map.display().to_string(),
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

// ------------------------------------------------------------ benchmark

/// A random 50×50 map: rectangles of 1-6 cells until ~`density` of the
/// cells are obstacles, start and goal in opposite corners kept clear.
pub fn random_map(rng: &mut ChaCha8Rng, n: usize, density: f64) -> Result<OccupancyGrid> {
    let mut rows = vec![vec![b'.'; n]; n];
    let mut filled = 0usize;
    let target = (density * (n * n) as f64) as usize;
    while filled < target {
        let (w, h) = (rng.random_range(1..=6), rng.random_range(1..=6));
        let (x0, y0) = (rng.random_range(0..n - w), rng.random_range(0..n - h));
        for row in rows.iter_mut().skip(y0).take(h) {
            for c in row.iter_mut().skip(x0).take(w) {
                if *c == b'.' {
                    *c = b'#';
                    filled += 1;
                }
            }
        }
    }
    // Clear 4×4 corners for the start (south-west) and the goal (north-east).
    for r in 0..4 {
        for c in 0..4 {
            rows[n - 1 - r][c] = b'.';
            rows[r][n - 1 - c] = b'.';
        }
    }
    let text: Vec<String> = rows.into_iter().map(|r| String::from_utf8(r).unwrap_or_default()).collect();
    Ok(OccupancyGrid::from_ascii(&text.join("\n"), 1.0, DEFAULT_SAFETY_DISTANCE_M)?)
}

/// Serialised as the issue's layout `{"maps", "length_ratio_median",
/// "length_ratio_max", "time_ms_p50", "time_ms_p99"}`; the rest is printed.
#[derive(Serialize)]
pub struct PlannerBench {
    #[serde(skip)]
    pub machine: String,
    pub maps: usize,
    #[serde(skip)]
    pub unreachable_skipped: usize,
    pub length_ratio_median: f64,
    pub length_ratio_max: f64,
    pub time_ms_p50: f64,
    pub time_ms_p99: f64,
    #[serde(skip)]
    pub optimal_time_ms_p50: f64,
    #[serde(skip)]
    pub examples: Vec<ExampleResult>,
}


pub struct ExampleResult {
    pub name: String,
    pub sa_length_m: f64,
    pub optimal_length_m: f64,
    pub ratio: f64,
    pub time_ms: f64,
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i]
}

pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()))
        .unwrap_or_else(|| "unknown CPU".into());
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cpu}, {n} threads")
}

pub fn bench_planner(random_maps: usize, seed: u64) -> Result<PlannerBench> {
    let cfg = PlannerConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut ratios, mut times, mut opt_times) = (Vec::new(), Vec::new(), Vec::new());
    let mut skipped = 0;
    let mut done = 0;
    while done < random_maps {
        let map = random_map(&mut rng, 50, 0.25)?;
        let (s, g) = ([1.5, 1.5, -1.5], [48.5, 48.5, -1.5]);
        let t = Instant::now();
        let Ok(opt) = vnav_planner::plan(&map, s, g, PlannerKind::Optimal, &cfg) else {
            skipped += 1; // walled off: draw another map
            continue;
        };
        opt_times.push(t.elapsed().as_secs_f64() * 1e3);
        let sa = vnav_planner::plan(&map, s, g, PlannerKind::Sa, &cfg)?;
        ratios.push(sa.length_m / opt.length_m);
        times.push(sa.planning_time.as_secs_f64() * 1e3);
        done += 1;
    }
    let mut examples = Vec::new();
    for e in &EXAMPLES {
        let map = example_grid(e)?;
        let (s, g) = ([e.start[0], e.start[1], -1.5], [e.goal[0], e.goal[1], -1.5]);
        let opt = vnav_planner::plan(&map, s, g, PlannerKind::Optimal, &cfg)?;
        let sa = vnav_planner::plan(&map, s, g, PlannerKind::Sa, &cfg)?;
        let r = sa.length_m / opt.length_m;
        let ms = sa.planning_time.as_secs_f64() * 1e3;
        ratios.push(r);
        times.push(ms);
        examples.push(ExampleResult { name: e.name.into(), sa_length_m: sa.length_m, optimal_length_m: opt.length_m, ratio: r, time_ms: ms });
    }
    let maps = ratios.len();
    let length_ratio_max = ratios.iter().copied().fold(0.0, f64::max);
    Ok(PlannerBench {
        machine: machine(),
        maps,
        unreachable_skipped: skipped,
        length_ratio_median: percentile(&mut ratios, 0.5),
        length_ratio_max,
        time_ms_p50: percentile(&mut times.clone(), 0.5),
        time_ms_p99: percentile(&mut times, 0.99),
        optimal_time_ms_p50: percentile(&mut opt_times, 0.5),
        examples,
    })
}

pub fn print_planner(b: &PlannerBench) {
    println!("planner benchmark on {} ({} maps: random 50x50 at 25 % + indoor/outdoor; {} walled-off maps redrawn)", b.machine, b.maps, b.unreachable_skipped);
    println!("  SA/optimal length   median {:.4}   max {:.4}   (target <= 1.02)", b.length_ratio_median, b.length_ratio_max);
    println!("  SA planning time    p50 {:.1} ms   p99 {:.1} ms   (target p50 <= 100 ms); Theta* p50 {:.2} ms", b.time_ms_p50, b.time_ms_p99, b.optimal_time_ms_p50);
    for e in &b.examples {
        println!("  {:<8} SA {:.2} m, optimal {:.2} m, ratio {:.4}, {:.1} ms", e.name, e.sa_length_m, e.optimal_length_m, e.ratio, e.time_ms);
    }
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
    fn planner_json_has_exactly_the_issues_layout() {
        let b = PlannerBench {
            machine: "cpu".into(),
            maps: 2,
            unreachable_skipped: 1,
            length_ratio_median: 1.0,
            length_ratio_max: 1.01,
            time_ms_p50: 30.0,
            time_ms_p99: 50.0,
            optimal_time_ms_p50: 0.2,
            examples: Vec::new(),
        };
        let v = serde_json::to_value(&b).unwrap();
        let mut keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
        keys.sort();
        assert_eq!(keys, ["length_ratio_max", "length_ratio_median", "maps", "time_ms_p50", "time_ms_p99"]);
    }

    #[test]
    fn parse_xy_rejects_garbage() {
        assert_eq!(parse_xy("1.5, -2").unwrap(), [1.5, -2.0]);
        assert!(parse_xy("1").is_err() && parse_xy("a,b").is_err() && parse_xy("1,2,3").is_err());
    }
}
