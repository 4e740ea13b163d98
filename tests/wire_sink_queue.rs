//! The sink's tracker side never blocks: a receiver that stalls makes the bounded queue drop and
//! count, never the caller wait. Also: rate-limit counts, MAVLink lost-pose handling, and a serial
//! port that goes away (socat killed) is reopened when it comes back. Counts are asserted, not times.

#![allow(clippy::unwrap_used)]

mod wire_support;

use std::io::{self, Read};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use posestreamer_drivers::frame::CameraToWorld;
use posestreamer_drivers::sink::{
    self, Encoding, Framing, Link, MemoryLink, QueueConfig, QueuedSink, SinkAddr, SinkConfig,
    Submit,
};
use posestreamer_drivers::wire::mav::{MavlinkOptions, MessageSet};
use posestreamer_drivers::wire::{cobs, native};
use posestreamer_hal::{PoseFlags, PoseSample, PoseSink};
use wire_support::*;

/// A guard against a hang, not a timing assertion: generous, hit only if something blocks.
const HANG: Duration = Duration::from_secs(30);

fn pose(t_us: u64) -> PoseSample {
    PoseSample {
        t_us,
        position_m: [0.0, 0.0, 1.0],
        orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        confidence: 0.9,
        flags: PoseFlags::TRACKING,
    }
}

fn config(queue_len: usize, rate_hz: f64) -> QueueConfig {
    QueueConfig {
        queue_len,
        rate_hz,
        camera_to_world: CameraToWorld::identity(),
    }
}

/// A receiver that accepts nothing until the test opens its gate.
struct GateLink {
    entered: mpsc::Sender<()>,
    gate: Arc<(Mutex<bool>, Condvar)>,
    captured: Arc<Mutex<Vec<Vec<u8>>>>,
}

impl Link for GateLink {
    fn framing(&self) -> Framing {
        Framing::Datagram
    }
    fn send(&mut self, message: &[u8]) -> io::Result<()> {
        let _ = self.entered.send(());
        let (lock, cv) = &*self.gate;
        let mut open = lock.lock().unwrap();
        while !*open {
            open = cv.wait(open).unwrap();
        }
        self.captured.lock().unwrap().push(message.to_vec());
        Ok(())
    }
}

fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < HANG, "gave up waiting: {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn a_stalled_receiver_never_blocks_the_tracker() {
    const QUEUE: usize = 4;
    const BURST: usize = 99;
    let (entered_tx, entered) = mpsc::channel();
    let gate = Arc::new((Mutex::new(false), Condvar::new()));
    let captured = Arc::new(Mutex::new(Vec::new()));
    let link = GateLink {
        entered: entered_tx,
        gate: Arc::clone(&gate),
        captured: Arc::clone(&captured),
    };
    let mut sink = QueuedSink::spawn(link, Encoding::Native, config(QUEUE, 0.0)).unwrap();

    // Pose 0 reaches the link, which now holds the sender thread.
    assert_eq!(sink.send_with_latency(&pose(0), 0).unwrap(), Submit::Queued);
    entered
        .recv_timeout(HANG)
        .expect("the sender never reached the link");

    // A burst from the "tracker" thread while the link is stuck: it must return, not wait.
    let (done_tx, done) = mpsc::channel();
    let producer = std::thread::spawn(move || {
        let outcomes: Vec<Submit> = (1..=BURST as u64)
            .map(|i| sink.send_with_latency(&pose(i), 0).unwrap())
            .collect();
        done_tx.send(()).unwrap();
        (sink, outcomes)
    });
    done.recv_timeout(HANG)
        .expect("submit blocked while the receiver stalled");
    let (mut sink, outcomes) = producer.join().unwrap();
    let queued = outcomes.iter().filter(|o| **o == Submit::Queued).count();
    let dropped = outcomes.iter().filter(|o| **o == Submit::Dropped).count();
    assert_eq!((queued, dropped), (QUEUE, BURST - QUEUE));
    let s = sink.stats();
    assert_eq!(
        (s.sent, s.dropped, s.rate_limited),
        (0, (BURST - QUEUE) as u64, 0)
    );

    // Open the gate: what was queued goes out; then one more pose shows the sequence gap.
    *gate.0.lock().unwrap() = true;
    gate.1.notify_all();
    wait_until("queue drained", || sink.stats().sent == 1 + QUEUE as u64);
    assert_eq!(
        sink.send_with_latency(&pose(1000), 0).unwrap(),
        Submit::Queued
    );
    let s = sink.close(HANG);
    assert_eq!(
        (s.sent, s.dropped, s.errors),
        (2 + QUEUE as u64, (BURST - QUEUE) as u64, 0),
        "{s}"
    );
    let seqs: Vec<u32> = captured
        .lock()
        .unwrap()
        .iter()
        .map(|b| {
            native::FrameRepr::parse(&native::Frame::new_checked(&b[..]).unwrap())
                .unwrap()
                .sequence
        })
        .collect();
    // 0 went first, 1..=4 were queued, 5..=99 dropped (their numbers consumed), then 100.
    assert_eq!(seqs, [0, 1, 2, 3, 4, 100]);
}

#[test]
fn the_rate_limit_skips_and_counts_separately() {
    let (link, captured) = MemoryLink::new(Framing::Datagram);
    let mut sink = QueuedSink::spawn(link, Encoding::Native, config(1024, 100.0)).unwrap();
    for i in 0..500u64 {
        sink.send(&pose(i * 2000)).unwrap(); // 500 Hz for 1 s of sensor time
    }
    let s = sink.close(HANG);
    assert_eq!(
        (s.sent, s.rate_limited, s.dropped, s.errors),
        (100, 400, 0, 0),
        "{s}"
    );
    let frames = captured.lock().unwrap();
    let times: Vec<u64> = frames
        .iter()
        .map(|b| {
            native::FrameRepr::parse(&native::Frame::new_checked(&b[..]).unwrap())
                .unwrap()
                .t_us
        })
        .collect();
    assert_eq!(times, (0..100).map(|k| k * 10_000).collect::<Vec<_>>());
}

#[test]
fn lost_poses_go_out_only_as_odometry() {
    let (link, captured) = MemoryLink::new(Framing::Datagram);
    let only_vision = MessageSet {
        odometry: false,
        vision_position_estimate: true,
        att_pos_mocap: false,
    };
    let enc = Encoding::Mavlink(MavlinkOptions {
        messages: only_vision,
        ..MavlinkOptions::default()
    });
    let mut sink = QueuedSink::spawn(link, enc, config(16, 0.0)).unwrap();
    sink.send(&pose(0)).unwrap();
    sink.send(&PoseSample::lost(1)).unwrap();
    sink.send(&pose(2)).unwrap();
    let s = sink.close(HANG);
    assert_eq!((s.sent, s.withheld_lost, s.messages_sent), (2, 1, 2), "{s}");
    // MAVLink 2 frames, message id 102 (little-endian 24 bits at offset 7).
    for m in captured.lock().unwrap().iter() {
        assert_eq!(
            (m[0], u32::from_le_bytes([m[7], m[8], m[9], 0])),
            (0xFD, 102)
        );
    }
}

/// Reads the pty end `path` in a thread; complete COBS frames arrive on the channel.
fn frame_reader(path: &std::path::Path) -> mpsc::Receiver<Vec<u8>> {
    let mut f = std::fs::File::open(path).unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut pending = Vec::new();
        let mut buf = [0u8; 512];
        while let Ok(n) = f.read(&mut buf) {
            if n == 0 {
                break;
            }
            pending.extend_from_slice(&buf[..n]);
            while let Some(k) = pending.iter().position(|&b| b == 0) {
                let chunk: Vec<u8> = pending.drain(..=k).collect();
                if chunk.len() > 1 && tx.send(chunk[..chunk.len() - 1].to_vec()).is_err() {
                    return;
                }
            }
        }
    });
    rx
}

fn decode(chunk: &[u8]) -> native::FrameRepr {
    let mut raw = [0u8; native::FRAME_LEN];
    assert_eq!(cobs::decode(chunk, &mut raw), Ok(native::FRAME_LEN));
    native::FrameRepr::parse(&native::Frame::new_checked(&raw[..]).unwrap()).unwrap()
}

#[test]
fn a_serial_port_that_goes_away_is_reopened() {
    let dir = TempDir::new("wire-reopen");
    let (a, b) = (dir.0.join("a"), dir.0.join("b"));
    let pty = PtyPair::start_at(a.clone(), b.clone());
    let frames = frame_reader(&pty.b);
    let mut sink = sink::open(&SinkConfig {
        address: SinkAddr::parse(&format!("serial://{}?baud=921600", a.display())).unwrap(),
        encoding: Encoding::Native,
        rate_hz: 0.0,
        queue_len: 8,
        camera_to_world: CameraToWorld::identity(),
    })
    .unwrap();
    let mut t = 0;
    let mut next = || {
        t += 1;
        pose(t)
    };
    sink.send(&next()).unwrap();
    let first = decode(
        &frames
            .recv_timeout(HANG)
            .expect("no frame before the unplug"),
    );
    assert_eq!(first.t_us, 1);

    // "Unplug": socat exits, both pty ends vanish; writes now fail and are counted.
    pty.stop();
    wait_until("a write error after the unplug", || {
        sink.send(&next()).unwrap();
        std::thread::sleep(Duration::from_millis(10));
        sink.stats().errors >= 1
    });
    assert_eq!(sink.stats().reconnects, 0);

    // "Replug" at the same path: the sink reopens it and frames flow again.
    let pty = PtyPair::start_at(a, b);
    let frames = frame_reader(&pty.b);
    let mut got = None;
    wait_until("a frame after the replug", || {
        sink.send(&next()).unwrap();
        std::thread::sleep(Duration::from_millis(10));
        got = frames.try_recv().ok();
        got.is_some()
    });
    let after = decode(&got.unwrap());
    assert!(after.t_us > first.t_us);
    let s = sink.close(HANG);
    assert_eq!(s.reconnects, 1, "{s}");
    assert!(s.errors >= 1 && s.sent >= 2, "{s}");
    pty.stop();
}
