//! AMQ (Algorithm 1): FIFO order and capacity against a model, the manifold blend across the ±180° seam
//! and near gimbal lock, the Euler blend's wrap problem, symmetric equivalents, N = 0.
#![allow(clippy::unwrap_used)]

use std::collections::VecDeque;
use std::f64::consts::FRAC_PI_2;

use nalgebra::{Unit, UnitQuaternion, Vector3};
use posestreamer_tracker::amq::{Amq, AmqBlend, AMQ_MAX_LEN};
use posestreamer_tracker::symmetry::Symmetry;
use proptest::prelude::*;

fn axis_angle(axis: [f64; 3], deg: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Unit::new_normalize(Vector3::from(axis)), deg.to_radians())
}

fn deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b).to_degrees()
}

/// The closed form of Algorithm 1 about a common axis: start weight α^m, entry j before the newest
/// (1 − α)·α^j; used as the model for the Euler mode about z.
fn model_angle(start: f64, entries: &[f64], alpha: f64) -> f64 {
    let m = entries.len();
    let mut v = start * alpha.powi(m as i32);
    for (k, e) in entries.iter().enumerate() {
        let j = m - 1 - k;
        v += (1.0 - alpha) * alpha.powi(j as i32) * e;
    }
    v
}

proptest! {
    #[test]
    fn fifo_order_and_capacity_match_a_model(
        len in 0usize..=AMQ_MAX_LEN,
        ops in proptest::collection::vec((0u8..10, -170.0f64..170.0), 0..60),
    ) {
        let mut amq = Amq::new(len, 0.5, AmqBlend::Manifold, Symmetry::None).unwrap();
        let mut model: VecDeque<f64> = VecDeque::new();
        for (op, angle) in ops {
            if op == 0 {
                amq.clear();
                model.clear();
            } else {
                amq.push(axis_angle([0.0, 0.0, 1.0], angle));
                if len > 0 {
                    if model.len() == len {
                        model.pop_front();
                    }
                    model.push_back(angle);
                }
            }
            prop_assert_eq!(amq.len(), model.len());
            prop_assert!(amq.len() <= len);
            for (q, a) in amq.iter().zip(&model) {
                prop_assert!(deg(q, &axis_angle([0.0, 0.0, 1.0], *a)) < 1e-9);
            }
        }
    }

    #[test]
    fn euler_mode_about_z_is_the_closed_form(
        len in 1usize..=AMQ_MAX_LEN,
        alpha in 0.0f64..=1.0,
        start in -60.0f64..60.0,
        entries in proptest::collection::vec(-60.0f64..60.0, 0..12),
    ) {
        let mut amq = Amq::new(len, alpha, AmqBlend::Euler, Symmetry::None).unwrap();
        for e in &entries {
            amq.push(axis_angle([0.0, 0.0, 1.0], *e));
        }
        let kept = &entries[entries.len().saturating_sub(len)..];
        let expected = model_angle(start, kept, alpha);
        let p = amq.pivot(Some(&axis_angle([0.0, 0.0, 1.0], start))).unwrap();
        prop_assert!(deg(&p, &axis_angle([0.0, 0.0, 1.0], expected)) < 1e-6);
    }

    #[test]
    fn manifold_pivot_stays_inside_the_inputs_spread(
        axis in prop::array::uniform3(-1.0f64..1.0),
        centre_deg in -180.0f64..180.0,
        spread in prop::collection::vec(-10.0f64..10.0, 1..8),
        alpha in 0.0f64..=1.0,
    ) {
        prop_assume!(Vector3::from(axis).norm() > 0.1);
        // Rotations scattered within ±10° of an arbitrary centre (any axis, including the ±180° seam).
        let centre = axis_angle(axis, centre_deg);
        let mut amq = Amq::new(AMQ_MAX_LEN, alpha, AmqBlend::Manifold, Symmetry::None).unwrap();
        for (k, s) in spread.iter().enumerate() {
            let wobble = axis_angle([1.0, k as f64, 0.5], *s);
            amq.push(centre * wobble);
        }
        let p = amq.pivot(Some(&centre)).unwrap();
        prop_assert!(deg(&p, &centre) <= 10.0 + 1e-6, "pivot {} deg from the centre", deg(&p, &centre));
    }
}

#[test]
fn len_zero_returns_the_current_rotation() {
    for blend in [AmqBlend::Euler, AmqBlend::Manifold] {
        let mut amq = Amq::new(0, 0.3, blend, Symmetry::Cube).unwrap();
        amq.push(axis_angle([1.0, 0.0, 0.0], 40.0));
        assert_eq!(amq.len(), 0);
        let cur = axis_angle([0.3, 1.0, 0.2], 77.0);
        let p = amq.pivot(Some(&cur)).unwrap();
        assert!(deg(&p, &cur) < 1e-9, "{blend:?}");
        assert!(amq.pivot(None).is_none());
    }
}

#[test]
fn without_current_the_oldest_entry_starts_the_fold() {
    let mut amq = Amq::new(3, 0.5, AmqBlend::Euler, Symmetry::None).unwrap();
    for a in [10.0, 20.0, 40.0] {
        amq.push(axis_angle([0.0, 0.0, 1.0], a));
    }
    // start 10 (oldest), then 20 and 40: 0.25·10 + 0.25·20 + 0.5·40 = 27.5°.
    let p = amq.pivot(None).unwrap();
    assert!((p.angle().to_degrees() - 27.5).abs() < 1e-9);
}

#[test]
fn manifold_blend_crosses_the_180_degree_seam_euler_wraps() {
    // Yaw 179° and −179° are 2° apart. The manifold blend lands between them (at 180°); the paper's
    // Euler blend averages the angles to about 0°, half a turn from both: the wrap problem.
    let a = axis_angle([0.0, 0.0, 1.0], 179.0);
    let b = axis_angle([0.0, 0.0, 1.0], -179.0);
    let half = axis_angle([0.0, 0.0, 1.0], 180.0);
    let mut manifold = Amq::new(1, 0.5, AmqBlend::Manifold, Symmetry::None).unwrap();
    manifold.push(b);
    let p = manifold.pivot(Some(&a)).unwrap();
    assert!(
        deg(&p, &half) < 1e-6,
        "manifold pivot {} deg from 180°",
        deg(&p, &half)
    );

    let mut euler = Amq::new(1, 0.5, AmqBlend::Euler, Symmetry::None).unwrap();
    euler.push(b);
    let e = euler.pivot(Some(&a)).unwrap();
    assert!(
        deg(&e, &a) > 170.0,
        "Euler pivot should wrap, got {} deg from the input",
        deg(&e, &a)
    );
}

#[test]
fn manifold_blend_is_stable_near_gimbal_lock() {
    // Two rotations 2° apart with pitch ≈ 90°: their roll/yaw angles are far apart (gimbal lock).
    let base = UnitQuaternion::from_euler_angles(0.0, FRAC_PI_2 - 0.002, 0.0);
    let a = base * axis_angle([0.0, 0.0, 1.0], 1.0);
    let b = base * axis_angle([1.0, 0.0, 0.0], -1.0) * axis_angle([0.0, 1.0, 0.0], 1.5);
    let ea = a.euler_angles();
    let eb = b.euler_angles();
    assert!(deg(&a, &b) < 3.0);
    let mut amq = Amq::new(4, 0.5, AmqBlend::Manifold, Symmetry::None).unwrap();
    amq.push(b);
    amq.push(a);
    amq.push(b);
    let p = amq.pivot(Some(&a)).unwrap();
    assert!(
        deg(&p, &a) < 3.0 && deg(&p, &b) < 3.0,
        "{} {}",
        deg(&p, &a),
        deg(&p, &b)
    );
    // Document the Euler mode's behaviour here: the roll/yaw split is arbitrary near the lock.
    let mut euler = Amq::new(4, 0.5, AmqBlend::Euler, Symmetry::None).unwrap();
    euler.push(b);
    euler.push(a);
    euler.push(b);
    let e = euler.pivot(Some(&a)).unwrap();
    eprintln!(
        "gimbal lock: euler(a) = {ea:?}, euler(b) = {eb:?}; Euler pivot {:.2}° from a, manifold {:.2}°",
        deg(&e, &a),
        deg(&p, &a)
    );
}

#[test]
fn symmetric_equivalents_are_blended_as_one_rotation() {
    // A cube: the stored rotations are the current one turned by 90° / 180° about cube axes plus a small
    // wobble; as observations they are the same pose, so the pivot stays near the current estimate.
    let cur = axis_angle([0.2, 0.9, 0.4], 63.0);
    let mut amq = Amq::new(4, 0.5, AmqBlend::Manifold, Symmetry::Cube).unwrap();
    amq.push(cur * axis_angle([1.0, 0.0, 0.0], 90.0) * axis_angle([0.0, 1.0, 0.0], 2.0));
    amq.push(cur * axis_angle([0.0, 0.0, 1.0], 180.0) * axis_angle([0.0, 0.0, 1.0], -2.0));
    amq.push(cur * axis_angle([0.0, 1.0, 0.0], -90.0));
    let p = amq.pivot(Some(&cur)).unwrap();
    assert!(
        deg(&p, &cur) < 2.0,
        "pivot {} deg from the current estimate",
        deg(&p, &cur)
    );

    // The same queue without the symmetry blends genuinely different rotations: far off.
    let mut plain = Amq::new(4, 0.5, AmqBlend::Manifold, Symmetry::None).unwrap();
    for q in amq.iter() {
        plain.push(*q);
    }
    let q = plain.pivot(Some(&cur)).unwrap();
    assert!(
        deg(&q, &cur) > 20.0,
        "without symmetry {} deg",
        deg(&q, &cur)
    );
}

#[test]
fn sign_of_the_stored_quaternion_does_not_matter() {
    let cur = axis_angle([0.0, 1.0, 0.0], 30.0);
    let q = axis_angle([0.0, 1.0, 0.0], 50.0);
    let neg = UnitQuaternion::new_unchecked(-q.into_inner());
    let mut a = Amq::new(1, 0.5, AmqBlend::Manifold, Symmetry::None).unwrap();
    let mut b = a.clone();
    a.push(q);
    b.push(neg);
    let pa = a.pivot(Some(&cur)).unwrap();
    let pb = b.pivot(Some(&cur)).unwrap();
    assert!(deg(&pa, &pb) < 1e-9);
    assert!((deg(&pa, &cur) - 10.0).abs() < 0.01);
}
