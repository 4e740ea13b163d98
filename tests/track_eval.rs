//! The offline path end to end: `sim` writes a sequence directory, `track` reads only its sensors,
//! calibration and model and writes a TUM estimate, `eval` scores it against `gt.tum`.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use posestreamer::metrics::{rotation_error_deg, translation_error_cm, TimedPose};
use posestreamer_drivers::tum::{read_tum, TumPose};
use posestreamer_tracker::symmetry::{Symmetry, SymmetryGroup};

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

/// Runs `posestreamer args` expecting it to fail; returns its (stdout, stderr).
fn posestreamer_fails(args: &[&str]) -> (String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_posestreamer"))
        .args(args)
        .output()
        .unwrap();
    assert!(!out.status.success(), "posestreamer {args:?} succeeded");
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Simulates a sequence with the `sim` options `sim_args` into a fresh `name` directory. Returns
/// (directory, sequence).
fn simulate(name: &str, sim_args: &[&str]) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("posestreamer-{name}-{}", std::process::id()));
    let seq = dir.join("seq");
    let mut args = vec!["sim"];
    args.extend_from_slice(sim_args);
    args.extend(["--quiet", "--out", s(&seq)]);
    posestreamer(&args);
    (dir, seq)
}

/// [`simulate`], then tracks the sequence with its truth hidden (the tracker must not need it).
/// Returns (directory, sequence, estimate, `track`'s output).
fn sim_then_track_blind(
    name: &str,
    sim_args: &[&str],
) -> (PathBuf, PathBuf, PathBuf, std::process::Output) {
    let (dir, seq) = simulate(name, sim_args);
    let est = dir.join("est.tum");
    let gt = seq.join("gt.tum");
    let hidden = dir.join("gt.hidden");
    std::fs::rename(&gt, &hidden).unwrap();
    let out = posestreamer(&["track", s(&seq), "--out", s(&est)]);
    std::fs::rename(&hidden, &gt).unwrap();
    (dir, seq, est, out)
}

/// The first 0.1 s of `object` (a mesh of firmware-config/objects) in scene a with `seed`,
/// tracked blind: (directory, first pose, the truth nearest it in time).
fn first_pose(name: &str, object: &str, seed: &str) -> (PathBuf, TimedPose, TimedPose) {
    let mesh = format!(
        "{}/firmware-config/objects/{object}.obj",
        env!("CARGO_MANIFEST_DIR")
    );
    let (dir, seq, est, _) = sim_then_track_blind(
        name,
        &[
            "--scene",
            "a",
            "--seconds",
            "0.1",
            "--seed",
            seed,
            "--object",
            &mesh,
        ],
    );
    let est = read_tum(&est).unwrap();
    let truth = read_tum(&seq.join("gt.tum")).unwrap();
    let first = TimedPose::from_tum(est.first().expect("no pose at all in 0.1 s"));
    let q = nearest_truth(&truth, first.t_us);
    (dir, first, q)
}

/// The truth sample nearest `t_us`.
fn nearest_truth(truth: &[TumPose], t_us: u64) -> TimedPose {
    TimedPose::from_tum(
        truth
            .iter()
            .min_by_key(|g| g.t_us.abs_diff(t_us))
            .expect("empty truth"),
    )
}

/// A path as a command-line argument.
fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn sim_then_track_then_eval() {
    let (dir, seq, est, out) = sim_then_track_blind(
        "track-eval",
        &["--scene", "a", "--seconds", "0.8", "--seed", "2"],
    );
    let json = dir.join("eval.json");
    let gt = seq.join("gt.tum");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("poses written"), "{stdout}");
    // The summary says why tracks were lost and what the initialisation tried: it started once
    // at least, so it ran one candidate centre at least.
    let events = stdout
        .lines()
        .find(|l| l.contains("losses: "))
        .unwrap_or_else(|| panic!("no loss line in {stdout}"));
    let candidates: u32 = events
        .split("initialisation candidates: ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no candidate count in {events}"));
    assert!(candidates >= 1, "{events}");
    let lines = std::fs::read_to_string(&est).unwrap().lines().count();
    assert!(lines > 200, "only {lines} poses in the estimate");
    posestreamer(&[
        "eval",
        "--gt",
        s(&gt),
        "--est",
        s(&est),
        "--model",
        s(&seq.join("model.obj")),
        "--json",
        s(&json),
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

/// The L-block of scene a starts still: M3D, which finds the object by its motion, has no centre
/// for the first ~0.5 s. The first RGB pair's stereo proposals find it (see
/// `posestreamer_tracker::init::proposal`).
#[test]
fn a_still_object_is_found_on_the_first_rgb_pair() {
    let (dir, first, q) = first_pose("still", "lblock", "3");
    // The first pair's mid-exposure is 4 ms, the end of the second window: the step ending then
    // takes it, so the first pose is stamped with the frame's own time and `eval` scores it.
    assert!(first.t_us <= 4000, "first pose at {} µs", first.t_us);
    let e_cm = translation_error_cm(&first.pose, &q.pose);
    // Measured 0.08 cm (before the proposals: no pose at all in the 0.1 s); ADD@0.1d of the
    // L-block allows 1 cm.
    assert!(e_cm < 0.5, "first pose {e_cm} cm from the truth");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The wedge of scene a, seed 7, is grey on a grey background and still: its frame shows faint
/// edges, and even the right initial pose leaves the right eye 2.2 px from them. With the right
/// eye's check at 1.5 px it was rejected frame after frame and the first pose came at 0.3 s.
#[test]
fn a_still_low_contrast_object_is_found_on_the_first_rgb_pair() {
    let (dir, first, q) = first_pose("faint", "wedge", "7");
    assert!(first.t_us <= 4000, "first pose at {} µs", first.t_us);
    let e_cm = translation_error_cm(&first.pose, &q.pose);
    let angle_deg = rotation_error_deg(
        &first.pose.rotation,
        &q.pose.rotation,
        &SymmetryGroup::new(Symmetry::None),
    );
    // Measured 0.19 cm and 3.6° (with the check at 1.5 px: no pose at all in the 0.1 s).
    assert!(
        e_cm < 0.5 && angle_deg < 10.0,
        "first pose {e_cm:.2} cm, {angle_deg:.1}° from the truth"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Scene c, seed 2: the cube stands still while two bars move in front of it. M3D follows the
/// bars, and a pose found at M3D's centre was accepted there without the right eye's check (the
/// first pose, at 20 ms, lay 18 cm from the cube, the worst 21 cm); meanwhile the retry wait
/// skipped every RGB pair whose proposals held the cube. Whatever is streamed must be the cube.
#[test]
fn no_pose_is_streamed_on_a_moving_occluder() {
    let (dir, seq, est, _) = sim_then_track_blind(
        "occluders",
        &["--scene", "c", "--seconds", "0.2", "--seed", "2"],
    );
    let est = read_tum(&est).unwrap();
    let truth = read_tum(&seq.join("gt.tum")).unwrap();
    assert!(!est.is_empty(), "no pose at all in 0.2 s");
    for e in est.iter().map(TimedPose::from_tum) {
        let e_cm = translation_error_cm(&e.pose, &nearest_truth(&truth, e.t_us).pose);
        // Measured at most 1.8 cm (2 poses, the first at 72 ms).
        assert!(
            e_cm < 3.0,
            "pose at {} µs is {e_cm:.1} cm from the cube",
            e.t_us
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The L-block's outline from one eye fits it turned half a turn about a principal axis about as
/// well (scene a, seed 2: the initial pose was 176° off, and the track kept it for 0.17 s until the
/// challenger cycle reached the turn). Every challenger is tried at the start, with both eyes.
#[test]
fn a_flipped_start_is_turned_back_at_initialisation() {
    let (dir, first, q) = first_pose("flipped", "lblock", "2");
    let angle_deg = rotation_error_deg(
        &first.pose.rotation,
        &q.pose.rotation,
        &SymmetryGroup::new(Symmetry::None),
    );
    // Measured 0.8°, at 4 ms (before the initialisation's centre search: 12.0° at 38 ms, brought
    // under 4° by the refinement within 70 ms; before the challengers: 175.7°).
    assert!(
        angle_deg < 30.0,
        "first pose turned {angle_deg:.1}° from the truth"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A corrupt line in the middle of an event file stops `track` with an error that names the file
/// and the line; the poses tracked before it are written, none after it.
#[test]
fn a_corrupt_event_file_stops_tracking_with_its_line_and_keeps_the_poses_before_it() {
    let (dir, seq) = simulate(
        "corrupt",
        &["--scene", "a", "--seconds", "0.3", "--seed", "3"],
    );
    let events = seq.join("right/events.txt");
    let text = std::fs::read_to_string(&events).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    let bad = lines.len() / 2;
    let bad_t_us = (lines[bad]
        .split(' ')
        .next()
        .unwrap()
        .parse::<f64>()
        .unwrap()
        * 1e6) as u64;
    lines[bad] = "0.1 not an event";
    std::fs::write(&events, lines.join("\n") + "\n").unwrap();
    let expected = format!(
        "{}: corrupt event data at line {}",
        events.display(),
        bad + 1
    );

    let est = dir.join("est.tum");
    let (_, stderr) = posestreamer_fails(&["track", s(&seq), "--out", s(&est)]);
    assert!(
        stderr.contains(&expected),
        "expected {expected:?} in {stderr:?}"
    );
    let poses = read_tum(&est).unwrap();
    assert!(
        poses.len() > 20,
        "only {} poses kept before the damage at {bad_t_us} µs",
        poses.len()
    );
    // A window ends at most one window (2 ms) after the damaged event it failed to read.
    let last = poses.last().unwrap().t_us;
    assert!(
        last <= bad_t_us + 2_000,
        "a pose at {last} µs, after the damage at {bad_t_us} µs"
    );

    // The live job replaying the same directory ends the same way, after its summary.
    let board = format!(
        "{}/firmware-config/boards/sim-default.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let profile = std::fs::read_to_string(board)
        .unwrap()
        .replacen("source = \"sim\"", "source = \"replay\"", 1)
        .replacen(
            "replay_path = \"\"",
            &format!("replay_path = {:?}", s(&seq)),
            1,
        );
    let replay = dir.join("replay.toml");
    std::fs::write(&replay, profile).unwrap();
    let (stdout, stderr) = posestreamer_fails(&[
        "run",
        "--fast",
        "--config",
        s(&replay),
        "--output",
        "udp://127.0.0.1:9",
    ]);
    assert!(stdout.contains("run summary"), "{stdout}");
    assert!(
        stderr.contains(&expected),
        "expected {expected:?} in {stderr:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// An invalid calibration value is reported with its file, line and value.
#[test]
fn an_invalid_calibration_names_its_line() {
    let (dir, seq) = simulate(
        "calib",
        &["--scene", "a", "--seconds", "0.05", "--seed", "1"],
    );
    let calib = seq.join("calib.toml");
    let text = std::fs::read_to_string(&calib).unwrap();
    let line = text.lines().position(|l| l.starts_with("fy")).unwrap() + 1;
    let text: Vec<&str> = text
        .lines()
        .map(|l| if l.starts_with("fy") { "fy = -2.5" } else { l })
        .collect();
    std::fs::write(&calib, text.join("\n")).unwrap();
    let (_, stderr) = posestreamer_fails(&["track", s(&seq), "--out", s(&dir.join("est.tum"))]);
    let expected = format!(
        "{}:{line}: calibration fy = -2.5 is invalid",
        calib.display()
    );
    assert!(
        stderr.contains(&expected),
        "expected {expected:?} in {stderr:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
