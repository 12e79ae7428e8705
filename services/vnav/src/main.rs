//! `vnav`: the operator's tool. Launch a deploy file, watch topics, record
//! and replay, benchmark.

mod bench_bus;
mod bench_link;
mod bench_vo;
mod eval_vo;
mod features;
mod bench_obstacle;
mod eval_obstacle;
mod bench_sim;
mod calibrate;
mod bench_control;
mod bench_mission;
mod fly;
mod launch;
mod plan;
mod record;
mod sim_export;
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
    /// Fly a mission end to end in the simulated setup (deploy/missions/<m>.toml) and print
    /// how it went: distance, final error against the truth, obstacles met and avoided, time.
    Fly {
        mission: PathBuf,
        /// Faster than real time: the simulator waits for VO, controller and gateway each frame.
        #[arg(long)]
        lockstep: bool,
        /// Fly on the simulator's true pose instead of VO (the yardstick).
        #[arg(long)]
        truth: bool,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Where flight.svg and summary.json go (default runs/<mission>/).
        #[arg(long)]
        out: Option<PathBuf>,
        /// UDP port of the simulator ↔ gateway MAVLink link (default: the setup's).
        #[arg(long)]
        mavlink_port: Option<u16>,
        /// The bridge's zenoh listen port (default: the setup's; a split's: 7447).
        #[arg(long)]
        link_port: Option<u16>,
        /// The setup instead of the mission's (with --ground: the drone's side).
        #[arg(long)]
        setup: Option<PathBuf>,
        /// A split flight: the ground PC's deploy file, run as a second host (its own bus),
        /// the drone's and the ground's bridges meeting over zenoh.
        #[arg(long)]
        ground: Option<PathBuf>,
        /// With --ground: run the drone's and the ground's services in these network
        /// namespaces (DRONE,GROUND).
        #[arg(long)]
        netns: Option<String>,
        /// With --ground: the drone's address as the ground reaches it.
        #[arg(long, default_value = "127.0.0.1")]
        drone_address: String,
        /// With --ground: the ground's bridge connects here (HOST:PORT, a relay on the ground
        /// host) instead of the drone's address.
        #[arg(long)]
        link_via: Option<String>,
        /// With --ground: the secured link's certificates from this directory (made by
        /// deploy/certs/make-certs.sh) instead of the link configs' runs/certs.
        #[arg(long)]
        certs: Option<PathBuf>,
        /// Send the mission, then wait for the operator's Start (the dashboard's Start
        /// button) instead of starting it.
        #[arg(long)]
        operator_start: bool,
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
    /// Plan a path on a ROS map_server map (or write the example maps).
    Plan {
        /// The map's YAML file.
        map: Option<PathBuf>,
        /// Start X,Y (north,east metres).
        #[arg(long, allow_hyphen_values = true)]
        start: Option<String>,
        /// Goal X,Y (north,east metres).
        #[arg(long, allow_hyphen_values = true)]
        goal: Option<String>,
        /// sa | optimal
        #[arg(long, default_value = "sa")]
        planner: String,
        /// Flight altitude (m, z = -altitude).
        #[arg(long, default_value_t = 1.5)]
        altitude: f64,
        /// Safety distance around obstacles (m).
        #[arg(long, default_value_t = 1.0)]
        safety: f64,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write the indoor/outdoor example maps into this folder instead.
        #[arg(long)]
        write_examples: Option<PathBuf>,
    },
    /// Camera intrinsics and distortion from chessboard images (Appendix B.2), as OpenCV YAML.
    Calibrate {
        /// Image folders, globs (`shots/left*.jpg`) or files.
        #[arg(required = true)]
        images: Vec<String>,
        /// Inner corners COLSxROWS.
        #[arg(long, default_value = "9x6")]
        board: String,
        /// Square size (m).
        #[arg(long, default_value_t = 0.025)]
        square: f64,
        #[arg(short, long, default_value = "calib.yaml")]
        output: PathBuf,
    },
    /// Simulator tools without the bus.
    Sim {
        #[command(subcommand)]
        cmd: SimCmd,
    },
    /// Feature study of Sec. 3.3 (SIFT, SIFT-FREAK, ORB, AKAZE, BRISK under noise, rotation, scale).
    Features {
        /// Folder of images.
        folder: PathBuf,
        /// Output folder for features.{md,csv,svg} (default: current folder).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Shrink images whose longer side exceeds this many pixels (brute-force matching grows with the square of the keypoint count).
        #[arg(long)]
        max_side: Option<u32>,
    },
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
    BenchLinkProbe {
        #[arg(long)]
        seconds: f64,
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
        #[command(flatten)]
        remote: topic::Remote,
        #[arg(long, default_value_t = 2.0)]
        window: f64,
    },
    /// Print messages.
    Echo {
        topic: String,
        #[command(flatten)]
        remote: topic::Remote,
        #[arg(short = 'n', long)]
        count: Option<u64>,
    },
    /// Message rate.
    Hz {
        topic: String,
        #[command(flatten)]
        remote: topic::Remote,
        #[arg(long, default_value_t = 1.0)]
        window: f64,
        #[arg(short = 'n', long)]
        reports: Option<u64>,
    },
    /// Bandwidth.
    Bw {
        topic: String,
        #[command(flatten)]
        remote: topic::Remote,
        #[arg(long, default_value_t = 1.0)]
        window: f64,
        #[arg(short = 'n', long)]
        reports: Option<u64>,
    },
}

#[derive(Subcommand)]
enum SimCmd {
    /// Fly a scenario lock-step and write it as an EuRoC sequence (camera, IMU, ground truth, calibration).
    Export {
        scenario: PathBuf,
        folder: PathBuf,
        #[arg(long, value_enum, default_value = "down")]
        camera: sim_export::ExportCamera,
        /// Override the scenario's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Stop after this much simulated time (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Texture folder (default services/sim/assets).
        #[arg(long)]
        assets: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum EvalCmd {
    /// Visual odometry over an EuRoC-layout sequence; figures against its ground truth when present.
    Vo {
        /// Sequence folder (holding mav0/cam0/data.csv).
        folder: PathBuf,
        /// OpenCV calibration YAML (default: mav0/cam0/calib.yaml).
        #[arg(long)]
        calib: Option<PathBuf>,
        /// Altitude of the first frame (m), as an altitude sensor gives it.
        #[arg(long)]
        initial_altitude: Option<f64>,
        /// seed | keyframe | fused | fast | fast_sift
        #[arg(long, default_value = "fused")]
        config: vnav_vo::Mode,
        /// Estimate CSV (default: <folder>/vo_estimate.csv).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Obstacle detector over an EuRoC-layout frontal sequence: one CSV row per evaluated frame.
    Obstacle {
        /// Sequence folder (holding mav0/cam0/data.csv, or a cam0 folder).
        folder: PathBuf,
        /// OpenCV calibration YAML (default: beside the images).
        #[arg(long)]
        calib: Option<PathBuf>,
        /// CSV output (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Forward speed (m/s); default: the detector's assumed approach speed.
        #[arg(long)]
        speed: Option<f64>,
        /// speed_adaptive | seed
        #[arg(long, value_parser = eval_obstacle::parse_rule)]
        rule: Option<vnav_obstacle::Rule>,
        /// Detector config TOML (vnav_obstacle::ObstacleConfig, e.g. the [detector] table of deploy/config/obstacle.toml).
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Visual odometry: the seed's flights in lock-step simulation, per configuration.
    Vo {
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value = "640x480")]
        resolution: String,
        /// Comma-separated subset of rectangle,square_wave,random,indoor.
        #[arg(long, value_delimiter = ',', default_value = "rectangle,square_wave,random,indoor")]
        flights: Vec<String>,
        /// Comma-separated subset of seed,keyframe,fused,fast,fast_sift.
        #[arg(long, value_delimiter = ',', default_value = "seed,keyframe,fused,fast")]
        configs: Vec<vnav_vo::Mode>,
        /// Folder for the truth-vs-estimate plots.
        #[arg(long, default_value = "bench-vo")]
        out: PathBuf,
    },
    /// Obstacle detection: approach encounters and negatives in lock-step simulation (Table 4.1).
    Obstacle {
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value_t = 1000)]
        encounters: usize,
        /// Obstacle-free segments of 4 s.
        #[arg(long, default_value_t = 160)]
        negatives: usize,
        #[arg(long, default_value_t = 2)]
        threads: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Detector config TOML (vnav_obstacle::ObstacleConfig; default: the library's defaults, as deploy/config/obstacle.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Trace single runs instead (e.g. `518,673,n3-5`: encounters, and negatives after `n`), one line per evaluated frame.
        #[arg(long)]
        replay: Option<String>,
    },
    /// Planner: SA against Theta* on 100 random 50x50 maps and the indoor/outdoor maps.
    Planner {
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value_t = 100)]
        maps: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Controller: waypoint missions and avoidance encounters in lock-step simulation.
    Control {
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value_t = 1000)]
        encounters: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Controller config (deploy/config/controller.toml layout; its [controller] table).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The closed loop end to end: latency camera → setpoint on the wire, randomised lock-step
    /// missions on VO with unmapped frontal obstacles on each path (real services, real detector).
    Mission {
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value_t = 100)]
        missions: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Real-time hall flights timed for the latency (0: none).
        #[arg(long, default_value_t = 1)]
        latency_flights: usize,
        /// Lock-step missions flown at the same time (each flight's chain is serial, so two
        /// use a 2-core machine better than one).
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Fly only these missions of the run (comma-separated indices), e.g. to look at
        /// the failures of an earlier run with the same --seed.
        #[arg(long, value_delimiter = ',')]
        only: Vec<usize>,
        /// Keep each mission's flight record (flight.csv/svg, summary.json) under DIR.
        #[arg(long, value_name = "DIR")]
        keep: Option<PathBuf>,
        /// Unmapped frontal obstacles per mission, at most: one on each of this many
        /// longest legs (≥ 3 m) of the planned path.
        #[arg(long, default_value_t = 2)]
        obstacles_per_mission: usize,
    },
    /// Simulator: physics steps per second, render time per frame of both cameras.
    Sim {
        #[arg(long)]
        json: Option<PathBuf>,
        /// Frames timed per camera and size (after 5 warm-up frames).
        #[arg(long, default_value_t = 200)]
        frames: usize,
        /// Texture folder (default services/sim/assets).
        #[arg(long)]
        assets: Option<PathBuf>,
    },
    /// Bus latency: iceoryx2 paced and flat out, zenoh on loopback.
    Bus {
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value_t = 300)]
        samples: usize,
    },
    /// The seed's split over a Wi-Fi-like link (two network namespaces, clean and tc netem):
    /// frame rate and latency per camera on the ground, command latency ground → drone,
    /// bandwidth per topic. Needs root.
    Link {
        #[arg(long)]
        json: Option<PathBuf>,
        /// Seconds measured per link condition.
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// The drone's setup (its simulator's scenario).
        #[arg(long, default_value = "deploy/drone-seed.toml")]
        setup: PathBuf,
        /// The drone's link config.
        #[arg(long, default_value = "deploy/link/drone-seed.toml")]
        link: PathBuf,
        /// The ground's link config (the probe's imports, identity and access control).
        #[arg(long, default_value = "deploy/link/ground-seed.toml")]
        ground_link: PathBuf,
        /// Runs per link condition: the figures are their medians.
        #[arg(long, default_value_t = 3)]
        repeats: usize,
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
        Cmd::Fly { mission, lockstep, truth, json, out, mavlink_port, link_port, setup, ground, netns, drone_address, link_via, certs, operator_start } => {
            // The global --vehicle / VNAV_VEHICLE names the bus domain when given.
            let vehicle = std::env::var("VNAV_VEHICLE").ok().or((v != "sim").then(|| v.to_string()));
            let split = match ground {
                Some(ground) => Some(fly::split::Split {
                    ground,
                    netns: netns.as_deref().map(fly::split::Split::parse_netns).transpose()?,
                    drone_address,
                    port: link_port.unwrap_or(7447),
                    via: link_via,
                    certs,
                }),
                None if netns.is_some() || certs.is_some() => anyhow::bail!("--netns and --certs need --ground (a split flight)"),
                None => None,
            };
            // One line for the operator (and the dashboard's log): what is wrong, with its context.
            let s = fly::run(&fly::Options { mission, lockstep, on_truth: truth, json, out, mavlink_port, link_port, vehicle, setup, split, operator_start })
                .unwrap_or_else(|e| {
                    eprintln!("vnav fly: error: {e:#}");
                    std::process::exit(1)
                });
            if !s.success {
                std::process::exit(2);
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
        Cmd::Bench { what: BenchCmd::Sim { json, frames, assets } } => {
            let r = bench_sim::run(&bench_sim::Options { frames, physics_steps: 500_000, assets })?;
            bench_sim::print_table(&r);
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&r)?)?;
                println!("wrote {}", p.display());
            }
        }
        Cmd::Features { folder, out, max_side } => features::run(&folder, out.as_deref(), max_side)?,
        Cmd::Eval { what: EvalCmd::Vo { folder, calib, initial_altitude, config, out } } => {
            let o = eval_vo::Options { folder, calib, initial_altitude, mode: config, out };
            let r = eval_vo::run(&o)?;
            eval_vo::print(&o, &r);
        }
        Cmd::Bench { what: BenchCmd::Vo { json, resolution, flights, configs, out } } => {
            bench_vo::run(&bench_vo::Options { json, resolution: bench_vo::parse_resolution(&resolution)?, flights, configs, out })?;
        }
        Cmd::Eval { what: EvalCmd::Obstacle { folder, calib, out, speed, rule, config } } => {
            eval_obstacle::run(&eval_obstacle::Options { folder, calib, out, speed, rule, config })?;
        }
        Cmd::Bench { what: BenchCmd::Obstacle { replay: Some(spec), seed, config, .. } } => {
            for line in bench_obstacle::replay(&spec, seed, eval_obstacle::detector_config(config.as_deref())?)? {
                println!("{line}");
            }
        }
        Cmd::Bench { what: BenchCmd::Obstacle { json, encounters, negatives, threads, seed, config, replay: None } } => {
            let config = eval_obstacle::detector_config(config.as_deref())?;
            let r = bench_obstacle::run(&bench_obstacle::Options { encounters, negatives, threads, seed, config })?;
            bench_obstacle::print_table(&r);
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&r)?)?;
                println!("wrote {}", p.display());
            }
        }
        Cmd::Bench { what: BenchCmd::Link { json, seconds, setup, link, ground_link, repeats } } => {
            let r = bench_link::run(&bench_link::Options { seconds, setup, link, ground_link, repeats, vehicle: format!("benchlink{}", std::process::id()) })?;
            bench_link::print_table(&r);
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&bench_link::json_layout(&r))?)?;
                println!("wrote {}", p.display());
            }
        }
        Cmd::BenchLinkProbe { seconds } => bench_link::probe(v, seconds)?,
        Cmd::Bench { what: BenchCmd::Bus { json, samples } } => {
            let r = bench_bus::run(&bench_bus::Options { samples, vehicle: format!("bench{}", std::process::id()) })?;
            bench_bus::print_table(&r);
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&r)?)?;
                println!("wrote {}", p.display());
            }
        }
        Cmd::Plan { map, start, goal, planner, altitude, safety, json, write_examples } => match (write_examples, map, start, goal) {
            (Some(dir), _, _, _) => plan::write_examples(&dir)?,
            (None, Some(map), Some(start), Some(goal)) => plan::plan(&plan::PlanArgs { map, start, goal, planner, altitude, safety, json })?,
            _ => anyhow::bail!("usage: vnav plan <map.yaml> --start X,Y --goal X,Y [--planner sa|optimal] [--json PATH]"),
        },
        Cmd::Bench { what: BenchCmd::Planner { json, maps, seed } } => {
            let r = plan::bench_planner(maps, seed)?;
            plan::print_planner(&r);
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&r)?)?;
                println!("wrote {}", p.display());
            }
        }
        Cmd::Bench { what: BenchCmd::Mission { json, missions, seed, latency_flights, jobs, only, keep, obstacles_per_mission } } => {
            let v = bench_mission::run(&bench_mission::Options { json: json.clone(), missions, seed, latency_flights, jobs, only, keep, obstacles_per_mission })?;
            bench_mission::print_table(&v);
            if let Some(p) = json {
                println!("wrote {}", p.display());
            }
        }
        Cmd::Bench { what: BenchCmd::Control { json, encounters, seed, config } } => {
            let base = bench_control::load_config(config.as_deref())?;
            let (m, a) = bench_control::run(&base, encounters, seed)?;
            let machine = plan::machine();
            bench_control::print_table(&machine, &m, &a);
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&bench_control::to_json(&machine, &m, &a))?)?;
                println!("wrote {}", p.display());
            }
        }
        Cmd::Calibrate { images, board, square, output } => calibrate::run(&images, &board, square, &output)?,
        Cmd::Sim { cmd: SimCmd::Export { scenario, folder, camera, seed, duration, assets } } => {
            sim_export::run(&scenario, &folder, &sim_export::ExportOptions { camera, seed, max_duration_s: duration, assets })?;
        }
        Cmd::BenchPeer { transport, topic, count, regime, endpoint, no_warmup } => {
            bench_bus::peer(&transport, v, &topic, count, &regime, endpoint.as_deref(), !no_warmup)?;
        }
    }
    Ok(())
}
