//! Nav(φ, θ, ψ, ϑ) of Algorithms 5 and 7 → the setpoint message of the autopilot on the link.
//!
//! Clamps (config), applied to every setpoint, the failsafe hover included:
//! * tilt: the angle between body z and the vertical, acos(cos φ cos θ); a command beyond
//!   `max_tilt_rad` is scaled down (φ and θ by the same factor, so the direction of the lean is
//!   kept) until it is exactly at the limit;
//! * yaw: an angle command is slew-limited, the sent ψ moving towards the commanded ψ by at most
//!   `max_yaw_rate_rad_s`·dt per setpoint (the short way round); a rate command is clamped;
//! * climb rate ϑ (positive up) to [−max_descent, +max_climb].
//!
//! Messages:
//! * SET_ATTITUDE_TARGET: q = q_z(ψ)·q_y(θ)·q_x(φ) (the ZYX Euler order of Eq. 3.25-3.27, NED →
//!   body FRD), body roll/pitch rates ignored, yaw rate ignored for angle commands.
//!   Thrust, whose meaning differs:
//!   - PX4: collective thrust 0..1. ϑ is flown by thrust = (T_h + k_p·(ϑ_cmd − ϑ))/(cos φ cos θ),
//!     T_h a hover-thrust estimate adapted in flight (T_h += k_i·(ϑ_cmd − ϑ)·dt, only when
//!     airborne and a measured ϑ exists), the cosine compensating the lift lost to tilt. ϑ is
//!     LOCAL_POSITION_NED's −vz. Clamped to [px4_thrust_min, px4_thrust_max].
//!   - ArduCopter GUIDED_NOGPS (GUID_OPTIONS bit 3 clear, the default): thrust is a climb rate,
//!     0.5 holds altitude, 1 = +PILOT_SPEED_UP, 0 = −PILOT_SPEED_DN (PILOT_SPEED_UP when 0).
//! * SET_POSITION_TARGET_LOCAL_NED (`setpoint_type = "velocity"`): velocities only, LOCAL_NED.
//!   The commanded lean is read as a horizontal speed demand, `velocity_per_rad` m/s per rad:
//!   forward = −θ·k, right = φ·k in the heading frame of the vehicle's current ψ, rotated to
//!   NED; vz = −ϑ; yaw angle (or yaw rate) as commanded.

use crate::autopilot::AutopilotKind;
use crate::config::{GatewayConfig, SetpointType, YawInput};
use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask as Atm, MavFrame, MavMessage, PositionTargetTypemask as Ptm, SET_ATTITUDE_TARGET_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use vnav_common::angle::wrap_pi;
use vnav_schemas::Nav;

/// tilt(φ, θ) = acos(cos φ cos θ).
pub fn tilt(roll: f64, pitch: f64) -> f64 {
    (roll.cos() * pitch.cos()).clamp(-1.0, 1.0).acos()
}

/// (φ, θ) scaled by one factor so that tilt ≤ `max`.
pub fn clamp_tilt(roll: f64, pitch: f64, max: f64) -> (f64, f64) {
    if tilt(roll, pitch) <= max {
        return (roll, pitch);
    }
    // tilt(sφ, sθ) grows monotonically with s on [0, 1] for |φ|, |θ| < π/2: bisection.
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if tilt(mid * roll, mid * pitch) > max {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    (lo * roll, lo * pitch)
}

/// The next ψ sent when moving from `sent` towards `target` at ≤ `max_rate` for `dt`.
pub fn slew_yaw(sent: f64, target: f64, max_rate: f64, dt: f64) -> f64 {
    let step = max_rate * dt.max(0.0);
    let d = wrap_pi(target - sent);
    wrap_pi(sent + d.clamp(-step, step))
}

pub fn clamp_climb(climb: f64, max_up: f64, max_down: f64) -> f64 {
    climb.clamp(-max_down, max_up)
}

/// [w, x, y, z] of q_z(ψ)·q_y(θ)·q_x(φ).
pub fn quaternion(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (0.5 * roll).sin_cos();
    let (sp, cp) = (0.5 * pitch).sin_cos();
    let (sy, cy) = (0.5 * yaw).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// ArduCopter GUIDED_NOGPS thrust for climb rate `climb` (m/s, up).
pub fn ardupilot_thrust(climb: f64, speed_up: f64, speed_dn: f64) -> f64 {
    let dn = if speed_dn > 0.0 { speed_dn } else { speed_up };
    let t = if climb >= 0.0 { 0.5 + 0.5 * climb / speed_up } else { 0.5 + 0.5 * climb / dn };
    t.clamp(0.0, 1.0)
}

/// What the shaper needs to know about the vehicle now.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VehicleNow {
    pub yaw: f64,
    /// Measured climb rate (m/s, up), when the autopilot reports a velocity.
    pub climb_rate: Option<f64>,
    pub airborne: bool,
    /// Altitude above the take-off point (m), when known.
    pub altitude: Option<f64>,
}

/// The command as it went out, after the clamps.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sent {
    pub roll: f64,
    pub pitch: f64,
    /// ψ sent (angle input) or ψ̇ sent (rate input).
    pub yaw: f64,
    pub climb_rate: f64,
    /// The thrust field (attitude setpoints).
    pub thrust: f64,
}

/// Clamps and converts commands; keeps the yaw slew and the PX4 hover-thrust estimate.
#[derive(Clone, Debug)]
pub struct Shaper {
    cfg: GatewayConfig,
    sent_yaw: Option<f64>,
    hover_thrust: f64,
}

impl Shaper {
    pub fn new(cfg: &GatewayConfig) -> Self {
        Shaper { cfg: cfg.clone(), sent_yaw: None, hover_thrust: cfg.px4_hover_thrust }
    }

    pub fn hover_thrust(&self) -> f64 {
        self.hover_thrust
    }

    /// Level attitude, hold heading (the last ψ sent, else the current one), ϑ = 0.
    pub fn hover_nav(&self, now: &VehicleNow) -> Nav {
        let yaw = match self.cfg.yaw_input {
            YawInput::Angle => self.sent_yaw.unwrap_or(now.yaw),
            YawInput::Rate => 0.0,
        };
        Nav { roll: 0.0, pitch: 0.0, yaw, climb_rate: 0.0 }
    }

    /// Forget the yaw slew state (a new flight).
    pub fn reset(&mut self) {
        self.sent_yaw = None;
    }

    /// Applies the clamps; `dt` is the time since the previous setpoint.
    pub fn clamp(&mut self, nav: &Nav, now: &VehicleNow, dt: f64) -> Sent {
        let c = &self.cfg;
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        let (roll, pitch) = clamp_tilt(finite(nav.roll), finite(nav.pitch), c.max_tilt_rad);
        let mut climb_rate = clamp_climb(finite(nav.climb_rate), c.max_climb_rate_m_s, c.max_descent_rate_m_s);
        // The ceiling: above it no climb is sent, whatever the controller's estimate says (a
        // pose estimate stuck low would otherwise climb the vehicle away).
        if now.altitude.is_some_and(|a| a >= c.max_altitude_m) {
            climb_rate = climb_rate.min(0.0);
        }
        let yaw = match c.yaw_input {
            YawInput::Angle => {
                let target = if nav.yaw.is_finite() { nav.yaw } else { now.yaw };
                let from = self.sent_yaw.unwrap_or(now.yaw);
                let y = slew_yaw(from, target, c.max_yaw_rate_rad_s, dt);
                self.sent_yaw = Some(y);
                y
            }
            YawInput::Rate => finite(nav.yaw).clamp(-c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s),
        };
        Sent { roll, pitch, yaw, climb_rate, thrust: 0.0 }
    }

    /// The PX4 collective thrust for `sent` (see the module docs); adapts T_h.
    pub fn px4_thrust(&mut self, sent: &Sent, now: &VehicleNow, dt: f64) -> f64 {
        let c = &self.cfg;
        let err = now.climb_rate.map(|v| sent.climb_rate - v).unwrap_or(0.0);
        if now.airborne && now.climb_rate.is_some() {
            self.hover_thrust = (self.hover_thrust + c.px4_hover_thrust_ki * err * dt.clamp(0.0, 0.2))
                .clamp(c.px4_thrust_min, c.px4_thrust_max);
        }
        let tilt_gain = (sent.roll.cos() * sent.pitch.cos()).max(0.5);
        ((self.hover_thrust + c.px4_climb_kp * err) / tilt_gain).clamp(c.px4_thrust_min, c.px4_thrust_max)
    }

    /// The message for `nav` (one setpoint of the stream), and what was sent.
    pub fn setpoint(
        &mut self,
        kind: AutopilotKind,
        nav: &Nav,
        now: &VehicleNow,
        dt: f64,
        time_boot_ms: u32,
        target: (u8, u8),
    ) -> (MavMessage, Sent) {
        let mut sent = self.clamp(nav, now, dt);
        let rate_input = self.cfg.yaw_input == YawInput::Rate;
        let msg = match self.cfg.setpoint_type {
            SetpointType::Attitude => {
                sent.thrust = match kind {
                    AutopilotKind::Px4 => self.px4_thrust(&sent, now, dt),
                    AutopilotKind::ArduCopter => ardupilot_thrust(
                        sent.climb_rate,
                        self.cfg.ardupilot_pilot_speed_up_m_s,
                        self.cfg.ardupilot_pilot_speed_dn_m_s,
                    ),
                };
                let q_yaw = if rate_input { now.yaw } else { sent.yaw };
                let q = quaternion(sent.roll, sent.pitch, q_yaw);
                let mut mask = Atm::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                    | Atm::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE;
                if !rate_input {
                    mask |= Atm::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE;
                }
                MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                    time_boot_ms,
                    q: [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
                    body_roll_rate: 0.0,
                    body_pitch_rate: 0.0,
                    body_yaw_rate: if rate_input { sent.yaw as f32 } else { 0.0 },
                    thrust: sent.thrust as f32,
                    target_system: target.0,
                    target_component: target.1,
                    type_mask: mask,
                })
            }
            SetpointType::Velocity => {
                let k = self.cfg.velocity_per_rad;
                let (fwd, right) = (-sent.pitch * k, sent.roll * k);
                let (s, c) = now.yaw.sin_cos();
                let (vx, vy) = (c * fwd - s * right, s * fwd + c * right);
                let mut mask = Ptm::POSITION_TARGET_TYPEMASK_X_IGNORE
                    | Ptm::POSITION_TARGET_TYPEMASK_Y_IGNORE
                    | Ptm::POSITION_TARGET_TYPEMASK_Z_IGNORE
                    | Ptm::POSITION_TARGET_TYPEMASK_AX_IGNORE
                    | Ptm::POSITION_TARGET_TYPEMASK_AY_IGNORE
                    | Ptm::POSITION_TARGET_TYPEMASK_AZ_IGNORE;
                mask |= if rate_input {
                    Ptm::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                } else {
                    Ptm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
                };
                MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms,
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    vx: vx as f32,
                    vy: vy as f32,
                    vz: (-sent.climb_rate) as f32,
                    afx: 0.0,
                    afy: 0.0,
                    afz: 0.0,
                    yaw: if rate_input { 0.0 } else { sent.yaw as f32 },
                    yaw_rate: if rate_input { sent.yaw as f32 } else { 0.0 },
                    type_mask: mask,
                    target_system: target.0,
                    target_component: target.1,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                })
            }
        };
        (msg, sent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn tilt_is_clamped_to_exactly_the_limit_keeping_direction() {
        // 0.3 rad each: tilt = acos(cos²0.3) = 0.4216 rad > 0.35.
        assert!(close(tilt(0.3, 0.3), (0.3f64.cos().powi(2)).acos(), 1e-12));
        let (r, p) = clamp_tilt(0.3, 0.3, 0.35);
        assert!(close(tilt(r, p), 0.35, 1e-9));
        assert!(close(r, p, 1e-12));
        // One axis alone: tilt is that angle, clamped to the limit.
        let (r, p) = clamp_tilt(-0.5, 0.0, 0.35);
        assert!(close(r, -0.35, 1e-9) && p == 0.0);
        // Inside the limit nothing changes.
        assert_eq!(clamp_tilt(0.1, -0.2, 0.35), (0.1, -0.2));
    }

    #[test]
    fn yaw_slews_the_short_way_round() {
        // From 3.0 to −3.0 is +0.283 the short way (through ±π), limited to 1 rad/s × 0.1 s.
        let y = slew_yaw(3.0, -3.0, 1.0, 0.1);
        assert!(close(y, 3.1, 1e-12), "{y}");
        let y = slew_yaw(3.1, -3.1, 1.0, 0.1);
        assert!(close(y, -3.1, 1e-12), "{y}");
        assert!(close(slew_yaw(0.0, 0.05, 1.0, 0.1), 0.05, 1e-12));
        assert!(close(slew_yaw(0.0, -1.0, 0.5, 0.1), -0.05, 1e-12));
    }

    #[test]
    fn quaternion_matches_the_zyx_rotation() {
        let q = quaternion(0.0, 0.0, PI / 2.0);
        let h = (0.5f64).sqrt();
        assert!(close(q[0], h, 1e-12) && close(q[3], h, 1e-12) && q[1].abs() < 1e-12);
        let q = quaternion(0.2, 0.0, 0.0);
        assert!(close(q[0], 0.1f64.cos(), 1e-12) && close(q[1], 0.1f64.sin(), 1e-12));
        let q = quaternion(0.3, -0.2, 1.0);
        let n: f64 = q.iter().map(|x| x * x).sum();
        assert!(close(n, 1.0, 1e-12));
    }

    #[test]
    fn ardupilot_thrust_is_a_climb_rate() {
        assert_eq!(ardupilot_thrust(0.0, 2.5, 0.0), 0.5);
        assert!(close(ardupilot_thrust(1.25, 2.5, 0.0), 0.75, 1e-12));
        // PILOT_SPEED_DN = 0 means PILOT_SPEED_UP.
        assert!(close(ardupilot_thrust(-1.25, 2.5, 0.0), 0.25, 1e-12));
        assert!(close(ardupilot_thrust(-0.5, 2.5, 1.0), 0.25, 1e-12));
        assert_eq!(ardupilot_thrust(10.0, 2.5, 0.0), 1.0);
    }

    #[test]
    fn px4_thrust_compensates_tilt_and_climb_error() {
        let cfg = GatewayConfig::default();
        let mut s = Shaper::new(&cfg);
        let now = VehicleNow { yaw: 0.0, climb_rate: Some(0.0), airborne: false, altitude: None };
        let (msg, sent) = s.setpoint(AutopilotKind::Px4, &Nav { roll: 0.0, pitch: 0.0, yaw: 0.0, climb_rate: 0.5 }, &now, 0.05, 0, (1, 1));
        // Not airborne: T_h stays 0.5; thrust = 0.5 + 0.15 × 0.5.
        assert!(close(sent.thrust, 0.575, 1e-9), "{sent:?}");
        let MavMessage::SET_ATTITUDE_TARGET(m) = msg else { panic!() };
        assert!(close(m.thrust as f64, 0.575, 1e-6));
        assert!(m.type_mask.contains(Atm::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE));
        // Tilted 0.3 rad in roll with no climb error: 0.5 / cos 0.3.
        let (_, sent) = s.setpoint(AutopilotKind::Px4, &Nav { roll: 0.3, pitch: 0.0, yaw: 0.0, climb_rate: 0.0 }, &now, 0.05, 0, (1, 1));
        assert!(close(sent.thrust, 0.5 / 0.3f64.cos(), 1e-9));
        // Airborne, sinking 0.2 m/s while asked to hold: T_h grows by k_i × 0.2 × dt.
        let air = VehicleNow { yaw: 0.0, climb_rate: Some(-0.2), airborne: true, altitude: None };
        s.setpoint(AutopilotKind::Px4, &Nav::default(), &air, 0.1, 0, (1, 1));
        assert!(close(s.hover_thrust(), 0.5 + 0.05 * 0.2 * 0.1, 1e-12));
    }

    #[test]
    fn clamps_climb_and_yaw_rate_commands() {
        let cfg = GatewayConfig { yaw_input: YawInput::Rate, ..GatewayConfig::default() };
        let mut s = Shaper::new(&cfg);
        let now = VehicleNow { yaw: 0.4, climb_rate: None, airborne: true, altitude: None };
        let (msg, sent) = s.setpoint(
            AutopilotKind::ArduCopter,
            &Nav { roll: 0.0, pitch: 0.0, yaw: 3.0, climb_rate: -5.0 },
            &now,
            0.05,
            0,
            (1, 1),
        );
        assert_eq!(sent.yaw, cfg.max_yaw_rate_rad_s);
        assert_eq!(sent.climb_rate, -cfg.max_descent_rate_m_s);
        let MavMessage::SET_ATTITUDE_TARGET(m) = msg else { panic!() };
        assert!(!m.type_mask.contains(Atm::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE));
        assert_eq!(m.body_yaw_rate, 1.0);
        // Attitude keeps the current heading; thrust = 0.5 − 0.5 × 0.7 / 2.5.
        let q = quaternion(0.0, 0.0, 0.4);
        assert!(close(m.q[3] as f64, q[3], 1e-6));
        assert!(close(m.thrust as f64, 0.5 - 0.5 * 0.7 / 2.5, 1e-6));
    }

    #[test]
    fn no_climb_above_the_ceiling() {
        let cfg = GatewayConfig { max_altitude_m: 10.0, ..GatewayConfig::default() };
        let mut s = Shaper::new(&cfg);
        let up = Nav { roll: 0.0, pitch: 0.0, yaw: 0.0, climb_rate: 0.8 };
        let below = VehicleNow { altitude: Some(9.0), airborne: true, ..Default::default() };
        assert_eq!(s.clamp(&up, &below, 0.05).climb_rate, 0.8);
        let above = VehicleNow { altitude: Some(10.5), ..below };
        assert_eq!(s.clamp(&up, &above, 0.05).climb_rate, 0.0);
        // Descending is still allowed up there.
        let down = Nav { climb_rate: -0.5, ..up };
        assert_eq!(s.clamp(&down, &above, 0.05).climb_rate, -0.5);
    }

    #[test]
    fn velocity_setpoints_rotate_the_lean_into_ned() {
        let cfg = GatewayConfig { setpoint_type: SetpointType::Velocity, ..GatewayConfig::default() };
        let mut s = Shaper::new(&cfg);
        // Heading east (ψ = π/2), nose down 0.1 rad: forward 0.5 m/s = east.
        let now = VehicleNow { yaw: PI / 2.0, climb_rate: None, airborne: true, altitude: None };
        let (msg, _) = s.setpoint(
            AutopilotKind::Px4,
            &Nav { roll: 0.0, pitch: -0.1, yaw: PI / 2.0, climb_rate: 0.4 },
            &now,
            0.05,
            0,
            (1, 1),
        );
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = msg else { panic!() };
        assert!(close(m.vx as f64, 0.0, 1e-6) && close(m.vy as f64, 0.5, 1e-6), "{m:?}");
        assert!(close(m.vz as f64, -0.4, 1e-6));
        assert!(close(m.yaw as f64, PI / 2.0, 1e-6));
        assert!(m.type_mask.contains(Ptm::POSITION_TARGET_TYPEMASK_X_IGNORE));
        assert!(!m.type_mask.contains(Ptm::POSITION_TARGET_TYPEMASK_VX_IGNORE));
    }
}
