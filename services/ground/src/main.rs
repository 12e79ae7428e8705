//! `vnav-ground [--config deploy/config/ground.toml] [--vehicle NAME]`: the ground station's
//! web dashboard. Prints `dashboard: http://ADDR/` on stdout once it serves. Config
//! overrides in `VNAV_CONFIG_SET` as for every service; the vehicle from `VNAV_VEHICLE`
//! (default `sim`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use std::io::Write;
use vnav_ground::GroundConfig;

fn main() -> Result<()> {
    vnav_bus::node::init_logging();
    let mut config: Option<PathBuf> = std::env::var_os("VNAV_CONFIG").map(PathBuf::from);
    let mut vehicle = std::env::var("VNAV_VEHICLE").unwrap_or_else(|_| "sim".into());
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--config" => config = Some(args.next().context("--config needs a path")?.into()),
            "--vehicle" => vehicle = args.next().context("--vehicle needs a name")?,
            other => anyhow::bail!("unknown argument {other:?} (usage: vnav-ground [--config PATH] [--vehicle NAME])"),
        }
    }
    let over = std::env::var(vnav_bus::config::OVERRIDES_ENV).ok();
    let cfg: GroundConfig = vnav_bus::config::load_with_overrides(config.as_deref(), over.as_deref())?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(vnav_ground::run(
        &cfg,
        &vehicle,
        |addr| {
            tracing::info!(%vehicle, "dashboard on http://{addr}/");
            println!("dashboard: http://{addr}/");
            let _ = std::io::stdout().flush();
        },
        async {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("SIGTERM handler");
            tokio::select! { _ = tokio::signal::ctrl_c() => {}, _ = term.recv() => {} }
            tracing::info!("stopping");
        },
    ))
}
