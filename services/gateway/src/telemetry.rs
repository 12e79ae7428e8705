//! The autopilot's telemetry → `vehicle/state`.
//!
//! * ATTITUDE → attitude, body rates; HIGHRES_IMU → accelerometer, gyroscope, barometer
//!   (`pressure_alt`); LOCAL_POSITION_NED → local position / velocity; DISTANCE_SENSOR (downward
//!   ones only, orientation PITCH_270) → sonar altitude; SYS_STATUS → battery;
//!   EXTENDED_SYS_STATE → landed. The HEARTBEAT's part (armed, mode) is kept by the gateway.
//! * Barometric altitude is above the take-off point: the pressure altitude minus a reference
//!   taken at the first sample and again at every arming on the ground (what a pilot reads
//!   as "altitude" on a ground station).
//! * Sonar altitude is None outside the sensor's own [min, max] range or when the last reading
//!   is older than 0.5 s; local position is None when none came for 1 s ("when the autopilot
//!   has one"); battery fields follow MAVLink's "unknown" values (UINT16_MAX mV, −1 %).
//! * Landed: EXTENDED_SYS_STATE's landed state when the autopilot sends it (ON_GROUND), else
//!   "disarmed".

use mavlink::dialects::ardupilotmega::{MavLandedState, MavMessage, MavSensorOrientation};
use vnav_schemas::{Euler, VehicleState};

const SONAR_MAX_AGE_NS: u64 = 500_000_000;
const POSITION_MAX_AGE_NS: u64 = 1_000_000_000;

#[derive(Clone, Debug, Default)]
pub struct Telemetry {
    pub attitude: Euler,
    pub rates: [f64; 3],
    pub accel: [f64; 3],
    pub gyro: [f64; 3],
    pressure_alt: Option<f64>,
    baro_ref: Option<f64>,
    sonar: Option<(u64, Option<f64>)>,
    position: Option<(u64, [f64; 3], [f64; 3])>,
    battery_voltage: f64,
    battery_remaining: Option<f64>,
    landed_state: Option<MavLandedState>,
    /// Anything new since the last `take_changed`.
    changed: bool,
}

impl Telemetry {
    /// Takes a telemetry message; false when it is not one.
    pub fn update(&mut self, now_ns: u64, msg: &MavMessage) -> bool {
        match msg {
            MavMessage::ATTITUDE(a) => {
                self.attitude = Euler { roll: a.roll as f64, pitch: a.pitch as f64, yaw: a.yaw as f64 };
                self.rates = [a.rollspeed as f64, a.pitchspeed as f64, a.yawspeed as f64];
            }
            MavMessage::HIGHRES_IMU(m) => {
                self.accel = [m.xacc as f64, m.yacc as f64, m.zacc as f64];
                self.gyro = [m.xgyro as f64, m.ygyro as f64, m.zgyro as f64];
                if m.pressure_alt.is_finite() {
                    self.pressure_alt = Some(m.pressure_alt as f64);
                    if self.baro_ref.is_none() {
                        self.baro_ref = Some(m.pressure_alt as f64);
                    }
                }
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                self.position = Some((
                    now_ns,
                    [p.x as f64, p.y as f64, p.z as f64],
                    [p.vx as f64, p.vy as f64, p.vz as f64],
                ));
            }
            MavMessage::DISTANCE_SENSOR(d) => {
                if d.orientation != MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270 {
                    return true;
                }
                let ok = d.current_distance >= d.min_distance && d.current_distance <= d.max_distance;
                self.sonar = Some((now_ns, ok.then_some(d.current_distance as f64 / 100.0)));
            }
            MavMessage::SYS_STATUS(s) => {
                self.battery_voltage = if s.voltage_battery == u16::MAX { 0.0 } else { s.voltage_battery as f64 / 1000.0 };
                self.battery_remaining = (s.battery_remaining >= 0).then_some(s.battery_remaining as f64);
            }
            MavMessage::EXTENDED_SYS_STATE(e) => {
                self.landed_state = Some(e.landed_state);
            }
            _ => return false,
        }
        self.changed = true;
        true
    }

    pub fn take_changed(&mut self) -> bool {
        std::mem::take(&mut self.changed)
    }

    /// Re-zeroes the barometer (arming on the ground).
    pub fn rezero_baro(&mut self) {
        if let Some(p) = self.pressure_alt {
            self.baro_ref = Some(p);
        }
    }

    pub fn altitude_baro(&self) -> Option<f64> {
        Some(self.pressure_alt? - self.baro_ref?)
    }

    pub fn altitude_sonar(&self, now_ns: u64) -> Option<f64> {
        match self.sonar {
            Some((t, v)) if now_ns.saturating_sub(t) <= SONAR_MAX_AGE_NS => v,
            _ => None,
        }
    }

    pub fn local(&self, now_ns: u64) -> Option<([f64; 3], [f64; 3])> {
        match self.position {
            Some((t, p, v)) if now_ns.saturating_sub(t) <= POSITION_MAX_AGE_NS => Some((p, v)),
            _ => None,
        }
    }

    /// The best altitude above the take-off point: local position, else sonar, else baro.
    pub fn altitude(&self, now_ns: u64) -> Option<f64> {
        self.local(now_ns).map(|(p, _)| -p[2]).or_else(|| self.altitude_sonar(now_ns)).or_else(|| self.altitude_baro())
    }

    /// Climb rate (m/s, up) from the local velocity.
    pub fn climb_rate(&self, now_ns: u64) -> Option<f64> {
        self.local(now_ns).map(|(_, v)| -v[2])
    }

    pub fn landed(&self, armed: bool) -> bool {
        match self.landed_state {
            Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND) => true,
            Some(MavLandedState::MAV_LANDED_STATE_UNDEFINED) | None => !armed,
            Some(_) => false,
        }
    }

    /// Fills the telemetry part of `vehicle/state`.
    pub fn fill(&self, now_ns: u64, s: &mut VehicleState) {
        s.attitude = self.attitude;
        s.rates = self.rates;
        s.accel = self.accel;
        s.gyro = self.gyro;
        s.altitude_sonar_m = self.altitude_sonar(now_ns);
        s.altitude_baro_m = self.altitude_baro();
        let local = self.local(now_ns);
        s.local_position = local.map(|(p, _)| p);
        s.local_velocity = local.map(|(_, v)| v);
        s.battery_voltage = self.battery_voltage;
        s.battery_remaining_pct = self.battery_remaining;
        s.landed = self.landed(s.armed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{self as apm, MavDistanceSensor};

    fn sonar(cm: u16, orientation: MavSensorOrientation) -> MavMessage {
        MavMessage::DISTANCE_SENSOR(apm::DISTANCE_SENSOR_DATA {
            time_boot_ms: 0,
            min_distance: 20,
            max_distance: 400,
            current_distance: cm,
            mavtype: MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND,
            id: 0,
            orientation,
            covariance: 0,
        })
    }

    #[test]
    fn sonar_in_metres_within_range_and_fresh() {
        let mut t = Telemetry::default();
        t.update(0, &sonar(150, MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270));
        assert_eq!(t.altitude_sonar(0), Some(1.5));
        assert_eq!(t.altitude_sonar(600_000_000), None);
        t.update(0, &sonar(500, MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270));
        assert_eq!(t.altitude_sonar(0), None);
        // A forward-looking range finder is not an altitude.
        t.update(0, &sonar(100, MavSensorOrientation::MAV_SENSOR_ROTATION_NONE));
        assert_eq!(t.altitude_sonar(0), None);
    }

    #[test]
    fn baro_is_relative_to_the_take_off_point() {
        let mut t = Telemetry::default();
        let imu = |alt: f32| {
            MavMessage::HIGHRES_IMU(apm::HIGHRES_IMU_DATA { pressure_alt: alt, zacc: -9.81, ..Default::default() })
        };
        t.update(0, &imu(102.0));
        assert_eq!(t.altitude_baro(), Some(0.0));
        t.update(0, &imu(104.5));
        assert_eq!(t.altitude_baro(), Some(2.5));
        t.rezero_baro();
        assert_eq!(t.altitude_baro(), Some(0.0));
        assert_eq!(t.accel[2], -9.81f32 as f64);
    }

    #[test]
    fn battery_and_landed_state() {
        let mut t = Telemetry::default();
        t.update(
            0,
            &MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA { voltage_battery: 11_850, battery_remaining: -1, ..Default::default() }),
        );
        let mut s = VehicleState { armed: true, ..Default::default() };
        t.fill(0, &mut s);
        assert_eq!(s.battery_voltage, 11.85);
        assert_eq!(s.battery_remaining_pct, None);
        assert!(!s.landed, "armed without EXTENDED_SYS_STATE: flying");
        t.update(
            0,
            &MavMessage::EXTENDED_SYS_STATE(apm::EXTENDED_SYS_STATE_DATA {
                landed_state: MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                ..Default::default()
            }),
        );
        t.fill(0, &mut s);
        assert!(s.landed);
    }
}
