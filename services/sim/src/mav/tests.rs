//! Unit tests of the MAVLink autopilot (no sockets).
#![allow(deprecated)] // tests send the deprecated messages real tools still send

use super::battery::{Battery, BatteryConfig, cell_ocv};
use super::link::{decode_bytes, decode_bytes_signed};
use super::px4::Px4Mode;
use super::server::{FORCE_MAGIC, MavServer, MavServerConfig};
use super::setpoint::{SetpointError, attitude_target, position_target};
use crate::autopilot::{
    AttitudeSetpoint, NavMode, OffboardSetpoint, PositionTarget, VerticalTarget, YawTarget,
};
use crate::quad::quaternion_from_euler;
use crate::sensors::SensorConfig;
use crate::vehicle::Vehicle;
use crate::{Sim, SimConfig};
use mavlink::dialects::common::*;
use mavlink::{MavHeader, Message, MessageData};
use nalgebra::Vector3;

fn gcs() -> MavHeader {
    MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    }
}

fn sim_at(z: f64) -> Sim {
    let cfg = SimConfig {
        start_position: [0.0, 0.0, z],
        sensors: SensorConfig::ideal(),
        ..SimConfig::default()
    };
    Sim::new(Vehicle::f450(), cfg, 11).unwrap()
}

fn setup(z: f64) -> (Sim, MavServer) {
    let sim = sim_at(z);
    let server = MavServer::new(MavServerConfig::for_sim(&sim), &sim);
    (sim, server)
}

fn command_long(cmd: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command: cmd,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

/// Send a command; returns the ACK result and everything the server replied.
fn cmd(s: &mut MavServer, sim: &mut Sim, c: MavCmd, p: [f32; 7]) -> (MavResult, Vec<MavMessage>) {
    let now = sim.time_ns();
    let out = s.handle(gcs(), &command_long(c, p), sim, now);
    let MavMessage::COMMAND_ACK(ack) = &out[0] else {
        panic!("first reply is not an ACK: {out:?}");
    };
    assert_eq!(ack.command, c);
    (ack.result, out)
}

fn p1(a: f32) -> [f32; 7] {
    [a, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
}

fn set_mode_params(m: Px4Mode) -> [f32; 7] {
    [1.0, m.main as f32, m.sub as f32, 0.0, 0.0, 0.0, 0.0]
}

/// Step the sim for `seconds`, polling telemetry after every step.
fn run(s: &mut MavServer, sim: &mut Sim, seconds: f64) -> Vec<MavMessage> {
    let end = sim.time_ns() + (seconds * 1e9).round() as u64;
    let mut out = Vec::new();
    while sim.time_ns() < end {
        sim.step();
        let now = sim.time_ns();
        out.extend(s.poll_telemetry(sim, now));
    }
    out
}

fn count(msgs: &[MavMessage], id: u32) -> usize {
    msgs.iter().filter(|m| m.message_id() == id).count()
}

fn last_heartbeat(msgs: &[MavMessage]) -> HEARTBEAT_DATA {
    msgs.iter()
        .rev()
        .find_map(|m| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        })
        .expect("a heartbeat")
}

fn texts(msgs: &[MavMessage]) -> Vec<String> {
    msgs.iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_string()),
            _ => None,
        })
        .collect()
}

fn position_setpoint(x: f32, y: f32, z: f32) -> MavMessage {
    let ignore = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x,
        y,
        z,
        type_mask: ignore,
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

#[test]
fn px4_custom_mode_encoding() {
    // px4_custom_mode: main in bits 16-23, sub in 24-31.
    assert_eq!(Px4Mode::OFFBOARD.custom_mode(), 6 << 16);
    assert_eq!(Px4Mode::AUTO_LOITER.custom_mode(), (3 << 24) | (4 << 16));
    assert_eq!(Px4Mode::AUTO_LAND.custom_mode(), (6 << 24) | (4 << 16));
    assert_eq!(Px4Mode::AUTO_TAKEOFF.custom_mode(), (2 << 24) | (4 << 16));
    for m in [
        Px4Mode::OFFBOARD,
        Px4Mode::AUTO_LOITER,
        Px4Mode::POSCTL,
        Px4Mode::new(4, 9),
    ] {
        assert_eq!(Px4Mode::from_custom_mode(m.custom_mode()), m);
    }
    assert_eq!(Px4Mode::from_nav(NavMode::Offboard).name(), "OFFBOARD");
    assert!(Px4Mode::POSCTL.is_manual() && !Px4Mode::AUTO_LAND.is_manual());
}

#[test]
fn heartbeat_is_a_px4_quadrotor_with_armed_flag() {
    let (mut sim, mut s) = setup(0.0);
    let out = s.poll_telemetry(&sim, 0);
    let hb = last_heartbeat(&out);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.custom_mode, Px4Mode::AUTO_LOITER.custom_mode());
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    );
    assert!(
        !hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(hb.system_status, MavState::MAV_STATE_STANDBY);
    let (r, _) = cmd(
        &mut s,
        &mut sim,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        p1(1.0),
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let hb = last_heartbeat(&run(&mut s, &mut sim, 1.0));
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(hb.system_status, MavState::MAV_STATE_ACTIVE);
}

#[test]
fn arm_disarm_acks_follow_px4() {
    let (mut sim, mut s) = setup(0.0);
    let arm = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;
    assert_eq!(
        cmd(&mut s, &mut sim, arm, p1(2.0)).0,
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        cmd(&mut s, &mut sim, arm, p1(1.0)).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    // Already armed: PX4 acks ACCEPTED and changes nothing.
    assert_eq!(
        cmd(&mut s, &mut sim, arm, p1(1.0)).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(sim.autopilot().is_armed());
    assert_eq!(
        cmd(&mut s, &mut sim, arm, p1(0.0)).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(!sim.autopilot().is_armed());

    // In the air: disarm only with the force magic; arming is refused until landed.
    let (mut sim, mut s) = setup(-3.0);
    let (r, out) = cmd(&mut s, &mut sim, arm, p1(0.0));
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(texts(&out)[0].contains("not landed"), "{:?}", texts(&out));
    let force = [0.0, FORCE_MAGIC, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        cmd(&mut s, &mut sim, arm, force).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(!sim.autopilot().is_armed());
    sim.run_for(0.2); // falling
    let (r, _) = cmd(&mut s, &mut sim, arm, p1(1.0));
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(!sim.autopilot().is_armed());
}

#[test]
fn takeoff_and_land_commands_fly() {
    let (mut sim, mut s) = setup(0.0);
    let takeoff = MavCmd::MAV_CMD_NAV_TAKEOFF;
    let nan7 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, f32::NAN];
    assert_eq!(
        cmd(&mut s, &mut sim, takeoff, nan7).0,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    cmd(
        &mut s,
        &mut sim,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        p1(1.0),
    );
    // param7 = 3 m AMSL; the baro reference puts z = 0 at 0 m AMSL, so 3 m above home.
    let p = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0];
    assert_eq!(
        cmd(&mut s, &mut sim, takeoff, p).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let out = run(&mut s, &mut sim, 1.5);
    assert_eq!(
        last_heartbeat(&out).custom_mode,
        Px4Mode::AUTO_TAKEOFF.custom_mode()
    );
    let out = run(&mut s, &mut sim, 5.0);
    assert_eq!(
        last_heartbeat(&out).custom_mode,
        Px4Mode::AUTO_LOITER.custom_mode()
    );
    assert!(texts(&out).iter().any(|t| t.contains("Takeoff complete")));
    assert!(
        (sim.truth().position.z + 3.0).abs() < 0.1,
        "{}",
        sim.truth().position.z
    );
    let below = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
    assert_eq!(
        cmd(&mut s, &mut sim, takeoff, below).0,
        MavResult::MAV_RESULT_DENIED
    );

    let (r, _) = cmd(&mut s, &mut sim, MavCmd::MAV_CMD_NAV_LAND, p1(0.0));
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let out = run(&mut s, &mut sim, 10.0);
    assert!(!sim.autopilot().is_armed() && sim.truth().on_ground);
    let landed: Vec<_> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::EXTENDED_SYS_STATE(e) => Some(e.landed_state),
            _ => None,
        })
        .collect();
    assert!(landed.contains(&MavLandedState::MAV_LANDED_STATE_LANDING));
    assert_eq!(
        *landed.last().unwrap(),
        MavLandedState::MAV_LANDED_STATE_ON_GROUND
    );
    assert!(texts(&out).iter().any(|t| t.contains("Landing detected")));
}

#[test]
fn set_mode_acks_and_the_offboard_rule() {
    let (mut sim, mut s) = setup(-3.0);
    let set_mode = MavCmd::MAV_CMD_DO_SET_MODE;
    // No setpoints yet: PX4 refuses OFFBOARD.
    let (r, out) = cmd(
        &mut s,
        &mut sim,
        set_mode,
        set_mode_params(Px4Mode::OFFBOARD),
    );
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(texts(&out)[0].contains("OFFBOARD"));
    // Manual modes and modes the simulator lacks are denied; base mode without custom flag too.
    let posctl = set_mode_params(Px4Mode::POSCTL);
    assert_eq!(
        cmd(&mut s, &mut sim, set_mode, posctl).0,
        MavResult::MAV_RESULT_DENIED
    );
    let rtl = set_mode_params(Px4Mode::new(4, 5));
    assert_eq!(
        cmd(&mut s, &mut sim, set_mode, rtl).0,
        MavResult::MAV_RESULT_DENIED
    );
    let mut no_flag = set_mode_params(Px4Mode::AUTO_LOITER);
    no_flag[0] = 0.0;
    assert_eq!(
        cmd(&mut s, &mut sim, set_mode, no_flag).0,
        MavResult::MAV_RESULT_DENIED
    );
    let mut nan = set_mode_params(Px4Mode::AUTO_LOITER);
    nan[1] = f32::NAN;
    assert_eq!(
        cmd(&mut s, &mut sim, set_mode, nan).0,
        MavResult::MAV_RESULT_DENIED
    );

    // Stream at 2.5 Hz (> 2 Hz): OFFBOARD accepted and kept.
    let target = position_setpoint(1.0, 0.0, -3.0);
    let now = sim.time_ns();
    assert!(s.handle(gcs(), &target, &mut sim, now).is_empty());
    let (r, _) = cmd(
        &mut s,
        &mut sim,
        set_mode,
        set_mode_params(Px4Mode::OFFBOARD),
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let mut out = Vec::new();
    for _ in 0..8 {
        out.extend(run(&mut s, &mut sim, 0.4));
        let now = sim.time_ns();
        s.handle(gcs(), &target, &mut sim, now);
    }
    assert_eq!(
        last_heartbeat(&out).custom_mode,
        Px4Mode::OFFBOARD.custom_mode()
    );
    assert_eq!(sim.autopilot().nav_mode(), NavMode::Offboard);
    // Stop streaming: after 0.5 s it leaves OFFBOARD for AUTO.LOITER, with a failsafe text.
    let out = run(&mut s, &mut sim, 0.49);
    assert_eq!(sim.autopilot().nav_mode(), NavMode::Offboard);
    assert!(texts(&out).is_empty());
    let out = run(&mut s, &mut sim, 1.2);
    assert_eq!(sim.autopilot().nav_mode(), NavMode::Hold);
    assert!(
        texts(&out)[0].contains("offboard control lost"),
        "{:?}",
        texts(&out)
    );
    assert_eq!(
        last_heartbeat(&out).custom_mode,
        Px4Mode::AUTO_LOITER.custom_mode()
    );
    // Stale setpoints do not re-enable it.
    let (r, _) = cmd(
        &mut s,
        &mut sim,
        set_mode,
        set_mode_params(Px4Mode::OFFBOARD),
    );
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // AUTO.LAND and AUTO.LOITER through DO_SET_MODE; SET_MODE (message) is acked as DO_SET_MODE.
    let land = set_mode_params(Px4Mode::AUTO_LAND);
    assert_eq!(
        cmd(&mut s, &mut sim, set_mode, land).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(sim.autopilot().nav_mode(), NavMode::Land);
    #[allow(deprecated)]
    let m = MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: Px4Mode::AUTO_LOITER.custom_mode(),
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    let now = sim.time_ns();
    let out = s.handle(gcs(), &m, &mut sim, now);
    assert!(matches!(&out[0], MavMessage::COMMAND_ACK(a)
        if a.command == MavCmd::MAV_CMD_DO_SET_MODE && a.result == MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(sim.autopilot().nav_mode(), NavMode::Hold);
}

#[test]
fn unsupported_commands_and_other_targets() {
    let (mut sim, mut s) = setup(0.0);
    let (r, out) = cmd(&mut s, &mut sim, MavCmd::MAV_CMD_DO_SET_SERVO, p1(1.0));
    assert_eq!(r, MavResult::MAV_RESULT_UNSUPPORTED);
    assert_eq!(texts(&out).len(), 1);
    // Addressed to system 2: ignored without an ACK.
    let mut m = command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p1(1.0));
    if let MavMessage::COMMAND_LONG(c) = &mut m {
        c.target_system = 2;
    }
    assert!(s.handle(gcs(), &m, &mut sim, 0).is_empty());
    assert!(!sim.autopilot().is_armed());
    assert_eq!(s.stats().not_for_us, 1);
    // Broadcast (0) is for everyone.
    if let MavMessage::COMMAND_LONG(c) = &mut m {
        c.target_system = 0;
        c.target_component = 0;
    }
    assert_eq!(s.handle(gcs(), &m, &mut sim, 0).len(), 1);
    assert!(sim.autopilot().is_armed());
}

#[test]
fn default_stream_rates() {
    let (mut sim, mut s) = setup(0.0);
    let out = run(&mut s, &mut sim, 2.0);
    for (id, n) in [
        (HEARTBEAT_DATA::ID, 2),
        (SYS_STATUS_DATA::ID, 2),
        (EXTENDED_SYS_STATE_DATA::ID, 2),
        (BATTERY_STATUS_DATA::ID, 1),
        (ATTITUDE_DATA::ID, 100),
        (HIGHRES_IMU_DATA::ID, 100),
        (LOCAL_POSITION_NED_DATA::ID, 60),
        (DISTANCE_SENSOR_DATA::ID, 40),
        (ATTITUDE_QUATERNION_DATA::ID, 0),
        (ALTITUDE_DATA::ID, 0),
    ] {
        let c = count(&out, id) as i64;
        assert!((c - n).abs() <= 1, "message {id}: {c} in 2 s, expected {n}");
    }
}

#[test]
fn set_message_interval_changes_the_rate() {
    let (mut sim, mut s) = setup(0.0);
    let smi = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL;
    let att = ATTITUDE_DATA::ID as f32;
    let p = |id: f32, us: f32| [id, us, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        cmd(&mut s, &mut sim, smi, p(att, 100_000.0)).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let out = run(&mut s, &mut sim, 2.0);
    assert!((count(&out, ATTITUDE_DATA::ID) as i64 - 20).abs() <= 1);
    assert_eq!(s.message_interval_us(ATTITUDE_DATA::ID), Some(100_000));
    let (_, out) = cmd(
        &mut s,
        &mut sim,
        MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
        p(att, 0.0),
    );
    assert!(matches!(&out[1], MavMessage::MESSAGE_INTERVAL(m)
        if m.interval_us == 100_000 && m.message_id as u32 == ATTITUDE_DATA::ID));
    // −1 disables, 0 restores the 50 Hz default.
    cmd(&mut s, &mut sim, smi, p(att, -1.0));
    assert_eq!(count(&run(&mut s, &mut sim, 1.0), ATTITUDE_DATA::ID), 0);
    cmd(&mut s, &mut sim, smi, p(att, 0.0));
    assert!((count(&run(&mut s, &mut sim, 1.0), ATTITUDE_DATA::ID) as i64 - 50).abs() <= 1);
    // An off-by-default stream can be enabled.
    let alt = ALTITUDE_DATA::ID as f32;
    cmd(&mut s, &mut sim, smi, p(alt, 200_000.0));
    assert!((count(&run(&mut s, &mut sim, 1.0), ALTITUDE_DATA::ID) as i64 - 5).abs() <= 1);
    // Bad requests are denied.
    let gps = GPS_RAW_INT_DATA::ID as f32;
    assert_eq!(
        cmd(&mut s, &mut sim, smi, p(gps, 1e5)).0,
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        cmd(&mut s, &mut sim, smi, p(att, -5.0)).0,
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        cmd(&mut s, &mut sim, smi, p(f32::NAN, 1e5)).0,
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(s.message_interval_us(ATTITUDE_DATA::ID), Some(20_000));
}

#[test]
fn request_message_replies_after_the_ack() {
    let (mut sim, mut s) = setup(0.0);
    let rm = MavCmd::MAV_CMD_REQUEST_MESSAGE;
    let (r, out) = cmd(&mut s, &mut sim, rm, p1(AUTOPILOT_VERSION_DATA::ID as f32));
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let MavMessage::AUTOPILOT_VERSION(v) = &out[1] else {
        panic!("{out:?}")
    };
    assert!(v.capabilities.contains(
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    ));
    let (r, out) = cmd(&mut s, &mut sim, rm, p1(EXTENDED_SYS_STATE_DATA::ID as f32));
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(matches!(&out[1], MavMessage::EXTENDED_SYS_STATE(e)
        if e.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND));
    let (r, _) = cmd(&mut s, &mut sim, rm, p1(GPS_RAW_INT_DATA::ID as f32));
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
}

#[test]
fn telemetry_carries_truth_and_sensor_models() {
    let (mut sim, mut s) = setup(-2.0);
    let out = run(&mut s, &mut sim, 1.0);
    let find = |id| {
        out.iter()
            .rev()
            .find(|m| m.message_id() == id)
            .unwrap()
            .clone()
    };
    let MavMessage::LOCAL_POSITION_NED(lp) = find(LOCAL_POSITION_NED_DATA::ID) else {
        unreachable!()
    };
    assert!((lp.z + 2.0).abs() < 0.01 && lp.vz.abs() < 0.01);
    let MavMessage::DISTANCE_SENSOR(d) = find(DISTANCE_SENSOR_DATA::ID) else {
        unreachable!()
    };
    // Ideal sonar at 2 m level: 200 cm; limits 0.2-6 m from the sensor config.
    assert_eq!((d.min_distance, d.max_distance), (20, 600));
    assert!(
        (d.current_distance as i32 - 200).abs() <= 1,
        "{}",
        d.current_distance
    );
    assert_eq!(d.mavtype, MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND);
    assert_eq!(
        d.orientation,
        MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270
    );
    let MavMessage::HIGHRES_IMU(imu) = find(HIGHRES_IMU_DATA::ID) else {
        unreachable!()
    };
    // Hover: specific force −g on body z; ISA pressure at 2 m AMSL; ideal baro altitude 2 m.
    assert!((imu.zacc as f64 + crate::vehicle::GRAVITY).abs() < 0.02);
    assert!((imu.pressure_alt - 2.0).abs() < 0.01);
    let p = crate::sensors::isa_pressure(2.0) / 100.0;
    assert!((imu.abs_pressure as f64 - p).abs() < 0.01);
    assert!(
        imu.fields_updated
            .contains(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_PRESSURE_ALT)
    );
    // Ideal compass, heading 0: the field's north and down components.
    assert!((imu.xmag - 0.21).abs() < 1e-3 && (imu.zmag - 0.43).abs() < 1e-3);
    // Out of sonar range (7 m > 6 m): max + 1 = "no reading".
    let (mut sim, mut s) = setup(-7.0);
    let out = run(&mut s, &mut sim, 0.1);
    let Some(MavMessage::DISTANCE_SENSOR(d)) = out
        .iter()
        .rev()
        .find(|m| m.message_id() == DISTANCE_SENSOR_DATA::ID)
    else {
        unreachable!()
    };
    assert_eq!(d.current_distance, 601);
}

#[test]
fn battery_drain_follows_rotor_power() {
    let v = Vehicle::f450();
    let cfg = BatteryConfig::for_vehicle(&v);
    let mut b = Battery::new(cfg.clone());
    let wh = v.hover_omega();
    let v0 = 3.0 * cell_ocv(1.0);
    assert!((b.voltage() - 12.6).abs() < 1e-9 && (v0 - 12.6).abs() < 1e-9);
    b.update(0, &[wh; 4], v.rotor.c_q);
    // I = Σ c_Q ω³ / (η V) + I_avionics, with V the full-pack voltage on the first step.
    let i =
        4.0 * v.rotor.c_q * wh.powi(3) / (cfg.propulsion_efficiency * v0) + cfg.avionics_current_a;
    assert!((b.current() - i).abs() < 1e-9, "{} vs {i}", b.current());
    assert!(i > 15.0 && i < 25.0, "F450 hover current {i} A");
    // Under load the terminal voltage sags by I R, so the next step draws more current for the
    // same shaft power: I₁ = P / (η V₁) + I_avionics with V₁ = V_oc − I₀ R.
    let v1 = b.voltage();
    assert!((v1 - (v0 - i * cfg.internal_resistance_ohm)).abs() < 1e-9);
    b.update(100_000_000, &[wh; 4], v.rotor.c_q);
    let shaft = 4.0 * v.rotor.c_q * wh.powi(3);
    let i1 = shaft / (cfg.propulsion_efficiency * v1) + cfg.avionics_current_a;
    assert!((b.current() - i1).abs() < 1e-9);
    // One minute of hover: consumed = ∫ I dt / 3.6 mAh, I between the first and last current.
    for k in 2..=600u64 {
        b.update(k * 100_000_000, &[wh; 4], v.rotor.c_q);
    }
    let (lo, hi) = (i * 60.0 / 3.6, b.current() * 60.0 / 3.6);
    assert!(
        b.consumed_mah() > lo && b.consumed_mah() < hi,
        "{} not in {lo}..{hi}",
        b.consumed_mah()
    );
    let soc = 1.0 - b.consumed_mah() / cfg.capacity_mah;
    assert!((b.remaining() - soc).abs() < 1e-12);
    assert!(
        (b.voltage() - (3.0 * cell_ocv(soc) - b.current() * cfg.internal_resistance_ohm)).abs()
            < 0.05
    );
    // The AR.Drone pack: 1000 mAh, ~4-5 A in hover.
    let a = Vehicle::ar_drone();
    let mut b = Battery::new(BatteryConfig::for_vehicle(&a));
    b.update(0, &[a.hover_omega(); 4], a.rotor.c_q);
    assert!(b.current() > 3.0 && b.current() < 6.0, "{}", b.current());
}

#[test]
fn sys_status_reports_battery_and_malformed() {
    let (mut sim, mut s) = setup(-2.0);
    s.note_malformed(3);
    let out = run(&mut s, &mut sim, 1.0);
    let Some(MavMessage::SYS_STATUS(st)) = out
        .iter()
        .rev()
        .find(|m| m.message_id() == SYS_STATUS_DATA::ID)
    else {
        unreachable!()
    };
    assert_eq!(st.errors_comm, 3);
    assert!((st.voltage_battery as f64 / 1000.0 - s.battery().voltage()).abs() < 0.002);
    assert!(st.current_battery > 1500 && st.battery_remaining <= 100 && st.battery_remaining > 90);
}

#[test]
fn gcs_heartbeat_watch() {
    let (mut sim, mut s) = setup(0.0);
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..Default::default()
    });
    assert!(!s.gcs_connected(0));
    s.handle(gcs(), &hb, &mut sim, 0);
    assert_eq!(s.gcs().unwrap().system_id, 255);
    let out = run(&mut s, &mut sim, 5.0);
    assert!(s.gcs_connected(sim.time_ns()) && texts(&out).is_empty());
    let out = run(&mut s, &mut sim, 6.0);
    assert!(!s.gcs_connected(sim.time_ns()));
    assert_eq!(texts(&out), vec!["Data link lost".to_string()]);
    // Another system's heartbeat keeps it alive too; the first stays the GCS.
    let other = MavHeader {
        system_id: 42,
        ..gcs()
    };
    let now = sim.time_ns();
    s.handle(other, &hb, &mut sim, now);
    let out = run(&mut s, &mut sim, 0.1);
    assert_eq!(texts(&out), vec!["Data link regained".to_string()]);
    assert_eq!(s.gcs().unwrap().system_id, 255);
}

#[test]
fn attitude_target_conversion() {
    let q = quaternion_from_euler(0.1, -0.05, 0.3);
    let qm = q.quaternion();
    let mut m = SET_ATTITUDE_TARGET_DATA {
        q: [qm.w as f32, qm.i as f32, qm.j as f32, qm.k as f32],
        thrust: 0.5,
        body_yaw_rate: 0.2,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        ..Default::default()
    };
    let Ok(OffboardSetpoint::Attitude(a)) = attitude_target(&m) else {
        panic!()
    };
    assert!((a.roll - 0.1).abs() < 1e-6 && (a.pitch + 0.05).abs() < 1e-6);
    assert!(matches!(a.yaw, YawTarget::Angle(y) if (y - 0.3).abs() < 1e-6));
    assert_eq!(a.vertical, VerticalTarget::Thrust(0.5));
    m.type_mask
        .remove(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE);
    m.type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE;
    let Ok(OffboardSetpoint::Attitude(AttitudeSetpoint { yaw, vertical, .. })) =
        attitude_target(&m)
    else {
        panic!()
    };
    assert!(matches!(yaw, YawTarget::Rate(r) if (r - 0.2).abs() < 1e-6));
    assert_eq!(vertical, VerticalTarget::Speed(0.0));
    m.thrust = 1.7;
    m.type_mask
        .remove(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE);
    let Ok(OffboardSetpoint::Attitude(a)) = attitude_target(&m) else {
        panic!()
    };
    assert_eq!(a.vertical, VerticalTarget::Thrust(1.0));
    m.type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE;
    assert_eq!(attitude_target(&m), Err(SetpointError::RatesOnly));
    m.type_mask = AttitudeTargetTypemask::empty();
    m.q = [0.0; 4];
    assert_eq!(attitude_target(&m), Err(SetpointError::BadQuaternion));
}

#[test]
fn position_target_frames_and_masks() {
    let here = Vector3::new(10.0, 5.0, -2.0);
    let yaw = std::f64::consts::FRAC_PI_2; // facing east
    let vel_only = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE;
    let mut m = SET_POSITION_TARGET_LOCAL_NED_DATA {
        vx: 1.0,
        vz: -0.5,
        yaw_rate: 0.3,
        type_mask: vel_only,
        coordinate_frame: MavFrame::MAV_FRAME_BODY_OFFSET_NED,
        ..Default::default()
    };
    // 1 m/s forward while facing east = 1 m/s east.
    let Ok(OffboardSetpoint::Local(t)) = position_target(&m, &here, yaw) else {
        panic!()
    };
    assert_eq!(t.position, [None; 3]);
    let v: Vec<f64> = t.velocity.iter().map(|x| x.unwrap()).collect();
    assert!(v[0].abs() < 1e-9 && (v[1] - 1.0).abs() < 1e-9 && (v[2] + 0.5).abs() < 1e-9);
    assert!(matches!(t.yaw, YawTarget::Rate(r) if (r - 0.3).abs() < 1e-6));
    // Position offset 2 m forward in the body frame → 2 m east of here.
    let pos_only = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    m.type_mask = pos_only;
    m.x = 2.0;
    m.z = 0.0;
    m.yaw = 1.0;
    let Ok(OffboardSetpoint::Local(t)) = position_target(&m, &here, yaw) else {
        panic!()
    };
    let p: Vec<f64> = t.position.iter().map(|x| x.unwrap()).collect();
    assert!((p[0] - 10.0).abs() < 1e-9 && (p[1] - 7.0).abs() < 1e-9 && (p[2] + 2.0).abs() < 1e-9);
    assert_eq!(t.yaw, YawTarget::Angle(1.0));
    // LOCAL_NED is absolute and not rotated.
    m.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_NED;
    let Ok(OffboardSetpoint::Local(t)) = position_target(&m, &here, yaw) else {
        panic!()
    };
    assert_eq!(t.position, [Some(2.0), Some(0.0), Some(0.0)]);
    // Refused: acceleration only, force, global frames, split x/y in a body frame, NaN.
    let mut a = m.clone();
    a.type_mask = pos_only
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE;
    a.type_mask
        .remove(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE);
    assert_eq!(
        position_target(&a, &here, yaw),
        Err(SetpointError::Acceleration)
    );
    let mut f = m.clone();
    f.type_mask |= PositionTargetTypemask::POSITION_TARGET_TYPEMASK_FORCE_SET;
    assert_eq!(
        position_target(&f, &here, yaw),
        Err(SetpointError::Acceleration)
    );
    let mut g = m.clone();
    g.coordinate_frame = MavFrame::MAV_FRAME_GLOBAL;
    assert!(matches!(
        position_target(&g, &here, yaw),
        Err(SetpointError::Frame(_))
    ));
    let mut split = m.clone();
    split.coordinate_frame = MavFrame::MAV_FRAME_BODY_FRD;
    split.type_mask |= PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE;
    assert_eq!(
        position_target(&split, &here, yaw),
        Err(SetpointError::SplitXy)
    );
    let mut n = m.clone();
    n.z = f32::NAN;
    assert_eq!(
        position_target(&n, &here, yaw),
        Err(SetpointError::NotFinite("z"))
    );
    assert_eq!(
        PositionTarget::position(Vector3::new(2.0, 0.0, 0.0), 1.0).position,
        t.position
    );
}

#[test]
fn bad_setpoints_are_refused_not_stored() {
    let (mut sim, mut s) = setup(-3.0);
    let bad = position_setpoint(f32::NAN, 0.0, -3.0);
    let now = sim.time_ns();
    assert!(s.handle(gcs(), &bad, &mut sim, now).is_empty());
    assert_eq!(s.stats().rejected_setpoints, 1);
    let (r, _) = cmd(
        &mut s,
        &mut sim,
        MavCmd::MAV_CMD_DO_SET_MODE,
        set_mode_params(Px4Mode::OFFBOARD),
    );
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // A message the autopilot does not act on is ignored quietly.
    let ping = MavMessage::PING(PING_DATA::default());
    assert!(s.handle(gcs(), &ping, &mut sim, now).is_empty());
    assert_eq!(s.stats().ignored, 1);
}

fn frame(msg: &MavMessage, seq: u8) -> Vec<u8> {
    let mut v = Vec::new();
    mavlink::write_v2_msg(
        &mut v,
        MavHeader {
            sequence: seq,
            ..gcs()
        },
        msg,
    )
    .unwrap();
    v
}

#[test]
fn malformed_bytes_are_counted_and_skipped() {
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let arm = command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p1(1.0));
    // Garbage alone: one malformed packet, nothing decoded.
    let d = decode_bytes(b"this is not mavlink at all");
    assert_eq!((d.messages.len(), d.malformed), (0, 1));
    assert_eq!(decode_bytes(&[]).malformed, 0);
    // valid, garbage, CRC-corrupted, valid: both valid ones survive, one rejection.
    let mut bytes = frame(&hb, 0);
    bytes.extend_from_slice(b"\x00\x01\x02junk");
    let mut broken = frame(&hb, 1);
    let last = broken.len() - 1;
    broken[last] ^= 0x5A;
    bytes.extend_from_slice(&broken);
    bytes.extend_from_slice(&frame(&arm, 2));
    let d = decode_bytes(&bytes);
    assert_eq!(d.messages.len(), 2);
    assert_eq!(d.messages[0].1, hb);
    assert_eq!(d.messages[1].1, arm);
    assert_eq!(d.messages[1].0.sequence, 2);
    assert_eq!(d.malformed, 1);
    // An undecodable payload with a valid CRC (MAV_CMD 65000 is not in the dialect).
    let mut bad = frame(&arm, 3);
    // COMMAND_LONG payload: 7 floats then command (u16) at offset 28; the v2 header is 10 bytes.
    bad[10 + 28] = 0xE8;
    bad[10 + 29] = 0xFD;
    let n = bad.len();
    let crc = mavlink::calculate_crc(&bad[1..n - 2], COMMAND_LONG_DATA::EXTRA_CRC);
    bad[n - 2..].copy_from_slice(&crc.to_le_bytes());
    let d = decode_bytes(&bad);
    assert_eq!((d.messages.len(), d.malformed), (0, 1));
    // An unknown message id.
    let mut unknown = frame(&hb, 4);
    unknown[7] = 0x99;
    unknown[8] = 0x99;
    let d = decode_bytes(&unknown);
    assert_eq!((d.messages.len(), d.malformed), (0, 1));
    // A truncated frame.
    let f = frame(&arm, 5);
    assert_eq!(decode_bytes(&f[..f.len() - 3]).malformed, 1);
    // MAVLink 1 is accepted too.
    let mut v1 = Vec::new();
    mavlink::write_v1_msg(&mut v1, gcs(), &hb).unwrap();
    assert_eq!(decode_bytes(&v1).messages.len(), 1);
}

#[test]
fn a_signed_link_takes_only_frames_signed_with_its_key() {
    use mavlink::{SigningConfig, SigningData};
    let key = [7u8; 32];
    let ours = SigningData::from_config(SigningConfig::new(key, 0, true, false));
    let theirs = SigningData::from_config(SigningConfig::new([8u8; 32], 0, true, false));
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let signed = |sd: &SigningData, seq: u8| {
        let mut v = Vec::new();
        mavlink::write_v2_msg_signed(&mut v, MavHeader { sequence: seq, ..gcs() }, &hb, Some(sd)).unwrap();
        v
    };
    // The gateway's side of the link: its own SigningData with the same key.
    let sender = SigningData::from_config(SigningConfig::new(key, 0, true, false));
    let good = signed(&sender, 1);
    let d = decode_bytes_signed(&good, Some(&ours));
    assert_eq!((d.messages.len(), d.malformed), (1, 0));
    // Unsigned, MAVLink 1, another key, and a replay of the good frame: all rejected.
    let mut v1 = Vec::new();
    mavlink::write_v1_msg(&mut v1, gcs(), &hb).unwrap();
    for (what, bytes) in [("unsigned", frame(&hb, 2)), ("MAVLink 1", v1), ("another key", signed(&theirs, 3)), ("replay", good)] {
        let d = decode_bytes_signed(&bytes, Some(&ours));
        assert_eq!((d.messages.len(), d.malformed), (0, 1), "{what}");
    }
    // The next frame of the real sender still passes.
    assert_eq!(decode_bytes_signed(&signed(&sender, 4), Some(&ours)).messages.len(), 1);
    // Without signing the same unsigned frame is fine.
    assert_eq!(decode_bytes(&frame(&hb, 5)).messages.len(), 1);
}

#[test]
fn signing_keys_are_raw_or_hex() {
    // The key file of `signing_key_path`, read as the gateway reads it.
    let parse_signing_key = |b: &[u8]| vnav_common::signing::parse(b).ok();
    assert_eq!(parse_signing_key(&[3u8; 32]), Some([3u8; 32]));
    assert_eq!(parse_signing_key(format!("{}\n", "0a".repeat(32)).as_bytes()), Some([10u8; 32]));
    assert_eq!(parse_signing_key(b"short"), None);
    assert_eq!(parse_signing_key("zz".repeat(32).as_bytes()), None);
}

#[test]
fn a_signed_udp_link_drops_unsigned_and_forged_frames_and_signs_its_replies() {
    use super::link::MavLink;
    use mavlink::{SigningConfig, SigningData};
    use std::net::UdpSocket;
    use std::time::{Duration, Instant};
    let key = [9u8; 32];
    let port = UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let me = MavHeader { system_id: 1, component_id: 1, sequence: 0 };
    let mut link = MavLink::open_signed(&format!("udpin:127.0.0.1:{port}"), me, Some(key)).unwrap();
    let ground = UdpSocket::bind("127.0.0.1:0").unwrap();
    ground.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let signed = |sd: &SigningData, seq: u8| {
        let mut v = Vec::new();
        mavlink::write_v2_msg_signed(&mut v, MavHeader { sequence: seq, ..gcs() }, &hb, Some(sd)).unwrap();
        v
    };
    let ours = SigningData::from_config(SigningConfig::new(key, 1, true, false));
    let intruder = SigningData::from_config(SigningConfig::new([1u8; 32], 1, true, false));
    for bytes in [frame(&hb, 10), signed(&intruder, 11), signed(&ours, 12)] {
        ground.send_to(&bytes, ("127.0.0.1", port)).unwrap();
    }
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline && (got.is_empty() || link.stats().malformed < 2) {
        while let Some((h, _)) = link.try_recv() {
            got.push(h.sequence);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(got, [12], "only the frame signed with the link's key is taken");
    assert_eq!(link.stats().malformed, 2, "the unsigned and the forged frame are counted");
    // Replies go to the ground, signed with the key.
    link.send(&hb);
    let mut buf = [0u8; 512];
    let (n, _) = ground.recv_from(&mut buf).unwrap();
    let verifier = SigningData::from_config(SigningConfig::new(key, 0, false, false));
    assert_eq!(decode_bytes_signed(&buf[..n], Some(&verifier)).messages.len(), 1);
    let other = SigningData::from_config(SigningConfig::new([1u8; 32], 0, false, false));
    assert_eq!(decode_bytes_signed(&buf[..n], Some(&other)).messages.len(), 0);
}
