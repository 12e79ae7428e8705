//! Faults: kill -9 of each service in turn mid-mission, and bad operator input.
//!
//! * Every service of the all-in-one setup but the simulator is killed with SIGKILL, one after
//!   the other, in one lock-step hop: each is back (its first heartbeat from the new process;
//!   the target is 1 s, printed, asserted with room for a loaded machine), the mission completes, and the vehicle never gets a stale or jumping setpoint.
//!   "Stale": the autopilot's own offboard-loss failsafe (the simulated PX4 drops to HOLD when
//!   no setpoint came for 0.5 s of simulated time) never triggers between the switch to
//!   OFFBOARD and the landing. "Jump": two consecutive commands of one controller differ in
//!   roll or pitch by more than its slew limit allows between their poses (+25 %: 0.10 rad
//!   over one 30 Hz frame with the flown config), or a restarted controller starts anywhere
//!   but level.
//! * A corrupt map, a mission outside the map or in an obstacle, a missing calibration file:
//!   `vnav fly` fails with one clear error line and the vehicle never arms.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use vnav_bus::{Node, Subscriber};
use vnav_schemas::{ControlMode, ControllerCommand, FlightMode, Health, VoPose, topics};
use vnav_tests::{Proc, unique_vehicle};

use crate::fly::{fly, fly_hop, out_dir, pid_in, repo};

/// The services killed, in this order (the simulator is the vehicle: not killed).
const KILLED: [&str; 6] = ["vo", "obstacle", "planner", "controller", "gateway", "bridge"];

/// What the test sees of the flight, all on the bus.
struct Watch {
    commands: Subscriber<ControllerCommand>,
    state: Subscriber<vnav_schemas::VehicleState>,
    poses: Subscriber<VoPose>,
    health: HashMap<&'static str, Subscriber<Health>>,
    /// Every controller command, in arrival order, with its arrival time.
    log: Vec<(Instant, ControllerCommand)>,
    vo: Vec<(Instant, VoPose)>,
    /// (service, pid, first heartbeat seen).
    beats: Vec<(&'static str, u32, Instant)>,
    offboard_seen: bool,
    landing: bool,
    /// Modes the autopilot reported after the switch to OFFBOARD and before the landing.
    failsafe: Vec<FlightMode>,
}

impl Watch {
    fn new(node: &Node) -> Watch {
        Watch {
            commands: node.subscribe(&topics::CONTROLLER_COMMAND).unwrap(),
            state: node.subscribe(&topics::VEHICLE_STATE).unwrap(),
            poses: node.subscribe(&topics::VO_POSE).unwrap(),
            health: KILLED.iter().map(|s| (*s, node.subscribe(&topics::health(s)).unwrap())).collect(),
            log: Vec::new(),
            vo: Vec::new(),
            beats: Vec::new(),
            offboard_seen: false,
            landing: false,
            failsafe: Vec::new(),
        }
    }

    fn pump(&mut self) {
        let now = Instant::now();
        while let Some(c) = self.commands.recv().unwrap() {
            self.landing |= c.mode == ControlMode::Land;
            self.log.push((now, c));
        }
        while let Some(p) = self.poses.recv().unwrap() {
            self.vo.push((now, p));
        }
        while let Some(s) = self.state.recv().unwrap() {
            match s.mode {
                FlightMode::Offboard => self.offboard_seen = true,
                // A restarted gateway reports Unknown until the autopilot's heartbeat.
                FlightMode::Unknown => {}
                FlightMode::Land => self.landing = true,
                m if self.offboard_seen && !self.landing && s.armed => self.failsafe.push(m),
                _ => {}
            }
        }
        for (name, sub) in &self.health {
            while let Some(h) = sub.recv().unwrap() {
                if !self.beats.iter().any(|(n, pid, _)| n == name && *pid == h.pid) {
                    self.beats.push((name, h.pid, now));
                }
            }
        }
    }

    fn first_beat(&self, service: &str, pid: u32) -> Option<Instant> {
        self.beats.iter().find(|(n, p, _)| *n == service && *p == pid).map(|b| b.2)
    }

    /// Pumps until `done` or `timeout`; false on timeout.
    fn until(&mut self, p: &mut Proc, timeout: Duration, mut done: impl FnMut(&mut Watch, &mut Proc) -> bool) -> bool {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            self.pump();
            if done(self, p) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        false
    }
}

/// The flown controller config's attitude slew limit (rad/s) and the hop scenario's downward
/// camera frame period (s): what bounds the step between two commands.
fn slew_and_frame() -> (f64, f64) {
    let load = |p: &str| vnav_bus::config::load_toml::<serde_json::Value>(&repo().join(p)).unwrap_or_else(|e| panic!("{p}: {e:#}"));
    let slew = load("deploy/config/controller.toml")["controller"]["slew"]["attitude_rad_s"].as_f64().expect("controller.slew.attitude_rad_s");
    let scenario = load("deploy/scenarios/hop.toml");
    let hz = scenario["cameras"]["down"]["frame_rate_hz"].as_f64().expect("the downward camera's frame_rate_hz");
    (slew, 1.0 / hz)
}

/// The pid of `service`'s current process from the launcher's lines.
fn current_pid(p: &mut Proc, service: &str) -> Option<i32> {
    let started = format!("launch: started {service} (pid");
    let restarted = format!("launch: restarted {service} (pid");
    p.stderr().iter().rev().find(|l| l.contains(&started) || l.contains(&restarted)).and_then(|l| pid_in(l))
}

fn tail(p: &mut Proc) -> Vec<String> {
    p.stderr().iter().rev().take(30).rev().cloned().collect()
}

#[test]
fn each_service_killed_mid_mission_is_back_and_the_mission_completes() {
    let (v, out) = (unique_vehicle("flt"), out_dir());
    let mut p = fly_hop(&v, &out, true);
    let node = Node::with("faults", &v, None, 0).unwrap();
    let mut w = Watch::new(&node);

    let tracking = |w: &Watch, since: usize, n: usize| w.log[since.min(w.log.len())..].iter().filter(|(_, c)| c.mode == ControlMode::Track).count() >= n;
    // Mid-mission: tracking, and 1 m along the first leg.
    let along = |w: &Watch| w.vo.last().is_some_and(|(_, p)| p.position[0].hypot(p.position[1]) > 1.0);
    assert!(w.until(&mut p, Duration::from_secs(300), |w, _| tracking(w, 0, 20) && along(w)), "never tracking: {:#?}", tail(&mut p));

    let mut back = Vec::new();
    let mut kills: Vec<(&str, Instant)> = Vec::new();
    for service in KILLED {
        let pid = current_pid(&mut p, service).unwrap_or_else(|| panic!("no pid of {service}"));
        let (commands_before, poses_before) = (w.log.len(), w.vo.len());
        // SAFETY: kill(2) on a process of this test's launcher.
        unsafe { libc::kill(pid, libc::SIGKILL) };
        let killed = Instant::now();
        kills.push((service, killed));
        let restarted = w.until(&mut p, Duration::from_secs(10), |_, p| current_pid(p, service).is_some_and(|n| n != pid));
        assert!(restarted, "the launcher did not restart {service}: {:#?}", tail(&mut p));
        let respawned = killed.elapsed();
        let new_pid = current_pid(&mut p, service).unwrap() as u32;
        assert!(
            w.until(&mut p, Duration::from_secs(20), |w, _| w.first_beat(service, new_pid).is_some()),
            "no heartbeat from the restarted {service} (pid {new_pid}): {:#?}",
            tail(&mut p)
        );
        let after = w.first_beat(service, new_pid).unwrap() - killed;
        eprintln!("faults: {service} killed (pid {pid}), back as pid {new_pid} after {} ms (started again after {} ms)", after.as_millis(), respawned.as_millis());
        back.push((service, after, respawned));
        // The loop runs again: the controller commands a fresh pose after the restart.
        let flowing = w.until(&mut p, Duration::from_secs(60), |w, _| w.log.len() >= commands_before + 30 && w.vo.len() >= poses_before + 30);
        assert!(flowing || w.landing, "the loop did not resume after {service}'s restart: {:#?}", tail(&mut p));
        if service == "vo" {
            // The restarted VO resumes from where the vehicle is, not from the origin.
            let last = w.vo[..poses_before].last().map(|x| x.1.position).unwrap();
            let beat = w.first_beat(service, new_pid).unwrap();
            let first = w.vo[poses_before..].iter().find(|x| x.0 >= beat).map(|x| x.1.position).expect("poses of the restarted VO");
            let d = ((first[0] - last[0]).powi(2) + (first[1] - last[1]).powi(2)).sqrt();
            assert!(d < 0.3, "the restarted VO starts {d:.2} m from the last pose ({last:?} → {first:?})");
        }
    }
    let status = p.wait_exit(Duration::from_secs(600)).expect("vnav fly did not finish");
    w.pump();

    // Back = the new process's first heartbeat; started = the launcher's line naming it (its
    // restart delay and the process's start), the rest is the service's own start-up.
    eprintln!("| service | back after kill -9 (ms) | of which: the launcher started it again (ms) |\n|---|---|---|");
    for (s, d, r) in &back {
        eprintln!("| {s} | {} | {} |", d.as_millis(), r.as_millis());
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["success"].as_bool().unwrap() && status.success(), "{summary}");
    // The target is 1 s (the figures above). On a loaded machine a debug build starts
    // slower: what must hold is that each is back before the lock-step simulation stops
    // waiting for it (the hop scenario's clock timeout, 5 s), so the vehicle's world never
    // moves on without it.
    for (s, d, _) in &back {
        assert!(*d <= Duration::from_secs(4), "{s} back after {d:?}");
    }
    assert!(w.offboard_seen, "never in OFFBOARD");
    assert!(w.failsafe.is_empty(), "the autopilot left OFFBOARD mid-flight (setpoints stale): {:?}", w.failsafe);
    // No jump: consecutive commands of one controller process (seq rises within one) ramp;
    // a restarted one (seq starts again) starts level. "Ramp" is the controller's own slew
    // limit over the time between the two commands' poses (their stamps; the controller's dt,
    // which it clamps to 0.2 s), at least one camera frame, plus 25 %: 2.5 rad/s over a 30 Hz
    // frame allows 0.083 rad and flags 0.104 (a restarted controller starting from a non-hover
    // output, a limiter bypassed: 0.1-0.35 rad in one step).
    let (slew, frame_s) = slew_and_frame();
    let mut closest = 0.0f64; // the largest step as a share of its bound
    // Where a jump came: after which kill, how long after it.
    let when = |t: Instant| match kills.iter().rev().find(|k| k.1 <= t) {
        Some((s, k)) => format!("{} ms after the {s} kill", (t - *k).as_millis()),
        None => format!("{} ms before the first kill", kills.first().map(|k| (k.1 - t).as_millis()).unwrap_or(0)),
    };
    for pair in w.log.windows(2) {
        let (a, (t, b)) = (&pair[0].1, &pair[1]);
        if b.stamp.seq < a.stamp.seq {
            assert!(b.nav.roll.abs() < 0.05 && b.nav.pitch.abs() < 0.05, "restarted controller's first command {b:?}, {}", when(*t));
        } else {
            let (x, y) = (&a.nav, &b.nav);
            let dt = (b.stamp.stamp_ns.saturating_sub(a.stamp.stamp_ns) as f64 * 1e-9).clamp(frame_s, 0.2);
            let jump = 1.25 * slew * dt;
            closest = closest.max((x.roll - y.roll).abs().max((x.pitch - y.pitch).abs()) / jump);
            assert!(
                (x.roll - y.roll).abs() < jump && (x.pitch - y.pitch).abs() < jump,
                "setpoint jump (≥ {jump:.3} rad) {x:?} -> {y:?} ({:?} → {:?}, seq {} → {}), {}",
                a.mode,
                b.mode,
                a.stamp.seq,
                b.stamp.seq,
                when(*t)
            );
        }
    }
    eprintln!("faults: the largest roll/pitch step was {:.0} % of its bound ({} commands)", 100.0 * closest, w.log.len());
    let _ = std::fs::remove_dir_all(&out);
}

/// A scratch project root: `deploy/config` and `deploy/link` are the repository's, missions and maps are made
/// here (paths in a mission are relative to the root, or absolute).
struct Scratch {
    root: std::path::PathBuf,
}

impl Scratch {
    fn new() -> Scratch {
        let root = out_dir();
        std::fs::create_dir_all(root.join("deploy/missions")).unwrap();
        std::fs::create_dir_all(root.join("deploy/maps")).unwrap();
        for d in ["config", "link"] {
            std::os::unix::fs::symlink(repo().join("deploy").join(d), root.join("deploy").join(d)).unwrap();
        }
        Scratch { root }
    }

    fn write(&self, rel: &str, text: &str) -> String {
        std::fs::write(self.root.join(rel), text).unwrap();
        self.root.join(rel).to_string_lossy().into_owned()
    }

    /// A hall mission (deploy/maps/hall.yaml unless `map` is given) with these lines added.
    fn mission(&self, name: &str, map: Option<&str>, setup: Option<&str>, start_goal: &str) -> String {
        let r = repo().canonicalize().unwrap();
        let text = format!(
            "[mission]\nname = '{name}'\nsetup = '{}'\nscenario = '{}'\nmap = '{}'\n{start_goal}\n",
            setup.map(str::to_string).unwrap_or_else(|| r.join("deploy/sim.toml").to_string_lossy().into_owned()),
            r.join("deploy/scenarios/hall.toml").display(),
            map.map(str::to_string).unwrap_or_else(|| r.join("deploy/maps/hall.yaml").to_string_lossy().into_owned()),
        );
        self.write(&format!("deploy/missions/{name}.toml"), &text)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// Runs `vnav fly` on a bad mission: it must fail fast with one `vnav fly: error:` line that
/// says `why`, and start no service (so the vehicle never arms).
fn refused(s: &Scratch, mission: &str, why: &[&str]) {
    let v = unique_vehicle("bad");
    let mut p = fly(mission, &v, &s.root.join("out"), true);
    let status = p.wait_exit(Duration::from_secs(120)).expect("vnav fly did not give up on bad input");
    let err = p.stderr().to_vec();
    assert!(!status.success(), "{mission}: exit {status:?}");
    let lines: Vec<&String> = err.iter().filter(|l| l.contains("error")).collect();
    assert_eq!(lines.len(), 1, "{mission}: one error line, got {err:#?}");
    for w in why {
        assert!(lines[0].starts_with("vnav fly: error:") && lines[0].contains(w), "{mission}: {:?} does not say {w:?}", lines[0]);
    }
    assert!(!err.iter().any(|l| l.contains("launch:")), "{mission}: services were started: {err:#?}");
}

#[test]
fn bad_operator_input_is_refused_with_one_clear_line_and_nothing_flies() {
    let s = Scratch::new();
    // A corrupt map: the PGM's header promises more pixels than follow.
    s.write("deploy/maps/corrupt.pgm", "P5\n20 14\n255\nnot enough pixels");
    let corrupt = s.write(
        "deploy/maps/corrupt.yaml",
        "image: corrupt.pgm\nresolution: 1.0\norigin: [-2.5, -4.5, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    );
    let m = s.mission("corrupt", Some(&corrupt), None, "start = [0.0, 0.0]\ngoal = [14.5, 2.0]");
    refused(&s, &m, &["map", "corrupt.yaml", "header says 20x14"]);
    // A map that is no YAML at all.
    let garbage = s.write("deploy/maps/garbage.yaml", "{{{ not: [yaml");
    refused(&s, &s.mission("garbage", Some(&garbage), None, "goal = [14.5, 2.0]"), &["garbage.yaml", "YAML"]);
    // Missions outside the map (20 x 14 m from (-2.5, -4.5)) or on its block of shelving.
    refused(&s, &s.mission("goal_out", None, None, "start = [0.0, 0.0]\ngoal = [40.0, 2.0]"), &["goal point (40.00, 2.00) is outside the map"]);
    refused(&s, &s.mission("start_out", None, None, "start = [-9.0, 0.0]\ngoal = [14.5, 2.0]"), &["start point (-9.00, 0.00) is outside the map"]);
    refused(&s, &s.mission("goal_block", None, None, "start = [0.0, 0.0]\ngoal = [6.5, 0.0]"), &["goal point (6.50, 0.00)", "in an obstacle"]);
    // A missing calibration file.
    let setup = std::fs::read_to_string(repo().join("deploy/sim.toml"))
        .unwrap()
        .replace("config = \"deploy/config/vo.toml\"", "config = \"deploy/config/vo.toml\"\nset = { calibration = \"deploy/config/no-such-camera.yaml\" }");
    let setup = s.write("deploy/nocal.toml", &setup);
    refused(&s, &s.mission("nocal", None, Some(&setup), "start = [0.0, 0.0]\ngoal = [14.5, 2.0]"), &["service vo", "no-such-camera.yaml"]);
}
