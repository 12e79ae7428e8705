//! `vnav bench bus`: publish → receive latency in another process, over
//! iceoryx2 (paced at 30 Hz with the subscriber asleep until woken, and flat
//! out) and over zenoh on loopback (TCP, shared memory off) in the same run,
//! for 64 B, 640×480 gray, 1280×720 BGR and 1920×1080 BGR messages; and two
//! cameras at 60 Hz each for loss.
//!
//! The publisher stamps `sent_ns` after the message is written in place; the
//! subscriber (a `vnav-bench bench-peer` child process) takes the time on receipt.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use serde_json::{Value, json};
use vnav_bus::clock::monotonic_ns;
use vnav_schemas::frame::{FrameHeader, PIXEL_OFFSET};
use vnav_schemas::{CameraId, Envelope, PixelFormat, topics};
use zenoh::Wait;

use vnav_common::stats::{median, quantile};

use crate::report::{self, Report};

#[derive(Clone, Copy, Debug)]
pub struct Size {
    pub key: &'static str,
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
}

pub const SIZES: [Size; 4] = [
    Size { key: "64b", width: 40, height: 1, format: PixelFormat::Gray8 }, // 24 + 40 header... see payload_len
    Size { key: "640x480x1", width: 640, height: 480, format: PixelFormat::Gray8 },
    Size { key: "1280x720x3", width: 1280, height: 720, format: PixelFormat::Bgr8 },
    Size { key: "1920x1080x3", width: 1920, height: 1080, format: PixelFormat::Bgr8 },
];

impl Size {
    /// Pixel bytes; the 64 B case is a whole message of 64 bytes (envelope + header, no pixels).
    fn header(&self, seq: u64) -> FrameHeader {
        if self.key == "64b" {
            let mut h = FrameHeader::raw(seq, monotonic_ns(), CameraId::Down, PixelFormat::Gray8, 0, 0);
            h.data_len = 0;
            h
        } else {
            FrameHeader::raw(seq, monotonic_ns(), CameraId::Down, self.format, self.width, self.height)
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Regime {
    Paced,
    FlatOut,
}

/// `vnav bench bus`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(long, default_value_t = 300)]
    pub samples: usize,
}

pub fn main(a: &Args) -> Result<()> {
    let r = run(&Options { samples: a.samples, vehicle: format!("bench{}", std::process::id()) })?;
    report::emit(&r, a.json.as_deref())
}

/// The hidden `bench-peer` subcommand: the subscriber side of one measurement.
#[derive(clap::Args, Debug)]
pub struct PeerArgs {
    #[arg(long)]
    pub transport: String,
    #[arg(long)]
    pub topic: String,
    #[arg(long)]
    pub count: usize,
    #[arg(long)]
    pub regime: String,
    #[arg(long)]
    pub endpoint: Option<String>,
    #[arg(long)]
    pub no_warmup: bool,
}

pub fn peer_main(vehicle: &str, a: &PeerArgs) -> Result<()> {
    peer(&a.transport, vehicle, &a.topic, a.count, &a.regime, a.endpoint.as_deref(), !a.no_warmup)
}

pub struct Options {
    pub samples: usize,
    pub vehicle: String,
}

/// The JSON: latencies per transport, regime and size key (`"64b"`, `"640x480x1"`, …), and
/// the two 60 Hz cameras' counts.
#[derive(Debug, Serialize)]
pub struct BusBench {
    pub iceoryx2: Iceoryx2,
    pub two_cameras_60hz: Vec<CameraCount>,
    pub zenoh: Zenoh,
}

#[derive(Debug, Default, Serialize)]
pub struct Iceoryx2 {
    pub flat_out: BTreeMap<String, Latency>,
    pub paced: BTreeMap<String, Latency>,
}

#[derive(Debug, Default, Serialize)]
pub struct Zenoh {
    pub paced: BTreeMap<String, Latency>,
}

/// Publish → receive latency (µs, nearest rank) over `n` samples.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Latency {
    pub n: usize,
    pub p50_us: f64,
    pub p99_us: f64,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct CameraCount {
    pub received: u64,
    pub sent: u64,
}

fn spawn_peer(args: &[String]) -> Result<(std::process::Child, BufReader<std::process::ChildStdout>)> {
    let exe = std::env::current_exe()?;
    let mut child = Command::new(exe).arg("bench-peer").args(args).stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn()?;
    let mut out = BufReader::new(child.stdout.take().context("peer stdout")?);
    let mut line = String::new();
    out.read_line(&mut line)?;
    if line.trim() != "ready" {
        bail!("bench peer did not start: {line:?}");
    }
    Ok((child, out))
}

fn peer_result(mut child: std::process::Child, mut out: BufReader<std::process::ChildStdout>) -> Result<Vec<f64>> {
    let mut line = String::new();
    out.read_line(&mut line)?;
    child.wait()?;
    let v: Value = serde_json::from_str(&line).with_context(|| format!("peer said {line:?}"))?;
    Ok(v["latencies_us"].as_array().context("latencies")?.iter().filter_map(|x| x.as_f64()).collect())
}

fn fill(px: &mut [u8], seq: u64) {
    // Touch every byte, as a camera writing its frame would.
    px.fill(seq as u8);
}

/// iceoryx2: returns latencies in µs measured by the peer.
fn run_iceoryx2(o: &Options, size: Size, regime: Regime, topic_name: &str) -> Result<Vec<f64>> {
    let topic = topics::bench_frames(topic_name);
    let (child, out) = spawn_peer(&[
        "--transport".into(),
        "iceoryx2".into(),
        "--topic".into(),
        topic_name.into(),
        "--vehicle".into(),
        o.vehicle.clone(),
        "--count".into(),
        o.samples.to_string(),
        "--regime".into(),
        format!("{regime:?}"),
    ])?;
    let bus = vnav_bus::Bus::new(&format!("bench-pub-{}", std::process::id()), &o.vehicle)?;
    // Flat out the publisher waits for a full subscriber buffer instead of
    // discarding: every sample is measured, none is lost.
    let publisher = match regime {
        Regime::Paced => vnav_bus::FramePublisher::new(&bus, &topic)?,
        Regime::FlatOut => vnav_bus::FramePublisher::from_raw(bus.raw_publisher_blocking(&topic.spec)?),
    };
    std::thread::sleep(Duration::from_millis(200));
    let period = Duration::from_secs_f64(1.0 / 30.0);
    let start = Instant::now();
    let total = o.samples + 20; // the first 20 warm up caches and connections
    let mut seq = 0u64;
    while seq < total as u64 + 5 {
        let h = size.header(seq);
        publisher.publish(&h, |px| fill(px, seq))?;
        seq += 1;
        match regime {
            Regime::Paced => {
                let next = start + period * seq as u32;
                if let Some(d) = next.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
            }
            Regime::FlatOut => {}
        }
    }
    peer_result(child, out)
}

/// zenoh over TCP loopback with shared memory off.
fn run_zenoh(o: &Options, size: Size, port: u16) -> Result<Vec<f64>> {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let (child, out) = spawn_peer(&[
        "--transport".into(),
        "zenoh".into(),
        "--topic".into(),
        format!("bench/z{port}"),
        "--vehicle".into(),
        o.vehicle.clone(),
        "--count".into(),
        o.samples.to_string(),
        "--endpoint".into(),
        endpoint.clone(),
        "--regime".into(),
        "Paced".into(),
    ])?;
    let cfg = vnav_link::LinkConfig { mode: "peer".into(), connect: vec![endpoint], ..Default::default() }.zenoh_config()?;
    let session = zenoh::open(cfg).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    let publisher = session
        .declare_publisher(vnav_link::key(&o.vehicle, &format!("bench/z{port}")))
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    std::thread::sleep(Duration::from_millis(500));
    let period = Duration::from_secs_f64(1.0 / 30.0);
    let start = Instant::now();
    let total = o.samples + 25;
    let mut buf = vec![0u8; PIXEL_OFFSET + (size.width * size.height) as usize * size.format.bytes_per_pixel()];
    for seq in 0..total as u64 {
        let h = size.header(seq);
        fill(&mut buf[PIXEL_OFFSET..], seq);
        vnav_schemas::frame::write_frame_prefix(&mut buf, &h, monotonic_ns());
        // zenoh needs owned bytes: the copy is part of its path, stamped before it.
        publisher.put(buf.clone()).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
        let next = start + period * (seq as u32 + 1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let r = peer_result(child, out);
    let _ = session.close().wait();
    r
}

/// Two 640×480 cameras at 60 Hz for `secs`: (sent, received) per camera.
fn two_cameras(o: &Options, secs: f64) -> Result<Vec<(u64, u64)>> {
    let names = ["cam60a", "cam60b"];
    let count = (secs * 60.0) as usize;
    let mut peers = Vec::new();
    for n in names {
        peers.push(spawn_peer(&[
            "--transport".into(),
            "iceoryx2".into(),
            "--topic".into(),
            n.into(),
            "--vehicle".into(),
            o.vehicle.clone(),
            "--count".into(),
            count.to_string(),
            "--regime".into(),
            "Paced".into(),
            "--no-warmup".into(),
        ])?);
    }
    let bus = vnav_bus::Bus::new(&format!("bench-cams-{}", std::process::id()), &o.vehicle)?;
    let pubs: Vec<_> = names.iter().map(|n| vnav_bus::FramePublisher::new(&bus, &topics::bench_frames(n))).collect::<Result<_, _>>()?;
    std::thread::sleep(Duration::from_millis(300));
    let period = Duration::from_secs_f64(1.0 / 60.0);
    let start = Instant::now();
    for seq in 0..count as u64 {
        for p in &pubs {
            let h = FrameHeader::raw(seq, monotonic_ns(), CameraId::Down, PixelFormat::Gray8, 640, 480);
            p.publish(&h, |px| fill(px, seq))?;
        }
        let next = start + period * (seq as u32 + 1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let mut out = Vec::new();
    for (child, o) in peers {
        let got = peer_result(child, o)?.len() as u64;
        out.push((count as u64, got));
    }
    Ok(out)
}

fn row(v: &[f64]) -> Latency {
    Latency { p50_us: median(v), p99_us: quantile(v, 0.99), n: v.len() }
}

pub fn run(o: &Options) -> Result<BusBench> {
    let mut ice = Iceoryx2::default();
    for regime in [Regime::Paced, Regime::FlatOut] {
        let m = if regime == Regime::Paced { &mut ice.paced } else { &mut ice.flat_out };
        for s in SIZES {
            let lat = run_iceoryx2(o, s, regime, &format!("b{}-{:?}-{}", s.key, regime, std::process::id()))?;
            m.insert(s.key.into(), row(&lat));
        }
    }
    let mut zen = Zenoh::default();
    for (i, s) in SIZES.iter().enumerate() {
        let lat = run_zenoh(o, *s, 17447 + i as u16 + (std::process::id() % 500) as u16 * 8)?;
        zen.paced.insert(s.key.into(), row(&lat));
    }
    let cams = two_cameras(o, 5.0)?;
    Ok(BusBench { iceoryx2: ice, zenoh: zen, two_cameras_60hz: cams.into_iter().map(|(sent, received)| CameraCount { sent, received }).collect() })
}

impl Report for BusBench {
    fn print_table(&self) {
        println!("vnav bench bus — {}", report::machine_cores());
        println!("{:<12} {:>14} {:>14} {:>14} {:>14} {:>14} {:>10}", "size", "ipc paced p50", "ipc paced p99", "ipc flat p50", "ipc flat p99", "zenoh p50", "zenoh/ipc");
        for s in SIZES {
            let g = |m: &BTreeMap<String, Latency>, p99: bool| m.get(s.key).map_or(f64::NAN, |l| if p99 { l.p99_us } else { l.p50_us });
            let (pp50, pp99, fp50, fp99, zp50) =
                (g(&self.iceoryx2.paced, false), g(&self.iceoryx2.paced, true), g(&self.iceoryx2.flat_out, false), g(&self.iceoryx2.flat_out, true), g(&self.zenoh.paced, false));
            println!("{:<12} {:>12.1}µs {:>12.1}µs {:>12.1}µs {:>12.1}µs {:>12.1}µs {:>9.1}×", s.key, pp50, pp99, fp50, fp99, zp50, zp50 / pp50);
        }
        for (i, cam) in self.two_cameras_60hz.iter().enumerate() {
            println!("camera {} at 60 Hz (640×480): sent {}, received {}", i + 1, cam.sent, cam.received);
        }
    }
}

/// The subscriber side, in its own process: prints "ready", then one JSON
/// line with the latencies of `count` samples (after 20 warm-up samples).
pub fn peer(transport: &str, vehicle: &str, topic: &str, count: usize, regime: &str, endpoint: Option<&str>, warmup: bool) -> Result<()> {
    let warm = if warmup { 20 } else { 0 };
    let mut lat = Vec::with_capacity(count);
    let deadline = Instant::now() + Duration::from_secs(60);
    let take = |bytes: &[u8], seen: &mut usize, lat: &mut Vec<f64>| {
        let now = monotonic_ns();
        if let Ok((e, _)) = Envelope::parse(bytes) {
            *seen += 1;
            if *seen > warm {
                lat.push(now.saturating_sub(e.sent_ns) as f64 / 1e3);
            }
        }
    };
    let mut seen = 0usize;
    match transport {
        "iceoryx2" => {
            let bus = vnav_bus::Bus::new(&format!("bench-peer-{}", std::process::id()), vehicle)?;
            let sub = bus.raw_subscriber(&topics::bench_frames(topic).spec)?;
            println!("ready");
            while lat.len() < count && Instant::now() < deadline {
                if let Some(s) = sub.try_recv()? {
                    take(&s, &mut seen, &mut lat);
                } else if regime == "Paced" {
                    // Asleep until the publisher's event wakes us: how a flight runs.
                    sub.wait(Duration::from_millis(200))?;
                } else {
                    std::hint::spin_loop();
                }
            }
        }
        "zenoh" => {
            let ep = endpoint.context("--endpoint")?.to_string();
            let cfg = vnav_link::LinkConfig { mode: "peer".into(), listen: vec![ep], ..Default::default() }.zenoh_config()?;
            let session = zenoh::open(cfg).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
            let sub = session.declare_subscriber(vnav_link::key(vehicle, topic)).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
            println!("ready");
            while lat.len() < count && Instant::now() < deadline {
                if let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(200)) {
                    take(&s.payload().to_bytes(), &mut seen, &mut lat);
                }
            }
        }
        t => bail!("unknown transport {t}"),
    }
    println!("{}", json!({ "latencies_us": lat }));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_json_has_the_benchmarks_layout() {
        let mut ice = Iceoryx2::default();
        ice.paced.insert("64b".into(), row(&[3.0, 1.0, 2.0]));
        let r = BusBench { iceoryx2: ice, two_cameras_60hz: vec![CameraCount { sent: 300, received: 299 }], zenoh: Zenoh::default() };
        let v = serde_json::to_value(&r).unwrap();
        let keys = |v: &serde_json::Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        assert_eq!(keys(&v), ["iceoryx2", "two_cameras_60hz", "zenoh"]);
        assert_eq!(keys(&v["iceoryx2"]), ["flat_out", "paced"]);
        assert_eq!(keys(&v["zenoh"]), ["paced"]);
        assert_eq!(keys(&v["iceoryx2"]["paced"]["64b"]), ["n", "p50_us", "p99_us"]);
        // Nearest rank: the median of three is the second smallest.
        assert_eq!(v["iceoryx2"]["paced"]["64b"]["p50_us"], 2.0);
        assert_eq!(v["two_cameras_60hz"][0], serde_json::json!({"received": 299, "sent": 300}));
    }
}
