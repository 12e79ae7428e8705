//! `vnav-camera`: a camera device, video file or EuRoC folder → `camera/down/frame` (or
//! `camera/front/frame`), zero-copy, with exposure stamps. See the crate docs and
//! `deploy/config/camera-down.toml`.
//!
//! Usage: `vnav-camera [--config FILE] [--source SRC] [--camera down|front]`
//! (`--source` / `--camera` override the config). The service is named
//! `camera-down` / `camera-front` (its heartbeat is `health/camera-<side>`).
//! Exit status: 0 at the end of a file, 1 when the source cannot be opened or is lost.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use vnav_bus::clock::monotonic_ns;
use vnav_bus::node::Input;
use vnav_bus::{Event, Flow, Node, Subscriber};
use vnav_camera::pacing::{ConsumerGate, Gate, PacingMode, RealTimePacer, StampMap};
use vnav_camera::source::{self, FrameSource, SourceFrame, StampClock};
use vnav_camera::{CameraServiceConfig, CameraSide};
use vnav_schemas::frame::MAX_FRAME_BYTES;
use vnav_schemas::{FrameHeader, ObstacleState, VoPose, topics};

/// A topic whose messages answer a frame (their `frame_seq`).
enum Consumer {
    Vo(Subscriber<VoPose>),
    Obstacle(Subscriber<ObstacleState>),
}

impl Consumer {
    fn new(node: &Node, topic: &str) -> Result<Consumer> {
        Ok(match topic {
            "vo/pose" => Consumer::Vo(node.subscribe(&topics::VO_POSE)?),
            "obstacle/state" => Consumer::Obstacle(node.subscribe(&topics::OBSTACLE_STATE)?),
            other => anyhow::bail!("pacing.consumers: {other:?} carries no frame_seq (use vo/pose or obstacle/state)"),
        })
    }

    /// The frame_seq of every message waiting.
    fn drain(&self) -> Result<Vec<u64>> {
        let mut out = Vec::new();
        match self {
            Consumer::Vo(s) => {
                while let Some(m) = s.recv()? {
                    out.push(m.frame_seq)
                }
            }
            Consumer::Obstacle(s) => {
                while let Some(m) = s.recv()? {
                    out.push(m.frame_seq)
                }
            }
        }
        Ok(out)
    }

    fn input(&self) -> &dyn Input {
        match self {
            Consumer::Vo(s) => s,
            Consumer::Obstacle(s) => s,
        }
    }
}

struct Args {
    config: Option<PathBuf>,
    source: Option<String>,
    camera: Option<String>,
}

fn args() -> Result<Args> {
    let mut a = Args { config: std::env::var_os("VNAV_CONFIG").map(PathBuf::from), source: None, camera: None };
    let mut it = std::env::args().skip(1);
    while let Some(x) = it.next() {
        let mut val = || it.next().with_context(|| format!("{x} needs a value"));
        match x.as_str() {
            "--config" => a.config = Some(PathBuf::from(val()?)),
            "--source" => a.source = Some(val()?),
            "--camera" => a.camera = Some(val()?),
            "-h" | "--help" => {
                println!("usage: vnav-camera [--config FILE] [--source SRC] [--camera down|front]");
                std::process::exit(0);
            }
            other => anyhow::bail!("unknown argument {other:?} (usage: vnav-camera [--config FILE] [--source SRC] [--camera down|front])"),
        }
    }
    Ok(a)
}

fn main() -> Result<()> {
    vnav_bus::node::init_logging();
    let a = args()?;
    let mut cfg: CameraServiceConfig = match &a.config {
        Some(p) => vnav_bus::config::load_toml(p)?,
        None => CameraServiceConfig::default(),
    };
    if let Some(s) = a.source {
        cfg.source = s;
    }
    if let Some(c) = a.camera {
        cfg.camera = match c.as_str() {
            "down" => CameraSide::Down,
            "front" => CameraSide::Front,
            o => anyhow::bail!("--camera {o:?}: down or front"),
        };
    }
    cfg.pacing.validate().map_err(anyhow::Error::msg)?;
    let side = match cfg.camera {
        CameraSide::Down => "down",
        CameraSide::Front => "front",
    };
    let vehicle = std::env::var("VNAV_VEHICLE").unwrap_or_else(|_| "sim".into());
    let restarts = std::env::var("VNAV_RESTARTS").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
    let mut node = Node::with(&format!("camera-{side}"), &vehicle, a.config.clone(), restarts)?;

    let mut src = match source::open(&cfg.source_spec(), cfg.format, cfg.device_settings()) {
        Ok(s) => s,
        Err(e) => {
            tracing::error!("{e}");
            std::process::exit(1);
        }
    };
    let topic = cfg.camera.topic();
    let fp = node.frame_publisher(&topic)?;
    let live = src.is_live();
    let mode = if live { PacingMode::Unpaced } else { cfg.pacing.mode };
    let consumers: Vec<Consumer> = if mode == PacingMode::AsFastAsConsumed {
        cfg.pacing.consumers.iter().map(|t| Consumer::new(&node, t)).collect::<Result<_>>()?
    } else {
        Vec::new()
    };
    tracing::info!("{} -> {} ({:?}, pacing {:?}, speed {})", src.describe(), topic.name(), cfg.format, mode, cfg.pacing.speed);
    if !live {
        std::thread::sleep(Duration::from_millis(cfg.start_delay_ms));
    }

    let mut pump = Pump {
        camera: cfg.camera.camera_id(),
        mode,
        pacer: RealTimePacer::new(cfg.pacing.speed),
        stamps: StampMap::default(),
        gate: ConsumerGate::new(cfg.pacing.consumers.clone(), cfg.pacing.timeout_ms * 1_000_000),
        timeout_ms: cfg.pacing.timeout_ms,
        next: None,
        published: 0,
        skipped: 0,
        last_seq: None,
        ended_at: None,
        fatal: None,
    };
    // The consumers are a list from the config: each input is named by its index in it.
    let inputs: Vec<(usize, &dyn Input)> = consumers.iter().map(|c| c.input()).enumerate().collect();
    node.run(&inputs, Some(Duration::from_millis(1)), |event, _status| {
        if let Event::Input(i) = event {
            for seq in consumers[i].drain()? {
                pump.gate.answered(i, seq);
            }
        }
        pump.step(&mut *src, &fp)
    })?;
    tracing::info!("{}: {} frames published, {} skipped", src.describe(), pump.published, pump.skipped);
    if let Some(e) = pump.fatal {
        tracing::error!("{e}");
        std::process::exit(1);
    }
    Ok(())
}

/// How long the service stays after a file's last frame so consumers take it (ms).
const LINGER_NS: u64 = 500_000_000;

struct Pump {
    camera: vnav_schemas::CameraId,
    mode: PacingMode,
    pacer: RealTimePacer,
    stamps: StampMap,
    gate: ConsumerGate,
    timeout_ms: u64,
    /// Read-ahead frame and when it is due.
    next: Option<(SourceFrame, u64)>,
    published: u64,
    skipped: u64,
    last_seq: Option<u64>,
    ended_at: Option<u64>,
    fatal: Option<String>,
}

impl Pump {
    /// One step of the loop: read ahead, wait for the gate and the schedule, publish one.
    fn step(&mut self, src: &mut (dyn FrameSource + Send), fp: &vnav_bus::FramePublisher) -> Result<Flow> {
        let now = monotonic_ns();
        if let Some(t) = self.ended_at {
            // Lock-step: until the last frame is answered (or timed out); else a moment.
            let done = match self.mode {
                PacingMode::AsFastAsConsumed => !matches!(self.gate.poll(now), Gate::Wait { .. }),
                _ => now >= t + LINGER_NS,
            };
            return Ok(if done { Flow::Stop } else { Flow::Continue });
        }
        if self.next.is_none() {
            loop {
                match src.next() {
                    None => {
                        self.ended_at = Some(now);
                        tracing::info!("end of {}", src.describe());
                        return Ok(Flow::Continue);
                    }
                    Some(Err(e)) if e.is_fatal() => {
                        self.fatal = Some(e.to_string());
                        return Ok(Flow::Stop);
                    }
                    Some(Err(e)) => {
                        self.skipped += 1;
                        tracing::error!("{e}");
                    }
                    Some(Ok(f)) => {
                        let due = if self.mode == PacingMode::RealTime { self.pacer.due_ns(f.stamp_ns, now) } else { now };
                        self.next = Some((f, due));
                        break;
                    }
                }
            }
        }
        if self.mode == PacingMode::AsFastAsConsumed {
            match self.gate.poll(now) {
                Gate::Open => {}
                Gate::Wait { .. } => return Ok(Flow::Continue),
                Gate::TimedOut { missing } => tracing::warn!(
                    "no answer on {} to frame {} within {} ms: going on without waiting for it until it answers",
                    missing.join(", "),
                    self.last_seq.map_or("-".to_string(), |s| s.to_string()),
                    self.timeout_ms
                ),
            }
        }
        if self.next.as_ref().is_some_and(|(_, due)| now < *due) {
            return Ok(Flow::Continue);
        }
        let (f, _) = self.next.take().expect("read ahead above");
        let stamp = match f.clock {
            StampClock::Monotonic => f.stamp_ns,
            StampClock::Recording => self.stamps.map(f.stamp_ns, now),
        };
        let img = &f.image;
        let header = FrameHeader::raw(f.index, stamp, self.camera, img.format.to_schema(), img.width, img.height);
        if header.data_len as usize > MAX_FRAME_BYTES {
            self.skipped += 1;
            anyhow::bail!("frame {} is {}x{}: larger than the bus's 1920x1080x3 frames; skipped", f.index, img.width, img.height);
        }
        let stride = header.stride as usize;
        fp.publish(&header, |px| img.copy_to_strided(px, stride))?;
        self.published += 1;
        self.last_seq = Some(f.index);
        if self.mode == PacingMode::AsFastAsConsumed {
            self.gate.published(f.index, now);
        }
        Ok(Flow::Continue)
    }
}
