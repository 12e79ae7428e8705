//! The web side: the page (plain HTML + JS, embedded), one WebSocket per browser, and the
//! tasks between the link and the browsers.
//!
//! WebSocket protocol. Server → browser: text = one JSON event (`type`: snapshot, vehicle,
//! pose, truth, plan, obstacle, command, health, link, result); binary = one camera frame
//! ([`crate::dashboard::FrameOut::to_ws`]). Browser → server: text = one
//! [`crate::control::Request`], answered by a `result` event.
//!
//! Frames are rate-limited per browser: each connection sends the latest frame of each
//! camera at most `frame_rate_hz` times a second and skips the ones in between, so a slow
//! browser gets fewer frames, never older ones, and never slows the others.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Result;
use axum::Router;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde_json::{Value, json};
use tokio::sync::{broadcast, mpsc, watch};
use vnav_bus::clock::{LogLimiter, monotonic_ns};
use vnav_schemas::CameraId;

use crate::GroundConfig;
use crate::control::{self, InputError, Limits, Request};
use crate::dashboard::{Dashboard, Update};
use crate::link::Link;

const INDEX_HTML: &str = include_str!("../web/index.html");
const APP_JS: &str = include_str!("../web/app.js");

/// The mission the dashboard loaded last (its id goes with the commands).
#[derive(Default)]
struct Mission {
    id: u64,
    seq: u64,
}

pub struct App {
    dash: Mutex<Dashboard>,
    events: broadcast::Sender<Arc<str>>,
    /// The latest frame per camera (index = [`CameraId`] as u8), as its WebSocket message.
    frames: [watch::Sender<Option<Arc<[u8]>>>; 2],
    link: Link,
    limits: Limits,
    frame_period: Duration,
    maps: Vec<String>,
    vehicle: String,
    mission: Mutex<Mission>,
}

impl App {
    pub fn new(cfg: &GroundConfig, vehicle: &str, link: Link) -> Arc<App> {
        let base_dir = std::env::current_dir().unwrap_or_else(|_| ".".into());
        Arc::new(App {
            dash: Mutex::new(Dashboard::new(cfg.trail_points, cfg.jpeg_quality)),
            events: broadcast::channel(512).0,
            frames: [watch::channel(None).0, watch::channel(None).0],
            link,
            limits: Limits { safety_distance_m: cfg.safety_distance_m, default_altitude_m: cfg.default_altitude_m, base_dir },
            frame_period: Duration::from_secs_f64(1.0 / cfg.frame_rate_hz),
            maps: list_maps(&cfg.maps_dir),
            vehicle: vehicle.to_string(),
            mission: Mutex::new(Mission::default()),
        })
    }

    fn dash(&self) -> std::sync::MutexGuard<'_, Dashboard> {
        self.dash.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn broadcast(&self, v: &Value) {
        // No browser connected is not an error.
        let _ = self.events.send(Arc::from(v.to_string()));
    }

    fn snapshot(&self) -> String {
        let mut s = self.dash().snapshot();
        s["maps"] = json!(self.maps);
        s["vehicle"] = json!(self.vehicle);
        s.to_string()
    }

    /// Folds the link's messages into the dashboard and hands the updates to the browsers.
    pub async fn pump(self: Arc<Self>, mut rx: mpsc::Receiver<(String, Vec<u8>)>) {
        let mut limiter = LogLimiter::new(Duration::from_secs(5));
        while let Some((topic, bytes)) = rx.recv().await {
            let update = self.dash().on_message(&topic, &bytes, monotonic_ns());
            match update {
                Ok(Some(Update::Json(v))) => self.broadcast(&v),
                Ok(Some(Update::Frame(f))) => {
                    let i = if f.camera == CameraId::Down { 0 } else { 1 };
                    self.frames[i].send_replace(Some(Arc::from(f.to_ws())));
                }
                Ok(None) => {}
                Err(e) => {
                    if let Some(suppressed) = limiter.allow() {
                        tracing::warn!(topic, suppressed, "dropped a message from the link: {e:#}");
                    }
                }
            }
        }
    }

    /// The link figures once a second.
    pub async fn report(self: Arc<Self>) {
        let mut t = tokio::time::interval(Duration::from_secs(1));
        loop {
            t.tick().await;
            let r = self.dash().link_report(monotonic_ns());
            if let Some(r) = r {
                self.broadcast(&r);
            }
        }
    }

    /// An operator's request: checked, then published; the answer for the dashboard. A
    /// refused request is one log line and publishes nothing.
    pub async fn handle(&self, text: &str) -> Value {
        let (op, outcome) = match serde_json::from_str::<Request>(text) {
            Err(e) => ("?".to_string(), Err(InputError(format!("not a request the dashboard knows: {e}")))),
            Ok(r) => {
                let op = match &r {
                    Request::LoadMap { .. } => "load_map".to_string(),
                    Request::LoadMission { .. } => "load_mission".to_string(),
                    Request::Command { action } => action.clone(),
                };
                (op, self.execute(r).await)
            }
        };
        match outcome {
            Ok(message) => {
                tracing::info!(op, "{message}");
                json!({ "type": "result", "op": op, "ok": true, "message": message })
            }
            Err(e) => {
                tracing::warn!(op, "operator input refused, nothing sent: {e}");
                json!({ "type": "result", "op": op, "ok": false, "message": e.0 })
            }
        }
    }

    async fn execute(&self, r: Request) -> Result<String, InputError> {
        let new_id = monotonic_ns() | 1;
        let limits = self.limits.clone();
        let (what, mut plan) = match r {
            Request::Command { action } => {
                // The mission of the path the vehicle has (whoever sent it: this dashboard or
                // `vnav fly`), else the one this dashboard sent last.
                let plan_seen = self.dash().plan_seen;
                let id = plan_seen.map_or_else(|| self.mission.lock().unwrap_or_else(|p| p.into_inner()).id, |(m, _)| m);
                let mut c = control::command(&action, id, plan_seen.is_some())?;
                c.stamp = self.next_stamp();
                self.link.publish_command(&c).await.map_err(|e| InputError(format!("{e:#}")))?;
                return Ok(format!("{:?} sent (mission {id})", c.action));
            }
            Request::LoadMap { yaml, start, goal, altitude_m } => {
                // File reads: off the async threads.
                let p = tokio::task::spawn_blocking(move || control::map_plan(&yaml, start, goal, altitude_m, &limits, new_id))
                    .await
                    .map_err(|e| InputError(format!("checking the map failed: {e}")))??;
                let map = p.map.as_ref().map(|m| m.yaml_path.clone()).unwrap_or_default();
                (format!("map {map}, goal ({:.2}, {:.2})", goal[0], goal[1]), p)
            }
            Request::LoadMission { text } => {
                let (name, p) = tokio::task::spawn_blocking(move || control::mission_plan(&text, &limits, new_id))
                    .await
                    .map_err(|e| InputError(format!("checking the mission failed: {e}")))??;
                let what = if p.map.is_some() { "on a map".to_string() } else { format!("{} waypoints", p.waypoints.len()) };
                (format!("{name}: {what}"), p)
            }
        };
        plan.stamp = self.next_stamp();
        self.link.publish_plan(&plan).await.map_err(|e| InputError(format!("{e:#}")))?;
        self.mission.lock().unwrap_or_else(|p| p.into_inner()).id = plan.mission_id;
        Ok(format!("mission {} sent: {what}", plan.mission_id))
    }

    fn next_stamp(&self) -> vnav_schemas::Stamp {
        let mut m = self.mission.lock().unwrap_or_else(|p| p.into_inner());
        m.seq += 1;
        vnav_schemas::Stamp { seq: m.seq, stamp_ns: monotonic_ns() }
    }

    pub async fn close(self: Arc<Self>) {
        if let Ok(app) = Arc::try_unwrap(self) {
            app.link.close().await;
        }
    }
}

/// The `*.yaml` maps of `dir`, as paths from the working directory, sorted.
fn list_maps(dir: &std::path::Path) -> Vec<String> {
    let mut maps: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
                .map(|p| p.display().to_string())
                .collect()
        })
        .unwrap_or_default();
    maps.sort();
    maps
}

pub fn router(app: Arc<App>) -> Router {
    Router::new()
        .route("/", get(|| async { ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], INDEX_HTML) }))
        .route("/app.js", get(|| async { ([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], APP_JS) }))
        .route("/favicon.ico", get(|| async { axum::http::StatusCode::NO_CONTENT }))
        .route("/api/state", get(state))
        .route("/ws", get(ws))
        .with_state(app)
}

async fn state(State(app): State<Arc<App>>) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], app.snapshot()).into_response()
}

async fn ws(State(app): State<Arc<App>>, up: WebSocketUpgrade) -> Response {
    up.on_upgrade(move |socket| client(socket, app))
}

/// One browser: the snapshot, then events as they come, frames on the rate limit, and its
/// requests answered.
async fn client(mut socket: WebSocket, app: Arc<App>) {
    let mut events = app.events.subscribe();
    let mut cams: Vec<watch::Receiver<Option<Arc<[u8]>>>> = app.frames.iter().map(|f| f.subscribe()).collect();
    if socket.send(Message::Text(app.snapshot().into())).await.is_err() {
        return;
    }
    let mut tick = tokio::time::interval(app.frame_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        let out = tokio::select! {
            e = events.recv() => match e {
                Ok(text) => Message::Text(text.as_ref().into()),
                // Too slow for the event stream: start it over from a fresh snapshot.
                Err(broadcast::error::RecvError::Lagged(_)) => Message::Text(app.snapshot().into()),
                Err(broadcast::error::RecvError::Closed) => break,
            },
            _ = tick.tick() => {
                let mut sent = true;
                for cam in &mut cams {
                    if cam.has_changed().unwrap_or(false) {
                        let frame = cam.borrow_and_update().clone();
                        if let Some(f) = frame {
                            sent &= socket.send(Message::Binary(f.to_vec().into())).await.is_ok();
                        }
                    }
                }
                if !sent {
                    break;
                }
                continue;
            }
            m = socket.recv() => match m {
                Some(Ok(Message::Text(t))) => Message::Text(app.handle(t.as_str()).await.to_string().into()),
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => continue,
            },
        };
        if socket.send(out).await.is_err() {
            break;
        }
    }
}

/// Serves the dashboard on `listener` until `shutdown` resolves.
pub async fn serve(listener: tokio::net::TcpListener, app: Arc<App>, shutdown: impl std::future::Future<Output = ()> + Send + 'static) -> Result<()> {
    axum::serve(listener, router(app)).with_graceful_shutdown(shutdown).await?;
    Ok(())
}
