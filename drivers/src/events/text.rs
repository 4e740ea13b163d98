//! The RPG text event format: one event per line, `t x y p`, t in seconds (decimal), p 1 = ON, 0 = OFF.
//!
//! Lines that are empty or start with `#` are skipped. The reader streams with bounded memory and
//! converts times exactly (see [`crate::timefmt`]).

use std::io::{BufRead, Write};

use posestreamer_hal::{ErrorType, Event, EventSource, Polarity};

use super::{Error, Location};
use crate::timefmt::{format_seconds_us, parse_seconds_us};

/// Streams events from RPG text.
#[derive(Debug)]
pub struct TextEventReader<R> {
    input: R,
    resolution: (u16, u16),
    line: u64,
    buf: String,
    pending: Option<Event>,
    last_t_us: u64,
    deferred_error: Option<Error>,
    finished: bool,
}

impl<R: BufRead> TextEventReader<R> {
    /// A reader of `input` for a sensor of `resolution` (width, height) pixels; events outside it are errors.
    pub fn new(input: R, resolution: (u16, u16)) -> Self {
        Self {
            input,
            resolution,
            line: 0,
            buf: String::new(),
            pending: None,
            last_t_us: 0,
            deferred_error: None,
            finished: false,
        }
    }

    /// Reads the next event from the file; `Ok(None)` at end of file.
    fn next_event(&mut self) -> Result<Option<Event>, Error> {
        loop {
            self.buf.clear();
            self.line += 1;
            let at = Location::Line(self.line);
            let n = self
                .input
                .read_line(&mut self.buf)
                .map_err(|source| Error::Io { at, source })?;
            if n == 0 {
                return Ok(None);
            }
            let l = self.buf.trim();
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let ev = parse_line(l, at, self.resolution)?;
            if ev.t_us < self.last_t_us {
                return Err(Error::OutOfOrder {
                    at,
                    t_us: ev.t_us,
                    prev_us: self.last_t_us,
                });
            }
            self.last_t_us = ev.t_us;
            return Ok(Some(ev));
        }
    }
}

fn parse_line(l: &str, at: Location, (w, h): (u16, u16)) -> Result<Event, Error> {
    let corrupt = |message: String| Error::Corrupt { at, message };
    let mut it = l.split_ascii_whitespace();
    let (Some(t), Some(x), Some(y), Some(p), None) =
        (it.next(), it.next(), it.next(), it.next(), it.next())
    else {
        return Err(corrupt(format!("expected `t x y p`, found {l:?}")));
    };
    let t_us = parse_seconds_us(t).ok_or_else(|| corrupt(format!("bad time {t:?}")))?;
    let x: u64 = x.parse().map_err(|_| corrupt(format!("bad x {x:?}")))?;
    let y: u64 = y.parse().map_err(|_| corrupt(format!("bad y {y:?}")))?;
    let polarity = match p {
        "1" => Polarity::On,
        "0" | "-1" => Polarity::Off,
        _ => return Err(corrupt(format!("bad polarity {p:?} (expected 1 or 0)"))),
    };
    if x >= u64::from(w) || y >= u64::from(h) {
        return Err(Error::OutOfBounds {
            at,
            x,
            y,
            width: w,
            height: h,
        });
    }
    Ok(Event {
        t_us,
        x: x as u16,
        y: y as u16,
        polarity,
    })
}

impl<R: BufRead> ErrorType for TextEventReader<R> {
    type Error = Error;
}

impl<R: BufRead> EventSource for TextEventReader<R> {
    fn resolution(&self) -> (u16, u16) {
        self.resolution
    }

    fn read(&mut self, out: &mut [Event], until_us: u64) -> Result<usize, Error> {
        if let Some(e) = self.deferred_error.take() {
            self.finished = true;
            return Err(e);
        }
        let mut n = 0;
        while n < out.len() && !self.finished {
            let ev = match self.pending.take() {
                Some(ev) => ev,
                None => match self.next_event() {
                    Ok(Some(ev)) => ev,
                    Ok(None) => {
                        self.finished = true;
                        break;
                    }
                    // Hand out the valid events first; the error comes with the next call.
                    Err(e) if n > 0 => {
                        self.deferred_error = Some(e);
                        break;
                    }
                    Err(e) => {
                        self.finished = true;
                        return Err(e);
                    }
                },
            };
            if ev.t_us >= until_us {
                self.pending = Some(ev);
                break;
            }
            out[n] = ev;
            n += 1;
        }
        Ok(n)
    }

    fn is_finished(&self) -> bool {
        self.finished && self.pending.is_none() && self.deferred_error.is_none()
    }
}

/// Writes events as RPG text, exact to the µs.
#[derive(Debug)]
pub struct TextEventWriter<W> {
    out: W,
}

impl<W: Write> TextEventWriter<W> {
    /// A writer onto `out` (wrap files in a `BufWriter`).
    pub const fn new(out: W) -> Self {
        Self { out }
    }

    /// Appends events, one line each.
    pub fn write(&mut self, events: &[Event]) -> std::io::Result<()> {
        for e in events {
            writeln!(
                self.out,
                "{} {} {} {}",
                format_seconds_us(e.t_us),
                e.x,
                e.y,
                u8::from(e.polarity == Polarity::On)
            )?;
        }
        Ok(())
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::events::read_to_end;
    use crate::events::test_support::ev;

    fn read_all(text: &str) -> (Vec<Event>, Option<Error>) {
        read_to_end(&mut TextEventReader::new(text.as_bytes(), (346, 260)), 3)
    }

    #[test]
    fn round_trip_is_exact() {
        let events: Vec<_> = (0..10)
            .map(|i| ev(i * 1234 + 1, i as u16, 2 * i as u16, i % 2 == 0))
            .collect();
        let mut w = TextEventWriter::new(Vec::new());
        w.write(&events).unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        assert!(text.starts_with("0.000001 0 0 1\n0.001235 1 2 0\n"));
        let (back, err) = read_all(&text);
        assert!(err.is_none());
        assert_eq!(back, events);
    }

    #[test]
    fn read_stops_at_the_time_bound() {
        let text = "# comment\n0.001 1 1 1\n0.002 2 2 0\n\n0.003 3 3 1\n";
        let mut r = TextEventReader::new(text.as_bytes(), (10, 10));
        let mut buf = [Event::default(); 8];
        assert_eq!(r.read(&mut buf, 2000).unwrap(), 1);
        assert_eq!(buf[0], ev(1000, 1, 1, true));
        assert_eq!(r.read(&mut buf, 2000).unwrap(), 0);
        assert!(!r.is_finished());
        assert_eq!(r.read(&mut buf, 10_000).unwrap(), 2);
        assert_eq!(&buf[..2], &[ev(2000, 2, 2, false), ev(3000, 3, 3, true)]);
        assert_eq!(r.read(&mut buf, 10_000).unwrap(), 0);
        assert!(r.is_finished());
    }

    #[test]
    fn damage_yields_the_valid_prefix_then_an_error_naming_the_line() {
        let (ok, err) = read_all("0.1 1 1 1\n0.2 2 2 1\n0.3 x 2 1\n0.4 1 1 1\n");
        assert_eq!(ok.len(), 2);
        let msg = err.unwrap().to_string();
        assert!(msg.contains("line 3") && msg.contains("bad x"), "{msg}");

        let (ok, err) = read_all("0.2 1 1 1\n0.1 2 2 1\n");
        assert_eq!(ok.len(), 1);
        assert!(matches!(
            err,
            Some(Error::OutOfOrder {
                at: Location::Line(2),
                ..
            })
        ));

        let (_, err) = read_all("0.2 400 1 1\n");
        assert!(matches!(err, Some(Error::OutOfBounds { x: 400, .. })));

        // A truncated last line is an error, not a silently shortened event.
        let (ok, err) = read_all("0.1 1 1 1\n0.2 2");
        assert_eq!(ok.len(), 1);
        assert!(err.is_some());
    }
}
