//! The zenoh bridge: between two hosts (network namespaces joined by veth
//! with netem loss and delay), and its handling of bad input from the link.

use std::time::{Duration, Instant};

use vnav_schemas::{Health, Stamp, VoPose, topics};
use vnav_tests::{NetPair, Proc, cmd, netns_cmd, unique_vehicle};
use zenoh::Wait;

fn write_config(name: &str, body: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("vnav-link-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

#[test]
fn bridge_between_two_hosts_over_a_lossy_link() {
    let pair = match NetPair::create("l") {
        Ok(p) => p,
        Err(why) => {
            eprintln!("SKIPPED bridge_between_two_hosts_over_a_lossy_link: cannot make network namespaces here ({why})");
            return;
        }
    };
    // A Wi-Fi link: 5 % loss, 30 ± 5 ms, 10 Mbit/s.
    let imp = pair.impair(5.0, 30, 5, 10).expect("impairing the link");
    eprintln!("link: {}", imp.description);
    let v = unique_vehicle("nb");
    // Without netem the ground side connects through a delay proxy in its own namespace.
    let mut _proxy = None;
    let ground_connect = match imp.proxy_delay {
        None => format!("{}:7447", pair.addr_a),
        Some((d, j)) => {
            let mut c = netns_cmd(&pair.b, "vnav-testpeer", &v);
            c.args(["delay-proxy", "127.0.0.1:17447", &format!("{}:7447", pair.addr_a), &d.to_string(), &j.to_string()]);
            let p = Proc::spawn(c, "delay-proxy");
            p.expect_ready();
            _proxy = Some(p);
            "127.0.0.1:17447".to_string()
        }
    };
    let drone = write_config(
        "drone.toml",
        &format!(
            "[link]\nmode = \"peer\"\nlisten = [\"tcp/{}:7447\"]\nimport = [\"mission/command\"]\n\
             [[link.export]]\ntopic = \"vo/pose\"\n\
             [[link.export]]\ntopic = \"camera/down/frame\"\ndownscale = 2\njpeg_quality = 80\n",
            pair.addr_a
        ),
    );
    let ground = write_config(
        "ground.toml",
        &format!("[link]\nmode = \"peer\"\nconnect = [\"tcp/{ground_connect}\"]\nimport = [\"vo/pose\", \"camera/down/frame\"]\n"),
    );
    // Each namespace is its own host: its own iceoryx2 domain (VNAV_HOST).
    let host = |ns: &str, bin: &str, h: &str| {
        let mut c = netns_cmd(ns, bin, &v);
        c.env("VNAV_HOST", h);
        c
    };
    let mut c = host(&pair.a, "vnav-bridge", "drone");
    c.args(["--config"]).arg(&drone);
    let mut bridge_a = Proc::spawn(c, "bridge-drone");
    let mut c = host(&pair.b, "vnav-bridge", "ground");
    c.args(["--config"]).arg(&ground);
    let mut bridge_b = Proc::spawn(c, "bridge-ground");

    let mut c = host(&pair.b, "vnav-testpeer", "ground");
    c.args(["sub-pose", "0"]);
    let sub = Proc::spawn(c, "ground-sub");
    sub.expect_ready();
    // A ground-side subscriber of the same topic must not see the drone's
    // publisher except through the bridge: start the publisher only now.
    let mut c = host(&pair.a, "vnav-testpeer", "drone");
    c.args(["pub-pose", "0", "30"]);
    let _publ = Proc::spawn(c, "drone-pub");
    let first = sub.wait_for(Duration::from_secs(20), |l| l.starts_with("pose "));
    assert!(first.is_some(), "no pose crossed the link; drone: {:?} ground: {:?}", bridge_a.stderr(), bridge_b.stderr());
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed() < Duration::from_secs(3) {
        if sub.line(Duration::from_millis(200)).is_some() {
            n += 1;
        }
    }
    assert!(n >= 60, "only {n} poses in 3 s at 30 Hz over the link");

    // Frames: downscaled + JPEG on the link, raw again on the ground.
    let mut c = host(&pair.b, "vnav", "ground");
    c.args(["topic", "echo", "camera/down/frame", "-n", "3"]);
    let echo = Proc::spawn(c, "ground-echo");
    let mut c = host(&pair.a, "vnav-testpeer", "drone");
    c.args(["pub-frames", "camera/down/frame", "0", "0", "15"]);
    let _frames = Proc::spawn(c, "drone-frames");
    let (line, _) = echo.wait_for(Duration::from_secs(20), |l| l.contains("FrameHeader")).expect("no frame crossed the link");
    assert!(line.contains("width: 80") && line.contains("height: 60") && line.contains("Gray8"), "{line}");
    assert!(bridge_a.is_running() && bridge_b.is_running());
}

#[test]
fn bad_input_on_the_link_is_dropped_and_counted() {
    let v = unique_vehicle("bad");
    let port = 24000 + (std::process::id() % 1000) as u16;
    let cfg = write_config(
        &format!("bad{port}.toml"),
        &format!("[link]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\nimport = [\"vo/pose\"]\n"),
    );
    let mut c = cmd("vnav-bridge", &v);
    c.args(["--config"]).arg(&cfg);
    let mut bridge = Proc::spawn(c, "bridge");

    let bus = vnav_bus::Bus::new(&format!("test-bad-{}", std::process::id()), &v).unwrap();
    let poses = vnav_bus::Subscriber::new(&bus, &topics::VO_POSE, Default::default()).unwrap();
    let health = vnav_bus::Subscriber::<Health>::new(&bus, &topics::health("bridge"), Default::default()).unwrap();

    let link = vnav_link_client(port);
    let key = format!("vnav/{v}/vo/pose");
    let good = VoPose { stamp: Stamp { seq: 42, stamp_ns: 1 }, ..Default::default() };
    let mut wrong_version = vnav_schemas::encode(&good, 0);
    wrong_version[8] = 99;
    let wrong_schema = vnav_schemas::encode(&Health::default(), 0);
    // Wait until the bridge's subscriber is there: resend the good message until it arrives.
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut got = None;
    while Instant::now() < deadline && got.is_none() {
        for bad in [b"garbage bytes, not a message".to_vec(), wrong_version.clone(), wrong_schema.clone()] {
            link.put(&key, bad).wait().unwrap();
        }
        link.put(&key, vnav_schemas::encode(&good, 0)).wait().unwrap();
        std::thread::sleep(Duration::from_millis(200));
        got = poses.recv().unwrap();
    }
    let got = got.expect("the valid message never came through");
    assert_eq!(got.stamp.seq, 42);
    // Only valid messages reach local subscribers.
    while let Some(p) = poses.recv().unwrap() {
        assert_eq!(p.stamp.seq, 42);
    }
    // The heartbeat counts the drops.
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut dropped = 0;
    while Instant::now() < deadline && dropped < 3 {
        if let Some(h) = health.latest().unwrap() {
            dropped = h.dropped_messages;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(dropped >= 3, "bridge counted {dropped} drops");
    assert!(bridge.is_running(), "bridge crashed on bad input");
    let lines: Vec<String> = bridge.stderr().iter().filter(|l| l.contains("dropped a message from the link")).cloned().collect();
    assert!(!lines.is_empty(), "no log line for the dropped messages");
    assert!(lines.len() <= 3, "one line per burst expected, got {}: {lines:?}", lines.len());
    bridge.terminate();
}

fn vnav_link_client(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]")).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        match zenoh::open(c.clone()).wait() {
            Ok(s) => return s,
            Err(e) if Instant::now() > deadline => panic!("cannot reach the bridge: {e}"),
            Err(_) => std::thread::sleep(Duration::from_millis(200)),
        }
    }
}

#[test]
fn monitors_attach_locally_and_across_the_link() {
    let v = unique_vehicle("mon");
    let port = 26000 + (std::process::id() % 1000) as u16;
    let cfg = write_config(
        &format!("mon{port}.toml"),
        &format!("[link]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\n[[link.export]]\ntopic = \"vo/pose\"\n[[link.export]]\ntopic = \"health/*\"\n"),
    );
    let mut c = cmd("vnav-bridge", &v);
    c.args(["--config"]).arg(&cfg);
    let bridge = Proc::spawn(c, "bridge");
    let mut c = cmd("vnav-testpeer", &v);
    c.args(["pub-pose", "0", "40"]);
    let _publ = Proc::spawn(c, "pub");

    // Local: rate of vo/pose over two 1 s windows.
    let mut c = cmd("vnav", &v);
    c.args(["topic", "hz", "vo/pose", "-n", "2"]);
    let hz = Proc::spawn(c, "hz");
    let (_, _) = hz.wait_for(Duration::from_secs(10), |l| l.starts_with("vo/pose:")).expect("no hz report");
    let (line, _) = hz.wait_for(Duration::from_secs(5), |l| l.starts_with("vo/pose:")).expect("no second hz report");
    let rate: f64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!((30.0..=50.0).contains(&rate), "local monitor saw {rate} Hz of a 40 Hz topic: {line}");

    // Remote: the same topic through the bridge, as another host sees it.
    let mut c = cmd("vnav", &v);
    c.args(["topic", "echo", "vo/pose", "-n", "3", "--remote", &format!("tcp/127.0.0.1:{port}")]);
    let mut echo = Proc::spawn(c, "echo-remote");
    let (l, _) = echo.wait_for(Duration::from_secs(15), |l| l.starts_with("VoPose")).expect("remote echo got nothing");
    assert!(l.contains("stamp: Stamp"), "{l}");
    assert!(echo.wait_exit(Duration::from_secs(10)).is_some_and(|s| s.success()));

    // Remote topic list sees the pose and the bridge's own heartbeat.
    let mut c = cmd("vnav", &v);
    c.args(["topic", "list", "--window", "2.5", "--remote", &format!("tcp/127.0.0.1:{port}")]);
    let list = Proc::spawn(c, "list-remote");
    let mut seen = Vec::new();
    while let Some(l) = list.line(Duration::from_secs(10)) {
        seen.push(l);
    }
    assert!(seen.iter().any(|l| l.starts_with("vo/pose")), "{seen:?}");
    assert!(seen.iter().any(|l| l.starts_with("health/bridge")), "{seen:?}");
    drop(bridge);
}

#[test]
fn an_export_over_two_paths_arrives_twice_on_the_link_and_once_on_the_bus() {
    let v = unique_vehicle("paths");
    let port = 27000 + (std::process::id() % 1000) as u16;
    let drone = write_config(&format!("paths-drone{port}.toml"), &format!("[link]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\nimport = [\"vo/pose\"]\n"));
    let ground = write_config(
        &format!("paths-ground{port}.toml"),
        &format!("[link]\nmode = \"peer\"\nconnect = [\"tcp/127.0.0.1:{port}\"]\n[[link.export]]\ntopic = \"vo/pose\"\npaths = 2\n"),
    );
    // Two hosts on one machine: each bridge on its own iceoryx2 domain (VNAV_HOST).
    let host = |bin: &str, h: &str| {
        let mut c = cmd(bin, &v);
        c.env("VNAV_HOST", h);
        c
    };
    let mut c = host("vnav-bridge", "drone");
    c.args(["--config"]).arg(&drone);
    let mut bridge_drone = Proc::spawn(c, "bridge-drone");
    let mut c = host("vnav-bridge", "ground");
    c.args(["--config"]).arg(&ground);
    let mut bridge_ground = Proc::spawn(c, "bridge-ground");
    // On the link itself (a client of the drone's bridge): every pose comes twice.
    let link = vnav_link_client(port);
    let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
    let _raw = link
        .declare_subscriber(format!("vnav/{v}/vo/pose"))
        .callback(move |s| {
            let _ = tx.send(s.payload().to_bytes().into_owned());
        })
        .wait()
        .unwrap();
    let mut c = host("vnav-testpeer", "drone");
    c.args(["sub-pose", "0"]);
    let sub = Proc::spawn(c, "drone-sub");
    sub.expect_ready();
    let mut c = host("vnav-testpeer", "ground");
    c.args(["pub-pose", "0", "30"]);
    let _publ = Proc::spawn(c, "ground-pub");

    let first = sub.wait_for(Duration::from_secs(20), |l| l.starts_with("pose "));
    assert!(first.is_some(), "no pose crossed the link; drone: {:?} ground: {:?}", bridge_drone.stderr(), bridge_ground.stderr());
    let mut seqs: Vec<u64> = vec![first.unwrap().0.split_whitespace().nth(1).unwrap().parse().unwrap()];
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(3) {
        if let Some(l) = sub.line(Duration::from_millis(200)) {
            seqs.push(l.split_whitespace().nth(1).unwrap().parse().unwrap());
        }
    }
    assert!(seqs.len() >= 60, "only {} poses in 3 s at 30 Hz", seqs.len());
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "a pose was delivered twice or out of order on the drone's bus: {seqs:?}");
    let mut copies = std::collections::HashMap::<Vec<u8>, usize>::new();
    while let Ok(b) = rx.try_recv() {
        *copies.entry(b).or_default() += 1;
    }
    let twice = copies.values().filter(|&&n| n == 2).count();
    assert!(twice * 2 >= copies.len(), "{twice} of {} poses came over both paths", copies.len());
    assert!(copies.values().all(|&n| n <= 2), "more copies than paths");
}
