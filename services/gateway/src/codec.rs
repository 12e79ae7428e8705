//! MAVLink framing: bytes → messages with every rejected byte counted, and messages → signed or
//! unsigned MAVLink 2 frames.
//!
//! The decoder is our own (over the `mavlink` crate's CRC, dialect and signature code) so that
//! it can say *why* a frame was dropped and never stalls on garbage:
//! * a frame candidate starts at STX 0xFD (MAVLink 2) or 0xFE (MAVLink 1);
//! * its CRC (X.25 over the frame after STX plus the message's CRC_EXTRA) must match, else it
//!   is `malformed` and the decoder resynchronises one byte further (a stray STX in garbage must
//!   not swallow the valid frames behind it);
//! * a message id the ardupilotmega dialect (a superset of common) does not know cannot be CRC
//!   checked: `unknown_id`, skipped by one byte as well;
//! * a payload that does not decode (an enum value outside the dialect) is `malformed`;
//! * bytes before a STX that belong to no frame count as one `malformed` per run;
//! * with signing on, a MAVLink 2 frame with a bad signature or an old timestamp is
//!   `bad_signature`, an unsigned one (or MAVLink 1) `unsigned` unless unsigned frames are allowed.
//!
//! Datagram transports (UDP) decode each datagram on its own ([`Decoder::push_datagram`]): a
//! truncated frame at the end of a datagram is malformed, not kept for the next one. Stream
//! transports (TCP, serial) keep a partial frame until more bytes come ([`Decoder::push_stream`]).

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig, SigningData};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;
const SIGNATURE_LEN: usize = 13;
const V2_HEADER: usize = 10; // STX + 9
const V1_HEADER: usize = 6; // STX + 5
const MAX_FRAME: usize = mavlink::consts::MAX_FRAME_SIZE;

/// Why bytes were dropped (cumulative).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeStats {
    pub frames: u64,
    pub malformed: u64,
    pub unknown_id: u64,
    pub bad_signature: u64,
    pub unsigned: u64,
}

impl DecodeStats {
    /// Everything rejected (what `LinkStatus::packets_malformed` reports).
    pub fn rejected(&self) -> u64 {
        self.malformed + self.unknown_id + self.bad_signature + self.unsigned
    }
}

/// A decoded message with the header it came with.
pub type Received = (MavHeader, MavMessage);

pub struct Decoder {
    buf: Vec<u8>,
    signing: Option<SigningData>,
    allow_unsigned: bool,
    stats: DecodeStats,
    /// Inside a run of junk bytes already counted.
    in_junk: bool,
}

enum Step {
    /// A frame of this many bytes, decoded or rejected.
    Frame(usize, Option<Box<Received>>),
    /// Not a frame at this STX: skip one byte.
    Skip,
    /// Not enough bytes yet.
    NeedMore,
}

impl Decoder {
    /// `signing`: the key and whether unsigned frames are accepted.
    pub fn new(signing: Option<([u8; 32], bool)>) -> Self {
        Decoder {
            buf: Vec::with_capacity(4096),
            signing: signing.map(|(key, allow)| SigningData::from_config(SigningConfig::new(key, 0, false, allow))),
            allow_unsigned: signing.is_none_or(|(_, allow)| allow),
            stats: DecodeStats::default(),
            in_junk: false,
        }
    }

    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Decodes one datagram completely.
    pub fn push_datagram(&mut self, bytes: &[u8]) -> Vec<Received> {
        self.buf.clear();
        self.in_junk = false;
        self.buf.extend_from_slice(bytes);
        let out = self.drain(true);
        if !self.buf.is_empty() {
            // A truncated frame (or a STX too near the end) that can never complete.
            if !self.in_junk {
                self.stats.malformed += 1;
            }
            self.buf.clear();
        }
        out
    }

    /// Appends stream bytes; returns every frame now complete.
    pub fn push_stream(&mut self, bytes: &[u8]) -> Vec<Received> {
        self.buf.extend_from_slice(bytes);
        self.drain(false)
    }

    /// `datagram`: the buffer is all there will be, so a candidate that would need more bytes
    /// is junk, and the frames behind it are still looked for (else a stray STX whose length
    /// byte points past the end would hide every frame after it).
    fn drain(&mut self, datagram: bool) -> Vec<Received> {
        let mut out = Vec::new();
        let mut pos = 0usize;
        while pos < self.buf.len() {
            let b = self.buf[pos];
            if b != STX_V1 && b != STX_V2 {
                if !self.in_junk {
                    self.stats.malformed += 1;
                    self.in_junk = true;
                }
                pos += 1;
                continue;
            }
            match self.try_frame(pos) {
                Step::Frame(n, m) => {
                    self.in_junk = false;
                    pos += n;
                    if let Some(m) = m {
                        self.stats.frames += 1;
                        out.push(*m);
                    }
                }
                Step::Skip => {
                    // The STX was junk: what follows is part of the same junk run.
                    self.in_junk = true;
                    pos += 1;
                }
                Step::NeedMore if datagram => {
                    if !self.in_junk {
                        self.stats.malformed += 1;
                        self.in_junk = true;
                    }
                    pos += 1;
                }
                Step::NeedMore => break,
            }
        }
        self.buf.drain(..pos);
        out
    }

    fn try_frame(&mut self, at: usize) -> Step {
        let b = &self.buf[at..];
        let v2 = b[0] == STX_V2;
        let header = if v2 { V2_HEADER } else { V1_HEADER };
        if b.len() < header {
            return Step::NeedMore;
        }
        let len = b[1] as usize;
        let signed = v2 && b[2] & IFLAG_SIGNED != 0;
        if v2 && b[2] & !IFLAG_SIGNED != 0 {
            // Unknown incompatibility flags (the `mavlink` crate's 32-bit system id extension
            // included): MAVLink 2 says drop the frame.
            self.stats.malformed += 1;
            return Step::Skip;
        }
        let total = header + len + 2 + if signed { SIGNATURE_LEN } else { 0 };
        if b.len() < total {
            return Step::NeedMore;
        }
        let (sys, comp, seq, msgid) = if v2 {
            (b[5], b[6], b[4], u32::from_le_bytes([b[7], b[8], b[9], 0]))
        } else {
            (b[3], b[4], b[2], b[5] as u32)
        };
        if MavMessage::default_message_from_id(msgid).is_none() {
            self.stats.unknown_id += 1;
            return Step::Skip;
        }
        let crc_at = header + len;
        let crc = u16::from_le_bytes([b[crc_at], b[crc_at + 1]]);
        if mavlink::calculate_crc(&b[1..crc_at], MavMessage::extra_crc(msgid)) != crc {
            self.stats.malformed += 1;
            return Step::Skip;
        }
        // From here on the frame is a real frame: a rejection skips all of it.
        if let Some(sd) = &self.signing {
            if signed {
                let mut raw = [0u8; MAX_FRAME];
                raw[..total].copy_from_slice(&b[..total]);
                if !sd.verify_signature(&MAVLinkV2MessageRaw::from_bytes_unparsed(raw)) {
                    self.stats.bad_signature += 1;
                    return Step::Frame(total, None);
                }
            } else if !self.allow_unsigned {
                self.stats.unsigned += 1;
                return Step::Frame(total, None);
            }
        }
        let version = if v2 { MavlinkVersion::V2 } else { MavlinkVersion::V1 };
        match MavMessage::parse(version, msgid, &b[header..crc_at]) {
            Ok(m) => Step::Frame(total, Some(Box::new((MavHeader { system_id: sys as u32, component_id: comp, sequence: seq }, m)))),
            Err(_) => {
                self.stats.malformed += 1;
                Step::Frame(total, None)
            }
        }
    }
}

/// Encodes outgoing messages as MAVLink 2, signed when a key is set.
pub struct Encoder {
    header: MavHeader,
    signing: Option<SigningData>,
}

impl Encoder {
    pub fn new(system_id: u8, component_id: u8, signing: Option<([u8; 32], u8)>) -> Self {
        Encoder {
            header: MavHeader { system_id: system_id as u32, component_id, sequence: 0 },
            signing: signing.map(|(key, link)| SigningData::from_config(SigningConfig::new(key, link, true, false))),
        }
    }

    pub fn encode(&mut self, msg: &MavMessage) -> Vec<u8> {
        let mut buf = Vec::with_capacity(MAX_FRAME);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg_signed(&mut buf, self.header, msg, self.signing.as_ref());
        self.header.sequence = self.header.sequence.wrapping_add(1);
        buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{self as apm, MavAutopilot, MavModeFlag, MavState, MavType};

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 6 << 16,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    #[test]
    fn frames_round_trip_and_garbage_is_counted_not_fatal() {
        let mut enc = Encoder::new(1, 1, None);
        let f = enc.encode(&hb());
        let mut bytes = b"\x00\x01garbage".to_vec();
        bytes.extend_from_slice(&f);
        let mut corrupt = f.clone();
        *corrupt.last_mut().unwrap() ^= 0x5A;
        bytes.extend_from_slice(&corrupt);
        bytes.extend_from_slice(&f);
        let mut d = Decoder::new(None);
        let got = d.push_datagram(&bytes);
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].0.system_id, 1);
        assert_eq!(got[0].1, hb());
        let s = d.stats();
        // One junk run before the first frame, one bad CRC; the junk after the corrupt STX is
        // the same run.
        assert!(s.malformed >= 2, "{s:?}");
        assert_eq!(s.frames, 2);
    }

    #[test]
    fn a_stream_keeps_partial_frames() {
        let mut enc = Encoder::new(1, 1, None);
        let f = enc.encode(&hb());
        let mut d = Decoder::new(None);
        assert!(d.push_stream(&f[..7]).is_empty());
        let got = d.push_stream(&f[7..]);
        assert_eq!(got.len(), 1);
        assert_eq!(d.stats().rejected(), 0);
        // A datagram cut short is malformed.
        let mut d = Decoder::new(None);
        assert!(d.push_datagram(&f[..f.len() - 1]).is_empty());
        assert_eq!(d.stats().malformed, 1);
    }

    #[test]
    fn unknown_message_ids_are_counted() {
        let mut enc = Encoder::new(1, 1, None);
        let mut f = enc.encode(&hb());
        // msgid 0x00ABCD is in no dialect.
        f[7] = 0xCD;
        f[8] = 0xAB;
        let mut d = Decoder::new(None);
        assert!(d.push_datagram(&f).is_empty());
        assert_eq!(d.stats().unknown_id, 1);
    }

    #[test]
    fn signing_accepts_the_right_key_only() {
        let key = [7u8; 32];
        let mut signed = Encoder::new(1, 1, Some((key, 0)));
        let f = signed.encode(&hb());
        assert_eq!(f[2] & IFLAG_SIGNED, IFLAG_SIGNED);
        assert_eq!(f.len(), V2_HEADER + 9 + 2 + SIGNATURE_LEN);
        let mut ok = Decoder::new(Some((key, false)));
        assert_eq!(ok.push_datagram(&f).len(), 1);
        // Replaying the same frame: its timestamp is not newer.
        assert!(ok.push_datagram(&f).is_empty());
        assert_eq!(ok.stats().bad_signature, 1);
        let mut wrong = Decoder::new(Some(([8u8; 32], false)));
        assert!(wrong.push_datagram(&f).is_empty());
        assert_eq!(wrong.stats().bad_signature, 1);
        let unsigned = Encoder::new(1, 1, None).encode(&hb());
        assert!(ok.push_datagram(&unsigned).is_empty());
        assert_eq!(ok.stats().unsigned, 1);
        let mut lenient = Decoder::new(Some((key, true)));
        assert_eq!(lenient.push_datagram(&unsigned).len(), 1);
    }

    #[test]
    fn signing_keys_parse_from_raw_or_hex() {
        // The gateway reads its key with `vnav_common::signing`; its errors become GatewayError's.
        use vnav_common::signing::parse;
        assert_eq!(parse(&[3u8; 32]).unwrap(), [3u8; 32]);
        let hex = "0a".repeat(32) + "\n";
        assert_eq!(parse(hex.as_bytes()).unwrap(), [10u8; 32]);
        assert!(parse(b"short").is_err());
        assert!(parse("zz".repeat(32).as_bytes()).is_err());
        let e = crate::GatewayError::from(parse(b"short").unwrap_err());
        assert!(matches!(e, crate::GatewayError::SigningKey(vnav_common::signing::SigningKeyError::Length)));
        assert_eq!(e.to_string(), "signing key: expected 32 raw bytes or 64 hex digits");
    }
}
