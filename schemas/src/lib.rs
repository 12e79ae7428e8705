//! vnav's messages: every type that crosses a process boundary, its topic
//! name and its schema version. Nothing else in the workspace defines a
//! message.
//!
//! Wire format, on every transport (iceoryx2, zenoh, MCAP): a 24-byte
//! [`envelope::Envelope`] naming schema and version, then the payload:
//! bincode 2 of the struct for ordinary messages, or a fixed header plus the
//! pixels in place for frames ([`frame`]).

pub mod envelope;
pub mod frame;
pub mod messages;
pub mod topics;

pub use envelope::{Envelope, PayloadKind, ENVELOPE_LEN};
pub use frame::{CameraId, FrameHeader, PixelFormat};
pub use messages::*;
pub use topics::{PoseSource, Topic, TopicClass, TopicSpec};

use serde::{de::DeserializeOwned, Serialize};

/// A schema: a name and a version, carried in every envelope.
pub trait Schema {
    const NAME: &'static str;
    const VERSION: u16;
}

/// An ordinary (bincode-encoded) message.
pub trait Message: Schema + Serialize + DeserializeOwned + Send + 'static {}

/// Marker for camera frames (their payload is [`frame::FrameHeader`] + pixels).
pub struct Frame;
impl Schema for Frame {
    const NAME: &'static str = frame::FRAME_SCHEMA;
    const VERSION: u16 = frame::FRAME_VERSION;
}

macro_rules! impl_message {
    ($($t:ty => $name:literal v $ver:literal),* $(,)?) => {
        $(
            impl Schema for $t {
                const NAME: &'static str = $name;
                const VERSION: u16 = $ver;
            }
            impl Message for $t {}
        )*
        /// Every schema the workspace knows, with its version.
        pub const ALL_SCHEMAS: &[(&str, u16)] = &[
            (frame::FRAME_SCHEMA, frame::FRAME_VERSION),
            $(($name, $ver)),*
        ];
    };
}

impl_message! {
    VehicleState => "vnav.VehicleState" v 1,
    VoPose => "vnav.VoPose" v 1,
    ObstacleState => "vnav.ObstacleState" v 1,
    PlannerPath => "vnav.PlannerPath" v 1,
    ControllerCommand => "vnav.ControllerCommand" v 1,
    MissionPlan => "vnav.MissionPlan" v 1,
    MissionCommand => "vnav.MissionCommand" v 1,
    Health => "vnav.Health" v 1,
    SimTruth => "vnav.SimTruth" v 1,
    Blob => "vnav.Blob" v 1,
    LinkHeartbeat => "vnav.LinkHeartbeat" v 1,
    GroundLink => "vnav.GroundLink" v 1,
}

/// Name of a schema id, if it is one of ours (for monitoring tools).
pub fn schema_name(id: u32) -> Option<(&'static str, u16)> {
    ALL_SCHEMAS.iter().copied().find(|(n, _)| envelope::schema_id(n) == id)
}

#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum DecodeError {
    #[error("message truncated: need {need} bytes, got {got}")]
    Truncated { need: usize, got: usize },
    #[error("not a vnav message (bad magic)")]
    BadMagic,
    #[error("unknown payload kind {0}")]
    BadKind(u16),
    #[error("wrong schema: expected {expected}, got schema id {got_id:#010x} ({})", schema_name(*.got_id).map(|s| s.0).unwrap_or("unknown"))]
    WrongSchema { expected: &'static str, got_id: u32 },
    #[error("wrong schema version for {schema}: expected v{expected}, got v{got}")]
    WrongVersion { schema: &'static str, expected: u16, got: u16 },
    #[error("payload does not decode: {0}")]
    Payload(String),
    #[error("bad frame: {0}")]
    BadFrame(String),
}

fn bincode_config() -> impl bincode::config::Config {
    // Fixed-width integers: a message's size does not depend on its values,
    // and the limit stops a hostile length prefix from allocating gigabytes.
    bincode::config::standard().with_fixed_int_encoding().with_limit::<{ 64 << 20 }>()
}

/// Encodes a message with its envelope.
pub fn encode<M: Message>(msg: &M, sent_ns: u64) -> Vec<u8> {
    let mut out = vec![0u8; ENVELOPE_LEN];
    bincode::serde::encode_into_std_write(msg, &mut out, bincode_config())
        .expect("encoding into a Vec cannot fail");
    let env = Envelope {
        schema_id: envelope::schema_id(M::NAME),
        version: M::VERSION,
        kind: PayloadKind::Bincode,
        payload_len: (out.len() - ENVELOPE_LEN) as u32,
        sent_ns,
    };
    env.write(&mut out[..ENVELOPE_LEN]);
    out
}

/// Decodes a message, checking its envelope's schema and version first.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<(Envelope, M), DecodeError> {
    let (env, payload) = Envelope::parse(bytes)?;
    env.expect(M::NAME, M::VERSION)?;
    if env.kind != PayloadKind::Bincode {
        return Err(DecodeError::Payload("envelope kind is not bincode".into()));
    }
    let (msg, used) = bincode::serde::decode_from_slice(payload, bincode_config())
        .map_err(|e| DecodeError::Payload(e.to_string()))?;
    if used != payload.len() {
        return Err(DecodeError::Payload(format!("{} trailing bytes", payload.len() - used)));
    }
    Ok((env, msg))
}

/// Decodes any known schema into one human-readable line (for `vnav topic echo`).
pub fn describe(bytes: &[u8]) -> Result<String, DecodeError> {
    let (env, _) = Envelope::parse(bytes)?;
    let (name, _) = schema_name(env.schema_id)
        .ok_or(DecodeError::WrongSchema { expected: "any vnav schema", got_id: env.schema_id })?;
    fn j<M: Message + std::fmt::Debug>(b: &[u8]) -> Result<String, DecodeError> {
        decode::<M>(b).map(|(_, m)| format!("{m:?}"))
    }
    match name {
        "vnav.Frame" => frame::decode_frame(bytes).map(|(_, h, _)| format!("{h:?}")),
        "vnav.VehicleState" => j::<VehicleState>(bytes),
        "vnav.VoPose" => j::<VoPose>(bytes),
        "vnav.ObstacleState" => j::<ObstacleState>(bytes),
        "vnav.PlannerPath" => j::<PlannerPath>(bytes),
        "vnav.ControllerCommand" => j::<ControllerCommand>(bytes),
        "vnav.MissionPlan" => j::<MissionPlan>(bytes),
        "vnav.MissionCommand" => j::<MissionCommand>(bytes),
        "vnav.Health" => j::<Health>(bytes),
        "vnav.SimTruth" => j::<SimTruth>(bytes),
        "vnav.LinkHeartbeat" => j::<LinkHeartbeat>(bytes),
        "vnav.GroundLink" => j::<GroundLink>(bytes),
        "vnav.Blob" => decode::<Blob>(bytes).map(|(_, m)| format!("Blob {{ stamp: {:?}, len: {} }}", m.stamp, m.data.len())),
        _ => unreachable!("schema_name only returns known names"),
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod link_tests;
