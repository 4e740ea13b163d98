//! pymavlink decodes our `ODOMETRY`, `VISION_POSITION_ESTIMATE` and `ATT_POS_MOCAP`, sent through the real
//! sink (camera → world transform, rate limit, queue) over UDP on loopback and over a socat pty
//! pair, and every field matches the world-frame pose the test started from.

#![allow(clippy::unwrap_used)]

mod wire_support;

use std::time::Duration;

use posestreamer_drivers::frame::CameraToWorld;
use posestreamer_drivers::sink::{self, Encoding, SinkAddr, SinkConfig};
use posestreamer_drivers::wire::mav::{MavlinkOptions, MessageSet};
use posestreamer_hal::{PoseFlags, PoseSample};
use serde_json::Value;
use wire_support::*;

/// The Jetson profile's camera → body-FRD transform.
const T_WC: [f64; 3] = [0.10, 0.0, 0.05];
const Q_WC: [f64; 4] = [0.5, 0.5, 0.5, 0.5];
const N: usize = 12;
const LOST_AT: usize = 7;
const SYSTEM_ID: u8 = 42;
const COMPONENT_ID: u8 = 197;

/// What a pose should look like on the wire (world frame), and the camera-frame pose that is sent.
struct Case {
    t_us: u64,
    p_world: [f64; 3],
    rpy: [f64; 3],
    q_world: [f64; 4],
    confidence: f32,
    flags: PoseFlags,
    reset_counter: u64,
    sample: PoseSample,
}

fn cases() -> Vec<Case> {
    let mut resets = 0;
    (0..N)
        .map(|i| {
            let f = i as f64;
            let p_world = [0.3 + 0.01 * f, -0.2 + 0.02 * f, -1.0 + 0.005 * f];
            let rpy = [0.1 + 0.05 * f, -0.2 + 0.03 * f, -2.5 + 0.4 * f];
            let q_world = q_from_rpy(rpy[0], rpy[1], rpy[2]);
            let mut flags = PoseFlags::TRACKING;
            if i == 4 || i == 9 {
                flags.insert(PoseFlags::REINITIALISED);
                resets += 1;
            }
            if i == LOST_AT {
                flags = PoseFlags::LOST;
            }
            // T_cam_obj = T_world_cam^-1 ∘ T_world_obj.
            let q_cw = qconj(Q_WC);
            let d = [
                p_world[0] - T_WC[0],
                p_world[1] - T_WC[1],
                p_world[2] - T_WC[2],
            ];
            let sample = PoseSample {
                t_us: 1_000_000 + 10_000 * i as u64,
                position_m: qrot(q_cw, d),
                orientation_wxyz: qmul(q_cw, q_world),
                confidence: 0.05 + 0.08 * i as f32,
                flags,
            };
            Case {
                t_us: sample.t_us,
                p_world,
                rpy,
                q_world,
                confidence: sample.confidence,
                flags,
                reset_counter: resets,
                sample,
            }
        })
        .collect()
}

fn expected_quality(c: &Case) -> i64 {
    if c.flags.contains(PoseFlags::LOST) {
        -1
    } else {
        ((c.confidence * 100.0).round() as i64).max(1)
    }
}

fn check_position(what: &str, m: &Value, c: &Case) {
    for (k, want) in ["x", "y", "z"].iter().zip(c.p_world) {
        assert_close(&format!("{what}.{k}"), num(&m[*k]), want, 2e-6);
    }
}

fn check_q(what: &str, q: &Value, c: &Case) {
    let got: Vec<f64> = q.as_array().unwrap().iter().map(num).collect();
    let dot: f64 = got.iter().zip(c.q_world).map(|(a, b)| a * b).sum();
    let s = dot.signum();
    for (k, (g, w)) in got.iter().zip(c.q_world).enumerate() {
        assert_close(&format!("{what}.q[{k}]"), *g, s * w, 2e-6);
    }
    assert!(got[0] >= 0.0, "{what}: w < 0 ({got:?})");
}

fn send_and_check(address: &str, peer: Peer) {
    let cases = cases();
    let mut sink = sink::open(&SinkConfig {
        address: SinkAddr::parse(address).unwrap(),
        encoding: Encoding::Mavlink(MavlinkOptions {
            system_id: SYSTEM_ID,
            component_id: COMPONENT_ID,
            messages: MessageSet::ALL,
        }),
        rate_hz: 100.0,
        queue_len: 64,
        camera_to_world: CameraToWorld::new(T_WC, Q_WC).unwrap(),
    })
    .unwrap();
    for c in &cases {
        sink.send_with_latency(&c.sample, 250).unwrap();
    }
    let stats = sink.close(Duration::from_secs(10));
    let (msgs, summary) = peer.finish();

    let want_messages = 3 * N - 2;
    assert_eq!(
        (
            stats.sent,
            stats.messages_sent,
            stats.dropped,
            stats.rate_limited,
            stats.errors
        ),
        (N as u64, want_messages as u64, 0, 0, 0),
        "{stats}"
    );
    assert_eq!(summary["bad"], 0, "pymavlink saw bad data: {summary}");
    assert_eq!(msgs.len(), want_messages, "{summary}");

    let mut it = msgs.iter().enumerate();
    for (i, c) in cases.iter().enumerate() {
        let lost = i == LOST_AT;
        let kinds: &[&str] = if lost {
            &["ODOMETRY"]
        } else {
            &["ODOMETRY", "VISION_POSITION_ESTIMATE", "ATT_POS_MOCAP"]
        };
        for kind in kinds {
            let (n, m) = it.next().unwrap();
            let what = format!("pose {i} {kind}");
            assert_eq!(m["_type"], *kind, "{what}: {m}");
            assert_eq!(m["_stx"], 0xFD, "{what}: not MAVLink 2");
            assert_eq!(
                (m["_sys"].as_u64(), m["_comp"].as_u64()),
                (Some(42), Some(197))
            );
            assert_eq!(
                m["_seq"].as_u64(),
                Some(n as u64 % 256),
                "{what}: packet sequence"
            );
            match *kind {
                "ODOMETRY" => {
                    assert_eq!(m["_id"], 331);
                    assert_eq!(m["time_usec"].as_u64(), Some(c.t_us), "{what}");
                    check_position(&what, m, c);
                    check_q(&what, &m["q"], c);
                    assert_eq!(m["frame_id"], 20, "{what}: MAV_FRAME_LOCAL_FRD");
                    assert_eq!(m["child_frame_id"], 12, "{what}: MAV_FRAME_BODY_FRD");
                    assert_eq!(m["estimator_type"], 2, "{what}: MAV_ESTIMATOR_TYPE_VISION");
                    assert_eq!(m["quality"].as_i64(), Some(expected_quality(c)), "{what}");
                    assert_eq!(m["reset_counter"].as_u64(), Some(c.reset_counter), "{what}");
                    for k in ["vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed"] {
                        assert!(num(&m[k]).is_nan(), "{what}: {k} should be NaN (unknown)");
                    }
                    assert!(
                        num(&m["pose_covariance"][0]).is_nan(),
                        "{what}: covariance unknown"
                    );
                    assert!(num(&m["velocity_covariance"][0]).is_nan());
                }
                "VISION_POSITION_ESTIMATE" => {
                    assert_eq!(m["_id"], 102);
                    assert_eq!(m["usec"].as_u64(), Some(c.t_us), "{what}");
                    check_position(&what, m, c);
                    for (k, want) in ["roll", "pitch", "yaw"].iter().zip(c.rpy) {
                        assert_close(&format!("{what}.{k}"), num(&m[*k]), want, 1e-5);
                    }
                    assert_eq!(m["reset_counter"].as_u64(), Some(c.reset_counter), "{what}");
                    assert!(num(&m["covariance"][0]).is_nan());
                }
                _ => {
                    assert_eq!(m["_id"], 138);
                    assert_eq!(m["time_usec"].as_u64(), Some(c.t_us), "{what}");
                    check_position(&what, m, c);
                    check_q(&what, &m["q"], c);
                    assert!(num(&m["covariance"][0]).is_nan());
                }
            }
        }
    }
}

#[test]
fn pymavlink_decodes_all_three_messages_over_udp() {
    let peer = Peer::start(
        "mavlink_peer.py",
        &["--udp", "--count", &(3 * N - 2).to_string()],
    );
    let port = peer.ready();
    send_and_check(&format!("udp://127.0.0.1:{port}"), peer);
}

#[test]
fn pymavlink_decodes_all_three_messages_over_a_serial_pty() {
    let dir = TempDir::new("wire-mav");
    let pty = PtyPair::start(&dir.0);
    let b = pty.b.to_str().unwrap().to_owned();
    let peer = Peer::start(
        "mavlink_peer.py",
        &["--serial", &b, "--count", &(3 * N - 2).to_string()],
    );
    peer.ready();
    send_and_check(&format!("serial://{}?baud=921600", pty.a.display()), peer);
    pty.stop();
}
