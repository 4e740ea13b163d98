//! Cross-validation of the event-format drivers against faery, an independent implementation.
//!
//! - faery writes a known list of events (with gaps > 16.7 s that force the EVT 3.0 24-bit time wrap)
//!   as EVT 2.0, EVT 3.0 and AEDAT 4 (uncompressed, LZ4, Zstd); our readers must return exactly that
//!   list (compared with the list faery was given, not with faery's read-back);
//! - our EVT 3.0, EVT 2.0 and AEDAT 4 writers' files are read back by faery and compared with the list
//!   (faery's EVT 3.0 reader loses a wrap that follows a long gap, so that comparison uses a list
//!   without long gaps);
//! - the real Gen3 recording decodes to exactly faery's decoding of it.
//!
//! The peer comes from `scripts/py-peers` (a venv with faery).
#![allow(clippy::unwrap_used)]

mod events_common;

use std::path::{Path, PathBuf};
use std::process::Command;

use events_common::{gen3_path, known_events, read_all_file, read_records, write_records, TMP};
use posestreamer_drivers::events::aedat4::{Aedat4Writer, Compression};
use posestreamer_drivers::events::evt2::Evt2Writer;
use posestreamer_drivers::events::evt3::Evt3Writer;
use posestreamer_drivers::events::raw_header::RawHeader;
use posestreamer_drivers::events::{open_event_file, EventFormat};
use posestreamer_hal::{Event, EventSource};

const RES: (u16, u16) = (1280, 720);

fn python() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(root.join("scripts/py-peers"))
        .output()
        .expect("scripts/py-peers runs");
    assert!(
        out.status.success(),
        "scripts/py-peers failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

fn peer(args: &[&str]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/faery_events.py");
    let out = Command::new(python())
        .arg(script)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "faery peer {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(TMP).join(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn assert_same(what: &str, got: &[Event], want: &[Event]) {
    if let Some(i) = got.iter().zip(want).position(|(a, b)| a != b) {
        panic!(
            "{what}: first difference at event {i}: got {:?}, want {:?}",
            got[i], want[i]
        );
    }
    assert_eq!(got.len(), want.len(), "{what}: event count");
}

#[test]
fn faery_written_files_decode_to_the_known_events() {
    let d = dir("faery_written");
    let truth = known_events(RES, true);
    assert!(truth.len() > 100_000);
    // The list must exercise the 24-bit wrap after gaps longer than 16.78 s without events.
    let long_gaps = truth
        .windows(2)
        .filter(|w| w[1].t_us - w[0].t_us > 1 << 24)
        .count();
    assert!(long_gaps >= 2);
    let truth_path = d.join("truth.bin");
    write_records(&truth_path, &truth);
    let (w, h) = (RES.0.to_string(), RES.1.to_string());
    peer(&[
        "write",
        truth_path.to_str().unwrap(),
        &w,
        &h,
        d.to_str().unwrap(),
    ]);
    for (file, format) in [
        ("faery_evt2.raw", EventFormat::Evt2),
        ("faery_evt3.raw", EventFormat::Evt3),
        ("faery_evt3_t0.raw", EventFormat::Evt3),
        ("faery_none.aedat4", EventFormat::Aedat4),
        ("faery_lz4.aedat4", EventFormat::Aedat4),
        ("faery_zstd.aedat4", EventFormat::Aedat4),
    ] {
        let path = d.join(file);
        let r = open_event_file(&path).unwrap();
        assert_eq!(r.format(), format, "{file}");
        assert_eq!(r.resolution(), RES, "{file}");
        let got = read_all_file(&path, 4096).unwrap();
        assert_same(file, &got, &truth);
    }
}

#[test]
fn our_writers_are_read_back_by_faery() {
    let d = dir("ours_written");
    // faery's EVT 3.0 reader drops the wrap after a long gap: give it a list with short gaps only
    // (our own reader is checked on the long gaps in the test above and in evt3's unit tests).
    let truth = known_events(RES, false);
    let evt3 = d.join("ours_evt3.raw");
    let mut w = Evt3Writer::new(
        std::io::BufWriter::new(std::fs::File::create(&evt3).unwrap()),
        RES,
    )
    .unwrap();
    for chunk in truth.chunks(1000) {
        w.write(chunk).unwrap();
    }
    w.finish().unwrap();
    let evt2 = d.join("ours_evt2.raw");
    let mut w = Evt2Writer::new(
        std::io::BufWriter::new(std::fs::File::create(&evt2).unwrap()),
        RES,
    )
    .unwrap();
    w.write(&truth).unwrap();
    w.finish().unwrap();
    let mut files = vec![evt3, evt2];
    for (name, c) in [
        ("none", Compression::None),
        ("lz4", Compression::Lz4),
        ("zstd", Compression::Zstd),
    ] {
        let p = d.join(format!("ours_{name}.aedat4"));
        let mut w = Aedat4Writer::new(
            std::io::BufWriter::new(std::fs::File::create(&p).unwrap()),
            RES,
            c,
        )
        .unwrap();
        w.write(&truth).unwrap();
        w.finish().unwrap();
        files.push(p);
    }
    for f in files {
        let out = f.with_extension("faery.bin");
        peer(&["read", f.to_str().unwrap(), out.to_str().unwrap()]);
        assert_same(
            &format!("faery reading {}", f.display()),
            &read_records(&out),
            &truth,
        );
        // And our own reader agrees.
        assert_same(
            &format!("we reading {}", f.display()),
            &read_all_file(&f, 777).unwrap(),
            &truth,
        );
    }
}

#[test]
fn our_evt3_writer_keeps_long_gaps_that_faery_reader_loses() {
    // Our writer's file with long gaps is exact for our reader, and really holds 24-bit wraps
    // (TIME_HIGH drops by >= 2048). faery 0.7's reader loses them (documented in DESIGN §4.1); its
    // read-back is only reported, so a fixed faery does not break CI.
    let d = dir("ours_long_gaps");
    let truth = known_events(RES, true);
    let p = d.join("ours_evt3_gaps.raw");
    let mut w = Evt3Writer::new(
        std::io::BufWriter::new(std::fs::File::create(&p).unwrap()),
        RES,
    )
    .unwrap();
    w.write(&truth).unwrap();
    w.finish().unwrap();
    assert_same(
        "we reading our EVT 3.0",
        &read_all_file(&p, 4096).unwrap(),
        &truth,
    );
    let bytes = std::fs::read(&p).unwrap();
    let start = RawHeader::parse(&bytes).unwrap().len_bytes as usize;
    let highs: Vec<u16> = bytes[start..]
        .chunks_exact(2)
        .map(|w| u16::from_le_bytes([w[0], w[1]]))
        .filter(|w| w >> 12 == 0x8)
        .map(|w| w & 0xfff)
        .collect();
    let wraps = highs.windows(2).filter(|h| h[0] >= h[1] + 2048).count();
    let span = truth.last().unwrap().t_us - truth[0].t_us;
    assert_eq!(
        wraps as u64,
        (truth.last().unwrap().t_us >> 24) - (truth[0].t_us >> 24)
    );
    assert!(wraps >= 3 && span > 3 << 24, "{wraps} wraps over {span} µs");
    let out = p.with_extension("faery.bin");
    peer(&["read", p.to_str().unwrap(), out.to_str().unwrap()]);
    let faery = read_records(&out);
    let first_bad = faery.iter().zip(&truth).position(|(a, b)| a != b);
    eprintln!(
        "faery's read-back of our EVT 3.0 file with long gaps: first difference at {first_bad:?}"
    );
}

#[test]
fn real_gen3_recording_matches_faery() {
    let src = gen3_path();
    let d = dir("gen3");
    let out = d.join("gen3.faery.bin");
    peer(&[
        "read",
        src.to_str().unwrap(),
        out.to_str().unwrap(),
        "640",
        "480",
    ]);
    let faery = read_records(&out);
    assert!(faery.len() > 500_000, "{}", faery.len());
    let mut r = open_event_file(&src).unwrap();
    assert_eq!(r.format(), EventFormat::Evt2);
    assert_eq!(r.resolution(), (640, 480));
    let mut ours = Vec::new();
    let mut buf = vec![Event::default(); 10_000];
    loop {
        let n = r.read(&mut buf, u64::MAX).unwrap();
        ours.extend_from_slice(&buf[..n]);
        if n == 0 && r.is_finished() {
            break;
        }
    }
    assert_same("Gen3 EVT 2.0", &ours, &faery);
}
