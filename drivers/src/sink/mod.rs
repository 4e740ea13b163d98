//! Pose sinks: UDP and serial links behind a bounded, non-blocking queue, with the output-frame
//! transform and rate limit of the board profile (`DESIGN.md` §4.2, profile `[output]`).
//!
//! Build one from the profile with [`open`]:
//! ```no_run
//! use posestreamer_drivers::frame::CameraToWorld;
//! use posestreamer_drivers::sink::{self, Encoding, SinkAddr, SinkConfig};
//! let config = SinkConfig {
//!     address: SinkAddr::parse("udp://127.0.0.1:14550")?,
//!     encoding: Encoding::Native,
//!     rate_hz: 100.0,
//!     queue_len: 64,
//!     camera_to_world: CameraToWorld::identity(),
//! };
//! let mut sink = sink::open(&config)?;
//! // per step: sink.send_with_latency(&pose, latency_us)?;
//! let stats = sink.close(std::time::Duration::from_millis(500));
//! println!("{stats}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod addr;
pub mod link;
pub mod queue;
pub mod rate;
pub mod recording;

use core::fmt;

pub use addr::{AddrError, SinkAddr};
pub use link::{Framing, Link, MemoryLink, SerialLink, UdpLink};
pub use queue::{QueueConfig, QueuedSink};
pub use rate::RateLimiter;
pub use recording::RecordingSink;

use crate::frame::CameraToWorld;
use crate::wire::mav::MavlinkOptions;
use posestreamer_hal::{ErrorKind, PoseSample};

/// A pose with the latency that goes into the native frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseMessage {
    /// The tracker's pose (object → left camera).
    pub sample: PoseSample,
    /// Time from the newest input the pose used to its hand-off to the sink, µs (the sink adds
    /// the time the pose waits in its queue).
    pub latency_us: u32,
}

/// What became of a submitted pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Submit {
    /// Queued for sending.
    Queued,
    /// Skipped by the rate limit (by design, not a loss).
    RateLimited,
    /// Dropped: the queue was full.
    Dropped,
}

/// How poses are encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// The 64-byte native frame (COBS + 0x00 on serial).
    Native,
    /// MAVLink 2 messages.
    Mavlink(MavlinkOptions),
}

/// Counters of a sink, in poses unless the name says otherwise.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SinkStats {
    /// Poses written to the link in full.
    pub sent: u64,
    /// Poses dropped because the queue was full (lost).
    pub dropped: u64,
    /// Poses skipped by the rate limit (by design, not lost).
    pub rate_limited: u64,
    /// Poses whose write failed (link error or timeout, or the serial port away and not yet
    /// reopened).
    pub errors: u64,
    /// Times a serial port that went away was reopened.
    pub reconnects: u64,
    /// Bytes written.
    pub bytes_sent: u64,
    /// Wire messages written (datagrams or serial frames; MAVLink may write several per pose).
    pub messages_sent: u64,
    /// Lost poses not sent because no enabled MAVLink message can flag a pose as lost.
    pub withheld_lost: u64,
}

impl fmt::Display for SinkStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "sent {} ({} messages, {} B), dropped {} (queue full), rate-limited {}, errors {}, reconnects {}",
            self.sent,
            self.messages_sent,
            self.bytes_sent,
            self.dropped,
            self.rate_limited,
            self.errors,
            self.reconnects
        )?;
        if self.withheld_lost > 0 {
            write!(f, ", lost poses withheld {}", self.withheld_lost)?;
        }
        Ok(())
    }
}

/// Why a sink could not be built or used.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// The address string is malformed.
    #[error(transparent)]
    Addr(#[from] AddrError),
    /// A socket or thread operation failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The serial port could not be opened.
    #[error("serial port {path}: {source}")]
    Serial {
        /// Device path.
        path: String,
        /// The serialport error.
        source: serialport::Error,
    },
    /// The camera-to-world transform is invalid.
    #[error(transparent)]
    Transform(#[from] crate::frame::Error),
    /// A configuration value is out of range.
    #[error("output.{key} = {value}: {reason}")]
    Config {
        /// Profile key under `[output]`.
        key: &'static str,
        /// The value given.
        value: String,
        /// The allowed range or rule.
        reason: &'static str,
    },
    /// The sink's sender thread has stopped.
    #[error("the pose sink is closed")]
    Closed,
}

impl posestreamer_hal::Error for SinkError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Io { .. } | Self::Serial { .. } => ErrorKind::Io,
            Self::Closed => ErrorKind::Disconnected,
            Self::Addr(_) | Self::Transform(_) | Self::Config { .. } => ErrorKind::Other,
        }
    }
}

/// Everything [`open`] needs; the `run` command fills it from the profile's `[output]` table.
#[derive(Clone, Debug, PartialEq)]
pub struct SinkConfig {
    /// `output.address` (or `--output`), parsed.
    pub address: SinkAddr,
    /// `output.encoding` (+ `mavlink_system_id`, `mavlink_component_id`).
    pub encoding: Encoding,
    /// `output.rate_hz`: most poses per second of sensor time, Hz.
    pub rate_hz: f64,
    /// `output.queue_len`: poses queued before drops (≥ 1).
    pub queue_len: usize,
    /// `output.camera_to_world`.
    pub camera_to_world: CameraToWorld,
}

/// Opens the link (resolving the UDP host or opening the serial port now, so a bad address fails
/// at start-up) and starts the queued sink on it.
pub fn open(config: &SinkConfig) -> Result<QueuedSink, SinkError> {
    if config.queue_len == 0 {
        return Err(SinkError::Config {
            key: "queue_len",
            value: "0".into(),
            reason: "must be at least 1",
        });
    }
    let queue = QueueConfig {
        queue_len: config.queue_len,
        rate_hz: config.rate_hz,
        camera_to_world: config.camera_to_world,
    };
    match &config.address {
        SinkAddr::Udp { host, port } => {
            QueuedSink::spawn(UdpLink::connect(host, *port)?, config.encoding, queue)
        }
        SinkAddr::Serial { path, baud } => {
            QueuedSink::spawn(SerialLink::open(path, *baud)?, config.encoding, queue)
        }
    }
}
