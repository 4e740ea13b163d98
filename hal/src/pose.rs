//! The pose sample the tracker emits and the sink it goes to.

use crate::error::ErrorType;

/// Status bits of a pose sample; the bit values are those of the native wire frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct PoseFlags(pub u16);

impl PoseFlags {
    /// The pose is tracked (the estimate is current).
    pub const TRACKING: Self = Self(1 << 0);
    /// The track is lost; the pose is the last good one and should not be used for control.
    pub const LOST: Self = Self(1 << 1);
    /// The tracker re-initialised on this step (the pose may jump).
    pub const REINITIALISED: Self = Self(1 << 2);
    /// A stage ran past its time budget on this step.
    pub const BUDGET_OVERRUN: Self = Self(1 << 3);

    /// No flag set.
    pub const fn empty() -> Self {
        Self(0)
    }

    /// True when every bit of `other` is set.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// Sets the bits of `other`.
    pub fn insert(&mut self, other: Self) {
        self.0 |= other.0;
    }

    /// Clears the bits of `other`.
    pub fn remove(&mut self, other: Self) {
        self.0 &= !other.0;
    }
}

impl core::ops::BitOr for PoseFlags {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        Self(self.0 | rhs.0)
    }
}

/// The object's pose at one instant: `p_cam = R(q) · p_obj + position_m` (object to left camera).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSample {
    /// Sensor time of the newest data this pose used, µs.
    pub t_us: u64,
    /// Object centre in the left camera frame, metres.
    pub position_m: [f64; 3],
    /// Unit quaternion, order w, x, y, z (rotation object → camera).
    pub orientation_wxyz: [f64; 4],
    /// Confidence 0..=1 (1 = certain).
    pub confidence: f32,
    /// Status bits.
    pub flags: PoseFlags,
}

impl PoseSample {
    /// The identity pose at the origin, flagged lost (what a tracker reports before its first fix).
    pub const fn lost(t_us: u64) -> Self {
        Self {
            t_us,
            position_m: [0.0; 3],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            confidence: 0.0,
            flags: PoseFlags::LOST,
        }
    }
}

/// Where poses go: a serial link, a UDP socket, a recording.
///
/// Contract: `send` never blocks the caller for longer than copying the sample; a sink that cannot
/// keep up drops and counts (and may report [`crate::ErrorKind::WouldBlock`]).
pub trait PoseSink: ErrorType {
    /// Hands one pose to the sink.
    fn send(&mut self, pose: &PoseSample) -> Result<(), Self::Error>;

    /// Pushes out anything buffered; the default does nothing.
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

impl<T: PoseSink + ?Sized> PoseSink for &mut T {
    fn send(&mut self, pose: &PoseSample) -> Result<(), Self::Error> {
        T::send(self, pose)
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        T::flush(self)
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn flags_have_wire_bit_values() {
        let mut f = PoseFlags::TRACKING | PoseFlags::BUDGET_OVERRUN;
        assert_eq!(f.0, 0b1001);
        assert!(f.contains(PoseFlags::TRACKING));
        f.remove(PoseFlags::TRACKING);
        f.insert(PoseFlags::LOST);
        assert_eq!(f, PoseFlags::LOST | PoseFlags::BUDGET_OVERRUN);
        assert_eq!(PoseFlags::REINITIALISED.0, 4);
    }
}
