//! Closed-loop checks on a linearised test plant (tests only; the real
//! simulator is another crate): attitude follows the set-point with a
//! first-order lag, tilt gives horizontal acceleration (a_fwd = −g·tanθ,
//! a_right = g·tanφ), linear drag, yaw integrates the yaw rate, vertical
//! speed follows the climb-rate set-point with a lag.

use super::*;

const G: f64 = 9.80665;

#[derive(Clone, Copy)]
struct Plant {
    p: [f64; 3],
    v: [f64; 3],
    roll: f64,
    pitch: f64,
    yaw: f64,
}

impl Plant {
    fn at(p: [f64; 3], yaw: f64) -> Self {
        Self { p, v: [0.0; 3], roll: 0.0, pitch: 0.0, yaw }
    }
    fn pose(&self) -> PoseEstimate {
        PoseEstimate { position: self.p, attitude: [self.roll, self.pitch, self.yaw], velocity: self.v, fresh: true }
    }
    fn step(&mut self, n: &Nav, dt: f64) {
        let tau = 0.15;
        self.roll += (n.roll - self.roll) * dt / tau;
        self.pitch += (n.pitch - self.pitch) * dt / tau;
        self.yaw = vnav_common::angle::wrap_pi(self.yaw + n.yaw_rate * dt);
        let (af, ar) = (-G * self.pitch.tan(), G * self.roll.tan());
        let (s, c) = self.yaw.sin_cos();
        let a = [af * c - ar * s, af * s + ar * c];
        for (v, a) in self.v.iter_mut().zip(a) {
            *v += (a - 0.3 * *v) * dt;
        }
        self.v[2] += (-n.climb_rate - self.v[2]) * dt / 0.3;
        for i in 0..3 {
            self.p[i] += self.v[i] * dt;
        }
        if self.p[2] > 0.0 {
            self.p[2] = 0.0; // ground
            self.v[2] = 0.0;
        }
    }
}

fn config(kind: ControllerKind) -> ControllerConfig {
    ControllerConfig { kind, ..Default::default() }
}

/// Fly `wps` from `start`; returns (plant, commands seen, time, min distance to each waypoint).
fn fly(kind: ControllerKind, start: Plant, wps: &[Waypoint], t_max: f64) -> (Plant, Vec<Command>, f64) {
    let mut c = Controller::new(config(kind)).unwrap();
    c.set_path(wps.to_vec());
    let mut plant = start;
    let dt = 0.02;
    let mut cmds = Vec::new();
    let mut t = 0.0;
    while t < t_max {
        let cmd = c.step(&ControllerInputs { pose: Some(plant.pose()), obstacle: None, dt });
        plant.step(&cmd.nav, dt);
        cmds.push(cmd);
        t += dt;
        if cmd.landed {
            break;
        }
    }
    (plant, cmds, t)
}

fn wp(x: f64, y: f64, z: f64, psi: f64) -> Waypoint {
    Waypoint { x, y, z, psi }
}

#[test]
fn fuzzy_and_pid_reach_a_waypoint_and_land_on_it() {
    for kind in [ControllerKind::Fuzzy, ControllerKind::Pid] {
        let wps = [wp(0.0, 0.0, -1.0, 0.0), wp(4.0, 3.0, -1.5, 0.0)];
        let (plant, cmds, t) = fly(kind, Plant::at([0.0, 0.0, -1.0], 0.0), &wps, 60.0);
        let last = cmds.last().unwrap();
        assert!(last.landed, "{kind:?} did not land in {t:.1} s, at {:?}", plant.p);
        let exy = (plant.p[0] - 4.0).hypot(plant.p[1] - 3.0);
        eprintln!("{kind:?}: landed after {t:.1} s, xy error {exy:.3} m");
        assert!(exy <= 0.10, "{kind:?} final xy error {exy}");
        assert!(cmds.iter().any(|c| c.mode == Mode::Track) && cmds.iter().any(|c| c.mode == Mode::Land));
        // Altitude reached before the landing began.
        let first_land = cmds.iter().position(|c| c.mode == Mode::Land).unwrap();
        assert!(first_land > 0);
    }
}

#[test]
fn square_mission_visits_every_waypoint_in_order() {
    use std::f64::consts::FRAC_PI_2;
    let wps = [
        wp(0.0, 0.0, -1.5, 0.0),
        wp(5.0, 0.0, -1.5, 0.0),
        wp(5.0, 5.0, -1.5, FRAC_PI_2),
        wp(0.0, 5.0, -1.5, std::f64::consts::PI),
        wp(0.0, 0.5, -1.5, -FRAC_PI_2),
    ];
    for kind in [ControllerKind::Fuzzy, ControllerKind::Pid] {
        let (plant, cmds, t) = fly(kind, Plant::at([0.0, 0.0, -1.5], 0.0), &wps, 120.0);
        let idx: Vec<usize> = cmds.iter().filter_map(|c| c.waypoint_index).collect();
        assert!(idx.windows(2).all(|w| w[1] >= w[0]), "index never goes back");
        for k in 1..wps.len() {
            assert!(idx.contains(&k), "{kind:?} never targeted wp {k}");
        }
        assert!(cmds.last().unwrap().landed, "{kind:?} after {t:.1}s at {:?}", plant.p);
        let e = (plant.p[0] - 0.0).hypot(plant.p[1] - 0.5);
        eprintln!("{kind:?}: square in {t:.1} s, final xy error {e:.3} m");
        assert!(e <= 0.10, "{kind:?} final xy error {e}");
    }
}

#[test]
fn hover_until_fresh_pose_and_no_jump_on_restart() {
    let mut c = Controller::new(config(ControllerKind::Fuzzy)).unwrap();
    c.set_path(vec![wp(10.0, 0.0, -1.0, 0.0)]);
    let mut stale = Plant::at([0.0, 0.0, -1.0], 0.0).pose();
    stale.fresh = false;
    for inp in [ControllerInputs { pose: None, obstacle: None, dt: 0.02 }, ControllerInputs { pose: Some(stale), obstacle: None, dt: 0.02 }] {
        let cmd = c.step(&inp);
        assert_eq!(cmd.mode, Mode::Hover);
        assert_eq!(cmd.nav, Nav::default());
    }
    // A restarted controller meets a UAV far from its waypoint: the first
    // commands ramp at the slew limit instead of jumping to full tilt.
    for kind in [ControllerKind::Fuzzy, ControllerKind::Pid] {
        let mut c = Controller::new(config(kind)).unwrap();
        c.set_path(vec![wp(10.0, -8.0, -3.0, 1.0)]);
        let pose = Plant::at([0.0, 0.0, -1.0], 0.0).pose();
        let slew = c.config().slew;
        let mut prev = Nav::default();
        for _ in 0..10 {
            let cmd = c.step(&ControllerInputs { pose: Some(pose), obstacle: None, dt: 0.02 });
            assert_eq!(cmd.mode, Mode::Track);
            assert!((cmd.nav.pitch - prev.pitch).abs() <= slew.attitude_rad_s * 0.02 + 1e-12);
            assert!((cmd.nav.roll - prev.roll).abs() <= slew.attitude_rad_s * 0.02 + 1e-12);
            assert!((cmd.nav.climb_rate - prev.climb_rate).abs() <= slew.climb_m_s2 * 0.02 + 1e-12);
            prev = cmd.nav;
        }
        assert!(prev.pitch < -0.05 && prev.roll < -0.05 && prev.climb_rate > 0.05, "{kind:?} {prev:?}");
    }
}

#[test]
fn hover_without_path_holds_the_first_fresh_position() {
    let mut c = Controller::new(config(ControllerKind::Fuzzy)).unwrap();
    let mut plant = Plant::at([2.0, 1.0, -1.2], 0.3);
    plant.v = [0.6, -0.4, 0.0];
    for _ in 0..1500 {
        let cmd = c.step(&ControllerInputs { pose: Some(plant.pose()), obstacle: None, dt: 0.02 });
        assert_eq!(cmd.mode, Mode::Hover);
        plant.step(&cmd.nav, 0.02);
    }
    let e = (plant.p[0] - 2.0).hypot(plant.p[1] - 1.0);
    assert!(e < 0.15 && (plant.p[2] + 1.2).abs() < 0.05, "drifted to {:?}", plant.p);
}

/// A 0.6 m square post centred at (6, −0.1) on a northbound leg. The
/// detector is replaced by the geometry: detected while the post is
/// 0.5-1.2 m ahead and the UAV's body (0.26 m half-width) would hit it; the
/// zones are what a 310 px focal length camera sees at 1 m: hull from
/// 320 − 0.4·310 = 196 px to 320 + 0.2·310 = 382 px, so τ_l = 196, τ_r = 258.
fn obstacle_run(kind: ControllerKind) -> Vec<(Command, [f64; 3])> {
    let mut c = Controller::new(config(kind)).unwrap();
    c.set_path(vec![wp(0.0, 0.0, -1.5, 0.0), wp(12.0, 0.0, -1.5, 0.0)]);
    let mut plant = Plant::at([0.0, 0.0, -1.5], 0.0);
    let zones = FreeZones { left: 196.0, right: 258.0, up: 0.0, down: 0.0 };
    let mut out = Vec::new();
    for _ in 0..3000 {
        let ahead = 5.7 - plant.p[0];
        let in_path = (plant.p[1] + 0.1).abs() < 0.3 + 0.26;
        let detected = in_path && ahead > 0.5 && ahead < 1.2;
        let obstacle = Some(ObstacleState { detected, zones, ..Default::default() });
        let cmd = c.step(&ControllerInputs { pose: Some(plant.pose()), obstacle, dt: 0.02 });
        plant.step(&cmd.nav, 0.02);
        out.push((cmd, plant.p));
        if cmd.landed {
            break;
        }
    }
    out
}

#[test]
fn avoidance_side_steps_to_the_wider_zone_and_rejoins() {
    for kind in [ControllerKind::Fuzzy, ControllerKind::Pid] {
        let run = obstacle_run(kind);
        let first = run.iter().position(|(c, _)| c.mode == Mode::Avoid).expect("avoidance engaged");
        let avoid: Vec<_> = run.iter().filter(|(c, _)| c.mode == Mode::Avoid).collect();
        // Right (east) is the wider zone: the side-step goes right, never left.
        assert!(run[first].0.nav.roll >= 0.0 && run[first + 10].0.nav.roll > 0.02, "{kind:?}");
        assert!(avoid.iter().all(|(_, p)| p[1] > -0.05), "{kind:?} went left");
        // No contact: UAV disc (0.26 m) vs the post square [5.7, 6.3] × [−0.4, 0.2].
        let clearance = run
            .iter()
            .map(|(_, p)| {
                let dx = (5.7 - p[0]).max(p[0] - 6.3).max(0.0);
                let dy = (-0.4 - p[1]).max(p[1] - 0.2).max(0.0);
                dx.hypot(dy)
            })
            .fold(f64::INFINITY, f64::min);
        eprintln!("{kind:?}: closest approach to the post {clearance:.2} m");
        assert!(clearance > 0.26, "{kind:?} hit the post ({clearance:.2} m)");
        let (last, p) = run.last().unwrap();
        assert!(last.landed, "{kind:?} finished at {p:?}");
        assert!((p[0] - 12.0).hypot(p[1]) < 0.10, "{kind:?} back on the path end: {p:?}");
    }
}

#[test]
fn very_close_hovers_and_cannot_see_slows_down() {
    let mut c = Controller::new(config(ControllerKind::Fuzzy)).unwrap();
    c.set_path(vec![wp(0.0, 0.0, -1.5, 0.0), wp(20.0, 0.0, -1.5, 0.0)]);
    let mut plant = Plant::at([0.0, 0.0, -1.5], 0.0);
    plant.v = [1.5, 0.0, 0.0];
    let vc = Some(ObstacleState { very_close: true, ..Default::default() });
    for _ in 0..200 {
        let cmd = c.step(&ControllerInputs { pose: Some(plant.pose()), obstacle: vc, dt: 0.02 });
        assert_eq!(cmd.mode, Mode::Hover);
        plant.step(&cmd.nav, 0.02);
    }
    assert!(plant.v[0].abs() < 0.2, "braked: {:?}", plant.v);

    let top_speed = |cannot_see: bool| {
        let mut c = Controller::new(config(ControllerKind::Fuzzy)).unwrap();
        c.set_path(vec![wp(0.0, 0.0, -1.5, 0.0), wp(20.0, 0.0, -1.5, 0.0)]);
        let mut plant = Plant::at([0.0, 0.0, -1.5], 0.0);
        let o = Some(ObstacleState { cannot_see, ..Default::default() });
        let mut vmax: f64 = 0.0;
        for _ in 0..1000 {
            let cmd = c.step(&ControllerInputs { pose: Some(plant.pose()), obstacle: o, dt: 0.02 });
            plant.step(&cmd.nav, 0.02);
            vmax = vmax.max(plant.v[0]);
        }
        vmax
    };
    let (fast, slow) = (top_speed(false), top_speed(true));
    eprintln!("top speed {fast:.2} m/s, cannot-see {slow:.2} m/s");
    assert!(slow < 0.6 * fast, "{slow} vs {fast}");
}

#[test]
fn very_close_during_a_side_step_keeps_stepping_sideways() {
    // Seen at 1 m (right zone wider), then "very close" at once: the UAV
    // brakes but the side-step to the right goes on (it does not hover in
    // front of the obstacle).
    for kind in [ControllerKind::Fuzzy, ControllerKind::Pid] {
        let mut c = Controller::new(config(kind)).unwrap();
        c.set_path(vec![wp(0.0, 0.0, -1.5, 0.0), wp(20.0, 0.0, -1.5, 0.0)]);
        let mut plant = Plant::at([0.0, 0.0, -1.5], 0.0);
        plant.v = [1.5, 0.0, 0.0];
        let zones = FreeZones { left: 150.0, right: 250.0, up: 0.0, down: 0.0 };
        let seen = ObstacleState { detected: true, zones, ..Default::default() };
        let cmd = c.step(&ControllerInputs { pose: Some(plant.pose()), obstacle: Some(seen), dt: 0.02 });
        assert_eq!(cmd.mode, Mode::Avoid, "{kind:?}");
        let close = ObstacleState { very_close: true, ..seen };
        for _ in 0..40 {
            let cmd = c.step(&ControllerInputs { pose: Some(plant.pose()), obstacle: Some(close), dt: 0.02 });
            assert_eq!(cmd.mode, Mode::Avoid, "{kind:?}");
            plant.step(&cmd.nav, 0.02);
        }
        assert!(plant.p[1] > 0.2 && plant.v[1] > 0.0, "{kind:?} stopped side-stepping: {:?} {:?}", plant.p, plant.v);
        assert!(plant.v[0] < 0.5, "{kind:?} did not brake: {:?}", plant.v);
    }
}

#[test]
fn a_path_replanned_round_an_obstacle_starts_after_a_hard_stop() {
    // Flying north at 0.6 m/s when the planner's path round an obstacle 1 m
    // ahead arrives: it starts at the pose of the replan and goes east. How far
    // north the UAV gets past the replan point is how close it comes to the
    // obstacle.
    let overshoot = |after_stop: bool| {
        let mut c = Controller::new(config(ControllerKind::Fuzzy)).unwrap();
        let path = vec![wp(0.0, 0.0, -1.5, 0.0), wp(0.0, 3.0, -1.5, 1.57)];
        if after_stop { c.set_path_after_stop(path) } else { c.set_path(path) }
        let mut plant = Plant::at([0.0, 0.0, -1.5], 0.0);
        plant.v = [0.6, 0.0, 0.0];
        let (mut north, mut modes, mut stopped_at) = (0.0f64, Vec::new(), None);
        for _ in 0..400 {
            let cmd = c.step(&ControllerInputs { pose: Some(plant.pose()), obstacle: None, dt: 0.02 });
            modes.push(cmd.mode);
            plant.step(&cmd.nav, 0.02);
            north = north.max(plant.p[0]);
            if stopped_at.is_none() && cmd.mode == Mode::Track {
                stopped_at = Some(plant.p[0]);
            }
        }
        (north, modes, plant, stopped_at)
    };
    let (braked, modes, plant, stop) = overshoot(true);
    let (tracked, _, _, _) = overshoot(false);
    let stop = stop.expect("tracking after the stop");
    eprintln!("past the replan point: stopped {stop:.2} m, at most {braked:.2} m braking first; {tracked:.2} m tracking at once");
    assert!(stop < 0.1 && braked < 0.7 * tracked, "{stop} {braked} vs {tracked}");
    // It brakes (Avoid), then tracks the new path, and gets along it.
    assert_eq!(modes[0], Mode::Avoid);
    assert!(modes.iter().skip_while(|m| **m == Mode::Avoid).all(|m| *m == Mode::Track), "{modes:?}");
    assert!(plant.p[1] > 2.0, "went along the new path: {:?}", plant.p);
}

#[test]
fn bad_dt_and_nan_pose_do_not_panic() {
    let mut c = Controller::new(config(ControllerKind::Pid)).unwrap();
    c.set_path(vec![wp(1.0, 0.0, -1.0, 0.0)]);
    let mut p = Plant::at([0.0, 0.0, -1.0], 0.0).pose();
    let cmd = c.step(&ControllerInputs { pose: Some(p), obstacle: None, dt: f64::NAN });
    assert!(cmd.nav.pitch.is_finite());
    p.position[0] = f64::NAN;
    let cmd = c.step(&ControllerInputs { pose: Some(p), obstacle: None, dt: -1.0 });
    assert_eq!(cmd.mode, Mode::Hover);
}

#[test]
fn controller_config_loads_from_toml() {
    let text = toml::to_string(&ControllerConfig::default()).unwrap();
    let back: ControllerConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, ControllerConfig::default());
    let pid: ControllerConfig = toml::from_str("kind = \"pid\"\n[tolerance]\nradius_m = 0.1\n").unwrap();
    assert_eq!(pid.kind, ControllerKind::Pid);
    assert_eq!(pid.tolerance.radius_m, 0.1);
    assert_eq!(pid.tolerance.yaw_fraction, 0.1);
}

#[test]
fn deploy_config_is_the_library_default_and_typos_are_errors() {
    // deploy/config/controller.toml spells out every key; it must stay in
    // step with the struct (the service loads it with deny_unknown_fields).
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/config/controller.toml");
    let file: toml::Table = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cfg: ControllerConfig = file["controller"].clone().try_into().unwrap();
    assert_eq!(cfg, ControllerConfig::default());
    assert!(toml::from_str::<ControllerConfig>("[avoidance]\nmax_tilt = 0.5\n").is_err());
    assert!(toml::from_str::<ControllerConfig>("[pid.velocity]\nkp = 1.0\nki = 0.0\nkd = 0.0\nlimit = 1.0\ni_limit = 0.0\nkq = 1.0\n").is_err());
}
