//! AMQ never allocates: construction, push, pivot and clear over many steps (counting allocator).
#![allow(clippy::unwrap_used)]
// A counting global allocator needs `unsafe impl GlobalAlloc`; it only forwards to `System`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{UnitQuaternion, Vector3};
use posestreamer_tracker::amq::{Amq, AmqBlend};
use posestreamer_tracker::symmetry::Symmetry;

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// Forwards to the system allocator and counts the allocations.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn amq_does_not_allocate() {
    let before = ALLOCS.load(Ordering::Relaxed);
    let mut checksum = 0.0;
    for blend in [AmqBlend::Euler, AmqBlend::Manifold] {
        for symmetry in [Symmetry::None, Symmetry::Cube] {
            let mut amq = Amq::new(4, 0.6, blend, symmetry).unwrap();
            let first = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.1);
            let mut q = amq.pivot(Some(&first)).unwrap();
            for k in 0..2000 {
                let step = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.01 * k as f64);
                amq.push(step * q);
                q = amq.pivot(None).unwrap();
                if k % 500 == 499 {
                    amq.clear();
                }
                checksum += q.w;
            }
        }
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    assert!(checksum.is_finite());
    assert_eq!(after - before, 0, "AMQ allocated {} times", after - before);
}
