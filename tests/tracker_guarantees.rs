//! The end-to-end tracker's guarantees on a simulated sequence: no heap allocation per step after
//! construction (counting allocator over ≥ 1000 steps), a core within 16 MiB, bit-identical poses
//! for two runs, and lost / re-initialised / tracking flags that make sense.
#![allow(clippy::unwrap_used)]

use std::sync::OnceLock;

use posestreamer::cmd::bench::VGA_CALIB;
use posestreamer::heap;
use posestreamer::recording::Recording;
use posestreamer::runner::Runner;
use posestreamer_hal::{ManualClock, PoseFlags, PoseSample, StereoCalib};
use posestreamer_sim::{SceneKind, SimConfig, SimRig};
use posestreamer_tracker::budget::{Budgets, OverrunPolicy};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::pipeline::{Tracker, TrackerConfig};
use posestreamer_tracker::symmetry::Symmetry;

#[path = "support/alloc_counter.rs"]
mod alloc_counter;
use alloc_counter::counting;

struct Fixture {
    recording: Recording,
    calib: StereoCalib,
    mesh: Mesh,
}

/// 2.2 s of scene a (≥ 1000 steps of 2 ms), simulated once for every test of this file; the cube
/// with its face colours, so that every RGB pair is also judged by colour.
fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let rig = SimRig::new(SimConfig::new(SceneKind::A, 3).with_seconds(2.2)).unwrap();
        let calib = rig.calib();
        let m = rig.model().clone();
        let (frames, l, r, _truth) = rig.split();
        let recording = Recording::record(frames, l, r, |_| {}).unwrap();
        let colours = m
            .face_colors
            .as_deref()
            .expect("the simulated cube has face colours");
        let mesh = Mesh::from_triangles(&m.positions, &m.triangles, Symmetry::Cube)
            .and_then(|mesh| mesh.with_face_colours(colours))
            .unwrap();
        Fixture {
            recording,
            calib,
            mesh,
        }
    })
}

fn config() -> TrackerConfig {
    // A fake clock and generous budgets: the poses must not depend on timing anyway (policy report).
    TrackerConfig {
        budgets: Budgets {
            policy: OverrunPolicy::Report,
            ..Budgets::default()
        },
        ..TrackerConfig::default()
    }
}

/// DESIGN.md §6's memory bound of the core.
const CORE_MAX_BYTES: u64 = 16 * 1024 * 1024;

/// The cube's core on the default rig (346×260) and on 640×480 cameras of the same field of view
/// (as `bench` runs them): the heap the tracker holds after construction, plus the tracker itself,
/// within [`CORE_MAX_BYTES`]. `bench` reports the largest of its objects' at both sizes (at
/// 640×480 an object without symmetry, whose initialiser keeps 24 times the cube's grid
/// templates, holds 0.9 MiB more than the cube: over the bound).
#[test]
fn the_core_fits_in_16_mib_at_346x260_and_640x480() {
    let f = fixture();
    // The counter measures: a vector holds its bytes until it is dropped.
    let (v, used) = heap::measure(|| vec![0u8; 1000]);
    assert_eq!(used.map(|u| (u.allocations, u.net_bytes)), Some((1, 1000)));
    assert_eq!(
        heap::measure(|| drop(v)).1.map(|u| u.net_bytes),
        Some(-1000)
    );
    for calib in [f.calib, VGA_CALIB] {
        let (tracker, used) = heap::measure(|| Tracker::new(config(), calib, &f.mesh).unwrap());
        let held = used.unwrap().net_bytes;
        let core = held as u64 + std::mem::size_of_val(&tracker) as u64;
        let size = format!("{}x{}", calib.width, calib.height);
        println!("core {:.2} MiB at {size}", core as f64 / (1024.0 * 1024.0));
        // It holds at least both eyes' distance transforms (f32 per pixel): the count is the
        // buffers'.
        let pixels = u64::from(calib.width) * u64::from(calib.height);
        assert!(held as u64 >= 2 * 4 * pixels, "{held} bytes held at {size}");
        assert!(
            core <= CORE_MAX_BYTES,
            "core {core} bytes > {CORE_MAX_BYTES} at {size}"
        );
    }
}

/// Runs the tracker over the fixture; returns every sample and the allocations counted during steps.
fn run_once() -> (Vec<PoseSample>, u64) {
    run_with(config())
}

fn run_with(config: TrackerConfig) -> (Vec<PoseSample>, u64) {
    let f = fixture();
    let mut tracker = Tracker::new(config, f.calib, &f.mesh).unwrap();
    let (frames, l, r) = f.recording.sources();
    let mut runner = Runner::new(frames, l, r, 2000, 20_000, 0);
    let mut clock = ManualClock::new(0, 7);
    let mut samples = Vec::with_capacity(4096);
    let mut allocs = 0;
    loop {
        let (out, n) = counting(|| runner.step(&mut tracker, &mut clock).unwrap());
        allocs += n;
        let Some(out) = out else { break };
        samples.push(out.sample);
    }
    (samples, allocs)
}

#[test]
fn steps_allocate_nothing_after_construction() {
    // The counter counts: one vector is one allocation.
    assert_eq!(counting(|| std::hint::black_box(vec![0u8; 16])).1, 1);
    let (samples, allocs) = run_once();
    assert!(samples.len() >= 1000, "only {} steps", samples.len());
    let tracked = samples
        .iter()
        .filter(|s| s.flags.contains(PoseFlags::TRACKING))
        .count();
    assert!(
        tracked > samples.len() / 2,
        "tracking on {tracked} of {} steps",
        samples.len()
    );
    assert_eq!(
        allocs,
        0,
        "{allocs} heap allocations in {} steps",
        samples.len()
    );
}

fn assert_bit_identical(a: &[PoseSample], b: &[PoseSample]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.t_us, y.t_us);
        assert_eq!(
            x.flags.0 & !PoseFlags::BUDGET_OVERRUN.0,
            y.flags.0 & !PoseFlags::BUDGET_OVERRUN.0
        );
        assert_eq!(
            x.position_m.map(f64::to_bits),
            y.position_m.map(f64::to_bits)
        );
        assert_eq!(
            x.orientation_wxyz.map(f64::to_bits),
            y.orientation_wxyz.map(f64::to_bits)
        );
        assert_eq!(x.confidence.to_bits(), y.confidence.to_bits());
    }
}

#[test]
fn two_runs_are_bit_identical() {
    let (a, _) = run_once();
    let (b, _) = run_once();
    assert_bit_identical(&a, &b);
}

/// The observation computed only in the region where the renders land gives the poses of the
/// whole-image observation, bit for bit (the region is a speed-up, not an approximation). On this
/// sequence the two rules that count the region's own events (see the pipeline's module docs)
/// decide as they do over the whole image.
#[test]
fn region_observation_matches_the_whole_image() {
    let (a, _) = run_once();
    let (b, _) = run_with(TrackerConfig {
        observation_region: false,
        ..config()
    });
    assert_bit_identical(&a, &b);
}

#[test]
fn flags_tell_lost_then_initialised_then_tracking() {
    let (s, _) = run_once();
    assert!(
        s[0].flags.contains(PoseFlags::LOST),
        "no pose before the first centre"
    );
    let init = s
        .iter()
        .position(|x| x.flags.contains(PoseFlags::REINITIALISED))
        .unwrap();
    assert!(s[init + 1..]
        .iter()
        .any(|x| x.flags.contains(PoseFlags::TRACKING)));
    for x in &s {
        let q = x.orientation_wxyz;
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((n - 1.0).abs() < 1e-9, "non-unit quaternion {q:?}");
        assert!((0.0..=1.0).contains(&x.confidence));
        assert!(!(x.flags.contains(PoseFlags::LOST) && x.flags.contains(PoseFlags::TRACKING)));
    }
}
