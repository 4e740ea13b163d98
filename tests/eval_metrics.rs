//! Metrics on tiny synthetic trajectories with hand-computed values.
#![allow(clippy::unwrap_used)]

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use posestreamer::metrics::*;
use posestreamer_hal::StereoCalib;
use posestreamer_tracker::symmetry::{Symmetry, SymmetryGroup};

const HALF: f32 = 0.05;

fn cube() -> Model {
    let mut v = Vec::new();
    for i in 0..8 {
        let s = |b: u32| if i & (1 << b) != 0 { HALF } else { -HALF };
        v.push([s(0), s(1), s(2)]);
    }
    // Two triangles per face (winding irrelevant for the metrics).
    let faces = [
        [0, 1, 3, 2],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 3, 7, 6],
        [0, 2, 6, 4],
        [1, 3, 7, 5],
    ];
    let mut t = Vec::new();
    for f in faces {
        t.push([f[0], f[1], f[2]]);
        t.push([f[0], f[2], f[3]]);
    }
    Model::from_mesh(&v, &t).unwrap()
}

fn calib() -> StereoCalib {
    StereoCalib {
        width: 640,
        height: 480,
        fx: 500.0,
        fy: 500.0,
        cx: 319.5,
        cy: 239.5,
        baseline_m: 0.1,
    }
}

fn pose(t: [f64; 3], r: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), r)
}

fn rot(axis: [f64; 3], deg: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Unit::new_normalize(Vector3::from(axis)), deg.to_radians())
}

/// A static truth at 1 m for 0..=n·33 ms, sampled each ms.
fn static_truth(n: u64, r: UnitQuaternion<f64>) -> Vec<TimedPose> {
    (0..=n * 33_000)
        .step_by(1000)
        .map(|t_us| TimedPose {
            t_us,
            pose: pose([0.0, 0.0, 1.0], r),
        })
        .collect()
}

fn frames(n: u64) -> Vec<u64> {
    (0..n).map(|k| k * 33_000).collect()
}

/// `est` scored against `gt` at `frame_times` with the 640 × 480 test camera.
fn scored(
    m: &Model,
    gt: &[TimedPose],
    est: &[TimedPose],
    frame_times: &[u64],
    symmetry: Symmetry,
) -> EvalReport {
    let input = EvalInput {
        model: m,
        gt,
        est,
        calib: &calib(),
        symmetry,
    };
    score_at_frames(&input, frame_times).unwrap()
}

#[test]
fn diameter_and_model_points() {
    let m = cube();
    assert!((m.diameter_m() - 0.1 * 3f64.sqrt()).abs() < 1e-6);
    assert_eq!(m.points().len(), 8 + FACE_SAMPLE_POINTS);
    // Every face sample lies on the surface of the cube.
    for p in m.points() {
        let linf = p.x.abs().max(p.y.abs()).max(p.z.abs());
        assert!((linf - f64::from(HALF)).abs() < 1e-6, "{p:?}");
    }
}

#[test]
fn one_centimetre_offset() {
    let m = cube();
    let gt = pose([0.0, 0.0, 1.0], rot([0.3, 0.2, 1.0], 25.0));
    let est = pose([0.01, 0.0, 1.0], gt.rotation);
    assert!((translation_error_cm(&est, &gt) - 1.0).abs() < 1e-12);
    assert!((add(m.points(), &est, &gt) - 0.01).abs() < 1e-12);
    let s = add_s(&m, &est, &gt);
    assert!(s <= 0.01 + 1e-12 && s > 0.0, "ADD-S {s}");
    let g = SymmetryGroup::new(Symmetry::Cube);
    assert!(rotation_error_deg(&est.rotation, &gt.rotation, &g) < 1e-9);
    // Projection: Δu = fx · 0.01 / z for each point, so the mean is fx · 0.01 · mean(1/z).
    let mean_inv_z: f64 = m
        .points()
        .iter()
        .map(|p| 1.0 / (gt * nalgebra::Point3::from(*p)).z)
        .sum::<f64>()
        / m.points().len() as f64;
    let proj = projection_error_px(m.points(), &est, &gt, &calib());
    assert!((proj - 500.0 * 0.01 * mean_inv_z).abs() < 1e-9, "{proj}");
    assert!((proj - 5.0).abs() < 0.1);
}

#[test]
fn quarter_turn_of_the_cube_is_no_error_with_symmetry() {
    let m = cube();
    let gt = pose([0.0, 0.0, 1.0], rot([1.0, 2.0, 0.5], 40.0));
    let est = pose([0.0, 0.0, 1.0], gt.rotation * rot([0.0, 0.0, 1.0], 90.0));
    let cube_group = SymmetryGroup::new(Symmetry::Cube);
    let none = SymmetryGroup::new(Symmetry::None);
    assert!(rotation_error_deg(&est.rotation, &gt.rotation, &cube_group) < 1e-6);
    assert!((rotation_error_deg(&est.rotation, &gt.rotation, &none) - 90.0).abs() < 1e-6);
    // ADD-S: the vertices map onto vertices; face samples land within the sample spacing of others.
    let s = add_s(&m, &est, &gt);
    assert!(s < 0.1 * m.diameter_m(), "ADD-S {s}");
    assert!(s < 0.01, "ADD-S {s}");
    // ADD is large: a quarter turn moves points by up to √2 · 5 cm.
    assert!(add(m.points(), &est, &gt) > 0.03);
}

#[test]
fn report_e_p_mean_and_sigma_and_add_threshold() {
    let m = cube();
    let gt = static_truth(10, UnitQuaternion::identity());
    // Offsets 1 cm and 3 cm alternating: e_p mean 2 cm, σ 1 cm. Threshold 0.1·d = 1.732 cm: half pass ADD.
    let est: Vec<TimedPose> = frames(10)
        .iter()
        .enumerate()
        .map(|(k, &t_us)| TimedPose {
            t_us,
            pose: pose(
                [if k % 2 == 0 { 0.01 } else { 0.03 }, 0.0, 1.0],
                UnitQuaternion::identity(),
            ),
        })
        .collect();
    let r = scored(&m, &gt, &est, &frames(10), Symmetry::None);
    let o = r.overall;
    assert_eq!(o.count, 10);
    assert_eq!(o.missing, 0);
    assert!((o.ep_cm_mean - 2.0).abs() < 1e-9, "{}", o.ep_cm_mean);
    assert!((o.ep_cm_std - 1.0).abs() < 1e-9, "{}", o.ep_cm_std);
    assert!((o.add_pct - 50.0).abs() < 1e-9);
    assert!((o.add_or_s_pct - 50.0).abs() < 1e-9);
    assert!(o.er_deg_mean.abs() < 1e-9);
    assert_eq!(o.switch, 0);
    // Static truth: everything is Regular.
    assert_eq!(r.regular.count, 10);
    assert_eq!(r.medium.count + r.faster.count + r.extreme.count, 0);
    assert_eq!(r.outside_truth, 0);
}

#[test]
fn flip_counts_one_switch_and_symmetric_flip_none() {
    let m = cube();
    let gt = static_truth(10, UnitQuaternion::identity());
    let flipped = |flip: UnitQuaternion<f64>| -> Vec<TimedPose> {
        frames(10)
            .iter()
            .enumerate()
            .map(|(k, &t_us)| TimedPose {
                t_us,
                pose: pose(
                    [0.0, 0.0, 1.0],
                    if k >= 5 {
                        flip
                    } else {
                        UnitQuaternion::identity()
                    },
                ),
            })
            .collect()
    };
    let run = |est: &[TimedPose], symmetry| scored(&m, &gt, est, &frames(10), symmetry).overall;
    let quarter = flipped(rot([1.0, 0.0, 0.0], 90.0));
    assert_eq!(run(&quarter, Symmetry::None).switch, 1);
    // For the cube a quarter turn is the same pose: no flip, no rotation error, ADD-S passes.
    let cube_quarter = run(&quarter, Symmetry::Cube);
    assert_eq!(cube_quarter.switch, 0);
    assert!(cube_quarter.er_deg_mean < 1e-6);
    assert!((cube_quarter.add_s_pct - 100.0).abs() < 1e-9);
    // Proj@5pix compares the symmetric equivalent nearest the truth: the quarter turn projects the
    // same cube (100 %); without the symmetry half the frames are a quarter turn off (50 %).
    assert!(
        (cube_quarter.proj5_pct - 100.0).abs() < 1e-9,
        "{}",
        cube_quarter.proj5_pct
    );
    assert!((run(&quarter, Symmetry::None).proj5_pct - 50.0).abs() < 1e-9);
    let eighth = flipped(rot([1.0, 0.0, 0.0], 45.0));
    assert_eq!(run(&eighth, Symmetry::Cube).switch, 1);
    // 25° is below the 30° threshold.
    assert_eq!(
        run(&flipped(rot([0.0, 1.0, 0.0], 25.0)), Symmetry::None).switch,
        0
    );
}

#[test]
fn true_motion_explains_a_rotation_no_switch() {
    // The truth spins 40° per frame about z; an estimate that follows it has no switch, one that stays
    // put has one per pair.
    let m = cube();
    let gt: Vec<TimedPose> = (0..=10u64)
        .map(|k| TimedPose {
            t_us: k * 33_000,
            pose: pose([0.0, 0.0, 1.0], rot([0.0, 0.0, 1.0], 40.0 * k as f64)),
        })
        .collect();
    let follow: Vec<TimedPose> = gt.iter().map(|p| TimedPose { ..*p }).collect();
    let still: Vec<TimedPose> = gt
        .iter()
        .map(|p| TimedPose {
            t_us: p.t_us,
            pose: pose([0.0, 0.0, 1.0], UnitQuaternion::identity()),
        })
        .collect();
    for (est, expected) in [(&follow, 0), (&still, 9)] {
        let r = scored(&m, &gt, est, &frames(10), Symmetry::None);
        assert_eq!(r.overall.switch, expected);
    }
}

#[test]
fn speed_bins_from_lateral_motion() {
    // The cube moves along x at speed s (m/s) at depth 1 m (vertices at 0.95 and 1.05):
    // v = fx · s · mean(1/z) ≈ 500 · s px/s.
    let m = cube();
    let mean_inv_z = 0.5 * (1.0 / 0.95 + 1.0 / 1.05);
    for (speed, bin) in [
        (0.05, "regular"),
        (0.2, "medium"),
        (0.5, "faster"),
        (3.0, "extreme"),
    ] {
        let gt: Vec<TimedPose> = (0..=330u64)
            .map(|k| TimedPose {
                t_us: k * 1000,
                pose: pose(
                    [speed * k as f64 * 1e-3, 0.0, 1.0],
                    UnitQuaternion::identity(),
                ),
            })
            .collect();
        let r = scored(&m, &gt, &gt, &frames(10), Symmetry::Cube);
        let v = r.frames[3].speed_px_s;
        // Small-motion approximation of the projection: within 1 %.
        assert!((v / (500.0 * speed * mean_inv_z) - 1.0).abs() < 0.01, "{v}");
        let counts = [
            r.regular.count,
            r.medium.count,
            r.faster.count,
            r.extreme.count,
        ];
        let expected = match bin {
            "regular" => [10, 0, 0, 0],
            "medium" => [0, 10, 0, 0],
            "faster" => [0, 0, 10, 0],
            _ => [0, 0, 10, 10],
        };
        assert_eq!(counts, expected, "speed {speed}");
        assert!((r.overall.add_s_pct - 100.0).abs() < 1e-9);
        assert!((r.overall.proj5_pct - 100.0).abs() < 1e-9);
    }
}

#[test]
fn estimate_matching_uses_the_latest_within_one_millisecond() {
    let m = cube();
    let gt = static_truth(3, UnitQuaternion::identity());
    let good = pose([0.0, 0.0, 1.0], UnitQuaternion::identity());
    let bad = pose([0.05, 0.0, 1.0], UnitQuaternion::identity());
    // Frame at 33 ms: the estimate at 34 ms (≤ t + 1 ms) is used; the one at 34.001 ms is not.
    let est = vec![
        TimedPose {
            t_us: 10_000,
            pose: bad,
        },
        TimedPose {
            t_us: 34_000,
            pose: good,
        },
        TimedPose {
            t_us: 34_001,
            pose: bad,
        },
    ];
    let r = scored(&m, &gt, &est, &[0, 33_000], Symmetry::Cube);
    // Frame 0: no estimate yet (missing, counts as failure). Frame 33 ms: the good one.
    assert_eq!(r.overall.count, 2);
    assert_eq!(r.overall.missing, 1);
    assert_eq!(r.frames[1].est_t_us, Some(34_000));
    assert!((r.overall.add_s_pct - 50.0).abs() < 1e-9);
    assert!(r.overall.ep_cm_mean.abs() < 1e-9);
    // Frames past the truth are counted as outside.
    let r = scored(&m, &gt, &est, &[0, 33_000, 500_000], Symmetry::Cube);
    assert_eq!(r.outside_truth, 1);
}

/// Each ADD(S) miss is counted once, by what failed: no estimate, the rotation (beyond
/// `MISS_ROTATION_DEG`, modulo symmetry), or else the position.
#[test]
fn misses_are_counted_by_what_failed() {
    let m = cube();
    let gt = static_truth(4, UnitQuaternion::identity());
    let at = |t_us, p| TimedPose { t_us, pose: p };
    let est = vec![
        // 33 ms: turned 30° about z (ADD beyond the 1.7 cm limit).
        at(33_000, pose([0.0, 0.0, 1.0], rot([0.0, 0.0, 1.0], 30.0))),
        // 66 ms: 5 cm to the side, not turned.
        at(66_000, pose([0.05, 0.0, 1.0], UnitQuaternion::identity())),
        // 99 ms: turned 90° about z, a symmetry of the cube.
        at(99_000, pose([0.0, 0.0, 1.0], rot([0.0, 0.0, 1.0], 90.0))),
        // 132 ms: 10° off and 0.5 cm to the side: within both limits.
        at(132_000, pose([0.005, 0.0, 1.0], rot([1.0, 0.0, 0.0], 10.0))),
    ];
    let frames = [0, 33_000, 66_000, 99_000, 132_000];
    // Frame 0 has no estimate yet.
    let plain = scored(&m, &gt, &est, &frames, Symmetry::None).overall;
    assert_eq!(
        (plain.missing, plain.missed_rotation, plain.missed_position),
        (1, 2, 1)
    );
    assert!((plain.add_or_s_pct - 20.0).abs() < 1e-9);
    // The table says the same.
    let table =
        posestreamer::report::table::eval_table(&scored(&m, &gt, &est, &frames, Symmetry::None));
    assert!(
        table.contains("| ADD(S) miss, e_r > 15° | 2 | 0 | 0 | 0 | 2 |"),
        "{table}"
    );
    // As a cube, the quarter turn is no error at all, and ADD-S (a closest-point distance) passes
    // the 30° turn (its rotation error stays 30°): two misses left.
    let cube = scored(&m, &gt, &est, &frames, Symmetry::Cube).overall;
    assert_eq!(
        (cube.missing, cube.missed_rotation, cube.missed_position),
        (1, 0, 1)
    );
    assert!((cube.add_or_s_pct - 60.0).abs() < 1e-9);
}

#[test]
fn all_mode_scores_every_estimate_against_interpolated_truth() {
    // Truth moves 1 cm along x per 10 ms; estimates at 5 ms offsets sit exactly on the interpolation.
    let m = cube();
    let gt: Vec<TimedPose> = (0..=10u64)
        .map(|k| TimedPose {
            t_us: k * 10_000,
            pose: pose(
                [0.01 * k as f64, 0.0, 1.0],
                rot([0.0, 1.0, 0.0], 10.0 * k as f64),
            ),
        })
        .collect();
    let est: Vec<TimedPose> = (0..10u64)
        .map(|k| TimedPose {
            t_us: k * 10_000 + 5_000,
            pose: pose(
                [0.01 * k as f64 + 0.005, 0.0, 1.0],
                rot([0.0, 1.0, 0.0], 10.0 * k as f64 + 5.0),
            ),
        })
        .collect();
    let input = EvalInput {
        model: &m,
        gt: &gt,
        est: &est,
        calib: &calib(),
        symmetry: Symmetry::None,
    };
    let r = score_all(&input).unwrap();
    assert_eq!(r.overall.count, 10);
    assert!(r.overall.ep_cm_mean < 1e-9, "{}", r.overall.ep_cm_mean);
    assert!(r.overall.er_deg_mean < 1e-6, "{}", r.overall.er_deg_mean);
    assert_eq!(r.overall.switch, 0);
    let json = serde_json::to_string(&r).unwrap();
    assert!(json.contains("\"mode\":\"all\""), "{json}");
    assert!(json.contains("\"add_s_pct\":100.0"), "{json}");
}

#[test]
fn bad_models_are_rejected() {
    assert_eq!(
        Model::from_mesh(&[], &[]).unwrap_err(),
        MetricsError::EmptyModel
    );
    assert!(matches!(
        Model::from_mesh(&[[0.0, 0.0, 0.0]], &[[0, 0, 3]]),
        Err(MetricsError::BadIndex { index: 3, .. })
    ));
    assert!(matches!(
        Model::from_mesh(&[[f32::NAN, 0.0, 0.0]], &[]),
        Err(MetricsError::NonFiniteVertex { index: 0, .. })
    ));
}

#[test]
fn pooled_reports_weigh_every_instant_once_and_never_pair_across_runs() {
    let m = cube();
    let gt = static_truth(10, UnitQuaternion::identity());
    let score = |est: &[TimedPose], n: u64, symmetry| scored(&m, &gt, est, &frames(n), symmetry);
    let at = |k: u64, x: f64, r: UnitQuaternion<f64>| TimedPose {
        t_us: k * 33_000,
        pose: pose([x, 0.0, 1.0], r),
    };
    let id = UnitQuaternion::identity();
    // Run 1: 4 instants, all 1 cm off (ADD passes). Run 2: 8 instants, 3 cm off (fails), and
    // turned by 90° about x from its first instant on: no switch inside it, but its first
    // instant follows run 1's last, which a pairing across runs would count as one.
    let one: Vec<_> = (0..4).map(|k| at(k, 0.01, id)).collect();
    let quarter = rot([1.0, 0.0, 0.0], 90.0);
    let two: Vec<_> = (0..8).map(|k| at(k, 0.03, quarter)).collect();
    let (r1, r2) = (
        score(&one, 4, Symmetry::None),
        score(&two, 8, Symmetry::None),
    );
    assert_eq!((r1.overall.switch, r2.overall.switch), (0, 0));
    let p = EvalReport::pooled([&r1, &r2]).unwrap();
    assert_eq!(p.overall.count, 12);
    assert_eq!(p.overall.switch, 0);
    // 4 of 12 pass: not the mean of the runs' 100 % and 0 %.
    assert!(
        (p.overall.add_pct - 100.0 / 3.0).abs() < 1e-9,
        "{}",
        p.overall.add_pct
    );
    // e_p: four at 1 cm, eight at 3 cm.
    assert!((p.overall.ep_cm_mean - 28.0 / 12.0).abs() < 1e-9);
    assert!((p.overall.er_deg_mean - 60.0).abs() < 1e-6);
    assert_eq!(p.regular.count, 12);
    // Pooling one report gives it back; reports of different symmetries do not pool.
    let alone = EvalReport::pooled([&r2]).unwrap();
    assert_eq!(alone.overall, r2.overall);
    let cube_scored = score(&one, 4, Symmetry::Cube);
    assert!(EvalReport::pooled([&r1, &cube_scored]).is_none());
    assert!(EvalReport::pooled(std::iter::empty()).is_none());
}
