//! The zenoh side of the vnav bus.
//!
//! A bridge process on each host mirrors the topics its deploy file names
//! between iceoryx2 (local) and zenoh (the Wi-Fi link), byte for byte: the
//! envelope travels unchanged, so nothing is re-encoded and a subscriber
//! cannot tell a local publisher from a remote one. Frames may be downscaled
//! and JPEG-compressed for the link and are sent with congestion-drop, so a
//! slow link never stalls the pipeline; state, missions and commands go
//! with congestion-block (reliable, never dropped by zenoh).
//!
//! zenoh keys carry the vehicle namespace: `vnav/<vehicle>/<topic>`.

pub mod access;
pub mod bridge;
pub mod compress;
pub mod config;
pub mod ground_link;
pub mod paths;
pub mod qos;
pub mod remote;

pub use config::LinkConfig;

/// The zenoh key of `topic` for `vehicle`.
pub fn key(vehicle: &str, topic: &str) -> String {
    format!("vnav/{vehicle}/{topic}")
}

/// The zenoh key expression an import pattern subscribes to: `a/b` → `vnav/<vehicle>/a/b`,
/// `a/*` → `vnav/<vehicle>/a/**`.
pub fn import_key(vehicle: &str, pattern: &str) -> String {
    match pattern.strip_suffix("/*") {
        Some(stem) => key(vehicle, &format!("{stem}/**")),
        None => key(vehicle, pattern),
    }
}

/// The topic of a zenoh key of `vehicle`, if the key is one of its.
pub fn topic_of_key<'a>(vehicle: &str, key: &'a str) -> Option<&'a str> {
    key.strip_prefix("vnav/")?.strip_prefix(vehicle)?.strip_prefix('/')
}

#[cfg(test)]
mod tests {
    #[test]
    fn keys_round_trip() {
        let k = super::key("drone1", "camera/down/frame");
        assert_eq!(k, "vnav/drone1/camera/down/frame");
        assert_eq!(super::topic_of_key("drone1", &k), Some("camera/down/frame"));
        assert_eq!(super::topic_of_key("drone2", &k), None);
    }
}
