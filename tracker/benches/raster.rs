//! Rasterizer throughput (triangles/s, pixels/s) on the cube and a tessellated sphere at 346x260,
//! the scoring render of a 96x96 region, and the same scenes through `euc` as a reference.
#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use euc::{buffer::Buffer2d, rasterizer, Pipeline, Target};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::raster::{Camera, Passes, Rasterizer, RenderTarget, Roi};
use posestreamer_tracker::symmetry::Symmetry;
use std::hint::black_box;

const W: u32 = 346;
const H: u32 = 260;
const CAM: Camera = Camera {
    fx: 300.0,
    fy: 300.0,
    cx: 172.5,
    cy: 129.5,
};

fn sphere(radius: f32, rings: u32, segments: u32) -> Mesh {
    let mut p = vec![[0.0, 0.0, radius], [0.0, 0.0, -radius]];
    for r in 1..rings {
        let th = core::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..segments {
            let ph = core::f32::consts::TAU * s as f32 / segments as f32;
            p.push([
                radius * th.sin() * ph.cos(),
                radius * th.sin() * ph.sin(),
                radius * th.cos(),
            ]);
        }
    }
    let idx = |r: u32, s: u32| 2 + (r - 1) * segments + (s % segments);
    let mut t = Vec::new();
    for s in 0..segments {
        t.push([0, idx(1, s), idx(1, s + 1)]);
        t.push([1, idx(rings - 1, s + 1), idx(rings - 1, s)]);
        for r in 1..rings - 1 {
            t.push([idx(r, s), idx(r + 1, s), idx(r + 1, s + 1)]);
            t.push([idx(r, s), idx(r + 1, s + 1), idx(r, s + 1)]);
        }
    }
    Mesh::from_triangles(&p, &t, Symmetry::None).unwrap()
}

fn pose(z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.01, -0.005, z),
        UnitQuaternion::from_euler_angles(0.4, -0.6, 0.3),
    )
}

/// The same scene through `euc`: camera-frame vertices to clip space by the same intrinsics.
struct EucScene<'a> {
    cam: &'a [[f32; 3]],
}

impl Pipeline for EucScene<'_> {
    type Vertex = u32;
    type VsOut = ();
    type Pixel = u32;

    fn vert(&self, v: &u32) -> ([f32; 4], ()) {
        let [x, y, z] = self.cam[*v as usize];
        // u = fx x / z + cx over [−0.5, W − 0.5] → x_ndc ∈ [−1, 1]; y flipped (euc's y is up).
        let u = CAM.fx * x + (CAM.cx + 0.5) * z;
        let v = CAM.fy * y + (CAM.cy + 0.5) * z;
        let xc = 2.0 * u / W as f32 - z;
        let yc = -(2.0 * v / H as f32 - z);
        let near = 0.01;
        let zc = (z - near) * 0.5; // any monotone depth in [−w, w]
        ([xc, yc, zc, z], ())
    }

    fn frag(&self, _: &()) -> u32 {
        1
    }
}

/// On-CPU time of this thread, ns (Linux `schedstat`; 0 elsewhere): the one-core cost on a shared box.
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

fn bench_mesh(c: &mut Criterion, name: &str, mesh: &Mesh, p: &Isometry3<f64>) {
    let mut r = Rasterizer::new(mesh, 1024);
    let mut t = RenderTarget::new(W, H);
    let stats = r.render(mesh, p, &CAM, &mut t, Passes::ALL);
    let covered = t.covered_count() as u64;
    println!(
        "{name}: {} triangles, {} front-facing, {} px covered, {} fragments",
        mesh.faces().len(),
        stats.triangles,
        covered,
        stats.fragments
    );
    let fill = Passes {
        fill: true,
        edge_map: false,
        samples: false,
    };
    let us = cpu_us(300, || {
        black_box(r.render(mesh, p, &CAM, &mut t, fill));
    });
    println!(
        "{name}: on-CPU fill {us:.1} µs = {:.2} M triangles/s, {:.1} M pixels/s",
        mesh.faces().len() as f64 / us,
        covered as f64 / us
    );
    let mut g = c.benchmark_group(format!("raster/{name}"));
    g.throughput(Throughput::Elements(mesh.faces().len() as u64));
    g.bench_function("triangles fill", |b| {
        b.iter(|| {
            r.render(
                mesh,
                black_box(p),
                &CAM,
                &mut t,
                Passes {
                    fill: true,
                    edge_map: false,
                    samples: false,
                },
            )
        });
    });
    g.throughput(Throughput::Elements(covered));
    g.bench_function("pixels fill", |b| {
        b.iter(|| {
            r.render(
                mesh,
                black_box(p),
                &CAM,
                &mut t,
                Passes {
                    fill: true,
                    edge_map: false,
                    samples: false,
                },
            )
        });
    });
    g.bench_function("pixels fill+edges+samples", |b| {
        b.iter(|| r.render(mesh, black_box(p), &CAM, &mut t, Passes::ALL));
    });
    // Reference: euc at the same size, same triangles, backface culling, depth test.
    let rot = p.rotation.to_rotation_matrix().matrix().cast::<f32>();
    let tr = p.translation.vector.cast::<f32>();
    let cam: Vec<[f32; 3]> = mesh
        .vertices()
        .iter()
        .map(|v| {
            let q = rot * nalgebra::Vector3::new(v[0], v[1], v[2]) + tr;
            [q.x, q.y, q.z]
        })
        .collect();
    let idx: Vec<u32> = mesh.faces().iter().flatten().copied().collect();
    let mut color = Buffer2d::new([W as usize, H as usize], 0u32);
    let mut depth = Buffer2d::new([W as usize, H as usize], 1.0f32);
    let scene = EucScene { cam: &cam };
    color.clear(0);
    depth.clear(1.0);
    scene.draw::<rasterizer::Triangles<_, rasterizer::BackfaceCullingEnabled>, _>(
        &idx,
        &mut color,
        Some(&mut depth),
    );
    let euc_px = color.as_ref().iter().filter(|&&p| p != 0).count();
    println!("{name}: euc covered {euc_px} px (ours {covered})");
    g.bench_function("euc reference (fill, includes clear)", |b| {
        b.iter(|| {
            color.clear(0);
            depth.clear(1.0);
            let scene = EucScene { cam: &cam };
            scene.draw::<rasterizer::Triangles<_, rasterizer::BackfaceCullingEnabled>, _>(
                &idx,
                &mut color,
                Some(&mut depth),
            );
        });
    });
    g.bench_function("ours fill (includes clear and transform)", |b| {
        b.iter(|| {
            r.render(
                mesh,
                black_box(p),
                &CAM,
                &mut t,
                Passes {
                    fill: true,
                    edge_map: false,
                    samples: false,
                },
            )
        });
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    let cube = Mesh::cube(0.057);
    bench_mesh(c, "cube_346x260", &cube, &pose(0.2));
    let s = sphere(0.05, 32, 64);
    bench_mesh(c, "sphere4k_346x260", &s, &pose(0.2));
    // The scoring render RPF does per hypothesis: fill + edge samples in a 96x96 region.
    let mut r = Rasterizer::new(&cube, 256);
    let mut t = RenderTarget::new(96, 96);
    t.set_roi(Roi::centred(179.0, 126.0, 96)).unwrap();
    let p = pose(0.45);
    let us = cpu_us(2000, || {
        black_box(r.render(&cube, &p, &CAM, &mut t, Passes::SCORE));
    });
    println!("cube_roi96: on-CPU score render {us:.1} µs");
    let mut g = c.benchmark_group("raster/cube_roi96");
    g.throughput(Throughput::Elements(1));
    g.bench_function("score render (fill + samples)", |b| {
        b.iter(|| r.render(&cube, black_box(&p), &CAM, &mut t, Passes::SCORE));
    });
    g.bench_function("samples only", |b| {
        b.iter(|| r.render(&cube, black_box(&p), &CAM, &mut t, Passes::SAMPLES));
    });
    g.finish();
}

criterion_group!(raster, benches);
criterion_main!(raster);
