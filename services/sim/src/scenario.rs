//! Scenario files (`deploy/scenarios/*.toml`): everything one simulated flight needs, in one
//! TOML document. [`Scenario::from_toml_str`] parses without I/O; [`load`] reads a file and
//! [`Scenario::vehicle`] its airframe (a preset or a vehicle file), as the `vnav-sim` binary,
//! `vnav sim export` and `vnav fly` all do.
//!
//! ```toml
//! [scenario]
//! name = "waypoint-square"
//! description = "…"
//! seed = 7                          # every noise source and the cameras derive from it
//!
//! [vehicle]
//! preset = "ardrone2"               # "ardrone2" | "f450", or `file = "services/sim/presets/x.toml"`
//!
//! [sim]                             # vnav_sim::SimConfig: dt, ground_z, start_position (NED),
//! start_position = [0.0, 0.0, -1.5] # start_yaw (rad), [sim.wind], [sim.sensors], [sim.autopilot]
//!
//! [world]                           # vnav_sim::render::World (ground texture + m/px, lighting,
//! [world.ground]                    # background, [[world.obstacles]] with optional
//! texture = "grass.png"             # `velocity = [vn, ve, vd]` m/s: constant-velocity motion)
//! m_per_px = 0.004
//!
//! [cameras.down]                    # vnav_sim::render::CameraConfig (+ `enabled`, default true);
//! width = 640                       # a missing table = the preset (down_default/front_default)
//! [cameras.front]
//! enabled = false
//!
//! [clock]
//! mode = "lockstep"                 # "realtime" (default) | "lockstep"
//! wait_for = ["vo/pose", "obstacle/state", "controller/command"]
//! timeout_s = 2.0
//!
//! [mavlink]
//! address = "udpin:127.0.0.1:14540"
//!
//! [mission]                         # what the flight is: for the mission runner / tests
//! speed_m_s = 1.0
//! yaw = "path"                      # "path" (face the next waypoint) | "fixed" (keep start yaw)
//! path_length_m = 20.5              # the seed's figure; tests check the waypoints match it
//! waypoints = [[0.0, 0.0, -1.5], [5.5, 0.0, -1.5]]   # NED (m), flown in order
//! ```
//!
//! Decisions: camera seeds are offset from the scenario seed (down: seed·2+1, front: seed·2+2)
//! unless a camera table sets its own `seed`; a scenario's path length is the 3D polyline
//! through its waypoints (take-off and landing not counted), as the seed's figures count the
//! flown track.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::render::{CameraConfig, World};
use crate::sim::SimConfig;
use crate::vehicle::Vehicle;

/// A scenario error; the file variants name the path and keep the cause as their source.
#[derive(Debug, Error)]
pub enum ScenarioError {
    #[error("scenario does not parse: {0}")]
    Toml(String),
    #[error("scenario is invalid: {0}")]
    Invalid(String),
    #[error("cannot read scenario {}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    /// A scenario file that does not parse or validate.
    #[error("bad scenario {}", path.display())]
    File { path: PathBuf, source: Box<ScenarioError> },
    #[error("cannot read vehicle file {}", path.display())]
    ReadVehicle { path: PathBuf, source: std::io::Error },
    #[error("bad vehicle file {}", path.display())]
    Vehicle { path: PathBuf, source: crate::vehicle::VehicleError },
}

/// Reads, parses and validates the scenario file at `path`.
pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read { path: path.to_path_buf(), source })?;
    Scenario::from_toml_str(&text).map_err(|e| ScenarioError::File { path: path.to_path_buf(), source: Box::new(e) })
}

/// Header of the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ScenarioInfo {
    pub name: String,
    pub description: String,
    pub seed: u64,
}

/// Which airframe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleChoice {
    /// "ardrone2" (also "ardrone") or "f450".
    pub preset: Option<String>,
    /// A vehicle TOML file (relative to the repository root); wins over `preset`.
    pub file: Option<String>,
}

impl VehicleChoice {
    /// The preset's vehicle, or `None` when a file must be read (the caller reads it).
    pub fn preset_vehicle(&self) -> Result<Option<Vehicle>, ScenarioError> {
        if self.file.is_some() {
            return Ok(None);
        }
        match self.preset.as_deref().unwrap_or("ardrone2") {
            "ardrone2" | "ardrone" => Ok(Some(Vehicle::ar_drone())),
            "f450" => Ok(Some(Vehicle::f450())),
            other => Err(ScenarioError::Invalid(format!("unknown vehicle preset {other:?} (ardrone2 | f450)"))),
        }
    }
}

/// A camera of the scenario: its configuration and whether it is rendered at all.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioCamera {
    #[serde(default = "yes")]
    pub enabled: bool,
    #[serde(flatten)]
    pub config: CameraConfig,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Cameras {
    pub down: Option<ScenarioCamera>,
    pub front: Option<ScenarioCamera>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// Physics paced to the wall clock (demos, the README's main command).
    #[default]
    Realtime,
    /// The simulation advances when every consumer answered the last frame (tests, benchmarks).
    Lockstep,
}

impl std::str::FromStr for ClockMode {
    type Err = ScenarioError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "realtime" | "real-time" => Ok(ClockMode::Realtime),
            "lockstep" | "lock-step" => Ok(ClockMode::Lockstep),
            o => Err(ScenarioError::Invalid(format!("clock mode {o:?} (realtime | lockstep)"))),
        }
    }
}

/// One consumer the lock-step clock waits for: a topic, optionally tied to one camera (it
/// then answers only frames of that camera). A bare string is `{ topic = "…" }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum WaitFor {
    Topic(String),
    Spec { topic: String, camera: Option<CameraChoice> },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraChoice {
    Down,
    Front,
}

impl WaitFor {
    pub fn topic(&self) -> &str {
        match self {
            WaitFor::Topic(t) | WaitFor::Spec { topic: t, .. } => t,
        }
    }
    /// The camera whose frames this consumer answers: as given, else `vo/pose` answers the
    /// downward camera and `obstacle/state` the frontal one (the seed's pipeline: Ch. 3 VO on
    /// the downward camera, Ch. 4 detection on the frontal one); other topics answer any frame.
    pub fn camera(&self) -> Option<CameraChoice> {
        match self {
            WaitFor::Spec { camera: Some(c), .. } => Some(*c),
            _ => match self.topic() {
                "vo/pose" => Some(CameraChoice::Down),
                "obstacle/state" => Some(CameraChoice::Front),
                _ => None,
            },
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClockConfig {
    pub mode: ClockMode,
    pub wait_for: Vec<WaitFor>,
    /// How long lock-step waits for an answer before going on (s).
    pub timeout_s: f64,
}

impl Default for ClockConfig {
    fn default() -> Self {
        ClockConfig { mode: ClockMode::Realtime, wait_for: Vec::new(), timeout_s: 2.0 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MavlinkConfig {
    /// Any `mavlink` address (see [`crate::mav::link`]).
    pub address: String,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        MavlinkConfig { address: "udpin:127.0.0.1:14540".into() }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum YawMode {
    /// Face the next waypoint (the seed's flights turn at the corners).
    #[default]
    Path,
    /// Keep the start heading (strafe).
    Fixed,
}

/// The flight the scenario is for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Mission {
    pub speed_m_s: f64,
    pub yaw: YawMode,
    /// The seed's figure for this flight, when it has one (m).
    pub path_length_m: Option<f64>,
    /// NED waypoints (m).
    pub waypoints: Vec<[f64; 3]>,
    /// Hover this long at the first waypoint before flying (s).
    pub hover_s: f64,
}

impl Default for Mission {
    fn default() -> Self {
        Mission { speed_m_s: 1.0, yaw: YawMode::Path, path_length_m: None, waypoints: Vec::new(), hover_s: 0.0 }
    }
}

impl Mission {
    /// Length of the polyline through the waypoints (m).
    pub fn path_length(&self) -> f64 {
        self.waypoints
            .windows(2)
            .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2) + (w[1][2] - w[0][2]).powi(2)).sqrt())
            .sum()
    }

    /// Waypoints with their heading ψ (rad): towards the next waypoint (the last keeps the
    /// previous heading), or `start_yaw` throughout for [`YawMode::Fixed`].
    pub fn with_yaw(&self, start_yaw: f64) -> Vec<[f64; 4]> {
        let mut out = Vec::with_capacity(self.waypoints.len());
        let mut yaw = start_yaw;
        for (i, p) in self.waypoints.iter().enumerate() {
            if self.yaw == YawMode::Path
                && let Some(n) = self.waypoints.get(i + 1)
            {
                let (dn, de) = (n[0] - p[0], n[1] - p[1]);
                if dn.hypot(de) > 1e-6 {
                    yaw = de.atan2(dn);
                }
            }
            out.push([p[0], p[1], p[2], yaw]);
        }
        out
    }
}

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub scenario: ScenarioInfo,
    #[serde(default)]
    pub vehicle: VehicleChoice,
    #[serde(default)]
    pub sim: SimConfig,
    pub world: World,
    #[serde(default)]
    pub cameras: Cameras,
    #[serde(default)]
    pub clock: ClockConfig,
    #[serde(default)]
    pub mavlink: MavlinkConfig,
    #[serde(default)]
    pub mission: Mission,
}

impl Scenario {
    pub fn from_toml_str(text: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Toml(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    pub fn validate(&self) -> Result<(), ScenarioError> {
        let bad = |m: String| Err(ScenarioError::Invalid(m));
        if !(self.clock.timeout_s > 0.0 && self.clock.timeout_s.is_finite()) {
            return bad(format!("clock.timeout_s = {} must be > 0", self.clock.timeout_s));
        }
        if !(self.mission.speed_m_s > 0.0 && self.mission.speed_m_s.is_finite()) {
            return bad(format!("mission.speed_m_s = {} must be > 0", self.mission.speed_m_s));
        }
        if self.mission.waypoints.iter().flatten().any(|v| !v.is_finite()) {
            return bad("mission.waypoints must be finite".into());
        }
        for o in &self.world.obstacles {
            if o.velocity.iter().flatten().any(|v| !v.is_finite()) {
                return bad("obstacle velocity must be finite".into());
            }
        }
        for (name, cam) in [("down", &self.cameras.down), ("front", &self.cameras.front)] {
            if let Some(c) = cam
                && !(c.config.frame_rate_hz > 0.0 && c.config.frame_rate_hz <= 1000.0)
            {
                return bad(format!("cameras.{name}.frame_rate_hz = {} must be in (0, 1000]", c.config.frame_rate_hz));
            }
        }
        self.vehicle.preset_vehicle()?;
        Ok(())
    }

    /// The airframe: the preset, or the `[vehicle] file` read and parsed (a relative path is
    /// relative to the working directory, the repository root for the launcher's services).
    pub fn vehicle(&self) -> Result<Vehicle, ScenarioError> {
        self.vehicle_in(Path::new(""))
    }

    /// [`Scenario::vehicle`] with a relative `[vehicle] file` taken relative to `root` (the
    /// repository root) instead of the working directory.
    pub fn vehicle_in(&self, root: &Path) -> Result<Vehicle, ScenarioError> {
        if let Some(v) = self.vehicle.preset_vehicle()? {
            return Ok(v);
        }
        let path = root.join(self.vehicle.file.as_deref().unwrap_or_default());
        let text = std::fs::read_to_string(&path).map_err(|source| ScenarioError::ReadVehicle { path: path.clone(), source })?;
        Vehicle::from_toml_str(&text).map_err(|source| ScenarioError::Vehicle { path, source })
    }

    /// The downward camera's configuration (the preset when the file has none), `None` when
    /// disabled. Its seed derives from the scenario's unless the file set one.
    pub fn down_camera(&self) -> Option<CameraConfig> {
        self.camera(&self.cameras.down, CameraConfig::down_default(), 1)
    }

    pub fn front_camera(&self) -> Option<CameraConfig> {
        self.camera(&self.cameras.front, CameraConfig::front_default(), 2)
    }

    fn camera(&self, c: &Option<ScenarioCamera>, preset: CameraConfig, k: u64) -> Option<CameraConfig> {
        let seed = self.scenario.seed.wrapping_mul(2).wrapping_add(k);
        match c {
            None => Some(CameraConfig { seed, ..preset }),
            Some(c) if !c.enabled => None,
            Some(c) => {
                let mut cfg = c.config;
                if cfg.seed == 0 {
                    cfg.seed = seed;
                }
                Some(cfg)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINI: &str = r#"
        [scenario]
        name = "mini"
        seed = 3
        [vehicle]
        preset = "f450"
        [sim]
        start_position = [0.0, 0.0, -2.0]
        [world.ground]
        texture = "grass.png"
        m_per_px = 0.004
        [[world.obstacles]]
        kind = "panel"
        width = 0.6
        height = 1.8
        position = [10.0, 0.0, 0.0]
        velocity = [-2.0, 0.0, 0.0]
        [cameras.down]
        width = 320
        height = 240
        diagonal_fov_deg = 64.0
        frame_rate_hz = 15.0
        [cameras.front]
        enabled = false
        width = 320
        height = 240
        diagonal_fov_deg = 92.0
        [clock]
        mode = "lockstep"
        wait_for = ["vo/pose", { topic = "controller/command", camera = "down" }]
        [mission]
        path_length_m = 7.0
        waypoints = [[0.0, 0.0, -2.0], [3.0, 4.0, -2.0], [3.0, 4.0, -4.0]]
    "#;

    #[test]
    fn parses_every_section() {
        let s = Scenario::from_toml_str(MINI).unwrap();
        assert_eq!(s.scenario.seed, 3);
        assert_eq!(s.vehicle.preset_vehicle().unwrap().unwrap().name, Vehicle::f450().name);
        assert_eq!(s.sim.start_position, [0.0, 0.0, -2.0]);
        assert_eq!(s.world.obstacles[0].velocity, Some([-2.0, 0.0, 0.0]));
        let down = s.down_camera().unwrap();
        assert_eq!((down.width, down.frame_rate_hz, down.seed), (320, 15.0, 7));
        assert!(s.front_camera().is_none());
        assert_eq!(s.clock.mode, ClockMode::Lockstep);
        assert_eq!(s.clock.timeout_s, 2.0);
        assert_eq!(s.clock.wait_for[0].camera(), Some(CameraChoice::Down));
        assert_eq!(s.clock.wait_for[1].topic(), "controller/command");
        assert_eq!(s.clock.wait_for[1].camera(), Some(CameraChoice::Down));
        assert_eq!(s.mavlink.address, "udpin:127.0.0.1:14540");
        // 3-4-5 triangle leg then a 2 m climb.
        assert!((s.mission.path_length() - 7.0).abs() < 1e-12);
        let wy = s.mission.with_yaw(0.0);
        assert!((wy[0][3] - 4f64.atan2(3.0)).abs() < 1e-12);
        // vertical leg: heading unchanged
        assert_eq!(wy[1][3], wy[0][3]);
    }

    #[test]
    fn defaults_and_errors() {
        let s = Scenario::from_toml_str("[world.ground]\ntexture = \"grass.png\"\nm_per_px = 0.01\n").unwrap();
        assert_eq!(s.clock.mode, ClockMode::Realtime);
        assert_eq!(s.down_camera().unwrap().width, CameraConfig::down_default().width);
        assert_eq!(s.front_camera().unwrap().seed, 2);
        assert!(matches!(Scenario::from_toml_str("[world]\n"), Err(ScenarioError::Toml(_))));
        let bad = MINI.replace("preset = \"f450\"", "preset = \"jumbo\"");
        assert!(matches!(Scenario::from_toml_str(&bad), Err(ScenarioError::Invalid(_))));
        let bad = MINI.replace("mode = \"lockstep\"", "mode = \"lockstep\"\ntimeout_s = 0.0");
        assert!(matches!(Scenario::from_toml_str(&bad), Err(ScenarioError::Invalid(_))));
        assert!("lockstep".parse::<ClockMode>().is_ok() && "slow".parse::<ClockMode>().is_err());
    }

    #[test]
    fn loads_files_and_vehicle_files() {
        use std::error::Error as _;
        let dir = std::env::temp_dir().join(format!("vnav-scenario-test-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("presets")).unwrap();
        let path = dir.join("mini.toml");
        std::fs::write(&path, MINI).unwrap();
        let s = load(&path).unwrap();
        assert_eq!(s.scenario.name, "mini");
        assert_eq!(s.vehicle().unwrap().name, Vehicle::f450().name);

        let missing = dir.join("none.toml");
        let e = load(&missing).unwrap_err();
        assert!(matches!(&e, ScenarioError::Read { path, .. } if *path == missing));
        assert!(e.to_string().contains("none.toml"));
        std::fs::write(dir.join("bad.toml"), MINI.replace("preset = \"f450\"", "preset = \"jumbo\"")).unwrap();
        let e = load(&dir.join("bad.toml")).unwrap_err();
        assert!(e.to_string().contains("bad.toml"), "{e}");
        assert!(matches!(&e, ScenarioError::File { source, .. } if matches!(**source, ScenarioError::Invalid(_))));
        assert!(e.source().unwrap().to_string().contains("jumbo"));

        // A vehicle file, relative to the root given (or the working directory).
        let mut heavy = Vehicle::ar_drone();
        heavy.mass *= 1.5;
        std::fs::write(dir.join("presets/heavy.toml"), heavy.to_toml_string()).unwrap();
        let text = MINI.replace("preset = \"f450\"", "file = \"presets/heavy.toml\"");
        let s = Scenario::from_toml_str(&text).unwrap();
        assert_eq!(s.vehicle_in(&dir).unwrap(), heavy);
        let abs = MINI.replace("preset = \"f450\"", &format!("file = {:?}", dir.join("presets/heavy.toml").display().to_string()));
        assert_eq!(Scenario::from_toml_str(&abs).unwrap().vehicle().unwrap(), heavy);
        let gone = Scenario::from_toml_str(&MINI.replace("preset = \"f450\"", "file = \"presets/gone.toml\"")).unwrap();
        assert!(matches!(gone.vehicle_in(&dir), Err(ScenarioError::ReadVehicle { .. })));
        std::fs::write(dir.join("presets/broken.toml"), "mass = -1\n").unwrap();
        let broken = Scenario::from_toml_str(&MINI.replace("preset = \"f450\"", "file = \"presets/broken.toml\"")).unwrap();
        let e = broken.vehicle_in(&dir).unwrap_err();
        assert!(matches!(&e, ScenarioError::Vehicle { .. }) && e.to_string().contains("broken.toml"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
