//! Evaluation metrics of `DESIGN.md` §5: ADD, ADD-S, ADD(S)@0.1d, `e_p`, `e_r`, Proj@5pix, Switch, speed bins.
//!
//! Poses are `Isometry3<f64>` mapping object to left-camera coordinates (`p_cam = R · p_obj + t`, metres).
//! Pure functions on slices; nothing here reads files.
//!
//! Model points (what ADD, ADD-S and Proj@5pix average over): the mesh vertices (all of them up to
//! [`MAX_VERTEX_POINTS`], else an even stride through the vertex list) plus [`FACE_SAMPLE_POINTS`]
//! points on the faces, sampled deterministically by area (a stratified pick of the triangle along the
//! cumulative area, barycentric coordinates from the R2 low-discrepancy sequence). ADD-S is exact: the
//! closest model point is found with a k-d tree built once over the model points in the object frame.
//! The speed of an instant uses the vertices only (the same capped subset).
//!
//! Scoring rules: an instant without an estimate (before the first one) counts as a failure in every
//! percentage and is left out of the means; it also breaks the chain of Switch pairs. A stale estimate
//! (the same pose matched to two frames while the truth turns) is scored as it is, so a tracker that
//! stops emitting is penalised. Extreme (v ≥ 1000 px/s) is a subset of Faster; `overall` holds every
//! instant. To pool several sequences, concatenate their `frames` and call [`BinMetrics::from_frames`].

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use posestreamer_hal::StereoCalib;
use posestreamer_tracker::symmetry::{Symmetry, SymmetryGroup};
use serde::Serialize;

/// Most mesh vertices used as model points (an even stride above it).
pub const MAX_VERTEX_POINTS: usize = 500;
/// Points sampled on the faces, by area.
pub const FACE_SAMPLE_POINTS: usize = 500;
/// Most vertices used for the diameter (an even stride above it: then a lower bound).
pub const MAX_DIAMETER_VERTICES: usize = 20_000;
/// ADD / ADD-S pass below this fraction of the diameter.
pub const ADD_DIAMETER_FRACTION: f64 = 0.1;
/// Proj@5pix passes below this mean 2D distance, pixels (for a symmetric object, of the estimate's
/// symmetric equivalent nearest the truth).
pub const PROJ_THRESHOLD_PX: f64 = 5.0;
/// A pair of consecutive poses whose relative rotation is off by more than this is a switch, degrees.
pub const SWITCH_THRESHOLD_DEG: f64 = 30.0;
/// An ADD(S) miss whose rotation error (modulo symmetry) exceeds this is counted as a rotation
/// miss (a wrong or turned pose), any other as a position miss (the rotation holds, the centre is
/// off), degrees. With the instants without an estimate (a late start), what failed tells where
/// to look: a turned pose or a centre off, a depth blip say.
pub const MISS_ROTATION_DEG: f64 = 15.0;
/// An estimate is matched to a frame at time t when its timestamp is ≤ t + this, µs.
pub const MATCH_TOLERANCE_US: u64 = 1_000;
/// Half of the time step of the central difference that measures the true projected speed, µs.
pub const SPEED_HALF_STEP_US: u64 = 500;
/// The paper's speed bins and their edges (px/s): one definition, shared with the simulator's counts.
pub use posestreamer_sim::speed::{SpeedBin, EXTREME_MIN_PX_S, MEDIUM_MAX_PX_S, REGULAR_MAX_PX_S};

/// Why metrics could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// The mesh has no vertices.
    #[error("the model has no vertices")]
    EmptyModel,
    /// A vertex is NaN or infinite.
    #[error("model vertex {index} is not finite: {value:?}")]
    NonFiniteVertex {
        /// 0-based vertex index.
        index: usize,
        /// Its coordinates, metres.
        value: [f32; 3],
    },
    /// A triangle refers to a vertex that does not exist.
    #[error("model triangle {triangle} refers to vertex {index}, but there are {count} vertices")]
    BadIndex {
        /// 0-based triangle index.
        triangle: usize,
        /// The bad vertex index.
        index: u32,
        /// The number of vertices.
        count: usize,
    },
    /// The ground truth is empty.
    #[error("the ground truth has no poses")]
    EmptyTruth,
}

/// A pose with its time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedPose {
    /// Time, µs.
    pub t_us: u64,
    /// Object → left camera, metres.
    pub pose: Isometry3<f64>,
}

impl TimedPose {
    /// From a TUM record (quaternion w, x, y, z; metres).
    pub fn from_tum(p: &posestreamer_drivers::tum::TumPose) -> Self {
        let [w, x, y, z] = p.orientation_wxyz;
        let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        Self {
            t_us: p.t_us,
            pose: Isometry3::from_parts(Translation3::from(Vector3::from(p.position_m)), q),
        }
    }
}

/// The object model as seen by the metrics: model points with a k-d tree, vertices, diameter.
#[derive(Clone, Debug)]
pub struct Model {
    /// Model points sorted into an implicit k-d tree (median of each range at its middle).
    points: Vec<Vector3<f64>>,
    vertices: Vec<Vector3<f64>>,
    diameter_m: f64,
}

impl Model {
    /// Builds the model from mesh vertices (metres, object frame) and triangles (vertex indices).
    pub fn from_mesh(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Result<Self, MetricsError> {
        if positions.is_empty() {
            return Err(MetricsError::EmptyModel);
        }
        let mut all = Vec::with_capacity(positions.len());
        for (index, p) in positions.iter().enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(MetricsError::NonFiniteVertex { index, value: *p });
            }
            all.push(Vector3::new(
                f64::from(p[0]),
                f64::from(p[1]),
                f64::from(p[2]),
            ));
        }
        for (triangle, t) in triangles.iter().enumerate() {
            if let Some(&index) = t.iter().find(|&&i| i as usize >= all.len()) {
                return Err(MetricsError::BadIndex {
                    triangle,
                    index,
                    count: all.len(),
                });
            }
        }
        let diameter_m = diameter(&stride(&all, MAX_DIAMETER_VERTICES));
        let vertices = stride(&all, MAX_VERTEX_POINTS);
        let mut points = vertices.clone();
        points.extend(face_samples(&all, triangles, FACE_SAMPLE_POINTS));
        build_kd(&mut points, 0);
        Ok(Self {
            points,
            vertices,
            diameter_m,
        })
    }

    /// The model points (vertices + face samples), object frame, metres (in k-d tree order).
    pub fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }

    /// The vertices used for the speed, object frame, metres.
    pub fn vertices(&self) -> &[Vector3<f64>] {
        &self.vertices
    }

    /// The largest distance between two mesh vertices, metres.
    pub fn diameter_m(&self) -> f64 {
        self.diameter_m
    }

    /// Distance from `q` (object frame, metres) to the closest model point, metres.
    pub fn closest_distance(&self, q: &Vector3<f64>) -> f64 {
        let mut best = f64::INFINITY;
        nearest_kd(&self.points, 0, q, &mut best);
        best.sqrt()
    }
}

fn stride(v: &[Vector3<f64>], max: usize) -> Vec<Vector3<f64>> {
    if v.len() <= max {
        return v.to_vec();
    }
    (0..max).map(|k| v[k * v.len() / max]).collect()
}

fn diameter(v: &[Vector3<f64>]) -> f64 {
    let mut best = 0.0f64;
    for (i, a) in v.iter().enumerate() {
        for b in &v[i + 1..] {
            best = best.max((a - b).norm_squared());
        }
    }
    best.sqrt()
}

/// `n` points on the triangles, by area: stratified along the cumulative area, R2 barycentrics.
fn face_samples(v: &[Vector3<f64>], tris: &[[u32; 3]], n: usize) -> Vec<Vector3<f64>> {
    let corners = |t: &[u32; 3]| (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
    let mut cumulative = Vec::with_capacity(tris.len());
    let mut total = 0.0;
    for t in tris {
        let (a, b, c) = corners(t);
        total += 0.5 * (b - a).cross(&(c - a)).norm();
        cumulative.push(total);
    }
    if total.is_nan() || total <= 0.0 {
        return Vec::new();
    }
    // R2 sequence constants (1/g, 1/g² with g the plastic number).
    const R2_A: f64 = 0.754_877_666_246_692_7;
    const R2_B: f64 = 0.569_840_290_998_053_3;
    (0..n)
        .map(|k| {
            let target = (k as f64 + 0.5) / n as f64 * total;
            let i = cumulative
                .partition_point(|&c| c < target)
                .min(tris.len() - 1);
            let (a, b, c) = corners(&tris[i]);
            let mut r1 = (0.5 + k as f64 * R2_A).fract();
            let mut r2 = (0.5 + k as f64 * R2_B).fract();
            if r1 + r2 > 1.0 {
                r1 = 1.0 - r1;
                r2 = 1.0 - r2;
            }
            a + (b - a) * r1 + (c - a) * r2
        })
        .collect()
}

fn build_kd(p: &mut [Vector3<f64>], depth: usize) {
    if p.len() <= 1 {
        return;
    }
    let axis = depth % 3;
    let mid = p.len() / 2;
    p.select_nth_unstable_by(mid, |a, b| a[axis].total_cmp(&b[axis]));
    let (left, right) = p.split_at_mut(mid);
    build_kd(left, depth + 1);
    build_kd(&mut right[1..], depth + 1);
}

fn nearest_kd(p: &[Vector3<f64>], depth: usize, q: &Vector3<f64>, best: &mut f64) {
    if p.is_empty() {
        return;
    }
    let mid = p.len() / 2;
    let d2 = (p[mid] - q).norm_squared();
    if d2 < *best {
        *best = d2;
    }
    let axis = depth % 3;
    let diff = q[axis] - p[mid][axis];
    let (near, far) = if diff < 0.0 {
        (&p[..mid], &p[mid + 1..])
    } else {
        (&p[mid + 1..], &p[..mid])
    };
    nearest_kd(near, depth + 1, q, best);
    if diff * diff < *best {
        nearest_kd(far, depth + 1, q, best);
    }
}

/// ADD: mean distance between `points` under `est` and under `gt`, metres.
pub fn add(points: &[Vector3<f64>], est: &Isometry3<f64>, gt: &Isometry3<f64>) -> f64 {
    mean(points.iter().map(|p| {
        let p = Point3::from(*p);
        (est * p - gt * p).norm()
    }))
}

/// ADD-S (BOP `adi`): mean over the model points under `gt` of the distance to the closest model point
/// under `est`, metres (exact, k-d tree).
pub fn add_s(model: &Model, est: &Isometry3<f64>, gt: &Isometry3<f64>) -> f64 {
    let to_est_obj = est.inverse() * gt;
    mean(
        model
            .points()
            .iter()
            .map(|p| model.closest_distance(&(to_est_obj * Point3::from(*p)).coords)),
    )
}

/// `e_p`: distance between the estimated and the true translation, cm.
pub fn translation_error_cm(est: &Isometry3<f64>, gt: &Isometry3<f64>) -> f64 {
    (est.translation.vector - gt.translation.vector).norm() * 100.0
}

/// `e_r`: geodesic angle between the rotations, minimum over the object's symmetries, degrees.
pub fn rotation_error_deg(
    est: &UnitQuaternion<f64>,
    gt: &UnitQuaternion<f64>,
    group: &SymmetryGroup,
) -> f64 {
    group.angle(gt, est).to_degrees()
}

/// Mean 2D distance between `points` projected into the left image with `est` and with `gt`, pixels;
/// infinite when a point lies behind the camera under either pose.
pub fn projection_error_px(
    points: &[Vector3<f64>],
    est: &Isometry3<f64>,
    gt: &Isometry3<f64>,
    calib: &StereoCalib,
) -> f64 {
    mean(points.iter().map(|p| {
        let p = Point3::from(*p);
        match (project(calib, &(est * p)), project(calib, &(gt * p))) {
            (Some(a), Some(b)) => (a - b).norm(),
            _ => f64::INFINITY,
        }
    }))
}

/// How far the estimated relative rotation of a consecutive pair is from the true one, degrees:
/// the angle between `est_prev → est` and `gt_prev → gt` (camera frame), minimum over the symmetric
/// equivalents of `est` (a jump to an equivalent rotation is no flip).
pub fn relative_rotation_error_deg(
    est_prev: &UnitQuaternion<f64>,
    est: &UnitQuaternion<f64>,
    gt_prev: &UnitQuaternion<f64>,
    gt: &UnitQuaternion<f64>,
    group: &SymmetryGroup,
) -> f64 {
    // est · S · est_prev⁻¹ against gt · gt_prev⁻¹  ⇔  est · S against gt · gt_prev⁻¹ · est_prev.
    let predicted = gt * gt_prev.inverse() * est_prev;
    group.angle(&predicted, est).to_degrees()
}

/// Mean over `vertices` of their projected speed in the left image from `before` to `after`, px/s;
/// vertices behind the camera are left out (0 when all are).
pub fn projected_speed_px_s(
    vertices: &[Vector3<f64>],
    before: &Isometry3<f64>,
    after: &Isometry3<f64>,
    dt_s: f64,
    calib: &StereoCalib,
) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for v in vertices {
        let p = Point3::from(*v);
        if let (Some(a), Some(b)) = (project(calib, &(before * p)), project(calib, &(after * p))) {
            sum += (b - a).norm();
            n += 1;
        }
    }
    if n == 0 || dt_s.is_nan() || dt_s <= 0.0 {
        0.0
    } else {
        sum / n as f64 / dt_s
    }
}

/// The true pose at `t_us` (translation lerp, rotation slerp between the neighbouring samples);
/// `None` outside the trajectory's time span. `traj` must be sorted by time.
pub fn interpolate(traj: &[TimedPose], t_us: u64) -> Option<Isometry3<f64>> {
    let i = traj.partition_point(|p| p.t_us <= t_us);
    if i == 0 {
        return None;
    }
    let a = &traj[i - 1];
    if a.t_us == t_us {
        return Some(a.pose);
    }
    let b = traj.get(i)?;
    let s = (t_us - a.t_us) as f64 / (b.t_us - a.t_us) as f64;
    let t = a
        .pose
        .translation
        .vector
        .lerp(&b.pose.translation.vector, s);
    let r = slerp(&a.pose.rotation, &b.pose.rotation, s);
    Some(Isometry3::from_parts(Translation3::from(t), r))
}

/// Shortest-path spherical interpolation from `a` (s = 0) to `b` (s = 1); never panics.
pub fn slerp(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, s: f64) -> UnitQuaternion<f64> {
    let mut bq = b.into_inner();
    let mut dot = a.coords.dot(&bq.coords);
    if dot < 0.0 {
        bq = -bq;
        dot = -dot;
    }
    let aq = a.into_inner();
    let q = if dot > 0.9995 {
        aq * (1.0 - s) + bq * s
    } else {
        let theta = dot.min(1.0).acos();
        let sin = theta.sin();
        aq * (((1.0 - s) * theta).sin() / sin) + bq * ((s * theta).sin() / sin)
    };
    UnitQuaternion::from_quaternion(q)
}

/// The last pose whose time is ≤ `t_us` (`traj` sorted by time).
pub fn latest_at_or_before(traj: &[TimedPose], t_us: u64) -> Option<&TimedPose> {
    let i = traj.partition_point(|p| p.t_us <= t_us);
    i.checked_sub(1).map(|i| &traj[i])
}

fn project(calib: &StereoCalib, p: &Point3<f64>) -> Option<Vector3<f64>> {
    calib
        .project([p.x, p.y, p.z])
        .map(|[u, v]| Vector3::new(u, v, 0.0))
}

fn mean(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// The errors of one scored instant.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FrameScore {
    /// Scoring time, µs.
    pub t_us: u64,
    /// Time of the estimate used, µs (`None`: no estimate yet; the instant counts as a failure).
    pub est_t_us: Option<u64>,
    /// True projected speed of the vertices, px/s.
    pub speed_px_s: f64,
    /// ADD, metres (NaN without estimate).
    pub add_m: f64,
    /// ADD-S, metres.
    pub add_s_m: f64,
    /// Translation error, cm.
    pub ep_cm: f64,
    /// Rotation error (modulo symmetry), degrees.
    pub er_deg: f64,
    /// Mean projection error, pixels.
    pub proj_px: f64,
    /// Relative-rotation error against the previous instant, degrees (NaN for the first / after a gap).
    pub rel_rot_err_deg: f64,
}

impl FrameScore {
    /// True when the pair ending here is a switch (relative rotation off by > 30°).
    pub fn is_switch(&self) -> bool {
        self.rel_rot_err_deg > SWITCH_THRESHOLD_DEG
    }
}

/// The metrics of one speed bin (or of all instants).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BinMetrics {
    /// Scored instants.
    pub count: usize,
    /// Instants without an estimate (counted as failures in the percentages, left out of the means).
    pub missing: usize,
    /// Instants with an estimate that fails ADD(S)@0.1d with a rotation error above
    /// [`MISS_ROTATION_DEG`].
    pub missed_rotation: usize,
    /// Instants with an estimate that fails ADD(S)@0.1d with a rotation error within
    /// [`MISS_ROTATION_DEG`]: the position is off.
    pub missed_position: usize,
    /// ADD@0.1d, % of instants.
    pub add_pct: f64,
    /// ADD-S@0.1d, % of instants.
    pub add_s_pct: f64,
    /// ADD(S)@0.1d: ADD-S for a symmetric object, ADD otherwise, %.
    pub add_or_s_pct: f64,
    /// Mean translation error, cm.
    pub ep_cm_mean: f64,
    /// Standard deviation of the translation error, cm.
    pub ep_cm_std: f64,
    /// Mean rotation error, degrees.
    pub er_deg_mean: f64,
    /// Standard deviation of the rotation error, degrees.
    pub er_deg_std: f64,
    /// Proj@5pix, % of instants.
    pub proj5_pct: f64,
    /// Number of switches (pairs ending in this bin).
    pub switch: usize,
}

impl BinMetrics {
    /// Summarises `frames`; thresholds from the model `diameter_m`; `symmetric` picks ADD-S for ADD(S).
    pub fn from_frames<'a>(
        frames: impl IntoIterator<Item = &'a FrameScore>,
        diameter_m: f64,
        symmetric: bool,
    ) -> Self {
        let limit = ADD_DIAMETER_FRACTION * diameter_m;
        let (mut count, mut missing, mut add_ok, mut adds_ok, mut proj_ok, mut switch) =
            (0usize, 0usize, 0usize, 0usize, 0usize, 0usize);
        let (mut missed_rotation, mut missed_position) = (0usize, 0usize);
        let mut ep = Vec::new();
        let mut er = Vec::new();
        for f in frames {
            count += 1;
            if f.est_t_us.is_none() {
                missing += 1;
                continue;
            }
            let (add_passed, adds_passed) = (f.add_m < limit, f.add_s_m < limit);
            add_ok += usize::from(add_passed);
            adds_ok += usize::from(adds_passed);
            let passed = if symmetric { adds_passed } else { add_passed };
            if !passed {
                if f.er_deg > MISS_ROTATION_DEG {
                    missed_rotation += 1;
                } else {
                    missed_position += 1;
                }
            }
            proj_ok += usize::from(f.proj_px < PROJ_THRESHOLD_PX);
            switch += usize::from(f.is_switch());
            ep.push(f.ep_cm);
            er.push(f.er_deg);
        }
        let pct = |n: usize| {
            if count == 0 {
                f64::NAN
            } else {
                100.0 * n as f64 / count as f64
            }
        };
        let (ep_cm_mean, ep_cm_std) = mean_std(&ep);
        let (er_deg_mean, er_deg_std) = mean_std(&er);
        Self {
            count,
            missing,
            missed_rotation,
            missed_position,
            add_pct: pct(add_ok),
            add_s_pct: pct(adds_ok),
            add_or_s_pct: pct(if symmetric { adds_ok } else { add_ok }),
            ep_cm_mean,
            ep_cm_std,
            er_deg_mean,
            er_deg_std,
            proj5_pct: pct(proj_ok),
            switch,
        }
    }
}

/// Mean and population standard deviation; NaN for an empty slice.
pub fn mean_std(x: &[f64]) -> (f64, f64) {
    let m = mean(x.iter().copied());
    let v = mean(x.iter().map(|v| (v - m) * (v - m)));
    (m, v.sqrt())
}

/// Where instants are scored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ScoreMode {
    /// At every RGB frame time, with the latest estimate ≤ t + 1 ms.
    Frames,
    /// At every emitted estimate, against interpolated truth.
    All,
}

/// All metrics of one evaluation: per speed bin and overall.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// How the instants were chosen.
    pub mode: ScoreMode,
    /// The object's symmetry (written `"cube"` or `"none"`).
    #[serde(serialize_with = "serialize_symmetry")]
    pub symmetry: Symmetry,
    /// Model diameter, metres.
    pub diameter_m: f64,
    /// Number of model points.
    pub model_points: usize,
    /// Instants left out because the truth does not cover them.
    pub outside_truth: usize,
    /// v < 45 px/s.
    pub regular: BinMetrics,
    /// 45 ≤ v < 180 px/s.
    pub medium: BinMetrics,
    /// v ≥ 180 px/s.
    pub faster: BinMetrics,
    /// v ≥ 1000 px/s (subset of Faster).
    pub extreme: BinMetrics,
    /// All instants.
    pub overall: BinMetrics,
    /// Per-instant errors (for plots), not serialised.
    #[serde(skip)]
    pub frames: Vec<FrameScore>,
}

/// What an evaluation compares.
#[derive(Clone, Copy, Debug)]
pub struct EvalInput<'a> {
    /// The object model.
    pub model: &'a Model,
    /// Ground truth, sorted by time.
    pub gt: &'a [TimedPose],
    /// Estimates, sorted by time.
    pub est: &'a [TimedPose],
    /// Left camera calibration.
    pub calib: &'a StereoCalib,
    /// The object's symmetry.
    pub symmetry: Symmetry,
}

/// Scores at every RGB frame time in `frame_times_us` (DESIGN §5), with the estimate whose timestamp is
/// the latest ≤ t + [`MATCH_TOLERANCE_US`].
pub fn score_at_frames(
    input: &EvalInput<'_>,
    frame_times_us: &[u64],
) -> Result<EvalReport, MetricsError> {
    let instants = frame_times_us
        .iter()
        .map(|&t| (t, latest_at_or_before(input.est, t + MATCH_TOLERANCE_US)));
    score(input, instants, ScoreMode::Frames)
}

/// Scores every estimate against the truth interpolated at its timestamp (`eval --all`).
pub fn score_all(input: &EvalInput<'_>) -> Result<EvalReport, MetricsError> {
    let instants = input.est.iter().map(|e| (e.t_us, Some(e)));
    score(input, instants, ScoreMode::All)
}

fn score<'a>(
    input: &EvalInput<'a>,
    instants: impl Iterator<Item = (u64, Option<&'a TimedPose>)>,
    mode: ScoreMode,
) -> Result<EvalReport, MetricsError> {
    let (first, last) = match (input.gt.first(), input.gt.last()) {
        (Some(f), Some(l)) => (f.t_us, l.t_us),
        _ => return Err(MetricsError::EmptyTruth),
    };
    let group = SymmetryGroup::new(input.symmetry);
    let model = input.model;
    let mut frames = Vec::new();
    let mut outside_truth = 0;
    // The previous scored instant with an estimate: (estimate rotation, true rotation).
    let mut prev: Option<(UnitQuaternion<f64>, UnitQuaternion<f64>)> = None;
    for (t, est) in instants {
        let Some(gt) = interpolate(input.gt, t) else {
            outside_truth += 1;
            continue;
        };
        let t0 = t.saturating_sub(SPEED_HALF_STEP_US).max(first);
        let t1 = (t + SPEED_HALF_STEP_US).min(last);
        let speed_px_s = match (interpolate(input.gt, t0), interpolate(input.gt, t1)) {
            (Some(a), Some(b)) if t1 > t0 => projected_speed_px_s(
                model.vertices(),
                &a,
                &b,
                (t1 - t0) as f64 * 1e-6,
                input.calib,
            ),
            _ => 0.0,
        };
        let mut f = FrameScore {
            t_us: t,
            est_t_us: None,
            speed_px_s,
            add_m: f64::NAN,
            add_s_m: f64::NAN,
            ep_cm: f64::NAN,
            er_deg: f64::NAN,
            proj_px: f64::NAN,
            rel_rot_err_deg: f64::NAN,
        };
        match est {
            Some(e) => {
                let p = &e.pose;
                f.est_t_us = Some(e.t_us);
                f.add_m = add(model.points(), p, &gt);
                f.add_s_m = add_s(model, p, &gt);
                f.ep_cm = translation_error_cm(p, &gt);
                f.er_deg = rotation_error_deg(&p.rotation, &gt.rotation, &group);
                // A symmetric object's equivalent poses project the same shape: compare the
                // equivalent of the estimate nearest the truth (identity for `Symmetry::None`).
                let p_sym = Isometry3::from_parts(
                    p.translation,
                    group.nearest_equivalent(&p.rotation, &gt.rotation),
                );
                f.proj_px = projection_error_px(model.points(), &p_sym, &gt, input.calib);
                if let Some((ep, gp)) = prev {
                    f.rel_rot_err_deg =
                        relative_rotation_error_deg(&ep, &p.rotation, &gp, &gt.rotation, &group);
                }
                prev = Some((p.rotation, gt.rotation));
            }
            None => prev = None,
        }
        frames.push(f);
    }
    Ok(EvalReport::from_frames(
        mode,
        input.symmetry,
        model.diameter_m(),
        model.points().len(),
        outside_truth,
        frames,
    ))
}

impl EvalReport {
    /// The report of already scored instants: every bin summarised from `frames`.
    pub fn from_frames(
        mode: ScoreMode,
        symmetry: Symmetry,
        diameter_m: f64,
        model_points: usize,
        outside_truth: usize,
        frames: Vec<FrameScore>,
    ) -> Self {
        let symmetric = symmetry != Symmetry::None;
        let bin = |pred: &dyn Fn(&FrameScore) -> bool| {
            BinMetrics::from_frames(frames.iter().filter(|f| pred(f)), diameter_m, symmetric)
        };
        Self {
            mode,
            symmetry,
            diameter_m,
            model_points,
            outside_truth,
            regular: bin(&|f| SpeedBin::of(f.speed_px_s) == SpeedBin::Regular),
            medium: bin(&|f| SpeedBin::of(f.speed_px_s) == SpeedBin::Medium),
            faster: bin(&|f| SpeedBin::of(f.speed_px_s) == SpeedBin::Faster),
            extreme: bin(&|f| f.speed_px_s >= EXTREME_MIN_PX_S),
            overall: bin(&|_| true),
            frames,
        }
    }

    /// One report over the instants of several runs of the same object (e.g. one scene's seeds):
    /// percentages, means and deviations over all their instants together, switches summed (a
    /// switch is a pair of consecutive instants of one run, never across runs). `None` when
    /// `reports` is empty or they differ in object, symmetry or scoring mode.
    pub fn pooled<'a>(reports: impl IntoIterator<Item = &'a Self>) -> Option<Self> {
        let mut reports = reports.into_iter();
        let first = reports.next()?;
        let mut frames = first.frames.clone();
        let mut outside_truth = first.outside_truth;
        for r in reports {
            if r.mode != first.mode
                || r.symmetry != first.symmetry
                || r.diameter_m != first.diameter_m
                || r.model_points != first.model_points
            {
                return None;
            }
            frames.extend_from_slice(&r.frames);
            outside_truth += r.outside_truth;
        }
        Some(Self::from_frames(
            first.mode,
            first.symmetry,
            first.diameter_m,
            first.model_points,
            outside_truth,
            frames,
        ))
    }
}

fn serialize_symmetry<S: serde::Serializer>(s: &Symmetry, ser: S) -> Result<S::Ok, S::Error> {
    ser.serialize_str(symmetry_name(*s))
}

/// `"cube"` or `"none"`.
pub fn symmetry_name(s: Symmetry) -> &'static str {
    match s {
        Symmetry::None => "none",
        Symmetry::Cube => "cube",
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn kd_tree_matches_brute_force() {
        let pos: Vec<[f32; 3]> = (0..300)
            .map(|i| {
                let f = i as f32;
                [(f * 0.37).sin(), (f * 0.11).cos(), (f * 0.73).sin() * 0.5]
            })
            .collect();
        let m = Model::from_mesh(&pos, &[]).unwrap();
        for k in 0..50 {
            let q = Vector3::new(k as f64 * 0.03 - 0.7, 0.2, -0.1 + k as f64 * 0.01);
            let brute = m
                .points()
                .iter()
                .map(|p| (p - q).norm())
                .fold(f64::INFINITY, f64::min);
            assert!((m.closest_distance(&q) - brute).abs() < 1e-12);
        }
    }

    #[test]
    fn slerp_takes_the_short_way_and_never_panics() {
        let a = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2);
        let b = UnitQuaternion::new_unchecked(
            -UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.6).into_inner(),
        );
        let m = slerp(&a, &b, 0.5);
        assert!((m.angle() - 0.4).abs() < 1e-12);
        let same = slerp(&a, &a, 0.3);
        assert!(same.angle_to(&a) < 1e-12);
    }
}
