//! Opening an event recording of any supported format, detected from its first bytes, and writing one
//! in a format chosen by name or file extension.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read};
use std::path::Path;

use posestreamer_hal::{ErrorType, Event, EventSource};

use super::aedat4::{Aedat4Reader, Aedat4Writer, Compression, MAGIC};
use super::evt2::{Evt2Reader, Evt2Writer};
use super::evt3::{Evt3Reader, Evt3Writer};
use super::raw_header::{read_header, RawFormat};
use super::text::{TextEventReader, TextEventWriter};
use super::{Chunks, DecodeStats, Error, Location};

/// The resolution a text reader uses when none is known: every pixel coordinate up to 65 534 passes.
pub const UNKNOWN_RESOLUTION: (u16, u16) = (u16::MAX, u16::MAX);

/// A supported event file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EventFormat {
    /// RPG text, `t x y p` per line.
    Text,
    /// Prophesee RAW EVT 2.0.
    Evt2,
    /// Prophesee RAW EVT 3.0.
    Evt3,
    /// iniVation AEDAT 4.
    Aedat4,
}

impl EventFormat {
    /// Every format, in the order `--help` lists them.
    pub const ALL: [Self; 4] = [Self::Text, Self::Evt2, Self::Evt3, Self::Aedat4];

    /// The short name used by `--to` (`text`, `evt2`, `evt3`, `aedat4`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Text => "text",
            Self::Evt2 => "evt2",
            Self::Evt3 => "evt3",
            Self::Aedat4 => "aedat4",
        }
    }

    /// A human-readable name.
    pub const fn description(self) -> &'static str {
        match self {
            Self::Text => "RPG text (t x y p)",
            Self::Evt2 => "Prophesee RAW EVT 2.0",
            Self::Evt3 => "Prophesee RAW EVT 3.0",
            Self::Aedat4 => "iniVation AEDAT 4",
        }
    }

    /// The format for a short name (also `txt`, `evt2.0`, `evt3.0`, `aedat`).
    pub fn from_name(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "text" | "txt" | "rpg" => Some(Self::Text),
            "evt2" | "evt2.0" => Some(Self::Evt2),
            "evt3" | "evt3.0" => Some(Self::Evt3),
            "aedat4" | "aedat" => Some(Self::Aedat4),
            _ => None,
        }
    }

    /// The format to write for a file name: `.txt` text, `.raw` EVT 3.0, `.aedat4` AEDAT 4.
    pub fn from_extension(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "txt" => Some(Self::Text),
            "raw" => Some(Self::Evt3),
            "aedat4" | "aedat" => Some(Self::Aedat4),
            _ => None,
        }
    }
}

/// How to open a recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OpenOptions {
    /// Sensor size to use when the file does not state one (text always; RAW files without geometry).
    pub resolution: Option<(u16, u16)>,
}

/// A reader of any supported format.
#[derive(Debug)]
pub enum AnyEventReader {
    /// RPG text.
    Text(TextEventReader<BufReader<File>>),
    /// EVT 2.0.
    Evt2(Evt2Reader<BufReader<File>>),
    /// EVT 3.0.
    Evt3(Evt3Reader<BufReader<File>>),
    /// AEDAT 4.
    Aedat4(Aedat4Reader<BufReader<File>>),
}

/// Opens `path`, detecting its format, with default options.
pub fn open_event_file(path: &Path) -> Result<AnyEventReader, Error> {
    AnyEventReader::open(path, &OpenOptions::default())
}

impl AnyEventReader {
    /// Opens `path`, detecting the format from its first bytes: the AEDAT 4 magic, a RAW `% ` header
    /// (its `evt` / `format` key chooses EVT 2.0 or 3.0), else RPG text.
    pub fn open(path: &Path, options: &OpenOptions) -> Result<Self, Error> {
        let io = |source| Error::Io {
            at: Location::Byte(0),
            source,
        };
        let mut file = BufReader::new(File::open(path).map_err(io)?);
        let mut head = [0u8; 14];
        let mut got = 0;
        while got < head.len() {
            match file.read(&mut head[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io(e)),
            }
        }
        let head = &head[..got];
        let file = BufReader::new(File::open(path).map_err(io)?);
        if head == MAGIC.as_slice() {
            return Ok(Self::Aedat4(Aedat4Reader::new(file, options.resolution)?));
        }
        if head.starts_with(b"#!AER-DAT") {
            return Err(Error::Unsupported {
                at: Location::Byte(0),
                message: format!(
                    "AEDAT version {:?} (only AEDAT 4 is read)",
                    String::from_utf8_lossy(head).trim()
                ),
            });
        }
        let is_raw = head.starts_with(b"% ")
            || path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("raw"));
        if is_raw {
            let mut chunks = Chunks::new(file);
            let header = read_header(&mut chunks)?;
            return match header.format {
                Some(RawFormat::Evt2) => Ok(Self::Evt2(Evt2Reader::with_header(
                    chunks,
                    header,
                    options.resolution,
                )?)),
                Some(RawFormat::Evt3) => Ok(Self::Evt3(Evt3Reader::with_header(
                    chunks,
                    header,
                    options.resolution,
                )?)),
                Some(RawFormat::Evt21) => Err(Error::Unsupported {
                    at: Location::Byte(0),
                    message: "EVT 2.1 is not supported (EVT 2.0 and 3.0 are)".into(),
                }),
                None => Err(Error::Unsupported {
                    at: Location::Byte(0),
                    message: "the RAW header names no encoding (no `% evt` or `% format` line)"
                        .into(),
                }),
            };
        }
        let resolution = options.resolution.unwrap_or(UNKNOWN_RESOLUTION);
        Ok(Self::Text(TextEventReader::new(file, resolution)))
    }

    /// The detected format.
    pub const fn format(&self) -> EventFormat {
        match self {
            Self::Text(_) => EventFormat::Text,
            Self::Evt2(_) => EventFormat::Evt2,
            Self::Evt3(_) => EventFormat::Evt3,
            Self::Aedat4(_) => EventFormat::Aedat4,
        }
    }

    /// False when the file gave no sensor size and none was passed (text without `resolution`).
    pub fn resolution_known(&self) -> bool {
        self.resolution() != UNKNOWN_RESOLUTION
    }

    /// Bytes of the file decoded so far (for progress), when the format tracks it (not text).
    pub const fn position(&self) -> Option<u64> {
        match self {
            Self::Text(_) => None,
            Self::Evt2(r) => Some(r.offset()),
            Self::Evt3(r) => Some(r.offset()),
            Self::Aedat4(r) => Some(r.offset()),
        }
    }

    /// Where the sensor size came from: `header`, `camera plugin` (inferred), `given`, `unknown`.
    pub fn resolution_source(&self) -> &'static str {
        let header = match self {
            Self::Evt2(r) => r.header(),
            Self::Evt3(r) => r.header(),
            Self::Aedat4(_) => return "header",
            Self::Text(_) if self.resolution_known() => return "given",
            Self::Text(_) => return "unknown",
        };
        match (header.resolution, header.resolution_inferred) {
            (None, _) => "given",
            (Some(_), true) => "camera plugin",
            (Some(_), false) => "header",
        }
    }

    /// Decoder counters (zero for text, which has nothing to skip).
    pub const fn stats(&self) -> DecodeStats {
        match self {
            Self::Text(_) => DecodeStats {
                events: 0,
                triggers: 0,
                skipped: 0,
                before_time_base: 0,
            },
            Self::Evt2(r) => r.stats(),
            Self::Evt3(r) => r.stats(),
            Self::Aedat4(r) => r.stats(),
        }
    }
}

impl ErrorType for AnyEventReader {
    type Error = Error;
}

impl EventSource for AnyEventReader {
    fn resolution(&self) -> (u16, u16) {
        match self {
            Self::Text(r) => r.resolution(),
            Self::Evt2(r) => r.resolution(),
            Self::Evt3(r) => r.resolution(),
            Self::Aedat4(r) => r.resolution(),
        }
    }

    fn read(&mut self, out: &mut [Event], until_us: u64) -> Result<usize, Error> {
        match self {
            Self::Text(r) => r.read(out, until_us),
            Self::Evt2(r) => r.read(out, until_us),
            Self::Evt3(r) => r.read(out, until_us),
            Self::Aedat4(r) => r.read(out, until_us),
        }
    }

    fn is_finished(&self) -> bool {
        match self {
            Self::Text(r) => r.is_finished(),
            Self::Evt2(r) => r.is_finished(),
            Self::Evt3(r) => r.is_finished(),
            Self::Aedat4(r) => r.is_finished(),
        }
    }
}

/// How to write a recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WriteOptions {
    /// AEDAT 4 packet compression (ignored by the other formats).
    pub compression: Compression,
}

/// A writer of any writable format.
#[derive(Debug)]
pub enum AnyEventWriter {
    /// RPG text.
    Text(TextEventWriter<BufWriter<File>>),
    /// EVT 2.0.
    Evt2(Evt2Writer<BufWriter<File>>),
    /// EVT 3.0.
    Evt3(Evt3Writer<BufWriter<File>>),
    /// AEDAT 4.
    Aedat4(Aedat4Writer<BufWriter<File>>),
}

fn io_error(source: std::io::Error) -> Error {
    Error::Io {
        at: Location::Byte(0),
        source,
    }
}

impl AnyEventWriter {
    /// Creates `path` as a `format` recording of a `resolution` sensor.
    pub fn create(
        path: &Path,
        format: EventFormat,
        resolution: (u16, u16),
        options: &WriteOptions,
    ) -> Result<Self, Error> {
        let out = BufWriter::with_capacity(1 << 16, File::create(path).map_err(io_error)?);
        Ok(match format {
            EventFormat::Text => Self::Text(TextEventWriter::new(out)),
            EventFormat::Evt2 => Self::Evt2(Evt2Writer::new(out, resolution)?),
            EventFormat::Evt3 => Self::Evt3(Evt3Writer::new(out, resolution)?),
            EventFormat::Aedat4 => {
                Self::Aedat4(Aedat4Writer::new(out, resolution, options.compression)?)
            }
        })
    }

    /// Appends events (non-decreasing time, inside the sensor).
    pub fn write(&mut self, events: &[Event]) -> Result<(), Error> {
        match self {
            Self::Text(w) => w.write(events).map_err(io_error),
            Self::Evt2(w) => w.write(events),
            Self::Evt3(w) => w.write(events),
            Self::Aedat4(w) => w.write(events),
        }
    }

    /// Flushes everything to the file.
    pub fn finish(self) -> Result<(), Error> {
        match self {
            Self::Text(w) => w.finish().map(drop).map_err(io_error),
            Self::Evt2(w) => w.finish().map(drop),
            Self::Evt3(w) => w.finish().map(drop),
            Self::Aedat4(w) => w.finish().map(drop),
        }
    }
}
