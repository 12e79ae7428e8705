//! Outgoing messages built from the simulator (pure functions of its state).
//!
//! Times: `time_boot_ms` / `time_usec` are the simulation clock (the autopilot "boots" at t = 0).
//! ATTITUDE, ATTITUDE_QUATERNION and LOCAL_POSITION_NED are the true state (ideal estimator);
//! HIGHRES_IMU and DISTANCE_SENSOR carry the sensor models' samples.

use super::battery::Battery;
use super::px4::Px4Mode;
use crate::Sim;
use crate::autopilot::{Autopilot, LandedState, NavMode};
use mavlink::dialects::common::*;
use nalgebra::Vector3;

/// Earth magnetic field in NED (gauss) of the ideal compass: a mid-latitude field
/// (0.21 G horizontal towards north, 0.43 G down, ≈ 64° inclination).
pub const EARTH_FIELD_NED_GAUSS: [f64; 3] = [0.21, 0.0, 0.43];

pub fn time_boot_ms(now_ns: u64) -> u32 {
    (now_ns / 1_000_000) as u32
}

/// PX4's base mode: custom mode always; armed flag; the autonomous modes also set
/// AUTO | GUIDED | STABILIZE (PX4's `get_mavlink_mode_state`).
pub fn base_mode(ap: &Autopilot) -> MavModeFlag {
    let mut f = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if ap.is_armed() {
        f |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    f
}

pub fn heartbeat(ap: &Autopilot) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: Px4Mode::from_nav(ap.nav_mode()).custom_mode(),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: base_mode(ap),
        system_status: if ap.is_armed() {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

pub fn attitude(sim: &Sim) -> MavMessage {
    let t = sim.truth();
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: time_boot_ms(t.stamp_ns),
        roll: t.euler.x as f32,
        pitch: t.euler.y as f32,
        yaw: t.euler.z as f32,
        rollspeed: t.rates.x as f32,
        pitchspeed: t.rates.y as f32,
        yawspeed: t.rates.z as f32,
    })
}

pub fn attitude_quaternion(sim: &Sim) -> MavMessage {
    let t = sim.truth();
    let q = t.attitude.quaternion();
    MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        time_boot_ms: time_boot_ms(t.stamp_ns),
        q1: q.w as f32,
        q2: q.i as f32,
        q3: q.j as f32,
        q4: q.k as f32,
        rollspeed: t.rates.x as f32,
        pitchspeed: t.rates.y as f32,
        yawspeed: t.rates.z as f32,
    })
}

pub fn local_position_ned(sim: &Sim) -> MavMessage {
    let t = sim.truth();
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: time_boot_ms(t.stamp_ns),
        x: t.position.x as f32,
        y: t.position.y as f32,
        z: t.position.z as f32,
        vx: t.velocity_ned.x as f32,
        vy: t.velocity_ned.y as f32,
        vz: t.velocity_ned.z as f32,
    })
}

/// HIGHRES_IMU from the IMU and barometer models. `fresh_imu` / `fresh_baro` set the
/// `fields_updated` bits (a new sample since the last HIGHRES_IMU). The barometer's pressure
/// altitude goes in `pressure_alt` (AMSL, m), its pressure in `abs_pressure` (hPa).
pub fn highres_imu(sim: &Sim, fresh_imu: bool, fresh_baro: bool) -> MavMessage {
    let s = sim.sensors();
    let mag = sim
        .truth()
        .attitude
        .inverse_transform_vector(&Vector3::from(EARTH_FIELD_NED_GAUSS));
    let mut f = HighresImuUpdatedFlags::empty();
    if fresh_imu {
        f |= HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XACC
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YACC
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZACC
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XGYRO
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YGYRO
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZGYRO
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XMAG
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YMAG
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZMAG;
    }
    if fresh_baro {
        f |= HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ABS_PRESSURE
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_PRESSURE_ALT
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_TEMPERATURE;
    }
    MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
        time_usec: s.imu.stamp_ns / 1000,
        xacc: s.imu.accel[0] as f32,
        yacc: s.imu.accel[1] as f32,
        zacc: s.imu.accel[2] as f32,
        xgyro: s.imu.gyro[0] as f32,
        ygyro: s.imu.gyro[1] as f32,
        zgyro: s.imu.gyro[2] as f32,
        xmag: mag.x as f32,
        ymag: mag.y as f32,
        zmag: mag.z as f32,
        abs_pressure: (s.baro.pressure_pa / 100.0) as f32,
        diff_pressure: 0.0,
        pressure_alt: s.baro.altitude as f32,
        temperature: s.baro.temperature_c as f32,
        fields_updated: f,
    })
}

/// DISTANCE_SENSOR of the downward ultrasonic altimeter (cm). No echo (out of range or too
/// tilted) is sent as `max_distance + 1`: MAVLink's convention for "no valid reading" is a value
/// outside [min_distance, max_distance].
pub fn distance_sensor(sim: &Sim, now_ns: u64) -> MavMessage {
    let cfg = &sim.config().sensors.sonar;
    let min = (cfg.min_range * 100.0).round().clamp(0.0, 65534.0) as u16;
    let max = (cfg.max_range * 100.0).round().clamp(0.0, 65534.0) as u16;
    let s = sim.sensors().sonar;
    let current = match s.range {
        Some(r) => (r * 100.0).round().clamp(min as f64, max as f64) as u16,
        None => max + 1,
    };
    // Covariance in cm²: σ = noise_sigma + noise_per_metre · range.
    let sigma_cm = 100.0 * (cfg.noise_sigma + cfg.noise_per_metre * s.range.unwrap_or(0.0));
    MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
        time_boot_ms: time_boot_ms(now_ns),
        min_distance: min,
        max_distance: max,
        current_distance: current,
        mavtype: MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND,
        id: 0,
        orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
        covariance: (sigma_cm * sigma_cm).round().min(254.0) as u8,
    })
}

fn sensors_flags() -> MavSysStatusSensor {
    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY
        | MavSysStatusSensor::MAV_SYS_STATUS_AHRS
}

/// SYS_STATUS: sensors present/enabled/healthy, the battery, and `errors_comm` = malformed
/// packets received (saturating).
pub fn sys_status(battery: &Battery, malformed: u64) -> MavMessage {
    let f = sensors_flags();
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: f,
        onboard_control_sensors_enabled: f,
        onboard_control_sensors_health: f,
        load: 0,
        voltage_battery: (battery.voltage() * 1000.0).round().clamp(0.0, 65534.0) as u16,
        current_battery: (battery.current() * 100.0).round().clamp(0.0, 32767.0) as i16,
        drop_rate_comm: 0,
        errors_comm: malformed.min(u16::MAX as u64) as u16,
        errors_count1: 0,
        errors_count2: 0,
        errors_count3: 0,
        errors_count4: 0,
        battery_remaining: (battery.remaining() * 100.0).round() as i8,
    })
}

pub fn battery_status(battery: &Battery) -> MavMessage {
    let cells = battery.config().cells.min(10) as usize;
    let mut voltages = [u16::MAX; 10];
    let per_cell = battery.voltage() / battery.config().cells.max(1) as f64;
    for v in voltages.iter_mut().take(cells) {
        *v = (per_cell * 1000.0).round().clamp(0.0, 65534.0) as u16;
    }
    MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        current_consumed: battery.consumed_mah().round() as i32,
        energy_consumed: -1,
        temperature: i16::MAX,
        voltages,
        current_battery: (battery.current() * 100.0).round().clamp(0.0, 32767.0) as i16,
        id: 0,
        battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
        mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
        battery_remaining: (battery.remaining() * 100.0).round() as i8,
    })
}

pub fn extended_sys_state(ap: &Autopilot) -> MavMessage {
    MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
        vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state: landed_state(ap.landed_state()),
    })
}

pub fn landed_state(s: LandedState) -> MavLandedState {
    match s {
        LandedState::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
        LandedState::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        LandedState::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
        LandedState::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
    }
}

/// ALTITUDE: monotonic and AMSL from the barometer model, local and relative (to home) from
/// the true state, bottom clearance from the ultrasonic sensor (NaN without an echo).
pub fn altitude(sim: &Sim) -> MavMessage {
    let s = sim.sensors();
    let t = sim.truth();
    let home = sim.autopilot().home();
    MavMessage::ALTITUDE(ALTITUDE_DATA {
        time_usec: t.stamp_ns / 1000,
        altitude_monotonic: s.baro.altitude as f32,
        altitude_amsl: s.baro.altitude as f32,
        altitude_local: (-t.position.z) as f32,
        altitude_relative: (home.z - t.position.z) as f32,
        altitude_terrain: f32::NAN,
        bottom_clearance: s.sonar.range.map_or(f32::NAN, |r| r as f32),
    })
}

pub fn autopilot_version(system_id: u8) -> MavMessage {
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        uid: 0x766e_6176_0000_0000 | system_id as u64,
        // PX4 packs major.minor.patch.type; 1.14.0 release (type 255 = FIRMWARE_VERSION_TYPE_OFFICIAL).
        flight_sw_version: (1 << 24) | (14 << 16) | 0xFF,
        middleware_sw_version: 0,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: *b"vnavsim\0",
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
    })
}

pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: text.into(),
    })
}

/// Human-readable name of the navigation state as PX4 reports it.
pub fn mode_name(nav: NavMode) -> &'static str {
    Px4Mode::from_nav(nav).name()
}
