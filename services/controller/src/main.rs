//! `vnav-controller`: the controller service, at a fixed rate (50 Hz).
//!
//! Inputs: the pose (`pose_source` = `vo/pose` or `sim/truth`),
//! `planner/path`, `obstacle/state`, `vehicle/state`, `mission/command`.
//! Output: `controller/command` every tick (every pose with `step_on = "pose"`).
//! Config: `deploy/config/controller.toml`. What it does with its inputs (fresh pose, yaw
//! set-point, altitude source, clock, obstacles on a planned path, mission commands):
//! [`vnav_controller::service`]. This is the wiring: the bus, the clock (the local receive
//! time of every input) and the checkpoint file `controller.rest`, the rest of the path
//! being flown, which a restarted controller takes up.

use std::time::Duration;

use anyhow::Result;
use vnav_bus::clock::monotonic_ns;
use vnav_bus::node::Input;
use vnav_bus::{Event, Flow, Node};
use vnav_controller::service::{ControllerService, Level, ServiceConfig};
use vnav_schemas::{PlannerPath, topics};

#[derive(Clone, Copy)]
enum In {
    VoPose,
    Truth,
    Path,
    Obstacle,
    Vehicle,
    Mission,
}

fn main() -> Result<()> {
    let mut node = Node::init("controller")?;
    let cfg: ServiceConfig = node.config()?;
    let mut service = ControllerService::new(cfg.clone())?;
    let vo = node.subscribe(&topics::VO_POSE)?;
    let truth = node.subscribe(&topics::SIM_TRUTH)?;
    let paths = node.subscribe(&topics::PLANNER_PATH)?;
    let obstacles = node.subscribe(&topics::OBSTACLE_STATE)?;
    let vehicle = node.subscribe(&topics::VEHICLE_STATE)?;
    let commands = node.subscribe(&topics::MISSION_COMMAND)?;
    let out = node.publisher(&topics::CONTROLLER_COMMAND)?;
    tracing::info!("{:?} controller at {} Hz, pose from {:?}", cfg.controller.kind, cfg.rate_hz, cfg.pose_source);
    let checkpoint = node.checkpoint_path("rest");
    if let Some(rest) = vnav_bus::checkpoint::load::<PlannerPath>(&checkpoint) {
        service.restore(rest);
    }

    let inputs: [(In, &dyn Input); 6] = [
        (In::VoPose, &vo),
        (In::Truth, &truth),
        (In::Path, &paths),
        (In::Obstacle, &obstacles),
        (In::Vehicle, &vehicle),
        (In::Mission, &commands),
    ];
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    node.run(&inputs, Some(period), |event, _status| {
        let now = monotonic_ns();
        let output = match event {
            Event::Tick => service.tick(now),
            Event::Input(input) => {
                match input {
                    In::VoPose => {
                        while let Some(p) = vo.recv()? {
                            service.on_vo_pose(now, &p);
                        }
                    }
                    In::Truth => {
                        while let Some(t) = truth.recv()? {
                            service.on_truth(now, &t);
                        }
                    }
                    In::Path => {
                        if let Some(p) = paths.latest()? {
                            service.on_path(now, &p);
                        }
                    }
                    In::Obstacle => {
                        while let Some(o) = obstacles.recv()? {
                            service.on_obstacle(now, &o);
                        }
                    }
                    In::Vehicle => {
                        if let Some(v) = vehicle.latest()? {
                            service.on_vehicle(now, &v);
                        }
                    }
                    In::Mission => {
                        while let Some(c) = commands.recv()? {
                            service.on_mission(&c);
                        }
                    }
                }
                service.inputs_done(now)
            }
        };
        for r in output.reports {
            match r.level {
                Level::Info => tracing::info!("{}", r.text),
                Level::Warn => tracing::warn!("{}", r.text),
            }
        }
        if let Some(rest) = output.checkpoint
            && let Err(e) = vnav_bus::checkpoint::save(&checkpoint, &rest)
        {
            tracing::warn!("checkpoint not written: {e:#}");
        }
        if let Some(c) = output.command {
            out.publish(&c)?;
        }
        Ok(Flow::Continue)
    })?;
    Ok(())
}
