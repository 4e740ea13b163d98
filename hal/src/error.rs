//! The error pattern shared by every fallible hal trait (after embedded-hal).

use core::fmt;

/// What kind of failure a driver reports, so generic code can react without knowing the driver.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The underlying device, file or socket failed (I/O error, device unplugged).
    Io,
    /// The data read is malformed: a corrupt or truncated recording, a bad frame.
    Corrupt,
    /// A caller-supplied buffer is too small for the data to be delivered.
    BufferTooSmall,
    /// The peer or device is gone; a later call may succeed after it reconnects.
    Disconnected,
    /// The sink is full and the item was dropped (never blocks instead).
    WouldBlock,
    /// Anything else.
    Other,
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            Self::Io => "i/o failure",
            Self::Corrupt => "corrupt data",
            Self::BufferTooSmall => "buffer too small",
            Self::Disconnected => "disconnected",
            Self::WouldBlock => "would block",
            Self::Other => "other error",
        };
        f.write_str(s)
    }
}

/// A driver error: any type that can say what kind of failure it is, and say it to a user (`Display`:
/// what was wrong and where, without the type's internals).
pub trait Error: fmt::Debug + fmt::Display {
    /// The generic kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for core::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

/// Declares the error type of a driver; every fallible hal trait builds on it.
pub trait ErrorType {
    /// The driver's own error type.
    type Error: Error;
}

impl<T: ErrorType + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}
