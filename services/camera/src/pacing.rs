//! When to publish a file's next frame, and with which exposure stamp. Pure: the caller
//! passes the monotonic clock in and does the waiting.
//!
//! - [`StampMap`]: a recording's timestamps mapped onto CLOCK_MONOTONIC:
//!   `stamp = t₀ + (s − s₀)` with `t₀` the monotonic time of the first frame's publication
//!   and `s₀` its recorded stamp. The intervals between frames are the recorded ones
//!   whatever the pacing, so VO integrates the right Δt; at speed 1 the stamps equal the
//!   publication times (to the loop's jitter); faster or as-fast-as-consumed, they run
//!   ahead of the wall clock (a consumer measuring latency against `now` should know).
//! - [`RealTimePacer`]: frame `s` is due at `t₀ + (s − s₀) / speed`. A publisher that falls
//!   more than [`RealTimePacer::MAX_LAG_NS`] behind re-anchors instead of bursting.
//! - [`ConsumerGate`]: lock-step, "as fast as consumers take": after publishing frame `n`
//!   wait until every consumer topic has answered a message whose `frame_seq ≥ n`, or the
//!   timeout passes. A consumer that timed out is not waited for again until it answers
//!   something (a crashed VO must not stall the stream at one frame per timeout); it is
//!   waited for again from its next answer on.
//! - A live camera paces itself: neither applies.

use serde::{Deserialize, Serialize};

/// How a file source is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PacingMode {
    /// Recorded pace × `speed`.
    #[default]
    RealTime,
    /// Next frame when the consumers have answered the previous one (or timed out).
    AsFastAsConsumed,
    /// No waiting at all (benchmarks of the ingest itself).
    Unpaced,
}

/// Pacing settings (the `[pacing]` table of the service config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PacingConfig {
    pub mode: PacingMode,
    /// Real-time factor (2.0 = twice the recorded pace).
    pub speed: f64,
    /// Topics whose messages carry `frame_seq` and answer a frame (as-fast-as-consumed):
    /// `vo/pose`, `obstacle/state`.
    pub consumers: Vec<String>,
    /// How long to wait for a consumer's answer (ms).
    pub timeout_ms: u64,
}

impl Default for PacingConfig {
    fn default() -> Self {
        PacingConfig { mode: PacingMode::RealTime, speed: 1.0, consumers: vec!["vo/pose".into()], timeout_ms: 1000 }
    }
}

impl PacingConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.speed.is_finite() && self.speed > 0.0) {
            return Err(format!("pacing.speed = {} must be > 0", self.speed));
        }
        if self.mode == PacingMode::AsFastAsConsumed && self.consumers.is_empty() {
            return Err("pacing.mode = \"as_fast_as_consumed\" needs at least one pacing.consumers topic".into());
        }
        Ok(())
    }
}

/// Recorded stamps → monotonic exposure stamps (see module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StampMap {
    anchor: Option<(u64, u64)>,
}

impl StampMap {
    /// The monotonic stamp for recorded stamp `src_ns`; the first call anchors at `now_ns`.
    pub fn map(&mut self, src_ns: u64, now_ns: u64) -> u64 {
        let (s0, t0) = *self.anchor.get_or_insert((src_ns, now_ns));
        (t0 as i128 + src_ns as i128 - s0 as i128).max(0) as u64
    }
}

/// Real-time schedule of recorded stamps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealTimePacer {
    speed: f64,
    anchor: Option<(u64, u64)>,
}

impl RealTimePacer {
    /// Lag beyond which the schedule restarts from the present (a stall, a suspended
    /// process): no burst of catch-up frames.
    pub const MAX_LAG_NS: u64 = 500_000_000;

    pub fn new(speed: f64) -> Self {
        RealTimePacer { speed, anchor: None }
    }

    /// Monotonic time at which the frame recorded at `src_ns` is due. The first frame is
    /// due at once (`now_ns`).
    pub fn due_ns(&mut self, src_ns: u64, now_ns: u64) -> u64 {
        let (s0, t0) = *self.anchor.get_or_insert((src_ns, now_ns));
        let due = t0 as f64 + (src_ns as f64 - s0 as f64) / self.speed;
        let due = due.max(0.0) as u64;
        if now_ns > due + Self::MAX_LAG_NS {
            self.anchor = Some((src_ns, now_ns));
            return now_ns;
        }
        due
    }
}

/// What the gate says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Gate {
    /// Publish the next frame.
    Open,
    /// Wait (at most until this monotonic time).
    Wait { until_ns: u64 },
    /// These consumers did not answer in time; publish the next frame anyway (reported once
    /// per timeout).
    TimedOut { missing: Vec<String> },
}

/// Lock-step gate over consumer answers (see module docs).
#[derive(Debug, Clone)]
pub struct ConsumerGate {
    consumers: Vec<String>,
    timeout_ns: u64,
    /// Consumers waited for (false: timed out, not answered since).
    present: Vec<bool>,
    /// Frame waited on: its seq, publication time and who answered.
    pending: Option<(u64, u64, Vec<bool>)>,
}

impl ConsumerGate {
    pub fn new(consumers: Vec<String>, timeout_ns: u64) -> Self {
        let n = consumers.len();
        ConsumerGate { consumers, timeout_ns, present: vec![true; n], pending: None }
    }

    pub fn consumers(&self) -> &[String] {
        &self.consumers
    }

    /// Frame `seq` was published at `now_ns`.
    pub fn published(&mut self, seq: u64, now_ns: u64) {
        self.pending = Some((seq, now_ns, vec![false; self.consumers.len()]));
    }

    /// Consumer `i` answered frame `frame_seq` (an answer to a later frame also counts: a
    /// consumer may skip to the newest frame).
    pub fn answered(&mut self, i: usize, frame_seq: u64) {
        if i >= self.consumers.len() {
            return;
        }
        self.present[i] = true;
        if let Some((seq, _, got)) = &mut self.pending
            && frame_seq >= *seq
        {
            got[i] = true;
        }
    }

    pub fn poll(&mut self, now_ns: u64) -> Gate {
        let Some((_, t, got)) = &self.pending else { return Gate::Open };
        let waiting: Vec<usize> = (0..self.consumers.len()).filter(|&i| self.present[i] && !got[i]).collect();
        if waiting.is_empty() {
            self.pending = None;
            return Gate::Open;
        }
        let deadline = t + self.timeout_ns;
        if now_ns < deadline {
            return Gate::Wait { until_ns: deadline };
        }
        for &i in &waiting {
            self.present[i] = false;
        }
        self.pending = None;
        Gate::TimedOut { missing: waiting.iter().map(|&i| self.consumers[i].clone()).collect() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn stamps_keep_recorded_intervals() {
        let mut m = StampMap::default();
        let t0 = 7_000 * MS;
        assert_eq!(m.map(1_403_636_579_763_555_584, t0), t0);
        assert_eq!(m.map(1_403_636_579_813_555_456, t0 + 3 * MS), t0 + 49_999_872);
    }

    #[test]
    fn real_time_schedule_scales_and_reanchors() {
        let mut p = RealTimePacer::new(2.0);
        let t0 = 1_000 * MS;
        assert_eq!(p.due_ns(5_000 * MS, t0), t0);
        // 100 ms of recording at 2x: due 50 ms later.
        assert_eq!(p.due_ns(5_100 * MS, t0 + MS), t0 + 50 * MS);
        // 1 s late: restart from now, no burst.
        let late = t0 + 2_000 * MS;
        assert_eq!(p.due_ns(5_200 * MS, late), late);
        assert_eq!(p.due_ns(5_300 * MS, late), late + 50 * MS);
    }

    #[test]
    fn gate_waits_for_every_consumer_then_times_out() {
        let mut g = ConsumerGate::new(vec!["vo/pose".into(), "obstacle/state".into()], 100 * MS);
        assert_eq!(g.poll(0), Gate::Open);
        g.published(4, 10 * MS);
        assert_eq!(g.poll(11 * MS), Gate::Wait { until_ns: 110 * MS });
        g.answered(0, 3); // an answer to an older frame does not count
        g.answered(0, 4);
        assert_eq!(g.poll(20 * MS), Gate::Wait { until_ns: 110 * MS });
        g.answered(1, 5); // skipped ahead: counts
        assert_eq!(g.poll(21 * MS), Gate::Open);
        // Obstacle detection stops answering: one timeout, then it is not waited for.
        g.published(5, 30 * MS);
        g.answered(0, 5);
        assert_eq!(g.poll(129 * MS), Gate::Wait { until_ns: 130 * MS });
        assert_eq!(g.poll(130 * MS), Gate::TimedOut { missing: vec!["obstacle/state".into()] });
        g.published(6, 131 * MS);
        g.answered(0, 6);
        assert_eq!(g.poll(132 * MS), Gate::Open);
        // It answers again: waited for again.
        g.published(7, 140 * MS);
        g.answered(1, 6);
        g.answered(0, 7);
        assert_eq!(g.poll(141 * MS), Gate::Wait { until_ns: 240 * MS });
        g.answered(1, 7);
        assert_eq!(g.poll(142 * MS), Gate::Open);
    }

    #[test]
    fn config_validation() {
        assert!(PacingConfig::default().validate().is_ok());
        assert!(PacingConfig { speed: 0.0, ..Default::default() }.validate().is_err());
        assert!(PacingConfig { mode: PacingMode::AsFastAsConsumed, consumers: vec![], ..Default::default() }.validate().is_err());
        let c: PacingConfig = toml::from_str("mode = \"as_fast_as_consumed\"\nconsumers = [\"vo/pose\", \"obstacle/state\"]\ntimeout_ms = 250").unwrap();
        assert_eq!(c.mode, PacingMode::AsFastAsConsumed);
        assert_eq!(c.consumers.len(), 2);
        assert_eq!(c.speed, 1.0);
    }
}
