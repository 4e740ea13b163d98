//! DVS events and the event source.

use crate::error::ErrorType;

/// The sign of a brightness change.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum Polarity {
    /// Log intensity fell by at least the OFF contrast threshold.
    #[default]
    Off = 0,
    /// Log intensity rose by at least the ON contrast threshold.
    On = 1,
}

impl Polarity {
    /// +1 for ON, −1 for OFF.
    pub const fn sign(self) -> i8 {
        match self {
            Self::Off => -1,
            Self::On => 1,
        }
    }

    /// ON for any non-zero value, OFF for 0 (the convention of text and RAW formats).
    pub const fn from_bit(bit: u8) -> Self {
        if bit != 0 {
            Self::On
        } else {
            Self::Off
        }
    }
}

/// One event of a DVS pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Event {
    /// Sensor time, µs.
    pub t_us: u64,
    /// Column, pixels from the left.
    pub x: u16,
    /// Row, pixels from the top.
    pub y: u16,
    /// Sign of the change.
    pub polarity: Polarity,
}

/// A DVS event camera (one eye of a stereo pair).
///
/// Contract of [`EventSource::read`]: it writes events with `t_us < until_us` into `out`, in
/// non-decreasing time order and never before an event returned earlier, and returns how many it wrote.
/// A return of `out.len()` means more events before `until_us` may follow: call again. A return below
/// `out.len()` means every event before `until_us` has been delivered. A return of 0 with
/// [`EventSource::is_finished`] true means the stream has ended.
pub trait EventSource: ErrorType {
    /// Sensor size (width, height) in pixels; every event has `x < width`, `y < height`.
    fn resolution(&self) -> (u16, u16);

    /// Fills `out` with the next events before `until_us` (µs); see the trait docs.
    fn read(&mut self, out: &mut [Event], until_us: u64) -> Result<usize, Self::Error>;

    /// True once every event of the stream has been delivered.
    fn is_finished(&self) -> bool;
}

impl<T: EventSource + ?Sized> EventSource for &mut T {
    fn resolution(&self) -> (u16, u16) {
        T::resolution(self)
    }
    fn read(&mut self, out: &mut [Event], until_us: u64) -> Result<usize, Self::Error> {
        T::read(self, out, until_us)
    }
    fn is_finished(&self) -> bool {
        T::is_finished(self)
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn polarity_bits_and_signs() {
        assert_eq!(Polarity::from_bit(1), Polarity::On);
        assert_eq!(Polarity::from_bit(0), Polarity::Off);
        assert_eq!(Polarity::On.sign(), 1);
        assert_eq!(Polarity::Off.sign(), -1);
    }
}
