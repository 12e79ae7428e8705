//! pymavlink for the tests that fly against a real ground tool or a real MAVLink peer
//! (`vnav-sim`'s and `vnav-gateway`'s): a Python venv under the cargo target dir with
//! pymavlink from PyPI, made the first time it is asked for.
//!
//! Needs `python3` with the venv module (Debian: python3-venv) and access to PyPI (pip's
//! configuration, e.g. a mirror, applies) the first time; without them the caller panics with
//! the reason, so the test fails rather than passes without the tool.

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The pymavlink release the tests are written against.
pub const PYMAVLINK: &str = "pymavlink==2.4.50";

/// `<target>/pyenv`: CARGO_TARGET_DIR if set, else the target dir the running test binary
/// lives in (`<target>/<profile>/deps/<test>-<hash>`).
pub fn venv_dir() -> PathBuf {
    if let Some(t) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(t).join("pyenv");
    }
    let exe = std::env::current_exe().expect("current_exe");
    exe.ancestors()
        .nth(3)
        .map(|p| p.join("pyenv"))
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/pyenv"))
}

/// Runs `cmd`; its stdout and stderr on success, or why it failed.
fn run(cmd: &mut Command) -> Result<String, String> {
    let out = cmd.output().map_err(|e| format!("cannot run {cmd:?}: {e}"))?;
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    if out.status.success() { Ok(text) } else { Err(format!("{cmd:?} failed ({}):\n{text}", out.status)) }
}

/// The venv's python with pymavlink importable, creating the venv and installing
/// [`PYMAVLINK`] when missing. Panics with the reason when that is impossible.
pub fn python_with_pymavlink() -> PathBuf {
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
    if let Err(e) = run(Command::new(&py).args(["-m", "pip", "install", "--disable-pip-version-check", "-q", PYMAVLINK])) {
        panic!(
            "cannot pip install {PYMAVLINK} into {} (no network access to PyPI?). This test \
             needs a real pymavlink and does not pass without it:\n{e}",
            venv.display()
        );
    }
    assert!(has(&py), "{PYMAVLINK} installed but does not import");
    py
}

/// A UDP port on 127.0.0.1 that was free a moment ago.
pub fn free_udp_port() -> u16 {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind a free UDP port");
    s.local_addr().expect("local address").port()
}
