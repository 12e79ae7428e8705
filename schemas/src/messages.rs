//! Every vnav message but frames (see [`crate::frame`]).
//!
//! Conventions: local NED world frame (x north, y east,
//! z down) in metres, body frame FRD, angles in radians with the Euler order
//! of Eq. 3.25-3.27 (roll φ, pitch θ, yaw ψ); altitude = -z. Every message
//! carries a [`Stamp`]: a monotonic timestamp taken where the data was born
//! and a sequence number. Bumping a struct's layout means bumping its
//! `VERSION` in `impl_message!` below.

use serde::{Deserialize, Serialize};

/// Where and when the data was born.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stamp {
    pub seq: u64,
    /// Monotonic clock (CLOCK_MONOTONIC, ns) at the data's birth.
    pub stamp_ns: u64,
}

/// Roll φ, pitch θ, yaw ψ in radians (Eq. 3.25-3.27).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Euler {
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

// ---------------------------------------------------------------- vehicle

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Autopilot {
    #[default]
    Unknown,
    Px4,
    ArduPilot,
    /// vnav's own simulator (speaks PX4's dialect of MAVLink).
    Simulator,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum FlightMode {
    #[default]
    Unknown,
    Manual,
    Hold,
    Takeoff,
    Land,
    /// PX4 OFFBOARD / ArduPilot GUIDED(_NOGPS): following our setpoints.
    Offboard,
    Other(u32),
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkStatus {
    /// The autopilot's heartbeat seen within the last 3 s.
    pub connected: bool,
    pub last_heartbeat_age_ms: u32,
    pub packets_received: u64,
    pub packets_malformed: u64,
}

/// `vehicle/state`, from the gateway (the autopilot's telemetry).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    pub stamp: Stamp,
    pub attitude: Euler,
    /// Body rates p, q, r (rad/s).
    pub rates: [f64; 3],
    /// Accelerometer, specific force in body FRD (m/s²).
    pub accel: [f64; 3],
    /// Gyroscope (rad/s).
    pub gyro: [f64; 3],
    /// Ultrasonic range to the ground (m), None when out of range.
    pub altitude_sonar_m: Option<f64>,
    /// Barometric altitude above the take-off point (m).
    pub altitude_baro_m: Option<f64>,
    /// The autopilot's own local position estimate, when it has one (NED, m).
    pub local_position: Option<[f64; 3]>,
    pub local_velocity: Option<[f64; 3]>,
    pub armed: bool,
    pub mode: FlightMode,
    pub autopilot: Autopilot,
    pub landed: bool,
    pub battery_voltage: f64,
    pub battery_remaining_pct: Option<f64>,
    pub link: LinkStatus,
}

impl VehicleState {
    /// `(armed, landed)` as the autopilot reported them, or `None` while the gateway does not
    /// hear the autopilot: a gateway (re)started mid-flight says "disarmed, landed" until it
    /// does, and that must not read as a landing.
    pub fn armed_landed_from_link(&self) -> Option<(bool, bool)> {
        self.link.connected.then_some((self.armed, self.landed))
    }
}

// --------------------------------------------------------------------- vo

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum VoStatus {
    #[default]
    Ok,
    /// The frame failed the checks of Algorithm 1: the last pose is kept with V = 0.
    Degraded,
    /// No usable frame for a while: the pose cannot be trusted.
    Lost,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct VoQuality {
    pub matches: u32,
    pub inliers: u32,
    /// RMS symmetric transfer error of the inliers (Eq. 3.6), pixels.
    pub reprojection_error_px: f64,
}

/// `vo/pose`, from visual odometry (Ch. 3).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct VoPose {
    pub stamp: Stamp,
    /// Sequence number of the camera frame this pose comes from.
    pub frame_seq: u64,
    /// NED position (m).
    pub position: [f64; 3],
    pub attitude: Euler,
    /// Body-frame velocities (u, v, w) in m/s.
    pub velocity: [f64; 3],
    pub quality: VoQuality,
    pub status: VoStatus,
    pub processing_ms: f64,
}

// --------------------------------------------------------------- obstacle

/// A point in image pixels (x right, y down).
pub type Pixel = [f32; 2];

/// Outer points of the obstacle hull (Eq. 4.8).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OuterPoints {
    pub left: Pixel,
    pub right: Pixel,
    pub up: Pixel,
    pub down: Pixel,
}

/// Sizes of the four collision-free zones τ in pixels (Eq. 4.9).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FreeZones {
    pub left: f32,
    pub right: f32,
    pub up: f32,
    pub down: f32,
}

/// `obstacle/state`, from obstacle detection (Ch. 4), per evaluated frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObstacleState {
    pub stamp: Stamp,
    pub frame_seq: u64,
    pub detected: bool,
    /// Too few keypoints to judge (textureless wall, darkness): not "no obstacle".
    pub cannot_see: bool,
    /// Sec. 5.3: ratio(C) > 2 and ratio(mkp) > 1.5: hover.
    pub very_close: bool,
    /// Keypoint size ratio (Eq. 4.5).
    pub ratio_mkp: f64,
    /// Convex hull area ratio (Eq. 4.6).
    pub ratio_c: f64,
    pub hull_previous: Vec<Pixel>,
    pub hull_current: Vec<Pixel>,
    pub outer: OuterPoints,
    pub free_zones: FreeZones,
    pub image_width: u32,
    pub image_height: u32,
    pub processing_ms: f64,
}

// ---------------------------------------------------------------- planner

/// A waypoint (x, y, z, ψ) in the NED world frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
}

/// `planner/path`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlannerPath {
    pub stamp: Stamp,
    pub path_id: u64,
    pub mission_id: u64,
    pub waypoints: Vec<Waypoint>,
    pub length_m: f64,
    /// "sa" or "optimal".
    pub planner: String,
}

// ------------------------------------------------------------- controller

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ControlMode {
    #[default]
    Hover,
    Track,
    Avoid,
    Land,
}

/// Nav(φ, θ, ψ, ϑ) of Algorithms 5 and 7.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Nav {
    pub roll: f64,
    pub pitch: f64,
    /// Yaw angle setpoint ψ (rad, NED).
    pub yaw: f64,
    /// Vertical speed ϑ (m/s, positive up).
    pub climb_rate: f64,
}

/// `controller/command`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerCommand {
    pub stamp: Stamp,
    /// Sequence number of the pose the command was computed from.
    pub source_seq: u64,
    pub nav: Nav,
    pub mode: ControlMode,
    /// Index of the waypoint being tracked, for monitoring.
    pub waypoint_index: u32,
}

// ---------------------------------------------------------------- mission

/// A map reference: a ROS map_server YAML file (+ its PGM), by path on the
/// host that plans.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MapRef {
    pub yaml_path: String,
}

/// `mission/plan`: what to fly. Either a start and goal on a map (planned by
/// the planner) or an explicit waypoint list.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MissionPlan {
    pub stamp: Stamp,
    pub mission_id: u64,
    pub map: Option<MapRef>,
    pub start: Option<Waypoint>,
    pub goal: Option<Waypoint>,
    pub waypoints: Vec<Waypoint>,
    pub altitude_m: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum MissionAction {
    #[default]
    Start,
    Pause,
    Resume,
    Land,
    Abort,
}

/// `mission/command`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MissionCommand {
    pub stamp: Stamp,
    pub mission_id: u64,
    pub action: MissionAction,
}

// ----------------------------------------------------------------- health

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ServiceState {
    #[default]
    Starting,
    Running,
    Degraded,
    Stopping,
}

/// `health/<service>`: every service's heartbeat, 1 Hz.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Health {
    pub stamp: Stamp,
    pub service: String,
    pub pid: u32,
    pub state: ServiceState,
    /// Main-loop iterations per second over the last heartbeat period.
    pub loop_hz: f64,
    pub last_error: Option<String>,
    /// How often the launcher restarted this service (from VNAV_RESTARTS).
    pub restarts: u32,
    /// Messages dropped because they did not decode or had another schema.
    pub dropped_messages: u64,
}

// ------------------------------------------------------------------- link

/// `link/heartbeat`: the ground station's heartbeat, sent over the link only (never on a
/// host's own bus) by the ground side's bridge, so the vehicle can tell that the ground is
/// there (a zenoh session may outlive a dead Wi-Fi link for its whole lease).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkHeartbeat {
    /// `seq` counts heartbeats from 1; `stamp_ns` is the ground's monotonic clock.
    pub stamp: Stamp,
    /// Who sends it (the ground deploy's name), for the log.
    pub station: String,
}

/// `link/ground`: the vehicle's view of its link to the ground station, published on the
/// vehicle's bus by its bridge a few times a second; the gateway's link-loss behaviour
/// (hold, then return or land) runs on it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GroundLink {
    pub stamp: Stamp,
    /// A ground heartbeat arrived within the bridge's `loss_after_ms`.
    pub connected: bool,
    /// Since the last ground heartbeat (ms); u32::MAX when none was ever heard.
    pub last_heard_age_ms: u32,
    /// Ground heartbeats received so far.
    pub heartbeats: u64,
    /// Times the link was lost so far.
    pub outages: u32,
}

// -------------------------------------------------------------------- sim

/// `sim/truth`: the simulator's ground truth, stamped like the frame it
/// belongs to.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SimTruth {
    pub stamp: Stamp,
    /// NED position (m).
    pub position: [f64; 3],
    /// NED velocity (m/s).
    pub velocity: [f64; 3],
    pub attitude: Euler,
    pub rates: [f64; 3],
}

/// A plain test/benchmark payload of arbitrary size (`bench/*` topics).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Blob {
    pub stamp: Stamp,
    pub data: Vec<u8>,
}
