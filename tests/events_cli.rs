//! `posestreamer events info` and `posestreamer events convert` on the real Gen3 recording: the report
//! is right, conversions through every writable format give back exactly the same events, damage exits
//! non-zero naming the byte offset.
#![allow(clippy::unwrap_used)]

mod events_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use events_common::{gen3_path, read_all_file, TMP};
use posestreamer_drivers::events::raw_header::RawHeader;

fn cli(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_posestreamer"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(args: &[&str]) -> String {
    let out = cli(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(TMP).join("cli");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn info_reports_the_gen3_recording() {
    let out = ok(&["events", "info", s(&gen3_path())]);
    assert!(out.contains("format: Prophesee RAW EVT 2.0"), "{out}");
    assert!(out.contains("resolution: 640x480"), "{out}");
    assert!(out.contains("events: 521252 "), "{out}");
    assert!(out.contains("time: 913716224 .. 913812095 µs"), "{out}");
    assert!(out.contains("rate: 5.437 M events/s"), "{out}");
}

#[test]
fn convert_chain_is_lossless() {
    let d = dir();
    let src = gen3_path();
    let truth = read_all_file(&src, 8192).unwrap();
    let steps = [
        ("a.raw", vec![]),
        ("b.raw", vec!["--to", "evt2"]),
        ("c.aedat4", vec!["--compression", "zstd"]),
        ("d.aedat4", vec!["--compression", "none"]),
        ("e.txt", vec![]),
        ("f.aedat4", vec!["--resolution", "640x480"]),
        ("g.dat", vec!["--to", "evt3"]),
    ];
    let mut prev = src.clone();
    for (name, extra) in steps {
        let next = d.join(name);
        let mut args = vec!["events", "convert", "-q", s(&prev), s(&next)];
        args.extend(extra.iter().copied());
        ok(&args);
        let got = read_all_file(&next, 5000).unwrap();
        assert!(
            got == truth,
            "{name}: events differ ({} vs {})",
            got.len(),
            truth.len()
        );
        prev = next;
    }
    // Text has no sensor size: converting it to a binary format needs --resolution.
    let out = cli(&[
        "events",
        "convert",
        s(&d.join("e.txt")),
        s(&d.join("x.raw")),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resolution"));
    // An unknown extension needs --to.
    let out = cli(&["events", "convert", s(&src), s(&d.join("x.bin"))]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--to"));
}

#[test]
fn damaged_input_keeps_the_prefix_and_names_the_offset() {
    let d = dir();
    let bytes = std::fs::read(gen3_path()).unwrap();
    let cut = d.join("cut.raw");
    let header = RawHeader::parse(&bytes).unwrap().len_bytes as usize;
    let word = header + 4 * 25_000;
    std::fs::write(&cut, &bytes[..word + 3]).unwrap();
    let out = cli(&["events", "convert", "-q", s(&cut), s(&d.join("cut.txt"))]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("byte offset {word}")), "{err}");
    let prefix = read_all_file(&d.join("cut.txt"), 999).unwrap();
    let truth = read_all_file(&gen3_path(), 8192).unwrap();
    assert!(!prefix.is_empty() && prefix[..] == truth[..prefix.len()]);
    let out = cli(&["events", "info", s(&cut)]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("events: "));
}
