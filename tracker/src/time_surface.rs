//! The time surface, 32 bits a pixel: each pixel's latest event time as µs after an epoch that
//! follows the clock. Half the memory of absolute 64-bit times, for a recording of any length:
//! when the newest time would be more than [`REBASE_AFTER_US`] past the epoch, the epoch moves
//! forward and every stored time with it (one pass over the pixels, about every 18 minutes of
//! recording; times older than [`REBASE_KEEP_US`] then read "never", which no look-back of the
//! tracker can tell from a time that old).

use alloc::vec;
use alloc::vec::Vec;

/// The newest stored time stays within this many µs of the epoch (2^31 µs, about 35.8 min).
pub const REBASE_AFTER_US: u64 = 1 << 31;
/// How much history a rebase keeps, µs (2^30 µs, about 17.9 min).
pub const REBASE_KEEP_US: u64 = 1 << 30;

/// A borrowed time surface: pixel `i`'s latest event happened at `epoch_us + ticks[i]` µs
/// (`ticks[i]` = 0: never, or at the epoch itself).
#[derive(Clone, Copy, Debug)]
pub struct TimeSurface<'a> {
    /// Origin of the stored times, µs.
    pub epoch_us: u64,
    /// Per pixel, row-major: its latest event time minus the epoch, µs (0 = never).
    pub ticks: &'a [u32],
}

impl TimeSurface<'_> {
    /// Pixels in the surface.
    pub fn len(&self) -> usize {
        self.ticks.len()
    }

    /// True for a surface of no pixels.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// Pixel `i`'s latest event time, µs (`None`: never, or `i` outside the surface).
    pub fn time_us(&self, i: usize) -> Option<u64> {
        self.ticks
            .get(i)
            .filter(|&&t| t != 0)
            .map(|&t| self.epoch_us + u64::from(t))
    }

    /// `t_us` as a tick of this surface: µs after the epoch, 0 before it, `u32::MAX` past the
    /// range.
    pub fn tick(&self, t_us: u64) -> u32 {
        tick(self.epoch_us, t_us)
    }
}

fn tick(epoch_us: u64, t_us: u64) -> u32 {
    u32::try_from(t_us.saturating_sub(epoch_us)).unwrap_or(u32::MAX)
}

/// An owned time surface, sized once.
#[derive(Clone, Debug)]
pub struct TimeSurfaceBuf {
    epoch_us: u64,
    ticks: Vec<u32>,
}

impl TimeSurfaceBuf {
    /// `pixels` that never fired, epoch 0.
    pub fn new(pixels: usize) -> Self {
        Self {
            epoch_us: 0,
            ticks: vec![0; pixels],
        }
    }

    /// Moves the epoch forward when `t_us` (the newest time about to be stored) lies more than
    /// [`REBASE_AFTER_US`] past it, keeping the last [`REBASE_KEEP_US`] of history.
    pub fn prepare(&mut self, t_us: u64) {
        if t_us.saturating_sub(self.epoch_us) < REBASE_AFTER_US {
            return;
        }
        let epoch = t_us - REBASE_KEEP_US;
        let shift = tick(self.epoch_us, epoch);
        for t in &mut self.ticks {
            *t = t.saturating_sub(shift);
        }
        self.epoch_us = epoch;
    }

    /// Records an event at pixel `i` (in the surface) at `tick` (see [`TimeSurface::tick`]).
    #[inline]
    pub fn set(&mut self, i: usize, tick: u32) {
        self.ticks[i] = tick;
    }

    /// The surface.
    pub fn view(&self) -> TimeSurface<'_> {
        TimeSurface {
            epoch_us: self.epoch_us,
            ticks: &self.ticks,
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn times_survive_a_rebase_and_only_the_oldest_are_forgotten() {
        let mut s = TimeSurfaceBuf::new(3);
        let old = 1000;
        let recent = REBASE_AFTER_US + 5_000_000;
        s.prepare(old);
        let t = s.view().tick(old);
        s.set(0, t);
        let t = s.view().tick(REBASE_AFTER_US - 7);
        s.set(1, t);
        assert_eq!(s.view().time_us(0), Some(old));
        s.prepare(recent);
        let t = s.view().tick(recent);
        s.set(2, t);
        let v = s.view();
        assert_eq!(v.epoch_us, recent - REBASE_KEEP_US);
        // Kept: younger than REBASE_KEEP_US at the rebase; forgotten: older.
        assert_eq!(v.time_us(1), Some(REBASE_AFTER_US - 7));
        assert_eq!(v.time_us(2), Some(recent));
        assert_eq!(v.time_us(0), None);
        // Days later: everything is forgotten, the new time is stored exactly.
        let much_later = 400_000_000_000_000;
        s.prepare(much_later);
        let t = s.view().tick(much_later);
        s.set(0, t);
        let v = s.view();
        assert_eq!(v.time_us(0), Some(much_later));
        assert_eq!((v.time_us(1), v.time_us(2)), (None, None));
        // No rebase within the range: the times are the microseconds themselves.
        let mut fresh = TimeSurfaceBuf::new(1);
        fresh.prepare(REBASE_AFTER_US - 1);
        assert_eq!(fresh.view().epoch_us, 0);
        assert_eq!(
            fresh.view().tick(REBASE_AFTER_US - 1),
            (REBASE_AFTER_US - 1) as u32
        );
    }
}
