//! The bus's errors: one variant per operation, with the iceoryx2 error
//! inside as its source and the topic it happened on, so a caller can match
//! on what failed (`BusError::Loan { .. }`) and still print the whole chain
//! (`{e:#}` through anyhow: "loaning 64 bytes on vo/pose: LoanError::…").

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::SemanticStringError;
use iceoryx2::service::ServiceListError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};

/// What the bus returns.
pub type Result<T, E = BusError> = std::result::Result<T, E>;

/// A failed bus operation.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The vehicle namespace is empty or holds '/' or spaces.
    #[error("vehicle name {vehicle:?} must be non-empty, without '/' or spaces")]
    BadVehicle { vehicle: String },
    /// The node name is not a valid iceoryx2 node name.
    #[error("bad node name {name:?}")]
    NodeName {
        name: String,
        #[source]
        source: SemanticStringError,
    },
    /// Creating the process's iceoryx2 node.
    #[error("creating the iceoryx2 node")]
    CreateNode {
        #[source]
        source: NodeCreationFailure,
    },
    /// `vnav/<vehicle>/<topic>` is not a valid iceoryx2 service name.
    #[error("bad topic name {topic:?}")]
    TopicName {
        topic: String,
        #[source]
        source: ServiceNameError,
    },
    /// Opening (or creating) the topic's publish-subscribe service, e.g. one
    /// that exists with another payload type or QoS.
    #[error("opening topic {topic} (publish-subscribe)")]
    OpenPubSub {
        topic: String,
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// Opening (or creating) the topic's event service.
    #[error("opening topic {topic} (event)")]
    OpenEvent {
        topic: String,
        #[source]
        source: EventOpenOrCreateError,
    },
    #[error("creating a publisher on {topic}")]
    CreatePublisher {
        topic: String,
        #[source]
        source: PublisherCreateError,
    },
    #[error("creating a notifier on {topic}")]
    CreateNotifier {
        topic: String,
        #[source]
        source: NotifierCreateError,
    },
    #[error("creating a subscriber on {topic}")]
    CreateSubscriber {
        topic: String,
        #[source]
        source: SubscriberCreateError,
    },
    #[error("creating a listener on {topic}")]
    CreateListener {
        topic: String,
        #[source]
        source: ListenerCreateError,
    },
    /// A message longer than the topic's `max_message_len` (no iceoryx2 call was made).
    #[error("message of {len} bytes exceeds the {max} byte limit of {topic}")]
    TooLong { topic: String, len: usize, max: usize },
    /// Loaning `len` bytes of shared memory for a sample.
    #[error("loaning {len} bytes on {topic}")]
    Loan {
        topic: String,
        len: usize,
        #[source]
        source: LoanError,
    },
    #[error("sending on {topic}")]
    Send {
        topic: String,
        #[source]
        source: SendError,
    },
    /// Waking the subscribers after a send.
    #[error("notifying {topic}")]
    Notify {
        topic: String,
        #[source]
        source: NotifierNotifyError,
    },
    #[error("receiving on {topic}")]
    Receive {
        topic: String,
        #[source]
        source: ReceiveError,
    },
    /// Sleeping on a subscriber's listener ([`crate::RawSubscriber::wait`]).
    #[error("waiting on {topic}")]
    Wait {
        topic: String,
        #[source]
        source: ListenerWaitError,
    },
    /// Listing the services of this host.
    #[error("listing iceoryx2 services")]
    ListServices {
        #[source]
        source: ServiceListError,
    },
    /// Creating the event loop's wait set.
    #[error("creating the wait set")]
    CreateWaitSet {
        #[source]
        source: WaitSetCreateError,
    },
    /// Attaching an input (`topic`) or a timer (`topic` is `None`) to the wait set.
    #[error("attaching {} to the wait set", .topic.as_deref().unwrap_or("a timer"))]
    Attach {
        topic: Option<String>,
        #[source]
        source: WaitSetAttachmentError,
    },
    /// The wait set failed while the event loop slept on it.
    #[error("wait set failed")]
    WaitSet {
        #[source]
        source: WaitSetRunError,
    },
}

impl BusError {
    /// The topic the failed operation was on, if it was on one.
    pub fn topic(&self) -> Option<&str> {
        match self {
            BusError::TopicName { topic, .. }
            | BusError::OpenPubSub { topic, .. }
            | BusError::OpenEvent { topic, .. }
            | BusError::CreatePublisher { topic, .. }
            | BusError::CreateNotifier { topic, .. }
            | BusError::CreateSubscriber { topic, .. }
            | BusError::CreateListener { topic, .. }
            | BusError::TooLong { topic, .. }
            | BusError::Loan { topic, .. }
            | BusError::Send { topic, .. }
            | BusError::Notify { topic, .. }
            | BusError::Receive { topic, .. }
            | BusError::Wait { topic, .. } => Some(topic),
            BusError::Attach { topic, .. } => topic.as_deref(),
            BusError::BadVehicle { .. }
            | BusError::NodeName { .. }
            | BusError::CreateNode { .. }
            | BusError::ListServices { .. }
            | BusError::CreateWaitSet { .. }
            | BusError::WaitSet { .. } => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use iceoryx2::prelude::*;
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
    use vnav_schemas::topics;

    use super::*;
    use crate::ipc::Bus;

    fn vehicle(what: &str) -> String {
        format!("errtest{what}{}", std::process::id())
    }

    #[test]
    fn a_topic_of_another_payload_type_keeps_its_variant_and_source() {
        let v = vehicle("type");
        let bus = Bus::new("errtest", &v).unwrap();
        let spec = topics::bench("mismatch", 1024).spec;
        // The same service, created with a payload other than the bus's `[u8]`.
        let name = format!("vnav/{v}/{}", spec.name);
        let name: ServiceName = name.as_str().try_into().unwrap();
        let _other = bus.node().service_builder(&name).publish_subscribe::<u64>().open_or_create().unwrap();

        let err = bus.raw_publisher(&spec).err().expect("a publisher on a service of another type");
        match &err {
            BusError::OpenPubSub { topic, source } => {
                assert_eq!(topic, "bench/mismatch");
                assert_eq!(
                    *source,
                    PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(PublishSubscribeOpenError::IncompatibleTypes)
                );
            }
            other => panic!("expected OpenPubSub, got {other:?}"),
        }
        assert_eq!(err.topic(), Some("bench/mismatch"));
        let source = err.source().expect("the iceoryx2 error is the source");
        assert!(source.downcast_ref::<PublishSubscribeOpenOrCreateError>().is_some(), "{source:?}");
        // Through anyhow the chain still reads as one line, and the type is still there.
        let any: anyhow::Error = err.into();
        assert!(format!("{any:#}").starts_with("opening topic bench/mismatch (publish-subscribe): "), "{any:#}");
        assert!(matches!(any.downcast_ref::<BusError>(), Some(BusError::OpenPubSub { .. })));
    }

    #[test]
    fn a_subscriber_on_a_bad_topic_name_is_a_topic_name_error() {
        let v = vehicle("name");
        let bus = Bus::new("errtest", &v).unwrap();
        let mut spec = topics::bench("x", 1024).spec;
        spec.name = "t".repeat(300).into();
        let err = bus.raw_subscriber(&spec).err().expect("a name longer than iceoryx2 allows");
        match &err {
            BusError::TopicName { topic, source } => {
                assert_eq!(topic.len(), 300);
                assert_eq!(*source, ServiceNameError::ExceedsMaximumLength);
            }
            other => panic!("expected TopicName, got {other:?}"),
        }
        assert!(err.source().and_then(|s| s.downcast_ref::<ServiceNameError>()).is_some());
    }

    #[test]
    fn bad_vehicle_and_node_names_are_refused_before_iceoryx2() {
        assert!(matches!(Bus::new("errtest", "a/b"), Err(BusError::BadVehicle { vehicle }) if vehicle == "a/b"));
        match Bus::new(&"n".repeat(1000), &vehicle("node")) {
            Err(BusError::NodeName { name, source }) => {
                assert_eq!(name.len(), 1000);
                assert_eq!(source, SemanticStringError::ExceedsMaximumLength);
            }
            Err(other) => panic!("expected NodeName, got {other:?}"),
            Ok(_) => panic!("a 1000-byte node name was accepted"),
        }
    }

    #[test]
    fn an_oversized_message_names_topic_and_sizes() {
        let v = vehicle("len");
        let bus = Bus::new("errtest", &v).unwrap();
        let spec = topics::bench("small", 64).spec;
        let p = bus.raw_publisher(&spec).unwrap();
        match p.publish_bytes(&[0u8; 65]) {
            Err(BusError::TooLong { topic, len, max }) => assert_eq!((topic.as_str(), len, max), ("bench/small", 65, 64)),
            other => panic!("expected TooLong, got {:?}", other.err()),
        }
        p.publish_bytes(&[1u8; 64]).unwrap();
    }
}
