//! The link's own messages: round trip, named topics, readable by the monitors.
use super::*;

#[test]
fn ground_link_messages_round_trip_and_are_described() {
    let g = GroundLink { stamp: Stamp { seq: 3, stamp_ns: 9 }, connected: false, last_heard_age_ms: 1500, heartbeats: 42, outages: 1 };
    let bytes = encode(&g, 5);
    assert_eq!(decode::<GroundLink>(&bytes).unwrap().1, g);
    assert!(describe(&bytes).unwrap().contains("last_heard_age_ms: 1500"));
    let h = LinkHeartbeat { stamp: Stamp { seq: 1, stamp_ns: 2 }, station: "ground-seed".into() };
    assert_eq!(decode::<LinkHeartbeat>(&encode(&h, 0)).unwrap().1, h);
    // A heartbeat is not a ground-link state.
    assert!(decode::<GroundLink>(&encode(&h, 0)).is_err());
    assert_eq!(topics::spec_by_name("link/ground").unwrap().schema, "vnav.GroundLink");
    assert_eq!(topics::spec_by_name("link/heartbeat").unwrap().class, TopicClass::State);
}
