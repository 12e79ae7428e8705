//! The mission file of `vnav fly` (`deploy/missions/<name>.toml`) and the setup it flies.
//!
//! ```toml
//! [mission]
//! name = "hall"
//! description = "…"
//! setup = "deploy/sim.toml"                  # the services (a `vnav launch` deploy file)
//! scenario = "deploy/scenarios/hall.toml"    # the simulated world, given to the sim service
//! altitude_m = 1.5
//! # what to fly: a map with a start and a goal (planned by the planner) …
//! map = "deploy/maps/hall.yaml"
//! start = [2.0, 2.0]                         # north, east (m); default: where the UAV is
//! goal = [12.0, 8.0]
//! # … or a waypoint list (north, east, down)
//! waypoints = [[0.0, 0.0, -1.5], [5.5, 0.0, -1.5]]
//! goal_tolerance_m = 0.5                     # landed this close to the goal (truth) = success
//! vehicle_radius_m = 0.3                     # for the obstacle clearance
//! timeout_s = 900                            # wall-clock limit of the whole flight
//! ```
//! Paths are relative to the project root (the parent of `deploy/`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Deserialize;

use crate::launch::{DeployFile, ServiceSpec};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionFile {
    pub mission: MissionSpec,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionSpec {
    pub name: String,
    #[serde(default)]
    pub description: String,
    #[serde(default = "default_setup")]
    pub setup: PathBuf,
    pub scenario: PathBuf,
    #[serde(default = "default_altitude")]
    pub altitude_m: f64,
    pub map: Option<PathBuf>,
    pub start: Option<[f64; 2]>,
    pub goal: Option<[f64; 2]>,
    #[serde(default)]
    pub waypoints: Vec<[f64; 3]>,
    #[serde(default = "default_tolerance")]
    pub goal_tolerance_m: f64,
    #[serde(default = "default_radius")]
    pub vehicle_radius_m: f64,
    #[serde(default = "default_timeout")]
    pub timeout_s: f64,
}

fn default_setup() -> PathBuf {
    PathBuf::from("deploy/sim.toml")
}
fn default_altitude() -> f64 {
    1.5
}
fn default_tolerance() -> f64 {
    0.5
}
fn default_radius() -> f64 {
    0.3
}
fn default_timeout() -> f64 {
    900.0
}

impl MissionSpec {
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let f: MissionFile = toml::from_str(text)?;
        f.mission.validate()?;
        Ok(f.mission)
    }

    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read mission {}", path.display()))?;
        Self::from_toml_str(&text).with_context(|| format!("bad mission {}", path.display()))
    }

    fn validate(&self) -> Result<()> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(self.altitude_m.is_finite() && self.altitude_m > 0.0) {
            bail!("altitude_m must be > 0 (got {})", self.altitude_m);
        }
        match (&self.map, self.goal, self.waypoints.is_empty()) {
            (Some(_), Some(g), true) if finite(&g) => {}
            (Some(_), None, true) => bail!("a mission with a map needs a goal = [north, east]"),
            (None, None, false) => {}
            (None, Some(_), _) => bail!("a goal needs a map to plan on (or give waypoints instead)"),
            (_, _, false) if self.map.is_some() => bail!("give either a map with a goal or waypoints, not both"),
            (None, None, true) => bail!("nothing to fly: give a map with a goal, or waypoints"),
            _ => bail!("start, goal and waypoints must be finite"),
        }
        if self.waypoints.iter().any(|w| !finite(w)) || self.start.is_some_and(|s| !finite(&s)) {
            bail!("start, goal and waypoints must be finite");
        }
        if !(self.goal_tolerance_m > 0.0 && self.vehicle_radius_m >= 0.0 && self.timeout_s > 0.0) {
            bail!("goal_tolerance_m, vehicle_radius_m and timeout_s must be positive");
        }
        Ok(())
    }

    /// Where the flight should end (north, east).
    pub fn goal_ne(&self) -> [f64; 2] {
        match (self.goal, self.waypoints.last()) {
            (Some(g), _) => g,
            (None, Some(w)) => [w[0], w[1]],
            (None, None) => [0.0, 0.0],
        }
    }
}

/// Checks what the operator gave before anything starts, so that bad input fails with one
/// clear error and nothing flies: the map loads (a corrupt or missing map is refused), the
/// mission fits it ([`vnav_planner::validate_mission`]: start, or where the scenario puts
/// the vehicle, and goal inside the map and on free cells) and every service's config and
/// camera calibration (a `calibration` key, as the VO and the obstacle detector have) reads
/// and parses. Paths are relative to `root`. Returns the map, for the plot.
pub fn preflight(mission: &MissionSpec, deploy: &DeployFile, root: &Path, vehicle_start: [f64; 3]) -> Result<Option<vnav_planner::OccupancyGrid>> {
    let map = match &mission.map {
        Some(m) => {
            let path = root.join(m);
            let grid = vnav_planner::OccupancyGrid::load(&path, 1.0).with_context(|| format!("map {}", path.display()))?;
            let start = mission.start.unwrap_or([vehicle_start[0], vehicle_start[1]]);
            vnav_planner::validate_mission(&grid, Some(start), &[], mission.goal)
                .with_context(|| format!("mission {} does not fit its map {}", mission.name, path.display()))?;
            Some(grid)
        }
        None => None,
    };
    for s in &deploy.services {
        let Some(config) = &s.config else { continue };
        let path = root.join(config);
        let file: toml::Table = vnav_bus::config::load_toml(&path).with_context(|| format!("service {}", s.name))?;
        let Some(calibration) = s.set.get("calibration").or(file.get("calibration")) else { continue };
        let cal = root.join(calibration.as_str().with_context(|| format!("service {}: `calibration` must be a path", s.name))?);
        let text = std::fs::read_to_string(&cal).with_context(|| format!("service {}: cannot read the calibration {}", s.name, cal.display()))?;
        vnav_vo::camera::CameraModel::from_opencv_yaml(&text).with_context(|| format!("service {}: bad calibration {}", s.name, cal.display()))?;
    }
    Ok(map)
}

/// How the flight is clocked and what the controller flies on.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FlyOptions {
    pub lockstep: bool,
    /// Fly on the simulator's truth instead of `vo/pose` (a yardstick for the VO's share of
    /// the error).
    pub on_truth: bool,
    /// Run the simulator ↔ gateway MAVLink link on this UDP port of 127.0.0.1 (several
    /// simulated vehicles on one machine, parallel tests).
    pub mavlink_port: Option<u16>,
    /// The bridge's zenoh listen port on 127.0.0.1.
    pub link_port: Option<u16>,
    /// The gateway's latency tap (`latency_log`): exposure → setpoint on the wire.
    pub latency_log: Option<std::path::PathBuf>,
    /// The obstacle detector's calibration: the scenario's own frontal camera
    /// ([`write_front_calibration`]), whatever its size.
    pub front_calibration: Option<std::path::PathBuf>,
}

/// The simulated frontal camera's calibration, as `vnav-sim` writes it for that scenario
/// (byte for byte), into `dir/front_camera.yaml`, before the simulator starts: the detector then measures with the lens it looks through, at the
/// scenario's resolution (a 16:9 640×360 frontal camera is not a rescaled 4:3 one).
/// `None` when the scenario has no frontal camera.
pub fn write_front_calibration(scenario: &vnav_sim::scenario::Scenario, dir: &Path) -> Result<Option<std::path::PathBuf>> {
    let Some(cc) = scenario.front_camera() else { return Ok(None) };
    let k = cc.intrinsics().context("the scenario's frontal camera")?;
    let yaml = vnav_sim::render::camera::PinholeCamera::new(k, cc.distortion).to_opencv_yaml();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = std::path::absolute(dir.join("front_camera.yaml"))?;
    std::fs::write(&path, yaml).with_context(|| format!("writing {}", path.display()))?;
    Ok(Some(path))
}

fn is(s: &ServiceSpec, command: &str) -> bool {
    s.command == command || s.command.ends_with(&format!("/{command}"))
}

/// Sets `--flag value` in an argument list (replacing a present one).
fn set_arg(args: &mut Vec<String>, flag: &str, value: &str) {
    match args.iter().position(|a| a == flag) {
        Some(i) if i + 1 < args.len() => args[i + 1] = value.to_string(),
        Some(_) => args.push(value.to_string()),
        None => args.extend([flag.to_string(), value.to_string()]),
    }
}

fn set(s: &mut ServiceSpec, key: &str, value: impl Into<toml::Value>) {
    s.set.insert(key.to_string(), value.into());
}

/// The setup of `mission` as flown with `opts`: the simulator gets the mission's scenario and
/// clock; in lock-step the controller steps on poses (dt from their stamps) and the gateway
/// sends a setpoint per command only, so the chain camera → VO → controller → gateway →
/// autopilot answers every frame in simulated time (see `vnav-sim`'s `mavlink/setpoint`);
/// the wall-clock staleness and link limits are widened because a frame may take longer than
/// 200 ms of wall time on a slow machine without any simulated time passing.
pub fn derive_setup(mut deploy: DeployFile, mission: &MissionSpec, opts: FlyOptions) -> Result<DeployFile> {
    let clock = if opts.lockstep { "lockstep" } else { "realtime" };
    let mut sims = 0;
    for s in &mut deploy.services {
        if is(s, "vnav-sim") {
            sims += 1;
            set_arg(&mut s.args, "--scenario", &mission.scenario.to_string_lossy());
            set_arg(&mut s.args, "--clock", clock);
            if let Some(p) = opts.mavlink_port {
                set_arg(&mut s.args, "--mavlink", &format!("udpin:127.0.0.1:{p}"));
            }
        }
        if is(s, "vnav-gateway")
            && let Some(p) = opts.mavlink_port
        {
            set(s, "address", format!("udpout:127.0.0.1:{p}"));
        }
        if is(s, "vnav-bridge")
            && let Some(p) = opts.link_port
        {
            let mut link = toml::Table::new();
            link.insert("listen".into(), toml::Value::Array(vec![format!("tcp/127.0.0.1:{p}").into()]));
            s.set.insert("link".into(), toml::Value::Table(link));
        }
        let pose_source = if opts.on_truth { "sim/truth" } else { "vo/pose" };
        if is(s, "vnav-controller") {
            set(s, "pose_source", pose_source);
            // A command per pose, at once: the shortest path from exposure to setpoint.
            set(s, "step_on", "pose");
            if opts.lockstep {
                set(s, "pose_timeout_ms", 5000);
            }
        }
        if is(s, "vnav-planner") {
            set(s, "pose_source", pose_source);
        }
        if is(s, "vnav-obstacle")
            && let Some(p) = &opts.front_calibration
        {
            set(s, "calibration", p.to_string_lossy().into_owned());
        }
        if is(s, "vnav-gateway")
            && let Some(p) = &opts.latency_log
        {
            set(s, "latency_log", p.to_string_lossy().into_owned());
        }
        if is(s, "vnav-gateway") && opts.lockstep {
            set(s, "setpoint_clock", "commands");
            set(s, "stale_ms", 5000);
            set(s, "land_after_ms", 20000);
            // The autopilot's heartbeat runs on simulated time, which stands still while the
            // simulator waits for a slow consumer.
            set(s, "link_timeout_ms", 30000);
        }
    }
    if sims != 1 {
        bail!("the setup {:?} must run exactly one vnav-sim (it has {sims})", deploy.deploy.name);
    }
    Ok(deploy)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SETUP: &str = r#"
        [deploy]
        name = "t"
        [[service]]
        name = "sim"
        command = "vnav-sim"
        args = ["--scenario", "deploy/scenarios/a.toml", "--clock", "realtime"]
        [[service]]
        name = "controller"
        command = "vnav-controller"
        [[service]]
        name = "gateway"
        command = "vnav-gateway"
    "#;

    fn mission() -> MissionSpec {
        MissionSpec::from_toml_str("[mission]\nname = 'm'\nscenario = 'deploy/scenarios/b.toml'\nmap = 'deploy/maps/x.yaml'\ngoal = [5.0, 3.0]\n").unwrap()
    }

    #[test]
    fn the_detector_gets_the_scenario_frontal_camera_calibration() {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
        let hall = vnav_sim::scenario::load(&root.join("deploy/scenarios/hall.toml")).unwrap();
        let dir = std::env::temp_dir().join(format!("vnav-front-calib-{}", std::process::id()));
        let path = write_front_calibration(&hall, &dir).unwrap().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        // What the detector reads, at the scenario's size and 92° diagonal field of view.
        let cam = vnav_obstacle::calibration::intrinsics_from_yaml(&text).unwrap();
        let cc = hall.front_camera().unwrap();
        assert_eq!((cam.width, cam.height), (cc.width, cc.height));
        let half_diag = (cam.width as f64).hypot(cam.height as f64) / 2.0;
        assert!(((half_diag / cam.fx).atan().to_degrees() * 2.0 - 92.0).abs() < 0.5, "fx {}", cam.fx);
        let d: DeployFile = toml::from_str(&format!("{SETUP}\n[[service]]\nname = 'obstacle'\ncommand = 'vnav-obstacle'\n")).unwrap();
        let d = derive_setup(d, &mission(), FlyOptions { front_calibration: Some(path.clone()), ..Default::default() }).unwrap();
        assert_eq!(d.services[3].set["calibration"].as_str(), Some(path.to_str().unwrap()));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn lockstep_setup_sets_the_clock_everywhere() {
        let d: DeployFile = toml::from_str(SETUP).unwrap();
        let d = derive_setup(d, &mission(), FlyOptions { lockstep: true, on_truth: false, mavlink_port: None, link_port: None, ..Default::default() }).unwrap();
        assert_eq!(d.services[0].args, ["--scenario", "deploy/scenarios/b.toml", "--clock", "lockstep"]);
        assert_eq!(d.services[1].set["step_on"].as_str(), Some("pose"));
        assert_eq!(d.services[1].set["pose_source"].as_str(), Some("vo/pose"));
        assert_eq!(d.services[2].set["setpoint_clock"].as_str(), Some("commands"));
        let d: DeployFile = toml::from_str(SETUP).unwrap();
        let d = derive_setup(d, &mission(), FlyOptions { lockstep: false, on_truth: true, mavlink_port: Some(15001), link_port: Some(17001), ..Default::default() }).unwrap();
        assert_eq!(d.services[0].args[3], "realtime");
        assert_eq!(d.services[0].args[4..], ["--mavlink", "udpin:127.0.0.1:15001"]);
        assert_eq!(d.services[2].set["address"].as_str(), Some("udpout:127.0.0.1:15001"));
        assert!(!d.services[1].set.contains_key("pose_timeout_ms"));
        assert_eq!(d.services[1].set["pose_source"].as_str(), Some("sim/truth"));
        assert_eq!(d.services[2].set.len(), 1);
    }

    #[test]
    fn bad_missions_say_what_is_wrong() {
        let err = |t: &str| format!("{:#}", MissionSpec::from_toml_str(t).unwrap_err());
        assert!(err("[mission]\nname = 'm'\nscenario = 's'\n").contains("nothing to fly"));
        assert!(err("[mission]\nname = 'm'\nscenario = 's'\nmap = 'x'\n").contains("needs a goal"));
        assert!(err("[mission]\nname = 'm'\nscenario = 's'\ngoal = [1.0, 2.0]\n").contains("needs a map"));
        assert!(err("[mission]\nname = 'm'\nscenario = 's'\nwaypoints = [[0.0, 0.0, -1.0]]\naltitude_m = -1.0\n").contains("altitude"));
        assert!(err("[mission]\nname = 'm'\nscenario = 's'\nwaypoint = []\n").contains("unknown field"));
        let m = MissionSpec::from_toml_str("[mission]\nname = 'm'\nscenario = 's'\nwaypoints = [[0.0, 0.0, -1.0], [4.0, 1.0, -1.0]]\n").unwrap();
        assert_eq!(m.goal_ne(), [4.0, 1.0]);
        let d: DeployFile = toml::from_str("[deploy]\nname = 'x'\n[[service]]\nname = 'c'\ncommand = 'vnav-controller'\n").unwrap();
        assert!(format!("{:#}", derive_setup(d, &m, FlyOptions { lockstep: true, on_truth: false, mavlink_port: None, link_port: None, ..Default::default() }).unwrap_err()).contains("exactly one vnav-sim"));
    }
}
