//! The gateway state machine on a fake clock against a scripted autopilot.

use crate::config::{GatewayConfig, SetpointType};
use crate::gateway::{Gateway, Level, Output, Phase};
use crate::watchdog::Supervision;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    self as apm, COMMAND_ACK_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavLandedState,
    MavMessage, MavModeFlag, MavResult, MavState, MavType,
};
use vnav_schemas::{ControlMode, ControllerCommand, FlightMode, MissionAction, MissionCommand, Nav, Stamp};

/// The ground link lost mid-flight (link_loss), on this rig.
mod link_loss_flight;

const MS: u64 = 1_000_000;

/// A scripted autopilot: answers commands, keeps armed / mode / altitude.
struct Fake {
    autopilot: MavAutopilot,
    custom_mode: u32,
    armed: bool,
    altitude: f64,
    takeoff_alt: f64,
    /// Sends ALTITUDE (AMSL of the local origin 488 m).
    send_altitude: bool,
    refuse: Option<(MavCmd, MavResult)>,
    commands: Vec<COMMAND_LONG_DATA>,
}

impl Fake {
    fn new(autopilot: MavAutopilot) -> Self {
        Fake { autopilot, custom_mode: 0, armed: false, altitude: 0.0, takeoff_alt: 1.5, send_altitude: true, refuse: None, commands: Vec::new() }
    }

    fn heartbeat(&self) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: self.autopilot,
            base_mode: base,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn telemetry(&self) -> Vec<MavMessage> {
        let mut v = Vec::new();
        if self.send_altitude {
            v.push(MavMessage::ALTITUDE(apm::ALTITUDE_DATA {
                altitude_amsl: 488.0 + self.altitude as f32,
                altitude_local: self.altitude as f32,
                ..Default::default()
            }));
        }
        v.extend([
            MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA { z: -self.altitude as f32, ..Default::default() }),
            MavMessage::EXTENDED_SYS_STATE(apm::EXTENDED_SYS_STATE_DATA {
                landed_state: if self.altitude > 0.05 {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                } else {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                },
                ..Default::default()
            }),
        ]);
        v
    }

    /// Replies to what the gateway sent.
    fn respond(&mut self, sent: &[MavMessage]) -> Vec<MavMessage> {
        let mut r = Vec::new();
        for m in sent {
            let MavMessage::COMMAND_LONG(c) = m else { continue };
            self.commands.push(c.clone());
            // REQUEST_MESSAGE(HEARTBEAT): the message, then the ACK (as PX4 and vnav-sim).
            if c.command == MavCmd::MAV_CMD_REQUEST_MESSAGE && c.param1 == 0.0 {
                r.push(self.heartbeat());
            }
            let result = match self.refuse {
                Some((cmd, res)) if cmd == c.command => res,
                _ => MavResult::MAV_RESULT_ACCEPTED,
            };
            if result == MavResult::MAV_RESULT_ACCEPTED {
                match c.command {
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.armed = c.param1 == 1.0,
                    MavCmd::MAV_CMD_DO_SET_MODE => {
                        self.custom_mode = if self.autopilot == MavAutopilot::MAV_AUTOPILOT_PX4 {
                            ((c.param3 as u32) << 24) | ((c.param2 as u32) << 16)
                        } else {
                            c.param2 as u32
                        }
                    }
                    MavCmd::MAV_CMD_NAV_TAKEOFF => self.altitude = self.takeoff_alt,
                    _ => {}
                }
            }
            r.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command: c.command, result }));
        }
        r
    }

    fn commands_of(&self, cmd: MavCmd) -> Vec<COMMAND_LONG_DATA> {
        self.commands.iter().filter(|c| c.command == cmd).cloned().collect()
    }
}

struct Rig {
    gw: Gateway,
    fake: Fake,
    now: u64,
    reports: Vec<(Level, String)>,
    setpoints: Vec<(u64, MavMessage)>,
    sent: Vec<MavMessage>,
}

const AP: MavHeader = MavHeader { system_id: 1, component_id: 1, sequence: 0 };

impl Rig {
    fn new(cfg: GatewayConfig, autopilot: MavAutopilot) -> Rig {
        Rig {
            gw: Gateway::new(cfg, 0).unwrap(),
            fake: Fake::new(autopilot),
            now: 0,
            reports: Vec::new(),
            setpoints: Vec::new(),
            sent: Vec::new(),
        }
    }

    fn collect(&mut self, out: Output) {
        for r in out.reports {
            self.reports.push((r.level, r.text));
        }
        let replies = self.fake.respond(&out.mav);
        for m in out.mav {
            if matches!(m, MavMessage::SET_ATTITUDE_TARGET(_) | MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)) {
                self.setpoints.push((self.now, m.clone()));
            }
            self.sent.push(m);
        }
        let mut out = Output::default();
        for m in replies {
            self.gw.on_mavlink(self.now, &AP, &m, &mut out);
        }
        if !out.mav.is_empty() || !out.reports.is_empty() {
            self.collect(out);
        }
    }

    /// Runs `ms` of time at a 10 ms tick; heartbeat + telemetry from the autopilot every 100 ms
    /// unless `silent`; controller commands every 33 ms when `cmd` is set.
    fn run(&mut self, ms: u64, cmd: Option<Nav>, silent: bool) {
        let end = self.now + ms * MS;
        while self.now < end {
            self.now += 10 * MS;
            let mut out = Output::default();
            if !silent && self.now.is_multiple_of(100 * MS) {
                self.gw.on_mavlink(self.now, &AP, &self.fake.heartbeat(), &mut out);
                for t in self.fake.telemetry() {
                    self.gw.on_mavlink(self.now, &AP, &t, &mut out);
                }
            }
            if let Some(nav) = cmd
                && self.now.is_multiple_of(30 * MS)
            {
                let c = ControllerCommand { nav, mode: ControlMode::Track, ..Default::default() };
                self.gw.on_command(self.now, &c, &mut out);
            }
            self.gw.tick(self.now, &mut out);
            self.collect(out);
        }
    }

    fn mission(&mut self, action: MissionAction) {
        let mut out = Output::default();
        self.gw.on_mission(self.now, &MissionCommand { action, ..Default::default() }, &mut out);
        self.collect(out);
    }

    fn has_report(&self, level: Level, text: &str) -> bool {
        self.reports.iter().any(|(l, t)| *l == level && t.contains(text))
    }
}

fn nav() -> Nav {
    Nav { roll: 0.05, pitch: -0.1, yaw: 0.0, climb_rate: 0.0 }
}

#[test]
fn px4_start_sequence_arms_takes_off_and_switches_to_offboard_only_once_streaming() {
    let mut r = Rig::new(GatewayConfig::default(), MavAutopilot::MAV_AUTOPILOT_PX4);
    r.run(500, None, false);
    assert!(r.gw.connected());
    assert_eq!(r.gw.autopilot(), Some(crate::autopilot::AutopilotKind::Px4));
    // Seven message intervals requested, one at a time, all acked.
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL).len(), 7);
    let hb = r.sent.iter().find_map(|m| if let MavMessage::HEARTBEAT(h) = m { Some(h.clone()) } else { None }).unwrap();
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
    assert!(r.setpoints.is_empty(), "no setpoint before the controller asks");

    r.mission(MissionAction::Start);
    r.run(1000, None, false);
    let arm = r.fake.commands_of(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    assert_eq!(arm.len(), 1);
    assert_eq!(arm[0].param1, 1.0);
    let to = r.fake.commands_of(MavCmd::MAV_CMD_NAV_TAKEOFF);
    assert_eq!(to.len(), 1);
    // PX4's param7 is AMSL: the local origin's 488 m + 1.5 m.
    assert_eq!(to[0].param7, 489.5);
    assert_eq!(r.gw.phase(), Phase::WaitStream, "{:?}", r.reports);
    assert!(r.fake.commands_of(MavCmd::MAV_CMD_DO_SET_MODE).is_empty(), "no OFFBOARD before the stream");
    assert!(r.setpoints.is_empty());

    // The controller starts: setpoints flow, and after 0.5 s of them OFFBOARD is requested.
    r.run(400, Some(nav()), false);
    assert!(r.fake.commands_of(MavCmd::MAV_CMD_DO_SET_MODE).is_empty());
    r.run(300, Some(nav()), false);
    let modes = r.fake.commands_of(MavCmd::MAV_CMD_DO_SET_MODE);
    assert_eq!(modes.len(), 1);
    assert_eq!((modes[0].param1, modes[0].param2, modes[0].param3), (1.0, 6.0, 0.0));
    r.run(200, Some(nav()), false);
    assert_eq!(r.gw.phase(), Phase::Flying);
    assert_eq!(r.gw.vehicle_state(r.now).mode, FlightMode::Offboard);
    assert!(r.gw.vehicle_state(r.now).armed);
}

#[test]
fn px4_takeoff_waits_2_s_for_an_amsl_reference_then_uses_mis_takeoff_alt() {
    let mut r = Rig::new(GatewayConfig::default(), MavAutopilot::MAV_AUTOPILOT_PX4);
    r.fake.send_altitude = false;
    r.run(300, None, false);
    r.gw.on_plan(&vnav_schemas::MissionPlan { altitude_m: 2.0, ..Default::default() });
    r.mission(MissionAction::Start);
    r.run(1900, None, false);
    assert!(r.fake.commands_of(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).is_empty(), "waiting for ALTITUDE");
    r.run(300, None, false);
    let to = r.fake.commands_of(MavCmd::MAV_CMD_NAV_TAKEOFF);
    assert!(to[0].param7.is_nan(), "NaN = PX4's MIS_TAKEOFF_ALT");
    assert!(r.has_report(Level::Warn, "no AMSL reference"));
}

#[test]
fn ardupilot_start_sequence_is_guided_arm_takeoff_then_guided_nogps() {
    let mut r = Rig::new(GatewayConfig::default(), MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
    r.run(300, None, false);
    r.gw.on_plan(&vnav_schemas::MissionPlan { altitude_m: 1.5, ..Default::default() });
    r.mission(MissionAction::Start);
    r.run(1000, Some(nav()), false);
    let order: Vec<(MavCmd, f32)> = r
        .fake
        .commands
        .iter()
        .filter(|c| !matches!(c.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL | MavCmd::MAV_CMD_REQUEST_MESSAGE))
        .map(|c| (c.command, if c.command == MavCmd::MAV_CMD_NAV_TAKEOFF { c.param7 } else { c.param2 }))
        .collect();
    assert_eq!(
        order,
        vec![
            (MavCmd::MAV_CMD_DO_SET_MODE, 4.0),
            (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0),
            (MavCmd::MAV_CMD_NAV_TAKEOFF, 1.5),
            (MavCmd::MAV_CMD_DO_SET_MODE, 20.0),
        ]
    );
    assert_eq!(r.gw.phase(), Phase::Flying);
    // GUIDED_NOGPS thrust semantics: hold altitude = 0.5.
    let Some((_, MavMessage::SET_ATTITUDE_TARGET(sp))) = r.setpoints.last() else { panic!() };
    assert_eq!(sp.thrust, 0.5);
}

#[test]
fn ardupilot_velocity_setpoints_stay_in_guided() {
    let cfg = GatewayConfig { setpoint_type: SetpointType::Velocity, ..GatewayConfig::default() };
    let mut r = Rig::new(cfg, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
    r.run(300, None, false);
    r.mission(MissionAction::Start);
    r.run(1000, Some(nav()), false);
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_DO_SET_MODE).len(), 1);
    assert_eq!(r.gw.phase(), Phase::Flying);
    assert!(matches!(r.setpoints.last(), Some((_, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)))));
}

#[test]
fn a_refused_arm_is_reported_in_words_and_stops_the_sequence() {
    let mut r = Rig::new(GatewayConfig::default(), MavAutopilot::MAV_AUTOPILOT_PX4);
    r.fake.refuse = Some((MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    r.run(300, None, false);
    r.mission(MissionAction::Start);
    r.run(500, None, false);
    assert!(r.has_report(Level::Error, "PX4 refused ARM: TEMPORARILY_REJECTED"), "{:?}", r.reports);
    assert!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_TAKEOFF).is_empty());
    assert_eq!(r.gw.phase(), Phase::Idle);
}

/// Flies a PX4 to Flying and returns the rig.
fn flying_px4(cfg: GatewayConfig) -> Rig {
    let mut r = Rig::new(cfg, MavAutopilot::MAV_AUTOPILOT_PX4);
    r.run(300, None, false);
    r.mission(MissionAction::Start);
    r.run(500, None, false);
    r.run(1000, Some(nav()), false);
    assert_eq!(r.gw.phase(), Phase::Flying);
    r
}

#[test]
fn stale_commands_mean_hover_then_land_at_the_configured_times() {
    let mut r = flying_px4(GatewayConfig { land_after_ms: 2000, ..GatewayConfig::default() });
    let last_cmd = r.now - r.now % (30 * MS);
    r.setpoints.clear();
    // Commands stop. Until 200 ms after the last one, the command itself is repeated.
    r.run(150, None, false);
    let sent = r.gw.last_sent().unwrap();
    assert!((sent.pitch + 0.1).abs() < 1e-9 && (sent.roll - 0.05).abs() < 1e-9, "{sent:?}");
    r.run(100, None, false);
    assert_eq!(r.gw.supervision(r.now), Supervision::Hover);
    assert!(r.has_report(Level::Warn, "no controller command for 200 ms: hovering"));
    let sent = r.gw.last_sent().unwrap();
    assert_eq!((sent.roll, sent.pitch, sent.climb_rate), (0.0, 0.0, 0.0), "hover is level, ϑ = 0");
    // The stream keeps its rate while hovering (30 Hz over the 250 ms: 7-8 setpoints).
    assert!(r.setpoints.len() >= 7, "{}", r.setpoints.len());
    assert!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).is_empty());
    // Land at 2 s after the last command, not before.
    let land_at = last_cmd + 2000 * MS;
    while r.now < land_at - 20 * MS {
        r.run(10, None, false);
    }
    assert!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).is_empty());
    r.run(40, None, false);
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).len(), 1);
    assert!(r.has_report(Level::Error, "no controller command for 2.0 s: landing"));
    assert_eq!(r.gw.phase(), Phase::Landing);
    // No more setpoints once landing.
    let n = r.setpoints.len();
    r.run(300, None, false);
    assert_eq!(r.setpoints.len(), n);
}

#[test]
fn commands_back_within_the_hover_window_resume_following() {
    let mut r = flying_px4(GatewayConfig::default());
    r.run(1000, None, false);
    assert_eq!(r.gw.last_sent().unwrap().pitch, 0.0);
    r.run(100, Some(nav()), false);
    assert!((r.gw.last_sent().unwrap().pitch + 0.1).abs() < 1e-9);
    assert!(r.has_report(Level::Info, "controller commands are back: following"));
    assert!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).is_empty());
}

#[test]
fn setpoints_stream_at_the_configured_rate() {
    let mut r = flying_px4(GatewayConfig { setpoint_hz: 25.0, ..GatewayConfig::default() });
    r.setpoints.clear();
    // Commands at 33 Hz are each forwarded at once (≥ 5 ms apart)...
    r.run(1000, Some(nav()), false);
    let n = r.setpoints.len();
    assert!((33..=36).contains(&n), "{n}");
    // ...and the hover stream alone holds 25 Hz (10 ms tick: period rounds to 40 ms).
    r.setpoints.clear();
    r.run(200, None, false);
    r.setpoints.clear();
    r.run(1000, None, false);
    assert!((24..=26).contains(&r.setpoints.len()), "{}", r.setpoints.len());
}

#[test]
fn pause_hovers_and_ignores_the_controller_until_resume() {
    let mut r = flying_px4(GatewayConfig::default());
    r.mission(MissionAction::Pause);
    r.run(300, Some(nav()), false);
    assert_eq!(r.gw.last_sent().unwrap().pitch, 0.0);
    r.mission(MissionAction::Resume);
    r.run(100, Some(nav()), false);
    assert!((r.gw.last_sent().unwrap().pitch + 0.1).abs() < 1e-9);
    r.mission(MissionAction::Abort);
    r.run(100, None, false);
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).len(), 1);
    assert_eq!(r.gw.phase(), Phase::Landing);
    // The fake lands and disarms: Idle.
    r.fake.altitude = 0.0;
    r.fake.armed = false;
    r.run(300, None, false);
    assert_eq!(r.gw.phase(), Phase::Idle);
    assert!(r.has_report(Level::Info, "landed"));
}

#[test]
fn link_loss_after_three_seconds_and_regain() {
    let mut r = Rig::new(GatewayConfig::default(), MavAutopilot::MAV_AUTOPILOT_PX4);
    r.run(300, None, false);
    assert!(r.gw.connected());
    r.run(2900, None, true);
    assert!(r.gw.connected());
    r.run(200, None, true);
    assert!(!r.gw.connected());
    assert!(r.has_report(Level::Error, "link to PX4 lost"));
    let s = r.gw.vehicle_state(r.now);
    assert!(!s.link.connected && s.link.last_heartbeat_age_ms > 3000);
    // Our heartbeats keep going at 1 Hz while lost.
    let hbs = r.sent.iter().filter(|m| matches!(m, MavMessage::HEARTBEAT(_))).count();
    assert_eq!(hbs, 4, "t = 0, 1, 2, 3 s");
    r.run(200, None, false);
    assert!(r.gw.connected());
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL).len(), 14, "re-requested on regain");
}

#[test]
fn foreign_systems_and_unused_messages_are_counted_and_ignored() {
    let mut r = Rig::new(GatewayConfig::default(), MavAutopilot::MAV_AUTOPILOT_PX4);
    r.run(300, None, false);
    let mut out = Output::default();
    let other = MavHeader { system_id: 42, component_id: 1, sequence: 0 };
    r.gw.on_mavlink(r.now, &other, &r.fake.heartbeat(), &mut out);
    let att = MavMessage::ATTITUDE(apm::ATTITUDE_DATA { roll: 1.0, ..Default::default() });
    r.gw.on_mavlink(r.now, &other, &att, &mut out);
    r.gw.on_mavlink(r.now, &AP, &MavMessage::SERVO_OUTPUT_RAW(Default::default()), &mut out);
    let s = r.gw.stats();
    assert_eq!((s.foreign, s.unhandled), (2, 1));
    assert_eq!(r.gw.vehicle_state(r.now).attitude.roll, 0.0, "a foreign ATTITUDE is not ours");
}

#[test]
fn an_unexpected_autopilot_is_not_flown() {
    let cfg = GatewayConfig { autopilot: crate::config::AutopilotExpectation::Ardupilot, ..GatewayConfig::default() };
    let mut r = Rig::new(cfg, MavAutopilot::MAV_AUTOPILOT_PX4);
    r.run(300, None, false);
    assert!(!r.gw.connected());
    assert!(r.has_report(Level::Error, "expected ArduPilot but system 1 says it is PX4"));
    r.mission(MissionAction::Start);
    assert!(r.has_report(Level::Error, "no autopilot on the link"));
}

#[test]
fn vision_pose_goes_out_unless_lost() {
    let mut r = Rig::new(GatewayConfig::default(), MavAutopilot::MAV_AUTOPILOT_PX4);
    r.run(300, None, false);
    let mut pose = vnav_schemas::VoPose { position: [1.0, -2.0, -1.5], ..Default::default() };
    pose.stamp.stamp_ns = 5_000_000_000;
    let mut out = Output::default();
    r.gw.on_pose(r.now, &pose, &mut out);
    let Some(MavMessage::VISION_POSITION_ESTIMATE(v)) = out.mav.first() else { panic!("{:?}", out.mav) };
    assert_eq!((v.usec, v.x, v.y, v.z), (5_000_000, 1.0, -2.0, -1.5));
    pose.status = vnav_schemas::VoStatus::Lost;
    let mut out = Output::default();
    r.gw.on_pose(r.now, &pose, &mut out);
    assert!(out.mav.is_empty());
}

#[test]
fn a_take_off_that_stalls_times_out_into_a_landing() {
    let cfg = GatewayConfig { takeoff_timeout_ms: 3000, ..GatewayConfig::default() };
    let mut r = Rig::new(cfg, MavAutopilot::MAV_AUTOPILOT_PX4);
    // PX4 holding (AUTO.LOITER) on the ground; its take-off stalls at 0.6 m, never AUTO.TAKEOFF.
    r.fake.custom_mode = (3 << 24) | (4 << 16);
    r.fake.takeoff_alt = 0.6;
    r.gw.on_plan(&vnav_schemas::MissionPlan { altitude_m: 2.0, ..Default::default() });
    r.run(300, None, false);
    r.mission(MissionAction::Start);
    r.run(2500, None, false);
    assert_eq!(r.gw.phase(), Phase::Starting, "0.6 m in LOITER is not a finished take-off: {:?}", r.reports);
    r.run(1000, None, false);
    assert!(r.has_report(Level::Error, "take-off did not reach 1.80 m within 3 s (altitude 0.60 m): landing"), "{:?}", r.reports);
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).len(), 1);
    assert_eq!(r.gw.phase(), Phase::Landing);
}

#[test]
fn the_controllers_descent_is_flown_then_handed_to_the_autopilot() {
    let mut r = flying_px4(GatewayConfig::default());
    let descend = Nav { roll: 0.01, pitch: 0.0, yaw: 0.0, climb_rate: -0.4 };
    let mut out = Output::default();
    let c = ControllerCommand { nav: descend, mode: ControlMode::Land, ..Default::default() };
    r.gw.on_command(r.now, &c, &mut out);
    r.collect(out);
    r.run(40, None, false);
    // At 1.5 m: the descent is a setpoint like any other.
    assert_eq!(r.gw.last_sent().unwrap().climb_rate, -0.4);
    assert!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).is_empty());
    // Below the handover altitude the autopilot lands.
    r.fake.altitude = 0.25;
    r.run(100, None, false);
    let mut out = Output::default();
    r.gw.on_command(r.now, &c, &mut out);
    r.collect(out);
    r.run(50, None, false);
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).len(), 1);
    assert_eq!(r.gw.phase(), Phase::Landing);
}

#[test]
fn controller_land_can_mean_the_autopilots_land_at_once() {
    let cfg = GatewayConfig { controller_land: crate::config::ControllerLand::Autopilot, ..GatewayConfig::default() };
    let mut r = flying_px4(cfg);
    let n = r.setpoints.len();
    let mut out = Output::default();
    let c = ControllerCommand { nav: Nav { climb_rate: -0.4, ..Default::default() }, mode: ControlMode::Land, ..Default::default() };
    r.gw.on_command(r.now, &c, &mut out);
    r.collect(out);
    r.run(50, None, false);
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).len(), 1);
    assert_eq!(r.setpoints.len(), n, "no setpoint after the hand-over");
}

#[test]
fn the_commands_clock_sends_one_setpoint_per_command_and_none_between() {
    use crate::config::SetpointClock;
    let mut r = flying_px4(GatewayConfig { setpoint_clock: SetpointClock::Commands, ..GatewayConfig::default() });
    r.setpoints.clear();
    // Commands at 33 Hz: one setpoint each.
    r.run(1000, Some(nav()), false);
    let n = r.setpoints.len();
    assert!((33..=36).contains(&n), "{n}");
    // No commands: nothing on the wall clock (the lock-step simulator's time stands still).
    r.setpoints.clear();
    r.run(150, None, false);
    assert_eq!(r.setpoints.len(), 0);
}

#[test]
fn a_fresh_command_goes_out_at_once_and_the_tap_names_its_data() {
    let mut r = flying_px4(GatewayConfig::default());
    // No command for 100 ms: the wall-clock stream repeats the last one.
    r.setpoints.clear();
    r.run(100, None, false);
    let &(t_wall, _) = r.setpoints.last().expect("the wall-clock stream sent nothing");
    // A command 2 ms after that repeat is new data: it is sent now, not at the next slot.
    let cmd = |stamp_ns: u64| ControllerCommand { stamp: Stamp { seq: 1, stamp_ns }, nav: nav(), mode: ControlMode::Track, ..Default::default() };
    r.now = t_wall + 2 * MS;
    let mut out = Output::default();
    r.gw.on_command(r.now, &cmd(r.now - 20 * MS), &mut out);
    assert_eq!(out.mav.iter().filter(|m| matches!(m, MavMessage::SET_ATTITUDE_TARGET(_))).count(), 1);
    assert_eq!(out.command_setpoints, vec![r.now - 20 * MS]);
    r.collect(out);
    // A second command 1 ms later (a burst) waits for the stream's next slot, and the tap
    // names it when it does go out.
    r.now += MS;
    let burst_stamp = r.now - 5 * MS;
    let mut out = Output::default();
    r.gw.on_command(r.now, &cmd(burst_stamp), &mut out);
    assert!(out.mav.is_empty() && out.command_setpoints.is_empty());
    let mut tapped = Vec::new();
    for _ in 0..5 {
        r.now += 10 * MS;
        let mut out = Output::default();
        r.gw.tick(r.now, &mut out);
        tapped.extend(out.command_setpoints.drain(..));
        r.collect(out);
    }
    assert_eq!(tapped, vec![burst_stamp]);
}

#[test]
fn a_gateway_restarted_mid_flight_asks_for_a_heartbeat_and_takes_the_flight_up() {
    // The vehicle flies in OFFBOARD at 1.5 m; a fresh gateway comes up (killed and restarted).
    let mut r = Rig::new(GatewayConfig::default(), MavAutopilot::MAV_AUTOPILOT_PX4);
    (r.fake.armed, r.fake.altitude, r.fake.custom_mode) = (true, 1.5, 6 << 16);
    // Before any HEARTBEAT: the gateway asks for one at once, and every 200 ms, not faster.
    let request = |out: &Output| out.mav.iter().filter(|m| matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_REQUEST_MESSAGE && c.param1 == 0.0)).count();
    let mut out = Output::default();
    r.gw.tick(MS, &mut out);
    assert_eq!(request(&out), 1, "{:?}", out.mav);
    let mut out = Output::default();
    r.gw.tick(150 * MS, &mut out);
    assert_eq!(request(&out), 0);
    r.gw.tick(202 * MS, &mut out);
    assert_eq!(request(&out), 1);
    // The autopilot answers with its HEARTBEAT: found, flying, taken up.
    r.now = 210 * MS;
    r.collect(out);
    assert!(r.gw.connected());
    r.run(300, Some(nav()), false);
    let asked = |r: &Rig| r.fake.commands_of(MavCmd::MAV_CMD_REQUEST_MESSAGE).len();
    assert_eq!(r.gw.phase(), Phase::Flying);
    assert!(r.has_report(Level::Warn, "taking the flight up"), "{:?}", r.reports);
    let asked_then = asked(&r);
    r.run(1000, Some(nav()), false);
    assert_eq!(asked(&r), asked_then, "no more requests once found");
    // Following the controller, with nothing else asked of the autopilot.
    assert!(!r.setpoints.is_empty());
    for cmd in [MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, MavCmd::MAV_CMD_NAV_TAKEOFF, MavCmd::MAV_CMD_DO_SET_MODE] {
        assert!(r.fake.commands_of(cmd).is_empty(), "{cmd:?} sent: {:?}", r.fake.commands);
    }
    // The controller's landing is handed over as in any flight.
    r.fake.altitude = 0.25;
    r.run(100, None, false);
    let mut out = Output::default();
    r.gw.on_command(r.now, &ControllerCommand { nav: Nav::default(), mode: ControlMode::Land, ..Default::default() }, &mut out);
    r.collect(out);
    r.run(50, None, false);
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).len(), 1);

    // On the ground, disarmed: a gateway that starts stays Idle.
    let mut r = Rig::new(GatewayConfig::default(), MavAutopilot::MAV_AUTOPILOT_PX4);
    r.run(500, None, false);
    assert_eq!(r.gw.phase(), Phase::Idle);
}
