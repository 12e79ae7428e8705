//! The envelope: 24 bytes in front of every message on every transport.
//!
//! The same bytes travel through iceoryx2 shared memory, over zenoh and into
//! MCAP recordings, so a recording can be replayed into either transport and
//! a bridge never re-encodes a message. The envelope names the schema (a hash
//! of its name) and its version, so a subscriber can refuse a message of the
//! wrong schema before it tries to decode it.
//!
//! Layout (little endian):
//! | offset | size | field                                   |
//! |--------|------|-----------------------------------------|
//! | 0      | 4    | magic `b"VNAV"`                         |
//! | 4      | 4    | schema id (FNV-1a of the schema name)   |
//! | 8      | 2    | schema version                          |
//! | 10     | 2    | payload kind ([`PayloadKind`])          |
//! | 12     | 4    | payload length in bytes                 |
//! | 16     | 8    | sent_ns: monotonic clock at publication |

use crate::DecodeError;

pub const MAGIC: [u8; 4] = *b"VNAV";
pub const ENVELOPE_LEN: usize = 24;

/// How the payload after the envelope is encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u16)]
pub enum PayloadKind {
    /// bincode 2 (serde, standard config) of the message struct.
    Bincode = 0,
    /// A [`crate::frame::FrameHeader`] followed by the pixels in place.
    Frame = 1,
}

impl PayloadKind {
    fn from_u16(v: u16) -> Option<Self> {
        match v {
            0 => Some(Self::Bincode),
            1 => Some(Self::Frame),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Envelope {
    pub schema_id: u32,
    pub version: u16,
    pub kind: PayloadKind,
    pub payload_len: u32,
    pub sent_ns: u64,
}

impl Envelope {
    pub fn write(&self, out: &mut [u8]) {
        out[0..4].copy_from_slice(&MAGIC);
        out[4..8].copy_from_slice(&self.schema_id.to_le_bytes());
        out[8..10].copy_from_slice(&self.version.to_le_bytes());
        out[10..12].copy_from_slice(&(self.kind as u16).to_le_bytes());
        out[12..16].copy_from_slice(&self.payload_len.to_le_bytes());
        out[16..24].copy_from_slice(&self.sent_ns.to_le_bytes());
    }

    pub fn to_bytes(&self) -> [u8; ENVELOPE_LEN] {
        let mut b = [0u8; ENVELOPE_LEN];
        self.write(&mut b);
        b
    }

    /// Parses the envelope and returns it with its payload. Checks the magic,
    /// the payload kind and that the buffer holds the whole payload; it does
    /// not check the schema (see [`Envelope::expect`]).
    pub fn parse(bytes: &[u8]) -> Result<(Envelope, &[u8]), DecodeError> {
        if bytes.len() < ENVELOPE_LEN {
            return Err(DecodeError::Truncated { need: ENVELOPE_LEN, got: bytes.len() });
        }
        if bytes[0..4] != MAGIC {
            return Err(DecodeError::BadMagic);
        }
        let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
        let u16_at = |o: usize| u16::from_le_bytes(bytes[o..o + 2].try_into().unwrap());
        let kind_raw = u16_at(10);
        let kind = PayloadKind::from_u16(kind_raw).ok_or(DecodeError::BadKind(kind_raw))?;
        let env = Envelope {
            schema_id: u32_at(4),
            version: u16_at(8),
            kind,
            payload_len: u32_at(12),
            sent_ns: u64::from_le_bytes(bytes[16..24].try_into().unwrap()),
        };
        let end = ENVELOPE_LEN + env.payload_len as usize;
        if bytes.len() < end {
            return Err(DecodeError::Truncated { need: end, got: bytes.len() });
        }
        Ok((env, &bytes[ENVELOPE_LEN..end]))
    }

    /// Checks that this envelope carries `schema` at `version`.
    pub fn expect(&self, schema: &'static str, version: u16) -> Result<(), DecodeError> {
        if self.schema_id != schema_id(schema) {
            return Err(DecodeError::WrongSchema { expected: schema, got_id: self.schema_id });
        }
        if self.version != version {
            return Err(DecodeError::WrongVersion { schema, expected: version, got: self.version });
        }
        Ok(())
    }
}

/// FNV-1a, 32 bit: stable across builds and languages, enough to tell a
/// dozen schema names apart (a collision is caught by a unit test).
pub const fn schema_id(name: &str) -> u32 {
    let b = name.as_bytes();
    let mut h: u32 = 0x811c_9dc5;
    let mut i = 0;
    while i < b.len() {
        h ^= b[i] as u32;
        h = h.wrapping_mul(0x0100_0193);
        i += 1;
    }
    h
}
