//! The transport around [`MavServer`]: any `mavlink` address string (`udpin:127.0.0.1:14540`,
//! `udpout:…`, `tcpin:…`, `tcpout:…`, `serial:/dev/ttyUSB0:57600`), a reader thread feeding a
//! channel, and [`run_realtime`], the loop of a standalone simulated autopilot.
//!
//! * Malformed input never stops the link: frames failing CRC, with an unknown message id, or
//!   whose payload does not decode (e.g. an enum value outside the dialect) are counted and
//!   dropped; the decoder resynchronises on the next start byte. The count reaches SYS_STATUS
//!   `errors_comm`. (A rejected "frame" may be a stray start byte inside garbage: the count is of
//!   rejected frame candidates.)
//! * UDP (`udpin`, `udpout`) is served here on a std socket and every datagram is decoded on its
//!   own ([`decode_bytes`]): a stray start byte in a garbage datagram would otherwise make a
//!   stream decoder wait for hundreds of bytes of the following (valid) datagrams. The stream
//!   transports (TCP, serial, `udpbcast`) go through the `mavlink` crate's connection.
//! * `udpin` replies to the address the last datagram came from, so nothing is sent until a
//!   ground tool has sent something (as PX4 SITL's GCS link before the first packet); `udpout`
//!   sends to its configured address.
//! * `tcpin` waits in [`MavLink::open`] for the client to connect; the runner does not reconnect
//!   a closed TCP stream.
//! * Both MAVLink 1 and 2 frames are accepted; everything is sent as MAVLink 2.
//! * MAVLink 2 signing ([`MavLink::open_signed`], the service's `signing_key_path`): outgoing
//!   frames are signed (link id 0); an incoming frame without a valid signature and a fresh
//!   timestamp (unsigned, MAVLink 1, another key, a replay) is dropped, as PX4 with
//!   MAV_SIGN_CFG set does with messages that are not exempt. On UDP it is counted as
//!   malformed; the stream transports leave the check to the `mavlink` crate's connection.

use super::MavMessage;
use super::server::MavServer;
use crate::Sim;
use mavlink::error::{MessageReadError, ParserError};
use mavlink::{
    Connectable, ConnectionAddress, Dialect, DialectConnection, MAVLinkMessageRaw, MavConnection,
    MavHeader, MavlinkReader, MavlinkVersion, Message, SigningConfig, SigningData,
};
use std::convert::Infallible;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::{self, ThreadId};
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LinkError {
    #[error("cannot open MAVLink address `{addr}`: {source}")]
    Open {
        addr: String,
        source: std::io::Error,
    },
}

/// Decoder-side counters. Only calls from the reading thread are counted (the same dialect
/// object also encodes outgoing messages on the sending thread).
#[derive(Debug, Default)]
pub struct DecodeCounters {
    reader: OnceLock<Option<ThreadId>>,
    checked: AtomicU64,
    decoded: AtomicU64,
    unknown_id: AtomicU64,
    bad_payload: AtomicU64,
    /// Counted outside the dialect (per-datagram UDP decoding).
    extra: AtomicU64,
}

impl DecodeCounters {
    fn counting(&self) -> bool {
        match self.reader.get() {
            Some(Some(id)) => *id == thread::current().id(),
            Some(None) => true,
            None => false,
        }
    }

    /// Frame candidates rejected so far (bad CRC + unknown id + undecodable payload).
    pub fn malformed(&self) -> u64 {
        let checked = self.checked.load(Ordering::Relaxed);
        let decoded = self.decoded.load(Ordering::Relaxed);
        checked.saturating_sub(decoded)
            + self.unknown_id.load(Ordering::Relaxed)
            + self.bad_payload.load(Ordering::Relaxed)
            + self.extra.load(Ordering::Relaxed)
    }
}

/// The common dialect, counting what the decoder rejects.
#[derive(Debug, Clone)]
pub struct CountingDialect {
    counters: Arc<DecodeCounters>,
}

impl Dialect for CountingDialect {
    type Message = MavMessage;
    type EncodeError = Infallible;

    fn message_id(&self, message: &MavMessage) -> u32 {
        message.message_id()
    }

    fn extra_crc(&self, message_id: u32) -> Option<u8> {
        let counting = self.counters.counting();
        if MavMessage::default_message_from_id(message_id).is_none() {
            if counting {
                self.counters.unknown_id.fetch_add(1, Ordering::Relaxed);
            }
            return None;
        }
        if counting {
            self.counters.checked.fetch_add(1, Ordering::Relaxed);
        }
        Some(MavMessage::extra_crc(message_id))
    }

    fn decode(
        &self,
        version: MavlinkVersion,
        message_id: u32,
        payload: &[u8],
    ) -> Result<MavMessage, ParserError> {
        if self.counters.counting() {
            self.counters.decoded.fetch_add(1, Ordering::Relaxed);
        }
        let r = MavMessage::parse(version, message_id, payload);
        if r.is_err() && self.counters.counting() {
            self.counters.bad_payload.fetch_add(1, Ordering::Relaxed);
        }
        r
    }

    fn encode(
        &self,
        version: MavlinkVersion,
        message: &MavMessage,
        payload: &mut [u8],
    ) -> Result<usize, Infallible> {
        Ok(message.ser(version, payload))
    }
}

/// What [`decode_bytes`] found.
#[derive(Debug, Clone, Default)]
pub struct Decoded {
    pub messages: Vec<(MavHeader, MavMessage)>,
    pub malformed: u64,
}

/// Decode one datagram (or any byte buffer) with the link's rules: every valid MAVLink 1 or 2
/// frame of the common dialect, and the count of rejected frames. Bytes that belong to no valid
/// frame and were not already counted as a rejected frame (plain garbage, a truncated frame)
/// count as one more malformed packet.
pub fn decode_bytes(bytes: &[u8]) -> Decoded {
    decode_bytes_signed(bytes, None)
}

/// [`decode_bytes`] on a signed link: frames that fail `signing`'s check are rejected (counted
/// as malformed).
pub fn decode_bytes_signed(bytes: &[u8], signing: Option<&SigningData>) -> Decoded {
    let counters = Arc::new(DecodeCounters::default());
    let _ = counters.reader.set(None);
    let dialect = CountingDialect {
        counters: counters.clone(),
    };
    let mut reader = MavlinkReader::new(bytes);
    let mut out = Decoded::default();
    let mut framed = 0usize;
    while let Ok(raw) = reader.read_any_raw_message_with_dialect(&dialect) {
        framed += match &raw {
            MAVLinkMessageRaw::V1(r) => r.raw_bytes().len(),
            MAVLinkMessageRaw::V2(r) => r.raw_bytes().len(),
        };
        if let Some(sd) = signing {
            let verified = match &raw {
                MAVLinkMessageRaw::V2(r) => sd.verify_signature(r),
                MAVLinkMessageRaw::V1(_) => false,
            };
            if !verified {
                // Checked by the dialect but never decoded: counted as rejected there.
                continue;
            }
        }
        // An undecodable payload is counted by the dialect.
        if let Ok(m) = dialect.decode(raw.version(), raw.message_id(), raw.payload()) {
            let header = MavHeader {
                system_id: raw.system_id(),
                component_id: raw.component_id(),
                sequence: raw.sequence(),
            };
            out.messages.push((header, m));
        }
    }
    out.malformed = counters.malformed();
    if framed < bytes.len() && out.malformed == 0 {
        out.malformed = 1;
    }
    out
}

/// Counters of the transport.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub received: u64,
    pub sent: u64,
    pub malformed: u64,
    pub send_errors: u64,
    pub recv_errors: u64,
    /// Physics steps run by [`run_realtime`].
    pub steps: u64,
    /// Times [`run_realtime`] fell more than `MAX_LAG` behind the wall clock and skipped ahead.
    pub overruns: u64,
}

enum Tx {
    Udp {
        socket: UdpSocket,
        peer: Arc<Mutex<Option<SocketAddr>>>,
        sequence: u8,
        signing: Option<Arc<SigningData>>,
    },
    Conn(Arc<DialectConnection<CountingDialect>>),
}

/// An open MAVLink connection with a reader thread.
pub struct MavLink {
    tx: Tx,
    rx: Receiver<(MavHeader, MavMessage)>,
    counters: Arc<DecodeCounters>,
    received: Arc<AtomicU64>,
    recv_errors: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    header: MavHeader,
    reported_malformed: u64,
    sent: u64,
    send_errors: u64,
}

fn transient(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::Interrupted
    )
}

struct Shared {
    counters: Arc<DecodeCounters>,
    received: Arc<AtomicU64>,
    recv_errors: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
}

impl Shared {
    fn new() -> Self {
        Shared {
            counters: Arc::new(DecodeCounters::default()),
            received: Arc::new(AtomicU64::new(0)),
            recv_errors: Arc::new(AtomicU64::new(0)),
            stop: Arc::new(AtomicBool::new(false)),
        }
    }
    fn clone_all(&self) -> Shared {
        Shared {
            counters: self.counters.clone(),
            received: self.received.clone(),
            recv_errors: self.recv_errors.clone(),
            stop: self.stop.clone(),
        }
    }
}

fn udp_reader(
    socket: UdpSocket,
    reply_to_sender: bool,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    signing: Option<Arc<SigningData>>,
    sh: Shared,
    tx: Sender<(MavHeader, MavMessage)>,
) {
    let mut buf = vec![0u8; 65_536];
    while !sh.stop.load(Ordering::Relaxed) {
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => {
                if reply_to_sender && let Ok(mut p) = peer.lock() {
                    *p = Some(from);
                }
                let d = decode_bytes_signed(&buf[..n], signing.as_deref());
                sh.counters.extra.fetch_add(d.malformed, Ordering::Relaxed);
                for m in d.messages {
                    sh.received.fetch_add(1, Ordering::Relaxed);
                    if tx.send(m).is_err() {
                        return;
                    }
                }
            }
            Err(e) if transient(&e) => {}
            Err(_) => {
                sh.recv_errors.fetch_add(1, Ordering::Relaxed);
                thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

fn conn_reader(
    conn: Arc<DialectConnection<CountingDialect>>,
    sh: Shared,
    tx: Sender<(MavHeader, MavMessage)>,
) {
    let _ = sh.counters.reader.set(Some(thread::current().id()));
    while !sh.stop.load(Ordering::Relaxed) {
        match conn.recv() {
            Ok(m) => {
                sh.received.fetch_add(1, Ordering::Relaxed);
                if tx.send(m).is_err() {
                    return;
                }
            }
            // Counted by the dialect; the stream goes on.
            Err(MessageReadError::Parse(_)) => {}
            Err(MessageReadError::Io(e)) if transient(&e) => {}
            Err(MessageReadError::Io(_)) => {
                sh.recv_errors.fetch_add(1, Ordering::Relaxed);
                thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

impl MavLink {
    /// Open `addr` and start reading. Outgoing messages carry `header`'s system and component.
    pub fn open(addr: &str, header: MavHeader) -> Result<Self, LinkError> {
        Self::open_signed(addr, header, None)
    }

    /// [`MavLink::open`] with MAVLink 2 signing when `key` is given (see the module docs).
    pub fn open_signed(addr: &str, header: MavHeader, key: Option<[u8; 32]>) -> Result<Self, LinkError> {
        let signing_config = key.map(|k| SigningConfig::new(k, 0, true, false));
        let err = |source| LinkError::Open {
            addr: addr.to_string(),
            source,
        };
        let sh = Shared::new();
        let (tx, rx) = mpsc::channel();
        let (proto, rest) = addr.split_once(':').unwrap_or((addr, ""));
        let spawn = |f: Box<dyn FnOnce() + Send>| {
            thread::Builder::new()
                .name("mavlink-rx".into())
                .spawn(f)
                .map(|_| ())
        };
        let link_tx = if proto == "udpin" || proto == "udpout" {
            let target = rest
                .to_socket_addrs()
                .map_err(err)?
                .next()
                .ok_or_else(|| err(std::io::ErrorKind::AddrNotAvailable.into()))?;
            let udpin = proto == "udpin";
            let socket = if udpin {
                UdpSocket::bind(target)
            } else if target.is_ipv4() {
                UdpSocket::bind("0.0.0.0:0")
            } else {
                UdpSocket::bind("[::]:0")
            }
            .map_err(err)?;
            // A read timeout lets the reader thread see the stop flag.
            socket
                .set_read_timeout(Some(Duration::from_millis(100)))
                .map_err(err)?;
            let peer = Arc::new(Mutex::new((!udpin).then_some(target)));
            let signing = signing_config.map(|c| Arc::new(SigningData::from_config(c)));
            let (rsock, rpeer, rsign, rsh) = (
                socket.try_clone().map_err(err)?,
                peer.clone(),
                signing.clone(),
                sh.clone_all(),
            );
            spawn(Box::new(move || udp_reader(rsock, udpin, rpeer, rsign, rsh, tx))).map_err(err)?;
            Tx::Udp {
                socket,
                peer,
                sequence: 0,
                signing,
            }
        } else {
            let parsed = ConnectionAddress::parse_address(addr).map_err(err)?;
            let parsed = match parsed {
                ConnectionAddress::Udp(c) => {
                    ConnectionAddress::Udp(c.read_timeout(Duration::from_millis(100)))
                }
                other => other,
            };
            let dialect = CountingDialect {
                counters: sh.counters.clone(),
            };
            let mut conn = parsed.connect_with_dialect(dialect).map_err(err)?;
            conn.set_allow_recv_any_version(true);
            conn.setup_signing(signing_config);
            let conn = Arc::new(conn);
            let (rconn, rsh) = (conn.clone(), sh.clone_all());
            spawn(Box::new(move || conn_reader(rconn, rsh, tx))).map_err(err)?;
            Tx::Conn(conn)
        };
        Ok(MavLink {
            tx: link_tx,
            rx,
            counters: sh.counters,
            received: sh.received,
            recv_errors: sh.recv_errors,
            stop: sh.stop,
            header,
            reported_malformed: 0,
            sent: 0,
            send_errors: 0,
        })
    }

    /// The next received message, if any (never blocks).
    pub fn try_recv(&self) -> Option<(MavHeader, MavMessage)> {
        self.rx.try_recv().ok()
    }

    /// Send one message (silently skipped while `udpin` has no peer yet).
    pub fn send(&mut self, msg: &MavMessage) {
        match &mut self.tx {
            Tx::Udp {
                socket,
                peer,
                sequence,
                signing,
            } => {
                let Some(to) = peer.lock().ok().and_then(|p| *p) else {
                    return;
                };
                let header = MavHeader {
                    sequence: *sequence,
                    ..self.header
                };
                *sequence = sequence.wrapping_add(1);
                let mut buf = Vec::with_capacity(280);
                match mavlink::write_v2_msg_signed(&mut buf, header, msg, signing.as_deref()) {
                    Ok(_) => match socket.send_to(&buf, to) {
                        Ok(_) => self.sent += 1,
                        Err(_) => self.send_errors += 1,
                    },
                    Err(_) => self.send_errors += 1,
                }
            }
            Tx::Conn(conn) => match conn.send(&self.header, msg) {
                Ok(n) if n > 0 => self.sent += 1,
                Ok(_) => {}
                Err(_) => self.send_errors += 1,
            },
        }
    }

    /// Malformed frames seen since the last call.
    pub fn take_new_malformed(&mut self) -> u64 {
        let m = self.counters.malformed();
        let new = m.saturating_sub(self.reported_malformed);
        self.reported_malformed = m;
        new
    }

    pub fn stats(&self) -> LinkStats {
        LinkStats {
            received: self.received.load(Ordering::Relaxed),
            sent: self.sent,
            malformed: self.counters.malformed(),
            send_errors: self.send_errors,
            recv_errors: self.recv_errors.load(Ordering::Relaxed),
            steps: 0,
            overruns: 0,
        }
    }

    /// Handle every message waiting: feed the server, send its replies.
    pub fn serve_incoming(&mut self, server: &mut MavServer, sim: &mut Sim) {
        while let Some((h, m)) = self.try_recv() {
            let now = sim.time_ns();
            for r in server.handle(h, &m, sim, now) {
                self.send(&r);
            }
        }
        let n = self.take_new_malformed();
        if n > 0 {
            server.note_malformed(n);
        }
    }
}

impl Drop for MavLink {
    fn drop(&mut self) {
        // The reader sees it at its next read timeout (UDP, tcpout) and exits.
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Lag beyond which [`run_realtime`] gives up catching up and re-anchors to the wall clock.
pub const MAX_LAG: Duration = Duration::from_millis(250);

/// Fly `sim` as a PX4 autopilot on `addr` in real time until `stop` is set: incoming messages
/// are handled between physics steps, telemetry is polled after every step, the simulation is
/// paced at its dt against the wall clock. If the machine cannot keep up by more than
/// [`MAX_LAG`], simulated time falls behind (counted in `overruns`) rather than bursting.
pub fn run_realtime(
    addr: &str,
    sim: &mut Sim,
    server: &mut MavServer,
    stop: &AtomicBool,
) -> Result<LinkStats, LinkError> {
    let mut link = MavLink::open(addr, server.header())?;
    let mut steps = 0u64;
    let mut overruns = 0u64;
    let mut anchor_wall = Instant::now();
    let mut anchor_sim = sim.time_ns();
    let dt_ns = sim.dt_ns();
    while !stop.load(Ordering::Relaxed) {
        link.serve_incoming(server, sim);
        let wall_ns = anchor_wall.elapsed().as_nanos() as u64;
        let sim_ns = sim.time_ns() - anchor_sim;
        if sim_ns + dt_ns <= wall_ns {
            if wall_ns - sim_ns > MAX_LAG.as_nanos() as u64 {
                overruns += 1;
                anchor_wall = Instant::now();
                anchor_sim = sim.time_ns();
            }
            sim.step();
            steps += 1;
            let now = sim.time_ns();
            for m in server.poll_telemetry(sim, now) {
                link.send(&m);
            }
        } else {
            thread::sleep(Duration::from_nanos(sim_ns + dt_ns - wall_ns));
        }
    }
    Ok(LinkStats {
        steps,
        overruns,
        ..link.stats()
    })
}
