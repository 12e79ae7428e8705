//! The gateway's link-loss behaviour on the scripted PX4 of the parent module.

use super::*;
use crate::link_loss::{LinkLossConfig, LossAction};
use vnav_schemas::GroundLink;

fn cfg(action: LossAction, hold_s: f64) -> GatewayConfig {
    GatewayConfig { link_loss: LinkLossConfig { enabled: true, hold_s, action, return_radius_m: 0.3 }, ..GatewayConfig::default() }
}

fn ground(r: &mut Rig, connected: bool) {
    let mut out = Output::default();
    r.gw.on_ground_link(r.now, &GroundLink { connected, ..Default::default() }, &mut out);
    r.collect(out);
}

#[test]
fn a_lost_ground_link_holds_then_returns_home_and_lands() {
    let mut r = flying_px4(cfg(LossAction::Return, 1.0));
    ground(&mut r, true);
    r.run(100, Some(nav()), false);
    ground(&mut r, false);
    assert_eq!(r.gw.phase(), Phase::Paused);
    assert!(r.has_report(Level::Warn, "ground link lost: holding"));
    // Holding: level hover, whatever the controller says.
    r.run(500, Some(nav()), false);
    assert_eq!(r.gw.last_sent().unwrap().pitch, 0.0);
    r.setpoints.clear();
    r.run(600, Some(nav()), false);
    assert!(r.has_report(Level::Warn, "returning to the take-off point (0.00, 0.00)"), "{:?}", r.reports);
    // Position setpoints over the take-off point at the altitude of the hold ...
    let home = r.setpoints.iter().find_map(|(_, m)| match m {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) => Some((p.x, p.y, p.z)),
        _ => None,
    });
    let (x, y, z) = home.expect("a position setpoint home");
    assert!(x.abs() < 1e-6 && y.abs() < 1e-6 && (z + 1.5).abs() < 0.2, "({x}, {y}, {z})");
    // ... and the fake is there already (its local x, y are 0): it lands.
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).len(), 1);
    assert_eq!(r.gw.phase(), Phase::Landing);
    assert!(r.has_report(Level::Warn, "back over the take-off point: landing"));
}

#[test]
fn the_link_back_within_the_hold_resumes_at_the_next_command_and_stale_commands_do_not_land() {
    let mut r = flying_px4(cfg(LossAction::Land, 6.0));
    ground(&mut r, true);
    ground(&mut r, false);
    // The controller is on the ground (the seed's split): no commands while the link is gone,
    // and no "no command for 5 s: land" failsafe either while holding.
    r.run(5500, None, false);
    assert_eq!(r.gw.phase(), Phase::Paused);
    ground(&mut r, true);
    r.run(50, None, false);
    assert_eq!(r.gw.phase(), Phase::Paused, "resumes with the controller's stream, not before");
    r.run(100, Some(nav()), false);
    assert_eq!(r.gw.phase(), Phase::Flying);
    assert!((r.gw.last_sent().unwrap().pitch + 0.1).abs() < 1e-9);
    assert!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).is_empty());
    // Lost again for longer than the hold: land where it is.
    ground(&mut r, false);
    r.run(6100, None, false);
    assert_eq!(r.fake.commands_of(MavCmd::MAV_CMD_NAV_LAND).len(), 1);
    assert!(r.has_report(Level::Warn, "still lost after 6.0 s: landing"), "{:?}", r.reports);
}
