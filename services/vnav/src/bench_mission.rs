//! `vnav bench mission`: the closed loop end to end, every service a real process on the bus.
//!
//! - **Latency**: the hop mission (`deploy/missions/hop.toml`) flown in real time; camera
//!   exposure (the frame's stamp) → the controller's command for that frame as received on
//!   the bus, which the gateway turns into its setpoint in the same loop turn
//!   ([`crate::fly::flight::Summary::latency_ms_p50`]).
//! - **Missions**: `--missions N` lock-step hall missions (`deploy/missions/hall.toml`'s
//!   map and world) flown on VO alone, each with a goal drawn from the map's free cells at
//!   least 6 m from the take-off point and an unmapped person (one of the photographs, a
//!   0.6 × 1.8 m panel facing the UAV) standing on the longest leg of the path the optimal
//!   planner finds, 40-60 % along it: one frontal encounter per mission, with the real
//!   detector in the loop. Success = landed within 0.5 m of the goal (truth) without
//!   touching anything; an encounter is avoided when the UAV did not touch the person and
//!   reached the goal; drift = VO's horizontal error at the end.
//!
//! JSON (`--json`): `{"latency_ms_p50", "latency_ms_p99", "missions", "mission_success_pct",
//! "final_error_m_median", "avoidance_encounters", "avoidance_success_pct"}` plus
//! `vo_drift_m_median` and `machine`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use vnav_planner::{Cell, OccupancyGrid, PlannerConfig, PlannerKind};
use vnav_sim::render::world::{ObstacleSpec, ShapeSpec};
use vnav_sim::scenario::Scenario;

use crate::fly::{self, mission::MissionSpec};

pub struct Options {
    pub json: Option<PathBuf>,
    pub missions: usize,
    pub seed: u64,
    /// Skip the real-time latency flight.
    pub no_latency: bool,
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
    })
}

/// A randomised hall mission: the goal, and the scenario with the person on the path.
fn randomise(rng: &mut ChaCha8Rng, base: &Scenario, map: &OccupancyGrid, i: usize, seed: u64) -> Result<([f64; 2], Scenario)> {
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
    let (k, len) = (1..w.len())
        .map(|k| (k, (w[k].x - w[k - 1].x).hypot(w[k].y - w[k - 1].y)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .context("a path of one point")?;
    let mut s = base.clone();
    s.scenario.seed = seed.wrapping_add(i as u64);
    s.scenario.name = format!("bench-mission-{i}");
    // The mapped block stays; the unmapped person moves onto the path's longest leg.
    s.world.obstacles.retain(|o| !matches!(o.shape, ShapeSpec::Panel { .. }));
    if len >= 3.0 {
        let f = rng.random_range(0.4..0.6);
        let (a, b) = (&w[k - 1], &w[k]);
        let heading = (b.y - a.y).atan2(b.x - a.x);
        let off = rng.random_range(-0.1..0.1);
        let n = a.x + f * (b.x - a.x) - off * heading.sin();
        let e = a.y + f * (b.y - a.y) + off * heading.cos();
        s.world.obstacles.push(ObstacleSpec {
            shape: ShapeSpec::Panel { width: 0.6, height: 1.8 },
            position: [n, e, 0.0],
            // Facing the UAV flying along the leg (yaw 0 faces south, seen flying north).
            yaw_deg: heading.to_degrees(),
            texture: Some(PHOTOS[rng.random_range(0..PHOTOS.len())].to_string()),
            colour: None,
            m_per_px: None,
            tint: None,
            velocity: None,
        });
    }
    Ok((goal, s))
}

pub fn run(o: &Options) -> Result<Value> {
    let root = std::env::current_dir()?;
    let hall = root.join("deploy/missions/hall.toml");
    if !hall.is_file() {
        bail!("run `vnav bench mission` from the repository root (no {})", hall.display());
    }
    let work = std::env::temp_dir().join(format!("vnav-bench-mission-{}", std::process::id()));
    std::fs::create_dir_all(&work)?;

    let (mut p50, mut p99) = (None, None);
    if !o.no_latency {
        let hop = MissionSpec::load(&root.join("deploy/missions/hop.toml"))?;
        let (s, _) = fly::fly_mission(&hop, &root, &fly_options(false, work.join("latency"), 0)?)?;
        (p50, p99) = (s.latency_ms_p50, s.latency_ms_p99);
    }

    let base_mission = MissionSpec::load(&hall)?;
    let base = crate::sim_export::load_scenario(&root.join(&base_mission.scenario))?;
    let map_path = root.join(base_mission.map.as_ref().context("the hall mission has a map")?);
    let map = OccupancyGrid::load(&map_path, 1.0)?;
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed);
    let (mut ok, mut errors, mut drifts, mut encounters, mut avoided) = (0usize, Vec::new(), Vec::new(), 0usize, 0usize);
    for i in 0..o.missions {
        let (goal, scenario) = randomise(&mut rng, &base, &map, i, o.seed)?;
        let has_person = scenario.world.obstacles.iter().any(|o| matches!(o.shape, ShapeSpec::Panel { .. }));
        let scenario_path = work.join(format!("scenario-{i}.toml"));
        std::fs::write(&scenario_path, toml::to_string(&scenario)?)?;
        let mut m = base_mission.clone();
        m.name = format!("bench-mission-{i}");
        m.scenario = scenario_path;
        m.goal = Some(goal);
        eprintln!("bench mission {}/{}: goal ({:.1}, {:.1}), person on the path: {has_person}", i + 1, o.missions, goal[0], goal[1]);
        match fly::fly_mission(&m, &root, &fly_options(true, work.join(format!("mission-{i}")), i + 1)?) {
            Ok((s, _)) => {
                ok += s.success as usize;
                if let Some(e) = s.final_error_m.filter(|_| s.landed) {
                    errors.push(e);
                }
                if let Some(d) = s.vo_final_error_xy_m {
                    drifts.push(d);
                }
                if has_person {
                    encounters += 1;
                    avoided += (s.obstacles_hit == 0 && s.success) as usize;
                }
            }
            Err(e) => {
                eprintln!("bench mission {i}: failed to fly: {e:#}");
                encounters += has_person as usize;
            }
        }
    }
    let pct = |a: usize, b: usize| if b == 0 { None } else { Some(100.0 * a as f64 / b as f64) };
    let med = |v: &[f64]| (!v.is_empty()).then(|| crate::stats::median(v));
    let v = json!({
        "latency_ms_p50": p50,
        "latency_ms_p99": p99,
        "missions": o.missions,
        "mission_success_pct": pct(ok, o.missions),
        "final_error_m_median": med(&errors),
        "avoidance_encounters": encounters,
        "avoidance_success_pct": pct(avoided, encounters),
        "vo_drift_m_median": med(&drifts),
        "machine": crate::plan::machine(),
    });
    let _ = std::fs::remove_dir_all(&work);
    if let Some(p) = &o.json {
        std::fs::write(p, serde_json::to_string_pretty(&v)?).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(v)
}

pub fn print_table(v: &Value) {
    let f = |k: &str| v[k].as_f64().map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
    println!("vnav bench mission ({})", v["machine"].as_str().unwrap_or("?"));
    println!("| figure | value | target |");
    println!("|---|---|---|");
    println!("| latency exposure → setpoint p50 (ms) | {} | |", f("latency_ms_p50"));
    println!("| latency exposure → setpoint p99 (ms) | {} | ≤ 30 |", f("latency_ms_p99"));
    println!("| missions (lock-step, on VO) | {} | 100 |", v["missions"]);
    println!("| mission success (%) | {} | |", f("mission_success_pct"));
    println!("| final error median (m) | {} | |", f("final_error_m_median"));
    println!("| VO drift at the end, median (m) | {} | |", f("vo_drift_m_median"));
    println!("| unmapped frontal obstacles met | {} | ≥ 200 |", v["avoidance_encounters"]);
    println!("| avoided (%) | {} | ≥ 99 |", f("avoidance_success_pct"));
}
