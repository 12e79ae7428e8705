//! Fuzzing of the gateway's MAVLink input: the bytes that come from the
//! autopilot through [`Decoder`] into [`Gateway::on_mavlink`]. Arbitrary bytes, valid frames
//! with flipped bits, truncated, from foreign systems, with bad signatures: no panic, nothing
//! wrong gets through, and every rejection is counted. Case counts keep each property well
//! under a few seconds in a debug build.

use mavlink::dialects::ardupilotmega::{self as apm, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType};
use mavlink::{MavHeader, MavlinkVersion, Message};
use proptest::prelude::*;

use crate::codec::{Decoder, Encoder};
use crate::config::GatewayConfig;
use crate::gateway::{Gateway, Output};

const CASES: u32 = 200;

/// CI runs a fixed, deterministic set of cases (`CASES`, a fixed seed): a failure is
/// reproducible and a rare chance hit cannot make CI flaky. A longer fuzzing run:
/// `PROPTEST_CASES=100000 PROPTEST_RNG_SEED=<n> cargo test -p <crate> fuzz`.
fn config() -> ProptestConfig {
    let env = ProptestConfig::default(); // reads PROPTEST_CASES / PROPTEST_RNG_SEED
    let set = |var: &str| std::env::var_os(var).is_some();
    ProptestConfig {
        cases: if set("PROPTEST_CASES") { env.cases } else { CASES },
        rng_seed: if set("PROPTEST_RNG_SEED") { env.rng_seed } else { proptest::test_runner::RngSeed::Fixed(0x5eed_3a71) },
        // No persistence file next to the sources: a failure prints its minimal input instead.
        failure_persistence: None,
        ..env
    }
}

fn heartbeat(armed: bool) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: 6 << 16,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: base,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// What an autopilot sends the gateway, with the given values.
fn message(kind: u8, x: f32) -> MavMessage {
    match kind % 5 {
        0 => heartbeat(x > 0.0),
        1 => MavMessage::ATTITUDE(apm::ATTITUDE_DATA { roll: x, pitch: -x, yaw: 0.3, ..Default::default() }),
        2 => MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA { x, y: 2.0, z: -1.0, ..Default::default() }),
        3 => MavMessage::ALTITUDE(apm::ALTITUDE_DATA { altitude_amsl: 488.0 + x, altitude_local: x, ..Default::default() }),
        _ => MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA { voltage_battery: 12_000, ..Default::default() }),
    }
}

fn messages() -> impl Strategy<Value = Vec<MavMessage>> {
    prop::collection::vec((any::<u8>(), -3.0f32..3.0).prop_map(|(k, x)| message(k, x)), 1..6)
}

/// Encodes `msgs` as system 1's frames, each frame on its own (for cutting and flipping).
fn frames(msgs: &[MavMessage], signing: Option<([u8; 32], u8)>) -> Vec<Vec<u8>> {
    let mut enc = Encoder::new(1, 1, signing);
    msgs.iter().map(|m| enc.encode(m)).collect()
}

/// Datagram decoding must account for every datagram: each decoded frame is counted, and a
/// datagram that yields nothing was counted as rejected.
fn push_datagram_checked(d: &mut Decoder, bytes: &[u8]) -> Vec<(MavHeader, MavMessage)> {
    let before = d.stats();
    let out = d.push_datagram(bytes);
    let after = d.stats();
    assert_eq!(after.frames - before.frames, out.len() as u64, "decoded frames are counted");
    if !bytes.is_empty() && out.is_empty() {
        assert!(after.rejected() > before.rejected(), "{} bytes gave nothing and were not counted: {after:?}", bytes.len());
    }
    out
}

/// `sub` appears in `all` in order.
fn is_subsequence(sub: &[MavMessage], all: &[MavMessage]) -> bool {
    let mut it = all.iter();
    sub.iter().all(|m| it.any(|a| a == m))
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn arbitrary_datagrams_are_counted_never_fatal(datagrams in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..300), 1..4)) {
        let mut d = Decoder::new(None);
        for b in &datagrams {
            push_datagram_checked(&mut d, b);
        }
    }

    /// STX bytes are where the decoder has choices to make: garbage rich in them.
    #[test]
    fn stx_rich_garbage_then_valid_frames_still_decode(
        junk in prop::collection::vec(prop_oneof![Just(0xFDu8), Just(0xFE), Just(0x00), Just(0x01), any::<u8>()], 0..120),
        msgs in messages(),
    ) {
        let good = frames(&msgs, None);
        let mut bytes = junk.clone();
        bytes.extend(good.concat());
        let mut d = Decoder::new(None);
        let out: Vec<_> = push_datagram_checked(&mut d, &bytes).into_iter().map(|(_, m)| m).collect();
        prop_assert!(is_subsequence(&msgs, &out), "junk of {} bytes hid valid frames: {} of {} decoded", junk.len(), out.len(), msgs.len());

        // The same as a stream, in arbitrary chunks: nothing lost once enough bytes follow.
        let mut s = Decoder::new(None);
        let mut got = Vec::new();
        for chunk in bytes.chunks(1 + junk.len() % 37) {
            got.extend(s.push_stream(chunk).into_iter().map(|(_, m)| m));
        }
        // A junk STX near the end of the junk may still wait for bytes: flush it with frames
        // longer than the longest frame.
        let flush = frames(&vec![message(4, 0.0); 20], None).concat();
        got.extend(s.push_stream(&flush).into_iter().map(|(_, m)| m));
        prop_assert!(is_subsequence(&msgs, &got), "stream: {} of {} decoded", got.len(), msgs.len());
        prop_assert_eq!(s.stats().frames, got.len() as u64);
    }

    #[test]
    fn a_flipped_bit_drops_that_frame_only(msgs in messages(), which in any::<prop::sample::Index>(), bit in any::<prop::sample::Index>()) {
        let mut fs = frames(&msgs, None);
        let j = which.index(fs.len());
        let b = bit.index(fs[j].len() * 8);
        fs[j][b / 8] ^= 1 << (b % 8);
        let mut d = Decoder::new(None);
        let out: Vec<_> = push_datagram_checked(&mut d, &fs.concat()).into_iter().map(|(_, m)| m).collect();
        let others: Vec<MavMessage> = msgs.iter().enumerate().filter(|(i, _)| *i != j).map(|(_, m)| m.clone()).collect();
        prop_assert!(is_subsequence(&others, &out), "a flip in frame {} (bit {}) lost other frames: {:?}", j, b, d.stats());
        // CRC-16/X.25 catches every single-bit error: the flipped frame is never taken.
        prop_assert_eq!(out.len(), others.len(), "the flipped frame decoded");
        prop_assert!(d.stats().rejected() >= 1);
    }

    #[test]
    fn a_truncated_datagram_keeps_the_whole_frames_before_the_cut(msgs in messages(), cut in any::<prop::sample::Index>()) {
        let fs = frames(&msgs, None);
        let bytes = fs.concat();
        let n = cut.index(bytes.len());
        let mut d = Decoder::new(None);
        let out: Vec<_> = push_datagram_checked(&mut d, &bytes[..n]).into_iter().map(|(_, m)| m).collect();
        let mut whole = 0;
        let mut end = 0;
        for f in &fs {
            if end + f.len() > n {
                break;
            }
            end += f.len();
            whole += 1;
        }
        prop_assert_eq!(&out[..], &msgs[..whole]);
        if n > end {
            prop_assert!(d.stats().malformed >= 1, "a cut frame is malformed");
        }
    }

    #[test]
    fn bad_signatures_are_counted_and_dropped(
        msgs in messages(),
        bad in prop::collection::vec(any::<bool>(), 1..6),
        how in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 1..6),
    ) {
        let key = [0x5Au8; 32];
        let mut good = Encoder::new(1, 1, Some((key, 0)));
        let mut wrong_key = Encoder::new(1, 1, Some(([0xA5u8; 32], 0)));
        let mut unsigned = Encoder::new(1, 1, None);
        let mut d = Decoder::new(Some((key, false)));
        let (mut expected, mut rejected) = (Vec::new(), 0u64);
        let mut datagram = Vec::new();
        for (i, m) in msgs.iter().enumerate() {
            let (h, bit) = how[i % how.len()];
            if bad[i % bad.len()] {
                rejected += 1;
                datagram.extend(match bit % 3 {
                    0 => wrong_key.encode(m),
                    1 => unsigned.encode(m),
                    _ => {
                        // A flipped bit in the 13-byte signature block (link id, timestamp, signature).
                        let mut f = good.encode(m);
                        let at = f.len() - 13 + h.index(13);
                        f[at] ^= 1 << bit;
                        f
                    }
                });
            } else {
                expected.push(m.clone());
                datagram.extend(good.encode(m));
            }
        }
        let out: Vec<_> = push_datagram_checked(&mut d, &datagram).into_iter().map(|(_, m)| m).collect();
        prop_assert_eq!(out, expected);
        let s = d.stats();
        prop_assert_eq!(s.bad_signature + s.unsigned, rejected, "{:?}", s);
    }

    /// Once the gateway has its autopilot (system 1), nothing from another system changes what
    /// it knows of the vehicle: counted as foreign, ignored. The frames go through the decoder,
    /// as from the socket.
    #[test]
    fn foreign_systems_are_counted_and_ignored(
        foreign in prop::collection::vec((2u8..=255, any::<u8>(), -3.0f32..3.0), 1..12),
    ) {
        let mut gw = Gateway::new(GatewayConfig::default(), 0).unwrap();
        let mut d = Decoder::new(None);
        let mut out = Output::default();
        let mut own = Encoder::new(1, 1, None);
        for (h, m) in d.push_datagram(&own.encode(&heartbeat(false))) {
            gw.on_mavlink(1, &h, &m, &mut out);
        }
        prop_assert!(gw.connected());
        let before = gw.vehicle_state(2);
        let base = gw.stats().foreign;
        let mut now = 10;
        for (sys, kind, x) in &foreign {
            let mut enc = Encoder::new(*sys, 1, None);
            for (h, m) in d.push_datagram(&enc.encode(&message(*kind, *x + 0.5))) {
                prop_assert_eq!(h.system_id, *sys as u32);
                now += 1_000_000;
                gw.on_mavlink(now, &h, &m, &mut out);
                gw.tick(now, &mut out);
            }
        }
        prop_assert_eq!(gw.stats().foreign - base, foreign.len() as u64);
        let after = gw.vehicle_state(now);
        prop_assert_eq!(after.armed, before.armed);
        prop_assert_eq!(after.attitude, before.attitude);
        prop_assert_eq!(after.local_position, before.local_position);
    }

    /// Any message the dialect can parse, with arbitrary field values (NaN, infinities, enum
    /// values at their edges), from the autopilot itself: the state machine takes it without
    /// a panic and still answers ticks.
    #[test]
    fn arbitrary_field_values_from_the_autopilot(
        input in prop::collection::vec((prop::sample::select(vec![0u32, 1, 30, 32, 33, 77, 105, 132, 141, 245, 253, 11, 24, 74]),
                                        prop::collection::vec(any::<u8>(), 0..64)), 1..20),
    ) {
        let mut gw = Gateway::new(GatewayConfig::default(), 0).unwrap();
        let mut out = Output::default();
        let own = MavHeader { system_id: 1, component_id: 1, sequence: 0 };
        gw.on_mavlink(1, &own, &heartbeat(false), &mut out);
        let mut now = 1;
        for (id, payload) in &input {
            now += 3_000_000;
            if let Ok(m) = MavMessage::parse(MavlinkVersion::V2, *id, payload) {
                gw.on_mavlink(now, &own, &m, &mut out);
            }
            gw.tick(now, &mut out);
            let s = gw.vehicle_state(now);
            prop_assert_eq!(s.link.packets_received, gw.stats().received);
        }
    }
}
