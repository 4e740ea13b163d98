//! Reading one event window from a simulated source, for the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use posestreamer_hal::{Event, EventSource};

/// Reads every event before `until_us` into `buf` (grown as needed) and returns how many.
pub fn read_window<S: EventSource>(src: &mut S, until_us: u64, buf: &mut Vec<Event>) -> usize
where
    S::Error: core::fmt::Debug,
{
    let mut n = 0;
    loop {
        if n == buf.len() {
            buf.resize(buf.len().max(1) * 2, Event::default());
        }
        let k = src.read(&mut buf[n..], until_us).unwrap();
        n += k;
        if n < buf.len() {
            return n;
        }
    }
}
