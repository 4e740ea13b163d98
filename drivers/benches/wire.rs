//! Cost of the pose output on the tracker's and the sender's side: native frame, COBS framing,
//! MAVLink encoding, and `QueuedSink::submit` (what the tracker loop pays per pose).

#![allow(clippy::unwrap_used, missing_docs)]

use std::hint::black_box;
use std::io;

use criterion::{criterion_group, criterion_main, Criterion};
use posestreamer_drivers::frame::CameraToWorld;
use posestreamer_drivers::sink::{Encoding, Framing, Link, QueueConfig, QueuedSink};
use posestreamer_drivers::wire::mav::{self, MavlinkOptions, MessageKind};
use posestreamer_drivers::wire::native::{self, FrameRepr};
use posestreamer_hal::{PoseFlags, PoseSample};

struct Discard;

impl Link for Discard {
    fn framing(&self) -> Framing {
        Framing::Stream
    }
    fn send(&mut self, message: &[u8]) -> io::Result<()> {
        black_box(message);
        Ok(())
    }
}

fn pose(t_us: u64) -> PoseSample {
    PoseSample {
        t_us,
        position_m: [0.01, -0.02, 1.0],
        orientation_wxyz: [0.6, 0.0, 0.8, 0.0],
        confidence: 0.7,
        flags: PoseFlags::TRACKING,
    }
}

fn bench(c: &mut Criterion) {
    let repr = FrameRepr {
        flags: PoseFlags::TRACKING,
        sequence: 7,
        t_us: 123_456,
        position_m: [0.1, 0.2, 0.3],
        orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        confidence: 0.9,
        latency_us: 400,
    };
    c.bench_function("native frame emit (64 B + CRC)", |b| {
        b.iter(|| black_box(black_box(&repr).to_bytes()));
    });
    let mut out = [0u8; native::SERIAL_FRAME_MAX_LEN];
    c.bench_function("native frame emit + COBS + 0x00", |b| {
        b.iter(|| native::encode_serial(black_box(&repr), &mut out).unwrap());
    });
    let mut enc = mav::Encoder::new(MavlinkOptions::default());
    let p = pose(1);
    c.bench_function("MAVLink ODOMETRY encode", |b| {
        b.iter(|| black_box(enc.encode(MessageKind::Odometry, black_box(&p), 0)));
    });
    let c2w = CameraToWorld::new([0.1, 0.0, 0.05], [0.5, 0.5, 0.5, 0.5]).unwrap();
    let config = |rate_hz| QueueConfig {
        queue_len: 64,
        rate_hz,
        camera_to_world: c2w,
    };
    let mut sink = QueuedSink::spawn(Discard, Encoding::Native, config(100.0)).unwrap();
    let mut t = 0;
    c.bench_function("QueuedSink::submit, rate-limited (skipped)", |b| {
        b.iter(|| {
            t += 1; // 1 µs apart at 100 Hz: almost all skipped
            sink.send_with_latency(black_box(&pose(t)), 0).unwrap()
        });
    });
    let mut sink = QueuedSink::spawn(Discard, Encoding::Native, config(0.0)).unwrap();
    c.bench_function("QueuedSink::submit, transform + enqueue (or drop)", |b| {
        b.iter(|| {
            t += 1;
            sink.send_with_latency(black_box(&pose(t)), 0).unwrap()
        });
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
