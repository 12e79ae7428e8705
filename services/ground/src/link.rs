//! The ground station on the zenoh link: one subscriber to every key of the vehicle
//! (`vnav/<vehicle>/**`, the bridge's exports: same envelope and wire format, frames as JPEG)
//! and the two publishers the operator's buttons use, `mission/plan` and
//! `mission/command`, with the bridge's own quality of service for those topic classes.
//! The session is vnav-link's (its config, TLS included); opening or closing it sends
//! nothing, so the flight never notices a dashboard.

use anyhow::{Result, anyhow};
use tokio::sync::mpsc;
use vnav_link::LinkConfig;
use vnav_schemas::{Message, MissionCommand, MissionPlan, topics};
use zenoh::qos::{CongestionControl, Priority};

pub struct Link {
    session: zenoh::Session,
    _sub: zenoh::pubsub::Subscriber<()>,
    plan: zenoh::pubsub::Publisher<'static>,
    command: zenoh::pubsub::Publisher<'static>,
}

impl Link {
    /// Joins the link; every message of `vehicle` arrives on `tx` as (topic, bytes). A full
    /// channel drops the message rather than stall zenoh (the dashboard is behind).
    pub async fn open(cfg: &LinkConfig, vehicle: &str, tx: mpsc::Sender<(String, Vec<u8>)>) -> Result<Link> {
        let session = zenoh::open(cfg.zenoh_config()?).await.map_err(|e| anyhow!("opening zenoh: {e}"))?;
        tracing::info!(zid = %session.zid(), connect = ?cfg.connect, listen = ?cfg.listen, "zenoh session open");
        let v = vehicle.to_string();
        let sub = session
            .declare_subscriber(vnav_link::key(vehicle, "**"))
            .callback(move |s| {
                if let Some(topic) = vnav_link::topic_of_key(&v, s.key_expr().as_str()) {
                    let _ = tx.try_send((topic.to_string(), s.payload().to_bytes().into_owned()));
                }
            })
            .await
            .map_err(|e| anyhow!("subscribing to the vehicle's topics: {e}"))?;
        // As the bridge sends these classes: missions are state, commands go first; both
        // reliable (block, never dropped by zenoh).
        let plan = session
            .declare_publisher(vnav_link::key(vehicle, topics::MISSION_PLAN.name()))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::Data)
            .await
            .map_err(|e| anyhow!("declaring the mission/plan publisher: {e}"))?;
        let command = session
            .declare_publisher(vnav_link::key(vehicle, topics::MISSION_COMMAND.name()))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            .express(true)
            .await
            .map_err(|e| anyhow!("declaring the mission/command publisher: {e}"))?;
        Ok(Link { session, _sub: sub, plan, command })
    }

    /// Publishes a mission (with its envelope).
    pub async fn publish_plan(&self, plan: &MissionPlan) -> Result<()> {
        put(&self.plan, plan).await
    }

    /// Publishes a mission command (with its envelope).
    pub async fn publish_command(&self, command: &MissionCommand) -> Result<()> {
        put(&self.command, command).await
    }

    pub async fn close(self) {
        let _ = self.session.close().await;
    }
}

async fn put<M: Message>(p: &zenoh::pubsub::Publisher<'static>, msg: &M) -> Result<()> {
    p.put(vnav_schemas::encode(msg, vnav_bus::clock::monotonic_ns())).await.map_err(|e| anyhow!("zenoh put on {}: {e}", p.key_expr()))
}
