//! PX4's custom flight modes as MAVLink carries them.
//!
//! HEARTBEAT's `custom_mode` is PX4's `px4_custom_mode` union (little-endian): bits 16-23 the
//! main mode, bits 24-31 the sub mode (only AUTO and POSCTL have sub modes). MAV_CMD_DO_SET_MODE
//! carries them as param2 (main) and param3 (sub), with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in
//! param1.
//!
//! | main mode      | value | sub modes                                                        |
//! |----------------|-------|------------------------------------------------------------------|
//! | MANUAL         | 1     |                                                                  |
//! | ALTCTL         | 2     |                                                                  |
//! | POSCTL         | 3     | POSCTL 0, ORBIT 1, SLOW 2                                        |
//! | AUTO           | 4     | READY 1, TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6, FOLLOW_TARGET 8, PRECLAND 9 |
//! | ACRO           | 5     |                                                                  |
//! | OFFBOARD       | 6     |                                                                  |
//! | STABILIZED     | 7     |                                                                  |
//! | RATTITUDE      | 8     | (legacy)                                                         |
//!
//! The simulator flies OFFBOARD, AUTO.TAKEOFF, AUTO.LOITER (hold) and AUTO.LAND.

use crate::autopilot::NavMode;

pub const MAIN_MANUAL: u8 = 1;
pub const MAIN_ALTCTL: u8 = 2;
pub const MAIN_POSCTL: u8 = 3;
pub const MAIN_AUTO: u8 = 4;
pub const MAIN_ACRO: u8 = 5;
pub const MAIN_OFFBOARD: u8 = 6;
pub const MAIN_STABILIZED: u8 = 7;
pub const MAIN_RATTITUDE: u8 = 8;

pub const AUTO_READY: u8 = 1;
pub const AUTO_TAKEOFF: u8 = 2;
pub const AUTO_LOITER: u8 = 3;
pub const AUTO_MISSION: u8 = 4;
pub const AUTO_RTL: u8 = 5;
pub const AUTO_LAND: u8 = 6;
pub const AUTO_FOLLOW_TARGET: u8 = 8;
pub const AUTO_PRECLAND: u8 = 9;

/// A PX4 (main, sub) mode pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Px4Mode {
    pub main: u8,
    pub sub: u8,
}

impl Px4Mode {
    pub const OFFBOARD: Px4Mode = Px4Mode::new(MAIN_OFFBOARD, 0);
    pub const AUTO_TAKEOFF: Px4Mode = Px4Mode::new(MAIN_AUTO, AUTO_TAKEOFF);
    pub const AUTO_LOITER: Px4Mode = Px4Mode::new(MAIN_AUTO, AUTO_LOITER);
    pub const AUTO_LAND: Px4Mode = Px4Mode::new(MAIN_AUTO, AUTO_LAND);
    pub const POSCTL: Px4Mode = Px4Mode::new(MAIN_POSCTL, 0);

    pub const fn new(main: u8, sub: u8) -> Self {
        Px4Mode { main, sub }
    }

    /// HEARTBEAT / SET_MODE `custom_mode`.
    pub const fn custom_mode(self) -> u32 {
        ((self.sub as u32) << 24) | ((self.main as u32) << 16)
    }

    pub const fn from_custom_mode(custom_mode: u32) -> Self {
        Px4Mode {
            main: ((custom_mode >> 16) & 0xFF) as u8,
            sub: ((custom_mode >> 24) & 0xFF) as u8,
        }
    }

    /// The mode PX4 reports for the autopilot's navigation state.
    pub fn from_nav(nav: NavMode) -> Self {
        match nav {
            NavMode::Hold => Px4Mode::AUTO_LOITER,
            NavMode::Takeoff => Px4Mode::AUTO_TAKEOFF,
            NavMode::Land => Px4Mode::AUTO_LAND,
            NavMode::Offboard => Px4Mode::OFFBOARD,
        }
    }

    /// PX4's (QGroundControl's) name of the mode.
    pub fn name(self) -> &'static str {
        match (self.main, self.sub) {
            (MAIN_MANUAL, _) => "MANUAL",
            (MAIN_ALTCTL, _) => "ALTCTL",
            (MAIN_POSCTL, _) => "POSCTL",
            (MAIN_ACRO, _) => "ACRO",
            (MAIN_OFFBOARD, _) => "OFFBOARD",
            (MAIN_STABILIZED, _) => "STABILIZED",
            (MAIN_RATTITUDE, _) => "RATTITUDE",
            (MAIN_AUTO, AUTO_READY) => "AUTO.READY",
            (MAIN_AUTO, AUTO_TAKEOFF) => "AUTO.TAKEOFF",
            (MAIN_AUTO, AUTO_LOITER) => "AUTO.LOITER",
            (MAIN_AUTO, AUTO_MISSION) => "AUTO.MISSION",
            (MAIN_AUTO, AUTO_RTL) => "AUTO.RTL",
            (MAIN_AUTO, AUTO_LAND) => "AUTO.LAND",
            (MAIN_AUTO, AUTO_FOLLOW_TARGET) => "AUTO.FOLLOW_TARGET",
            (MAIN_AUTO, AUTO_PRECLAND) => "AUTO.PRECLAND",
            _ => "UNKNOWN",
        }
    }

    /// Manual modes need stick input (MANUAL_CONTROL / RC), which the simulator does not take.
    pub fn is_manual(self) -> bool {
        matches!(
            self.main,
            MAIN_MANUAL | MAIN_ALTCTL | MAIN_POSCTL | MAIN_ACRO | MAIN_STABILIZED | MAIN_RATTITUDE
        )
    }
}
