//! The stream transports for real: `tcpin:` ↔ `tcpout:` over loopback, and `serial:` on a
//! pseudo-terminal (what a USB telemetry radio looks like to the gateway), with frames split
//! across writes and garbage in between.

use std::io::{Read, Write};
use std::net::TcpListener;
use std::os::fd::FromRawFd;
use std::time::{Duration, Instant};
use vnav_gateway::MavMessage;
use vnav_gateway::codec::{Decoder, Encoder};
use vnav_gateway::transport::Link;
use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType};

fn heartbeat(custom_mode: u32) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

fn wait_for(link: &Link, what: impl Fn(&MavMessage) -> bool) -> MavMessage {
    let end = Instant::now() + Duration::from_secs(5);
    while Instant::now() < end {
        if let Some((_, m)) = link.recv_timeout(Duration::from_millis(50))
            && what(&m)
        {
            return m;
        }
    }
    panic!("nothing arrived within 5 s");
}

#[test]
fn tcpin_and_tcpout_talk_both_ways() {
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut server = Link::open(&format!("tcpin:127.0.0.1:{port}"), 1, 1, None, None).unwrap();
    let mut client = Link::open(&format!("tcp:127.0.0.1:{port}"), 1, 191, None, None).unwrap();
    // The client connects on its reader thread: send until it arrives.
    let end = Instant::now() + Duration::from_secs(5);
    let mut got = None;
    while got.is_none() && Instant::now() < end {
        client.send(&heartbeat(7));
        got = server.recv_timeout(Duration::from_millis(100));
    }
    let (h, m) = got.expect("tcpout → tcpin");
    assert_eq!((h.system_id, h.component_id), (1, 191));
    assert_eq!(m, heartbeat(7));
    server.send(&heartbeat(8));
    assert_eq!(wait_for(&client, |m| *m == heartbeat(8)), heartbeat(8));
    assert_eq!(client.decode_stats().rejected(), 0);
}

#[test]
fn serial_on_a_pty_splits_frames_and_skips_garbage() {
    let (mut master, slave_path) = unsafe {
        let (mut m, mut s) = (0, 0);
        assert_eq!(libc::openpty(&mut m, &mut s, std::ptr::null_mut(), std::ptr::null(), std::ptr::null()), 0);
        let name = std::ffi::CStr::from_ptr(libc::ttyname(s)).to_string_lossy().into_owned();
        // The slave stays open here too so the pty lives until the link opens it.
        std::mem::forget(std::fs::File::from_raw_fd(s));
        (std::fs::File::from_raw_fd(m), name)
    };
    let mut link = Link::open(&format!("serial:{slave_path}:57600"), 1, 191, None, None).unwrap();
    let frame = Encoder::new(1, 1, None).encode(&heartbeat(5));
    // Garbage, then the frame in two writes.
    master.write_all(b"\x55\xaa noise \xfe\x03").unwrap();
    master.write_all(&frame[..5]).unwrap();
    std::thread::sleep(Duration::from_millis(150));
    master.write_all(&frame[5..]).unwrap();
    assert_eq!(wait_for(&link, |m| matches!(m, MavMessage::HEARTBEAT(_))), heartbeat(5));
    assert!(link.decode_stats().rejected() >= 1, "{:?}", link.decode_stats());
    // And the other way.
    link.send(&heartbeat(6));
    let mut dec = Decoder::new(None);
    let mut buf = [0u8; 512];
    let end = Instant::now() + Duration::from_secs(5);
    let mut got = Vec::new();
    while got.is_empty() && Instant::now() < end {
        let n = master.read(&mut buf).unwrap();
        got = dec.push_stream(&buf[..n]);
    }
    assert_eq!(got[0].1, heartbeat(6));
}
