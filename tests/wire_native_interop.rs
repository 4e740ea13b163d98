//! An independent Python decoder of the native frame (`tests/py/native_peer.py`: struct, zlib.crc32
//! and its own COBS decoder) reads what the real sink sends over UDP on loopback and over a socat pty
//! pair, and every field matches: flags (with the sticky bits of a rate-limited pose), the wrapping
//! sequence number, time, the transformed position and quaternion, confidence, latency, CRC.

#![allow(clippy::unwrap_used)]

mod wire_support;

use std::time::Duration;

use posestreamer_drivers::frame::CameraToWorld;
use posestreamer_drivers::sink::{self, Encoding, SinkAddr, SinkConfig};
use posestreamer_hal::{PoseFlags, PoseSample};
use wire_support::*;

const SUBMITTED: usize = 16;
const SENT: usize = SUBMITTED / 2;
const FIRST_SEQ: u32 = u32::MAX - 2;
const T: [f64; 3] = [1.0, -2.0, 0.5];

fn samples() -> Vec<PoseSample> {
    (0..SUBMITTED)
        .map(|i| {
            let f = i as f64;
            let mut flags = PoseFlags::TRACKING;
            if i == 3 {
                // Skipped by the rate limit: its bits must reach the next frame sent (pose 4).
                flags.insert(PoseFlags::REINITIALISED | PoseFlags::BUDGET_OVERRUN);
            }
            if i == 10 {
                flags = PoseFlags::LOST;
            }
            let q = if i == 6 {
                [-0.6, 0.0, 0.8, 0.0] // w < 0: sent as (0.6, 0, -0.8, 0)
            } else {
                [0.6, 0.8 * (f * 0.3).cos(), 0.0, 0.8 * (f * 0.3).sin()]
            };
            PoseSample {
                t_us: 5_000 * i as u64 + 123,
                position_m: [0.1 * f, -0.05 * f, 1.0 + 0.25 * f],
                orientation_wxyz: q,
                confidence: i as f32 / SUBMITTED as f32,
                flags,
            }
        })
        .collect()
}

fn send_and_check(address: &str, peer: Peer) {
    let poses = samples();
    let mut sink = sink::open(&SinkConfig {
        address: SinkAddr::parse(address).unwrap(),
        encoding: Encoding::Native,
        rate_hz: 100.0, // poses every 5 ms of sensor time: every second one is sent
        queue_len: 64,
        camera_to_world: CameraToWorld::new(T, [1.0, 0.0, 0.0, 0.0]).unwrap(),
    })
    .unwrap();
    sink.set_next_sequence(FIRST_SEQ);
    for (i, p) in poses.iter().enumerate() {
        sink.send_with_latency(p, 1000 + i as u32).unwrap();
    }
    let stats = sink.close(Duration::from_secs(10));
    let (frames, summary) = peer.finish();
    assert_eq!(
        (stats.sent, stats.rate_limited, stats.dropped, stats.errors),
        (SENT as u64, (SUBMITTED - SENT) as u64, 0, 0),
        "{stats}"
    );
    assert_eq!(summary["bad"], 0, "{summary}");
    assert_eq!(frames.len(), SENT, "{summary}");

    for (k, f) in frames.iter().enumerate() {
        let i = 2 * k;
        let p = &poses[i];
        let what = format!("frame {k} (pose {i})");
        assert_eq!(
            f["crc_ok"], true,
            "{what}: CRC differs from zlib.crc32: {f}"
        );
        assert_eq!(f["magic"], "PSP1", "{what}");
        assert_eq!(f["version"], 1, "{what}");
        assert_eq!(f["reserved"], 0, "{what}");
        let mut flags = p.flags;
        if i == 4 {
            flags.insert(PoseFlags::REINITIALISED | PoseFlags::BUDGET_OVERRUN);
        }
        assert_eq!(f["flags"].as_u64(), Some(u64::from(flags.0)), "{what}");
        assert_eq!(
            f["sequence"].as_u64(),
            Some(u64::from(FIRST_SEQ.wrapping_add(k as u32))),
            "{what}: sequence wraps"
        );
        assert_eq!(f["t_us"].as_u64(), Some(p.t_us), "{what}");
        for a in 0..3 {
            let want = f64::from((p.position_m[a] + T[a]) as f32);
            assert_eq!(num(&f["position"][a]), want, "{what}: position[{a}]");
        }
        let mut q = p.orientation_wxyz;
        if q[0] < 0.0 {
            q = q.map(|c| -c);
        }
        for a in 0..4 {
            assert_close(
                &format!("{what}: q[{a}]"),
                num(&f["quaternion"][a]),
                q[a],
                1e-7,
            );
        }
        assert_eq!(num(&f["confidence"]), f64::from(p.confidence), "{what}");
        let lat = f["latency_us"].as_u64().unwrap();
        let given = 1000 + i as u64;
        assert!(
            (given..given + 5_000_000).contains(&lat),
            "{what}: latency {lat} µs, given {given} µs + queue time"
        );
    }
}

#[test]
fn python_decodes_native_frames_over_udp() {
    let peer = Peer::start("native_peer.py", &["--udp", "--count", &SENT.to_string()]);
    let port = peer.ready();
    send_and_check(&format!("udp://127.0.0.1:{port}"), peer);
}

#[test]
fn python_decodes_cobs_native_frames_over_a_serial_pty() {
    let dir = TempDir::new("wire-native");
    let pty = PtyPair::start(&dir.0);
    let b = pty.b.to_str().unwrap().to_owned();
    let peer = Peer::start(
        "native_peer.py",
        &["--serial", &b, "--count", &SENT.to_string()],
    );
    peer.ready();
    send_and_check(&format!("serial://{}?baud=921600", pty.a.display()), peer);
    pty.stop();
}
