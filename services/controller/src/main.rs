//! `vnav-controller`: the controller service, at a fixed rate (50 Hz).
//!
//! Inputs: the pose (`pose_source` = `vo/pose` or `sim/truth`),
//! `planner/path`, `obstacle/state`, `vehicle/state`, `mission/command`.
//! Output: `controller/command` every tick.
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
//!   ([`vnav_controller::YawIntegrator`], 0.5 rad leash around the measured
//!   heading). Without a fresh pose ψ_hold is the heading of `vehicle/state`
//!   (the autopilot's own), else the last pose's, else 0 — a gateway should
//!   treat mode Hover as "hold the current heading".
//! - **Velocity**: `vo/pose` carries body (u, v, w); rotated to NED with the
//!   pose's attitude (Eq. 3.25-3.27, Z-Y-X). `sim/truth` is NED already.
//! - **Obstacles** older than `obstacle_timeout_ms` are ignored.
//! - **Altitude** (`altitude_source`): `vehicle` (default) flies the altitude on the
//!   vehicle's own sensor (`vehicle/state`: ultrasonic when in range, else barometer, as the
//!   seed's altitude loop does on the AR.Drone's ultrasound), when it is fresh, and the pose's
//!   z otherwise; `pose` flies on the pose's z. A camera that sees nothing for a while (a fast
//!   climb, darkness) then cannot make the vehicle climb away on a held z.
//! - **Clock** (`step_on`): `tick` (default) steps at `rate_hz` on the wall clock, the
//!   latest pose held between poses. `pose` steps once per new pose with dt from the poses'
//!   stamps (the time of the data, not of its arrival) and only falls back to the tick while
//!   the pose is stale (hover): what a lock-step simulation needs, where simulated time runs
//!   at any speed against the wall clock, and what makes a recorded stream replay the same
//!   commands (copper-rs style). `vnav fly --lockstep` sets it.
//! - **Obstacles on a planned path** (a `planner/path` planned on a map, not a waypoint
//!   list): the planner enters a detection into its map and replans round it, knowing the
//!   walls the camera cannot tell apart from free space; the controller's own avoidance
//!   (Algorithms 7-8) only sees the image and could dodge into a mapped obstacle. So a
//!   detection brakes and holds (the zero-velocity hold of "very close") for up to
//!   `replan_wait_ms` of data time; a replanned path (same mission, new path id) then starts
//!   as soon as the UAV has braked to a stop (`Controller::set_path_after_stop`), and
//!   detections are left to the planner for `replan_grace_ms` while that path
//!   goes round. No replan within the wait (the obstacle was already on the map, or the
//!   planner found no way round): Algorithms 7-8 as on a waypoint list.
//! - **mission/command**: Pause holds position (the remaining waypoints are
//!   kept), Resume/Start flies them again, Land lands where it is, Abort
//!   lands where it is and forgets the mission. A new `planner/path` starts
//!   tracking at once (the mission plan was the start).

use std::time::Duration;

use anyhow::Result;
use serde::{Deserialize, Serialize};
use vnav_bus::clock::monotonic_ns;
use vnav_bus::{Event, Flow, Node};
use vnav_controller::{
    Controller, ControllerConfig, ControllerInputs, FreeZones, HullBounds, Mode, ObstacleState, PoseEstimate, Waypoint,
    YawIntegrator,
};
use vnav_schemas::{ControlMode, ControllerCommand, MissionAction, Nav, PlannerPath, Stamp, VoStatus, topics};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
enum PoseSource {
    #[default]
    #[serde(rename = "vo/pose")]
    VoPose,
    #[serde(rename = "sim/truth")]
    SimTruth,
}

/// Where the altitude comes from (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
enum AltitudeSource {
    #[default]
    Vehicle,
    Pose,
}

/// What makes the controller step (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
enum StepOn {
    #[default]
    Tick,
    Pose,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ServiceConfig {
    pose_source: PoseSource,
    altitude_source: AltitudeSource,
    step_on: StepOn,
    /// Command rate (Hz): 50.
    rate_hz: f64,
    /// A pose older than this is stale (ms).
    pose_timeout_ms: u64,
    /// An obstacle state older than this is ignored (ms).
    obstacle_timeout_ms: u64,
    /// Yaw set-point leash around the measured heading (rad).
    yaw_max_lead_rad: f64,
    /// On a planned path: how long a detection waits for the planner's replan (ms).
    replan_wait_ms: u64,
    /// After a replan: detections are the planner's for this long (ms).
    replan_grace_ms: u64,
    /// The library's configuration (fuzzy ranges, PID gains, avoidance, tolerances).
    controller: ControllerConfig,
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
}

/// Body (u, v, w) → NED with Z-Y-X Euler angles (Eq. 3.25-3.27).
fn body_to_ned(v: [f64; 3], roll: f64, pitch: f64, yaw: f64) -> [f64; 3] {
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

/// The time of the latest data: the last pose's stamp (simulated time in lock-step), else now.
fn data_time(poses: &PoseTracker, now: u64) -> u64 {
    poses.last.as_ref().map_or(now, |p| p.stamp_ns)
}

/// A command's stamp: the time of the data it was computed from (its pose's stamp when
/// stepping on poses), else the step's time.
fn stamp_ns(cfg: &ServiceConfig, fresh: bool, poses: &PoseTracker, now: u64) -> u64 {
    match (cfg.step_on, fresh, poses.last.as_ref()) {
        (StepOn::Pose, true, Some(p)) => p.stamp_ns,
        _ => now,
    }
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

fn to_obstacle(o: &vnav_schemas::ObstacleState) -> ObstacleState {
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

fn main() -> Result<()> {
    let mut node = Node::init("controller")?;
    let cfg: ServiceConfig = node.config()?;
    anyhow::ensure!(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0, "rate_hz must be > 0");
    let mut ctl = Controller::new(cfg.controller.clone())?;
    let vo = node.subscribe(&topics::VO_POSE)?;
    let truth = node.subscribe(&topics::SIM_TRUTH)?;
    let paths = node.subscribe(&topics::PLANNER_PATH)?;
    let obstacles = node.subscribe(&topics::OBSTACLE_STATE)?;
    let vehicle = node.subscribe(&topics::VEHICLE_STATE)?;
    let commands = node.subscribe(&topics::MISSION_COMMAND)?;
    let out = node.publisher(&topics::CONTROLLER_COMMAND)?;
    tracing::info!("{:?} controller at {} Hz, pose from {:?}", cfg.controller.kind, cfg.rate_hz, cfg.pose_source);

    let pose_timeout = cfg.pose_timeout_ms * 1_000_000;
    let obstacle_timeout = cfg.obstacle_timeout_ms * 1_000_000;
    let mut poses = PoseTracker::default();
    let mut last_obstacle: Option<(u64, ObstacleState)> = None;
    // The current path was planned on a map (not a waypoint list), its mission and path id.
    let mut planned: Option<(u64, u64)> = None;
    let mut replan = Replan::Idle;
    let mut vehicle_yaw: Option<f64> = None;
    // (receive time, altitude above the take-off point) from vehicle/state.
    let mut vehicle_altitude: Option<(u64, f64)> = None;
    let mut yaw = YawIntegrator::new(cfg.yaw_max_lead_rad);
    let mut paused: Option<Vec<Waypoint>> = None;
    let mut last_tick: Option<u64> = None;
    // Stamp of the pose of the last pose-driven step.
    let mut last_pose_step: Option<u64> = None;
    let mut seq = 0u64;
    // The rest of the path being flown (current target on, detours included), checkpointed
    // whenever the target changes: a controller restarted mid-flight takes the same path up
    // at the same target instead of flying back to its first waypoint.
    let checkpoint = node.checkpoint_path("rest");
    let mut resumed = vnav_bus::checkpoint::load::<PlannerPath>(&checkpoint);
    // (mission id, path id) of the path flown, and the (target index, length) checkpointed.
    let mut flying: Option<(u64, u64)> = None;
    let mut saved: Option<(usize, usize)> = None;
    // An Abort forgets its mission: a path of it that comes later (the planner's answer to
    // the plan, still on its way) is not flown.
    let mut aborted: Option<u64> = None;
    // Land or Abort before there was a pose to land at: land at the first one.
    let mut land_at_first_pose = false;

    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    node.run(&[&vo, &truth, &paths, &obstacles, &vehicle, &commands], Some(period), |event, _status| {
        let now = monotonic_ns();
        let mut pose_arrived = false;
        let mut tick = false;
        match event {
            Event::Input(0) => {
                while let Some(p) = vo.recv()? {
                    if cfg.pose_source != PoseSource::VoPose {
                        continue;
                    }
                    let [r, pi, y] = [p.attitude.roll, p.attitude.pitch, p.attitude.yaw];
                    let pose = PoseEstimate {
                        position: p.position,
                        attitude: [r, pi, y],
                        velocity: body_to_ned(p.velocity, r, pi, y),
                        fresh: p.status != VoStatus::Lost,
                    };
                    poses.push(PoseSample { seq: p.stamp.seq, stamp_ns: p.stamp.stamp_ns, received_ns: now, pose });
                    pose_arrived = true;
                }
            }
            Event::Input(1) => {
                while let Some(t) = truth.recv()? {
                    if cfg.pose_source != PoseSource::SimTruth {
                        continue;
                    }
                    let a = t.attitude;
                    let pose = PoseEstimate { position: t.position, attitude: [a.roll, a.pitch, a.yaw], velocity: t.velocity, fresh: true };
                    poses.push(PoseSample { seq: t.stamp.seq, stamp_ns: t.stamp.stamp_ns, received_ns: now, pose });
                    pose_arrived = true;
                }
            }
            Event::Input(2) => {
                // The path being flown, again (a restarted planner republishes it): nothing new.
                let latest = paths.latest()?;
                if let Some(p) = latest.as_ref().filter(|p| aborted == Some(p.mission_id)) {
                    tracing::info!("path {} of the aborted mission {}: not flown", p.path_id, p.mission_id);
                }
                if let Some(p) = latest.filter(|p| flying != Some((p.mission_id, p.path_id)) && aborted != Some(p.mission_id)) {
                    let was = planned;
                    planned = (p.planner != "waypoints").then_some((p.mission_id, p.path_id));
                    let replanned = matches!((was, planned), (Some((m, id)), Some((m2, id2))) if m == m2 && id != id2);
                    replan = if replanned {
                        Replan::Grace { until: data_time(&poses, now) + cfg.replan_grace_ms * 1_000_000 }
                    } else {
                        Replan::Idle
                    };
                    tracing::info!("path {} ({}): {} waypoints", p.path_id, p.planner, p.waypoints.len());
                    let wp = |w: &vnav_schemas::Waypoint| Waypoint { x: w.x, y: w.y, z: w.z, psi: w.yaw };
                    let mut wps: Vec<Waypoint> = p.waypoints.iter().map(wp).collect();
                    if let Some(r) = resumed.take().filter(|r| (r.mission_id, r.path_id) == (p.mission_id, p.path_id) && !r.waypoints.is_empty()) {
                        tracing::info!("restart: path {} taken up at waypoint ({:.2}, {:.2}), {} to go", p.path_id, r.waypoints[0].x, r.waypoints[0].y, r.waypoints.len());
                        wps = r.waypoints.iter().map(wp).collect();
                    }
                    flying = Some((p.mission_id, p.path_id));
                    saved = None;
                    paused = None;
                    if replanned {
                        ctl.set_path_after_stop(wps);
                    } else {
                        ctl.set_path(wps);
                    }
                }
            }
            Event::Input(3) => {
                while let Some(o) = obstacles.recv()? {
                    last_obstacle = Some((now, to_obstacle(&o)));
                }
            }
            Event::Input(4) => {
                if let Some(v) = vehicle.latest()? {
                    vehicle_yaw = Some(v.attitude.yaw);
                    let sensed = v.altitude_sonar_m.filter(|a| a.is_finite()).or(v.altitude_baro_m.filter(|a| a.is_finite()));
                    vehicle_altitude = sensed.map(|a| (now, a));
                }
            }
            Event::Input(5) => {
                while let Some(c) = commands.recv()? {
                    tracing::info!("mission command {:?}", c.action);
                    let here = poses.last.as_ref().map(|s| s.pose);
                    match c.action {
                        MissionAction::Pause => {
                            let rest = ctl.follower().map(|f| f.waypoints()[f.current_index()..].to_vec());
                            ctl.clear_path();
                            paused = rest.filter(|r| !r.is_empty());
                        }
                        MissionAction::Resume | MissionAction::Start => {
                            if aborted == Some(c.mission_id) {
                                tracing::warn!("{:?} of the aborted mission {} ignored", c.action, c.mission_id);
                            } else if let Some(r) = paused.take() {
                                ctl.set_path(r);
                            }
                        }
                        MissionAction::Land | MissionAction::Abort => {
                            if c.action == MissionAction::Abort {
                                paused = None;
                                aborted = Some(c.mission_id);
                            }
                            match here {
                                Some(p) => land_here(&mut ctl, &p),
                                None => land_at_first_pose = true,
                            }
                        }
                    }
                }
            }
            Event::Tick => tick = true,
            _ => {}
        }
        let nominal = 1.0 / cfg.rate_hz;
        let dt = match cfg.step_on {
            StepOn::Tick if tick => Some(last_tick.map_or(nominal, |t| (now.saturating_sub(t)) as f64 * 1e-9)),
            StepOn::Pose if pose_arrived && poses.fresh(now, pose_timeout).is_some() => {
                let stamp = poses.last.as_ref().map_or(0, |s| s.stamp_ns);
                let dt = last_pose_step.map_or(nominal, |t| stamp.saturating_sub(t) as f64 * 1e-9);
                last_pose_step = Some(stamp);
                // A gap in the poses (VO lost for a while) is not one long step.
                Some(dt.clamp(1e-3, 0.2))
            }
            // Stale pose: hover on the tick.
            StepOn::Pose if tick && poses.fresh(now, pose_timeout).is_none() => {
                last_pose_step = None;
                Some(last_tick.map_or(nominal, |t| (now.saturating_sub(t)) as f64 * 1e-9))
            }
            _ => None,
        };
        if tick {
            last_tick = Some(now);
        }
        if land_at_first_pose && let Some(p) = poses.last.as_ref().map(|s| s.pose) {
            land_at_first_pose = false;
            land_here(&mut ctl, &p);
        }
        if let Some(dt) = dt {
                let pose = poses.fresh(now, pose_timeout).map(|mut p| {
                    if cfg.altitude_source == AltitudeSource::Vehicle
                        && let Some((t, a)) = vehicle_altitude
                        && now.saturating_sub(t) <= pose_timeout
                    {
                        p.position[2] = -a;
                    }
                    p
                });
                let obstacle = last_obstacle.filter(|(t, _)| now.saturating_sub(*t) <= obstacle_timeout).map(|(_, o)| o);
                let obstacle = if planned.is_some() {
                    let (o, next) = replan.filter(obstacle, data_time(&poses, now), cfg.replan_wait_ms * 1_000_000);
                    if next != replan {
                        tracing::info!("obstacle on the planned path: {next:?}");
                    }
                    replan = next;
                    o
                } else {
                    obstacle
                };
                let cmd = ctl.step(&ControllerInputs { pose, obstacle, dt });
                if let (Some((mission_id, path_id)), Some(f)) = (flying, ctl.follower())
                    && saved != Some((f.current_index(), f.waypoints().len()))
                {
                    saved = Some((f.current_index(), f.waypoints().len()));
                    let rest = f.waypoints()[f.current_index().min(f.waypoints().len())..]
                        .iter()
                        .map(|w| vnav_schemas::Waypoint { x: w.x, y: w.y, z: w.z, yaw: w.psi })
                        .collect();
                    let rest = PlannerPath { mission_id, path_id, waypoints: rest, planner: "rest".into(), ..Default::default() };
                    if let Err(e) = vnav_bus::checkpoint::save(&checkpoint, &rest) {
                        tracing::warn!("checkpoint not written: {e:#}");
                    }
                }
                let yaw_sp = match pose {
                    Some(p) => yaw.step(p.attitude[2], cmd.nav.yaw_rate, dt),
                    None => {
                        yaw.reset();
                        vehicle_yaw.or(poses.last.as_ref().map(|s| s.pose.attitude[2])).unwrap_or(0.0)
                    }
                };
                seq += 1;
                out.publish(&ControllerCommand {
                    stamp: Stamp { seq, stamp_ns: stamp_ns(&cfg, pose.is_some(), &poses, now) },
                    source_seq: poses.last.as_ref().map_or(0, |s| s.seq),
                    nav: Nav { roll: cmd.nav.roll, pitch: cmd.nav.pitch, yaw: yaw_sp, climb_rate: cmd.nav.climb_rate },
                    mode: mode(cmd.mode),
                    waypoint_index: cmd.waypoint_index.map_or(0, |i| i as u32),
                })?;
        }
        Ok(Flow::Continue)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_historic_sample_alone_is_not_fresh() {
        let pose = PoseEstimate { position: [0.0; 3], attitude: [0.0; 3], velocity: [0.0; 3], fresh: true };
        let mut t = PoseTracker::default();
        t.push(PoseSample { seq: 7, stamp_ns: 0, received_ns: 1_000, pose });
        assert!(t.fresh(1_000, 200_000_000).is_none());
        t.push(PoseSample { seq: 7, stamp_ns: 0, received_ns: 2_000, pose });
        assert!(t.fresh(2_000, 200_000_000).is_none());
        t.push(PoseSample { seq: 8, stamp_ns: 0, received_ns: 3_000, pose });
        assert!(t.fresh(3_000, 200_000_000).is_some());
        // Stale after the timeout.
        assert!(t.fresh(3_000 + 200_000_001, 200_000_000).is_none());
    }

    #[test]
    fn a_detection_on_a_planned_path_holds_for_the_replan_then_falls_back() {
        let seen = Some(ObstacleState { detected: true, ..Default::default() });
        let clear = Some(ObstacleState::default());
        let ms = 1_000_000u64;
        // Detected: brake and hold (very close), waiting.
        let (o, r) = Replan::Idle.filter(seen, 1000 * ms, 2000 * ms);
        assert!(o.unwrap().very_close);
        assert_eq!(r, Replan::Waiting { since: 1000 * ms });
        // Still no replan after the wait: the controller's own avoidance.
        let (o, r2) = r.filter(seen, 2500 * ms, 2000 * ms);
        assert!(o.unwrap().very_close);
        let (o, r3) = r2.filter(seen, 3100 * ms, 2000 * ms);
        assert!(o.unwrap().detected && !o.unwrap().very_close);
        assert_eq!(r3, Replan::Own);
        assert_eq!(r3.filter(clear, 3200 * ms, 2000 * ms).1, Replan::Idle);
        // A replan's grace: detections are ignored until it runs out.
        let g = Replan::Grace { until: 5000 * ms };
        let (o, g2) = g.filter(seen, 4000 * ms, 2000 * ms);
        assert!(!o.unwrap().detected && g2 == g);
        assert_eq!(g.filter(clear, 5000 * ms, 2000 * ms).1, Replan::Idle);
        assert!(matches!(g.filter(seen, 5001 * ms, 2000 * ms).1, Replan::Waiting { .. }));
        // A false alarm that goes away ends the wait.
        assert_eq!(Replan::Waiting { since: 0 }.filter(clear, 10 * ms, 2000 * ms).1, Replan::Idle);
    }

    #[test]
    fn body_velocity_to_ned() {
        // Heading east (ψ = π/2), level: forward u = 1 is +east.
        let v = body_to_ned([1.0, 0.0, 0.0], 0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(v[0].abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12 && v[2].abs() < 1e-12);
        // Right v = 1 while heading north is +east.
        let v = body_to_ned([0.0, 1.0, 0.0], 0.0, 0.0, 0.0);
        assert!((v[1] - 1.0).abs() < 1e-12);
    }
}
