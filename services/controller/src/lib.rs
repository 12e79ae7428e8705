//! vnav controller: waypoint tracking (Algorithms 5-6) with Mamdani fuzzy
//! control (Sec. 5.1.2, Tables 5.2-5.7) or a cascaded PID, and obstacle
//! avoidance (Algorithms 7-8, Sec. 5.3).
//!
//! Modules: [`fuzzy`] (engine), [`tables`] (the seed's rule tables and the
//! chosen membership ranges), [`waypoint`] (follower), [`avoidance`],
//! [`pid`], and [`Controller`], the step the service runs at 50 Hz.
//! [`yaw`]: the yaw-rate → yaw-angle set-point integrator the service uses,
//! because the bus's `Nav.yaw` is an angle. [`service`]: the `vnav-controller`
//! service between the bus and [`Controller`] (pose freshness, mission commands,
//! replanning, checkpoints), without I/O.
//!
//! Output [`Nav`] = Nav(φ, θ, ψ, ϑ) of Algorithm 5: **roll φ and pitch θ are
//! attitude set-points (rad, FRD: pitch − flies forward, roll + to the
//! right)**, **ψ is a yaw *rate* (rad/s, + clockwise seen from above)**,
//! because Algorithm 5 sets ψ ← 0 whenever it is not turning, which only
//! makes sense for a rate; **ϑ is the climb rate (m/s, + up = −ż)**, the
//! seed's "throttle +" = Upward. These are what MAVLink
//! SET_ATTITUDE_TARGET (with a thrust/climb mapping) or the AR.Drone-style
//! interface take.
//!
//! Decisions where the seed is silent or would misbehave:
//! - Start-up / restart: until a *fresh* pose arrives the controller commands
//!   Hover = Nav(0, 0, 0, 0). Every output goes through a slew-rate limiter
//!   starting from that hover output, so a restarted controller ramps from
//!   level instead of jumping to whatever the current error asks for. When
//!   the pose turns stale in flight it also falls back to Nav(0,0,0,0)
//!   (ramped) and clears integrators; when the pose is fresh again it holds
//!   the position it finds itself at (no jump back to an old hover point).
//! - With a fresh pose and no path, it holds the first fresh position (Hover
//!   mode of the position controller: distance to the hovering point).
//! - Algorithm 6's deadbanded errors ((ref ± toler) − curr) give the
//!   directions of Table 5.8, reported in [`Command::directions`]. The
//!   controllers act on the *raw* error to the waypoint centre, so the UAV
//!   aims at the centre (the ±5 cm z target needs it) while switching happens
//!   at the tolerance (early switching). Setting
//!   [`ControllerConfig::literal_axis_gating`] zeroes an axis whose banded
//!   error is 0, as Algorithm 5 literally does.
//! - The last waypoint is not switched away from: once reached (Eq. 5.7) and
//!   slower than `settle_speed`, the UAV holds its x-y and descends at
//!   `landing_speed` (slower below 0.5 m) until `landed_altitude`, then
//!   outputs Nav(0,0,0,0) with `landed = true` (mode Land).
//! - Hover on "very close" is an active zero-velocity hold (stability mode,
//!   Tables 5.4-5.5, or the PID velocity loop) rather than a bare
//!   Nav(0,0,0,0), so the UAV brakes instead of drifting. During a
//!   side-step "very close" does not stop the sideways motion (see
//!   [`avoidance`]); braking and side-stepping use the avoidance tilt and
//!   slew limits.
//! - "Cannot see": the horizontal error fed to the controller is clamped to
//!   `cannot_see_error_clamp_m`, which caps the approach speed.
//! - Altitude z in waypoints and pose is NED (down +); altitude = −z.

pub mod avoidance;
pub mod fuzzy;
pub mod pid;
pub mod service;
pub mod tables;
pub mod waypoint;
pub mod yaw;

use serde::{Deserialize, Serialize};

pub use avoidance::{AvoidanceConfig, FreeZones, HullBounds, Lateral, ObstacleState, Vertical};
pub use fuzzy::{FuzzyError, Label, Mamdani, Membership, Rule, Variable};
pub use pid::{CascadeConfig, CascadedPid, Pid, PidGains};
pub use tables::{FuzzyConfig, FuzzySystems};
pub use yaw::YawIntegrator;
pub use waypoint::{Direction, NavDirections, PoseError, Tolerance, Waypoint, WaypointFollower};

use avoidance::{AvoidStep, Avoidance};
use waypoint::{FollowerPose, FollowerState, to_local};

/// Pose estimate fed to the controller (VO or simulator truth).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseEstimate {
    /// NED metres.
    pub position: [f64; 3],
    /// Roll φ, pitch θ, yaw ψ (rad).
    pub attitude: [f64; 3],
    /// NED m/s.
    pub velocity: [f64; 3],
    /// False when the estimate is too old or the estimator is lost.
    pub fresh: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerInputs {
    pub pose: Option<PoseEstimate>,
    pub obstacle: Option<ObstacleState>,
    /// Seconds since the previous step; non-finite or ≤ 0 → `nominal_dt`,
    /// clamped to [1 ms, 0.2 s].
    pub dt: f64,
}

/// Nav(φ, θ, ψ, ϑ): see crate docs for units and signs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Nav {
    pub roll: f64,
    pub pitch: f64,
    pub yaw_rate: f64,
    pub climb_rate: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    Hover,
    Track,
    Avoid,
    Land,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Command {
    pub nav: Nav,
    pub mode: Mode,
    /// Index into the current (possibly detour-extended) waypoint list.
    pub waypoint_index: Option<usize>,
    pub directions: Option<NavDirections>,
    pub landed: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    #[default]
    Fuzzy,
    Pid,
}

/// Output slew limits (per second).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlewLimits {
    pub attitude_rad_s: f64,
    pub yaw_rate_rad_s2: f64,
    pub climb_m_s2: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    pub kind: ControllerKind,
    pub fuzzy: FuzzyConfig,
    pub pid: CascadeConfig,
    pub avoidance: AvoidanceConfig,
    pub tolerance: Tolerance,
    pub settle_speed: f64,
    pub landing_speed: f64,
    pub landed_altitude: f64,
    pub cannot_see_error_clamp_m: f64,
    /// Final clamp on |roll|, |pitch| (rad).
    pub max_tilt: f64,
    pub slew: SlewLimits,
    pub literal_axis_gating: bool,
    pub nominal_dt: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            kind: ControllerKind::Fuzzy,
            fuzzy: FuzzyConfig::default(),
            pid: CascadeConfig::default(),
            avoidance: AvoidanceConfig::default(),
            tolerance: Tolerance::default(),
            settle_speed: 0.1,
            landing_speed: 0.5,
            landed_altitude: 0.08,
            cannot_see_error_clamp_m: 0.4,
            max_tilt: 0.35,
            slew: SlewLimits { attitude_rad_s: 2.5, yaw_rate_rad_s2: 5.0, climb_m_s2: 3.0 },
            literal_axis_gating: false,
            nominal_dt: 0.02,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error(transparent)]
    Fuzzy(#[from] FuzzyError),
    #[error("bad controller configuration: {0}")]
    Config(String),
}

pub struct Controller {
    cfg: ControllerConfig,
    fuzzy: FuzzySystems,
    pid: CascadedPid,
    vel_loop: CascadedPid,
    avoid: Avoidance,
    follower: Option<WaypointFollower>,
    hover_point: Option<([f64; 3], f64)>,
    last: Nav,
    landed: bool,
    /// Tilt clamp and attitude slew of the current step: the general ones,
    /// or the avoidance ones while braking / side-stepping.
    tilt_now: (f64, f64),
    /// A path replanned round an obstacle just seen: braking to a stop first
    /// (seconds braked so far).
    brake_first: Option<f64>,
}

/// The longest brake before a replanned path (s): 2 m/s takes 0.5 s at the
/// avoidance's tilt.
const BRAKE_MAX_S: f64 = 1.0;

/// Heading-frame (forward, right) of an NED horizontal vector.
fn heading_frame(v: [f64; 3], yaw: f64) -> [f64; 2] {
    let (f, r) = to_local(v[0], v[1], -yaw);
    [f, r]
}

impl Controller {
    pub fn new(cfg: ControllerConfig) -> Result<Self, ControllerError> {
        let pos = |v: f64, what: &str| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(ControllerError::Config(format!("{what} must be > 0"))) }
        };
        pos(cfg.max_tilt, "max_tilt")?;
        pos(cfg.nominal_dt, "nominal_dt")?;
        pos(cfg.landing_speed, "landing_speed")?;
        pos(cfg.tolerance.radius_m, "tolerance.radius_m")?;
        pos(cfg.slew.attitude_rad_s, "slew.attitude_rad_s")?;
        pos(cfg.slew.yaw_rate_rad_s2, "slew.yaw_rate_rad_s2")?;
        pos(cfg.slew.climb_m_s2, "slew.climb_m_s2")?;
        pos(cfg.avoidance.assumed_range_m, "avoidance.assumed_range_m")?;
        pos(cfg.avoidance.camera.fx, "avoidance.camera.fx")?;
        pos(cfg.avoidance.camera.fy, "avoidance.camera.fy")?;
        pos(cfg.avoidance.max_tilt_rad, "avoidance.max_tilt_rad")?;
        pos(cfg.avoidance.slew_attitude_rad_s, "avoidance.slew_attitude_rad_s")?;
        let fuzzy = FuzzySystems::new(&cfg.fuzzy)?;
        Ok(Self {
            fuzzy,
            pid: CascadedPid::new(cfg.pid),
            avoid: Avoidance::new(cfg.avoidance),
            follower: None,
            hover_point: None,
            last: Nav::default(),
            landed: false,
            tilt_now: (cfg.max_tilt, cfg.slew.attitude_rad_s),
            brake_first: None,
            vel_loop: CascadedPid::new(CascadeConfig {
                max_tilt: cfg.avoidance.max_tilt_rad,
                velocity: cfg.avoidance.velocity,
                ..cfg.pid
            }),
            cfg,
        })
    }

    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// A new path (`planner/path`): tracking restarts at its first waypoint.
    pub fn set_path(&mut self, waypoints: Vec<Waypoint>) {
        self.avoid.cancel();
        self.brake_first = None;
        self.landed = false;
        self.follower = (!waypoints.is_empty())
            .then(|| WaypointFollower::new(waypoints, self.cfg.tolerance, self.cfg.settle_speed));
    }

    /// A path replanned round an obstacle the UAV is still flying towards
    /// (the planner's answer to a detection, Sec. 5.4): brake to a stop with
    /// the avoidance's hard limits first, then track it from waypoint 0.
    /// Tracking at once would fly the new path's first leg with the tracking
    /// gains from the approach speed, and the fuzzy position loop (Tables
    /// 5.6-5.7) takes ~0.5 m to take out 0.6 m/s: towards the obstacle.
    pub fn set_path_after_stop(&mut self, waypoints: Vec<Waypoint>) {
        self.set_path(waypoints);
        self.brake_first = self.follower.is_some().then_some(0.0);
    }

    /// Drop the path and hold position (mission pause).
    pub fn clear_path(&mut self) {
        self.avoid.cancel();
        self.brake_first = None;
        self.follower = None;
        self.hover_point = None;
    }

    pub fn follower(&self) -> Option<&WaypointFollower> {
        self.follower.as_ref()
    }

    pub fn step(&mut self, inp: &ControllerInputs) -> Command {
        let dt = if inp.dt.is_finite() && inp.dt > 0.0 { inp.dt } else { self.cfg.nominal_dt }.clamp(1e-3, 0.2);
        let pose = inp.pose.filter(|p| {
            p.fresh && p.position.iter().chain(&p.attitude).chain(&p.velocity).all(|v| v.is_finite())
        });
        let Some(pose) = pose else {
            // No fresh pose: open-loop hover.
            self.pid.reset();
            self.vel_loop.reset();
            self.hover_point = None;
            return self.finish(Nav::default(), Mode::Hover, None, None, dt);
        };
        if self.landed {
            return self.finish(Nav::default(), Mode::Land, None, None, dt);
        }
        let yaw = pose.attitude[2];
        let vel = heading_frame(pose.velocity, yaw);
        let obstacle = inp.obstacle.unwrap_or_default();
        let fpose = FollowerPose { position: pose.position, yaw };

        // Avoidance (Algorithms 7-8): a detection starts a side-step, later
        // frames refine it. "Very close" (Sec. 5.3) hovers, but a side-step
        // already under way goes on with zero forward speed: stopping the
        // sideways motion too would leave the UAV parked in front of the
        // obstacle, still drifting towards it.
        let tracking = self.follower.as_ref().is_some_and(|f| !f.is_landing());
        if let Some(elapsed) = self.brake_first.as_mut() {
            *elapsed += dt;
            let speed = pose.velocity[0].hypot(pose.velocity[1]);
            // Until stopped, or for at most BRAKE_MAX_S: braking holds a velocity, not a
            // position, so a noisy speed estimate that never reads "stopped" must not
            // leave the UAV drifting in front of the obstacle.
            if tracking && speed > self.cfg.settle_speed && *elapsed < BRAKE_MAX_S {
                // The stiff velocity loop, not the fuzzy stability tables: all the tilt
                // the avoidance may use, to stop where the detection was made.
                self.tilt_now = (self.cfg.avoidance.max_tilt_rad, self.cfg.avoidance.slew_attitude_rad_s);
                let (roll, pitch) = self.vel_loop.attitude_for_velocity([0.0, 0.0], vel, dt);
                let e = self.follower.as_ref().map(|f| waypoint::raw_error(&f.waypoints()[f.current_index()], &fpose));
                let climb_rate = e.map_or(0.0, |e| self.fuzzy.altitude.infer(&[e.z]).unwrap_or(0.0));
                return self.finish(Nav { roll, pitch, yaw_rate: 0.0, climb_rate }, Mode::Avoid, self.index(), None, dt);
            }
            self.brake_first = None;
            self.vel_loop.reset();
        }
        if tracking && obstacle.detected {
            if self.avoid.active().is_some() {
                self.avoid.refine(&obstacle, pose.position);
            } else if let Some(f) = self.follower.as_ref() {
                let next = f.waypoints()[f.current_index()];
                if self.avoid.start(&obstacle, pose.position, yaw, &next).is_none() {
                    let nav = self.hold_velocity([0.0, 0.0], &pose, vel, dt);
                    return self.finish(nav, Mode::Hover, self.index(), None, dt);
                }
            }
        }
        if obstacle.very_close && self.avoid.active().is_none() {
            let nav = self.hold_velocity([0.0, 0.0], &pose, vel, dt);
            return self.finish(nav, Mode::Hover, self.index(), None, dt);
        }
        if self.avoid.active().is_some() {
            let leg = self.follower.as_ref().and_then(|f| f.current_leg());
            match self.avoid.step(pose.position, dt, leg) {
                Some(AvoidStep::Manoeuvring(c)) => {
                    let frame = self.avoid.active().map_or(yaw, |m| m.frame_yaw);
                    // Manoeuvre frame → world → current heading frame.
                    let (s, co) = frame.sin_cos();
                    let world = [c.forward_speed * co - c.lateral_speed * s, c.forward_speed * s + c.lateral_speed * co, 0.0];
                    let v_set = heading_frame(world, yaw);
                    let mut nav = self.hold_velocity(v_set, &pose, vel, dt);
                    nav.climb_rate = c.climb_rate;
                    return self.finish(nav, Mode::Avoid, self.index(), None, dt);
                }
                Some(AvoidStep::Done { pass, rejoin }) => {
                    if let Some(f) = self.follower.as_mut() {
                        let mut wps = vec![pass];
                        wps.extend(rejoin);
                        f.insert_before_current(&wps);
                    }
                }
                Some(AvoidStep::TimedOut) | None => {
                    let nav = self.hold_velocity([0.0, 0.0], &pose, vel, dt);
                    return self.finish(nav, Mode::Hover, self.index(), None, dt);
                }
            }
        }

        // Waypoint tracking (Algorithm 5).
        let speed = pose.velocity[0].hypot(pose.velocity[1]);
        let out = self.follower.as_mut().and_then(|f| f.update(&fpose, speed));
        let Some(out) = out else {
            // No path: hold the first fresh position.
            let (hp, hyaw) = *self.hover_point.get_or_insert((pose.position, yaw));
            let e = waypoint::raw_error(&Waypoint { x: hp[0], y: hp[1], z: hp[2], psi: hyaw }, &fpose);
            let nav = self.position_control(e, None, &pose, vel, dt, obstacle.cannot_see);
            return self.finish(nav, Mode::Hover, None, None, dt);
        };
        match out.state {
            FollowerState::Tracking { index } => {
                let nav = self.position_control(out.error, Some(out.banded), &pose, vel, dt, obstacle.cannot_see);
                self.finish(nav, Mode::Track, Some(index), Some(out.directions), dt)
            }
            FollowerState::Landing => {
                let altitude = -pose.position[2];
                if altitude <= self.cfg.landed_altitude {
                    self.landed = true;
                    return self.finish(Nav::default(), Mode::Land, self.index(), None, dt);
                }
                let mut e = out.error;
                e.psi = 0.0;
                let mut nav = self.position_control(e, None, &pose, vel, dt, obstacle.cannot_see);
                nav.yaw_rate = 0.0;
                let v = if altitude < 0.5 { self.cfg.landing_speed.min(0.25) } else { self.cfg.landing_speed };
                nav.climb_rate = -v;
                self.finish(nav, Mode::Land, self.index(), Some(out.directions), dt)
            }
        }
    }

    fn index(&self) -> Option<usize> {
        self.follower.as_ref().map(|f| f.current_index())
    }

    /// Position mode: fuzzy Tables 5.2, 5.3, 5.6, 5.7 or the PID cascade.
    fn position_control(
        &mut self,
        mut e: PoseError,
        banded: Option<PoseError>,
        pose: &PoseEstimate,
        vel: [f64; 2],
        dt: f64,
        cannot_see: bool,
    ) -> Nav {
        if cannot_see {
            let h = e.x.hypot(e.y);
            let c = self.cfg.cannot_see_error_clamp_m;
            if h > c {
                e.x *= c / h;
                e.y *= c / h;
            }
        }
        let [roll, pitch, _] = pose.attitude;
        let mut nav = match self.cfg.kind {
            ControllerKind::Fuzzy => {
                let f = &self.fuzzy;
                Nav {
                    pitch: f.position_pitch.infer(&[pitch, vel[0], e.x]).unwrap_or(0.0),
                    roll: f.position_roll.infer(&[roll, vel[1], e.y]).unwrap_or(0.0),
                    climb_rate: f.altitude.infer(&[e.z]).unwrap_or(0.0),
                    yaw_rate: f.yaw.infer(&[e.psi]).unwrap_or(0.0),
                }
            }
            ControllerKind::Pid => {
                let (r, p) = self.pid.attitude([e.x, e.y], vel, dt);
                Nav { roll: r, pitch: p, climb_rate: self.pid.climb_rate(e.z, dt), yaw_rate: self.pid.yaw_rate(e.psi, dt) }
            }
        };
        if self.cfg.literal_axis_gating
            && let Some(b) = banded
        {
            // Algorithm 5: an axis inside its tolerance gets 0.
            if b.x == 0.0 {
                nav.pitch = 0.0;
            }
            if b.y == 0.0 {
                nav.roll = 0.0;
            }
            if b.z == 0.0 {
                nav.climb_rate = 0.0;
            }
            if b.psi == 0.0 {
                nav.yaw_rate = 0.0;
            }
        }
        nav
    }

    /// Velocity hold (heading-frame set-point): stability mode of the fuzzy
    /// controller (Tables 5.4-5.5) for zero, the PID velocity loop otherwise.
    fn hold_velocity(&mut self, v_set: [f64; 2], pose: &PoseEstimate, vel: [f64; 2], dt: f64) -> Nav {
        self.tilt_now = (self.cfg.avoidance.max_tilt_rad, self.cfg.avoidance.slew_attitude_rad_s);
        let [roll, pitch, _] = pose.attitude;
        let (r, p) = if self.cfg.kind == ControllerKind::Fuzzy && v_set == [0.0, 0.0] {
            (
                self.fuzzy.stability_roll.infer(&[roll, vel[1]]).unwrap_or(0.0),
                self.fuzzy.stability_pitch.infer(&[pitch, vel[0]]).unwrap_or(0.0),
            )
        } else {
            self.vel_loop.attitude_for_velocity(v_set, vel, dt)
        };
        Nav { roll: r, pitch: p, yaw_rate: 0.0, climb_rate: 0.0 }
    }

    /// Clamp and slew-limit from the previous output.
    fn finish(&mut self, want: Nav, mode: Mode, idx: Option<usize>, dirs: Option<NavDirections>, dt: f64) -> Command {
        let (t, slew_att) = std::mem::replace(&mut self.tilt_now, (self.cfg.max_tilt, self.cfg.slew.attitude_rad_s));
        let s = self.cfg.slew;
        let lim = |prev: f64, want: f64, rate: f64| {
            let want = if want.is_finite() { want } else { 0.0 };
            prev + (want - prev).clamp(-rate * dt, rate * dt)
        };
        let nav = Nav {
            roll: lim(self.last.roll, want.roll.clamp(-t, t), slew_att),
            pitch: lim(self.last.pitch, want.pitch.clamp(-t, t), slew_att),
            yaw_rate: lim(self.last.yaw_rate, want.yaw_rate, s.yaw_rate_rad_s2),
            climb_rate: lim(self.last.climb_rate, want.climb_rate, s.climb_m_s2),
        };
        self.last = nav;
        Command { nav, mode, waypoint_index: idx, directions: dirs, landed: self.landed }
    }
}

#[cfg(test)]
mod sim_tests;
