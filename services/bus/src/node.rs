//! A service's life: init from the environment the launcher gives it,
//! subscribe and publish, then an event loop that sleeps until an input is
//! woken, a tick is due or a stop is requested, with the 1 Hz health
//! heartbeat on `health/<service>` built in.
//!
//! Environment (set by `vnav launch`, all optional):
//! - `VNAV_VEHICLE`: the vehicle namespace (default `sim`);
//! - `VNAV_CONFIG`: the service's TOML config file (also `--config PATH`);
//! - `VNAV_RESTARTS`: how often the launcher restarted this service;
//! - `RUST_LOG`: log filter (default `info`).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::error::{BusError, Result};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde::de::DeserializeOwned;
use vnav_schemas::{Frame, Health, Message, ServiceState, Stamp, Topic, topics};

use crate::clock::monotonic_ns;
use crate::ipc::{Bus, Ipc, RawSubscriber};
use crate::typed::{DropCounter, FramePublisher, FrameSubscriber, Publisher, Subscriber};

/// What woke the event loop. `K` names the service's inputs: a small enum of its own
/// (`enum In { Pose, Path }`), paired with each subscriber in [`Node::run`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event<K> {
    /// The input named `K` has data.
    Input(K),
    /// The periodic tick given to [`Node::run`] is due.
    Tick,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    Continue,
    Stop,
}

/// Anything the event loop can sleep on.
pub trait Input {
    fn raw_input(&self) -> &RawSubscriber;
}
impl<M: Message> Input for Subscriber<M> {
    fn raw_input(&self) -> &RawSubscriber {
        self.raw()
    }
}
impl Input for FrameSubscriber {
    fn raw_input(&self) -> &RawSubscriber {
        self.raw()
    }
}
impl Input for RawSubscriber {
    fn raw_input(&self) -> &RawSubscriber {
        self
    }
}

/// What the service tells its heartbeat.
#[derive(Debug, Default)]
pub struct Status {
    pub state: ServiceState,
    pub last_error: Option<String>,
}

pub struct Node {
    name: String,
    vehicle: String,
    bus: Bus,
    drops: DropCounter,
    health: Publisher<Health>,
    health_seq: u64,
    restarts: u32,
    config_path: Option<PathBuf>,
    status: Status,
    publishers: Vec<std::sync::Weak<crate::ipc::PublisherPorts>>,
}

/// Sets up logging once: one line per event on stderr, prefixed by the service.
pub fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,zenoh=warn,zenoh_transport=warn,zenoh_link_tcp=warn"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).try_init();
}

impl Node {
    /// Initialises service `name` from its environment (see module docs).
    pub fn init(name: &str) -> Result<Node> {
        init_logging();
        let vehicle = std::env::var("VNAV_VEHICLE").unwrap_or_else(|_| "sim".into());
        let mut args = std::env::args().skip(1);
        let mut config_path = std::env::var_os("VNAV_CONFIG").map(PathBuf::from);
        while let Some(a) = args.next() {
            if a == "--config" {
                config_path = args.next().map(PathBuf::from);
            }
        }
        let restarts = std::env::var("VNAV_RESTARTS").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
        Self::with(name, &vehicle, config_path, restarts)
    }

    /// As [`Node::init`] with everything explicit (tests, tools).
    pub fn with(name: &str, vehicle: &str, config_path: Option<PathBuf>, restarts: u32) -> Result<Node> {
        let bus = Bus::new(name, vehicle)?;
        let health = Publisher::new(&bus, &topics::health(name))?;
        tracing::info!(service = name, vehicle, restarts, "started (pid {})", std::process::id());
        Ok(Node {
            name: name.to_string(),
            vehicle: vehicle.to_string(),
            bus,
            drops: Arc::new(AtomicU64::new(0)),
            health,
            health_seq: 0,
            restarts,
            config_path,
            status: Status::default(),
            publishers: Vec::new(),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// How often the launcher restarted this service (`VNAV_RESTARTS`).
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// This service's checkpoint `what` (see [`crate::checkpoint`]). On a first start (not a
    /// restart) an old one, from an earlier flight, is removed: only a restart resumes.
    pub fn checkpoint_path(&self, what: &str) -> PathBuf {
        let p = crate::checkpoint::dir(&self.vehicle).join(format!("{}.{what}", self.name));
        if self.restarts == 0 {
            let _ = std::fs::remove_file(&p);
        }
        p
    }

    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// The counter behind the heartbeat's `dropped_messages`, for threads
    /// of this service that drop bad input themselves (the bridge's import).
    pub fn drop_counter(&self) -> DropCounter {
        self.drops.clone()
    }

    pub fn dropped_messages(&self) -> u64 {
        self.drops.load(Ordering::Relaxed)
    }

    /// The service's config: parsed from its TOML file when one is given,
    /// `T::default()` when none is. A file that is given but missing or
    /// malformed is an error naming the file.
    /// Overrides in `VNAV_CONFIG_SET` (a TOML inline table, see
    /// [`crate::config::OVERRIDES_ENV`]) are merged over the file.
    pub fn config<T: DeserializeOwned + Default>(&self) -> anyhow::Result<T> {
        let over = std::env::var(crate::config::OVERRIDES_ENV).ok();
        crate::config::load_with_overrides(self.config_path.as_deref(), over.as_deref())
    }

    pub fn subscribe<M: Message>(&self, topic: &Topic<M>) -> Result<Subscriber<M>> {
        Subscriber::new(&self.bus, topic, self.drops.clone())
    }

    pub fn subscribe_frames(&self, topic: &Topic<Frame>) -> Result<FrameSubscriber> {
        FrameSubscriber::new(&self.bus, topic, self.drops.clone())
    }

    pub fn publisher<M: Message>(&mut self, topic: &Topic<M>) -> Result<Publisher<M>> {
        let p = Publisher::new(&self.bus, topic)?;
        self.publishers.push(p.raw().ports());
        Ok(p)
    }

    pub fn frame_publisher(&mut self, topic: &Topic<Frame>) -> Result<FramePublisher> {
        let p = FramePublisher::new(&self.bus, topic)?;
        self.publishers.push(p.raw().ports());
        Ok(p)
    }

    fn heartbeat(&mut self, loop_hz: f64) {
        self.health_seq += 1;
        let h = Health {
            stamp: Stamp { seq: self.health_seq, stamp_ns: monotonic_ns() },
            service: self.name.clone(),
            pid: std::process::id(),
            state: self.status.state,
            loop_hz,
            last_error: self.status.last_error.clone(),
            restarts: self.restarts,
            dropped_messages: self.dropped_messages(),
        };
        if let Err(e) = self.health.publish(&h) {
            tracing::warn!("heartbeat not published: {e:#}");
        }
    }

    /// The event loop. Sleeps until one of `inputs` is woken (`Event::Input(name)`
    /// with `name` the key it is paired with in `inputs`), `tick` is due (`Event::Tick`), or
    /// SIGINT/SIGTERM arrives (returns). Publishes the heartbeat every second.
    /// An error from `on_event` is logged in one line, shown in the
    /// heartbeat's `last_error`, and the loop carries on: a bad input never
    /// stops a service.
    pub fn run<K, F>(&mut self, inputs: &[(K, &dyn Input)], tick: Option<Duration>, mut on_event: F) -> Result<()>
    where
        K: Copy,
        F: FnMut(Event<K>, &mut Status) -> anyhow::Result<Flow>,
    {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Ipc>()
            .map_err(|source| BusError::CreateWaitSet { source })?;
        let mut guards = Vec::with_capacity(inputs.len());
        for (_, input) in inputs {
            let g = waitset
                .attach_notification(input.raw_input().listener())
                .map_err(|source| BusError::Attach { topic: Some(input.raw_input().spec().name.to_string()), source })?;
            guards.push(g);
        }
        let timer = |source| BusError::Attach { topic: None, source };
        let heartbeat = waitset.attach_interval(Duration::from_secs(1)).map_err(timer)?;
        // Quiet publishers still hand their history to late joiners.
        let maintenance = waitset.attach_interval(Duration::from_millis(100)).map_err(timer)?;
        let ticker = match tick {
            Some(t) => Some(waitset.attach_interval(t).map_err(timer)?),
            None => None,
        };

        self.status.state = ServiceState::Running;
        self.heartbeat(0.0);
        // Samples already buffered (state topics' history) are delivered
        // before the first wake-up.
        let mut pending: Vec<usize> = (0..inputs.len()).collect();
        let mut events = 0u64;
        let mut period_start = Instant::now();
        let mut stop = false;
        let mut fatal: Option<BusError> = None;

        let mut dispatch = |ev: Event<K>, status: &mut Status, events: &mut u64| -> bool {
            *events += 1;
            match on_event(ev, status) {
                Ok(Flow::Continue) => true,
                Ok(Flow::Stop) => false,
                Err(e) => {
                    tracing::error!("{e:#}");
                    status.last_error = Some(format!("{e:#}"));
                    true
                }
            }
        };

        for i in pending.drain(..) {
            if !dispatch(Event::Input(inputs[i].0), &mut self.status, &mut events) {
                stop = true;
            }
        }
        while !stop {
            let mut due_heartbeat = false;
            let mut due_tick = false;
            let mut due_maintenance = false;
            let mut woken = Vec::new();
            let result = waitset.wait_and_process_once_with_timeout(
                |id| {
                    for (i, g) in guards.iter().enumerate() {
                        if id.has_event_from(g) {
                            inputs[i].1.raw_input().drain_wakeups();
                            woken.push(i);
                        }
                    }
                    if id.has_event_from(&heartbeat) {
                        due_heartbeat = true;
                    }
                    if id.has_event_from(&maintenance) {
                        due_maintenance = true;
                    }
                    if let Some(t) = &ticker {
                        if id.has_event_from(t) {
                            due_tick = true;
                        }
                    }
                    CallbackProgression::Continue
                },
                Duration::from_secs(2),
            );
            match result {
                Ok(WaitSetRunResult::TerminationRequest) | Ok(WaitSetRunResult::Interrupt) => {
                    tracing::info!("stop requested");
                    break;
                }
                Ok(_) => {}
                Err(e) => {
                    fatal = Some(BusError::WaitSet { source: e });
                    break;
                }
            }
            if due_maintenance {
                // Samples that came without a wake-up (a state topic's history for a late joiner).
                for (i, (_, input)) in inputs.iter().enumerate() {
                    if !woken.contains(&i) && input.raw_input().has_samples() {
                        woken.push(i);
                    }
                }
            }
            for i in woken {
                if !dispatch(Event::Input(inputs[i].0), &mut self.status, &mut events) {
                    stop = true;
                }
            }
            if due_tick && !stop && !dispatch(Event::Tick, &mut self.status, &mut events) {
                stop = true;
            }
            if due_maintenance {
                self.publishers.retain(|w| match w.upgrade() {
                    Some(p) => {
                        p.update_connections();
                        true
                    }
                    None => false,
                });
                self.health.raw().update_connections();
            }
            if due_heartbeat {
                let dt = period_start.elapsed().as_secs_f64().max(1e-3);
                let hz = events as f64 / dt;
                events = 0;
                period_start = Instant::now();
                self.heartbeat(hz);
            }
        }
        self.status.state = ServiceState::Stopping;
        self.heartbeat(0.0);
        match fatal {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}
