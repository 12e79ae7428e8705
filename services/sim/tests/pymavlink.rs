//! A real ground tool flies the simulated autopilot: pymavlink (from PyPI, in a venv under the
//! cargo target dir) connects over UDP, sets a message interval, arms, switches to OFFBOARD,
//! takes off, reads telemetry, loses offboard, lands. The flight script is
//! `tests/fly_pymavlink.py`; the autopilot is `mav::link::run_realtime` on a thread of this test.
//!
//! Needs `python3` with the venv module (Debian: python3-venv) and access to PyPI the first time;
//! without them the test fails with the reason.

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use vnav_sim::mav::link::run_realtime;
use vnav_sim::mav::{MavServer, MavServerConfig};
use vnav_sim::vehicle::Vehicle;
use vnav_sim::{Sim, SimConfig};

const PYMAVLINK: &str = "pymavlink==2.4.50";

/// `<target>/pyenv`: CARGO_TARGET_DIR if set, else the target dir this test binary lives in.
fn venv_dir() -> PathBuf {
    if let Some(t) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(t).join("pyenv");
    }
    // <target>/debug/deps/pymavlink-<hash>
    let exe = std::env::current_exe().expect("current_exe");
    exe.ancestors()
        .nth(3)
        .map(|p| p.join("pyenv"))
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/pyenv"))
}

fn run(cmd: &mut Command) -> Result<String, String> {
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run {cmd:?}: {e}"))?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if out.status.success() {
        Ok(text)
    } else {
        Err(format!("{cmd:?} failed ({}):\n{text}", out.status))
    }
}

/// The venv's python with pymavlink importable, creating / installing it when missing.
fn python_with_pymavlink() -> PathBuf {
    let venv = venv_dir();
    let py = venv.join("bin").join("python");
    let has = |py: &Path| {
        Command::new(py)
            .args(["-c", "import pymavlink, sys; sys.exit(0)"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if py.exists() && has(&py) {
        return py;
    }
    if !py.exists()
        && let Err(e) = run(Command::new("python3").arg("-m").arg("venv").arg(&venv))
    {
        panic!(
            "cannot create the Python venv {} for pymavlink (is python3 with the venv module \
             installed? Debian: apt-get install python3-venv):\n{e}",
            venv.display()
        );
    }
    if let Err(e) = run(Command::new(&py).args([
        "-m",
        "pip",
        "install",
        "--disable-pip-version-check",
        "-q",
        PYMAVLINK,
    ])) {
        panic!(
            "cannot pip install {PYMAVLINK} into {} (no network access to PyPI?). This test \
             needs a real pymavlink and does not pass without it:\n{e}",
            venv.display()
        );
    }
    assert!(has(&py), "{PYMAVLINK} installed but does not import");
    py
}

fn free_udp_port() -> u16 {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind a free UDP port");
    s.local_addr().unwrap().port()
}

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
