//! One topic over several connections across the link, and each message delivered once.
//!
//! TCP delivers in order: a segment lost on the radio holds every message behind it until it
//! is resent (one round trip and more; Linux's 200 ms retransmission floor when the resend or
//! its acknowledgement is lost too). An export with `paths = 2` is put on two zenoh sessions,
//! each its own TCP/TLS connection, whose segments are lost at other times; the receiving
//! bridge keeps the first copy of each message and drops the later ones.

use std::collections::{HashSet, VecDeque};
use std::hash::{DefaultHasher, Hash, Hasher};

/// How long a message is remembered (ns of the receiver's clock): a copy later than this
/// behind the first is delivered again. A path that stalls this long is a link outage.
pub const REMEMBER_NS: u64 = 5_000_000_000;
/// Most messages remembered per filter (bounds memory on a fast topic).
pub const REMEMBER_MAX: usize = 4096;

/// What identifies one message across paths: its topic, the sender's send time from its
/// envelope, its length and a hash of its first bytes (copies are the same bytes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct Key {
    topic: u64,
    sent_ns: u64,
    len: usize,
    prefix: u64,
}

fn hash_of<T: Hash + ?Sized>(v: &T) -> u64 {
    let mut h = DefaultHasher::new();
    v.hash(&mut h);
    h.finish()
}

/// The receiver's duplicate filter over every topic it imports.
#[derive(Debug, Default)]
pub struct Duplicates {
    seen: HashSet<Key>,
    order: VecDeque<(u64, Key)>,
}

impl Duplicates {
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether this is the first copy of the message `bytes` of `topic` (its envelope sent at
    /// `sent_ns`), received at `now_ns`. A later copy within [`REMEMBER_NS`] is not.
    pub fn first_copy(&mut self, topic: &str, sent_ns: u64, bytes: &[u8], now_ns: u64) -> bool {
        while let Some(&(t, k)) = self.order.front() {
            if now_ns.saturating_sub(t) <= REMEMBER_NS && self.order.len() < REMEMBER_MAX {
                break;
            }
            self.order.pop_front();
            self.seen.remove(&k);
        }
        let key = Key { topic: hash_of(topic), sent_ns, len: bytes.len(), prefix: hash_of(&bytes[..bytes.len().min(256)]) };
        if !self.seen.insert(key) {
            return false;
        }
        self.order.push_back((now_ns, key));
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_second_copy_is_dropped_and_distinct_messages_pass() {
        let mut d = Duplicates::new();
        assert!(d.first_copy("controller/command", 10, b"abc", 0));
        assert!(!d.first_copy("controller/command", 10, b"abc", 1_000));
        // Another send time, another topic, other bytes: other messages.
        assert!(d.first_copy("controller/command", 11, b"abc", 2_000));
        assert!(d.first_copy("vo/pose", 10, b"abc", 3_000));
        assert!(d.first_copy("controller/command", 10, b"abd", 4_000));
    }

    #[test]
    fn a_copy_later_than_the_memory_passes_again_and_memory_stays_bounded() {
        let mut d = Duplicates::new();
        assert!(d.first_copy("t", 1, b"x", 0));
        assert!(!d.first_copy("t", 1, b"x", REMEMBER_NS));
        assert!(d.first_copy("t", 1, b"x", REMEMBER_NS + 1));
        for i in 0..(2 * REMEMBER_MAX as u64) {
            d.first_copy("t", 100 + i, b"y", REMEMBER_NS + 2);
        }
        assert!(d.seen.len() <= REMEMBER_MAX && d.order.len() <= REMEMBER_MAX);
    }
}
