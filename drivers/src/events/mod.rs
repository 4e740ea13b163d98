//! Event recordings: streaming readers (hal `EventSource`) and writers, one module per format.

pub mod text;

use std::fmt;

/// Where in a file a problem was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Location {
    /// 1-based line of a text file.
    Line(u64),
    /// Byte offset into a binary file.
    Byte(u64),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Line(l) => write!(f, "line {l}"),
            Self::Byte(b) => write!(f, "byte offset {b}"),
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
