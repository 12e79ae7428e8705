//! A standalone simulated PX4 autopilot on MAVLink (no cameras): fly it with pymavlink,
//! QGroundControl or the vehicle gateway.
//!
//! ```text
//! cargo run -p vnav-sim --example autopilot -- udpin:127.0.0.1:14540 [--vehicle f450|ardrone] [--seed N] [--seconds S]
//! ```
//! Runs until killed (or for `--seconds`), then prints the link counters.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use vnav_sim::mav::link::run_realtime;
use vnav_sim::mav::{MavServer, MavServerConfig};
use vnav_sim::vehicle::Vehicle;
use vnav_sim::{Sim, SimConfig};

fn usage() -> ! {
    eprintln!(
        "usage: autopilot [ADDRESS] [--vehicle f450|ardrone] [--seed N] [--seconds S]\n\
         ADDRESS: any mavlink address, default udpin:127.0.0.1:14540"
    );
    std::process::exit(2)
}

fn main() {
    let mut addr = "udpin:127.0.0.1:14540".to_string();
    let mut vehicle = Vehicle::f450();
    let mut seed = 1u64;
    let mut seconds: Option<f64> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--vehicle" => match args.next().as_deref() {
                Some("f450") => vehicle = Vehicle::f450(),
                Some("ardrone") | Some("ardrone2") => vehicle = Vehicle::ar_drone(),
                _ => usage(),
            },
            "--seed" => {
                seed = args
                    .next()
                    .and_then(|s| s.parse().ok())
                    .unwrap_or_else(|| usage())
            }
            "--seconds" => {
                seconds = Some(
                    args.next()
                        .and_then(|s| s.parse().ok())
                        .unwrap_or_else(|| usage()),
                )
            }
            "-h" | "--help" => usage(),
            s if !s.starts_with("--") => addr = s.to_string(),
            _ => usage(),
        }
    }
    let mut sim = match Sim::new(vehicle, SimConfig::default(), seed) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("autopilot: {e}");
            std::process::exit(1)
        }
    };
    let mut server = MavServer::new(MavServerConfig::for_sim(&sim), &sim);
    let stop = Arc::new(AtomicBool::new(false));
    if let Some(s) = seconds {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_secs_f64(s.max(0.0)));
            stop.store(true, Ordering::Relaxed);
        });
    }
    eprintln!(
        "autopilot: {} on {addr} (PX4, system 1)",
        sim.vehicle().name
    );
    match run_realtime(&addr, &mut sim, &mut server, &stop) {
        Ok(stats) => eprintln!("autopilot: {stats:?} {:?}", server.stats()),
        Err(e) => {
            eprintln!("autopilot: {e}");
            std::process::exit(1)
        }
    }
}
