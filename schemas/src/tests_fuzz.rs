//! Fuzzing of every decoder: the envelope, the frame header and every
//! message's `decode`, on arbitrary bytes and on valid encodings mutated and truncated.
//! Property: no panic, and an `Ok` is a faithful decode (re-encoding it gives the same bytes),
//! so garbage can only ever come out as an error. Case counts keep each property at well
//! under a second in a debug build; a hang would show as a test that never finishes.

use proptest::prelude::*;

use crate::envelope::MAGIC;
use crate::frame::*;
use crate::*;

/// Cases per property: enough to reach every branch of the decoders, small for CI.
const CASES: u32 = 256;

/// CI runs a fixed, deterministic set of cases (`CASES`, a fixed seed): a failure is
/// reproducible and a rare chance hit cannot make CI flaky. A longer fuzzing run:
/// `PROPTEST_CASES=100000 PROPTEST_RNG_SEED=<n> cargo test -p <crate> fuzz`.
fn config() -> ProptestConfig {
    let env = ProptestConfig::default(); // reads PROPTEST_CASES / PROPTEST_RNG_SEED
    let set = |var: &str| std::env::var_os(var).is_some();
    ProptestConfig {
        cases: if set("PROPTEST_CASES") { env.cases } else { CASES },
        rng_seed: if set("PROPTEST_RNG_SEED") { env.rng_seed } else { proptest::test_runner::RngSeed::Fixed(0x5eed_5c4e) },
        // No persistence file next to the sources: a failure prints its minimal input instead.
        failure_persistence: None,
        ..env
    }
}

/// Field values for the sample messages: text, a float, a count and a flag.
#[derive(Clone, Debug)]
struct Fill {
    text: String,
    x: f64,
    n: u64,
    len: usize,
    flag: bool,
}

fn fill() -> impl Strategy<Value = Fill> {
    (".{0,12}", any::<f64>(), any::<u64>(), 0usize..6, any::<bool>()).prop_map(|(text, x, n, len, flag)| Fill { text, x, n, len, flag })
}

/// One encoding of each message of the workspace, filled from `f`, with a decoder check that
/// asserts the property above for that schema.
type Check = fn(&[u8]);

fn samples(f: &Fill) -> Vec<(&'static str, Vec<u8>, Check)> {
    let stamp = Stamp { seq: f.n, stamp_ns: f.n.rotate_left(7) };
    let some = |v: f64| f.flag.then_some(v);
    let euler = Euler { roll: f.x, pitch: -f.x, yaw: 0.5 };
    let wp = Waypoint { x: f.x, y: 1.0, z: -1.5, yaw: f.x };
    let px: Vec<Pixel> = (0..f.len).map(|i| [i as f32, f.x as f32]).collect();
    vec![
        (
            "VehicleState",
            encode(
                &VehicleState {
                    stamp,
                    attitude: euler,
                    altitude_sonar_m: some(f.x),
                    local_position: f.flag.then_some([f.x; 3]),
                    armed: f.flag,
                    mode: if f.flag { FlightMode::Other(f.n as u32) } else { FlightMode::Offboard },
                    autopilot: Autopilot::Px4,
                    link: LinkStatus { connected: f.flag, last_heartbeat_age_ms: 3, packets_received: f.n, packets_malformed: 1 },
                    ..Default::default()
                },
                f.n,
            ),
            check::<VehicleState>,
        ),
        (
            "VoPose",
            encode(&VoPose { stamp, frame_seq: f.n, position: [f.x; 3], attitude: euler, status: VoStatus::Degraded, ..Default::default() }, f.n),
            check::<VoPose>,
        ),
        (
            "ObstacleState",
            encode(&ObstacleState { stamp, detected: f.flag, hull_previous: px.clone(), hull_current: px, ratio_c: f.x, ..Default::default() }, f.n),
            check::<ObstacleState>,
        ),
        (
            "PlannerPath",
            encode(&PlannerPath { stamp, path_id: f.n, waypoints: vec![wp; f.len], planner: f.text.clone(), ..Default::default() }, f.n),
            check::<PlannerPath>,
        ),
        (
            "ControllerCommand",
            encode(&ControllerCommand { stamp, nav: Nav { roll: f.x, ..Default::default() }, mode: ControlMode::Avoid, ..Default::default() }, f.n),
            check::<ControllerCommand>,
        ),
        (
            "MissionPlan",
            encode(
                &MissionPlan {
                    stamp,
                    mission_id: f.n,
                    map: f.flag.then(|| MapRef { yaml_path: f.text.clone() }),
                    start: f.flag.then_some(wp),
                    goal: Some(wp),
                    waypoints: vec![wp; f.len],
                    altitude_m: f.x,
                },
                f.n,
            ),
            check::<MissionPlan>,
        ),
        ("MissionCommand", encode(&MissionCommand { stamp, mission_id: f.n, action: MissionAction::Abort }, f.n), check::<MissionCommand>),
        (
            "Health",
            encode(
                &Health { stamp, service: f.text.clone(), last_error: f.flag.then(|| f.text.clone()), state: ServiceState::Degraded, ..Default::default() },
                f.n,
            ),
            check::<Health>,
        ),
        ("SimTruth", encode(&SimTruth { stamp, position: [f.x; 3], attitude: euler, ..Default::default() }, f.n), check::<SimTruth>),
        ("Blob", encode(&Blob { stamp, data: f.text.as_bytes().to_vec() }, f.n), check::<Blob>),
        (
            "Frame",
            encode_frame(&FrameHeader::raw(f.n, f.n, CameraId::Front, PixelFormat::Bgr8, f.len as u32, 2), &vec![7u8; f.len * 6], f.n),
            check_frame,
        ),
    ]
}

/// `decode::<M>` never panics; an `Ok` re-encodes to exactly the bytes it came from (the
/// envelope's payload; what follows it is not part of the message). `describe` agrees.
fn check<M: Message + std::fmt::Debug>(bytes: &[u8]) {
    let described = describe(bytes);
    match decode::<M>(bytes) {
        Ok((env, m)) => {
            let used = ENVELOPE_LEN + env.payload_len as usize;
            assert_eq!(encode(&m, env.sent_ns), bytes[..used], "{m:?} decoded from bytes it does not encode to");
            assert!(described.is_ok(), "decode ok but describe {described:?}");
        }
        Err(_) => assert!(
            described.is_err() || Envelope::parse(bytes).is_ok_and(|(e, _)| e.schema_id != envelope::schema_id(M::NAME)),
            "decode failed but describe gave {described:?}"
        ),
    }
}

/// `decode_frame` never panics; an `Ok` holds exactly `data_len` pixels, a raw format's rows
/// fit in them, and the header re-encodes to the bytes it came from.
fn check_frame(bytes: &[u8]) {
    let _ = describe(bytes);
    if let Ok((env, h, px)) = decode_frame(bytes) {
        assert_eq!(px.len(), h.data_len as usize);
        if h.format != PixelFormat::Jpeg {
            assert!(h.stride as u64 * h.height as u64 <= px.len() as u64);
            assert!(h.width as u64 * h.format.bytes_per_pixel() as u64 <= h.stride as u64 || h.height == 0);
        }
        let mut again = [0u8; FRAME_HEADER_LEN];
        h.write(&mut again);
        assert_eq!(again, bytes[ENVELOPE_LEN..PIXEL_OFFSET]);
        assert!(env.payload_len as usize >= FRAME_HEADER_LEN + px.len());
    }
}

/// Every decoder of the workspace on the same bytes.
fn check_all(bytes: &[u8]) {
    for (_, _, check) in samples(&Fill { text: String::new(), x: 0.0, n: 0, len: 0, flag: false }) {
        check(bytes);
    }
}

/// A valid envelope of `schema` (so the bytes get past the schema check) over arbitrary payload.
fn enveloped(schema: &str, kind: PayloadKind, payload: &[u8]) -> Vec<u8> {
    let version = ALL_SCHEMAS.iter().find(|(n, _)| *n == schema).map(|s| s.1).unwrap();
    let env = Envelope { schema_id: envelope::schema_id(schema), version, kind, payload_len: payload.len() as u32, sent_ns: 1 };
    let mut b = env.to_bytes().to_vec();
    b.extend_from_slice(payload);
    b
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn envelope_parse_of_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..64)) {
        match Envelope::parse(&bytes) {
            Ok((env, payload)) => {
                prop_assert_eq!(&bytes[..4], &MAGIC[..]);
                prop_assert_eq!(payload.len(), env.payload_len as usize);
                prop_assert_eq!(&env.to_bytes()[..], &bytes[..ENVELOPE_LEN]);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn every_decoder_on_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        check_all(&bytes);
    }

    #[test]
    fn every_decoder_on_arbitrary_bytes_behind_a_valid_magic(tail in prop::collection::vec(any::<u8>(), 0..200)) {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&tail);
        check_all(&b);
    }

    /// A right envelope, arbitrary payload: what reaches bincode and the frame header parser.
    #[test]
    fn every_decoder_on_arbitrary_payloads(
        which in 0..ALL_SCHEMAS.len(),
        frame_kind in any::<bool>(),
        payload in prop::collection::vec(any::<u8>(), 0..300),
    ) {
        let kind = if frame_kind { PayloadKind::Frame } else { PayloadKind::Bincode };
        check_all(&enveloped(ALL_SCHEMAS[which].0, kind, &payload));
    }

    /// Frame headers built from arbitrary fields (sizes that overflow u32 products included).
    #[test]
    fn frame_headers_with_arbitrary_fields(
        fields in any::<(u64, u16, u16, u32, u32, u32, u32)>(),
        pixels in prop::collection::vec(any::<u8>(), 0..64),
    ) {
        let (seq, camera, format, width, height, stride, data_len) = fields;
        let mut header = [0u8; FRAME_HEADER_LEN];
        header[0..8].copy_from_slice(&seq.to_le_bytes());
        header[16..18].copy_from_slice(&(camera % 3).to_le_bytes());
        header[18..20].copy_from_slice(&(format % 5).to_le_bytes());
        header[20..24].copy_from_slice(&(width % 70).to_le_bytes());
        header[24..28].copy_from_slice(&(height % 70).to_le_bytes());
        header[28..32].copy_from_slice(&(if stride % 2 == 0 { stride % 200 } else { stride }).to_le_bytes());
        header[32..36].copy_from_slice(&(if data_len % 2 == 0 { data_len % 70 } else { data_len }).to_le_bytes());
        let mut payload = header.to_vec();
        payload.extend_from_slice(&pixels);
        check_frame(&enveloped(FRAME_SCHEMA, PayloadKind::Frame, &payload));
        let _ = FrameHeader::parse(&payload);
    }

    /// Every valid encoding cut short anywhere is an error for every decoder.
    #[test]
    fn truncated_valid_encodings_are_errors(f in fill(), cut in any::<prop::sample::Index>()) {
        for (name, bytes, check) in samples(&f) {
            check(&bytes);
            let n = cut.index(bytes.len());
            let short = &bytes[..n];
            check_all(short);
            prop_assert!(Envelope::parse(short).is_err(), "{} cut to {} of {} bytes parsed", name, n, bytes.len());
        }
    }

    /// Valid encodings with bytes overwritten and bits flipped anywhere (the envelope too).
    #[test]
    fn mutated_valid_encodings(
        f in fill(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>(), any::<bool>()), 1..6),
        grow in prop::collection::vec(any::<u8>(), 0..8),
    ) {
        for (_, mut bytes, check) in samples(&f) {
            for (at, value, flip) in &edits {
                let i = at.index(bytes.len());
                if *flip { bytes[i] ^= 1 << (value % 8) } else { bytes[i] = *value }
            }
            bytes.extend_from_slice(&grow);
            check(&bytes);
            check_all(&bytes);
        }
    }
}
