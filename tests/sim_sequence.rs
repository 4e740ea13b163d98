//! Sequence directories: what `sim` writes reads back as the same streams; the CLI runs end to end.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use posestreamer_drivers::seq::{SequenceDir, Side};
use posestreamer_hal::{Event, EventSource, StereoCalib, StereoFrameSource};
use posestreamer_sim::{MotionParams, SceneKind, SimConfig, SimRig};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posestreamer_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn cfg() -> SimConfig {
    let mut cfg = SimConfig::new(SceneKind::C, 8).with_seconds(0.12);
    cfg.calib = StereoCalib {
        width: 128,
        height: 96,
        fx: 111.0,
        fy: 111.0,
        cx: 63.5,
        cy: 47.5,
        baseline_m: 0.1,
    };
    if let MotionParams::Spin(s) = &mut cfg.motion {
        s.omega_min_rad_s = 25.0;
    }
    cfg
}

fn all_events<S: EventSource>(src: &mut S) -> Vec<Event> {
    let mut out = Vec::new();
    let mut buf = vec![Event::default(); 1000];
    loop {
        let n = src.read(&mut buf, u64::MAX).unwrap();
        out.extend_from_slice(&buf[..n]);
        if n == 0 && src.is_finished() {
            return out;
        }
    }
}

fn all_frames<S: StereoFrameSource>(src: &mut S) -> Vec<(u64, u32, Vec<u8>, Vec<u8>)> {
    let n = src.frame_len();
    let mut out = Vec::new();
    loop {
        let (mut a, mut b) = (vec![0u8; n], vec![0u8; n]);
        match src.capture(&mut a, &mut b).unwrap() {
            Some(m) => out.push((m.left.t_us, m.left.exposure_us, a, b)),
            None => return out,
        }
    }
}

#[test]
fn sequence_directory_round_trips_the_in_process_streams() {
    let dir = tmp("seq_roundtrip");
    let summary =
        posestreamer_sim::write_sequence(SimRig::new(cfg()).unwrap(), &dir, "rt", |_, _| {})
            .unwrap();
    let (mut frames, mut left, mut right, truth) = SimRig::new(cfg()).unwrap().split();
    let seq = SequenceDir::open(&dir).unwrap();
    assert_eq!(seq.calib(), cfg().calib);
    assert_eq!(seq.info().scene, "c");
    assert_eq!(seq.info().symmetry, "cube");
    assert!((seq.info().diameter_m - 0.057 * 3f64.sqrt()).abs() < 1e-9);

    let l = all_events(&mut left);
    let r = all_events(&mut right);
    assert!(l.len() > 1000);
    assert_eq!(summary.events, [l.len() as u64, r.len() as u64]);
    assert_eq!(
        all_events(&mut seq.events(Side::Left).unwrap()),
        l,
        "left events differ"
    );
    assert_eq!(
        all_events(&mut seq.events(Side::Right).unwrap()),
        r,
        "right events differ"
    );

    let f = all_frames(&mut frames);
    assert_eq!(f.len(), 4);
    let back = all_frames(&mut seq.frames().unwrap());
    assert!(f == back, "frames differ after the round trip");

    let gt = seq.truth().unwrap();
    assert_eq!(
        gt.iter().map(|p| p.t_us).collect::<Vec<_>>(),
        truth.truth_times()
    );
    for p in &gt {
        let (q, t) = truth.pose_at(p.t_us);
        let qs = q.quaternion();
        let sign = if qs.w * p.orientation_wxyz[0] < 0.0 {
            -1.0
        } else {
            1.0
        };
        let want = [qs.w, qs.i, qs.j, qs.k];
        for (w, got) in want.iter().zip(p.orientation_wxyz) {
            assert!((sign * w - got).abs() <= 1e-9, "q at {}", p.t_us);
        }
        for (k, v) in [t.x, t.y, t.z].iter().enumerate() {
            assert!((v - p.position_m[k]).abs() <= 1e-9, "t at {}", p.t_us);
        }
    }
    let model = std::fs::read_to_string(seq.model_path()).unwrap();
    assert_eq!(model.lines().filter(|l| l.starts_with("v ")).count(), 8);
    assert_eq!(model.lines().filter(|l| l.starts_with("f ")).count(), 12);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sim_cli_writes_a_sequence_and_prints_bins() {
    let dir = tmp("seq_cli");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_posestreamer"))
        .args([
            "sim",
            "--scene",
            "b",
            "--seconds",
            "0.07",
            "--seed",
            "3",
            "--quiet",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("speed bins (frames): Regular 2 | Medium 0 | Faster 0 (Extreme 0)"),
        "{text}"
    );
    assert!(text.contains("generation:"), "{text}");
    let seq = SequenceDir::open(&dir).unwrap();
    assert_eq!(seq.info().seed, 3);
    assert_eq!(seq.frames().unwrap().peek_t_us().unwrap(), Some(4000));

    // --object: the written model (OBJ + MTL) loads back as the watched object.
    let dir2 = tmp("seq_cli_object");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_posestreamer"))
        .args([
            "sim",
            "--scene",
            "a",
            "--seconds",
            "0.04",
            "--quiet",
            "--object",
        ])
        .arg(seq.model_path())
        .arg("--out")
        .arg(&dir2)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seq2 = SequenceDir::open(&dir2).unwrap();
    assert_eq!(seq2.info().symmetry, "none");
    std::fs::remove_dir_all(&dir2).unwrap();

    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_posestreamer"))
        .args(["sim", "--scene", "z", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("scene") && err.contains("\"z\"") || err.contains("= z"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
