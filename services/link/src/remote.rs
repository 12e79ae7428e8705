//! Monitoring from another host: read-only zenoh subscribers for `vnav topic`.

use std::sync::mpsc;
use std::time::Duration;

use anyhow::Result;
use zenoh::Wait;

/// A read-only attachment to the link: a zenoh client that receives the
/// raw messages (envelope included) of one topic pattern.
pub struct RemoteTopic {
    _session: zenoh::Session,
    _sub: zenoh::pubsub::Subscriber<()>,
    rx: mpsc::Receiver<(String, Vec<u8>)>,
    vehicle: String,
}

impl RemoteTopic {
    /// Connects to `endpoints` and subscribes to `topic` (`**` for all).
    pub fn open(endpoints: &[String], vehicle: &str, topic: &str) -> Result<RemoteTopic> {
        Self::open_with(&crate::config::client_config(endpoints)?, vehicle, topic)
    }

    /// The same through a secured link: `link` from a `[link]` file with `[link.tls]`
    /// (e.g. deploy/link/secure-monitor.toml). Under the drone's access control a monitor
    /// reads only the topics granted to it, so `**` gets nothing there: name the topic.
    pub fn open_with(link: &zenoh::Config, vehicle: &str, topic: &str) -> Result<RemoteTopic> {
        let session = zenoh::open(link.clone()).wait().map_err(|e| anyhow::anyhow!("opening zenoh: {e}"))?;
        let (tx, rx) = mpsc::sync_channel(1024);
        let sub = session
            .declare_subscriber(crate::key(vehicle, topic))
            .callback(move |s| {
                let _ = tx.try_send((s.key_expr().to_string(), s.payload().to_bytes().into_owned()));
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribing: {e}"))?;
        Ok(RemoteTopic { _session: session, _sub: sub, rx, vehicle: vehicle.to_string() })
    }

    /// The next message within `timeout`: (topic, bytes).
    pub fn recv(&self, timeout: Duration) -> Option<(String, Vec<u8>)> {
        let (key, bytes) = self.rx.recv_timeout(timeout).ok()?;
        let topic = crate::topic_of_key(&self.vehicle, &key)?.to_string();
        Some((topic, bytes))
    }
}
