//! iniVation AEDAT 4: `#!AER-DAT4.0\r\n`, an `IOHeader` flatbuffer, then packets, then an optional
//! file data table.
//!
//! Layout read here:
//! - the magic (14 bytes), an i32 length, the `IOHeader` flatbuffer (identifier `IOHE`): field 0
//!   `compression` (i32: 0 none, 1 LZ4, 2 LZ4 high, 3 Zstd, 4 Zstd high), field 1 `dataTablePosition`
//!   (i64, −1 when absent), field 2 `infoNode` (an XML string naming the streams, `typeIdentifier`
//!   `EVTS` for events, `sizeX` / `sizeY` in the stream's `info` node);
//! - packets: i32 stream id, i32 size, then `size` bytes: a size-prefixed flatbuffer, compressed as a
//!   whole (LZ4 frame format or a Zstd frame) unless the compression is none. Event packets
//!   (identifier `EVTS`) hold field 0, a vector of 16-byte structs: t i64 µs, x i16, y i16, on bool, 3
//!   bytes of padding;
//! - the file data table at `dataTablePosition` (an index of the packets): not needed to read in order,
//!   so it is not read; reading stops at its position (or at the end of the file when it is absent).
//!
//! The reader delivers the first event stream (or the one chosen with [`Aedat4Reader::with_stream`])
//! and skips the packets of other streams. Time order: within and across packets the events must be in
//! non-decreasing time (dv-processing and faery write them so); an event that goes back in time is an
//! [`Error::OutOfOrder`] naming the packet and the event's index, never reordered silently. Memory is
//! bounded by one packet ([`MAX_PACKET_BYTES`]).

use std::io::{Read, Write};

use posestreamer_hal::{ErrorType, Event, EventSource, Polarity};

use super::evt2::{bad_event, check_event, write_error};
use super::{DecodeStats, Error, Location};

/// The first bytes of every AEDAT 4 file.
pub const MAGIC: &[u8; 14] = b"#!AER-DAT4.0\r\n";
/// Largest packet (compressed or not) accepted, bytes.
pub const MAX_PACKET_BYTES: usize = 64 << 20;
/// Largest `IOHeader` accepted, bytes.
pub const MAX_HEADER_BYTES: usize = 16 << 20;
/// Size of one event struct in an event packet, bytes.
pub const EVENT_BYTES: usize = 16;
/// Events per packet the writer emits.
pub const WRITER_PACKET_EVENTS: usize = 8192;

/// The compression of an AEDAT 4 file's packets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Compression {
    /// Plain flatbuffers.
    #[default]
    None,
    /// LZ4 frame format.
    Lz4,
    /// LZ4 frame format, high-compression encoder.
    Lz4High,
    /// Zstandard frame.
    Zstd,
    /// Zstandard frame, high-compression encoder.
    ZstdHigh,
}

impl Compression {
    /// The `IOHeader` code of the compression, if known.
    pub const fn from_code(code: i32) -> Option<Self> {
        match code {
            0 => Some(Self::None),
            1 => Some(Self::Lz4),
            2 => Some(Self::Lz4High),
            3 => Some(Self::Zstd),
            4 => Some(Self::ZstdHigh),
            _ => None,
        }
    }

    /// The `IOHeader` code.
    pub const fn code(self) -> i32 {
        match self {
            Self::None => 0,
            Self::Lz4 => 1,
            Self::Lz4High => 2,
            Self::Zstd => 3,
            Self::ZstdHigh => 4,
        }
    }

    /// The name used in the XML description (`NONE`, `LZ4`, `LZ4_HIGH`, `ZSTD`, `ZSTD_HIGH`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::None => "NONE",
            Self::Lz4 => "LZ4",
            Self::Lz4High => "LZ4_HIGH",
            Self::Zstd => "ZSTD",
            Self::ZstdHigh => "ZSTD_HIGH",
        }
    }
}

/// One stream named in the file's description.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StreamInfo {
    /// The stream id used in packet headers.
    pub id: i32,
    /// The flatbuffer type (`EVTS` events, `FRME` frames, `IMUS`, `TRIG`, ...).
    pub type_identifier: String,
    /// The stream's output name, e.g. `events`.
    pub name: String,
    /// Sensor size (width, height), pixels, when given.
    pub resolution: Option<(u16, u16)>,
}

/// What the header of an AEDAT 4 file says.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Aedat4Header {
    /// Packet compression.
    pub compression: Compression,
    /// Byte offset of the file data table, if written.
    pub data_table_position: Option<u64>,
    /// The streams described in the XML info node.
    pub streams: Vec<StreamInfo>,
    /// Offset of the first packet, bytes.
    pub len_bytes: u64,
}

fn rd<const N: usize>(b: &[u8], off: usize) -> Option<[u8; N]> {
    b.get(off..off.checked_add(N)?)?.try_into().ok()
}
fn rd_u16(b: &[u8], off: usize) -> Option<u16> {
    rd(b, off).map(u16::from_le_bytes)
}
fn rd_u32(b: &[u8], off: usize) -> Option<u32> {
    rd(b, off).map(u32::from_le_bytes)
}
fn rd_i32(b: &[u8], off: usize) -> Option<i32> {
    rd(b, off).map(i32::from_le_bytes)
}
fn rd_i64(b: &[u8], off: usize) -> Option<i64> {
    rd(b, off).map(i64::from_le_bytes)
}

/// A bounds-checked view of one flatbuffer table.
struct Table<'a> {
    buf: &'a [u8],
    pos: usize,
    vtable: usize,
    vt_len: usize,
}

impl<'a> Table<'a> {
    /// The root table of `buf` (no size prefix) after checking its 4-byte identifier.
    fn root(buf: &'a [u8], ident: &[u8; 4]) -> Result<Self, String> {
        if buf.get(4..8) != Some(ident.as_slice()) {
            return Err(format!(
                "flatbuffer identifier is not {:?}",
                String::from_utf8_lossy(ident)
            ));
        }
        let root = rd_u32(buf, 0).ok_or("flatbuffer too short")? as usize;
        Self::at(buf, root)
    }

    fn at(buf: &'a [u8], pos: usize) -> Result<Self, String> {
        let soff = rd_i32(buf, pos).ok_or("table offset outside the buffer")?;
        let vtable = (pos as i64 - i64::from(soff)) as usize;
        let vt_len = usize::from(rd_u16(buf, vtable).ok_or("vtable outside the buffer")?);
        if vt_len < 4 || vtable.saturating_add(vt_len) > buf.len() {
            return Err("bad vtable".into());
        }
        Ok(Self {
            buf,
            pos,
            vtable,
            vt_len,
        })
    }

    /// Position of field `i`, `None` when absent.
    fn field(&self, i: usize) -> Option<usize> {
        let slot = 4 + 2 * i;
        if slot + 2 > self.vt_len {
            return None;
        }
        let off = rd_u16(self.buf, self.vtable + slot)?;
        (off != 0).then_some(self.pos + usize::from(off))
    }

    /// The (position, length) of the vector (or string) that field `i` points to.
    fn vector(&self, i: usize, elem: usize) -> Result<Option<(usize, usize)>, String> {
        let Some(f) = self.field(i) else {
            return Ok(None);
        };
        let rel = rd_u32(self.buf, f).ok_or("vector offset outside the buffer")? as usize;
        let v = f.checked_add(rel).ok_or("vector offset overflows")?;
        let len = rd_u32(self.buf, v).ok_or("vector length outside the buffer")? as usize;
        let start = v + 4;
        let end = len
            .checked_mul(elem)
            .and_then(|b| b.checked_add(start))
            .ok_or("vector length overflows")?;
        if end > self.buf.len() {
            return Err(format!("vector of {len} elements runs past the buffer"));
        }
        Ok(Some((start, len)))
    }
}

/// Reads exactly `n` bytes into `buf` (cleared first); returns how many came before the end.
fn read_up_to<R: Read>(
    input: &mut R,
    buf: &mut Vec<u8>,
    n: usize,
    at: u64,
) -> Result<usize, Error> {
    buf.clear();
    input
        .take(n as u64)
        .read_to_end(buf)
        .map_err(|source| Error::Io {
            at: Location::Byte(at),
            source,
        })
}

/// Parses the stream list out of the XML info node (a small scanner over `<node>` and `<attr>` tags).
fn parse_info(xml: &str) -> Vec<StreamInfo> {
    fn quoted<'s>(tag: &'s str, name: &str) -> Option<&'s str> {
        let key = format!("{name}=\"");
        let i = tag.find(&key)? + key.len();
        let j = tag[i..].find('"')?;
        Some(&tag[i..i + j])
    }
    let mut streams: Vec<StreamInfo> = Vec::new();
    let mut stack: Vec<String> = Vec::new();
    let mut rest = xml;
    while let Some(i) = rest.find('<') {
        rest = &rest[i + 1..];
        let Some(j) = rest.find('>') else { break };
        let tag = &rest[..j];
        rest = &rest[j + 1..];
        if let Some(t) = tag.strip_prefix("node") {
            if !t.ends_with('/') {
                stack.push(quoted(t, "name").unwrap_or("").to_owned());
            }
        } else if tag.starts_with("/node") {
            stack.pop();
        } else if let Some(t) = tag.strip_prefix("attr") {
            let key = quoted(t, "key").unwrap_or("");
            let value = rest.find('<').map_or("", |k| rest[..k].trim());
            let n = stack.len();
            let (id, in_info) = if n >= 2 && stack[n - 2] == "outInfo" {
                (stack[n - 1].parse::<i32>().ok(), false)
            } else if n >= 3 && stack[n - 3] == "outInfo" && stack[n - 1] == "info" {
                (stack[n - 2].parse::<i32>().ok(), true)
            } else {
                (None, false)
            };
            let Some(id) = id else { continue };
            let s = match streams.iter().position(|s| s.id == id) {
                Some(k) => &mut streams[k],
                None => {
                    streams.push(StreamInfo {
                        id,
                        ..StreamInfo::default()
                    });
                    let last = streams.len() - 1;
                    &mut streams[last]
                }
            };
            match (in_info, key) {
                (false, "typeIdentifier") => s.type_identifier = value.to_owned(),
                (false, "originalOutputName") => s.name = value.to_owned(),
                (true, "sizeX") | (true, "sizeY") => {
                    let v: u16 = value.parse().unwrap_or(0);
                    let (w, h) = s.resolution.unwrap_or((0, 0));
                    s.resolution = Some(if key == "sizeX" { (v, h) } else { (w, v) });
                }
                _ => {}
            }
        }
    }
    for s in &mut streams {
        if matches!(s.resolution, Some((0, _)) | Some((_, 0))) {
            s.resolution = None;
        }
    }
    streams
}

impl Aedat4Header {
    /// Reads the magic and the `IOHeader` from `input`, leaving it at the first packet.
    pub fn read<R: Read>(input: &mut R) -> Result<Self, Error> {
        let mut buf = Vec::new();
        let got = read_up_to(input, &mut buf, MAGIC.len() + 4, 0)?;
        if got < MAGIC.len() || buf[..MAGIC.len()] != MAGIC[..] {
            return Err(Error::Corrupt {
                at: Location::Byte(0),
                message: "not an AEDAT 4 file (no #!AER-DAT4.0 magic)".into(),
            });
        }
        let truncated = |at: u64| Error::Corrupt {
            at: Location::Byte(at),
            message: "truncated header".into(),
        };
        let len = rd_i32(&buf, MAGIC.len()).ok_or_else(|| truncated(got as u64))?;
        let len = usize::try_from(len)
            .ok()
            .filter(|&l| l <= MAX_HEADER_BYTES)
            .ok_or_else(|| Error::Corrupt {
                at: Location::Byte(MAGIC.len() as u64),
                message: format!("header length {len} outside 0..={MAX_HEADER_BYTES}"),
            })?;
        let start = (MAGIC.len() + 4) as u64;
        if read_up_to(input, &mut buf, len, start)? < len {
            return Err(truncated(start + buf.len() as u64));
        }
        let bad = |message: String| Error::Corrupt {
            at: Location::Byte(start),
            message: format!("IOHeader: {message}"),
        };
        // Accept the header with or without a size prefix.
        let fb = if buf.get(4..8) == Some(b"IOHE") {
            &buf[..]
        } else {
            buf.get(4..).unwrap_or(&[])
        };
        let table = Table::root(fb, b"IOHE").map_err(bad)?;
        let code = match table.field(0) {
            Some(f) => rd_i32(fb, f).ok_or_else(|| bad("compression outside the buffer".into()))?,
            None => 0,
        };
        let compression = Compression::from_code(code).ok_or_else(|| Error::Unsupported {
            at: Location::Byte(start),
            message: format!("unknown compression code {code}"),
        })?;
        let position = match table.field(1) {
            Some(f) => rd_i64(fb, f).ok_or_else(|| bad("data table position outside".into()))?,
            None => -1,
        };
        let xml = match table.vector(2, 1).map_err(bad)? {
            Some((s, n)) => String::from_utf8_lossy(&fb[s..s + n]).into_owned(),
            None => String::new(),
        };
        Ok(Self {
            compression,
            data_table_position: u64::try_from(position).ok(),
            streams: parse_info(&xml),
            len_bytes: start + len as u64,
        })
    }
}

/// Streams polarity events from an AEDAT 4 file.
#[derive(Debug)]
pub struct Aedat4Reader<R> {
    input: R,
    header: Aedat4Header,
    stream_id: i32,
    resolution: (u16, u16),
    /// File offset of the next packet header.
    offset: u64,
    /// File offset of the current packet's header.
    packet_offset: u64,
    raw: Vec<u8>,
    packet: Vec<u8>,
    /// First event struct in `packet`, and the count / next index of its events.
    elements: usize,
    count: usize,
    next: usize,
    last_t: u64,
    deferred: Option<Error>,
    finished: bool,
    stats: DecodeStats,
}

impl<R: Read> Aedat4Reader<R> {
    /// Reads the header of `input` and picks its first event stream; the resolution comes from the
    /// stream's description, else from `fallback`, else it is an error.
    pub fn new(input: R, fallback: Option<(u16, u16)>) -> Result<Self, Error> {
        Self::with_stream(input, None, fallback)
    }

    /// As [`Self::new`], reading the event stream with id `stream` (when `Some`).
    pub fn with_stream(
        mut input: R,
        stream: Option<i32>,
        fallback: Option<(u16, u16)>,
    ) -> Result<Self, Error> {
        let header = Aedat4Header::read(&mut input)?;
        let at = Location::Byte(MAGIC.len() as u64);
        let info = header
            .streams
            .iter()
            .find(|s| s.type_identifier == "EVTS" && stream.map_or(true, |id| id == s.id))
            .ok_or_else(|| Error::Unsupported {
                at,
                message: match stream {
                    Some(id) => format!("no event stream with id {id}"),
                    None => "the file describes no event stream (typeIdentifier EVTS)".into(),
                },
            })?;
        let resolution = info
            .resolution
            .or(fallback)
            .ok_or_else(|| Error::Unsupported {
                at,
                message:
                    "the event stream gives no sensor size; pass one (e.g. --resolution 346x260)"
                        .into(),
            })?;
        Ok(Self {
            input,
            stream_id: info.id,
            resolution,
            offset: header.len_bytes,
            packet_offset: header.len_bytes,
            header,
            raw: Vec::new(),
            packet: Vec::new(),
            elements: 0,
            count: 0,
            next: 0,
            last_t: 0,
            deferred: None,
            finished: false,
            stats: DecodeStats::default(),
        })
    }

    /// The file's header.
    pub const fn header(&self) -> &Aedat4Header {
        &self.header
    }

    /// File offset of the next packet header, bytes.
    pub const fn offset(&self) -> u64 {
        self.offset
    }

    /// The id of the stream being read.
    pub const fn stream_id(&self) -> i32 {
        self.stream_id
    }

    /// What was decoded and skipped so far.
    pub const fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Loads the next event packet of our stream; `Ok(false)` at the end of the packets.
    fn next_packet(&mut self) -> Result<bool, Error> {
        loop {
            let at = self.offset;
            if self.header.data_table_position.is_some_and(|p| at >= p) {
                return Ok(false);
            }
            let got = read_up_to(&mut self.input, &mut self.raw, 8, at)?;
            if got == 0 {
                if let Some(p) = self.header.data_table_position {
                    return Err(Error::Corrupt {
                        at: Location::Byte(at),
                        message: format!(
                            "file ends before its data table at byte offset {p} (truncated)"
                        ),
                    });
                }
                return Ok(false);
            }
            let corrupt = |message: String| Error::Corrupt {
                at: Location::Byte(at),
                message,
            };
            if got < 8 {
                return Err(corrupt(format!(
                    "truncated packet header ({got} of 8 bytes)"
                )));
            }
            let id = rd_i32(&self.raw, 0).unwrap_or(-1);
            let size = rd_i32(&self.raw, 4).unwrap_or(-1);
            let size = usize::try_from(size)
                .ok()
                .filter(|&s| s <= MAX_PACKET_BYTES)
                .ok_or_else(|| {
                    corrupt(format!("packet size {size} outside 0..={MAX_PACKET_BYTES}"))
                })?;
            if let Some(p) = self.header.data_table_position {
                if at + 8 + size as u64 > p {
                    return Err(corrupt(format!(
                        "packet of {size} bytes runs into the data table at byte offset {p}"
                    )));
                }
            }
            let got = read_up_to(&mut self.input, &mut self.raw, size, at + 8)?;
            if got < size {
                return Err(corrupt(format!("truncated packet: {got} of {size} bytes")));
            }
            self.packet_offset = at;
            self.offset = at + 8 + size as u64;
            if id != self.stream_id {
                self.stats.skipped += 1;
                continue;
            }
            self.decompress().map_err(corrupt)?;
            let (elements, count) = parse_event_packet(&self.packet).map_err(corrupt)?;
            self.elements = elements;
            self.count = count;
            self.next = 0;
            return Ok(true);
        }
    }

    fn decompress(&mut self) -> Result<(), String> {
        self.packet.clear();
        let limit = MAX_PACKET_BYTES as u64 + 1;
        let result = match self.header.compression {
            Compression::None => {
                std::mem::swap(&mut self.packet, &mut self.raw);
                return Ok(());
            }
            Compression::Lz4 | Compression::Lz4High => {
                lz4_flex::frame::FrameDecoder::new(self.raw.as_slice())
                    .take(limit)
                    .read_to_end(&mut self.packet)
            }
            Compression::Zstd | Compression::ZstdHigh => {
                match ruzstd::decoding::StreamingDecoder::new(self.raw.as_slice()) {
                    Ok(d) => d.take(limit).read_to_end(&mut self.packet),
                    Err(e) => return Err(format!("bad Zstd frame: {e}")),
                }
            }
        };
        result.map_err(|e| {
            format!(
                "{} decompression failed: {e}",
                self.header.compression.name()
            )
        })?;
        if self.packet.len() > MAX_PACKET_BYTES {
            return Err(format!(
                "packet decompresses to more than {MAX_PACKET_BYTES} bytes"
            ));
        }
        Ok(())
    }

    /// Copies events of the current packet before `until_us` into `out`.
    fn decode(&mut self, out: &mut [Event], until_us: u64) -> Result<(usize, bool), Error> {
        let (width, height) = self.resolution;
        let mut n = 0;
        while n < out.len() && self.next < self.count {
            let off = self.elements + self.next * EVENT_BYTES;
            let b = &self.packet[off..off + EVENT_BYTES];
            let t = i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]);
            let x = i16::from_le_bytes([b[8], b[9]]);
            let y = i16::from_le_bytes([b[10], b[11]]);
            let at = Location::PacketEvent {
                packet_offset: self.packet_offset,
                index: self.next as u64,
            };
            let Ok(t) = u64::try_from(t) else {
                return Err(Error::Corrupt {
                    at,
                    message: format!("negative time {t} µs"),
                });
            };
            if t >= until_us {
                return Ok((n, true));
            }
            let (xu, yu) = (x as u16, y as u16);
            if x < 0 || y < 0 || xu >= width || yu >= height || t < self.last_t {
                return Err(bad_event(at, t, self.last_t, xu, yu, self.resolution));
            }
            self.last_t = t;
            out[n] = Event {
                t_us: t,
                x: xu,
                y: yu,
                polarity: Polarity::from_bit(b[12]),
            };
            n += 1;
            self.next += 1;
        }
        Ok((n, false))
    }
}

/// Finds the event structs of a decompressed `EVTS` packet: (offset of the first, count).
fn parse_event_packet(buf: &[u8]) -> Result<(usize, usize), String> {
    // dv writes size-prefixed buffers; accept plain ones too.
    let base = if buf.get(8..12) == Some(b"EVTS") {
        4
    } else {
        0
    };
    let fb = &buf[base..];
    let table = Table::root(fb, b"EVTS")?;
    match table.vector(0, EVENT_BYTES)? {
        Some((start, count)) => Ok((base + start, count)),
        None => Ok((0, 0)),
    }
}

impl<R: Read> ErrorType for Aedat4Reader<R> {
    type Error = Error;
}

impl<R: Read> EventSource for Aedat4Reader<R> {
    fn resolution(&self) -> (u16, u16) {
        self.resolution
    }

    fn read(&mut self, out: &mut [Event], until_us: u64) -> Result<usize, Error> {
        if let Some(e) = self.deferred.take() {
            self.finished = true;
            return Err(e);
        }
        let mut n = 0;
        while !self.finished && n < out.len() {
            let step = if self.next < self.count {
                self.decode(&mut out[n..], until_us)
            } else {
                match self.next_packet() {
                    Ok(true) => continue,
                    Ok(false) => {
                        self.finished = true;
                        break;
                    }
                    Err(e) => Err(e),
                }
            };
            match step {
                Ok((k, reached_until)) => {
                    n += k;
                    self.stats.events += k as u64;
                    if reached_until {
                        break;
                    }
                }
                Err(e) => {
                    self.finished = true;
                    if n > 0 {
                        self.deferred = Some(e);
                        break;
                    }
                    return Err(e);
                }
            }
        }
        Ok(n)
    }

    fn is_finished(&self) -> bool {
        self.finished && self.deferred.is_none()
    }
}

/// Writes polarity events as AEDAT 4: one event stream (id 0), packets of [`WRITER_PACKET_EVENTS`],
/// no file data table (`dataTablePosition` −1, which readers accept: it is an optional index).
#[derive(Debug)]
pub struct Aedat4Writer<W: Write> {
    out: W,
    resolution: (u16, u16),
    compression: Compression,
    pending: Vec<Event>,
    last_t: u64,
    packet: Vec<u8>,
}

impl<W: Write> Aedat4Writer<W> {
    /// Writes the header onto `out` (wrap files in a `BufWriter`) for a sensor of `resolution` pixels.
    pub fn new(
        mut out: W,
        resolution: (u16, u16),
        compression: Compression,
    ) -> Result<Self, Error> {
        let (w, h) = resolution;
        if w == 0 || h == 0 || w > i16::MAX as u16 || h > i16::MAX as u16 {
            return Err(Error::Unsupported {
                at: Location::Byte(0),
                message: format!("a {w}x{h} sensor cannot be written"),
            });
        }
        let name = compression.name();
        let xml = format!(
            "<dv version=\"2.0\">\n    <node name=\"outInfo\" path=\"/mainloop/Recorder/outInfo/\">\n        \
             <node name=\"0\" path=\"/mainloop/Recorder/outInfo/0/\">\n            \
             <attr key=\"compression\" type=\"string\">{name}</attr>\n            \
             <attr key=\"originalOutputName\" type=\"string\">events</attr>\n            \
             <attr key=\"typeIdentifier\" type=\"string\">EVTS</attr>\n            \
             <node name=\"info\" path=\"/mainloop/Recorder/outInfo/0/info/\">\n                \
             <attr key=\"sizeX\" type=\"int\">{w}</attr>\n                \
             <attr key=\"sizeY\" type=\"int\">{h}</attr>\n                \
             <attr key=\"source\" type=\"string\">posestreamer</attr>\n            \
             </node>\n        </node>\n    </node>\n</dv>\n"
        );
        // IOHeader: root offset, "IOHE", vtable at 8, table at 24 (i64 field 8-aligned), string at 44.
        let mut fb = Vec::with_capacity(64 + xml.len());
        fb.extend_from_slice(&24u32.to_le_bytes());
        fb.extend_from_slice(b"IOHE");
        for v in [10u16, 20, 4, 8, 16] {
            fb.extend_from_slice(&v.to_le_bytes());
        }
        fb.resize(24, 0);
        fb.extend_from_slice(&16i32.to_le_bytes()); // table - vtable
        fb.extend_from_slice(&compression.code().to_le_bytes());
        fb.extend_from_slice(&(-1i64).to_le_bytes());
        fb.extend_from_slice(&4u32.to_le_bytes()); // string at 44
        fb.extend_from_slice(&(xml.len() as u32).to_le_bytes());
        fb.extend_from_slice(xml.as_bytes());
        fb.push(0);
        while fb.len() % 4 != 0 {
            fb.push(0);
        }
        out.write_all(MAGIC).map_err(write_error)?;
        out.write_all(&(fb.len() as i32).to_le_bytes())
            .map_err(write_error)?;
        out.write_all(&fb).map_err(write_error)?;
        Ok(Self {
            out,
            resolution,
            compression,
            pending: Vec::with_capacity(WRITER_PACKET_EVENTS),
            last_t: 0,
            packet: Vec::new(),
        })
    }

    /// Appends events, which must be in non-decreasing time order and inside the sensor.
    pub fn write(&mut self, events: &[Event]) -> Result<(), Error> {
        for (i, e) in events.iter().enumerate() {
            check_event(e, i, self.last_t, self.resolution)?;
            if e.t_us > i64::MAX as u64 {
                return Err(Error::Unsupported {
                    at: Location::Index(i as u64),
                    message: format!("time {} µs does not fit an i64", e.t_us),
                });
            }
            self.last_t = e.t_us;
            self.pending.push(*e);
            if self.pending.len() == WRITER_PACKET_EVENTS {
                self.flush_packet()?;
            }
        }
        Ok(())
    }

    fn flush_packet(&mut self) -> Result<(), Error> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let n = self.pending.len();
        // Size prefix, root offset (table at 20), "EVTS", vtable at 12, table, vector at 28.
        let mut fb = Vec::with_capacity(32 + n * EVENT_BYTES);
        let total = 32 + n * EVENT_BYTES;
        fb.extend_from_slice(&((total - 4) as u32).to_le_bytes());
        fb.extend_from_slice(&16u32.to_le_bytes());
        fb.extend_from_slice(b"EVTS");
        for v in [6u16, 8, 4] {
            fb.extend_from_slice(&v.to_le_bytes());
        }
        fb.resize(20, 0);
        fb.extend_from_slice(&8i32.to_le_bytes());
        fb.extend_from_slice(&4u32.to_le_bytes());
        fb.extend_from_slice(&(n as u32).to_le_bytes());
        for e in &self.pending {
            fb.extend_from_slice(&(e.t_us as i64).to_le_bytes());
            fb.extend_from_slice(&(e.x as i16).to_le_bytes());
            fb.extend_from_slice(&(e.y as i16).to_le_bytes());
            fb.extend_from_slice(&[u8::from(e.polarity == Polarity::On), 0, 0, 0]);
        }
        self.pending.clear();
        let data = match self.compression {
            Compression::None => fb,
            Compression::Lz4 | Compression::Lz4High => {
                let mut enc = lz4_flex::frame::FrameEncoder::new(std::mem::take(&mut self.packet));
                enc.write_all(&fb).map_err(write_error)?;
                enc.finish()
                    .map_err(|e| write_error(std::io::Error::other(e)))?
            }
            Compression::Zstd | Compression::ZstdHigh => ruzstd::encoding::compress_to_vec(
                fb.as_slice(),
                ruzstd::encoding::CompressionLevel::Fastest,
            ),
        };
        self.out
            .write_all(&0i32.to_le_bytes())
            .map_err(write_error)?;
        self.out
            .write_all(&(data.len() as i32).to_le_bytes())
            .map_err(write_error)?;
        self.out.write_all(&data).map_err(write_error)?;
        self.packet = data;
        self.packet.clear();
        Ok(())
    }

    /// Writes the last packet, flushes and returns the inner writer.
    pub fn finish(mut self) -> Result<W, Error> {
        self.flush_packet()?;
        self.out.flush().map_err(write_error)?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::events::read_to_end;
    use crate::events::test_support::ev;

    fn sample() -> Vec<Event> {
        (0..20_000u64)
            .map(|i| {
                ev(
                    1_600_000_000_000_000 + i * 3 / 2,
                    (i % 346) as u16,
                    (i % 260) as u16,
                    i % 3 == 0,
                )
            })
            .collect()
    }

    #[test]
    fn writer_round_trips_with_every_compression() {
        let evs = sample();
        for c in [Compression::None, Compression::Lz4, Compression::Zstd] {
            let mut w = Aedat4Writer::new(Vec::new(), (346, 260), c).unwrap();
            w.write(&evs[..100]).unwrap();
            w.write(&evs[100..]).unwrap();
            let bytes = w.finish().unwrap();
            let mut r = Aedat4Reader::new(bytes.as_slice(), None).unwrap();
            assert_eq!(r.header().compression, c);
            assert_eq!(r.resolution(), (346, 260));
            let (back, err) = read_to_end(&mut r, 1000);
            assert!(err.is_none(), "{c:?}: {err:?}");
            assert_eq!(back, evs, "{c:?}");
        }
    }

    #[test]
    fn damage_yields_the_prefix_and_the_packet_offset() {
        let evs = sample();
        let mut w = Aedat4Writer::new(Vec::new(), (346, 260), Compression::Lz4).unwrap();
        w.write(&evs).unwrap();
        let bytes = w.finish().unwrap();
        let (back, err) = read_to_end(
            &mut Aedat4Reader::new(&bytes[..bytes.len() - 10], None).unwrap(),
            999,
        );
        assert_eq!(back, evs[..2 * WRITER_PACKET_EVENTS]);
        let msg = err.unwrap().to_string();
        assert!(
            msg.contains("truncated packet") && msg.contains("byte offset"),
            "{msg}"
        );
    }

    #[test]
    fn out_of_order_across_packets_is_an_error() {
        let mut w = Aedat4Writer::new(Vec::new(), (10, 10), Compression::None).unwrap();
        w.write(&[ev(100, 1, 1, true)]).unwrap();
        w.flush_packet().unwrap();
        w.last_t = 0;
        w.write(&[ev(50, 1, 1, true)]).unwrap();
        let bytes = w.finish().unwrap();
        let (back, err) = read_to_end(&mut Aedat4Reader::new(bytes.as_slice(), None).unwrap(), 8);
        assert_eq!(back.len(), 1);
        assert!(matches!(
            err,
            Some(Error::OutOfOrder {
                at: Location::PacketEvent { index: 0, .. },
                t_us: 50,
                ..
            })
        ));
    }

    #[test]
    fn data_table_position_bounds_the_packets() {
        let evs = sample();
        let mut w = Aedat4Writer::new(Vec::new(), (346, 260), Compression::None).unwrap();
        w.write(&evs[..10]).unwrap();
        let mut bytes = w.finish().unwrap();
        let first_packet = Aedat4Header::read(&mut bytes.as_slice()).unwrap().len_bytes;
        // dataTablePosition is the i64 at byte 50 (magic 14, length 4, table field at 32).
        let set = |b: &mut Vec<u8>, p: u64| b[50..58].copy_from_slice(&p.to_le_bytes());
        let end = bytes.len() as u64;
        set(&mut bytes, end);
        let (back, err) = read_to_end(&mut Aedat4Reader::new(bytes.as_slice(), None).unwrap(), 4);
        assert!(err.is_none());
        assert_eq!(back, evs[..10]);
        set(&mut bytes, first_packet + 20);
        let (back, err) = read_to_end(&mut Aedat4Reader::new(bytes.as_slice(), None).unwrap(), 4);
        assert!(back.is_empty());
        assert!(err
            .unwrap()
            .to_string()
            .contains("runs into the data table"));
        set(&mut bytes, end + 100);
        let (back, err) = read_to_end(&mut Aedat4Reader::new(bytes.as_slice(), None).unwrap(), 4);
        assert_eq!(back.len(), 10);
        assert!(err.unwrap().to_string().contains("before its data table"));
    }

    #[test]
    fn info_xml_streams() {
        let s = parse_info(
            r#"<dv><node name="outInfo" path="x"><node name="2"><attr key="typeIdentifier" type="string">FRME</attr></node><node name="0"><attr key="typeIdentifier" type="string">EVTS</attr><node name="info"><attr key="sizeX" type="int">346</attr><attr key="sizeY" type="int">260</attr></node></node></node></dv>"#,
        );
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].id, 0);
        assert_eq!(s[1].type_identifier, "EVTS");
        assert_eq!(s[1].resolution, Some((346, 260)));
        assert_eq!(super::super::parse_resolution("346x260"), Some((346, 260)));
    }
}
