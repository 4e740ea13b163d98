//! Pyramidal LK: 256 points, window 21, 3 levels, 640×480, a smooth texture shifted and rotated.
#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use posestreamer_tracker::m3d::image::Pyramid;
use posestreamer_tracker::m3d::lk::{Lk, LkParams};
use std::hint::black_box;

fn texture(x: f64, y: f64) -> f64 {
    let waves = [
        (0.11, 0.07, 0.3, 40.0),
        (-0.05, 0.13, 1.1, 30.0),
        (0.21, -0.17, 2.0, 20.0),
        (0.03, 0.29, 0.7, 15.0),
        (0.31, 0.19, 2.9, 10.0),
    ];
    let v: f64 = waves
        .iter()
        .map(|&(kx, ky, ph, a)| a * (kx * x + ky * y + ph).sin())
        .sum();
    (128.0 + v).clamp(0.0, 255.0)
}

fn pair(w: usize, h: usize) -> (Vec<u8>, Vec<u8>) {
    let (c, s) = (1f64.to_radians().cos(), 1f64.to_radians().sin());
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let (tx, ty) = (5.3, -2.7);
    let mut a = vec![0u8; w * h];
    let mut b = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let (xf, yf) = (x as f64, y as f64);
            a[y * w + x] = texture(xf, yf).round() as u8;
            let (dx, dy) = (xf - cx - tx, yf - cy - ty);
            b[y * w + x] = texture(c * dx + s * dy + cx, -s * dx + c * dy + cy).round() as u8;
        }
    }
    (a, b)
}

fn bench(cr: &mut Criterion) {
    let (w, h) = (640, 480);
    let (a, b) = pair(w, h);
    let pts: Vec<[f32; 2]> = (0..256)
        .map(|i| [40.0 + (i % 16) as f32 * 35.1, 40.0 + (i / 16) as f32 * 25.3])
        .collect();
    let mut pa = Pyramid::new(w, h, 3);
    let mut pb = Pyramid::new(w, h, 3);
    let mut lk = Lk::new(LkParams::default());
    let mut next = pts.clone();
    let mut status = vec![false; pts.len()];
    pa.build(&a);
    pb.build(&b);
    cr.bench_function("lk_track_256pts_w21_l3_640x480", |bch| {
        bch.iter(|| {
            next.copy_from_slice(&pts);
            lk.track(&pa, &pb, &pts, &mut next, &mut status);
            black_box(&next);
        });
    });
    cr.bench_function("lk_pyramids_and_track_256pts_w21_l3_640x480", |bch| {
        bch.iter(|| {
            pa.build(black_box(&a));
            pb.build(black_box(&b));
            next.copy_from_slice(&pts);
            lk.track(&pa, &pb, &pts, &mut next, &mut status);
            black_box(&next);
        });
    });
    cr.bench_function("pyramid_build_3l_640x480", |bch| {
        bch.iter(|| pa.build(black_box(&a)));
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
