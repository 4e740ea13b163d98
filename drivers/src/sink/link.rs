//! Links: where encoded messages go (a UDP socket, a serial port, memory). They run on the sink's
//! sender thread, never on the tracker's.

use std::io::{self, Write};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::SinkError;

/// Longest a UDP send or a serial write may take before it counts as an error.
pub const WRITE_TIMEOUT: Duration = Duration::from_millis(100);
/// Least time between two attempts to reopen a serial port that went away.
pub const REOPEN_INTERVAL: Duration = Duration::from_millis(100);

/// How a link delimits messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Framing {
    /// Each message is one datagram (UDP).
    Datagram,
    /// A byte stream (serial): native frames are COBS-encoded and end with 0x00; MAVLink frames
    /// delimit themselves.
    Stream,
}

/// A destination for encoded messages.
pub trait Link: Send + 'static {
    /// How this link delimits messages.
    fn framing(&self) -> Framing;

    /// Sends one encoded message (a datagram, or bytes written in full on a stream).
    fn send(&mut self, message: &[u8]) -> io::Result<()>;

    /// Reconnections done since the last call (a serial port that came back); default 0.
    fn take_reconnects(&mut self) -> u64 {
        0
    }
}

impl Link for Box<dyn Link> {
    fn framing(&self) -> Framing {
        (**self).framing()
    }
    fn send(&mut self, message: &[u8]) -> io::Result<()> {
        (**self).send(message)
    }
    fn take_reconnects(&mut self) -> u64 {
        (**self).take_reconnects()
    }
}

/// UDP: one message per datagram to a fixed destination.
#[derive(Debug)]
pub struct UdpLink {
    socket: UdpSocket,
    peer: SocketAddr,
}

impl UdpLink {
    /// Resolves `host:port` and connects a socket to it (bound to loopback if the peer is loopback,
    /// else to the unspecified address of the peer's family, on an ephemeral port).
    pub fn connect(host: &str, port: u16) -> Result<Self, SinkError> {
        let what = || format!("udp://{host}:{port}");
        let peer = (host, port)
            .to_socket_addrs()
            .map_err(|source| SinkError::Io {
                what: format!("resolving {}", what()),
                source,
            })?
            .next()
            .ok_or_else(|| SinkError::Io {
                what: format!("resolving {}", what()),
                source: io::Error::new(io::ErrorKind::NotFound, "no address"),
            })?;
        let local: IpAddr = match (peer.ip().is_loopback(), peer) {
            (true, SocketAddr::V4(_)) => Ipv4Addr::LOCALHOST.into(),
            (true, SocketAddr::V6(_)) => Ipv6Addr::LOCALHOST.into(),
            (false, SocketAddr::V4(_)) => Ipv4Addr::UNSPECIFIED.into(),
            (false, SocketAddr::V6(_)) => Ipv6Addr::UNSPECIFIED.into(),
        };
        let io_err = |what: String| move |source| SinkError::Io { what, source };
        let socket =
            UdpSocket::bind((local, 0)).map_err(io_err(format!("binding for {}", what())))?;
        socket
            .connect(peer)
            .map_err(io_err(format!("connecting to {}", what())))?;
        socket
            .set_write_timeout(Some(WRITE_TIMEOUT))
            .map_err(io_err(format!("configuring {}", what())))?;
        Ok(Self { socket, peer })
    }

    /// The resolved destination.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }
}

impl Link for UdpLink {
    fn framing(&self) -> Framing {
        Framing::Datagram
    }

    fn send(&mut self, message: &[u8]) -> io::Result<()> {
        let n = self.socket.send(message)?;
        if n != message.len() {
            return Err(io::Error::new(
                io::ErrorKind::WriteZero,
                format!("datagram cut to {n} of {} bytes", message.len()),
            ));
        }
        Ok(())
    }
}

/// A serial port that is reopened when it goes away (unplugged adapter, restarted peer).
///
/// A write that fails with anything but a timeout closes the handle; the next send after
/// [`REOPEN_INTERVAL`] tries to open the same path again (counted in `reconnects` when it works).
/// While the port is away, poses fail and count as `errors`.
pub struct SerialLink {
    path: String,
    baud: u32,
    port: Option<Box<dyn serialport::SerialPort>>,
    last_attempt: Instant,
    reconnects: u64,
}

impl core::fmt::Debug for SerialLink {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SerialLink")
            .field("path", &self.path)
            .field("baud", &self.baud)
            .field("open", &self.port.is_some())
            .field("reconnects", &self.reconnects)
            .finish()
    }
}

fn open_port(path: &str, baud: u32) -> serialport::Result<Box<dyn serialport::SerialPort>> {
    serialport::new(path, baud).timeout(WRITE_TIMEOUT).open()
}

impl SerialLink {
    /// Opens `path` at `baud` bits/s (8N1, no flow control); fails if it cannot be opened now.
    pub fn open(path: &str, baud: u32) -> Result<Self, SinkError> {
        let port = open_port(path, baud).map_err(|source| SinkError::Serial {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self {
            path: path.to_owned(),
            baud,
            port: Some(port),
            last_attempt: Instant::now(),
            reconnects: 0,
        })
    }

    /// True while the port is open.
    pub fn is_open(&self) -> bool {
        self.port.is_some()
    }
}

impl Link for SerialLink {
    fn framing(&self) -> Framing {
        Framing::Stream
    }

    fn send(&mut self, message: &[u8]) -> io::Result<()> {
        if self.port.is_none() {
            if self.last_attempt.elapsed() < REOPEN_INTERVAL {
                return Err(io::Error::new(
                    io::ErrorKind::NotConnected,
                    format!("{} is closed; waiting to reopen", self.path),
                ));
            }
            self.last_attempt = Instant::now();
            let port = open_port(&self.path, self.baud).map_err(io::Error::from)?;
            self.port = Some(port);
            self.reconnects += 1;
        }
        let Some(port) = self.port.as_mut() else {
            return Err(io::Error::from(io::ErrorKind::NotConnected));
        };
        let r = port.write_all(message).and_then(|()| port.flush());
        if let Err(e) = r {
            // A timeout means a slow or absent reader, not a lost device: keep the port (the
            // receiver resynchronises on the next 0x00 / MAVLink start byte). Anything else may
            // mean the device is gone: drop the handle; a later send tries to reopen it.
            if !matches!(
                e.kind(),
                io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
            ) {
                self.port = None;
                self.last_attempt = Instant::now();
            }
            return Err(e);
        }
        Ok(())
    }

    fn take_reconnects(&mut self) -> u64 {
        core::mem::take(&mut self.reconnects)
    }
}

/// Messages captured by a [`MemoryLink`], shared with the test that reads them.
pub type Captured = Arc<Mutex<Vec<Vec<u8>>>>;

/// A link that keeps every message in memory (for tests and dry runs).
#[derive(Debug, Clone)]
pub struct MemoryLink {
    framing: Framing,
    messages: Captured,
}

impl MemoryLink {
    /// A memory link with the given framing and a handle to what it captures.
    pub fn new(framing: Framing) -> (Self, Captured) {
        let messages = Captured::default();
        (
            Self {
                framing,
                messages: Arc::clone(&messages),
            },
            messages,
        )
    }
}

impl Link for MemoryLink {
    fn framing(&self) -> Framing {
        self.framing
    }

    fn send(&mut self, message: &[u8]) -> io::Result<()> {
        self.messages
            .lock()
            .map_err(|_| io::Error::other("capture lock poisoned"))?
            .push(message.to_vec());
        Ok(())
    }
}
