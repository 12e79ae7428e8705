//! The simulator as an autopilot on the wire: MAVLink 2 (common dialect) with PX4's behaviour,
//! so the vehicle gateway, pymavlink, QGroundControl or MAVSDK talk to it as to a real PX4.
//!
//! * [`server`]: [`MavServer`], the protocol state machine (no sockets): `handle` one incoming
//!   message, `poll_telemetry` for the periodic streams.
//! * [`px4`]: PX4's custom flight modes (HEARTBEAT `custom_mode`, DO_SET_MODE params).
//! * [`setpoint`]: SET_ATTITUDE_TARGET / SET_POSITION_TARGET_LOCAL_NED → autopilot setpoints.
//! * [`telemetry`]: the outgoing messages built from the simulator's state.
//! * [`streams`]: per-message intervals (MAV_CMD_SET_MESSAGE_INTERVAL).
//! * [`battery`]: the simulated flight battery behind SYS_STATUS / BATTERY_STATUS.
//! * [`link`]: a thin runner over any `mavlink` address (`udpin:…`, `udpout:…`, `tcpin:…`,
//!   `serial:…`) that paces the simulation in real time.
//!
//! Decisions (PX4 v1.14 behaviour unless the seed says otherwise):
//! * Identity: system 1, component 1 (MAV_COMP_ID_AUTOPILOT1), MAV_TYPE_QUADROTOR,
//!   MAV_AUTOPILOT_PX4. Messages are sent as MAVLink 2; MAVLink 1 frames are accepted too.
//! * Any sender is accepted (PX4 accepts commands from any GCS): the first system that sends a
//!   HEARTBEAT is reported as the GCS, others are obeyed as well. Messages addressed to another
//!   system or component are ignored (counted).
//! * Data link: a heartbeat from another system within 10 s (PX4 COM_DL_LOSS_T) means connected.
//!   Loss and regain are announced by STATUSTEXT; there is no failsafe action (PX4's NAV_DLL_ACT
//!   defaults to disabled). Offboard loss is the autopilot's own timeout (below).
//! * Commands are answered with COMMAND_ACK: ACCEPTED; TEMPORARILY_REJECTED when the vehicle's
//!   state forbids it now (arming in the air, disarming in the air without force 21196, OFFBOARD
//!   without streaming setpoints, takeoff while disarmed), as PX4's Commander does; DENIED for bad
//!   parameters or a mode the simulator does not offer; UNSUPPORTED for other commands. The reason
//!   goes out as a STATUSTEXT (this dialect build has no COMMAND_ACK extension fields).
//! * Arming while already armed is ACCEPTED and changes nothing, as PX4 (`arm()` returns
//!   TRANSITION_NOT_CHANGED, acked ACCEPTED).
//! * OFFBOARD: entered only while setpoints stream (a setpoint younger than 0.5 s), left for
//!   AUTO.LOITER (hold) when none came for 0.5 s: PX4's "> 2 Hz" rule; the timeout is the
//!   autopilot's `offboard_timeout_s` (default 0.5 s). Setpoints are accepted in any mode and
//!   are what makes OFFBOARD available (stream first, then switch), as PX4.
//! * Manual modes (MANUAL, ALTCTL, POSCTL, ACRO, STABILIZED) need stick input the simulator does
//!   not take: DO_SET_MODE to them is DENIED. AUTO.MISSION / AUTO.RTL are DENIED too.
//! * MAV_CMD_NAV_TAKEOFF: param7 is AMSL altitude as PX4 reads it (the simulator's barometer
//!   reference is the AMSL altitude of z = 0, 0 m by default, so with the defaults it equals the
//!   altitude above the ground); NaN → PX4's MIS_TAKEOFF_ALT, 2.5 m above home.
//! * Telemetry from an ideal estimator: ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED and
//!   ALTITUDE's local/relative fields are the true state; HIGHRES_IMU (accelerometer, gyro,
//!   barometer) and DISTANCE_SENSOR are the sensor models with their noise, bias and range limits.
//!   The barometer goes out in HIGHRES_IMU (`abs_pressure`, `pressure_alt`, `temperature`), and in
//!   ALTITUDE (`altitude_monotonic`) when that stream is enabled. The magnetometer fields are an
//!   ideal compass (a fixed mid-latitude Earth field rotated into the body frame): there is no
//!   magnetometer noise model.
//! * Default rates (PX4's on a normal link, Hz): HEARTBEAT 1, SYS_STATUS 1, EXTENDED_SYS_STATE 1,
//!   BATTERY_STATUS 0.5, ATTITUDE 50, HIGHRES_IMU 50, LOCAL_POSITION_NED 30, DISTANCE_SENSOR 20;
//!   ATTITUDE_QUATERNION and ALTITUDE are off unless requested. A rate can not exceed the rate
//!   `poll_telemetry` is called at (every physics step in [`link::run_realtime`]).
//! * Battery: a LiPo pack whose current is the rotors' mechanical power Σ c_Q ω³ (torque c_Q ω²
//!   times ω, Appendix A) over a propulsion efficiency, plus an avionics load; voltage from the
//!   state of charge minus the internal-resistance drop.
pub mod battery;
pub mod link;
pub mod px4;
pub mod server;
pub mod setpoint;
pub mod streams;
pub mod telemetry;

#[cfg(test)]
mod tests;

pub use mavlink::MavHeader;
pub use mavlink::dialects::common::MavMessage;
pub use server::{MavServer, MavServerConfig, ServerStats};
