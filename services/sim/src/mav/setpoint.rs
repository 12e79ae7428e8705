//! Offboard setpoint messages → the autopilot's setpoints.
//!
//! SET_ATTITUDE_TARGET (quaternion NED → body FRD, body rates, thrust 0..1, `type_mask`):
//! * the attitude (φ, θ, ψ) comes from `q`; ATTITUDE_IGNORE (rate-only control) is not offered by
//!   the inner loop of Fig. 5.21 and is refused;
//! * a yaw rate that is not ignored and not zero replaces the heading of `q` (the autopilot
//!   integrates it, as PX4 uses it as a heading feed-forward); roll and pitch rates are not used:
//!   the attitude loop makes its own;
//! * `thrust` is the collective thrust as a fraction of the maximum (0..1, clamped);
//!   THROTTLE_IGNORE holds the vertical speed at zero instead.
//!
//! SET_POSITION_TARGET_LOCAL_NED (`type_mask` per axis, position and/or velocity, yaw / yaw rate):
//! * frames: LOCAL_NED; LOCAL_OFFSET_NED (position relative to the vehicle, NED axes); BODY_NED
//!   (position as LOCAL_NED, velocity in the heading frame); BODY_OFFSET_NED and BODY_FRD
//!   (position offset and velocity in the heading frame: forward, right, down, rotated by ψ
//!   only, as PX4 does); others are refused;
//! * per axis: position, velocity, or both (velocity then a feed-forward); in the body frames x
//!   and y must come together (they are rotated as a pair);
//! * accelerations / force are not flown: a setpoint with only accelerations, or FORCE_SET, is
//!   refused; accelerations given beside positions or velocities are ignored;
//! * yaw: YAW_IGNORE clear → heading ψ; else YAW_RATE_IGNORE clear → yaw rate; else the current
//!   heading is kept.

use crate::autopilot::{
    AttitudeSetpoint, OffboardSetpoint, PositionTarget, VerticalTarget, YawTarget,
};
use mavlink::dialects::common::{
    AttitudeTargetTypemask as Atm, MavFrame, PositionTargetTypemask as Ptm,
    SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum SetpointError {
    #[error("attitude quaternion is not a finite non-zero quaternion")]
    BadQuaternion,
    #[error("rate-only attitude setpoints (ATTITUDE_IGNORE) are not supported")]
    RatesOnly,
    #[error("field `{0}` is not a finite number")]
    NotFinite(&'static str),
    #[error(
        "coordinate frame {0:?} is not supported (LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED, BODY_FRD)"
    )]
    Frame(MavFrame),
    #[error("acceleration / force setpoints are not supported")]
    Acceleration,
    #[error("in a body frame x and y must be given together")]
    SplitXy,
}

fn finite(x: f32, name: &'static str) -> Result<f64, SetpointError> {
    if x.is_finite() {
        Ok(x as f64)
    } else {
        Err(SetpointError::NotFinite(name))
    }
}

pub fn attitude_target(m: &SET_ATTITUDE_TARGET_DATA) -> Result<OffboardSetpoint, SetpointError> {
    let tm = m.type_mask;
    if tm.contains(Atm::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
        return Err(SetpointError::RatesOnly);
    }
    let q = Quaternion::new(m.q[0] as f64, m.q[1] as f64, m.q[2] as f64, m.q[3] as f64);
    let n = q.norm();
    if !(n.is_finite() && n > 1e-6) {
        return Err(SetpointError::BadQuaternion);
    }
    let (roll, pitch, yaw) = UnitQuaternion::from_quaternion(q).euler_angles();
    let yaw = if tm.contains(Atm::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE) {
        YawTarget::Angle(yaw)
    } else {
        let r = finite(m.body_yaw_rate, "body_yaw_rate")?;
        if r != 0.0 {
            YawTarget::Rate(r)
        } else {
            YawTarget::Angle(yaw)
        }
    };
    let vertical = if tm.contains(Atm::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE) {
        VerticalTarget::Speed(0.0)
    } else {
        VerticalTarget::Thrust(finite(m.thrust, "thrust")?.clamp(0.0, 1.0))
    };
    Ok(OffboardSetpoint::Attitude(AttitudeSetpoint {
        roll,
        pitch,
        yaw,
        vertical,
    }))
}

/// `position` and `yaw` are the vehicle's now (for the offset and body frames).
// BODY_NED / BODY_OFFSET_NED are deprecated in MAVLink but still what many tools send.
#[allow(deprecated)]
pub fn position_target(
    m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    position: &Vector3<f64>,
    yaw: f64,
) -> Result<OffboardSetpoint, SetpointError> {
    let tm = m.type_mask;
    if tm.contains(Ptm::POSITION_TARGET_TYPEMASK_FORCE_SET) {
        return Err(SetpointError::Acceleration);
    }
    let pick = |ignore: Ptm, v: f32, name: &'static str| -> Result<Option<f64>, SetpointError> {
        if tm.contains(ignore) {
            Ok(None)
        } else {
            finite(v, name).map(Some)
        }
    };
    let mut p = [
        pick(Ptm::POSITION_TARGET_TYPEMASK_X_IGNORE, m.x, "x")?,
        pick(Ptm::POSITION_TARGET_TYPEMASK_Y_IGNORE, m.y, "y")?,
        pick(Ptm::POSITION_TARGET_TYPEMASK_Z_IGNORE, m.z, "z")?,
    ];
    let mut v = [
        pick(Ptm::POSITION_TARGET_TYPEMASK_VX_IGNORE, m.vx, "vx")?,
        pick(Ptm::POSITION_TARGET_TYPEMASK_VY_IGNORE, m.vy, "vy")?,
        pick(Ptm::POSITION_TARGET_TYPEMASK_VZ_IGNORE, m.vz, "vz")?,
    ];
    let accel_given = !tm.contains(
        Ptm::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | Ptm::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | Ptm::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
    );
    if accel_given && p.iter().chain(v.iter()).all(Option::is_none) {
        return Err(SetpointError::Acceleration);
    }
    let (offset_position, heading_position, heading_velocity) = match m.coordinate_frame {
        MavFrame::MAV_FRAME_LOCAL_NED => (false, false, false),
        MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => (true, false, false),
        MavFrame::MAV_FRAME_BODY_NED => (false, false, true),
        MavFrame::MAV_FRAME_BODY_OFFSET_NED | MavFrame::MAV_FRAME_BODY_FRD => (true, true, true),
        f => return Err(SetpointError::Frame(f)),
    };
    let rotate = |xy: &mut [Option<f64>; 3]| -> Result<(), SetpointError> {
        match (xy[0], xy[1]) {
            (Some(a), Some(b)) => {
                let r = nalgebra::Rotation2::new(yaw) * Vector2::new(a, b);
                xy[0] = Some(r.x);
                xy[1] = Some(r.y);
                Ok(())
            }
            (None, None) => Ok(()),
            _ => Err(SetpointError::SplitXy),
        }
    };
    if heading_position {
        rotate(&mut p)?;
    }
    if heading_velocity {
        rotate(&mut v)?;
    }
    if offset_position {
        for (i, pi) in p.iter_mut().enumerate() {
            if let Some(x) = pi {
                *x += position[i];
            }
        }
    }
    let yaw_target = if !tm.contains(Ptm::POSITION_TARGET_TYPEMASK_YAW_IGNORE) {
        YawTarget::Angle(finite(m.yaw, "yaw")?)
    } else if !tm.contains(Ptm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) {
        YawTarget::Rate(finite(m.yaw_rate, "yaw_rate")?)
    } else {
        YawTarget::Angle(yaw)
    };
    Ok(OffboardSetpoint::Local(PositionTarget {
        position: p,
        velocity: v,
        yaw: yaw_target,
    }))
}
