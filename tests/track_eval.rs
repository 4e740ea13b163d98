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
