//! `vnav-testpeer`: the far end of the system tests, a real process on the bus.
//!
//! - `pub-frames TOPIC START COUNT HZ`: frames whose pixels are a function of seq;
//! - `sub-frames TOPIC COUNT`: checks every received frame's pixels, prints `ok <seq>`;
//! - `pub-pose COUNT HZ [linger]`: `vo/pose` with increasing seq (then stays alive with `linger`);
//! - `sub-pose COUNT`: prints `pose <seq>` per message received.
//!
//! - `delay-proxy LISTEN UPSTREAM DELAY_MS JITTER_MS`: a TCP proxy that holds every
//!   chunk for the delay (a Wi-Fi link's latency where tc netem is missing).
//!
//! COUNT 0 means forever. Vehicle from VNAV_VEHICLE.

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use vnav_bus::Bus;
use vnav_schemas::{CameraId, FrameHeader, PixelFormat, Stamp, VoPose, topics};
use vnav_tests::{frame_pixel, frame_topic};

fn main() -> Result<()> {
    vnav_bus::node::init_logging();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let vehicle = std::env::var("VNAV_VEHICLE").unwrap_or_else(|_| "sim".into());
    let bus = Bus::new(&format!("testpeer-{}", std::process::id()), &vehicle)?;
    let num = |i: usize| -> Result<u64> { args.get(i).context("missing argument")?.parse().context("not a number") };
    let mut out = std::io::stdout().lock();
    match args.first().map(String::as_str) {
        Some("pub-frames") => {
            let topic = frame_topic(&args[1]);
            let (start, count, hz) = (num(2)?, num(3)?, num(4)?);
            let publisher = vnav_bus::FramePublisher::new(&bus, &topic)?;
            writeln!(out, "ready")?;
            out.flush()?;
            let t0 = Instant::now();
            let mut i = 0;
            while count == 0 || i < count {
                let seq = start + i;
                let h = FrameHeader::raw(seq, vnav_bus::clock::monotonic_ns(), CameraId::Down, PixelFormat::Gray8, 160, 120);
                publisher.publish(&h, |px| px.iter_mut().enumerate().for_each(|(k, p)| *p = frame_pixel(seq, k)))?;
                i += 1;
                let due = t0 + Duration::from_secs_f64(i as f64 / hz as f64);
                if let Some(d) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
            }
        }
        Some("sub-frames") => {
            let topic = frame_topic(&args[1]);
            let count = num(2)?;
            let sub = vnav_bus::FrameSubscriber::new(&bus, &topic, Default::default())?;
            writeln!(out, "ready")?;
            out.flush()?;
            let mut n = 0;
            while count == 0 || n < count {
                while let Some(f) = sub.recv()? {
                    let seq = f.header().seq;
                    if let Some(k) = f.pixels().iter().enumerate().position(|(k, p)| *p != frame_pixel(seq, k)) {
                        bail!("frame {seq}: pixel {k} corrupted");
                    }
                    if f.pixels().len() != 160 * 120 {
                        bail!("frame {seq}: {} bytes", f.pixels().len());
                    }
                    writeln!(out, "ok {seq}")?;
                    out.flush()?;
                    n += 1;
                }
                sub.raw().wait(Duration::from_millis(100))?;
            }
        }
        Some("pub-pose") => {
            let (count, hz) = (num(1)?, num(2)?);
            let publisher = vnav_bus::Publisher::new(&bus, &topics::VO_POSE)?;
            writeln!(out, "ready")?;
            out.flush()?;
            let t0 = Instant::now();
            let mut i = 0;
            while count == 0 || i < count {
                let pose = VoPose { stamp: Stamp { seq: i, stamp_ns: vnav_bus::clock::monotonic_ns() }, position: [i as f64, 0.0, -1.0], ..Default::default() };
                publisher.publish(&pose)?;
                i += 1;
                let due = t0 + Duration::from_secs_f64(i as f64 / hz as f64);
                if let Some(d) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
            }
            if args.get(3).is_some_and(|a| a == "linger") {
                loop {
                    // Hand the last sample to subscribers that join later.
                    publisher.raw().update_connections();
                    std::thread::sleep(Duration::from_millis(50));
                }
            }
        }
        Some("sub-pose") => {
            let count = num(1)?;
            let sub = vnav_bus::Subscriber::new(&bus, &topics::VO_POSE, Default::default())?;
            writeln!(out, "ready")?;
            out.flush()?;
            let mut n = 0;
            while count == 0 || n < count {
                while let Some(p) = sub.recv()? {
                    writeln!(out, "pose {}", p.stamp.seq)?;
                    out.flush()?;
                    n += 1;
                }
                sub.raw().wait(Duration::from_millis(100))?;
            }
        }
        Some("delay-proxy") => {
            let (listen, upstream) = (args[1].clone(), args[2].clone());
            let (delay, jitter) = (num(3)?, num(4)?);
            let l = std::net::TcpListener::bind(&listen).with_context(|| format!("binding {listen}"))?;
            writeln!(out, "ready")?;
            out.flush()?;
            for down in l.incoming() {
                let down = down?;
                // Upstream not there yet: refuse this one; the client retries.
                let Ok(up) = std::net::TcpStream::connect(&upstream) else { continue };
                // No Nagle: the endpoints (zenoh) run with TCP_NODELAY, and a radio adds
                // latency, not Nagle's wait for the ACK of every small write (with it, one
                // lost segment holds every later command until the retransmission timeout).
                up.set_nodelay(true)?;
                down.set_nodelay(true)?;
                for (from, to) in [(down.try_clone()?, up.try_clone()?), (up, down)] {
                    std::thread::spawn(move || vnav_tests::delay_pump(from, to, delay, jitter));
                }
            }
        }
        other => bail!("unknown mode {other:?}"),
    }
    Ok(())
}
