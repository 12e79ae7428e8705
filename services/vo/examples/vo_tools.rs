//! `vnav features`, `vnav eval vo` and `vnav bench vo` built without the
//! rest of the vnav tool (the same sources, `services/vnav/src/`), so a
//! release run does not need zenoh built:
//! `cargo run --release -p vnav-vo --no-default-features --example vo_tools -- bench --resolution 320x240`.
//! `cargo test -p vnav-vo --example vo_tools` runs those modules' tests.

#[path = "../../vnav/src/bench_vo.rs"]
mod bench_vo;
#[path = "../../vnav/src/eval_vo.rs"]
mod eval_vo;
#[path = "../../vnav/src/features.rs"]
mod features;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// = vnav features
    Features {
        folder: PathBuf,
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// = vnav eval vo
    Eval {
        folder: PathBuf,
        #[arg(long)]
        calib: Option<PathBuf>,
        #[arg(long)]
        initial_altitude: Option<f64>,
        #[arg(long, default_value = "fused")]
        config: vnav_vo::Mode,
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// = vnav bench vo
    Bench {
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value = "640x480")]
        resolution: String,
        #[arg(long, value_delimiter = ',', default_value = "rectangle,square_wave,random,indoor")]
        flights: Vec<String>,
        #[arg(long, value_delimiter = ',', default_value = "seed,keyframe,fused,fast")]
        configs: Vec<vnav_vo::Mode>,
        #[arg(long, default_value = "bench-vo")]
        out: PathBuf,
    },
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Features { folder, out } => features::run(&folder, out.as_deref())?,
        Cmd::Eval { folder, calib, initial_altitude, config, out } => {
            let o = eval_vo::Options { folder, calib, initial_altitude, mode: config, out };
            let r = eval_vo::run(&o)?;
            eval_vo::print(&o, &r);
        }
        Cmd::Bench { json, resolution, flights, configs, out } => {
            bench_vo::run(&bench_vo::Options { json, resolution: bench_vo::parse_resolution(&resolution)?, flights, configs, out })?;
        }
    }
    Ok(())
}
