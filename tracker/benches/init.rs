//! One initialisation (global rotation search at a known centre) of the cube and of the L-block at
//! 346x260, on synthetic observations rendered by the rasterizer: the template pre-selection (the
//! default) against the exhaustive render of every grid rotation (`template_points: 0`).
#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use posestreamer_hal::StereoCalib;
use posestreamer_tracker::init::{InitConfig, Initialiser};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::raster::{Camera, Passes, Rasterizer, RenderTarget};
use posestreamer_tracker::rpf::Observation;
use posestreamer_tracker::symmetry::{Symmetry, SymmetryGroup};
use std::hint::black_box;

const CALIB: StereoCalib = StereoCalib {
    width: 346,
    height: 260,
    fx: 300.0,
    fy: 300.0,
    cx: 172.5,
    cy: 129.5,
    baseline_m: 0.1,
};

/// The L-block of `firmware-config/objects/lblock.obj` (vertex and triangle lines only).
fn lblock() -> Mesh {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../firmware-config/objects/lblock.obj"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let mut v = Vec::new();
    let mut f = Vec::new();
    for line in text.lines() {
        let mut w = line.split_whitespace();
        match w.next() {
            Some("v") => {
                let p: Vec<f32> = w.map(|x| x.parse().unwrap()).collect();
                v.push([p[0], p[1], p[2]]);
            }
            Some("f") => {
                let i: Vec<u32> = w
                    .map(|x| x.split('/').next().unwrap().parse::<u32>().unwrap() - 1)
                    .collect();
                f.push([i[0], i[1], i[2]]);
            }
            _ => {}
        }
    }
    Mesh::from_triangles(&v, &f, Symmetry::None).unwrap()
}

/// The edge map of `mesh` at `pose` over the whole image.
fn observation(mesh: &Mesh, pose: &Isometry3<f64>) -> Observation {
    let mut t = RenderTarget::new(CALIB.width, CALIB.height);
    Rasterizer::new(mesh, 64).render(mesh, pose, &Camera::from_calib(&CALIB), &mut t, Passes::ALL);
    let mut o = Observation::new(CALIB.width, CALIB.height);
    o.set_from_edges(t.edges(), CALIB.width, CALIB.height)
        .unwrap();
    o
}

fn benches(c: &mut Criterion) {
    let truth = Isometry3::from_parts(
        Translation3::new(0.02, -0.01, 0.45),
        UnitQuaternion::from_euler_angles(0.4, -0.6, 0.3),
    );
    let c0 = truth.translation.vector;
    let mut g = c.benchmark_group("init");
    g.sample_size(10);
    for (name, mesh) in [("cube", Mesh::cube(0.057)), ("lblock", lblock())] {
        let obs = observation(&mesh, &truth);
        let group = SymmetryGroup::new(mesh.symmetry());
        for (label, config) in [
            ("templates", InitConfig::default()),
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
    }
    g.finish();
}

criterion_group!(init, benches);
criterion_main!(init);
