//! The gateway against a real MAVLink peer: pymavlink (from PyPI, in a venv under the cargo
//! target dir) acting as the AUTOPILOT (`tests/fake_autopilot.py`, PX4 or ArduPilot copter
//! behaviour). The gateway lib runs in this test over a real UDP link (`udpout:` to the
//! script's `udpin:`), with this test playing the controller (`controller/command` at 30 Hz),
//! VO (`vo/pose`) and the ground station (`mission/command` Start, then Land).
//!
//! Checked on both sides: heartbeats both ways, the arming / mode / take-off / land sequence of
//! each autopilot, the setpoint stream rate (≥ 20 Hz, measured by the autopilot), a refused ARM
//! reported in words, garbage and a corrupted frame counted and ignored.
//!
//! Needs `python3` with the venv module and access to PyPI the first time; without them the
//! test fails with the reason.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use vnav_gateway::gateway::Phase;
use vnav_gateway::transport::{Link, flush, pump};
use vnav_gateway::{Gateway, GatewayConfig, Level, Output};
use vnav_schemas::{
    Autopilot, ControlMode, ControllerCommand, FlightMode, MissionAction, MissionCommand, MissionPlan, Nav, Stamp,
    VoPose,
};

use vnav_tests::pymavlink::{free_udp_port, python_with_pymavlink};

fn ns(t0: Instant) -> u64 {
    t0.elapsed().as_nanos() as u64 + 1_000_000_000
}

struct Flight {
    reports: Vec<(Level, String)>,
    script_ok: bool,
    script_out: String,
    malformed: u64,
    decode: vnav_gateway::codec::DecodeStats,
    saw_offboard_state: bool,
    autopilot: Autopilot,
    max_phase: Vec<Phase>,
}

/// Flies one mission against the script; `refuse_arm` makes the script refuse ARM.
fn fly(kind: &str, refuse_arm: bool, sign: Option<[u8; 32]>) -> Flight {
    let py = python_with_pymavlink();
    let port = free_udp_port();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fake_autopilot.py");
    let mut args = vec![script.display().to_string(), port.to_string(), kind.to_string()];
    if refuse_arm {
        args.extend(["--refuse-arm".into(), "--seconds".into(), "8".into()]);
    }
    if let Some(k) = sign {
        args.extend(["--sign".into(), k.iter().map(|b| format!("{b:02x}")).collect::<String>()]);
    }
    let mut child = Command::new(&py).args(&args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("start the script");
    let stdout = child.stdout.take().unwrap();
    let lines = std::thread::spawn(move || {
        let mut all = String::new();
        for l in BufReader::new(stdout).lines().map_while(Result::ok) {
            all.push_str(&l);
            all.push('\n');
        }
        all
    });

    let cfg = GatewayConfig { address: format!("udpout:127.0.0.1:{port}"), ..GatewayConfig::default() };
    let t0 = Instant::now();
    let mut gw = Gateway::new(cfg.clone(), ns(t0)).unwrap();
    let mut link =
        Link::open(&cfg.address, cfg.system_id, cfg.component_id, sign.map(|k| (k, 0)), sign.map(|k| (k, false))).unwrap();
    gw.on_plan(&MissionPlan { altitude_m: 2.0, ..Default::default() });

    let mut f = Flight {
        reports: Vec::new(),
        script_ok: false,
        script_out: String::new(),
        malformed: 0,
        decode: Default::default(),
        saw_offboard_state: false,
        autopilot: Autopilot::Unknown,
        max_phase: Vec::new(),
    };
    let mut started = false;
    let mut flying_since: Option<Instant> = None;
    let mut land_sent = false;
    let mut next_cmd = Instant::now();
    let mut seq = 0u64;
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        let now = ns(t0);
        let mut out = Output::default();
        pump(&mut gw, &mut link, now, &mut out);
        if gw.connected() && !started {
            started = true;
            gw.on_mission(now, &MissionCommand { action: MissionAction::Start, ..Default::default() }, &mut out);
        }
        let phase = gw.phase();
        if f.max_phase.last() != Some(&phase) {
            f.max_phase.push(phase);
        }
        if phase == Phase::Flying && flying_since.is_none() {
            flying_since = Some(Instant::now());
        }
        // The controller and VO, at 30 Hz, from the stream wait until the land request.
        if matches!(phase, Phase::WaitStream | Phase::Flying) && !land_sent && Instant::now() >= next_cmd {
            next_cmd = (next_cmd + Duration::from_millis(33)).max(Instant::now());
            seq += 1;
            let stamp = Stamp { seq, stamp_ns: now };
            let c = ControllerCommand {
                stamp,
                nav: Nav { roll: 0.02, pitch: -0.05, yaw: 0.1, climb_rate: 0.0 },
                mode: ControlMode::Track,
                ..Default::default()
            };
            gw.on_command(now, &c, &mut out);
            gw.on_pose(now, &VoPose { stamp, position: [0.1, 0.0, -2.0], ..Default::default() }, &mut out);
        }
        if flying_since.is_some_and(|t| t.elapsed() > Duration::from_secs(3)) && !land_sent {
            land_sent = true;
            gw.on_mission(now, &MissionCommand { action: MissionAction::Land, ..Default::default() }, &mut out);
        }
        let s = gw.vehicle_state(now);
        if s.mode == FlightMode::Offboard && s.armed {
            f.saw_offboard_state = true;
        }
        f.autopilot = s.autopilot;
        f.malformed = s.link.packets_malformed;
        f.decode = link.decode_stats();
        flush(&mut link, &mut out);
        for r in out.reports {
            println!("gateway {:?}: {}", r.level, r.text);
            f.reports.push((r.level, r.text));
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let err = child.stderr.take().map(|mut e| {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut e, &mut s);
        s
    });
    f.script_out = lines.join().unwrap_or_default();
    println!("---- fake_autopilot.py ({kind}) ----\n{}", f.script_out);
    if let Some(e) = err.filter(|e| !e.is_empty()) {
        println!("---- stderr ----\n{e}");
    }
    println!("gateway stats {:?}, phases {:?}", gw.stats(), f.max_phase);
    let status = status.expect("the autopilot script did not finish within 60 s");
    f.script_ok = status.success();
    f
}

fn has(f: &Flight, level: Level, text: &str) -> bool {
    f.reports.iter().any(|(l, t)| *l == level && t.contains(text))
}

#[test]
fn px4_heartbeat_sequence_stream_and_landing() {
    let f = fly("px4", false, None);
    assert!(f.script_ok, "the autopilot's checks failed:\n{}", f.script_out);
    assert_eq!(f.autopilot, Autopilot::Px4);
    assert!(has(&f, Level::Info, "PX4 autopilot found: system 1 component 1"));
    assert!(has(&f, Level::Info, "PX4 accepted ARM"));
    assert!(has(&f, Level::Info, "PX4 accepted SET_MODE OFFBOARD"));
    assert!(has(&f, Level::Info, "landed"));
    assert!(f.saw_offboard_state, "vehicle/state showed armed + Offboard");
    // The script's garbage run and corrupted heartbeat: both counted, the link unharmed.
    assert!(f.malformed >= 2, "malformed {}", f.malformed);
    assert!(f.max_phase.ends_with(&[Phase::Flying, Phase::Landing, Phase::Idle]), "{:?}", f.max_phase);
}

#[test]
fn ardupilot_heartbeat_sequence_stream_and_landing() {
    let f = fly("ardupilot", false, None);
    assert!(f.script_ok, "the autopilot's checks failed:\n{}", f.script_out);
    assert_eq!(f.autopilot, Autopilot::ArduPilot);
    assert!(has(&f, Level::Info, "ArduPilot accepted SET_MODE GUIDED"));
    assert!(has(&f, Level::Info, "ArduPilot accepted SET_MODE GUIDED_NOGPS"));
    assert!(has(&f, Level::Info, "ArduPilot accepted SET_MODE LAND"));
    assert!(f.saw_offboard_state);
    assert!(f.malformed >= 2, "malformed {}", f.malformed);
}

#[test]
fn a_refused_arm_is_reported_in_words() {
    let f = fly("px4", true, None);
    assert!(f.script_ok, "the autopilot's checks failed:\n{}", f.script_out);
    assert!(has(&f, Level::Error, "PX4 refused ARM: TEMPORARILY_REJECTED"), "{:?}", f.reports);
    assert!(has(&f, Level::Warn, "mission start abandoned"));
    assert!(f.max_phase.ends_with(&[Phase::Starting, Phase::Idle]), "{:?}", f.max_phase);
}

#[test]
fn a_signed_link_flies_with_every_frame_signed_both_ways() {
    let key: [u8; 32] = std::array::from_fn(|i| (i as u8).wrapping_mul(37).wrapping_add(11));
    let f = fly("px4", false, Some(key));
    // pymavlink with signing drops unsigned frames, so the flight itself shows we sign; the
    // gateway, verifying, accepted the script's signed frames.
    assert!(f.script_ok, "the autopilot's checks failed:\n{}", f.script_out);
    assert!(f.script_out.contains("ok: every gateway heartbeat was signed"));
    assert!(has(&f, Level::Info, "PX4 accepted SET_MODE OFFBOARD"));
    // The script's unsigned heartbeat and the one signed with a wrong key: counted as such,
    // and ignored (both claim an ArduPilot in LAND; the flight went on with PX4 in OFFBOARD).
    // The script's "corrupted" heartbeat is signed here, its last byte is in the signature:
    // the second bad signature.
    assert_eq!(f.decode.unsigned, 1, "{:?}", f.decode);
    assert_eq!(f.decode.bad_signature, 2, "{:?}", f.decode);
    assert_eq!(f.autopilot, Autopilot::Px4);
    assert!(f.saw_offboard_state);
    assert!(f.malformed >= 4, "malformed {} (garbage, corrupted signature, unsigned, wrong key)", f.malformed);
}
