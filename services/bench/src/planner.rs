//! `vnav bench planner`: SA against Theta* on random 50×50 maps and the indoor/outdoor
//! example maps of `vnav plan` (deploy/maps/).
//!
//! Percentiles: the value at index round((n−1)·q) of the sorted samples
//! ([`vnav_common::stats::rounded_rank`]).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use vnav::plan::{EXAMPLES, example_grid};
use vnav_common::stats::rounded_rank;
use vnav_planner::{OccupancyGrid, PlannerConfig, PlannerKind, map::DEFAULT_SAFETY_DISTANCE_M};

use crate::report::{self, Report};

/// `vnav bench planner`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(long, default_value_t = 100)]
    pub maps: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn main(a: &Args) -> Result<()> {
    report::emit(&run(a.maps, a.seed)?, a.json.as_deref())
}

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

/// Serialised as `{"maps", "length_ratio_median",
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

pub fn run(random_maps: usize, seed: u64) -> Result<PlannerBench> {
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
        machine: report::machine(),
        maps,
        unreachable_skipped: skipped,
        length_ratio_median: rounded_rank(&ratios, 0.5),
        length_ratio_max,
        time_ms_p50: rounded_rank(&times, 0.5),
        time_ms_p99: rounded_rank(&times, 0.99),
        optimal_time_ms_p50: rounded_rank(&opt_times, 0.5),
        examples,
    })
}

impl Report for PlannerBench {
    fn print_table(&self) {
        let b = self;
        println!("planner benchmark on {} ({} maps: random 50x50 at 25 % + indoor/outdoor; {} walled-off maps redrawn)", b.machine, b.maps, b.unreachable_skipped);
        println!("  SA/optimal length   median {:.4}   max {:.4}   (target <= 1.02)", b.length_ratio_median, b.length_ratio_max);
        println!("  SA planning time    p50 {:.1} ms   p99 {:.1} ms   (target p50 <= 100 ms); Theta* p50 {:.2} ms", b.time_ms_p50, b.time_ms_p99, b.optimal_time_ms_p50);
        for e in &b.examples {
            println!("  {:<8} SA {:.2} m, optimal {:.2} m, ratio {:.4}, {:.1} ms", e.name, e.sa_length_m, e.optimal_length_m, e.ratio, e.time_ms);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
