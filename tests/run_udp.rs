//! The main job end to end: `posestreamer run` on the simulated rig streams native pose frames over
//! UDP to a local receiver; every datagram is checked (magic, version, CRC, monotonic time, unit
//! quaternion), and the summary reports what was sent.
#![allow(clippy::unwrap_used)]

use std::net::UdpSocket;
use std::process::Command;
use std::time::Duration;

/// CRC-32 (IEEE 802.3, reflected, as zlib.crc32), bit by bit: independent of the table-driven codec.
fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

#[test]
fn run_streams_valid_native_frames_over_udp() {
    let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let port = rx.local_addr().unwrap().port();
    let child = Command::new(env!("CARGO_BIN_EXE_posestreamer"))
        .args(["run", "--fast", "--seconds", "0.6", "--output"])
        .arg(format!("udp://127.0.0.1:{port}"))
        .output()
        .unwrap();
    assert!(
        child.status.success(),
        "run failed: {}",
        String::from_utf8_lossy(&child.stderr)
    );
    let summary = String::from_utf8_lossy(&child.stdout);
    assert!(
        summary.contains("run summary") && summary.contains("sink: sent"),
        "{summary}"
    );

    let mut buf = [0u8; 128];
    let mut frames = Vec::new();
    while let Ok(n) = rx.recv(&mut buf) {
        frames.push(buf[..n].to_vec());
    }
    // 0.6 s at the profile's 100 Hz output limit.
    assert!(frames.len() >= 30, "received {} frames", frames.len());
    let mut last_t = 0u64;
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.len(), 64);
        assert_eq!(&f[0..4], b"PSP1");
        assert_eq!(u16::from_le_bytes([f[4], f[5]]), 1);
        let crc = u32::from_le_bytes(f[60..64].try_into().unwrap());
        assert_eq!(crc, crc32(&f[..60]), "frame {i}: bad CRC");
        let t = u64::from_le_bytes(f[12..20].try_into().unwrap());
        assert!(t >= last_t, "frame {i}: time goes back");
        last_t = t;
        let q: Vec<f32> = (0..4)
            .map(|k| f32::from_le_bytes(f[32 + 4 * k..36 + 4 * k].try_into().unwrap()))
            .collect();
        let n = q.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-4, "frame {i}: |q| = {n}");
    }
    assert!(last_t >= 400_000, "stream ended at {last_t} µs");
}
