//! The event camera model: brightness ramps, static scenes, the read contract.
#![allow(clippy::unwrap_used)]

use posestreamer_hal::{Event, EventSource, Polarity, StereoCalib};
use posestreamer_sim::{LinearParams, MotionParams, SceneKind, SimConfig, SimRig};

/// A small rig with the cube standing still in the middle.
fn static_cfg(seed: u64) -> SimConfig {
    let mut cfg = SimConfig::new(SceneKind::A, seed).without_noise();
    cfg.calib = StereoCalib {
        width: 64,
        height: 48,
        fx: 60.0,
        fy: 60.0,
        cx: 31.5,
        cy: 23.5,
        baseline_m: 0.1,
    };
    cfg.motion = MotionParams::Linear(LinearParams {
        position_m: [0.0, 0.0, 0.45],
        orientation_wxyz: [0.9, 0.3, 0.2, 0.1],
        ..LinearParams::default()
    });
    cfg.render.samples_per_pixel = 4;
    cfg
}

fn read_all(
    src: &mut impl EventSource<Error = posestreamer_sim::SimError>,
    chunk: usize,
    step_us: u64,
) -> Vec<Event> {
    let mut out = Vec::new();
    let mut buf = vec![Event::default(); chunk];
    let mut until = 0;
    while !src.is_finished() {
        until += step_us;
        loop {
            let n = src.read(&mut buf, until).unwrap();
            assert!(
                buf[..n].iter().all(|e| e.t_us < until),
                "event past the bound"
            );
            out.extend_from_slice(&buf[..n]);
            if n < buf.len() {
                break;
            }
        }
        assert!(until < 1_000_000_000, "stream never ends");
    }
    out
}

/// Per-pixel event counts and polarities of a rig with a global illumination ramp.
fn ramp_counts(log_rate: f64, sigma: f64) -> (Vec<u32>, Vec<Event>, f64) {
    let mut cfg = static_cfg(3).with_seconds(1.0);
    cfg.lighting.illumination_log_rate_per_s = log_rate;
    cfg.events.contrast_sigma = sigma;
    cfg.events.log_eps = 1e-9; // log(ε + I) ≈ log I, so Δ log I = rate · T exactly
    let rig = SimRig::new(cfg.clone()).unwrap();
    let (_f, mut left, _r, _t) = rig.split();
    let ev = read_all(&mut left, 4096, 10_000);
    let mut counts = vec![0u32; 64 * 48];
    for e in &ev {
        counts[usize::from(e.y) * 64 + usize::from(e.x)] += 1;
    }
    (
        counts,
        ev,
        (log_rate * cfg.seconds).abs() / cfg.events.contrast_threshold,
    )
}

#[test]
fn brightness_ramp_gives_one_event_per_threshold_with_the_sign_of_the_change() {
    for rate in [2.1, -2.1] {
        // Without mismatch every pixel fires ⌊|Δ log I| / C⌋ times.
        let (counts, ev, expected) = ramp_counts(rate, 0.0);
        let want = if rate > 0.0 {
            Polarity::On
        } else {
            Polarity::Off
        };
        assert!(
            ev.iter().all(|e| e.polarity == want),
            "a pixel fired the wrong polarity"
        );
        for (p, &c) in counts.iter().enumerate() {
            let err = (f64::from(c) - expected).abs() / expected;
            assert!(
                err <= 0.1,
                "pixel {p}: {c} events for |Δlog I|/C = {expected:.2}"
            );
        }
        assert!(ev.windows(2).all(|w| w[0].t_us <= w[1].t_us));
    }
    // With the default mismatch (σ = 0.03) the mean count still matches within 10 %.
    let (counts, _, expected) = ramp_counts(2.1, 0.03);
    let mean = counts.iter().map(|&c| f64::from(c)).sum::<f64>() / counts.len() as f64;
    assert!(
        (mean - expected).abs() / expected <= 0.1,
        "mean {mean} vs {expected}"
    );
    let spread = counts.iter().max().unwrap() - counts.iter().min().unwrap();
    assert!(
        spread >= 2,
        "mismatch must make pixels differ (spread {spread})"
    );
}

#[test]
fn static_scene_yields_only_noise_events_at_the_configured_rate() {
    let rig = SimRig::new(static_cfg(4).with_seconds(1.0)).unwrap();
    let (_f, mut left, _r, _t) = rig.split();
    assert!(
        read_all(&mut left, 512, 50_000).is_empty(),
        "a noiseless static scene fired"
    );

    let rate_hz = 5.0;
    let mut cfg = static_cfg(4).with_seconds(2.0);
    cfg.events.noise_rate_hz = rate_hz;
    let rig = SimRig::new(cfg).unwrap();
    let (_f, mut left, _r, _t) = rig.split();
    let ev = read_all(&mut left, 512, 50_000);
    let stats = left.stats();
    assert_eq!(stats.signal_events, 0);
    let expected = rate_hz * 2.0 * 64.0 * 48.0;
    let n = ev.len() as f64;
    assert!(
        (n - expected).abs() < 5.0 * expected.sqrt(),
        "{n} noise events, expected {expected}"
    );
    let on = ev.iter().filter(|e| e.polarity == Polarity::On).count() as f64;
    assert!((on / n - 0.5).abs() < 0.03);
}

#[test]
fn read_contract_holds_for_any_chunking() {
    let mut cfg = SimConfig::new(SceneKind::A, 9).with_seconds(0.15);
    cfg.calib = StereoCalib {
        width: 96,
        height: 72,
        fx: 90.0,
        fy: 90.0,
        cx: 47.5,
        cy: 35.5,
        baseline_m: 0.1,
    };
    if let MotionParams::Spin(s) = &mut cfg.motion {
        s.omega_min_rad_s = 20.0;
    }
    let a = {
        let (_f, mut l, _r, _t) = SimRig::new(cfg.clone()).unwrap().split();
        read_all(&mut l, 7, 333)
    };
    let b = {
        let (_f, mut l, _r, _t) = SimRig::new(cfg).unwrap().split();
        read_all(&mut l, 100_000, 50_000)
    };
    assert!(a.len() > 1000, "{} events", a.len());
    assert_eq!(a, b, "the stream depends on how it is read");
    assert!(a.windows(2).all(|w| w[0].t_us <= w[1].t_us));
    assert!(a.iter().all(|e| e.x < 96 && e.y < 72 && e.t_us <= 150_000));
}
