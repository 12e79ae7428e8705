//! The only I/O of the crate: the MAVLink socket or serial port, a reader thread that decodes
//! with [`Decoder`] and feeds a channel, and a signing [`Encoder`] for what goes out.
//!
//! * `udpin`: bound to HOST:PORT, replies to the sender of the last valid frame (nothing goes
//!   out before a peer has spoken, as with any MAVLink UDP server); `udpout`: an ephemeral port
//!   sending to HOST:PORT. Each datagram is decoded on its own.
//! * `tcpout` / `tcp`: connects, and reconnects every second while the connection is down;
//!   `tcpin`: listens and serves the latest client. Bytes sent while disconnected are dropped.
//! * `serial`: the device in raw 8N1 mode at the given baud rate (termios), reopened every
//!   second after a read error (a USB radio unplugged and plugged back).
//!
//! Frames are written whole with one `write` / `send_to` each.

use crate::address::Address;
use crate::codec::{DecodeStats, Decoder, Encoder, Received};
use crate::{GatewayError, MavMessage};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::Duration;

const POLL: Duration = Duration::from_millis(100);

enum Tx {
    Udp { socket: UdpSocket, peer: Arc<Mutex<Option<SocketAddr>>> },
    Stream(Arc<Mutex<Option<Box<dyn Write + Send>>>>),
}

/// Counters of the transport itself.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TransportStats {
    pub sent: u64,
    pub send_errors: u64,
    /// Sends skipped because no peer / connection exists yet.
    pub unsent: u64,
}

pub struct Link {
    tx: Tx,
    rx: Receiver<Received>,
    decode: Arc<Mutex<DecodeStats>>,
    stop: Arc<AtomicBool>,
    encoder: Encoder,
    stats: TransportStats,
}

struct ReaderCtx {
    decoder: Decoder,
    decode: Arc<Mutex<DecodeStats>>,
    out: Sender<Received>,
    stop: Arc<AtomicBool>,
}

impl ReaderCtx {
    /// Forwards decoded frames; false when the receiving side is gone.
    fn deliver(&mut self, msgs: Vec<Received>) -> bool {
        if let Ok(mut d) = self.decode.lock() {
            *d = self.decoder.stats();
        }
        msgs.into_iter().all(|m| self.out.send(m).is_ok())
    }
    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

fn io_err(what: &str) -> impl Fn(std::io::Error) -> GatewayError + '_ {
    move |source| GatewayError::Io { what: what.to_string(), source }
}

fn resolve(hp: &str) -> Result<SocketAddr, GatewayError> {
    hp.to_socket_addrs().map_err(io_err(hp))?.next().ok_or_else(|| GatewayError::Address(format!("`{hp}` resolves to nothing")))
}

fn transient(e: &std::io::Error) -> bool {
    matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted)
}

/// Reads a byte stream until it ends or fails; true when the caller may reconnect. A serial
/// port's read returns 0 bytes at its VTIME timeout, a socket's only at the end of the stream.
fn pump_stream(r: &mut dyn Read, ctx: &mut ReaderCtx, zero_is_end: bool) -> bool {
    let mut buf = [0u8; 4096];
    while !ctx.stopped() {
        match r.read(&mut buf) {
            Ok(0) if zero_is_end => return true,
            Ok(0) => {}
            Ok(n) => {
                let msgs = ctx.decoder.push_stream(&buf[..n]);
                if !ctx.deliver(msgs) {
                    return false;
                }
            }
            Err(e) if transient(&e) => {}
            Err(_) => return true,
        }
    }
    false
}

impl Link {
    /// Opens `address`; outgoing frames carry `system_id`/`component_id` and are signed with
    /// `signing` (key, link id) when given; incoming ones are checked against `verify`
    /// (key, allow unsigned).
    pub fn open(
        address: &str,
        system_id: u8,
        component_id: u8,
        signing: Option<([u8; 32], u8)>,
        verify: Option<([u8; 32], bool)>,
    ) -> Result<Link, GatewayError> {
        let addr = Address::parse(address)?;
        let (out, rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let decode = Arc::new(Mutex::new(DecodeStats::default()));
        let mut ctx = ReaderCtx { decoder: Decoder::new(verify), decode: decode.clone(), out, stop: stop.clone() };
        let spawn = |f: Box<dyn FnOnce() + Send>| {
            thread::Builder::new().name("mavlink-rx".into()).spawn(f).map(|_| ()).map_err(io_err("the reader thread"))
        };
        let tx = match addr {
            Address::UdpIn(ref hp) | Address::UdpOut(ref hp) => {
                let target = resolve(hp)?;
                let udpin = matches!(addr, Address::UdpIn(_));
                let socket = if udpin {
                    UdpSocket::bind(target)
                } else if target.is_ipv4() {
                    UdpSocket::bind("0.0.0.0:0")
                } else {
                    UdpSocket::bind("[::]:0")
                }
                .map_err(io_err(address))?;
                socket.set_read_timeout(Some(POLL)).map_err(io_err(address))?;
                let peer = Arc::new(Mutex::new((!udpin).then_some(target)));
                let (rsock, rpeer) = (socket.try_clone().map_err(io_err(address))?, peer.clone());
                spawn(Box::new(move || {
                    let mut buf = vec![0u8; 65_536];
                    while !ctx.stopped() {
                        match rsock.recv_from(&mut buf) {
                            Ok((n, from)) => {
                                let msgs = ctx.decoder.push_datagram(&buf[..n]);
                                if udpin
                                    && !msgs.is_empty()
                                    && let Ok(mut p) = rpeer.lock()
                                {
                                    *p = Some(from);
                                }
                                if !ctx.deliver(msgs) {
                                    return;
                                }
                            }
                            Err(e) if transient(&e) => {}
                            Err(_) => thread::sleep(POLL),
                        }
                    }
                }))?;
                Tx::Udp { socket, peer }
            }
            Address::TcpOut(hp) => {
                let target = resolve(&hp)?;
                let slot: Arc<Mutex<Option<Box<dyn Write + Send>>>> = Arc::new(Mutex::new(None));
                let wslot = slot.clone();
                spawn(Box::new(move || {
                    while !ctx.stopped() {
                        let Ok(s) = TcpStream::connect_timeout(&target, Duration::from_secs(1)) else {
                            thread::sleep(Duration::from_secs(1));
                            continue;
                        };
                        let _ = s.set_nodelay(true);
                        let _ = s.set_read_timeout(Some(POLL));
                        if let (Ok(w), Ok(mut g)) = (s.try_clone(), wslot.lock()) {
                            *g = Some(Box::new(w));
                        }
                        let mut r = s;
                        if !pump_stream(&mut r, &mut ctx, true) {
                            return;
                        }
                        if let Ok(mut g) = wslot.lock() {
                            *g = None;
                        }
                        thread::sleep(Duration::from_secs(1));
                    }
                }))?;
                Tx::Stream(slot)
            }
            Address::TcpIn(hp) => {
                let listener = TcpListener::bind(resolve(&hp)?).map_err(io_err(address))?;
                listener.set_nonblocking(true).map_err(io_err(address))?;
                let slot: Arc<Mutex<Option<Box<dyn Write + Send>>>> = Arc::new(Mutex::new(None));
                let wslot = slot.clone();
                spawn(Box::new(move || {
                    while !ctx.stopped() {
                        let s = match listener.accept() {
                            Ok((s, _)) => s,
                            Err(_) => {
                                thread::sleep(POLL);
                                continue;
                            }
                        };
                        let _ = s.set_nonblocking(false);
                        let _ = s.set_nodelay(true);
                        let _ = s.set_read_timeout(Some(POLL));
                        if let (Ok(w), Ok(mut g)) = (s.try_clone(), wslot.lock()) {
                            *g = Some(Box::new(w));
                        }
                        let mut r = s;
                        if !pump_stream(&mut r, &mut ctx, true) {
                            return;
                        }
                        if let Ok(mut g) = wslot.lock() {
                            *g = None;
                        }
                    }
                }))?;
                Tx::Stream(slot)
            }
            Address::Serial { path, baud } => {
                let file = open_serial(&path, baud)?;
                let w = file.try_clone().map_err(io_err(&path))?;
                let slot: Arc<Mutex<Option<Box<dyn Write + Send>>>> = Arc::new(Mutex::new(Some(Box::new(w))));
                let wslot = slot.clone();
                spawn(Box::new(move || {
                    let mut file = Some(file);
                    while !ctx.stopped() {
                        match file.take() {
                            Some(mut r) => {
                                if !pump_stream(&mut r, &mut ctx, false) {
                                    return;
                                }
                                // A read error: the device went away (a USB radio unplugged).
                                if let Ok(mut g) = wslot.lock() {
                                    *g = None;
                                }
                            }
                            None => {
                                thread::sleep(Duration::from_secs(1));
                                if let Ok(f) = open_serial(&path, baud)
                                    && let (Ok(w), Ok(mut g)) = (f.try_clone(), wslot.lock())
                                {
                                    *g = Some(Box::new(w));
                                    file = Some(f);
                                }
                            }
                        }
                    }
                }))?;
                Tx::Stream(slot)
            }
        };
        Ok(Link { tx, rx, decode, stop, encoder: Encoder::new(system_id, component_id, signing), stats: TransportStats::default() })
    }

    /// The next decoded message, if any (never blocks).
    pub fn try_recv(&self) -> Option<Received> {
        self.rx.try_recv().ok()
    }

    /// Waits up to `timeout` for a message.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Received> {
        self.rx.recv_timeout(timeout).ok()
    }

    pub fn decode_stats(&self) -> DecodeStats {
        self.decode.lock().map(|d| *d).unwrap_or_default()
    }

    pub fn stats(&self) -> TransportStats {
        self.stats
    }

    pub fn send(&mut self, msg: &MavMessage) {
        let bytes = self.encoder.encode(msg);
        let ok = match &self.tx {
            Tx::Udp { socket, peer } => peer.lock().ok().and_then(|p| *p).map(|to| socket.send_to(&bytes, to).is_ok()),
            Tx::Stream(slot) => match slot.lock() {
                Ok(mut g) => g.as_mut().map(|w| w.write_all(&bytes).is_ok()),
                Err(_) => None,
            },
        };
        match ok {
            Some(true) => self.stats.sent += 1,
            Some(false) => self.stats.send_errors += 1,
            None => self.stats.unsent += 1,
        }
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        // The reader sees it at its next read timeout and ends.
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn baud_constant(baud: u32) -> Option<libc::speed_t> {
    Some(match baud {
        9600 => libc::B9600,
        19200 => libc::B19200,
        38400 => libc::B38400,
        57600 => libc::B57600,
        115200 => libc::B115200,
        230400 => libc::B230400,
        460800 => libc::B460800,
        500000 => libc::B500000,
        921600 => libc::B921600,
        1000000 => libc::B1000000,
        1500000 => libc::B1500000,
        2000000 => libc::B2000000,
        3000000 => libc::B3000000,
        _ => return None,
    })
}

/// The device in raw 8N1 mode, reads returning after 0.1 s without data.
fn open_serial(path: &str, baud: u32) -> Result<std::fs::File, GatewayError> {
    use std::os::unix::fs::OpenOptionsExt;
    use std::os::unix::io::AsRawFd;
    let speed = baud_constant(baud).ok_or_else(|| GatewayError::Address(format!("serial baud rate {baud} is not a standard rate")))?;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY)
        .open(path)
        .map_err(io_err(path))?;
    let fd = file.as_raw_fd();
    // SAFETY: fd is an open descriptor owned by `file`; termios is plain data filled by tcgetattr.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(fd, &mut t) != 0 {
            return Err(io_err(path)(std::io::Error::last_os_error()));
        }
        libc::cfmakeraw(&mut t);
        t.c_cflag |= libc::CLOCAL | libc::CREAD;
        t.c_cflag &= !(libc::CSTOPB | libc::PARENB | libc::CRTSCTS);
        t.c_cc[libc::VMIN] = 0;
        t.c_cc[libc::VTIME] = 1;
        if libc::cfsetispeed(&mut t, speed) != 0
            || libc::cfsetospeed(&mut t, speed) != 0
            || libc::tcsetattr(fd, libc::TCSANOW, &t) != 0
        {
            return Err(io_err(path)(std::io::Error::last_os_error()));
        }
    }
    Ok(file)
}

/// One round of the service loop shared by the binary and the tests: every message waiting is
/// handed to the gateway, then the tick; everything the gateway produced is sent.
pub fn pump(gateway: &mut crate::Gateway, link: &mut Link, now_ns: u64, out: &mut crate::Output) {
    while let Some((h, m)) = link.try_recv() {
        gateway.on_mavlink(now_ns, &h, &m, out);
    }
    gateway.on_decode_stats(link.decode_stats());
    gateway.tick(now_ns, out);
    flush(link, out);
}

/// Sends `out.mav` (keeps the reports for the caller).
pub fn flush(link: &mut Link, out: &mut crate::Output) {
    for m in out.mav.drain(..) {
        link.send(&m);
    }
}
