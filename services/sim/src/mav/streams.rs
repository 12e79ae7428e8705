//! Periodic telemetry streams and MAV_CMD_SET_MESSAGE_INTERVAL.
//!
//! Each stream has PX4's default interval; SET_MESSAGE_INTERVAL param2 sets it in µs, 0 restores
//! the default, −1 disables it. A changed stream fires at once and then every interval; when the
//! caller polls late by more than one interval the phase restarts instead of bursting.

use mavlink::MessageData;
use mavlink::dialects::common::{
    ALTITUDE_DATA, ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, BATTERY_STATUS_DATA,
    DISTANCE_SENSOR_DATA, EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA,
    LOCAL_POSITION_NED_DATA, SYS_STATUS_DATA,
};
use thiserror::Error;

/// (message id, default rate in Hz; 0 = off until requested).
pub const DEFAULT_RATES: [(u32, f64); 10] = [
    (HEARTBEAT_DATA::ID, 1.0),
    (SYS_STATUS_DATA::ID, 1.0),
    (EXTENDED_SYS_STATE_DATA::ID, 1.0),
    (BATTERY_STATUS_DATA::ID, 0.5),
    (ATTITUDE_DATA::ID, 50.0),
    (ATTITUDE_QUATERNION_DATA::ID, 0.0),
    (HIGHRES_IMU_DATA::ID, 50.0),
    (LOCAL_POSITION_NED_DATA::ID, 30.0),
    (DISTANCE_SENSOR_DATA::ID, 20.0),
    (ALTITUDE_DATA::ID, 0.0),
];

#[derive(Debug, Error, PartialEq)]
pub enum IntervalError {
    #[error("message id {0} is not a stream this autopilot sends")]
    UnknownMessage(u32),
    #[error("interval {0} µs is invalid (must be −1, 0 or positive)")]
    BadInterval(f64),
}

#[derive(Debug, Clone, PartialEq)]
struct Stream {
    id: u32,
    default_ns: Option<u64>,
    interval_ns: Option<u64>,
    next_ns: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct StreamSet {
    streams: Vec<Stream>,
}

fn rate_to_ns(hz: f64) -> Option<u64> {
    (hz > 0.0).then(|| (1e9 / hz).round() as u64)
}

impl Default for StreamSet {
    fn default() -> Self {
        StreamSet {
            streams: DEFAULT_RATES
                .iter()
                .map(|&(id, hz)| Stream {
                    id,
                    default_ns: rate_to_ns(hz),
                    interval_ns: rate_to_ns(hz),
                    next_ns: 0,
                })
                .collect(),
        }
    }
}

impl StreamSet {
    pub fn contains(&self, id: u32) -> bool {
        self.streams.iter().any(|s| s.id == id)
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: `interval_us` −1 = off, 0 = default, > 0 = that interval.
    pub fn set_interval(
        &mut self,
        id: u32,
        interval_us: f64,
        now_ns: u64,
    ) -> Result<(), IntervalError> {
        let s = self
            .streams
            .iter_mut()
            .find(|s| s.id == id)
            .ok_or(IntervalError::UnknownMessage(id))?;
        s.interval_ns = if interval_us == -1.0 {
            None
        } else if interval_us == 0.0 {
            s.default_ns
        } else if interval_us.is_finite() && interval_us > 0.0 {
            Some(((interval_us * 1e3).round() as u64).max(1))
        } else {
            return Err(IntervalError::BadInterval(interval_us));
        };
        s.next_ns = now_ns;
        Ok(())
    }

    /// The interval in µs as MESSAGE_INTERVAL reports it (−1 = disabled).
    pub fn interval_us(&self, id: u32) -> Option<i32> {
        self.streams.iter().find(|s| s.id == id).map(|s| {
            s.interval_ns
                .map_or(-1, |ns| (ns / 1000).min(i32::MAX as u64) as i32)
        })
    }

    /// Ids due at `now_ns` (each at most once per call), advancing their schedules.
    pub fn due(&mut self, now_ns: u64) -> Vec<u32> {
        let mut out = Vec::new();
        for s in &mut self.streams {
            let Some(iv) = s.interval_ns else { continue };
            if now_ns >= s.next_ns {
                out.push(s.id);
                s.next_ns += iv;
                if s.next_ns <= now_ns {
                    s.next_ns = now_ns + iv;
                }
            }
        }
        out
    }
}
