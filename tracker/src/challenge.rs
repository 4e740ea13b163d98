//! Challengers: the tracked pose of an object without symmetry, seen turned about a principal axis.
//!
//! An untextured object's outline is often explained almost as well by the object turned about one
//! of its principal axes: half a turn (an L-block whose arms differ by a few centimetres, a wedge
//! whose ends are nearly alike) or a third of one (a prism whose cross-section is nearly regular).
//! A local refinement never crosses from one such basin to the other, so a track that started in
//! the wrong one (a close call at initialisation, or a fast spin) stays there with a residual that
//! looks fine. So the tracker refines one challenger per step, its refined pose turned by the next
//! of these rotations (or, when a pass of the grid scan ends, by the scan's best turn, see
//! [`crate::init::Initialiser::scan_turn`]), and a challenger that scores better by a margin
//! replaces the tracked pose (and turns the pose history with it, see
//! [`crate::amq::Amq::turn_object`]).
//!
//! A symmetric object (the cube) has none: its turns are its symmetries, poses the metric treats as
//! one.

use nalgebra::{Unit, UnitQuaternion};

use crate::model::Mesh;
use crate::symmetry::Symmetry;

/// Turns per principal axis: half a turn and a third of one either way.
const TURNS_PER_AXIS: usize = 3;

/// The most challenger turns a model has (three per principal axis).
pub const MAX_CHALLENGERS: usize = 3 * TURNS_PER_AXIS;

/// The object-frame turns a tracked pose is challenged with, tried in turn.
#[derive(Clone, Debug)]
pub struct Challengers {
    turns: heapless::Vec<UnitQuaternion<f64>, MAX_CHALLENGERS>,
    next: usize,
}

impl Challengers {
    /// The turns of `mesh`: about each principal axis by 180° and ±120°; none for a symmetric mesh.
    pub fn new(mesh: &Mesh) -> Self {
        let mut turns = heapless::Vec::new();
        if mesh.symmetry() == Symmetry::None {
            let third = core::f64::consts::TAU / 3.0;
            for axis in mesh.principal_axes() {
                let axis = Unit::new_normalize(axis);
                for angle in [core::f64::consts::PI, third, -third] {
                    // Cannot fail: three turns for each of three axes is the capacity.
                    let _ = turns.push(UnitQuaternion::from_axis_angle(&axis, angle));
                }
            }
        }
        Self { turns, next: 0 }
    }

    /// Every turn, in the order they are tried.
    pub fn turns(&self) -> &[UnitQuaternion<f64>] {
        &self.turns
    }

    /// The next turn to try (cycling), or `None` when the model has none.
    pub fn next_turn(&mut self) -> Option<UnitQuaternion<f64>> {
        let turn = *self.turns.get(self.next)?;
        self.next = (self.next + 1) % self.turns.len();
        Some(turn)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cube_has_no_challengers_and_an_l_block_nine_about_its_principal_axes() {
        let mut cube = Challengers::new(&Mesh::cube(0.05));
        assert!(cube.turns().is_empty());
        assert_eq!(cube.next_turn(), None);

        let mesh = crate::model::test_meshes::lblock();
        let mut c = Challengers::new(&mesh);
        assert_eq!(c.turns().len(), MAX_CHALLENGERS);
        let axes = mesh.principal_axes();
        for (k, turn) in c.turns().iter().enumerate() {
            let (axis, angle) = turn.axis_angle().unwrap();
            let want = if k % 3 == 0 { 180.0 } else { 120.0 };
            assert!(
                (angle.to_degrees() - want).abs() < 1e-9,
                "turn {k}: {angle}"
            );
            assert!(axis.dot(&axes[k / 3]).abs() > 1.0 - 1e-12, "turn {k}: axis");
        }
        // Tried in turn, cycling.
        let first: Vec<_> = (0..MAX_CHALLENGERS + 1)
            .map(|_| c.next_turn().unwrap())
            .collect();
        assert_eq!(first[0], c.turns()[0]);
        assert_eq!(first[MAX_CHALLENGERS], c.turns()[0]);
        assert_eq!(first[4], c.turns()[4]);
    }
}
