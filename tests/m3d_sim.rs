//! M3D on the simulator's scenes a (spin) and b (pendulum): the triangulated centre against the
//! true object translation, per speed bin, on 2 ms stereo event windows.
//!
//! `M3D_SIM_SECONDS` sets the sequence length (defaults: scene a 1.6 s, scene b 1.2 s);
//! `M3D_SIM_VERBOSE` prints every window.
#![allow(clippy::unwrap_used)]

use posestreamer_hal::event::Event;
use posestreamer_sim::speed::EXTREME_MIN_PX_S;
use posestreamer_sim::{GroundTruth, SceneKind, SimConfig, SimRig, SpeedBin};
use posestreamer_tracker::m3d::{M3d, M3dConfig};

#[path = "support/event_window.rs"]
mod event_window;
use event_window::read_window;

const WINDOW_US: u64 = 2000;
/// Cube side of the simulator's Rubik's cube, m.
const CUBE_SIDE_M: f64 = 0.057;

#[derive(Default)]
struct Bins {
    /// Errors (m) per bin: Regular, Medium, Faster, Extreme.
    err: [Vec<f64>; 4],
    missing: [usize; 4],
}

fn quantiles(v: &[f64]) -> (f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.95))
}

fn run(scene: SceneKind, seed: u64, seconds: f64) -> Bins {
    let rig = SimRig::new(SimConfig::new(scene, seed).with_seconds(seconds)).unwrap();
    let calib = rig.calib();
    let (frames, mut ev_l, mut ev_r, truth): (_, _, _, GroundTruth) = rig.split();
    drop(frames);
    let cfg = M3dConfig {
        centre_depth_offset_m: 0.4 * CUBE_SIDE_M,
        ..M3dConfig::default()
    };
    let mut m3d = M3d::new(cfg, calib).unwrap();
    let (mut bl, mut br) = (
        vec![Event::default(); 1 << 16],
        vec![Event::default(); 1 << 16],
    );
    let mut bins = Bins::default();
    let verbose = std::env::var_os("M3D_SIM_VERBOSE").is_some();
    let n_windows = truth.duration_us() / WINDOW_US;
    for k in 1..=n_windows {
        let t = k * WINDOW_US;
        let nl = read_window(&mut ev_l, t, &mut bl);
        let nr = read_window(&mut ev_r, t, &mut br);
        let out = m3d.step_events(&bl[..nl], &br[..nr], t);
        // Skip the first 50 ms: tracks need a few windows to form.
        if t < 50_000 {
            continue;
        }
        let v = truth.speed_px_s(t);
        // The benchmark's bins (Extreme, index 3, also counts as Faster).
        let bin = SpeedBin::of(v) as usize;
        let g = truth.pose_at(t).1;
        let e = out.centre_cam_m.map(|p| (p - g).norm());
        if verbose {
            let gp = calib.project([g.x, g.y, g.z]).unwrap();
            println!(
                "t={t} v={v:.0} ev={nl}/{nr} tracked={} cl={} st={} c2d={:?} gt2d=[{:.1}, {:.1}] d={:?} gt_d={:.2} err={:?}",
                out.tracked, out.cluster_len, out.stereo_matches, out.centroid_left_px.map(|c| [(c[0] * 10.0).round() / 10.0, (c[1] * 10.0).round() / 10.0]),
                gp[0], gp[1], out.disparity_px.map(|d| (d * 100.0).round() / 100.0), calib.disparity_from_depth(g.z), e.map(|e| (e * 1e4).round() / 10.0)
            );
        }
        let targets: &[usize] = if v >= EXTREME_MIN_PX_S {
            &[bin, 3]
        } else {
            &[bin]
        };
        for &b in targets {
            match e {
                Some(e) => bins.err[b].push(e),
                None => bins.missing[b] += 1,
            }
        }
    }
    bins
}

/// Prints every bin and returns the failures: a bin among `required` (0 Regular, 1 Medium,
/// 2 Faster, 3 Extreme) without a window with a centre, or any bin with centres that misses the
/// target (median < 10 mm, p95 < 30 mm).
fn report_and_check(name: &str, bins: &Bins, required: &[usize]) -> Vec<String> {
    let names = ["Regular", "Medium", "Faster", "Extreme"];
    let mut fails = Vec::new();
    for &b in required {
        if bins.err[b].is_empty() {
            fails.push(format!("{name} {}: no window with a centre", names[b]));
        }
    }
    for (b, nm) in names.iter().enumerate() {
        let e = &bins.err[b];
        if e.is_empty() {
            println!("{name} {nm}: no windows (missing {})", bins.missing[b]);
            continue;
        }
        let (med, p95) = quantiles(e);
        println!(
            "{name} {nm}: n={} missing={} median={:.1} mm p95={:.1} mm",
            e.len(),
            bins.missing[b],
            med * 1e3,
            p95 * 1e3
        );
        if med >= 0.01 || p95 >= 0.03 {
            fails.push(format!(
                "{name} {nm}: median {:.1} mm p95 {:.1} mm",
                med * 1e3,
                p95 * 1e3
            ));
        }
    }
    fails
}

/// Sequence length, s: `M3D_SIM_SECONDS` or `default`.
fn seconds(default: f64) -> f64 {
    std::env::var("M3D_SIM_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// The target in every bin of scene a. 1.6 s reach the Extreme bin (the spin ramps up to
/// 110 rad/s at 1.5 s). Measured (seed 1, median / p95): 1.6 s: Regular 7.8 / 13.6 mm, Medium
/// 6.0 / 17.1, Faster 4.9 / 12.3, Extreme 3.5 / 8.3; 6 s (`M3D_SIM_SECONDS=6`, or
/// `M3D_SIM_SECONDS=6 cargo run --release --example m3d_diag`): Regular 6.8 / 22.9 mm
/// (n 836), Medium 7.3 / 17.0 mm (n 757), Faster 4.3 / 12.8 mm (n 1383), Extreme 2.5 / 6.9 mm
/// (n 470), no window without a centre.
#[test]
fn scene_a_centre_error_every_speed_bin() {
    let bins = run(SceneKind::A, 1, seconds(1.6));
    let fails = report_and_check("scene a", &bins, &[0, 1, 2, 3]);
    assert!(fails.is_empty(), "{fails:?}");
}

/// The target in every bin of scene b. The pendulum is held still until its release at
/// 0.3 s: those windows hold no events at all, nothing to measure, and they are the Regular bin's
/// windows in a short run (counted as missing); later Regular windows (slow turning points) are
/// rare, so Regular is checked where it has centres and required only in a long run. Measured
/// (seed 1), 1.2 s: Medium 9.7 / 9.7 mm (n 2, the first windows after the release, near the
/// limit), Faster 3.8 / 10.7, Extreme 3.4 / 6.5; 6 s: Regular 6.1 / 10.2 mm (n 11; 125 windows before the release), Medium 3.9 /
/// 12.2 mm (n 224), Faster 4.2 / 10.7 mm (n 2614), Extreme 3.5 / 7.3 mm (n 396).
#[test]
fn scene_b_centre_error_every_speed_bin() {
    let s = seconds(1.2);
    let bins = run(SceneKind::B, 1, s);
    let required: &[usize] = if s >= 6.0 { &[0, 1, 2, 3] } else { &[1, 2, 3] };
    let fails = report_and_check("scene b", &bins, required);
    assert!(fails.is_empty(), "{fails:?}");
}
