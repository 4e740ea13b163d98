//! M3D on a synthetic stereo scene (textured square over a textured background): RGB frames and
//! event windows, centre error against the scene's truth.
#![allow(clippy::unwrap_used)]

mod m3d_support;

use m3d_support::{event_windows, Scene};
use posestreamer_hal::camera::{FrameMeta, ImageFrame, PixelFormat};
use posestreamer_tracker::m3d::{M3d, M3dConfig, M3dOutput};

fn stats(mut e: Vec<f64>) -> (f64, f64, usize) {
    e.sort_by(f64::total_cmp);
    let n = e.len();
    (e[n / 2], e[(n * 95 / 100).min(n - 1)], n)
}

/// Renders `scene` at `t_us` into a grey stereo pair and runs one M3D frame step on it.
fn step_frames_at(m3d: &mut M3d, scene: &Scene, t_us: u64) -> M3dOutput {
    let c = scene.calib;
    let n = c.width as usize * c.height as usize;
    let (mut l, mut r, mut s) = (vec![0u8; n], vec![0u8; n], vec![0f32; n]);
    scene.render_u8(t_us as f64 * 1e-6, &mut l, &mut r, &mut s);
    let meta = FrameMeta {
        width: c.width,
        height: c.height,
        stride: c.width as usize,
        format: PixelFormat::Gray8,
        t_us,
        exposure_us: 0,
    };
    m3d.step_frames(
        &ImageFrame::new(meta, &l).unwrap(),
        &ImageFrame::new(meta, &r).unwrap(),
    )
}

#[test]
fn frames_centre_error_small() {
    let scene = Scene::new(3, 6.0);
    let c = scene.calib;
    let mut m3d = M3d::new(M3dConfig::default(), c).unwrap();
    let mut errs = Vec::new();
    for k in 0..60u64 {
        let t_us = k * 10_000;
        let out = step_frames_at(&mut m3d, &scene, t_us);
        if k >= 3 {
            let g = scene.centre_at(t_us as f64 * 1e-6);
            if std::env::var_os("M3D_DEBUG").is_some() {
                let gp = c.project(g).unwrap();
                println!(
                    "{k} {out:?} gt_uv={gp:?} gt_d={}",
                    c.disparity_from_depth(g[2])
                );
            }
            let p = out.centre_cam_m.expect("centre");
            errs.push(((p.x - g[0]).powi(2) + (p.y - g[1]).powi(2) + (p.z - g[2]).powi(2)).sqrt());
        }
    }
    let (med, p95, n) = stats(errs);
    println!(
        "frames: n={n} median={:.2} mm p95={:.2} mm",
        med * 1e3,
        p95 * 1e3
    );
    assert!(med < 0.01 && p95 < 0.03, "median {med} p95 {p95}");
}

#[test]
fn events_centre_error_small() {
    let scene = Scene::new(5, 6.0);
    let windows = event_windows(&scene, 0, 2000, 150);
    let mut m3d = M3d::new(M3dConfig::default(), scene.calib).unwrap();
    let mut errs = Vec::new();
    let mut missing = 0;
    for (k, (t_us, el, er)) in windows.iter().enumerate() {
        let out = m3d.step_events(el, er, *t_us);
        if k >= 10 {
            if std::env::var_os("M3D_DEBUG").is_some() {
                let g = scene.centre_at(*t_us as f64 * 1e-6);
                let gp = scene.calib.project(g).unwrap();
                if let (Some(c), Some(p)) = (out.centroid_left_px, out.centre_cam_m) {
                    println!("{k} ev={} n={} du={:.1} dv={:.1} dd={:.2} err=({:.1},{:.1},{:.1})mm bb={:?}", el.len(), out.cluster_len, c[0] - gp[0], c[1] - gp[1], out.disparity_px.unwrap() - scene.calib.disparity_from_depth(g[2]), (p.x-g[0])*1e3, (p.y-g[1])*1e3, (p.z-g[2])*1e3, out.bbox_left_px.unwrap());
                }
            }
            match out.centre_cam_m {
                Some(p) => {
                    let g = scene.centre_at(*t_us as f64 * 1e-6);
                    errs.push(
                        ((p.x - g[0]).powi(2) + (p.y - g[1]).powi(2) + (p.z - g[2]).powi(2)).sqrt(),
                    );
                }
                None => missing += 1,
            }
        }
    }
    let st = m3d.take_lk_stats();
    let nw = windows.len() as f64;
    println!(
        "lk per window: points {:.1} templates {:.1} iterations {:.1}",
        st.points as f64 / nw,
        st.templates as f64 / nw,
        st.iterations as f64 / nw
    );
    let (med, p95, n) = stats(errs);
    println!(
        "events: n={n} missing={missing} median={:.2} mm p95={:.2} mm",
        med * 1e3,
        p95 * 1e3
    );
    assert!(missing * 10 < n, "{missing} windows without a centre");
    assert!(med < 0.01 && p95 < 0.03, "median {med} p95 {p95}");
}

/// LK continues RGB tracks only from one pair to the next: after a pair that went by without
/// `step_frames`, the next pair re-detects instead of matching against the older one.
#[test]
fn a_skipped_pair_restarts_the_rgb_tracks() {
    let scene = Scene::new(3, 6.0);
    let mut m3d = M3d::new(M3dConfig::default(), scene.calib).unwrap();
    let step = |m3d: &mut M3d, k: u64| step_frames_at(m3d, &scene, k * 10_000);
    for k in 0..3 {
        step(&mut m3d, k);
    }
    let continued = step(&mut m3d, 3);
    assert!(continued.tracked > 0, "{continued:?}");
    m3d.skip_frames();
    let restarted = step(&mut m3d, 5);
    assert_eq!(restarted.tracked, 0, "{restarted:?}");
    assert!(restarted.detected > 0, "{restarted:?}");
    let next = step(&mut m3d, 6);
    assert!(next.tracked > 0, "{next:?}");
}

/// `step_events_for_centre` rests the features while the outline filter is locked, and its
/// centre is then bit for bit the one full steps give; an empty window (the filter fuses nothing)
/// wakes the features on the next window.
#[test]
fn a_locked_outline_gives_the_centre_without_features() {
    let scene = Scene::new(5, 6.0);
    let windows = event_windows(&scene, 0, 2000, 120);
    let mut full = M3d::new(M3dConfig::default(), scene.calib).unwrap();
    let mut centre_only = M3d::new(M3dConfig::default(), scene.calib).unwrap();
    let (mut rested, mut centres) = (0, 0);
    for (k, (t_us, el, er)) in windows.iter().enumerate() {
        let a = full.step_events(el, er, *t_us);
        let b = centre_only.step_events_for_centre(el, er, *t_us);
        assert_eq!(a.centre_cam_m, b.centre_cam_m, "window {k}");
        centres += usize::from(b.centre_cam_m.is_some());
        rested += usize::from(b.tracked == 0 && b.detected == 0 && b.centre_cam_m.is_some());
    }
    assert!(centres >= 100, "{centres} centres of 120 windows");
    assert!(rested >= 100, "features rested on {rested} of 120 windows");
    let (full_lk, rest_lk) = (full.take_lk_stats(), centre_only.take_lk_stats());
    assert!(
        rest_lk.points * 10 < full_lk.points,
        "LK points {} resting against {} full",
        rest_lk.points,
        full_lk.points
    );

    // No events for a window: nothing fused, so the next window detects features again.
    let t_gap = windows.last().unwrap().0 + 2000;
    let gap = centre_only.step_events_for_centre(&[], &[], t_gap);
    assert!(
        gap.centre_cam_m.is_some(),
        "the filter holds its centre: {gap:?}"
    );
    let (_, el, er) = &event_windows(&scene, t_gap, 2000, 1)[0];
    let woken = centre_only.step_events_for_centre(el, er, t_gap + 2000);
    assert!(woken.detected > 0, "{woken:?}");
}
