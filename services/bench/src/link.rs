//! `vnav bench link`: the seed's split over a Wi-Fi-like link, measured. Two hosts are two
//! network namespaces joined by a veth pair: the drone (the simulator in real time, standing
//! in for the camera, and its bridge with `deploy/link/drone-seed.toml`) and the ground PC (a
//! probe that is what the ground's bridge is to the link: a zenoh peer connecting to the
//! drone, taking every topic and turning the JPEG frames back into pixels; it sends
//! `controller/command` at 30 Hz with the QoS the bridge gives commands). Once over a clean
//! veth, once as Wi-Fi: 5 % loss, 30 ± 10 ms, 10 Mbit/s on both ends (`tc netem`; where the
//! kernel has no netem, iptables loss + tc tbf + a delay proxy, as the system tests do). That
//! emulation is kinder than a radio in one way: the proxy holds the bytes between two TCP
//! connections, so the TCP that crosses the lossy hop measures a round trip without the
//! proxy's delay and recovers a lost segment sooner than it would over 30 ms each way.
//!
//! The link is the shipped one: with `[link.tls]` in the drone's link config (as shipped) the
//! bench makes its own CA and identities (deploy/certs/make-certs.sh into a temp dir), the
//! drone listens on `tls/` with its access control, and the probe is the `ground` identity
//! with the ground's link config (`deploy/link/ground-seed.toml`: its imports, its ACL).
//! Each condition is run `repeats` times; the figures are the medians.
//!
//! Figures: frames per second and latency (exposure → decoded on the ground) per camera,
//! command latency ground → the drone's bus (where the gateway takes it), bandwidth per topic
//! on the link (bytes as they travel, JPEG for frames). CLOCK_MONOTONIC is one clock for both
//! namespaces, so the latencies are differences of stamps. Run as root (namespaces, tc).
//! Commands that never arrive are counted (`commands_lost`), not hidden in the quantiles.
//!
//! Diagnostics (environment): `VNAV_BENCH_LINK_RTO_MIN_MS` sets a TCP `rto_min` on the link's
//! route on both hosts (said in `impairment`); `VNAV_BENCH_LINK_DUMP=PATH` writes each
//! received command's sequence number and latency to `PATH.false` (clean) / `PATH.true`.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use serde_json::{Value, json};
use vnav_bus::clock::monotonic_ns;
use vnav_schemas::frame::decode_frame;
use vnav_schemas::{ControllerCommand, Stamp, TopicClass, topics};
use zenoh::Wait;

use vnav::fly::split::{link_tls_of, tls_from};
use vnav::launch::{self, resolve_command};
use vnav_common::stats::{median, quantile};

use crate::report::{self, Report};

/// `vnav bench link`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Seconds measured per link condition.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// The drone's setup (its simulator's scenario).
    #[arg(long, default_value = "deploy/drone-seed.toml")]
    pub setup: PathBuf,
    /// The drone's link config.
    #[arg(long, default_value = "deploy/link/drone-seed.toml")]
    pub link: PathBuf,
    /// The ground's link config (the probe's imports, identity and access control).
    #[arg(long, default_value = "deploy/link/ground-seed.toml")]
    pub ground_link: PathBuf,
    /// Runs per link condition: the figures are their medians.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
}

pub fn main(a: &Args) -> Result<()> {
    let o = Options {
        seconds: a.seconds,
        setup: a.setup.clone(),
        link: a.link.clone(),
        ground_link: a.ground_link.clone(),
        repeats: a.repeats,
        vehicle: format!("benchlink{}", std::process::id()),
    };
    report::emit(&LinkBench { medians: run(&o)? }, a.json.as_deref())
}

/// The hidden `bench-link-probe` subcommand: the ground side, run inside the ground's
/// network namespace.
#[derive(clap::Args, Debug)]
pub struct ProbeArgs {
    #[arg(long)]
    pub seconds: f64,
}

pub struct Options {
    /// Seconds measured per condition (after the link is up and 2 s of warm-up).
    pub seconds: f64,
    /// The drone's deploy file (its sim's scenario) and link config.
    pub setup: PathBuf,
    pub link: PathBuf,
    /// The ground's link config (the probe's imports, TLS identity and access control).
    pub ground_link: PathBuf,
    /// Runs per condition (the figures are their medians).
    pub repeats: usize,
    pub vehicle: String,
}

/// The link conditions, in the JSON's keys.
const CONDITIONS: [(&str, Option<Impair>); 2] = [("clean", None), ("netem", Some(Impair { loss_pct: 5.0, delay_ms: 30, jitter_ms: 10, rate_mbit: 10 }))];

#[derive(Clone, Copy, Debug)]
struct Impair {
    loss_pct: f64,
    delay_ms: u64,
    jitter_ms: u64,
    rate_mbit: u64,
}

/// The emulated link's queue (tc tbf `latency`), see [`Hosts::impair`].
const QUEUE_MS: u64 = 50;

/// `VNAV_BENCH_LINK_RTO_MIN_MS`: a TCP `rto_min` on both hosts' route of the link (an OS
/// setting a deployment may make; Linux's default floor is 200 ms), said in the figures'
/// `impairment` when set.
fn rto_min_ms() -> Option<u64> {
    std::env::var("VNAV_BENCH_LINK_RTO_MIN_MS").ok().and_then(|v| v.parse().ok())
}

fn sh(args: &[&str]) -> Result<()> {
    let o = Command::new(args[0]).args(&args[1..]).output().with_context(|| format!("running {}", args.join(" ")))?;
    if !o.status.success() {
        bail!("{}: {}", args.join(" "), String::from_utf8_lossy(&o.stderr).trim());
    }
    Ok(())
}

/// Two network namespaces joined by veth, removed on drop.
struct Hosts {
    drone: String,
    ground: String,
    drone_addr: String,
    devs: [String; 2],
}

impl Hosts {
    fn create() -> Result<Hosts> {
        let id = std::process::id() % 200 + 20;
        let h = Hosts {
            drone: format!("vnbld{id}"),
            ground: format!("vnblg{id}"),
            drone_addr: format!("10.214.{id}.1"),
            devs: [format!("vbld{id}"), format!("vblg{id}")],
        };
        for ns in [&h.drone, &h.ground] {
            let _ = sh(&["ip", "netns", "del", ns]);
            sh(&["ip", "netns", "add", ns]).context("making a network namespace (vnav bench link runs as root)")?;
        }
        sh(&["ip", "link", "add", &h.devs[0], "netns", &h.drone, "type", "veth", "peer", "name", &h.devs[1], "netns", &h.ground])?;
        for (ns, dev, addr) in [(&h.drone, &h.devs[0], h.drone_addr.clone()), (&h.ground, &h.devs[1], format!("10.214.{id}.2"))] {
            sh(&["ip", "-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev])?;
            sh(&["ip", "-n", ns, "link", "set", dev, "up"])?;
            sh(&["ip", "-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(h)
    }

    /// The Wi-Fi condition: tc netem on both ends; without netem in the kernel, the loss by
    /// iptables' statistic match, the rate by tc tbf, and the delay by a delay proxy on the
    /// ground (`vnav-testpeer delay-proxy`, as the system tests do): returns (delay, jitter)
    /// for that proxy then, and what was applied, in words.
    fn impair(&self, i: Impair) -> Result<(Option<(u64, u64)>, String)> {
        let netem = [(&self.drone, &self.devs[0]), (&self.ground, &self.devs[1])].iter().try_for_each(|(ns, dev)| {
            sh(&[
                "ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root", "netem", "delay", &format!("{}ms", i.delay_ms),
                &format!("{}ms", i.jitter_ms), "loss", &format!("{}%", i.loss_pct), "rate", &format!("{}mbit", i.rate_mbit),
            ])
        });
        let what = format!("{}% loss, {}±{} ms, {} Mbit/s", i.loss_pct, i.delay_ms, i.jitter_ms, i.rate_mbit);
        if netem.is_ok() {
            return Ok((None, format!("tc netem on both ends: {what}")));
        }
        for (ns, dev) in [(&self.drone, &self.devs[0]), (&self.ground, &self.devs[1])] {
            // At most 50 ms of queue at the rate: a Wi-Fi driver's AQM (mac80211's fq_codel
            // aims at 20 ms) keeps about this much; a longer tail-drop queue is bufferbloat
            // that holds the drone's ACKs of the commands behind seconds of frames.
            sh(&["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root", "tbf", "rate", &format!("{}mbit", i.rate_mbit), "burst", "32kbit", "latency", &format!("{QUEUE_MS}ms")])?;
            if let Some(rto) = rto_min_ms() {
                let net = format!("{}.0/24", self.drone_addr.rsplit_once('.').map(|(n, _)| n).unwrap_or(&self.drone_addr));
                sh(&["ip", "-n", ns, "route", "replace", &net, "dev", dev, "rto_min", &format!("{rto}ms")])?;
            }
            sh(&[
                "ip", "netns", "exec", ns, "iptables", "-A", "INPUT", "-i", dev, "-m", "statistic", "--mode", "random", "--probability",
                &format!("{}", i.loss_pct / 100.0), "-j", "DROP",
            ])?;
        }
        let why = netem.unwrap_err().to_string();
        let how = format!(
            "NOT tc netem (this kernel has none: {why}); emulated: {}% loss per direction by iptables statistic, {} Mbit/s by tc tbf ({QUEUE_MS} ms queue), {}±{} ms by a userspace delay proxy on the ground (vnav-testpeer delay-proxy){}",
            i.loss_pct,
            i.rate_mbit,
            i.delay_ms,
            i.jitter_ms,
            rto_min_ms().map(|r| format!("; TCP rto_min {r} ms on the link's route")).unwrap_or_default()
        );
        eprintln!("bench link: {how}");
        Ok((Some((i.delay_ms, i.jitter_ms)), how))
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = sh(&["ip", "netns", "del", &self.drone]);
        let _ = sh(&["ip", "netns", "del", &self.ground]);
    }
}

/// A child stopped (SIGTERM, then SIGKILL) on drop.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(Some(_)) = self.0.try_wait() {
            return; // already reaped: its pid may be another process's now
        }
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn in_netns(ns: &str, binary: &Path) -> Command {
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns]).arg(binary);
    c
}

/// The scenario the drone's setup flies (its sim's `--scenario`).
fn scenario_of(setup: &Path) -> Result<String> {
    let d = launch::DeployFile::load(setup)?;
    let sim = d.services.iter().find(|s| s.command.ends_with("vnav-sim")).with_context(|| format!("{} runs no vnav-sim", setup.display()))?;
    let i = sim.args.iter().position(|a| a == "--scenario").with_context(|| format!("{}: the sim has no --scenario", setup.display()))?;
    sim.args.get(i + 1).cloned().context("--scenario without a value")
}

pub fn run(o: &Options) -> Result<Value> {
    if o.repeats == 0 {
        bail!("--repeats must be ≥ 1");
    }
    let root = launch::project_root(&o.setup);
    let scenario = scenario_of(&o.setup)?;
    let mut out = serde_json::Map::new();
    for (name, impair) in CONDITIONS {
        let mut runs = Vec::new();
        // A run that fails (a process of the link died: zenoh 1.10's TLS link has a known data
        // race, eclipse-zenoh/zenoh#2557) is said and counted, and run again, up to `repeats`
        // failures per condition.
        let mut failures: Vec<String> = Vec::new();
        while runs.len() < o.repeats {
            let k = runs.len() + 1;
            eprintln!(
                "bench link: {name} link{}, run {k}/{}",
                impair.map(|i| format!(" ({}% loss, {}±{} ms, {} Mbit/s)", i.loss_pct, i.delay_ms, i.jitter_ms, i.rate_mbit)).unwrap_or_default(),
                o.repeats
            );
            match one_condition(o, &root, &scenario, impair) {
                Ok(r) => {
                    eprintln!("bench link: {name} run {k}: {r}");
                    runs.push(r);
                }
                Err(e) if failures.len() < o.repeats => {
                    eprintln!("bench link: {name} run {k} FAILED, run again: {e:#}");
                    failures.push(format!("{e:#}"));
                }
                Err(e) => return Err(e.context(format!("{name}: {} runs failed", failures.len() + 1))),
            }
        }
        let mut m = median_of(&runs);
        if let Some(obj) = m.as_object_mut() {
            obj.insert("runs".into(), json!(runs.len()));
            obj.insert("failed_runs".into(), json!(failures));
        }
        out.insert(name.to_string(), m);
    }
    Ok(Value::Object(out))
}

/// The median of each number (and of each number in nested objects, e.g. the bandwidth per
/// topic) over `runs`; a key missing from a run is left out of that key's median.
fn median_of(runs: &[Value]) -> Value {
    let mut keys: Vec<&String> = runs.iter().filter_map(|r| r.as_object()).flat_map(|o| o.keys()).collect();
    keys.sort();
    keys.dedup();
    let mut out = serde_json::Map::new();
    for k in keys {
        let vals: Vec<&Value> = runs.iter().filter_map(|r| r.get(k)).collect();
        if vals.iter().all(|v| v.is_object()) {
            let inner: Vec<Value> = vals.into_iter().cloned().collect();
            out.insert(k.clone(), median_of(&inner));
        } else {
            let nums: Vec<f64> = vals.iter().filter_map(|v| v.as_f64()).collect();
            let same = vals.windows(2).all(|w| w[0] == w[1]);
            out.insert(
                k.clone(),
                match (nums.is_empty(), same) {
                    (false, _) => json!(median(&nums)),
                    // Text (how the link was impaired): kept when every run says the same.
                    (true, true) => vals[0].clone(),
                    (true, false) => Value::Null,
                },
            );
        }
    }
    Value::Object(out)
}

/// Certificates for one condition (make-certs.sh: a CA, the drone naming `drone_addr`, the
/// ground) and the `[link.tls]` tables of both sides with them, when the drone's link config
/// is secured; `None` for a plain link.
fn secure_link(o: &Options, root: &Path, dir: &Path, drone_addr: &str) -> Result<Option<(toml::Table, toml::Table)>> {
    let (Some(drone), ground) = (link_tls_of(&root.join(&o.link))?, link_tls_of(&root.join(&o.ground_link))?) else {
        return Ok(None);
    };
    let ground = ground.with_context(|| format!("{} is secured and {} not: both or neither", o.link.display(), o.ground_link.display()))?;
    let script = root.join("deploy/certs/make-certs.sh");
    let out = Command::new("bash").arg(&script).arg(dir).arg(format!("drone=IP:{drone_addr}")).arg("ground").output().with_context(|| format!("running {}", script.display()))?;
    if !out.status.success() {
        bail!("{} failed: {}", script.display(), String::from_utf8_lossy(&out.stderr).trim());
    }
    Ok(Some((tls_from(drone, dir)?, tls_from(ground, dir)?)))
}

/// `VNAV_CONFIG_SET` for a bridge: its `[link]` endpoints (and TLS files).
fn link_overrides(endpoints: (&str, Vec<String>), tls: Option<&toml::Table>) -> String {
    let mut link = toml::Table::new();
    link.insert(endpoints.0.into(), toml::Value::Array(endpoints.1.into_iter().map(toml::Value::String).collect()));
    if let Some(t) = tls {
        link.insert("tls".into(), toml::Value::Table(t.clone()));
    }
    let mut set = toml::Table::new();
    set.insert("link".into(), toml::Value::Table(link));
    launch::inline_table(&set)
}

fn one_condition(o: &Options, root: &Path, scenario: &str, impair: Option<Impair>) -> Result<Value> {
    let hosts = Hosts::create()?;
    let (proxy_delay, impairment) = match impair {
        Some(i) => hosts.impair(i)?,
        None => (None, "none (a clean veth)".to_string()),
    };
    let run_dir = std::env::temp_dir().join(format!("vnav-bench-link-{}", std::process::id()));
    let certs = run_dir.join("certs");
    std::fs::create_dir_all(&certs)?;
    let tls = secure_link(o, root, &certs, &hosts.drone_addr)?;
    let scheme = if tls.is_some() { "tls" } else { "tcp" };
    let quiet = |c: &mut Command| {
        c.current_dir(root).env("VNAV_VEHICLE", &o.vehicle).env("VNAV_RUN_DIR", &run_dir).env("RUST_LOG", "warn").stdin(Stdio::null()).stdout(Stdio::null());
    };
    // The drone: the camera (the simulator, real time) and its bridge.
    let mut c = in_netns(&hosts.drone, &resolve_command("vnav-sim"));
    c.args(["--scenario", scenario, "--clock", "realtime", "--mavlink", "udpin:127.0.0.1:14540"]);
    quiet(&mut c);
    let _sim = Proc(c.spawn().context("starting vnav-sim")?);
    let endpoint = format!("{scheme}/{}:7447", hosts.drone_addr);
    let mut c = in_netns(&hosts.drone, &resolve_command("vnav-bridge"));
    quiet(&mut c);
    c.env("VNAV_CONFIG", root.join(&o.link)).env(vnav_bus::config::OVERRIDES_ENV, link_overrides(("listen", vec![endpoint.clone()]), tls.as_ref().map(|t| &t.0)));
    let _bridge = Proc(c.spawn().context("starting vnav-bridge")?);

    // The gateway's side of the commands: the drone's bus.
    let node = vnav_bus::Node::with(&format!("benchlink{}", std::process::id()), &o.vehicle, None, 0)?;
    let commands = node.subscribe(&topics::CONTROLLER_COMMAND)?;
    let down = node.subscribe_frames(&topics::CAMERA_DOWN)?;

    // The ground: the probe, in the ground's namespace (through the delay proxy when netem is missing).
    let mut _proxy = None;
    let connect = match proxy_delay {
        None => endpoint.clone(),
        Some((d, j)) => {
            let mut c = in_netns(&hosts.ground, &resolve_command("vnav-testpeer"));
            c.args(["delay-proxy", "127.0.0.1:17447", &format!("{}:7447", hosts.drone_addr), &d.to_string(), &j.to_string()]);
            quiet(&mut c);
            _proxy = Some(Proc(c.spawn().context("starting the delay proxy (vnav-testpeer, built with the workspace's binaries)")?));
            format!("{scheme}/127.0.0.1:17447")
        }
    };
    let exe = std::env::current_exe()?;
    let mut c = in_netns(&hosts.ground, &exe);
    c.args(["bench-link-probe", "--seconds", &o.seconds.to_string()]);
    c.current_dir(root).env("VNAV_VEHICLE", &o.vehicle).env("RUST_LOG", "warn").stdin(Stdio::null()).stdout(Stdio::piped());
    // The ground's link config, meeting the drone here (with this run's certificates).
    c.env("VNAV_CONFIG", root.join(&o.ground_link)).env(vnav_bus::config::OVERRIDES_ENV, link_overrides(("connect", vec![connect]), tls.as_ref().map(|t| &t.1)));
    let mut probe = c.spawn().context("starting the ground probe")?;
    let stdout = probe.stdout.take().context("probe stdout")?;
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    let mut probe = Proc(probe);
    let mut latencies = Vec::new();
    let mut seqs = Vec::new();
    let mut source_frames = 0u64;
    let (mut measuring_since, mut result) = (None::<Instant>, None);
    let deadline = Instant::now() + Duration::from_secs_f64(o.seconds + 90.0);
    while result.is_none() && Instant::now() < deadline {
        while let Some(cmd) = commands.recv()? {
            let now = monotonic_ns();
            latencies.push(now.saturating_sub(cmd.stamp.stamp_ns) as f64 * 1e-6);
            seqs.push(cmd.stamp.seq);
            measuring_since.get_or_insert_with(Instant::now);
        }
        while let Some(f) = down.recv()? {
            if measuring_since.is_some() {
                source_frames += 1;
            }
            drop(f);
        }
        match rx.try_recv() {
            Ok(line) if line.starts_with('{') => result = Some(serde_json::from_str::<Value>(&line)?),
            // Polled every 2 ms: at most 2 ms (1 ms on average) of each command's latency.
            Ok(_) | Err(mpsc::TryRecvError::Empty) => std::thread::sleep(Duration::from_millis(2)),
            Err(mpsc::TryRecvError::Disconnected) => {
                let status = probe.0.wait().map(|s| s.to_string()).unwrap_or_else(|e| e.to_string());
                bail!("the ground probe ended without figures ({status}; its stderr above says why)")
            }
        }
    }
    drop(probe);
    let mut r = result.context("the ground probe did not finish in time")?;
    let source_fps = measuring_since.map(|t| source_frames as f64 / t.elapsed().as_secs_f64().max(1e-9)).unwrap_or(0.0);
    let _ = std::fs::remove_dir_all(&run_dir);
    if latencies.is_empty() {
        bail!("no command crossed the link");
    }
    let obj = r.as_object_mut().context("probe figures")?;
    obj.insert("command_latency_ms_p50".into(), json!(quantile(&latencies, 0.5)));
    obj.insert("command_latency_ms_p99".into(), json!(quantile(&latencies, 0.99)));
    obj.insert("command_latency_ms_p90".into(), json!(quantile(&latencies, 0.9)));
    obj.insert("command_latency_ms_p95".into(), json!(quantile(&latencies, 0.95)));
    if let Ok(dump) = std::env::var("VNAV_BENCH_LINK_DUMP") {
        let _ = std::fs::write(format!("{dump}.{}", impair.is_some()), seqs.iter().zip(&latencies).map(|(s, l)| format!("{s} {l:.2}\n")).collect::<String>());
    }
    obj.insert("commands_received".into(), json!(latencies.len()));
    // Sent and never received (gaps in the sequence; not the few still on the way at the end):
    // they have no latency, so the quantiles above do not see them.
    obj.insert("commands_lost".into(), json!(gaps(&seqs)));
    obj.insert("camera_down_source_fps".into(), json!(source_fps));
    obj.insert("impairment".into(), json!(impairment));
    obj.insert("secured".into(), json!(if tls.is_some() { "mutual TLS + access control" } else { "plain tcp" }));
    Ok(r)
}

/// How many sequence numbers between the first and the last of `seqs` never came.
fn gaps(seqs: &[u64]) -> u64 {
    let (Some(lo), Some(hi)) = (seqs.iter().min(), seqs.iter().max()) else { return 0 };
    let mut seen: Vec<u64> = seqs.to_vec();
    seen.sort_unstable();
    seen.dedup();
    (hi - lo + 1).saturating_sub(seen.len() as u64)
}

/// The result: per condition (`clean`, `netem`), the medians over the runs of every figure
/// the probe and the drone's side measured (the table shows them); the JSON is
/// [`LinkJson`].
pub struct LinkBench {
    pub medians: Value,
}

/// The JSON layout: per condition the five figures, nothing else.
#[derive(Debug, Serialize)]
pub struct LinkJson {
    pub clean: LinkFigures,
    pub netem: LinkFigures,
}

/// Medians over the runs; `None` (null) where no run had the figure.
#[derive(Debug, Serialize)]
pub struct LinkFigures {
    /// Per topic (kbit/s on the link).
    pub bandwidth_kbit: Option<BTreeMap<String, Option<f64>>>,
    pub camera_down_fps: Option<f64>,
    pub camera_front_fps: Option<f64>,
    pub command_latency_ms_p50: Option<f64>,
    pub command_latency_ms_p99: Option<f64>,
}

pub fn json_layout(r: &Value) -> LinkJson {
    let of = |name: &str| {
        let c = &r[name];
        LinkFigures {
            bandwidth_kbit: c["bandwidth_kbit"].as_object().map(|m| m.iter().map(|(k, v)| (k.clone(), v.as_f64())).collect()),
            camera_down_fps: c["camera_down_fps"].as_f64(),
            camera_front_fps: c["camera_front_fps"].as_f64(),
            command_latency_ms_p50: c["command_latency_ms_p50"].as_f64(),
            command_latency_ms_p99: c["command_latency_ms_p99"].as_f64(),
        }
    };
    LinkJson { clean: of(CONDITIONS[0].0), netem: of(CONDITIONS[1].0) }
}

impl Serialize for LinkBench {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        json_layout(&self.medians).serialize(s)
    }
}

impl Report for LinkBench {
    fn print_table(&self) {
        let r = &self.medians;
        let f = |v: &Value| v.as_f64().map(|x| format!("{x:.1}")).unwrap_or_else(|| "-".into());
        for c in ["clean", "netem"] {
            println!("{c}: link {}, impairment {}, medians of {} runs", r[c]["secured"].as_str().unwrap_or("?"), r[c]["impairment"].as_str().unwrap_or("?"), r[c]["runs"]);
            for f in r[c]["failed_runs"].as_array().into_iter().flatten() {
                println!("{c}: a failed run (run again): {}", f.as_str().unwrap_or("?"));
            }
        }
        println!();
        println!("| figure | clean | netem (5 % loss, 30±10 ms, 10 Mbit/s) | target (netem) |");
        println!("|---|---|---|---|");
        let row = |label: &str, key: &str, target: &str| println!("| {label} | {} | {} | {target} |", f(&r["clean"][key]), f(&r["netem"][key]));
        row("downward camera on the ground (frames/s)", "camera_down_fps", "≥ 15");
        row("downward camera at the source (frames/s)", "camera_down_source_fps", "");
        row("downward frame latency p50 (ms)", "camera_down_latency_ms_p50", "");
        row("downward frame latency p99 (ms)", "camera_down_latency_ms_p99", "");
        row("frontal camera on the ground (frames/s)", "camera_front_fps", "");
        row("frontal frame latency p50 (ms)", "camera_front_latency_ms_p50", "");
        row("command latency ground → drone bus p50 (ms)", "command_latency_ms_p50", "");
        row("command latency ground → drone bus p99 (ms)", "command_latency_ms_p99", "≤ 100");
        row("commands lost on the link (of ~30/s)", "commands_lost", "");
        row("connections the commands are sent over (paths)", "command_paths", "");
        let mut topics: Vec<String> = Vec::new();
        for c in ["clean", "netem"] {
            if let Some(m) = r[c]["bandwidth_kbit"].as_object() {
                topics.extend(m.keys().filter(|k| !topics.contains(k)).cloned().collect::<Vec<_>>());
            }
        }
        topics.sort();
        for t in topics {
            println!("| bandwidth {t} (kbit/s) | {} | {} | |", f(&r["clean"]["bandwidth_kbit"][&t]), f(&r["netem"]["bandwidth_kbit"][&t]));
        }
}
}

/// Per-topic tally of what the ground receives.
#[derive(Default)]
struct Tally {
    bytes: u64,
    messages: u64,
    latencies_ms: Vec<f64>,
}

/// `vnav-bench bench-link-probe`: the ground side (see the module docs), on the ground's link
/// config (`VNAV_CONFIG` and `VNAV_CONFIG_SET`, as a bridge reads it): subscribes to its
/// imports, sends commands. Prints one JSON line.
pub fn probe(vehicle: &str, seconds: f64) -> Result<()> {
    let path = std::env::var_os("VNAV_CONFIG").map(PathBuf::from);
    let set = std::env::var(vnav_bus::config::OVERRIDES_ENV).ok();
    let mut file: vnav_link::config::BridgeFile = vnav_bus::config::load_with_overrides(path.as_deref(), set.as_deref())?;
    // Only the link: the probe is not the ground station (no heartbeat, nothing it listens on).
    file.link.listen.clear();
    file.link.ground_link = None;
    let connect = file.link.connect.join(",");
    // As the ground's bridge opens them: one session per path its exports ask for.
    let sessions = vnav_link::bridge::open_sessions(&file.link)?;
    let session = &sessions[0];
    let (tx, rx) = mpsc::sync_channel::<(String, Vec<u8>)>(4096);
    let mut subs = Vec::new();
    // Each of the ground's imports (a subscription to everything would match no access grant).
    for pattern in &file.link.import {
        let tx = tx.clone();
        let sub = session
            .declare_subscriber(vnav_link::import_key(vehicle, pattern))
            .callback(move |s| {
                let _ = tx.try_send((s.key_expr().to_string(), s.payload().to_bytes().into_owned()));
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribing to {pattern}: {e}"))?;
        subs.push(sub);
    }
    drop(tx);
    // With the QoS the ground's bridge gives its commands (its export's, else the class's).
    let spec = &topics::CONTROLLER_COMMAND.spec;
    let export = file.link.export.iter().find(|e| e.topic == spec.name).cloned().unwrap_or_else(|| vnav_link::config::Export::of(&spec.name));
    let publisher = vnav_link::bridge::Paths::declare(&sessions, vehicle, spec, &export)?;
    // Up: the first frame from the drone; then 2 s of warm-up; then the measurement.
    let up_deadline = Instant::now() + Duration::from_secs(60);
    let mut up = None;
    let mut tallies: BTreeMap<String, Tally> = BTreeMap::new();
    let mut window: Option<Instant> = None;
    let mut seq = 0;
    let mut next_cmd = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(2)) {
            Ok((key, bytes)) => {
                let now = monotonic_ns();
                let Some(topic) = vnav_link::topic_of_key(vehicle, &key) else { continue };
                let Some(spec) = topics::spec_by_name(topic) else { continue };
                if spec.class == TopicClass::Frame {
                    up.get_or_insert_with(Instant::now);
                }
                if window.is_none() {
                    continue;
                }
                let t = tallies.entry(topic.to_string()).or_default();
                t.bytes += bytes.len() as u64;
                t.messages += 1;
                if spec.class == TopicClass::Frame {
                    // As the ground's bridge does: check, and the JPEG back to pixels.
                    let raw = vnav_link::bridge::check_incoming(&spec, &bytes)?;
                    let (_, h, _) = decode_frame(&raw)?;
                    t.latencies_ms.push(monotonic_ns().max(now).saturating_sub(h.stamp_ns) as f64 * 1e-6);
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => bail!("zenoh subscriber closed"),
        }
        match (up, window) {
            (None, _) if Instant::now() > up_deadline => bail!("no frame from the drone at {connect} within 60 s"),
            (Some(t), None) if t.elapsed() >= Duration::from_secs(2) => window = Some(Instant::now()),
            (_, Some(w)) if w.elapsed().as_secs_f64() >= seconds => break,
            _ => {}
        }
        if window.is_some() && Instant::now() >= next_cmd {
            seq += 1;
            let cmd = ControllerCommand { stamp: Stamp { seq, stamp_ns: monotonic_ns() }, ..Default::default() };
            publisher.put(vnav_schemas::encode(&cmd, monotonic_ns()))?;
            next_cmd += Duration::from_millis(33);
        }
    }
    let secs = window.map(|w| w.elapsed().as_secs_f64()).unwrap_or(seconds);
    let fps = |t: &str| tallies.get(t).map(|x| x.messages as f64 / secs).unwrap_or(0.0);
    let lat = |t: &str, q: f64| tallies.get(t).map(|x| quantile(&x.latencies_ms, q)).filter(|v| v.is_finite());
    let bandwidth: BTreeMap<&String, f64> = tallies.iter().map(|(k, t)| (k, t.bytes as f64 * 8.0 / 1000.0 / secs)).collect();
    let r = json!({
        "camera_down_fps": fps("camera/down/frame"),
        "camera_front_fps": fps("camera/front/frame"),
        "camera_down_latency_ms_p50": lat("camera/down/frame", 0.5),
        "camera_down_latency_ms_p99": lat("camera/down/frame", 0.99),
        "camera_front_latency_ms_p50": lat("camera/front/frame", 0.5),
        "bandwidth_kbit": bandwidth,
        "commands_sent": seq,
        "command_paths": export.paths,
        "seconds": secs,
    });
    println!("{r}");
    for s in sessions {
        let _ = s.close().wait();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_json_has_exactly_the_issues_layout() {
        let one = json!({"camera_down_fps": 29.5, "camera_front_fps": 14.8, "command_latency_ms_p50": 31.0, "command_latency_ms_p99": 60.0,
            "bandwidth_kbit": {"camera/down/frame": 2900.0}, "commands_sent": 300, "camera_down_latency_ms_p50": 40.0});
        let j = serde_json::to_value(json_layout(&json!({"clean": one, "netem": one}))).unwrap();
        let keys: Vec<&String> = j.as_object().unwrap().keys().collect();
        assert_eq!(keys, ["clean", "netem"]);
        let mut k: Vec<&String> = j["netem"].as_object().unwrap().keys().collect();
        k.sort();
        assert_eq!(k, ["bandwidth_kbit", "camera_down_fps", "camera_front_fps", "command_latency_ms_p50", "command_latency_ms_p99"]);
        assert_eq!(j["clean"]["bandwidth_kbit"]["camera/down/frame"], 2900.0);
    }

    #[test]
    fn the_figures_are_medians_over_the_runs_per_topic_too() {
        let runs = [
            json!({"camera_down_fps": 20.0, "bandwidth_kbit": {"a": 1.0, "b": 5.0}}),
            json!({"camera_down_fps": 10.0, "bandwidth_kbit": {"a": 3.0}}),
            json!({"camera_down_fps": 30.0, "bandwidth_kbit": {"a": 2.0, "b": 7.0}, "x": "text"}),
        ];
        let m = median_of(&runs);
        assert_eq!(m["camera_down_fps"], 20.0);
        assert_eq!(m["bandwidth_kbit"]["a"], 2.0);
        assert_eq!(m["bandwidth_kbit"]["b"], 5.0, "over the runs that have it (the lower middle of two)");
        assert_eq!(m["x"], "text", "text the runs agree on is kept");
        assert!(median_of(&[json!({"x": "a"}), json!({"x": "b"})])["x"].is_null());
    }

    #[test]
    fn lost_commands_are_the_gaps_in_the_sequence() {
        assert_eq!(gaps(&[1, 2, 3, 4]), 0);
        assert_eq!(gaps(&[3, 1, 7, 2]), 3, "4, 5 and 6 never came");
        assert_eq!(gaps(&[5, 5, 6]), 0);
        assert_eq!(gaps(&[]), 0);
    }

    #[test]
    fn the_scenario_comes_from_the_drones_setup() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/drone-seed.toml");
        assert!(scenario_of(&p).unwrap().ends_with(".toml"));
        assert!(scenario_of(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/ground-seed.toml")).is_err(), "no sim on the ground");
    }
}
