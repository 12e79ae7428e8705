//! [`ControllerService`]: what the `vnav-controller` service does between the bus and
//! [`Controller`], with no I/O (no bus, no clock, no files), so it is testable. Feed it
//! what arrives, each with its local receive time (ns, monotonic), and end every wake-up of
//! the loop with [`ControllerService::tick`] (the rate timer woke it) or
//! [`ControllerService::inputs_done`] (inputs did); the [`Output`] holds the
//! `controller/command` to publish, the checkpoint to save and the lines to log.
//!
//! Inputs: the pose ([`ServiceConfig::pose_source`] = `vo/pose` or `sim/truth`),
//! `planner/path`, `obstacle/state`, `vehicle/state`, `mission/command`.
//!
//! - **Fresh pose**: a pose counts once the stream is *live* — a sample with
//!   a new sequence number arrived after start-up (the sample a state topic
//!   keeps for late joiners may be minutes old) — and the last one arrived
//!   within `pose_timeout_ms` (local receive time, so clocks of other hosts
//!   do not matter). VO `Lost` is not fresh. Until then: Hover = Nav(0, 0,
//!   ψ_hold, 0); the library ramps every output from there (slew limits), so
//!   a (re)started controller never jumps.
//! - **Yaw**: `Nav.yaw` on the bus is an *angle* (schema). The library
//!   outputs a yaw rate; it is integrated here into an angle set-point
//!   ([`YawIntegrator`], 0.5 rad leash around the measured
//!   heading). Without a fresh pose ψ_hold is the heading of `vehicle/state`
//!   (the autopilot's own), else the last pose's, else 0 — a gateway should
//!   treat mode Hover as "hold the current heading".
//! - **Velocity**: `vo/pose` carries body (u, v, w); rotated to NED with the
//!   pose's attitude (Eq. 3.25-3.27, Z-Y-X). `sim/truth` is NED already.
//! - **Obstacles** older than `obstacle_timeout_ms` are ignored.
//! - **Altitude** ([`AltitudeSource`]): `vehicle` (default) flies the altitude on the
//!   vehicle's own sensor (`vehicle/state`: ultrasonic when in range, else barometer, as the
//!   seed's altitude loop does on the AR.Drone's ultrasound), when it is fresh, and the pose's
//!   z otherwise; `pose` flies on the pose's z. A camera that sees nothing for a while (a fast
//!   climb, darkness) then cannot make the vehicle climb away on a held z.
//! - **Clock** ([`StepOn`]): `tick` (default) steps at `rate_hz` on the wall clock, the
//!   latest pose held between poses. `pose` steps once per new pose with dt from the poses'
//!   stamps (the time of the data, not of its arrival) and only falls back to the tick while
//!   the pose is stale (hover): what a lock-step simulation needs, where simulated time runs
//!   at any speed against the wall clock, and what makes a recorded stream replay the same
//!   commands (copper-rs style). `vnav fly --lockstep` sets it. A command's stamp is the
//!   stamp of the pose it was computed from when stepping on poses, else the step's time.
//! - **Obstacles on a planned path** (a `planner/path` planned on a map, not a waypoint
//!   list): the planner enters a detection into its map and replans round it, knowing the
//!   walls the camera cannot tell apart from free space; the controller's own avoidance
//!   (Algorithms 7-8) only sees the image and could dodge into a mapped obstacle. So a
//!   detection brakes and holds (the zero-velocity hold of "very close") for up to
//!   `replan_wait_ms` of data time; a replanned path (same mission, new path id) then starts
//!   as soon as the UAV has braked to a stop ([`Controller::set_path_after_stop`]), and
//!   detections are left to the planner for `replan_grace_ms` while that path
//!   goes round. No replan within the wait (the obstacle was already on the map, or the
//!   planner found no way round): Algorithms 7-8 as on a waypoint list.
//! - **mission/command**: Pause holds position (the remaining waypoints are
//!   kept), Resume/Start flies them again, Land lands where it is, Abort
//!   lands where it is and forgets the mission (a path of it that comes later, the
//!   planner's answer still on its way, is not flown). Land or Abort before there is a
//!   pose lands at the first one. A new `planner/path` starts tracking at once (the mission
//!   plan was the start); the path being flown, again (a restarted planner republishes it),
//!   is nothing new.
//! - **Checkpoint**: the rest of the path being flown (current target on, detours
//!   included), a [`PlannerPath`] with planner `"rest"`, goes out in [`Output::checkpoint`]
//!   whenever the target changes. A controller restarted mid-flight and given it
//!   ([`ControllerService::restore`]) takes the same path (same mission and path id) up at
//!   the same target when it arrives, instead of flying back to its first waypoint.

use serde::{Deserialize, Serialize};
use vnav_schemas::{
    ControlMode, ControllerCommand, MissionAction, MissionCommand, Nav as NavMsg, PlannerPath, SimTruth, Stamp, VehicleState,
    VoPose, VoStatus,
};

use crate::{
    Controller, ControllerConfig, ControllerError, ControllerInputs, FreeZones, HullBounds, Mode, ObstacleState, PoseEstimate,
    Waypoint, YawIntegrator,
};

/// Which topic gives the pose (`pose_source`).
pub use vnav_schemas::PoseSource;

/// Where the altitude comes from (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum AltitudeSource {
    #[default]
    Vehicle,
    Pose,
}

/// What makes the controller step (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum StepOn {
    #[default]
    Tick,
    Pose,
}

/// The service's TOML config (`deploy/config/controller.toml`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    pub pose_source: PoseSource,
    pub altitude_source: AltitudeSource,
    pub step_on: StepOn,
    /// Command rate (Hz): 50.
    pub rate_hz: f64,
    /// A pose older than this is stale (ms).
    pub pose_timeout_ms: u64,
    /// An obstacle state older than this is ignored (ms).
    pub obstacle_timeout_ms: u64,
    /// Yaw set-point leash around the measured heading (rad).
    pub yaw_max_lead_rad: f64,
    /// On a planned path: how long a detection waits for the planner's replan (ms).
    pub replan_wait_ms: u64,
    /// After a replan: detections are the planner's for this long (ms).
    pub replan_grace_ms: u64,
    /// The library's configuration (fuzzy ranges, PID gains, avoidance, tolerances).
    pub controller: ControllerConfig,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            pose_source: PoseSource::VoPose,
            altitude_source: AltitudeSource::Vehicle,
            step_on: StepOn::Tick,
            rate_hz: 50.0,
            pose_timeout_ms: 200,
            obstacle_timeout_ms: 300,
            yaw_max_lead_rad: 0.5,
            replan_wait_ms: 2000,
            replan_grace_ms: 4000,
            controller: ControllerConfig::default(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info,
    Warn,
}

/// A line for the log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Report {
    pub level: Level,
    pub text: String,
}

/// What a wake-up produced.
#[derive(Debug, Default)]
pub struct Output {
    /// The `controller/command` to publish.
    pub command: Option<ControllerCommand>,
    /// The rest of the path being flown, to save as the checkpoint (module docs).
    pub checkpoint: Option<PlannerPath>,
    /// Lines to log, in order.
    pub reports: Vec<Report>,
}

struct PoseSample {
    seq: u64,
    /// Stamp of the data (camera exposure / truth instant).
    stamp_ns: u64,
    received_ns: u64,
    pose: PoseEstimate,
}

/// The pose stream: live once a sample with a new seq arrived after start-up.
#[derive(Default)]
struct PoseTracker {
    /// Seq of the first (maybe historic) sample.
    first_seq: Option<u64>,
    live: bool,
    last: Option<PoseSample>,
}

impl PoseTracker {
    fn push(&mut self, s: PoseSample) {
        match self.first_seq {
            None => self.first_seq = Some(s.seq),
            Some(f) if s.seq != f => self.live = true,
            _ => {}
        }
        self.last = Some(s);
    }

    fn fresh(&self, now: u64, timeout_ns: u64) -> Option<PoseEstimate> {
        self.last
            .as_ref()
            .filter(|s| self.live && s.pose.fresh && now.saturating_sub(s.received_ns) <= timeout_ns)
            .map(|s| s.pose)
    }

    /// The time of the latest data: the last pose's stamp (simulated time in lock-step),
    /// else `now`.
    fn data_time(&self, now: u64) -> u64 {
        self.last.as_ref().map_or(now, |p| p.stamp_ns)
    }
}

/// Body (u, v, w) → NED with Z-Y-X Euler angles (Eq. 3.25-3.27).
pub fn body_to_ned(v: [f64; 3], roll: f64, pitch: f64, yaw: f64) -> [f64; 3] {
    let (sf, cf) = roll.sin_cos();
    let (st, ct) = pitch.sin_cos();
    let (sp, cp) = yaw.sin_cos();
    let r = [
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ];
    [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

/// What the planner is doing about obstacles on a planned path (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
enum Replan {
    /// Not on a planned path, or nothing detected.
    #[default]
    Idle,
    /// Braked and holding for a replan since this data time.
    Waiting { since: u64 },
    /// A replanned path is being flown; detections are the planner's until then.
    Grace { until: u64 },
    /// No replan came: the controller's own avoidance until the detections stop.
    Own,
}

impl Replan {
    /// The obstacle the controller acts on at data time `t`, and the next state.
    fn filter(self, o: Option<ObstacleState>, t: u64, wait_ns: u64) -> (Option<ObstacleState>, Replan) {
        let detected = o.is_some_and(|o| o.detected);
        match self {
            Replan::Grace { until } if t < until => (o.map(|o| ObstacleState { detected: false, very_close: false, ..o }), self),
            Replan::Waiting { since } if detected && t.saturating_sub(since) > wait_ns => (o, Replan::Own),
            Replan::Waiting { .. } if detected => (o.map(|o| ObstacleState { very_close: true, ..o }), self),
            Replan::Own if detected => (o, self),
            _ if detected => (o.map(|o| ObstacleState { very_close: true, ..o }), Replan::Waiting { since: t }),
            // Nothing detected: a wait ends (a false alarm), the grace runs out.
            Replan::Waiting { .. } | Replan::Own => (o, Replan::Idle),
            Replan::Grace { until } if t >= until => (o, Replan::Idle),
            _ => (o, self),
        }
    }
}

/// Land and Abort: a path of one waypoint where the UAV is; reaching it ends the path, and
/// the end of a path is the landing.
fn land_here(ctl: &mut Controller, p: &PoseEstimate) {
    ctl.set_path(vec![Waypoint { x: p.position[0], y: p.position[1], z: p.position[2], psi: p.attitude[2] }]);
}

/// `obstacle/state` as the library reads it.
pub fn to_obstacle(o: &vnav_schemas::ObstacleState) -> ObstacleState {
    let z = o.free_zones;
    ObstacleState {
        detected: o.detected,
        very_close: o.very_close,
        cannot_see: o.cannot_see,
        zones: FreeZones { left: z.left as f64, right: z.right as f64, up: z.up as f64, down: z.down as f64 },
        hull: o.detected.then(|| HullBounds {
            left: o.outer.left[0] as f64,
            right: o.outer.right[0] as f64,
            top: o.outer.up[1] as f64,
            bottom: o.outer.down[1] as f64,
        }),
    }
}

fn mode(m: Mode) -> ControlMode {
    match m {
        Mode::Hover => ControlMode::Hover,
        Mode::Track => ControlMode::Track,
        Mode::Avoid => ControlMode::Avoid,
        Mode::Land => ControlMode::Land,
    }
}

fn to_waypoint(w: &vnav_schemas::Waypoint) -> Waypoint {
    Waypoint { x: w.x, y: w.y, z: w.z, psi: w.yaw }
}

/// The controller service's state between wake-ups (module docs).
pub struct ControllerService {
    cfg: ServiceConfig,
    ctl: Controller,
    poses: PoseTracker,
    /// A pose of the configured source arrived in this wake-up.
    pose_arrived: bool,
    /// (receive time, state) of the last `obstacle/state`.
    last_obstacle: Option<(u64, ObstacleState)>,
    /// The current path was planned on a map (not a waypoint list): its mission and path id.
    planned: Option<(u64, u64)>,
    replan: Replan,
    vehicle_yaw: Option<f64>,
    /// (receive time, altitude above the take-off point) from `vehicle/state`.
    vehicle_altitude: Option<(u64, f64)>,
    yaw: YawIntegrator,
    /// The rest of the path a Pause stopped.
    paused: Option<Vec<Waypoint>>,
    last_tick: Option<u64>,
    /// Stamp of the pose of the last pose-driven step.
    last_pose_step: Option<u64>,
    /// Seq of the last command.
    seq: u64,
    /// The checkpoint to take a path up from (a restarted controller).
    resumed: Option<PlannerPath>,
    /// (mission id, path id) of the path flown.
    flying: Option<(u64, u64)>,
    /// (target index, length) last checkpointed.
    saved: Option<(usize, usize)>,
    /// The mission an Abort forgot.
    aborted: Option<u64>,
    /// Land or Abort came before there was a pose to land at.
    land_at_first_pose: bool,
    reports: Vec<Report>,
}

impl ControllerService {
    pub fn new(cfg: ServiceConfig) -> Result<Self, ControllerError> {
        if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0) {
            return Err(ControllerError::Config("rate_hz must be > 0".into()));
        }
        Ok(Self {
            ctl: Controller::new(cfg.controller.clone())?,
            poses: PoseTracker::default(),
            pose_arrived: false,
            last_obstacle: None,
            planned: None,
            replan: Replan::Idle,
            vehicle_yaw: None,
            vehicle_altitude: None,
            yaw: YawIntegrator::new(cfg.yaw_max_lead_rad),
            paused: None,
            last_tick: None,
            last_pose_step: None,
            seq: 0,
            resumed: None,
            flying: None,
            saved: None,
            aborted: None,
            land_at_first_pose: false,
            reports: Vec::new(),
            cfg,
        })
    }

    /// A checkpoint saved by an earlier run ([`Output::checkpoint`]): the path it names is
    /// taken up at its target when that path arrives.
    pub fn restore(&mut self, rest: PlannerPath) {
        self.resumed = Some(rest);
    }

    pub fn config(&self) -> &ServiceConfig {
        &self.cfg
    }

    pub fn controller(&self) -> &Controller {
        &self.ctl
    }

    fn info(&mut self, text: String) {
        self.reports.push(Report { level: Level::Info, text });
    }

    fn push_pose(&mut self, seq: u64, stamp_ns: u64, received_ns: u64, pose: PoseEstimate) {
        self.poses.push(PoseSample { seq, stamp_ns, received_ns, pose });
        self.pose_arrived = true;
    }

    /// A `vo/pose` received at `now_ns`; ignored unless the pose source is `vo/pose`.
    pub fn on_vo_pose(&mut self, now_ns: u64, p: &VoPose) {
        if self.cfg.pose_source != PoseSource::VoPose {
            return;
        }
        let [r, pi, y] = [p.attitude.roll, p.attitude.pitch, p.attitude.yaw];
        let pose = PoseEstimate {
            position: p.position,
            attitude: [r, pi, y],
            velocity: body_to_ned(p.velocity, r, pi, y),
            fresh: p.status != VoStatus::Lost,
        };
        self.push_pose(p.stamp.seq, p.stamp.stamp_ns, now_ns, pose);
    }

    /// A `sim/truth` received at `now_ns`; ignored unless the pose source is `sim/truth`.
    pub fn on_truth(&mut self, now_ns: u64, t: &SimTruth) {
        if self.cfg.pose_source != PoseSource::SimTruth {
            return;
        }
        let a = t.attitude;
        let pose = PoseEstimate { position: t.position, attitude: [a.roll, a.pitch, a.yaw], velocity: t.velocity, fresh: true };
        self.push_pose(t.stamp.seq, t.stamp.stamp_ns, now_ns, pose);
    }

    /// The latest `planner/path`, read at `now_ns`.
    pub fn on_path(&mut self, now_ns: u64, p: &PlannerPath) {
        if self.aborted == Some(p.mission_id) {
            self.info(format!("path {} of the aborted mission {}: not flown", p.path_id, p.mission_id));
            return;
        }
        if self.flying == Some((p.mission_id, p.path_id)) {
            return;
        }
        let was = self.planned;
        self.planned = (p.planner != "waypoints").then_some((p.mission_id, p.path_id));
        let replanned = matches!((was, self.planned), (Some((m, id)), Some((m2, id2))) if m == m2 && id != id2);
        self.replan = if replanned {
            Replan::Grace { until: self.poses.data_time(now_ns) + self.cfg.replan_grace_ms * 1_000_000 }
        } else {
            Replan::Idle
        };
        self.info(format!("path {} ({}): {} waypoints", p.path_id, p.planner, p.waypoints.len()));
        let mut wps: Vec<Waypoint> = p.waypoints.iter().map(to_waypoint).collect();
        if let Some(r) = self.resumed.take().filter(|r| (r.mission_id, r.path_id) == (p.mission_id, p.path_id) && !r.waypoints.is_empty()) {
            self.info(format!(
                "restart: path {} taken up at waypoint ({:.2}, {:.2}), {} to go",
                p.path_id,
                r.waypoints[0].x,
                r.waypoints[0].y,
                r.waypoints.len()
            ));
            wps = r.waypoints.iter().map(to_waypoint).collect();
        }
        self.flying = Some((p.mission_id, p.path_id));
        self.saved = None;
        self.paused = None;
        if replanned {
            self.ctl.set_path_after_stop(wps);
        } else {
            self.ctl.set_path(wps);
        }
    }

    /// An `obstacle/state` received at `now_ns`.
    pub fn on_obstacle(&mut self, now_ns: u64, o: &vnav_schemas::ObstacleState) {
        self.last_obstacle = Some((now_ns, to_obstacle(o)));
    }

    /// The latest `vehicle/state`, read at `now_ns`.
    pub fn on_vehicle(&mut self, now_ns: u64, v: &VehicleState) {
        self.vehicle_yaw = Some(v.attitude.yaw);
        let sensed = v.altitude_sonar_m.filter(|a| a.is_finite()).or(v.altitude_baro_m.filter(|a| a.is_finite()));
        self.vehicle_altitude = sensed.map(|a| (now_ns, a));
    }

    /// A `mission/command`.
    pub fn on_mission(&mut self, c: &MissionCommand) {
        self.info(format!("mission command {:?}", c.action));
        let here = self.poses.last.as_ref().map(|s| s.pose);
        match c.action {
            MissionAction::Pause => {
                let rest = self.ctl.follower().map(|f| f.waypoints()[f.current_index()..].to_vec());
                self.ctl.clear_path();
                self.paused = rest.filter(|r| !r.is_empty());
            }
            MissionAction::Resume | MissionAction::Start => {
                if self.aborted == Some(c.mission_id) {
                    self.reports.push(Report {
                        level: Level::Warn,
                        text: format!("{:?} of the aborted mission {} ignored", c.action, c.mission_id),
                    });
                } else if let Some(r) = self.paused.take() {
                    self.ctl.set_path(r);
                }
            }
            MissionAction::Land | MissionAction::Abort => {
                if c.action == MissionAction::Abort {
                    self.paused = None;
                    self.aborted = Some(c.mission_id);
                }
                match here {
                    Some(p) => land_here(&mut self.ctl, &p),
                    None => self.land_at_first_pose = true,
                }
            }
        }
    }

    /// The end of a wake-up by the rate timer at `now_ns`.
    pub fn tick(&mut self, now_ns: u64) -> Output {
        self.wake(now_ns, true)
    }

    /// The end of a wake-up by inputs (after their `on_…` calls) at `now_ns`.
    pub fn inputs_done(&mut self, now_ns: u64) -> Output {
        self.wake(now_ns, false)
    }

    fn wake(&mut self, now: u64, tick: bool) -> Output {
        // Poses arrive on input wake-ups only.
        let pose_arrived = std::mem::take(&mut self.pose_arrived) && !tick;
        let pose_timeout = self.cfg.pose_timeout_ms * 1_000_000;
        let nominal = 1.0 / self.cfg.rate_hz;
        let fresh = self.poses.fresh(now, pose_timeout).is_some();
        let dt = match self.cfg.step_on {
            StepOn::Tick if tick => Some(self.last_tick.map_or(nominal, |t| (now.saturating_sub(t)) as f64 * 1e-9)),
            StepOn::Pose if pose_arrived && fresh => {
                let stamp = self.poses.last.as_ref().map_or(0, |s| s.stamp_ns);
                let dt = self.last_pose_step.map_or(nominal, |t| stamp.saturating_sub(t) as f64 * 1e-9);
                self.last_pose_step = Some(stamp);
                // A gap in the poses (VO lost for a while) is not one long step.
                Some(dt.clamp(1e-3, 0.2))
            }
            // Stale pose: hover on the tick.
            StepOn::Pose if tick && !fresh => {
                self.last_pose_step = None;
                Some(self.last_tick.map_or(nominal, |t| (now.saturating_sub(t)) as f64 * 1e-9))
            }
            _ => None,
        };
        if tick {
            self.last_tick = Some(now);
        }
        if self.land_at_first_pose
            && let Some(p) = self.poses.last.as_ref().map(|s| s.pose)
        {
            self.land_at_first_pose = false;
            land_here(&mut self.ctl, &p);
        }
        let mut out = Output::default();
        if let Some(dt) = dt {
            out.command = Some(self.step(now, dt, &mut out));
        }
        out.reports = std::mem::take(&mut self.reports);
        out
    }

    /// One controller step of `dt` seconds at `now`: the command, and the checkpoint into
    /// `out` when the target changed (log lines go to `self.reports`).
    fn step(&mut self, now: u64, dt: f64, out: &mut Output) -> ControllerCommand {
        let pose_timeout = self.cfg.pose_timeout_ms * 1_000_000;
        let obstacle_timeout = self.cfg.obstacle_timeout_ms * 1_000_000;
        let pose = self.poses.fresh(now, pose_timeout).map(|mut p| {
            if self.cfg.altitude_source == AltitudeSource::Vehicle
                && let Some((t, a)) = self.vehicle_altitude
                && now.saturating_sub(t) <= pose_timeout
            {
                p.position[2] = -a;
            }
            p
        });
        let obstacle = self.last_obstacle.filter(|(t, _)| now.saturating_sub(*t) <= obstacle_timeout).map(|(_, o)| o);
        let obstacle = if self.planned.is_some() {
            let (o, next) = self.replan.filter(obstacle, self.poses.data_time(now), self.cfg.replan_wait_ms * 1_000_000);
            if next != self.replan {
                self.info(format!("obstacle on the planned path: {next:?}"));
            }
            self.replan = next;
            o
        } else {
            obstacle
        };
        let cmd = self.ctl.step(&ControllerInputs { pose, obstacle, dt });
        if let (Some((mission_id, path_id)), Some(f)) = (self.flying, self.ctl.follower())
            && self.saved != Some((f.current_index(), f.waypoints().len()))
        {
            self.saved = Some((f.current_index(), f.waypoints().len()));
            let rest = f.waypoints()[f.current_index().min(f.waypoints().len())..]
                .iter()
                .map(|w| vnav_schemas::Waypoint { x: w.x, y: w.y, z: w.z, yaw: w.psi })
                .collect();
            out.checkpoint = Some(PlannerPath { mission_id, path_id, waypoints: rest, planner: "rest".into(), ..Default::default() });
        }
        let yaw_sp = match pose {
            Some(p) => self.yaw.step(p.attitude[2], cmd.nav.yaw_rate, dt),
            None => {
                self.yaw.reset();
                self.vehicle_yaw.or(self.poses.last.as_ref().map(|s| s.pose.attitude[2])).unwrap_or(0.0)
            }
        };
        self.seq += 1;
        // A command's stamp: the time of the data it was computed from (its pose's stamp when
        // stepping on poses), else the step's time.
        let stamp_ns = match (self.cfg.step_on, pose.is_some(), self.poses.last.as_ref()) {
            (StepOn::Pose, true, Some(p)) => p.stamp_ns,
            _ => now,
        };
        ControllerCommand {
            stamp: Stamp { seq: self.seq, stamp_ns },
            source_seq: self.poses.last.as_ref().map_or(0, |s| s.seq),
            nav: NavMsg { roll: cmd.nav.roll, pitch: cmd.nav.pitch, yaw: yaw_sp, climb_rate: cmd.nav.climb_rate },
            mode: mode(cmd.mode),
            waypoint_index: cmd.waypoint_index.map_or(0, |i| i as u32),
        }
    }
}

#[cfg(test)]
mod tests;
