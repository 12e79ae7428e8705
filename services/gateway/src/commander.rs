//! COMMAND_LONG with acknowledgement: one command in flight at a time (COMMAND_ACK carries
//! only the command id, so two of the same kind in flight could not be told apart), re-sent
//! with `confirmation` + 1 when unanswered for `timeout`, given up after `retries` re-sends.
//! IN_PROGRESS extends the wait; every other result but ACCEPTED is a refusal.

use mavlink::dialects::ardupilotmega::{COMMAND_ACK_DATA, COMMAND_LONG_DATA, MavCmd, MavMessage, MavResult};
use std::collections::VecDeque;

/// Why a command was sent: a flight step, or housekeeping (message intervals).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    Step,
    Housekeeping,
}

#[derive(Clone, Debug, PartialEq)]
pub struct CommandSpec {
    pub cmd: MavCmd,
    pub params: [f32; 7],
    /// For reports: "ARM", "TAKEOFF to 1.5 m", "SET_MODE OFFBOARD".
    pub what: String,
    pub purpose: Purpose,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    Accepted(CommandSpec),
    Refused(CommandSpec, MavResult),
    NoAnswer(CommandSpec),
}

/// MAV_RESULT_TEMPORARILY_REJECTED → "TEMPORARILY_REJECTED".
pub fn result_name(r: MavResult) -> String {
    let s = format!("{r:?}");
    s.strip_prefix("MAV_RESULT_").unwrap_or(&s).to_string()
}

#[derive(Clone, Debug)]
struct Pending {
    spec: CommandSpec,
    deadline_ns: u64,
    tries: u32,
}

#[derive(Clone, Debug)]
pub struct Commander {
    queue: VecDeque<CommandSpec>,
    pending: Option<Pending>,
    timeout_ns: u64,
    retries: u32,
    pub sent: u64,
}

impl Commander {
    pub fn new(timeout_ms: u64, retries: u32) -> Self {
        Commander { queue: VecDeque::new(), pending: None, timeout_ns: timeout_ms * 1_000_000, retries, sent: 0 }
    }

    pub fn push(&mut self, spec: CommandSpec) {
        self.queue.push_back(spec);
    }

    /// Drops everything queued and in flight of `purpose` (a late ACK is then ignored).
    pub fn clear(&mut self, purpose: Option<Purpose>) {
        match purpose {
            None => {
                self.queue.clear();
                self.pending = None;
            }
            Some(p) => {
                self.queue.retain(|s| s.purpose != p);
                if self.pending.as_ref().is_some_and(|x| x.spec.purpose == p) {
                    self.pending = None;
                }
            }
        }
    }

    pub fn idle(&self) -> bool {
        self.pending.is_none() && self.queue.is_empty()
    }

    pub fn in_flight(&self) -> Option<&CommandSpec> {
        self.pending.as_ref().map(|p| &p.spec)
    }

    fn message(spec: &CommandSpec, target: (u8, u8), confirmation: u8) -> MavMessage {
        let p = spec.params;
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: spec.cmd,
            target_system: target.0,
            target_component: target.1,
            confirmation,
        })
    }

    /// Sends the next command when none is in flight, re-sends or gives up on an unanswered one.
    pub fn poll(&mut self, now_ns: u64, target: (u8, u8), out: &mut Vec<MavMessage>) -> Option<Outcome> {
        if let Some(p) = &mut self.pending {
            if now_ns < p.deadline_ns {
                return None;
            }
            if p.tries > self.retries {
                let spec = self.pending.take().map(|p| p.spec)?;
                return Some(Outcome::NoAnswer(spec));
            }
            out.push(Self::message(&p.spec, target, p.tries.min(255) as u8));
            p.tries += 1;
            p.deadline_ns = now_ns + self.timeout_ns;
            self.sent += 1;
            return None;
        }
        let spec = self.queue.pop_front()?;
        out.push(Self::message(&spec, target, 0));
        self.sent += 1;
        self.pending = Some(Pending { spec, deadline_ns: now_ns + self.timeout_ns, tries: 1 });
        None
    }

    pub fn on_ack(&mut self, now_ns: u64, ack: &COMMAND_ACK_DATA) -> Option<Outcome> {
        let p = self.pending.as_mut()?;
        if p.spec.cmd != ack.command {
            return None;
        }
        match ack.result {
            MavResult::MAV_RESULT_IN_PROGRESS => {
                p.deadline_ns = now_ns + 5 * self.timeout_ns;
                None
            }
            MavResult::MAV_RESULT_ACCEPTED => self.pending.take().map(|p| Outcome::Accepted(p.spec)),
            r => self.pending.take().map(|p| Outcome::Refused(p.spec, r)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> CommandSpec {
        CommandSpec {
            cmd: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            params: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            what: "ARM".into(),
            purpose: Purpose::Step,
        }
    }

    fn ack(cmd: MavCmd, result: MavResult) -> COMMAND_ACK_DATA {
        COMMAND_ACK_DATA { command: cmd, result }
    }

    #[test]
    fn one_in_flight_resent_then_given_up() {
        let ms = 1_000_000;
        let mut c = Commander::new(1000, 2);
        c.push(arm());
        c.push(CommandSpec { what: "LAND".into(), cmd: MavCmd::MAV_CMD_NAV_LAND, ..arm() });
        let mut out = Vec::new();
        c.poll(0, (1, 1), &mut out);
        c.poll(10 * ms, (1, 1), &mut out);
        assert_eq!(out.len(), 1, "the second waits for the first's ACK");
        // Unanswered: re-sent at 1 s and 2 s with confirmation 1, 2; given up at 3 s.
        c.poll(1000 * ms, (1, 1), &mut out);
        c.poll(2000 * ms, (1, 1), &mut out);
        let MavMessage::COMMAND_LONG(m) = &out[2] else { panic!() };
        assert_eq!(m.confirmation, 2);
        assert_eq!(out.len(), 3);
        assert_eq!(c.poll(3000 * ms, (1, 1), &mut out), Some(Outcome::NoAnswer(arm())));
        // The next one goes out.
        c.poll(3000 * ms, (1, 1), &mut out);
        let MavMessage::COMMAND_LONG(m) = &out[3] else { panic!() };
        assert_eq!(m.command, MavCmd::MAV_CMD_NAV_LAND);
    }

    #[test]
    fn acks_are_matched_and_refusals_named() {
        let mut c = Commander::new(1000, 2);
        c.push(arm());
        let mut out = Vec::new();
        c.poll(0, (1, 1), &mut out);
        // An ACK for another command is not ours.
        assert_eq!(c.on_ack(1, &ack(MavCmd::MAV_CMD_NAV_LAND, MavResult::MAV_RESULT_ACCEPTED)), None);
        assert_eq!(c.on_ack(1, &ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, MavResult::MAV_RESULT_IN_PROGRESS)), None);
        let o = c.on_ack(2, &ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
        assert_eq!(o, Some(Outcome::Refused(arm(), MavResult::MAV_RESULT_TEMPORARILY_REJECTED)));
        assert_eq!(result_name(MavResult::MAV_RESULT_TEMPORARILY_REJECTED), "TEMPORARILY_REJECTED");
        assert!(c.idle());
    }
}
