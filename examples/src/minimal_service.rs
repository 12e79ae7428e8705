//! The smallest vnav service: a toy altitude hold.
//!
//! It subscribes to `vo/pose`, and for every pose publishes a `controller/command` that hovers
//! and climbs (or sinks) towards 1.5 m above the take-off point at 0.5 m/s per metre of error.
//! Everything a service needs is here: [`Node::init`] (vehicle namespace, config and logging
//! from the environment), one typed topic in and one out, an enum naming the inputs, and
//! [`Node::run`], the event loop that also publishes the 1 Hz heartbeat on
//! `health/example-minimal` and returns on SIGINT/SIGTERM.
//!
//! Run it in its own vehicle namespace, beside a publisher of poses (see examples/README.md):
//! `VNAV_VEHICLE=example cargo run -p vnav-examples --bin vnav-example-minimal-service`

use anyhow::Result;
use vnav_bus::node::Input;
use vnav_bus::{Event, Flow, Node};
use vnav_schemas::messages::{ControlMode, ControllerCommand, Nav, Stamp};
use vnav_schemas::topics;

/// The altitude to hold (m above the take-off point) and the climb rate per metre of error (1/s).
const ALTITUDE_M: f64 = 1.5;
const GAIN: f64 = 0.5;

/// The service's inputs, by name.
#[derive(Clone, Copy)]
enum In {
    Pose,
}

fn main() -> Result<()> {
    let mut node = Node::init("example-minimal")?;
    let poses = node.subscribe(&topics::VO_POSE)?;
    let commands = node.publisher(&topics::CONTROLLER_COMMAND)?;
    let mut seq = 0;
    let inputs = [(In::Pose, &poses as &dyn Input)];
    node.run(&inputs, None, |event, _status| {
        if let Event::Input(In::Pose) = event {
            while let Some(pose) = poses.recv()? {
                seq += 1;
                // NED: the altitude is −z.
                let climb_rate = GAIN * (ALTITUDE_M + pose.position[2]);
                let nav = Nav { yaw: pose.attitude.yaw, climb_rate, ..Nav::default() };
                // Stamped with the time of the pose it comes from.
                let stamp = Stamp { seq, stamp_ns: pose.stamp.stamp_ns };
                commands.publish(&ControllerCommand { stamp, source_seq: pose.stamp.seq, nav, mode: ControlMode::Hover, waypoint_index: 0 })?;
            }
        }
        Ok(Flow::Continue)
    })?;
    Ok(())
}
