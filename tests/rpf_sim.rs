//! RPF and initialisation on the simulator's frames (scenes a and b): observations from the left RGB
//! frame (gradient edges) and from a 2 ms event window around it. Ground truth is used only to set up
//! the perturbations and to check the result.
#![allow(clippy::unwrap_used)]

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use posestreamer_hal::{Event, EventSource, ImageFrame, StereoFrameSource};
use posestreamer_sim::{SceneKind, SimConfig, SimRig};
use posestreamer_tracker::init::{InitConfig, InitResult, Initialiser};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::rpf::observation::DEFAULT_FRAME_DENOISE_ABOVE_SIGMA;
use posestreamer_tracker::rpf::{Observation, Rpf, RpfConfig};
use posestreamer_tracker::symmetry::{Symmetry, SymmetryGroup};

/// Half of the event window around the frame time, µs.
const EVENT_HALF_WINDOW_US: u64 = 1000;

struct Shot {
    calib: posestreamer_hal::StereoCalib,
    mesh: Mesh,
    truth: Isometry3<f64>,
    frame_obs: Observation,
    event_obs: Observation,
}

/// The `index`-th RGB frame of `scene` (left eye) with the events of a 2 ms window around it.
fn shot(scene: SceneKind, index: usize) -> Shot {
    shot_denoised_above(scene, index, DEFAULT_FRAME_DENOISE_ABOVE_SIGMA)
}

/// [`shot`], the frame median-filtered when its noise σ exceeds `sigma` (grey levels).
fn shot_denoised_above(scene: SceneKind, index: usize, sigma: f32) -> Shot {
    let rig = SimRig::new(SimConfig::new(scene, 1).with_seconds(0.5)).unwrap();
    let calib = rig.calib();
    let model = rig.model().clone();
    let mesh = Mesh::from_triangles(&model.positions, &model.triangles, Symmetry::Cube).unwrap();
    let (mut frames, mut ev_left, _ev_right, truth) = rig.split();
    let layout = frames.frame_layout();
    let mut left = vec![0u8; layout.buffer_len()];
    let mut right = vec![0u8; layout.buffer_len()];
    let mut meta = None;
    for _ in 0..=index {
        meta = frames.capture(&mut left, &mut right).unwrap();
    }
    let meta = meta.unwrap().left;
    let t = meta.t_us;
    let frame = ImageFrame::new(meta, &left).unwrap();
    let mut frame_obs = Observation::new(calib.width, calib.height);
    frame_obs.frame_denoise_above_sigma = sigma;
    frame_obs.set_from_frame(&frame).unwrap();
    // Events in [t − w, t + w).
    let mut counts = vec![0i16; (calib.width * calib.height) as usize];
    let mut buf = vec![
        Event {
            t_us: 0,
            x: 0,
            y: 0,
            polarity: posestreamer_hal::Polarity::On
        };
        4096
    ];
    let start = t.saturating_sub(EVENT_HALF_WINDOW_US);
    loop {
        let n = ev_left.read(&mut buf, start).unwrap();
        if n < buf.len() {
            break;
        }
    }
    loop {
        let n = ev_left.read(&mut buf, t + EVENT_HALF_WINDOW_US).unwrap();
        for e in &buf[..n] {
            let i = e.y as usize * calib.width as usize + e.x as usize;
            let s: i16 = if e.polarity == posestreamer_hal::Polarity::On {
                1
            } else {
                -1
            };
            counts[i] = counts[i].saturating_add(s);
        }
        if n < buf.len() {
            break;
        }
    }
    let mut event_obs = Observation::new(calib.width, calib.height);
    event_obs
        .set_from_event_counts(&counts, calib.width, calib.height)
        .unwrap();
    let (q, p) = truth.pose_at(t);
    Shot {
        calib,
        mesh,
        truth: Isometry3::from_parts(Translation3::from(p), q),
        frame_obs,
        event_obs,
    }
}

fn errors(g: &SymmetryGroup, a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        g.angle(&a.rotation, &b.rotation).to_degrees(),
        (a.translation.vector - b.translation.vector).norm(),
    )
}

fn along_ray_error_m(est: &Isometry3<f64>, truth: &Isometry3<f64>) -> f64 {
    let c = truth.translation.vector;
    (est.translation.vector - c).dot(&c.normalize()).abs()
}

#[test]
fn rpf_recovers_the_depth_of_a_centre_moved_3_cm_along_the_ray() {
    for scene in [SceneKind::A, SceneKind::B] {
        let s = shot(scene, 0);
        let c = s.truth.translation.vector;
        let moved = c * ((c.norm() + 0.03) / c.norm());
        let mut rpf = Rpf::new(RpfConfig::default(), s.calib, &s.mesh);
        let r = rpf.step(&s.frame_obs, moved, s.truth.rotation);
        let along = along_ray_error_m(&r.pose, &s.truth);
        let full = (r.pose.translation.vector - c).norm();
        println!(
            "{scene:?}: along-ray {:.2} mm, centre {:.2} mm",
            along * 1e3,
            full * 1e3
        );
        assert!(r.valid && along < 0.005, "{scene:?}: depth error {along} m");
    }
}

/// ±10° about each camera axis from the true pose (centre at the truth), refined by one RPF step;
/// the rotation error must end below 2° (modulo the cube's symmetry).
fn refines_10_degree_rotation_errors(scene: SceneKind) {
    let g = SymmetryGroup::new(Symmetry::Cube);
    let s = shot(scene, 0);
    let mut rpf = Rpf::new(RpfConfig::default(), s.calib, &s.mesh);
    let mut failed = Vec::new();
    for (name, axis) in [
        ("x", Vector3::x_axis()),
        ("y", Vector3::y_axis()),
        ("z", Vector3::z_axis()),
    ] {
        for sign in [1.0, -1.0] {
            let angle = sign * 10f64.to_radians();
            let pivot = UnitQuaternion::from_axis_angle(&axis, angle) * s.truth.rotation;
            let r = rpf.step(&s.frame_obs, s.truth.translation.vector, pivot);
            let (e, et) = errors(&g, &r.pose, &s.truth);
            println!(
                "{scene:?} {sign:+} {name}: {e:.2}° {:.2} mm ({} LM iterations)",
                et * 1e3,
                r.refine_iterations
            );
            if e >= 2.0 {
                failed.push((sign, name, e));
            }
        }
    }
    assert!(failed.is_empty(), "{scene:?}: {failed:?}");
}

#[test]
fn rpf_refines_a_10_degree_rotation_error_scene_a() {
    refines_10_degree_rotation_errors(SceneKind::A);
}

/// Before the multi-start (`RpfConfig::multistart_*`) and the crease spread this failed about the
/// camera's x (10.3°, no progress) and y (19.4°: the cube's creases settled on sticker lines).
#[test]
fn rpf_refines_a_10_degree_rotation_error_scene_b() {
    refines_10_degree_rotation_errors(SceneKind::B);
}

/// The global initialisation on `s`'s frame from the true centre (standing in for M3D's), and its
/// rotation (degrees, modulo the cube's symmetry) and centre (metres) errors.
fn initialise_at_true_centre(s: &Shot) -> (InitResult, f64, f64) {
    let g = SymmetryGroup::new(Symmetry::Cube);
    let mut init = Initialiser::new(InitConfig::default(), s.calib, &s.mesh);
    let r = init.initialise(&s.frame_obs, s.truth.translation.vector);
    let (e, et) = errors(&g, &r.pose, &s.truth);
    (r, e, et)
}

#[test]
fn initialisation_on_the_first_frames_of_scenes_a_and_b() {
    for scene in [SceneKind::A, SceneKind::B] {
        let s = shot(scene, 0);
        let (r, e, et) = initialise_at_true_centre(&s);
        println!(
            "{scene:?}: {e:.2}° {:.2} mm (score {:.2}, runner-up {:.2})",
            et * 1e3,
            r.score,
            r.runner_up_score
        );
        assert!(r.valid && e < 5.0 && et < 0.01, "{scene:?}: {e}° {et} m");
    }
}

/// Scene c damages its frames (Gaussian noise, salt and pepper, replaced pixels): its noise edges
/// hide the cube's unless the frame is median-filtered first. Frame 0: the occluders are to the
/// sides of the cube.
#[test]
fn initialisation_on_a_damaged_frame_of_scene_c() {
    let filtered = shot(SceneKind::C, 0);
    let raw = shot_denoised_above(SceneKind::C, 0, f32::INFINITY);
    assert!(filtered.frame_obs.frame_noise_sigma() > DEFAULT_FRAME_DENOISE_ABOVE_SIGMA);
    let mut found = Vec::new();
    for s in [&filtered, &raw] {
        let (r, e, et) = initialise_at_true_centre(s);
        println!(
            "{e:.2}° {:.2} mm (score {:.2}), {} edge pixels",
            et * 1e3,
            r.score,
            s.frame_obs.edge_count()
        );
        found.push((r.valid && e < 5.0 && et < 0.01, r.score));
    }
    // Filtered: the cube is found, and its edges explain the observation better than the noise's.
    assert!(found[0].0, "not found on the filtered frame");
    assert!(found[0].1 > found[1].1, "{found:?}");
    assert!(2 * filtered.frame_obs.edge_count() < raw.frame_obs.edge_count());
}

/// Event-window observations (2 ms around frame 6 of scene a, while the cube spins): figures for
/// the report; only the rotation refinement is asserted (depth from events is not yet within 5 mm).
#[test]
fn rpf_on_an_event_window() {
    let g = SymmetryGroup::new(Symmetry::Cube);
    let s = shot(SceneKind::A, 6);
    assert!(
        s.event_obs.edge_count() > 100,
        "{} event pixels",
        s.event_obs.edge_count()
    );
    let c = s.truth.translation.vector;
    let mut rpf = Rpf::new(RpfConfig::default(), s.calib, &s.mesh);
    let moved = c * ((c.norm() + 0.03) / c.norm());
    let r = rpf.step(&s.event_obs, moved, s.truth.rotation);
    println!(
        "events depth: along-ray {:.2} mm (target 5 mm, not asserted)",
        along_ray_error_m(&r.pose, &s.truth) * 1e3
    );
    let pivot =
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 10f64.to_radians()) * s.truth.rotation;
    let r = rpf.step(&s.event_obs, c, pivot);
    let (e, et) = errors(&g, &r.pose, &s.truth);
    println!("events rot10 x: {e:.2}° {:.2} mm", et * 1e3);
    assert!(e < 2.0, "{e}°");
}

/// 10° about oblique axes, refined with the multi-start forced on (whatever the residual): all must
/// end below 2°. Measured: scene b's case is a sticker-line minimum for the single refinement
/// (15.8°; multi-start 0.8°); scene a's end at 1.3° and 1.6° either way.
#[test]
fn rpf_multistart_escapes_sticker_line_minima() {
    let g = SymmetryGroup::new(Symmetry::Cube);
    let single = RpfConfig {
        multistart_starts: 0,
        ..RpfConfig::default()
    };
    let multi = RpfConfig {
        multistart_residual_px: 0.0,
        ..RpfConfig::default()
    };
    let mut failed = Vec::new();
    for (scene, frame, axis) in [
        (SceneKind::A, 3, Vector3::new(1.0, 1.0, 0.0)),
        (SceneKind::A, 6, Vector3::new(1.0, 1.0, 1.0)),
        (SceneKind::B, 0, Vector3::new(-1.0, 0.5, 0.3)),
    ] {
        let s = shot(scene, frame);
        let axis = nalgebra::Unit::new_normalize(axis);
        let pivot = UnitQuaternion::from_axis_angle(&axis, 10f64.to_radians()) * s.truth.rotation;
        let c = s.truth.translation.vector;
        let e_single = errors(
            &g,
            &Rpf::new(single, s.calib, &s.mesh)
                .step(&s.frame_obs, c, pivot)
                .pose,
            &s.truth,
        )
        .0;
        let r = Rpf::new(multi, s.calib, &s.mesh).step(&s.frame_obs, c, pivot);
        let e_multi = errors(&g, &r.pose, &s.truth).0;
        println!(
            "{scene:?} frame {frame} axis {:?}: single {e_single:.2}°, multi-start {e_multi:.2}° ({} LM iterations)",
            axis.into_inner().data.0,
            r.refine_iterations
        );
        if e_multi >= 2.0 {
            failed.push((scene, frame, e_multi));
        }
    }
    assert!(failed.is_empty(), "{failed:?}");
}
