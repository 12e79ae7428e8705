//! `vnav bench control`: the controller in lock-step with the simulator
//! (vnav-sim's Appendix A physics and Fig. 5.21 autopilot, AR.Drone-like
//! airframe), on the simulator's true pose, no bus.
//!
//! - Missions (the seed's shapes, waypoint lists defined in [`missions`],
//!   each scaled to the seed's total length): diamond 53.9 m, square 20.5 m
//!   (open-ended, 90° yaw changes), rectangle 117.6 m (left turns, back to
//!   the start), square wave 124.9 m (turns both ways), random 132.3 m.
//!   Indoor ones at 1.5 m, outdoor ones at 2 m. Fuzzy and PID each fly
//!   every mission. Figures: `final_error_xy_m` = horizontal distance to the
//!   last waypoint at touchdown; `final_error_z_m` = |z − z_wp| when the
//!   descent starts (the UAV settled on the last waypoint); cross-track RMS
//!   = distance to the reference polyline, every 20 ms until the descent;
//!   time = start to the descent.
//! - The loop: controller step at 50 Hz → `Nav` → attitude set-point
//!   (roll, pitch, yaw *angle* from [`YawIntegrator`], as the service
//!   publishes it, vertical speed) → 10 physics steps of 2 ms.
//! - Avoidance: randomised encounters on a straight leg with the detector
//!   replaced by geometry ([`VirtualCamera`]): a box or pillar, projected
//!   into a level frontal pinhole camera (the controller's own intrinsics,
//!   640×480, f = 310 px, ~92°), gives the hull and the free zones of
//!   Eq. 4.9; it is "detected" while the obstacle intersects the UAV's
//!   corridor (half-width w/2 + 10 cm, ±20 cm vertically) within a range
//!   drawn per encounter from the seed's 0.9-1.2 m (Sec. 5.4) and "very
//!   close" under 0.45 m; states are produced every 120 ms (the seed's frame
//!   interval). Approach speed 0.5-2 m/s is the PID controller's speed limit
//!   (the fuzzy controller tops out below 1 m/s). Success = no contact (UAV
//!   as a cylinder r = w/2, ±h/2 against the box) and the leg's end reached
//!   (within 60 s). Failures are classified (contact and the controller's
//!   mode then, or the leg's end not reached; per speed band) and listed
//!   with their speed and the distance at which the obstacle was first seen.

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::PathBuf;

use anyhow::{Result, anyhow};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use vnav_controller::{
    Controller, ControllerConfig, ControllerInputs, ControllerKind, FreeZones, HullBounds, Mode, ObstacleState, PoseEstimate,
    Waypoint, YawIntegrator, avoidance::FrontCamera,
};
use vnav_sim::autopilot::{AttitudeSetpoint, OffboardSetpoint, VerticalTarget, YawTarget};
use vnav_sim::vehicle::Vehicle;
use vnav_sim::{Sim, SimConfig};

use crate::report::{self, Report};

pub mod missions {
    use super::Waypoint;

    /// Points (north, east) scaled so the polyline is `total` m long; ψ of
    /// each waypoint = heading of the leg reaching it (the first: of the first leg).
    fn scaled(points: &[[f64; 2]], total: f64, z: f64) -> Vec<Waypoint> {
        let len: f64 = points.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        let k = total / len;
        let p: Vec<[f64; 2]> = points.iter().map(|q| [q[0] * k, q[1] * k]).collect();
        (0..p.len())
            .map(|i| {
                let (a, b) = if i == 0 { (0, 1) } else { (i - 1, i) };
                Waypoint { x: p[i][0], y: p[i][1], z, psi: (p[b][1] - p[a][1]).atan2(p[b][0] - p[a][0]) }
            })
            .collect()
    }

    /// (name, waypoints, the seed's total length).
    pub fn all() -> Vec<(&'static str, Vec<Waypoint>, f64)> {
        vec![
            ("diamond", scaled(&[[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [1.0, -1.0], [0.0, 0.0]], 53.9, -1.5), 53.9),
            ("square", scaled(&[[0.0, 0.0], [5.5, 0.0], [5.5, 5.5], [0.0, 5.5], [0.0, 1.5]], 20.5, -1.5), 20.5),
            ("rectangle", scaled(&[[0.0, 0.0], [35.0, 0.0], [35.0, -23.8], [0.0, -23.8], [0.0, 0.0]], 117.6, -2.0), 117.6),
            (
                "square_wave",
                scaled(&[[0.0, 0.0], [15.0, 0.0], [15.0, 21.6], [0.0, 21.6], [0.0, 43.3], [15.0, 43.3], [15.0, 64.9], [0.0, 64.9]], 124.9, -2.0),
                124.9,
            ),
            (
                "random",
                scaled(&[[0.0, 0.0], [12.0, 4.0], [18.0, 15.0], [10.0, 24.0], [22.0, 30.0], [30.0, 18.0], [26.0, 6.0], [34.0, -4.0]], 132.3, -2.0),
                132.3,
            ),
        ]
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct FlightFigures {
    pub final_error_xy_m: f64,
    pub final_error_z_m: f64,
    pub cross_track_rms_m: f64,
    pub time_s: f64,
    pub completed: bool,
}

/// An obstacle: an axis-aligned box in a frame rotated by `yaw`, centred at (north, east).
#[derive(Debug, Clone, Copy)]
pub struct Obstacle {
    pub centre: [f64; 2],
    pub yaw: f64,
    /// Half extents along / across the frame (m).
    pub half: [f64; 2],
    /// NED z range [top, bottom] (top < bottom).
    pub z: [f64; 2],
}

impl Obstacle {
    /// World point → box frame.
    fn local(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        [dx * c + dy * s, -dx * s + dy * c]
    }
    fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let [a, b] = self.half;
        [[a, b], [a, -b], [-a, -b], [-a, b]].map(|[u, v]| [self.centre[0] + u * c - v * s, self.centre[1] + u * s + v * c])
    }
    /// Horizontal distance from `p` to the footprint.
    fn distance(&self, p: [f64; 2]) -> f64 {
        let l = self.local(p);
        let dx = (l[0].abs() - self.half[0]).max(0.0);
        let dy = (l[1].abs() - self.half[1]).max(0.0);
        dx.hypot(dy)
    }
}

/// Sutherland-Hodgman: keep the part of `poly` with `f(p) <= 0`.
fn clip(poly: &[[f64; 2]], f: impl Fn([f64; 2]) -> f64) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let (fa, fb) = (f(a), f(b));
        if fa <= 0.0 {
            out.push(a);
        }
        if (fa <= 0.0) != (fb <= 0.0) {
            let t = fa / (fa - fb);
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

/// The frontal camera with the detector replaced by the obstacle's geometry.
pub struct VirtualCamera {
    pub cam: FrontCamera,
    pub corridor_half_m: f64,
    pub corridor_vertical_m: f64,
    pub detect_range_m: f64,
    pub very_close_m: f64,
}

impl VirtualCamera {
    /// What the obstacle service would say, seen from `p` heading `yaw`.
    pub fn observe(&self, o: &Obstacle, p: [f64; 3], yaw: f64) -> ObstacleState {
        let (s, c) = yaw.sin_cos();
        // Camera frame: forward, right.
        let to_cam = |q: [f64; 2]| {
            let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
            [dx * c + dy * s, -dx * s + dy * c]
        };
        let foot: Vec<[f64; 2]> = o.corners().iter().map(|q| to_cam(*q)).collect();
        let vertical_overlap = o.z[0] <= p[2] + self.corridor_vertical_m && o.z[1] >= p[2] - self.corridor_vertical_m;
        let w = self.corridor_half_m;
        let strip = clip(&clip(&foot, |q| q[1] - w), |q| -q[1] - w);
        let ahead = strip.iter().map(|q| q[0]).fold(f64::INFINITY, f64::min);
        let detected = vertical_overlap && ahead > 0.0 && ahead <= self.detect_range_m;
        if !detected {
            return ObstacleState::default();
        }
        // Hull: every corner in front of the camera, projected (Appendix B pinhole), clipped to the image.
        let (mut l, mut r, mut t, mut b) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for q in &foot {
            let f = q[0].max(0.05);
            for z in o.z {
                let u = self.cam.cx + self.cam.fx * q[1] / f;
                let v = self.cam.cy + self.cam.fy * (z - p[2]) / f;
                l = l.min(u);
                r = r.max(u);
                t = t.min(v);
                b = b.max(v);
            }
        }
        let (wd, ht) = (self.cam.width, self.cam.height);
        let hull = HullBounds { left: l.clamp(0.0, wd), right: r.clamp(0.0, wd), top: t.clamp(0.0, ht), bottom: b.clamp(0.0, ht) };
        // Eq. 4.9: the free rectangles' extents.
        let zones = FreeZones { left: hull.left, right: wd - hull.right, up: hull.top, down: ht - hull.bottom };
        ObstacleState { detected: true, very_close: ahead < self.very_close_m, cannot_see: false, zones, hull: Some(hull) }
    }
}

/// Distance from `p` to the polyline `wps` (horizontal).
fn cross_track(wps: &[Waypoint], p: [f64; 2]) -> f64 {
    let mut best = f64::INFINITY;
    for w in wps.windows(2) {
        let (a, b) = ([w[0].x, w[0].y], [w[1].x, w[1].y]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l2 = dx * dx + dy * dy;
        let t = if l2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
        best = best.min((p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy));
    }
    if wps.len() == 1 { (p[0] - wps[0].x).hypot(p[1] - wps[0].y) } else { best }
}

/// One lock-step flight.
pub struct Flight {
    pub sim: Sim,
    pub ctl: Controller,
    yaw: YawIntegrator,
}

const CONTROL_DT: f64 = 0.02;

impl Flight {
    pub fn new(cfg: ControllerConfig, start: [f64; 3], yaw0: f64, seed: u64) -> Result<Self> {
        let sc = SimConfig { start_position: start, start_yaw: yaw0, ..SimConfig::default() };
        let mut sim = Sim::new(Vehicle::ar_drone(), sc, seed).map_err(|e| anyhow!("{e}"))?;
        let now = sim.time_ns();
        let hover = AttitudeSetpoint { roll: 0.0, pitch: 0.0, yaw: YawTarget::Angle(yaw0), vertical: VerticalTarget::Speed(0.0) };
        sim.autopilot_mut().set_offboard_setpoint(OffboardSetpoint::Attitude(hover), now).map_err(|e| anyhow!("{e}"))?;
        sim.autopilot_mut().enter_offboard(now).map_err(|e| anyhow!("{e}"))?;
        Ok(Self { sim, ctl: Controller::new(cfg)?, yaw: YawIntegrator::new(0.5) })
    }

    pub fn pose(&self) -> PoseEstimate {
        let t = self.sim.truth();
        PoseEstimate {
            position: [t.position.x, t.position.y, t.position.z],
            attitude: [t.euler.x, t.euler.y, t.euler.z],
            velocity: [t.velocity_ned.x, t.velocity_ned.y, t.velocity_ned.z],
            fresh: true,
        }
    }

    /// One 20 ms control period; `each_physics_step` sees the position after every 2 ms step.
    pub fn step(&mut self, obstacle: Option<ObstacleState>, mut each_physics_step: impl FnMut(Vector3<f64>)) -> Result<vnav_controller::Command> {
        let pose = self.pose();
        let cmd = self.ctl.step(&ControllerInputs { pose: Some(pose), obstacle, dt: CONTROL_DT });
        let yaw_sp = self.yaw.step(pose.attitude[2], cmd.nav.yaw_rate, CONTROL_DT);
        let now = self.sim.time_ns();
        let sp = AttitudeSetpoint {
            roll: cmd.nav.roll,
            pitch: cmd.nav.pitch,
            yaw: YawTarget::Angle(yaw_sp),
            vertical: VerticalTarget::Speed(-cmd.nav.climb_rate),
        };
        self.sim.autopilot_mut().set_offboard_setpoint(OffboardSetpoint::Attitude(sp), now).map_err(|e| anyhow!("{e}"))?;
        let end = now + (CONTROL_DT * 1e9) as u64;
        while self.sim.time_ns() < end {
            self.sim.step();
            each_physics_step(self.sim.state().position);
        }
        Ok(cmd)
    }
}

pub fn fly_mission(kind: ControllerKind, base: &ControllerConfig, wps: &[Waypoint], seed: u64) -> Result<FlightFigures> {
    let cfg = ControllerConfig { kind, ..base.clone() };
    let w0 = wps[0];
    let mut f = Flight::new(cfg, [w0.x, w0.y, w0.z], w0.psi, seed)?;
    f.ctl.set_path(wps.to_vec());
    let length: f64 = wps.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum();
    let t_max = 60.0 + length / 0.25;
    let last = *wps.last().unwrap();
    let (mut t, mut sum2, mut n) = (0.0, 0.0, 0usize);
    let mut descent: Option<(f64, f64)> = None; // (time, z error)
    while t < t_max {
        let cmd = f.step(None, |_| {})?;
        t += CONTROL_DT;
        let p = f.sim.state().position;
        if descent.is_none() {
            if cmd.mode == Mode::Land {
                descent = Some((t, (p.z - last.z).abs()));
            } else {
                let e = cross_track(wps, [p.x, p.y]);
                sum2 += e * e;
                n += 1;
            }
        }
        if cmd.landed {
            break;
        }
    }
    let p = f.sim.state().position;
    let landed = f.ctl.follower().is_some_and(|fl| fl.is_landing());
    Ok(FlightFigures {
        final_error_xy_m: (p.x - last.x).hypot(p.y - last.y),
        final_error_z_m: descent.map_or(f64::NAN, |d| d.1),
        cross_track_rms_m: (sum2 / n.max(1) as f64).sqrt(),
        time_s: descent.map_or(t, |d| d.0),
        completed: landed && descent.is_some(),
    })
}

#[derive(Debug, Clone, Serialize)]
pub struct AvoidanceFigures {
    pub encounters: usize,
    pub success_pct: f64,
    pub contacts: usize,
    pub not_completed: usize,
    pub controller: String,
    pub speed_range_m_s: [f64; 2],
    /// Failures per approach-speed band [0.5, 1), [1, 1.5), [1.5, 2] m/s: (encounters, failures).
    pub by_speed: [(usize, usize); 3],
    /// Contacts by the controller's mode at the moment of contact: hover, track, avoid.
    pub contact_modes: [usize; 3],
    /// The failed encounters (index, outcome).
    pub failures: Vec<(usize, EncounterOutcome)>,
}

/// What happened in one encounter (the failure classification of the benchmark).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct EncounterOutcome {
    pub speed: f64,
    pub detect_range_m: f64,
    pub width_m: f64,
    pub lateral_m: f64,
    pub pillar: bool,
    pub contact: bool,
    pub contact_mode: Option<Mode>,
    /// Forward distance to the obstacle's face when it was first detected (m).
    pub first_detection_m: Option<f64>,
    pub completed: bool,
}

impl EncounterOutcome {
    pub fn success(&self) -> bool {
        !self.contact && self.completed
    }
}

/// One randomised encounter.
pub fn encounter(base: &ControllerConfig, kind: ControllerKind, rng: &mut ChaCha8Rng, seed: u64) -> Result<EncounterOutcome> {
    let speed = rng.random_range(0.5..=2.0);
    let heading = rng.random_range(-PI..PI);
    let dist = rng.random_range(5.0..8.0);
    let lateral = rng.random_range(-0.3..0.3);
    let width = rng.random_range(0.3..1.2);
    let depth = rng.random_range(0.3..1.0);
    let z = -1.5;
    let pillar = rng.random_bool(0.6);
    let zr = if pillar { [-10.0, 0.0] } else { let h = rng.random_range(0.3..0.8); [z - h / 2.0, z + h / 2.0] };
    let (s, c) = heading.sin_cos();
    let along = |d: f64, r: f64| [d * c - r * s, d * s + r * c];
    let o = Obstacle { centre: along(dist + depth / 2.0, lateral), yaw: heading, half: [depth / 2.0, width / 2.0], z: zr };
    let end = along(dist + depth + 6.0, 0.0);
    let wps = vec![Waypoint { x: 0.0, y: 0.0, z, psi: heading }, Waypoint { x: end[0], y: end[1], z, psi: heading }];
    let mut cfg = ControllerConfig { kind, ..base.clone() };
    cfg.pid.position.limit = speed;
    let cam = VirtualCamera {
        cam: cfg.avoidance.camera,
        corridor_half_m: cfg.avoidance.uav_width_m / 2.0 + 0.10,
        corridor_vertical_m: 0.20,
        detect_range_m: rng.random_range(0.9..=1.2),
        very_close_m: 0.45,
    };
    let (r_uav, h_uav) = (cfg.avoidance.uav_width_m / 2.0, cfg.avoidance.uav_height_m / 2.0);
    let mut f = Flight::new(cfg, [0.0, 0.0, z], heading, seed)?;
    f.ctl.set_path(wps);
    let mut out = EncounterOutcome {
        speed,
        detect_range_m: cam.detect_range_m,
        width_m: width,
        lateral_m: lateral,
        pillar,
        contact: false,
        contact_mode: None,
        first_detection_m: None,
        completed: false,
    };
    let mut obstacle = ObstacleState::default();
    let mut k = 0usize;
    let t_max = 60.0;
    let mut t = 0.0;
    while t < t_max {
        if k % 6 == 0 {
            let p = f.pose();
            obstacle = cam.observe(&o, p.position, p.attitude[2]);
            if obstacle.detected && out.first_detection_m.is_none() {
                let q = o.local([p.position[0], p.position[1]]);
                out.first_detection_m = Some(-q[0] - o.half[0]);
            }
        }
        k += 1;
        let mut contact = false;
        let cmd = f.step(Some(obstacle), |p| {
            if o.distance([p.x, p.y]) < r_uav && p.z - h_uav <= o.z[1] && p.z + h_uav >= o.z[0] {
                contact = true;
            }
        })?;
        t += CONTROL_DT;
        if contact {
            out.contact = true;
            out.contact_mode = Some(cmd.mode);
            break;
        }
        if cmd.mode == Mode::Land {
            break;
        }
    }
    out.completed = f.ctl.follower().is_some_and(|fl| fl.is_landing());
    Ok(out)
}

pub fn bench_avoidance(base: &ControllerConfig, kind: ControllerKind, n: usize, seed: u64) -> Result<AvoidanceFigures> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut contacts, mut incomplete) = (0, 0);
    let mut by_speed = [(0usize, 0usize); 3];
    let mut contact_modes = [0usize; 3];
    let mut failures = Vec::new();
    for i in 0..n {
        let e = encounter(base, kind, &mut rng, seed + i as u64)?;
        contacts += e.contact as usize;
        incomplete += (!e.contact && !e.completed) as usize;
        let band = (((e.speed - 0.5) / 0.5) as usize).min(2);
        by_speed[band].0 += 1;
        by_speed[band].1 += (!e.success()) as usize;
        match e.contact_mode {
            Some(Mode::Hover) => contact_modes[0] += 1,
            Some(Mode::Track) => contact_modes[1] += 1,
            Some(Mode::Avoid) => contact_modes[2] += 1,
            _ => {}
        }
        if !e.success() {
            failures.push((i, e));
        }
    }
    Ok(AvoidanceFigures {
        encounters: n,
        success_pct: 100.0 * (n - contacts - incomplete) as f64 / n as f64,
        contacts,
        not_completed: incomplete,
        controller: format!("{kind:?}").to_lowercase(),
        speed_range_m_s: [0.5, 2.0],
        by_speed,
        contact_modes,
        failures,
    })
}

/// The `[controller]` table of a controller service config file
/// (deploy/config/controller.toml), or the library defaults.
pub fn load_config(path: Option<&std::path::Path>) -> Result<ControllerConfig> {
    let Some(p) = path else { return Ok(ControllerConfig::default()) };
    let text = std::fs::read_to_string(p).map_err(|e| anyhow!("{}: {e}", p.display()))?;
    let v: toml::Table = toml::from_str(&text).map_err(|e| anyhow!("{}: {e}", p.display()))?;
    match v.get("controller") {
        Some(c) => c.clone().try_into().map_err(|e| anyhow!("{}: [controller]: {e}", p.display())),
        None => Ok(ControllerConfig::default()),
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct MissionPair {
    pub fuzzy: FlightFigures,
    pub pid: FlightFigures,
    pub nominal_length_m: f64,
}

pub fn run(base: &ControllerConfig, encounters: usize, seed: u64) -> Result<(Vec<(String, MissionPair)>, AvoidanceFigures)> {
    let mut out = Vec::new();
    for (name, wps, len) in missions::all() {
        let fuzzy = fly_mission(ControllerKind::Fuzzy, base, &wps, seed)?;
        let pid = fly_mission(ControllerKind::Pid, base, &wps, seed)?;
        out.push((name.to_string(), MissionPair { fuzzy, pid, nominal_length_m: len }));
    }
    let avoid = bench_avoidance(base, ControllerKind::Pid, encounters, seed)?;
    Ok((out, avoid))
}

/// `vnav bench control`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(long, default_value_t = 1000)]
    pub encounters: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Controller config (deploy/config/controller.toml layout; its [controller] table).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn main(a: &Args) -> Result<()> {
    let base = load_config(a.config.as_deref())?;
    let (missions, avoidance) = run(&base, a.encounters, a.seed)?;
    report::emit(&ControlBench { machine: report::machine(), missions, avoidance }, a.json.as_deref())
}

/// The benchmark's result: the table prints all of it, the JSON is [`ControlJson`].
pub struct ControlBench {
    pub machine: String,
    pub missions: Vec<(String, MissionPair)>,
    pub avoidance: AvoidanceFigures,
}

/// The JSON layout: `{"<mission>": {"fuzzy" | "pid": {"final_error_xy_m",
/// "final_error_z_m", "cross_track_rms_m"}}, "avoidance": {"encounters",
/// "success_pct"}}`; everything else (the machine too) is in the printed table.
#[derive(Serialize)]
pub struct ControlJson {
    pub avoidance: AvoidanceJson,
    #[serde(flatten)]
    pub missions: BTreeMap<String, MissionJson>,
}

#[derive(Serialize)]
pub struct AvoidanceJson {
    pub encounters: usize,
    pub success_pct: f64,
}

#[derive(Serialize)]
pub struct MissionJson {
    pub fuzzy: FlightJson,
    pub pid: FlightJson,
}

#[derive(Serialize)]
pub struct FlightJson {
    pub cross_track_rms_m: f64,
    pub final_error_xy_m: f64,
    pub final_error_z_m: f64,
}

impl From<&FlightFigures> for FlightJson {
    fn from(f: &FlightFigures) -> Self {
        Self { cross_track_rms_m: f.cross_track_rms_m, final_error_xy_m: f.final_error_xy_m, final_error_z_m: f.final_error_z_m }
    }
}

impl ControlBench {
    pub fn json(&self) -> ControlJson {
        ControlJson {
            avoidance: AvoidanceJson { encounters: self.avoidance.encounters, success_pct: self.avoidance.success_pct },
            missions: self.missions.iter().map(|(n, p)| (n.clone(), MissionJson { fuzzy: (&p.fuzzy).into(), pid: (&p.pid).into() })).collect(),
        }
    }
}

impl Serialize for ControlBench {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        self.json().serialize(s)
    }
}

impl Report for ControlBench {
    fn print_table(&self) {
        let a = &self.avoidance;
        println!("control benchmark on {} (lock-step vnav-sim, true pose, AR.Drone-like airframe)", self.machine);
        println!("{:<12} {:>7} | {:>8} {:>8} {:>8} {:>7} | {:>8} {:>8} {:>8} {:>7}", "mission", "length", "fz xy", "fz z", "fz xte", "fz t", "pid xy", "pid z", "pid xte", "pid t");
        for (name, p) in &self.missions {
            let f = |x: &FlightFigures| format!("{:>8.3} {:>8.3} {:>8.3} {:>6.1}{}", x.final_error_xy_m, x.final_error_z_m, x.cross_track_rms_m, x.time_s, if x.completed { " " } else { "!" });
            println!("{:<12} {:>6.1}m | {} | {}", name, p.nominal_length_m, f(&p.fuzzy), f(&p.pid));
        }
        println!("(m, m, m RMS, s; '!' = not finished; targets: xy <= 0.10 m, z <= 0.05 m)");
        println!(
            "avoidance: {} encounters at {:.1}-{:.1} m/s ({}), success {:.2} % ({} contacts, {} not finished; target >= 99.5 %)",
            a.encounters, a.speed_range_m_s[0], a.speed_range_m_s[1], a.controller, a.success_pct, a.contacts, a.not_completed
        );
        let b = |i: usize| format!("{}/{}", a.by_speed[i].1, a.by_speed[i].0);
        println!(
            "  failures by speed: 0.5-1 m/s {}, 1-1.5 m/s {}, 1.5-2 m/s {}; contacts while hover {}, track {}, avoid {}",
            b(0), b(1), b(2), a.contact_modes[0], a.contact_modes[1], a.contact_modes[2]
        );
        for (i, e) in a.failures.iter().take(20) {
            println!(
                "  failed #{i}: {:.2} m/s, first seen {} ahead (range {:.2} m), {} {:.2} m wide at {:+.2} m, {}",
                e.speed,
                e.first_detection_m.map_or("never".into(), |d| format!("{d:.2} m")),
                e.detect_range_m,
                if e.pillar { "pillar" } else { "box" },
                e.width_m,
                e.lateral_m,
                match (e.contact, e.contact_mode) {
                    (true, Some(m)) => format!("contact in {m:?}"),
                    (true, None) => "contact".into(),
                    _ => "leg end not reached in 60 s".into(),
                }
            );
        }
}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_has_exactly_the_issues_layout() {
        let f = FlightFigures { final_error_xy_m: 0.05, final_error_z_m: 0.01, cross_track_rms_m: 0.1, time_s: 50.0, completed: true };
        let m = vec![("diamond".to_string(), MissionPair { fuzzy: f.clone(), pid: f, nominal_length_m: 53.9 })];
        let a = AvoidanceFigures {
            encounters: 10,
            success_pct: 90.0,
            contacts: 1,
            not_completed: 0,
            controller: "pid".into(),
            speed_range_m_s: [0.5, 2.0],
            by_speed: [(3, 0), (3, 0), (4, 1)],
            contact_modes: [0, 0, 1],
            failures: Vec::new(),
        };
        let v = serde_json::to_value(ControlBench { machine: "cpu".into(), missions: m, avoidance: a }).unwrap();
        let keys = |v: &serde_json::Value| {
            let mut k = v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
            k.sort();
            k
        };
        assert_eq!(keys(&v), ["avoidance", "diamond"]);
        assert_eq!(keys(&v["diamond"]), ["fuzzy", "pid"]);
        assert_eq!(keys(&v["diamond"]["pid"]), ["cross_track_rms_m", "final_error_xy_m", "final_error_z_m"]);
        assert_eq!(keys(&v["avoidance"]), ["encounters", "success_pct"]);
        assert_eq!(v["avoidance"]["success_pct"], 90.0);
    }

    #[test]
    fn mission_lengths_are_the_seeds() {
        for (name, wps, len) in missions::all() {
            let l: f64 = wps.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum();
            assert!((l - len).abs() < 1e-9, "{name}: {l}");
        }
    }

    #[test]
    fn virtual_camera_sees_a_post_ahead_and_its_free_zones() {
        let cam = VirtualCamera {
            cam: ControllerConfig::default().avoidance.camera,
            corridor_half_m: 0.36,
            corridor_vertical_m: 0.2,
            detect_range_m: 1.2,
            very_close_m: 0.45,
        };
        // A 0.6 m post whose face is 1 m ahead, centred 0.1 m left: hull u from 320 − 0.4·310 to 320 + 0.2·310.
        let o = Obstacle { centre: [1.3, -0.1], yaw: 0.0, half: [0.3, 0.3], z: [-10.0, 0.0] };
        let s = cam.observe(&o, [0.0, 0.0, -1.5], 0.0);
        assert!(s.detected && !s.very_close);
        assert!((s.zones.left - 196.0).abs() < 1e-9 && (s.zones.right - (640.0 - 382.0)).abs() < 1e-9, "{:?}", s.zones);
        assert_eq!((s.zones.up, s.zones.down), (0.0, 0.0));
        // Out of range, off the corridor, or behind: nothing.
        assert!(!cam.observe(&o, [-0.5, 0.0, -1.5], 0.0).detected);
        assert!(!cam.observe(&o, [0.0, 1.0, -1.5], 0.0).detected);
        assert!(!cam.observe(&o, [0.5, 0.0, -1.5], PI).detected);
        assert!(cam.observe(&o, [0.7, 0.0, -1.5], 0.0).very_close);
    }
}
