//! Prophesee RAW EVT 3.0: a `% ` header, then 16-bit little-endian words that update a decoder state.
//!
//! Word layout (type in bits 15..12):
//! - `0x0` `EVT_ADDR_Y`: bits 10..0 the row (bit 11, the system type, is ignored);
//! - `0x2` `EVT_ADDR_X`: one event at column bits 10..0, polarity bit 11, the current row and time;
//! - `0x3` `VECT_BASE_X`: base column bits 10..0 and polarity bit 11 of the next vectors;
//! - `0x4` `VECT_12` / `0x5` `VECT_8`: a mask of 12 / 8 columns from the base (bit i = column base + i),
//!   after which the base advances by 12 / 8;
//! - `0x6` `EVT_TIME_LOW`: the time's bits 11..0; `0x8` `EVT_TIME_HIGH`: its bits 23..12 (the low part
//!   resets to 0, as in OpenEB, so writers emit `TIME_LOW` after every `TIME_HIGH` change);
//! - `0xA` `EXT_TRIGGER` (counted, not delivered); `0xE` OTHERS, `0x7` / `0xF` CONTINUED and unknown
//!   types: skipped.
//!
//! The 24-bit time wraps every 16.78 s: as OpenEB, a wrap is counted when `TIME_HIGH` drops by at least
//! 2048 (half its range), so a recording whose writer emits `TIME_HIGH` through a long gap without
//! events keeps the right time. A smaller drop sets the time back, and an event that then goes
//! backwards is an [`Error::OutOfOrder`]. Events before the first `TIME_HIGH` are dropped (no time base).

use std::io::{Read, Write};

use posestreamer_hal::{ErrorType, Event, EventSource, Polarity};

use super::evt2::{bad_event, check_event, check_resolution, write_error, write_raw_header};
use super::raw_header::{decodable_as, read_header, RawFormat, RawHeader};
use super::{Chunks, DecodeStats, Error, Location};

/// Bits of `TIME_LOW` (and of `TIME_HIGH`).
const HALF_BITS: u32 = 12;
/// Mask of a 12-bit payload.
const MASK12: u16 = 0xfff;
/// A `TIME_HIGH` drop of at least this is a wrap of the 24-bit time (OpenEB's rule).
pub const WRAP_DROP: u16 = 1 << (HALF_BITS - 1);
/// Most 24-bit time wraps accepted (keeps t0 + wraps · 2^24 far inside `u64`; ~2^22 years).
const MAX_WRAPS: u64 = 1 << 38;
/// Largest x or y a word can carry.
pub const MAX_COORD: u16 = (1 << 11) - 1;

/// Why decoding a run of words stopped.
enum Stop {
    Full,
    Until,
    NeedData,
    Bad(Error),
}

/// The decoder state carried from word to word.
#[derive(Clone, Copy, Debug, Default)]
struct State {
    y: u16,
    base_x: u32,
    vect_on: bool,
    high_raw: u16,
    /// t0 + wraps · 2^24 + high · 2^12, µs.
    high_base: u64,
    /// Current event time, µs.
    t: u64,
    wraps: u64,
    have_high: bool,
    last_t: u64,
}

/// Streams CD events from an EVT 3.0 RAW file.
#[derive(Debug)]
pub struct Evt3Reader<R> {
    chunks: Chunks<R>,
    header: RawHeader,
    resolution: (u16, u16),
    s: State,
    /// Events of a vector word that did not fit into the caller's buffer (all at one time).
    spill: [Event; 12],
    spill_pos: usize,
    spill_len: usize,
    deferred: Option<Error>,
    finished: bool,
    stats: DecodeStats,
}

impl<R: Read> Evt3Reader<R> {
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
        let resolution = decodable_as(&header, RawFormat::Evt3, fallback)?;
        let s = State {
            high_base: header.t0_us,
            t: header.t0_us,
            ..State::default()
        };
        Ok(Self {
            chunks,
            header,
            resolution,
            s,
            spill: [Event::default(); 12],
            spill_pos: 0,
            spill_len: 0,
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

    /// Hands out spilled vector events before `until_us`.
    fn drain_spill(&mut self, out: &mut [Event], until_us: u64) -> usize {
        let mut n = 0;
        while self.spill_pos < self.spill_len && n < out.len() {
            let e = self.spill[self.spill_pos];
            if e.t_us >= until_us {
                break;
            }
            out[n] = e;
            n += 1;
            self.spill_pos += 1;
        }
        n
    }

    /// Decodes whole words from the window into `out`.
    fn decode(&mut self, out: &mut [Event], until_us: u64) -> (usize, Stop) {
        let (width, height) = self.resolution;
        let t0 = self.header.t0_us;
        let mut s = self.s;
        let mut n = 0;
        let mut used = 0;
        let mut stop = Stop::NeedData;
        let avail = &self.chunks.buf[self.chunks.pos..self.chunks.end];
        // Whether an event at the current time and row may be emitted (recomputed when they change;
        // emitting keeps it true, since it sets `last_t` to the current time).
        let time_ok = |s: &State| s.have_high & (s.t < until_us) & (s.t >= s.last_t);
        let mut t_ok = time_ok(&s);
        let mut y_ok = s.y < height;
        for word in avail.chunks_exact(2) {
            let w = u16::from_le_bytes([word[0], word[1]]);
            match w >> 12 {
                0x0 => {
                    s.y = w & 0x7ff;
                    y_ok = s.y < height;
                }
                0x2 => {
                    let x = w & 0x7ff;
                    // One well-predicted branch for the common case; the reasons are sorted out below.
                    let ok = t_ok & y_ok & (n < out.len()) & (x < width);
                    if ok {
                        s.last_t = s.t;
                        out[n] = Event {
                            t_us: s.t,
                            x,
                            y: s.y,
                            polarity: Polarity::from_bit((w >> 11) as u8 & 1),
                        };
                        n += 1;
                    } else if !s.have_high {
                        self.stats.before_time_base += 1;
                    } else if n == out.len() {
                        stop = Stop::Full;
                        break;
                    } else if s.t >= until_us {
                        stop = Stop::Until;
                        break;
                    } else {
                        let at = Location::Byte(self.chunks.offset() + used as u64);
                        stop = Stop::Bad(bad_event(at, s.t, s.last_t, x, s.y, self.resolution));
                        break;
                    }
                }
                0x3 => {
                    s.base_x = u32::from(w & 0x7ff);
                    s.vect_on = w & 0x800 != 0;
                }
                kind @ (0x4 | 0x5) => {
                    let (mut mask, step) = if kind == 0x4 {
                        (u32::from(w & MASK12), 12)
                    } else {
                        (u32::from(w & 0xff), 8)
                    };
                    if mask != 0 {
                        if !s.have_high {
                            self.stats.before_time_base += u64::from(mask.count_ones());
                        } else {
                            if n == out.len() {
                                stop = Stop::Full;
                                break;
                            }
                            if s.t >= until_us {
                                stop = Stop::Until;
                                break;
                            }
                            let top = s.base_x + 31 - mask.leading_zeros();
                            if top >= u32::from(width) || s.y >= height || s.t < s.last_t {
                                let at = Location::Byte(self.chunks.offset() + used as u64);
                                let x = top.min(u32::from(u16::MAX)) as u16;
                                stop = Stop::Bad(bad_event(
                                    at,
                                    s.t,
                                    s.last_t,
                                    x,
                                    s.y,
                                    self.resolution,
                                ));
                                break;
                            }
                            s.last_t = s.t;
                            let polarity = if s.vect_on {
                                Polarity::On
                            } else {
                                Polarity::Off
                            };
                            while mask != 0 {
                                let i = mask.trailing_zeros();
                                mask &= mask - 1;
                                let e = Event {
                                    t_us: s.t,
                                    x: (s.base_x + i) as u16,
                                    y: s.y,
                                    polarity,
                                };
                                if n < out.len() {
                                    out[n] = e;
                                    n += 1;
                                } else {
                                    self.spill[self.spill_len] = e;
                                    self.spill_len += 1;
                                    self.stats.events += 1;
                                }
                            }
                        }
                    }
                    // Capped: a run of vectors without a new base cannot overflow the column.
                    s.base_x = (s.base_x + step).min(u32::from(u16::MAX));
                    if self.spill_len > 0 {
                        used += 2;
                        stop = Stop::Full;
                        break;
                    }
                }
                0x6 => {
                    s.t = s.high_base + u64::from(w & MASK12);
                    t_ok = time_ok(&s);
                }
                0x8 => {
                    let raw = w & MASK12;
                    if s.have_high && raw < s.high_raw && s.high_raw - raw >= WRAP_DROP {
                        if s.wraps >= MAX_WRAPS {
                            let at = Location::Byte(self.chunks.offset() + used as u64);
                            stop = Stop::Bad(Error::Corrupt {
                                at,
                                message: format!(
                                    "more than {MAX_WRAPS} time wraps: time overflows"
                                ),
                            });
                            break;
                        }
                        s.wraps += 1;
                    }
                    s.have_high = true;
                    s.high_raw = raw;
                    s.high_base = t0 + (s.wraps << (2 * HALF_BITS)) + (u64::from(raw) << HALF_BITS);
                    s.t = s.high_base;
                    t_ok = time_ok(&s);
                }
                0xA => self.stats.triggers += 1,
                _ => self.stats.skipped += 1,
            }
            used += 2;
        }
        self.chunks.consume(used);
        self.s = s;
        self.stats.events += n as u64;
        (n, stop)
    }
}

impl<R: Read> ErrorType for Evt3Reader<R> {
    type Error = Error;
}

impl<R: Read> EventSource for Evt3Reader<R> {
    fn resolution(&self) -> (u16, u16) {
        self.resolution
    }

    fn read(&mut self, out: &mut [Event], until_us: u64) -> Result<usize, Error> {
        let mut n = self.drain_spill(out, until_us);
        if self.spill_pos < self.spill_len {
            return Ok(n);
        }
        self.spill_pos = 0;
        self.spill_len = 0;
        if let Some(e) = self.deferred.take() {
            self.finished = true;
            if n > 0 {
                self.deferred = Some(e);
                return Ok(n);
            }
            return Err(e);
        }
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
                        message: "truncated word: 1 of 2 bytes at the end of the file".into(),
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
        self.finished && self.deferred.is_none() && self.spill_pos >= self.spill_len
    }
}

/// Writes CD events as EVT 3.0, vectorising runs of events that share time, row and polarity.
///
/// Every `TIME_HIGH` change is followed by a `TIME_LOW`; through a gap without events a `TIME_HIGH`
/// is written at least every 1024 steps (4.1 ms · 1024), so readers that count a wrap on a drop of
/// ≥ 2048 (OpenEB, ours) keep the time across any gap.
#[derive(Debug)]
pub struct Evt3Writer<W: Write> {
    out: W,
    resolution: (u16, u16),
    t0: Option<u64>,
    /// Absolute `TIME_HIGH` index (time >> 12, t0 removed) last written.
    high: Option<u64>,
    low: Option<u16>,
    y: Option<u16>,
    last_t: u64,
    words: Vec<u8>,
}

/// Longest step between two `TIME_HIGH` words the writer emits, in `TIME_HIGH` units.
const HIGH_STEP: u64 = 1024;

impl<W: Write> Evt3Writer<W> {
    /// A writer onto `out` (wrap files in a `BufWriter`) for a sensor of `resolution` pixels (at most
    /// 2048 × 2048). The header is written with the first events (it holds `t0`).
    pub fn new(out: W, resolution: (u16, u16)) -> Result<Self, Error> {
        check_resolution(resolution, MAX_COORD)?;
        Ok(Self {
            out,
            resolution,
            t0: None,
            high: None,
            low: None,
            y: None,
            last_t: 0,
            words: Vec::with_capacity(super::CHUNK_BYTES),
        })
    }

    fn push(&mut self, w: u16) {
        self.words.extend_from_slice(&w.to_le_bytes());
    }

    /// Appends events, which must be in non-decreasing time order and inside the sensor. Their order
    /// is kept exactly: only runs already in increasing column order become vectors.
    pub fn write(&mut self, events: &[Event]) -> Result<(), Error> {
        let Some(first) = events.first() else {
            return Ok(());
        };
        let t0 = match self.t0 {
            Some(t0) => t0,
            None => {
                // Readers without `t0` (OpenEB) see the times modulo 2^24, as a camera writes them.
                let t0 = first.t_us >> 24 << 24;
                write_raw_header(&mut self.out, "3.0", "EVT3", self.resolution, t0)?;
                self.t0 = Some(t0);
                t0
            }
        };
        for (i, e) in events.iter().enumerate() {
            check_event(e, i, self.last_t, self.resolution)?;
        }
        let mut i = 0;
        while i < events.len() {
            let e = events[i];
            // The run of events sharing time, row and polarity with strictly increasing columns.
            let mut j = i + 1;
            while j < events.len() {
                let f = events[j];
                if f.t_us != e.t_us
                    || f.y != e.y
                    || f.polarity != e.polarity
                    || f.x <= events[j - 1].x
                {
                    break;
                }
                j += 1;
            }
            self.set_time(e.t_us - t0);
            if self.y != Some(e.y) {
                self.push(e.y);
                self.y = Some(e.y);
            }
            let pol = u16::from(e.polarity == Polarity::On) << 11;
            if j - i < 3 {
                for f in &events[i..j] {
                    self.push(0x2000 | pol | f.x);
                }
            } else {
                self.write_vectors(&events[i..j], pol);
            }
            self.last_t = events[j - 1].t_us;
            i = j;
            if self.words.len() >= super::CHUNK_BYTES {
                self.flush_words()?;
            }
        }
        self.flush_words()
    }

    /// Writes `TIME_HIGH` (through gaps) and `TIME_LOW` words for time `t` (t0 removed), µs.
    fn set_time(&mut self, t: u64) {
        let high = t >> HALF_BITS;
        let low = (t & u64::from(MASK12)) as u16;
        if self.high != Some(high) {
            if let Some(mut h) = self.high {
                while high - h > HIGH_STEP {
                    h += HIGH_STEP;
                    self.push(0x8000 | (h as u16 & MASK12));
                }
            }
            self.push(0x8000 | (high as u16 & MASK12));
            self.high = Some(high);
            self.low = None;
        }
        if self.low != Some(low) {
            self.push(0x6000 | low);
            self.low = Some(low);
        }
    }

    /// Writes a run (same time, row, polarity, increasing columns) as `VECT_BASE_X` + `VECT_12` masks.
    fn write_vectors(&mut self, run: &[Event], pol: u16) {
        let mut k = 0;
        while k < run.len() {
            let base = run[k].x;
            self.push(0x3000 | pol | base);
            let mut window = base;
            loop {
                let mut mask = 0u16;
                while k < run.len() && run[k].x < window + 12 {
                    mask |= 1 << (run[k].x - window);
                    k += 1;
                }
                self.push(0x4000 | mask);
                window += 12;
                // A new base when the next event is beyond the next window.
                if k >= run.len() || run[k].x >= window + 12 {
                    break;
                }
            }
        }
    }

    fn flush_words(&mut self) -> Result<(), Error> {
        self.out.write_all(&self.words).map_err(write_error)?;
        self.words.clear();
        Ok(())
    }

    /// Writes the header if no event came, flushes and returns the inner writer.
    pub fn finish(mut self) -> Result<W, Error> {
        if self.t0.is_none() {
            write_raw_header(&mut self.out, "3.0", "EVT3", self.resolution, 0)?;
        }
        self.flush_words()?;
        self.out.flush().map_err(write_error)?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::events::read_to_end;
    use crate::events::test_support::ev;

    fn file(words: &[u16]) -> Vec<u8> {
        let mut v = b"% evt 3.0\n% geometry 640x480\n".to_vec();
        for w in words {
            v.extend_from_slice(&w.to_le_bytes());
        }
        v
    }

    #[test]
    fn decodes_addresses_vectors_and_time() {
        let bytes = file(&[
            0x2805, // before TIME_HIGH: dropped
            0x8001, 0x6010, 0x0007, 0x2805, // (4096 + 16, 5, 7, on)
            0x3010, 0x4801, 0x5003, // base 16 off: x 16, 27; then 28, 29
            0xA001, 0xE123, 0xF456,
        ]);
        let expect = vec![
            ev(4112, 5, 7, true),
            ev(4112, 16, 7, false),
            ev(4112, 27, 7, false),
            ev(4112, 28, 7, false),
            ev(4112, 29, 7, false),
        ];
        for chunk in [1, 2, 3, 64] {
            let mut r = Evt3Reader::new(bytes.as_slice(), None).unwrap();
            let (evs, err) = read_to_end(&mut r, chunk);
            assert!(err.is_none(), "{err:?}");
            assert_eq!(evs, expect, "chunk {chunk}");
            assert_eq!(r.stats().before_time_base, 1);
            assert_eq!(r.stats().triggers, 1);
        }
    }

    #[test]
    fn wrap_after_a_long_gap() {
        // Gap of ~20 s with a `TIME_HIGH` every 1024 steps: 0 → 1024 → 2048 → 3072 → 0 (wrap) → 786.
        let bytes = file(&[
            0x8000, 0x6005, 0x0001, 0x2001, 0x8400, 0x8800, 0x8c00, 0x8000, 0x8312, 0x6d00, 0x2002,
        ]);
        let (evs, err) = read_to_end(&mut Evt3Reader::new(bytes.as_slice(), None).unwrap(), 4);
        assert!(err.is_none());
        assert_eq!(evs, vec![ev(5, 1, 1, false), ev(20_000_000, 2, 1, false)]);
        // A small drop is not a wrap: the next event goes back in time, an error at its offset.
        let bytes = file(&[0x8010, 0x2001, 0x800f, 0x2001]);
        let (evs, err) = read_to_end(&mut Evt3Reader::new(bytes.as_slice(), None).unwrap(), 4);
        assert_eq!(evs.len(), 1);
        assert!(
            matches!(
                err,
                Some(Error::OutOfOrder {
                    at: Location::Byte(35),
                    ..
                })
            ),
            "{err:?}"
        );
    }

    #[test]
    fn vector_outside_the_sensor_is_an_error() {
        let bytes = file(&[0x8000, 0x3270, 0x4fff]); // base 624 + 11 = 635 fine, then 636..647 not
        let mut words = bytes.clone();
        words.extend_from_slice(&0x4fffu16.to_le_bytes());
        let (evs, err) = read_to_end(&mut Evt3Reader::new(words.as_slice(), None).unwrap(), 64);
        assert_eq!(evs.len(), 12);
        assert!(
            matches!(err, Some(Error::OutOfBounds { x: 647, .. })),
            "{err:?}"
        );
    }

    #[test]
    fn writer_round_trips_exactly() {
        let mut evs = vec![ev(3, 5, 5, true), ev(3, 4, 5, true)];
        evs.extend((0..40).map(|i| ev(4100, 100 + i * 2, 9, false)));
        evs.push(ev(4100, 2, 9, false));
        evs.push(ev(60_000_000, 639, 479, true));
        evs.push(ev(60_000_000, 639, 479, true));
        let mut w = Evt3Writer::new(Vec::new(), (640, 480)).unwrap();
        w.write(&evs[..10]).unwrap();
        w.write(&evs[10..]).unwrap();
        let bytes = w.finish().unwrap();
        for chunk in [1, 5, 1000] {
            let (back, err) =
                read_to_end(&mut Evt3Reader::new(bytes.as_slice(), None).unwrap(), chunk);
            assert!(err.is_none());
            assert_eq!(back, evs);
        }
        // The header keeps a large absolute time exactly.
        let big = vec![ev(1_700_000_000_123_456, 1, 1, true)];
        let mut w = Evt3Writer::new(Vec::new(), (640, 480)).unwrap();
        w.write(&big).unwrap();
        let bytes = w.finish().unwrap();
        let (back, _) = read_to_end(&mut Evt3Reader::new(bytes.as_slice(), None).unwrap(), 2);
        assert_eq!(back, big);
    }

    #[test]
    fn until_splits_and_resumes_inside_spilled_vectors() {
        let bytes = file(&[0x8000, 0x6001, 0x3000, 0x4fff, 0x6002, 0x2001]);
        let mut r = Evt3Reader::new(bytes.as_slice(), None).unwrap();
        let mut buf = [Event::default(); 5];
        assert_eq!(r.read(&mut buf, 2).unwrap(), 5);
        assert_eq!(r.read(&mut buf, 2).unwrap(), 5);
        assert_eq!(r.read(&mut buf, 2).unwrap(), 2);
        assert_eq!(r.read(&mut buf, 2).unwrap(), 0);
        assert!(!r.is_finished());
        assert_eq!(r.read(&mut buf, 3).unwrap(), 1);
        assert_eq!(buf[0], ev(2, 1, 0, false));
        assert_eq!(r.read(&mut buf, 3).unwrap(), 0);
        assert!(r.is_finished());
    }
}
