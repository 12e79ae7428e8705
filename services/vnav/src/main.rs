//! `vnav`: the operator's tool. Launch a deploy file, fly a mission, watch topics, record
//! and replay, plan, calibrate; `bench`, `eval` and `features` run the `vnav-bench` binary.

use std::ffi::OsString;
use std::os::unix::process::CommandExt;

use anyhow::Result;
use clap::{Parser, Subcommand};
use vnav::{calibrate, fly, launch, plan, record, sim_export, topic};

#[derive(Parser)]
#[command(name = "vnav", version, about = "Vision-based navigation for small multirotors")]
struct Cli {
    /// Vehicle namespace of the topics (zenoh keys vnav/<vehicle>/...).
    #[arg(long, global = true, env = "VNAV_VEHICLE", default_value = "sim")]
    vehicle: String,
    #[command(subcommand)]
    cmd: Cmd,
}

/// The arguments of a command `vnav-bench` parses (its own `--help` included).
#[derive(clap::Args)]
struct Forwarded {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
    args: Vec<OsString>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Start, watch and restart the services of a deploy file.
    Launch(launch::Args),
    /// Fly a mission end to end in the simulated setup (deploy/missions/<m>.toml) and print
    /// how it went: distance, final error against the truth, obstacles met and avoided, time.
    Fly(fly::Args),
    /// Attach read-only to topics, here or across the link.
    Topic {
        #[command(subcommand)]
        cmd: topic::TopicCmd,
    },
    /// Record topics to an MCAP file.
    Record(record::RecordArgs),
    /// Publish a recording back into the bus.
    Replay(record::ReplayArgs),
    /// Plan a path on a ROS map_server map (or write the example maps).
    Plan(plan::PlanArgs),
    /// Camera intrinsics and distortion from chessboard images (Appendix B.2), as OpenCV YAML.
    Calibrate(calibrate::Args),
    /// Simulator tools without the bus.
    Sim {
        #[command(subcommand)]
        cmd: sim_export::SimCmd,
    },
    /// Feature study of Sec. 3.3 (SIFT, SIFT-FREAK, ORB, AKAZE, BRISK under noise, rotation, scale).
    #[command(disable_help_flag = true)]
    Features(Forwarded),
    /// Score algorithms on recorded data.
    #[command(disable_help_flag = true)]
    Eval(Forwarded),
    /// Benchmarks (print a table; --json writes the figures).
    #[command(disable_help_flag = true)]
    Bench(Forwarded),
}

/// Runs `vnav-bench` from beside this executable with this process's arguments (the
/// global `--vehicle` included), in its place.
fn forward_to_bench() -> Result<()> {
    let exe = std::env::current_exe()?;
    let bench = exe.with_file_name("vnav-bench");
    if !bench.is_file() {
        eprintln!("vnav: {} not found: `vnav bench`, `eval` and `features` run it (build it with `cargo build -p vnav-bench`)", bench.display());
        std::process::exit(127);
    }
    let err = std::process::Command::new(&bench).args(std::env::args_os().skip(1)).exec();
    eprintln!("vnav: cannot run {}: {err}", bench.display());
    std::process::exit(126);
}

fn main() -> Result<()> {
    vnav_bus::node::init_logging();
    let cli = Cli::parse();
    let v = cli.vehicle.as_str();
    match cli.cmd {
        Cmd::Launch(a) => launch::main(&a),
        Cmd::Fly(a) => fly::main(v, a),
        Cmd::Topic { cmd } => topic::main(v, &cmd),
        Cmd::Record(a) => record::record_main(v, &a),
        Cmd::Replay(a) => record::replay_main(v, &a),
        Cmd::Plan(a) => plan::run(&a),
        Cmd::Calibrate(a) => calibrate::main(&a),
        Cmd::Sim { cmd } => sim_export::main(cmd),
        Cmd::Features(_) | Cmd::Eval(_) | Cmd::Bench(_) => forward_to_bench(),
    }
}
