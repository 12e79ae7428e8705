use super::*;
use crate::frame::*;

#[test]
fn schema_ids_are_distinct() {
    let mut ids: Vec<u32> = ALL_SCHEMAS.iter().map(|(n, _)| envelope::schema_id(n)).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), ALL_SCHEMAS.len());
}

#[test]
fn message_round_trip() {
    let pose = VoPose {
        stamp: Stamp { seq: 7, stamp_ns: 123 },
        frame_seq: 6,
        position: [1.0, -2.0, -3.5],
        attitude: Euler { roll: 0.1, pitch: -0.2, yaw: 3.0 },
        velocity: [0.5, 0.0, 0.1],
        quality: VoQuality { matches: 100, inliers: 80, reprojection_error_px: 0.7 },
        status: VoStatus::Degraded,
        processing_ms: 8.5,
    };
    let bytes = encode(&pose, 999);
    let (env, back) = decode::<VoPose>(&bytes).unwrap();
    assert_eq!(back, pose);
    assert_eq!(env.sent_ns, 999);
    assert_eq!(env.version, 1);
}

#[test]
fn wrong_schema_and_version_are_refused() {
    let bytes = encode(&Health { service: "x".into(), ..Default::default() }, 0);
    match decode::<VoPose>(&bytes) {
        Err(DecodeError::WrongSchema { expected, .. }) => assert_eq!(expected, "vnav.VoPose"),
        other => panic!("expected WrongSchema, got {other:?}"),
    }
    let mut bumped = bytes.clone();
    bumped[8] = 9; // version field
    assert!(matches!(decode::<Health>(&bumped), Err(DecodeError::WrongVersion { got: 9, .. })));
}

#[test]
fn garbage_never_panics() {
    // Every prefix and a family of corruptions of a real message must give an error or a value, never a panic.
    let bytes = encode(&PlannerPath { waypoints: vec![Waypoint::default(); 5], ..Default::default() }, 0);
    for n in 0..bytes.len() {
        assert!(decode::<PlannerPath>(&bytes[..n]).is_err());
    }
    let mut state = 0x1234_5678u32;
    for _ in 0..2000 {
        let mut b = bytes.clone();
        for _ in 0..3 {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            let i = ENVELOPE_LEN + (state as usize) % (b.len() - ENVELOPE_LEN);
            b[i] = (state >> 8) as u8;
        }
        let _ = decode::<PlannerPath>(&b);
        let _ = describe(&b);
    }
    assert!(matches!(decode::<PlannerPath>(b"hello world, not a message"), Err(DecodeError::BadMagic)));
}

#[test]
fn frame_round_trip_and_validation() {
    let h = FrameHeader::raw(3, 44, CameraId::Front, PixelFormat::Bgr8, 4, 2);
    let pixels: Vec<u8> = (0..24).collect();
    let bytes = encode_frame(&h, &pixels, 55);
    assert_eq!(&bytes[PIXEL_OFFSET..], &pixels[..]);
    let (env, back, px) = decode_frame(&bytes).unwrap();
    assert_eq!(back, h);
    assert_eq!(px, &pixels[..]);
    assert_eq!(env.sent_ns, 55);

    // A header that claims more rows than the data holds is refused.
    let mut bad = h;
    bad.height = 3;
    let mut bytes = encode_frame(&h, &pixels, 0);
    bad.data_len = 24;
    bad.write(&mut bytes[ENVELOPE_LEN..PIXEL_OFFSET]);
    assert!(matches!(decode_frame(&bytes), Err(DecodeError::BadFrame(_))));
}

#[test]
fn topic_specs() {
    assert_eq!(topics::VO_POSE.spec.history, 1);
    assert_eq!(topics::CAMERA_DOWN.spec.history, 1);
    assert_eq!(topics::CONTROLLER_COMMAND.spec.history, 0);
    assert!(!topics::CAMERA_DOWN.spec.reliable());
    assert!(topics::CONTROLLER_COMMAND.spec.reliable());
    assert_eq!(topics::spec_by_name("health/vo").unwrap().schema, "vnav.Health");
    assert_eq!(topics::spec_by_name("vo/pose").unwrap().schema, "vnav.VoPose");
    assert!(topics::spec_by_name("nope").is_none());
}

#[path = "tests_fuzz.rs"]
mod fuzz;

#[test]
fn armed_and_landed_count_only_from_the_link() {
    let mut s = VehicleState { armed: false, landed: true, ..Default::default() };
    assert_eq!(s.armed_landed_from_link(), None);
    s.link.connected = true;
    assert_eq!(s.armed_landed_from_link(), Some((false, true)));
}

#[test]
fn colour_frames_to_gray_with_either_rounding() {
    // Pure blue, pure red, white and black, BGR: BT.601 in 8 and in 15 fractional bits.
    let h = FrameHeader::raw(0, 0, CameraId::Front, PixelFormat::Bgr8, 4, 1);
    let px = [255, 0, 0, 0, 0, 255, 255, 255, 255, 0, 0, 0];
    let mut g = Vec::new();
    to_gray(&h, &px, LumaWeights::BT601_Q8, &mut g).unwrap();
    assert_eq!(g, vec![29, 77, 255, 0]);
    to_gray(&h, &px, LumaWeights::BT601_Q15, &mut g).unwrap();
    assert_eq!(g, vec![29, 76, 255, 0]);
    // RGB swaps the outer channels; a padded stride is skipped.
    let h = FrameHeader { stride: 8, data_len: 16, ..FrameHeader::raw(0, 0, CameraId::Down, PixelFormat::Rgb8, 2, 2) };
    let px = [255, 0, 0, 0, 0, 255, 9, 9, 0, 255, 0, 10, 20, 30, 9, 9];
    to_gray(&h, &px, LumaWeights::BT601_Q8, &mut g).unwrap();
    assert_eq!(g, vec![77, 29, 149, ((77 * 10 + 150 * 20 + 29 * 30 + 128u32) >> 8) as u8]);
    // Gray and JPEG frames are not converted; too few bytes are an error, not a panic.
    let gray = FrameHeader::raw(0, 0, CameraId::Down, PixelFormat::Gray8, 2, 1);
    assert_eq!(to_gray(&gray, &[0, 0], LumaWeights::BT601_Q8, &mut g), Err(GrayError::Format(PixelFormat::Gray8)));
    let short = FrameHeader::raw(0, 0, CameraId::Down, PixelFormat::Bgr8, 2, 2);
    assert!(matches!(to_gray(&short, &[0; 11], LumaWeights::BT601_Q8, &mut g), Err(GrayError::Size { .. })));
}
