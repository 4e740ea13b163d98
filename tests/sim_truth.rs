//! The simulator's geometry against its ground truth: rendered masks sit where the truth projects,
//! and every default scene fills every speed bin.
#![allow(clippy::unwrap_used)]

use posestreamer_sim::{Eye, SceneKind, SimConfig, SimRig};

/// Coverage-weighted centroid of a mask (pixel coordinates, (0, 0) = centre of the top-left pixel).
fn centroid(mask: &[f32], width: usize) -> ([f64; 2], f64) {
    let (mut sx, mut sy, mut s) = (0.0, 0.0, 0.0);
    for (i, &m) in mask.iter().enumerate() {
        let m = f64::from(m);
        sx += m * (i % width) as f64;
        sy += m * (i / width) as f64;
        s += m;
    }
    ([sx / s, sy / s], s)
}

/// Area centroid of the convex hull of `pts` (the silhouette of a convex object).
fn hull_centroid(mut pts: Vec<[f64; 2]>) -> [f64; 2] {
    pts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..hull.len() {
        let (p, q) = (hull[i], hull[(i + 1) % hull.len()]);
        let c = p[0] * q[1] - q[0] * p[1];
        a += c;
        cx += (p[0] + q[0]) * c;
        cy += (p[1] + q[1]) * c;
    }
    [cx / (3.0 * a), cy / (3.0 * a)]
}

/// Checks the rendered masks of both eyes at `times` against the truth: the mask centroid must match
/// the exact silhouette centroid within `hull_tol` px and the projected centre within `centre_tol` px.
fn check_masks(rig: &SimRig, times: &[u64], hull_tol: f64, centre_tol: f64) -> (f64, f64) {
    let calib = rig.calib();
    let truth = rig.truth();
    let (mut worst_hull, mut worst_centre) = (0.0f64, 0.0f64);
    for &t in times {
        let (r, c) = truth.pose_at(t);
        for eye in [Eye::Left, Eye::Right] {
            let proj = |p: nalgebra::Vector3<f64>| {
                match eye {
                    Eye::Left => calib.project([p.x, p.y, p.z]),
                    Eye::Right => calib.project_right([p.x, p.y, p.z]),
                }
                .unwrap()
            };
            let uv = proj(c);
            let verts: Vec<[f64; 2]> = truth
                .model_points()
                .iter()
                .map(|p| proj(r * nalgebra::Vector3::from(*p) + c))
                .collect();
            let hull = hull_centroid(verts);
            let mask = rig.render_object_mask(eye, t).unwrap();
            let (m, area) = centroid(&mask, calib.width as usize);
            assert!(area > 300.0, "t {t}: the object covers only {area} px");
            let dh = ((m[0] - hull[0]).powi(2) + (m[1] - hull[1]).powi(2)).sqrt();
            let dc = ((m[0] - uv[0]).powi(2) + (m[1] - uv[1]).powi(2)).sqrt();
            worst_hull = worst_hull.max(dh);
            worst_centre = worst_centre.max(dc);
            assert!(
                dh < hull_tol,
                "t {t} {eye:?}: mask centroid {m:?} vs silhouette {hull:?} ({dh:.3} px)"
            );
            assert!(
                dc < centre_tol,
                "t {t} {eye:?}: mask centroid {m:?} vs projected centre {uv:?} ({dc:.3} px)"
            );
        }
    }
    (worst_hull, worst_centre)
}

/// Sub-pixel accuracy of the renderer: in the default scenes (cube at 0.42–0.45 m, ~40 px), the
/// rendered mask's centroid equals the exact centroid of the projected silhouette. (The projected
/// centre itself is up to ~1 px away there: true perspective shifts a near cube's silhouette.)
#[test]
fn rendered_mask_centroid_matches_the_exact_silhouette() {
    for scene in [SceneKind::A, SceneKind::B] {
        let rig = SimRig::new(SimConfig::new(scene, 11).without_noise()).unwrap();
        let times: Vec<u64> = (0..10).map(|k| 137_000 + k * 510_000).collect();
        let (h, c) = check_masks(&rig, &times, 0.1, 3.0);
        eprintln!(
            "scene {scene}: worst offset to silhouette {h:.3} px, to projected centre {c:.3} px"
        );
    }
}

/// The check: the projected ground-truth centre lies within 0.5 px of the mask centroid (no
/// blur, no noise). Run with the same image size of the cube but a weak perspective (10× the focal
/// length and distance), so the silhouette's perspective shift is far below the tolerance and any
/// convention error (half-pixel shift, axis flip, wrong baseline sign) would show.
#[test]
fn projected_truth_centre_lies_within_half_a_pixel_of_the_mask_centroid() {
    let mut cfg = SimConfig::new(SceneKind::A, 5).without_noise();
    cfg.calib.fx = 3000.0;
    cfg.calib.fy = 3000.0;
    cfg.lighting.background_depth_m = 18.0;
    if let posestreamer_sim::MotionParams::Spin(s) = &mut cfg.motion {
        s.position_m = [0.031, -0.022, 4.5];
    }
    let rig = SimRig::new(cfg).unwrap();
    let times: Vec<u64> = (0..10).map(|k| 91_000 + k * 530_000).collect();
    let (h, c) = check_masks(&rig, &times, 0.1, 0.5);
    eprintln!(
        "weak perspective: worst offset to silhouette {h:.3} px, to projected centre {c:.3} px"
    );
}

#[test]
fn every_default_scene_populates_all_four_speed_bins() {
    for scene in [SceneKind::A, SceneKind::B, SceneKind::C] {
        for seed in [1, 2, 3] {
            let rig = SimRig::new(SimConfig::new(scene, seed)).unwrap();
            let bins = rig.speed_bin_counts();
            eprintln!("scene {scene} seed {seed}: {bins}");
            assert!(bins.all_populated(), "scene {scene} seed {seed}: {bins}");
            let total = bins.regular + bins.medium + bins.faster;
            assert_eq!(total, rig.truth().frame_times().len() as u64);
        }
    }
}

/// The default scenes keep the whole object inside both views at every frame (a stereo tracker needs
/// both), with the cube 30–60 px across.
#[test]
fn default_scenes_keep_the_object_in_both_views() {
    for scene in [SceneKind::A, SceneKind::B, SceneKind::C] {
        let rig = SimRig::new(SimConfig::new(scene, 2)).unwrap();
        let calib = rig.calib();
        let truth = rig.truth();
        for &t in truth.frame_times() {
            let (r, c) = truth.pose_at(t);
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            for p in truth.model_points() {
                let q = r * nalgebra::Vector3::from(*p) + c;
                for uv in [
                    calib.project([q.x, q.y, q.z]),
                    calib.project_right([q.x, q.y, q.z]),
                ] {
                    let uv = uv.unwrap();
                    assert!(
                        calib.contains(uv),
                        "scene {scene} t {t}: vertex at {uv:?} is out of view"
                    );
                }
                let u = calib.project([q.x, q.y, q.z]).unwrap()[0];
                lo = lo.min(u);
                hi = hi.max(u);
            }
            assert!(
                (30.0..=70.0).contains(&(hi - lo)),
                "scene {scene} t {t}: {} px wide",
                hi - lo
            );
        }
    }
}

#[test]
fn truth_grid_is_at_least_1khz_and_holds_every_frame_time() {
    let rig = SimRig::new(SimConfig::new(SceneKind::B, 4).with_seconds(1.0)).unwrap();
    let truth = rig.truth();
    let times = truth.truth_times();
    assert!(times.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] <= 1000));
    for t in truth.frame_times() {
        assert!(times.binary_search(t).is_ok());
    }
    assert!(times.len() >= 1001);
}
