//! The one home of the helpers that several vnav crates need. No I/O beyond reading a
//! named file ([`signing::load`]), no heavy dependencies: every crate may import it.

pub mod angle;
pub mod signing;
pub mod stats;
pub mod toml_merge;
