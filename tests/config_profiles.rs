//! Board profiles: every shipped profile validates, and broken ones are rejected naming file and key.
#![allow(clippy::unwrap_used)]

use posestreamer::profile::{Profile, ProfileError};
use std::path::{Path, PathBuf};

fn boards() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config/boards");
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

/// The default profile with one line replaced (or appended to a table when `old` is absent).
fn broken(old: &str, new: &str) -> String {
    let text = posestreamer::profile::DEFAULT_PROFILE_TOML;
    let start = text
        .find(old)
        .unwrap_or_else(|| panic!("{old:?} not in the default profile"));
    let end = start + text[start..].find('\n').unwrap();
    format!("{}{}{}", &text[..start], new, &text[end..])
}

fn reject(text: &str) -> String {
    let err = Profile::parse(text, Path::new("firmware-config/boards/x.toml")).unwrap_err();
    err.to_string()
}

#[test]
fn every_shipped_profile_validates() {
    let all = boards();
    assert!(
        all.len() >= 3,
        "expected sim-default and two edge profiles, found {all:?}"
    );
    for p in all {
        Profile::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    }
}

#[test]
fn default_file_matches_the_built_in_defaults() {
    assert_eq!(Profile::builtin_default(), Profile::default());
    // An empty profile is the default one: every key has a default.
    assert_eq!(
        Profile::parse("", Path::new("empty.toml")).unwrap(),
        Profile::default()
    );
}

#[test]
fn resolved_profile_round_trips_through_toml() {
    for p in boards() {
        let profile = Profile::load(&p).unwrap();
        let again = Profile::parse(&profile.to_toml(), &p).unwrap();
        assert_eq!(again, profile, "{}", p.display());
    }
}

#[test]
fn out_of_range_names_file_key_value_and_range() {
    let msg = reject(&broken("amq_len = 4", "amq_len = 99"));
    assert_eq!(
        msg,
        "firmware-config/boards/x.toml: tracker.amq_len = 99 is out of range 0..=8"
    );
    let msg = reject(&broken("rpf_hypotheses = 16", "rpf_hypotheses = 0"));
    assert!(
        msg.contains("tracker.rpf_hypotheses = 0 is out of range 1..=256"),
        "{msg}"
    );
    let msg = reject(&broken("lk_window_px = 21", "lk_window_px = 20"));
    assert!(msg.contains("tracker.lk_window_px = 20"), "{msg}");
    let msg = reject(&broken("occluders = 2", "occluders = 9"));
    assert!(
        msg.contains("sim.occluders = 9 is out of range 0..=8"),
        "{msg}"
    );
}

#[test]
fn nan_is_rejected_with_its_key() {
    let msg = reject(&broken("fx = 300.0", "fx = nan"));
    assert!(
        msg.contains("calibration.fx = NaN is out of range"),
        "{msg}"
    );
    let msg = reject(&broken("amq_alpha = 0.5", "amq_alpha = inf"));
    assert!(msg.contains("tracker.amq_alpha = inf"), "{msg}");
}

#[test]
fn wrong_type_names_the_key_and_line() {
    let text = broken("amq_len = 4", "amq_len = \"four\"");
    let err = Profile::parse(&text, Path::new("x.toml")).unwrap_err();
    match &err {
        ProfileError::Parse { key, line, .. } => {
            assert_eq!(key.as_deref(), Some("tracker.amq_len"));
            let expect = text.lines().position(|l| l.starts_with("amq_len")).unwrap() + 1;
            assert_eq!(*line, expect);
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    assert!(err.to_string().contains("tracker.amq_len"), "{err}");
    let msg = reject(&broken("baseline_m = 0.1", "baseline_m = [0.1]"));
    assert!(msg.contains("calibration.baseline_m"), "{msg}");
}

#[test]
fn unknown_keys_are_errors() {
    let msg = reject(&broken("amq_len = 4", "amq_len = 4\namq_lenght = 4"));
    assert!(
        msg.contains("tracker.amq_lenght") && msg.contains("unknown field"),
        "{msg}"
    );
    let msg = reject("[trackr]\namq_len = 4\n");
    assert!(msg.contains("trackr"), "{msg}");
}

#[test]
fn missing_file_names_the_file() {
    let err = Profile::load(Path::new("firmware-config/boards/does-not-exist.toml")).unwrap_err();
    assert!(matches!(err, ProfileError::Read { .. }));
    assert!(err
        .to_string()
        .starts_with("firmware-config/boards/does-not-exist.toml: cannot read"));
}

#[test]
fn inconsistent_values_are_rejected() {
    let msg = reject(&broken("source = \"sim\"", "source = \"replay\""));
    assert!(msg.contains("sensors.replay_path"), "{msg}");
    let msg = reject(&broken(
        "rotation_wxyz = [1.0, 0.0, 0.0, 0.0]",
        "rotation_wxyz = [1.0, 0.5, 0.0, 0.0]",
    ));
    assert!(
        msg.contains("output.camera_to_world.rotation_wxyz"),
        "{msg}"
    );
    let msg = reject(&broken("min_features = 48", "min_features = 300"));
    assert!(
        msg.contains("tracker.min_features = 300 is out of range 1..=256"),
        "{msg}"
    );
    let msg = reject(&broken(
        "rpf_multistart_every_k = 1 ",
        "rpf_multistart_every_k = 1001 ",
    ));
    assert!(
        msg.contains("tracker.rpf_multistart_every_k = 1001 is out of range 0..=1000"),
        "{msg}"
    );
}

/// The profile restates the tracker crate's defaults (its f64 keys would print f32 noise if
/// derived): a change on one side alone fails here.
#[test]
fn built_in_profile_maps_to_the_tracker_defaults() {
    let from_profile = posestreamer::setup::tracker_config(&Profile::default());
    let defaults = posestreamer_tracker::pipeline::TrackerConfig::default();
    assert_eq!(from_profile.m3d, defaults.m3d);
    assert_eq!(from_profile.rpf, defaults.rpf);
    assert_eq!(from_profile.init, defaults.init);
    assert_eq!(
        (
            from_profile.amq_len,
            from_profile.amq_alpha,
            from_profile.rpf_every_k
        ),
        (defaults.amq_len, defaults.amq_alpha, defaults.rpf_every_k)
    );
    assert_eq!(from_profile.event_window_us, defaults.event_window_us);
    assert_eq!(from_profile.event_look_back_us, defaults.event_look_back_us);
}
