//! Typed ports on top of the byte transport: messages are bincode in an
//! envelope, frames a fixed header with pixels written in place.
//!
//! A message that does not decode, or carries another schema or version, is
//! dropped: one log line (rate limited) and a counter that the node's health
//! heartbeat reports. It never reaches the service and never crashes it.

use std::cell::RefCell;
use std::marker::PhantomData;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use vnav_schemas::frame::{FrameHeader, PIXEL_OFFSET, decode_frame, write_frame_prefix};
use vnav_schemas::{DecodeError, Envelope, Frame, Message, Topic};

use crate::clock::{LogLimiter, monotonic_ns};
use crate::error::Result;
use crate::ipc::{Bus, RawPublisher, RawSample, RawSubscriber};

/// Counts messages dropped because they did not decode.
pub type DropCounter = Arc<AtomicU64>;

pub struct Publisher<M: Message> {
    raw: RawPublisher,
    _m: PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> {
    pub fn new(bus: &Bus, topic: &Topic<M>) -> Result<Self> {
        Ok(Publisher { raw: bus.raw_publisher(&topic.spec)?, _m: PhantomData })
    }

    pub fn publish(&self, msg: &M) -> Result<()> {
        self.raw.publish_bytes(&vnav_schemas::encode(msg, monotonic_ns()))
    }

    pub fn raw(&self) -> &RawPublisher {
        &self.raw
    }
}

/// Shared by typed subscribers: logs a bad message once in a while, counts all.
struct DropLog {
    topic: String,
    limiter: RefCell<LogLimiter>,
    counter: DropCounter,
}

impl DropLog {
    fn new(topic: &str, counter: DropCounter) -> Self {
        DropLog { topic: topic.to_string(), limiter: RefCell::new(LogLimiter::new(Duration::from_secs(5))), counter }
    }

    fn drop_message(&self, err: &DecodeError) {
        let total = self.counter.fetch_add(1, Ordering::Relaxed) + 1;
        if let Some(suppressed) = self.limiter.borrow_mut().allow() {
            tracing::warn!(topic = %self.topic, dropped_total = total, suppressed, "dropped a message: {err}");
        }
    }
}

pub struct Subscriber<M: Message> {
    raw: RawSubscriber,
    drops: DropLog,
    _m: PhantomData<fn() -> M>,
}

impl<M: Message> Subscriber<M> {
    pub fn new(bus: &Bus, topic: &Topic<M>, counter: DropCounter) -> Result<Self> {
        Ok(Subscriber { raw: bus.raw_subscriber(&topic.spec)?, drops: DropLog::new(topic.name(), counter), _m: PhantomData })
    }

    /// The next message that decodes, skipping (and counting) those that don't.
    pub fn recv(&self) -> Result<Option<M>> {
        Ok(self.recv_with_envelope()?.map(|(_, m)| m))
    }

    /// As [`Subscriber::recv`], with the envelope (for latency: `sent_ns`).
    pub fn recv_with_envelope(&self) -> Result<Option<(Envelope, M)>> {
        while let Some(sample) = self.raw.try_recv()? {
            match vnav_schemas::decode::<M>(&sample) {
                Ok(v) => return Ok(Some(v)),
                Err(e) => self.drops.drop_message(&e),
            }
        }
        Ok(None)
    }

    /// Drains the buffer and keeps the newest message (state topics).
    pub fn latest(&self) -> Result<Option<M>> {
        let mut last = None;
        while let Some(m) = self.recv()? {
            last = Some(m);
        }
        Ok(last)
    }

    pub fn raw(&self) -> &RawSubscriber {
        &self.raw
    }
}

/// Publishes camera frames, written in place in shared memory.
pub struct FramePublisher {
    raw: RawPublisher,
}

impl FramePublisher {
    pub fn new(bus: &Bus, topic: &Topic<Frame>) -> Result<Self> {
        Ok(FramePublisher { raw: bus.raw_publisher(&topic.spec)? })
    }

    /// A frame publisher on a given raw publisher (e.g. a blocking one).
    pub fn from_raw(raw: RawPublisher) -> Self {
        FramePublisher { raw }
    }

    /// Loans a sample for `header` (its `data_len` bytes of pixels), lets
    /// `fill` write the pixels straight into shared memory, stamps the
    /// envelope after `fill` returns, and sends.
    pub fn publish(&self, header: &FrameHeader, fill: impl FnOnce(&mut [u8])) -> Result<()> {
        let len = PIXEL_OFFSET + header.data_len as usize;
        self.raw.publish_in_place(len, |buf| {
            fill(&mut buf[PIXEL_OFFSET..]);
            write_frame_prefix(buf, header, monotonic_ns());
        })
    }

    pub fn raw(&self) -> &RawPublisher {
        &self.raw
    }
}

/// A received frame: header and pixels borrowed from shared memory.
pub struct FrameSample {
    sample: RawSample,
    envelope: Envelope,
    header: FrameHeader,
}

impl FrameSample {
    pub fn header(&self) -> &FrameHeader {
        &self.header
    }

    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }

    /// The pixels, in shared memory (zero-copy).
    pub fn pixels(&self) -> &[u8] {
        &self.sample[PIXEL_OFFSET..PIXEL_OFFSET + self.header.data_len as usize]
    }
}

pub struct FrameSubscriber {
    raw: RawSubscriber,
    drops: DropLog,
}

impl FrameSubscriber {
    pub fn new(bus: &Bus, topic: &Topic<Frame>, counter: DropCounter) -> Result<Self> {
        Ok(FrameSubscriber { raw: bus.raw_subscriber(&topic.spec)?, drops: DropLog::new(topic.name(), counter) })
    }

    /// The next valid frame; corrupt ones are dropped and counted.
    pub fn recv(&self) -> Result<Option<FrameSample>> {
        while let Some(sample) = self.raw.try_recv()? {
            let parsed = decode_frame(&sample).map(|(e, h, _)| (e, h));
            match parsed {
                Ok((envelope, header)) => return Ok(Some(FrameSample { sample, envelope, header })),
                Err(e) => self.drops.drop_message(&e),
            }
        }
        Ok(None)
    }

    /// Drains the buffer and keeps only the newest frame: a consumer that
    /// fell behind skips to the present instead of working through the past.
    pub fn latest(&self) -> Result<Option<FrameSample>> {
        let mut last = None;
        while let Some(f) = self.recv()? {
            last = Some(f);
        }
        Ok(last)
    }

    pub fn raw(&self) -> &RawSubscriber {
        &self.raw
    }
}
