//! Which autopilot is on the other end, and its flight modes.
//!
//! Recognised from HEARTBEAT (`autopilot`, `type`), as QGroundControl does:
//! * MAV_AUTOPILOT_PX4, any multirotor → [`AutopilotKind::Px4`]. `custom_mode` is PX4's
//!   `px4_custom_mode` union: bits 16-23 main mode, bits 24-31 sub mode (AUTO's). DO_SET_MODE
//!   takes param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main, param3 = sub.
//! * MAV_AUTOPILOT_ARDUPILOTMEGA with a copter type (quad, hexa, octo, tri, coaxial, heli) →
//!   [`AutopilotKind::ArduCopter`]. `custom_mode` is the copter mode number (COPTER_MODE_*);
//!   DO_SET_MODE takes param1 = CUSTOM_MODE_ENABLED, param2 = the mode number.
//! * Anything else (a GCS, a camera, ArduPlane/Rover) is not an autopilot we can fly.

use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavType};
use vnav_schemas::{Autopilot, FlightMode};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AutopilotKind {
    Px4,
    ArduCopter,
}

impl AutopilotKind {
    pub fn name(self) -> &'static str {
        match self {
            AutopilotKind::Px4 => "PX4",
            AutopilotKind::ArduCopter => "ArduPilot",
        }
    }

    pub fn schema(self) -> Autopilot {
        match self {
            AutopilotKind::Px4 => Autopilot::Px4,
            AutopilotKind::ArduCopter => Autopilot::ArduPilot,
        }
    }
}

/// What a HEARTBEAT says about its sender.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Recognised {
    Autopilot(AutopilotKind),
    /// An autopilot we do not fly (reported once, in words).
    Unsupported(MavAutopilot, MavType),
    /// Not an autopilot (GCS, companion, peripheral): ignored.
    NotAutopilot,
}

fn is_multicopter(t: MavType) -> bool {
    matches!(
        t,
        MavType::MAV_TYPE_QUADROTOR
            | MavType::MAV_TYPE_HEXAROTOR
            | MavType::MAV_TYPE_OCTOROTOR
            | MavType::MAV_TYPE_TRICOPTER
            | MavType::MAV_TYPE_COAXIAL
            | MavType::MAV_TYPE_HELICOPTER
            | MavType::MAV_TYPE_DODECAROTOR
            | MavType::MAV_TYPE_DECAROTOR
    )
}

pub fn recognise(hb: &HEARTBEAT_DATA) -> Recognised {
    match hb.autopilot {
        MavAutopilot::MAV_AUTOPILOT_INVALID => Recognised::NotAutopilot,
        _ if matches!(
            hb.mavtype,
            MavType::MAV_TYPE_GCS | MavType::MAV_TYPE_ONBOARD_CONTROLLER | MavType::MAV_TYPE_CAMERA | MavType::MAV_TYPE_GIMBAL
        ) =>
        {
            Recognised::NotAutopilot
        }
        MavAutopilot::MAV_AUTOPILOT_PX4 if is_multicopter(hb.mavtype) => Recognised::Autopilot(AutopilotKind::Px4),
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA if is_multicopter(hb.mavtype) => {
            Recognised::Autopilot(AutopilotKind::ArduCopter)
        }
        a => Recognised::Unsupported(a, hb.mavtype),
    }
}

pub fn is_armed(hb: &HEARTBEAT_DATA) -> bool {
    hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
}

// ------------------------------------------------------------------ PX4

pub mod px4 {
    pub const MAIN_MANUAL: u8 = 1;
    pub const MAIN_ALTCTL: u8 = 2;
    pub const MAIN_POSCTL: u8 = 3;
    pub const MAIN_AUTO: u8 = 4;
    pub const MAIN_ACRO: u8 = 5;
    pub const MAIN_OFFBOARD: u8 = 6;
    pub const MAIN_STABILIZED: u8 = 7;
    pub const AUTO_TAKEOFF: u8 = 2;
    pub const AUTO_LOITER: u8 = 3;
    pub const AUTO_LAND: u8 = 6;

    pub fn split(custom_mode: u32) -> (u8, u8) {
        (((custom_mode >> 16) & 0xFF) as u8, ((custom_mode >> 24) & 0xFF) as u8)
    }
}

// ------------------------------------------------------------ ArduCopter

pub mod copter {
    pub const STABILIZE: u32 = 0;
    pub const ACRO: u32 = 1;
    pub const ALT_HOLD: u32 = 2;
    pub const AUTO: u32 = 3;
    pub const GUIDED: u32 = 4;
    pub const LOITER: u32 = 5;
    pub const RTL: u32 = 6;
    pub const LAND: u32 = 9;
    pub const POSHOLD: u32 = 16;
    pub const BRAKE: u32 = 17;
    pub const GUIDED_NOGPS: u32 = 20;
}

/// A mode the gateway asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WantedMode {
    /// PX4 OFFBOARD.
    Offboard,
    /// ArduCopter GUIDED (take-off, velocity setpoints).
    Guided,
    /// ArduCopter GUIDED_NOGPS (attitude setpoints).
    GuidedNoGps,
    Land,
}

impl WantedMode {
    /// DO_SET_MODE params 1-3 for `kind`.
    pub fn set_mode_params(self, kind: AutopilotKind) -> [f32; 3] {
        let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
        match (kind, self) {
            (AutopilotKind::Px4, WantedMode::Land) => [custom, px4::MAIN_AUTO as f32, px4::AUTO_LAND as f32],
            (AutopilotKind::Px4, _) => [custom, px4::MAIN_OFFBOARD as f32, 0.0],
            (AutopilotKind::ArduCopter, WantedMode::Land) => [custom, copter::LAND as f32, 0.0],
            (AutopilotKind::ArduCopter, WantedMode::GuidedNoGps) => [custom, copter::GUIDED_NOGPS as f32, 0.0],
            (AutopilotKind::ArduCopter, _) => [custom, copter::GUIDED as f32, 0.0],
        }
    }

    pub fn name(self, kind: AutopilotKind) -> &'static str {
        match (kind, self) {
            (AutopilotKind::Px4, WantedMode::Land) => "AUTO.LAND",
            (AutopilotKind::Px4, _) => "OFFBOARD",
            (AutopilotKind::ArduCopter, WantedMode::Land) => "LAND",
            (AutopilotKind::ArduCopter, WantedMode::GuidedNoGps) => "GUIDED_NOGPS",
            (AutopilotKind::ArduCopter, _) => "GUIDED",
        }
    }

    /// Whether a HEARTBEAT `custom_mode` shows this mode.
    pub fn is_shown_by(self, kind: AutopilotKind, custom_mode: u32) -> bool {
        match kind {
            AutopilotKind::Px4 => {
                let (main, sub) = px4::split(custom_mode);
                match self {
                    WantedMode::Land => main == px4::MAIN_AUTO && sub == px4::AUTO_LAND,
                    _ => main == px4::MAIN_OFFBOARD,
                }
            }
            AutopilotKind::ArduCopter => {
                custom_mode
                    == match self {
                        WantedMode::Land => copter::LAND,
                        WantedMode::GuidedNoGps => copter::GUIDED_NOGPS,
                        _ => copter::GUIDED,
                    }
            }
        }
    }
}

/// The schema's mode for a HEARTBEAT `custom_mode`.
pub fn flight_mode(kind: AutopilotKind, custom_mode: u32) -> FlightMode {
    match kind {
        AutopilotKind::Px4 => {
            let (main, sub) = px4::split(custom_mode);
            match (main, sub) {
                (px4::MAIN_OFFBOARD, _) => FlightMode::Offboard,
                (px4::MAIN_AUTO, px4::AUTO_TAKEOFF) => FlightMode::Takeoff,
                (px4::MAIN_AUTO, px4::AUTO_LAND) => FlightMode::Land,
                (px4::MAIN_AUTO, px4::AUTO_LOITER) => FlightMode::Hold,
                (px4::MAIN_MANUAL | px4::MAIN_ALTCTL | px4::MAIN_POSCTL | px4::MAIN_ACRO | px4::MAIN_STABILIZED, _) => {
                    FlightMode::Manual
                }
                _ => FlightMode::Other(custom_mode),
            }
        }
        AutopilotKind::ArduCopter => match custom_mode {
            copter::GUIDED | copter::GUIDED_NOGPS => FlightMode::Offboard,
            copter::LAND => FlightMode::Land,
            copter::LOITER | copter::POSHOLD | copter::BRAKE | copter::ALT_HOLD => FlightMode::Hold,
            copter::STABILIZE | copter::ACRO => FlightMode::Manual,
            m => FlightMode::Other(m),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::MavState;

    fn hb(autopilot: MavAutopilot, mavtype: MavType, custom_mode: u32) -> HEARTBEAT_DATA {
        HEARTBEAT_DATA {
            custom_mode,
            mavtype,
            autopilot,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        }
    }

    #[test]
    fn recognises_px4_and_arducopter_and_ignores_others() {
        let px4 = hb(MavAutopilot::MAV_AUTOPILOT_PX4, MavType::MAV_TYPE_QUADROTOR, 0);
        assert_eq!(recognise(&px4), Recognised::Autopilot(AutopilotKind::Px4));
        let apm = hb(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, MavType::MAV_TYPE_HEXAROTOR, 0);
        assert_eq!(recognise(&apm), Recognised::Autopilot(AutopilotKind::ArduCopter));
        let plane = hb(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, MavType::MAV_TYPE_FIXED_WING, 0);
        assert!(matches!(recognise(&plane), Recognised::Unsupported(..)));
        let gcs = hb(MavAutopilot::MAV_AUTOPILOT_INVALID, MavType::MAV_TYPE_GCS, 0);
        assert_eq!(recognise(&gcs), Recognised::NotAutopilot);
    }

    #[test]
    fn px4_custom_modes_decode() {
        // OFFBOARD main 6 in bits 16-23; AUTO.LAND main 4 sub 6.
        assert_eq!(flight_mode(AutopilotKind::Px4, 6 << 16), FlightMode::Offboard);
        assert_eq!(flight_mode(AutopilotKind::Px4, (6 << 24) | (4 << 16)), FlightMode::Land);
        assert_eq!(flight_mode(AutopilotKind::Px4, (2 << 24) | (4 << 16)), FlightMode::Takeoff);
        assert_eq!(flight_mode(AutopilotKind::Px4, (3 << 24) | (4 << 16)), FlightMode::Hold);
        assert_eq!(flight_mode(AutopilotKind::Px4, 3 << 16), FlightMode::Manual);
        assert!(WantedMode::Land.is_shown_by(AutopilotKind::Px4, (6 << 24) | (4 << 16)));
        assert!(!WantedMode::Land.is_shown_by(AutopilotKind::Px4, (3 << 24) | (4 << 16)));
        assert_eq!(WantedMode::Offboard.set_mode_params(AutopilotKind::Px4), [1.0, 6.0, 0.0]);
        assert_eq!(WantedMode::Land.set_mode_params(AutopilotKind::Px4), [1.0, 4.0, 6.0]);
    }

    #[test]
    fn copter_modes_decode() {
        assert_eq!(flight_mode(AutopilotKind::ArduCopter, 4), FlightMode::Offboard);
        assert_eq!(flight_mode(AutopilotKind::ArduCopter, 20), FlightMode::Offboard);
        assert_eq!(flight_mode(AutopilotKind::ArduCopter, 9), FlightMode::Land);
        assert_eq!(flight_mode(AutopilotKind::ArduCopter, 0), FlightMode::Manual);
        assert_eq!(flight_mode(AutopilotKind::ArduCopter, 6), FlightMode::Other(6));
        assert_eq!(WantedMode::GuidedNoGps.set_mode_params(AutopilotKind::ArduCopter), [1.0, 20.0, 0.0]);
        assert!(WantedMode::Guided.is_shown_by(AutopilotKind::ArduCopter, 4));
        assert!(!WantedMode::Guided.is_shown_by(AutopilotKind::ArduCopter, 20));
    }
}
