//! The tracker side of the queued sink allocates nothing per pose (queued, rate-limited and
//! dropped paths alike), so `run`'s loop stays allocation-free with a sink in it.

#![allow(clippy::unwrap_used)]

use std::io;
use std::sync::mpsc;

use posestreamer_drivers::frame::CameraToWorld;
use posestreamer_drivers::sink::{Encoding, Framing, Link, QueueConfig, QueuedSink, Submit};
use posestreamer_drivers::wire::mav::{MavlinkOptions, MessageSet};
use posestreamer_hal::{PoseFlags, PoseSample};

#[path = "support/alloc_counter.rs"]
mod alloc_counter;
use alloc_counter::counting;

/// A link that accepts a fixed number of messages, then stalls until the test ends (so the queue
/// fills and the drop path runs too).
struct StallAfter {
    left: usize,
    stall: mpsc::Receiver<()>,
}

impl Link for StallAfter {
    fn framing(&self) -> Framing {
        Framing::Stream
    }
    fn send(&mut self, _message: &[u8]) -> io::Result<()> {
        if self.left == 0 {
            let _ = self.stall.recv();
        }
        self.left = self.left.saturating_sub(1);
        Ok(())
    }
}

fn count_allocs(f: impl FnOnce()) -> u64 {
    counting(f).1
}

#[test]
fn submit_allocates_nothing() {
    for encoding in [
        Encoding::Native,
        Encoding::Mavlink(MavlinkOptions {
            messages: MessageSet::ALL,
            ..MavlinkOptions::default()
        }),
    ] {
        let (stall_tx, stall) = mpsc::channel();
        let link = StallAfter { left: 50, stall };
        let config = QueueConfig {
            queue_len: 16,
            rate_hz: 250.0,
            camera_to_world: CameraToWorld::new([0.1, 0.0, 0.05], [0.5, 0.5, 0.5, 0.5]).unwrap(),
        };
        let mut sink = QueuedSink::spawn(link, encoding, config).unwrap();
        let mut outcomes = [0u32; 3];
        let allocs = count_allocs(|| {
            for i in 0..5000u64 {
                let mut pose = PoseSample {
                    t_us: i * 1000,
                    position_m: [0.01, -0.02, 1.0],
                    orientation_wxyz: [0.6, 0.0, 0.8, 0.0],
                    confidence: 0.7,
                    flags: PoseFlags::TRACKING,
                };
                if i % 97 == 0 {
                    pose.flags.insert(PoseFlags::REINITIALISED);
                }
                let k = match sink.send_with_latency(&pose, 300).unwrap() {
                    Submit::Queued => 0,
                    Submit::RateLimited => 1,
                    Submit::Dropped => 2,
                };
                outcomes[k] += 1;
            }
        });
        assert_eq!(allocs, 0, "{encoding:?}: allocations on the tracker side");
        // Every path ran: 1 in 4 passes the 250 Hz limit at 1 kHz; the stalled link made drops.
        assert_eq!(outcomes[1], 3750);
        assert!(outcomes[0] > 0 && outcomes[2] > 0, "{outcomes:?}");
        drop(stall_tx);
        let _ = sink.stats();
    }
}
