//! Shared checks of the event-reader fuzz targets.

use posestreamer_hal::{Event, EventSource};

/// Drains `r` with a buffer size and time bounds derived from `seed`, asserting the hal contract:
/// non-decreasing times, every event inside the sensor and before the bound it was read with.
pub fn drain<S: EventSource>(r: &mut S, seed: u8) {
    let (w, h) = r.resolution();
    let mut buf = vec![Event::default(); 1 + usize::from(seed % 17)];
    let mut last = 0u64;
    let mut until = if seed & 0x80 != 0 {
        1u64 << (seed & 31)
    } else {
        u64::MAX
    };
    for _ in 0..1_000_000 {
        match r.read(&mut buf, until) {
            Ok(n) => {
                assert!(n <= buf.len());
                for e in &buf[..n] {
                    assert!(e.t_us >= last, "time went back: {} after {last}", e.t_us);
                    assert!(e.t_us < until, "event at {} not before {until}", e.t_us);
                    assert!(
                        e.x < w && e.y < h,
                        "pixel ({}, {}) outside {w}x{h}",
                        e.x,
                        e.y
                    );
                    last = e.t_us;
                }
                if n == 0 {
                    if r.is_finished() {
                        return;
                    }
                    until = until.saturating_mul(4).max(until.saturating_add(1 << 20));
                }
            }
            Err(_) => return,
        }
    }
}
