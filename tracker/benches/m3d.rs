//! One whole M3D step on a 346×260 stereo event window (synthetic moving square, 2 ms windows),
//! full and centre-only (the tracker's step while tracking), and the O(n²) clustering of Eq. (1)
//! at its 512-point capacity.
#![allow(clippy::unwrap_used, missing_docs)]

#[path = "../../tests/m3d_support/mod.rs"]
mod m3d_support;

use criterion::{criterion_group, criterion_main, Criterion};
use m3d_support::{event_windows, Scene};
use posestreamer_hal::event::Event;
use posestreamer_tracker::m3d::cluster::{ClusterParams, Clusterer};
use posestreamer_tracker::m3d::{M3d, M3dConfig, M3dOutput};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// CPU time of this thread, ns (Linux schedstat; 0 elsewhere): a load-independent figure beside
/// criterion's wall-clock one on a shared machine.
fn cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

/// One M3D event step: left and right window, end time (µs).
type Step = fn(&mut M3d, &[Event], &[Event], u64) -> M3dOutput;

fn bench(cr: &mut Criterion) {
    let scene = Scene::new(5, 6.0);
    let windows = event_windows(&scene, 0, 2000, 200);
    let mut m3d = M3d::new(M3dConfig::default(), scene.calib).unwrap();
    // Warm up the tracks over the first windows, then cycle through the rest.
    for (t, l, r) in &windows[..20] {
        m3d.step_events(l, r, *t);
    }
    m3d.take_lk_stats();
    let c0 = cpu_ns();
    for (t, l, r) in &windows[20..] {
        m3d.step_events(l, r, *t);
    }
    let cpu_ms = (cpu_ns() - c0) as f64 * 1e-6;
    let st = m3d.take_lk_stats();
    let steps = (windows.len() - 20) as f64;
    println!(
        "one pass: {:.3} ms CPU per step; LK per step: points {:.0}, templates {:.0}, iterations {:.0}",
        cpu_ms / steps,
        st.points as f64 / steps,
        st.templates as f64 / steps,
        st.iterations as f64 / steps
    );
    let mean_events: usize =
        windows.iter().map(|w| w.1.len() + w.2.len()).sum::<usize>() / windows.len();
    println!("mean events per stereo window: {mean_events}");
    // The full step, and the tracker's step while tracking (the features rest while the outline
    // filter is locked), on the same windows.
    let steps: [(&str, Step); 2] = [
        ("m3d_step_events_346x260_stereo", M3d::step_events),
        (
            "m3d_step_events_for_centre_346x260_stereo",
            M3d::step_events_for_centre,
        ),
    ];
    // Time only runs forward: each run of windows 20.. starts from a new M3D warmed up on the
    // first 20 (untimed), instead of stepping back to an earlier window, which its filters would
    // take for a stale one.
    for (name, step) in steps {
        cr.bench_function(name, |bch| {
            bch.iter_custom(|iters| {
                let mut timed = Duration::ZERO;
                let mut done = 0;
                while done < iters {
                    let mut m3d = M3d::new(M3dConfig::default(), scene.calib).unwrap();
                    for (t, l, r) in &windows[..20] {
                        step(&mut m3d, l, r, *t);
                    }
                    let n = (iters - done).min(windows.len() as u64 - 20) as usize;
                    let t0 = Instant::now();
                    for (t, l, r) in &windows[20..20 + n] {
                        black_box(step(&mut m3d, l, r, *t));
                    }
                    timed += t0.elapsed();
                    done += n as u64;
                }
                timed
            });
        });
    }

    let mut c = Clusterer::new(512);
    let mut pos = Vec::new();
    let mut mot = Vec::new();
    let mut s = 1u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    for i in 0..512 {
        let obj = i % 2 == 0;
        pos.push([rnd() * 346.0, rnd() * 260.0]);
        mot.push(if obj {
            [2.0 + rnd() * 0.3, -1.0 + rnd() * 0.3]
        } else {
            [rnd() * 0.05, rnd() * 0.05]
        });
    }
    let params = ClusterParams {
        lambda: 0.3,
        tau: 0.5,
        motion_std_floor: 0.5,
    };
    cr.bench_function("cluster_eq1_512pts", |bch| {
        bch.iter(|| {
            c.cluster(black_box(&pos), black_box(&mot), 346, 260, &params);
            black_box(c.label(0))
        });
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
