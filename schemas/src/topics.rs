//! Topic names and their quality of service. A topic's settings live here,
//! once, because every publisher and subscriber of an iceoryx2 service must
//! agree on them, and the bridge needs them to pick reliable or best-effort.

use std::borrow::Cow;
use std::marker::PhantomData;

use crate::frame::{MAX_FRAME_BYTES, PIXEL_OFFSET};
use crate::{messages::*, Frame, Schema};

/// Which topic a service takes the vehicle's pose from (its `pose_source` config key):
/// the VO's estimate, or the simulator's truth as the yardstick.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PoseSource {
    #[default]
    #[serde(rename = "vo/pose")]
    VoPose,
    #[serde(rename = "sim/truth")]
    SimTruth,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TopicClass {
    /// Camera frames: large, zero-copy, best-effort across the link.
    Frame,
    /// State that a late joiner needs at once: the last sample is kept.
    State,
    /// Commands, missions: reliable, never dropped on the link.
    Command,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicSpec {
    /// Name below the vehicle namespace, e.g. `vo/pose`.
    pub name: Cow<'static, str>,
    pub schema: &'static str,
    pub version: u16,
    pub class: TopicClass,
    /// The largest message (envelope included) publishers may send.
    pub max_message_len: usize,
    /// Samples kept for late-joining subscribers.
    pub history: usize,
}

impl TopicSpec {
    pub fn reliable(&self) -> bool {
        self.class != TopicClass::Frame
    }
}

/// A typed topic: its spec and the message type it carries.
#[derive(Debug)]
pub struct Topic<M> {
    pub spec: TopicSpec,
    _m: PhantomData<fn() -> M>,
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        Topic { spec: self.spec.clone(), _m: PhantomData }
    }
}

impl<M: Schema> Topic<M> {
    pub const fn new(name: &'static str, class: TopicClass, max_message_len: usize) -> Self {
        // A state topic's last sample, and a camera's last frame, go to a subscriber that joins
        // late: a service restarted mid-flight answers the frame the lock-step simulation is
        // waiting on instead of stalling it. Commands are never replayed.
        let history = match class {
            TopicClass::State | TopicClass::Frame => 1,
            TopicClass::Command => 0,
        };
        Topic {
            spec: TopicSpec { name: Cow::Borrowed(name), schema: M::NAME, version: M::VERSION, class, max_message_len, history },
            _m: PhantomData,
        }
    }

    pub fn with_name(name: String, class: TopicClass, max_message_len: usize) -> Self {
        let mut t = Self::new("", class, max_message_len);
        t.spec.name = Cow::Owned(name);
        t
    }

    pub fn name(&self) -> &str {
        &self.spec.name
    }
}

const KIB: usize = 1024;

pub const CAMERA_DOWN: Topic<Frame> = Topic::new("camera/down/frame", TopicClass::Frame, PIXEL_OFFSET + MAX_FRAME_BYTES);
pub const CAMERA_FRONT: Topic<Frame> = Topic::new("camera/front/frame", TopicClass::Frame, PIXEL_OFFSET + MAX_FRAME_BYTES);
pub const VEHICLE_STATE: Topic<VehicleState> = Topic::new("vehicle/state", TopicClass::State, 4 * KIB);
pub const VO_POSE: Topic<VoPose> = Topic::new("vo/pose", TopicClass::State, 4 * KIB);
pub const OBSTACLE_STATE: Topic<ObstacleState> = Topic::new("obstacle/state", TopicClass::State, 64 * KIB);
pub const PLANNER_PATH: Topic<PlannerPath> = Topic::new("planner/path", TopicClass::State, 256 * KIB);
pub const CONTROLLER_COMMAND: Topic<ControllerCommand> = Topic::new("controller/command", TopicClass::Command, 4 * KIB);
pub const MISSION_PLAN: Topic<MissionPlan> = Topic::new("mission/plan", TopicClass::State, 256 * KIB);
pub const MISSION_COMMAND: Topic<MissionCommand> = Topic::new("mission/command", TopicClass::Command, 4 * KIB);
pub const SIM_TRUTH: Topic<SimTruth> = Topic::new("sim/truth", TopicClass::State, 4 * KIB);
/// The ground station's heartbeat: a zenoh key only (see [`LinkHeartbeat`]).
pub const LINK_HEARTBEAT: Topic<LinkHeartbeat> = Topic::new("link/heartbeat", TopicClass::State, 4 * KIB);
/// The vehicle's link to the ground station, from the vehicle's bridge.
pub const LINK_GROUND: Topic<GroundLink> = Topic::new("link/ground", TopicClass::State, 4 * KIB);

/// `health/<service>`: every service's heartbeat.
pub fn health(service: &str) -> Topic<Health> {
    Topic::with_name(format!("health/{service}"), TopicClass::State, 16 * KIB)
}

/// `bench/<name>`: payloads for `vnav bench bus` and tests.
pub fn bench(name: &str, max_message_len: usize) -> Topic<Blob> {
    Topic::with_name(format!("bench/{name}"), TopicClass::Frame, max_message_len)
}

/// `bench/<name>` carrying frames.
pub fn bench_frames(name: &str) -> Topic<Frame> {
    Topic::with_name(format!("bench/{name}"), TopicClass::Frame, PIXEL_OFFSET + MAX_FRAME_BYTES)
}

/// Every fixed topic, for tools that mirror or record "everything".
pub fn all_fixed() -> Vec<TopicSpec> {
    vec![
        CAMERA_DOWN.spec,
        CAMERA_FRONT.spec,
        VEHICLE_STATE.spec,
        VO_POSE.spec,
        OBSTACLE_STATE.spec,
        PLANNER_PATH.spec,
        CONTROLLER_COMMAND.spec,
        MISSION_PLAN.spec,
        MISSION_COMMAND.spec,
        SIM_TRUTH.spec,
        LINK_HEARTBEAT.spec,
        LINK_GROUND.spec,
    ]
}

/// The spec of a topic by name, including `health/<service>`.
pub fn spec_by_name(name: &str) -> Option<TopicSpec> {
    if let Some(service) = name.strip_prefix("health/") {
        return Some(health(service).spec);
    }
    all_fixed().into_iter().find(|s| s.name == name)
}
