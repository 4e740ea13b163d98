//! Bounded Levenberg–Marquardt refinement of a pose on the observation's distance transform.
//!
//! Two residual sets, each averaged, Huber-weighted, beyond the truncation ignored:
//! - model → observation: per model edge sample, the distance (pixels) from its projection to the
//!   nearest observed edge (the distance transform);
//! - observation → model: per observed edge pixel of the region that the rendered mask does not
//!   cover, the distance to the nearest visible silhouette segment. Edges inside the object (texture,
//!   stickers) are covered and ignored, so they cannot pull the silhouette inwards.
//!
//! With a [`RightView`] the right camera's model → observation residuals join the same system
//! (stereo refinement): the disparity constrains the depth, which one eye reads only from the
//! object's apparent size.
//!
//! The stereo gate ([`RightView::gate_px`]) weighs each eye's model sample by how well the other
//! eye matches the same model point: an edge that only one eye sees where the model puts it
//! (clutter at another depth, the look-alike outline of a wrong pose) then pulls little. An eye
//! that explains little of the model as a whole (occluded, say) gates nothing: its distances say
//! nothing about the other eye's matches. Whatever the strength, a sample that its own eye misses
//! but the other eye sees is hidden in its eye (see [`HIDDEN_OWN_PX`]): it pulls nothing.
//!
//! Update on the left, about the object's centre: `R ← exp(ω) R`, `t ← t + v` (camera frame), so
//! rotation and translation stay decoupled. Each iteration renders once; the iteration count is
//! capped by the caller.

use core::cell::Cell;

use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

use super::observation::Observation;
use crate::model::Mesh;
use crate::raster::{Camera, EdgeSample, Passes, Rasterizer, RenderTarget};

/// Huber threshold of the refinement residuals, pixels.
pub const HUBER_PX: f32 = 2.0;
/// Initial Levenberg–Marquardt damping (relative to the diagonal).
const LM_LAMBDA_INITIAL: f64 = 1e-3;
/// Steps smaller than this (radians / metres, max-norm) end the refinement.
const LM_MIN_STEP: f64 = 1e-7;
/// An eye whose mean residual at the refinement's start is at most this, pixels, gates the
/// other eye fully (see [`RightView::gate_px`]); between this and [`GATE_OFF_PX`], in proportion.
/// Gating every sample fully lost scene c 6–7 points ADD(S) on two A/B sets of eight sequences:
/// a board hides part of the cube in one eye, whose distances then discount the other eye's
/// good matches. With this rule scene c moved −0.3, −3.2, −2.7 and +5.2 points on four sets (56
/// sequences; −0.2 pooled), within its noise.
const GATE_FULL_PX: f64 = 1.0;
/// An eye whose mean residual at the refinement's start is at least this, pixels, gates nothing.
const GATE_OFF_PX: f64 = 2.5;

/// A sample whose own distance exceeds this, pixels, while the other eye's at the same model point
/// is below [`HIDDEN_OTHER_PX`], is hidden in its own eye: something nearer covers it there and
/// not in the other eye, a disparity apart. It costs what an unmatched sample costs, so the
/// occluder's edges near it cannot pull the fit into the part that stays visible. Measured in
/// scene c (two boards between camera and cube): ADD(S) +1.8 points pooled over 56 A/B sequences
/// and +4.7 on 32 new ones (seeds 601–632), Switch lower on all five sets; the objects of
/// scenes a and b −0.8, +0.1, +0.9 on three sets.
const HIDDEN_OWN_PX: f32 = 2.0;
/// See [`HIDDEN_OWN_PX`]: the other eye sees the sample within this, pixels.
const HIDDEN_OTHER_PX: f32 = 1.5;

/// How far [`GATE_FULL_PX`] … [`GATE_OFF_PX`] lets an eye with mean residual `px` gate the other:
/// 1 fully, 0 not at all.
fn gate_strength(px: f64) -> f32 {
    ((GATE_OFF_PX - px) / (GATE_OFF_PX - GATE_FULL_PX)).clamp(0.0, 1.0) as f32
}

/// The other eye's view of the model samples, for the stereo gate (see [`RightView::gate_px`]).
#[derive(Clone, Copy)]
struct Gate<'a> {
    /// The other eye's observation.
    other: &'a Observation,
    /// Added to a sample's camera point, metres: the same point in the other camera's frame.
    offset: Vector3<f32>,
    /// σ, pixels.
    sigma_px: f32,
    /// 0 (no discount, only [`HIDDEN_OWN_PX`]'s rule) … 1 (see [`gate_strength`]).
    strength: f32,
}

impl Gate<'_> {
    /// The weight of a sample at camera point `p` whose own distance is `own_px`: 0 when hidden
    /// in its eye ([`HIDDEN_OWN_PX`]), else 1 − s · (1 − 1 / (1 + (d / σ)²)), d being the other
    /// eye's distance there (truncated at `truncation_px`; the truncation where it reads
    /// nothing).
    fn weight(&self, camera: &Camera, p: Vector3<f32>, own_px: f32, truncation_px: f32) -> f32 {
        let q = p + self.offset;
        if q.z <= 0.0 {
            return 1.0;
        }
        let [u, v] = camera.project([q.x, q.y, q.z]);
        let d = self
            .other
            .sample_bilinear(u, v)
            .map_or(truncation_px, |(d, _)| d.min(truncation_px));
        if own_px > HIDDEN_OWN_PX && d < HIDDEN_OTHER_PX {
            return 0.0;
        }
        let x = d / self.sigma_px;
        1.0 - self.strength * (1.0 - 1.0 / (1.0 + x * x))
    }
}

/// Result of [`refine`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refined {
    /// The refined pose, object → camera.
    pub pose: Isometry3<f64>,
    /// Mean robust cost at that pose (Huber of the truncated distance), pixels².
    pub cost: f64,
    /// Mean truncated distance of its samples, pixels.
    pub mean_residual_px: f64,
    /// Iterations run (renders after the first).
    pub iterations: u32,
    /// The rasterizer and target still hold the render of `pose` (the last candidate was kept),
    /// made with the parameters' passes: a score of `pose` may skip rendering it again.
    pub rendered: bool,
}

/// What a refinement minimises and for how long.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineParams {
    /// Iteration cap (renders after the first).
    pub iterations: u32,
    /// Distances are capped at this, pixels.
    pub truncation_px: f32,
    /// Weight of crease samples relative to silhouette samples (0 = silhouettes only).
    pub crease_weight: f32,
    /// A crease sample's distance is the mean of the distances `±` this far along its normal,
    /// pixels (0 = at the sample). A crease is often seen as two parallel edges (a bevel, a dark
    /// band along it): the mean is lowest midway, where a single distance has a ridge.
    pub crease_spread_px: f32,
    /// The observation → model term ignores observed edges farther than this from the silhouette,
    /// pixels (capped at `truncation_px`). It only ever pulls the silhouette outwards (edges inside
    /// the mask are explained), so clutter near the object biases it: keep it short.
    pub obs_truncation_px: f32,
    /// Weight of the observation → model term relative to the model → observation term.
    pub obs_weight: f32,
    /// Run the second half of the iterations on sub-pixel edge positions (accuracy; one extra
    /// render at the switch). Off: all on the smooth distance transform (a cheap basin probe).
    pub subpixel_stage: bool,
    /// Render passes (fill is needed by the observation → model term).
    pub passes: Passes,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            iterations: 8,
            truncation_px: super::score::DEFAULT_TRUNCATION_PX,
            crease_weight: 1.0,
            crease_spread_px: super::score::DEFAULT_CREASE_SPREAD_PX,
            obs_truncation_px: super::score::DEFAULT_TRUNCATION_PX,
            obs_weight: 1.0,
            subpixel_stage: true,
            passes: Passes::SCORE,
        }
    }
}

#[derive(Clone, Copy)]
struct System {
    h: Matrix6<f64>,
    b: Vector6<f64>,
    cost: f64,
    mean_residual: f64,
    n: usize,
}

fn huber(r: f32, k: f32) -> f64 {
    let r = f64::from(r);
    let k = f64::from(k);
    if r <= k {
        0.5 * r * r
    } else {
        k * (r - 0.5 * k)
    }
}

/// Adds one residual `d` (pixels) with image-space gradient `g` at camera point `p = q + t`.
#[allow(clippy::too_many_arguments)]
fn accumulate(
    h: &mut Matrix6<f64>,
    b: &mut Vector6<f64>,
    camera: &Camera,
    q: Vector3<f32>,
    p: Vector3<f32>,
    g: [f32; 2],
    d: f32,
    scale: f64,
) {
    if p.z <= 0.0 {
        return;
    }
    let w = if d <= HUBER_PX { 1.0 } else { HUBER_PX / d };
    let iz = 1.0 / p.z;
    // d(residual)/d(p_cam) = g · ∂π/∂p.
    let jp = Vector3::new(
        g[0] * camera.fx * iz,
        g[1] * camera.fy * iz,
        -(g[0] * camera.fx * p.x + g[1] * camera.fy * p.y) * iz * iz,
    );
    let jw = q.cross(&jp);
    let j = Vector6::new(
        f64::from(jw.x),
        f64::from(jw.y),
        f64::from(jw.z),
        f64::from(jp.x),
        f64::from(jp.y),
        f64::from(jp.z),
    );
    let wf = f64::from(w) * scale;
    // The upper triangle only (`mirror_upper` completes it): the outer product is symmetric.
    for c in 0..6 {
        for r in 0..=c {
            h[(r, c)] += (j[r] * j[c]) * wf;
        }
    }
    *b += j * (wf * f64::from(d));
}

/// Copies the upper triangle of `h` into the lower one (see [`accumulate`]).
fn mirror_upper(h: &mut Matrix6<f64>) {
    for c in 0..6 {
        for r in c + 1..6 {
            h[(r, c)] = h[(c, r)];
        }
    }
}

/// The samples' total weight: 1 per silhouette sample, `crease_weight` per crease sample.
fn sample_weight_sum(raster: &Rasterizer, crease_weight: f64) -> f64 {
    raster
        .samples()
        .iter()
        .map(|s| if s.silhouette { 1.0 } else { crease_weight })
        .sum()
}

/// A model sample's distance in `obs` and its gradient (pixels): at the sample, or for a crease
/// with `spread` > 0 the mean of the two distances `±` the spread along its normal (see
/// [`RefineParams::crease_spread_px`]); sub-pixel or bilinear (`subpixel`). `None` off the
/// observation.
fn sample_distance(
    obs: &Observation,
    s: &EdgeSample,
    spread: f32,
    subpixel: bool,
) -> Option<(f32, [f32; 2])> {
    let at = |u: f32, v: f32| {
        if subpixel {
            obs.sample(u, v)
        } else {
            obs.sample_bilinear(u, v)
        }
    };
    let (u, v) = (s.uv[0], s.uv[1]);
    if s.silhouette || spread == 0.0 {
        return at(u, v);
    }
    let [nx, ny] = s.normal;
    let (d1, g1) = at(u + spread * nx, v + spread * ny)?;
    let (d2, g2) = at(u - spread * nx, v - spread * ny)?;
    Some((
        0.5 * (d1 + d2),
        [0.5 * (g1[0] + g2[0]), 0.5 * (g1[1] + g2[1])],
    ))
}

/// The mean truncated distance of the samples of the render `raster` holds, pixels (the
/// [`System::mean_residual`] of [`normal_equations`] without the rest of its work).
fn mean_residual(
    raster: &Rasterizer,
    obs: &Observation,
    params: &RefineParams,
    subpixel: bool,
) -> f64 {
    let truncation_px = params.truncation_px;
    let crease_weight = f64::from(params.crease_weight.max(0.0));
    let spread = params.crease_spread_px.max(0.0);
    let weight_sum = sample_weight_sum(raster, crease_weight);
    if weight_sum <= 0.0 {
        return f64::from(truncation_px);
    }
    let resid: f64 = raster
        .samples()
        .iter()
        .map(|s| {
            let w = if s.silhouette { 1.0 } else { crease_weight };
            let d = sample_distance(obs, s, spread, subpixel).map_or(truncation_px, |(d, _)| d);
            w * f64::from(d.min(truncation_px))
        })
        .sum();
    resid / weight_sum
}

/// The normal equations at `pose` from the render that `raster` and `target` hold of it; without
/// `linearise` only the cost and the mean residual (`h` and `b` stay zero), for a candidate that
/// is only compared.
#[allow(clippy::too_many_arguments)]
fn normal_equations(
    raster: &Rasterizer,
    target: &RenderTarget,
    camera: &Camera,
    obs: &Observation,
    obs_points: &[[i32; 2]],
    pose: &Isometry3<f64>,
    params: &RefineParams,
    subpixel: bool,
    gate: Option<Gate<'_>>,
    linearise: bool,
) -> System {
    let truncation_px = params.truncation_px;
    let r = pose.rotation.to_rotation_matrix().matrix().cast::<f32>();
    let t = pose.translation.vector.cast::<f32>();
    let mut h = Matrix6::<f64>::zeros();
    let mut b = Vector6::<f64>::zeros();
    let mut cost = 0.0;
    let mut resid = 0.0;
    let n = raster.samples().len();
    let crease_weight = f64::from(params.crease_weight.max(0.0));
    let spread = params.crease_spread_px.max(0.0);
    let weight_sum = sample_weight_sum(raster, crease_weight);
    let inv_n = if weight_sum > 0.0 {
        1.0 / weight_sum
    } else {
        0.0
    };
    for s in raster.samples() {
        let w = if s.silhouette { 1.0 } else { crease_weight };
        let q = r * Vector3::new(s.p_obj[0], s.p_obj[1], s.p_obj[2]);
        let p = q + t;
        let Some((d, g)) = sample_distance(obs, s, spread, subpixel) else {
            cost += w * huber(truncation_px, HUBER_PX);
            resid += w * f64::from(truncation_px);
            continue;
        };
        let dc = d.min(truncation_px);
        resid += w * f64::from(dc);
        if d >= truncation_px {
            cost += w * huber(truncation_px, HUBER_PX);
            continue;
        }
        // A gated-off match costs what no match costs: moving the other eye's edges away from
        // a sample must not make it cheaper.
        let gw = gate.map_or(1.0, |gt| f64::from(gt.weight(camera, p, d, truncation_px)));
        cost += w * (gw * huber(dc, HUBER_PX) + (1.0 - gw) * huber(truncation_px, HUBER_PX));
        // A hidden sample (weight 0) adds nothing to the system: its Jacobian is not built.
        if linearise && w * gw > 0.0 {
            accumulate(&mut h, &mut b, camera, q, p, g, d, w * gw * inv_n);
        }
    }
    let model_cost = if weight_sum <= 0.0 {
        huber(truncation_px, HUBER_PX)
    } else {
        cost * inv_n
    };
    // Observation → model, for observed edges the mask leaves unexplained.
    let mut obs_cost = 0.0;
    let obs_trunc = params.obs_truncation_px.min(truncation_px).max(0.0);
    let inv_m = f64::from(params.obs_weight.max(0.0)) / obs_points.len().max(1) as f64;
    let segs = raster.silhouette_segments();
    for &[x, y] in obs_points {
        if target.covered(x, y) {
            continue;
        }
        let (qx, qy) = (x as f32, y as f32);
        let mut best = (f32::INFINITY, 0usize, 0.0f32, [0.0f32; 2]);
        for (k, sg) in segs.iter().enumerate() {
            let a = sg.uv[0];
            let ([abx, aby], l2) = (sg.d, sg.len2);
            let u = if l2 > 0.0 {
                (((qx - a[0]) * abx + (qy - a[1]) * aby) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let cp = [a[0] + u * abx, a[1] + u * aby];
            let d2 = (cp[0] - qx) * (cp[0] - qx) + (cp[1] - qy) * (cp[1] - qy);
            if d2 < best.0 {
                best = (d2, k, u, cp);
            }
        }
        let d = libm::sqrtf(best.0);
        let dc = d.min(obs_trunc);
        obs_cost += huber(dc, HUBER_PX);
        if linearise && d < obs_trunc && d > 1e-3 {
            let sg = segs[best.1];
            let u = best.2;
            let po = [
                sg.obj[0][0] + u * (sg.obj[1][0] - sg.obj[0][0]),
                sg.obj[0][1] + u * (sg.obj[1][1] - sg.obj[0][1]),
                sg.obj[0][2] + u * (sg.obj[1][2] - sg.obj[0][2]),
            ];
            let q = r * Vector3::new(po[0], po[1], po[2]);
            let g = [(best.3[0] - qx) / d, (best.3[1] - qy) / d];
            accumulate(&mut h, &mut b, camera, q, q + t, g, d, inv_m);
        }
    }
    mirror_upper(&mut h);
    System {
        h,
        b,
        cost: model_cost + obs_cost * inv_m,
        mean_residual: if weight_sum <= 0.0 {
            f64::from(truncation_px)
        } else {
            resid * inv_n
        },
        n,
    }
}

/// The right eye's half of a joint (stereo) refinement: its residuals join the left eye's in one
/// system. The right camera is the left one translated by `baseline` (rectified pair), so the
/// same left-frame update `R ← exp(ω) R`, `t ← t + v` moves the object in both.
pub struct RightView<'a> {
    /// Rasterizer for the right camera's renders.
    pub raster: &'a mut Rasterizer,
    /// Target for the right camera's renders (its region follows the pose).
    pub target: &'a mut RenderTarget,
    /// The right eye's observation (distance transform only is enough).
    pub obs: &'a Observation,
    /// The right camera's centre in the left camera frame, metres.
    pub baseline: Vector3<f64>,
    /// Weight of the right eye's residuals relative to the left eye's.
    pub weight: f64,
    /// Side of the right render region, pixels.
    pub roi_px: u32,
    /// Scale σ of the stereo gate, pixels (0 = off; see the module docs): a sample's weight is
    /// 1 / (1 + (d / σ)²), d being the other eye's distance at the same model point, with the
    /// strength that the other eye's mean residual at the start allows (full at ≤
    /// [`GATE_FULL_PX`], none at ≥ [`GATE_OFF_PX`]). The strengths hold for the whole
    /// refinement, so that its costs stay comparable. Measured on the A/B sequences (σ = 2 px
    /// against off): objects of scenes a and b +0.7 / +1.0 points ADD(S) on two sets, Switch
    /// 152 → 140 and 135 → 107; scene c within its noise. The gate also hides a sample that its
    /// own eye misses and the other sees ([`HIDDEN_OWN_PX`]); 0 turns that off too.
    pub gate_px: f32,
}

/// The two eyes' normal equations at one pose: the left eye's and, with a [`RightView`], the right
/// eye's (already weighted), kept apart so that the left eye's can be rebuilt alone.
struct StereoSystem {
    left: System,
    right: Option<System>,
}

impl StereoSystem {
    /// The joint system: the right eye's residuals added to the left eye's.
    fn joint(&self) -> System {
        let l = &self.left;
        match &self.right {
            None => *l,
            Some(r) => System {
                h: l.h + r.h,
                b: l.b + r.b,
                cost: l.cost + r.cost,
                ..*l
            },
        }
    }
}

/// What the stereo gates of a refinement are made of (see [`RightView::gate_px`]).
#[derive(Clone, Copy)]
struct GateSource<'a> {
    left: &'a Observation,
    right: &'a Observation,
    /// The right camera's centre in the left camera frame, metres.
    baseline: Vector3<f32>,
    sigma_px: f32,
}

impl<'a> GateSource<'a> {
    /// The gates of the left and the right eye's samples, with `strength` (see
    /// [`gate_strength`]): the left eye's samples are gated by the right eye's observation and
    /// the other way round. A zero strength still hides ([`HIDDEN_OWN_PX`]).
    fn gates(&self, strength: [f32; 2]) -> [Gate<'a>; 2] {
        let gate = |other, offset, strength| Gate {
            other,
            offset,
            sigma_px: self.sigma_px,
            strength,
        };
        [
            gate(self.right, -self.baseline, strength[0]),
            gate(self.left, self.baseline, strength[1]),
        ]
    }
}

/// Renders at `pose` and builds the normal equations: the left eye's, and the right eye's model →
/// observation residuals when given, gated by `gates` (left, right). Unset `gates` are made from
/// `source` with the strengths this render's residuals allow: the refinement's start (see
/// [`RightView::gate_px`]). Without `linearise`, the costs only (see [`normal_equations`]).
#[allow(clippy::too_many_arguments)]
fn linearise_stereo<'a>(
    raster: &mut Rasterizer,
    target: &mut RenderTarget,
    mesh: &Mesh,
    camera: &Camera,
    obs: &Observation,
    obs_points: &[[i32; 2]],
    pose: &Isometry3<f64>,
    params: &RefineParams,
    subpixel: bool,
    right: &mut Option<RightView<'_>>,
    source: Option<GateSource<'a>>,
    gates: &Cell<Option<[Option<Gate<'a>>; 2]>>,
    linearise: bool,
) -> StereoSystem {
    raster.render(mesh, pose, camera, target, params.passes);
    let mut right_pose = None;
    if let Some(rv) = right.as_mut() {
        let t_r = pose.translation.vector - rv.baseline;
        if t_r.z > 0.0
            && rv
                .target
                .set_roi(camera.region_around(&t_r, rv.roi_px))
                .is_ok()
        {
            let pose_r = Isometry3::from_parts(Translation3::from(t_r), pose.rotation);
            rv.raster
                .render(mesh, &pose_r, camera, rv.target, params.passes);
            right_pose = Some(pose_r);
        }
    }
    let [gate_left, gate_right] = gates.get().unwrap_or_else(|| {
        let g = match (right.as_ref(), right_pose, source) {
            (Some(rv), Some(_), Some(source)) => source
                .gates([
                    gate_strength(mean_residual(rv.raster, rv.obs, params, false)),
                    gate_strength(mean_residual(raster, obs, params, subpixel)),
                ])
                .map(Some),
            _ => [None, None],
        };
        gates.set(Some(g));
        g
    });
    let left = normal_equations(
        raster, target, camera, obs, obs_points, pose, params, subpixel, gate_left, linearise,
    );
    let mut sys = StereoSystem { left, right: None };
    if let (Some(rv), Some(pose_r)) = (right.as_mut(), right_pose) {
        let r = normal_equations(
            rv.raster,
            rv.target,
            camera,
            rv.obs,
            &[],
            &pose_r,
            params,
            false,
            gate_right,
            linearise,
        );
        sys.right = Some(System {
            h: r.h * rv.weight,
            b: r.b * rv.weight,
            cost: r.cost * rv.weight,
            ..r
        });
    }
    sys
}

fn apply(pose: &Isometry3<f64>, delta: &Vector6<f64>) -> Isometry3<f64> {
    let w = Vector3::new(delta[0], delta[1], delta[2]);
    let v = Vector3::new(delta[3], delta[4], delta[5]);
    let rot = UnitQuaternion::from_scaled_axis(w) * pose.rotation;
    Isometry3::from_parts(Translation3::from(pose.translation.vector + v), rot)
}

/// A second rasterizer and render target for a refinement's candidates, made as the first ones
/// (same mesh, sample budget and spacing; same scale and capacity). A rejected candidate then
/// leaves the render of the current pose in place: the switch to sub-pixel edges and the
/// caller's score of the result need no second render of it (an accepted one is swapped in).
pub struct Spare<'a> {
    /// Rasterizer for the candidates' renders.
    pub raster: &'a mut Rasterizer,
    /// Target for the candidates' renders (its region is set to the first target's).
    pub target: &'a mut RenderTarget,
}

/// Refines `pose` (object → camera) for at most `params.iterations` Levenberg–Marquardt steps.
/// `obs_points` are observed edge pixels of the target's region (image pixels, see
/// [`super::score::collect_edge_points`]); `right` adds the right camera's residuals (see
/// [`RightView`]; `None`: the left eye only); `spare` renders the candidates (see [`Spare`];
/// `None`: into `raster` and `target`). The result is the same either way.
#[allow(clippy::too_many_arguments)]
pub fn refine(
    raster: &mut Rasterizer,
    target: &mut RenderTarget,
    mesh: &Mesh,
    camera: &Camera,
    obs: &Observation,
    obs_points: &[[i32; 2]],
    pose: Isometry3<f64>,
    params: &RefineParams,
    mut right: Option<RightView<'_>>,
    mut spare: Option<Spare<'_>>,
) -> Refined {
    if spare
        .as_mut()
        .is_some_and(|sp| sp.target.set_roi(target.roi()).is_err())
    {
        spare = None;
    }
    let iterations = params.iterations;
    let mut pose = pose;
    let gate_source = right
        .as_ref()
        .filter(|rv| rv.gate_px > 0.0)
        .map(|rv| GateSource {
            left: obs,
            right: rv.obs,
            baseline: rv.baseline.cast::<f32>(),
            sigma_px: rv.gate_px,
        });
    // Made at the start, from its residuals (see `RightView::gate_px`).
    let gates = Cell::new(None);
    // Everything but the pose and the stage is the same for every render of this refinement.
    let mut lin = |raster: &mut Rasterizer,
                   target: &mut RenderTarget,
                   p: &Isometry3<f64>,
                   subpixel: bool,
                   linearise: bool| {
        linearise_stereo(
            raster,
            target,
            mesh,
            camera,
            obs,
            obs_points,
            p,
            params,
            subpixel,
            &mut right,
            gate_source,
            &gates,
            linearise,
        )
    };
    let mut cur = lin(raster, target, &pose, false, true);
    let mut lambda = LM_LAMBDA_INITIAL;
    let mut done = 0;
    let mut rendered = true;
    // The first half of the iterations on the smooth, pixel-accurate distance transform (wider
    // basin); the rest on sub-pixel edge positions (accuracy). Costs are compared within a stage.
    let switch_at = if params.subpixel_stage {
        iterations.div_ceil(2)
    } else {
        u32::MAX
    };
    for it in 0..iterations {
        if it == switch_at {
            if rendered {
                // The rasterizers still hold `pose`: only the left eye's residuals change (the
                // right eye's are never sub-pixel), and they are rebuilt without rendering.
                let gate_left = gates.get().and_then(|[left, _]| left);
                cur.left = normal_equations(
                    raster, target, camera, obs, obs_points, &pose, params, true, gate_left, true,
                );
            } else {
                cur = lin(raster, target, &pose, true, true);
                rendered = true;
            }
            lambda = LM_LAMBDA_INITIAL;
        }
        let sys = cur.joint();
        if sys.n < 6 {
            break;
        }
        done += 1;
        let mut a = sys.h;
        let ridge = 1e-12 * (sys.h.trace() + 1.0);
        for k in 0..6 {
            a[(k, k)] += lambda * sys.h[(k, k)] + ridge;
        }
        let Some(chol) = a.cholesky() else {
            lambda *= 10.0;
            continue;
        };
        let delta = -chol.solve(&sys.b);
        if !delta.iter().all(|x| x.is_finite()) {
            break;
        }
        let cand_pose = apply(&pose, &delta);
        let stage = it >= switch_at;
        // The last candidate is only compared: its normal equations would never be solved.
        let last = it + 1 == iterations || delta.amax() < LM_MIN_STEP;
        let cand = match spare.as_mut() {
            Some(sp) => lin(sp.raster, sp.target, &cand_pose, stage, !last),
            None => lin(raster, target, &cand_pose, stage, !last),
        };
        let kept = cand.joint().cost < sys.cost;
        rendered = kept || spare.is_some();
        if kept {
            if let Some(sp) = spare.as_mut() {
                core::mem::swap(raster, sp.raster);
                core::mem::swap(target, sp.target);
            }
            pose = cand_pose;
            cur = cand;
            lambda = (lambda * 0.25).max(1e-7);
        } else {
            lambda *= 8.0;
        }
        if last {
            break;
        }
    }
    let cur = cur.joint();
    Refined {
        pose,
        cost: cur.cost,
        mean_residual_px: cur.mean_residual,
        iterations: done,
        rendered,
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn a_candidate_only_compared_costs_what_a_linearised_one_costs() {
        use crate::rpf::test::{aimed_rpf, synthetic_observation, true_pose};
        let mesh = Mesh::cube(0.057);
        let truth = true_pose();
        let obs = synthetic_observation(&mesh, &truth);
        // Off the truth, so that both terms have residuals: model → observation and the
        // observed edges the mask leaves unexplained.
        let pose = Isometry3::from_parts(
            Translation3::from(truth.translation.vector + Vector3::new(0.004, -0.003, 0.01)),
            UnitQuaternion::from_euler_angles(0.05, 0.0, -0.04) * truth.rotation,
        );
        let mut rpf = aimed_rpf(&mesh, &obs, &pose.translation.vector);
        rpf.raster
            .render(&mesh, &pose, &rpf.camera, &mut rpf.target, Passes::SCORE);
        let params = RefineParams::default();
        for subpixel in [false, true] {
            let system = |linearise| {
                normal_equations(
                    &rpf.raster,
                    &rpf.target,
                    &rpf.camera,
                    &obs,
                    &rpf.obs_points,
                    &pose,
                    &params,
                    subpixel,
                    None,
                    linearise,
                )
            };
            let (full, only) = (system(true), system(false));
            assert!(full.mean_residual > 0.3 && full.h.norm() > 0.0);
            let bits = |s: &System| (s.cost.to_bits(), s.mean_residual.to_bits(), s.n);
            assert_eq!(bits(&only), bits(&full), "subpixel {subpixel}");
            assert!(only.h.iter().chain(only.b.iter()).all(|&x| x == 0.0));
        }
    }

    #[test]
    fn an_eye_gates_fully_when_it_fits_and_not_at_all_when_it_sees_nothing() {
        assert_eq!(gate_strength(0.3), 1.0);
        assert_eq!(gate_strength(GATE_FULL_PX), 1.0);
        assert!((gate_strength(0.5 * (GATE_FULL_PX + GATE_OFF_PX)) - 0.5).abs() < 1e-6);
        assert_eq!(gate_strength(GATE_OFF_PX), 0.0);
        assert_eq!(gate_strength(8.0), 0.0);
    }

    #[test]
    fn a_gate_weighs_a_match_by_the_other_eyes_distance_at_the_same_point() {
        let calib = posestreamer_sim::DEFAULT_CALIB;
        let (w, h) = (calib.width, calib.height);
        // The other eye sees one vertical edge, at column 100.
        let mut edges = alloc::vec![0u8; (w * h) as usize];
        for y in 0..h as usize {
            edges[y * w as usize + 100] = 1;
        }
        let mut other = Observation::new(w, h);
        other.set_from_edges(&edges, w, h).unwrap();
        let camera = Camera::from_calib(&calib);
        let z = 0.5f32;
        // The camera point that projects to column `u`, row 130, with the other eye 0.1 m
        // aside: the offset moves it there.
        let offset = Vector3::new(-0.1f32, 0.0, 0.0);
        let at = |u: f32| {
            let x = (u - calib.cx as f32) * z / calib.fx as f32;
            let y = (130.0 - calib.cy as f32) * z / calib.fy as f32;
            Vector3::new(x, y, z) - offset
        };
        let gate = |strength| Gate {
            other: &other,
            offset,
            sigma_px: 2.0,
            strength,
        };
        // This eye matched the sample (own distance 0) unless said otherwise.
        let weighs_missed = |u: f32, strength: f32, own: f32, want: f32| {
            let w = gate(strength).weight(&camera, at(u), own, 8.0);
            assert!(
                (w - want).abs() < 1e-3,
                "column {u}, strength {strength}, own {own}: {w}, want {want}"
            );
        };
        let weighs = |u: f32, strength: f32, want: f32| weighs_missed(u, strength, 0.0, want);
        weighs(100.0, 1.0, 1.0);
        // 4 px from the other eye's edge: 1 / (1 + (4 / 2)²).
        weighs(104.0, 1.0, 0.2);
        // Beyond the truncation: as unmatched as it gets.
        weighs(150.0, 1.0, 1.0 / 17.0);
        // Half strength: half the discount; none: no gate.
        weighs(104.0, 0.5, 0.6);
        assert_eq!(gate(0.0).weight(&camera, at(150.0), 0.0, 8.0), 1.0);
        // Missed by its own eye (3 px) where the other eye sees it: hidden, at any strength.
        weighs_missed(100.0, 1.0, 3.0, 0.0);
        weighs_missed(101.0, 0.0, 3.0, 0.0);
        // Not hidden: the other eye does not see it either (4 px), or its own eye is close (1 px).
        weighs_missed(104.0, 1.0, 3.0, 0.2);
        weighs_missed(100.0, 0.0, 1.0, 1.0);
    }
}
