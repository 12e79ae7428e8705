//! Freshness of the controller's command stream (a safety rule of the gateway).
//!
//! A command is fresh for `stale_ms` (200 ms) after the gateway received it. Then:
//! `Follow` (fresh) → `Hover` (stale) → `Land` (none for `land_after_ms`). Before the first
//! command of a flight the stream is `Idle`: the gateway sends no setpoint at all (a failsafe
//! hover needs a stream that started). Freshness is the time of receipt at the gateway, not the
//! command's stamp: the controller may run on another host with another monotonic clock.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Supervision {
    /// No command yet in this flight.
    Idle,
    Follow,
    Hover,
    Land,
}

#[derive(Clone, Debug)]
pub struct Watchdog {
    stale_ns: u64,
    land_after_ns: u64,
    last: Option<u64>,
}

impl Watchdog {
    pub fn new(stale_ms: u64, land_after_ms: u64) -> Self {
        Watchdog { stale_ns: stale_ms * 1_000_000, land_after_ns: land_after_ms * 1_000_000, last: None }
    }

    pub fn command(&mut self, now_ns: u64) {
        self.last = Some(now_ns);
    }

    /// A new flight: the stream has to start again.
    pub fn reset(&mut self) {
        self.last = None;
    }

    pub fn age_ns(&self, now_ns: u64) -> Option<u64> {
        self.last.map(|t| now_ns.saturating_sub(t))
    }

    pub fn state(&self, now_ns: u64) -> Supervision {
        match self.age_ns(now_ns) {
            None => Supervision::Idle,
            Some(a) if a <= self.stale_ns => Supervision::Follow,
            Some(a) if a < self.land_after_ns => Supervision::Hover,
            Some(_) => Supervision::Land,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stale_then_hover_then_land_on_a_fake_clock() {
        let ms = 1_000_000u64;
        let mut w = Watchdog::new(200, 5000);
        assert_eq!(w.state(0), Supervision::Idle);
        w.command(1000 * ms);
        assert_eq!(w.state(1000 * ms), Supervision::Follow);
        assert_eq!(w.state(1200 * ms), Supervision::Follow);
        assert_eq!(w.state(1201 * ms), Supervision::Hover);
        assert_eq!(w.state(5999 * ms), Supervision::Hover);
        assert_eq!(w.state(6000 * ms), Supervision::Land);
        // A command in the hover window resumes following.
        w.command(3000 * ms);
        assert_eq!(w.state(3100 * ms), Supervision::Follow);
        w.reset();
        assert_eq!(w.state(3100 * ms), Supervision::Idle);
    }
}
