//! The ground station: `vnav-ground` against a simulated flight (the lock-step hop
//! of fly.rs, with its bridge on loopback), driven in a real browser (Debian's chromium,
//! headless, by tests/browser/dashboard.mjs with playwright-core): frames of both cameras,
//! poses and every service's health arrive in the page; bad operator input is refused in
//! the page and nothing is published; Abort lands the vehicle, which disarms.

use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use vnav_bus::Node;
use vnav_schemas::topics;
use vnav_tests::{Proc, cmd, unique_vehicle};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The driver's node_modules, as scripts/setup.sh installs them (`npm ci`, once).
fn browser_driver() -> PathBuf {
    let dir = repo().join("tests/browser");
    assert!(Path::new("/usr/bin/chromium").exists(), "/usr/bin/chromium missing: run scripts/setup.sh");
    if !dir.join("node_modules/playwright-core/package.json").exists() {
        let s = Command::new("npm").args(["ci", "--no-audit", "--no-fund", "--loglevel=error"]).current_dir(&dir).status();
        assert!(s.is_ok_and(|s| s.success()), "npm ci in tests/browser failed (is node/npm installed? scripts/setup.sh)");
    }
    dir.join("dashboard.mjs")
}

#[test]
fn the_dashboard_shows_a_flight_and_its_abort_lands_the_vehicle() {
    let script = browser_driver();
    let v = unique_vehicle("gnd");
    let out = std::env::temp_dir().join(format!("vnav-ground-{v}"));
    std::fs::create_dir_all(&out).unwrap();
    let mavlink = UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let link = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();

    // The vehicle side: the all-in-one setup flying the hop in lock-step, bridge on `link`.
    let mut c = cmd("vnav", &v);
    c.env("VNAV_RUN_DIR", &out).current_dir(repo()).args(["fly", "deploy/missions/hop.toml", "--lockstep", "--operator-start", "--out"]).arg(&out);
    c.args(["--mavlink-port", &mavlink.to_string(), "--link-port", &link.to_string()]);
    let mut fly = Proc::spawn(c, "vnav fly");

    // What reaches the vehicle's bus from the link, watched from the start.
    let node = Node::with("groundtest", &v, None, 0).unwrap();
    let plans = node.subscribe(&topics::MISSION_PLAN).unwrap();
    let states = node.subscribe(&topics::VEHICLE_STATE).unwrap();

    // The ground side: the shipped config, on a free port, joined to this flight's bridge.
    let mut g = cmd("vnav-ground", &v);
    g.current_dir(repo()).args(["--config", "deploy/config/ground.toml"]);
    g.env("VNAV_CONFIG_SET", format!("http = \"127.0.0.1:0\", link = {{ connect = [\"tcp/127.0.0.1:{link}\"] }}"));
    let mut ground = Proc::spawn(g, "vnav-ground");
    let (line, _) = ground
        .wait_for(Duration::from_secs(60), |l| l.starts_with("dashboard: "))
        .unwrap_or_else(|| panic!("vnav-ground did not serve: {:?}", ground.stderr()));
    let url = line.trim_start_matches("dashboard: ").to_string();

    // A corrupt map for the bad-input check.
    let bad = out.join("corrupt.yaml");
    std::fs::write(out.join("corrupt.pgm"), b"P5\n40 40\n255\ntruncated").unwrap();
    std::fs::write(&bad, "image: corrupt.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\n").unwrap();
    let shot = out.join("dashboard.png");

    let mut browser = Command::new("node");
    browser.arg(&script).arg(&url).args(["--start", "--bad-map"]).arg(&bad).args(["--outside-map", "deploy/maps/hall.yaml", "--timeout-s", "400"]);
    browser.arg("--screenshot").arg(&shot);
    let mut b = Proc::spawn(browser, "browser");

    // Meanwhile the vehicle's state: armed and airborne, then down and disarmed.
    let (mut was_armed, mut max_alt, mut down_disarmed) = (false, 0.0f64, false);
    let mut map_plans = 0;
    let t0 = Instant::now();
    let status = loop {
        while let Some(s) = states.recv().unwrap() {
            was_armed |= s.armed;
            max_alt = max_alt.max(s.altitude_sonar_m.or(s.altitude_baro_m).unwrap_or(0.0));
            down_disarmed = was_armed && max_alt > 1.0 && s.landed && !s.armed;
        }
        while let Some(p) = plans.recv().unwrap() {
            map_plans += p.map.is_some() as u32;
        }
        if let Some(st) = b.wait_exit(Duration::from_millis(50)) {
            break st;
        }
        assert!(t0.elapsed() < Duration::from_secs(700), "the browser test did not finish: {:?}", b.stderr());
    };
    let report = std::iter::from_fn(|| b.line(Duration::from_secs(5))).find(|l| l.starts_with('{')).unwrap_or_default();
    assert!(status.success(), "browser: {report}\n{:?}\nground: {:?}", b.stderr(), ground.stderr().iter().rev().take(20).collect::<Vec<_>>());
    let seen: serde_json::Value = serde_json::from_str(&report).unwrap_or_else(|e| panic!("{e}: {report}"));

    // Live data arrived in the page.
    assert!(seen["frames_down"].as_u64().unwrap() >= 5 && seen["frames_front"].as_u64().unwrap() >= 5, "{seen}");
    assert!(seen["cam_down_width"].as_u64().unwrap() > 0, "the downward frame did not decode in the browser: {seen}");
    let services: Vec<&str> = seen["services_shown"].as_array().unwrap().iter().filter_map(|s| s.as_str()).collect();
    for s in ["bridge", "sim", "vo", "obstacle", "planner", "controller", "gateway"] {
        assert!(services.contains(&s), "no health of {s} in the page: {services:?}");
    }
    let link_topics = seen["link_topics"].to_string();
    assert!(link_topics.contains("vo/pose") && link_topics.contains("camera/down/frame"), "{link_topics}");

    // Bad input: refused in the page, one log line each, nothing published.
    let results = seen["results"].as_array().unwrap();
    assert_eq!(results.len(), 5, "{seen}");
    for (r, needle) in results[2..].iter().zip(["corrupt.yaml", "outside the map", "does not parse"]) {
        assert_eq!(r["cls"], "error", "{r}");
        assert!(r["text"].as_str().unwrap().contains(needle), "{r} should say {needle:?}");
    }
    let refused = ground.stderr().iter().filter(|l| l.contains("operator input refused")).count();
    assert_eq!(refused, 3, "one log line per refused input: {:?}", ground.stderr());

    // The operator's Start: the flight waited for it (the vehicle was still on the ground).
    assert_eq!(seen["start"]["cls"], "ok", "{seen}");
    assert!(seen["start"]["text"].as_str().unwrap().contains(&format!("Start sent (mission {})", mission_id(&mut fly))), "{seen}");
    assert!(fly.stderr().iter().any(|l| l.contains("waits for the operator's Start")), "vnav fly started on its own");

    // Abort: sent, reached the gateway over the link, and the vehicle landed and disarmed.
    assert_eq!(seen["abort"]["cls"], "ok", "{seen}");
    assert!(seen["altitude_at_abort"].as_f64().unwrap() > 1.0, "{seen}");
    assert!(fly.wait_stderr(Duration::from_secs(10), "mission abort: landing now"), "the gateway never got the abort");
    let t1 = Instant::now();
    while !down_disarmed && t1.elapsed() < Duration::from_secs(120) {
        while let Some(s) = states.recv().unwrap() {
            down_disarmed = was_armed && max_alt > 1.0 && s.landed && !s.armed;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(down_disarmed, "vehicle/state never showed it landed and disarmed after the abort (max altitude {max_alt:.2} m)");
    while let Some(p) = plans.recv().unwrap() {
        map_plans += p.map.is_some() as u32;
    }
    assert_eq!(map_plans, 0, "a refused map mission reached the vehicle");

    // vnav fly ends with the vehicle down (not at the goal: it was aborted).
    assert!(fly.wait_exit(Duration::from_secs(120)).is_some(), "vnav fly did not end after the landing");
    assert!(shot.exists(), "no screenshot");
    ground.terminate();
    let _ = std::fs::remove_dir_all(&out);
}

/// The mission id `vnav fly` sent (its "mission N sent" line).
fn mission_id(fly: &mut Proc) -> u64 {
    let line = fly.stderr().iter().find(|l| l.contains("VO runs: mission ")).cloned().unwrap_or_default();
    line.split("mission ").nth(1).and_then(|r| r.split_whitespace().next()).and_then(|n| n.parse().ok()).unwrap_or_else(|| panic!("no mission line: {line:?}"))
}
