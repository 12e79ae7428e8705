//! The gateway's configuration (`deploy/config/gateway.toml`). Every field has a default, so a
//! partial file (or none) is valid.

use serde::{Deserialize, Serialize};

/// Which autopilot the gateway expects to find on the link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AutopilotExpectation {
    /// Whatever HEARTBEAT says (PX4 or ArduPilot copter).
    #[default]
    Auto,
    Px4,
    Ardupilot,
}

/// What the gateway sends for a [`vnav_schemas::Nav`] command.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SetpointType {
    /// SET_ATTITUDE_TARGET: φ, θ, ψ and the autopilot's thrust / climb-rate semantics.
    #[default]
    Attitude,
    /// SET_POSITION_TARGET_LOCAL_NED with velocities only (tilt mapped to horizontal speed).
    Velocity,
}

/// What clocks the setpoint stream.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SetpointClock {
    /// `setpoint_hz` on the wall clock, plus one per command as it arrives: a real autopilot.
    #[default]
    Wall,
    /// One setpoint per controller command and none in between: a lock-step simulator,
    /// whose clock only the commands follow (a wall-clock stream would answer its frames
    /// with setpoints of older ones).
    Commands,
}

/// How `Nav.yaw` is read. The schema documents it as the yaw angle ψ (rad, NED).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum YawInput {
    #[default]
    Angle,
    /// Yaw rate ψ̇ (rad/s), for controllers that command a rate.
    Rate,
}

/// What `ControlMode::Land` from the controller means.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerLand {
    /// The controller flies the descent (x-y held on VO, the seed's landing on the goal): its
    /// setpoints are streamed, and the autopilot's own land takes over for the touchdown below
    /// `land_handover_altitude_m` (or when the controller sends Nav(0, 0, 0, 0)).
    #[default]
    Setpoints,
    /// The autopilot's land mode at once.
    Autopilot,
}

/// Who the gateway says it is in its HEARTBEAT.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OwnType {
    /// MAV_TYPE_ONBOARD_CONTROLLER (a companion computer on the drone).
    #[default]
    Onboard,
    /// MAV_TYPE_GCS (the gateway runs on a ground PC).
    Gcs,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GatewayConfig {
    /// MAVLink address as MAVLink tools write it: `udpin:0.0.0.0:14540`, `udpout:10.0.0.2:14550`,
    /// `tcpout:127.0.0.1:5760` (also `tcp:`), `tcpin:0.0.0.0:5760`, `serial:/dev/ttyACM0:57600`.
    pub address: String,
    pub autopilot: AutopilotExpectation,
    /// Our system id (a companion computer uses the vehicle's) and component id
    /// (191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    pub system_id: u8,
    pub component_id: u8,
    pub own_type: OwnType,
    /// The autopilot's system id; 0 = the first autopilot whose HEARTBEAT is seen.
    pub target_system: u8,
    pub target_component: u8,
    pub heartbeat_hz: f64,
    /// The autopilot is lost when its HEARTBEAT has not been seen for this long.
    pub link_timeout_ms: u64,
    pub setpoint_type: SetpointType,
    pub yaw_input: YawInput,
    /// Setpoint stream rate (≥ 20 Hz: PX4 leaves OFFBOARD below 2 Hz, ArduPilot GUIDED_NOGPS
    /// times out after 1 s; 20 Hz+ keeps the inner loop fed).
    pub setpoint_hz: f64,
    pub setpoint_clock: SetpointClock,
    /// Clamps applied to every setpoint.
    pub max_tilt_rad: f64,
    pub max_yaw_rate_rad_s: f64,
    pub max_climb_rate_m_s: f64,
    pub max_descent_rate_m_s: f64,
    /// Ceiling above the take-off point (m): no climb is sent above it.
    pub max_altitude_m: f64,
    /// No fresh controller command for this long: hover.
    pub stale_ms: u64,
    /// No fresh controller command for this long: land.
    pub land_after_ms: u64,
    pub controller_land: ControllerLand,
    pub land_handover_altitude_m: f64,
    /// Take-off altitude when no `mission/plan` gave one (m above the take-off point).
    pub takeoff_altitude_m: f64,
    /// Take-off is done at this fraction of the altitude.
    pub takeoff_reached_fraction: f64,
    pub takeoff_timeout_ms: u64,
    /// Unanswered commands are re-sent every `command_timeout_ms`, `command_retries` times.
    pub command_timeout_ms: u64,
    pub command_retries: u32,
    /// Telemetry rates requested with MAV_CMD_SET_MESSAGE_INTERVAL (Hz; 0 = leave as is).
    pub telemetry: TelemetryRates,
    /// PX4 attitude mode: thrust = hover_thrust + kp·(ϑ_cmd − ϑ), the hover thrust estimate
    /// adapted by `px4_hover_thrust_ki` (per second per m/s of error).
    pub px4_hover_thrust: f64,
    pub px4_climb_kp: f64,
    pub px4_hover_thrust_ki: f64,
    pub px4_thrust_min: f64,
    pub px4_thrust_max: f64,
    /// ArduPilot GUIDED_NOGPS: thrust 0.5 holds altitude, 1 climbs at PILOT_SPEED_UP, 0 descends
    /// at PILOT_SPEED_DN (which is PILOT_SPEED_UP when 0, the default). Set these to the
    /// vehicle's parameters (m/s).
    pub ardupilot_pilot_speed_up_m_s: f64,
    pub ardupilot_pilot_speed_dn_m_s: f64,
    /// Velocity setpoints: horizontal speed per radian of commanded tilt (m/s/rad).
    pub velocity_per_rad: f64,
    /// MAVLink 2 signing: a file holding the 32-byte secret key (raw 32 bytes or 64 hex digits).
    /// Signing is on when set.
    pub signing_key_path: Option<String>,
    pub signing_link_id: u8,
    /// With signing on, accept unsigned frames too (off: they are counted and dropped).
    pub signing_allow_unsigned: bool,
    /// Send `vo/pose` as VISION_POSITION_ESTIMATE.
    pub send_vision: bool,
    /// The ground link lost (`link/ground`): hold, then return or land (see `link_loss`).
    pub link_loss: crate::link_loss::LinkLossConfig,
    /// Measurement tap (`vnav fly`, `vnav bench mission`): append one CSV row
    /// `exposure_ns,wire_ns` (CLOCK_MONOTONIC) per controller command when its setpoint has
    /// been written to the MAVLink link. Off when unset.
    pub latency_log: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TelemetryRates {
    pub attitude_hz: f64,
    pub highres_imu_hz: f64,
    pub local_position_ned_hz: f64,
    pub distance_sensor_hz: f64,
    pub sys_status_hz: f64,
    pub extended_sys_state_hz: f64,
}

impl Default for TelemetryRates {
    fn default() -> Self {
        TelemetryRates {
            attitude_hz: 50.0,
            highres_imu_hz: 50.0,
            local_position_ned_hz: 30.0,
            distance_sensor_hz: 20.0,
            sys_status_hz: 2.0,
            extended_sys_state_hz: 2.0,
        }
    }
}

impl Default for GatewayConfig {
    fn default() -> Self {
        GatewayConfig {
            address: "udpout:127.0.0.1:14540".into(),
            autopilot: AutopilotExpectation::Auto,
            system_id: 1,
            component_id: 191,
            own_type: OwnType::Onboard,
            target_system: 0,
            target_component: 1,
            heartbeat_hz: 1.0,
            link_timeout_ms: 3000,
            setpoint_type: SetpointType::Attitude,
            yaw_input: YawInput::Angle,
            setpoint_hz: 30.0,
            setpoint_clock: SetpointClock::Wall,
            max_altitude_m: 10.0,
            max_tilt_rad: 0.35,
            max_yaw_rate_rad_s: 1.0,
            max_climb_rate_m_s: 1.0,
            max_descent_rate_m_s: 0.7,
            stale_ms: 200,
            land_after_ms: 5000,
            controller_land: ControllerLand::Setpoints,
            land_handover_altitude_m: 0.3,
            takeoff_altitude_m: 1.5,
            takeoff_reached_fraction: 0.9,
            takeoff_timeout_ms: 30_000,
            command_timeout_ms: 1000,
            command_retries: 3,
            telemetry: TelemetryRates::default(),
            px4_hover_thrust: 0.5,
            px4_climb_kp: 0.15,
            px4_hover_thrust_ki: 0.05,
            px4_thrust_min: 0.1,
            px4_thrust_max: 0.9,
            ardupilot_pilot_speed_up_m_s: 2.5,
            ardupilot_pilot_speed_dn_m_s: 0.0,
            velocity_per_rad: 5.0,
            signing_key_path: None,
            signing_link_id: 0,
            signing_allow_unsigned: false,
            send_vision: true,
            link_loss: Default::default(),
            latency_log: None,
        }
    }
}

impl GatewayConfig {
    /// Checks the values a typo could make dangerous.
    pub fn validate(&self) -> Result<(), crate::GatewayError> {
        let bad = |what: &str| Err(crate::GatewayError::Config(what.to_string()));
        if !(self.setpoint_hz >= 20.0 && self.setpoint_hz <= 200.0) {
            return bad("setpoint_hz must be within 20..200");
        }
        if !(self.heartbeat_hz > 0.0 && self.heartbeat_hz <= 10.0) {
            return bad("heartbeat_hz must be within 0..10");
        }
        if !(self.max_tilt_rad > 0.0 && self.max_tilt_rad < 1.2) {
            return bad("max_tilt_rad must be within 0..1.2");
        }
        for (v, n) in [
            (self.max_yaw_rate_rad_s, "max_yaw_rate_rad_s"),
            (self.max_climb_rate_m_s, "max_climb_rate_m_s"),
            (self.max_descent_rate_m_s, "max_descent_rate_m_s"),
            (self.max_altitude_m, "max_altitude_m"),
            (self.takeoff_altitude_m, "takeoff_altitude_m"),
            (self.ardupilot_pilot_speed_up_m_s, "ardupilot_pilot_speed_up_m_s"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(&format!("{n} must be > 0"));
            }
        }
        if self.land_after_ms <= self.stale_ms {
            return bad("land_after_ms must exceed stale_ms");
        }
        if !(0.0..=1.0).contains(&self.px4_hover_thrust) || self.px4_thrust_min >= self.px4_thrust_max {
            return bad("px4 thrust limits: 0 <= min < hover < max <= 1");
        }
        crate::address::Address::parse(&self.address)?;
        self.link_loss.validate().map_err(crate::GatewayError::Config)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_deploy_file_is_the_documented_defaults() {
        let text = include_str!("../../../deploy/config/gateway.toml");
        let cfg: GatewayConfig = toml::from_str(text).unwrap();
        assert_eq!(cfg, GatewayConfig::default());
        cfg.validate().unwrap();
    }

    #[test]
    fn dangerous_values_are_refused() {
        let bad = |c: GatewayConfig| c.validate().is_err();
        assert!(bad(GatewayConfig { setpoint_hz: 10.0, ..Default::default() }));
        assert!(bad(GatewayConfig { max_tilt_rad: 1.5, ..Default::default() }));
        assert!(bad(GatewayConfig { land_after_ms: 100, ..Default::default() }));
        assert!(bad(GatewayConfig { address: "udp:nowhere".into(), ..Default::default() }));
        assert!(toml::from_str::<GatewayConfig>("setpoint_typ = \"attitude\"").is_err(), "typos are errors");
        let c: GatewayConfig = toml::from_str("setpoint_type = \"velocity\"\nautopilot = \"ardupilot\"").unwrap();
        assert_eq!((c.setpoint_type, c.autopilot), (SetpointType::Velocity, AutopilotExpectation::Ardupilot));
    }
}
