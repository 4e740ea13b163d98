//! Damaged recordings: truncating a file at every byte offset in a range never panics and always yields
//! a prefix of the true events (then, where the cut splits a word or packet, an error naming the byte
//! offset); random byte damage never panics and never yields events out of time order or outside the
//! sensor.
#![allow(clippy::unwrap_used)]

mod events_common;

use events_common::{gen3_path, known_events, Rng};
use posestreamer_drivers::events::aedat4::{Aedat4Reader, Aedat4Writer, Compression};
use posestreamer_drivers::events::evt2::Evt2Reader;
use posestreamer_drivers::events::evt3::{Evt3Reader, Evt3Writer};
use posestreamer_drivers::events::read_to_end;
use posestreamer_drivers::events::{Error, Location};
use posestreamer_hal::Event;

type Decode = fn(&[u8]) -> (Vec<Event>, Option<Error>);

fn evt2(b: &[u8]) -> (Vec<Event>, Option<Error>) {
    match Evt2Reader::new(b, Some((640, 480))) {
        Ok(mut r) => read_to_end(&mut r, 1000),
        Err(e) => (Vec::new(), Some(e)),
    }
}

fn evt3(b: &[u8]) -> (Vec<Event>, Option<Error>) {
    match Evt3Reader::new(b, None) {
        Ok(mut r) => read_to_end(&mut r, 1000),
        Err(e) => (Vec::new(), Some(e)),
    }
}

fn aedat4(b: &[u8]) -> (Vec<Event>, Option<Error>) {
    match Aedat4Reader::new(b, None) {
        Ok(mut r) => read_to_end(&mut r, 1000),
        Err(e) => (Vec::new(), Some(e)),
    }
}

/// Cuts `bytes` at every offset of `range` and checks the prefix property; returns how many cuts
/// ended in an error.
fn check_cuts(
    what: &str,
    bytes: &[u8],
    full: &[Event],
    range: std::ops::Range<usize>,
    decode: Decode,
) -> usize {
    let mut last_len = 0;
    let mut errors = 0;
    for k in range.clone() {
        let (got, err) = decode(&bytes[..k]);
        assert!(
            got.len() <= full.len(),
            "{what}: cut at {k} yields more events"
        );
        assert!(
            got[..] == full[..got.len()],
            "{what}: cut at {k} is not a prefix"
        );
        assert!(
            got.len() >= last_len || k == range.start,
            "{what}: cut at {k} lost events"
        );
        last_len = got.len();
        if let Some(e) = err {
            errors += 1;
            let msg = e.to_string();
            assert!(
                msg.contains("byte offset") || msg.contains("line"),
                "{what}: {msg}"
            );
            if let Error::Corrupt {
                at: Location::Byte(b),
                ..
            } = e
            {
                assert!(b <= k as u64, "{what}: error offset {b} beyond the cut {k}");
            }
        }
    }
    errors
}

#[test]
fn truncated_gen3_evt2_yields_prefixes() {
    let bytes = std::fs::read(gen3_path()).unwrap();
    let (full, err) = evt2(&bytes);
    assert!(err.is_none());
    assert_eq!(full.len(), 521_252);
    // The header and the first 6000 bytes of words, a stretch in the middle, the end.
    let errors = check_cuts("gen3", &bytes, &full, 0..6200, evt2);
    assert!(errors > 4000, "cuts inside words must be errors: {errors}");
    let mid = bytes.len() / 2;
    check_cuts("gen3", &bytes, &full, mid..mid + 600, evt2);
    check_cuts(
        "gen3",
        &bytes,
        &full,
        bytes.len() - 300..bytes.len() + 1,
        evt2,
    );
    assert!(evt2(&bytes[..bytes.len() - 1]).0.len() >= full.len() - 1);
}

#[test]
fn truncated_evt3_yields_prefixes() {
    let truth = known_events((1280, 720), true);
    let mut w = Evt3Writer::new(Vec::new(), (1280, 720)).unwrap();
    w.write(&truth).unwrap();
    let bytes = w.finish().unwrap();
    let (full, err) = evt3(&bytes);
    assert!(err.is_none());
    assert_eq!(full, truth);
    check_cuts("evt3", &bytes, &full, 0..6000, evt3);
    let mid = bytes.len() / 2;
    check_cuts("evt3", &bytes, &full, mid..mid + 2000, evt3);
    check_cuts(
        "evt3",
        &bytes,
        &full,
        bytes.len() - 300..bytes.len() + 1,
        evt3,
    );
}

#[test]
fn truncated_aedat4_yields_prefixes() {
    let truth = known_events((1280, 720), true);
    for c in [Compression::None, Compression::Lz4, Compression::Zstd] {
        let mut w = Aedat4Writer::new(Vec::new(), (1280, 720), c).unwrap();
        w.write(&truth[..20_000]).unwrap();
        let bytes = w.finish().unwrap();
        let (full, err) = aedat4(&bytes);
        assert!(err.is_none());
        assert_eq!(full, truth[..20_000]);
        // Every cut up to the second packet header, then a stride over the rest.
        let n = bytes.len();
        let what = format!("aedat4 {c:?}");
        let first_packet_end = if c == Compression::None {
            900 + 8192 * 16
        } else {
            n / 2
        };
        check_cuts(
            &what,
            &bytes,
            &full,
            0..first_packet_end.min(n).min(3000),
            aedat4,
        );
        check_cuts(&what, &bytes, &full, n - 2000..n + 1, aedat4);
        for k in (0..n).step_by(97) {
            let (got, _) = aedat4(&bytes[..k]);
            assert!(got[..] == full[..got.len()], "{what}: cut at {k}");
        }
    }
}

/// Decoding damaged bytes: no panic, and whatever comes out is ordered and inside the sensor.
fn check_damage(what: &str, bytes: &[u8], decode: Decode, res: (u16, u16), rounds: usize) {
    let mut rng = Rng::new(77);
    for round in 0..rounds {
        let mut b = bytes.to_vec();
        for _ in 0..1 + rng.below(8) {
            let i = rng.below(b.len() as u64) as usize;
            b[i] ^= 1 << rng.below(8);
        }
        let (got, _) = decode(&b);
        for w in got.windows(2) {
            assert!(w[0].t_us <= w[1].t_us, "{what} round {round}: out of order");
        }
        assert!(
            got.iter().all(|e| e.x < res.0 && e.y < res.1),
            "{what} round {round}: outside the sensor"
        );
    }
}

#[test]
fn random_damage_never_panics_nor_disorders() {
    let truth = known_events((1280, 720), true);
    let small = &truth[..5000];
    let mut w = Evt3Writer::new(Vec::new(), (1280, 720)).unwrap();
    w.write(small).unwrap();
    check_damage("evt3", &w.finish().unwrap(), evt3, (1280, 720), 300);
    let g = std::fs::read(gen3_path()).unwrap();
    check_damage("evt2", &g[..40_000], evt2, (640, 480), 300);
    for c in [Compression::None, Compression::Lz4, Compression::Zstd] {
        let mut w = Aedat4Writer::new(Vec::new(), (1280, 720), c).unwrap();
        w.write(small).unwrap();
        check_damage("aedat4", &w.finish().unwrap(), aedat4, (1280, 720), 200);
    }
}
