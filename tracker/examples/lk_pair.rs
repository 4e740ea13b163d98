//! Tracks points from one PNG to another with our pyramidal LK and reports time and endpoint error;
//! used by `scripts/lk-vs-opencv` to compare with OpenCV on identical inputs.
//!
//! `lk_pair A.png B.png POINTS.txt [window] [levels] [repeats]`: POINTS.txt holds one point per line,
//! `x0 y0 x1_true y1_true` (px). Prints `ours_total_ms=.. ours_track_ms=.. ours_epe_px=.. tracked=..`:
//! the mean time per call with both pyramids built (like `calcOpticalFlowPyrLK`), the time of the
//! tracking alone, and the mean endpoint error over the tracked points.
#![allow(clippy::unwrap_used, missing_docs)]

use posestreamer_tracker::m3d::image::Pyramid;
use posestreamer_tracker::m3d::lk::{Lk, LkParams};
use std::time::Instant;

fn load(path: &str) -> (usize, usize, Vec<u8>) {
    let img = image::open(path).unwrap().to_luma8();
    (img.width() as usize, img.height() as usize, img.into_raw())
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        eprintln!("usage: lk_pair A.png B.png POINTS.txt [window] [levels] [repeats]");
        std::process::exit(2);
    }
    let (w, h, a) = load(&args[1]);
    let (w2, h2, b) = load(&args[2]);
    assert!(w == w2 && h == h2, "images differ in size");
    let mut pts = Vec::new();
    let mut truth = Vec::new();
    for line in std::fs::read_to_string(&args[3]).unwrap().lines() {
        let v: Vec<f32> = line
            .split_whitespace()
            .map(|s| s.parse().unwrap())
            .collect();
        if v.len() >= 4 {
            pts.push([v[0], v[1]]);
            truth.push([v[2], v[3]]);
        }
    }
    let window = args.get(4).map_or(21, |s| s.parse().unwrap());
    let levels = args.get(5).map_or(3, |s| s.parse().unwrap());
    let repeats: usize = args.get(6).map_or(200, |s| s.parse().unwrap());
    let mut pa = Pyramid::new(w, h, levels);
    let mut pb = Pyramid::new(w, h, levels);
    let mut lk = Lk::new(LkParams {
        window_px: window,
        ..LkParams::default()
    });
    let mut next = pts.clone();
    let mut status = vec![false; pts.len()];
    let mut run = |with_pyr: bool, pa: &mut Pyramid, pb: &mut Pyramid| {
        if with_pyr {
            pa.build(&a);
            pb.build(&b);
        }
        next.copy_from_slice(&pts);
        lk.track(pa, pb, &pts, &mut next, &mut status);
    };
    // Warm-up, then timed runs (the best of 5 batches, like `timeit`).
    for _ in 0..10 {
        run(true, &mut pa, &mut pb);
    }
    let mut time = |with_pyr: bool| {
        let mut best = f64::MAX;
        for _ in 0..5 {
            let t0 = Instant::now();
            for _ in 0..repeats {
                run(with_pyr, &mut pa, &mut pb);
            }
            best = best.min(t0.elapsed().as_secs_f64() * 1e3 / repeats as f64);
        }
        best
    };
    let total = time(true);
    let track = time(false);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for ((q, t), s) in next.iter().zip(&truth).zip(&status) {
        if *s {
            sum += f64::from((q[0] - t[0]).hypot(q[1] - t[1]));
            n += 1;
        }
    }
    println!(
        "ours_total_ms={total:.4} ours_track_ms={track:.4} ours_epe_px={:.4} tracked={n}/{}",
        sum / n.max(1) as f64,
        pts.len()
    );
}
