//! `vnav`: the operator's tool. Launch a deploy file, watch topics, record
//! and replay, benchmark.

mod bench_bus;
mod launch;
mod record;
mod stats;
mod topic;

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "vnav", version, about = "Vision-based navigation for small multirotors")]
struct Cli {
    /// Vehicle namespace of the topics (zenoh keys vnav/<vehicle>/...).
    #[arg(long, global = true, env = "VNAV_VEHICLE", default_value = "sim")]
    vehicle: String,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Start, watch and restart the services of a deploy file.
    Launch {
        deploy: PathBuf,
        /// Stop after this many seconds (default: until Ctrl-C or a finishing service ends).
        #[arg(long = "for")]
        for_secs: Option<f64>,
    },
    /// Attach read-only to topics, here or across the link.
    Topic {
        #[command(subcommand)]
        cmd: TopicCmd,
    },
    /// Record topics to an MCAP file.
    Record {
        #[arg(short, long)]
        output: PathBuf,
        /// Topics (default: every topic on this host).
        topics: Vec<String>,
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Publish a recording back into the bus.
    Replay {
        file: PathBuf,
        /// Speed factor against recorded pace.
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// As fast as subscribers take.
        #[arg(long)]
        fast: bool,
        /// Only these topics.
        #[arg(long)]
        topic: Vec<String>,
    },
    /// Benchmarks (print a table; --json writes the figures).
    Bench {
        #[command(subcommand)]
        what: BenchCmd,
    },
    #[command(hide = true)]
    BenchPeer {
        #[arg(long)]
        transport: String,
        #[arg(long)]
        topic: String,
        #[arg(long)]
        count: usize,
        #[arg(long)]
        regime: String,
        #[arg(long)]
        endpoint: Option<String>,
        #[arg(long)]
        no_warmup: bool,
    },
}

#[derive(Subcommand)]
enum TopicCmd {
    /// Topics that exist (local) or are flowing (remote).
    List {
        #[arg(long)]
        remote: Vec<String>,
        #[arg(long, default_value_t = 2.0)]
        window: f64,
    },
    /// Print messages.
    Echo {
        topic: String,
        #[arg(long)]
        remote: Vec<String>,
        #[arg(short = 'n', long)]
        count: Option<u64>,
    },
    /// Message rate.
    Hz {
        topic: String,
        #[arg(long)]
        remote: Vec<String>,
        #[arg(long, default_value_t = 1.0)]
        window: f64,
        #[arg(short = 'n', long)]
        reports: Option<u64>,
    },
    /// Bandwidth.
    Bw {
        topic: String,
        #[arg(long)]
        remote: Vec<String>,
        #[arg(long, default_value_t = 1.0)]
        window: f64,
        #[arg(short = 'n', long)]
        reports: Option<u64>,
    },
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Bus latency: iceoryx2 paced and flat out, zenoh on loopback.
    Bus {
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value_t = 300)]
        samples: usize,
    },
}

fn main() -> Result<()> {
    vnav_bus::node::init_logging();
    let cli = Cli::parse();
    let v = cli.vehicle.as_str();
    match cli.cmd {
        Cmd::Launch { deploy, for_secs } => {
            let ok = launch::launch(&deploy, for_secs.map(Duration::from_secs_f64))?;
            if !ok {
                std::process::exit(1);
            }
        }
        Cmd::Topic { cmd } => match cmd {
            TopicCmd::List { remote, window } => topic::list(v, &remote, Duration::from_secs_f64(window))?,
            TopicCmd::Echo { topic, remote, count } => topic::echo(v, &topic, &remote, count)?,
            TopicCmd::Hz { topic, remote, window, reports } => topic::rate(v, &topic, &remote, Duration::from_secs_f64(window), false, reports)?,
            TopicCmd::Bw { topic, remote, window, reports } => topic::rate(v, &topic, &remote, Duration::from_secs_f64(window), true, reports)?,
        },
        Cmd::Record { output, topics, duration } => {
            record::record(v, &output, &topics, duration.map(Duration::from_secs_f64))?;
        }
        Cmd::Replay { file, rate, fast, topic } => {
            let pace = if fast { record::Pace::AsFastAsTaken } else { record::Pace::Scaled(rate) };
            record::replay(v, &file, pace, &topic)?;
        }
        Cmd::Bench { what: BenchCmd::Bus { json, samples } } => {
            let r = bench_bus::run(&bench_bus::Options { samples, vehicle: format!("bench{}", std::process::id()) })?;
            bench_bus::print_table(&r);
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&r)?)?;
                println!("wrote {}", p.display());
            }
        }
        Cmd::BenchPeer { transport, topic, count, regime, endpoint, no_warmup } => {
            bench_bus::peer(&transport, v, &topic, count, &regime, endpoint.as_deref(), !no_warmup)?;
        }
    }
    Ok(())
}
