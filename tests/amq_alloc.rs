//! AMQ never allocates: construction, push, pivot and clear over many steps (counting allocator).
#![allow(clippy::unwrap_used)]

use nalgebra::{UnitQuaternion, Vector3};
use posestreamer_tracker::amq::{Amq, AmqBlend};
use posestreamer_tracker::symmetry::Symmetry;

#[path = "support/alloc_counter.rs"]
mod alloc_counter;
use alloc_counter::counting;

#[test]
fn amq_does_not_allocate() {
    let mut checksum = 0.0;
    let ((), allocs) = counting(|| {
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
    });
    assert!(checksum.is_finite());
    assert_eq!(allocs, 0, "AMQ allocated {allocs} times");
}
