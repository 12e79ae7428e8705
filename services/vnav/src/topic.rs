//! `vnav topic list | echo | hz | bw`: read-only attachment to any topic, on
//! this host (an iceoryx2 subscriber) or from another host (`--remote`, a
//! zenoh client). A monitor never slows a publisher: if it falls behind, it
//! misses samples (the publisher discards for full buffers).

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use vnav_bus::clock::monotonic_ns;
use vnav_schemas::{Envelope, topics};

/// `vnav topic …`: attach read-only to topics, here or across the link.
#[derive(clap::Subcommand, Debug)]
pub enum TopicCmd {
    /// Topics that exist (local) or are flowing (remote).
    List {
        #[command(flatten)]
        remote: Remote,
        #[arg(long, default_value_t = 2.0)]
        window: f64,
    },
    /// Print messages.
    Echo {
        topic: String,
        #[command(flatten)]
        remote: Remote,
        #[arg(short = 'n', long)]
        count: Option<u64>,
    },
    /// Message rate.
    Hz {
        topic: String,
        #[command(flatten)]
        remote: Remote,
        #[arg(long, default_value_t = 1.0)]
        window: f64,
        #[arg(short = 'n', long)]
        reports: Option<u64>,
    },
    /// Bandwidth.
    Bw {
        topic: String,
        #[command(flatten)]
        remote: Remote,
        #[arg(long, default_value_t = 1.0)]
        window: f64,
        #[arg(short = 'n', long)]
        reports: Option<u64>,
    },
}

pub fn main(v: &str, cmd: &TopicCmd) -> Result<()> {
    match cmd {
        TopicCmd::List { remote, window } => list(v, remote, Duration::from_secs_f64(*window)),
        TopicCmd::Echo { topic, remote, count } => echo(v, topic, remote, *count),
        TopicCmd::Hz { topic, remote, window, reports } => rate(v, topic, remote, Duration::from_secs_f64(*window), false, *reports),
        TopicCmd::Bw { topic, remote, window, reports } => rate(v, topic, remote, Duration::from_secs_f64(*window), true, *reports),
    }
}

/// Across the link: `--remote ENDPOINT…` (a plain link) and/or `--link-config FILE` (a
/// `[link]` file, e.g. deploy/link/secure-monitor.toml: mutual TLS with the monitor's
/// identity; its `connect` endpoints unless `--remote` names others). Neither: this host.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct Remote {
    /// Zenoh endpoints of a vehicle's bridge (tcp/HOST:PORT, tls/HOST:PORT with --link-config).
    #[arg(long)]
    pub remote: Vec<String>,
    /// A `[link]` file for a secured link (its [link.tls] identity, its endpoints).
    #[arg(long)]
    pub link_config: Option<std::path::PathBuf>,
}

impl Remote {
    pub fn is_local(&self) -> bool {
        self.remote.is_empty() && self.link_config.is_none()
    }

    /// A zenoh subscription to `topic` of `vehicle` across the link.
    fn open(&self, vehicle: &str, topic: &str) -> Result<vnav_link::remote::RemoteTopic> {
        let Some(path) = &self.link_config else { return vnav_link::remote::RemoteTopic::open(&self.remote, vehicle, topic) };
        let mut file: vnav_link::config::BridgeFile = vnav_bus::config::load_with_overrides(Some(path), None)?;
        // A monitor listens nowhere and only reads.
        file.link.listen.clear();
        file.link.export.clear();
        file.link.ground_link = None;
        if !self.remote.is_empty() {
            file.link.connect = self.remote.clone();
        }
        if file.link.connect.is_empty() {
            anyhow::bail!("{}: no connect endpoint (give --remote)", path.display());
        }
        let cfg = file.link.zenoh_config().with_context(|| format!("link config {}", path.display()))?;
        vnav_link::remote::RemoteTopic::open_with(&cfg, vehicle, topic)
    }
}

/// Where a monitor reads from.
pub enum Source {
    Local(vnav_bus::RawSubscriber),
    Remote(vnav_link::remote::RemoteTopic),
}

impl Source {
    pub fn open(vehicle: &str, topic: &str, remote: &Remote) -> Result<(Option<vnav_bus::Bus>, Source)> {
        if remote.is_local() {
            let spec = topics::spec_by_name(topic).with_context(|| format!("unknown topic {topic:?} (see `vnav topic list`)"))?;
            let bus = vnav_bus::Bus::new(&format!("monitor-{}", std::process::id()), vehicle)?;
            let sub = bus.raw_subscriber(&spec)?;
            Ok((Some(bus), Source::Local(sub)))
        } else {
            Ok((None, Source::Remote(remote.open(vehicle, topic)?)))
        }
    }

    /// The next message within `timeout`.
    pub fn next(&self, timeout: Duration) -> Result<Option<Vec<u8>>> {
        match self {
            Source::Local(sub) => {
                if let Some(s) = sub.try_recv()? {
                    return Ok(Some(s.to_vec()));
                }
                sub.wait(timeout)?;
                Ok(sub.try_recv()?.map(|s| s.to_vec()))
            }
            Source::Remote(r) => Ok(r.recv(timeout).map(|(_, b)| b)),
        }
    }
}

pub fn list(vehicle: &str, remote: &Remote, window: Duration) -> Result<()> {
    if remote.is_local() {
        for t in vnav_bus::ipc::list_topics(&format!("vnav/{vehicle}"))? {
            let schema = topics::spec_by_name(&t).map(|s| s.schema).unwrap_or("?");
            println!("{t}\t{schema}");
        }
        return Ok(());
    }
    // Under a secured drone's access control `**` matches no grant: name the topics there.
    let r = remote.open(vehicle, "**")?;
    let mut seen = std::collections::BTreeMap::new();
    let end = Instant::now() + window;
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        if let Some((t, b)) = r.recv(left) {
            *seen.entry(t).or_insert((0u64, 0usize)) = (seen.get(&t).map_or(0, |v: &(u64, usize)| v.0) + 1, b.len());
        }
    }
    for (t, (n, _)) in seen {
        let schema = topics::spec_by_name(&t).map(|s| s.schema).unwrap_or("?");
        println!("{t}\t{schema}\t{n} msgs in {:.1} s", window.as_secs_f64());
    }
    Ok(())
}

pub fn echo(vehicle: &str, topic: &str, remote: &Remote, count: Option<u64>) -> Result<()> {
    let (_bus, src) = Source::open(vehicle, topic, remote)?;
    let mut n = 0;
    while count.is_none_or(|c| n < c) {
        if let Some(b) = src.next(Duration::from_millis(500))? {
            n += 1;
            let latency = Envelope::parse(&b).map(|(e, _)| monotonic_ns().saturating_sub(e.sent_ns) as f64 / 1e3).ok();
            match vnav_schemas::describe(&b) {
                Ok(line) => match (remote.is_local(), latency) {
                    (true, Some(l)) => println!("{line}  [{l:.0} µs]"),
                    _ => println!("{line}"),
                },
                Err(e) => println!("<undecodable: {e}>"),
            }
        }
    }
    Ok(())
}

/// `hz` and `bw`: rate and bandwidth, printed once per `window`.
pub fn rate(vehicle: &str, topic: &str, remote: &Remote, window: Duration, bandwidth: bool, reports: Option<u64>) -> Result<()> {
    let (_bus, src) = Source::open(vehicle, topic, remote)?;
    let mut done = 0;
    while reports.is_none_or(|r| done < r) {
        let start = Instant::now();
        let (mut n, mut bytes, mut last, mut max_gap) = (0u64, 0usize, None::<Instant>, 0f64);
        while start.elapsed() < window {
            if let Some(b) = src.next(window.saturating_sub(start.elapsed()).max(Duration::from_millis(1)))? {
                let now = Instant::now();
                if let Some(l) = last {
                    max_gap = max_gap.max(now.duration_since(l).as_secs_f64());
                }
                last = Some(now);
                n += 1;
                bytes += b.len();
            }
        }
        let secs = start.elapsed().as_secs_f64();
        if bandwidth {
            println!("{topic}: {:.1} kB/s ({n} msgs, mean {:.1} kB)", bytes as f64 / secs / 1e3, if n > 0 { bytes as f64 / n as f64 / 1e3 } else { 0.0 });
        } else {
            println!("{topic}: {:.2} Hz ({n} msgs, max gap {:.1} ms)", n as f64 / secs, max_gap * 1e3);
        }
        done += 1;
    }
    Ok(())
}
