//! Generates a scene in memory and prints speed bins, timing and event counts:
//! `simgen SCENE SECONDS [bins-only]`.
#![allow(clippy::unwrap_used)]
use posestreamer_hal::{Event, EventSource, StereoFrameSource};
use posestreamer_sim::{SceneKind, SimConfig, SimRig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scene: SceneKind = args.get(1).map_or("a", |s| s.as_str()).parse().unwrap();
    let secs: f64 = args.get(2).map_or(5.0, |s| s.parse().unwrap());
    let rig = SimRig::new(SimConfig::new(scene, 1).with_seconds(secs)).unwrap();
    println!("bins {}", rig.speed_bin_counts());
    if args.get(3).is_some() {
        return;
    }
    let t = std::time::Instant::now();
    let (mut f, mut l, mut r, _gt) = rig.split();
    let mut buf = vec![Event::default(); 4096];
    let (mut nl, mut nr, mut nf) = (0usize, 0usize, 0usize);
    let len = f.frame_len();
    let (mut a, mut b) = (vec![0u8; len], vec![0u8; len]);
    let mut until = 0;
    while !(l.is_finished() && r.is_finished()) {
        until += 1000;
        loop {
            let n = l.read(&mut buf, until).unwrap();
            nl += n;
            if n < buf.len() {
                break;
            }
        }
        loop {
            let n = r.read(&mut buf, until).unwrap();
            nr += n;
            if n < buf.len() {
                break;
            }
        }
        while f.peek_t_us().unwrap().is_some_and(|t| t < until) {
            f.capture(&mut a, &mut b).unwrap();
            nf += 1;
        }
        if until > 100_000_000 {
            break;
        }
    }
    let el = t.elapsed().as_secs_f64();
    println!("{secs} s scene {scene}: {el:.2} s, frames {nf}, events L {nl} R {nr}, {:.0} ev/s generated, stats L {:?}", (nl+nr) as f64/el, l.stats());
}
