//! `vnav-planner`: the planner service ([`vnav_planner::service`] is what it does).
//!
//! Inputs: `mission/plan` (what to fly), `obstacle/state` (detections to add to the map),
//! the pose (`vo/pose` or `sim/truth`, see `pose_source`). Output: `planner/path`, also
//! checkpointed so that a restarted planner publishes the path being flown again at once.
//! An error (bad map, blocked start/goal, unreachable goal) is one log line and the
//! heartbeat's `last_error`; nothing is published.

use std::time::Duration;

use anyhow::Result;
use vnav_bus::clock::monotonic_ns;
use vnav_bus::node::{Input, Status};
use vnav_bus::{Event, Flow, Node, checkpoint};
use vnav_planner::service::{MissionOutput, PlannerService, PoseSource, ServiceConfig, load_mission_map};
use vnav_schemas::{PlannerPath, topics};

#[derive(Clone, Copy)]
enum In {
    Mission,
    Obstacle,
    VoPose,
    Truth,
}

fn main() -> Result<()> {
    let mut node = Node::init("planner")?;
    let mut svc = PlannerService::new(node.config::<ServiceConfig>()?)?;
    let missions = node.subscribe(&topics::MISSION_PLAN)?;
    let obstacles = node.subscribe(&topics::OBSTACLE_STATE)?;
    let vo = node.subscribe(&topics::VO_POSE)?;
    let truth = node.subscribe(&topics::SIM_TRUTH)?;
    let paths = node.publisher(&topics::PLANNER_PATH)?;
    let cfg = svc.config();
    tracing::info!("planner {} (safety {} m), pose from {:?}", cfg.planner.name(), cfg.safety_distance_m, cfg.pose_source);
    let checkpoint_file = node.checkpoint_path("path");
    if let Some(p) = checkpoint::load::<PlannerPath>(&checkpoint_file) {
        svc.resume(&p);
        tracing::info!("restart {}: mission {}: path {} again, as flown", node.restarts(), p.mission_id, p.path_id);
        paths.publish(&p)?;
    }
    // A path is stamped when it is ready, after the planning it took.
    let publish = |mut p: PlannerPath, status: &mut Status| -> Result<()> {
        p.stamp.stamp_ns = monotonic_ns();
        tracing::info!("path {} ({}): {} waypoints, {:.2} m", p.path_id, p.planner, p.waypoints.len(), p.length_m);
        paths.publish(&p)?;
        if let Err(e) = checkpoint::save(&checkpoint_file, &p) {
            tracing::warn!("checkpoint not written: {e:#}");
        }
        status.last_error = None;
        Ok(())
    };
    let inputs = [(In::Mission, &missions as &dyn Input), (In::Obstacle, &obstacles), (In::VoPose, &vo), (In::Truth, &truth)];
    let run = node.run(&inputs, Some(Duration::from_secs(1)), |event, status| {
        match event {
            Event::Input(In::Mission) => {
                if let Some(m) = missions.latest()? {
                    let map = load_mission_map(&m, svc.config().safety_distance_m)?;
                    match svc.on_mission(&m, map, monotonic_ns())? {
                        MissionOutput::Path(p) => publish(p, status)?,
                        MissionOutput::FlyingOn { mission_id, path_id } => {
                            tracing::info!("mission {mission_id}: flying on with path {path_id}");
                        }
                    }
                }
            }
            Event::Input(In::Obstacle) => {
                let mut detected = false;
                while let Some(o) = obstacles.recv()? {
                    detected |= o.detected;
                }
                if detected && let Some(replan) = svc.on_detection(monotonic_ns()) {
                    tracing::info!("{replan}");
                    publish(replan.path?, status)?;
                }
            }
            Event::Input(In::VoPose) => {
                if let Some(v) = vo.latest()? {
                    svc.on_pose(PoseSource::VoPose, v.position, v.attitude.yaw);
                }
            }
            Event::Input(In::Truth) => {
                if let Some(t) = truth.latest()? {
                    svc.on_pose(PoseSource::SimTruth, t.position, t.attitude.yaw);
                }
            }
            Event::Tick => {}
        }
        Ok(Flow::Continue)
    });
    Ok(run?)
}
