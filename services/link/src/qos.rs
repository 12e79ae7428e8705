//! zenoh QoS on the link, per topic: priority, congestion control, express.
//!
//! Each class has a default (frames `data-low` and dropped under congestion, so a
//! slow link loses frames instead of queueing them; state `data`, never dropped; commands
//! `interactive-high`, express, never dropped) and an export may override it
//! (`priority = "real-time"`, `congestion_control = "drop"`, `express = true`).
//!
//! The priority orders messages in zenoh's TX pipeline only: every topic shares the one
//! TCP/TLS connection to a peer. zenoh 1.10's QoS-based link selection (a connection per band
//! of priorities, endpoint metadata `?prio=a-b`) needs its `transport_multilink` feature,
//! which this workspace does not build (without it the peer refuses the second link with
//! MAX_LINKS).

use serde::Deserialize;
use vnav_schemas::TopicClass;
use zenoh::qos::{CongestionControl, Priority};

/// A zenoh priority by its name in the config.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum PriorityName {
    RealTime,
    InteractiveHigh,
    InteractiveLow,
    DataHigh,
    Data,
    DataLow,
    Background,
}

impl From<PriorityName> for Priority {
    fn from(p: PriorityName) -> Priority {
        match p {
            PriorityName::RealTime => Priority::RealTime,
            PriorityName::InteractiveHigh => Priority::InteractiveHigh,
            PriorityName::InteractiveLow => Priority::InteractiveLow,
            PriorityName::DataHigh => Priority::DataHigh,
            PriorityName::Data => Priority::Data,
            PriorityName::DataLow => Priority::DataLow,
            PriorityName::Background => Priority::Background,
        }
    }
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Congestion {
    Drop,
    Block,
}

/// An export's overrides of its class's QoS (absent = the class default).
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct QosOverride {
    #[serde(default)]
    pub priority: Option<PriorityName>,
    #[serde(default)]
    pub congestion_control: Option<Congestion>,
    #[serde(default)]
    pub express: Option<bool>,
}

/// The QoS a publisher on the link is declared with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    pub priority: Priority,
    pub congestion_control: CongestionControl,
    pub express: bool,
}

impl Qos {
    /// The class's default, with `over` applied.
    pub fn of(class: TopicClass, over: &QosOverride) -> Qos {
        let base = match class {
            TopicClass::Frame => Qos { priority: Priority::DataLow, congestion_control: CongestionControl::Drop, express: false },
            TopicClass::State => Qos { priority: Priority::Data, congestion_control: CongestionControl::Block, express: false },
            TopicClass::Command => Qos { priority: Priority::InteractiveHigh, congestion_control: CongestionControl::Block, express: true },
        };
        Qos {
            priority: over.priority.map(Priority::from).unwrap_or(base.priority),
            congestion_control: match over.congestion_control {
                Some(Congestion::Drop) => CongestionControl::Drop,
                Some(Congestion::Block) => CongestionControl::Block,
                None => base.congestion_control,
            },
            express: over.express.unwrap_or(base.express),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_defaults_and_overrides() {
        let frame = Qos::of(TopicClass::Frame, &QosOverride::default());
        assert_eq!((frame.priority, frame.congestion_control, frame.express), (Priority::DataLow, CongestionControl::Drop, false));
        let cmd = Qos::of(TopicClass::Command, &QosOverride::default());
        assert_eq!((cmd.priority, cmd.congestion_control, cmd.express), (Priority::InteractiveHigh, CongestionControl::Block, true));
        let over = QosOverride { priority: Some(PriorityName::RealTime), congestion_control: Some(Congestion::Drop), express: Some(false) };
        let c = Qos::of(TopicClass::Command, &over);
        assert_eq!((c.priority, c.congestion_control, c.express), (Priority::RealTime, CongestionControl::Drop, false));
        let s: QosOverride = toml::from_str("priority = \"data-high\"").unwrap();
        assert_eq!(Qos::of(TopicClass::State, &s).priority, Priority::DataHigh);
        assert!(toml::from_str::<QosOverride>("priority = \"urgent\"").is_err());
    }
}
