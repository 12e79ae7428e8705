//! vnav-sim: the simulator that stands in for the drone.
//!
//! * [`quad`]: the quadcopter of Appendix A (plus/cross mixers A.11/A.12, c_T ω², c_Q ω²,
//!   first-order motors, gyroscopic torques A.13/A.14, state equations A.18-A.30, RK4, ground).
//! * [`vehicle`]: airframe presets (AR.Drone 2.0-like, F450-like), TOML-loadable.
//! * [`autopilot`]: the inner loop of Fig. 5.21 plus velocity/position loops and PX4-like modes.
//! * [`sensors`]: IMU, ultrasonic altimeter, barometer; [`wind`]: steady wind and gusts.
//! * [`sim`]: [`Sim`] ties them together on a simulated ns clock.
//! * [`render`]: the cameras.
//! * [`scenario`]: scenario files (world, vehicle, cameras, clock, mission) for the `vnav-sim`
//!   binary; its module docs give the format, the binary's (`src/main.rs`) the clocks.
//! * [`lockstep`]: the lock-step clock's answer protocol, without I/O.
//!
//! Conventions (the whole project's): world NED, body FRD, radians, Euler Z-Y-X (φ, θ, ψ), time in ns.
//! The seed's body frame is z-up; `quad`'s docs list every sign that changes.
//!
//! Decisions where the seed is silent:
//! * rotor speeds are rad/s everywhere (the seed's RPM and π/30 only in Eq. A.6/A.13 comments);
//! * attitude is a quaternion (A.22/A.26's Euler kinematics are singular at θ = ±90°);
//! * linear frame drag and ground contact are added (the seed neglects both);
//! * the autopilot flies on the true state (ideal estimator); the modes and timeouts follow PX4
//!   (see `autopilot`'s docs);
//! * a start above the ground spawns the vehicle armed and hovering in Hold;
//! * determinism: one `u64` seed, one ChaCha8 stream per noise source.
pub mod autopilot;
pub mod lockstep;
pub mod mav;
pub mod quad;
pub mod render;
pub mod scenario;
pub mod sensors;
pub mod sim;
pub mod vehicle;
pub mod wind;

pub use sim::{Sim, SimConfig, SimError, TruePose};
