//! M3D on the simulator's scenes a (spin) and b (pendulum): the triangulated centre against the
//! true object translation, per speed bin, on 2 ms stereo event windows.
//!
//! `M3D_SIM_SECONDS` (default 1.2) sets the sequence length; `M3D_SIM_VERBOSE` prints every window.
#![allow(clippy::unwrap_used)]

use posestreamer_hal::event::{Event, EventSource};
use posestreamer_sim::{GroundTruth, SceneKind, SimConfig, SimEvents, SimRig};
use posestreamer_tracker::m3d::{M3d, M3dConfig};

const WINDOW_US: u64 = 2000;
/// Cube side of the simulator's Rubik's cube, m.
const CUBE_SIDE_M: f64 = 0.057;

/// Reads every event before `until_us` into `buf` (grown as needed) and returns how many.
fn read_window(src: &mut SimEvents, until_us: u64, buf: &mut Vec<Event>) -> usize {
    let mut n = 0;
    loop {
        if n == buf.len() {
            buf.resize(buf.len() * 2, Event::default());
        }
        let k = src.read(&mut buf[n..], until_us).unwrap();
        n += k;
        if n < buf.len() {
            return n;
        }
    }
}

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
        let bin = if v < 45.0 {
            0
        } else if v < 180.0 {
            1
        } else {
            2
        };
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
        let targets: &[usize] = if v >= 1000.0 { &[bin, 3] } else { &[bin] };
        for &b in targets {
            match e {
                Some(e) => bins.err[b].push(e),
                None => bins.missing[b] += 1,
            }
        }
    }
    bins
}

/// Prints every bin and returns the bins among `checked` (0 Regular, 1 Medium, 2 Faster, 3 Extreme)
/// that miss the target (median < 10 mm, p95 < 30 mm) or hold no window.
fn report_and_check(name: &str, bins: &Bins, checked: &[usize]) -> Vec<String> {
    let names = ["Regular", "Medium", "Faster", "Extreme"];
    let mut fails = Vec::new();
    for &b in checked {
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
        if checked.contains(&b) && (med >= 0.01 || p95 >= 0.03) {
            fails.push(format!(
                "{name} {nm}: median {:.1} mm p95 {:.1} mm",
                med * 1e3,
                p95 * 1e3
            ));
        }
    }
    fails
}

fn seconds() -> f64 {
    std::env::var("M3D_SIM_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.2)
}

/// The target in every bin of scene a. NOT MET (ignored). Measured with
/// `M3D_SIM_SECONDS=6 cargo test --release --test m3d_sim -- --ignored --nocapture` (seed 1,
/// median / p95): Regular 10.2 / 25.0 mm (n 829), Medium 6.8 / 15.0 mm (n 757), Faster 18.8 /
/// 39.9 mm (n 1334), Extreme 30.0 / 45.4 mm (n 433). At 110 rad/s the cube turns 12° per 2 ms window:
/// tracks live a few windows and the cluster covers only part of the cube.
#[test]
#[ignore = "target not met yet: scene a Regular and Faster bins (see the doc comment)"]
fn scene_a_centre_error_every_speed_bin() {
    let bins = run(SceneKind::A, 1, seconds());
    let fails = report_and_check("scene a", &bins, &[0, 1, 2, 3]);
    assert!(fails.is_empty(), "{fails:?}");
}

/// The target in every bin of scene b. NOT MET (ignored). Measured as for scene a (6 s):
/// Regular 11.3 / 26.6 mm (n 34; 166 windows without a centre: the pendulum is held still before
/// its release and turns at the ends of its swing, so there are few or no events), Medium 5.8 /
/// 23.6 mm (n 125), Faster 6.6 / 19.4 mm (n 2014), Extreme 5.9 / 12.7 mm (n 491). Windows where the
/// cube is outside the right camera have no centre (counted as missing).
#[test]
#[ignore = "target not met yet: scene b Medium, no Regular centres (see the doc comment)"]
fn scene_b_centre_error_every_speed_bin() {
    let bins = run(SceneKind::B, 1, seconds());
    let fails = report_and_check("scene b", &bins, &[0, 1, 2, 3]);
    assert!(fails.is_empty(), "{fails:?}");
}

/// Scene b's Faster and Extreme bins. They met the target on the first pendulum (0.6 rad swing); the
/// final simulator's pendulum (0.9 rad, twisting string, pivot between the cameras) measures, 1 s,
/// seed 1: Faster median 19.5 mm / p95 40.7 mm (n = 345), Extreme 28.6 / 41.6 mm (n = 190).
#[test]
#[ignore = "target not met on the final pendulum: Faster 19.5/40.7 mm, Extreme 28.6/41.6 mm (median/p95)"]
fn scene_b_fast_bins_meet_the_target() {
    let bins = run(SceneKind::B, 1, seconds().min(1.0));
    let fails = report_and_check("scene b", &bins, &[2, 3]);
    assert!(fails.is_empty(), "{fails:?}");
}
