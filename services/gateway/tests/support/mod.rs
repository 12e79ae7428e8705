//! Shared by the integration tests: pymavlink in a venv under the cargo target dir.

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

pub const PYMAVLINK: &str = "pymavlink==2.4.50";

pub fn venv_dir() -> PathBuf {
    if let Some(t) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(t).join("pyenv");
    }
    let exe = std::env::current_exe().expect("current_exe");
    exe.ancestors()
        .nth(3)
        .map(|p| p.join("pyenv"))
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/pyenv"))
}

pub fn run(cmd: &mut Command) -> Result<String, String> {
    let out = cmd.output().map_err(|e| format!("cannot run {cmd:?}: {e}"))?;
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    if out.status.success() { Ok(text) } else { Err(format!("{cmd:?} failed ({}):\n{text}", out.status)) }
}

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
        panic!("cannot create the Python venv {} (python3-venv installed?):\n{e}", venv.display());
    }
    if let Err(e) = run(Command::new(&py).args(["-m", "pip", "install", "--disable-pip-version-check", "-q", PYMAVLINK])) {
        panic!("cannot pip install {PYMAVLINK} into {} (no access to PyPI?):\n{e}", venv.display());
    }
    assert!(has(&py), "{PYMAVLINK} installed but does not import");
    py
}

pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

