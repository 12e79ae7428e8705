//! `vnav record` and `vnav replay`: topics to an MCAP file and back.
//!
//! Each topic is an MCAP channel whose schema is named after the vnav
//! schema (`vnav.VoPose`), with encoding `vnav-envelope` and the schema
//! version in the channel metadata; a message's data is the whole envelope +
//! payload as it travelled, its publish time the envelope's `sent_ns`, its
//! log time the moment of receipt. Chunks are small (256 KiB) and written as
//! they fill, so a recorder killed mid-write leaves a file that reads up to
//! its last complete chunk.

use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use vnav_bus::clock::monotonic_ns;
use vnav_bus::node::Input;
use vnav_bus::{Event, Flow, Node};
use vnav_schemas::topics;

pub const ENCODING: &str = "vnav-envelope";

/// `vnav record`: record topics to an MCAP file.
#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    #[arg(short, long)]
    pub output: PathBuf,
    /// Topics (default: every topic on this host).
    pub topics: Vec<String>,
    #[arg(long)]
    pub duration: Option<f64>,
}

/// `vnav replay`: publish a recording back into the bus.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    pub file: PathBuf,
    /// Speed factor against recorded pace.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// As fast as subscribers take.
    #[arg(long)]
    pub fast: bool,
    /// Only these topics.
    #[arg(long)]
    pub topic: Vec<String>,
}

pub fn record_main(vehicle: &str, a: &RecordArgs) -> Result<()> {
    record(vehicle, &a.output, &a.topics, a.duration.map(Duration::from_secs_f64))?;
    Ok(())
}

pub fn replay_main(vehicle: &str, a: &ReplayArgs) -> Result<()> {
    let pace = if a.fast { Pace::AsFastAsTaken } else { Pace::Scaled(a.rate) };
    replay(vehicle, &a.file, pace, &a.topic)?;
    Ok(())
}

/// Records `topic_names` (or every topic on the host when empty) until
/// SIGINT/SIGTERM or `duration`. Returns the number of messages written.
pub fn record(vehicle: &str, out: &Path, topic_names: &[String], duration: Option<Duration>) -> Result<u64> {
    let mut node = Node::with(&format!("recorder-{}", std::process::id()), vehicle, None, 0)?;
    let names: Vec<String> = if topic_names.is_empty() {
        vnav_bus::ipc::list_topics(node.bus().namespace())?.into_iter().filter(|t| topics::spec_by_name(t).is_some()).collect()
    } else {
        topic_names.to_vec()
    };
    if names.is_empty() {
        bail!("nothing to record: no topic named and none exists on this host");
    }
    let mut subs = Vec::new();
    for n in &names {
        let spec = topics::spec_by_name(n).with_context(|| format!("unknown topic {n:?}"))?;
        subs.push(node.bus().raw_subscriber(&spec)?);
    }
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(256 * 1024))
        .profile("vnav")
        .create(BufWriter::new(file))?;
    let mut channels = Vec::new();
    for s in &subs {
        let spec = s.spec();
        let schema = writer.add_schema(spec.schema, ENCODING, format!("version={}", spec.version).as_bytes())?;
        let meta = BTreeMap::from([("schema_version".to_string(), spec.version.to_string())]);
        channels.push(writer.add_channel(schema, &spec.name, ENCODING, &meta)?);
    }
    eprintln!("record: {} topics to {}: {}", names.len(), out.display(), names.join(", "));
    let started = Instant::now();
    let mut count = 0u64;
    let mut seq: HashMap<u16, u32> = HashMap::new();
    // A dynamic list of topics: each input is named by its index in `subs`.
    let inputs: Vec<(usize, &dyn Input)> = subs.iter().enumerate().map(|(i, s)| (i, s as &dyn Input)).collect();
    let mut write_err = None;
    node.run(&inputs, Some(Duration::from_millis(100)), |ev, _| {
        if let Event::Input(i) = ev {
            while let Some(sample) = subs[i].try_recv()? {
                let sent = vnav_schemas::Envelope::parse(&sample).map(|(e, _)| e.sent_ns).unwrap_or(0);
                let s = seq.entry(channels[i]).or_insert(0);
                *s += 1;
                let header = mcap::records::MessageHeader { channel_id: channels[i], sequence: *s, log_time: monotonic_ns(), publish_time: sent };
                if let Err(e) = writer.write_to_known_channel(&header, &sample) {
                    write_err = Some(e);
                    return Ok(Flow::Stop);
                }
                count += 1;
            }
        }
        if duration.is_some_and(|d| started.elapsed() >= d) {
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    })?;
    if let Some(e) = write_err {
        return Err(e).context("writing the recording");
    }
    writer.finish()?;
    eprintln!("record: {count} messages in {:.1} s", started.elapsed().as_secs_f64());
    Ok(count)
}

/// One recorded message.
#[derive(Clone, Debug, PartialEq)]
pub struct Recorded {
    pub topic: String,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// Reads a recording. A file cut off mid-write yields the messages of its
/// complete chunks and the reason it ended early.
pub fn read(path: &Path) -> Result<(Vec<Recorded>, Option<String>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let stream = mcap::MessageStream::new_with_options(&bytes, enumset::enum_set!(mcap::read::Options::IgnoreEndMagic))
        .with_context(|| format!("{} is not an MCAP file", path.display()))?;
    let mut out = Vec::new();
    for m in stream {
        match m {
            Ok(m) => {
                if m.channel.message_encoding != ENCODING {
                    continue;
                }
                out.push(Recorded { topic: m.channel.topic.clone(), log_time: m.log_time, data: m.data.into_owned() })
            }
            Err(e) => return Ok((out, Some(e.to_string()))),
        }
    }
    Ok((out, None))
}

#[derive(Clone, Copy, Debug)]
pub enum Pace {
    /// Recorded pace multiplied by this factor (2.0 = twice as fast).
    Scaled(f64),
    /// As fast as subscribers take (publishers wait for full buffers).
    AsFastAsTaken,
}

/// Publishes a recording back into the bus. Returns the messages published.
pub fn replay(vehicle: &str, path: &Path, pace: Pace, only: &[String]) -> Result<u64> {
    let (msgs, truncated) = read(path)?;
    if let Some(why) = truncated {
        eprintln!("replay: {} ends early ({why}); replaying its {} complete messages", path.display(), msgs.len());
    }
    let bus = vnav_bus::Bus::new(&format!("replay-{}", std::process::id()), vehicle)?;
    let mut pubs = HashMap::new();
    for m in &msgs {
        if (!only.is_empty() && !only.contains(&m.topic)) || pubs.contains_key(&m.topic) {
            continue;
        }
        let spec = topics::spec_by_name(&m.topic).with_context(|| format!("recording has unknown topic {:?}", m.topic))?;
        let p = match pace {
            Pace::AsFastAsTaken => bus.raw_publisher_blocking(&spec)?,
            Pace::Scaled(_) => bus.raw_publisher(&spec)?,
        };
        pubs.insert(m.topic.clone(), p);
    }
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    // Subscribers connect on their own time; give them a moment before the first sample.
    std::thread::sleep(Duration::from_millis(300));
    let start = Instant::now();
    let t0 = msgs.first().map(|m| m.log_time).unwrap_or(0);
    let mut n = 0;
    for m in &msgs {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let Some(p) = pubs.get(&m.topic) else { continue };
        if let Pace::Scaled(f) = pace {
            let due = Duration::from_nanos(((m.log_time.saturating_sub(t0)) as f64 / f) as u64);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        p.publish_bytes(&m.data)?;
        n += 1;
    }
    eprintln!("replay: {n} messages in {:.2} s", start.elapsed().as_secs_f64());
    Ok(n)
}
