//! One initialisation (global rotation search at a known centre) of the cube and of the L-block at
//! 346x260, on synthetic observations rendered by the rasterizer: the template pre-selection (the
//! default, with its centre search; without it) against the exhaustive render of every grid rotation (`template_points: 0`); and one
//! slice of the tracking scan for a challenger turn (`Initialiser::scan_turn`, a quarter of the
//! grid, as the tracker runs it every step).
#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use posestreamer_tracker::init::{InitConfig, Initialiser};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::symmetry::SymmetryGroup;
use std::hint::black_box;

mod support;
use support::{edge_observation, lblock, truth, CALIB};

fn benches(c: &mut Criterion) {
    let truth = truth();
    let c0 = truth.translation.vector;
    let mut g = c.benchmark_group("init");
    g.sample_size(10);
    for (name, mesh) in [("cube", Mesh::cube(0.057)), ("lblock", lblock())] {
        let obs = edge_observation(&mesh, &truth);
        let group = SymmetryGroup::new(mesh.symmetry());
        for (label, config) in [
            ("templates", InitConfig::default()),
            // What the centre search costs.
            (
                "templates, no centre search",
                InitConfig {
                    centre_search_px: 0,
                    ..InitConfig::default()
                },
            ),
            // What the search costs besides the refinement of the best candidates.
            (
                "templates, no refinement",
                InitConfig {
                    refine_iterations: 0,
                    ..InitConfig::default()
                },
            ),
            (
                "exhaustive",
                InitConfig {
                    template_points: 0,
                    ..InitConfig::default()
                },
            ),
        ] {
            let t0 = std::time::Instant::now();
            let mut init = Initialiser::new(config, CALIB, &mesh);
            let built = t0.elapsed();
            let r = init.initialise(&obs, c0);
            println!(
                "{name} {label}: {} rotations, templates {} bytes, construction {:.1} ms, \
                 error {:.2}° {:.2} mm, score {:.3}",
                init.rotations().len(),
                init.templates().map_or(0, |t| t.bytes()),
                built.as_secs_f64() * 1e3,
                group.angle(&r.pose.rotation, &truth.rotation).to_degrees(),
                (r.pose.translation.vector - c0).norm() * 1e3,
                r.score
            );
            g.bench_function(format!("initialise {name} 346x260 ({label})"), |b| {
                b.iter(|| init.initialise(black_box(&obs), c0));
            });
        }
        // The scan from a track half a turn off about the first principal axis.
        let mut init = Initialiser::new(InitConfig::default(), CALIB, &mesh);
        let axis = nalgebra::Unit::new_normalize(mesh.principal_axes()[0]);
        let half = nalgebra::UnitQuaternion::from_axis_angle(&axis, core::f64::consts::PI);
        let track = nalgebra::Isometry3::from_parts(truth.translation, truth.rotation * half);
        let steps = posestreamer_tracker::init::SCAN_PASS_STEPS;
        g.bench_function(
            format!("scan slice {name} 346x260 (1/{steps} of the grid)"),
            |b| {
                b.iter(|| init.scan_turn(black_box(&obs), &track));
            },
        );
    }
    g.finish();
}

criterion_group!(init, benches);
criterion_main!(init);
