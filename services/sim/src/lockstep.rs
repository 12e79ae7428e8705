//! The lock-step clock's answer protocol, without I/O: [`LockStep`] is told what happens
//! (frames of an instant published, messages from a consumer, the autopilot's setpoint count,
//! each with its time) and decides whether the simulation waits or runs the next instant, and
//! which lines to log. The `vnav-sim` binary feeds it from the bus and MAVLink; times are any
//! monotonic [`Duration`] from an epoch the caller picks.
//!
//! The rules:
//! * After publishing the frames of an instant the simulation waits until every consumer
//!   (`[clock] wait_for`) has answered it. An answer is a message on the consumer's topic with
//!   `frame_seq` ≥ the instant's seq ([`AnswerKind::FrameSeq`]: `vo/pose`, `obstacle/state`),
//!   or, for topics without a frame seq ([`AnswerKind::Any`]: `controller/command`, …), any
//!   message that arrived after the frames were published.
//! * A consumer tied to one camera (`vo/pose` → down, `obstacle/state` → front, or
//!   `{ topic, camera }`) is only waited for at instants with a frame of that camera.
//! * A consumer that has sent nothing since the frames went out is waited for [`SILENT_WAIT`]
//!   (at most the timeout), then counted absent: a service still starting, killed and
//!   restarted, or one that answers only once it has history (the obstacle detector's reference
//!   frame). The full timeout is for consumers that keep publishing but have not answered yet.
//! * A consumer that has not answered after the timeout (`clock.timeout_s`) is logged in one
//!   line and counted absent. An absent consumer is not waited for again until it publishes
//!   something, so a consumer that starts late or crashes costs one timeout, not one per frame.
//!   A consumer restarted while an instant waits on it gets that instant's frame as the camera
//!   topic's history (the bus does that), so it answers the instant before either bound.
//! * Over a lossy link (a split setup) an answer timeout ([`LockStepConfig::answer_timeout`])
//!   bounds each instant: a consumer heard from within the timeout lost this instant's frame or
//!   answer on the way, so the next instant runs and waits for it again (one rate-limited log
//!   line); one silent for the timeout is counted absent as above.
//! * The pseudo-topic [`SETPOINT_TOPIC`] ([`AnswerKind::Setpoint`]) is answered by a MAVLink
//!   setpoint that reached the autopilot after the frames went out; it is waited for only while
//!   the autopilot is armed in OFFBOARD, so the setpoint computed from a frame acts from that
//!   instant on: camera → VO → controller → gateway → autopilot in one simulated step.

use std::time::Duration;

use crate::scenario::{CameraChoice, WaitFor};

/// The pseudo-topic answered by a MAVLink setpoint.
pub const SETPOINT_TOPIC: &str = "mavlink/setpoint";
/// How long an instant waits for a consumer that has sent nothing since its frames went out.
pub const SILENT_WAIT: Duration = Duration::from_secs(1);
/// At most one "lost on the link" line per this long.
pub const LOST_LOG_EVERY: Duration = Duration::from_secs(5);

/// What answers an instant for a consumer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AnswerKind {
    /// Messages carry the frame seq they answer (`vo/pose`, `obstacle/state`).
    FrameSeq,
    /// Any message received after the frames went out.
    Any,
    /// A MAVLink setpoint counted by the autopilot after the frames went out (OFFBOARD only).
    Setpoint,
}

/// One consumer the clock waits for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConsumerSpec {
    pub topic: String,
    /// Waited for only at instants with a frame of this camera.
    pub camera: Option<CameraChoice>,
    pub kind: AnswerKind,
}

impl ConsumerSpec {
    /// The consumer of a `[clock] wait_for` entry.
    pub fn from_wait_for(w: &WaitFor) -> Self {
        let topic = w.topic().to_string();
        let kind = match topic.as_str() {
            SETPOINT_TOPIC => AnswerKind::Setpoint,
            "vo/pose" | "obstacle/state" => AnswerKind::FrameSeq,
            _ => AnswerKind::Any,
        };
        ConsumerSpec { topic, camera: w.camera(), kind }
    }
}

/// Index of a consumer in the list given to [`LockStep::new`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ConsumerId(pub usize);

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LockStepError {
    #[error("clock.timeout_s = {0} must be > 0")]
    Timeout(f64),
    #[error("lockstep_answer_timeout_s = {0} must be > 0")]
    AnswerTimeout(f64),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LockStepConfig {
    /// A consumer that has not answered within this is counted absent (`clock.timeout_s`).
    pub timeout: Duration,
    /// The longest one instant waits (a lossy link), at most `timeout`; `None`: `timeout`.
    pub answer_timeout: Option<Duration>,
}

impl LockStepConfig {
    /// From `clock.timeout_s` and the service config's `lockstep_answer_timeout_s`.
    pub fn new(timeout_s: f64, answer_timeout_s: Option<f64>) -> Result<Self, LockStepError> {
        if !(timeout_s.is_finite() && timeout_s > 0.0) {
            return Err(LockStepError::Timeout(timeout_s));
        }
        let timeout = Duration::from_secs_f64(timeout_s);
        let answer_timeout = match answer_timeout_s {
            Some(t) if t.is_finite() && t > 0.0 => Some(Duration::from_secs_f64(t).min(timeout)),
            Some(t) => return Err(LockStepError::AnswerTimeout(t)),
            None => None,
        };
        Ok(LockStepConfig { timeout, answer_timeout })
    }
}

/// What the simulation does next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Run the physics to the next instant.
    Advance,
    /// The last instant still waits for an answer.
    Wait,
}

/// A line to log; the binary maps each to its tracing call.
#[derive(Debug, Clone, PartialEq)]
pub enum Log {
    /// A consumer counted absent published again (info).
    Back { topic: String },
    /// Nothing from the consumer since the frames of `seq` went out (starting or restarted?):
    /// not waited for until it publishes (info).
    Silent { seq: u64, topic: String },
    /// Over a lossy link: no answer within the answer timeout from consumers heard from lately;
    /// the next instant runs (warn, at most one per [`LOST_LOG_EVERY`]; `suppressed` lines
    /// since the last one, `total` such instants so far).
    Lost { seq: u64, topics: Vec<String>, answer_timeout: Duration, suppressed: u64, total: u64 },
    /// No answer within the timeout: not waited for until they publish (warn).
    Late { seq: u64, topics: Vec<String>, timeout: Duration },
}

#[derive(Debug, Default, Clone, Copy)]
struct ConsumerState {
    /// Highest frame seq answered; for a setpoint consumer while absent, the setpoint count
    /// when it was counted absent.
    answered: u64,
    /// Messages received (setpoints: the autopilot's count).
    received: u64,
    absent: bool,
    /// When it last published.
    heard_at: Option<Duration>,
}

#[derive(Debug)]
struct Wait {
    seq: u64,
    since: Duration,
    deadline: Duration,
    /// (consumer, `received` when the frames went out).
    pending: Vec<(usize, u64)>,
}

/// Log-line rate limit on the caller's clock.
#[derive(Debug)]
struct Limiter {
    every: Duration,
    last: Option<Duration>,
    suppressed: u64,
}

impl Limiter {
    fn allow(&mut self, at: Duration) -> Option<u64> {
        match self.last {
            Some(t) if at.saturating_sub(t) < self.every => {
                self.suppressed += 1;
                None
            }
            _ => {
                self.last = Some(at);
                Some(std::mem::take(&mut self.suppressed))
            }
        }
    }
}

/// The lock-step answer protocol (module docs).
#[derive(Debug)]
pub struct LockStep {
    consumers: Vec<ConsumerSpec>,
    states: Vec<ConsumerState>,
    cfg: LockStepConfig,
    wait: Option<Wait>,
    unanswered_instants: u64,
    lost_log: Limiter,
    logs: Vec<Log>,
}

impl LockStep {
    pub fn new(consumers: Vec<ConsumerSpec>, cfg: LockStepConfig) -> Self {
        LockStep {
            states: vec![ConsumerState::default(); consumers.len()],
            consumers,
            cfg,
            wait: None,
            unanswered_instants: 0,
            lost_log: Limiter { every: LOST_LOG_EVERY, last: None, suppressed: 0 },
            logs: Vec::new(),
        }
    }

    pub fn consumers(&self) -> impl Iterator<Item = (ConsumerId, &ConsumerSpec)> {
        self.consumers.iter().enumerate().map(|(i, c)| (ConsumerId(i), c))
    }

    pub fn config(&self) -> &LockStepConfig {
        &self.cfg
    }

    /// The seq of the instant waiting for answers, if one is.
    pub fn waiting_for(&self) -> Option<u64> {
        self.wait.as_ref().map(|w| w.seq)
    }

    /// The consumers the waiting instant still waits for.
    pub fn pending(&self) -> Vec<ConsumerId> {
        self.wait.iter().flat_map(|w| w.pending.iter().map(|&(i, _)| ConsumerId(i))).collect()
    }

    /// Whether the consumer is counted absent (not waited for until it publishes).
    pub fn is_absent(&self, c: ConsumerId) -> bool {
        self.states[c.0].absent
    }

    /// Instants that went on without an answer lost on the link (the answer timeout).
    pub fn unanswered_instants(&self) -> u64 {
        self.unanswered_instants
    }

    /// The lines to log since the last call.
    pub fn take_logs(&mut self) -> Vec<Log> {
        std::mem::take(&mut self.logs)
    }

    /// A bus consumer's input fired at `at`: `count` messages, the highest `frame_seq` among
    /// them for an [`AnswerKind::FrameSeq`] consumer. A call with no messages still counts as
    /// hearing from it.
    pub fn received(&mut self, c: ConsumerId, count: u64, max_frame_seq: Option<u64>, at: Duration) {
        let st = &mut self.states[c.0];
        if let Some(f) = max_frame_seq {
            st.answered = st.answered.max(f);
        }
        st.received += count;
        st.heard_at = Some(at);
        if st.absent && st.received > 0 {
            st.absent = false;
            self.logs.push(Log::Back { topic: self.consumers[c.0].topic.clone() });
        }
    }

    /// The autopilot's count of setpoints received so far, read at `at`: the input of every
    /// [`AnswerKind::Setpoint`] consumer.
    pub fn setpoints(&mut self, total: u64, at: Duration) {
        for (c, st) in self.consumers.iter().zip(&mut self.states) {
            if c.kind != AnswerKind::Setpoint {
                continue;
            }
            if st.absent && total > st.answered {
                st.absent = false;
                self.logs.push(Log::Back { topic: c.topic.clone() });
            }
            if total > st.received {
                st.heard_at = Some(at);
            }
            st.received = total;
        }
    }

    /// Settles the waiting instant at `at`: drops the consumers that answered, gives up on the
    /// silent and the late ones. [`Decision::Advance`] when nothing is left to wait for.
    pub fn poll(&mut self, at: Duration) -> Decision {
        let Some(mut w) = self.wait.take() else { return Decision::Advance };
        let (states, consumers) = (&self.states, &self.consumers);
        w.pending.retain(|&(i, rx0)| {
            let st = &states[i];
            let answered = match consumers[i].kind {
                AnswerKind::Any | AnswerKind::Setpoint => st.received > rx0,
                AnswerKind::FrameSeq => st.answered >= w.seq,
            };
            !answered && !st.absent
        });
        let timeout = self.cfg.timeout;
        if at.saturating_sub(w.since) >= SILENT_WAIT.min(timeout) {
            let silent: Vec<usize> =
                w.pending.iter().map(|&(i, _)| i).filter(|&i| self.states[i].heard_at.is_none_or(|t| t < w.since)).collect();
            for &i in &silent {
                self.logs.push(Log::Silent { seq: w.seq, topic: self.consumers[i].topic.clone() });
                self.set_absent(i);
            }
            w.pending.retain(|&(i, _)| !silent.contains(&i));
        }
        if !w.pending.is_empty() {
            if at < w.deadline {
                self.wait = Some(w);
                return Decision::Wait;
            }
            if let Some(a) = self.cfg.answer_timeout {
                let states = &self.states;
                let silent = |i: usize| states[i].heard_at.is_none_or(|t| at.saturating_sub(t) >= timeout);
                let lost: Vec<String> =
                    w.pending.iter().filter(|&&(i, _)| !silent(i)).map(|&(i, _)| self.consumers[i].topic.clone()).collect();
                if !lost.is_empty() {
                    self.unanswered_instants += 1;
                    if let Some(suppressed) = self.lost_log.allow(at) {
                        self.logs.push(Log::Lost { seq: w.seq, topics: lost, answer_timeout: a, suppressed, total: self.unanswered_instants });
                    }
                }
                w.pending.retain(|&(i, _)| silent(i));
            }
        }
        if !w.pending.is_empty() {
            let topics = w.pending.iter().map(|&(i, _)| self.consumers[i].topic.clone()).collect();
            self.logs.push(Log::Late { seq: w.seq, topics, timeout });
            for &(i, _) in &w.pending {
                self.set_absent(i);
            }
        }
        Decision::Advance
    }

    /// The frames of instant `seq` (the cameras in `shown`) went out at `at`; `offboard`: the
    /// autopilot is armed in OFFBOARD. [`Decision::Wait`] when a consumer must answer it.
    pub fn published(&mut self, seq: u64, shown: &[CameraChoice], offboard: bool, at: Duration) -> Decision {
        let pending: Vec<(usize, u64)> = self
            .consumers
            .iter()
            .zip(&self.states)
            .enumerate()
            .filter(|(_, (c, st))| !st.absent && c.camera.is_none_or(|cam| shown.contains(&cam)))
            .filter(|(_, (c, _))| c.kind != AnswerKind::Setpoint || offboard)
            .map(|(i, (_, st))| (i, st.received))
            .collect();
        if pending.is_empty() {
            self.wait = None;
            return Decision::Advance;
        }
        let deadline = at + self.cfg.answer_timeout.unwrap_or(self.cfg.timeout);
        self.wait = Some(Wait { seq, since: at, deadline, pending });
        Decision::Wait
    }

    /// Not waited for until it publishes again.
    fn set_absent(&mut self, i: usize) {
        let st = &mut self.states[i];
        st.absent = true;
        if self.consumers[i].kind == AnswerKind::Setpoint {
            st.answered = st.received;
        } else {
            st.received = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    fn spec(topic: &str) -> ConsumerSpec {
        ConsumerSpec::from_wait_for(&WaitFor::Topic(topic.into()))
    }

    fn lockstep(topics: &[&str], timeout_s: f64, answer_timeout_s: Option<f64>) -> LockStep {
        LockStep::new(topics.iter().map(|t| spec(t)).collect(), LockStepConfig::new(timeout_s, answer_timeout_s).unwrap())
    }

    const BOTH: &[CameraChoice] = &[CameraChoice::Down, CameraChoice::Front];
    const VO: ConsumerId = ConsumerId(0);
    const OBSTACLE: ConsumerId = ConsumerId(1);
    const COMMAND: ConsumerId = ConsumerId(2);

    #[test]
    fn specs_from_wait_for() {
        assert_eq!(spec("vo/pose"), ConsumerSpec { topic: "vo/pose".into(), camera: Some(CameraChoice::Down), kind: AnswerKind::FrameSeq });
        assert_eq!(spec("obstacle/state").camera, Some(CameraChoice::Front));
        assert_eq!(spec("controller/command").kind, AnswerKind::Any);
        assert_eq!(spec("controller/command").camera, None);
        assert_eq!(spec(SETPOINT_TOPIC).kind, AnswerKind::Setpoint);
        let tied = ConsumerSpec::from_wait_for(&WaitFor::Spec { topic: "controller/command".into(), camera: Some(CameraChoice::Front) });
        assert_eq!((tied.kind, tied.camera), (AnswerKind::Any, Some(CameraChoice::Front)));
        assert_eq!(LockStepConfig::new(2.0, Some(5.0)).unwrap().answer_timeout, Some(Duration::from_secs(2)));
        assert_eq!(LockStepConfig::new(2.0, Some(0.0)), Err(LockStepError::AnswerTimeout(0.0)));
        assert!(LockStepConfig::new(f64::NAN, None).is_err());
    }

    #[test]
    fn an_instant_waits_for_every_consumer() {
        let mut ls = lockstep(&["vo/pose", "obstacle/state", "controller/command"], 2.0, None);
        let t0 = Duration::from_secs(10);
        assert_eq!(ls.poll(t0), Decision::Advance, "nothing published yet");
        assert_eq!(ls.published(1, BOTH, false, t0), Decision::Wait);
        assert_eq!(ls.pending(), vec![VO, OBSTACLE, COMMAND]);
        // VO answers an older frame: not an answer to 1 yet.
        ls.received(VO, 1, Some(0), t0 + MS);
        assert_eq!(ls.poll(t0 + MS), Decision::Wait);
        ls.received(VO, 1, Some(1), t0 + 2 * MS);
        ls.received(COMMAND, 1, None, t0 + 3 * MS);
        assert_eq!(ls.poll(t0 + 3 * MS), Decision::Wait);
        assert_eq!(ls.pending(), vec![OBSTACLE]);
        // Still heard from (it published, answering nothing yet): waited for past SILENT_WAIT.
        ls.received(OBSTACLE, 1, Some(0), t0 + 4 * MS);
        assert_eq!(ls.poll(t0 + Duration::from_millis(1500)), Decision::Wait);
        ls.received(OBSTACLE, 1, Some(1), t0 + Duration::from_millis(1600));
        assert_eq!(ls.poll(t0 + Duration::from_millis(1600)), Decision::Advance);
        assert_eq!(ls.waiting_for(), None);
        assert!(ls.take_logs().is_empty());

        // A down-only instant waits for VO and the untied command, not the detector.
        assert_eq!(ls.published(2, &[CameraChoice::Down], false, t0 + 2 * 1000 * MS), Decision::Wait);
        assert_eq!(ls.pending(), vec![VO, COMMAND]);
        // A command that arrived before the frames does not answer it; one after does.
        ls.received(VO, 1, Some(2), t0 + 2001 * MS);
        assert_eq!(ls.poll(t0 + 2001 * MS), Decision::Wait);
        ls.received(COMMAND, 2, None, t0 + 2002 * MS);
        assert_eq!(ls.poll(t0 + 2002 * MS), Decision::Advance);
    }

    #[test]
    fn a_consumer_that_never_answered_holds_the_clock_one_second_only() {
        let mut ls = lockstep(&["vo/pose", "obstacle/state"], 5.0, None);
        let t0 = Duration::from_secs(3);
        assert_eq!(ls.published(1, BOTH, false, t0), Decision::Wait);
        ls.received(VO, 1, Some(1), t0 + MS);
        assert_eq!(ls.poll(t0 + Duration::from_millis(999)), Decision::Wait);
        assert_eq!(ls.poll(t0 + SILENT_WAIT), Decision::Advance);
        assert!(ls.is_absent(OBSTACLE) && !ls.is_absent(VO));
        assert_eq!(ls.take_logs(), vec![Log::Silent { seq: 1, topic: "obstacle/state".into() }]);
        // Absent: the next instants wait for VO alone, and no more lines.
        assert_eq!(ls.published(2, BOTH, false, t0 + 2 * SILENT_WAIT), Decision::Wait);
        assert_eq!(ls.pending(), vec![VO]);
        ls.received(VO, 1, Some(2), t0 + 2 * SILENT_WAIT);
        assert_eq!(ls.poll(t0 + 2 * SILENT_WAIT), Decision::Advance);
        assert!(ls.take_logs().is_empty());
        // Nothing but the absent detector: no wait at all.
        assert_eq!(ls.published(3, &[CameraChoice::Front], false, t0 + 3 * SILENT_WAIT), Decision::Advance);
        // With a timeout under a second, the timeout bounds the silent wait.
        let mut ls = lockstep(&["vo/pose"], 0.3, None);
        ls.published(1, BOTH, false, t0);
        assert_eq!(ls.poll(t0 + Duration::from_millis(299)), Decision::Wait);
        assert_eq!(ls.poll(t0 + Duration::from_millis(300)), Decision::Advance);
        assert!(ls.is_absent(VO));
    }

    #[test]
    fn a_restarted_consumer_answers_the_pending_instant_and_is_back() {
        const CMD: ConsumerId = ConsumerId(1);
        let mut ls = lockstep(&["vo/pose", "controller/command"], 2.0, None);
        let t0 = Duration::from_secs(1);
        // Instant 1: the command consumer never speaks and is counted absent.
        ls.published(1, BOTH, false, t0);
        ls.received(VO, 1, Some(1), t0 + MS);
        assert_eq!(ls.poll(t0 + SILENT_WAIT), Decision::Advance);
        assert!(ls.is_absent(CMD));
        ls.take_logs();
        // Instant 2 waits on VO; VO is killed and restarted, then answers 2 from the history.
        let t1 = t0 + 2 * SILENT_WAIT;
        ls.published(2, BOTH, false, t1);
        assert_eq!(ls.poll(t1 + Duration::from_millis(500)), Decision::Wait);
        ls.received(VO, 1, Some(2), t1 + Duration::from_millis(700));
        assert_eq!(ls.poll(t1 + Duration::from_millis(700)), Decision::Advance);
        assert!(ls.take_logs().is_empty(), "no timeout, no line");
        // The command consumer comes back: waited for again from the next instant.
        ls.received(CMD, 1, None, t1 + Duration::from_millis(800));
        assert!(!ls.is_absent(CMD));
        assert_eq!(ls.take_logs(), vec![Log::Back { topic: "controller/command".into() }]);
        ls.published(3, BOTH, false, t1 + Duration::from_millis(900));
        assert_eq!(ls.pending(), vec![VO, CMD]);
        // A consumer silent since the frames went out but back before SILENT_WAIT is waited for.
        ls.received(VO, 1, Some(3), t1 + Duration::from_millis(950));
        assert_eq!(ls.poll(t1 + Duration::from_millis(1899)), Decision::Wait);
        assert_eq!(ls.poll(t1 + Duration::from_millis(1900)), Decision::Advance, "CMD silent since the frames");
        assert!(ls.is_absent(CMD));
    }

    #[test]
    fn a_timeout_advances_with_one_log_line() {
        let mut ls = lockstep(&["vo/pose"], 2.0, None);
        let t0 = Duration::from_secs(7);
        ls.published(4, &[CameraChoice::Down], false, t0);
        // Keeps publishing (older frames): heard from, so only the timeout gives up.
        for k in 1..20 {
            ls.received(VO, 1, Some(3), t0 + k * 100 * MS);
            assert_eq!(ls.poll(t0 + k * 100 * MS), Decision::Wait, "{k}");
        }
        assert_eq!(ls.poll(t0 + 2000 * MS), Decision::Advance);
        assert_eq!(ls.take_logs(), vec![Log::Late { seq: 4, topics: vec!["vo/pose".into()], timeout: Duration::from_secs(2) }]);
        assert!(ls.is_absent(VO));
        assert_eq!(ls.poll(t0 + 2001 * MS), Decision::Advance);
        assert!(ls.take_logs().is_empty());
        assert_eq!(ls.published(5, &[CameraChoice::Down], false, t0 + 2002 * MS), Decision::Advance, "absent: not waited for");
        // Its next message brings it back.
        ls.received(VO, 1, Some(4), t0 + 2003 * MS);
        assert_eq!(ls.take_logs(), vec![Log::Back { topic: "vo/pose".into() }]);
        assert_eq!(ls.published(6, &[CameraChoice::Down], false, t0 + 2004 * MS), Decision::Wait);
        assert_eq!(ls.unanswered_instants(), 0);
    }

    #[test]
    fn the_answer_timeout_goes_on_and_keeps_waiting_for_live_consumers() {
        const CMD: ConsumerId = ConsumerId(1);
        let mut ls = lockstep(&["vo/pose", "controller/command"], 2.0, Some(0.25));
        let t0 = Duration::from_secs(20);
        ls.received(VO, 1, Some(0), t0);
        ls.received(CMD, 1, None, t0);
        ls.published(1, BOTH, false, t0 + MS);
        ls.received(CMD, 1, None, t0 + 10 * MS);
        assert_eq!(ls.poll(t0 + 250 * MS), Decision::Wait);
        // VO heard 251 ms ago (< timeout): its answer was lost; go on, it stays waited for.
        assert_eq!(ls.poll(t0 + 251 * MS), Decision::Advance);
        let lost = |seq, suppressed, total| Log::Lost { seq, topics: vec!["vo/pose".into()], answer_timeout: 250 * MS, suppressed, total };
        assert_eq!(ls.take_logs(), vec![lost(1, 0, 1)]);
        assert!(!ls.is_absent(VO));
        // Lost again within 5 s: counted, the line suppressed; after 5 s one line with the count.
        ls.published(2, BOTH, false, t0 + 300 * MS);
        ls.received(CMD, 1, None, t0 + 310 * MS);
        ls.received(VO, 1, Some(1), t0 + 320 * MS);
        assert_eq!(ls.poll(t0 + 600 * MS), Decision::Advance);
        assert!(ls.take_logs().is_empty());
        assert_eq!(ls.unanswered_instants(), 2);
        ls.received(VO, 1, Some(2), t0 + 5300 * MS);
        ls.published(3, BOTH, false, t0 + 5300 * MS);
        ls.received(CMD, 1, None, t0 + 5310 * MS);
        assert_eq!(ls.poll(t0 + 5600 * MS), Decision::Advance);
        assert_eq!(ls.take_logs(), vec![lost(3, 1, 3)]);
        // Silent for the full timeout at the answer deadline: not lost but late, counted absent.
        ls.published(4, &[CameraChoice::Down], false, t0 + 8000 * MS);
        assert_eq!(ls.poll(t0 + 8100 * MS), Decision::Wait);
        ls.received(CMD, 1, None, t0 + 8200 * MS);
        assert_eq!(ls.poll(t0 + 8260 * MS), Decision::Advance);
        assert!(ls.is_absent(VO) && !ls.is_absent(CMD));
        assert_eq!(ls.take_logs(), vec![Log::Late { seq: 4, topics: vec!["vo/pose".into()], timeout: Duration::from_secs(2) }]);
        assert_eq!(ls.unanswered_instants(), 3);
    }

    #[test]
    fn setpoints_are_waited_for_in_offboard_only() {
        let mut ls = lockstep(&[SETPOINT_TOPIC], 2.0, None);
        let sp = ConsumerId(0);
        let t0 = Duration::from_secs(1);
        ls.setpoints(4, t0);
        assert_eq!(ls.published(1, BOTH, false, t0), Decision::Advance, "not in OFFBOARD");
        assert_eq!(ls.published(2, BOTH, true, t0 + MS), Decision::Wait);
        ls.setpoints(4, t0 + 2 * MS);
        assert_eq!(ls.poll(t0 + 2 * MS), Decision::Wait);
        ls.setpoints(5, t0 + 3 * MS);
        assert_eq!(ls.poll(t0 + 3 * MS), Decision::Advance);
        // No setpoint for the silent wait: absent until the count moves past where it stood.
        ls.published(3, BOTH, true, t0 + 10 * MS);
        ls.setpoints(5, t0 + 1000 * MS);
        assert_eq!(ls.poll(t0 + 1010 * MS), Decision::Advance);
        assert!(ls.is_absent(sp));
        ls.setpoints(5, t0 + 1100 * MS);
        assert!(ls.is_absent(sp));
        ls.setpoints(6, t0 + 1200 * MS);
        assert!(!ls.is_absent(sp));
        assert_eq!(
            ls.take_logs(),
            vec![Log::Silent { seq: 3, topic: SETPOINT_TOPIC.into() }, Log::Back { topic: SETPOINT_TOPIC.into() }]
        );
    }
}
