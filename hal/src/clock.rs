//! The monotonic clock the tracker uses to measure its own stages.

/// A monotonic clock in µs.
///
/// Contract: `now_us` never decreases and never fails; its origin is arbitrary. The core never reads a
/// clock by itself: the clock is handed to it, so tests can use [`ManualClock`].
pub trait Clock {
    /// The current time, µs since an arbitrary origin.
    fn now_us(&mut self) -> u64;
}

impl<T: Clock + ?Sized> Clock for &mut T {
    fn now_us(&mut self) -> u64 {
        T::now_us(self)
    }
}

/// A clock that moves only when told, by a fixed step per read: deterministic timing for tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ManualClock {
    /// The current time, µs.
    pub now_us: u64,
    /// Added to `now_us` after every read, µs.
    pub step_us: u64,
}

impl ManualClock {
    /// A clock at `start_us` that advances by `step_us` after each read.
    pub const fn new(start_us: u64, step_us: u64) -> Self {
        Self {
            now_us: start_us,
            step_us,
        }
    }

    /// Moves the clock forward by `dt_us`.
    pub fn advance(&mut self, dt_us: u64) {
        self.now_us = self.now_us.saturating_add(dt_us);
    }
}

impl Clock for ManualClock {
    fn now_us(&mut self) -> u64 {
        let t = self.now_us;
        self.now_us = self.now_us.saturating_add(self.step_us);
        t
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn manual_clock_steps_per_read() {
        let mut c = ManualClock::new(10, 5);
        assert_eq!(c.now_us(), 10);
        assert_eq!(c.now_us(), 15);
        c.advance(100);
        assert_eq!(c.now_us(), 120);
    }
}
