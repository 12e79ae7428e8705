//! The simulated autopilot: the internal control of Fig. 5.21 (roll, pitch, yaw and vertical
//! speed in, rotor speeds out) and, above it, the velocity and position loops and the flight modes
//! a PX4 autopilot offers through MAVLink (the MAVLink wire protocol itself lives elsewhere).
//!
//! Cascade (as PX4's multicopter controllers):
//! position P → velocity PID → acceleration → thrust vector (tilt-limited) → attitude setpoint +
//! collective thrust → attitude P on the quaternion error → body-rate PID → torque
//! τ = J α + ω × J ω (Eq. A.18 inverted) → inverse mixer (A.11/A.12) with saturation → ω_ss.
//! In vertical-speed attitude mode (Fig. 5.21) the thrust is m (g − a_z) / (cos φ cos θ), with a_z
//! from a vertical-speed PID.
//!
//! Decisions where the seed is silent (a user of a real PX4 would expect these):
//! * the autopilot uses the true state (an ideal estimator); sensor models are for consumers;
//! * arming is only accepted on the ground; disarming in the air only when forced;
//! * armed on the ground in Hold = "armed idle": motors at idle speed; auto-disarm after
//!   `idle_disarm_s` (PX4 COM_DISARM_PRFLT, 10 s) unless it takes off;
//! * takeoff climbs at `takeoff_speed` to the requested altitude above the arming point, then
//!   holds; land descends at `land_speed` holding x, y, and disarms `land_disarm_delay_s` after
//!   touchdown (PX4 COM_DISARM_LAND) and goes back to Hold;
//! * offboard needs a setpoint received within `offboard_timeout_s` (0.5 s: setpoints must stream
//!   at > 2 Hz) to be entered, and falls back to Hold (position hold where it is) when they stop;
//! * the mode is kept when disarmed (PX4 keeps the navigation mode independent of arming, so one
//!   can select OFFBOARD and then arm);
//! * when the motors saturate, roll/pitch keep priority: collective thrust is shifted, then yaw is
//!   reduced, as PX4's mixer does.

use crate::quad::{Mixer, QuadState, quaternion_from_euler};
use crate::vehicle::{GRAVITY, Vehicle, VehicleError};
use vnav_common::angle::wrap_pi;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Gains and limits. Rate and attitude gains are in bandwidth units (angular acceleration per rate
/// error, rate per angle error), so they suit any airframe whose inertia is known.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AutopilotConfig {
    /// Body-rate PID (roll, pitch, yaw): rad/s² per rad/s error (P), per rad (I), per rad/s² (D).
    pub rate_p: [f64; 3],
    pub rate_i: [f64; 3],
    pub rate_d: [f64; 3],
    /// Clamp of the rate integrator's contribution (rad/s²).
    pub rate_i_limit: f64,
    /// Attitude P: rad/s per rad of error (roll, pitch, yaw).
    pub angle_p: [f64; 3],
    /// Body-rate limits (rad/s).
    pub max_rate: [f64; 3],
    /// Velocity PID, horizontal and vertical: m/s² per m/s (P), per m (I), per m/s² (D).
    pub vel_p_xy: f64,
    pub vel_i_xy: f64,
    pub vel_d_xy: f64,
    pub vel_p_z: f64,
    pub vel_i_z: f64,
    pub vel_d_z: f64,
    /// Clamp of the velocity integrators' contribution (m/s²).
    pub vel_i_limit: f64,
    /// Position P: m/s per m.
    pub pos_p_xy: f64,
    pub pos_p_z: f64,
    /// Largest tilt of the thrust axis from vertical (rad).
    pub max_tilt: f64,
    /// Speed limits (m/s).
    pub max_speed_xy: f64,
    pub max_speed_up: f64,
    pub max_speed_down: f64,
    pub takeoff_speed: f64,
    pub land_speed: f64,
    /// A takeoff is complete when within this distance of its altitude (m).
    pub takeoff_tolerance: f64,
    /// Offboard setpoints older than this are lost (s).
    pub offboard_timeout_s: f64,
    /// Continuous ground contact that counts as landed (s).
    pub land_detect_s: f64,
    /// Disarm this long after landing in Land mode (s).
    pub land_disarm_delay_s: f64,
    /// Armed-idle time on the ground before auto-disarm (s); `None` = never.
    pub idle_disarm_s: Option<f64>,
}

impl Default for AutopilotConfig {
    fn default() -> Self {
        AutopilotConfig {
            rate_p: [20.0, 20.0, 10.0],
            rate_i: [10.0, 10.0, 4.0],
            rate_d: [0.3, 0.3, 0.0],
            rate_i_limit: 10.0,
            angle_p: [7.0, 7.0, 3.5],
            max_rate: [3.5, 3.5, 2.0],
            vel_p_xy: 2.5,
            vel_i_xy: 0.8,
            vel_d_xy: 0.05,
            vel_p_z: 4.0,
            vel_i_z: 2.0,
            vel_d_z: 0.0,
            vel_i_limit: 4.0,
            pos_p_xy: 1.0,
            pos_p_z: 1.2,
            max_tilt: 0.6,
            max_speed_xy: 5.0,
            max_speed_up: 2.0,
            max_speed_down: 1.5,
            takeoff_speed: 1.0,
            land_speed: 0.5,
            takeoff_tolerance: 0.1,
            offboard_timeout_s: 0.5,
            land_detect_s: 0.3,
            land_disarm_delay_s: 1.0,
            idle_disarm_s: Some(10.0),
        }
    }
}

impl AutopilotConfig {
    pub fn validate(&self) -> Result<(), AutopilotError> {
        let mut all: Vec<(&'static str, f64)> = vec![
            ("rate_i_limit", self.rate_i_limit),
            ("vel_p_xy", self.vel_p_xy),
            ("vel_p_z", self.vel_p_z),
            ("vel_i_limit", self.vel_i_limit),
            ("pos_p_xy", self.pos_p_xy),
            ("pos_p_z", self.pos_p_z),
            ("max_speed_xy", self.max_speed_xy),
            ("max_speed_up", self.max_speed_up),
            ("max_speed_down", self.max_speed_down),
            ("takeoff_speed", self.takeoff_speed),
            ("land_speed", self.land_speed),
            ("takeoff_tolerance", self.takeoff_tolerance),
            ("offboard_timeout_s", self.offboard_timeout_s),
        ];
        for i in 0..3 {
            all.push(("rate_p", self.rate_p[i]));
            all.push(("angle_p", self.angle_p[i]));
            all.push(("max_rate", self.max_rate[i]));
        }
        for (name, v) in all {
            if !(v.is_finite() && v > 0.0) {
                return Err(AutopilotError::BadConfig { name, value: v });
            }
        }
        let mut nonneg = vec![
            ("vel_i_xy", self.vel_i_xy),
            ("vel_d_xy", self.vel_d_xy),
            ("vel_i_z", self.vel_i_z),
            ("vel_d_z", self.vel_d_z),
            ("land_detect_s", self.land_detect_s),
            ("land_disarm_delay_s", self.land_disarm_delay_s),
            ("idle_disarm_s", self.idle_disarm_s.unwrap_or(0.0)),
        ];
        for i in 0..3 {
            nonneg.push(("rate_i", self.rate_i[i]));
            nonneg.push(("rate_d", self.rate_d[i]));
        }
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(AutopilotError::BadConfig { name, value: v });
            }
        }
        if !(self.max_tilt > 0.0 && self.max_tilt < 1.4) {
            return Err(AutopilotError::BadConfig {
                name: "max_tilt",
                value: self.max_tilt,
            });
        }
        Ok(())
    }
}

#[derive(Debug, Error, PartialEq)]
pub enum AutopilotError {
    #[error("autopilot parameter `{name}` = {value} is invalid")]
    BadConfig { name: &'static str, value: f64 },
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    #[error("not armed")]
    NotArmed,
    #[error("refused in the air (not landed)")]
    NotLanded,
    #[error("no offboard setpoint received in the last {0} s")]
    NoOffboardSetpoint(f64),
    #[error("setpoint field `{0}` is not a finite number")]
    BadSetpoint(&'static str),
    #[error("takeoff altitude {0} m is invalid (must be > 0 and finite)")]
    BadAltitude(f64),
}

/// What the user sees: PX4's navigation state merged with arming (the modes of the brief).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FlightMode {
    /// Motors off.
    Disarmed,
    /// Armed on the ground in Hold, motors at idle.
    Idle,
    Takeoff,
    Land,
    /// Position hold (PX4 AUTO.LOITER).
    Hold,
    OffboardAttitude,
    OffboardVelocity,
    OffboardPosition,
}

/// The selected navigation mode, independent of arming (for HEARTBEAT's custom mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum NavMode {
    Hold,
    Takeoff,
    Land,
    Offboard,
}

/// MAVLink's MAV_LANDED_STATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LandedState {
    OnGround,
    InAir,
    Takeoff,
    Landing,
}

/// Yaw part of a setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum YawTarget {
    /// Heading ψ (rad).
    Angle(f64),
    /// Yaw rate ψ̇ (rad/s); `Rate(0.0)` keeps the current heading free.
    Rate(f64),
}

/// Vertical part of an attitude setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum VerticalTarget {
    /// Vertical speed ϑ in NED (m/s, positive down), as the seed's controller commands (Fig. 5.21).
    Speed(f64),
    /// Collective thrust as a fraction of the maximum, 0..1 (MAVLink SET_ATTITUDE_TARGET thrust).
    Thrust(f64),
}

/// Fig. 5.21's inputs: roll, pitch, yaw and vertical speed (or thrust).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AttitudeSetpoint {
    pub roll: f64,
    pub pitch: f64,
    pub yaw: YawTarget,
    pub vertical: VerticalTarget,
}

/// SET_POSITION_TARGET_LOCAL_NED: per axis (x, y, z in NED) a position, a velocity, or both (the
/// velocity is then a feed-forward). An axis with neither is held at zero velocity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PositionTarget {
    pub position: [Option<f64>; 3],
    pub velocity: [Option<f64>; 3],
    pub yaw: YawTarget,
}

impl PositionTarget {
    pub fn position(p: Vector3<f64>, yaw: f64) -> Self {
        PositionTarget {
            position: [Some(p.x), Some(p.y), Some(p.z)],
            velocity: [None; 3],
            yaw: YawTarget::Angle(yaw),
        }
    }
    pub fn velocity(v: Vector3<f64>, yaw: YawTarget) -> Self {
        PositionTarget {
            position: [None; 3],
            velocity: [Some(v.x), Some(v.y), Some(v.z)],
            yaw,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum OffboardSetpoint {
    Attitude(AttitudeSetpoint),
    Local(PositionTarget),
}

/// Things worth a STATUSTEXT.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum AutopilotEvent {
    Armed,
    Disarmed,
    TakeoffComplete,
    Landed,
    OffboardLost,
    AutoDisarmIdle,
}

/// Rotor speed commands ω_ss (rad/s), motors 1-4 (numbering in `quad`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MotorCommand {
    pub omega: [f64; 4],
}

/// The loops' current targets, for telemetry (ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED).
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    pub position: Option<Vector3<f64>>,
    pub velocity: Option<Vector3<f64>>,
    pub attitude: UnitQuaternion<f64>,
    pub rates: Vector3<f64>,
    /// Collective thrust (N).
    pub thrust: f64,
}

#[derive(Debug, Clone, Default, PartialEq)]
struct Pid {
    /// Integration band (0 = unlimited).
    band: f64,
    integral: f64,
    prev_error: Option<f64>,
}

impl Pid {
    /// PID with clamped integrator. The integrator only runs on small errors (|e| ≤ `i_band`):
    /// it is there for steady disturbances, and loading it in transients would leave a slow
    /// overshoot tail behind every manoeuvre (conditional integration).
    /// `k` = (K_p, K_i, K_d).
    fn step(&mut self, e: f64, k: [f64; 3], limit: f64, dt: f64, integrate: bool) -> f64 {
        let [kp, ki, kd] = k;
        if integrate && ki > 0.0 && e.abs() <= self.i_band() {
            self.integral = (self.integral + e * dt).clamp(-limit / ki, limit / ki);
        }
        let d = self.prev_error.map_or(0.0, |p| (e - p) / dt);
        self.prev_error = Some(e);
        kp * e + ki * self.integral + kd * d
    }
    fn reset(&mut self) {
        let band = self.band;
        *self = Pid {
            band,
            ..Pid::default()
        };
    }
    fn with_band(band: f64) -> Self {
        Pid {
            band,
            ..Pid::default()
        }
    }
    fn i_band(&self) -> f64 {
        if self.band > 0.0 {
            self.band
        } else {
            f64::INFINITY
        }
    }
}

/// The autopilot state machine. Drive it with [`Autopilot::step`] at the physics rate.
#[derive(Debug, Clone)]
pub struct Autopilot {
    cfg: AutopilotConfig,
    mixer: Mixer,
    mass: f64,
    inertia: Matrix3<f64>,
    c_t: f64,
    omega_idle: f64,
    omega_max: f64,
    armed: bool,
    nav: NavMode,
    landed: bool,
    ground_since: Option<u64>,
    idle_since: Option<u64>,
    landed_since: Option<u64>,
    now_ns: u64,
    position: Vector3<f64>,
    yaw: f64,
    home: Vector3<f64>,
    hold_target: Option<(Vector3<f64>, f64)>,
    takeoff_altitude: f64,
    takeoff_target: Option<(Vector3<f64>, f64)>,
    land_target: Option<(Vector3<f64>, f64)>,
    offboard: Option<(OffboardSetpoint, u64)>,
    yaw_sp: Option<f64>,
    rate_pid: [Pid; 3],
    vel_pid: [Pid; 3],
    targets: Targets,
    /// Last cycle's saturation (roll/pitch torque scaled, yaw torque cut, tilt limited): the
    /// matching integrators are frozen (anti-windup, as PX4).
    sat_rp: bool,
    sat_yaw: bool,
    sat_tilt: bool,
    events: Vec<AutopilotEvent>,
    last: MotorCommand,
}

impl Autopilot {
    pub fn new(vehicle: &Vehicle, cfg: AutopilotConfig) -> Result<Self, AutopilotError> {
        vehicle.validate()?;
        cfg.validate()?;
        Ok(Autopilot {
            mixer: Mixer::for_vehicle(vehicle)?,
            mass: vehicle.mass,
            inertia: Matrix3::from_diagonal(&Vector3::from(vehicle.inertia)),
            c_t: vehicle.rotor.c_t,
            omega_idle: vehicle.motor.omega_idle,
            omega_max: vehicle.motor.omega_max,
            cfg,
            armed: false,
            nav: NavMode::Hold,
            landed: true,
            ground_since: None,
            idle_since: None,
            landed_since: None,
            now_ns: 0,
            position: Vector3::zeros(),
            yaw: 0.0,
            home: Vector3::zeros(),
            hold_target: None,
            takeoff_altitude: 0.0,
            takeoff_target: None,
            land_target: None,
            offboard: None,
            yaw_sp: None,
            rate_pid: [
                Pid::with_band(0.3),
                Pid::with_band(0.3),
                Pid::with_band(0.3),
            ],
            vel_pid: Default::default(),
            targets: Targets {
                position: None,
                velocity: None,
                attitude: UnitQuaternion::identity(),
                rates: Vector3::zeros(),
                thrust: 0.0,
            },
            sat_rp: false,
            sat_yaw: false,
            sat_tilt: false,
            events: Vec::new(),
            last: MotorCommand::default(),
        })
    }

    pub fn config(&self) -> &AutopilotConfig {
        &self.cfg
    }

    pub fn is_armed(&self) -> bool {
        self.armed
    }

    /// Land detector output.
    pub fn is_landed(&self) -> bool {
        self.landed
    }

    pub fn nav_mode(&self) -> NavMode {
        self.nav
    }

    pub fn flight_mode(&self) -> FlightMode {
        if !self.armed {
            return FlightMode::Disarmed;
        }
        match self.nav {
            NavMode::Hold if self.landed => FlightMode::Idle,
            NavMode::Hold => FlightMode::Hold,
            NavMode::Takeoff => FlightMode::Takeoff,
            NavMode::Land => FlightMode::Land,
            NavMode::Offboard => match self.offboard {
                Some((OffboardSetpoint::Attitude(_), _)) => FlightMode::OffboardAttitude,
                Some((OffboardSetpoint::Local(t), _)) if t.position.iter().any(Option::is_some) => {
                    FlightMode::OffboardPosition
                }
                _ => FlightMode::OffboardVelocity,
            },
        }
    }

    pub fn landed_state(&self) -> LandedState {
        match (self.landed, self.armed, self.nav) {
            (true, _, _) => LandedState::OnGround,
            (false, true, NavMode::Takeoff) => LandedState::Takeoff,
            (false, true, NavMode::Land) => LandedState::Landing,
            _ => LandedState::InAir,
        }
    }

    /// The arming point: takeoff altitudes are relative to it.
    pub fn home(&self) -> Vector3<f64> {
        self.home
    }

    pub fn targets(&self) -> &Targets {
        &self.targets
    }

    /// Events since the last call.
    pub fn take_events(&mut self) -> Vec<AutopilotEvent> {
        std::mem::take(&mut self.events)
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM (arm). Only on the ground.
    pub fn arm(&mut self) -> Result<(), AutopilotError> {
        if self.armed {
            return Ok(());
        }
        if !self.landed {
            return Err(AutopilotError::NotLanded);
        }
        self.armed = true;
        self.home = self.position;
        self.idle_since = None;
        self.reset_loops();
        self.events.push(AutopilotEvent::Armed);
        Ok(())
    }

    /// Spawn already flying (scenarios that start in the air): armed, holding `position` and
    /// `yaw`; `home` is the ground point takeoff altitudes refer to.
    pub fn start_in_flight(&mut self, position: Vector3<f64>, yaw: f64, home: Vector3<f64>) {
        self.armed = true;
        self.landed = false;
        self.nav = NavMode::Hold;
        self.hold_target = Some((position, yaw));
        self.position = position;
        self.yaw = yaw;
        self.home = home;
        self.reset_loops();
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM (disarm). In the air only with `force` (PX4's 21196).
    pub fn disarm(&mut self, force: bool) -> Result<(), AutopilotError> {
        if !self.armed {
            return Ok(());
        }
        if !self.landed && !force {
            return Err(AutopilotError::NotLanded);
        }
        self.do_disarm(AutopilotEvent::Disarmed);
        Ok(())
    }

    /// MAV_CMD_NAV_TAKEOFF: climb to `altitude` m above the arming point, then hold.
    pub fn takeoff(&mut self, altitude: f64) -> Result<(), AutopilotError> {
        if !(altitude.is_finite() && altitude > 0.0) {
            return Err(AutopilotError::BadAltitude(altitude));
        }
        if !self.armed {
            return Err(AutopilotError::NotArmed);
        }
        self.nav = NavMode::Takeoff;
        self.takeoff_altitude = altitude;
        self.takeoff_target = None;
        Ok(())
    }

    /// MAV_CMD_NAV_LAND: descend where it is, disarm on touchdown.
    pub fn land(&mut self) {
        self.nav = NavMode::Land;
        self.land_target = None;
    }

    /// AUTO.LOITER: hold the current position.
    pub fn hold(&mut self) {
        self.nav = NavMode::Hold;
        self.hold_target = None;
    }

    /// Store an offboard setpoint (SET_ATTITUDE_TARGET / SET_POSITION_TARGET_LOCAL_NED).
    /// Streaming these keeps offboard alive.
    pub fn set_offboard_setpoint(
        &mut self,
        sp: OffboardSetpoint,
        now_ns: u64,
    ) -> Result<(), AutopilotError> {
        check_setpoint(&sp)?;
        if !matches!(self.offboard, Some((old, _)) if same_yaw(&old, &sp)) {
            self.yaw_sp = None;
        }
        self.offboard = Some((sp, now_ns));
        Ok(())
    }

    /// MAV_CMD_DO_SET_MODE OFFBOARD: accepted only while setpoints stream.
    pub fn enter_offboard(&mut self, now_ns: u64) -> Result<(), AutopilotError> {
        match self.offboard {
            Some((_, t)) if !self.stale(t, now_ns) => {
                self.nav = NavMode::Offboard;
                Ok(())
            }
            _ => Err(AutopilotError::NoOffboardSetpoint(
                self.cfg.offboard_timeout_s,
            )),
        }
    }

    fn stale(&self, stamp: u64, now_ns: u64) -> bool {
        now_ns.saturating_sub(stamp) as f64 * 1e-9 > self.cfg.offboard_timeout_s
    }

    fn do_disarm(&mut self, why: AutopilotEvent) {
        self.armed = false;
        self.reset_loops();
        self.events.push(why);
    }

    fn reset_loops(&mut self) {
        self.rate_pid.iter_mut().for_each(Pid::reset);
        self.vel_pid.iter_mut().for_each(Pid::reset);
    }

    /// Run the autopilot for one control period ending at `now_ns`. Returns the rotor speed
    /// commands. A non-positive or non-finite `dt` repeats the last command.
    pub fn step(&mut self, now_ns: u64, dt: f64, s: &QuadState) -> MotorCommand {
        if !(dt.is_finite() && dt > 0.0) {
            return self.last;
        }
        self.now_ns = now_ns;
        self.position = s.position;
        self.yaw = s.euler().z;
        self.detect_landing(s, now_ns);

        // Offboard loss → Hold (PX4 COM_OF_LOSS_T with the Hold action).
        if self.nav == NavMode::Offboard
            && let Some((_, t)) = self.offboard
            && self.stale(t, now_ns)
        {
            self.hold();
            self.events.push(AutopilotEvent::OffboardLost);
        }
        if self.armed && self.landed && self.nav == NavMode::Hold {
            let since = *self.idle_since.get_or_insert(now_ns);
            if let Some(limit) = self.cfg.idle_disarm_s
                && now_ns.saturating_sub(since) as f64 * 1e-9 >= limit
            {
                self.do_disarm(AutopilotEvent::AutoDisarmIdle);
            }
        } else {
            self.idle_since = None;
        }
        if self.armed && self.nav == NavMode::Land && self.landed {
            let since = *self.landed_since.get_or_insert(now_ns);
            if now_ns.saturating_sub(since) as f64 * 1e-9 >= self.cfg.land_disarm_delay_s {
                self.do_disarm(AutopilotEvent::Landed);
                self.nav = NavMode::Hold;
                self.hold_target = None;
            }
        } else {
            self.landed_since = None;
        }

        let cmd = if !self.armed {
            self.reset_loops();
            MotorCommand { omega: [0.0; 4] }
        } else if self.landed && matches!(self.nav, NavMode::Hold | NavMode::Land) {
            self.reset_loops();
            MotorCommand {
                omega: [self.omega_idle; 4],
            }
        } else {
            self.fly(dt, s)
        };
        self.last = cmd;
        cmd
    }

    fn detect_landing(&mut self, s: &QuadState, now_ns: u64) {
        if s.on_ground {
            let since = *self.ground_since.get_or_insert(now_ns);
            if now_ns.saturating_sub(since) as f64 * 1e-9 >= self.cfg.land_detect_s {
                self.landed = true;
            }
        } else {
            self.ground_since = None;
            self.landed = false;
        }
    }

    fn fly(&mut self, dt: f64, s: &QuadState) -> MotorCommand {
        let v = s.velocity_ned();
        let yaw_now = self.yaw;
        let (thrust, q_sp, yaw_rate_ff) = match self.nav {
            NavMode::Hold => {
                let (p, yaw) = *self.hold_target.get_or_insert((s.position, yaw_now));
                let vsp = self.position_to_velocity(
                    [Some(p.x), Some(p.y), Some(p.z)],
                    [None; 3],
                    s,
                    None,
                );
                self.targets.position = Some(p);
                let (t, q) = self.velocity_control(vsp, yaw, dt, s);
                (t, q, 0.0)
            }
            NavMode::Takeoff => {
                let alt = self.takeoff_altitude;
                let home_z = self.home.z;
                let (p, yaw) = *self.takeoff_target.get_or_insert((
                    Vector3::new(s.position.x, s.position.y, home_z - alt),
                    yaw_now,
                ));
                if (s.position.z - p.z).abs() < self.cfg.takeoff_tolerance {
                    self.nav = NavMode::Hold;
                    self.hold_target = Some((p, yaw));
                    self.events.push(AutopilotEvent::TakeoffComplete);
                }
                let limit = Some(self.cfg.takeoff_speed);
                let vsp = self.position_to_velocity(
                    [Some(p.x), Some(p.y), Some(p.z)],
                    [None; 3],
                    s,
                    limit,
                );
                self.targets.position = Some(p);
                let (t, q) = self.velocity_control(vsp, yaw, dt, s);
                (t, q, 0.0)
            }
            NavMode::Land => {
                let (p, yaw) = *self.land_target.get_or_insert((s.position, yaw_now));
                let vsp = self.position_to_velocity(
                    [Some(p.x), Some(p.y), None],
                    [None, None, Some(self.cfg.land_speed)],
                    s,
                    None,
                );
                self.targets.position = Some(p);
                let (t, q) = self.velocity_control(vsp, yaw, dt, s);
                (t, q, 0.0)
            }
            NavMode::Offboard => match self.offboard {
                Some((OffboardSetpoint::Attitude(a), _)) => {
                    self.targets.position = None;
                    self.targets.velocity = None;
                    let (yaw, ff) = self.yaw_target(a.yaw, yaw_now, dt);
                    let tilt = self.cfg.max_tilt;
                    let q_sp = quaternion_from_euler(
                        a.roll.clamp(-tilt, tilt),
                        a.pitch.clamp(-tilt, tilt),
                        yaw,
                    );
                    let thrust = match a.vertical {
                        VerticalTarget::Thrust(f) => f.clamp(0.0, 1.0) * self.max_thrust(),
                        VerticalTarget::Speed(vz) => {
                            let vz = vz.clamp(-self.cfg.max_speed_up, self.cfg.max_speed_down);
                            self.targets.velocity = Some(Vector3::new(f64::NAN, f64::NAN, vz));
                            let c = &self.cfg;
                            let az = self.vel_pid[2].step(
                                vz - v.z,
                                [c.vel_p_z, c.vel_i_z, c.vel_d_z],
                                c.vel_i_limit,
                                dt,
                                true,
                            );
                            // T cos φ cos θ = m (g − a_z): hold the vertical component under tilt.
                            let tilt_cos = (s.attitude * Vector3::z()).z.max(0.5);
                            (self.mass * (GRAVITY - az) / tilt_cos).max(0.0)
                        }
                    };
                    (thrust, q_sp, ff)
                }
                Some((OffboardSetpoint::Local(t), _)) => {
                    let (yaw, ff) = self.yaw_target(t.yaw, yaw_now, dt);
                    let vsp = self.position_to_velocity(t.position, t.velocity, s, None);
                    let p = t.position;
                    self.targets.position = if p.iter().any(Option::is_some) {
                        Some(Vector3::new(
                            p[0].unwrap_or(f64::NAN),
                            p[1].unwrap_or(f64::NAN),
                            p[2].unwrap_or(f64::NAN),
                        ))
                    } else {
                        None
                    };
                    let (th, q) = self.velocity_control(vsp, yaw, dt, s);
                    (th, q, ff)
                }
                None => {
                    // Cannot happen (entering offboard needs a setpoint); hold to be safe.
                    self.hold();
                    let (th, q) = self.velocity_control(Vector3::zeros(), yaw_now, dt, s);
                    (th, q, 0.0)
                }
            },
        };
        let rates_sp = self.attitude_control(&q_sp, yaw_rate_ff, s);
        let torque = self.rate_control(&rates_sp, dt, s);
        self.targets.attitude = q_sp;
        self.targets.rates = rates_sp;
        self.targets.thrust = thrust;
        let a = allocate_saturated(
            &self.mixer,
            thrust,
            &torque,
            self.omega_idle,
            self.omega_max,
        );
        self.sat_rp = a.roll_pitch_saturated;
        self.sat_yaw = a.yaw_saturated;
        MotorCommand { omega: a.omega }
    }

    /// Heading setpoint and yaw-rate feed-forward. A rate target integrates a heading so the
    /// attitude loop tracks it without drift.
    fn yaw_target(&mut self, y: YawTarget, yaw_now: f64, dt: f64) -> (f64, f64) {
        match y {
            YawTarget::Angle(a) => {
                self.yaw_sp = None;
                (a, 0.0)
            }
            YawTarget::Rate(r) => {
                let r = r.clamp(-self.cfg.max_rate[2], self.cfg.max_rate[2]);
                let yaw = self.yaw_sp.get_or_insert(yaw_now);
                *yaw = wrap_pi(*yaw + r * dt);
                // Do not let the integrated heading run away from the vehicle.
                let err = wrap_pi(*yaw - yaw_now);
                if err.abs() > 0.5 {
                    *yaw = wrap_pi(yaw_now + 0.5 * err.signum());
                }
                (*yaw, r)
            }
        }
    }

    fn max_thrust(&self) -> f64 {
        4.0 * self.c_t * self.omega_max * self.omega_max
    }

    /// Position P per axis with velocity feed-forward, speed-limited. `up_limit` overrides the
    /// climb-rate limit (takeoff).
    fn position_to_velocity(
        &mut self,
        p: [Option<f64>; 3],
        v: [Option<f64>; 3],
        s: &QuadState,
        up_limit: Option<f64>,
    ) -> Vector3<f64> {
        let gains = [self.cfg.pos_p_xy, self.cfg.pos_p_xy, self.cfg.pos_p_z];
        let mut out = Vector3::zeros();
        for i in 0..3 {
            let ff = v[i].unwrap_or(0.0);
            out[i] = match p[i] {
                Some(target) => gains[i] * (target - s.position[i]) + ff,
                None => ff,
            };
        }
        let xy = out.xy().norm();
        if xy > self.cfg.max_speed_xy {
            let k = self.cfg.max_speed_xy / xy;
            out.x *= k;
            out.y *= k;
        }
        out.z = out.z.clamp(
            -up_limit.unwrap_or(self.cfg.max_speed_up),
            self.cfg.max_speed_down,
        );
        out
    }

    /// Velocity PID → acceleration → thrust vector → (collective thrust, attitude setpoint).
    fn velocity_control(
        &mut self,
        vsp: Vector3<f64>,
        yaw: f64,
        dt: f64,
        s: &QuadState,
    ) -> (f64, UnitQuaternion<f64>) {
        self.targets.velocity = Some(vsp);
        let v = s.velocity_ned();
        let c = self.cfg.clone();
        // Ground friction holds the craft: do not wind the horizontal integrators up on the ground.
        let airborne = !s.on_ground && !self.sat_tilt;
        let ax = self.vel_pid[0].step(
            vsp.x - v.x,
            [c.vel_p_xy, c.vel_i_xy, c.vel_d_xy],
            c.vel_i_limit,
            dt,
            airborne,
        );
        let ay = self.vel_pid[1].step(
            vsp.y - v.y,
            [c.vel_p_xy, c.vel_i_xy, c.vel_d_xy],
            c.vel_i_limit,
            dt,
            airborne,
        );
        let az = self.vel_pid[2].step(
            vsp.z - v.z,
            [c.vel_p_z, c.vel_i_z, c.vel_d_z],
            c.vel_i_limit,
            dt,
            true,
        );
        // F = m (a − g), g = (0, 0, g) in NED; the body z axis must point along −F.
        let mut f = self.mass * (Vector3::new(ax, ay, az) - Vector3::new(0.0, 0.0, GRAVITY));
        let min_up = 0.1 * self.mass * GRAVITY;
        if f.z > -min_up {
            f.z = -min_up;
        }
        let horiz = f.xy().norm();
        let max_horiz = -f.z * c.max_tilt.tan();
        self.sat_tilt = horiz > max_horiz;
        if horiz > max_horiz {
            f.x *= max_horiz / horiz;
            f.y *= max_horiz / horiz;
        }
        let z_b = -f.normalize();
        let q_sp = attitude_from_thrust_axis(&z_b, yaw);
        // Collective thrust: the wanted force projected on the current thrust axis (PX4).
        let z_now = s.attitude * Vector3::z();
        let thrust = (-f.dot(&z_now)).max(0.0);
        (thrust, q_sp)
    }

    /// Attitude P on the quaternion error, plus a yaw-rate feed-forward about world z.
    fn attitude_control(
        &self,
        q_sp: &UnitQuaternion<f64>,
        yaw_rate_ff: f64,
        s: &QuadState,
    ) -> Vector3<f64> {
        let mut qe = (s.attitude.inverse() * q_sp).into_inner();
        if qe.w < 0.0 {
            qe = -qe;
        }
        let e = 2.0 * Vector3::new(qe.i, qe.j, qe.k);
        let ff = s
            .attitude
            .inverse_transform_vector(&Vector3::new(0.0, 0.0, yaw_rate_ff));
        let mut r = Vector3::zeros();
        for i in 0..3 {
            r[i] = (self.cfg.angle_p[i] * e[i] + ff[i])
                .clamp(-self.cfg.max_rate[i], self.cfg.max_rate[i]);
        }
        r
    }

    /// Body-rate PID → angular acceleration α → torque J α + ω × J ω (Eq. A.18 solved for M).
    fn rate_control(&mut self, rates_sp: &Vector3<f64>, dt: f64, s: &QuadState) -> Vector3<f64> {
        let c = &self.cfg;
        let mut alpha = Vector3::zeros();
        for i in 0..3 {
            let saturated = if i == 2 { self.sat_yaw } else { self.sat_rp };
            let integrate = !s.on_ground && !saturated;
            alpha[i] = self.rate_pid[i].step(
                rates_sp[i] - s.rates[i],
                [c.rate_p[i], c.rate_i[i], c.rate_d[i]],
                c.rate_i_limit,
                dt,
                integrate,
            );
        }
        self.inertia * alpha + s.rates.cross(&(self.inertia * s.rates))
    }
}

/// Result of [`allocate_saturated`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Rotor speeds (rad/s).
    pub omega: [f64; 4],
    /// Roll/pitch torque had to be scaled down.
    pub roll_pitch_saturated: bool,
    /// Yaw torque had to be reduced.
    pub yaw_saturated: bool,
}

/// Inverse mixer (A.11/A.12) with saturation: thrust and roll/pitch first (collective thrust
/// shifted to make room, roll/pitch scaled only if they cannot fit at all), yaw with what is
/// left; squared speeds kept in [ω_min², ω_max²].
pub fn allocate_saturated(
    mixer: &Mixer,
    thrust: f64,
    torque: &Vector3<f64>,
    omega_min: f64,
    omega_max: f64,
) -> Allocation {
    let (lo, hi) = (omega_min * omega_min, omega_max * omega_max);
    let inv = mixer.inverse_matrix();
    let c_t = mixer.matrix()[(0, 0)];
    let thrust = if thrust.is_finite() {
        thrust.clamp(4.0 * c_t * lo, 4.0 * c_t * hi)
    } else {
        4.0 * c_t * lo
    };
    let u_t: Vector4<f64> = inv.column(0) * thrust;
    let mut u_rp: Vector4<f64> =
        inv.column(1) * finite(torque.x) + inv.column(2) * finite(torque.y);
    let u_y: Vector4<f64> = inv.column(3) * finite(torque.z);
    let span = u_rp.max() - u_rp.min();
    let roll_pitch_saturated = span > hi - lo;
    if roll_pitch_saturated {
        u_rp *= (hi - lo) / span;
    }
    let mut u = u_t + u_rp;
    if u.max() > hi {
        u.add_scalar_mut(hi - u.max());
    } else if u.min() < lo {
        u.add_scalar_mut(lo - u.min());
    }
    let mut k = 1.0f64;
    for i in 0..4 {
        if u_y[i] > 0.0 {
            k = k.min((hi - u[i]) / u_y[i]);
        } else if u_y[i] < 0.0 {
            k = k.min((lo - u[i]) / u_y[i]);
        }
    }
    let k = k.max(0.0);
    u += u_y * k;
    let mut omega = [0.0; 4];
    for i in 0..4 {
        omega[i] = u[i].clamp(lo, hi).sqrt();
    }
    Allocation {
        omega,
        roll_pitch_saturated,
        yaw_saturated: k < 1.0,
    }
}

fn finite(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

/// Attitude whose body z axis is `z_b` (unit, NED) and whose heading is `yaw`.
fn attitude_from_thrust_axis(z_b: &Vector3<f64>, yaw: f64) -> UnitQuaternion<f64> {
    let x_c = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let y_b = z_b.cross(&x_c);
    let y_b = if y_b.norm() < 1e-6 {
        Vector3::new(-yaw.sin(), yaw.cos(), 0.0)
    } else {
        y_b.normalize()
    };
    let x_b = y_b.cross(z_b);
    let r = Matrix3::from_columns(&[x_b, y_b, *z_b]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

fn same_yaw(a: &OffboardSetpoint, b: &OffboardSetpoint) -> bool {
    let y = |s: &OffboardSetpoint| match s {
        OffboardSetpoint::Attitude(a) => a.yaw,
        OffboardSetpoint::Local(t) => t.yaw,
    };
    matches!((y(a), y(b)), (YawTarget::Rate(_), YawTarget::Rate(_)))
}

fn check_setpoint(sp: &OffboardSetpoint) -> Result<(), AutopilotError> {
    let ok = |x: f64, name: &'static str| {
        if x.is_finite() {
            Ok(())
        } else {
            Err(AutopilotError::BadSetpoint(name))
        }
    };
    let yaw = |y: YawTarget| match y {
        YawTarget::Angle(a) => ok(a, "yaw"),
        YawTarget::Rate(r) => ok(r, "yaw_rate"),
    };
    match sp {
        OffboardSetpoint::Attitude(a) => {
            ok(a.roll, "roll")?;
            ok(a.pitch, "pitch")?;
            yaw(a.yaw)?;
            match a.vertical {
                VerticalTarget::Speed(v) => ok(v, "vertical_speed"),
                VerticalTarget::Thrust(t) => ok(t, "thrust"),
            }
        }
        OffboardSetpoint::Local(t) => {
            for (i, p) in t.position.iter().enumerate() {
                if let Some(p) = p {
                    ok(*p, ["x", "y", "z"][i])?;
                }
            }
            for (i, v) in t.velocity.iter().enumerate() {
                if let Some(v) = v {
                    ok(*v, ["vx", "vy", "vz"][i])?;
                }
            }
            yaw(t.yaw)
        }
    }
}
