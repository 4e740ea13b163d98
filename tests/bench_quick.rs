//! `posestreamer bench --quick` runs in CI, and its numbers are held to generous floors: the floors
//! catch regressions, they do not prove the targets (the full bench and the issue notes do that).
#![allow(clippy::unwrap_used)]

use std::process::Command;

#[test]
fn quick_bench_meets_its_floors() {
    let out = std::env::temp_dir().join(format!("posestreamer-bench-quick-{}", std::process::id()));
    let status = Command::new(env!("CARGO_BIN_EXE_posestreamer"))
        .args(["bench", "--quick", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success(), "bench --quick failed: {status}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
    let h = &json["headline"];
    let ours = h["ours_add_s_pct"].as_f64().unwrap();
    let base = h["baseline_add_s_pct"].as_f64().unwrap();
    let steps = h["steps_per_s"].as_f64().unwrap();
    eprintln!("quick bench: ours {ours:.1} %, baseline {base:.1} %, {steps:.0} steps/s");
    assert!(
        ours >= 60.0,
        "PoseStreamer ADD(S)@0.1d {ours:.1} % below the 60 % floor"
    );
    assert!(
        base >= 50.0,
        "Baseline ADD(S)@0.1d {base:.1} % below the 50 % floor"
    );
    assert!(
        steps >= 50.0,
        "{steps:.0} steps/s below the 50 steps/s floor"
    );
    // The memory figures are the counting allocator's: both cores measured, and the timed steps
    // allocated nothing (the tracker's guarantee, held here over every run of the bench).
    let memory = &json["runtime"]["memory"];
    let core = memory["core_bytes"].as_u64().unwrap();
    let vga_core = memory["vga_core_bytes"].as_u64().unwrap();
    assert!(
        core > 0 && vga_core > core,
        "core {core} B, 640x480 {vga_core} B"
    );
    assert!(memory["steps"].as_u64().unwrap() >= 500);
    assert_eq!(memory["step_allocations"].as_u64(), Some(0));
    // The tracking steps split into those fed an RGB pair (1 s at 30 Hz: at most 30, one of
    // them the initialisation's) and the events-only ones.
    let stage_steps = |name: &str| {
        json["runtime"]["stages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["stage"] == name)
            .unwrap_or_else(|| panic!("no runtime row {name:?}"))["steps"]
            .as_u64()
            .unwrap()
    };
    let tracking = stage_steps("step (tracking)");
    let with_pair = stage_steps("step (tracking, with an RGB pair)");
    let events_only = stage_steps("step (tracking, events only)");
    assert_eq!(with_pair + events_only, tracking);
    assert!(
        (20..=30).contains(&with_pair),
        "{with_pair} tracking steps with an RGB pair in 1 s of 30 Hz frames"
    );
    // The loss counts are the tracker's own: each re-initialisation after the first ends a loss,
    // the first initialisation searched at one candidate at least, and no more steps searched
    // than ran.
    let track = &json["table2"][0]["ours_track"];
    let count = |key: &str| {
        track[key]
            .as_u64()
            .unwrap_or_else(|| panic!("ours_track has no count {key:?}: {track}"))
    };
    let reinits = json["table2"][0]["ours_reinits"].as_u64().unwrap();
    assert!(
        reinits <= count("losses"),
        "{reinits} re-initialisations after {track}"
    );
    assert_eq!(
        count("losses"),
        count("lost_jump") + count("lost_unexplained") + count("lost_implausible")
    );
    assert!(count("init_candidates") >= 1, "{track}");
    assert!(
        count("init_rejected_fit") + count("init_rejected_right_eye") < count("init_candidates"),
        "every candidate rejected, yet the scene was tracked: {track}"
    );
    // Floor: scene a searches at its start only (a few steps of 500).
    assert!(
        count("searching_steps") * 20 < count("steps"),
        "searching on 5 % of the steps or more: {track}"
    );
    // The 640×480 run (DESIGN §6's second resolution) tracked at that size: its own row.
    let vga = &json["runtime"]["vga"];
    assert_eq!(
        (vga["width"].as_u64(), vga["height"].as_u64()),
        (Some(640), Some(480))
    );
    let vga_add = vga["add_s_pct"].as_f64().unwrap();
    let vga_steps = vga["timing"]["steps_per_s"].as_f64().unwrap();
    assert!(
        vga_add >= 60.0,
        "640x480 ADD(S)@0.1d {vga_add:.1} % below the 60 % floor"
    );
    assert!(
        vga_steps >= 25.0,
        "640x480: {vga_steps:.0} steps/s below the 25 steps/s floor"
    );
    // The report has every table the quick run promises, and the plots are real PNGs.
    let md = std::fs::read_to_string(out.join("bench.md")).unwrap();
    for needle in [
        "Table II",
        "| a | Baseline |",
        "| a | PoseStreamer |",
        "Track losses",
        "| Scene | steps searching % | losses |",
        "Runtime",
        "Steps/s",
        "## Runtime at 640x480",
        "| a, 640x480 |",
    ] {
        assert!(md.contains(needle), "bench.md lacks {needle:?}");
    }
    // Timings only compare on one machine: the report names the CPU and the architecture.
    let machine = json["runtime"]["machine"].as_str().unwrap();
    assert!(
        machine.ends_with(std::env::consts::ARCH),
        "runtime.machine {machine:?} does not name the architecture"
    );
    assert!(
        md.contains(&format!("Machine: {machine}.")),
        "bench.md does not name the machine {machine:?}"
    );
    for png in ["add_s_per_bin.png", "error_over_time_a.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png} is not a PNG");
    }
    let _ = std::fs::remove_dir_all(&out);
}
