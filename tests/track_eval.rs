//! The offline path end to end: `sim` writes a sequence directory, `track` reads only its sensors,
//! calibration and model and writes a TUM estimate, `eval` scores it against `gt.tum`.
#![allow(clippy::unwrap_used)]

use std::process::Command;

fn posestreamer(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_posestreamer"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "posestreamer {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn sim_then_track_then_eval() {
    let dir = std::env::temp_dir().join(format!("posestreamer-track-eval-{}", std::process::id()));
    let seq = dir.join("seq");
    let est = dir.join("est.tum");
    let json = dir.join("eval.json");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    posestreamer(&[
        "sim",
        "--scene",
        "a",
        "--seconds",
        "0.8",
        "--seed",
        "2",
        "--quiet",
        "--out",
        &s(&seq),
    ]);
    // The tracker must not need the truth: hide it while tracking.
    let gt = seq.join("gt.tum");
    let hidden = dir.join("gt.hidden");
    std::fs::rename(&gt, &hidden).unwrap();
    let out = posestreamer(&["track", &s(&seq), "--out", &s(&est)]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("poses written"));
    std::fs::rename(&hidden, &gt).unwrap();
    let lines = std::fs::read_to_string(&est).unwrap().lines().count();
    assert!(lines > 200, "only {lines} poses in the estimate");
    posestreamer(&[
        "eval",
        "--gt",
        &s(&gt),
        "--est",
        &s(&est),
        "--model",
        &s(&seq.join("model.obj")),
        "--json",
        &s(&json),
    ]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let overall = &v["at_frames"]["overall"];
    let add_s = overall["add_or_s_pct"].as_f64().unwrap();
    assert!(overall["count"].as_u64().unwrap() >= 20);
    // A generous floor: the slow start of scene a is tracked (a regression check, not the target).
    assert!(add_s >= 60.0, "ADD(S)@0.1d {add_s:.1} %");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Reads a TUM file's poses: time (s), then the translation (m).
fn tum_positions(path: &std::path::Path) -> Vec<(f64, [f64; 3])> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            (v[0], [v[1], v[2], v[3]])
        })
        .collect()
}

/// The L-block of scene a starts still: M3D, which finds the object by its motion, has no centre
/// for the first ~0.5 s. The first RGB pair's stereo proposals find it (see
/// `posestreamer_tracker::init::proposal`).
#[test]
fn a_still_object_is_found_on_the_first_rgb_pair() {
    let dir = std::env::temp_dir().join(format!("posestreamer-still-{}", std::process::id()));
    let seq = dir.join("seq");
    let est = dir.join("est.tum");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let lblock = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/firmware-config/objects/lblock.obj"
    );
    posestreamer(&[
        "sim",
        "--scene",
        "a",
        "--seconds",
        "0.1",
        "--seed",
        "3",
        "--object",
        lblock,
        "--quiet",
        "--out",
        &s(&seq),
    ]);
    let gt = seq.join("gt.tum");
    let hidden = dir.join("gt.hidden");
    std::fs::rename(&gt, &hidden).unwrap();
    posestreamer(&["track", &s(&seq), "--out", &s(&est)]);
    std::fs::rename(&hidden, &gt).unwrap();
    let est = tum_positions(&est);
    let truth = tum_positions(&gt);
    // The first frame is exposed until 4 ms; its pair arrives with the step at 6 ms.
    let &(t, p) = est.first().expect("no pose at all in 0.1 s");
    assert!(t <= 0.0065, "first pose at {t} s");
    let &(_, q) = truth
        .iter()
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .unwrap();
    let e = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
    // Measured 0.8 mm (before the proposals: no pose at all in the 0.1 s); ADD@0.1d of the
    // L-block allows 10 mm.
    assert!(e < 0.005, "first pose {e} m from the truth");
    let _ = std::fs::remove_dir_all(&dir);
}
