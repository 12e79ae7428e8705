//! The vnav bus: the one way every service publishes and subscribes.
//!
//! On one host every topic is an iceoryx2 publish-subscribe service of bytes
//! (envelope + payload, see `vnav_schemas`) beside an iceoryx2 event service
//! of the same name: a publisher writes the sample in shared memory, sends
//! it, and notifies; a subscriber sleeps on the event until woken, so nothing
//! busy-polls. Frames are loaned and written in place ([`FramePublisher`]),
//! never copied between processes. Across hosts the `vnav-link` bridge mirrors
//! topics between iceoryx2 and zenoh with the same bytes, so a subscriber does
//! not know or care where its publisher runs.
//!
//! A service's `main` is a few lines ([`node::Node`]): init from the
//! environment the launcher gives it, subscribe, publish, then
//! [`node::Node::run`] over incoming events.
//!
//! Every bus operation fails with a [`BusError`]: one variant per operation
//! (opening a topic, loaning, sending, waiting, ...), carrying the topic and
//! the iceoryx2 error as its source.

pub mod checkpoint;
pub mod clock;
pub mod config;
pub mod error;
pub mod ipc;
pub mod node;
pub mod typed;

pub use error::{BusError, Result};
pub use ipc::{Bus, RawPublisher, RawSample, RawSubscriber};
pub use node::{Event, Flow, Node};
pub use typed::{FramePublisher, FrameSample, FrameSubscriber, Publisher, Subscriber};
pub use vnav_schemas as schemas;
