//! [`MavServer`]: makes a [`Sim`] behave as a PX4 autopilot on MAVLink (no I/O).
//!
//! Feed every received message to [`MavServer::handle`] (it returns the replies: COMMAND_ACK,
//! requested messages, STATUSTEXT reasons) and call [`MavServer::poll_telemetry`] after every
//! physics step (it returns the periodic messages due, and STATUSTEXT for what the autopilot did
//! on its own: offboard lost, landed, auto-disarm, data link lost / regained). The decisions are
//! listed in the [`crate::mav`] module docs.

use super::battery::{Battery, BatteryConfig};
use super::px4::{self, Px4Mode};
use super::setpoint;
use super::streams::StreamSet;
use super::telemetry;
use crate::Sim;
use crate::autopilot::{AutopilotError, NavMode};
use mavlink::dialects::common::*;
use mavlink::{MavHeader, MessageData};

/// PX4's magic force value for MAV_CMD_COMPONENT_ARM_DISARM param2.
pub const FORCE_MAGIC: f32 = 21196.0;

#[derive(Debug, Clone, PartialEq)]
pub struct MavServerConfig {
    pub system_id: u8,
    pub component_id: u8,
    /// No heartbeat from another system for this long = data link lost (PX4 COM_DL_LOSS_T).
    pub gcs_timeout_s: f64,
    /// Takeoff altitude above home when MAV_CMD_NAV_TAKEOFF gives none (PX4 MIS_TAKEOFF_ALT).
    pub default_takeoff_altitude: f64,
    pub battery: BatteryConfig,
}

impl Default for MavServerConfig {
    fn default() -> Self {
        MavServerConfig {
            system_id: 1,
            component_id: 1,
            gcs_timeout_s: 10.0,
            default_takeoff_altitude: 2.5,
            battery: BatteryConfig::default(),
        }
    }
}

impl MavServerConfig {
    /// Defaults with the battery of the simulated airframe.
    pub fn for_sim(sim: &Sim) -> Self {
        MavServerConfig {
            battery: BatteryConfig::for_vehicle(sim.vehicle()),
            ..MavServerConfig::default()
        }
    }
}

/// Counters (monitoring; `malformed` comes from the transport via [`MavServer::note_malformed`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerStats {
    pub received: u64,
    pub commands: u64,
    pub setpoints: u64,
    /// Setpoints refused (non-finite, unsupported frame or mask).
    pub rejected_setpoints: u64,
    /// Addressed to another system or component.
    pub not_for_us: u64,
    /// Decoded fine but not something this autopilot acts on.
    pub ignored: u64,
    /// Frames that failed CRC or decoding, as reported by the link.
    pub malformed: u64,
}

/// The GCS as seen from its heartbeats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GcsInfo {
    pub system_id: u32,
    pub component_id: u8,
    pub last_heartbeat_ns: u64,
}

#[derive(Debug, Clone)]
pub struct MavServer {
    cfg: MavServerConfig,
    streams: StreamSet,
    battery: Battery,
    gcs: Option<GcsInfo>,
    link_up: bool,
    link_lost_once: bool,
    stats: ServerStats,
    last_nav: NavMode,
    last_armed: bool,
    last_landed: bool,
    last_imu_ns: Option<u64>,
    last_baro_ns: Option<u64>,
    pending: Vec<MavMessage>,
}

/// A command's outcome: result, and the reason sent as STATUSTEXT when not accepted.
type Outcome = (MavResult, Option<String>);

fn accepted() -> Outcome {
    (MavResult::MAV_RESULT_ACCEPTED, None)
}

fn result_of(e: &AutopilotError) -> MavResult {
    match e {
        AutopilotError::NotArmed
        | AutopilotError::NotLanded
        | AutopilotError::NoOffboardSetpoint(_) => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        AutopilotError::BadAltitude(_) | AutopilotError::BadSetpoint(_) => {
            MavResult::MAV_RESULT_DENIED
        }
        AutopilotError::BadConfig { .. } | AutopilotError::Vehicle(_) => {
            MavResult::MAV_RESULT_FAILED
        }
    }
}

fn rejected(what: &str, e: AutopilotError) -> Outcome {
    (result_of(&e), Some(format!("{what} denied: {e}")))
}

fn denied(reason: String) -> Outcome {
    (MavResult::MAV_RESULT_DENIED, Some(reason))
}

impl MavServer {
    pub fn new(cfg: MavServerConfig, sim: &Sim) -> Self {
        let ap = sim.autopilot();
        MavServer {
            streams: StreamSet::default(),
            battery: Battery::new(cfg.battery.clone()),
            gcs: None,
            link_up: false,
            link_lost_once: false,
            stats: ServerStats::default(),
            last_nav: ap.nav_mode(),
            last_armed: ap.is_armed(),
            last_landed: ap.is_landed(),
            last_imu_ns: None,
            last_baro_ns: None,
            pending: Vec::new(),
            cfg,
        }
    }

    pub fn config(&self) -> &MavServerConfig {
        &self.cfg
    }

    /// The header the link sends with (the sequence is the connection's).
    pub fn header(&self) -> MavHeader {
        MavHeader {
            system_id: self.cfg.system_id as u32,
            component_id: self.cfg.component_id,
            sequence: 0,
        }
    }

    pub fn stats(&self) -> ServerStats {
        self.stats
    }

    /// The link saw `n` more frames it could not decode (bad CRC, unknown id, bad payload).
    pub fn note_malformed(&mut self, n: u64) {
        self.stats.malformed += n;
    }

    pub fn battery(&self) -> &Battery {
        &self.battery
    }

    /// The first system that sent a heartbeat, with the time of its last one.
    pub fn gcs(&self) -> Option<GcsInfo> {
        self.gcs
    }

    pub fn gcs_connected(&self, now_ns: u64) -> bool {
        self.gcs.is_some_and(|g| {
            now_ns.saturating_sub(g.last_heartbeat_ns) as f64 * 1e-9 <= self.cfg.gcs_timeout_s
        })
    }

    /// The interval (µs, −1 = off) of a stream, `None` if it is not one.
    pub fn message_interval_us(&self, id: u32) -> Option<i32> {
        self.streams.interval_us(id)
    }

    fn for_us(&self, target_system: u8, target_component: Option<u8>) -> bool {
        (target_system == 0 || target_system == self.cfg.system_id)
            && target_component.is_none_or(|c| c == 0 || c == self.cfg.component_id)
    }

    /// Handle one received message; returns the replies to send.
    // SET_MODE is deprecated in MAVLink but PX4 still obeys it and older tools still send it.
    #[allow(deprecated)]
    pub fn handle(
        &mut self,
        header: MavHeader,
        msg: &MavMessage,
        sim: &mut Sim,
        now_ns: u64,
    ) -> Vec<MavMessage> {
        self.stats.received += 1;
        let mut out = Vec::new();
        match msg {
            MavMessage::HEARTBEAT(_) => {
                let own = header.system_id == self.cfg.system_id as u32
                    && header.component_id == self.cfg.component_id;
                if !own {
                    let g = self.gcs.get_or_insert(GcsInfo {
                        system_id: header.system_id,
                        component_id: header.component_id,
                        last_heartbeat_ns: now_ns,
                    });
                    // Any system keeps the link alive; the first one stays "the" GCS.
                    g.last_heartbeat_ns = now_ns;
                } else {
                    self.stats.ignored += 1;
                }
            }
            MavMessage::COMMAND_LONG(c) => {
                if !self.for_us(c.target_system, Some(c.target_component)) {
                    self.stats.not_for_us += 1;
                } else {
                    let p = [
                        c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                    ];
                    self.command(c.command, p, sim, now_ns, &mut out);
                }
            }
            MavMessage::COMMAND_INT(c) => {
                if !self.for_us(c.target_system, Some(c.target_component)) {
                    self.stats.not_for_us += 1;
                } else {
                    // x, y are lat/lon·1e7 or local m·1e4; none of our commands use them.
                    let p = [
                        c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                    ];
                    self.command(c.command, p, sim, now_ns, &mut out);
                }
            }
            MavMessage::SET_MODE(m) => {
                if !self.for_us(m.target_system, None) {
                    self.stats.not_for_us += 1;
                } else {
                    self.stats.commands += 1;
                    // PX4 turns SET_MODE into DO_SET_MODE and acks it as such.
                    let mode = Px4Mode::from_custom_mode(m.custom_mode);
                    let o = if m
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
                    {
                        self.set_mode(mode, sim, now_ns)
                    } else {
                        denied("set mode denied: only PX4 custom modes are supported".into())
                    };
                    self.ack(MavCmd::MAV_CMD_DO_SET_MODE, o, &mut out);
                }
            }
            MavMessage::SET_ATTITUDE_TARGET(m) => {
                if !self.for_us(m.target_system, Some(m.target_component)) {
                    self.stats.not_for_us += 1;
                } else {
                    let sp = setpoint::attitude_target(m);
                    self.store_setpoint(sp, sim, now_ns);
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                if !self.for_us(m.target_system, Some(m.target_component)) {
                    self.stats.not_for_us += 1;
                } else {
                    let t = sim.truth();
                    let sp = setpoint::position_target(m, &t.position, t.euler.z);
                    self.store_setpoint(sp, sim, now_ns);
                }
            }
            _ => self.stats.ignored += 1,
        }
        // What a command changed is reported by its ACK: only autonomous changes get texts.
        self.sync_state(sim);
        out
    }

    fn store_setpoint(
        &mut self,
        sp: Result<crate::autopilot::OffboardSetpoint, setpoint::SetpointError>,
        sim: &mut Sim,
        now_ns: u64,
    ) {
        self.stats.setpoints += 1;
        let ok = match sp {
            Ok(sp) => sim
                .autopilot_mut()
                .set_offboard_setpoint(sp, now_ns)
                .is_ok(),
            Err(_) => false,
        };
        if !ok {
            self.stats.rejected_setpoints += 1;
        }
    }

    fn ack(&mut self, command: MavCmd, (result, reason): Outcome, out: &mut Vec<MavMessage>) {
        out.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
        }));
        if let Some(r) = reason {
            let sev = if result == MavResult::MAV_RESULT_UNSUPPORTED {
                MavSeverity::MAV_SEVERITY_INFO
            } else {
                MavSeverity::MAV_SEVERITY_WARNING
            };
            out.push(telemetry::statustext(sev, &r));
        }
    }

    // GET_MESSAGE_INTERVAL / REQUEST_AUTOPILOT_CAPABILITIES are deprecated but still sent.
    #[allow(deprecated)]
    fn command(
        &mut self,
        cmd: MavCmd,
        p: [f32; 7],
        sim: &mut Sim,
        now_ns: u64,
        out: &mut Vec<MavMessage>,
    ) {
        self.stats.commands += 1;
        let mut extra = Vec::new();
        let outcome = match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.arm_disarm(p[0], p[1], sim),
            MavCmd::MAV_CMD_NAV_TAKEOFF => self.takeoff(p[6], sim),
            MavCmd::MAV_CMD_NAV_LAND => {
                sim.autopilot_mut().land();
                accepted()
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let base = p[0];
                if !base.is_finite() || (base as u32) & 1 == 0 {
                    denied("set mode denied: only PX4 custom modes are supported".into())
                } else if !(p[1].is_finite() && p[2].is_finite()) {
                    denied("set mode denied: mode is not a number".into())
                } else {
                    let mode = Px4Mode::new(p[1].round() as u8, p[2].round() as u8);
                    self.set_mode(mode, sim, now_ns)
                }
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => match message_id(p[0]) {
                None => denied(format!("message interval: bad message id {}", p[0])),
                Some(id) => match self.streams.set_interval(id, p[1] as f64, now_ns) {
                    Ok(()) => accepted(),
                    Err(e) => denied(format!("message interval denied: {e}")),
                },
            },
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => match message_id(p[0]) {
                Some(id) => {
                    let interval_us = self.streams.interval_us(id).unwrap_or(0);
                    extra.push(MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                        interval_us,
                        message_id: id.min(u16::MAX as u32) as u16,
                    }));
                    accepted()
                }
                None => denied(format!("message interval: bad message id {}", p[0])),
            },
            MavCmd::MAV_CMD_REQUEST_MESSAGE => match message_id(p[0]) {
                Some(id) => match self.make_message(id, sim, now_ns) {
                    Some(m) => {
                        extra.push(m);
                        accepted()
                    }
                    None => denied(format!("request message: message id {id} not available")),
                },
                None => denied(format!("request message: bad message id {}", p[0])),
            },
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                extra.push(telemetry::autopilot_version(self.cfg.system_id));
                accepted()
            }
            other => (
                MavResult::MAV_RESULT_UNSUPPORTED,
                Some(format!("command {other:?} is not supported")),
            ),
        };
        self.ack(cmd, outcome, out);
        out.extend(extra);
    }

    fn arm_disarm(&mut self, action: f32, force: f32, sim: &mut Sim) -> Outcome {
        let ap = sim.autopilot_mut();
        if action == 1.0 {
            match ap.arm() {
                Ok(()) => accepted(),
                Err(e) => rejected("arming", e),
            }
        } else if action == 0.0 {
            match ap.disarm(force == FORCE_MAGIC) {
                Ok(()) => accepted(),
                Err(e) => rejected("disarming", e),
            }
        } else {
            denied(format!("arm/disarm: param1 must be 0 or 1, got {action}"))
        }
    }

    /// MAV_CMD_NAV_TAKEOFF param7: AMSL altitude (PX4); NaN → the default above home.
    fn takeoff(&mut self, altitude_amsl: f32, sim: &mut Sim) -> Outcome {
        let relative = if altitude_amsl.is_nan() {
            self.cfg.default_takeoff_altitude
        } else {
            let reference = sim.config().sensors.baro.reference_altitude_amsl;
            let home_amsl = reference - sim.autopilot().home().z;
            altitude_amsl as f64 - home_amsl
        };
        match sim.autopilot_mut().takeoff(relative) {
            Ok(()) => accepted(),
            Err(e) => rejected("takeoff", e),
        }
    }

    fn set_mode(&mut self, mode: Px4Mode, sim: &mut Sim, now_ns: u64) -> Outcome {
        let ap = sim.autopilot_mut();
        let already = Px4Mode::from_nav(ap.nav_mode()) == mode;
        match (mode.main, mode.sub) {
            (px4::MAIN_OFFBOARD, _) => match ap.enter_offboard(now_ns) {
                Ok(()) => accepted(),
                Err(e) => rejected("switching to OFFBOARD", e),
            },
            (px4::MAIN_AUTO, px4::AUTO_LOITER) => {
                if !already {
                    ap.hold();
                }
                accepted()
            }
            (px4::MAIN_AUTO, px4::AUTO_LAND) => {
                if !already {
                    ap.land();
                }
                accepted()
            }
            (px4::MAIN_AUTO, px4::AUTO_TAKEOFF) => {
                if already {
                    accepted()
                } else {
                    match ap.takeoff(self.cfg.default_takeoff_altitude) {
                        Ok(()) => accepted(),
                        Err(e) => rejected("switching to AUTO.TAKEOFF", e),
                    }
                }
            }
            _ if mode.is_manual() => denied(format!(
                "{} needs manual control input, which the simulator does not take",
                mode.name()
            )),
            _ => denied(format!(
                "mode {} (main {}, sub {}) is not available in the simulator",
                mode.name(),
                mode.main,
                mode.sub
            )),
        }
    }

    /// Build message `id` now (streams, REQUEST_MESSAGE).
    fn make_message(&mut self, id: u32, sim: &Sim, now_ns: u64) -> Option<MavMessage> {
        let m = match id {
            HEARTBEAT_DATA::ID => telemetry::heartbeat(sim.autopilot()),
            SYS_STATUS_DATA::ID => telemetry::sys_status(&self.battery, self.stats.malformed),
            BATTERY_STATUS_DATA::ID => telemetry::battery_status(&self.battery),
            EXTENDED_SYS_STATE_DATA::ID => telemetry::extended_sys_state(sim.autopilot()),
            ATTITUDE_DATA::ID => telemetry::attitude(sim),
            ATTITUDE_QUATERNION_DATA::ID => telemetry::attitude_quaternion(sim),
            LOCAL_POSITION_NED_DATA::ID => telemetry::local_position_ned(sim),
            DISTANCE_SENSOR_DATA::ID => telemetry::distance_sensor(sim, now_ns),
            ALTITUDE_DATA::ID => telemetry::altitude(sim),
            AUTOPILOT_VERSION_DATA::ID => telemetry::autopilot_version(self.cfg.system_id),
            HIGHRES_IMU_DATA::ID => {
                let s = sim.sensors();
                let fresh_imu = self.last_imu_ns != Some(s.imu.stamp_ns);
                let fresh_baro = self.last_baro_ns != Some(s.baro.stamp_ns);
                self.last_imu_ns = Some(s.imu.stamp_ns);
                self.last_baro_ns = Some(s.baro.stamp_ns);
                telemetry::highres_imu(sim, fresh_imu, fresh_baro)
            }
            _ => return None,
        };
        Some(m)
    }

    /// Remember the autopilot state so `poll_telemetry` only reports autonomous changes.
    fn sync_state(&mut self, sim: &Sim) {
        let ap = sim.autopilot();
        self.last_nav = ap.nav_mode();
        self.last_armed = ap.is_armed();
        self.last_landed = ap.is_landed();
    }

    /// Texts for what the autopilot did on its own since the last call.
    fn state_texts(&mut self, sim: &Sim, now_ns: u64) {
        let ap = sim.autopilot();
        let (nav, armed, landed) = (ap.nav_mode(), ap.is_armed(), ap.is_landed());
        let warn = MavSeverity::MAV_SEVERITY_WARNING;
        let info = MavSeverity::MAV_SEVERITY_INFO;
        if self.last_nav == NavMode::Offboard && nav != NavMode::Offboard {
            self.pending.push(telemetry::statustext(
                warn,
                "Failsafe: offboard control lost, holding position",
            ));
        } else if self.last_nav == NavMode::Takeoff && nav == NavMode::Hold {
            self.pending
                .push(telemetry::statustext(info, "Takeoff complete, holding"));
        }
        if landed && !self.last_landed {
            self.pending
                .push(telemetry::statustext(info, "Landing detected"));
        }
        if self.last_armed && !armed {
            self.pending.push(telemetry::statustext(
                info,
                if landed {
                    "Disarmed by landing or idle timeout"
                } else {
                    "Disarmed"
                },
            ));
        }
        let up = self.gcs_connected(now_ns);
        if up != self.link_up {
            // The first connection is silent (as PX4); a loss and a regain are announced.
            if up {
                if self.link_lost_once {
                    self.pending
                        .push(telemetry::statustext(info, "Data link regained"));
                }
            } else {
                self.pending.push(telemetry::statustext(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Data link lost",
                ));
                self.link_lost_once = true;
            }
            self.link_up = up;
        }
        self.sync_state(sim);
    }

    /// The periodic messages due at `now_ns` (call after every physics step), plus status texts.
    pub fn poll_telemetry(&mut self, sim: &Sim, now_ns: u64) -> Vec<MavMessage> {
        self.battery
            .update(now_ns, &sim.truth().motor_speed, sim.vehicle().rotor.c_q);
        self.state_texts(sim, now_ns);
        let mut out = std::mem::take(&mut self.pending);
        for id in self.streams.due(now_ns) {
            if let Some(m) = self.make_message(id, sim, now_ns) {
                out.push(m);
            }
        }
        out
    }
}

/// A message id from a float command parameter (integral, in MAVLink's 24-bit id range).
fn message_id(p: f32) -> Option<u32> {
    (p.is_finite() && p >= 0.0 && p.fract() == 0.0 && p < 16_777_216.0).then_some(p as u32)
}
