//! `vnav-bridge`: mirrors the topics of its config between this host's
//! iceoryx2 bus and the zenoh link.
//! Usage: `vnav-bridge --config deploy/link/<host>.toml` (a `[link]` table).

use anyhow::Result;
use vnav_link::config::BridgeFile;

fn main() -> Result<()> {
    let mut node = vnav_bus::Node::init("bridge")?;
    let file: BridgeFile = node.config()?;
    let vehicle = std::env::var("VNAV_VEHICLE").unwrap_or_else(|_| "sim".into());
    vnav_link::bridge::run(&mut node, &vehicle, &file.link)
}
