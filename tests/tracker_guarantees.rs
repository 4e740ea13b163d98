//! The end-to-end tracker's guarantees on a simulated sequence: no heap allocation per step after
//! construction (counting allocator over ≥ 1000 steps), bit-identical poses for two runs, and lost /
//! re-initialised / tracking flags that make sense.
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use posestreamer::recording::Recording;
use posestreamer::runner::Runner;
use posestreamer_hal::{ManualClock, PoseFlags, PoseSample, StereoCalib};
use posestreamer_sim::{SceneKind, SimConfig, SimRig};
use posestreamer_tracker::budget::{Budgets, OverrunPolicy};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::pipeline::{Tracker, TrackerConfig};
use posestreamer_tracker::symmetry::Symmetry;

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only the test thread's allocations count (the harness allocates on its own threads).
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTING.with(Cell::get) {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
    }
}

#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: forwards to the system allocator with the caller's layout.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: forwards to the system allocator with the caller's pointer and layout.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        // SAFETY: forwards to the system allocator with the caller's pointer, layout and size.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

struct Fixture {
    recording: Recording,
    calib: StereoCalib,
    mesh: Mesh,
}

/// 2.2 s of scene a (≥ 1000 steps of 2 ms), simulated once for every test of this file.
fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let rig = SimRig::new(SimConfig::new(SceneKind::A, 3).with_seconds(2.2)).unwrap();
        let calib = rig.calib();
        let m = rig.model().clone();
        let (frames, l, r, _truth) = rig.split();
        let recording = Recording::record(frames, l, r, |_| {}).unwrap();
        let mesh = Mesh::from_triangles(&m.positions, &m.triangles, Symmetry::Cube).unwrap();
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

/// Runs the tracker over the fixture; returns every sample and the allocations counted during steps.
fn run_once(count_allocs: bool) -> (Vec<PoseSample>, usize) {
    let f = fixture();
    let mut tracker = Tracker::new(config(), f.calib, &f.mesh).unwrap();
    let (frames, l, r) = f.recording.sources();
    let mut runner = Runner::new(frames, l, r, 2000, 20_000, 0);
    let mut clock = ManualClock::new(0, 7);
    let mut samples = Vec::with_capacity(4096);
    ALLOCS.store(0, Ordering::SeqCst);
    loop {
        COUNTING.with(|c| c.set(count_allocs));
        let out = runner.step(&mut tracker, &mut clock).unwrap();
        COUNTING.with(|c| c.set(false));
        let Some(out) = out else { break };
        samples.push(out.sample);
    }
    (samples, ALLOCS.load(Ordering::SeqCst))
}

#[test]
fn steps_allocate_nothing_after_construction() {
    let (samples, allocs) = run_once(true);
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

#[test]
fn two_runs_are_bit_identical() {
    let (a, _) = run_once(false);
    let (b, _) = run_once(false);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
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
fn flags_tell_lost_then_initialised_then_tracking() {
    let (s, _) = run_once(false);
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
