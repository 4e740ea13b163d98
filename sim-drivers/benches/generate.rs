//! Generation speed of the simulated rig: 0.1 s of scene a (346×260 stereo, both event streams and
//! the RGB frames), at the slow start of the ramp and at full speed.
#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use posestreamer_hal::{Event, EventSource, StereoFrameSource};
use posestreamer_sim::{MotionParams, SceneKind, SimConfig, SimRig};

fn run(cfg: &SimConfig) -> usize {
    let (mut f, mut l, mut r, _t) = SimRig::new(cfg.clone()).unwrap().split();
    let mut buf = vec![Event::default(); 8192];
    let mut n = 0;
    for src in [&mut l, &mut r] {
        loop {
            let k = src.read(&mut buf, u64::MAX).unwrap();
            n += k;
            if k == 0 && src.is_finished() {
                break;
            }
        }
    }
    let len = f.frame_len();
    let (mut a, mut b) = (vec![0u8; len], vec![0u8; len]);
    while f.capture(&mut a, &mut b).unwrap().is_some() {}
    n
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("sim_scene_a_0.1s");
    g.sample_size(10);
    let slow = SimConfig::new(SceneKind::A, 1).with_seconds(0.1);
    g.bench_function("slow_start", |b| b.iter(|| run(&slow)));
    let mut fast = slow.clone();
    if let MotionParams::Spin(s) = &mut fast.motion {
        s.omega_min_rad_s = 80.0;
    }
    g.bench_function("extreme_80rad_s", |b| b.iter(|| run(&fast)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
