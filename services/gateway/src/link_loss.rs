//! What the vehicle does when its link to the ground station is gone (`link/ground` from the
//! vehicle's bridge, see vnav-link's `ground_link`): hold — hover on the gateway's own
//! setpoints, as a mission pause — and, if the link is still gone after `hold_s`, return to the
//! take-off point and land there, or land where it is. When the link comes back during the
//! hold the mission resumes (the controller's stream takes over again, slewed like any resume);
//! once the return or the landing has begun it is carried through (also when the link comes
//! back meanwhile), and the operator may start the mission again from the ground.
//!
//! ```toml
//! [link_loss]
//! enabled = true        # default false: a vehicle flying without a ground station
//! hold_s = 5.0          # hover this long on a lost ground link
//! action = "return"     # then: return (to the take-off point, then land) | land | hold
//! return_radius_m = 0.3 # the return is over within this horizontal distance of the take-off point
//! ```
//!
//! Pure state (time comes in); the gateway turns the decisions into setpoints and commands.

use mavlink::dialects::ardupilotmega::{MavFrame, MavMessage, PositionTargetTypemask as Ptm, SET_POSITION_TARGET_LOCAL_NED_DATA};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LossAction {
    /// Fly back to the take-off point at the current altitude, then land.
    #[default]
    Return,
    /// Land where it is.
    Land,
    /// Keep hovering until the link is back.
    Hold,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkLossConfig {
    pub enabled: bool,
    pub hold_s: f64,
    pub action: LossAction,
    pub return_radius_m: f64,
}

impl Default for LinkLossConfig {
    fn default() -> Self {
        LinkLossConfig { enabled: false, hold_s: 5.0, action: LossAction::Return, return_radius_m: 0.3 }
    }
}

impl LinkLossConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.hold_s.is_finite() && self.hold_s >= 0.0) {
            return Err("link_loss.hold_s must be ≥ 0".into());
        }
        if !(self.return_radius_m.is_finite() && self.return_radius_m > 0.0) {
            return Err("link_loss.return_radius_m must be > 0".into());
        }
        Ok(())
    }
}

/// What the gateway is to do now.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Decision {
    /// Hover on our own setpoints (the mission is paused).
    Hold,
    /// The link is back within the hold: follow the controller again.
    Resume,
    /// Fly to this take-off point (north, east) at the current altitude.
    Return([f64; 2]),
    /// Land here (also: the return has arrived).
    Land,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum State {
    /// Link up (or never seen: no ground station, nothing to lose).
    Normal,
    Holding { since_ns: u64 },
    Returning,
    /// The action is under way or done; waits for the link before anything else.
    Done,
}

#[derive(Clone, Debug)]
pub struct LinkLoss {
    cfg: LinkLossConfig,
    state: State,
    link_up: bool,
}

impl LinkLoss {
    pub fn new(cfg: LinkLossConfig) -> LinkLoss {
        LinkLoss { cfg, state: State::Normal, link_up: false }
    }

    pub fn holding(&self) -> bool {
        matches!(self.state, State::Holding { .. })
    }
    pub fn returning(&self) -> bool {
        self.state == State::Returning
    }

    /// A `link/ground` state; `flying`: the mission is being flown (the controller followed).
    pub fn on_ground_link(&mut self, now_ns: u64, connected: bool, flying: bool) -> Option<Decision> {
        let was_up = std::mem::replace(&mut self.link_up, connected);
        if !self.cfg.enabled {
            return None;
        }
        match (was_up, connected, self.state) {
            (true, false, State::Normal) if flying => {
                self.state = State::Holding { since_ns: now_ns };
                Some(Decision::Hold)
            }
            (_, true, State::Holding { .. }) => {
                self.state = State::Normal;
                Some(Decision::Resume)
            }
            // A return under way is carried through to its landing (the autopilot is on its
            // way home; the operator may start the mission again once it has landed).
            (_, true, State::Done) => {
                self.state = State::Normal;
                None
            }
            _ => None,
        }
    }

    /// Time passing while holding or returning. `position`: the autopilot's local position.
    pub fn tick(&mut self, now_ns: u64, home: [f64; 2], position: Option<[f64; 3]>) -> Option<Decision> {
        match self.state {
            State::Holding { since_ns } if now_ns.saturating_sub(since_ns) as f64 * 1e-9 >= self.cfg.hold_s => match self.cfg.action {
                LossAction::Hold => None,
                LossAction::Land => {
                    self.state = State::Done;
                    Some(Decision::Land)
                }
                // Without a position the autopilot cannot be sent home: land where it is.
                LossAction::Return if position.is_none() => {
                    self.state = State::Done;
                    Some(Decision::Land)
                }
                LossAction::Return => {
                    self.state = State::Returning;
                    Some(Decision::Return(home))
                }
            },
            State::Returning => {
                let p = position?;
                if (p[0] - home[0]).hypot(p[1] - home[1]) <= self.cfg.return_radius_m {
                    self.state = State::Done;
                    return Some(Decision::Land);
                }
                None
            }
            _ => None,
        }
    }

    /// The gateway gave up the flight (landed, aborted): nothing to hold any more.
    pub fn reset(&mut self) {
        self.state = State::Normal;
    }
}

/// SET_POSITION_TARGET_LOCAL_NED to `target` (north, east, down), heading `yaw`: the
/// autopilot's own position controller flies the return.
pub fn position_target(target: [f64; 3], yaw: f64, time_boot_ms: u32, system: (u8, u8)) -> MavMessage {
    let mask = Ptm::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | Ptm::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | Ptm::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | Ptm::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | Ptm::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | Ptm::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | Ptm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: target[0] as f32,
        y: target[1] as f32,
        z: target[2] as f32,
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: yaw as f32,
        yaw_rate: 0.0,
        type_mask: mask,
        target_system: system.0,
        target_component: system.1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn on(action: LossAction) -> LinkLoss {
        LinkLoss::new(LinkLossConfig { enabled: true, hold_s: 3.0, action, return_radius_m: 0.3 })
    }

    #[test]
    fn hold_then_return_then_land_at_home() {
        let mut l = on(LossAction::Return);
        assert_eq!(l.on_ground_link(0, true, true), None);
        assert_eq!(l.on_ground_link(S, false, true), Some(Decision::Hold));
        let here = Some([-3.0, 2.0, -1.5]);
        assert_eq!(l.tick(3 * S, [0.0, 0.0], here), None, "still holding at 2 s");
        assert_eq!(l.tick(4 * S, [0.0, 0.0], here), Some(Decision::Return([0.0, 0.0])));
        assert!(l.returning());
        assert_eq!(l.tick(5 * S, [0.0, 0.0], Some([-1.0, 0.5, -1.5])), None);
        // The link back on the way home: the return goes on to its landing.
        assert_eq!(l.on_ground_link(5 * S, true, false), None);
        assert!(l.returning());
        assert_eq!(l.tick(6 * S, [0.0, 0.0], Some([-0.1, 0.2, -1.5])), Some(Decision::Land));
        assert_eq!(l.tick(7 * S, [0.0, 0.0], Some([0.0, 0.0, -1.0])), None, "land once");
        // The link comes back: nothing to undo, ready for the next loss.
        assert_eq!(l.on_ground_link(8 * S, true, false), None);
        assert!(!l.holding() && !l.returning());
    }

    #[test]
    fn the_link_back_within_the_hold_resumes() {
        let mut l = on(LossAction::Land);
        l.on_ground_link(0, true, true);
        assert_eq!(l.on_ground_link(S, false, true), Some(Decision::Hold));
        assert_eq!(l.on_ground_link(2 * S, true, true), Some(Decision::Resume));
        assert_eq!(l.tick(10 * S, [0.0, 0.0], None), None);
        // A loss that outlasts the hold lands.
        l.on_ground_link(11 * S, false, true);
        assert_eq!(l.tick(14 * S, [0.0, 0.0], None), Some(Decision::Land));
    }

    #[test]
    fn no_ground_station_or_not_flying_or_disabled_means_nothing() {
        let mut l = on(LossAction::Return);
        assert_eq!(l.on_ground_link(0, false, true), None, "never up: no ground station");
        l.on_ground_link(S, true, false);
        assert_eq!(l.on_ground_link(2 * S, false, false), None, "on the ground");
        let mut off = LinkLoss::new(LinkLossConfig::default());
        off.on_ground_link(0, true, true);
        assert_eq!(off.on_ground_link(S, false, true), None);
        // Return without a position: land where it is.
        let mut l = on(LossAction::Return);
        l.on_ground_link(0, true, true);
        l.on_ground_link(S, false, true);
        assert_eq!(l.tick(5 * S, [0.0, 0.0], None), Some(Decision::Land));
        let mut h = on(LossAction::Hold);
        h.on_ground_link(0, true, true);
        h.on_ground_link(S, false, true);
        assert_eq!(h.tick(100 * S, [0.0, 0.0], None), None);
        assert!(h.holding());
        assert!(LinkLossConfig { hold_s: -1.0, ..Default::default() }.validate().is_err());
    }
}
