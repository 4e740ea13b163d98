//! The benchmark's non-cube objects are scored with ADD (no symmetry), so they must have no
//! rotational symmetry, not even nearly: an untextured object that a rotation maps onto itself
//! looks the same in both poses, and ADD would then score an ambiguity no sensor can resolve.
//!
//! A rotation that maps a polyhedron onto itself maps vertices onto vertices, so every candidate
//! is fixed by where it sends two non-collinear vertex directions. For each shipped object the
//! test finds the candidate (at least 10° from identity) that brings the vertex set closest to
//! itself and asserts it still leaves a vertex farther than 5 mm from any other (ADD@0.1d
//! accepts about 10 mm: a near-symmetry well under that is an ambiguity too).
#![allow(clippy::unwrap_used)]

use nalgebra::{Matrix3, Vector3};
use std::path::Path;

/// Least worst-vertex mismatch a rotation ≥ 10° may leave, metres.
const MIN_MISMATCH_M: f64 = 0.005;

/// A right-handed frame whose first axis is `a` and whose third is normal to `a` and `b`.
fn frame(a: Vector3<f64>, b: Vector3<f64>) -> Option<Matrix3<f64>> {
    let c = a.cross(&b);
    if a.norm() < 1e-9 || c.norm() < 1e-9 * a.norm() * b.norm().max(1e-9) {
        return None;
    }
    let e1 = a.normalize();
    let e3 = c.normalize();
    Some(Matrix3::from_columns(&[e1, e3.cross(&e1), e3]))
}

/// The least, over rotations at least 10° from identity that send two vertices onto two vertices
/// of the same distances from the origin, of the largest distance from a rotated vertex to the
/// nearest vertex (metres), and that rotation's angle (degrees).
fn closest_self_map(v: &[Vector3<f64>]) -> (f64, f64) {
    let mut best = (f64::INFINITY, 0.0);
    let same = |a: &Vector3<f64>, b: &Vector3<f64>| (a.norm() - b.norm()).abs() < 0.01;
    for (i, a) in v.iter().enumerate() {
        for (j, b) in v.iter().enumerate() {
            let Some(from) = frame(*a, *b).filter(|_| i != j) else {
                continue;
            };
            for c in v.iter().filter(|c| same(a, c)) {
                for d in v.iter().filter(|d| same(b, d)) {
                    let Some(to) = frame(*c, *d) else { continue };
                    let r = to * from.transpose();
                    let angle = ((r.trace() - 1.0) / 2.0)
                        .clamp(-1.0, 1.0)
                        .acos()
                        .to_degrees();
                    if angle < 10.0 {
                        continue;
                    }
                    let mismatch = v
                        .iter()
                        .map(|p| {
                            let q = r * p;
                            v.iter()
                                .map(|o| (q - o).norm())
                                .fold(f64::INFINITY, f64::min)
                        })
                        .fold(0.0, f64::max);
                    if mismatch < best.0 {
                        best = (mismatch, angle);
                    }
                }
            }
        }
    }
    best
}

fn vertices(name: &str) -> Vec<Vector3<f64>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("firmware-config/objects")
        .join(name);
    let mesh = posestreamer_drivers::mesh::load_mesh(&path).unwrap();
    mesh.positions
        .iter()
        .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect()
}

#[test]
fn the_cube_is_found_symmetric() {
    // The check must see a symmetry where there is one: the cube maps onto itself exactly.
    let s = 0.05;
    let cube: Vec<_> = (0..8)
        .map(|k| {
            let sign = |bit: i32| if k & bit == 0 { -s } else { s };
            Vector3::new(sign(1), sign(2), sign(4))
        })
        .collect();
    let (mismatch, angle) = closest_self_map(&cube);
    assert!(mismatch < 1e-9 && angle >= 10.0, "{mismatch} m at {angle}°");
}

#[test]
fn shipped_objects_have_no_rotational_symmetry() {
    for name in ["lblock.obj", "wedge.obj"] {
        let v = vertices(name);
        let centroid = v.iter().sum::<Vector3<f64>>() / v.len() as f64;
        assert!(centroid.norm() < 1e-4, "{name}: origin off the centroid");
        let (mismatch, angle) = closest_self_map(&v);
        println!(
            "{name}: closest self-map leaves {:.1} mm at {angle:.0}°",
            mismatch * 1e3
        );
        assert!(
            mismatch >= MIN_MISMATCH_M,
            "{name}: a {angle:.0}° rotation maps it onto itself within {:.1} mm",
            mismatch * 1e3
        );
    }
}
