//! Event recordings: streaming readers (hal `EventSource`) and writers, one module per format.
//!
//! Formats: RPG text ([`text`]), Prophesee RAW EVT 2.0 ([`evt2`]) and EVT 3.0 ([`evt3`]) with their
//! `% ` header ([`raw_header`]), iniVation AEDAT 4 ([`aedat4`]). [`any`] detects the format of a file
//! and opens the right reader or writer.
//!
//! Every reader streams with bounded memory (a [`CHUNK_BYTES`] buffer, or one AEDAT 4 packet), delivers
//! events in non-decreasing time order as the hal contract requires, and on damage hands out every valid
//! event before it, then an error naming the byte offset (or line). An event whose time goes backwards is
//! an error ([`Error::OutOfOrder`]), never silently accepted.

pub mod aedat4;
pub mod any;
pub mod evt2;
pub mod evt3;
pub mod raw_header;
pub mod text;

/// Helpers the readers' unit tests share.
#[cfg(test)]
pub(crate) mod test_support {
    use posestreamer_hal::{Event, Polarity};

    /// An event at `t_us`, pixel (x, y), ON when `on`.
    pub(crate) fn ev(t_us: u64, x: u16, y: u16, on: bool) -> Event {
        Event {
            t_us,
            x,
            y,
            polarity: Polarity::from_bit(u8::from(on)),
        }
    }
}

pub use any::{
    open_event_file, AnyEventReader, AnyEventWriter, EventFormat, OpenOptions, WriteOptions,
};

use posestreamer_hal::{Event, EventSource};
use std::fmt;
use std::io::Read;

/// Reads `source` to its end in reads of `chunk` events (at least 1): every event read, and the
/// error that stopped it early, if any (a damaged recording still yields the events before the
/// damage).
pub fn read_to_end<S: EventSource>(source: &mut S, chunk: usize) -> (Vec<Event>, Option<S::Error>) {
    let mut all = Vec::new();
    let mut buf = vec![Event::default(); chunk.max(1)];
    loop {
        match source.read(&mut buf, u64::MAX) {
            Ok(0) if source.is_finished() => return (all, None),
            Ok(n) => all.extend_from_slice(&buf[..n]),
            Err(e) => return (all, Some(e)),
        }
    }
}

/// Where in a file a problem was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Location {
    /// 1-based line of a text file.
    Line(u64),
    /// Byte offset into a binary file.
    Byte(u64),
    /// The 0-based index of an event in a batch handed to a writer.
    Index(u64),
    /// An event inside a (possibly compressed) AEDAT 4 packet.
    PacketEvent {
        /// Byte offset of the packet header in the file.
        packet_offset: u64,
        /// 0-based index of the event in the packet.
        index: u64,
    },
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Line(l) => write!(f, "line {l}"),
            Self::Byte(b) => write!(f, "byte offset {b}"),
            Self::Index(i) => write!(f, "event {i} of the batch"),
            Self::PacketEvent {
                packet_offset,
                index,
            } => write!(
                f,
                "event {index} of the packet at byte offset {packet_offset}"
            ),
        }
    }
}

/// Why an event recording could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The underlying file failed.
    #[error("i/o error at {at}: {source}")]
    Io {
        /// Where reading stopped.
        at: Location,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The data is malformed.
    #[error("corrupt event data at {at}: {message}")]
    Corrupt {
        /// Where the damage starts.
        at: Location,
        /// What is wrong.
        message: String,
    },
    /// A timestamp goes backwards (the stream would be silently wrong if accepted).
    #[error("event time goes backwards at {at}: {t_us} µs after {prev_us} µs")]
    OutOfOrder {
        /// Where.
        at: Location,
        /// The offending time, µs.
        t_us: u64,
        /// The previous event's time, µs.
        prev_us: u64,
    },
    /// The file is valid but uses a feature this reader does not implement (or needs more information).
    #[error("unsupported event data at {at}: {message}")]
    Unsupported {
        /// Where.
        at: Location,
        /// What is missing.
        message: String,
    },
    /// A pixel lies outside the sensor.
    #[error("event at {at} has pixel ({x}, {y}) outside the {width}x{height} sensor")]
    OutOfBounds {
        /// Where.
        at: Location,
        /// Column.
        x: u64,
        /// Row.
        y: u64,
        /// Sensor width, pixels.
        width: u16,
        /// Sensor height, pixels.
        height: u16,
    },
}

impl posestreamer_hal::Error for Error {
    fn kind(&self) -> posestreamer_hal::ErrorKind {
        match self {
            Self::Io { .. } => posestreamer_hal::ErrorKind::Io,
            _ => posestreamer_hal::ErrorKind::Corrupt,
        }
    }
}

/// Read buffer of the binary readers, bytes (memory stays bounded by it, whatever the file size).
pub const CHUNK_BYTES: usize = 64 * 1024;

/// Counters a binary reader keeps about what it decoded and skipped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// CD (polarity) events delivered.
    pub events: u64,
    /// External trigger words seen (not delivered as events).
    pub triggers: u64,
    /// Words or packets skipped: other streams, OTHERS / CONTINUED words, unknown types.
    pub skipped: u64,
    /// CD events dropped because they came before the first time base (EVT `TIME_HIGH`), as OpenEB does.
    pub before_time_base: u64,
}

/// A bounded byte window over a reader, remembering the file offset of every byte.
#[derive(Debug)]
pub(crate) struct Chunks<R> {
    input: R,
    buf: Box<[u8]>,
    /// Next unread byte in `buf`.
    pub(crate) pos: usize,
    /// End of the valid bytes in `buf`.
    pub(crate) end: usize,
    /// File offset of `buf[0]`.
    base: u64,
    eof: bool,
}

impl<R: Read> Chunks<R> {
    /// A window of [`CHUNK_BYTES`] over `input`, whose first byte is at file offset 0.
    pub(crate) fn new(input: R) -> Self {
        Self {
            input,
            buf: vec![0; CHUNK_BYTES].into_boxed_slice(),
            pos: 0,
            end: 0,
            base: 0,
            eof: false,
        }
    }

    /// File offset of the next unread byte.
    pub(crate) const fn offset(&self) -> u64 {
        self.base + self.pos as u64
    }

    /// The unread bytes in the window.
    pub(crate) fn available(&self) -> &[u8] {
        &self.buf[self.pos..self.end]
    }

    /// Marks `n` bytes as read (`n` at most `available().len()`).
    pub(crate) fn consume(&mut self, n: usize) {
        self.pos = (self.pos + n).min(self.end);
    }

    /// Moves the unread bytes to the front and reads more; `Ok(false)` when the input has ended and
    /// nothing new came (the unread bytes, if any, are then an incomplete tail).
    pub(crate) fn refill(&mut self) -> Result<bool, Error> {
        if self.eof {
            return Ok(false);
        }
        if self.pos > 0 {
            self.buf.copy_within(self.pos..self.end, 0);
            self.base += self.pos as u64;
            self.end -= self.pos;
            self.pos = 0;
        }
        if self.end == self.buf.len() {
            // Full window: the caller must consume before asking for more.
            return Ok(true);
        }
        loop {
            match self.input.read(&mut self.buf[self.end..]) {
                Ok(0) => {
                    self.eof = true;
                    return Ok(false);
                }
                Ok(n) => {
                    self.end += n;
                    return Ok(true);
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(Error::Io {
                        at: Location::Byte(self.base + self.end as u64),
                        source,
                    })
                }
            }
        }
    }
}

/// Splits `"WxH"` (also `"W H"` or `"W,H"`) into a resolution, both at least 1 pixel.
pub fn parse_resolution(s: &str) -> Option<(u16, u16)> {
    let s = s.trim();
    let (w, h) = s.split_once(['x', 'X', ' ', ','])?;
    let w: u16 = w.trim().parse().ok()?;
    let h: u16 = h.trim().parse().ok()?;
    (w > 0 && h > 0).then_some((w, h))
}
