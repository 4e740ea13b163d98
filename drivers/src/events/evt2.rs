//! Prophesee RAW EVT 2.0: a `% ` header, then 32-bit little-endian words.
//!
//! Word layout (type in bits 31..28):
//! - `0x0` `CD_OFF` / `0x1` `CD_ON`: bits 27..22 the low 6 bits of the time, 21..11 x, 10..0 y;
//! - `0x8` `EVT_TIME_HIGH`: bits 27..0 the time's bits 33..6;
//! - `0xA` `EXT_TRIGGER` (counted, not delivered); `0xE` OTHERS, `0xF` CONTINUED and unknown types: skipped.
//!
//! Time = `t0 + wraps · 2^34 + TIME_HIGH · 64 + low`. A `TIME_HIGH` that drops by at least half its
//! range (2^27) counts a wrap of the 34-bit time; a smaller drop sets the time back, and an event that
//! would then go backwards is an [`Error::OutOfOrder`]. CD events before the first `TIME_HIGH` have no
//! time base and are dropped (counted in [`DecodeStats::before_time_base`]), as OpenEB does.

use std::io::{Read, Write};

use posestreamer_hal::{ErrorType, Event, EventSource, Polarity};

use super::raw_header::{decodable_as, read_header, RawFormat, RawHeader};
use super::{Chunks, DecodeStats, Error, Location};

/// Bits of the time carried by one CD word.
const LOW_BITS: u32 = 6;
/// Bits of a `TIME_HIGH` payload.
const HIGH_BITS: u32 = 28;
/// A `TIME_HIGH` drop of at least this many units is a wrap of the 34-bit time.
const WRAP_DROP: u32 = 1 << (HIGH_BITS - 1);
/// Most 34-bit time wraps accepted (keeps t0 + wraps · 2^34 far inside `u64`; ~2^18 years).
const MAX_WRAPS: u64 = 1 << 28;
/// Largest x or y a CD word can carry.
pub const MAX_COORD: u16 = (1 << 11) - 1;

/// Why decoding a run of words stopped.
enum Stop {
    /// `out` is full.
    Full,
    /// The next event is at or after `until_us`.
    Until,
    /// The window is used up; refill it.
    NeedData,
    /// The word at the current position is bad.
    Bad(Error),
}

/// Streams CD events from an EVT 2.0 RAW file.
#[derive(Debug)]
pub struct Evt2Reader<R> {
    chunks: Chunks<R>,
    header: RawHeader,
    resolution: (u16, u16),
    /// Raw payload of the last `TIME_HIGH`.
    high_raw: u32,
    /// Time of the current `TIME_HIGH` period, µs (t0 and wraps included).
    high_base: u64,
    wraps: u64,
    have_high: bool,
    last_t: u64,
    deferred: Option<Error>,
    finished: bool,
    stats: DecodeStats,
}

impl<R: Read> Evt2Reader<R> {
    /// Reads the header of `input`; the resolution comes from it, else from `fallback`, else it is an
    /// error ([`Error::Unsupported`]).
    pub fn new(input: R, fallback: Option<(u16, u16)>) -> Result<Self, Error> {
        let mut chunks = Chunks::new(input);
        let header = read_header(&mut chunks)?;
        Self::with_header(chunks, header, fallback)
    }

    pub(crate) fn with_header(
        chunks: Chunks<R>,
        header: RawHeader,
        fallback: Option<(u16, u16)>,
    ) -> Result<Self, Error> {
        let resolution = decodable_as(&header, RawFormat::Evt2, fallback)?;
        Ok(Self {
            chunks,
            high_base: header.t0_us,
            header,
            resolution,
            high_raw: 0,
            wraps: 0,
            have_high: false,
            last_t: 0,
            deferred: None,
            finished: false,
            stats: DecodeStats::default(),
        })
    }

    /// The file's header.
    pub const fn header(&self) -> &RawHeader {
        &self.header
    }

    /// What was decoded and skipped so far.
    pub const fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// File offset of the next word to decode, bytes.
    pub const fn offset(&self) -> u64 {
        self.chunks.offset()
    }

    /// Decodes whole words from the window into `out`.
    fn decode(&mut self, out: &mut [Event], until_us: u64) -> (usize, Stop) {
        let (width, height) = self.resolution;
        let mut high_raw = self.high_raw;
        let mut high_base = self.high_base;
        let mut have_high = self.have_high;
        let mut last_t = self.last_t;
        let mut n = 0;
        let mut used = 0;
        let mut stop = Stop::NeedData;
        let avail = &self.chunks.buf[self.chunks.pos..self.chunks.end];
        for word in avail.chunks_exact(4) {
            let w = u32::from_le_bytes([word[0], word[1], word[2], word[3]]);
            let kind = w >> 28;
            if kind <= 1 {
                let t = high_base + u64::from((w >> 22) & 0x3f);
                let x = ((w >> 11) & 0x7ff) as u16;
                let y = (w & 0x7ff) as u16;
                // One well-predicted branch for the common case; the reasons are sorted out below.
                let ok = have_high
                    & (n < out.len())
                    & (t < until_us)
                    & (t >= last_t)
                    & (x < width)
                    & (y < height);
                if ok {
                    last_t = t;
                    out[n] = Event {
                        t_us: t,
                        x,
                        y,
                        polarity: if kind == 1 {
                            Polarity::On
                        } else {
                            Polarity::Off
                        },
                    };
                    n += 1;
                } else if !have_high {
                    self.stats.before_time_base += 1;
                } else if n == out.len() {
                    stop = Stop::Full;
                    break;
                } else if t >= until_us {
                    stop = Stop::Until;
                    break;
                } else {
                    let at = Location::Byte(self.chunks.offset() + used as u64);
                    stop = Stop::Bad(bad_event(at, t, last_t, x, y, self.resolution));
                    break;
                }
            } else if kind == 0x8 {
                let raw = w & ((1 << HIGH_BITS) - 1);
                if have_high && raw < high_raw && high_raw - raw >= WRAP_DROP {
                    if self.wraps >= MAX_WRAPS {
                        let at = Location::Byte(self.chunks.offset() + used as u64);
                        stop = Stop::Bad(Error::Corrupt {
                            at,
                            message: format!("more than {MAX_WRAPS} time wraps: time overflows"),
                        });
                        break;
                    }
                    self.wraps += 1;
                }
                have_high = true;
                high_raw = raw;
                high_base = self.header.t0_us
                    + (self.wraps << (HIGH_BITS + LOW_BITS))
                    + (u64::from(raw) << LOW_BITS);
            } else if kind == 0xA {
                self.stats.triggers += 1;
            } else {
                self.stats.skipped += 1;
            }
            used += 4;
        }
        self.chunks.consume(used);
        self.high_raw = high_raw;
        self.high_base = high_base;
        self.have_high = have_high;
        self.last_t = last_t;
        self.stats.events += n as u64;
        (n, stop)
    }
}

/// The error for an event that is outside the sensor or goes back in time.
#[cold]
pub(crate) fn bad_event(
    at: Location,
    t_us: u64,
    prev_us: u64,
    x: u16,
    y: u16,
    (width, height): (u16, u16),
) -> Error {
    if x >= width || y >= height {
        Error::OutOfBounds {
            at,
            x: u64::from(x),
            y: u64::from(y),
            width,
            height,
        }
    } else {
        Error::OutOfOrder { at, t_us, prev_us }
    }
}

impl<R: Read> ErrorType for Evt2Reader<R> {
    type Error = Error;
}

impl<R: Read> EventSource for Evt2Reader<R> {
    fn resolution(&self) -> (u16, u16) {
        self.resolution
    }

    fn read(&mut self, out: &mut [Event], until_us: u64) -> Result<usize, Error> {
        if let Some(e) = self.deferred.take() {
            self.finished = true;
            return Err(e);
        }
        let mut n = 0;
        while !self.finished {
            let (k, stop) = self.decode(&mut out[n..], until_us);
            n += k;
            let err = match stop {
                Stop::Full | Stop::Until => break,
                Stop::NeedData => match self.chunks.refill() {
                    Ok(true) => continue,
                    Ok(false) if self.chunks.available().is_empty() => {
                        self.finished = true;
                        break;
                    }
                    Ok(false) => Error::Corrupt {
                        at: Location::Byte(self.chunks.offset()),
                        message: format!(
                            "truncated word: {} of 4 bytes at the end of the file",
                            self.chunks.available().len()
                        ),
                    },
                    Err(e) => e,
                },
                Stop::Bad(e) => e,
            };
            self.finished = true;
            if n > 0 {
                self.deferred = Some(err);
                break;
            }
            return Err(err);
        }
        Ok(n)
    }

    fn is_finished(&self) -> bool {
        self.finished && self.deferred.is_none()
    }
}

/// Writes CD events as EVT 2.0 (header with format and geometry, then words).
#[derive(Debug)]
pub struct Evt2Writer<W: Write> {
    out: W,
    resolution: (u16, u16),
    /// Time offset written as `% t0`, µs.
    t0: Option<u64>,
    /// Absolute `TIME_HIGH` index (time >> 6, t0 removed) last written.
    high: Option<u64>,
    last_t: u64,
    words: Vec<u8>,
}

impl<W: Write> Evt2Writer<W> {
    /// A writer onto `out` (wrap files in a `BufWriter`) for a sensor of `resolution` pixels (at most
    /// 2048 × 2048). The header is written with the first events (it holds `t0`).
    pub fn new(out: W, resolution: (u16, u16)) -> Result<Self, Error> {
        check_resolution(resolution, MAX_COORD)?;
        Ok(Self {
            out,
            resolution,
            t0: None,
            high: None,
            last_t: 0,
            words: Vec::with_capacity(super::CHUNK_BYTES),
        })
    }

    /// Appends events, which must be in non-decreasing time order and inside the sensor.
    pub fn write(&mut self, events: &[Event]) -> Result<(), Error> {
        let Some(first) = events.first() else {
            return Ok(());
        };
        let t0 = match self.t0 {
            Some(t0) => t0,
            None => {
                // Keep the stored times small; readers without `t0` see them modulo 2^34.
                let t0 = first.t_us >> (HIGH_BITS + LOW_BITS) << (HIGH_BITS + LOW_BITS);
                write_raw_header(&mut self.out, "2.0", "EVT2", self.resolution, t0)?;
                self.t0 = Some(t0);
                t0
            }
        };
        for (i, e) in events.iter().enumerate() {
            check_event(e, i, self.last_t, self.resolution)?;
            self.last_t = e.t_us;
            let t = e.t_us - t0;
            let high = t >> LOW_BITS;
            if self.high != Some(high) {
                // A drop of the 28-bit payload by ≥ 2^27 is read as a wrap: step through long gaps.
                if let Some(mut h) = self.high {
                    let step = u64::from(WRAP_DROP / 2);
                    while high - h > step {
                        h += step;
                        self.push(0x8000_0000 | (h as u32 & ((1 << HIGH_BITS) - 1)));
                    }
                }
                self.push(0x8000_0000 | (high as u32 & ((1 << HIGH_BITS) - 1)));
                self.high = Some(high);
            }
            let kind = u32::from(e.polarity == Polarity::On);
            self.push(
                kind << 28 | ((t as u32 & 0x3f) << 22) | (u32::from(e.x) << 11) | u32::from(e.y),
            );
            if self.words.len() >= super::CHUNK_BYTES {
                self.flush_words()?;
            }
        }
        self.flush_words()
    }

    fn push(&mut self, w: u32) {
        self.words.extend_from_slice(&w.to_le_bytes());
    }

    fn flush_words(&mut self) -> Result<(), Error> {
        self.out.write_all(&self.words).map_err(write_error)?;
        self.words.clear();
        Ok(())
    }

    /// Writes the header if no event came, flushes and returns the inner writer.
    pub fn finish(mut self) -> Result<W, Error> {
        if self.t0.is_none() {
            write_raw_header(&mut self.out, "2.0", "EVT2", self.resolution, 0)?;
        }
        self.flush_words()?;
        self.out.flush().map_err(write_error)?;
        Ok(self.out)
    }
}

/// An I/O error while writing (no meaningful input location).
pub(crate) fn write_error(source: std::io::Error) -> Error {
    Error::Io {
        at: Location::Byte(0),
        source,
    }
}

/// Rejects a sensor that a format cannot address.
pub(crate) fn check_resolution((w, h): (u16, u16), max_coord: u16) -> Result<(), Error> {
    if w == 0 || h == 0 || w > max_coord + 1 || h > max_coord + 1 {
        return Err(Error::Unsupported {
            at: Location::Byte(0),
            message: format!(
                "a {w}x{h} sensor cannot be written (at most {0}x{0})",
                max_coord + 1
            ),
        });
    }
    Ok(())
}

/// Rejects an event a writer would store wrongly: outside the sensor or back in time.
pub(crate) fn check_event(
    e: &Event,
    index: usize,
    last_t: u64,
    resolution: (u16, u16),
) -> Result<(), Error> {
    if e.x >= resolution.0 || e.y >= resolution.1 || e.t_us < last_t {
        return Err(bad_event(
            Location::Index(index as u64),
            e.t_us,
            last_t,
            e.x,
            e.y,
            resolution,
        ));
    }
    Ok(())
}

/// Writes the `% ` header of a RAW file (OpenEB keys, faery's `t0` when non-zero, `% end`).
pub(crate) fn write_raw_header<W: Write>(
    out: &mut W,
    evt: &str,
    format: &str,
    (w, h): (u16, u16),
    t0: u64,
) -> Result<(), Error> {
    let mut s =
        format!("% evt {evt}\n% format {format};width={w};height={h}\n% geometry {w}x{h}\n");
    if t0 != 0 {
        s.push_str(&format!("% t0 {t0}\n"));
    }
    s.push_str("% end\n");
    out.write_all(s.as_bytes()).map_err(write_error)
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::events::read_to_end;
    use crate::events::test_support::ev;

    fn file(words: &[u32]) -> Vec<u8> {
        let mut v = b"% evt 2.0\n% geometry 640x480\n".to_vec();
        for w in words {
            v.extend_from_slice(&w.to_le_bytes());
        }
        v
    }

    #[test]
    fn decodes_time_high_and_cd_words() {
        let bytes = file(&[
            0x1000_0000 | (5 << 22) | (3 << 11) | 4, // before any TIME_HIGH: dropped
            0x8000_0002,
            0x1000_0000 | (5 << 22) | (3 << 11) | 4,
            0xA000_0001,
            (63 << 22) | (639 << 11) | 479, // CD_OFF
        ]);
        let mut r = Evt2Reader::new(bytes.as_slice(), None).unwrap();
        let (evs, err) = read_to_end(&mut r, 1);
        assert!(err.is_none());
        assert_eq!(evs, vec![ev(133, 3, 4, true), ev(191, 639, 479, false)]);
        assert_eq!(r.stats().before_time_base, 1);
        assert_eq!(r.stats().triggers, 1);
    }

    #[test]
    fn wraps_and_backwards_time() {
        let top = (1 << 28) - 1;
        let bytes = file(&[0x8000_0000 | top, 1 << 11, 0x8000_0000, 1 << 11]);
        let (evs, err) = read_to_end(&mut Evt2Reader::new(bytes.as_slice(), None).unwrap(), 8);
        assert!(err.is_none());
        assert_eq!(evs[0].t_us, u64::from(top) << 6);
        assert_eq!(evs[1].t_us, 1 << 34);

        let bytes = file(&[0x8000_0010, 1 << 11, 0x8000_000f, 1 << 11]);
        let (evs, err) = read_to_end(&mut Evt2Reader::new(bytes.as_slice(), None).unwrap(), 8);
        assert_eq!(evs.len(), 1);
        assert!(
            matches!(
                err,
                Some(Error::OutOfOrder {
                    at: Location::Byte(41),
                    ..
                })
            ),
            "{err:?}"
        );
    }

    #[test]
    fn damage_names_the_offset() {
        let mut bytes = file(&[0x8000_0001, 2 << 11]);
        bytes.extend_from_slice(&[1, 2]);
        let (evs, err) = read_to_end(&mut Evt2Reader::new(bytes.as_slice(), None).unwrap(), 8);
        assert_eq!(evs.len(), 1);
        assert!(err.unwrap().to_string().contains("byte offset 37"));
        let bytes = file(&[0x8000_0001, 700 << 11]);
        let (_, err) = read_to_end(&mut Evt2Reader::new(bytes.as_slice(), None).unwrap(), 8);
        assert!(matches!(err, Some(Error::OutOfBounds { x: 700, .. })));
    }

    #[test]
    fn until_is_respected_and_resumes() {
        let bytes = file(&[0x8000_0000, (10 << 22) | 1, (20 << 22) | 2, (30 << 22) | 3]);
        let mut r = Evt2Reader::new(bytes.as_slice(), None).unwrap();
        let mut buf = [Event::default(); 8];
        assert_eq!(r.read(&mut buf, 20).unwrap(), 1);
        assert_eq!(r.read(&mut buf, 20).unwrap(), 0);
        assert!(!r.is_finished());
        assert_eq!(r.read(&mut buf, 100).unwrap(), 2);
        assert_eq!(buf[1].t_us, 30);
        assert_eq!(r.read(&mut buf, 100).unwrap(), 0);
        assert!(r.is_finished());
    }

    #[test]
    fn writer_round_trips_with_gaps_and_large_times() {
        let base = 1_700_000_000_000_000;
        let evs = vec![
            ev(base + 5, 1, 2, true),
            ev(base + 5, 3, 2, false),
            ev(base + 70, 639, 479, true),
            ev(base + 3 * (1 << 34) + 7, 0, 0, false),
        ];
        let mut w = Evt2Writer::new(Vec::new(), (640, 480)).unwrap();
        w.write(&evs[..2]).unwrap();
        w.write(&evs[2..]).unwrap();
        let bytes = w.finish().unwrap();
        let (back, err) = read_to_end(&mut Evt2Reader::new(bytes.as_slice(), None).unwrap(), 3);
        assert!(err.is_none());
        assert_eq!(back, evs);
        let mut w = Evt2Writer::new(Vec::new(), (640, 480)).unwrap();
        assert!(w.write(&[ev(5, 1, 1, true), ev(4, 1, 1, true)]).is_err());
    }
}
