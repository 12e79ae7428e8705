//! The `vnav-gateway` binary on the bus: a test vehicle namespace, pymavlink as the PX4
//! autopilot (`tests/fake_autopilot.py`), this test as the ground station and controller
//! publishing `mission/plan`, `mission/command`, `controller/command` and `vo/pose` with
//! vnav-bus and reading
//! `vehicle/state` and `health/gateway`.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use vnav_tests::pymavlink::{free_udp_port, python_with_pymavlink};
use vnav_bus::Node;
use vnav_bus::clock::monotonic_ns;
use vnav_schemas::{
    Autopilot, ControlMode, ControllerCommand, FlightMode, MissionAction, MissionCommand, MissionPlan, Nav,
    ServiceState, Stamp, VoPose, topics,
};

#[test]
fn the_binary_flies_a_px4_mission_from_bus_commands() {
    let py = python_with_pymavlink();
    let port = free_udp_port();
    let vehicle = format!("gwtest{}x{}", std::process::id(), port);
    let dir = std::env::temp_dir().join(&vehicle);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("gateway.toml");
    std::fs::write(&config, format!("address = \"udpout:127.0.0.1:{port}\"\nautopilot = \"px4\"\n")).unwrap();

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fake_autopilot.py");
    let mut ap = Command::new(&py)
        .arg(&script)
        .arg(port.to_string())
        .arg("px4")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the autopilot script");
    let gw_log = dir.join("gateway.log");
    let mut gw = Command::new(env!("CARGO_BIN_EXE_vnav-gateway"))
        .arg("--config")
        .arg(&config)
        .env("VNAV_VEHICLE", &vehicle)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&gw_log).unwrap())
        .spawn()
        .expect("start vnav-gateway");

    let mut node = Node::with("gwtest", &vehicle, None, 0).unwrap();
    let commands = node.publisher(&topics::CONTROLLER_COMMAND).unwrap();
    let missions = node.publisher(&topics::MISSION_COMMAND).unwrap();
    let plans = node.publisher(&topics::MISSION_PLAN).unwrap();
    let poses = node.publisher(&topics::VO_POSE).unwrap();
    // A state topic: the gateway gets it as history when it subscribes. 2 m: the script checks
    // PX4's take-off param7 is 100 m AMSL (its origin) + 2 m.
    plans.publish(&MissionPlan { altitude_m: 2.0, ..Default::default() }).unwrap();
    let states = node.subscribe(&topics::VEHICLE_STATE).unwrap();
    let health = node.subscribe(&topics::health("gateway")).unwrap();

    let mut last = None;
    let (mut saw_connected, mut saw_offboard, mut saw_running) = (false, false, false);
    let mut offboard_since: Option<Instant> = None;
    let mut last_start = Instant::now() - Duration::from_secs(10);
    let mut last_land = last_start;
    let mut land = false;
    let mut seq = 0;
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(s) = ap.try_wait().unwrap() {
            break Some(s);
        }
        if Instant::now() > deadline {
            break None;
        }
        commands.raw().update_connections();
        missions.raw().update_connections();
        plans.raw().update_connections();
        poses.raw().update_connections();
        while let Some(s) = states.recv().unwrap() {
            last = Some(s);
        }
        while let Some(h) = health.recv().unwrap() {
            saw_running |= h.state == ServiceState::Running;
        }
        if let Some(s) = &last {
            saw_connected |= s.link.connected;
            if s.link.connected && !s.armed && !land && last_start.elapsed() > Duration::from_secs(1) {
                last_start = Instant::now();
                missions.publish(&MissionCommand { action: MissionAction::Start, ..Default::default() }).unwrap();
            }
            if s.mode == FlightMode::Offboard && s.armed {
                saw_offboard = true;
                offboard_since.get_or_insert_with(Instant::now);
            }
            if offboard_since.is_some_and(|t| t.elapsed() > Duration::from_secs(2)) {
                land = true;
            }
            if land && s.mode != FlightMode::Land && s.armed && last_land.elapsed() > Duration::from_secs(1) {
                last_land = Instant::now();
                missions.publish(&MissionCommand { action: MissionAction::Land, ..Default::default() }).unwrap();
            }
            // The controller: from take-off on, 30 Hz, until landing.
            let alt = s.local_position.map(|p| -p[2]).unwrap_or(0.0);
            if s.armed && alt > 1.0 && !land {
                seq += 1;
                commands
                    .publish(&ControllerCommand {
                        stamp: Stamp { seq, stamp_ns: monotonic_ns() },
                        nav: Nav { roll: 0.0, pitch: -0.05, yaw: 0.1, climb_rate: 0.0 },
                        mode: ControlMode::Track,
                        ..Default::default()
                    })
                    .unwrap();
                poses.publish(&VoPose { position: [0.0, 0.0, -alt], ..Default::default() }).unwrap();
            }
        }
        std::thread::sleep(Duration::from_millis(33));
    };
    // SIGTERM: the service stops cleanly.
    // SAFETY: kill(2) on the pid of the child this test started.
    unsafe { libc::kill(gw.id() as i32, libc::SIGTERM) };
    let gw_status = gw.wait().unwrap();
    if status.is_none() {
        let _ = ap.kill();
    }
    let out = ap.wait_with_output().unwrap();
    let script_out = String::from_utf8_lossy(&out.stdout);
    let log = std::fs::read_to_string(&gw_log).unwrap_or_default();
    println!("---- fake_autopilot.py ----\n{script_out}\n---- vnav-gateway ----\n{log}");
    let _ = std::fs::remove_dir_all(&dir);

    let status = status.expect("the autopilot script did not finish within 60 s");
    assert!(status.success(), "the autopilot's checks failed");
    assert!(gw_status.success(), "vnav-gateway exit: {gw_status}");
    assert!(saw_connected && saw_offboard && saw_running, "{saw_connected} {saw_offboard} {saw_running}");
    let s = last.expect("vehicle/state published");
    assert_eq!(s.autopilot, Autopilot::Px4);
    assert!(s.link.packets_malformed >= 2, "garbage counted: {}", s.link.packets_malformed);
    assert!(log.contains("PX4 accepted SET_MODE OFFBOARD") && log.contains("landed"));
}
