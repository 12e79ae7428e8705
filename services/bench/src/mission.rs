//! `vnav bench mission`: the closed loop end to end, every service a real process on the bus.
//!
//! - **Latency**: the hall mission (`deploy/missions/hall.toml`, 640×480 downward camera)
//!   flown in real time, `--latency-flights` times: camera exposure (the frame's stamp, the
//!   exposure's mid-point) → the setpoint computed from that frame written to the MAVLink
//!   socket, as the gateway's tap logs it ([`vnav::fly::flight::FlightLog::latencies_from_tap`]),
//!   over every command of the flights computed from a frame (not the controller's clock-stepped
//!   hover commands while it has no fresh pose).
//! - **Missions**: `--missions N` lock-step hall missions (`deploy/missions/hall.toml`'s
//!   map and world) flown on VO alone, `--jobs` at a time. Each has a goal drawn from the
//!   map's free cells at least 6 m from the take-off point, and up to
//!   `--obstacles-per-mission` (default two) unmapped frontal obstacles standing on as many
//!   longest legs (≥ 3 m) of the path the optimal planner
//!   finds, 40-60 % along them: a person (one of the photographs, a 0.6 × 1.8 m panel
//!   facing the UAV), a textured box or a textured pillar, with the real detector in the
//!   loop. Success = landed within the mission's tolerance of the goal (truth) without
//!   touching anything. Each unmapped obstacle is an encounter judged on its own: failed
//!   when the UAV touched it (came closer than its radius), avoided when it came within
//!   2 m and did not touch it, or when its mission succeeded; an obstacle never come near
//!   on a mission that failed before it is "not reached" and counted apart. The stricter
//!   count, where a failed mission fails all its encounters, is printed beside it.
//!   Drift = VO's horizontal error at the end.
//!
//! JSON (`--json`, rewritten after every mission so a long run can be read while it goes):
//! `{"latency_ms_p50", "latency_ms_p99", "missions", "mission_success_pct",
//! "final_error_m_median", "avoidance_encounters", "avoidance_success_pct"}` plus
//! `avoidance_not_reached`, `avoidance_success_pct_by_mission`, `vo_drift_m_median`,
//! `latency_samples`, `latency_per_flight_ms` (each real-time flight's p50, p99, max), `missions_flown`,
//! `per_mission` and `machine`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use vnav_planner::{Cell, OccupancyGrid, PlannerConfig, PlannerKind};
use vnav_sim::render::world::{ObstacleSpec, ShapeSpec};
use vnav_sim::scenario::Scenario;

use vnav::fly::{self, flight::NEAR_M, flight::Summary, mission::MissionSpec};
use vnav_common::stats::{median, quantile};

use crate::report::{self, Report};

/// `vnav bench mission`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(long, default_value_t = 100)]
    pub missions: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Real-time hall flights timed for the latency (0: none).
    #[arg(long, default_value_t = 1)]
    pub latency_flights: usize,
    /// Lock-step missions flown at the same time (each flight's chain is serial, so two
    /// use a 2-core machine better than one).
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Fly only these missions of the run (comma-separated indices), e.g. to look at
    /// the failures of an earlier run with the same --seed.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<usize>,
    /// Keep each mission's flight record (flight.csv/svg, summary.json) under DIR.
    #[arg(long, value_name = "DIR")]
    pub keep: Option<PathBuf>,
    /// Unmapped frontal obstacles per mission, at most: one on each of this many
    /// longest legs (≥ 3 m) of the planned path.
    #[arg(long, default_value_t = 2)]
    pub obstacles_per_mission: usize,
}

/// The JSON is written by [`run`] after every mission; here the table and "wrote PATH".
pub fn main(a: &Args) -> Result<()> {
    let r = run(a)?;
    r.print_table();
    if let Some(p) = &a.json {
        println!("wrote {}", p.display());
    }
    Ok(())
}

const PHOTOS: [&str; 3] = ["astronaut.png", "chelsea.png", "coffee.png"];

fn free_port_udp() -> Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port())
}
fn free_port_tcp() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

fn fly_options(lockstep: bool, out: PathBuf, i: usize) -> Result<fly::Options> {
    Ok(fly::Options {
        mission: PathBuf::new(),
        lockstep,
        on_truth: false,
        json: None,
        out: Some(out),
        mavlink_port: Some(free_port_udp()?),
        link_port: Some(free_port_tcp()?),
        vehicle: Some(format!("bm{}x{i}", std::process::id())),
        setup: None,
        split: None,
        operator_start: false,
    })
}

/// An unmapped frontal obstacle for an encounter: a person, a box or a pillar, textured as
/// `vnav bench obstacle` textures them (tiled brick, gravel or grass at 2-4 mm a texel, or a
/// photograph fitted to a box's faces).
fn frontal_obstacle(rng: &mut ChaCha8Rng, position: [f64; 3], heading: f64) -> ObstacleSpec {
    let tiled = |rng: &mut ChaCha8Rng| (["brick.png", "gravel.png", "grass.png"][rng.random_range(0..3)], Some(rng.random_range(0.002..0.004)));
    let (shape, (texture, m_per_px)) = match rng.random_range(0..4) {
        // People are what the seed flew at most: half the encounters.
        0 | 1 => (ShapeSpec::Panel { width: 0.6, height: 1.8 }, (PHOTOS[rng.random_range(0..PHOTOS.len())], None)),
        2 => {
            let shape = ShapeSpec::Box { length: 0.6, width: rng.random_range(0.6..1.0), height: rng.random_range(1.8..2.2) };
            (shape, if rng.random_bool(0.5) { tiled(rng) } else { (["coffee.png", "chelsea.png"][rng.random_range(0..2)], None) })
        }
        _ => (ShapeSpec::Pillar { radius: rng.random_range(0.2..0.35), height: 2.5 }, tiled(rng)),
    };
    ObstacleSpec {
        shape,
        position,
        // Facing the UAV flying along the leg (yaw 0 faces south, seen flying north).
        yaw_deg: heading.to_degrees(),
        texture: Some(texture.to_string()),
        colour: None,
        m_per_px,
        tint: None,
        velocity: None,
    }
}

/// A randomised hall mission: the goal, the scenario with the unmapped obstacles on the
/// path, and their indices in the scenario's obstacle list.
fn randomise(rng: &mut ChaCha8Rng, base: &Scenario, map: &OccupancyGrid, i: usize, seed: u64, per_mission: usize) -> Result<([f64; 2], Scenario, Vec<usize>)> {
    let mut free = Vec::new();
    for ix in 0..map.width() {
        for iy in 0..map.height() {
            let c = map.cell_centre((ix, iy));
            if map.cell((ix, iy)) == Some(Cell::Free) && c[0].hypot(c[1]) >= 6.0 {
                free.push(c);
            }
        }
    }
    if free.is_empty() {
        bail!("the hall map has no free cell 6 m from the take-off point");
    }
    let goal = free[rng.random_range(0..free.len())];
    let path = vnav_planner::plan(map, [0.0, 0.0, -1.5], [goal[0], goal[1], -1.5], PlannerKind::Optimal, &PlannerConfig::default())
        .with_context(|| format!("planning to {goal:?}"))?;
    let w = &path.waypoints;
    let mut legs: Vec<(usize, f64)> = (1..w.len()).map(|k| (k, (w[k].x - w[k - 1].x).hypot(w[k].y - w[k - 1].y))).collect();
    legs.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut s = base.clone();
    s.scenario.seed = seed.wrapping_add(i as u64);
    s.scenario.name = format!("bench-mission-{i}");
    // The mapped block stays; the unmapped person of the hall is replaced by this mission's.
    s.world.obstacles.retain(|o| !matches!(o.shape, ShapeSpec::Panel { .. }));
    let mut unmapped = Vec::new();
    for &(k, len) in legs.iter().take(per_mission).filter(|(_, len)| *len >= 3.0) {
        let f = rng.random_range(0.4..0.6);
        let (a, b) = (&w[k - 1], &w[k]);
        let heading = (b.y - a.y).atan2(b.x - a.x);
        let off = rng.random_range(-0.1..0.1);
        let n = a.x + f * (b.x - a.x) - off * heading.sin();
        let e = a.y + f * (b.y - a.y) + off * heading.cos();
        // Not within 2.5 m of the take-off point, the goal or the other obstacle: an
        // encounter needs room to see and pass it.
        let clear = |p: [f64; 2]| (n - p[0]).hypot(e - p[1]) >= 2.5;
        let others_clear = unmapped.iter().all(|&j: &usize| clear([s.world.obstacles[j].position[0], s.world.obstacles[j].position[1]]));
        if len * f.min(1.0 - f) < 1.5 || !clear([0.0, 0.0]) || !clear(goal) || !others_clear {
            continue;
        }
        s.world.obstacles.push(frontal_obstacle(rng, [n, e, 0.0], heading));
        unmapped.push(s.world.obstacles.len() - 1);
    }
    Ok((goal, s, unmapped))
}

/// One lock-step mission's result.
struct Flown {
    index: usize,
    summary: Option<Summary>,
    error: Option<String>,
    unmapped: Vec<usize>,
}

pub fn run(o: &Args) -> Result<MissionBench> {
    let root = std::env::current_dir()?;
    let hall = root.join("deploy/missions/hall.toml");
    if !hall.is_file() {
        bail!("run `vnav bench mission` from the repository root (no {})", hall.display());
    }
    let work = o.keep.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("vnav-bench-mission-{}", std::process::id())));
    std::fs::create_dir_all(&work)?;
    let base_mission = MissionSpec::load(&hall)?;

    let mut latencies = Vec::new();
    // Each flight's own figures too: a stall in one flight shows as its p99 alone.
    let mut per_flight = Vec::new();
    for k in 0..o.latency_flights {
        eprintln!("bench mission: real-time latency flight {}/{}", k + 1, o.latency_flights);
        let (_, log) = fly::fly_mission(&base_mission, &root, &fly_options(false, work.join(format!("latency-{k}")), 1000 + k)?)?;
        let l = &log.latencies_ms;
        let q = |p: f64| (!l.is_empty()).then(|| quantile(l, p));
        eprintln!(
            "bench mission: latency flight {}: p50 {} ms, p99 {} ms, max {} ms over {} commands",
            k + 1,
            q(0.5).map_or("-".into(), |x| format!("{x:.1}")),
            q(0.99).map_or("-".into(), |x| format!("{x:.1}")),
            q(1.0).map_or("-".into(), |x| format!("{x:.1}")),
            l.len()
        );
        per_flight.push(FlightLatency { p50: q(0.5), p99: q(0.99), max: q(1.0), samples: l.len() });
        latencies.extend(log.latencies_ms);
    }

    let base = vnav_sim::scenario::load(&root.join(&base_mission.scenario))?;
    let map_path = root.join(base_mission.map.as_ref().context("the hall mission has a map")?);
    let map = OccupancyGrid::load(&map_path, 1.0)?;
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed);
    // Drawn in order first, so the missions do not depend on --jobs.
    let mut todo = Vec::new();
    for i in 0..o.missions {
        let (goal, scenario, unmapped) = randomise(&mut rng, &base, &map, i, o.seed, o.obstacles_per_mission)?;
        if !o.only.is_empty() && !o.only.contains(&i) {
            continue;
        }
        let scenario_path = work.join(format!("scenario-{i}.toml"));
        std::fs::write(&scenario_path, toml::to_string(&scenario)?)?;
        let mut m = base_mission.clone();
        m.name = format!("bench-mission-{i}");
        m.scenario = scenario_path;
        m.goal = Some(goal);
        todo.push((i, m, unmapped));
    }
    let planned = todo.len();
    eprintln!(
        "bench mission: {planned} missions drawn (seed {}), {} unmapped obstacles on their paths",
        o.seed,
        todo.iter().map(|t| t.2.len()).sum::<usize>()
    );
    // SIGINT/SIGTERM stop the whole run (each flight also stops on them).
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    let queue = std::sync::Mutex::new(todo.into_iter());
    let flown = std::sync::Mutex::new(Vec::<Flown>::new());
    let write_json = |flown: &[Flown]| -> Result<MissionBench> {
        let mut v = figures(planned, &latencies, flown, base_mission.vehicle_radius_m);
        v.latency_per_flight_ms = per_flight.clone();
        if let Some(p) = &o.json {
            report::write_json(&v, p)?;
        }
        Ok(v)
    };
    std::thread::scope(|scope| {
        for _ in 0..o.jobs.max(1) {
            scope.spawn(|| {
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let Some((i, m, unmapped)) = queue.lock().unwrap().next() else { break };
                    let r = fly_options(true, work.join(format!("mission-{i}")), i + 1).and_then(|opts| fly::fly_mission(&m, &root, &opts));
                    let (summary, error) = match r {
                        Ok((s, _)) => (Some(s), None),
                        Err(e) => (None, Some(format!("{e:#}"))),
                    };
                    let line = match (&summary, &error) {
                        (Some(s), _) => format!(
                            "{}, final error {}, {} unmapped obstacle(s), closest {}",
                            if s.success { "SUCCESS" } else { "FAILED" },
                            s.final_error_m.map_or("-".into(), |e| format!("{e:.2} m")),
                            unmapped.len(),
                            unmapped.iter().map(|&j| s.closest_m.get(j).copied().flatten().map_or("-".into(), |c| format!("{c:.2} m"))).collect::<Vec<_>>().join(", ")
                        ),
                        (_, Some(e)) => format!("did not fly: {e}"),
                        _ => unreachable!(),
                    };
                    let mut all = flown.lock().unwrap();
                    all.push(Flown { index: i, summary, error, unmapped });
                    eprintln!("bench mission {i} ({} of {} done): {line}", all.len(), planned);
                    if let Err(e) = write_json(&all) {
                        eprintln!("bench mission: {e:#}");
                    }
                }
            });
        }
    });
    let mut flown = flown.into_inner().unwrap();
    flown.sort_by_key(|f| f.index);
    let v = write_json(&flown)?;
    if o.keep.is_none() {
        let _ = std::fs::remove_dir_all(&work);
    }
    Ok(v)
}

/// The benchmark's figures over the missions flown so far.
fn figures(planned: usize, latencies: &[f64], flown: &[Flown], radius: f64) -> MissionBench {
    let (mut ok, mut errors, mut drifts, mut encounters, mut avoided) = (0usize, Vec::new(), Vec::new(), 0usize, 0usize);
    let (mut not_reached, mut missions_all_avoided) = (0usize, 0usize);
    let mut per = Vec::new();
    for f in flown {
        // Each unmapped obstacle is one encounter, judged on its own: hit when the UAV came
        // closer than its radius (what fails a mission), avoided when it came near and did
        // not hit, or passed it on a mission that succeeded. An obstacle the UAV never came
        // near on a mission that failed first (or did not fly) was not reached: no encounter.
        for &j in &f.unmapped {
            let closest = f.summary.as_ref().and_then(|s| s.closest_m.get(j).copied().flatten());
            let success = f.summary.as_ref().is_some_and(|s| s.success);
            match closest {
                Some(c) if c < radius => encounters += 1,
                Some(c) if c < NEAR_M => (encounters, avoided) = (encounters + 1, avoided + 1),
                _ if success => (encounters, avoided) = (encounters + 1, avoided + 1),
                _ => not_reached += 1,
            }
        }
        match &f.summary {
            Some(s) => {
                ok += s.success as usize;
                if let Some(e) = s.final_error_m.filter(|_| s.landed) {
                    errors.push(e);
                }
                if let Some(d) = s.vo_final_error_xy_m {
                    drifts.push(d);
                }
                // The stricter count: a mission's encounters all fail with it.
                if s.success {
                    missions_all_avoided += f.unmapped.len();
                }
                per.push(MissionRow::Flown {
                    mission: f.index,
                    success: s.success,
                    final_error_m: s.final_error_m,
                    vo_drift_m: s.vo_final_error_xy_m,
                    unmapped_closest_m: f.unmapped.iter().map(|&j| s.closest_m.get(j).copied().flatten()).collect(),
                    detections: s.detections,
                    replans: s.replans,
                });
            }
            None => per.push(MissionRow::NotFlown { mission: f.index, success: false, error: f.error.clone() }),
        }
    }
    let pct = |a: usize, b: usize| if b == 0 { None } else { Some(100.0 * a as f64 / b as f64) };
    let med = |v: &[f64]| (!v.is_empty()).then(|| median(v));
    let q = |p: f64| (!latencies.is_empty()).then(|| quantile(latencies, p));
    MissionBench {
        avoidance_encounters: encounters,
        avoidance_not_reached: not_reached,
        avoidance_success_pct: pct(avoided, encounters),
        avoidance_success_pct_by_mission: pct(missions_all_avoided, flown.iter().map(|f| f.unmapped.len()).sum()),
        final_error_m_median: med(&errors),
        latency_ms_p50: q(0.5),
        latency_ms_p99: q(0.99),
        latency_per_flight_ms: Vec::new(),
        latency_samples: latencies.len(),
        machine: report::machine(),
        mission_success_pct: pct(ok, flown.len()),
        missions: planned,
        missions_flown: flown.len(),
        per_mission: per,
        vo_drift_m_median: med(&drifts),
    }
}

/// The JSON of the module docs (`null` for a figure with no sample yet).
#[derive(Debug, Clone, Serialize)]
pub struct MissionBench {
    pub avoidance_encounters: usize,
    pub avoidance_not_reached: usize,
    pub avoidance_success_pct: Option<f64>,
    pub avoidance_success_pct_by_mission: Option<f64>,
    pub final_error_m_median: Option<f64>,
    pub latency_ms_p50: Option<f64>,
    pub latency_ms_p99: Option<f64>,
    pub latency_per_flight_ms: Vec<FlightLatency>,
    pub latency_samples: usize,
    pub machine: String,
    pub mission_success_pct: Option<f64>,
    pub missions: usize,
    pub missions_flown: usize,
    pub per_mission: Vec<MissionRow>,
    pub vo_drift_m_median: Option<f64>,
}

/// One real-time flight's latency figures (ms, nearest rank).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FlightLatency {
    pub max: Option<f64>,
    pub p50: Option<f64>,
    pub p99: Option<f64>,
    pub samples: usize,
}

/// One mission of the run: flown (its figures) or not (why).
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum MissionRow {
    Flown {
        detections: usize,
        final_error_m: Option<f64>,
        mission: usize,
        replans: usize,
        success: bool,
        unmapped_closest_m: Vec<Option<f64>>,
        vo_drift_m: Option<f64>,
    },
    NotFlown {
        error: Option<String>,
        mission: usize,
        success: bool,
    },
}

impl Report for MissionBench {
    fn print_table(&self) {
        let f = |x: Option<f64>| x.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
        println!("vnav bench mission ({})", self.machine);
        println!("| figure | value | target |");
        println!("|---|---|---|");
        println!("| latency exposure → setpoint p50 (ms) | {} | |", f(self.latency_ms_p50));
        println!("| latency exposure → setpoint p99 (ms) | {} | ≤ 30 |", f(self.latency_ms_p99));
        println!("| latency samples | {} | |", self.latency_samples);
        println!("| missions (lock-step, on VO) flown | {} of {} | 100 |", self.missions_flown, self.missions);
        println!("| mission success (%) | {} | |", f(self.mission_success_pct));
        println!("| final error median (m) | {} | |", f(self.final_error_m_median));
        println!("| VO drift at the end, median (m) | {} | |", f(self.vo_drift_m_median));
        println!("| unmapped frontal obstacles on the paths | {} | ≥ 200 |", self.avoidance_encounters);
        println!("| avoided (%) | {} | ≥ 99 |", f(self.avoidance_success_pct));
        println!("| not reached (mission failed before) | {} | |", self.avoidance_not_reached);
        println!("| avoided, counting a failed mission's encounters all failed (%) | {} | |", f(self.avoidance_success_pct_by_mission));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flown(index: usize, success: bool, closest: Vec<Option<f64>>, unmapped: Vec<usize>) -> Flown {
        let s = Summary {
            success,
            landed: true,
            distance_m: 10.0,
            flight_time_s: 30.0,
            final_error_m: Some(0.1),
            vo_final_error_xy_m: Some(0.05),
            vo_final_error_z_m: Some(0.01),
            vo_final_error_pct: Some(0.5),
            obstacles_near: 0,
            obstacles_hit: 0,
            detections: 0,
            avoidance_manoeuvres: 0,
            min_clearance_m: None,
            closest_m: closest,
            collided: !success,
            replans: 0,
            vo_degraded_frames: 0,
            vo_lost_frames: 0,
            latency_ms_p50: None,
            latency_ms_p99: None,
        };
        Flown { index, summary: Some(s), error: None, unmapped }
    }

    #[test]
    fn each_encounter_is_judged_on_its_own() {
        let runs = vec![
            // Both avoided.
            flown(0, true, vec![None, Some(0.8), Some(1.5)], vec![1, 2]),
            // One touched (0.2 < 0.3 m radius), the other passed at 0.7 m.
            flown(1, false, vec![None, Some(0.2), Some(0.7)], vec![1, 2]),
            // Failed before the second was come near: not reached.
            flown(2, false, vec![None, Some(0.1), Some(3.0)], vec![1, 2]),
            // Did not fly at all.
            Flown { index: 3, summary: None, error: Some("no".into()), unmapped: vec![1] },
        ];
        let v = serde_json::to_value(figures(4, &[], &runs, 0.3)).unwrap();
        assert_eq!(v["avoidance_encounters"], 5);
        assert_eq!(v["avoidance_success_pct"], 60.0);
        assert_eq!(v["avoidance_not_reached"], 2);
        // The strict count: only mission 0's two of all seven.
        assert!((v["avoidance_success_pct_by_mission"].as_f64().unwrap() - 200.0 / 7.0).abs() < 1e-9);
        assert_eq!(v["mission_success_pct"], 25.0);
    }

    #[test]
    fn the_json_keys_are_the_documented_ones() {
        let runs = vec![flown(0, true, vec![Some(0.8)], vec![0]), Flown { index: 1, summary: None, error: Some("no".into()), unmapped: vec![] }];
        let v = serde_json::to_value(figures(2, &[10.0, 20.0], &runs, 0.3)).unwrap();
        let keys = |v: &serde_json::Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        assert_eq!(
            keys(&v),
            [
                "avoidance_encounters", "avoidance_not_reached", "avoidance_success_pct", "avoidance_success_pct_by_mission",
                "final_error_m_median", "latency_ms_p50", "latency_ms_p99", "latency_per_flight_ms", "latency_samples", "machine",
                "mission_success_pct", "missions", "missions_flown", "per_mission", "vo_drift_m_median",
            ]
        );
        assert_eq!(keys(&v["per_mission"][0]), ["detections", "final_error_m", "mission", "replans", "success", "unmapped_closest_m", "vo_drift_m"]);
        assert_eq!(v["per_mission"][1], serde_json::json!({"error": "no", "mission": 1, "success": false}));
        assert_eq!(v["latency_ms_p50"], 10.0);
        let per_flight = serde_json::to_value(FlightLatency { max: None, p50: Some(1.0), p99: None, samples: 0 }).unwrap();
        assert_eq!(keys(&per_flight), ["max", "p50", "p99", "samples"]);
    }
}
