//! The secured link: a drone bridge with mutual TLS and zenoh's access control by
//! certificate identity (deploy/certs/make-certs.sh, `[link.tls]`, `[link.access.*]`), probed
//! over loopback by peers with and without the right certificates. Each peer is a plain zenoh
//! session built here from zenoh's own config keys, not from our config code.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use vnav_schemas::{MissionAction, MissionCommand, Stamp, topics};
use vnav_tests::{Proc, cmd, unique_vehicle};
use zenoh::Wait;

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vnav-security-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs deploy/certs/make-certs.sh into `out` for `roles`.
pub(crate) fn make_certs(out: &Path, roles: &[&str]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/certs/make-certs.sh");
    let o = Command::new("bash").arg(&script).arg(out).args(roles).output().expect("running make-certs.sh");
    assert!(o.status.success(), "make-certs.sh failed (is openssl installed? scripts/setup.sh):\n{}", String::from_utf8_lossy(&o.stderr));
}

/// A peer session connecting to `endpoint`, trusting the CA certificate `trust` (TLS) and,
/// with `cert` = (dir, role), presenting `dir/role.pem` (mutual TLS).
fn peer(endpoint: &str, trust: Option<&Path>, cert: Option<(&Path, &str)>) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| c.insert_json5(k, &v).unwrap_or_else(|e| panic!("{k} = {v}: {e}"));
    set(&mut c, "mode", "\"peer\"".into());
    set(&mut c, "scouting/multicast/enabled", "false".into());
    set(&mut c, "connect/endpoints", format!("[\"{endpoint}\"]"));
    if let Some(ca) = trust {
        set(&mut c, "transport/link/tls/root_ca_certificate", format!("\"{}\"", ca.display()));
    }
    if let Some((d, role)) = cert {
        set(&mut c, "transport/link/tls/connect_certificate", format!("\"{}/{role}.pem\"", d.display()));
        set(&mut c, "transport/link/tls/connect_private_key", format!("\"{}/{role}.key\"", d.display()));
        set(&mut c, "transport/link/tls/enable_mtls", "true".into());
    }
    zenoh::open(c).wait().expect("opening a zenoh peer session")
}

struct Probe {
    name: &'static str,
    session: zenoh::Session,
    frames: Arc<AtomicUsize>,
    _sub: zenoh::pubsub::Subscriber<()>,
    /// The seq its mission commands carry.
    seq: u64,
}

#[test]
fn only_certified_peers_read_and_only_the_ground_commands() {
    let v = unique_vehicle("sec");
    let certs = dir("certs");
    make_certs(&certs, &["drone", "ground", "monitor", "stranger"]);
    // An impostor: a certificate named "ground", but from a CA the drone does not trust.
    let rogue = dir("rogue");
    make_certs(&rogue, &["ground"]);

    let port = 27000 + (std::process::id() % 1000) as u16;
    let c = |f: &str| certs.join(f).display().to_string();
    let cfg = dir("cfg").join("drone.toml");
    std::fs::write(
        &cfg,
        format!(
            "[link]\nmode = \"peer\"\nlisten = [\"tls/127.0.0.1:{port}\"]\nimport = [\"mission/plan\", \"mission/command\"]\n\
             [link.tls]\nroot_ca_certificate = \"{}\"\ncertificate = \"{}\"\nprivate_key = \"{}\"\n\
             [link.access.ground]\npublish = [\"mission/*\"]\nread = [\"camera/down/frame\", \"vo/pose\"]\n\
             [link.access.monitor]\nread = [\"camera/down/frame\"]\n\
             [[link.export]]\ntopic = \"camera/down/frame\"\n",
            c("ca.pem"),
            c("drone.pem"),
            c("drone.key")
        ),
    )
    .unwrap();
    let mut c = cmd("vnav-bridge", &v);
    c.args(["--config"]).arg(&cfg);
    let mut bridge = Proc::spawn(c, "bridge-drone");
    let mut c = cmd("vnav-testpeer", &v);
    c.args(["pub-frames", "camera/down/frame", "0", "0", "15"]);
    let frames = Proc::spawn(c, "drone-frames");
    frames.expect_ready();

    // The vehicle's local bus: what reaches it is what could make the drone move.
    let bus = vnav_bus::Bus::new(&format!("test-sec-{}", std::process::id()), &v).unwrap();
    let missions = vnav_bus::Subscriber::new(&bus, &topics::MISSION_COMMAND, Default::default()).unwrap();

    let tls = format!("tls/127.0.0.1:{port}");
    let ca = certs.join("ca.pem");
    let (ours, theirs) = (certs.as_path(), rogue.as_path());
    let probes: Vec<Probe> = [
        ("plain tcp, no TLS", format!("tcp/127.0.0.1:{port}"), None, None, 101),
        ("TLS without a certificate", tls.clone(), Some(ca.as_path()), None, 102),
        // Trusts our CA, so it could talk to the drone, but its "ground" is signed by another.
        ("\"ground\" from another CA", tls.clone(), Some(ca.as_path()), Some((theirs, "ground")), 103),
        ("stranger (our CA, no grant)", tls.clone(), Some(ca.as_path()), Some((ours, "stranger")), 104),
        ("monitor", tls.clone(), Some(ca.as_path()), Some((ours, "monitor")), 105),
        ("ground", tls.clone(), Some(ca.as_path()), Some((ours, "ground")), 42),
    ]
    .into_iter()
    .map(|(name, ep, trust, cert, seq)| {
        let session = peer(&ep, trust, cert);
        let frames = Arc::new(AtomicUsize::new(0));
        let n = frames.clone();
        let sub = session
            .declare_subscriber(format!("vnav/{v}/camera/down/frame"))
            .callback(move |_| {
                n.fetch_add(1, Ordering::Relaxed);
            })
            .wait()
            .unwrap();
        Probe { name, session, frames, _sub: sub, seq }
    })
    .collect();
    let count = |name: &str| probes.iter().find(|p| p.name == name).unwrap().frames.load(Ordering::Relaxed);

    // Every peer sends a Start every 200 ms until the ground's has arrived and both certified
    // readers have frames, then 2 s more: time enough for any open door to show.
    let key = format!("vnav/{v}/mission/command");
    let mut arrived: Vec<u64> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut done_at: Option<Instant> = None;
    while done_at.is_none_or(|t| t.elapsed() < Duration::from_secs(2)) {
        assert!(Instant::now() < deadline, "no mission or frames through the secured link; arrived {arrived:?}, ground frames {}, monitor frames {}; bridge: {:?}", count("ground"), count("monitor"), bridge.stderr());
        for p in &probes {
            let m = MissionCommand { stamp: Stamp { seq: p.seq, stamp_ns: 1 }, mission_id: p.seq, action: MissionAction::Start };
            p.session.put(&key, vnav_schemas::encode(&m, 0)).wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(200));
        while let Some(m) = missions.recv().unwrap() {
            arrived.push(m.stamp.seq);
        }
        if done_at.is_none() && arrived.contains(&42) && count("ground") >= 3 && count("monitor") >= 3 {
            done_at = Some(Instant::now());
        }
    }
    for p in &probes {
        eprintln!("{:30} frames read {:4}, its missions arrived {}", p.name, p.frames.load(Ordering::Relaxed), arrived.iter().filter(|s| **s == p.seq).count());
    }
    assert!(arrived.iter().all(|s| *s == 42), "a mission from a peer other than the ground reached the vehicle: {arrived:?}");
    for p in &probes[..4] {
        assert_eq!(p.frames.load(Ordering::Relaxed), 0, "{} read frames", p.name);
    }
    assert!(bridge.is_running(), "the bridge died");
    bridge.terminate();
}

#[test]
fn a_missing_certificate_stops_the_bridge_with_one_clear_line() {
    let v = unique_vehicle("secbad");
    let d = dir("missing");
    make_certs(&d, &["drone"]);
    std::fs::remove_file(d.join("drone.key")).unwrap();
    let cfg = d.join("drone.toml");
    std::fs::write(
        &cfg,
        format!(
            "[link]\nlisten = [\"tls/127.0.0.1:0\"]\n[link.tls]\nroot_ca_certificate = \"{0}/ca.pem\"\ncertificate = \"{0}/drone.pem\"\nprivate_key = \"{0}/drone.key\"\n",
            d.display()
        ),
    )
    .unwrap();
    let mut c = cmd("vnav-bridge", &v);
    c.args(["--config"]).arg(&cfg);
    let mut bridge = Proc::spawn(c, "bridge-nokey");
    let status = bridge.wait_exit(Duration::from_secs(20)).expect("the bridge kept running without its key");
    assert!(!status.success());
    let want = format!("link.tls.private_key: cannot read {}/drone.key", d.display());
    std::thread::sleep(Duration::from_millis(200));
    assert!(bridge.stderr().iter().any(|l| l.contains(&want)), "no line naming the missing key: {:?}", bridge.stderr());
}

/// The gateway and the simulator's autopilot as processes, over UDP, both given a signing key
/// file (gateway.toml / the sim's config `signing_key_path`). Returns the vehicle/state
/// messages the gateway published within `window`.
fn gateway_against_signed_sim(sim_key: &Path, gateway_key: &Path, window: Duration) -> (Vec<vnav_schemas::VehicleState>, Proc) {
    let v = unique_vehicle("sign");
    let d = dir(&v);
    let port = vnav_tests::pymavlink::free_udp_port();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    std::fs::write(d.join("sim.toml"), format!("signing_key_path = \"{}\"\n", sim_key.display())).unwrap();
    let mut c = cmd("vnav-sim", &v);
    c.current_dir(&root)
        .args(["--scenario", "deploy/scenarios/hop.toml", "--clock", "realtime", "--assets", "services/sim/assets"])
        .arg("--calib-dir")
        .arg(d.join("calib"))
        .arg("--mavlink")
        .arg(format!("udpin:127.0.0.1:{port}"))
        .arg("--config")
        .arg(d.join("sim.toml"));
    let sim = Proc::spawn(c, "sim-signed");
    std::fs::write(
        d.join("gateway.toml"),
        format!("address = \"udpout:127.0.0.1:{port}\"\nsigning_key_path = \"{}\"\n", gateway_key.display()),
    )
    .unwrap();
    let bus = vnav_bus::Bus::new(&format!("test-sign-{}", std::process::id()), &v).unwrap();
    let states = vnav_bus::Subscriber::new(&bus, &topics::VEHICLE_STATE, Default::default()).unwrap();
    let mut c = cmd("vnav-gateway", &v);
    c.arg("--config").arg(d.join("gateway.toml"));
    let mut gateway = Proc::spawn(c, "gateway-signed");
    let mut seen = Vec::new();
    let start = Instant::now();
    while start.elapsed() < window {
        while let Some(s) = states.recv().unwrap() {
            seen.push(s);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    gateway.terminate();
    drop(sim);
    (seen, gateway)
}

#[test]
fn mavlink_signing_between_gateway_and_simulator() {
    let d = dir("keys");
    let (key, wrong) = (d.join("mavlink.key"), d.join("wrong.key"));
    std::fs::write(&key, format!("{}\n", "5a".repeat(32))).unwrap();
    std::fs::write(&wrong, [0xA5u8; 32]).unwrap();

    // The same key on both sides: the autopilot is found, heartbeats flow, nothing is rejected.
    let (seen, mut gw) = gateway_against_signed_sim(&key, &key, Duration::from_secs(8));
    let connected: Vec<_> = seen.iter().filter(|s| s.link.connected).collect();
    assert!(!connected.is_empty(), "the gateway never saw the signed autopilot; gateway: {:?}", gw.stderr());
    let last = connected.last().unwrap();
    assert_eq!(last.autopilot, vnav_schemas::Autopilot::Px4);
    assert!(last.link.packets_received > 10, "{:?}", last.link);
    assert_eq!(last.link.packets_malformed, 0, "signed frames were rejected: {:?}", last.link);
    assert!(gw.stderr().iter().any(|l| l.contains("signing on")), "the gateway did not say signing is on");

    // Another key on the gateway: every autopilot frame is rejected and counted, never believed.
    let (seen, mut gw) = gateway_against_signed_sim(&key, &wrong, Duration::from_secs(5));
    assert!(!seen.is_empty(), "no vehicle/state from the gateway: {:?}", gw.stderr());
    assert!(seen.iter().all(|s| !s.link.connected), "the gateway believed an autopilot signing with another key");
    let last = seen.last().unwrap();
    assert!(last.link.packets_malformed > 10, "the wrongly signed frames were not counted: {:?}", last.link);
    assert_eq!(last.link.packets_received, 0, "{:?}", last.link);
}

#[test]
fn two_secured_bridges_carry_state_under_both_access_controls() {
    // The shape of deploy/link/secure-drone.toml and secure-ground.toml: each host grants the
    // other only its side of the contract; the ground checks the drone's name (127.0.0.1 SAN).
    let v = unique_vehicle("sec2");
    let certs = dir("certs2");
    make_certs(&certs, &["drone", "ground"]);
    let port = 28000 + (std::process::id() % 1000) as u16;
    let tls = |role: &str| {
        let c = |f: &str| certs.join(f).display().to_string();
        format!("[link.tls]\nroot_ca_certificate = \"{}\"\ncertificate = \"{}\"\nprivate_key = \"{}\"\n", c("ca.pem"), c(&format!("{role}.pem")), c(&format!("{role}.key")))
    };
    let d = dir("cfg2");
    std::fs::write(
        d.join("drone.toml"),
        format!(
            "[link]\nlisten = [\"tls/127.0.0.1:{port}\"]\nimport = [\"mission/command\"]\n{}\
             [link.access.ground]\npublish = [\"mission/*\"]\nread = [\"vo/pose\"]\n[[link.export]]\ntopic = \"vo/pose\"\n",
            tls("drone")
        ),
    )
    .unwrap();
    std::fs::write(
        d.join("ground.toml"),
        format!(
            "[link]\nconnect = [\"tls/127.0.0.1:{port}\"]\nimport = [\"vo/pose\"]\n{}\
             [link.access.drone]\npublish = [\"vo/pose\"]\nread = [\"mission/*\"]\n[[link.export]]\ntopic = \"mission/command\"\n",
            tls("ground")
        ),
    )
    .unwrap();
    // Each side is its own host: its own iceoryx2 domain (VNAV_HOST).
    let host = |bin: &str, h: &str| {
        let mut c = cmd(bin, &v);
        c.env("VNAV_HOST", h);
        c
    };
    let mut c = host("vnav-bridge", "drone");
    c.arg("--config").arg(d.join("drone.toml"));
    let mut drone = Proc::spawn(c, "bridge-drone2");
    let mut c = host("vnav-bridge", "ground");
    c.arg("--config").arg(d.join("ground.toml"));
    let mut ground = Proc::spawn(c, "bridge-ground2");
    let mut c = host("vnav-testpeer", "ground");
    c.args(["sub-pose", "0"]);
    let sub = Proc::spawn(c, "ground-sub2");
    sub.expect_ready();
    let mut c = host("vnav-testpeer", "drone");
    c.args(["pub-pose", "0", "30"]);
    let _publ = Proc::spawn(c, "drone-pub2");
    let first = sub.wait_for(Duration::from_secs(20), |l| l.starts_with("pose "));
    assert!(first.is_some(), "no pose crossed the secured link; drone: {:?} ground: {:?}", drone.stderr(), ground.stderr());
    let mut n = 0;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        if sub.line(Duration::from_millis(200)).is_some() {
            n += 1;
        }
    }
    assert!(n >= 40, "only {n} poses in 2 s at 30 Hz over the secured link");
    assert!(drone.is_running() && ground.is_running());
}
