//! Diagnosis of M3D's centre error on the simulator, a hand-run tool (it prints, it asserts
//! nothing; `tests/m3d_sim.rs` holds the targets): per speed bin the error split into along-ray and
//! lateral parts, signed means, the 2D centre and disparity errors. Event windows are cached under
//! the temp dir so that repeated runs skip the simulator.
//!
//! `cargo run --release --example m3d_diag`; `M3D_DIAG_SCENE` (a or b), `M3D_SIM_SECONDS`
//! (default 3), `M3D_DIAG_DUMP` (every window).
#![allow(clippy::unwrap_used)]

use posestreamer_hal::event::{Event, Polarity};
use posestreamer_sim::speed::EXTREME_MIN_PX_S;
use posestreamer_sim::{SceneKind, SimConfig, SimRig, SpeedBin};
use posestreamer_tracker::m3d::{M3d, M3dConfig};
use std::io::{Read, Write};

#[path = "../tests/support/event_window.rs"]
mod event_window;
use event_window::read_window;

const WINDOW_US: u64 = 2000;

type Windows = Vec<(Vec<Event>, Vec<Event>)>;

fn put(out: &mut Vec<u8>, ev: &[Event]) {
    out.extend_from_slice(&(ev.len() as u32).to_le_bytes());
    for e in ev {
        out.extend_from_slice(&e.t_us.to_le_bytes());
        out.extend_from_slice(&e.x.to_le_bytes());
        out.extend_from_slice(&e.y.to_le_bytes());
        out.push(e.polarity as u8);
    }
}

fn get(b: &[u8], at: &mut usize) -> Vec<Event> {
    let n = u32::from_le_bytes(b[*at..*at + 4].try_into().unwrap()) as usize;
    *at += 4;
    let mut v = Vec::with_capacity(n);
    for _ in 0..n {
        let t = u64::from_le_bytes(b[*at..*at + 8].try_into().unwrap());
        let x = u16::from_le_bytes(b[*at + 8..*at + 10].try_into().unwrap());
        let y = u16::from_le_bytes(b[*at + 10..*at + 12].try_into().unwrap());
        let p = if b[*at + 12] == 1 {
            Polarity::On
        } else {
            Polarity::Off
        };
        *at += 13;
        v.push(Event {
            t_us: t,
            x,
            y,
            polarity: p,
        });
    }
    v
}

fn windows(scene: SceneKind, name: &str, seconds: f64) -> Windows {
    let path = std::env::temp_dir().join(format!("m3d_diag_{name}_{seconds}.bin"));
    if let Ok(mut f) = std::fs::File::open(&path) {
        let mut b = Vec::new();
        f.read_to_end(&mut b).unwrap();
        let mut at = 0;
        let mut w = Vec::new();
        while at < b.len() {
            let l = get(&b, &mut at);
            let r = get(&b, &mut at);
            w.push((l, r));
        }
        return w;
    }
    let rig = SimRig::new(SimConfig::new(scene, 1).with_seconds(seconds)).unwrap();
    let (_f, mut el, mut er, truth) = rig.split();
    let mut bl = vec![Event::default(); 1 << 16];
    let mut br = vec![Event::default(); 1 << 16];
    let mut w = Vec::new();
    let mut bytes = Vec::new();
    for k in 1..=truth.duration_us() / WINDOW_US {
        let t = k * WINDOW_US;
        let nl = read_window(&mut el, t, &mut bl);
        let nr = read_window(&mut er, t, &mut br);
        put(&mut bytes, &bl[..nl]);
        put(&mut bytes, &br[..nr]);
        w.push((bl[..nl].to_vec(), br[..nr].to_vec()));
    }
    std::fs::File::create(&path)
        .unwrap()
        .write_all(&bytes)
        .unwrap();
    w
}

/// CPU time of this thread, ns (Linux schedstat).
fn cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

fn q(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let scene_name = std::env::var("M3D_DIAG_SCENE").unwrap_or_else(|_| "a".into());
    let scene = if scene_name == "b" {
        SceneKind::B
    } else {
        SceneKind::A
    };
    let seconds: f64 = std::env::var("M3D_SIM_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3.0);
    let wins = windows(scene, &scene_name, seconds);
    let rig = SimRig::new(SimConfig::new(scene, 1).with_seconds(seconds)).unwrap();
    let calib = rig.calib();
    let truth = rig.split().3;
    let mut m3d = M3d::new(M3dConfig::default(), calib).unwrap();
    // Per bin: err, along-ray signed, lateral x, lateral y, 2D err x, y, disparity err.
    let mut rows: [Vec<[f64; 8]>; 4] = Default::default();
    let mut missing = [0usize; 4];
    let dump = std::env::var_os("M3D_DIAG_DUMP").is_some();
    let start = std::time::Instant::now();
    let mut cpu = 0u64;
    for (k, (l, r)) in wins.iter().enumerate() {
        let t = (k as u64 + 1) * WINDOW_US;
        let c0 = cpu_ns();
        let out = m3d.step_events(l, r, t);
        cpu += cpu_ns() - c0;
        if t < 50_000 {
            continue;
        }
        let v = truth.speed_px_s(t);
        // The benchmark's bins (Extreme, index 3, also counts as Faster).
        let bin = SpeedBin::of(v) as usize;
        let bins: &[usize] = if v >= EXTREME_MIN_PX_S {
            &[bin, 3]
        } else {
            &[bin]
        };
        let g = truth.pose_at(t).1;
        let Some(p) = out.centre_cam_m else {
            for &b in bins {
                missing[b] += 1;
            }
            continue;
        };
        let e = p - g;
        let ray = g.normalize();
        let along = e.dot(&ray);
        let lat = e - ray * along;
        let gp = calib.project([g.x, g.y, g.z]).unwrap();
        let c = out.centroid_left_px.unwrap_or([f64::NAN; 2]);
        let d = out.disparity_px.unwrap_or(f64::NAN) - calib.disparity_from_depth(g.z);
        let obox = |ev: &[Event], qq: f64| {
            let mut xs: Vec<f64> = ev.iter().map(|e| f64::from(e.x)).collect();
            let mut ys: Vec<f64> = ev.iter().map(|e| f64::from(e.y)).collect();
            if xs.len() < 20 {
                return [f64::NAN; 2];
            }
            [
                0.5 * (q(&mut xs, qq) + q(&mut xs, 1.0 - qq)),
                0.5 * (q(&mut ys, qq) + q(&mut ys, 1.0 - qq)),
            ]
        };
        let ol = obox(l, 0.03);
        let or = obox(r, 0.03);
        let gr = calib.project_right([g.x, g.y, g.z]).unwrap();
        if dump {
            println!(
                "OB {t} n={} {:.1} {:.1} | {:.1} {:.1} | od={:.2} gd={:.2}",
                l.len(),
                ol[0] - gp[0],
                ol[1] - gp[1],
                or[0] - gr[0],
                or[1] - gr[1],
                ol[0] - or[0],
                gp[0] - gr[0]
            );
        }
        let row = [
            e.norm(),
            along,
            lat.x,
            lat.y,
            c[0] - gp[0],
            c[1] - gp[1],
            d,
            v,
        ];
        if dump {
            println!("{t} {}", row.map(|x| format!("{x:.4}")).join(" "));
        }
        for &b in bins {
            rows[b].push(row);
        }
    }
    let st = m3d.take_lk_stats();
    let nw = wins.len() as f64;
    println!(
        "LK per step: points {:.0} templates {:.0} iterations {:.0}",
        st.points as f64 / nw,
        st.templates as f64 / nw,
        st.iterations as f64 / nw
    );
    let el = start.elapsed().as_secs_f64() / wins.len() as f64 * 1e3;
    println!(
        "scene {scene_name}: {el:.3} ms per step wall, {:.3} ms CPU",
        cpu as f64 / wins.len() as f64 * 1e-6
    );
    let names = ["Regular", "Medium", "Faster", "Extreme"];
    for b in 0..4 {
        let r = &rows[b];
        if r.is_empty() {
            println!("{}: none (missing {})", names[b], missing[b]);
            continue;
        }
        let col = |i: usize| r.iter().map(|x| x[i]).collect::<Vec<_>>();
        let mean = |i: usize| col(i).iter().sum::<f64>() / r.len() as f64;
        let mut e = col(0);
        let mut a: Vec<f64> = col(1).iter().map(|x| x.abs()).collect();
        let mut lt: Vec<f64> = r.iter().map(|x| x[2].hypot(x[3])).collect();
        println!(
            "{:8} n={:4} miss={:3} med={:5.1} p95={:5.1} mm | along mean={:+5.1} |med|={:4.1} | lat med={:4.1} mean x={:+5.1} y={:+5.1} mm | 2D mean=({:+.2},{:+.2}) px  disp mean={:+.3} px",
            names[b],
            r.len(),
            missing[b],
            q(&mut e, 0.5) * 1e3,
            q(&mut e, 0.95) * 1e3,
            mean(1) * 1e3,
            q(&mut a, 0.5) * 1e3,
            q(&mut lt, 0.5) * 1e3,
            mean(2) * 1e3,
            mean(3) * 1e3,
            mean(4),
            mean(5),
            mean(6),
        );
    }
}
