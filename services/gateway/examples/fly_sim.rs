//! Flies the simulator's MAVLink autopilot through the gateway lib, with this program as a
//! minimal controller (hold 2 m with a P loop on climb rate, lean forward for 2 s, a 1.5 s
//! command gap to exercise the failsafe hover), then lands. A manual end-to-end check:
//!
//! ```text
//! cargo run -p vnav-sim --example autopilot -- udpin:127.0.0.1:14600 &
//! cargo run -p vnav-gateway --example fly_sim -- udpout:127.0.0.1:14600
//! ```

use std::time::{Duration, Instant};
use vnav_gateway::gateway::Phase;
use vnav_gateway::transport::{Link, flush, pump};
use vnav_gateway::{Gateway, GatewayConfig, Output};
use vnav_schemas::{ControlMode, ControllerCommand, MissionAction, MissionCommand, MissionPlan, Nav};

fn main() {
    let address = std::env::args().nth(1).unwrap_or_else(|| "udpout:127.0.0.1:14600".into());
    let cfg = GatewayConfig { address: address.clone(), ..GatewayConfig::default() };
    let t0 = Instant::now();
    let now = || t0.elapsed().as_nanos() as u64 + 1;
    let mut gw = Gateway::new(cfg.clone(), now()).expect("config");
    let mut link = Link::open(&address, cfg.system_id, cfg.component_id, None, None).expect("open");
    gw.on_plan(&MissionPlan { altitude_m: 2.0, ..Default::default() });
    let mut started = false;
    let mut flying: Option<Instant> = None;
    let mut land_sent = false;
    let mut last_print = Instant::now();
    let mut max_alt_dev_in_gap = 0.0f64;
    let mut next_cmd_ns = 0u64;
    while t0.elapsed() < Duration::from_secs(90) {
        let n = now();
        let mut out = Output::default();
        pump(&mut gw, &mut link, n, &mut out);
        if gw.connected() && !started {
            started = true;
            gw.on_mission(n, &MissionCommand { action: MissionAction::Start, ..Default::default() }, &mut out);
        }
        let s = gw.vehicle_state(n);
        let alt = s.local_position.map(|p| -p[2]).unwrap_or(0.0);
        if gw.phase() == Phase::Flying && flying.is_none() {
            flying = Some(Instant::now());
        }
        let tf = flying.map(|t| t.elapsed().as_secs_f64()).unwrap_or(0.0);
        let in_gap = (6.0..7.5).contains(&tf);
        if in_gap {
            max_alt_dev_in_gap = max_alt_dev_in_gap.max((alt - 2.0).abs());
        }
        // The controller at 30 Hz.
        if matches!(gw.phase(), Phase::WaitStream | Phase::Flying) && !land_sent && !in_gap && n >= next_cmd_ns {
            let pitch = if (3.0..5.0).contains(&tf) { -0.08 } else { 0.0 };
            next_cmd_ns = n + 33_000_000;
            let c = ControllerCommand {
                nav: Nav { roll: 0.0, pitch, yaw: 0.0, climb_rate: 0.8 * (2.0 - alt) },
                mode: ControlMode::Track,
                ..Default::default()
            };
            gw.on_command(n, &c, &mut out);
        }
        if tf > 10.0 && !land_sent {
            land_sent = true;
            gw.on_mission(n, &MissionCommand { action: MissionAction::Land, ..Default::default() }, &mut out);
        }
        flush(&mut link, &mut out);
        for r in out.reports {
            println!("{:>6.2} s {:?}: {}", t0.elapsed().as_secs_f64(), r.level, r.text);
        }
        if last_print.elapsed() > Duration::from_millis(1000) {
            last_print = Instant::now();
            println!(
                "{:>6.2} s phase {:?} mode {:?} armed {} alt {:.2} sonar {:?} baro {:?} pos {:?} hover thrust sent {:?}",
                t0.elapsed().as_secs_f64(),
                gw.phase(),
                s.mode,
                s.armed,
                alt,
                s.altitude_sonar_m.map(|a| (a * 100.0).round() / 100.0),
                s.altitude_baro_m.map(|a| (a * 100.0).round() / 100.0),
                s.local_position.map(|p| p.map(|x| (x * 100.0).round() / 100.0)),
                gw.last_sent().map(|x| (x.thrust * 1000.0).round() / 1000.0),
            );
        }
        if land_sent && gw.phase() == Phase::Idle {
            println!("done: {:?}; altitude deviation during the 1.5 s command gap {max_alt_dev_in_gap:.3} m", gw.stats());
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    println!("timed out: phase {:?} {:?}", gw.phase(), gw.stats());
    std::process::exit(1);
}
