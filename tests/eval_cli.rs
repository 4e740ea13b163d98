//! `posestreamer eval` end to end on a tiny sequence directory: table, JSON, defaults, errors.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

const CUBE_OBJ: &str = "# unit-ish cube, 10 cm
v -0.05 -0.05 -0.05
v 0.05 -0.05 -0.05
v 0.05 0.05 -0.05
v -0.05 0.05 -0.05
v -0.05 -0.05 0.05
v 0.05 -0.05 0.05
v 0.05 0.05 0.05
v -0.05 0.05 0.05
f 1 4 3 2
f 5 6 7 8
f 1 2 6 5
f 2 3 7 6
f 3 4 8 7
f 4 1 5 8
";

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posestreamer-eval-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("left")).unwrap();
    d
}

/// A sequence: 10 frames at 30 Hz, truth static at 1 m; the estimate is off by 1 cm in x, and by 3 cm
/// (past 0.1·d = 1.73 cm) from frame 5 on.
fn write_sequence(d: &Path, symmetry: &str) {
    std::fs::write(d.join("model.obj"), CUBE_OBJ).unwrap();
    std::fs::write(
        d.join("calib.toml"),
        "width = 640\nheight = 480\nfx = 500.0\nfy = 500.0\ncx = 319.5\ncy = 239.5\nbaseline_m = 0.1\n",
    )
    .unwrap();
    std::fs::write(
        d.join("sequence.toml"),
        format!("name = \"t\"\nscene = \"a\"\nsymmetry = \"{symmetry}\"\n[extra]\nx = 1\n"),
    )
    .unwrap();
    let mut frames = String::from("t_us,file\n");
    let mut gt = String::new();
    let mut est = String::new();
    for k in 0..10u64 {
        let t = k * 33_333;
        frames.push_str(&format!("{t},frames/{k:06}.png\n"));
        let s = t as f64 * 1e-6;
        gt.push_str(&format!("{s:.6} 0 0 1 0 0 0 1\n"));
        let dx = if k < 5 { 0.01 } else { 0.03 };
        est.push_str(&format!("{s:.6} {dx} 0 1 0 0 0 1\n"));
    }
    std::fs::write(d.join("left/frames.csv"), frames).unwrap();
    std::fs::write(d.join("gt.tum"), gt).unwrap();
    std::fs::write(d.join("est.tum"), est).unwrap();
}

fn eval(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_posestreamer"))
        .arg("eval")
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn p(d: &Path, f: &str) -> String {
    d.join(f).display().to_string()
}

/// `eval` of the sequence in `d` (its gt.tum, est.tum and model.obj), with `extra` arguments.
fn eval_sequence(d: &Path, extra: &[&str]) -> (bool, String, String) {
    let (gt, est, model) = (p(d, "gt.tum"), p(d, "est.tum"), p(d, "model.obj"));
    let mut args = vec!["--gt", &gt, "--est", &est, "--model", &model];
    args.extend_from_slice(extra);
    eval(&args)
}

#[test]
fn prints_the_table_and_writes_json_with_sibling_defaults() {
    let d = dir("ok");
    write_sequence(&d, "none");
    let json = p(&d, "out.json");
    let (ok, out, err) = eval_sequence(&d, &["--json", &json, "--all"]);
    assert!(ok, "{err}");
    assert!(out.contains("symmetry none"), "{out}");
    assert!(out.contains("| ADD(S)@0.1d % | 50.0 |"), "{out}");
    assert!(out.contains("| e_p (σ) cm | 2.0 (1.0) |"), "{out}");
    assert!(out.contains("| Switch | 0 |"), "{out}");
    assert!(out.contains("Every emitted pose"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let o = &v["at_frames"]["overall"];
    assert_eq!(o["count"], 10);
    assert_eq!(o["add_pct"], 50.0);
    assert_eq!(o["ep_cm_mean"], 2.0);
    assert_eq!(v["at_frames"]["regular"]["count"], 10);
    assert_eq!(v["all"]["overall"]["count"], 10);
    assert_eq!(v["at_frames"]["symmetry"], "none");
    // --symmetry overrides sequence.toml.
    let (ok, out, _) = eval_sequence(&d, &["--symmetry", "cube"]);
    assert!(ok);
    assert!(out.contains("symmetry cube"), "{out}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn errors_name_the_file_and_line() {
    let d = dir("bad");
    write_sequence(&d, "none");
    let base = |model: &str| {
        vec![
            "--gt".to_string(),
            p(&d, "gt.tum"),
            "--est".to_string(),
            p(&d, "est.tum"),
            "--model".to_string(),
            p(&d, model),
        ]
    };
    let run = |args: Vec<String>| {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        eval(&a)
    };

    std::fs::write(d.join("broken.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 7\n").unwrap();
    let (ok, _, err) = run(base("broken.obj"));
    assert!(!ok);
    assert!(
        err.contains("broken.obj: OBJ mesh, line 3") && err.contains("out of range"),
        "{err}"
    );

    std::fs::write(d.join("left/frames.csv"), "t_us,file\n0,a.png\nabc,b.png\n").unwrap();
    let (ok, _, err) = run(base("model.obj"));
    assert!(!ok);
    assert!(
        err.contains("frames.csv:3:") && err.contains("bad t_us"),
        "{err}"
    );

    std::fs::write(d.join("est.tum"), "0.0 0 0 1 0 0 0\n").unwrap();
    let (ok, _, err) = run(base("model.obj"));
    assert!(!ok);
    assert!(err.contains("est.tum:1:"), "{err}");

    std::fs::remove_file(d.join("calib.toml")).unwrap();
    write_sequence(&d, "none");
    std::fs::write(
        d.join("calib.toml"),
        "width = 640\nheight = 480\nfx = 500.0\n",
    )
    .unwrap();
    let (ok, _, err) = run(base("model.obj"));
    assert!(!ok);
    assert!(err.contains("calib.toml") && err.contains("`fy`"), "{err}");

    std::fs::remove_file(d.join("calib.toml")).unwrap();
    let (ok, _, err) = run(base("model.obj"));
    assert!(!ok);
    assert!(
        err.contains("calib.toml does not exist") && err.contains("--calib"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// A truncated estimate (the tracker stopped mid-line) is scored over the span its valid poses
/// cover, and `eval` still fails, naming the line.
#[test]
fn a_truncated_estimate_scores_its_valid_poses_and_fails() {
    let d = dir("cut");
    write_sequence(&d, "none");
    let est = std::fs::read_to_string(d.join("est.tum")).unwrap();
    let mut cut: String = est.lines().take(7).map(|l| format!("{l}\n")).collect();
    cut.push_str("0.233331 0.03 0");
    std::fs::write(d.join("est.tum"), cut).unwrap();
    let json = p(&d, "out.json");
    let (ok, out, err) = eval_sequence(&d, &["--json", &json]);
    assert!(!ok, "a truncated estimate passed: {out}");
    assert!(
        err.contains("est.tum:8: expected 8 fields") && err.contains("score the poses before it"),
        "{err}"
    );
    // Frames 0–6 are scored (5 within 0.1·d, 2 at 3 cm); frames 7–9, after the cut, are not.
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let o = &v["at_frames"]["overall"];
    assert_eq!(o["count"], 7, "{o}");
    let add = o["add_pct"].as_f64().unwrap();
    assert!((add - 500.0 / 7.0).abs() < 1e-9, "ADD {add}");
    let cuts = v["input_errors"].as_array().unwrap();
    assert_eq!(cuts.len(), 1);
    assert!(cuts[0].as_str().unwrap().contains("est.tum:8:"), "{cuts:?}");
    std::fs::remove_dir_all(&d).unwrap();
}
