//! The simulator loop: autopilot → motors → Appendix A physics (RK4) → sensors, on a simulated
//! clock in ns. No I/O and no wall clock: lock-step or real-time pacing is the caller's choice.

use crate::autopilot::{Autopilot, AutopilotConfig, AutopilotError, MotorCommand};
use crate::quad::{QuadModel, QuadState};
use crate::sensors::{SensorConfig, SensorError, SensorReadings, SensorSuite};
use crate::vehicle::{GRAVITY, Vehicle, VehicleError};
use crate::wind::{Wind, WindConfig};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Simulation settings (TOML-loadable; every field has a default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Physics (and autopilot) step (s). At most 2 ms (≥ 500 Hz).
    pub dt: f64,
    /// The ground plane's z in NED (m).
    pub ground_z: f64,
    /// Start position, NED (m). On or below the ground: resting on it, disarmed. Above the
    /// ground: spawned armed and hovering in Hold.
    pub start_position: [f64; 3],
    /// Start heading ψ (rad).
    pub start_yaw: f64,
    pub wind: WindConfig,
    pub sensors: SensorConfig,
    pub autopilot: AutopilotConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt: 0.002,
            ground_z: 0.0,
            start_position: [0.0; 3],
            start_yaw: 0.0,
            wind: WindConfig::default(),
            sensors: SensorConfig::default(),
            autopilot: AutopilotConfig::default(),
        }
    }
}

impl SimConfig {
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        toml::from_str(text).map_err(|e| SimError::Toml(e.to_string()))
    }
}

#[derive(Debug, Error, PartialEq)]
pub enum SimError {
    #[error("simulation config does not parse: {0}")]
    Toml(String),
    #[error("dt = {0} s is invalid: it must be > 0 and ≤ 0.002 (physics at ≥ 500 Hz)")]
    BadDt(f64),
    #[error("simulation config `{0}` is invalid")]
    BadConfig(&'static str),
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    #[error(transparent)]
    Autopilot(#[from] AutopilotError),
    #[error(transparent)]
    Sensor(#[from] SensorError),
}

/// Ground truth at the simulated clock (what `sim/truth` publishes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruePose {
    pub stamp_ns: u64,
    /// NED (m).
    pub position: Vector3<f64>,
    /// NED (m/s).
    pub velocity_ned: Vector3<f64>,
    /// Body FRD (U, V, W) (m/s).
    pub velocity_body: Vector3<f64>,
    /// Body FRD → NED.
    pub attitude: UnitQuaternion<f64>,
    /// (φ, θ, ψ) (rad).
    pub euler: Vector3<f64>,
    /// Body rates (P, Q, R) (rad/s).
    pub rates: Vector3<f64>,
    /// Rotor speeds (rad/s).
    pub motor_speed: [f64; 4],
    pub on_ground: bool,
}

#[derive(Debug, Clone)]
pub struct Sim {
    vehicle: Vehicle,
    cfg: SimConfig,
    model: QuadModel,
    state: QuadState,
    autopilot: Autopilot,
    sensors: SensorSuite,
    wind: Wind,
    wind_now: Vector3<f64>,
    time_ns: u64,
    dt_ns: u64,
    dt: f64,
    command: MotorCommand,
    motor_override: Option<[f64; 4]>,
    last_specific_force: Vector3<f64>,
}

impl Sim {
    pub fn new(vehicle: Vehicle, config: SimConfig, seed: u64) -> Result<Self, SimError> {
        vehicle.validate()?;
        if !(config.dt.is_finite() && config.dt > 0.0 && config.dt <= 0.002 + 1e-12) {
            return Err(SimError::BadDt(config.dt));
        }
        if !config.ground_z.is_finite()
            || !config.start_yaw.is_finite()
            || config.start_position.iter().any(|x| !x.is_finite())
        {
            return Err(SimError::BadConfig("ground_z / start_position / start_yaw"));
        }
        if !config.wind.is_valid() {
            return Err(SimError::BadConfig("wind"));
        }
        // The clock advances in whole ns; dt is what the ns step really is.
        let dt_ns = (config.dt * 1e9).round() as u64;
        let dt = dt_ns as f64 * 1e-9;
        let mut model = QuadModel::new(&vehicle)?;
        model.ground_z = config.ground_z;
        let mut autopilot = Autopilot::new(&vehicle, config.autopilot.clone())?;
        let sensors = SensorSuite::new(config.sensors.clone(), seed, config.ground_z)?;
        let p = Vector3::from(config.start_position);
        let state = if p.z >= config.ground_z {
            QuadState::at_rest(Vector3::new(p.x, p.y, config.ground_z), config.start_yaw)
        } else {
            autopilot.start_in_flight(p, config.start_yaw, Vector3::new(p.x, p.y, config.ground_z));
            QuadState::in_air(p, config.start_yaw, vehicle.hover_omega())
        };
        let wind = Wind::new(config.wind.clone(), seed);
        let wind_now = wind.current();
        let mut sim = Sim {
            vehicle,
            model,
            state,
            autopilot,
            sensors,
            wind,
            wind_now,
            time_ns: 0,
            dt_ns,
            dt,
            command: MotorCommand::default(),
            motor_override: None,
            last_specific_force: Vector3::zeros(),
            cfg: config,
        };
        // First samples at t = 0: at rest or hovering, the accelerometer reads −g along the
        // vertical in body axes.
        let f0 = sim
            .state
            .attitude
            .inverse_transform_vector(&Vector3::new(0.0, 0.0, -GRAVITY));
        sim.last_specific_force = f0;
        sim.sensors.update(0, 0.0, &sim.state, &f0);
        Ok(sim)
    }

    /// Advance one physics step. Returns true when a new IMU sample was produced.
    pub fn step(&mut self) -> bool {
        self.command = self.autopilot.step(self.time_ns, self.dt, &self.state);
        let omega = self.motor_override.unwrap_or(self.command.omega);
        self.wind_now = self.wind.step(self.dt);
        let out = self
            .model
            .step(&mut self.state, &omega, &self.wind_now, self.dt);
        self.time_ns += self.dt_ns;
        self.last_specific_force = out.specific_force_body;
        self.sensors
            .update(self.time_ns, self.dt, &self.state, &out.specific_force_body)
    }

    /// Step until the clock reaches `t_ns` (no-op if already past).
    pub fn run_until(&mut self, t_ns: u64) {
        while self.time_ns < t_ns {
            self.step();
        }
    }

    /// Step for `seconds` of simulated time.
    pub fn run_for(&mut self, seconds: f64) {
        let n = (seconds.max(0.0) * 1e9 / self.dt_ns as f64).round() as u64;
        for _ in 0..n {
            self.step();
        }
    }

    pub fn state(&self) -> &QuadState {
        &self.state
    }

    pub fn truth(&self) -> TruePose {
        let s = &self.state;
        TruePose {
            stamp_ns: self.time_ns,
            position: s.position,
            velocity_ned: s.velocity_ned(),
            velocity_body: s.velocity_body,
            attitude: s.attitude,
            euler: s.euler(),
            rates: s.rates,
            motor_speed: s.motor_speed,
            on_ground: s.on_ground,
        }
    }

    pub fn sensors(&self) -> &SensorReadings {
        self.sensors.readings()
    }

    /// True IMU biases (gyro, accel) for evaluation.
    pub fn imu_biases(&self) -> (Vector3<f64>, Vector3<f64>) {
        self.sensors.biases()
    }

    /// Simulated clock (ns since start).
    pub fn time_ns(&self) -> u64 {
        self.time_ns
    }

    /// The physics step (s), exactly `dt_ns() · 1e-9`.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    pub fn dt_ns(&self) -> u64 {
        self.dt_ns
    }

    pub fn autopilot(&self) -> &Autopilot {
        &self.autopilot
    }

    /// For the MAVLink layer: arm, modes, setpoints (stamp them with [`Sim::time_ns`]).
    pub fn autopilot_mut(&mut self) -> &mut Autopilot {
        &mut self.autopilot
    }

    /// The autopilot's last rotor command (rad/s).
    pub fn motor_command(&self) -> MotorCommand {
        self.command
    }

    /// Bypass the autopilot and drive the rotors directly (tests, motor-failure scenarios).
    pub fn set_motor_override(&mut self, omega: Option<[f64; 4]>) {
        self.motor_override = omega;
    }

    /// Wind velocity of the last step (NED, m/s).
    pub fn wind(&self) -> Vector3<f64> {
        self.wind_now
    }

    /// Specific force of the last step (body FRD, m/s²), before sensor errors.
    pub fn specific_force(&self) -> Vector3<f64> {
        self.last_specific_force
    }

    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    pub fn model(&self) -> &QuadModel {
        &self.model
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autopilot::{
        AttitudeSetpoint, AutopilotEvent, FlightMode, OffboardSetpoint, PositionTarget,
        VerticalTarget, YawTarget,
    };
    use crate::sensors::SensorConfig;

    fn airborne(vehicle: Vehicle, z: f64) -> Sim {
        let cfg = SimConfig {
            start_position: [0.0, 0.0, z],
            sensors: SensorConfig::ideal(),
            ..SimConfig::default()
        };
        Sim::new(vehicle, cfg, 1).unwrap()
    }

    /// Stream `sp` at 50 Hz for `seconds` (entering offboard after the first one).
    fn stream(sim: &mut Sim, sp: OffboardSetpoint, seconds: f64) {
        let end = sim.time_ns() + (seconds * 1e9) as u64;
        while sim.time_ns() < end {
            let now = sim.time_ns();
            sim.autopilot_mut().set_offboard_setpoint(sp, now).unwrap();
            if sim.autopilot().nav_mode() != crate::autopilot::NavMode::Offboard {
                sim.autopilot_mut().enter_offboard(now).unwrap();
            }
            sim.run_for(0.02);
        }
    }

    #[test]
    fn spawned_in_air_hovers_in_hold() {
        let mut sim = airborne(Vehicle::f450(), -3.0);
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::Hold);
        sim.run_for(3.0);
        assert!(
            (sim.state().position - Vector3::new(0.0, 0.0, -3.0)).norm() < 0.01,
            "{:?}",
            sim.state().position
        );
        // Hovering: rotors near √(m g / 4 c_T), accelerometer ≈ −g on body z.
        let wh = sim.vehicle().hover_omega();
        assert!(
            sim.state()
                .motor_speed
                .iter()
                .all(|w| (w / wh - 1.0).abs() < 0.01)
        );
        let a = sim.sensors().imu.accel;
        assert!((a[2] + GRAVITY).abs() < 0.01 && a[0].abs() < 0.01, "{a:?}");
    }

    #[test]
    fn holds_commanded_attitude_and_vertical_speed() {
        for v in [Vehicle::f450(), Vehicle::ar_drone()] {
            let mut sim = airborne(v, -10.0);
            let sp = AttitudeSetpoint {
                roll: 0.1,
                pitch: -0.05,
                yaw: YawTarget::Angle(0.3),
                vertical: VerticalTarget::Speed(0.0),
            };
            stream(&mut sim, OffboardSetpoint::Attitude(sp), 3.0);
            assert_eq!(sim.autopilot().flight_mode(), FlightMode::OffboardAttitude);
            let e = sim.state().euler();
            assert!(
                (e - Vector3::new(0.1, -0.05, 0.3)).norm() < 0.01,
                "{}: {e:?}",
                sim.vehicle().name
            );
            assert!(sim.state().velocity_ned().z.abs() < 0.05);
            // Climb at 1 m/s (NED: −1).
            let sp = AttitudeSetpoint {
                roll: 0.0,
                pitch: 0.0,
                yaw: YawTarget::Angle(0.3),
                vertical: VerticalTarget::Speed(-1.0),
            };
            stream(&mut sim, OffboardSetpoint::Attitude(sp), 3.0);
            let vz = sim.state().velocity_ned().z;
            assert!((vz + 1.0).abs() < 0.05, "{}: vz {vz}", sim.vehicle().name);
        }
    }

    #[test]
    fn thrust_setpoint_is_a_fraction_of_max_thrust() {
        let mut v = Vehicle::f450();
        v.drag.linear = [0.0; 3]; // the hand value below has no drag
        // Hover fraction m g / (4 c_T ω_max²): level, it neither climbs nor sinks.
        let hover = v.weight() / v.max_thrust();
        let mut sim = airborne(v, -5.0);
        let sp = AttitudeSetpoint {
            roll: 0.0,
            pitch: 0.0,
            yaw: YawTarget::Angle(0.0),
            vertical: VerticalTarget::Thrust(hover),
        };
        stream(&mut sim, OffboardSetpoint::Attitude(sp), 2.0);
        assert!(sim.state().velocity_ned().z.abs() < 1e-3);
        assert!((sim.autopilot().targets().thrust - sim.vehicle().weight()).abs() < 1e-9);
        // 20 % more thrust accelerates up at 0.2 g.
        let sp = AttitudeSetpoint {
            vertical: VerticalTarget::Thrust(hover * 1.2),
            ..sp
        };
        stream(&mut sim, OffboardSetpoint::Attitude(sp), 0.2);
        let v0 = sim.state().velocity_ned().z;
        stream(&mut sim, OffboardSetpoint::Attitude(sp), 0.5);
        let a = (sim.state().velocity_ned().z - v0) / 0.5;
        assert!((a + 0.2 * GRAVITY).abs() < 0.05, "{a}");
    }

    #[test]
    fn plus_frame_flies_too() {
        let mut v = Vehicle::f450();
        v.frame = crate::vehicle::FrameKind::Plus;
        let mut sim = airborne(v, -2.0);
        let target = Vector3::new(-2.0, 1.0, -3.0);
        stream(
            &mut sim,
            OffboardSetpoint::Local(PositionTarget::position(target, -1.0)),
            8.0,
        );
        assert!(
            (sim.state().position - target).norm() < 0.05,
            "{:?}",
            sim.state().position
        );
        assert!((sim.state().euler().z + 1.0).abs() < 0.01);
    }

    #[test]
    fn yaw_rate_setpoint() {
        let mut sim = airborne(Vehicle::f450(), -5.0);
        let sp = AttitudeSetpoint {
            roll: 0.0,
            pitch: 0.0,
            yaw: YawTarget::Rate(0.5),
            vertical: VerticalTarget::Speed(0.0),
        };
        stream(&mut sim, OffboardSetpoint::Attitude(sp), 2.0);
        assert!(
            (sim.state().rates.z - 0.5).abs() < 0.03,
            "{}",
            sim.state().rates.z
        );
    }

    #[test]
    fn reaches_position_and_velocity_setpoints() {
        for v in [Vehicle::f450(), Vehicle::ar_drone()] {
            let mut sim = airborne(v, -2.0);
            let target = Vector3::new(3.0, -2.0, -4.0);
            stream(
                &mut sim,
                OffboardSetpoint::Local(PositionTarget::position(target, 0.5)),
                10.0,
            );
            assert_eq!(sim.autopilot().flight_mode(), FlightMode::OffboardPosition);
            let s = sim.state();
            // The seed's waypoint accuracy: ±30 cm in x, y and ±5 cm in z (Sec. 5.5); we ask more.
            assert!(
                (s.position - target).norm() < 0.05,
                "{}: {:?}",
                sim.vehicle().name,
                s.position
            );
            assert!((s.euler().z - 0.5).abs() < 0.01);
            let vel = Vector3::new(2.0, 0.0, 0.0);
            stream(
                &mut sim,
                OffboardSetpoint::Local(PositionTarget::velocity(vel, YawTarget::Angle(0.0))),
                5.0,
            );
            assert_eq!(sim.autopilot().flight_mode(), FlightMode::OffboardVelocity);
            assert!(
                (sim.state().velocity_ned() - vel).norm() < 0.1,
                "{:?}",
                sim.state().velocity_ned()
            );
        }
    }

    #[test]
    fn takeoff_then_land_ends_disarmed_on_the_ground() {
        let cfg = SimConfig {
            sensors: SensorConfig::ideal(),
            ..SimConfig::default()
        };
        let mut sim = Sim::new(Vehicle::ar_drone(), cfg, 3).unwrap();
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::Disarmed);
        assert!(sim.autopilot_mut().takeoff(2.5).is_err()); // not armed
        sim.autopilot_mut().arm().unwrap();
        sim.run_for(0.5);
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::Idle);
        assert!(sim.state().on_ground && sim.state().motor_speed[0] > 50.0);
        sim.autopilot_mut().takeoff(2.5).unwrap();
        let mut max_up: f64 = 0.0;
        for _ in 0..4000 {
            sim.step();
            max_up = max_up.max(-sim.state().velocity_ned().z);
            if sim.autopilot().flight_mode() == FlightMode::Hold {
                break;
            }
        }
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::Hold);
        assert!((sim.state().altitude() - 2.5).abs() < 0.1);
        assert!(max_up < 1.2, "takeoff climbs at ~1 m/s, saw {max_up}");
        assert!(sim.autopilot_mut().disarm(false).is_err()); // in the air
        sim.run_for(2.0);
        assert!((sim.state().altitude() - 2.5).abs() < 0.05);
        sim.autopilot_mut().land();
        sim.run_for(8.0);
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::Disarmed);
        let s = sim.state();
        assert!(s.on_ground && s.position.z == 0.0 && s.position.xy().norm() < 0.1);
        assert!(s.motor_speed.iter().all(|w| *w < 1.0));
        let ev = sim.autopilot_mut().take_events();
        assert_eq!(
            ev,
            vec![
                AutopilotEvent::Armed,
                AutopilotEvent::TakeoffComplete,
                AutopilotEvent::Landed
            ]
        );
    }

    #[test]
    fn offboard_needs_streaming_setpoints_and_falls_back_to_hold() {
        let mut sim = airborne(Vehicle::f450(), -3.0);
        let now = sim.time_ns();
        assert!(sim.autopilot_mut().enter_offboard(now).is_err());
        let sp = OffboardSetpoint::Local(PositionTarget::velocity(
            Vector3::new(1.0, 0.0, 0.0),
            YawTarget::Angle(0.0),
        ));
        stream(&mut sim, sp, 1.0);
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::OffboardVelocity);
        // A setpoint 0.6 s old is stale (> 2 Hz rule).
        sim.run_for(0.45);
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::OffboardVelocity);
        sim.run_for(0.1);
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::Hold);
        assert!(
            sim.autopilot_mut()
                .take_events()
                .contains(&AutopilotEvent::OffboardLost)
        );
        let now = sim.time_ns();
        assert!(sim.autopilot_mut().enter_offboard(now).is_err());
        // It brakes and holds close to where it was.
        let p0 = sim.state().position;
        sim.run_for(4.0);
        let p1 = sim.state().position;
        assert!((p1 - p0).norm() < 1.0 && sim.state().velocity_ned().norm() < 0.02);
        sim.run_for(1.0);
        assert!((sim.state().position - p1).norm() < 0.02);
    }

    #[test]
    fn armed_idle_auto_disarms() {
        let cfg = SimConfig {
            sensors: SensorConfig::ideal(),
            ..SimConfig::default()
        };
        let mut sim = Sim::new(Vehicle::f450(), cfg, 3).unwrap();
        sim.autopilot_mut().arm().unwrap();
        sim.run_for(9.9);
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::Idle);
        sim.run_for(0.2);
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::Disarmed);
        assert!(
            sim.autopilot_mut()
                .take_events()
                .contains(&AutopilotEvent::AutoDisarmIdle)
        );
    }

    #[test]
    fn offboard_position_from_the_ground_takes_off() {
        // PX4 lets a ground tool select OFFBOARD, then arm; the setpoint lifts it.
        let cfg = SimConfig {
            sensors: SensorConfig::ideal(),
            ..SimConfig::default()
        };
        let mut sim = Sim::new(Vehicle::f450(), cfg, 3).unwrap();
        let sp =
            OffboardSetpoint::Local(PositionTarget::position(Vector3::new(0.0, 0.0, -1.5), 0.0));
        let now = sim.time_ns();
        sim.autopilot_mut().set_offboard_setpoint(sp, now).unwrap();
        sim.autopilot_mut().enter_offboard(now).unwrap();
        assert_eq!(sim.autopilot().flight_mode(), FlightMode::Disarmed);
        sim.autopilot_mut().arm().unwrap();
        stream(&mut sim, sp, 6.0);
        assert!(
            (sim.state().altitude() - 1.5).abs() < 0.05,
            "{}",
            sim.state().altitude()
        );
    }

    #[test]
    fn deterministic_from_seed() {
        let cfg = SimConfig {
            wind: WindConfig {
                mean_ned: [1.0, 0.5, 0.0],
                gust_sigma: [0.8, 0.8, 0.2],
                gust_tau: 1.0,
            },
            ..SimConfig::default()
        };
        let run = |seed| {
            let mut sim = Sim::new(Vehicle::ar_drone(), cfg.clone(), seed).unwrap();
            sim.autopilot_mut().arm().unwrap();
            sim.autopilot_mut().takeoff(1.5).unwrap();
            sim.run_for(3.0);
            (sim.truth(), *sim.sensors())
        };
        let (a, b, c) = (run(42), run(42), run(43));
        assert_eq!(a, b);
        assert_ne!(a.0, c.0);
        assert_ne!(a.1, c.1);
        assert!(a.0.position.z < -1.0);
    }

    #[test]
    fn bad_config_is_an_error() {
        let cfg = SimConfig {
            dt: 0.004,
            ..SimConfig::default()
        };
        assert_eq!(
            Sim::new(Vehicle::f450(), cfg, 0).err(),
            Some(SimError::BadDt(0.004))
        );
        let cfg = SimConfig {
            dt: f64::NAN,
            ..SimConfig::default()
        };
        assert!(Sim::new(Vehicle::f450(), cfg, 0).is_err());
        assert!(matches!(
            SimConfig::from_toml_str("dt = \"x\""),
            Err(SimError::Toml(_))
        ));
        let c =
            SimConfig::from_toml_str("dt = 0.001\n[wind]\nmean_ned = [2.0, 0.0, 0.0]\n").unwrap();
        assert_eq!(c.dt, 0.001);
        assert_eq!(c.wind.mean_ned, [2.0, 0.0, 0.0]);
        assert_eq!(c.autopilot, AutopilotConfig::default());
        let mut sim = airborne(Vehicle::f450(), -3.0);
        let bad = AttitudeSetpoint {
            roll: f64::NAN,
            pitch: 0.0,
            yaw: YawTarget::Rate(0.0),
            vertical: VerticalTarget::Thrust(0.5),
        };
        assert!(
            sim.autopilot_mut()
                .set_offboard_setpoint(OffboardSetpoint::Attitude(bad), 0)
                .is_err()
        );
        assert!(sim.autopilot_mut().takeoff(f64::INFINITY).is_err());
    }

    #[test]
    fn holds_position_against_steady_wind_and_gusts() {
        // 3 m/s east wind pushes 0.54 N of drag on the AR.Drone: the velocity integrator must
        // carry it (a P-only loop would sit ~0.5 m downwind).
        let cfg = SimConfig {
            start_position: [0.0, 0.0, -2.0],
            sensors: SensorConfig::ideal(),
            wind: WindConfig {
                mean_ned: [0.0, 3.0, 0.0],
                gust_sigma: [0.0; 3],
                gust_tau: 1.0,
            },
            ..SimConfig::default()
        };
        let mut sim = Sim::new(Vehicle::ar_drone(), cfg.clone(), 5).unwrap();
        sim.run_for(15.0);
        let s = sim.state();
        assert!(
            (s.position - Vector3::new(0.0, 0.0, -2.0)).norm() < 0.02,
            "{:?}",
            s.position
        );
        // Leaning into the wind: roll negative (left, towards the west) to push west.
        assert!(s.euler().x < -0.05, "{:?}", s.euler());
        let gusty = SimConfig {
            wind: WindConfig {
                gust_sigma: [1.0, 1.0, 0.3],
                ..cfg.wind.clone()
            },
            ..cfg
        };
        let mut sim = Sim::new(Vehicle::ar_drone(), gusty, 5).unwrap();
        let mut worst: f64 = 0.0;
        for _ in 0..10 {
            sim.run_for(1.0);
            worst = worst.max((sim.state().position - Vector3::new(0.0, 0.0, -2.0)).norm());
        }
        assert!(
            worst > 0.01 && worst < 0.5,
            "gusts move it a little, not away: {worst}"
        );
    }

    #[test]
    fn clock_and_sensor_stamps() {
        let mut sim = airborne(Vehicle::f450(), -3.0);
        assert_eq!(sim.sensors().imu.stamp_ns, 0);
        sim.run_for(1.0);
        assert_eq!(sim.time_ns(), 1_000_000_000);
        assert_eq!(sim.sensors().imu.stamp_ns, 1_000_000_000);
        assert_eq!(sim.truth().stamp_ns, 1_000_000_000);
    }
}
