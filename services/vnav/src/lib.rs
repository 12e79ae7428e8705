//! The vnav operator tool's commands as a library: `vnav launch`, `fly`, `topic`, `record`,
//! `replay`, `plan`, `calibrate` and `sim export`. Each module owns its command-line
//! arguments (a `clap::Args` struct) beside its code; the `vnav` binary dispatches to them.
//! The measurement wing (`vnav bench`, `eval`, `features`) is the `vnav-bench` crate, which
//! flies missions and reads deploy files through this library.

pub mod calibrate;
pub mod fly;
pub mod launch;
pub mod plan;
pub mod record;
pub mod sim_export;
pub mod topic;
