//! `vnav fly deploy/missions/<mission>.toml [--lockstep] [--truth] [--json PATH] [--out DIR]`:
//! flies a mission end to end in the simulated setup and says how it went.
//!
//! It starts the mission's setup (a `vnav launch` deploy file, on a thread of its own, with
//! the mission's scenario and clock, see [`mission::derive_setup`]), waits until the gateway
//! sees the autopilot and the VO publishes, sends the mission on `mission/plan` (a map with
//! start and goal, which the planner plans, or waypoints), waits for the planner's path,
//! sends `mission/command` Start (the gateway arms, takes off and hands over to the
//! controller), then watches the flight until the vehicle has landed and disarmed. It prints
//! a summary (distance, final error against the truth, the VO's error, obstacles met and
//! avoided, time) and writes `flight.svg` (plan, truth and VO over the map and the world's
//! obstacles), `flight.csv` (both tracks) and `summary.json` into `runs/<mission>/` (or
//! `--out`). The exit status is 0
//! only for a successful flight: landed within the mission's tolerance of the goal with no
//! contact. With `--operator-start` it sends the mission but waits for the operator's Start
//! (the dashboard's button, or any `mission/command` Start) before the flight begins.

pub mod flight;
pub mod mission;
mod plot;
pub mod split;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use vnav_bus::Node;
use vnav_bus::clock::monotonic_ns;
use vnav_schemas::{ControlMode, MapRef, MissionAction, MissionCommand, MissionPlan, Stamp, VoStatus, Waypoint, topics};

use crate::launch::{self, DeployFile};
use flight::{FlightLog, Footprint, Summary};
use mission::{FlyOptions, MissionSpec};

/// `vnav fly`: fly a mission end to end in the simulated setup (deploy/missions/<m>.toml) and
/// print how it went: distance, final error against the truth, obstacles met and avoided, time.
#[derive(clap::Args, Debug)]
pub struct Args {
    pub mission: PathBuf,
    /// Faster than real time: the simulator waits for VO, controller and gateway each frame.
    #[arg(long)]
    pub lockstep: bool,
    /// Fly on the simulator's true pose instead of VO (the yardstick).
    #[arg(long)]
    pub truth: bool,
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Where flight.svg and summary.json go (default runs/<mission>/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// UDP port of the simulator ↔ gateway MAVLink link (default: the setup's).
    #[arg(long)]
    pub mavlink_port: Option<u16>,
    /// The bridge's zenoh listen port (default: the setup's; a split's: 7447).
    #[arg(long)]
    pub link_port: Option<u16>,
    /// The setup instead of the mission's (with --ground: the drone's side).
    #[arg(long)]
    pub setup: Option<PathBuf>,
    /// A split flight: the ground PC's deploy file, run as a second host (its own bus),
    /// the drone's and the ground's bridges meeting over zenoh.
    #[arg(long)]
    pub ground: Option<PathBuf>,
    /// With --ground: run the drone's and the ground's services in these network
    /// namespaces (DRONE,GROUND).
    #[arg(long)]
    pub netns: Option<String>,
    /// With --ground: the drone's address as the ground reaches it.
    #[arg(long, default_value = "127.0.0.1")]
    pub drone_address: String,
    /// With --ground: the ground's bridge connects here (HOST:PORT, a relay on the ground
    /// host) instead of the drone's address.
    #[arg(long)]
    pub link_via: Option<String>,
    /// With --ground: the secured link's certificates from this directory (made by
    /// deploy/certs/make-certs.sh) instead of the link configs' runs/certs.
    #[arg(long)]
    pub certs: Option<PathBuf>,
    /// Send the mission, then wait for the operator's Start (the dashboard's Start
    /// button) instead of starting it.
    #[arg(long)]
    pub operator_start: bool,
}

/// `vnav fly` with the global `--vehicle` (`VNAV_VEHICLE`, or a name other than the default
/// "sim", names the bus domain). Exits 1 on an error (one line for the operator and the
/// dashboard's log), 2 when the flight did not succeed.
pub fn main(global_vehicle: &str, a: Args) -> Result<()> {
    let vehicle = std::env::var("VNAV_VEHICLE").ok().or((global_vehicle != "sim").then(|| global_vehicle.to_string()));
    let split = match a.ground {
        Some(ground) => Some(split::Split {
            ground,
            netns: a.netns.as_deref().map(split::Split::parse_netns).transpose()?,
            drone_address: a.drone_address,
            port: a.link_port.unwrap_or(7447),
            via: a.link_via,
            certs: a.certs,
        }),
        None if a.netns.is_some() || a.certs.is_some() => bail!("--netns and --certs need --ground (a split flight)"),
        None => None,
    };
    let o = Options {
        mission: a.mission,
        lockstep: a.lockstep,
        on_truth: a.truth,
        json: a.json,
        out: a.out,
        mavlink_port: a.mavlink_port,
        link_port: a.link_port,
        vehicle,
        setup: a.setup,
        split,
        operator_start: a.operator_start,
    };
    let s = run(&o).unwrap_or_else(|e| {
        eprintln!("vnav fly: error: {e:#}");
        std::process::exit(1)
    });
    if !s.success {
        std::process::exit(2);
    }
    Ok(())
}

/// What a flight is flown with ([`Args`] resolved; `vnav bench mission` builds its own).
pub struct Options {
    pub mission: PathBuf,
    pub lockstep: bool,
    pub on_truth: bool,
    pub json: Option<PathBuf>,
    pub out: Option<PathBuf>,
    pub mavlink_port: Option<u16>,
    pub link_port: Option<u16>,
    /// The vehicle name (bus domain) instead of the setup's.
    pub vehicle: Option<String>,
    /// The setup instead of the mission's (the drone side of a split).
    pub setup: Option<PathBuf>,
    /// Fly with the ground PC as a second host (see [`split`]).
    pub split: Option<split::Split>,
    /// Send the mission but leave its Start to the operator (the dashboard's Start button,
    /// any `mission/command` Start): the vehicle waits on the ground until then.
    pub operator_start: bool,
}

/// Waiting this long (wall) for the services to come up is a failure.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(120);
const PATH_TIMEOUT: Duration = Duration::from_secs(60);
/// How long the setup stays up after the flight ended (see [`fly_mission`]).
const FINAL_STATE_LINGER: Duration = Duration::from_millis(750);
const ARM_TIMEOUT: Duration = Duration::from_secs(60);

pub fn run(o: &Options) -> Result<Summary> {
    let mission = MissionSpec::load(&o.mission)?;
    let root = launch::project_root(&o.mission);
    let (s, _) = fly_mission(&mission, &root, o)?;
    Ok(s)
}

/// Flies `mission` (paths relative to `root`, or absolute) with `o`'s options (its `mission`
/// path is not used): the summary and the log.
pub fn fly_mission(mission: &MissionSpec, root: &Path, o: &Options) -> Result<(Summary, FlightLog)> {
    let setup_path = root.join(o.setup.as_ref().unwrap_or(&mission.setup));
    let out_dir = o.out.clone().unwrap_or_else(|| root.join("runs").join(&mission.name));
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    // Real time: the gateway logs when each command's setpoint leaves on MAVLink.
    let latency_log = if o.lockstep { None } else { Some(std::path::absolute(out_dir.join("latency.csv"))?) };
    if let Some(p) = &latency_log {
        let _ = std::fs::remove_file(p);
    }
    let mut deploy = DeployFile::load(&setup_path)?;
    if let Some(sp) = &o.split {
        deploy = split::merge(deploy, DeployFile::load(&root.join(&sp.ground))?, sp, root)?;
    }
    // A split's bridges meet at the split's own endpoints.
    let link_port = if o.split.is_some() { None } else { o.link_port };
    let scenario = vnav_sim::scenario::load(&root.join(&mission.scenario))?;
    let front_calibration = mission::write_front_calibration(&scenario, &out_dir)?;
    let fly_opts = FlyOptions { lockstep: o.lockstep, on_truth: o.on_truth, mavlink_port: o.mavlink_port, link_port, latency_log: latency_log.clone(), front_calibration };
    let deploy = mission::derive_setup(deploy, mission, fly_opts).with_context(|| format!("setup {}", setup_path.display()))?;
    let obstacles: Vec<Footprint> = scenario.world.obstacles.iter().map(Footprint::of).collect();
    let map_path = mission.map.as_ref().map(|m| root.join(m));
    // Bad operator input stops here, before a service starts: nothing flies.
    let map = mission::preflight(mission, &deploy, root, scenario.sim.start_position)?;
    let mut deploy = deploy;
    if let Some(ns) = o.split.as_ref().and_then(|sp| sp.netns.as_ref()) {
        deploy = split::into_netns(deploy, ns);
    }
    if let Some(v) = &o.vehicle {
        deploy.deploy.vehicle = v.clone();
    }
    let vehicle = deploy.deploy.vehicle.clone();
    eprintln!(
        "fly: {} ({}) on {}, {}, setup {}",
        mission.name,
        mission.description,
        if o.on_truth { "the simulator's truth" } else { "VO" },
        if o.lockstep { "lock-step" } else { "real time" },
        setup_path.display()
    );

    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    let services_stop = Arc::new(AtomicBool::new(false));
    let launcher = {
        let (stop, root) = (services_stop.clone(), root.to_path_buf());
        std::thread::spawn(move || launch::run(&deploy, &root, None, &stop))
    };
    let flown = watch(mission, map_path.as_deref(), &vehicle, &stop, &launcher, o.lockstep, o.operator_start);
    // The landing is seen here first, on the local bus: the setup stays up a moment so the
    // bridge also gets the landed, disarmed state to a ground station watching the flight.
    if flown.is_ok() && !stop.load(Ordering::Relaxed) {
        std::thread::sleep(FINAL_STATE_LINGER);
    }
    services_stop.store(true, Ordering::Relaxed);
    let launched = launcher.join().map_err(|_| anyhow::anyhow!("the launcher thread panicked"))?;
    let (mut log, landed) = flown?;
    launched?;
    if let Some(p) = &latency_log {
        log.latencies_from_tap(p)?;
    }

    let s = log.summary(mission.goal_ne(), mission.goal_tolerance_m, mission.vehicle_radius_m, &obstacles, landed);
    let svg = out_dir.join("flight.svg");
    let title = format!("{}: plan, truth and VO ({})", mission.name, if o.lockstep { "lock-step" } else { "real time" });
    plot::write_svg(&svg, &title, &log, &obstacles, map.as_ref(), mission.goal_ne()).with_context(|| format!("writing {}", svg.display()))?;
    std::fs::write(out_dir.join("flight.csv"), log.to_csv())?;
    std::fs::write(out_dir.join("events.csv"), log.events_csv())?;
    std::fs::write(out_dir.join("obstacle.csv"), log.obstacle_csv())?;
    let json = serde_json::to_string_pretty(&s)?;
    std::fs::write(out_dir.join("summary.json"), &json)?;
    if let Some(p) = &o.json {
        std::fs::write(p, &json).with_context(|| format!("writing {}", p.display()))?;
    }
    print_summary(mission, &s, &svg);
    Ok((s, log))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    WaitReady,
    WaitPath,
    /// `--operator-start`: the path is there, the operator's Start is awaited.
    WaitStart,
    Flying,
}

/// Sends the mission and watches it until landed (or a failure). Returns the log and whether
/// the vehicle landed after flying.
fn watch(
    mission: &MissionSpec,
    map: Option<&Path>,
    vehicle: &str,
    stop: &AtomicBool,
    launcher: &std::thread::JoinHandle<Result<bool>>,
    lockstep: bool,
    operator_start: bool,
) -> Result<(FlightLog, bool)> {
    let mut node = Node::with("fly", vehicle, None, 0)?;
    let truth = node.subscribe(&topics::SIM_TRUTH)?;
    let vo = node.subscribe(&topics::VO_POSE)?;
    let paths = node.subscribe(&topics::PLANNER_PATH)?;
    let obstacle = node.subscribe(&topics::OBSTACLE_STATE)?;
    let commands = node.subscribe(&topics::CONTROLLER_COMMAND)?;
    let state = node.subscribe(&topics::VEHICLE_STATE)?;
    let plan_pub = node.publisher(&topics::MISSION_PLAN)?;
    let command_pub = node.publisher(&topics::MISSION_COMMAND)?;
    // The operator's buttons (with --operator-start: the Start awaited).
    let operator = node.subscribe(&topics::MISSION_COMMAND)?;
    // Unique enough across runs on one machine, and never 0 (= "no mission").
    let mission_id = monotonic_ns() | 1;

    let mut log = FlightLog::default();
    let mut phase = Phase::WaitReady;
    let started = Instant::now();
    let mut phase_since = Instant::now();
    let (mut connected, mut vo_seen) = (false, false);
    let (mut armed, mut was_armed, mut landed, mut airborne) = (false, false, true, false);
    let mut mode = ControlMode::Hover;
    let mut waypoint = 0u32;
    let mut last_print = Instant::now();
    let mut last_connections = Instant::now();
    let mut landed_since: Option<Instant> = None;
    let mut operator_started = false;
    let timeout = Duration::from_secs_f64(mission.timeout_s);
    loop {
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted");
        }
        if launcher.is_finished() {
            bail!("the services stopped before the flight ended (see the log above)");
        }
        while let Some(t) = truth.recv()? {
            log.truth(t.stamp.stamp_ns, t.position);
            airborne |= -t.position[2] > flight::AIRBORNE_M;
        }
        while let Some(p) = vo.recv()? {
            vo_seen = true;
            if phase == Phase::Flying {
                log.vo(p.stamp.stamp_ns, p.position, p.status == VoStatus::Degraded, p.status == VoStatus::Lost);
            }
        }
        while let Some(p) = paths.recv()? {
            if p.mission_id == mission_id {
                log.plan(p.waypoints.iter().map(|w| [w.x, w.y, w.z]).collect());
                eprintln!("fly: path {} from the planner ({}): {} waypoints, {:.1} m", p.path_id, p.planner, p.waypoints.len(), p.length_m);
            }
        }
        while let Some(s) = obstacle.recv()? {
            if phase == Phase::Flying {
                log.obstacle_frame(&s);
            }
            if s.detected && phase == Phase::Flying {
                let z = &s.free_zones;
                let detail = format!(
                    "ratio_mkp {:.2} ratio_c {:.2} very_close {} zones l {:.0} r {:.0} u {:.0} d {:.0}",
                    s.ratio_mkp, s.ratio_c, s.very_close, z.left, z.right, z.up, z.down
                );
                log.detection(s.stamp.stamp_ns, detail);
            }
        }
        while let Some(c) = operator.recv()? {
            operator_started |= c.action == MissionAction::Start;
        }
        while let Some(c) = commands.recv()? {
            mode = c.mode;
            waypoint = c.waypoint_index;
            if phase == Phase::Flying {
                log.controller_mode(c.stamp.stamp_ns, c.mode, c.waypoint_index);
            }
        }
        while let Some(s) = state.recv()? {
            connected = s.link.connected;
            if let Some((a, l)) = s.armed_landed_from_link() {
                (armed, landed) = (a, l);
            }
        }
        match phase {
            Phase::WaitReady => {
                if connected && vo_seen {
                    let wp = |p: [f64; 3]| Waypoint { x: p[0], y: p[1], z: p[2], yaw: 0.0 };
                    let z = -mission.altitude_m;
                    plan_pub.publish(&MissionPlan {
                        stamp: Stamp { seq: 1, stamp_ns: monotonic_ns() },
                        mission_id,
                        map: map.map(|m| MapRef { yaml_path: m.to_string_lossy().into_owned() }),
                        start: mission.start.map(|s| wp([s[0], s[1], z])),
                        goal: mission.goal.map(|g| wp([g[0], g[1], z])),
                        waypoints: mission.waypoints.iter().map(|w| wp(*w)).collect(),
                        altitude_m: mission.altitude_m,
                    })?;
                    eprintln!("fly: the vehicle is on the link and VO runs: mission {mission_id} sent");
                    phase = Phase::WaitPath;
                    phase_since = Instant::now();
                } else if started.elapsed() > STARTUP_TIMEOUT {
                    bail!(
                        "the setup did not come up in {} s: {}",
                        STARTUP_TIMEOUT.as_secs(),
                        if !connected { "the gateway sees no autopilot (vehicle/state link)" } else { "no vo/pose from the VO" }
                    );
                }
            }
            Phase::WaitPath => {
                if !log.plans.is_empty() && operator_start {
                    eprintln!("fly: the mission waits for the operator's Start (the dashboard's Start button)");
                    phase = Phase::WaitStart;
                } else if !log.plans.is_empty() {
                    command_pub.publish(&MissionCommand { stamp: Stamp { seq: 1, stamp_ns: monotonic_ns() }, mission_id, action: MissionAction::Start })?;
                    eprintln!("fly: start");
                    phase = Phase::Flying;
                    phase_since = Instant::now();
                    log.flying_since_ns = Some(monotonic_ns());
                } else if phase_since.elapsed() > PATH_TIMEOUT {
                    bail!("no path from the planner within {} s (see the planner's log line above)", PATH_TIMEOUT.as_secs());
                }
            }
            Phase::WaitStart => {
                if operator_started {
                    eprintln!("fly: start (by the operator)");
                    phase = Phase::Flying;
                    phase_since = Instant::now();
                    log.flying_since_ns = Some(monotonic_ns());
                }
            }
            Phase::Flying => {
                was_armed |= armed;
                if !was_armed && phase_since.elapsed() > ARM_TIMEOUT {
                    bail!("the vehicle did not arm within {} s of the start (see the gateway's log above)", ARM_TIMEOUT.as_secs());
                }
                // Done: flew, and is on the ground again, disarmed (or landed for 3 s).
                let down = was_armed && airborne && landed;
                landed_since = if down { landed_since.or(Some(Instant::now())) } else { None };
                if down && (!armed || landed_since.is_some_and(|t| t.elapsed() > Duration::from_secs(3))) {
                    eprintln!("fly: landed");
                    log.flying_until_ns = Some(monotonic_ns());
                    return Ok((log, true));
                }
                if phase_since.elapsed() > timeout {
                    eprintln!("fly: the mission did not end within {:.0} s: landing", mission.timeout_s);
                    command_pub.publish(&MissionCommand { stamp: Stamp { seq: 2, stamp_ns: monotonic_ns() }, mission_id, action: MissionAction::Land })?;
                    std::thread::sleep(Duration::from_secs(2));
                    return Ok((log, false));
                }
            }
        }
        // The mission is a state topic: its last sample goes to late joiners (a planner or a
        // gateway restarted mid-flight) only while this publisher serves its connections.
        if last_connections.elapsed() > Duration::from_millis(100) {
            last_connections = Instant::now();
            plan_pub.raw().update_connections();
        }
        if last_print.elapsed() > Duration::from_secs(5) {
            last_print = Instant::now();
            let t = log.truth.last().map(|q| q.p).unwrap_or_default();
            let v = log.vo.last().map(|q| q.p);
            eprintln!(
                "fly: {phase:?} {:.0} s: truth ({:.2}, {:.2}, {:.2}), VO {}, {mode:?} waypoint {waypoint}, armed {armed}",
                started.elapsed().as_secs_f64(),
                t[0],
                t[1],
                t[2],
                v.map(|v| format!("({:.2}, {:.2}, {:.2})", v[0], v[1], v[2])).unwrap_or_else(|| "-".into())
            );
        }
        // 1 ms in real time: the latency is taken where the commands are received.
        std::thread::sleep(Duration::from_millis(if lockstep { 5 } else { 1 }));
    }
}

fn print_summary(m: &MissionSpec, s: &Summary, svg: &Path) {
    let f = |v: Option<f64>, unit: &str| v.map(|v| format!("{v:.3} {unit}")).unwrap_or_else(|| "-".into());
    println!("mission {}: {}", m.name, if s.success { "SUCCESS" } else { "FAILED" });
    println!("| figure | value |");
    println!("|---|---|");
    println!("| landed | {} |", s.landed);
    println!("| distance flown (truth) | {:.2} m |", s.distance_m);
    println!("| flight time (simulated) | {:.1} s |", s.flight_time_s);
    println!("| final error to the goal (truth) | {} (tolerance {} m) |", f(s.final_error_m, "m"), m.goal_tolerance_m);
    println!("| VO error at the end, xy / z | {} / {} |", f(s.vo_final_error_xy_m, "m"), f(s.vo_final_error_z_m, "m"));
    println!("| VO error, % of distance | {} |", f(s.vo_final_error_pct, "%"));
    println!("| obstacles met (< {} m) / hit | {} / {} |", flight::NEAR_M, s.obstacles_near, s.obstacles_hit);
    println!("| detector encounters / avoidance manoeuvres | {} / {} |", s.detections, s.avoidance_manoeuvres);
    println!("| closest approach to an obstacle | {} |", f(s.min_clearance_m, "m"));
    println!("| replans | {} |", s.replans);
    println!("| VO frames degraded / lost | {} / {} |", s.vo_degraded_frames, s.vo_lost_frames);
    if let (Some(a), Some(b)) = (s.latency_ms_p50, s.latency_ms_p99) {
        println!("| latency camera exposure → command, p50 / p99 | {a:.1} / {b:.1} ms |");
    }
    println!("plot: {}", svg.display());
}
