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
use vnav_schemas::{ControlMode, ControllerCommand, MissionAction, Nav, Stamp, VoStatus, topics};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
enum PoseSource {
    #[default]
    #[serde(rename = "vo/pose")]
    VoPose,
    #[serde(rename = "sim/truth")]
    SimTruth,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ServiceConfig {
    pose_source: PoseSource,
    /// Command rate (Hz): 50.
    rate_hz: f64,
    /// A pose older than this is stale (ms).
    pose_timeout_ms: u64,
    /// An obstacle state older than this is ignored (ms).
    obstacle_timeout_ms: u64,
    /// Yaw set-point leash around the measured heading (rad).
    yaw_max_lead_rad: f64,
    /// The library's configuration (fuzzy ranges, PID gains, avoidance, tolerances).
    controller: ControllerConfig,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            pose_source: PoseSource::VoPose,
            rate_hz: 50.0,
            pose_timeout_ms: 200,
            obstacle_timeout_ms: 300,
            yaw_max_lead_rad: 0.5,
            controller: ControllerConfig::default(),
        }
    }
}

struct PoseSample {
    seq: u64,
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
    let mut vehicle_yaw: Option<f64> = None;
    let mut yaw = YawIntegrator::new(cfg.yaw_max_lead_rad);
    let mut paused: Option<Vec<Waypoint>> = None;
    let mut last_tick: Option<u64> = None;
    let mut seq = 0u64;

    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    node.run(&[&vo, &truth, &paths, &obstacles, &vehicle, &commands], Some(period), |event, _status| {
        let now = monotonic_ns();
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
                    poses.push(PoseSample { seq: p.stamp.seq, received_ns: now, pose });
                }
            }
            Event::Input(1) => {
                while let Some(t) = truth.recv()? {
                    if cfg.pose_source != PoseSource::SimTruth {
                        continue;
                    }
                    let a = t.attitude;
                    let pose = PoseEstimate { position: t.position, attitude: [a.roll, a.pitch, a.yaw], velocity: t.velocity, fresh: true };
                    poses.push(PoseSample { seq: t.stamp.seq, received_ns: now, pose });
                }
            }
            Event::Input(2) => {
                if let Some(p) = paths.latest()? {
                    tracing::info!("path {} ({}): {} waypoints", p.path_id, p.planner, p.waypoints.len());
                    let wps: Vec<Waypoint> = p.waypoints.iter().map(|w| Waypoint { x: w.x, y: w.y, z: w.z, psi: w.yaw }).collect();
                    paused = None;
                    ctl.set_path(wps);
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
                            if let Some(r) = paused.take() {
                                ctl.set_path(r);
                            }
                        }
                        MissionAction::Land | MissionAction::Abort => {
                            if c.action == MissionAction::Abort {
                                paused = None;
                            }
                            if let Some(p) = here {
                                let psi = p.attitude[2];
                                ctl.set_path(vec![Waypoint { x: p.position[0], y: p.position[1], z: p.position[2], psi }]);
                            }
                        }
                    }
                }
            }
            Event::Tick => {
                let dt = last_tick.map_or(1.0 / cfg.rate_hz, |t| (now.saturating_sub(t)) as f64 * 1e-9);
                last_tick = Some(now);
                let pose = poses.fresh(now, pose_timeout);
                let obstacle = last_obstacle.filter(|(t, _)| now.saturating_sub(*t) <= obstacle_timeout).map(|(_, o)| o);
                let cmd = ctl.step(&ControllerInputs { pose, obstacle, dt });
                let yaw_sp = match pose {
                    Some(p) => yaw.step(p.attitude[2], cmd.nav.yaw_rate, dt),
                    None => {
                        yaw.reset();
                        vehicle_yaw.or(poses.last.as_ref().map(|s| s.pose.attitude[2])).unwrap_or(0.0)
                    }
                };
                seq += 1;
                out.publish(&ControllerCommand {
                    stamp: Stamp { seq, stamp_ns: now },
                    source_seq: poses.last.as_ref().map_or(0, |s| s.seq),
                    nav: Nav { roll: cmd.nav.roll, pitch: cmd.nav.pitch, yaw: yaw_sp, climb_rate: cmd.nav.climb_rate },
                    mode: mode(cmd.mode),
                    waypoint_index: cmd.waypoint_index.map_or(0, |i| i as u32),
                })?;
            }
            _ => {}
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
        t.push(PoseSample { seq: 7, received_ns: 1_000, pose });
        assert!(t.fresh(1_000, 200_000_000).is_none());
        t.push(PoseSample { seq: 7, received_ns: 2_000, pose });
        assert!(t.fresh(2_000, 200_000_000).is_none());
        t.push(PoseSample { seq: 8, received_ns: 3_000, pose });
        assert!(t.fresh(3_000, 200_000_000).is_some());
        // Stale after the timeout.
        assert!(t.fresh(3_000 + 200_000_001, 200_000_000).is_none());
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
