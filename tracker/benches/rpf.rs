//! One RPF step (64 hypotheses, 96x96 region), observation updates (event counts, RGB frames), and initialisation of the cube
//! at 346x260, on synthetic observations rendered by the rasterizer.
#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::UnitQuaternion;
use posestreamer_hal::{FrameMeta, ImageFrame, PixelFormat};
use posestreamer_tracker::init::{InitConfig, Initialiser};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::raster::Roi;
use posestreamer_tracker::rng::Rng;
use posestreamer_tracker::rpf::{Observation, Rpf, RpfConfig};
use std::hint::black_box;

mod support;
use support::{edge_map, truth, CALIB};

/// On-CPU time of this thread, ns (Linux `schedstat`; 0 elsewhere). The build machine is shared, so
/// wall-clock figures include waiting for a core; this is the one-core cost.
fn cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// Mean on-CPU time of `f` over `n` runs, µs.
fn cpu_us(n: u32, mut f: impl FnMut()) -> f64 {
    let t0 = cpu_ns();
    for _ in 0..n {
        f();
    }
    (cpu_ns() - t0) as f64 / f64::from(n) / 1e3
}

fn benches(c: &mut Criterion) {
    let mesh = Mesh::cube(0.057);
    let truth = truth();
    let edges = edge_map(&mesh, &truth);
    let counts: Vec<i16> = edges.iter().map(|&e| i16::from(e != 0) * 3).collect();
    let mut obs = Observation::new(CALIB.width, CALIB.height);
    obs.set_from_edges(&edges, CALIB.width, CALIB.height)
        .unwrap();

    let mut g = c.benchmark_group("rpf");
    g.bench_function("observation from event counts 346x260 (edges + EDT)", |b| {
        b.iter(|| {
            obs.set_from_event_counts(black_box(&counts), CALIB.width, CALIB.height)
                .unwrap();
        });
    });
    // A frame step's observation: RGB edges and the distance transform over a 130 px square
    // around the object (about a tracking step's region), from a clean frame and from one with
    // scene c's noise (σ 7.65 grey levels, 0.8 % impulses), which the median filter must clean.
    let c0 = truth.translation.vector;
    let (u, v) = (
        CALIB.fx * c0.x / c0.z + CALIB.cx,
        CALIB.fy * c0.y / c0.z + CALIB.cy,
    );
    let region = Roi::centred(u, v, 130);
    for (name, sigma, impulses) in [("clean", 0.0, 0.0), ("noisy", 7.65, 0.008)] {
        let mut rng = Rng::new(7);
        let px: Vec<u8> = edges
            .iter()
            .flat_map(|&e| {
                let grey = if rng.uniform() < impulses {
                    if rng.uniform() < 0.5 {
                        0.0
                    } else {
                        255.0
                    }
                } else {
                    let base = if e != 0 { 190.0 } else { 60.0 };
                    (base + sigma * rng.gaussian()).round().clamp(0.0, 255.0)
                };
                [grey as u8; 3]
            })
            .collect();
        let meta = FrameMeta {
            width: CALIB.width,
            height: CALIB.height,
            stride: 3 * CALIB.width as usize,
            format: PixelFormat::Rgb8,
            t_us: 0,
            exposure_us: 0,
        };
        let frame = ImageFrame::new(meta, &px).unwrap();
        let mut frame_obs = Observation::new(CALIB.width, CALIB.height);
        frame_obs.set_region(Some(region));
        g.bench_function(
            format!("observation from an RGB frame 346x260, 130 px region, {name}"),
            |b| b.iter(|| frame_obs.set_from_frame(black_box(&frame)).unwrap()),
        );
    }
    let mut rpf = Rpf::new(RpfConfig::default(), CALIB, &mesh);
    let moved = c0 * ((c0.norm() + 0.03) / c0.norm());
    let pivot =
        UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), 0.05) * truth.rotation;
    let r = rpf.step(&obs, moved, pivot);
    println!(
        "step: error {:.2} mm, {} iterations",
        (r.pose.translation.vector - c0).norm() * 1e3,
        r.refine_iterations
    );
    g.bench_function("step 64 hypotheses 96x96 ROI, 8 LM iterations", |b| {
        b.iter(|| rpf.step(black_box(&obs), moved, pivot));
    });
    let mut no_refine = Rpf::new(
        RpfConfig {
            refine_iterations: 0,
            ..RpfConfig::default()
        },
        CALIB,
        &mesh,
    );
    g.bench_function("step 64 hypotheses 96x96 ROI, no refinement", |b| {
        b.iter(|| no_refine.step(black_box(&obs), moved, pivot));
    });
    // The multi-start only runs when the first refinement's residual is poor (never on this clean
    // synthetic observation), so its cost is shown with the rule forced on.
    let forced = RpfConfig {
        multistart_residual_px: 0.0,
        ..RpfConfig::default()
    };
    let mut forced_step = Rpf::new(forced, CALIB, &mesh);
    g.bench_function("step 64 hypotheses 96x96 ROI, multi-start forced", |b| {
        b.iter(|| forced_step.step(black_box(&obs), moved, pivot));
    });
    // What the tracker runs every step: refinement from the predicted pose only.
    let refine_only = RpfConfig {
        hypotheses: 1,
        include_prior: true,
        ..RpfConfig::default()
    };
    let mut track = Rpf::new(refine_only, CALIB, &mesh);
    g.bench_function("refine-only step (1 hypothesis)", |b| {
        b.iter(|| track.step(black_box(&obs), c0, pivot));
    });
    let mut track_forced = Rpf::new(
        RpfConfig {
            multistart_residual_px: 0.0,
            ..refine_only
        },
        CALIB,
        &mesh,
    );
    g.bench_function("refine-only step (1 hypothesis), multi-start forced", |b| {
        b.iter(|| track_forced.step(black_box(&obs), c0, pivot));
    });
    println!(
        "on-CPU: step, multi-start forced {:.0} µs, refine-only {:.0} µs, refine-only forced {:.0} µs",
        cpu_us(300, || {
            black_box(forced_step.step(&obs, moved, pivot));
        }),
        cpu_us(300, || {
            black_box(track.step(&obs, c0, pivot));
        }),
        cpu_us(300, || {
            black_box(track_forced.step(&obs, c0, pivot));
        }),
    );
    let mut init = Initialiser::new(InitConfig::default(), CALIB, &mesh);
    println!(
        "on-CPU: observation {:.0} µs, step {:.0} µs, step without refinement {:.0} µs, init {:.0} µs",
        cpu_us(200, || obs.set_from_event_counts(&counts, CALIB.width, CALIB.height).unwrap()),
        cpu_us(500, || {
            black_box(rpf.step(&obs, moved, pivot));
        }),
        cpu_us(500, || {
            black_box(no_refine.step(&obs, moved, pivot));
        }),
        cpu_us(20, || {
            black_box(init.initialise(&obs, c0));
        }),
    );
    println!(
        "init: {} grid rotations after symmetry reduction",
        init.rotations().len()
    );
    g.sample_size(10);
    g.bench_function("initialise cube 346x260 (4608-rotation grid)", |b| {
        b.iter(|| init.initialise(black_box(&obs), c0));
    });
    g.finish();
}

criterion_group!(rpf, benches);
criterion_main!(rpf);
