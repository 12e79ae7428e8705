//! [`Gateway`]: the whole protocol logic, no I/O. Feed it what arrives (MAVLink messages, bus
//! messages) and call [`Gateway::tick`] often (≥ the setpoint rate); it returns the MAVLink
//! messages to send and the reports to log. Time is a parameter (ns, monotonic), so tests run
//! on a fake clock.

use std::collections::VecDeque;

use crate::autopilot::{self, AutopilotKind, Recognised, WantedMode, flight_mode};
use crate::codec::DecodeStats;
use crate::commander::{CommandSpec, Commander, Outcome, Purpose, result_name};
use crate::link_loss::{Decision, LinkLoss};
use crate::config::{AutopilotExpectation, ControllerLand, GatewayConfig, OwnType, SetpointClock, SetpointType};
use crate::setpoint::{Sent, Shaper, VehicleNow};
use crate::telemetry::Telemetry;
use crate::watchdog::{Supervision, Watchdog};
use crate::GatewayError;
use mavlink::dialects::ardupilotmega::{
    self as apm, COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavState, MavType,
    VISION_POSITION_ESTIMATE_DATA,
};
use mavlink::{MavHeader, MessageData};
use vnav_schemas::{
    ControlMode, ControllerCommand, FlightMode, GroundLink, LinkStatus, MissionAction, MissionCommand, MissionPlan, Nav,
    Stamp, VehicleState, VoPose, VoStatus,
};

/// Setpoints must have streamed this long before OFFBOARD / GUIDED_NOGPS is requested (PX4
/// refuses OFFBOARD without a stream; 0.5 s is > 2 Hz × its 1 s check with margin).
const STREAM_BEFORE_MODE_NS: u64 = 500_000_000;
/// A new controller command goes out at once unless another command's setpoint left less
/// than this ago (a burst: its newest goes out with the stream's next slot).
const MIN_SETPOINT_GAP_NS: u64 = 5_000_000;
/// How often a HEARTBEAT is asked for until the autopilot is found.
const HEARTBEAT_REQUEST_PERIOD_NS: u64 = 200_000_000;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info,
    Warn,
    Error,
}

/// Something a person should read: a refusal, a failsafe, a link change.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Report {
    pub level: Level,
    pub text: String,
}

/// What a call produced.
#[derive(Debug, Default)]
pub struct Output {
    pub mav: Vec<MavMessage>,
    pub reports: Vec<Report>,
    /// The data stamps (the stamp of the pose a command was computed from, i.e. the camera's
    /// exposure) of the setpoints in `mav` sent for a fresh controller command: with the
    /// time the bytes leave, the latency exposure → setpoint on the wire.
    pub command_setpoints: Vec<u64>,
}

impl Output {
    fn info(&mut self, t: impl Into<String>) {
        self.reports.push(Report { level: Level::Info, text: t.into() });
    }
    fn warn(&mut self, t: impl Into<String>) {
        self.reports.push(Report { level: Level::Warn, text: t.into() });
    }
    fn error(&mut self, t: impl Into<String>) {
        self.reports.push(Report { level: Level::Error, text: t.into() });
    }
}

/// Where the flight is, from the gateway's side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// No flight of ours (on the ground, or handed back to the autopilot after a refusal).
    Idle,
    /// Running the start sequence (mode, arm, take-off).
    Starting,
    /// Airborne at the mission altitude, the controller's stream awaited before the mode switch.
    WaitStream,
    /// In OFFBOARD / GUIDED(_NOGPS), following the controller.
    Flying,
    /// Mission paused: hovering on our own setpoints.
    Paused,
    /// Landing commanded; until the autopilot reports landed or disarms.
    Landing,
    /// The ground link stayed lost: flying to the take-off point on position setpoints.
    Returning,
}

#[derive(Clone, Debug, PartialEq)]
enum Step {
    Command { spec: CommandSpec, issued: bool },
    /// `climbing`: the autopilot has shown its take-off mode (PX4 AUTO.TAKEOFF) since.
    WaitAltitude { target_m: f64, deadline_ns: u64, climbing: bool },
    WaitStream,
    /// PX4: wait (up to the deadline) for the AMSL reference its take-off altitude needs.
    WaitAmsl { deadline_ns: u64 },
    /// NAV_TAKEOFF, its parameters computed when issued (PX4's AMSL reference).
    Takeoff { alt: f64 },
}

/// Counters beyond `LinkStatus`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GatewayStats {
    pub received: u64,
    /// From a system that is not our autopilot (or a second autopilot).
    pub foreign: u64,
    /// Valid messages we do not use.
    pub unhandled: u64,
    pub decode: DecodeStats,
    pub setpoints: u64,
    pub vision: u64,
    pub commands: u64,
    pub refusals: u64,
}

pub struct Gateway {
    cfg: GatewayConfig,
    boot_ns: u64,
    kind: Option<AutopilotKind>,
    target: Option<(u8, u8)>,
    heartbeat: Option<HEARTBEAT_DATA>,
    last_hb_ns: Option<u64>,
    connected: bool,
    next_heartbeat_ns: u64,
    telemetry: Telemetry,
    home_amsl: Option<f64>,
    shaper: Shaper,
    watchdog: Watchdog,
    last_cmd: Option<ControllerCommand>,
    last_setpoint_ns: Option<u64>,
    /// When a setpoint last went out for a fresh command (the burst coalescing).
    last_command_setpoint_ns: Option<u64>,
    /// The data stamp of the newest command whose setpoint has not gone out yet.
    unsent_command: Option<u64>,
    next_setpoint_ns: Option<u64>,
    last_sent: Option<Sent>,
    stream_since: Option<u64>,
    phase: Phase,
    steps: VecDeque<Step>,
    commander: Commander,
    mission_altitude: Option<f64>,
    stats: GatewayStats,
    state_seq: u64,
    reported_unsupported: bool,
    reported_mismatch: bool,
    reported_supervision: Supervision,
    link_loss: LinkLoss,
    /// Where the mission took off (north, east: local position), the return's target.
    home: Option<[f64; 2]>,
    /// The return's altitude (NED down), held from where the return began.
    return_down: Option<f64>,
    /// Paused by a lost ground link (not the operator): resumes with the link and the
    /// controller's stream.
    paused_by_link: bool,
    /// The link is back: resume at the controller's next command.
    resume_on_command: bool,
    next_heartbeat_request_ns: Option<u64>,
}

fn step_cmd(cmd: MavCmd, params: [f32; 7], what: String) -> Step {
    Step::Command { spec: CommandSpec { cmd, params, what, purpose: Purpose::Step }, issued: false }
}

impl Gateway {
    pub fn new(cfg: GatewayConfig, now_ns: u64) -> Result<Self, GatewayError> {
        cfg.validate()?;
        let cfg_link_loss = cfg.link_loss.clone();
        Ok(Gateway {
            shaper: Shaper::new(&cfg),
            watchdog: Watchdog::new(cfg.stale_ms, cfg.land_after_ms),
            commander: Commander::new(cfg.command_timeout_ms, cfg.command_retries),
            cfg,
            boot_ns: now_ns,
            kind: None,
            target: None,
            heartbeat: None,
            last_hb_ns: None,
            connected: false,
            next_heartbeat_ns: now_ns,
            telemetry: Telemetry::default(),
            home_amsl: None,
            last_cmd: None,
            last_setpoint_ns: None,
            last_command_setpoint_ns: None,
            unsent_command: None,
            next_setpoint_ns: None,
            last_sent: None,
            stream_since: None,
            phase: Phase::Idle,
            steps: VecDeque::new(),
            mission_altitude: None,
            stats: GatewayStats::default(),
            state_seq: 0,
            reported_unsupported: false,
            reported_mismatch: false,
            reported_supervision: Supervision::Idle,
            link_loss: LinkLoss::new(cfg_link_loss),
            home: None,
            return_down: None,
            paused_by_link: false,
            resume_on_command: false,
            next_heartbeat_request_ns: None,
        })
    }

    pub fn config(&self) -> &GatewayConfig {
        &self.cfg
    }
    pub fn phase(&self) -> Phase {
        self.phase
    }
    pub fn autopilot(&self) -> Option<AutopilotKind> {
        self.kind
    }
    pub fn connected(&self) -> bool {
        self.connected
    }
    pub fn stats(&self) -> GatewayStats {
        self.stats
    }
    /// The last setpoint as it went out (after the clamps).
    pub fn last_sent(&self) -> Option<Sent> {
        self.last_sent
    }
    pub fn supervision(&self, now_ns: u64) -> Supervision {
        self.watchdog.state(now_ns)
    }

    fn armed(&self) -> bool {
        self.heartbeat.as_ref().is_some_and(autopilot::is_armed)
    }

    fn custom_mode(&self) -> u32 {
        self.heartbeat.as_ref().map(|h| h.custom_mode).unwrap_or(0)
    }

    fn name(&self) -> &'static str {
        self.kind.map(|k| k.name()).unwrap_or("autopilot")
    }

    fn time_boot_ms(&self, now_ns: u64) -> u32 {
        (now_ns.saturating_sub(self.boot_ns) / 1_000_000) as u32
    }

    fn vehicle_now(&self, now_ns: u64) -> VehicleNow {
        VehicleNow {
            yaw: self.telemetry.attitude.yaw,
            climb_rate: self.telemetry.climb_rate(now_ns),
            airborne: self.armed() && !self.telemetry.landed(self.armed()),
            altitude: self.telemetry.altitude(now_ns),
        }
    }

    /// Decoder counters from the transport (they reach `LinkStatus::packets_malformed`).
    pub fn on_decode_stats(&mut self, stats: DecodeStats) {
        self.stats.decode = stats;
    }

    /// `mission/plan`: its altitude is the take-off altitude of the next Start.
    pub fn on_plan(&mut self, plan: &MissionPlan) {
        if plan.altitude_m.is_finite() && plan.altitude_m > 0.0 {
            self.mission_altitude = Some(plan.altitude_m);
        }
    }

    // ------------------------------------------------------------ MAVLink in

    pub fn on_mavlink(&mut self, now_ns: u64, header: &MavHeader, msg: &MavMessage, out: &mut Output) {
        self.stats.received += 1;
        if let MavMessage::HEARTBEAT(hb) = msg {
            self.on_heartbeat(now_ns, header, hb, out);
            return;
        }
        let Some(target) = self.target else {
            self.stats.foreign += 1;
            return;
        };
        if header.system_id != target.0 as u32 {
            self.stats.foreign += 1;
            return;
        }
        match msg {
            MavMessage::COMMAND_ACK(ack) => {
                if let Some(o) = self.commander.on_ack(now_ns, ack) {
                    self.on_outcome(now_ns, o, out);
                }
            }
            MavMessage::STATUSTEXT(t) => {
                let text = t.text.to_str().unwrap_or("").trim_end_matches('\0').to_string();
                out.info(format!("{} says: {text}", self.name()));
            }
            MavMessage::ALTITUDE(a) => {
                if a.altitude_amsl.is_finite() && a.altitude_local.is_finite() {
                    self.home_amsl = Some((a.altitude_amsl - a.altitude_local) as f64);
                }
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                // In f64: garbage (or a hostile peer) near i32::MIN/MAX must not overflow.
                self.home_amsl = Some((g.alt as f64 - g.relative_alt as f64) / 1000.0);
            }
            m => {
                if !self.telemetry.update(now_ns, m) {
                    self.stats.unhandled += 1;
                }
            }
        }
    }

    fn on_heartbeat(&mut self, now_ns: u64, header: &MavHeader, hb: &HEARTBEAT_DATA, out: &mut Output) {
        let kind = match autopilot::recognise(hb) {
            Recognised::NotAutopilot => {
                // A GCS or companion: not for us, not an error.
                return;
            }
            Recognised::Unsupported(a, t) => {
                if !self.reported_unsupported {
                    self.reported_unsupported = true;
                    out.error(format!(
                        "system {} is {a:?} on a {t:?}: only PX4 and ArduPilot copters are flown; ignored",
                        header.system_id
                    ));
                }
                self.stats.foreign += 1;
                return;
            }
            Recognised::Autopilot(k) => k,
        };
        if self.target.is_none() {
            let Ok(sysid) = u8::try_from(header.system_id) else {
                self.stats.foreign += 1;
                return;
            };
            if self.cfg.target_system != 0 && sysid != self.cfg.target_system {
                self.stats.foreign += 1;
                return;
            }
            let expected = match self.cfg.autopilot {
                AutopilotExpectation::Auto => None,
                AutopilotExpectation::Px4 => Some(AutopilotKind::Px4),
                AutopilotExpectation::Ardupilot => Some(AutopilotKind::ArduCopter),
            };
            if expected.is_some_and(|e| e != kind) {
                if !self.reported_mismatch {
                    self.reported_mismatch = true;
                    out.error(format!(
                        "expected {} but system {} says it is {}: not flying it (config `autopilot`)",
                        expected.map(|e| e.name()).unwrap_or(""),
                        header.system_id,
                        kind.name()
                    ));
                }
                self.stats.foreign += 1;
                return;
            }
            let comp = if header.component_id == 0 { self.cfg.target_component } else { header.component_id };
            self.target = Some((sysid, comp));
            self.kind = Some(kind);
            out.info(format!("{} autopilot found: system {} component {comp}", kind.name(), header.system_id));
        }
        let target = self.target.unwrap_or_default();
        if (header.system_id, header.component_id) != (target.0 as u32, target.1) {
            self.stats.foreign += 1;
            return;
        }
        let was_armed = self.armed();
        let landed_before = self.telemetry.landed(was_armed);
        self.heartbeat = Some(hb.clone());
        self.last_hb_ns = Some(now_ns);
        if autopilot::is_armed(hb) && !was_armed && landed_before {
            self.telemetry.rezero_baro();
        }
        if !self.connected {
            self.connected = true;
            out.info(format!("link to {} up", kind.name()));
            self.request_intervals();
            self.take_up_a_flight(kind, hb, out);
        }
    }

    /// A gateway (re)started while the vehicle flies on our setpoints (the launcher restarted
    /// it after a crash or kill -9): armed and in the mode our setpoints fly, it goes on
    /// following the controller at once (Flying), so the setpoint stream resumes before the
    /// autopilot's offboard timeout and the controller's landing is handed over as usual. No
    /// arming, no take-off, no mode request.
    fn take_up_a_flight(&mut self, kind: AutopilotKind, hb: &HEARTBEAT_DATA, out: &mut Output) {
        let ours = match (kind, self.cfg.setpoint_type) {
            (AutopilotKind::Px4, _) => WantedMode::Offboard,
            (AutopilotKind::ArduCopter, SetpointType::Attitude) => WantedMode::GuidedNoGps,
            (AutopilotKind::ArduCopter, SetpointType::Velocity) => WantedMode::Guided,
        };
        if self.phase == Phase::Idle && autopilot::is_armed(hb) && ours.is_shown_by(kind, hb.custom_mode) {
            self.phase = Phase::Flying;
            out.warn(format!("{} is armed and in {}: taking the flight up as it is (no arm, no take-off)", kind.name(), ours.name(kind)));
        }
    }

    /// Until the autopilot is found: ask for its HEARTBEAT (MAV_CMD_REQUEST_MESSAGE, to the
    /// configured system or all) instead of waiting up to a second for the next one. A
    /// gateway restarted mid-flight then has its target before the autopilot's offboard
    /// timeout (0.5 s) runs out.
    fn request_heartbeat(&mut self, now_ns: u64, out: &mut Output) {
        if self.target.is_some() || self.next_heartbeat_request_ns.is_some_and(|t| now_ns < t) {
            return;
        }
        self.next_heartbeat_request_ns = Some(now_ns + HEARTBEAT_REQUEST_PERIOD_NS);
        out.mav.push(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: self.cfg.target_system,
            target_component: 0,
            command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            param1: HEARTBEAT_DATA::ID as f32,
            ..Default::default()
        }));
    }

    fn request_intervals(&mut self) {
        let t = &self.cfg.telemetry;
        let list: [(u32, &str, f64); 7] = [
            // Its AMSL minus local altitude is the AMSL of the local origin: PX4's take-off
            // altitude. First, so that it is known by the time a take-off is asked for.
            (apm::ALTITUDE_DATA::ID, "ALTITUDE", 1.0),
            (apm::ATTITUDE_DATA::ID, "ATTITUDE", t.attitude_hz),
            (apm::HIGHRES_IMU_DATA::ID, "HIGHRES_IMU", t.highres_imu_hz),
            (apm::LOCAL_POSITION_NED_DATA::ID, "LOCAL_POSITION_NED", t.local_position_ned_hz),
            (apm::DISTANCE_SENSOR_DATA::ID, "DISTANCE_SENSOR", t.distance_sensor_hz),
            (apm::SYS_STATUS_DATA::ID, "SYS_STATUS", t.sys_status_hz),
            (apm::EXTENDED_SYS_STATE_DATA::ID, "EXTENDED_SYS_STATE", t.extended_sys_state_hz),
        ];
        for (id, name, hz) in list {
            if hz > 0.0 {
                self.commander.push(CommandSpec {
                    cmd: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    params: [id as f32, (1e6 / hz) as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                    what: format!("SET_MESSAGE_INTERVAL {name} {hz} Hz"),
                    purpose: Purpose::Housekeeping,
                });
            }
        }
    }

    fn on_outcome(&mut self, now_ns: u64, o: Outcome, out: &mut Output) {
        let name = self.name();
        match o {
            Outcome::Accepted(spec) => {
                if spec.purpose == Purpose::Step {
                    out.info(format!("{name} accepted {}", spec.what));
                    // (Compared by id and words: NaN parameters never compare equal.)
                    if matches!(self.steps.front(), Some(Step::Command { spec: s, issued: true })
                        if s.cmd == spec.cmd && s.what == spec.what)
                    {
                        self.steps.pop_front();
                    }
                    self.advance(now_ns, out);
                }
            }
            Outcome::Refused(spec, r) => {
                self.stats.refusals += 1;
                let text = format!("{name} refused {}: {}", spec.what, result_name(r));
                match spec.purpose {
                    Purpose::Housekeeping => out.warn(text),
                    Purpose::Step => {
                        out.error(text);
                        self.step_failed(now_ns, out);
                    }
                }
            }
            Outcome::NoAnswer(spec) => {
                let text = format!(
                    "no COMMAND_ACK from {name} for {} after {} tries",
                    spec.what,
                    self.cfg.command_retries + 1
                );
                match spec.purpose {
                    Purpose::Housekeeping => out.warn(text),
                    Purpose::Step => {
                        out.error(text);
                        self.step_failed(now_ns, out);
                    }
                }
            }
        }
    }

    /// A flight step failed: the autopilot keeps control (its own hold when airborne).
    fn step_failed(&mut self, _now_ns: u64, out: &mut Output) {
        self.steps.clear();
        match self.phase {
            Phase::Landing => {
                out.error(format!("landing not accepted: {} keeps its current mode; land it by hand", self.name()))
            }
            Phase::Starting | Phase::WaitStream => {
                out.warn("mission start abandoned");
                self.phase = Phase::Idle;
            }
            _ => self.phase = Phase::Idle,
        }
    }

    // ------------------------------------------------------------ bus in

    /// `controller/command`.
    pub fn on_command(&mut self, now_ns: u64, cmd: &ControllerCommand, out: &mut Output) {
        self.watchdog.command(now_ns);
        if self.resume_on_command && self.phase == Phase::Paused {
            out.info("ground link back, controller commands too: mission resumed");
            self.phase = Phase::Flying;
            self.paused_by_link = false;
        }
        self.resume_on_command = false;
        // The time between the commands' data: the shaper's slew limits then hold in the
        // vehicle's time also when that runs faster than the wall clock (lock-step).
        let data_dt = self
            .last_cmd
            .as_ref()
            .filter(|p| cmd.stamp.stamp_ns > p.stamp.stamp_ns)
            .map(|p| ((cmd.stamp.stamp_ns - p.stamp.stamp_ns) as f64 * 1e-9).min(0.2));
        self.last_cmd = Some(cmd.clone());
        if cmd.mode == ControlMode::Land && self.armed() && !matches!(self.phase, Phase::Landing | Phase::Idle) {
            let handover = match self.cfg.controller_land {
                ControllerLand::Autopilot => true,
                ControllerLand::Setpoints => {
                    let touchdown = cmd.nav == Nav::default();
                    let low = self.telemetry.altitude(now_ns).is_some_and(|a| a <= self.cfg.land_handover_altitude_m);
                    touchdown || low
                }
            };
            if handover {
                out.info(format!("the controller is landing: {} lands", self.name()));
                self.start_land(now_ns, out);
                return;
            }
        }
        // A fresh command goes out at once, whenever the wall-clock stream last sent (new
        // data beats a repeat of the old); only a burst of commands (a stalled controller
        // catching up) is coalesced, its newest command going out with the next slot.
        let gap_ok = self.cfg.setpoint_clock == SetpointClock::Commands
            || self.last_command_setpoint_ns.is_none_or(|t| now_ns.saturating_sub(t) >= MIN_SETPOINT_GAP_NS);
        self.unsent_command = Some(cmd.stamp.stamp_ns);
        if self.stream(now_ns, gap_ok, data_dt, out) && gap_ok {
            self.last_command_setpoint_ns = Some(now_ns);
        }
    }

    /// `vo/pose` → VISION_POSITION_ESTIMATE (not while VO is lost: a lost pose would pull the
    /// autopilot's estimator to a wrong place).
    pub fn on_pose(&mut self, _now_ns: u64, pose: &VoPose, out: &mut Output) {
        if !self.cfg.send_vision || !self.connected || pose.status == VoStatus::Lost {
            return;
        }
        let ok = pose.position.iter().all(|v| v.is_finite())
            && [pose.attitude.roll, pose.attitude.pitch, pose.attitude.yaw].iter().all(|v| v.is_finite());
        if !ok {
            return;
        }
        self.stats.vision += 1;
        out.mav.push(MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
            usec: pose.stamp.stamp_ns / 1000,
            x: pose.position[0] as f32,
            y: pose.position[1] as f32,
            z: pose.position[2] as f32,
            roll: pose.attitude.roll as f32,
            pitch: pose.attitude.pitch as f32,
            yaw: pose.attitude.yaw as f32,
        }));
    }

    /// `mission/command`.
    pub fn on_mission(&mut self, now_ns: u64, m: &MissionCommand, out: &mut Output) {
        match m.action {
            MissionAction::Start => self.start_mission(now_ns, out),
            MissionAction::Pause => {
                if self.phase == Phase::Flying {
                    out.info("mission paused: hovering");
                    self.phase = Phase::Paused;
                } else {
                    out.warn(format!("pause ignored: not flying the mission ({:?})", self.phase));
                }
            }
            MissionAction::Resume => {
                if self.phase == Phase::Paused {
                    out.info("mission resumed");
                    self.phase = Phase::Flying;
                    self.paused_by_link = false;
                } else {
                    out.warn(format!("resume ignored: not paused ({:?})", self.phase));
                }
            }
            MissionAction::Land => {
                if self.armed() && self.phase != Phase::Landing {
                    out.info("mission land");
                    self.start_land(now_ns, out);
                } else {
                    out.warn("land ignored: not flying");
                }
            }
            MissionAction::Abort => {
                if self.connected && (self.armed() || self.phase != Phase::Idle) {
                    out.warn("mission abort: landing now");
                    self.start_land(now_ns, out);
                } else {
                    out.warn("abort: nothing is flying");
                    self.steps.clear();
                    self.phase = Phase::Idle;
                }
            }
        }
    }

    fn start_mission(&mut self, now_ns: u64, out: &mut Output) {
        let Some(kind) = self.kind.filter(|_| self.connected) else {
            out.error("mission start refused: no autopilot on the link");
            return;
        };
        match self.phase {
            Phase::Idle | Phase::Landing => {}
            Phase::Paused => {
                out.info("mission resumed");
                self.phase = Phase::Flying;
                return;
            }
            p => {
                out.warn(format!("mission start ignored: already {p:?}"));
                return;
            }
        }
        if self.phase == Phase::Landing {
            self.commander.clear(Some(Purpose::Step));
        }
        let alt = self.mission_altitude.unwrap_or(self.cfg.takeoff_altitude_m);
        self.steps.clear();
        self.watchdog.reset();
        self.shaper.reset();
        let airborne = self.armed() && !self.telemetry.landed(true);
        // The return's target: here, when taking off from here; else the local origin.
        self.home = Some(if airborne { [0.0, 0.0] } else { self.telemetry.local(now_ns).map(|(p, _)| [p[0], p[1]]).unwrap_or([0.0, 0.0]) });
        self.link_loss.reset();
        if airborne {
            out.info(format!("mission start: {} is airborne, taking over from its current position", kind.name()));
        } else {
            out.info(format!("mission start: take-off to {alt:.2} m"));
            let arm = step_cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "ARM".into());
            match kind {
                AutopilotKind::Px4 => {
                    if self.home_amsl.is_none() {
                        self.steps.push_back(Step::WaitAmsl { deadline_ns: now_ns + 2_000_000_000 });
                    }
                    self.steps.push_back(arm);
                    self.steps.push_back(Step::Takeoff { alt });
                }
                AutopilotKind::ArduCopter => {
                    let guided = WantedMode::Guided;
                    let p = guided.set_mode_params(kind);
                    self.steps.push_back(step_cmd(
                        MavCmd::MAV_CMD_DO_SET_MODE,
                        [p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0],
                        format!("SET_MODE {}", guided.name(kind)),
                    ));
                    self.steps.push_back(arm);
                    self.steps.push_back(Step::Takeoff { alt });
                }
            }
            self.steps.push_back(Step::WaitAltitude {
                target_m: alt,
                deadline_ns: now_ns + self.cfg.takeoff_timeout_ms * 1_000_000,
                climbing: false,
            });
        }
        let needs_switch = !(kind == AutopilotKind::ArduCopter && self.cfg.setpoint_type == SetpointType::Velocity);
        if needs_switch {
            self.steps.push_back(Step::WaitStream);
        }
        self.phase = Phase::Starting;
        self.advance(now_ns, out);
    }

    fn start_land(&mut self, now_ns: u64, out: &mut Output) {
        let Some(kind) = self.kind else { return };
        self.steps.clear();
        self.commander.clear(Some(Purpose::Step));
        let step = match kind {
            AutopilotKind::Px4 => step_cmd(
                MavCmd::MAV_CMD_NAV_LAND,
                [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
                "LAND".into(),
            ),
            AutopilotKind::ArduCopter => {
                let p = WantedMode::Land.set_mode_params(kind);
                step_cmd(MavCmd::MAV_CMD_DO_SET_MODE, [p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0], "SET_MODE LAND".into())
            }
        };
        self.steps.push_back(step);
        self.phase = Phase::Landing;
        self.stream_since = None;
        self.advance(now_ns, out);
    }

    /// Runs the step sequence as far as it can go now.
    fn advance(&mut self, now_ns: u64, out: &mut Output) {
        let Some(kind) = self.kind else { return };
        let custom_mode = self.custom_mode();
        while let Some(step) = self.steps.front_mut() {
            match step {
                Step::Command { spec, issued } => {
                    if !*issued {
                        *issued = true;
                        self.commander.push(spec.clone());
                    }
                    return;
                }
                Step::WaitAltitude { target_m, deadline_ns, climbing } => {
                    let alt = self.telemetry.altitude(now_ns);
                    let reached = alt.is_some_and(|a| a >= self.cfg.takeoff_reached_fraction * *target_m);
                    let mode = flight_mode(kind, custom_mode);
                    *climbing |= mode == FlightMode::Takeoff;
                    // PX4 with no AMSL reference climbs to its own take-off altitude, then
                    // holds: AUTO.TAKEOFF seen, then AUTO.LOITER.
                    let px4_done = kind == AutopilotKind::Px4
                        && *climbing
                        && mode == FlightMode::Hold
                        && alt.is_some_and(|a| a > 0.5);
                    if reached || px4_done {
                        out.info(format!("take-off done at {:.2} m", alt.unwrap_or(0.0)));
                        self.steps.pop_front();
                        continue;
                    }
                    if now_ns > *deadline_ns {
                        let target = *target_m;
                        out.error(format!(
                            "take-off did not reach {:.2} m within {:.0} s (altitude {}): landing",
                            self.cfg.takeoff_reached_fraction * target,
                            self.cfg.takeoff_timeout_ms as f64 / 1000.0,
                            alt.map(|a| format!("{a:.2} m")).unwrap_or_else(|| "unknown".into())
                        ));
                        self.start_land(now_ns, out);
                    }
                    return;
                }
                Step::WaitAmsl { deadline_ns } => {
                    if self.home_amsl.is_none() && now_ns < *deadline_ns {
                        return;
                    }
                    self.steps.pop_front();
                }
                Step::Takeoff { alt } => {
                    let alt = *alt;
                    let nan = f32::NAN;
                    let params = match kind {
                        // PX4 reads param7 as AMSL; NaN means its MIS_TAKEOFF_ALT.
                        AutopilotKind::Px4 => {
                            let p7 = match self.home_amsl {
                                Some(h) => (h + alt) as f32,
                                None => {
                                    out.warn("no AMSL reference (ALTITUDE / GLOBAL_POSITION_INT): PX4 takes off to MIS_TAKEOFF_ALT");
                                    nan
                                }
                            };
                            [nan, 0.0, 0.0, nan, nan, nan, p7]
                        }
                        // ArduCopter in GUIDED: param7 is the altitude above home.
                        AutopilotKind::ArduCopter => [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt as f32],
                    };
                    *step = step_cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, params, format!("TAKEOFF to {alt:.2} m"));
                }
                Step::WaitStream => {
                    if self.phase == Phase::Starting {
                        self.phase = Phase::WaitStream;
                        out.info("waiting for the controller's setpoint stream");
                    }
                    let streaming = self.stream_since.is_some_and(|t| now_ns.saturating_sub(t) >= STREAM_BEFORE_MODE_NS)
                        && self.watchdog.state(now_ns) == Supervision::Follow;
                    if !streaming {
                        return;
                    }
                    let mode = match (kind, self.cfg.setpoint_type) {
                        (AutopilotKind::Px4, _) => WantedMode::Offboard,
                        (AutopilotKind::ArduCopter, SetpointType::Attitude) => WantedMode::GuidedNoGps,
                        (AutopilotKind::ArduCopter, SetpointType::Velocity) => WantedMode::Guided,
                    };
                    let p = mode.set_mode_params(kind);
                    *step = step_cmd(
                        MavCmd::MAV_CMD_DO_SET_MODE,
                        [p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0],
                        format!("SET_MODE {}", mode.name(kind)),
                    );
                }
            }
        }
        match self.phase {
            Phase::Starting | Phase::WaitStream => {
                out.info(format!("flying: following the controller ({})", self.name()));
                self.phase = Phase::Flying;
            }
            _ => {}
        }
    }

    // ------------------------------------------------------------ time

    /// Heartbeat, link watch, command retries, the step sequence, failsafes and the setpoint
    /// stream. Call at ≥ the setpoint rate (the binary ticks at 100 Hz).
    pub fn tick(&mut self, now_ns: u64, out: &mut Output) {
        if now_ns >= self.next_heartbeat_ns {
            out.mav.push(self.own_heartbeat());
            let period = (1e9 / self.cfg.heartbeat_hz) as u64;
            self.next_heartbeat_ns = (self.next_heartbeat_ns + period).max(now_ns + period / 2);
        }
        self.request_heartbeat(now_ns, out);
        if self.connected
            && self.last_hb_ns.is_some_and(|t| now_ns.saturating_sub(t) > self.cfg.link_timeout_ms * 1_000_000)
        {
            self.connected = false;
            out.error(format!(
                "link to {} lost: no HEARTBEAT for {:.1} s",
                self.name(),
                self.cfg.link_timeout_ms as f64 / 1000.0
            ));
            self.commander.clear(None);
            if matches!(self.phase, Phase::Starting | Phase::WaitStream) {
                out.warn("mission start abandoned");
                self.steps.clear();
                self.phase = Phase::Idle;
            }
            // Issued steps are re-sent when the link comes back.
            for s in self.steps.iter_mut() {
                if let Step::Command { issued, .. } = s {
                    *issued = false;
                }
            }
        }
        if !self.connected {
            return;
        }
        let Some(target) = self.target else { return };
        let mut msgs = Vec::new();
        if let Some(o) = self.commander.poll(now_ns, target, &mut msgs) {
            self.on_outcome(now_ns, o, out);
            self.commander.poll(now_ns, target, &mut msgs);
        }
        self.stats.commands = self.commander.sent;
        out.mav.extend(msgs);
        self.advance(now_ns, out);
        if self.phase == Phase::Landing && (!self.armed() || self.telemetry.landed(self.armed())) && self.steps.is_empty() {
            out.info(format!("landed ({})", if self.armed() { "still armed" } else { "disarmed" }));
            self.phase = Phase::Idle;
            self.watchdog.reset();
            self.link_loss.reset();
            self.paused_by_link = false;
        }
        // Say when the stream goes stale and when it is back (once each, while flying).
        let sup = self.watchdog.state(now_ns);
        if sup != self.reported_supervision && self.phase == Phase::Flying {
            match (self.reported_supervision, sup) {
                (Supervision::Follow, Supervision::Hover) => out.warn(format!(
                    "no controller command for {} ms: hovering (level, holding altitude)",
                    self.cfg.stale_ms
                )),
                (Supervision::Hover, Supervision::Follow) => out.info("controller commands are back: following"),
                _ => {}
            }
        }
        self.reported_supervision = sup;
        // Failsafe land: the controller stream started and then stopped for land_after_ms.
        if self.watchdog.state(now_ns) == Supervision::Land
            && self.armed()
            && !self.telemetry.landed(true)
            && !matches!(self.phase, Phase::Landing | Phase::Paused | Phase::Returning)
        {
            out.error(format!(
                "no controller command for {:.1} s: landing",
                self.cfg.land_after_ms as f64 / 1000.0
            ));
            self.watchdog.reset();
            self.start_land(now_ns, out);
        }
        let position = self.telemetry.local(now_ns).map(|(p, _)| p);
        if let Some(d) = self.link_loss.tick(now_ns, self.home.unwrap_or([0.0, 0.0]), position) {
            self.on_link_decision(now_ns, d, out);
        }
        if self.cfg.setpoint_clock == SetpointClock::Wall {
            self.stream(now_ns, false, None, out);
        }
    }

    /// `link/ground` from the vehicle's bridge.
    pub fn on_ground_link(&mut self, now_ns: u64, g: &GroundLink, out: &mut Output) {
        let flying = self.phase == Phase::Flying || (self.phase == Phase::Paused && self.paused_by_link);
        if let Some(d) = self.link_loss.on_ground_link(now_ns, g.connected, flying) {
            self.on_link_decision(now_ns, d, out);
        }
    }

    fn on_link_decision(&mut self, now_ns: u64, d: Decision, out: &mut Output) {
        let hold_s = self.cfg.link_loss.hold_s;
        match d {
            Decision::Hold if self.phase == Phase::Flying => {
                out.warn(format!("ground link lost: holding (hovering) for up to {hold_s:.1} s, then {:?}", self.cfg.link_loss.action));
                self.phase = Phase::Paused;
                self.paused_by_link = true;
            }
            Decision::Resume if self.phase == Phase::Paused && self.paused_by_link => {
                out.info("ground link back: resuming the mission at the controller's next command");
                self.resume_on_command = true;
            }
            Decision::Return(home) if self.armed() && matches!(self.phase, Phase::Paused | Phase::Flying) => {
                let down = self.telemetry.local(now_ns).map(|(p, _)| p[2]).unwrap_or(-self.mission_altitude.unwrap_or(self.cfg.takeoff_altitude_m));
                out.warn(format!(
                    "ground link still lost after {hold_s:.1} s: returning to the take-off point ({:.2}, {:.2}) at {:.2} m",
                    home[0], home[1], -down
                ));
                self.return_down = Some(down);
                self.phase = Phase::Returning;
                self.paused_by_link = false;
            }
            Decision::Land if self.armed() && !matches!(self.phase, Phase::Landing | Phase::Idle) => {
                out.warn(if self.phase == Phase::Returning {
                    "back over the take-off point: landing".to_string()
                } else {
                    format!("ground link still lost after {hold_s:.1} s: landing")
                });
                self.paused_by_link = false;
                self.start_land(now_ns, out);
            }
            _ => {}
        }
    }

    /// The return: a position setpoint over the take-off point, at the setpoint rate.
    fn stream_return(&mut self, now_ns: u64, force: bool, out: &mut Output) -> bool {
        let period = (1e9 / self.cfg.setpoint_hz) as u64;
        let due = self.next_setpoint_ns.is_none_or(|t| now_ns + 500_000 >= t);
        let (Some(target), true) = (self.target, force || due) else { return false };
        let home = self.home.unwrap_or([0.0, 0.0]);
        let down = self.return_down.unwrap_or(-self.cfg.takeoff_altitude_m);
        let msg = crate::link_loss::position_target([home[0], home[1], down], self.telemetry.attitude.yaw, self.time_boot_ms(now_ns), target);
        out.mav.push(msg);
        self.stats.setpoints += 1;
        self.last_setpoint_ns = Some(now_ns);
        self.next_setpoint_ns = Some(now_ns + period);
        true
    }

    fn own_heartbeat(&self) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: match self.cfg.own_type {
                OwnType::Onboard => MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                OwnType::Gcs => MavType::MAV_TYPE_GCS,
            },
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    /// What the stream should carry now, if anything (see the crate docs, "What is sent").
    fn demand(&self, now_ns: u64) -> Option<Nav> {
        if !self.connected || self.kind.is_none() {
            return None;
        }
        let hover = || self.shaper.hover_nav(&self.vehicle_now(now_ns));
        match self.phase {
            Phase::Landing => return None,
            Phase::Paused => return Some(hover()),
            _ => {}
        }
        match self.watchdog.state(now_ns) {
            Supervision::Follow => self
                .last_cmd
                .as_ref()
                .filter(|c| !(c.mode == ControlMode::Land && self.cfg.controller_land == ControllerLand::Autopilot))
                .map(|c| c.nav),
            Supervision::Hover if self.armed() => Some(hover()),
            _ => None,
        }
    }

    /// `data_dt`: the time since the previous command's data, when a command forces the send.
    /// True when a setpoint was sent.
    fn stream(&mut self, now_ns: u64, force: bool, data_dt: Option<f64>, out: &mut Output) -> bool {
        if self.phase == Phase::Returning {
            return self.stream_return(now_ns, force, out);
        }
        let Some(nav) = self.demand(now_ns) else {
            self.stream_since = None;
            return false;
        };
        let period = (1e9 / self.cfg.setpoint_hz) as u64;
        // Phase-locked to the rate, not to the tick: with a 10 ms tick a "≥ period since the
        // last one" rule would send 30 Hz as 25 Hz.
        let due = self.next_setpoint_ns.is_none_or(|t| now_ns + 500_000 >= t);
        if !(force || due) {
            return false;
        }
        let (Some(kind), Some(target)) = (self.kind, self.target) else { return false };
        let dt = data_dt.filter(|_| force).unwrap_or_else(|| {
            self.last_setpoint_ns
                .map(|t| (now_ns.saturating_sub(t)) as f64 * 1e-9)
                .unwrap_or(1.0 / self.cfg.setpoint_hz)
                .min(0.2)
        });
        let now = self.vehicle_now(now_ns);
        let boot_ms = self.time_boot_ms(now_ns);
        let (msg, sent) = self.shaper.setpoint(kind, &nav, &now, dt, boot_ms, target);
        out.mav.push(msg);
        if let Some(stamp) = self.unsent_command.take().filter(|_| self.last_cmd.as_ref().is_some_and(|c| c.nav == nav)) {
            out.command_setpoints.push(stamp);
        }
        self.stats.setpoints += 1;
        self.last_sent = Some(sent);
        self.stream_since.get_or_insert(now_ns);
        self.last_setpoint_ns = Some(now_ns);
        // The next slot: one period after this send at the latest, one period after the
        // previous slot when this send was that slot (keeps the average rate exact).
        self.next_setpoint_ns = Some(match self.next_setpoint_ns {
            Some(t) if t + period > now_ns => (t + period).min(now_ns + period),
            _ => now_ns + period,
        });
        true
    }

    // ------------------------------------------------------------ state out

    /// `vehicle/state` now.
    pub fn vehicle_state(&mut self, now_ns: u64) -> VehicleState {
        self.state_seq += 1;
        let armed = self.armed();
        let mut s = VehicleState {
            stamp: Stamp { seq: self.state_seq, stamp_ns: now_ns },
            armed,
            mode: self.kind.map(|k| flight_mode(k, self.custom_mode())).unwrap_or_default(),
            autopilot: self.kind.map(|k| k.schema()).unwrap_or_default(),
            link: LinkStatus {
                connected: self.connected,
                last_heartbeat_age_ms: self
                    .last_hb_ns
                    .map(|t| (now_ns.saturating_sub(t) / 1_000_000).min(u32::MAX as u64) as u32)
                    .unwrap_or(u32::MAX),
                packets_received: self.stats.received,
                packets_malformed: self.stats.decode.rejected(),
            },
            ..Default::default()
        };
        self.telemetry.fill(now_ns, &mut s);
        s
    }

    /// Whether telemetry changed since the last call (publish `vehicle/state` then).
    pub fn take_state_changed(&mut self) -> bool {
        self.telemetry.take_changed()
    }
}
