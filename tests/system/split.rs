//! The drone / ground splits: two hosts as network namespaces joined by veth, made a
//! Wi-Fi link (5 % loss, 30 ± 10 ms, 10 Mbit/s), each host with its own bus and bridge. The
//! seed's split flies the lock-step hop with VO, detection and control on the ground; the
//! on-board split flies it too; and a 10 s cut of the link mid-mission makes the drone hold,
//! return to the take-off point and land, while its on-board recording loses nothing.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use vnav_schemas::topics;
use vnav_tests::{NetPair, Proc, cmd, netns_cmd, unique_vehicle};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn free_udp() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A split flight over `pair`: `vnav fly deploy/missions/hop.toml --setup <drone> --ground
/// <ground>` on the ground host's bus domain `host`, each side in its namespace.
struct Flight {
    fly: Proc,
    /// The vehicle name (the topics' namespace on both hosts).
    vehicle: String,
    out: PathBuf,
    _proxy: Option<Proc>,
}

fn fly_split(pair: &NetPair, proxy_delay: Option<(u64, u64)>, host: &str, drone: &str, ground: &str, lockstep: bool) -> Flight {
    let v = unique_vehicle("sp");
    let out = std::env::temp_dir().join(format!("vnav-split-{}", unique_vehicle("out")));
    let port = 7447;
    // Without tc netem the latency comes from a delay proxy on the ground host.
    let mut _proxy = None;
    let via = proxy_delay.map(|(d, j)| {
        let mut c = netns_cmd(&pair.b, "vnav-testpeer", &v);
        c.env("VNAV_HOST", format!("{host}-proxy"));
        c.args(["delay-proxy", "127.0.0.1:17447", &format!("{}:{port}", pair.addr_a), &d.to_string(), &j.to_string()]);
        let p = Proc::spawn(c, "delay-proxy");
        p.expect_ready();
        _proxy = Some(p);
        "127.0.0.1:17447".to_string()
    });
    // The secured link: our own CA, the drone's certificate naming its address on the veth.
    let certs = out.join("certs");
    std::fs::create_dir_all(&certs).unwrap();
    crate::security::make_certs(&certs, &[&format!("drone=IP:{}", pair.addr_a), "ground"]);
    let mut c = cmd("vnav", &v);
    c.env("VNAV_HOST", host).env("VNAV_RUN_DIR", &out);
    c.current_dir(repo()).args(["fly", "deploy/missions/hop.toml", "--out"]).arg(&out);
    if lockstep {
        c.arg("--lockstep");
    }
    c.args(["--setup", drone, "--ground", ground, "--netns", &format!("{},{}", pair.a, pair.b), "--drone-address", &pair.addr_a]);
    c.args(["--link-port", &port.to_string(), "--mavlink-port", &free_udp().to_string()]);
    c.arg("--certs").arg(&certs);
    if let Some(via) = via {
        c.args(["--link-via", &via]);
    }
    Flight { fly: Proc::spawn(c, "vnav fly (split)"), vehicle: v, out, _proxy }
}

fn wifi(tag: &str) -> Option<(NetPair, Option<(u64, u64)>)> {
    let pair = match NetPair::create(tag) {
        Ok(p) => p,
        Err(why) => {
            eprintln!("SKIPPED: cannot make network namespaces here ({why})");
            return None;
        }
    };
    let imp = pair.impair(5.0, 30, 10, 10).expect("impairing the link");
    eprintln!("link: {}", imp.description);
    Some((pair, imp.proxy_delay))
}

fn summary(f: &mut Flight, timeout: Duration) -> (serde_json::Value, std::process::ExitStatus) {
    let status = f.fly.wait_exit(timeout).unwrap_or_else(|| panic!("vnav fly did not finish in {timeout:?}: {:?}", tail(&mut f.fly)));
    let text = std::fs::read_to_string(f.out.join("summary.json")).unwrap_or_else(|e| panic!("no summary.json ({e}), exit {status:?}: {:?}", tail(&mut f.fly)));
    (serde_json::from_str(&text).unwrap(), status)
}

fn tail(p: &mut Proc) -> Vec<String> {
    p.stderr().iter().rev().take(40).rev().cloned().collect()
}

fn started(p: &mut Proc, service: &str) -> bool {
    p.stderr().iter().any(|l| l.contains(&format!("launch: started {service} ")))
}

#[test]
fn the_seeds_split_flies_a_lockstep_hop_with_vo_detection_and_control_on_the_ground() {
    let Some((pair, proxy)) = wifi("s") else { return };
    let host = unique_vehicle("gs");
    let mut f = fly_split(&pair, proxy, &host, "deploy/drone-seed.toml", "deploy/ground-seed.toml", true);
    let (s, status) = summary(&mut f, Duration::from_secs(1200));
    let t = tail(&mut f.fly);
    for service in ["ground-vo", "ground-obstacle", "ground-planner", "ground-controller", "drone-sim", "drone-gateway"] {
        assert!(started(&mut f.fly, service), "{service} was not started: {t:#?}");
    }
    assert!(!started(&mut f.fly, "drone-vo") && !started(&mut f.fly, "drone-controller"), "the drone thinks nothing in the seed's split");
    assert!(s["landed"].as_bool().unwrap(), "{s}\n{t:#?}");
    let err = s["final_error_m"].as_f64().unwrap();
    assert!(err <= 0.5, "landed {err:.2} m from the goal: {s}");
    let d = s["distance_m"].as_f64().unwrap();
    assert!((4.5..12.0).contains(&d), "distance {d}: {s}");
    assert!(s["success"].as_bool().unwrap() && status.success(), "{s}");
    let _ = std::fs::remove_dir_all(&f.out);
}

#[test]
fn the_onboard_split_flies_a_lockstep_hop_with_the_ground_watching() {
    let Some((pair, proxy)) = wifi("o") else { return };
    let host = unique_vehicle("go");
    let mut f = fly_split(&pair, proxy, &host, "deploy/drone-onboard.toml", "deploy/ground-monitor.toml", true);
    let (s, status) = summary(&mut f, Duration::from_secs(900));
    let t = tail(&mut f.fly);
    assert!(started(&mut f.fly, "drone-vo") && started(&mut f.fly, "drone-controller"), "{t:#?}");
    assert!(!started(&mut f.fly, "ground-vo"), "the ground only watches");
    // The ground heard of the drone's link state: the heartbeat went round.
    assert!(f.fly.stderr().iter().any(|l| l.contains("[drone-bridge]") && l.contains("ground link up")), "{t:#?}");
    assert!(s["success"].as_bool().unwrap() && status.success(), "{s}\n{t:#?}");
    let _ = std::fs::remove_dir_all(&f.out);
}

/// Takes the veth of namespace `ns` down or up: the radio out of range and back.
fn set_link(ns: &str, up: bool) {
    let o = Command::new("ip").args(["-n", ns, "-o", "link", "show", "type", "veth"]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    let dev = text.split(':').nth(1).map(|s| s.trim().split('@').next().unwrap_or("").to_string()).expect("the veth");
    let st = Command::new("ip").args(["-n", ns, "link", "set", &dev, if up { "up" } else { "down" }]).status().unwrap();
    assert!(st.success());
}

/// Every message of `topics` in the MCAP at `file`, replayed into a fresh bus: the seqs per topic.
fn replayed_seqs(file: &Path) -> (Vec<u64>, Vec<u64>, Vec<u64>) {
    let v = unique_vehicle("rp");
    let node = vnav_bus::Node::with("splitcheck", &v, None, 0).unwrap();
    let state = node.subscribe(&topics::VEHICLE_STATE).unwrap();
    let truth = node.subscribe(&topics::SIM_TRUTH).unwrap();
    let link = node.subscribe(&topics::LINK_GROUND).unwrap();
    let mut r = cmd("vnav", &v);
    r.args(["replay"]).arg(file).args(["--fast", "--topic", "vehicle/state", "--topic", "sim/truth", "--topic", "link/ground"]);
    let mut replay = Proc::spawn(r, "replay");
    let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
    let drain = |a: &mut Vec<u64>, b: &mut Vec<u64>, c: &mut Vec<u64>| {
        while let Some(m) = state.recv().unwrap() {
            a.push(m.stamp.seq);
        }
        while let Some(m) = truth.recv().unwrap() {
            b.push(m.stamp.seq);
        }
        while let Some(m) = link.recv().unwrap() {
            c.push(m.stamp.seq);
        }
    };
    let t0 = Instant::now();
    while replay.is_running() && t0.elapsed() < Duration::from_secs(120) {
        drain(&mut a, &mut b, &mut c);
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(200));
    drain(&mut a, &mut b, &mut c);
    assert!(replay.wait_exit(Duration::from_secs(5)).is_some_and(|s| s.success()), "replay failed: {:?}", replay.stderr());
    (a, b, c)
}

fn no_gap(name: &str, seqs: &[u64]) {
    assert!(seqs.len() > 10, "{name}: only {} messages recorded", seqs.len());
    for w in seqs.windows(2) {
        assert_eq!(w[1], w[0] + 1, "{name}: gap in the recording between seq {} and {}", w[0], w[1]);
    }
}

#[test]
fn a_10_s_link_cut_mid_mission_holds_returns_and_lands_and_the_onboard_recording_keeps_everything() {
    let Some((pair, proxy)) = wifi("c") else { return };
    let host = unique_vehicle("gc");
    // Real time: the link-loss timers (the bridge's 1 s, the gateway's 5 s hold) run on the
    // wall clock, as the cut does.
    let mut f = fly_split(&pair, proxy, &host, "deploy/drone-onboard.toml", "deploy/ground-monitor.toml", false);
    // The on-board recording: a recorder on the drone's bus (its domain is `<host>-drone`).
    let mcap = f.out.with_extension("mcap");
    let mut rec = cmd("vnav", &f.vehicle);
    rec.env("VNAV_HOST", format!("{host}-drone"));
    rec.args(["record", "-o"]).arg(&mcap).args(["vehicle/state", "sim/truth", "link/ground"]);
    let mut rec = Proc::spawn(rec, "record");

    // Mid-mission: 3 s after the gateway follows the controller (on the way to the first
    // waypoint, 3 m south, so the return is a real flight back), cut the link for 10 s.
    assert!(f.fly.wait_stderr(Duration::from_secs(300), "flying: following the controller"), "never flying: {:?}", tail(&mut f.fly));
    std::thread::sleep(Duration::from_secs(3));
    set_link(&pair.a, false);
    set_link(&pair.b, false);
    let cut = Instant::now();
    let held = f.fly.wait_stderr(Duration::from_secs(8), "ground link lost: holding");
    let returned = f.fly.wait_stderr(Duration::from_secs(9), "returning to the take-off point");
    std::thread::sleep(Duration::from_secs(10).saturating_sub(cut.elapsed()));
    set_link(&pair.a, true);
    set_link(&pair.b, true);
    assert!(held, "no hold on the lost link: {:?}", tail(&mut f.fly));
    assert!(returned, "no return after the hold: {:?}", tail(&mut f.fly));
    let (s, _) = summary(&mut f, Duration::from_secs(300));
    let t = tail(&mut f.fly);
    assert!(f.fly.stderr().iter().any(|l| l.contains("back over the take-off point: landing")), "{t:#?}");
    assert!(s["landed"].as_bool().unwrap(), "{s}\n{t:#?}");
    // Landed at the take-off point (the origin), from the truth track.
    let csv = std::fs::read_to_string(f.out.join("flight.csv")).unwrap();
    let last = csv.lines().rfind(|l| l.starts_with("truth,")).unwrap().to_string();
    let xy: Vec<f64> = last.split(',').skip(2).take(2).map(|v| v.parse().unwrap()).collect();
    assert!(xy[0].hypot(xy[1]) < 0.6, "landed at {xy:?}, not at the take-off point: {s}");
    // The link came back: the landing happened during the cut, and the ground (`vnav fly`,
    // which only sees the drone over the link) saw the vehicle landed and disarmed after it.
    assert!(f.fly.stderr().iter().any(|l| l.starts_with("fly: landed")), "the ground never saw the landing: {t:#?}");

    // Nothing recorded on board was lost through the outage.
    rec.terminate();
    let (state, truth, link) = replayed_seqs(&mcap);
    no_gap("vehicle/state", &state);
    no_gap("sim/truth", &truth);
    no_gap("link/ground", &link);
    let _ = std::fs::remove_dir_all(&f.out);
    let _ = std::fs::remove_file(&mcap);
}

/// Monitoring over the secured link: `vnav topic hz --link-config` with the `monitor`
/// identity reads the frames of a drone bridge on its shipped config
/// (deploy/link/drone-onboard.toml: mutual TLS, access control); a plain `--remote` gets none.
#[test]
fn a_monitor_reads_the_secured_drones_frames_with_its_certificate_only() {
    let v = unique_vehicle("mon");
    let dir = std::env::temp_dir().join(format!("vnav-split-mon-{}", unique_vehicle("d")));
    let certs = dir.join("certs");
    std::fs::create_dir_all(&certs).unwrap();
    crate::security::make_certs(&certs, &["drone", "monitor"]);
    let port = 28000 + (std::process::id() % 1000) as u16;
    let file = |role: &str, ext: &str| certs.join(format!("{role}.{ext}")).display().to_string();
    let tls = |role: &str| {
        format!("root_ca_certificate = \"{}\", certificate = \"{}\", private_key = \"{}\"", certs.join("ca.pem").display(), file(role, "pem"), file(role, "key"))
    };
    let mut c = cmd("vnav-bridge", &v);
    c.arg("--config").arg(repo().join("deploy/link/drone-onboard.toml"));
    c.env(vnav_bus::config::OVERRIDES_ENV, format!("link = {{ listen = [\"tls/127.0.0.1:{port}\"], tls = {{ {} }} }}", tls("drone")));
    let mut bridge = Proc::spawn(c, "bridge-drone");
    let mut c = cmd("vnav-testpeer", &v);
    c.args(["pub-frames", "camera/down/frame", "0", "0", "15"]);
    let frames = Proc::spawn(c, "drone-frames");
    frames.expect_ready();
    let monitor = dir.join("monitor.toml");
    std::fs::write(&monitor, format!("[link]\nmode = \"client\"\nconnect = [\"tls/127.0.0.1:{port}\"]\n[link.tls]\n{}\n", tls("monitor").replace(", ", "\n"))).unwrap();

    let hz = |args: &[&str]| {
        let mut c = cmd("vnav", &v);
        c.args(["topic", "hz", "camera/down/frame", "--window", "2", "-n", "3"]).args(args);
        let o = c.output().unwrap();
        // The most messages in one window (the first may open before the link is up).
        let most = String::from_utf8_lossy(&o.stdout).lines().filter_map(|l| l.split('(').nth(1)?.split(' ').next()?.parse::<u64>().ok()).max().unwrap_or(0);
        (o.status.success(), most, String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (ok, secured, err) = hz(&["--link-config", monitor.to_str().unwrap()]);
    assert!(ok && secured >= 10, "the monitor got {secured} frames in 2 s over the secured link: {err}; bridge: {:?}", bridge.stderr());
    // Without the certificates: no session at all (an error), or one that gets nothing.
    let (_, plain, err) = hz(&["--remote", &format!("tcp/127.0.0.1:{port}")]);
    assert_eq!(plain, 0, "a plain tcp monitor read frames from the secured drone: {err}");
    let _ = std::fs::remove_dir_all(&dir);
}
