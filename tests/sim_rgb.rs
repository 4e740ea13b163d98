//! The RGB cameras and determinism: blur grows with speed; same seed, same bytes.
#![allow(clippy::unwrap_used)]

use posestreamer_hal::{Event, EventSource, StereoCalib, StereoFrameSource};
use posestreamer_sim::{LinearParams, MotionParams, SceneKind, SimConfig, SimRig};

/// The first stereo frame (left, right) of a rig.
fn first_frame(cfg: SimConfig) -> (Vec<u8>, Vec<u8>) {
    let (mut f, _l, _r, _t) = SimRig::new(cfg).unwrap().split();
    let n = f.frame_len();
    let (mut a, mut b) = (vec![0u8; n], vec![0u8; n]);
    f.capture(&mut a, &mut b).unwrap().unwrap();
    (a, b)
}

/// The cube face-on, moving sideways at `v_m_s`, centred at the first frame's mid-exposure (4 ms).
fn moving(v_m_s: f64, x_m: f64) -> SimConfig {
    let mut cfg = SimConfig::new(SceneKind::A, 2)
        .without_noise()
        .with_seconds(0.04);
    cfg.motion = MotionParams::Linear(LinearParams {
        position_m: [x_m - v_m_s * 0.004, 0.0, 0.45],
        velocity_m_s: [v_m_s, 0.0, 0.0],
        ..LinearParams::default()
    });
    cfg
}

/// Width (px) of the changed run along the centre row of the left image.
fn blur_width(frame: &[u8], background: &[u8], width: usize, row: usize) -> usize {
    let changed: Vec<usize> = (0..width)
        .filter(|&x| {
            let i = (row * width + x) * 3;
            (0..3)
                .map(|c| (i32::from(frame[i + c]) - i32::from(background[i + c])).abs())
                .sum::<i32>()
                > 2
        })
        .collect();
    changed.last().unwrap() - changed.first().unwrap() + 1
}

#[test]
fn blur_width_grows_with_speed() {
    let (bg, _) = first_frame(moving(0.0, 100.0));
    let calib = SimConfig::new(SceneKind::A, 2).calib;
    let (w, row) = (calib.width as usize, calib.cy as usize);
    let exposure_s = 0.008;
    let w0 = blur_width(&first_frame(moving(0.0, 0.0)).0, &bg, w, row) as f64;
    // The face-on cube shows its front face, 28.5 mm nearer than its centre.
    assert!(
        (w0 - 0.057 * 300.0 / (0.45 - 0.0285)).abs() < 2.0,
        "static width {w0}"
    );
    let mut last = w0;
    for v in [0.75, 1.5, 3.0] {
        let px_s = v * calib.fx / 0.45;
        let width = blur_width(&first_frame(moving(v, 0.0)).0, &bg, w, row) as f64;
        let ext = width - w0;
        eprintln!(
            "v = {px_s:.0} px/s: width {width} px (static {w0}, v·T = {:.1} px)",
            px_s * exposure_s
        );
        assert!(width > last, "blur did not grow: {width} after {last}");
        assert!(
            ext >= 0.6 * px_s * exposure_s && ext <= px_s * exposure_s + 2.0,
            "extension {ext}"
        );
        last = width;
    }
}

/// A hash of everything a rig streams: both frame streams and both event streams.
fn digest(cfg: SimConfig) -> (u64, usize) {
    let (mut f, mut l, mut r, _t) = SimRig::new(cfg).unwrap().split();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    };
    let n = f.frame_len();
    let (mut a, mut b) = (vec![0u8; n], vec![0u8; n]);
    let mut count = 0;
    while let Some(m) = f.capture(&mut a, &mut b).unwrap() {
        eat(&m.left.t_us.to_le_bytes());
        eat(&a);
        eat(&b);
    }
    let mut buf = vec![Event::default(); 4096];
    for src in [&mut l, &mut r] {
        loop {
            let k = src.read(&mut buf, u64::MAX).unwrap();
            for e in &buf[..k] {
                eat(&e.t_us.to_le_bytes());
                eat(&[e.x as u8, (e.x >> 8) as u8, e.y as u8, e.polarity as u8]);
            }
            count += k;
            if k == 0 && src.is_finished() {
                break;
            }
        }
    }
    (h, count)
}

fn small_scene_c(seed: u64) -> SimConfig {
    let mut cfg = SimConfig::new(SceneKind::C, seed).with_seconds(0.1);
    cfg.calib = StereoCalib {
        width: 128,
        height: 96,
        fx: 111.0,
        fy: 111.0,
        cx: 63.5,
        cy: 47.5,
        baseline_m: 0.1,
    };
    if let MotionParams::Spin(s) = &mut cfg.motion {
        s.omega_min_rad_s = 15.0;
    }
    cfg
}

#[test]
fn same_seed_gives_identical_bytes_and_another_seed_differs() {
    let (a, na) = digest(small_scene_c(21));
    let (b, nb) = digest(small_scene_c(21));
    let (c, _) = digest(small_scene_c(22));
    assert!(na > 1000, "{na} events");
    assert_eq!((a, na), (b, nb));
    assert_ne!(a, c);
}
