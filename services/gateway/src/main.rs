//! `vnav-gateway`: the vehicle gateway service. Bus inputs `controller/command`, `vo/pose`,
//! `mission/command`, `mission/plan`, `link/ground`; output `vehicle/state`; MAVLink on the configured address.
//! The MAVLink reader runs on its own thread feeding a channel, drained on a 10 ms tick
//! (which also drives the ≥ 20 Hz setpoint stream and the 1 Hz heartbeat); a controller
//! command is turned into a setpoint as soon as it arrives.

use anyhow::{Context, Result};
use std::time::Duration;
use vnav_bus::clock::monotonic_ns;
use vnav_bus::node::Input;
use vnav_bus::{Event, Flow, Node};
use vnav_gateway::transport::{Link, flush, pump};
use vnav_gateway::{Gateway, GatewayConfig, GatewayError, Level, Output};
use vnav_schemas::{ServiceState, topics};

/// `vehicle/state` goes out on new telemetry, and at least this often (link status).
const STATE_MAX_GAP_NS: u64 = 200_000_000;

/// The service's inputs.
#[derive(Clone, Copy)]
enum In {
    Command,
    Pose,
    Mission,
    Plan,
    GroundLink,
}

fn main() -> Result<()> {
    let mut node = Node::init("gateway")?;
    let cfg: GatewayConfig = node.config()?;
    cfg.validate()?;
    let key = match &cfg.signing_key_path {
        Some(p) => Some(vnav_common::signing::load(std::path::Path::new(p)).map_err(GatewayError::from)?),
        None => None,
    };
    let mut link = Link::open(
        &cfg.address,
        cfg.system_id,
        cfg.component_id,
        key.map(|k| (k, cfg.signing_link_id)),
        key.map(|k| (k, cfg.signing_allow_unsigned)),
    )?;
    tracing::info!(
        "MAVLink on {} (system {} component {}, signing {})",
        cfg.address,
        cfg.system_id,
        cfg.component_id,
        if key.is_some() { "on" } else { "off" }
    );
    let commands = node.subscribe(&topics::CONTROLLER_COMMAND)?;
    let poses = node.subscribe(&topics::VO_POSE)?;
    let missions = node.subscribe(&topics::MISSION_COMMAND)?;
    let plans = node.subscribe(&topics::MISSION_PLAN)?;
    let ground_link = node.subscribe(&topics::LINK_GROUND)?;
    let state_pub = node.publisher(&topics::VEHICLE_STATE)?;
    let mut latency_log = match &cfg.latency_log {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::OpenOptions::new().create(true).append(true).open(p).with_context(|| format!("opening the latency log {p}"))?,
        )),
        None => None,
    };
    let mut gw = Gateway::new(cfg, monotonic_ns())?;
    let mut last_state_ns = 0u64;
    let mut last_stats_log = monotonic_ns();

    let inputs: [(In, &dyn Input); 5] =
        [(In::Command, &commands), (In::Pose, &poses), (In::Mission, &missions), (In::Plan, &plans), (In::GroundLink, &ground_link)];
    node.run(&inputs, Some(Duration::from_millis(10)), |event, status| {
        let now = monotonic_ns();
        let mut out = Output::default();
        match event {
            Event::Input(In::Command) => {
                while let Some(c) = commands.recv()? {
                    gw.on_command(now, &c, &mut out);
                }
            }
            Event::Input(In::Pose) => {
                while let Some(p) = poses.recv()? {
                    gw.on_pose(now, &p, &mut out);
                }
            }
            Event::Input(In::Mission) => {
                while let Some(m) = missions.recv()? {
                    gw.on_mission(now, &m, &mut out);
                }
            }
            Event::Input(In::Plan) => {
                while let Some(p) = plans.recv()? {
                    gw.on_plan(&p);
                }
            }
            Event::Input(In::GroundLink) => {
                while let Some(g) = ground_link.recv()? {
                    gw.on_ground_link(now, &g, &mut out);
                }
            }
            Event::Tick => {
                pump(&mut gw, &mut link, now, &mut out);
                if gw.take_state_changed() || now.saturating_sub(last_state_ns) >= STATE_MAX_GAP_NS {
                    state_pub.publish(&gw.vehicle_state(now))?;
                    last_state_ns = now;
                }
            }
        }
        flush(&mut link, &mut out);
        if let Some(w) = latency_log.as_mut()
            && !out.command_setpoints.is_empty()
        {
            use std::io::Write;
            let wire = monotonic_ns();
            for exposure in out.command_setpoints.drain(..) {
                writeln!(w, "{exposure},{wire}")?;
            }
            w.flush()?;
        }
        for r in out.reports {
            match r.level {
                Level::Info => tracing::info!("{}", r.text),
                Level::Warn => tracing::warn!("{}", r.text),
                Level::Error => {
                    tracing::error!("{}", r.text);
                    status.last_error = Some(r.text);
                }
            }
        }
        status.state = if gw.connected() { ServiceState::Running } else { ServiceState::Degraded };
        if now.saturating_sub(last_stats_log) >= 10_000_000_000 {
            last_stats_log = now;
            tracing::info!("phase {:?}, {:?}, {:?}", gw.phase(), gw.stats(), link.stats());
        }
        Ok(Flow::Continue)
    })?;
    Ok(())
}
