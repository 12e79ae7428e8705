//! iceoryx2 transport: byte topics with wake-up events.
//!
//! Every topic `t` of vehicle `v` is two iceoryx2 services named
//! `vnav/<v>/<t>`: publish-subscribe of `[u8]` (the envelope + payload) and
//! an event service that a publisher notifies after each send. All QoS comes
//! from the topic's [`TopicSpec`], so every process opens the service with
//! the same settings.
//!
//! Overflow: services are created without safe overflow. Live publishers
//! use `DiscardData`, so a subscriber with a full buffer (a stalled monitor)
//! misses new samples but never slows the publisher; `vnav replay --fast`
//! uses `RetryUntilDelivered`, which is "as fast as subscribers take".

use std::mem::MaybeUninit;
use std::time::Duration;

use crate::error::{BusError, Result};
use iceoryx2::prelude::*;
use vnav_schemas::{TopicClass, TopicSpec};

/// The iceoryx2 service variant: thread-safe ports, so a bridge may move a
/// port into the thread that feeds it.
pub type Ipc = iceoryx2::service::ipc_threadsafe::Service;

const MAX_PUBLISHERS: usize = 4;
const MAX_SUBSCRIBERS: usize = 8;
const MAX_NODES: usize = 24;

fn buffer_size(class: TopicClass) -> usize {
    match class {
        TopicClass::Frame => 2,
        TopicClass::State | TopicClass::Command => 32,
    }
}

/// The iceoryx2 config of this host's bus domain. `VNAV_HOST` names the
/// domain (default: one per machine): processes with different `VNAV_HOST`
/// share nothing through iceoryx2, which is how tests run several simulated
/// hosts (network namespaces) on one machine, each with its own bridge.
pub fn iceoryx2_config() -> Config {
    // iceoryx2 warns about running on its default config; we mean to.
    set_log_level_from_env_or(LogLevel::Error);
    let mut c = Config::global_config().clone();
    if let Ok(host) = std::env::var("VNAV_HOST") {
        if let Ok(prefix) = FileName::new(format!("iox2_{host}_").as_bytes()) {
            c.global.prefix = prefix;
        }
    }
    c
}

/// One process's attachment to the bus: an iceoryx2 node and the vehicle
/// namespace its topics live in.
pub struct Bus {
    node: iceoryx2::node::Node<Ipc>,
    namespace: String,
}

impl Bus {
    /// Creates the node `name` in namespace `vnav/<vehicle>`. Dead nodes (a
    /// peer killed with SIGKILL) are swept first, so their stale shared
    /// memory never blocks us (iceoryx2's best-known pitfall).
    pub fn new(name: &str, vehicle: &str) -> Result<Bus> {
        if vehicle.is_empty() || vehicle.contains(['/', ' ']) {
            return Err(BusError::BadVehicle { vehicle: vehicle.to_string() });
        }
        let node_name = NodeName::new(name).map_err(|source| BusError::NodeName { name: name.to_string(), source })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            // Our own event loop handles SIGINT/SIGTERM through the WaitSet.
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .config(&iceoryx2_config())
            .create::<Ipc>()
            .map_err(|source| BusError::CreateNode { source })?;
        let swept = node.try_cleanup_dead_nodes();
        if swept.cleanups > 0 || swept.failed_cleanups > 0 {
            tracing::info!(cleaned = swept.cleanups, failed = swept.failed_cleanups, "swept dead iceoryx2 nodes");
        }
        Ok(Bus { node, namespace: format!("vnav/{vehicle}") })
    }

    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    pub fn node(&self) -> &iceoryx2::node::Node<Ipc> {
        &self.node
    }

    fn service_name(&self, topic: &str) -> Result<ServiceName> {
        let full = format!("{}/{}", self.namespace, topic);
        full.as_str().try_into().map_err(|source| BusError::TopicName { topic: topic.to_string(), source })
    }

    fn pubsub(&self, spec: &TopicSpec) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], ()>> {
        self.node
            .service_builder(&self.service_name(&spec.name)?)
            .publish_subscribe::<[u8]>()
            .enable_safe_overflow(false)
            .history_size(spec.history)
            .subscriber_max_buffer_size(buffer_size(spec.class))
            .subscriber_max_borrowed_samples(2)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|source| BusError::OpenPubSub { topic: spec.name.to_string(), source })
    }

    fn event(&self, spec: &TopicSpec) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>> {
        self.node
            .service_builder(&self.service_name(&spec.name)?)
            .event()
            .max_notifiers(MAX_PUBLISHERS * 2)
            .max_listeners(MAX_SUBSCRIBERS * 2)
            .max_nodes(MAX_NODES * 2)
            .open_or_create()
            .map_err(|source| BusError::OpenEvent { topic: spec.name.to_string(), source })
    }

    /// A publisher of raw messages (envelope included) on `spec`.
    pub fn raw_publisher(&self, spec: &TopicSpec) -> Result<RawPublisher> {
        self.raw_publisher_with(spec, BackpressureStrategy::DiscardData)
    }

    /// As [`Bus::raw_publisher`], but waits for full subscriber buffers to
    /// drain instead of skipping them (replay "as fast as subscribers take").
    pub fn raw_publisher_blocking(&self, spec: &TopicSpec) -> Result<RawPublisher> {
        self.raw_publisher_with(spec, BackpressureStrategy::RetryUntilDelivered)
    }

    fn raw_publisher_with(&self, spec: &TopicSpec, strategy: BackpressureStrategy) -> Result<RawPublisher> {
        let initial = match spec.class {
            TopicClass::Frame => (vnav_schemas::frame::PIXEL_OFFSET + 640 * 480).min(spec.max_message_len),
            _ => 4096.min(spec.max_message_len),
        };
        let publisher = self
            .pubsub(spec)?
            .publisher_builder()
            .initial_max_slice_len(initial)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(strategy)
            .create()
            .map_err(|source| BusError::CreatePublisher { topic: spec.name.to_string(), source })?;
        let notifier = self
            .event(spec)?
            .notifier_builder()
            .create()
            .map_err(|source| BusError::CreateNotifier { topic: spec.name.to_string(), source })?;
        Ok(RawPublisher { spec: spec.clone(), inner: std::sync::Arc::new(PublisherPorts { publisher, notifier }) })
    }

    /// A subscriber of raw messages on `spec`; late joiners of state topics
    /// get the last sample at once.
    pub fn raw_subscriber(&self, spec: &TopicSpec) -> Result<RawSubscriber> {
        let subscriber = self
            .pubsub(spec)?
            .subscriber_builder()
            .buffer_size(buffer_size(spec.class))
            .create()
            .map_err(|source| BusError::CreateSubscriber { topic: spec.name.to_string(), source })?;
        let listener = self
            .event(spec)?
            .listener_builder()
            .create()
            .map_err(|source| BusError::CreateListener { topic: spec.name.to_string(), source })?;
        Ok(RawSubscriber { spec: spec.clone(), subscriber, listener })
    }

    /// Names (below the namespace) of the topics that exist on this host now.
    pub fn list_topics(&self) -> Result<Vec<String>> {
        list_topics(&self.namespace)
    }
}

/// Names (below `namespace`, e.g. `vnav/sim`) of the topics that exist on
/// this host now. Needs no node, so an event loop can call it.
pub fn list_topics(namespace: &str) -> Result<Vec<String>> {
    let prefix = format!("{namespace}/");
    let mut names = Vec::new();
    <Ipc as iceoryx2::service::Service>::list(&iceoryx2_config(), |details| {
        if matches!(
            details.static_details.messaging_pattern(),
            iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(_)
        ) {
            let n = details.static_details.name().to_string();
            if let Some(t) = n.strip_prefix(&prefix) {
                names.push(t.to_string());
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|source| BusError::ListServices { source })?;
    names.sort();
    names.dedup();
    Ok(names)
}

/// Publishes byte messages on one topic and wakes its subscribers.
pub struct RawPublisher {
    spec: TopicSpec,
    inner: std::sync::Arc<PublisherPorts>,
}

/// The iceoryx2 ports of a publisher, shared with its node's maintenance.
pub struct PublisherPorts {
    publisher: iceoryx2::port::publisher::Publisher<Ipc, [u8], ()>,
    notifier: iceoryx2::port::notifier::Notifier<Ipc>,
}

impl PublisherPorts {
    pub fn update_connections(&self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        let _ = self.publisher.update_connections();
    }
}

impl RawPublisher {
    pub fn spec(&self) -> &TopicSpec {
        &self.spec
    }

    /// Loans `len` bytes of shared memory, lets `fill` write the whole
    /// message in place, sends it and wakes the subscribers. `fill` must
    /// write every byte it is given (the memory is reused and holds an
    /// earlier sample's bytes, never uninitialised pages).
    pub fn publish_in_place(&self, len: usize, fill: impl FnOnce(&mut [u8])) -> Result<()> {
        if len > self.spec.max_message_len {
            return Err(BusError::TooLong { topic: self.spec.name.to_string(), len, max: self.spec.max_message_len });
        }
        let mut sample = self
            .inner
            .publisher
            .loan_slice_uninit(len)
            .map_err(|source| BusError::Loan { topic: self.spec.name.to_string(), len, source })?;
        {
            let uninit: &mut [MaybeUninit<u8>] = sample.payload_mut();
            // SAFETY: u8 has no invalid bit patterns, the slice is exactly `len`
            // bytes of a shared-memory segment we hold the loan of, and `fill`
            // overwrites it before it is sent.
            let bytes = unsafe { std::slice::from_raw_parts_mut(uninit.as_mut_ptr() as *mut u8, uninit.len()) };
            fill(bytes);
        }
        // SAFETY: written by `fill` above.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|source| BusError::Send { topic: self.spec.name.to_string(), source })?;
        self.inner.notifier.notify().map_err(|source| BusError::Notify { topic: self.spec.name.to_string(), source })?;
        Ok(())
    }

    /// Connects subscribers that joined since the last send and hands them
    /// the topic's history (a state topic's last sample). Sending does this
    /// too; a publisher that is quiet for a while calls it so late joiners
    /// are not kept waiting ([`crate::Node::run`] does it every 100 ms).
    pub fn update_connections(&self) {
        self.inner.update_connections();
    }

    /// For the node's maintenance tick.
    pub fn ports(&self) -> std::sync::Weak<PublisherPorts> {
        std::sync::Arc::downgrade(&self.inner)
    }

    /// Publishes an already encoded message (bridge, replay, typed messages).
    pub fn publish_bytes(&self, bytes: &[u8]) -> Result<()> {
        self.publish_in_place(bytes.len(), |out| out.copy_from_slice(bytes))
    }
}

/// A received sample, borrowed from shared memory until dropped.
pub struct RawSample(iceoryx2::sample::Sample<Ipc, [u8], ()>);

impl std::ops::Deref for RawSample {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        self.0.payload()
    }
}

/// Receives byte messages from one topic; its listener is what a
/// [`crate::Node`] sleeps on.
pub struct RawSubscriber {
    spec: TopicSpec,
    subscriber: iceoryx2::port::subscriber::Subscriber<Ipc, [u8], ()>,
    listener: iceoryx2::port::listener::Listener<Ipc>,
}

impl RawSubscriber {
    pub fn spec(&self) -> &TopicSpec {
        &self.spec
    }

    /// The next buffered sample, if any.
    pub fn try_recv(&self) -> Result<Option<RawSample>> {
        self.subscriber
            .receive()
            .map(|s| s.map(RawSample))
            .map_err(|source| BusError::Receive { topic: self.spec.name.to_string(), source })
    }

    /// Sleeps until woken by a publisher or `timeout` passes, then clears
    /// the pending wake-ups. For single-topic tools; services use [`crate::Node::run`].
    pub fn wait(&self, timeout: Duration) -> Result<()> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map(|_| ())
            .map_err(|source| BusError::Wait { topic: self.spec.name.to_string(), source })
    }

    /// Whether samples are waiting. History handed over by a publisher's
    /// `update_connections` arrives without a wake-up event, so the event
    /// loop also looks here on its maintenance tick.
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    /// Clears pending wake-ups without sleeping.
    pub fn drain_wakeups(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    pub(crate) fn listener(&self) -> &iceoryx2::port::listener::Listener<Ipc> {
        &self.listener
    }
}
