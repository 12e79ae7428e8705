//! A real ground tool flies the simulated autopilot: pymavlink (from PyPI, in a venv under the
//! cargo target dir) connects over UDP, sets a message interval, arms, switches to OFFBOARD,
//! takes off, reads telemetry, loses offboard, lands. The flight script is
//! `tests/fly_pymavlink.py`; the autopilot is `mav::link::run_realtime` on a thread of this test.
//!
//! Needs `python3` with the venv module (Debian: python3-venv) and access to PyPI the first time
//! (`vnav_tests::pymavlink`); without them the test fails with the reason.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use vnav_sim::mav::link::run_realtime;
use vnav_sim::mav::{MavServer, MavServerConfig};
use vnav_sim::vehicle::Vehicle;
use vnav_sim::{Sim, SimConfig};
use vnav_tests::pymavlink::{free_udp_port, python_with_pymavlink};

#[test]
fn pymavlink_flies_the_simulated_px4() {
    let py = python_with_pymavlink();
    let port = free_udp_port();
    let addr = format!("udpin:127.0.0.1:{port}");

    let stop = Arc::new(AtomicBool::new(false));
    let autopilot = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut sim = Sim::new(Vehicle::f450(), SimConfig::default(), 7).unwrap();
            let mut server = MavServer::new(MavServerConfig::for_sim(&sim), &sim);
            let stats = run_realtime(&addr, &mut sim, &mut server, &stop).expect("open link");
            (stats, server.stats(), sim.truth())
        })
    };

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fly_pymavlink.py");
    let mut child = Command::new(&py)
        .arg(&script)
        .arg(port.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the pymavlink script");
    // The flight takes ~40 s; kill a hung script rather than hang the test.
    let deadline = Instant::now() + Duration::from_secs(180);
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for the script") {
            break Some(s);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let out = child.wait_with_output().expect("script output");
    println!(
        "---- fly_pymavlink.py stdout ----\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    println!(
        "---- fly_pymavlink.py stderr ----\n{}",
        String::from_utf8_lossy(&out.stderr)
    );

    stop.store(true, Ordering::Relaxed);
    let (link, server, truth) = autopilot.join().expect("autopilot thread");
    println!(
        "link {link:?}\nserver {server:?}\nfinal position {:?}",
        truth.position
    );

    let status = status.expect("the pymavlink script did not finish within 180 s");
    assert!(status.success(), "the pymavlink flight failed: {status}");
    // The script sent garbage and a heartbeat with a broken CRC: both counted, neither fatal.
    assert!(
        link.malformed >= 2,
        "malformed frames counted: {}",
        link.malformed
    );
    assert_eq!(server.malformed, link.malformed);
    // 5 commands (interval, OFFBOARD twice, arm, land) and ~5 s of 20 Hz setpoints.
    assert!(server.commands >= 5 && server.setpoints > 50, "{server:?}");
    assert!(truth.on_ground && truth.position.z.abs() < 0.05);
}
