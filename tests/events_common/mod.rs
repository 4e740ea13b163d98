//! Shared helpers of the event-format integration tests: a seeded known event list, the 13-byte
//! record files exchanged with the Python peer, the location of the real Gen3 recording.
#![allow(clippy::unwrap_used, dead_code)]

use std::path::{Path, PathBuf};

use posestreamer_drivers::events::{read_to_end, AnyEventReader, Error, OpenOptions};
use posestreamer_hal::{Event, Polarity};

/// Sub-folder of the cargo test temp dir for these tests.
pub const TMP: &str = "events";

/// `SplitMix64`, seeded: the tests' only randomness.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    pub fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// A deterministic event list for a `res` sensor: bursts of row-neighbours at one time (so vector
/// encoders vectorise), single events, both polarities, corners of the sensor; with `long_gaps`, two
/// gaps of more than 2^24 µs (16.78 s) without events, one of them over two wraps.
pub fn known_events((w, h): (u16, u16), long_gaps: bool) -> Vec<Event> {
    let mut rng = Rng::new(0x5eed_0007);
    let mut out = Vec::new();
    let mut t: u64 = 1_000;
    let segments: &[u64] = if long_gaps {
        &[0, 20_500_000, 40_000_000, 3_000]
    } else {
        &[0, 900_000, 5_000_000, 3_000]
    };
    for &gap in segments {
        t += gap;
        for _ in 0..9_000 {
            t += rng.below(4);
            let bursts = 1 + rng.below(3);
            for _ in 0..bursts {
                let y = rng.below(u64::from(h)) as u16;
                let on = Polarity::from_bit((rng.next() & 1) as u8);
                let x0 = rng.below(u64::from(w) - 40) as u16;
                let mut x = x0;
                let n = 1 + rng.below(14);
                for _ in 0..n {
                    x += 1 + rng.below(3) as u16;
                    out.push(Event {
                        t_us: t,
                        x,
                        y,
                        polarity: on,
                    });
                }
            }
        }
    }
    // The sensor's corners at the end.
    t += 17;
    for (x, y) in [(0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)] {
        out.push(Event {
            t_us: t,
            x,
            y,
            polarity: Polarity::On,
        });
    }
    out
}

/// Writes events as 13-byte little-endian records (t u64, x u16, y u16, on u8).
pub fn write_records(path: &Path, events: &[Event]) {
    let mut b = Vec::with_capacity(events.len() * 13);
    for e in events {
        b.extend_from_slice(&e.t_us.to_le_bytes());
        b.extend_from_slice(&e.x.to_le_bytes());
        b.extend_from_slice(&e.y.to_le_bytes());
        b.push(u8::from(e.polarity == Polarity::On));
    }
    std::fs::write(path, b).unwrap();
}

/// Reads 13-byte records.
pub fn read_records(path: &Path) -> Vec<Event> {
    let b = std::fs::read(path).unwrap();
    assert_eq!(b.len() % 13, 0);
    b.chunks_exact(13)
        .map(|r| Event {
            t_us: u64::from_le_bytes(r[..8].try_into().unwrap()),
            x: u16::from_le_bytes([r[8], r[9]]),
            y: u16::from_le_bytes([r[10], r[11]]),
            polarity: Polarity::from_bit(r[12]),
        })
        .collect()
}

/// Every event of a file (format detected), or the first error.
pub fn read_all_file(path: &Path, chunk: usize) -> Result<Vec<Event>, Error> {
    let mut r = AnyEventReader::open(path, &OpenOptions::default())?;
    match read_to_end(&mut r, chunk) {
        (all, None) => Ok(all),
        (_, Some(e)) => Err(e),
    }
}

/// The real Gen3 EVT 2.0 recording `shared/data/prophesee-gen3-evt2.raw`, found in
/// `$POSESTREAMER_DATA` or a `shared/data` folder beside the checkout or one of its ancestors.
pub fn gen3_path() -> PathBuf {
    const NAME: &str = "prophesee-gen3-evt2.raw";
    if let Some(d) = std::env::var_os("POSESTREAMER_DATA") {
        let p = Path::new(&d).join(NAME);
        assert!(p.exists(), "{} not found", p.display());
        return p;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for dir in root.ancestors() {
        let p = dir.join("shared/data").join(NAME);
        if p.exists() {
            return p;
        }
    }
    panic!("{NAME} not found in shared/data beside the checkout; set POSESTREAMER_DATA");
}
