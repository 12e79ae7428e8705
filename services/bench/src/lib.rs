//! vnav's measurement wing: the benchmarks (`vnav bench …`), the evaluations on recorded
//! data (`vnav eval …`) and the feature study of Sec. 3.3 (`vnav features`). Each module owns
//! its command-line arguments (an `Args`/`Options` struct) and, for a benchmark, one typed
//! result whose `Serialize` is its `--json` layout ([`report::Report`]). Percentiles are
//! [`vnav_common::stats`]'s, each figure on the rank rule it was published with.
//!
//! The `vnav` operator tool forwards `bench`, `eval` and `features` to the `vnav-bench`
//! binary; the results measured so far are in `services/bench/results/`.

pub mod bus;
pub mod control;
pub mod eval_obstacle;
pub mod eval_vo;
pub mod features;
pub mod link;
pub mod mission;
pub mod obstacle;
pub mod planner;
pub mod report;
pub mod sim;
pub mod vo;
