//! Adaptive pose memory queue (AMQ, the paper's Algorithm 1): the pivot rotation from the last N poses.
//!
//! Rotations are `UnitQuaternion<f64>` mapping object to left-camera coordinates.
//!
//! # What Algorithm 1 computes, as read here
//! The queue `M` holds the last `k = min(i, N)` refined rotations, oldest first (FIFO). The accumulator
//! `R̂'` starts at the current estimate (at the first frame the initial hypothesis `H(C)`; later whatever
//! the caller passes as `current`), then folds the queue from the oldest to the newest entry:
//! `R̂' ← α·R̂' + (1 − α)·M_n`. The line `a ← α^{n+1}` of the listing is the running weight that the start
//! value keeps after `n + 1` blends; the coefficient itself stays `α`. Closed form, with `m` blended
//! entries: the start value weighs `α^m`, the entry `j` places before the newest weighs `(1 − α)·α^j`, so
//! the weights of the history decay with age and sum to one with the start value's. `α = 1` returns the
//! current estimate, `α = 0` the newest entry; `N = 0` always returns the current estimate. Without a
//! current estimate the oldest entry is the start value.
//!
//! In the tracker loop (M3D → `pivot` → RPF → `push` of the refined rotation) there is no new rotation
//! before RPF: pass the initial hypothesis `H(C)` while the queue is empty (first frame, after a
//! re-initialisation) and `None` afterwards, or a motion-predicted rotation if one is available.
//!
//! # Carried forward (ours)
//! The blend trails a turning object: at α = 0.5, N = 4 the weights put the pivot about 1.6 steps
//! behind the prediction, 19° at the simulated scene a's fastest spin (12° per 2 ms step), and past
//! a cube's 45° half-symmetry the oldest entries even align to the wrong equivalent.
//! [`Amq::pivot_carried`] first turns each stored rotation forward to the current step at a rate
//! (the tracker passes [`Amq::mean_rate`], the history's own mean turn per step), so the blend
//! averages noise, not lag. With the identity rate it is Algorithm 1.
//!
//! # Blend modes
//! - [`AmqBlend::Euler`] is the paper's: every rotation becomes Euler angles (`E⁻¹`, nalgebra's
//!   roll-pitch-yaw, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`), the angles are blended component-wise and mapped
//!   back (`E`). It wraps: 179° and −179° of yaw blend to about 0°, half a turn away from both; near
//!   pitch ±90° (gimbal lock) roll and yaw are ill-defined and nearby rotations can have far-apart angles.
//! - [`AmqBlend::Manifold`] (default) blends unit quaternions: every entry is first replaced by its
//!   symmetric equivalent nearest the reference (the current estimate, else the newest entry) and its sign
//!   flipped into the reference's hemisphere; the same weights then form a weighted sum in R⁴ that is
//!   normalised (the weighted chordal mean). All terms lie in one hemisphere, so nothing wraps, and no
//!   angle parametrisation is involved, so nothing gimbal-locks.
//!
//! The symmetry mapping is applied in both modes when the object has a symmetry; with
//! [`Symmetry::None`] the Euler mode is exactly the paper's.
//!
//! The queue is a fixed-capacity `heapless::Deque`: nothing allocates, ever.

use core::fmt;

use heapless::Deque;
use nalgebra::{Quaternion, UnitQuaternion};

use crate::symmetry::{Symmetry, SymmetryGroup};

/// Largest supported queue length N (poses).
pub const AMQ_MAX_LEN: usize = 8;

/// Below this norm the blended quaternion is degenerate and the reference is returned instead.
const MIN_BLEND_NORM: f64 = 1e-9;

/// How the queue's rotations are blended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum AmqBlend {
    /// The paper's: component-wise blend of roll-pitch-yaw angles (wraps at ±180°, gimbal-locks).
    Euler,
    /// Weighted mean of sign-aligned, symmetry-aligned unit quaternions (default).
    #[default]
    Manifold,
}

/// Why an [`Amq`] could not be built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AmqError {
    /// The queue length is above [`AMQ_MAX_LEN`].
    LenTooLarge {
        /// The requested length, poses.
        len: usize,
    },
    /// The decay weight is not a number in `0..=1`.
    AlphaOutOfRange {
        /// The rejected value.
        alpha: f64,
    },
}

impl fmt::Display for AmqError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::LenTooLarge { len } => {
                write!(f, "AMQ length {len} is out of range 0..={AMQ_MAX_LEN}")
            }
            Self::AlphaOutOfRange { alpha } => {
                write!(f, "AMQ decay weight alpha = {alpha} is out of range 0..=1")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for AmqError {}

/// The adaptive pose memory queue: a FIFO of the last `len` rotations and the blend that yields the pivot.
#[derive(Clone, Debug)]
pub struct Amq {
    queue: Deque<UnitQuaternion<f64>, AMQ_MAX_LEN>,
    capacity: usize,
    alpha: f64,
    blend: AmqBlend,
    group: SymmetryGroup,
}

impl Amq {
    /// A queue of `len` rotations (0..=[`AMQ_MAX_LEN`]), decay weight `alpha` (0..=1), for an object with
    /// `symmetry`.
    pub fn new(
        len: usize,
        alpha: f64,
        blend: AmqBlend,
        symmetry: Symmetry,
    ) -> Result<Self, AmqError> {
        if len > AMQ_MAX_LEN {
            return Err(AmqError::LenTooLarge { len });
        }
        if !(0.0..=1.0).contains(&alpha) {
            return Err(AmqError::AlphaOutOfRange { alpha });
        }
        Ok(Self {
            queue: Deque::new(),
            capacity: len,
            alpha,
            blend,
            group: SymmetryGroup::new(symmetry),
        })
    }

    /// Appends the newest rotation; when the queue already holds `len` rotations the oldest is dropped
    /// (like `heapless::HistoryBuf`). With `len = 0` nothing is stored.
    pub fn push(&mut self, q: UnitQuaternion<f64>) {
        if self.capacity == 0 {
            return;
        }
        if self.queue.len() >= self.capacity {
            let _ = self.queue.pop_front();
        }
        // Cannot fail: the length is below `capacity ≤ AMQ_MAX_LEN` after the pop.
        let _ = self.queue.push_back(q);
    }

    /// Every stored rotation turned by `g` in the object frame (`q · g`): the history of a track
    /// whose estimate was replaced by the same object seen turned by `g`.
    pub fn turn_object(&mut self, g: &UnitQuaternion<f64>) {
        for q in self.queue.iter_mut() {
            *q *= g;
        }
    }

    /// Forgets every stored rotation (after a re-initialisation).
    pub fn clear(&mut self) {
        self.queue.clear();
    }

    /// Number of stored rotations (0..=`len`).
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    /// True when no rotation is stored.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// The configured queue length N.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The decay weight α.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The blend mode.
    pub fn blend(&self) -> AmqBlend {
        self.blend
    }

    /// The stored rotations, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &UnitQuaternion<f64>> + '_ {
        self.queue.iter()
    }

    /// The pivot rotation R̂ of Algorithm 1 from the queue and the current estimate (see the module doc);
    /// `None` only when there is neither a current estimate nor a stored rotation.
    pub fn pivot(&self, current: Option<&UnitQuaternion<f64>>) -> Option<UnitQuaternion<f64>> {
        self.pivot_carried(current, &UnitQuaternion::identity())
    }

    /// [`Amq::pivot`] of the stored rotations each carried forward to the current step at `rate`
    /// (camera frame, per step): the entry `j` places before the newest becomes `rate^(j+1) · M`.
    /// The blend then averages the history's noise without its lag behind a turning object (the
    /// plain blend trails a constant turn by about 1.6 steps at α = 0.5, N = 4). With the identity
    /// rate it is Algorithm 1.
    pub fn pivot_carried(
        &self,
        current: Option<&UnitQuaternion<f64>>,
        rate: &UnitQuaternion<f64>,
    ) -> Option<UnitQuaternion<f64>> {
        let reference = match current {
            Some(c) => *c,
            None => *self.queue.back()?,
        };
        let n = self.queue.len();
        let carry = rate.angle() > 0.0;
        let mut entries = self.queue.iter().enumerate().map(|(i, q)| {
            let q = if carry {
                rate.powf((n - i) as f64) * q
            } else {
                *q
            };
            self.aligned(&q, &reference)
        });
        let start = match current {
            Some(c) => *c,
            // Non-empty: `back()` succeeded above.
            None => entries.next()?,
        };
        let a = self.alpha;
        Some(match self.blend {
            AmqBlend::Manifold => {
                let mut acc = start.coords;
                for q in entries {
                    acc = acc * a + q.coords * (1.0 - a);
                }
                let n = acc.norm();
                if n.is_finite() && n > MIN_BLEND_NORM {
                    UnitQuaternion::new_unchecked(Quaternion::from(acc / n))
                } else {
                    reference
                }
            }
            AmqBlend::Euler => {
                let (mut r, mut p, mut y) = start.euler_angles();
                for q in entries {
                    let (qr, qp, qy) = q.euler_angles();
                    r = a * r + (1.0 - a) * qr;
                    p = a * p + (1.0 - a) * qp;
                    y = a * y + (1.0 - a) * qy;
                }
                UnitQuaternion::from_euler_angles(r, p, y)
            }
        })
    }

    /// The mean rotation per step (camera frame) from the oldest stored rotation to the newest,
    /// for a queue filled by consecutive steps; `None` with fewer than two. Each rotation is first
    /// taken to its symmetric equivalent nearest its successor's, so a symmetric object turning
    /// less than half its symmetry angle per step reads as the turn, not as a flip.
    pub fn mean_rate(&self) -> Option<UnitQuaternion<f64>> {
        let n = self.queue.len();
        let newest = *self.queue.back()?;
        if n < 2 {
            return None;
        }
        let oldest = self
            .queue
            .iter()
            .rev()
            .skip(1)
            .fold(newest, |successor, q| self.aligned(q, &successor));
        Some((newest * oldest.inverse()).powf(1.0 / (n - 1) as f64))
    }

    /// `q`'s symmetric equivalent nearest `reference`, sign-flipped into `reference`'s hemisphere.
    fn aligned(
        &self,
        q: &UnitQuaternion<f64>,
        reference: &UnitQuaternion<f64>,
    ) -> UnitQuaternion<f64> {
        let e = self.group.nearest_equivalent(q, reference);
        if e.coords.dot(&reference.coords) < 0.0 {
            UnitQuaternion::new_unchecked(-e.into_inner())
        } else {
            e
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use nalgebra::Vector3;

    fn rz(deg: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians())
    }

    #[test]
    fn a_turned_history_gives_the_turned_pivot() {
        // The manifold mean commutes with a fixed object-frame turn (q ↦ q·g is an isometry of the
        // quaternions), so turning the history and the estimate turns the pivot, and nothing else.
        let mut amq = Amq::new(4, 0.5, AmqBlend::Manifold, Symmetry::None).unwrap();
        let history = [
            (0.1, 0.2, 0.3),
            (0.15, 0.1, 0.35),
            (0.2, 0.05, 0.4),
            (0.3, 0.0, 0.45),
        ];
        for (r, p, y) in history {
            amq.push(UnitQuaternion::from_euler_angles(r, p, y));
        }
        let estimate = UnitQuaternion::from_euler_angles(0.35, -0.02, 0.5);
        let before = amq.pivot(Some(&estimate)).unwrap();
        let turn = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI);
        amq.turn_object(&turn);
        let after = amq.pivot(Some(&(estimate * turn))).unwrap();
        assert_eq!(amq.len(), 4);
        assert!(
            after.angle_to(&(before * turn)) < 1e-9,
            "{after:?} vs {:?}",
            before * turn
        );
        // Untouched, the old history would pull the turned estimate half a turn back.
        let mut stale = Amq::new(4, 0.5, AmqBlend::Manifold, Symmetry::None).unwrap();
        for (r, p, y) in history {
            stale.push(UnitQuaternion::from_euler_angles(r, p, y));
        }
        let pulled = stale.pivot(Some(&(estimate * turn))).unwrap();
        assert!(pulled.angle_to(&(before * turn)) > 1.0);
    }

    #[test]
    fn rejects_bad_configuration() {
        assert_eq!(
            Amq::new(9, 0.5, AmqBlend::Manifold, Symmetry::None).err(),
            Some(AmqError::LenTooLarge { len: 9 })
        );
        assert!(matches!(
            Amq::new(4, f64::NAN, AmqBlend::Manifold, Symmetry::None),
            Err(AmqError::AlphaOutOfRange { .. })
        ));
        assert!(Amq::new(4, 1.5, AmqBlend::Euler, Symmetry::None).is_err());
    }

    #[test]
    fn closed_form_weights_about_one_axis() {
        // About one axis both modes reduce to a weighted mean of angles (small angles, no wrap):
        // start 0°, entries 10° (oldest), 20° (newest), α = 0.5 → 0.25·0 + 0.25·10 + 0.5·20 = 12.5°.
        for blend in [AmqBlend::Euler, AmqBlend::Manifold] {
            let mut amq = Amq::new(2, 0.5, blend, Symmetry::None).unwrap();
            amq.push(rz(10.0));
            amq.push(rz(20.0));
            let p = amq.pivot(Some(&rz(0.0))).unwrap();
            let tol = if blend == AmqBlend::Euler { 1e-9 } else { 0.05 };
            assert!(
                (p.angle().to_degrees() - 12.5).abs() < tol,
                "{blend:?}: {}",
                p.angle()
            );
        }
    }

    /// A full queue of an object turning `deg` per step about z (0°, deg, 2·deg, 3·deg) and its
    /// mean rate.
    fn turning(deg: f64, symmetry: Symmetry) -> (Amq, UnitQuaternion<f64>) {
        let mut amq = Amq::new(4, 0.5, AmqBlend::Manifold, symmetry).unwrap();
        for k in 0..4 {
            amq.push(rz(deg * f64::from(k)));
        }
        let rate = amq.mean_rate().unwrap();
        (amq, rate)
    }

    #[test]
    fn a_carried_history_does_not_trail_a_steady_turn() {
        // 12° per step, the prediction one step on: carried forward, every entry lands on it.
        let (amq, rate) = turning(12.0, Symmetry::None);
        assert!(rate.angle_to(&rz(12.0)) < 1e-9, "{}", rate.angle());
        let predicted = rz(48.0);
        let carried = amq.pivot_carried(Some(&predicted), &rate).unwrap();
        assert!(carried.angle_to(&predicted) < 1e-9);
        // Algorithm 1 itself trails by (0.5·1 + 0.25·2 + 0.125·3 + 0.0625·4) steps.
        let plain = amq.pivot(Some(&predicted)).unwrap();
        let lag = plain.angle_to(&predicted).to_degrees();
        assert!((lag - 1.625 * 12.0).abs() < 0.5, "lag {lag}°");
    }

    #[test]
    fn the_mean_rate_follows_a_symmetric_object_past_its_symmetry_angle() {
        // 30° per step: oldest to newest is 90°, the cube's own symmetry. Compared directly, the
        // two are the same rotation up to symmetry (no turn); step by step, the turn is 30°.
        let (_, rate) = turning(30.0, Symmetry::Cube);
        assert!(
            rate.angle_to(&rz(30.0)) < 1e-9,
            "{}°",
            rate.angle().to_degrees()
        );
        let mut one = Amq::new(4, 0.5, AmqBlend::Manifold, Symmetry::Cube).unwrap();
        one.push(rz(5.0));
        assert_eq!(one.mean_rate(), None);
    }
}
