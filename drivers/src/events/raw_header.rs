//! The text header of a Prophesee RAW file: lines `% key value` before the binary event words.
//!
//! Recognised keys: `evt` (`2.0`, `2.1`, `3.0`), `format` (`EVT3;width=1280;height=720`), `geometry`
//! (`1280x720`), `Width` / `Height` (older files), `t0` (faery's time offset, µs, added to every event),
//! `plugin_name` / `sensor_generation` (used to infer the geometry when no key gives it). A line `% end`
//! ends the header; so does the first line that does not start with `% ` (or is not exactly `%`).

use std::io::Read;

use super::{parse_resolution, Chunks, Error, Location};

/// Longest header line accepted, bytes.
pub const MAX_LINE_BYTES: usize = 4096;
/// Largest `t0` accepted, µs (about 36 000 years; keeps every time sum far from `u64` overflow).
pub const MAX_T0_US: u64 = 1 << 60;

/// The event encoding named by a RAW header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RawFormat {
    /// EVT 2.0: 32-bit words.
    Evt2,
    /// EVT 2.1: 64-bit vectorised words (not decoded by this crate).
    Evt21,
    /// EVT 3.0: 16-bit vectorised words.
    Evt3,
}

impl RawFormat {
    /// The format for an `evt` value (`2.0`) or a `format` name (`EVT3`), if known.
    pub fn from_name(s: &str) -> Option<Self> {
        match s.trim().to_ascii_uppercase().as_str() {
            "2.0" | "2" | "EVT2" | "EVT2.0" | "EVT20" => Some(Self::Evt2),
            "2.1" | "EVT21" | "EVT2.1" => Some(Self::Evt21),
            "3.0" | "3" | "EVT3" | "EVT3.0" | "EVT30" => Some(Self::Evt3),
            _ => None,
        }
    }
}

/// A parsed RAW header.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RawHeader {
    /// The encoding, if a key names it.
    pub format: Option<RawFormat>,
    /// Sensor size (width, height), pixels, if known.
    pub resolution: Option<(u16, u16)>,
    /// True when `resolution` was inferred from the camera plugin / sensor generation, not stated.
    pub resolution_inferred: bool,
    /// Offset added to every event time, µs (`% t0`, written by faery; 0 when absent).
    pub t0_us: u64,
    /// Every `key value` pair, in file order.
    pub fields: Vec<(String, String)>,
    /// Length of the header, bytes: the offset of the first event word.
    pub len_bytes: u64,
}

impl RawHeader {
    /// The value of the first field named `key`.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.fields
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// Parses a header at the start of `bytes`; the data begin at `len_bytes`.
    pub fn parse(bytes: &[u8]) -> Result<Self, Error> {
        let mut chunks = Chunks::new(bytes);
        read_header(&mut chunks)
    }

    fn add_line(&mut self, line: &str, at: Location) -> Result<(), Error> {
        let line = line.trim();
        let (key, value) = line.split_once(' ').unwrap_or((line, ""));
        let (key, value) = (key.trim(), value.trim());
        match key {
            "evt" => {
                self.format =
                    Some(
                        RawFormat::from_name(value).ok_or_else(|| Error::Unsupported {
                            at,
                            message: format!("unknown EVT version {value:?}"),
                        })?,
                    );
            }
            "format" => {
                let mut parts = value.split(';');
                let name = parts.next().unwrap_or("");
                let format = RawFormat::from_name(name).ok_or_else(|| Error::Unsupported {
                    at,
                    message: format!("unknown format {name:?}"),
                })?;
                self.format = Some(format);
                let (mut w, mut h) = (None, None);
                for p in parts {
                    match p.split_once('=') {
                        Some(("width", v)) => w = v.trim().parse::<u16>().ok(),
                        Some(("height", v)) => h = v.trim().parse::<u16>().ok(),
                        _ => {}
                    }
                }
                if let (Some(w), Some(h)) = (w, h) {
                    self.set_resolution(w, h, at)?;
                }
            }
            "geometry" => {
                let (w, h) = parse_resolution(value).ok_or_else(|| Error::Corrupt {
                    at,
                    message: format!("bad geometry {value:?} (expected WxH)"),
                })?;
                self.set_resolution(w, h, at)?;
            }
            "t0" => {
                let t0: u64 = value.parse().map_err(|_| Error::Corrupt {
                    at,
                    message: format!("bad t0 {value:?} (expected µs)"),
                })?;
                if t0 > MAX_T0_US {
                    return Err(Error::Corrupt {
                        at,
                        message: format!("t0 {t0} µs is beyond {MAX_T0_US}"),
                    });
                }
                self.t0_us = t0;
            }
            _ => {}
        }
        self.fields.push((key.to_owned(), value.to_owned()));
        Ok(())
    }

    fn set_resolution(&mut self, w: u16, h: u16, at: Location) -> Result<(), Error> {
        if w == 0 || h == 0 {
            return Err(Error::Corrupt {
                at,
                message: format!("empty sensor {w}x{h}"),
            });
        }
        self.resolution = Some((w, h));
        Ok(())
    }

    /// Fills the resolution from older keys and known sensors when no key stated it.
    fn finish(&mut self) {
        if self.resolution.is_some() {
            return;
        }
        let num = |k: &str| self.get(k).and_then(|v| v.parse::<u16>().ok());
        if let (Some(w), Some(h)) = (num("Width"), num("Height")) {
            if w > 0 && h > 0 {
                self.resolution = Some((w, h));
                return;
            }
        }
        let plugin = self.get("plugin_name").unwrap_or("").to_ascii_lowercase();
        let generation = self.get("sensor_generation").unwrap_or("");
        let inferred = if plugin.contains("imx636")
            || plugin.contains("gen4")
            || plugin.contains("evk4")
            || generation.starts_with('4')
        {
            Some((1280, 720))
        } else if plugin.contains("gen3") || generation.starts_with('3') {
            // Gen3 / Gen3.1 VGA CD sensors.
            Some((640, 480))
        } else {
            None
        };
        if let Some(r) = inferred {
            self.resolution = Some(r);
            self.resolution_inferred = true;
        }
    }
}

/// Reads the header lines from the start of `chunks`, leaving it at the first data byte.
pub(crate) fn read_header<R: Read>(chunks: &mut Chunks<R>) -> Result<RawHeader, Error> {
    let mut header = RawHeader::default();
    loop {
        let at = Location::Byte(chunks.offset());
        // Make sure a whole line (or the end of the input) is in the window.
        let line_end = loop {
            let avail = chunks.available();
            if avail.first().is_some_and(|&b| b != b'%') {
                break None;
            }
            if avail.len() >= 2 && avail[1] != b' ' && avail[1] != b'\n' && avail[1] != b'\r' {
                // `%` followed by anything else is data, not a header line.
                break None;
            }
            if let Some(i) = avail.iter().position(|&b| b == b'\n') {
                break Some(i);
            }
            if avail.len() > MAX_LINE_BYTES {
                return Err(Error::Corrupt {
                    at,
                    message: format!("header line longer than {MAX_LINE_BYTES} bytes"),
                });
            }
            if !chunks.refill()? {
                let avail = chunks.available();
                if avail.is_empty() {
                    break None;
                }
                return Err(Error::Corrupt {
                    at,
                    message: "header line without its end (truncated file)".into(),
                });
            }
        };
        let Some(i) = line_end else { break };
        let line = String::from_utf8_lossy(&chunks.available()[1..i]).into_owned();
        chunks.consume(i + 1);
        if line.trim() == "end" {
            break;
        }
        header.add_line(&line, at)?;
    }
    header.len_bytes = chunks.offset();
    header.finish();
    Ok(header)
}

impl RawFormat {
    /// The format's name as Prophesee writes it (`EVT 2.0`).
    const fn name(self) -> &'static str {
        match self {
            Self::Evt2 => "EVT 2.0",
            Self::Evt21 => "EVT 2.1",
            Self::Evt3 => "EVT 3.0",
        }
    }
}

/// Checks that `header` may be decoded as `want` (a header naming no format may) and returns the
/// sensor size: the header's, else `fallback`, else an error.
pub(crate) fn decodable_as(
    header: &RawHeader,
    want: RawFormat,
    fallback: Option<(u16, u16)>,
) -> Result<(u16, u16), Error> {
    let at = Location::Byte(0);
    if let Some(f) = header.format.filter(|&f| f != want) {
        return Err(Error::Unsupported {
            at,
            message: format!("the header says {f:?}, not {}", want.name()),
        });
    }
    header
        .resolution
        .or(fallback)
        .ok_or_else(|| Error::Unsupported {
            at,
            message:
                "the header gives no sensor size (geometry); pass one (e.g. --resolution 640x480)"
                    .into(),
        })
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn parses_faery_and_openeb_styles() {
        let h = RawHeader::parse(
            b"% evt 3.0\n% format EVT3;width=640;height=480\n% geometry 640x480\n% t0 1000\n\x00\x80",
        )
        .unwrap();
        assert_eq!(h.format, Some(RawFormat::Evt3));
        assert_eq!(h.resolution, Some((640, 480)));
        assert_eq!(h.t0_us, 1000);
        assert_eq!(h.len_bytes, 74);

        let h =
            RawHeader::parse(b"% format EVT3;height=720;width=1280\n% end\n%\x20\x10\x80").unwrap();
        assert_eq!(h.resolution, Some((1280, 720)));
        assert_eq!(h.len_bytes, 42);
        assert!(!h.resolution_inferred);
    }

    #[test]
    fn infers_gen3_geometry_and_stops_at_data() {
        let h = RawHeader::parse(b"% plugin_name hal_plugin_gen3_fx3\n% evt 2.0\n\xd0\xd8\xd9\x80")
            .unwrap();
        assert_eq!(h.format, Some(RawFormat::Evt2));
        assert_eq!(h.resolution, Some((640, 480)));
        assert!(h.resolution_inferred);
        assert_eq!(h.len_bytes, 44);
        // A data word whose first byte is `%` but not followed by a space is data.
        let h = RawHeader::parse(b"% evt 2.0\n%\xd0\xd9\x80").unwrap();
        assert_eq!(h.len_bytes, 10);
    }

    #[test]
    fn rejects_bad_values_naming_the_offset() {
        let e = RawHeader::parse(b"% evt 2.0\n% geometry 64by48\n").unwrap_err();
        assert!(e.to_string().contains("byte offset 10"), "{e}");
        let e = RawHeader::parse(b"% evt 9.9\n").unwrap_err();
        assert!(matches!(e, Error::Unsupported { .. }));
        assert!(RawHeader::parse(b"% t0 99999999999999999999\n").is_err());
        assert!(RawHeader::parse(b"% evt 2.0").is_err());
    }
}
