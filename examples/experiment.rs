#![allow(clippy::unwrap_used, missing_docs)]
use posestreamer::metrics::{score_at_frames, score_all, EvalInput, Model, TimedPose};
use posestreamer::runner::Runner;
use posestreamer_hal::ManualClock;
use posestreamer_sim::{SceneKind, SimConfig, SimRig};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::pipeline::{Modules, Tracker, TrackerConfig};
use posestreamer_tracker::symmetry::Symmetry;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scene = match args.get(1).map(String::as_str) { Some("b") => SceneKind::B, Some("c") => SceneKind::C, _ => SceneKind::A };
    let secs: f64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(2.0);
    let baseline = args.get(3).is_some_and(|s| s == "baseline");
    let cfg = SimConfig::new(scene, 1).with_seconds(secs);
    let t0 = std::time::Instant::now();
    let rig = SimRig::new(cfg).unwrap();
    let calib = rig.calib();
    let md = rig.model().clone();
    let mesh = Mesh::from_triangles(&md.positions, &md.triangles, Symmetry::Cube).unwrap();
    let (frames, el, er, truth) = rig.split();
    let mut tc = TrackerConfig::default();
    if baseline { tc.modules = Modules::BASELINE; }
    let mut tracker = Tracker::new(tc, calib, &mesh).unwrap();
    let mut runner = Runner::new(frames, el, er, 2000, 20000, 0).with_modalities(!baseline, true);
    let mut clock = ManualClock::new(0, 1);
    let mut est = Vec::new();
    let mut track_time = 0.0;
    while let Some(out) = { let s = std::time::Instant::now(); let r = runner.step(&mut tracker, &mut clock).unwrap(); track_time += 0.0; let _ = s; r } {
        let s = out.sample;
        if std::env::var("DBG").is_ok() {
            let (gr, gp) = truth.pose_at(s.t_us);
            let m3e = out.m3d.centre_cam_m.map(|c| (c - gp).norm() * 100.0);
            let pe = (nalgebra::Vector3::new(s.position_m[0], s.position_m[1], s.position_m[2]) - gp).norm() * 100.0;
            let q = UnitQuaternion::from_quaternion(Quaternion::new(s.orientation_wxyz[0], s.orientation_wxyz[1], s.orientation_wxyz[2], s.orientation_wxyz[3]));
            let g = posestreamer_tracker::symmetry::SymmetryGroup::new(Symmetry::Cube);
            let re = g.angle(&q, &gr).to_degrees();
            println!("t={} v={:.0} flags={} m3d_err_cm={:?} cl={} pos_err_cm={:.2} rot_err_deg={:.1} rpf={:?} edges={}", s.t_us, truth.speed_px_s(s.t_us), s.flags.0, m3e.map(|e| (e*10.0).round()/10.0), out.m3d.cluster_len, pe, re, out.rpf.map(|r| (r.confidence, r.mean_residual_px, r.valid)), tracker.observation().edge_count());
        }
        if out.initialised { eprintln!("init at {} us", s.t_us); }
        if s.flags.contains(posestreamer_hal::PoseFlags::LOST) { continue; }
        let q = UnitQuaternion::from_quaternion(Quaternion::new(s.orientation_wxyz[0], s.orientation_wxyz[1], s.orientation_wxyz[2], s.orientation_wxyz[3]));
        est.push(TimedPose { t_us: s.t_us, pose: Isometry3::from_parts(Translation3::new(s.position_m[0], s.position_m[1], s.position_m[2]), q) });
    }
    let _ = track_time;
    eprintln!("run {:.1}s, steps {}, stats {:?}, reinit {}", t0.elapsed().as_secs_f64(), tracker.steps(), runner.stats(), tracker.reinit_count());
    let gt: Vec<TimedPose> = truth.truth_times().iter().map(|&t| { let (r, p) = truth.pose_at(t); TimedPose { t_us: t, pose: Isometry3::from_parts(Translation3::from(p), r) } }).collect();
    let model = Model::from_mesh(&md.positions, &md.triangles).unwrap();
    let input = EvalInput { model: &model, gt: &gt, est: &est, calib: &calib, symmetry: Symmetry::Cube };
    for rep in [score_at_frames(&input, truth.frame_times()).unwrap(), score_all(&input).unwrap()] {
        for (name, b) in [("regular", &rep.regular), ("medium", &rep.medium), ("faster", &rep.faster), ("extreme", &rep.extreme), ("overall", &rep.overall)] {
            println!("{name:8} {}", serde_json::to_string(b).unwrap());
        }
    }
}
