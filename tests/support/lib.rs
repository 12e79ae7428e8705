//! Support for the system tests: finding the built binaries, running them
//! as child processes with line-by-line output, network namespaces; [`pymavlink`] for the
//! services' tests that talk to a real MAVLink tool (a dev-dependency of vnav-sim and
//! vnav-gateway, so this library depends on neither).

pub mod pymavlink;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use vnav_schemas::{Frame, Topic, topics};

/// The pixel every test frame has at index `k` of frame `seq`.
pub fn frame_pixel(seq: u64, k: usize) -> u8 {
    ((seq as usize).wrapping_mul(7).wrapping_add(k.wrapping_mul(13)) % 251) as u8
}

pub fn frame_topic(name: &str) -> Topic<Frame> {
    if name == "camera/down/frame" { topics::CAMERA_DOWN } else { topics::bench_frames(name) }
}

/// The directory holding the workspace's binaries (target/debug).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap(); // .../debug/deps
    let d = if dir.ends_with("deps") { dir.parent().unwrap().to_path_buf() } else { dir.to_path_buf() };
    for b in ["vnav", "vnav-bridge", "vnav-testpeer"] {
        assert!(d.join(b).is_file(), "{} missing: build the binaries first (cargo build --workspace --bins)", d.join(b).display());
    }
    d
}

pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// A vehicle namespace no other test or run uses.
pub fn unique_vehicle(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("t{}{}{}", tag, std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// A child process whose stdout and stderr lines arrive on channels.
pub struct Proc {
    pub child: Child,
    pub name: String,
    out: mpsc::Receiver<String>,
    err: mpsc::Receiver<String>,
    pub err_lines: Vec<String>,
}

impl Proc {
    pub fn spawn(mut cmd: Command, name: &str) -> Proc {
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).stdin(Stdio::null());
        let mut child = cmd.spawn().unwrap_or_else(|e| panic!("starting {name}: {e}"));
        let (otx, out) = mpsc::channel();
        let (etx, err) = mpsc::channel();
        let so = child.stdout.take().unwrap();
        let se = child.stderr.take().unwrap();
        std::thread::spawn(move || BufReader::new(so).lines().map_while(Result::ok).for_each(|l| drop(otx.send(l))));
        let n = name.to_string();
        std::thread::spawn(move || {
            BufReader::new(se).lines().map_while(Result::ok).for_each(|l| {
                eprintln!("[{n}] {l}");
                drop(etx.send(l))
            })
        });
        Proc { child, name: name.to_string(), out, err, err_lines: vec![] }
    }

    /// The next stdout line within `timeout`.
    pub fn line(&self, timeout: Duration) -> Option<String> {
        self.out.recv_timeout(timeout).ok()
    }

    /// Waits for a stdout line satisfying `f`; returns it and the time it took.
    pub fn wait_for(&self, timeout: Duration, f: impl Fn(&str) -> bool) -> Option<(String, Duration)> {
        let start = Instant::now();
        while let Some(left) = timeout.checked_sub(start.elapsed()) {
            match self.out.recv_timeout(left) {
                Ok(l) if f(&l) => return Some((l, start.elapsed())),
                Ok(_) => {}
                Err(_) => return None,
            }
        }
        None
    }

    pub fn expect_ready(&self) {
        let l = self.line(Duration::from_secs(20));
        assert_eq!(l.as_deref(), Some("ready"), "{} did not get ready", self.name);
    }

    /// Everything written to stderr so far.
    pub fn stderr(&mut self) -> &[String] {
        while let Ok(l) = self.err.try_recv() {
            self.err_lines.push(l);
        }
        &self.err_lines
    }

    /// Waits until a stderr line contains `needle`.
    pub fn wait_stderr(&mut self, timeout: Duration, needle: &str) -> bool {
        let start = Instant::now();
        loop {
            if self.stderr().iter().any(|l| l.contains(needle)) {
                return true;
            }
            if start.elapsed() > timeout {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn kill9(&mut self) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGKILL) };
        let _ = self.child.wait();
    }

    pub fn terminate(&mut self) {
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill9();
    }

    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                // The reader thread may not have read the last lines from the pipe yet (a busy
                // machine): take them until it reaches the pipe's end, for at most a second
                // (a grandchild could hold the pipe open).
                let until = Instant::now() + Duration::from_secs(1);
                while let Ok(l) = self.err.recv_timeout(until.saturating_duration_since(Instant::now())) {
                    self.err_lines.push(l);
                }
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.is_running() {
            self.kill9();
        }
    }
}

/// A command for one of our binaries with the vehicle set.
pub fn cmd(binary: &str, vehicle: &str) -> Command {
    let mut c = Command::new(bin(binary));
    c.env("VNAV_VEHICLE", vehicle).env("RUST_LOG", "info,zenoh=warn");
    c
}

/// A command for one of our binaries inside network namespace `ns`.
pub fn netns_cmd(ns: &str, binary: &str, vehicle: &str) -> Command {
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns]).arg(bin(binary)).env("VNAV_VEHICLE", vehicle).env("RUST_LOG", "info,zenoh=warn");
    c
}

fn sh(args: &[&str]) -> Result<(), String> {
    let o = Command::new(args[0]).args(&args[1..]).output().map_err(|e| format!("{}: {e}", args.join(" ")))?;
    if o.status.success() { Ok(()) } else { Err(format!("{}: {}", args.join(" "), String::from_utf8_lossy(&o.stderr).trim())) }
}

/// Copies `from` to `to`, releasing each chunk `delay_ms` (± `jitter_ms`,
/// never out of order) after it was read: the latency of a radio link.
pub fn delay_pump(mut from: std::net::TcpStream, mut to: std::net::TcpStream, delay_ms: u64, jitter_ms: u64) {
    use std::io::{Read, Write};
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    let writer = std::thread::spawn(move || {
        for (due, chunk) in rx {
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
            if to.write_all(&chunk).is_err() {
                break;
            }
        }
        let _ = to.shutdown(std::net::Shutdown::Write);
    });
    let mut buf = vec![0u8; 64 * 1024];
    let mut last_due = Instant::now();
    let mut state = 0x9e37_79b9u64 ^ delay_ms;
    loop {
        let n = match from.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let j = if jitter_ms > 0 { (state % (2 * jitter_ms + 1)) as i64 - jitter_ms as i64 } else { 0 };
        let due = Instant::now() + Duration::from_millis((delay_ms as i64 + j).max(0) as u64);
        last_due = last_due.max(due);
        if tx.send((last_due, buf[..n].to_vec())).is_err() {
            break;
        }
    }
    drop(tx);
    let _ = writer.join();
}

/// Two network namespaces joined by a veth pair, 10.x addresses private to
/// them, removed on drop.
pub struct NetPair {
    pub a: String,
    pub b: String,
    pub addr_a: String,
    pub addr_b: String,
}

impl NetPair {
    /// Creates the pair, or says why it cannot (not root, no netns support).
    pub fn create(tag: &str) -> Result<NetPair, String> {
        let id = std::process::id() % 200 + 20;
        let (a, b) = (format!("vn{tag}a{id}"), format!("vn{tag}b{id}"));
        let (va, vb) = (format!("v{tag}a{id}"), format!("v{tag}b{id}"));
        let _ = sh(&["ip", "netns", "del", &a]);
        let _ = sh(&["ip", "netns", "del", &b]);
        sh(&["ip", "netns", "add", &a])?;
        let pair = NetPair { a: a.clone(), b: b.clone(), addr_a: format!("10.213.{id}.1"), addr_b: format!("10.213.{id}.2") };
        sh(&["ip", "netns", "add", &b])?;
        sh(&["ip", "link", "add", &va, "netns", &a, "type", "veth", "peer", "name", &vb, "netns", &b])?;
        for (ns, dev, addr) in [(&a, &va, &pair.addr_a), (&b, &vb, &pair.addr_b)] {
            sh(&["ip", "-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev])?;
            sh(&["ip", "-n", ns, "link", "set", dev, "up"])?;
            sh(&["ip", "-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(pair)
    }

    fn veth(&self, ns: &str) -> Result<String, String> {
        let o = Command::new("ip").args(["-n", ns, "-o", "link", "show", "type", "veth"]).output().map_err(|e| e.to_string())?;
        Ok(String::from_utf8_lossy(&o.stdout).split(':').nth(1).map(|s| s.trim().split('@').next().unwrap_or("").to_string()).unwrap_or_default())
    }

    /// A Wi-Fi-like link: `loss_pct` packet loss, `delay_ms` ± `jitter_ms`
    /// latency and `rate_mbit` bandwidth on both ends. With tc netem when
    /// the kernel has it; else packet loss with iptables' statistic match,
    /// the rate with tc tbf, and the latency with a userspace delay proxy on
    /// the connecting side (`Link::connect_to` says where to connect). The tbf queue holds at
    /// most 50 ms (what a Wi-Fi driver's AQM keeps; `vnav bench link` has the same link).
    /// Returns what was applied, in words.
    pub fn impair(&self, loss_pct: f64, delay_ms: u64, jitter_ms: u64, rate_mbit: u64) -> Result<Impairment, String> {
        let netem = [&self.a, &self.b].iter().try_for_each(|ns| {
            let dev = self.veth(ns)?;
            sh(&[
                "ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", &dev, "root", "netem", "delay", &format!("{delay_ms}ms"),
                &format!("{jitter_ms}ms"), "loss", &format!("{loss_pct}%"), "rate", &format!("{rate_mbit}mbit"),
            ])
        });
        if netem.is_ok() {
            return Ok(Impairment { proxy_delay: None, description: format!("tc netem: {loss_pct}% loss, {delay_ms}±{jitter_ms} ms, {rate_mbit} Mbit/s") });
        }
        for ns in [&self.a, &self.b] {
            let dev = self.veth(ns)?;
            sh(&["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", &dev, "root", "tbf", "rate", &format!("{rate_mbit}mbit"), "burst", "32kbit", "latency", "50ms"])?;
            sh(&["ip", "netns", "exec", ns, "iptables", "-A", "INPUT", "-i", &dev, "-m", "statistic", "--mode", "random", "--probability", &format!("{}", loss_pct / 100.0), "-j", "DROP"])?;
        }
        Ok(Impairment {
            proxy_delay: Some((delay_ms, jitter_ms)),
            description: format!(
                "no tc netem in this kernel ({}); {loss_pct}% loss by iptables statistic, {rate_mbit} Mbit/s by tc tbf, {delay_ms}±{jitter_ms} ms by a delay proxy",
                netem.unwrap_err()
            ),
        })
    }
}

/// What [`NetPair::impair`] applied.
pub struct Impairment {
    /// When set, connections must go through a delay proxy (ms, jitter ms).
    pub proxy_delay: Option<(u64, u64)>,
    pub description: String,
}

impl Drop for NetPair {
    fn drop(&mut self) {
        let _ = sh(&["ip", "netns", "del", &self.a]);
        let _ = sh(&["ip", "netns", "del", &self.b]);
    }
}
