//! The smallest lock-step flight: a scenario's mission flown in the simulator, in-process.
//!
//! It loads a scenario (default `deploy/scenarios/hop.toml`, paths relative to the repository
//! root), builds the simulator from it (the quadcopter of Appendix A with its PX4-like
//! autopilot), and flies the mission's waypoints one after the other with a position setpoint
//! every 20 ms, as an offboard companion computer would. Lock-step: the simulated clock only
//! advances when the program has given the next setpoint, so the flight is the same on any
//! machine and at any load. No bus, no processes, no cameras.
//!
//! It prints where the vehicle ended and how far that is from the goal (the last waypoint), and
//! exits non-zero when it did not reach the goal.
//!
//! `cargo run -p vnav-examples --bin vnav-example-lockstep-flight [deploy/scenarios/hop.toml]`

use std::path::PathBuf;

use anyhow::{Result, bail};
use nalgebra::Vector3;
use vnav_sim::Sim;
use vnav_sim::autopilot::{NavMode, OffboardSetpoint, PositionTarget};
use vnav_sim::scenario;

/// One setpoint per 20 ms of simulated time (50 Hz).
const SETPOINT_PERIOD_NS: u64 = 20_000_000;
/// A waypoint is reached within this distance (m); the goal also at below 0.1 m/s.
const REACHED_M: f64 = 0.15;
/// Simulated time after which the flight gives up (s).
const TIMEOUT_S: f64 = 120.0;

fn main() -> Result<()> {
    let path = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "deploy/scenarios/hop.toml".into()));
    let scenario = scenario::load(&path)?;
    let mut sim = Sim::new(scenario.vehicle()?, scenario.sim.clone(), scenario.scenario.seed)?;
    // (x, y, z, ψ) per waypoint, NED.
    let waypoints = scenario.mission.with_yaw(scenario.sim.start_yaw);
    if waypoints.is_empty() {
        bail!("{} has no [mission] waypoints", path.display());
    }
    let at = |i: usize| Vector3::new(waypoints[i][0], waypoints[i][1], waypoints[i][2]);
    let (last, mut next, mut reached) = (waypoints.len() - 1, 0, false);
    while sim.time_ns() < (TIMEOUT_S * 1e9) as u64 {
        let truth = sim.truth();
        if (truth.position - at(next)).norm() < REACHED_M {
            if next < last {
                next += 1;
            } else if truth.velocity_ned.norm() < 0.1 {
                reached = true;
                break;
            }
        }
        let now = sim.time_ns();
        let autopilot = sim.autopilot_mut();
        autopilot.set_offboard_setpoint(OffboardSetpoint::Local(PositionTarget::position(at(next), waypoints[next][3])), now)?;
        if autopilot.nav_mode() != NavMode::Offboard {
            autopilot.enter_offboard(now)?;
        }
        if !autopilot.is_armed() {
            autopilot.arm()?;
        }
        sim.run_until(now + SETPOINT_PERIOD_NS);
    }
    let (end, goal) = (sim.truth().position, at(last));
    let t = sim.time_ns() as f64 * 1e-9;
    println!("scenario {}: {} waypoints, {t:.2} s simulated", scenario.scenario.name, waypoints.len());
    println!("final position (NED, m): {:.3} {:.3} {:.3}", end.x, end.y, end.z);
    println!("distance to the goal: {:.3} m", (end - goal).norm());
    if !reached {
        bail!("did not reach the goal ({:.2}, {:.2}, {:.2}) within {TIMEOUT_S} s", goal.x, goal.y, goal.z);
    }
    Ok(())
}
