//! Is the ground station there? The ground side's bridge sends a small heartbeat over the
//! link (`link/heartbeat`, a zenoh key only); the vehicle side's bridge listens for it and
//! publishes `link/ground` on the vehicle's bus, which the gateway's link-loss behaviour
//! (hold, then return or land) runs on. A heartbeat of our own, not the zenoh session's
//! state: a session outlives a dead Wi-Fi link for its whole lease (10 s), and a session can
//! be up while the path to the ground is congested for seconds.
//!
//! ```toml
//! [link.ground_link]
//! role = "vehicle"       # vehicle: watch the heartbeat, publish link/ground | ground: send it
//! heartbeat_hz = 5.0     # ground: heartbeats per second; vehicle: link/ground per second
//! loss_after_ms = 1000   # vehicle: no heartbeat for this long = the ground link is gone
//! ```

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Result, bail};
use serde::Deserialize;
use vnav_bus::clock::monotonic_ns;
use vnav_bus::{Bus, Publisher};
use vnav_schemas::{GroundLink, LinkHeartbeat, Stamp, topics};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// The ground station: sends the heartbeat.
    Ground,
    /// The vehicle: watches it and publishes `link/ground`.
    Vehicle,
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GroundLinkConfig {
    pub role: Role,
    #[serde(default = "default_hz")]
    pub heartbeat_hz: f64,
    #[serde(default = "default_loss")]
    pub loss_after_ms: u64,
}

fn default_hz() -> f64 {
    5.0
}
fn default_loss() -> u64 {
    1000
}

impl GroundLinkConfig {
    pub fn validate(&self) -> Result<()> {
        if !(self.heartbeat_hz.is_finite() && (0.5..=100.0).contains(&self.heartbeat_hz)) {
            bail!("link.ground_link.heartbeat_hz must be 0.5-100 (got {})", self.heartbeat_hz);
        }
        // Loss needs more than one missed heartbeat, or one lost packet is an outage.
        let period_ms = 1000.0 / self.heartbeat_hz;
        if (self.loss_after_ms as f64) < 2.0 * period_ms {
            bail!("link.ground_link.loss_after_ms ({}) must be at least two heartbeat periods ({:.0} ms)", self.loss_after_ms, 2.0 * period_ms);
        }
        Ok(())
    }
}

/// A change of the ground link, for the log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Transition {
    /// First heartbeat ever.
    Up,
    /// No heartbeat for `loss_after_ms`.
    Lost,
    /// Heartbeats again after an outage of this many seconds.
    Back(f64),
}

/// The vehicle side's bookkeeping (pure: time comes in).
#[derive(Debug, Clone)]
pub struct Watch {
    loss_after_ns: u64,
    last_heard: Option<u64>,
    lost_at: Option<u64>,
    heartbeats: u64,
    outages: u32,
    connected: bool,
    seq: u64,
}

impl Watch {
    pub fn new(loss_after_ms: u64) -> Watch {
        Watch { loss_after_ns: loss_after_ms * 1_000_000, last_heard: None, lost_at: None, heartbeats: 0, outages: 0, connected: false, seq: 0 }
    }

    /// A heartbeat arrived at `now_ns`.
    pub fn heard(&mut self, now_ns: u64) -> Option<Transition> {
        self.heartbeats += 1;
        self.last_heard = Some(now_ns);
        if self.connected {
            return None;
        }
        self.connected = true;
        Some(match self.lost_at.take() {
            Some(t) => Transition::Back(now_ns.saturating_sub(t) as f64 * 1e-9),
            None => Transition::Up,
        })
    }

    /// The state at `now_ns` (and the loss, when it happens now).
    pub fn state(&mut self, now_ns: u64) -> (GroundLink, Option<Transition>) {
        let age = self.last_heard.map(|t| now_ns.saturating_sub(t));
        let mut change = None;
        if self.connected && age.is_some_and(|a| a > self.loss_after_ns) {
            self.connected = false;
            self.outages += 1;
            self.lost_at = self.last_heard;
            change = Some(Transition::Lost);
        }
        self.seq += 1;
        let msg = GroundLink {
            stamp: Stamp { seq: self.seq, stamp_ns: now_ns },
            connected: self.connected,
            last_heard_age_ms: age.map(|a| (a / 1_000_000).min(u32::MAX as u64) as u32).unwrap_or(u32::MAX),
            heartbeats: self.heartbeats,
            outages: self.outages,
        };
        (msg, change)
    }
}

/// Runs the ground link's side of `cfg` on `session` until `stop` (a thread of the bridge).
pub fn run(session: zenoh::Session, bus_name: &str, vehicle: &str, station: &str, cfg: &GroundLinkConfig, stop: Arc<AtomicBool>) -> Result<()> {
    let period = Duration::from_secs_f64(1.0 / cfg.heartbeat_hz);
    let key = crate::key(vehicle, &topics::LINK_HEARTBEAT.spec.name);
    match cfg.role {
        Role::Ground => {
            // Best effort and ahead of frames: a late heartbeat is worth nothing, and a blocked
            // put must never hold the thread while the link is down.
            let publisher = session
                .declare_publisher(key)
                .congestion_control(CongestionControl::Drop)
                .priority(Priority::RealTime)
                .express(true)
                .wait()
                .map_err(|e| anyhow::anyhow!("declaring the heartbeat publisher: {e}"))?;
            tracing::info!(hz = cfg.heartbeat_hz, "sending the ground heartbeat");
            let mut seq = 0;
            while !stop.load(Ordering::Relaxed) {
                seq += 1;
                let hb = LinkHeartbeat { stamp: Stamp { seq, stamp_ns: monotonic_ns() }, station: station.to_string() };
                let _ = publisher.put(vnav_schemas::encode(&hb, monotonic_ns())).wait();
                std::thread::sleep(period);
            }
        }
        Role::Vehicle => {
            let bus = Bus::new(bus_name, vehicle)?;
            let publisher = Publisher::new(&bus, &topics::LINK_GROUND)?;
            let watch = Arc::new(Mutex::new(Watch::new(cfg.loss_after_ms)));
            let w = watch.clone();
            let _sub = session
                .declare_subscriber(key)
                .callback(move |sample| {
                    let bytes = sample.payload().to_bytes();
                    // Only a real heartbeat counts (anything else on the key is dropped).
                    if let Ok((_, hb)) = vnav_schemas::decode::<LinkHeartbeat>(&bytes) {
                        let change = w.lock().map(|mut w| w.heard(monotonic_ns())).ok().flatten();
                        match change {
                            Some(Transition::Up) => tracing::info!(station = %hb.station, "ground link up"),
                            Some(Transition::Back(s)) => tracing::warn!(station = %hb.station, "ground link back after {s:.1} s"),
                            _ => {}
                        }
                    }
                })
                .wait()
                .map_err(|e| anyhow::anyhow!("subscribing to the ground heartbeat: {e}"))?;
            tracing::info!(loss_after_ms = cfg.loss_after_ms, "watching the ground heartbeat");
            while !stop.load(Ordering::Relaxed) {
                let (msg, change) = watch.lock().map_err(|_| anyhow::anyhow!("ground link watch poisoned"))?.state(monotonic_ns());
                if change == Some(Transition::Lost) {
                    tracing::warn!("ground link lost: no heartbeat for {} ms", cfg.loss_after_ms);
                }
                publisher.publish(&msg)?;
                std::thread::sleep(period);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn loss_and_return_of_the_heartbeat() {
        let mut w = Watch::new(1000);
        let (s, c) = w.state(0);
        assert!(!s.connected && c.is_none() && s.last_heard_age_ms == u32::MAX, "never heard is not a loss");
        assert_eq!(w.heard(10 * MS), Some(Transition::Up));
        for t in (210..=1010).step_by(200) {
            assert_eq!(w.heard(t * MS), None);
        }
        let (s, c) = w.state(1900 * MS);
        assert!(s.connected && c.is_none() && s.last_heard_age_ms == 890);
        let (s, c) = w.state(2011 * MS);
        assert_eq!(c, Some(Transition::Lost));
        assert!(!s.connected && s.outages == 1 && s.heartbeats == 6);
        assert_eq!(w.state(5000 * MS).1, None, "lost once");
        match w.heard(12_010 * MS) {
            Some(Transition::Back(s)) => assert!((s - 11.0).abs() < 1e-9, "{s}"),
            other => panic!("{other:?}"),
        }
        let (s, _) = w.state(12_100 * MS);
        assert!(s.connected && s.outages == 1 && s.stamp.seq == 5);
    }

    #[test]
    fn config_is_checked() {
        let ok = GroundLinkConfig { role: Role::Vehicle, heartbeat_hz: 5.0, loss_after_ms: 1000 };
        ok.validate().unwrap();
        assert!(GroundLinkConfig { loss_after_ms: 300, ..ok.clone() }.validate().is_err(), "one lost heartbeat is no outage");
        assert!(GroundLinkConfig { heartbeat_hz: 0.0, ..ok.clone() }.validate().is_err());
        let c: GroundLinkConfig = toml::from_str("role = 'ground'").unwrap();
        assert_eq!((c.role, c.heartbeat_hz, c.loss_after_ms), (Role::Ground, 5.0, 1000));
        assert!(toml::from_str::<GroundLinkConfig>("role = 'satellite'").is_err());
    }
}
