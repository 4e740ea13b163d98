//! The RPF step and the initial search allocate nothing after construction (counting allocator).
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use posestreamer_hal::StereoCalib;
use posestreamer_tracker::init::{InitConfig, Initialiser};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::raster::{Camera, Passes, Rasterizer, RenderTarget};
use posestreamer_tracker::rpf::{Distribution, Observation, Rpf, RpfConfig};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only allocations of the test's own thread count (the harness may allocate on others).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTING.with(std::cell::Cell::get) {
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
        // SAFETY: forwards to the system allocator with the caller's arguments.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

const CALIB: StereoCalib = StereoCalib {
    width: 346,
    height: 260,
    fx: 300.0,
    fy: 300.0,
    cx: 172.5,
    cy: 129.5,
    baseline_m: 0.1,
};

#[test]
fn steps_and_initialisation_do_not_allocate() {
    let mesh = Mesh::cube(0.057);
    let truth = Isometry3::from_parts(
        Translation3::new(0.02, -0.01, 0.45),
        UnitQuaternion::from_euler_angles(0.4, -0.6, 0.3),
    );
    let mut t = RenderTarget::new(CALIB.width, CALIB.height);
    let mut r = Rasterizer::new(&mesh, 64);
    r.render(
        &mesh,
        &truth,
        &Camera::from_calib(&CALIB),
        &mut t,
        Passes::ALL,
    );
    let edges = t.edges().to_vec();
    let counts: Vec<i16> = edges.iter().map(|&e| i16::from(e)).collect();
    let mut obs = Observation::new(CALIB.width, CALIB.height);
    let mut rpfs: Vec<Rpf> = [
        Distribution::Uniform,
        Distribution::Gaussian,
        Distribution::Laplace,
        Distribution::Beta,
        Distribution::Stratified,
    ]
    .into_iter()
    .map(|d| {
        Rpf::new(
            RpfConfig {
                distribution: d,
                ..RpfConfig::default()
            },
            CALIB,
            &mesh,
        )
    })
    .collect();
    let mut init = Initialiser::new(InitConfig::default(), CALIB, &mesh);
    COUNTING.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    for k in 0..20 {
        obs.set_from_event_counts(&counts, CALIB.width, CALIB.height)
            .unwrap();
        let c = truth.translation.vector * (1.0 + 0.01 * f64::from(k % 5));
        for rpf in &mut rpfs {
            std::hint::black_box(rpf.step(&obs, c, truth.rotation));
        }
    }
    std::hint::black_box(init.initialise(&obs, truth.translation.vector));
    let after = ALLOCS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(false));
    assert_eq!(after - before, 0, "allocations during steps");
}
