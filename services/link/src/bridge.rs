//! The bridge: local topics out to zenoh (export), zenoh topics in to the
//! local bus (import). Input from the link is checked before it is
//! published locally: a message of the wrong schema or version, garbage
//! bytes, or a frame that does not decode is dropped with one log line and
//! counted in the bridge's health, and the bridge carries on.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use vnav_bus::clock::{LogLimiter, monotonic_ns};
use vnav_bus::node::Input;
use vnav_bus::typed::DropCounter;
use vnav_bus::{Bus, Event, Flow, Node, RawPublisher};
use vnav_schemas::frame::{decode_frame, encode_frame};
use vnav_schemas::{Envelope, PixelFormat, TopicClass, TopicSpec, topics};
use zenoh::Wait;

use crate::compress;
use crate::config::{Export, LinkConfig, matches};
use crate::paths::Duplicates;
use crate::qos::Qos;

/// Runs the bridge of `node` until SIGINT/SIGTERM.
pub fn run(node: &mut Node, vehicle: &str, cfg: &LinkConfig) -> Result<()> {
    let sessions = open_sessions(cfg)?;
    let session = sessions[0].clone();
    tracing::info!(zid = %session.zid(), listen = ?cfg.listen, connect = ?cfg.connect, paths = sessions.len(), "zenoh session open");
    let stop = Arc::new(AtomicBool::new(false));
    let importer = if cfg.import.is_empty() {
        None
    } else {
        let (s, v, i, d, st) = (session.clone(), vehicle.to_string(), cfg.import.clone(), node.drop_counter(), stop.clone());
        let name = format!("{}-import", node.name());
        Some(std::thread::spawn(move || import_loop(&name, s, &v, &i, d, st)))
    };
    let ground_link = cfg.ground_link.clone().map(|g| {
        let (s, v, st, name) = (session.clone(), vehicle.to_string(), stop.clone(), format!("{}-groundlink", node.name()));
        let station = session.zid().to_string();
        std::thread::spawn(move || crate::ground_link::run(s, &name, &v, &station, &g, st))
    });
    let result = export_loop(node, &sessions, vehicle, &cfg.export);
    stop.store(true, Ordering::Relaxed);
    if let Some(h) = ground_link {
        match h.join() {
            Ok(r) => r?,
            Err(_) => anyhow::bail!("ground link thread panicked"),
        }
    }
    if let Some(h) = importer {
        match h.join() {
            Ok(r) => r?,
            Err(_) => anyhow::bail!("import thread panicked"),
        }
    }
    for s in sessions {
        let _ = s.close().wait();
    }
    result
}

/// The bridge's zenoh sessions: the first with the config as written, then one more per
/// extra path an export asks for (`Export::paths`), each its own connection to the peers.
pub fn open_sessions(cfg: &LinkConfig) -> Result<Vec<zenoh::Session>> {
    let mut sessions = vec![zenoh::open(cfg.zenoh_config()?).wait().map_err(|e| anyhow::anyhow!("opening zenoh: {e}"))?];
    for p in 1..cfg.paths() {
        let s = zenoh::open(cfg.extra_path_config()?).wait().map_err(|e| anyhow::anyhow!("opening zenoh for path {}: {e}", p + 1))?;
        sessions.push(s);
    }
    Ok(sessions)
}

/// The local topics an export list names now (patterns expand to what exists).
fn resolve_exports(namespace: &str, exports: &[Export]) -> Result<Vec<(Export, TopicSpec)>> {
    let existing = if exports.iter().any(|e| e.topic.ends_with("/*")) { vnav_bus::ipc::list_topics(namespace)? } else { vec![] };
    let mut out = Vec::new();
    for e in exports {
        if e.topic.ends_with("/*") {
            for t in existing.iter().filter(|t| matches(&e.topic, t)) {
                if let Some(spec) = topics::spec_by_name(t) {
                    out.push((e.clone(), spec));
                }
            }
        } else {
            let spec = topics::spec_by_name(&e.topic).with_context(|| format!("export of unknown topic {:?}", e.topic))?;
            out.push((e.clone(), spec));
        }
    }
    Ok(out)
}

struct Outlet {
    export: Export,
    spec: TopicSpec,
    paths: Paths,
    last_sent: Option<Instant>,
}

/// One export's publishers, one per path ([`Export::paths`]). With one path a put goes
/// straight to zenoh. With more, each path has its own sender thread behind a short queue:
/// a put with congestion-block waits while its connection is stalled, and one stalled
/// path must not hold the copy for the others.
pub enum Paths {
    One(zenoh::pubsub::Publisher<'static>),
    Many(Vec<mpsc::SyncSender<Vec<u8>>>),
}

/// Messages queued per path before that path drops (about 1 s of commands at 30 Hz).
const PATH_QUEUE: usize = 32;

impl Paths {
    /// The publishers of `export` (topic `spec`) on the first `export.paths` of `sessions`.
    pub fn declare(sessions: &[zenoh::Session], vehicle: &str, spec: &TopicSpec, export: &Export) -> Result<Paths> {
        let n = (export.paths.max(1) as usize).min(sessions.len());
        let qos = export.qos(spec.class);
        if n == 1 {
            return Ok(Paths::One(declare_publisher(&sessions[0], vehicle, spec, qos)?));
        }
        let mut senders = Vec::new();
        for (i, session) in sessions[..n].iter().enumerate() {
            let publisher = declare_publisher(session, vehicle, spec, qos)?;
            let (tx, rx) = mpsc::sync_channel::<Vec<u8>>(PATH_QUEUE);
            let topic = spec.name.to_string();
            std::thread::Builder::new().name(format!("path{}-{}", i + 1, spec.name)).spawn(move || {
                let mut limiter = LogLimiter::new(Duration::from_secs(5));
                for payload in rx {
                    if let Err(e) = publisher.put(payload).wait()
                        && limiter.allow().is_some()
                    {
                        tracing::warn!(topic, path = i + 1, "not sent on this path: {e}");
                    }
                }
            })?;
            senders.push(tx);
        }
        Ok(Paths::Many(senders))
    }

    /// Puts `payload` on every path; an error only when no path took it.
    pub fn put(&self, payload: Vec<u8>) -> Result<()> {
        match self {
            Paths::One(p) => p.put(payload).wait().map_err(|e| anyhow::anyhow!("zenoh put: {e}")),
            Paths::Many(senders) => {
                // A full queue is a stalled path: this copy goes by the others.
                let taken = senders.iter().filter(|tx| tx.try_send(payload.clone()).is_ok()).count();
                if taken == 0 {
                    anyhow::bail!("every path of the link is stalled ({} queued on each)", PATH_QUEUE);
                }
                Ok(())
            }
        }
    }
}

fn export_loop(node: &mut Node, sessions: &[zenoh::Session], vehicle: &str, exports: &[Export]) -> Result<()> {
    loop {
        let namespace = node.bus().namespace().to_string();
        let resolved = resolve_exports(&namespace, exports)?;
        let names: Vec<String> = resolved.iter().map(|(_, s)| s.name.to_string()).collect();
        tracing::info!(topics = ?names, "exporting");
        let mut subs = Vec::new();
        let mut outlets = Vec::new();
        for (export, spec) in resolved {
            subs.push(node.bus().raw_subscriber(&spec)?);
            let paths = Paths::declare(sessions, vehicle, &spec, &export)?;
            outlets.push(Outlet { export, spec, paths, last_sent: None });
        }
        // The exported topics are a list: each input is named by its index in `subs`/`outlets`.
        let inputs: Vec<(usize, &dyn Input)> = subs.iter().enumerate().map(|(i, s)| (i, s as &dyn Input)).collect();
        let mut rediscover = false;
        let mut limiter = LogLimiter::new(Duration::from_secs(5));
        node.run(&inputs, Some(Duration::from_secs(2)), |ev, _status| {
            match ev {
                Event::Input(i) => {
                    while let Some(sample) = subs[i].try_recv()? {
                        if let Err(e) = forward(&mut outlets[i], &sample) {
                            if limiter.allow().is_some() {
                                tracing::warn!(topic = %outlets[i].spec.name, "not exported: {e:#}");
                            }
                        }
                    }
                }
                Event::Tick => {
                    let now: Vec<String> = resolve_exports(&namespace, exports)
                        .map(|r| r.iter().map(|(_, s)| s.name.to_string()).collect())
                        .unwrap_or_else(|_| names.clone());
                    if now != names {
                        rediscover = true;
                        return Ok(Flow::Stop);
                    }
                }
            }
            Ok(Flow::Continue)
        })?;
        if !rediscover {
            return Ok(());
        }
    }
}

/// The zenoh publisher of `spec` for `vehicle` with `qos` (what every sender on the link
/// uses: the bridge, and `vnav bench link`'s ground probe).
pub fn declare_publisher(session: &zenoh::Session, vehicle: &str, spec: &TopicSpec, qos: Qos) -> Result<zenoh::pubsub::Publisher<'static>> {
    session
        .declare_publisher(crate::key(vehicle, &spec.name))
        .congestion_control(qos.congestion_control)
        .priority(qos.priority)
        .express(qos.express)
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring zenoh publisher for {}: {e}", spec.name))
}

/// Sends one local sample over the link, compressing frames as configured.
fn forward(outlet: &mut Outlet, bytes: &[u8]) -> Result<()> {
    if outlet.export.max_rate_hz > 0.0 {
        let min_gap = Duration::from_secs_f64(1.0 / outlet.export.max_rate_hz);
        if outlet.last_sent.is_some_and(|t| t.elapsed() < min_gap) {
            return Ok(());
        }
    }
    let e = &outlet.export;
    let payload: Vec<u8> = if outlet.spec.class == TopicClass::Frame && (e.downscale > 1 || e.max_width.is_some() || e.jpeg_quality.is_some()) {
        let (env, h, px) = decode_frame(bytes)?;
        let factor = e.factor_for(h.width);
        let (h, px) = if factor > 1 { compress::downscale(&h, px, factor) } else { (h, px.to_vec()) };
        match e.jpeg_quality {
            Some(q) => compress::to_jpeg_message(&h, &px, q, env.sent_ns)?,
            None => encode_frame(&h, &px, env.sent_ns),
        }
    } else {
        bytes.to_vec()
    };
    outlet.paths.put(payload)?;
    outlet.last_sent = Some(Instant::now());
    Ok(())
}

/// What the link delivered, checked and ready for the local bus (frames back to raw pixels).
pub fn check_incoming(spec: &TopicSpec, bytes: &[u8]) -> Result<Vec<u8>> {
    let (env, _) = Envelope::parse(bytes)?;
    env.expect(spec.schema, spec.version)?;
    if spec.class == TopicClass::Frame {
        let (env, h, px) = decode_frame(bytes)?;
        if h.format == PixelFormat::Jpeg {
            let (rh, raw) = compress::from_jpeg(&h, px)?;
            return Ok(encode_frame(&rh, &raw, env.sent_ns));
        }
        return Ok(bytes.to_vec());
    }
    // Decode fully: a payload that does not decode never reaches a subscriber.
    vnav_schemas::describe(bytes)?;
    Ok(bytes.to_vec())
}

fn import_loop(
    name: &str,
    session: zenoh::Session,
    vehicle: &str,
    imports: &[String],
    drops: DropCounter,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    let bus = Bus::new(name, vehicle)?;
    let (tx, rx) = mpsc::sync_channel::<(String, Vec<u8>)>(256);
    let mut subscribers = Vec::new();
    for pattern in imports {
        let key = crate::import_key(vehicle, pattern);
        let tx = tx.clone();
        let sub = session
            .declare_subscriber(&key)
            .callback(move |sample| {
                // A full channel means the local side is behind: drop rather than stall zenoh.
                let _ = tx.try_send((sample.key_expr().to_string(), sample.payload().to_bytes().into_owned()));
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("declaring zenoh subscriber {key}: {e}"))?;
        subscribers.push(sub);
    }
    tracing::info!(imports = ?imports, "importing");
    let mut publishers: HashMap<String, RawPublisher> = HashMap::new();
    // Copies of one message sent over several paths (`Export::paths`): the first is delivered.
    let mut duplicates = Duplicates::new();
    let mut limiter = LogLimiter::new(Duration::from_secs(5));
    let mut drop_one = |topic: &str, e: &anyhow::Error| {
        let total = drops.fetch_add(1, Ordering::Relaxed) + 1;
        if let Some(suppressed) = limiter.allow() {
            tracing::warn!(topic, dropped_total = total, suppressed, "dropped a message from the link: {e:#}");
        }
    };
    while !stop.load(Ordering::Relaxed) {
        let (key, bytes) = match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(v) => v,
            Err(mpsc::RecvTimeoutError::Timeout) => continue,
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        let Some(topic) = crate::topic_of_key(vehicle, &key) else { continue };
        let Some(spec) = topics::spec_by_name(topic) else {
            drop_one(topic, &anyhow::anyhow!("unknown topic"));
            continue;
        };
        if let Ok((env, _)) = Envelope::parse(&bytes)
            && !duplicates.first_copy(topic, env.sent_ns, &bytes, monotonic_ns())
        {
            continue;
        }
        let checked = match check_incoming(&spec, &bytes) {
            Ok(b) => b,
            Err(e) => {
                drop_one(topic, &e);
                continue;
            }
        };
        if !publishers.contains_key(topic) {
            publishers.insert(topic.to_string(), bus.raw_publisher(&spec)?);
        }
        if let Err(e) = publishers[topic].publish_bytes(&checked) {
            drop_one(topic, &e.into());
        }
    }
    Ok(())
}
