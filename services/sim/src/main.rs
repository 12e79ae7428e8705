//! `vnav-sim`: the simulator as a service. It flies a scenario (`deploy/scenarios/*.toml`,
//! format in [`vnav_sim::scenario`]) as a PX4 autopilot on MAVLink, renders the downward and
//! frontal cameras from the true pose into the bus's loaned frames (`camera/down/frame`,
//! `camera/front/frame`) and publishes the ground truth of every frame on `sim/truth`.
//!
//! ```text
//! vnav-sim --scenario deploy/scenarios/waypoint-square.toml [--clock realtime|lockstep]
//!          [--mavlink udpin:127.0.0.1:14540] [--assets services/sim/assets]
//!          [--calib-dir DIR] [--duration SIM_SECONDS] [--config deploy/config/sim.toml]
//! ```
//! The service config (`VNAV_CONFIG` / `--config`, all keys optional) has the same keys:
//! `scenario`, `clock`, `mavlink`, `asset_dir`, `calib_dir`, `duration_s`, and
//! `signing_key_path` (MAVLink 2 signing on, with the gateway's key file: 32 raw bytes or 64
//! hex digits; frames not signed with it are counted and dropped). Precedence:
//! command line, then config file, then the scenario, then the defaults. Relative paths are
//! relative to the working directory (the launcher runs services in the repository root).
//!
//! At start-up each enabled camera's calibration is written as OpenCV YAML to
//! `<calib dir>/down.yaml` and `front.yaml` (default calib dir `<run dir>/calib`, run dir
//! `$VNAV_RUN_DIR` or `runs/<vehicle>`), so VO reads the same format as from `vnav calibrate`.
//!
//! Frames and truth: frame instants are multiples of each camera's period, on the physics
//! step grid. All frames of one instant share one sequence number (a counter over instants,
//! from 1) and one `sim/truth` message with that `stamp.seq`; `stamp_ns` of both is the
//! exposure mid-point. The camera renders from the poses over its exposure
//! (`photometric.exposure_s`, motion blur if configured), so an instant is rendered once the
//! physics has reached its mid-point plus half the longest exposure.
//!
//! Time stamps are CLOCK_MONOTONIC ns. In real time they are the wall clock. In lock-step
//! they are the simulated clock plus the monotonic time at start-up, so they run ahead of the
//! wall clock: differences between stamps are exact simulated durations, but a latency
//! measured against `monotonic_ns()` is meaningless there.
//!
//! Clocks:
//! * `realtime`: physics paced to the wall clock at its dt (the MAVLink link is served before
//!   every step, telemetry polled after it). If the host cannot keep up by more than 250 ms the
//!   simulation re-anchors (simulated time falls behind) instead of bursting.
//! * `lockstep` (deterministic from the scenario seed when the consumers are): after publishing
//!   the frames of an instant the simulation waits until every consumer listed in
//!   `[clock] wait_for` has answered it, then runs the physics (serving MAVLink between steps)
//!   up to the next instant, as fast as the CPU allows. An answer is a message on the
//!   consumer's topic with `frame_seq` ≥ the instant's seq (`vo/pose`, `obstacle/state`), or,
//!   for topics without a frame seq (`controller/command`, …), any message that arrived after
//!   the frames were published. A consumer tied to one camera (`vo/pose` → down,
//!   `obstacle/state` → front, or `{ topic, camera }`) is only waited for at instants with a
//!   frame of that camera. A consumer that has not answered after `timeout_s` (default 2 s)
//!   is logged in one line and counted absent: it is not waited for again until it publishes
//!   something (a consumer that starts late or crashes costs one timeout, not one per frame).
//!   A consumer restarted while an instant waits on it is handed that instant's frame as the
//!   camera topic's history when it subscribes (within the bus's 100 ms upkeep), so it answers
//!   the instant and the flight goes on without the timeout.
//!   The autopilot's offboard timeout (0.5 s) runs on simulated time: a gateway must send a
//!   setpoint per controller command, not on a wall-clock timer, or lock-step outruns it.
//!   The pseudo-topic `mavlink/setpoint` closes the loop through the autopilot: while it is in
//!   OFFBOARD, an instant is answered only once a setpoint (SET_ATTITUDE_TARGET /
//!   SET_POSITION_TARGET_LOCAL_NED) has arrived on MAVLink after its frames went out, so the
//!   setpoint computed from a frame acts from that instant on, whatever the wall-clock speed:
//!   camera → VO → controller → gateway → autopilot in one simulated step, deterministically.
//!   Outside OFFBOARD (on the ground, taking off, landing) it is not waited for.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use serde::Deserialize;
use vnav_bus::clock::monotonic_ns;
use vnav_bus::{Event, FramePublisher, Flow, Node, Publisher, RawSubscriber, Subscriber};
use vnav_schemas::{CameraId, FrameHeader, ObstacleState, SimTruth, Stamp, VoPose, topics};
use vnav_sim::mav::link::{MAX_LAG, MavLink};
use vnav_sim::mav::{MavServer, MavServerConfig};
use vnav_sim::render::{BodyPose, CameraRenderer, DownCamera, FrontCamera, PixelFormat, Scene};
use vnav_sim::scenario::{CameraChoice, ClockMode, Scenario};
use vnav_sim::vehicle::Vehicle;
use vnav_sim::autopilot::NavMode;
use vnav_sim::{Sim, TruePose};

/// The lock-step pseudo-topic answered by a MAVLink setpoint (see the module docs).
const SETPOINT_TOPIC: &str = "mavlink/setpoint";
/// Lock-step: how long an instant waits for a consumer that has sent nothing since its frames
/// went out before it is not waited for until it publishes: a service still starting (it
/// missed its first frames), or one killed and restarted, and one that answers only once it
/// has history (the obstacle detector's reference frame, after a start or a restart). The
/// full `clock.timeout_s` is for consumers that keep publishing but have not answered yet.
const SILENT_WAIT: Duration = Duration::from_secs(1);

#[derive(Parser, Debug)]
#[command(name = "vnav-sim", about = "Quadcopter simulator: MAVLink autopilot, rendered cameras, ground truth")]
struct Args {
    /// Scenario TOML (deploy/scenarios/<x>.toml).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// realtime | lockstep (default: the scenario's).
    #[arg(long)]
    clock: Option<String>,
    /// MAVLink address (default: the scenario's, else udpin:127.0.0.1:14540).
    #[arg(long)]
    mavlink: Option<String>,
    /// Texture folder (default services/sim/assets).
    #[arg(long)]
    assets: Option<PathBuf>,
    /// Where the cameras' OpenCV YAML go (default <run dir>/calib).
    #[arg(long)]
    calib_dir: Option<PathBuf>,
    /// Stop after this much simulated time (s).
    #[arg(long)]
    duration: Option<f64>,
    /// Service config (read by vnav_bus::Node).
    #[arg(long)]
    config: Option<PathBuf>,
}

/// `deploy/config/sim.toml`.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ServiceConfig {
    scenario: Option<PathBuf>,
    clock: Option<String>,
    mavlink: Option<String>,
    asset_dir: Option<PathBuf>,
    calib_dir: Option<PathBuf>,
    duration_s: Option<f64>,
    /// Lock-step over a lossy link (a split setup): the longest one instant waits for its
    /// answers (s) before the next one runs, so a frame or an answer lost on the link costs this
    /// much and no more; a consumer silent for the scenario's `clock.timeout_s` is still counted
    /// absent. Unset: an instant waits up to `clock.timeout_s` (one host, nothing is lost).
    lockstep_answer_timeout_s: Option<f64>,
    signing_key_path: Option<PathBuf>,
}

struct Camera {
    which: CameraChoice,
    renderer: CameraRenderer,
    publisher: FramePublisher,
    id: CameraId,
    format: vnav_schemas::PixelFormat,
    period_ns: f64,
    /// Index of the next frame (its mid-exposure instant is k · period).
    k: u64,
    exposure_ns: u64,
    blur: bool,
    frames: u64,
}

impl Camera {
    /// Mid-exposure time of frame `k` on the physics step grid.
    fn instant(&self, dt_ns: u64) -> u64 {
        let t = self.k as f64 * self.period_ns;
        (t / dt_ns as f64).round() as u64 * dt_ns
    }
}

/// One consumer the lock-step clock waits for.
enum Answer {
    Vo(Subscriber<VoPose>),
    Obstacle(Subscriber<ObstacleState>),
    Any(RawSubscriber),
    /// `mavlink/setpoint`: a setpoint received by the autopilot (counted by the MAVLink server).
    Setpoint,
}

struct Consumer {
    topic: String,
    camera: Option<CameraChoice>,
    answer: Answer,
}

#[derive(Default, Clone, Copy)]
struct ConsumerState {
    /// Highest frame seq answered.
    answered: u64,
    /// Messages received so far.
    received: u64,
    absent: bool,
    /// When it last published (wall clock).
    heard_at: Option<Instant>,
}

/// Not waited for until it publishes again (see the `absent` handling in the run loop).
fn set_absent(st: &mut ConsumerState, answer: &Answer) {
    st.absent = true;
    if matches!(answer, Answer::Setpoint) {
        // While absent, `answered` holds the setpoint count when it was given up on.
        st.answered = st.received;
    } else {
        st.received = 0;
    }
}

struct Wait {
    seq: u64,
    since: Instant,
    deadline: Instant,
    /// (consumer index, `received` when the frames went out).
    pending: Vec<(usize, u64)>,
}

struct Simulator {
    sim: Sim,
    server: MavServer,
    link: MavLink,
    cameras: Vec<Camera>,
    truth: Publisher<SimTruth>,
    base_scene: Arc<Scene>,
    /// Recent true poses, one per physics step (exposure windows).
    ring: VecDeque<TruePose>,
    ring_cap: usize,
    max_half_exposure_ns: u64,
    seq: u64,
    mono_at_sim0: u64,
    lockstep: bool,
    // real-time pacing
    anchor_wall: Instant,
    anchor_sim: u64,
    overruns: u64,
    end_ns: Option<u64>,
}

impl Simulator {
    fn stamp(&self, t_sim: u64) -> u64 {
        self.mono_at_sim0 + t_sim
    }

    /// One physics step with the MAVLink link served around it.
    fn step(&mut self) {
        self.link.serve_incoming(&mut self.server, &mut self.sim);
        self.sim.step();
        let now = self.sim.time_ns();
        for m in self.server.poll_telemetry(&self.sim, now) {
            self.link.send(&m);
        }
        if self.ring.len() == self.ring_cap {
            self.ring.pop_front();
        }
        self.ring.push_back(self.sim.truth());
    }

    fn pose_at(&self, t: u64) -> &TruePose {
        let first = self.ring.front().map(|p| p.stamp_ns).unwrap_or(0);
        let dt = self.sim.dt_ns();
        let i = (t.saturating_sub(first) / dt) as usize;
        &self.ring[i.min(self.ring.len() - 1)]
    }

    /// The next frame instant of any camera.
    fn next_instant(&self) -> Option<u64> {
        let dt = self.sim.dt_ns();
        self.cameras.iter().map(|c| c.instant(dt)).min()
    }

    /// Renders and publishes the frames of instant `t` (physics is at t + max half exposure).
    /// Returns the seq and which cameras had a frame.
    fn publish_instant(&mut self, t: u64) -> Result<(u64, Vec<CameraChoice>)> {
        self.seq += 1;
        let seq = self.seq;
        let stamp_ns = self.stamp(t);
        let dt = self.sim.dt_ns();
        if self.base_scene.is_dynamic() {
            let scene = Arc::new(self.base_scene.at_time(t as f64 * 1e-9));
            for c in &mut self.cameras {
                c.renderer.set_scene(scene.clone());
            }
        }
        let mut shown = Vec::new();
        for ci in 0..self.cameras.len() {
            if self.cameras[ci].instant(dt) != t {
                continue;
            }
            let (half, blur) = (self.cameras[ci].exposure_ns / 2, self.cameras[ci].blur);
            let body = |p: &TruePose| BodyPose { position: p.position, attitude: p.attitude };
            let mid = body(self.pose_at(t));
            let open = body(self.pose_at(t.saturating_sub(half)));
            let close = body(self.pose_at(t + half));
            let cam = &mut self.cameras[ci];
            let (w, h) = (cam.renderer.width() as u32, cam.renderer.height() as u32);
            let mut header = FrameHeader::raw(seq, stamp_ns, cam.id, cam.format, w, h);
            header.exposure_us = (cam.exposure_ns / 1000) as u32;
            let stride = header.stride as usize;
            let mut result = Ok(());
            let renderer = &mut cam.renderer;
            cam.publisher.publish(&header, |pixels| {
                result = if blur {
                    let (a, b) = (renderer.camera_pose(&open), renderer.camera_pose(&close));
                    renderer.render_exposure(&a, &b, pixels, stride)
                } else {
                    renderer.render(&renderer.camera_pose(&mid), pixels, stride)
                }
                .map(|_| ());
            })?;
            result.with_context(|| format!("rendering the {:?} camera", cam.which))?;
            cam.k += 1;
            cam.frames += 1;
            shown.push(cam.which);
        }
        let p = self.pose_at(t);
        let e = p.euler;
        let v = p.velocity_ned;
        self.truth.publish(&SimTruth {
            stamp: Stamp { seq, stamp_ns },
            position: p.position.into(),
            velocity: v.into(),
            attitude: vnav_schemas::Euler { roll: e.x, pitch: e.y, yaw: e.z },
            rates: p.rates.into(),
        })?;
        Ok((seq, shown))
    }

    /// Lock-step: physics up to the next instant's render time, then its frames.
    fn advance_one_instant(&mut self) -> Result<Option<(u64, Vec<CameraChoice>)>> {
        let Some(t) = self.next_instant() else {
            // No camera: physics only, in chunks of 10 ms.
            for _ in 0..5 {
                self.step();
            }
            return Ok(None);
        };
        while self.sim.time_ns() < t + self.max_half_exposure_ns {
            self.step();
        }
        self.publish_instant(t).map(Some)
    }

    /// Real time: physics up to the wall clock, frames as their instants are reached. Returns
    /// after at most ~20 ms of work so the event loop serves signals and the heartbeat even
    /// when rendering cannot keep up (then the lag check re-anchors the clock).
    fn advance_realtime(&mut self) -> Result<()> {
        let dt = self.sim.dt_ns();
        let call = Instant::now();
        let mut served = false;
        loop {
            let wall = self.anchor_wall.elapsed().as_nanos() as u64;
            let sim_ns = self.sim.time_ns() - self.anchor_sim;
            if wall > sim_ns + MAX_LAG.as_nanos() as u64 {
                self.overruns += 1;
                if self.overruns == 1 || self.overruns.is_power_of_two() {
                    tracing::warn!(overruns = self.overruns, "cannot keep up with the wall clock: simulated time falls behind");
                }
                self.anchor_wall = Instant::now();
                self.anchor_sim = self.sim.time_ns();
                // The stamps follow the wall clock again.
                self.mono_at_sim0 = monotonic_ns() - self.sim.time_ns();
                continue;
            }
            if sim_ns + dt > wall || self.done() || call.elapsed() > Duration::from_millis(20) {
                break;
            }
            self.step();
            served = true;
            if let Some(t) = self.next_instant()
                && self.sim.time_ns() >= t + self.max_half_exposure_ns
            {
                self.publish_instant(t)?;
            }
        }
        if !served {
            self.link.serve_incoming(&mut self.server, &mut self.sim);
        }
        Ok(())
    }

    fn done(&self) -> bool {
        self.end_ns.is_some_and(|e| self.sim.time_ns() >= e)
    }
}

fn resolve(p: &Path) -> PathBuf {
    p.to_path_buf()
}

fn load_vehicle(s: &Scenario) -> Result<Vehicle> {
    match s.vehicle.preset_vehicle()? {
        Some(v) => Ok(v),
        None => {
            let f = s.vehicle.file.as_deref().unwrap_or_default();
            let text = std::fs::read_to_string(f).with_context(|| format!("cannot read vehicle file {f}"))?;
            Ok(Vehicle::from_toml_str(&text).with_context(|| format!("bad vehicle file {f}"))?)
        }
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut node = Node::init("sim")?;
    let cfg: ServiceConfig = node.config()?;
    let scenario_path = args
        .scenario
        .or(cfg.scenario)
        .context("no scenario: give --scenario deploy/scenarios/<x>.toml or `scenario = …` in the config")?;
    let text = std::fs::read_to_string(&scenario_path).with_context(|| format!("cannot read scenario {}", scenario_path.display()))?;
    let scenario = Scenario::from_toml_str(&text).with_context(|| format!("bad scenario {}", scenario_path.display()))?;
    let clock: ClockMode = match args.clock.or(cfg.clock) {
        Some(c) => c.parse()?,
        None => scenario.clock.mode,
    };
    let address = args.mavlink.or(cfg.mavlink).unwrap_or_else(|| scenario.mavlink.address.clone());
    let assets = args.assets.or(cfg.asset_dir).unwrap_or_else(|| PathBuf::from("services/sim/assets"));
    let assets = if assets.is_dir() || assets.is_absolute() { assets } else { vnav_sim::render::asset_dir() };
    let vehicle_name = std::env::var("VNAV_VEHICLE").unwrap_or_else(|_| "sim".into());
    let run_dir = std::env::var_os("VNAV_RUN_DIR").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("runs").join(&vehicle_name));
    let calib_dir = args.calib_dir.or(cfg.calib_dir).unwrap_or_else(|| run_dir.join("calib"));
    let duration = args.duration.or(cfg.duration_s);

    let vehicle = load_vehicle(&scenario)?;
    let seed = scenario.scenario.seed;
    let sim = Sim::new(vehicle, scenario.sim.clone(), seed).context("simulation config")?;
    let server = MavServer::new(MavServerConfig::for_sim(&sim), &sim);
    let key = match &cfg.signing_key_path {
        Some(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading the signing key {}", p.display()))?;
            let key = vnav_sim::mav::link::parse_signing_key(&bytes)
                .with_context(|| format!("signing key {}: expected 32 raw bytes or 64 hex digits", p.display()))?;
            Some(key)
        }
        None => None,
    };
    let link = MavLink::open_signed(&address, server.header(), key)?;
    let scene = Arc::new(
        Scene::from_world(&scenario.world, &resolve(&assets)).with_context(|| format!("world of {} (assets in {})", scenario_path.display(), assets.display()))?,
    );

    let mut cameras = Vec::new();
    std::fs::create_dir_all(&calib_dir).with_context(|| format!("creating {}", calib_dir.display()))?;
    for which in [CameraChoice::Down, CameraChoice::Front] {
        let (cfg, topic, id, name) = match which {
            CameraChoice::Down => (scenario.down_camera(), &topics::CAMERA_DOWN, CameraId::Down, "down"),
            CameraChoice::Front => (scenario.front_camera(), &topics::CAMERA_FRONT, CameraId::Front, "front"),
        };
        let Some(cc) = cfg else { continue };
        let renderer = match which {
            CameraChoice::Down => DownCamera::new(&cc, scene.clone())?.0,
            CameraChoice::Front => FrontCamera::new(&cc, scene.clone())?.0,
        };
        let yaml = calib_dir.join(format!("{name}.yaml"));
        std::fs::write(&yaml, renderer.to_opencv_yaml()).with_context(|| format!("writing {}", yaml.display()))?;
        let exposure_ns = (cc.photometric.exposure_s as f64 * 1e9).round() as u64;
        tracing::info!(camera = name, width = cc.width, height = cc.height, rate_hz = cc.frame_rate_hz, calib = %yaml.display(), "camera");
        cameras.push(Camera {
            which,
            publisher: node.frame_publisher(topic)?,
            id,
            format: match renderer.format() {
                PixelFormat::Gray8 => vnav_schemas::PixelFormat::Gray8,
                PixelFormat::Bgr8 => vnav_schemas::PixelFormat::Bgr8,
            },
            renderer,
            period_ns: 1e9 / cc.frame_rate_hz,
            k: 1,
            exposure_ns,
            blur: cc.photometric.motion_blur_samples > 1,
            frames: 0,
        });
    }
    let max_half_exposure_ns = cameras.iter().map(|c| c.exposure_ns / 2).max().unwrap_or(0);
    let dt_ns = sim.dt_ns();
    if max_half_exposure_ns > 500_000_000 {
        bail!("camera exposure longer than 1 s");
    }
    let ring_cap = (2 * max_half_exposure_ns / dt_ns) as usize + 4;

    let mut consumers = Vec::new();
    if clock == ClockMode::Lockstep {
        for w in &scenario.clock.wait_for {
            let topic = w.topic().to_string();
            let answer = match topic.as_str() {
                SETPOINT_TOPIC => Answer::Setpoint,
                "vo/pose" => Answer::Vo(node.subscribe(&topics::VO_POSE)?),
                "obstacle/state" => Answer::Obstacle(node.subscribe(&topics::OBSTACLE_STATE)?),
                t => {
                    let spec = topics::spec_by_name(t).with_context(|| format!("clock.wait_for: unknown topic {t:?}"))?;
                    Answer::Any(node.bus().raw_subscriber(&spec)?)
                }
            };
            consumers.push(Consumer { topic, camera: w.camera(), answer });
        }
    }
    let truth = node.publisher(&topics::SIM_TRUTH)?;
    tracing::info!(
        scenario = %scenario.scenario.name, clock = ?clock, mavlink = %address, seed,
        wait_for = ?consumers.iter().map(|c| c.topic.as_str()).collect::<Vec<_>>(),
        "simulating {}", scenario_path.display()
    );
    let mut s = Simulator {
        ring: VecDeque::from([sim.truth()]),
        sim,
        server,
        link,
        cameras,
        truth,
        base_scene: scene,
        ring_cap,
        max_half_exposure_ns,
        seq: 0,
        mono_at_sim0: monotonic_ns(),
        lockstep: clock == ClockMode::Lockstep,
        anchor_wall: Instant::now(),
        anchor_sim: 0,
        overruns: 0,
        end_ns: duration.map(|d| (d.max(0.0) * 1e9) as u64),
    };

    let timeout = Duration::from_secs_f64(scenario.clock.timeout_s);
    let answer_timeout = match cfg.lockstep_answer_timeout_s {
        Some(t) if t.is_finite() && t > 0.0 => Some(Duration::from_secs_f64(t).min(timeout)),
        Some(t) => bail!("lockstep_answer_timeout_s = {t} must be > 0"),
        None => None,
    };
    let mut unanswered_instants = 0u64;
    let mut unanswered_log = vnav_bus::clock::LogLimiter::new(Duration::from_secs(5));
    let mut states = vec![ConsumerState::default(); consumers.len()];
    let mut wait: Option<Wait> = None;
    // Bus inputs; index i of an input event is `bus_consumer[i]` in `consumers`.
    let bus_consumer: Vec<usize> = (0..consumers.len()).filter(|&i| !matches!(consumers[i].answer, Answer::Setpoint)).collect();
    let inputs: Vec<&dyn vnav_bus::node::Input> = bus_consumer
        .iter()
        .map(|&i| match &consumers[i].answer {
            Answer::Vo(x) => x as &dyn vnav_bus::node::Input,
            Answer::Obstacle(x) => x as _,
            Answer::Any(x) => x as _,
            Answer::Setpoint => unreachable!("not a bus input"),
        })
        .collect();
    let tick = if s.lockstep { Duration::from_millis(1) } else { Duration::from_nanos(dt_ns) };
    let started = Instant::now();
    node.run(&inputs, Some(tick), |event, _status| {
        if let Event::Input(k) = event {
            let i = bus_consumer[k];
            let st = &mut states[i];
            let was_absent = st.absent;
            match &consumers[i].answer {
                Answer::Vo(sub) => {
                    while let Some(m) = sub.recv()? {
                        st.answered = st.answered.max(m.frame_seq);
                        st.received += 1;
                    }
                }
                Answer::Obstacle(sub) => {
                    while let Some(m) = sub.recv()? {
                        st.answered = st.answered.max(m.frame_seq);
                        st.received += 1;
                    }
                }
                Answer::Any(sub) => {
                    while sub.try_recv()?.is_some() {
                        st.received += 1;
                    }
                }
                Answer::Setpoint => {}
            }
            st.heard_at = Some(Instant::now());
            if was_absent && st.received > 0 {
                st.absent = false;
                tracing::info!(topic = %consumers[i].topic, "lock-step consumer is back");
            }
        }
        if !s.lockstep {
            let r = s.advance_realtime();
            if s.done() {
                return Ok(Flow::Stop);
            }
            r?;
            return Ok(Flow::Continue);
        }
        // Lock-step: is the last instant answered? Setpoints arrive on MAVLink, not the bus:
        // serve the link while waiting.
        s.link.serve_incoming(&mut s.server, &mut s.sim);
        let setpoints = s.server.stats().setpoints;
        for (i, c) in consumers.iter().enumerate() {
            if matches!(c.answer, Answer::Setpoint) {
                let st = &mut states[i];
                // While absent, `answered` holds the count when it was given up on.
                if st.absent && setpoints > st.answered {
                    st.absent = false;
                    tracing::info!(topic = %c.topic, "lock-step consumer is back");
                }
                if setpoints > st.received {
                    st.heard_at = Some(Instant::now());
                }
                st.received = setpoints;
            }
        }
        if let Some(w) = &mut wait {
            w.pending.retain(|&(i, rx0)| {
                let st = &states[i];
                let answered = match consumers[i].answer {
                    Answer::Any(_) | Answer::Setpoint => st.received > rx0,
                    _ => st.answered >= w.seq,
                };
                !answered && !st.absent
            });
            if w.since.elapsed() >= SILENT_WAIT.min(timeout) {
                let silent: Vec<usize> = w.pending.iter().map(|&(i, _)| i).filter(|&i| states[i].heard_at.is_none_or(|t| t < w.since)).collect();
                for &i in &silent {
                    tracing::info!(seq = w.seq, topic = %consumers[i].topic, "lock-step: nothing from it since the frames went out (starting or restarted?); not waiting for it until it publishes");
                    set_absent(&mut states[i], &consumers[i].answer);
                }
                w.pending.retain(|&(i, _)| !silent.contains(&i));
            }
            if !w.pending.is_empty() {
                if Instant::now() < w.deadline {
                    return Ok(Flow::Continue);
                }
                // Over a lossy link: a consumer heard from lately lost this instant's frame or
                // answer on the way; go on to the next instant and keep waiting for it there.
                if let Some(a) = answer_timeout {
                    let silent = |i: usize| states[i].heard_at.is_none_or(|t| t.elapsed() >= timeout);
                    let lost: Vec<&str> = w.pending.iter().filter(|&&(i, _)| !silent(i)).map(|&(i, _)| consumers[i].topic.as_str()).collect();
                    if !lost.is_empty() {
                        unanswered_instants += 1;
                        if let Some(suppressed) = unanswered_log.allow() {
                            tracing::warn!(seq = w.seq, suppressed, total = unanswered_instants, "lock-step: no answer within {:.2} s from {lost:?} (lost on the link?): going on", a.as_secs_f64());
                        }
                    }
                    w.pending.retain(|&(i, _)| silent(i));
                }
            }
            if !w.pending.is_empty() {
                let late: Vec<&str> = w.pending.iter().map(|&(i, _)| consumers[i].topic.as_str()).collect();
                tracing::warn!(seq = w.seq, "lock-step: no answer within {:.1} s from {late:?}; not waiting for them until they publish", timeout.as_secs_f64());
                for &(i, _) in &w.pending {
                    set_absent(&mut states[i], &consumers[i].answer);
                }
            }
            wait = None;
        }
        // Run instants until one needs waiting for, within a slice of wall time so the heartbeat
        // and signals are served.
        let slice = Instant::now();
        while slice.elapsed() < Duration::from_millis(20) {
            if s.done() {
                return Ok(Flow::Stop);
            }
            let Some((seq, shown)) = s.advance_one_instant()? else { continue };
            let offboard = s.sim.autopilot().nav_mode() == NavMode::Offboard && s.sim.autopilot().is_armed();
            let pending: Vec<(usize, u64)> = consumers
                .iter()
                .enumerate()
                .filter(|(i, c)| !states[*i].absent && c.camera.is_none_or(|cam| shown.contains(&cam)))
                .filter(|(_, c)| !matches!(c.answer, Answer::Setpoint) || offboard)
                .map(|(i, _)| (i, states[i].received))
                .collect();
            if !pending.is_empty() {
                let since = Instant::now();
                wait = Some(Wait { seq, since, deadline: since + answer_timeout.unwrap_or(timeout), pending });
                break;
            }
        }
        Ok(Flow::Continue)
    })?;
    let wall = started.elapsed().as_secs_f64();
    let simt = s.sim.time_ns() as f64 * 1e-9;
    tracing::info!(
        sim_s = simt,
        wall_s = wall,
        speed = simt / wall.max(1e-9),
        frames = ?s.cameras.iter().map(|c| (c.which, c.frames)).collect::<Vec<_>>(),
        overruns = s.overruns,
        unanswered_instants,
        mavlink = ?s.link.stats(),
        "stopped"
    );
    Ok(())
}
