//! Metric invariants on random poses: ADD-S ≤ ADD, symmetry only lowers `e_r`, the cube's symmetric
//! rotation error is bounded, a symmetric rotation leaves ADD-S of the vertices at zero.
#![allow(clippy::unwrap_used)]

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use posestreamer::metrics::*;
use posestreamer_tracker::symmetry::{Symmetry, SymmetryGroup};
use proptest::prelude::*;

/// The largest geodesic distance from any rotation to the cube's symmetry group (its covering radius in
/// SO(3), 62.80°), degrees.
const CUBE_MAX_SYMMETRIC_DEG: f64 = 62.81;

fn cube_vertices_only() -> Model {
    let mut v = Vec::new();
    for i in 0..8 {
        let s = |b: u32| if i & (1 << b) != 0 { 0.05f32 } else { -0.05 };
        v.push([s(0), s(1), s(2)]);
    }
    Model::from_mesh(&v, &[]).unwrap()
}

fn rotation() -> impl Strategy<Value = UnitQuaternion<f64>> {
    (
        prop::array::uniform3(-1.0f64..1.0),
        0.0f64..std::f64::consts::PI,
    )
        .prop_filter_map("degenerate axis", |(a, angle)| {
            let v = Vector3::from(a);
            (v.norm() > 0.05)
                .then(|| UnitQuaternion::from_axis_angle(&Unit::new_normalize(v), angle))
        })
}

proptest! {
    #[test]
    fn invariants(
        r_gt in rotation(),
        r_est in rotation(),
        t in prop::array::uniform3(-0.1f64..0.1),
    ) {
        let m = cube_vertices_only();
        let gt = Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), r_gt);
        let est = Isometry3::from_parts(Translation3::new(t[0], t[1], 1.0 + t[2]), r_est);
        prop_assert!(add_s(&m, &est, &gt) <= add(m.points(), &est, &gt) + 1e-12);
        let cube = SymmetryGroup::new(Symmetry::Cube);
        let none = SymmetryGroup::new(Symmetry::None);
        let e_sym = rotation_error_deg(&r_est, &r_gt, &cube);
        let e_none = rotation_error_deg(&r_est, &r_gt, &none);
        prop_assert!(e_sym <= e_none + 1e-9);
        prop_assert!(e_sym <= CUBE_MAX_SYMMETRIC_DEG, "{e_sym}");
        // Any cube symmetry applied to the truth: zero ADD-S on the vertices, zero symmetric e_r.
        for s in cube.rotations() {
            let sym = Isometry3::from_parts(gt.translation, r_gt * s);
            prop_assert!(add_s(&m, &sym, &gt) < 1e-7);
            prop_assert!(rotation_error_deg(&sym.rotation, &r_gt, &cube) < 1e-5);
        }
    }
}
