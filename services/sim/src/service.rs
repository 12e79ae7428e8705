//! The bus side of the `vnav-sim` binary (a module of `src/main.rs`, not of the library):
//! the simulation with its cameras, truth publisher and MAVLink link ([`Simulator`]), and the
//! lock-step consumers' subscribers ([`Answers`]) that feed [`vnav_sim::lockstep::LockStep`].

use std::collections::VecDeque;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use vnav_bus::clock::monotonic_ns;
use vnav_bus::node::Input;
use vnav_bus::{Flow, FramePublisher, Node, Publisher, RawSubscriber, Subscriber};
use vnav_schemas::{CameraId, FrameHeader, ObstacleState, SimTruth, Stamp, VoPose, topics};
use vnav_sim::autopilot::NavMode;
use vnav_sim::lockstep::{AnswerKind, ConsumerId, Decision, LockStep};
use vnav_sim::mav::MavServer;
use vnav_sim::mav::link::{MAX_LAG, MavLink};
use vnav_sim::render::{BodyPose, CameraRenderer, DownCamera, FrontCamera, PixelFormat, Scene};
use vnav_sim::scenario::{CameraChoice, Scenario};
use vnav_sim::{Sim, TruePose};

/// The longest stretch of simulation work per event-loop turn, so the heartbeat and signals
/// are served even when rendering cannot keep up.
const SLICE: Duration = Duration::from_millis(20);

pub struct Camera {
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

/// The scenario's enabled cameras, each with its frame publisher; writes each calibration as
/// OpenCV YAML to `<calib_dir>/<down|front>.yaml`.
pub fn cameras(node: &mut Node, scenario: &Scenario, scene: &Arc<Scene>, calib_dir: &Path) -> Result<Vec<Camera>> {
    let mut cameras = Vec::new();
    std::fs::create_dir_all(calib_dir).with_context(|| format!("creating {}", calib_dir.display()))?;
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
    Ok(cameras)
}

pub struct Simulator {
    pub sim: Sim,
    server: MavServer,
    pub link: MavLink,
    cameras: Vec<Camera>,
    truth: Publisher<SimTruth>,
    base_scene: Arc<Scene>,
    /// Recent true poses, one per physics step (exposure windows).
    ring: VecDeque<TruePose>,
    ring_cap: usize,
    max_half_exposure_ns: u64,
    seq: u64,
    mono_at_sim0: u64,
    // real-time pacing
    anchor_wall: Instant,
    anchor_sim: u64,
    pub overruns: u64,
    end_ns: Option<u64>,
}

impl Simulator {
    /// `end_ns`: stop at this simulated time.
    pub fn new(
        sim: Sim,
        server: MavServer,
        link: MavLink,
        cameras: Vec<Camera>,
        truth: Publisher<SimTruth>,
        base_scene: Arc<Scene>,
        end_ns: Option<u64>,
    ) -> Result<Self> {
        let max_half_exposure_ns = cameras.iter().map(|c| c.exposure_ns / 2).max().unwrap_or(0);
        if max_half_exposure_ns > 500_000_000 {
            bail!("camera exposure longer than 1 s");
        }
        let ring_cap = (2 * max_half_exposure_ns / sim.dt_ns()) as usize + 4;
        Ok(Simulator {
            ring: VecDeque::from([sim.truth()]),
            sim,
            server,
            link,
            cameras,
            truth,
            base_scene,
            ring_cap,
            max_half_exposure_ns,
            seq: 0,
            mono_at_sim0: monotonic_ns(),
            anchor_wall: Instant::now(),
            anchor_sim: 0,
            overruns: 0,
            end_ns,
        })
    }

    /// Frames published per camera.
    pub fn frames(&self) -> Vec<(CameraChoice, u64)> {
        self.cameras.iter().map(|c| (c.which, c.frames)).collect()
    }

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
    /// after at most one [`SLICE`] of work so the event loop serves signals and the heartbeat
    /// even when rendering cannot keep up (then the lag check re-anchors the clock).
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
            if sim_ns + dt > wall || self.done() || call.elapsed() > SLICE {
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

    /// One event-loop turn in real time.
    pub fn realtime_turn(&mut self) -> Result<Flow> {
        let r = self.advance_realtime();
        if self.done() {
            return Ok(Flow::Stop);
        }
        r?;
        Ok(Flow::Continue)
    }

    /// One event-loop turn in lock-step: serves MAVLink (setpoints arrive there, not on the
    /// bus), settles the waiting instant, then runs instants until one waits for answers, for
    /// at most one [`SLICE`]. `now`: the lock-step clock's time.
    pub fn lockstep_turn(&mut self, lock: &mut LockStep, now: impl Fn() -> Duration) -> Result<Flow> {
        self.link.serve_incoming(&mut self.server, &mut self.sim);
        lock.setpoints(self.server.stats().setpoints, now());
        if lock.poll(now()) == Decision::Wait {
            return Ok(Flow::Continue);
        }
        let slice = Instant::now();
        while slice.elapsed() < SLICE {
            if self.done() {
                return Ok(Flow::Stop);
            }
            let Some((seq, shown)) = self.advance_one_instant()? else { continue };
            let offboard = self.sim.autopilot().nav_mode() == NavMode::Offboard && self.sim.autopilot().is_armed();
            if lock.published(seq, &shown, offboard, now()) == Decision::Wait {
                break;
            }
        }
        Ok(Flow::Continue)
    }
}

/// A lock-step consumer's subscriber.
enum Sub {
    Vo(Subscriber<VoPose>),
    Obstacle(Subscriber<ObstacleState>),
    Any(RawSubscriber),
}

/// The bus subscribers of the lock-step consumers (the setpoint pseudo-topic has none).
pub struct Answers(Vec<(ConsumerId, Sub)>);

impl Answers {
    pub fn subscribe(node: &Node, lock: &LockStep) -> Result<Self> {
        let mut subs = Vec::new();
        for (id, c) in lock.consumers() {
            let sub = match (c.kind, c.topic.as_str()) {
                (AnswerKind::Setpoint, _) => continue,
                (AnswerKind::FrameSeq, "vo/pose") => Sub::Vo(node.subscribe(&topics::VO_POSE)?),
                (AnswerKind::FrameSeq, "obstacle/state") => Sub::Obstacle(node.subscribe(&topics::OBSTACLE_STATE)?),
                (_, t) => {
                    let spec = topics::spec_by_name(t).with_context(|| format!("clock.wait_for: unknown topic {t:?}"))?;
                    Sub::Any(node.bus().raw_subscriber(&spec)?)
                }
            };
            subs.push((id, sub));
        }
        Ok(Answers(subs))
    }

    /// The inputs for `Node::run`, named by consumer.
    pub fn inputs(&self) -> Vec<(ConsumerId, &dyn Input)> {
        self.0
            .iter()
            .map(|(id, s)| {
                let input: &dyn Input = match s {
                    Sub::Vo(x) => x,
                    Sub::Obstacle(x) => x,
                    Sub::Any(x) => x,
                };
                (*id, input)
            })
            .collect()
    }

    /// Drains consumer `c`'s input into `lock`, heard at `now()`.
    pub fn drain(&self, c: ConsumerId, lock: &mut LockStep, now: impl Fn() -> Duration) -> Result<()> {
        let Some((_, sub)) = self.0.iter().find(|(id, _)| *id == c) else { return Ok(()) };
        let (mut count, mut max_seq) = (0u64, None::<u64>);
        let mut seen = |frame_seq: Option<u64>| {
            count += 1;
            max_seq = frame_seq.map(|f| max_seq.map_or(f, |m| m.max(f)));
        };
        match sub {
            Sub::Vo(s) => {
                while let Some(m) = s.recv()? {
                    seen(Some(m.frame_seq));
                }
            }
            Sub::Obstacle(s) => {
                while let Some(m) = s.recv()? {
                    seen(Some(m.frame_seq));
                }
            }
            Sub::Any(s) => {
                while s.try_recv()?.is_some() {
                    seen(None);
                }
            }
        }
        lock.received(c, count, max_seq, now());
        Ok(())
    }
}
