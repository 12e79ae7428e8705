//! vnav ground station: a web dashboard for the operator on the ground PC.
//!
//! It joins the zenoh link as a peer of the vehicle's bridge (vnav-link's config, TLS
//! included) and subscribes to every topic the bridge exports (`vnav/<vehicle>/**`):
//! both camera feeds (JPEG), the trajectory (VO pose, the planner's path, the simulator's
//! truth when there is one) as a live plot, the obstacle detector's hulls and free zones
//! (Eq. 4.8-4.9) over the front image, every service's health and restarts, and the link's
//! quality per topic. It only listens: opening or closing it, or a browser, does nothing to
//! the flight. Mission control (a map with start and goal, or a waypoint mission; start,
//! pause, resume, land, abort) is published on `mission/plan` and `mission/command`, which
//! the vehicle's bridge imports, after the checks of [`control`].
//!
//! - [`config`], `deploy/config/ground.toml`;
//! - [`dashboard`], message → browser update and snapshot (pure);
//! - [`control`], operator input → mission messages, validated (pure but for reading maps);
//! - [`link`], the zenoh session;
//! - [`server`], axum, the page (`web/`, embedded) and the WebSocket.

pub mod config;
pub mod control;
pub mod dashboard;
pub mod link;
pub mod server;

pub use config::GroundConfig;

use anyhow::{Context, Result};

/// Runs the ground station until `shutdown` resolves; `on_listening` gets the dashboard's
/// address once it accepts connections.
pub async fn run(
    cfg: &GroundConfig,
    vehicle: &str,
    on_listening: impl FnOnce(std::net::SocketAddr),
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<()> {
    cfg.validate()?;
    let (tx, rx) = tokio::sync::mpsc::channel(1024);
    let link = link::Link::open(&cfg.link, vehicle, tx).await?;
    let app = server::App::new(cfg, vehicle, link);
    let listener = tokio::net::TcpListener::bind(&cfg.http).await.with_context(|| format!("listening on {}", cfg.http))?;
    on_listening(listener.local_addr()?);
    let pump = tokio::spawn(app.clone().pump(rx));
    let report = tokio::spawn(app.clone().report());
    let served = server::serve(listener, app.clone(), shutdown).await;
    report.abort();
    pump.abort();
    let _ = (report.await, pump.await);
    app.close().await;
    served
}
