//! `vnav-sim`: the simulator as a service. It flies a scenario (`deploy/scenarios/*.toml`,
//! format in [`vnav_sim::scenario`]) as a PX4 autopilot on MAVLink, renders the downward and
//! frontal cameras from the true pose into the bus's loaned frames (`camera/down/frame`,
//! `camera/front/frame`) and publishes the ground truth of every frame on `sim/truth`.
//!
//! ```text
//! vnav-sim --scenario deploy/scenarios/waypoint-square.toml [--clock realtime|lockstep]
//!          [--mavlink udpin:127.0.0.1:14540] [--assets services/sim/assets]
//!          [--calib-dir DIR] [--duration SIM_SECONDS] [--config deploy/config/sim.toml]
//! ```
//! The service config (`VNAV_CONFIG` / `--config`, all keys optional) has the same keys:
//! `scenario`, `clock`, `mavlink`, `asset_dir`, `calib_dir`, `duration_s`, and
//! `signing_key_path` (MAVLink 2 signing on, with the gateway's key file: 32 raw bytes or 64
//! hex digits; frames not signed with it are counted and dropped). Precedence:
//! command line, then config file, then the scenario, then the defaults. Relative paths are
//! relative to the working directory (the launcher runs services in the repository root).
//!
//! At start-up each enabled camera's calibration is written as OpenCV YAML to
//! `<calib dir>/down.yaml` and `front.yaml` (default calib dir `<run dir>/calib`, run dir
//! `$VNAV_RUN_DIR` or `runs/<vehicle>`), so VO reads the same format as from `vnav calibrate`.
//!
//! Frames and truth: frame instants are multiples of each camera's period, on the physics
//! step grid. All frames of one instant share one sequence number (a counter over instants,
//! from 1) and one `sim/truth` message with that `stamp.seq`; `stamp_ns` of both is the
//! exposure mid-point. The camera renders from the poses over its exposure
//! (`photometric.exposure_s`, motion blur if configured), so an instant is rendered once the
//! physics has reached its mid-point plus half the longest exposure.
//!
//! Time stamps are CLOCK_MONOTONIC ns. In real time they are the wall clock. In lock-step
//! they are the simulated clock plus the monotonic time at start-up, so they run ahead of the
//! wall clock: differences between stamps are exact simulated durations, but a latency
//! measured against `monotonic_ns()` is meaningless there.
//!
//! Clocks:
//! * `realtime`: physics paced to the wall clock at its dt (the MAVLink link is served before
//!   every step, telemetry polled after it). If the host cannot keep up by more than 250 ms the
//!   simulation re-anchors (simulated time falls behind) instead of bursting.
//! * `lockstep` (deterministic from the scenario seed when the consumers are): after publishing
//!   the frames of an instant the simulation waits until every consumer listed in
//!   `[clock] wait_for` has answered it, then runs the physics (serving MAVLink between steps)
//!   up to the next instant, as fast as the CPU allows. The answer rules (frame seqs, cameras,
//!   the silent wait, `timeout_s`, absent consumers, the `mavlink/setpoint` pseudo-topic) are
//!   [`vnav_sim::lockstep`]'s; this binary feeds it from the bus and MAVLink.
//!   A consumer restarted while an instant waits on it is handed that instant's frame as the
//!   camera topic's history when it subscribes (within the bus's 100 ms upkeep), so it answers
//!   the instant and the flight goes on without the timeout.
//!   The autopilot's offboard timeout (0.5 s) runs on simulated time: a gateway must send a
//!   setpoint per controller command, not on a wall-clock timer, or lock-step outruns it.

mod service;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use serde::Deserialize;
use vnav_bus::{Event, Node};
use vnav_schemas::topics;
use vnav_sim::lockstep::{ConsumerSpec, LockStep, LockStepConfig, Log};
use vnav_sim::mav::link::MavLink;
use vnav_sim::mav::{MavServer, MavServerConfig};
use vnav_sim::render::Scene;
use vnav_sim::scenario::{self, ClockMode};
use vnav_sim::Sim;

use service::{Answers, Simulator};

#[derive(Parser, Debug)]
#[command(name = "vnav-sim", about = "Quadcopter simulator: MAVLink autopilot, rendered cameras, ground truth")]
struct Args {
    /// Scenario TOML (deploy/scenarios/<x>.toml).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// realtime | lockstep (default: the scenario's).
    #[arg(long)]
    clock: Option<String>,
    /// MAVLink address (default: the scenario's, else udpin:127.0.0.1:14540).
    #[arg(long)]
    mavlink: Option<String>,
    /// Texture folder (default services/sim/assets).
    #[arg(long)]
    assets: Option<PathBuf>,
    /// Where the cameras' OpenCV YAML go (default <run dir>/calib).
    #[arg(long)]
    calib_dir: Option<PathBuf>,
    /// Stop after this much simulated time (s).
    #[arg(long)]
    duration: Option<f64>,
    /// Service config (read by vnav_bus::Node).
    #[arg(long)]
    config: Option<PathBuf>,
}

/// `deploy/config/sim.toml`.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ServiceConfig {
    scenario: Option<PathBuf>,
    clock: Option<String>,
    mavlink: Option<String>,
    asset_dir: Option<PathBuf>,
    calib_dir: Option<PathBuf>,
    duration_s: Option<f64>,
    /// Lock-step over a lossy link (a split setup): the longest one instant waits for its
    /// answers (s) before the next one runs, so a frame or an answer lost on the link costs this
    /// much and no more; a consumer silent for the scenario's `clock.timeout_s` is still counted
    /// absent. Unset: an instant waits up to `clock.timeout_s` (one host, nothing is lost).
    lockstep_answer_timeout_s: Option<f64>,
    signing_key_path: Option<PathBuf>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut node = Node::init("sim")?;
    let cfg: ServiceConfig = node.config()?;
    let scenario_path = args
        .scenario
        .or(cfg.scenario)
        .context("no scenario: give --scenario deploy/scenarios/<x>.toml or `scenario = …` in the config")?;
    let scenario = scenario::load(&scenario_path)?;
    let clock: ClockMode = match args.clock.or(cfg.clock) {
        Some(c) => c.parse()?,
        None => scenario.clock.mode,
    };
    let address = args.mavlink.or(cfg.mavlink).unwrap_or_else(|| scenario.mavlink.address.clone());
    let assets = args.assets.or(cfg.asset_dir).unwrap_or_else(|| PathBuf::from("services/sim/assets"));
    let assets = if assets.is_dir() || assets.is_absolute() { assets } else { vnav_sim::render::asset_dir() };
    let vehicle_name = std::env::var("VNAV_VEHICLE").unwrap_or_else(|_| "sim".into());
    let run_dir = std::env::var_os("VNAV_RUN_DIR").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("runs").join(&vehicle_name));
    let calib_dir = args.calib_dir.or(cfg.calib_dir).unwrap_or_else(|| run_dir.join("calib"));
    let end_ns = args.duration.or(cfg.duration_s).map(|d| (d.max(0.0) * 1e9) as u64);

    let seed = scenario.scenario.seed;
    let sim = Sim::new(scenario.vehicle()?, scenario.sim.clone(), seed).context("simulation config")?;
    let server = MavServer::new(MavServerConfig::for_sim(&sim), &sim);
    let key = match &cfg.signing_key_path {
        Some(p) => Some(vnav_common::signing::load(p).with_context(|| format!("signing key {}", p.display()))?),
        None => None,
    };
    let link = MavLink::open_signed(&address, server.header(), key)?;
    let scene = Arc::new(
        Scene::from_world(&scenario.world, &assets).with_context(|| format!("world of {} (assets in {})", scenario_path.display(), assets.display()))?,
    );
    let cameras = service::cameras(&mut node, &scenario, &scene, &calib_dir)?;
    let lockstep = clock == ClockMode::Lockstep;
    let wait_for = if lockstep { scenario.clock.wait_for.iter().map(ConsumerSpec::from_wait_for).collect() } else { Vec::new() };
    let mut lock = LockStep::new(wait_for, LockStepConfig::new(scenario.clock.timeout_s, cfg.lockstep_answer_timeout_s)?);
    let answers = Answers::subscribe(&node, &lock)?;
    let truth = node.publisher(&topics::SIM_TRUTH)?;
    tracing::info!(
        scenario = %scenario.scenario.name, clock = ?clock, mavlink = %address, seed,
        wait_for = ?lock.consumers().map(|(_, c)| c.topic.as_str()).collect::<Vec<_>>(),
        "simulating {}", scenario_path.display()
    );
    let tick = if lockstep { Duration::from_millis(1) } else { Duration::from_nanos(sim.dt_ns()) };
    let mut s = Simulator::new(sim, server, link, cameras, truth, scene, end_ns)?;

    let started = Instant::now();
    let now = || started.elapsed();
    node.run(&answers.inputs(), Some(tick), |event, _status| {
        if let Event::Input(c) = event {
            answers.drain(c, &mut lock, now)?;
        }
        let flow = if lockstep { s.lockstep_turn(&mut lock, now) } else { s.realtime_turn() };
        lock.take_logs().iter().for_each(log);
        flow
    })?;
    let wall = started.elapsed().as_secs_f64();
    let simt = s.sim.time_ns() as f64 * 1e-9;
    tracing::info!(
        sim_s = simt,
        wall_s = wall,
        speed = simt / wall.max(1e-9),
        frames = ?s.frames(),
        overruns = s.overruns,
        unanswered_instants = lock.unanswered_instants(),
        mavlink = ?s.link.stats(),
        "stopped"
    );
    Ok(())
}

/// A lock-step decision's log line.
fn log(l: &Log) {
    match l {
        Log::Back { topic } => tracing::info!(topic = %topic, "lock-step consumer is back"),
        Log::Silent { seq, topic } => tracing::info!(
            seq, topic = %topic,
            "lock-step: nothing from it since the frames went out (starting or restarted?); not waiting for it until it publishes"
        ),
        Log::Lost { seq, topics, answer_timeout, suppressed, total } => tracing::warn!(
            seq, suppressed, total,
            "lock-step: no answer within {:.2} s from {topics:?} (lost on the link?): going on", answer_timeout.as_secs_f64()
        ),
        Log::Late { seq, topics, timeout } => tracing::warn!(
            seq,
            "lock-step: no answer within {:.1} s from {topics:?}; not waiting for them until they publish", timeout.as_secs_f64()
        ),
    }
}
