//! `vnav-bench`: the benchmarks, evaluations and feature study; `vnav bench …`,
//! `vnav eval …` and `vnav features …` run this binary with their arguments.

use anyhow::Result;
use clap::{Parser, Subcommand};
use vnav_bench::{bus, control, eval_obstacle, eval_vo, features, link, mission, obstacle, planner, sim, vo};

#[derive(Parser)]
#[command(name = "vnav-bench", version, about = "vnav's benchmarks, evaluations and feature study")]
struct Cli {
    /// Vehicle namespace of the topics (zenoh keys vnav/<vehicle>/...).
    #[arg(long, global = true, env = "VNAV_VEHICLE", default_value = "sim")]
    vehicle: String,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Feature study of Sec. 3.3 (SIFT, SIFT-FREAK, ORB, AKAZE, BRISK under noise, rotation, scale).
    Features(features::Args),
    /// Score algorithms on recorded data.
    Eval {
        #[command(subcommand)]
        what: EvalCmd,
    },
    /// Benchmarks (print a table; --json writes the figures).
    Bench {
        #[command(subcommand)]
        what: BenchCmd,
    },
    /// The ground side of `vnav bench link` (run by it inside the ground's network namespace).
    #[command(hide = true)]
    BenchLinkProbe(link::ProbeArgs),
    #[command(hide = true)]
    BenchPeer(bus::PeerArgs),
}

#[derive(Subcommand)]
enum EvalCmd {
    /// Visual odometry over an EuRoC-layout sequence; figures against its ground truth when present.
    Vo(eval_vo::Options),
    /// Obstacle detector over an EuRoC-layout frontal sequence: one CSV row per evaluated frame.
    Obstacle(eval_obstacle::Options),
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Visual odometry: the seed's flights in lock-step simulation, per configuration.
    Vo(vo::Args),
    /// Obstacle detection: approach encounters and negatives in lock-step simulation (Table 4.1).
    Obstacle(obstacle::Args),
    /// Planner: SA against Theta* on 100 random 50x50 maps and the indoor/outdoor maps.
    Planner(planner::Args),
    /// Controller: waypoint missions and avoidance encounters in lock-step simulation.
    Control(control::Args),
    /// The closed loop end to end: latency camera → setpoint on the wire, randomised lock-step
    /// missions on VO with unmapped frontal obstacles on each path (real services, real detector).
    Mission(mission::Args),
    /// Simulator: physics steps per second, render time per frame of both cameras.
    Sim(sim::Args),
    /// Bus latency: iceoryx2 paced and flat out, zenoh on loopback.
    Bus(bus::Args),
    /// The seed's split over a Wi-Fi-like link (two network namespaces, clean and tc netem):
    /// frame rate and latency per camera on the ground, command latency ground → drone,
    /// bandwidth per topic. Needs root.
    Link(link::Args),
}

fn main() -> Result<()> {
    vnav_bus::node::init_logging();
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Features(a) => features::main(&a),
        Cmd::Eval { what: EvalCmd::Vo(o) } => eval_vo::main(&o),
        Cmd::Eval { what: EvalCmd::Obstacle(o) } => eval_obstacle::run(&o),
        Cmd::Bench { what } => match what {
            BenchCmd::Vo(a) => vo::main(&a),
            BenchCmd::Obstacle(a) => obstacle::main(&a),
            BenchCmd::Planner(a) => planner::main(&a),
            BenchCmd::Control(a) => control::main(&a),
            BenchCmd::Mission(a) => mission::main(&a),
            BenchCmd::Sim(a) => sim::main(&a),
            BenchCmd::Bus(a) => bus::main(&a),
            BenchCmd::Link(a) => link::main(&a),
        },
        Cmd::BenchLinkProbe(a) => link::probe(&cli.vehicle, a.seconds),
        Cmd::BenchPeer(a) => bus::peer_main(&cli.vehicle, &a),
    }
}
