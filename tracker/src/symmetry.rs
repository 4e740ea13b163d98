//! Rotational symmetry of the tracked object: equivalent rotations, the nearest equivalent of a
//! rotation and the symmetry-aware angle between two rotations.
//!
//! Rotations are `UnitQuaternion<f64>` mapping object to camera coordinates; a symmetry `S` of the object
//! (`S · p_obj` is the same shape) makes `R` and `R · S` the same observed pose.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

/// Number of proper rotations of a cube (the octahedral group).
pub const CUBE_ROTATION_COUNT: usize = 24;

/// The rotational symmetry group of an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Symmetry {
    /// No symmetry: only the identity.
    #[default]
    None,
    /// A cube centred at the origin with faces normal to the axes: 24 rotations.
    Cube,
}

/// A fixed-capacity list of the rotations of a symmetry group.
#[derive(Clone, Debug)]
pub struct SymmetryGroup {
    rotations: [UnitQuaternion<f64>; CUBE_ROTATION_COUNT],
    len: usize,
}

impl SymmetryGroup {
    /// The group of `symmetry` (identity first).
    pub fn new(symmetry: Symmetry) -> Self {
        let mut rotations = [UnitQuaternion::identity(); CUBE_ROTATION_COUNT];
        let len = match symmetry {
            Symmetry::None => 1,
            Symmetry::Cube => {
                let mut n = 1;
                // Signed permutation matrices with determinant +1, identity excluded (already first).
                const PERMS: [[usize; 3]; 6] = [
                    [0, 1, 2],
                    [0, 2, 1],
                    [1, 0, 2],
                    [1, 2, 0],
                    [2, 0, 1],
                    [2, 1, 0],
                ];
                for perm in PERMS {
                    for signs in 0..8u8 {
                        let mut m = Matrix3::zeros();
                        for (row, &col) in perm.iter().enumerate() {
                            m[(row, col)] = if signs & (1 << row) != 0 { -1.0 } else { 1.0 };
                        }
                        if m.determinant() < 0.0 || m == Matrix3::identity() {
                            continue;
                        }
                        let r = Rotation3::from_matrix_unchecked(m);
                        rotations[n] = UnitQuaternion::from_rotation_matrix(&r);
                        n += 1;
                    }
                }
                n
            }
        };
        Self { rotations, len }
    }

    /// The rotations of the group (object frame), identity first.
    pub fn rotations(&self) -> &[UnitQuaternion<f64>] {
        &self.rotations[..self.len]
    }

    /// The equivalent of `r` (`r · S` for a group element S) closest to `reference`.
    pub fn nearest_equivalent(
        &self,
        r: &UnitQuaternion<f64>,
        reference: &UnitQuaternion<f64>,
    ) -> UnitQuaternion<f64> {
        let mut best = *r;
        let mut best_dot = -1.0;
        for s in self.rotations() {
            let c = r * s;
            let dot = c.coords.dot(&reference.coords).abs();
            if dot > best_dot {
                best_dot = dot;
                best = c;
            }
        }
        best
    }

    /// The smallest geodesic angle between `a` and any equivalent of `b`, radians (0..=π).
    pub fn angle(&self, a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
        a.angle_to(&self.nearest_equivalent(b, a))
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn cube_group_has_24_distinct_rotations_closed_under_product() {
        let g = SymmetryGroup::new(Symmetry::Cube);
        let rs = g.rotations();
        assert_eq!(rs.len(), 24);
        for (i, a) in rs.iter().enumerate() {
            for b in &rs[i + 1..] {
                assert!(a.angle_to(b) > 0.1, "duplicate rotation");
            }
            for b in rs {
                let c = a * b;
                assert!(rs.iter().any(|r| r.angle_to(&c) < 1e-9), "not closed");
            }
        }
        assert_eq!(SymmetryGroup::new(Symmetry::None).rotations().len(), 1);
    }

    #[test]
    fn angle_is_modulo_symmetry() {
        let g = SymmetryGroup::new(Symmetry::Cube);
        let a = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.3);
        let quarter =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), core::f64::consts::FRAC_PI_2);
        let b = a * quarter * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.05);
        assert!((g.angle(&a, &b) - 0.05).abs() < 1e-9);
        let none = SymmetryGroup::new(Symmetry::None);
        assert!(none.angle(&a, &b) > 1.5);
        // The largest symmetric distance of a cube is well below 180°.
        let far = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::FRAC_PI_4);
        assert!(
            (g.angle(&UnitQuaternion::identity(), &far) - core::f64::consts::FRAC_PI_4).abs()
                < 1e-9
        );
    }
}
