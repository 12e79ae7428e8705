//! vnav's vehicle gateway: MAVLink 2 between the bus and a PX4 or
//! ArduPilot copter autopilot (or the simulator, which speaks PX4's dialect).
//!
//! Modules (protocol logic without I/O, except [`transport`]):
//! * [`gateway`]: [`Gateway`], the whole protocol state machine on an injected clock;
//! * [`autopilot`]: recognition from HEARTBEAT, PX4 / ArduCopter flight modes;
//! * [`commander`]: COMMAND_LONG with COMMAND_ACK checking, retries, refusals in words;
//! * [`setpoint`]: Nav(φ, θ, ψ, ϑ) (Algorithms 5, 7) → SET_ATTITUDE_TARGET or
//!   SET_POSITION_TARGET_LOCAL_NED, with the tilt / yaw-rate / climb-rate clamps;
//! * [`watchdog`]: command freshness (follow → hover → land);
//! * [`link_loss`]: the ground link gone (`link/ground`): hold, then return or land;
//! * [`telemetry`]: the autopilot's telemetry → `vehicle/state`;
//! * [`codec`]: framing, counting of malformed frames, MAVLink 2 signing;
//! * [`address`]: `udpin:` / `udpout:` / `tcpout:` (`tcp:`) / `tcpin:` / `serial:` addresses;
//! * [`transport`]: the sockets / serial port and the reader thread (the only I/O);
//! * [`config`]: the configuration, `deploy/config/gateway.toml`.
//!
//! # Identity and link
//! The gateway sends HEARTBEAT at `heartbeat_hz` (1 Hz) as MAV_TYPE_ONBOARD_CONTROLLER (or GCS),
//! MAV_AUTOPILOT_INVALID, system `system_id` (1, a companion computer shares the vehicle's
//! system id) component 191. The first HEARTBEAT from an autopilot (PX4 or an ArduPilot copter,
//! matching `autopilot` and `target_system` when set) chooses the target; then everything from
//! another system is counted as foreign and ignored, and heartbeats of other components of the
//! target system do not count as the autopilot's. No HEARTBEAT for `link_timeout_ms` (3 s):
//! link lost (reported; `vehicle/state.link.connected` false; commands in flight dropped, a
//! start sequence abandoned). On every link-up the telemetry rates are requested with
//! MAV_CMD_SET_MESSAGE_INTERVAL (ATTITUDE, HIGHRES_IMU, LOCAL_POSITION_NED, DISTANCE_SENSOR,
//! SYS_STATUS, EXTENDED_SYS_STATE, ALTITUDE), one command at a time, each ACK checked (a refusal
//! is a warning: the autopilot's default rate stays).
//!
//! # Mission sequences (`mission/command`)
//! Every command is COMMAND_LONG, one in flight at a time, re-sent after 1 s up to 3 times;
//! any result but ACCEPTED stops the sequence with a report in words, e.g.
//! "PX4 refused ARM: TEMPORARILY_REJECTED", and the autopilot keeps control in its own mode.
//! * Start, PX4: wait ≤ 2 s for an AMSL reference (ALTITUDE or GLOBAL_POSITION_INT) → ARM →
//!   NAV_TAKEOFF (param7 AMSL = AMSL of the local origin + mission altitude; NaN, i.e. PX4's
//!   MIS_TAKEOFF_ALT, when no reference came) → wait for
//!   altitude ≥ 90 % of it (or AUTO.LOITER after the climb), within 30 s else land → wait for
//!   the controller's setpoint stream (≥ 0.5 s, PX4 refuses OFFBOARD without one) →
//!   DO_SET_MODE OFFBOARD → Flying.
//! * Start, ArduCopter: DO_SET_MODE GUIDED → ARM → NAV_TAKEOFF (param7 = altitude above home)
//!   → wait for altitude → with attitude setpoints, wait for the stream then DO_SET_MODE
//!   GUIDED_NOGPS; with velocity setpoints stay in GUIDED → Flying.
//! * Start when already armed and airborne: straight to the stream wait and mode switch.
//! * A gateway (re)started while the vehicle is armed in the mode our setpoints fly (OFFBOARD,
//!   GUIDED(_NOGPS)), i.e. restarted mid-flight: Flying at once, following the controller; no
//!   arming, no take-off, no mode request.
//! * The mission altitude is `mission/plan`'s `altitude_m`, else `takeoff_altitude_m`.
//! * The controller's ControlMode::Land (its descent on the goal, x-y held on VO): streamed as
//!   any command; when the altitude is ≤ `land_handover_altitude_m` (0.3 m) or the controller
//!   sends Nav(0, 0, 0, 0) (its touchdown), the land below takes over to touch down and disarm.
//!   `controller_land = "autopilot"` hands over at once instead.
//! * Land (mission, the controller's handover, or the failsafe): PX4 MAV_CMD_NAV_LAND
//!   (AUTO.LAND), ArduCopter DO_SET_MODE LAND; setpoints stop; Idle again when the autopilot
//!   reports ON_GROUND or disarms (both autopilots disarm by themselves after landing).
//!   Land when not armed is ignored.
//! * Abort: the same landing at once, pre-empting whatever step or command was in flight.
//! * Pause: while Flying, the gateway streams hover setpoints itself (level, hold heading,
//!   ϑ = 0) and ignores the controller until Resume (or Start) resumes following.
//!
//! # What is sent (and nothing else)
//! * HEARTBEAT, always; COMMAND_LONG for the sequences above and the message intervals, and
//!   MAV_CMD_REQUEST_MESSAGE(HEARTBEAT) every 200 ms until the autopilot is found (unacked:
//!   its HEARTBEAT is the answer), so a restarted gateway finds it at once;
//!   VISION_POSITION_ESTIMATE for every `vo/pose` that is not Lost (position NED and attitude,
//!   `usec` the pose's monotonic stamp in µs), when `send_vision`.
//! * Setpoints, at `setpoint_hz` (30 Hz; a new controller command also goes out at once), only:
//!   1. the latest controller command while it is fresh (received ≤ `stale_ms` = 200 ms ago),
//!      in any phase but Landing and Paused (Land-mode commands too, unless
//!      `controller_land = "autopilot"`). Before the first controller command no setpoint is
//!      sent at all — PX4 needs that stream before OFFBOARD, so the switch waits for it;
//!   2. failsafe hover — level attitude, the last heading sent, ϑ = 0 (PX4: thrust from the
//!      hover estimate and the climb-rate loop; ArduCopter: thrust 0.5) — when a command stream
//!      has started in this flight, the latest command is stale, the vehicle is armed and no
//!      landing is commanded;
//!   3. hover while Paused.
//! * After `land_after_ms` (5 s) without a command (stream started, armed, airborne): the land
//!   sequence, reported. A command that comes back within the hover window resumes following
//!   with no jump (the yaw slew starts from the last ψ sent). After a failsafe landing the
//!   stream has to start again (the watchdog is reset).
//! * If the autopilot is taken out of OFFBOARD / GUIDED by someone else (RC, its own failsafe),
//!   the gateway does not fight it: it never re-requests the mode by itself.
//!
//! # Setpoint semantics
//! See [`setpoint`]: PX4 thrust is collective 0..1 (hover estimate + P on climb rate, tilt
//! compensated); ArduCopter GUIDED_NOGPS thrust is a climb-rate demand around 0.5. `Nav.yaw` is
//! an angle (schema: "Yaw angle setpoint ψ"); `yaw_input = "rate"` reads it as a rate instead.
//!
//! # Robustness
//! Malformed bytes (bad CRC, truncated frames, garbage), unknown message ids, undecodable
//! payloads, bad or missing signatures are counted (`LinkStatus::packets_malformed`) and
//! dropped; foreign systems and unused messages are counted in [`GatewayStats`]. MAVLink 2
//! signing is on when `signing_key_path` is set: outgoing frames signed with `signing_link_id`,
//! incoming frames must carry a valid signature with a fresh timestamp (unless
//! `signing_allow_unsigned`).

pub mod address;
pub mod autopilot;
pub mod codec;
pub mod commander;
pub mod config;
pub mod gateway;
pub mod link_loss;
pub mod setpoint;
pub mod telemetry;
pub mod transport;
pub mod watchdog;

#[cfg(test)]
mod fuzz_tests;
#[cfg(test)]
mod tests;

pub use config::GatewayConfig;
pub use gateway::{Gateway, GatewayStats, Level, Output, Phase, Report};
pub use mavlink::dialects::ardupilotmega::MavMessage;

#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    #[error("gateway config: {0}")]
    Config(String),
    #[error("MAVLink address {0}")]
    Address(String),
    /// The signing key file (`signing_key_path`) does not read or parse.
    #[error(transparent)]
    SigningKey(#[from] vnav_common::signing::SigningKeyError),
    #[error("cannot open {what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
}
