//! RPF on synthetic observations made with the rasterizer itself.

use super::*;
use crate::symmetry::{Symmetry, SymmetryGroup};

/// The simulator's default camera (346×260, f = 300 px, 0.1 m baseline).
pub(crate) const CALIB: StereoCalib = posestreamer_sim::DEFAULT_CALIB;

/// A whole-image render of `mesh` at `pose` (object → camera), edge map included.
pub(crate) fn render_whole_image(mesh: &Mesh, pose: &Isometry3<f64>) -> RenderTarget {
    let mut t = RenderTarget::new(CALIB.width, CALIB.height);
    let mut r = Rasterizer::new(mesh, 64);
    r.render(mesh, pose, &Camera::from_calib(&CALIB), &mut t, Passes::ALL);
    t
}

/// The edge map of `mesh` at `pose` over the whole image.
pub(crate) fn synthetic_observation(mesh: &Mesh, pose: &Isometry3<f64>) -> Observation {
    observation_of(render_whole_image(mesh, pose).edges())
}

/// The observation of a whole-image edge map (non-zero = edge).
fn observation_of(edges: &[u8]) -> Observation {
    let mut o = Observation::new(CALIB.width, CALIB.height);
    o.set_from_edges(edges, CALIB.width, CALIB.height).unwrap();
    o
}

pub(crate) fn true_pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.02, -0.01, 0.45),
        UnitQuaternion::from_euler_angles(0.4, -0.6, 0.3),
    )
}

/// An RPF whose render target is aimed at `obs` around `centre` (left camera frame, metres), as a
/// step aims it before refining.
pub(crate) fn aimed_rpf(
    mesh: &Mesh,
    obs: &Observation,
    centre: &Vector3<f64>,
) -> Rpf<ChamferScorer> {
    let mut rpf = Rpf::new(RpfConfig::default(), CALIB, mesh);
    let roi = rpf.camera.region_around(centre, rpf.config.roi_px);
    assert!(score::aim(
        &mut rpf.target,
        &mut rpf.scorer,
        &mut rpf.obs_points,
        obs,
        roi
    ));
    rpf
}

/// `rpf`'s refinement of `start` on `left` with the right eye's `right` (stereo gate `gate_px`),
/// its candidates rendered into the spare target when `with_spare`.
fn refine_both_eyes(
    rpf: &mut Rpf<ChamferScorer>,
    left: &Observation,
    right: &Observation,
    start: Isometry3<f64>,
    params: &refine::RefineParams,
    gate_px: f32,
    with_spare: bool,
) -> refine::Refined {
    let right = refine::RightView {
        raster: &mut rpf.right_raster,
        target: &mut rpf.right_target,
        obs: right,
        baseline: rpf.baseline,
        weight: 1.0,
        roi_px: rpf.config.roi_px,
        gate_px,
    };
    let spare = with_spare.then_some(refine::Spare {
        raster: &mut rpf.spare_raster,
        target: &mut rpf.spare_target,
    });
    refine::refine(
        &mut rpf.raster,
        &mut rpf.target,
        &rpf.mesh,
        &rpf.camera,
        left,
        &rpf.obs_points,
        start,
        params,
        Some(right),
        spare,
    )
}

#[test]
fn recovers_depth_from_a_centre_moved_along_the_ray() {
    let mesh = Mesh::cube(0.057);
    let truth = true_pose();
    let obs = synthetic_observation(&mesh, &truth);
    for dist in [
        Distribution::Uniform,
        Distribution::Gaussian,
        Distribution::Laplace,
        Distribution::Beta,
        Distribution::Stratified,
    ] {
        let config = RpfConfig {
            distribution: dist,
            include_prior: false,
            ..RpfConfig::default()
        };
        let mut rpf = Rpf::new(config, CALIB, &mesh);
        let c = truth.translation.vector;
        let moved = c * ((c.norm() + 0.03) / c.norm());
        let r = rpf.step(&obs, moved, truth.rotation);
        assert!(r.valid);
        let err = (r.pose.translation.vector - c).norm();
        assert!(err < 0.005, "{dist:?}: centre error {err} m ({r:?})");
        assert!(r.confidence > 0.0 && r.confidence <= 1.0);
        assert!(rpf.last_offsets().iter().all(|x| (-1.0..=1.0).contains(x)));
    }
}

#[test]
fn refines_a_ten_degree_rotation_error() {
    let mesh = Mesh::cube(0.057);
    let truth = true_pose();
    let obs = synthetic_observation(&mesh, &truth);
    let g = SymmetryGroup::new(Symmetry::Cube);
    let mut rpf = Rpf::new(RpfConfig::default(), CALIB, &mesh);
    for axis in [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()] {
        let pivot = UnitQuaternion::from_axis_angle(&axis, 10f64.to_radians()) * truth.rotation;
        let r = rpf.step(&obs, truth.translation.vector, pivot);
        let e = g.angle(&r.pose.rotation, &truth.rotation).to_degrees();
        let et = (r.pose.translation.vector - truth.translation.vector).norm();
        assert!(e < 2.0 && et < 0.005, "axis {axis:?}: {e}° {et} m");
    }
}

#[test]
fn invalid_centres_are_reported_not_panicked() {
    let mesh = Mesh::cube(0.057);
    let obs = Observation::new(CALIB.width, CALIB.height);
    let mut rpf = Rpf::new(RpfConfig::default(), CALIB, &mesh);
    for c in [
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(f64::NAN, 0.0, 1.0),
        Vector3::new(0.0, 0.0, 0.0),
    ] {
        assert!(!rpf.step(&obs, c, UnitQuaternion::identity()).valid);
    }
    // An empty observation still gives a (meaningless) valid result without panicking.
    let r = rpf.step(
        &obs,
        Vector3::new(5.0, 0.0, 0.5),
        UnitQuaternion::identity(),
    );
    assert!(r.valid && r.pose.translation.vector.iter().all(|x| x.is_finite()));
}

#[test]
fn same_seed_same_result() {
    let mesh = Mesh::cube(0.057);
    let truth = true_pose();
    let obs = synthetic_observation(&mesh, &truth);
    let c = truth.translation.vector * 1.05;
    let a = Rpf::new(RpfConfig::default(), CALIB, &mesh).step(&obs, c, truth.rotation);
    let b = Rpf::new(RpfConfig::default(), CALIB, &mesh).step(&obs, c, truth.rotation);
    assert_eq!(a, b);
}

#[test]
fn the_multi_start_runs_on_every_kth_qualifying_step() {
    // Every step qualifies here (no residual threshold). The same step four times: with k = 2
    // the first and the third are those of a filter that always runs the multi-start, the second
    // and the fourth those of one that never does, bit for bit (the hypotheses' draws do not
    // depend on it).
    let mesh = Mesh::cube(0.057);
    let truth = true_pose();
    let obs = synthetic_observation(&mesh, &truth);
    let c = truth.translation.vector * 1.02;
    let pivot = UnitQuaternion::from_euler_angles(0.05, -0.03, 0.02) * truth.rotation;
    let every = |k| {
        let config = RpfConfig {
            multistart_residual_px: 0.0,
            multistart_every_k: k,
            ..RpfConfig::default()
        };
        Rpf::new(config, CALIB, &mesh)
    };
    let (mut alternate, mut always, mut never) = (every(2), every(1), every(0));
    for step in 0..4 {
        let a = alternate.step(&obs, c, pivot);
        let (y, n) = (always.step(&obs, c, pivot), never.step(&obs, c, pivot));
        assert!(y.refine_iterations > n.refine_iterations, "step {step}");
        assert_eq!(a, if step % 2 == 0 { y } else { n }, "step {step}");
    }
}

#[test]
fn a_refinement_that_says_it_holds_its_render_scores_as_a_fresh_render() {
    // From a few perturbed starts and iteration caps, in both eyes: without a spare target both
    // outcomes (last candidate kept or rejected) occur; whenever `rendered` is claimed, scoring
    // the held render equals rendering the refined pose again. With a spare, the refinement is the
    // same bit for bit and always holds its render.
    let mesh = Mesh::cube(0.057);
    let truth = true_pose();
    let obs = synthetic_observation(&mesh, &truth);
    let right_obs = right_eye_observation(&mesh, &truth);
    let c = truth.translation.vector;
    let mut rpf = aimed_rpf(&mesh, &obs, &c);
    let (mut held, mut not_held) = (0, 0);
    for k in 0..8u32 {
        let d = 0.02 * f64::from(k);
        let start = Isometry3::from_parts(
            Translation3::from(c + Vector3::new(0.002, -0.001, 0.004) * f64::from(k % 3)),
            UnitQuaternion::from_euler_angles(d, -d, 0.5 * d) * truth.rotation,
        );
        let params = refine::RefineParams {
            iterations: 1 + k % 4,
            subpixel_stage: k % 2 == 0,
            ..refine::RefineParams::default()
        };
        let run = |rpf: &mut Rpf<ChamferScorer>, with_spare: bool| {
            let gate_px = rpf.config.stereo_gate_px;
            let r = refine_both_eyes(rpf, &obs, &right_obs, start, &params, gate_px, with_spare);
            let reused = rpf.score_refined(&obs, &r);
            let fresh = rpf.score_pose(&obs, &r.pose);
            if r.rendered {
                assert_eq!(
                    reused.to_bits(),
                    fresh.to_bits(),
                    "start {k}, spare {with_spare}"
                );
            }
            r
        };
        let plain = run(&mut rpf, false);
        if plain.rendered {
            held += 1;
        } else {
            not_held += 1;
        }
        let spared = run(&mut rpf, true);
        assert!(spared.rendered, "start {k}");
        assert_eq!(
            refine::Refined {
                rendered: plain.rendered,
                ..spared
            },
            plain,
            "start {k}"
        );
    }
    assert!(held > 0 && not_held > 0, "held {held}, not held {not_held}");
}

#[test]
fn a_challenger_turned_back_recovers_a_flipped_l_block() {
    let mesh = crate::model::test_meshes::lblock();
    let truth = true_pose();
    let obs = synthetic_observation(&mesh, &truth);
    let challengers = crate::challenge::Challengers::new(&mesh);
    let mut recovered = 0;
    for (k, turn) in challengers.turns().iter().enumerate() {
        // The track sits on the object turned by the inverse: refinement alone keeps it there.
        let flipped = truth.rotation * turn.inverse();
        let config = RpfConfig {
            hypotheses: 1,
            include_prior: true,
            ..RpfConfig::default()
        };
        let mut rpf = Rpf::new(config, CALIB, &mesh);
        let r = rpf.step(&obs, truth.translation.vector, flipped);
        assert!(r.valid);
        let stuck = r.pose.rotation.angle_to(&truth.rotation).to_degrees();
        // The turn back wins by more than the margin and lands on the truth.
        let margin = 0.3;
        let c = rpf.challenge(&obs, &r, turn);
        let wins = c.score > r.score + margin;
        if !wins {
            assert!(stuck > 60.0, "turn {k}: refinement alone reached {stuck}°");
            continue;
        }
        let e = c.pose.rotation.angle_to(&truth.rotation).to_degrees();
        let et = (c.pose.translation.vector - truth.translation.vector).norm();
        // A winner is nearer the truth; most land on it (the depth from one eye within 1 cm).
        assert!(e < stuck, "turn {k}: {e}° from {stuck}°");
        if stuck > 60.0 && e < 2.0 && et < 0.01 {
            recovered += 1;
        }
        // The truth itself is not beaten by its own turn.
        let t = rpf.step(&obs, truth.translation.vector, truth.rotation);
        let own = rpf.challenge(&obs, &t, turn);
        let beaten = own.score > t.score + margin;
        assert!(!beaten, "turn {k}");
    }
    // Measured: 3 of 9 (4 with the refinement's truncation at the score's 8 px, see
    // `DEFAULT_REFINE_TRUNCATION_PX`); a third of a turn may leave the refinement short of the
    // truth, or not look different enough to win by the margin.
    assert!(recovered >= 3, "{recovered} of 9 flipped starts recovered");
}

/// `pose` moved `shift_m` along the left camera's ray through its centre (positive = farther).
pub(crate) fn along_ray(pose: &Isometry3<f64>, shift_m: f64) -> Isometry3<f64> {
    let c = pose.translation.vector;
    Isometry3::from_parts(
        Translation3::from(c * (1.0 + shift_m / c.norm())),
        pose.rotation,
    )
}

/// The edge map `mesh` at `pose` (left camera frame) leaves in the right camera.
pub(crate) fn right_eye_observation(mesh: &Mesh, pose: &Isometry3<f64>) -> Observation {
    let b = Vector3::new(CALIB.baseline_m, 0.0, 0.0);
    let in_right = Isometry3::from_parts(
        Translation3::from(pose.translation.vector - b),
        pose.rotation,
    );
    synthetic_observation(mesh, &in_right)
}

#[test]
fn a_stereo_refinement_moves_the_depth_towards_what_the_right_eye_sees() {
    let mesh = Mesh::cube(0.057);
    let truth = true_pose();
    let c = truth.translation.vector;
    let ray = c.normalize();
    let left = synthetic_observation(&mesh, &truth);
    // The right eye sees the object 1 cm farther along the left ray than the left eye does.
    let farther = along_ray(&truth, 0.01);
    let right = right_eye_observation(&mesh, &farther);
    let depth_shift = |weight: f64| {
        let config = RpfConfig {
            hypotheses: 1,
            include_prior: true,
            stereo_weight: weight,
            ..RpfConfig::default()
        };
        let r = Rpf::new(config, CALIB, &mesh).step_stereo(&left, Some(&right), c, truth.rotation);
        (r.pose.translation.vector - c).dot(&ray)
    };
    let (none, equal, strong) = (depth_shift(0.0), depth_shift(1.0), depth_shift(4.0));
    // The left eye alone stays put; the right eye pulls farther, the more the heavier it weighs,
    // never past what it sees.
    assert!(none.abs() < 0.002, "left only: {none} m");
    assert!(equal > 0.004, "equal weights: {equal} m");
    assert!(
        strong > equal && strong < 0.011,
        "weight 4: {strong} m, 1: {equal} m"
    );
    // Weight 0 is the left eye alone, bit for bit, though the right view is given.
    let off = RpfConfig {
        stereo_weight: 0.0,
        ..RpfConfig::default()
    };
    assert_eq!(
        Rpf::new(off, CALIB, &mesh).step_stereo(&left, Some(&right), c, truth.rotation),
        Rpf::new(off, CALIB, &mesh).step(&left, c, truth.rotation)
    );
}

/// The stereo refinement from [`true_pose`] on `left` and `right` with stereo gate `gate_px`.
fn refined_from_truth(
    mesh: &Mesh,
    left: &Observation,
    right: &Observation,
    gate_px: f32,
) -> Isometry3<f64> {
    let truth = true_pose();
    let mut rpf = aimed_rpf(mesh, left, &truth.translation.vector);
    let params = refine::RefineParams::default();
    refine_both_eyes(&mut rpf, left, right, truth, &params, gate_px, false).pose
}

#[test]
fn with_the_stereo_gate_an_eye_the_other_does_not_confirm_pulls_less() {
    // The left eye sees the cube 9 mm to the side of where the right eye sees it. From the right
    // eye's pose, both eyes pull; with the gate, the left eye's matches, which the right eye does
    // not see at the same model points, weigh less. Measured: 5.57 mm towards the left eye's view
    // without the gate, 4.01 mm with it (σ = 2 px).
    let mesh = Mesh::cube(0.057);
    let truth = true_pose();
    let c = truth.translation.vector;
    let right_obs = right_eye_observation(&mesh, &truth);
    let aside = Isometry3::from_parts(
        Translation3::from(c + Vector3::new(0.009, 0.0, 0.0)),
        truth.rotation,
    );
    let left_obs = synthetic_observation(&mesh, &aside);
    let pulled_mm = |gate_px: f32| {
        let pose = refined_from_truth(&mesh, &left_obs, &right_obs, gate_px);
        (pose.translation.vector.x - c.x) * 1000.0
    };
    let (off, on) = (pulled_mm(0.0), pulled_mm(2.0));
    assert!(off > 3.0, "without the gate: {off} mm");
    assert!(
        on > 0.0 && on < off - 0.8,
        "with the gate: {on} mm, without: {off} mm"
    );
}

#[test]
fn a_sample_hidden_in_one_eye_but_seen_by_the_other_pulls_nothing() {
    // A board nearer than the cube covers a band of the left view over the cube's left side: the
    // cube's edges there are gone, the board's two long edges run down the band's sides. The
    // right eye, a disparity away, sees the whole cube. From the truth, the left eye's samples
    // in the band find the board's edge inside the cube and pull the fit there; hidden in the
    // left eye and seen by the right, they pull nothing. Measured: 1.97 mm off without the gate,
    // 1.73 mm with the gate but not the hidden rule, 0.99 mm with both.
    let mesh = Mesh::cube(0.057);
    let truth = true_pose();
    let right_obs = right_eye_observation(&mesh, &truth);
    let w = CALIB.width as usize;
    let mut edges = render_whole_image(&mesh, &truth).edges().to_vec();
    let (x0, x1) = (146, 176);
    for row in edges.chunks_mut(w) {
        row[x0..=x1].fill(0);
        row[x0] = 1;
        row[x1] = 1;
    }
    let left_obs = observation_of(&edges);
    let c = truth.translation.vector;
    let off_mm = |gate_px: f32| {
        let pose = refined_from_truth(&mesh, &left_obs, &right_obs, gate_px);
        (pose.translation.vector - c).norm() * 1000.0
    };
    let (off, on) = (off_mm(0.0), off_mm(2.0));
    assert!(off > 1.0, "without the gate: {off} mm off");
    assert!(
        on < 0.6 * off,
        "with the gate: {on} mm off, without: {off} mm"
    );
}
