//! The Ray Pose Filter (paper §III-C): depth hypotheses along the camera ray through the object's
//! centre, each rendered with the pivot rotation and scored against the observation; the best one is
//! refined.
//!
//! One [`Rpf::step`]:
//! 1. project the centre `C` (left camera frame, metres) to `(u, v)` with depth `d`;
//! 2. draw `N` offsets `x_j ∈ [−1, 1]` from the configured distribution and form `d̂_j = d + β·x_j`
//!    (β = the model's diameter), `Ĉ_j = d̂_j · K⁻¹ [u, v, 1]ᵀ = C · d̂_j / d`;
//! 3. render each `(R̂, Ĉ_j)` into a `roi_px`² region around `(u, v)` and score it ([`Scorer`]);
//! 4. confidence = softmax of the best score (temperature `softmax_temperature_px`), top-1;
//! 5. refine ΔC and ΔR of the top-1 by at most `refine_iterations` Levenberg–Marquardt steps on the
//!    observation's distance transform;
//! 6. multi-start, only when that refinement's mean residual exceeds `multistart_residual_px`
//!    (and then on the first and every `multistart_every_k`-th such step):
//!    `multistart_starts` rotations of the refined pose by `multistart_deg` about axes perpendicular
//!    to the viewing ray (evenly spaced around it), each refined `multistart_iterations`; the best
//!    start, if it beats the first refinement by more than `multistart_margin_px`, is refined
//!    `refine_iterations` more and wins when it still scores higher. Out-of-plane rotation errors
//!    are what an edge fit sees worst: a crease can settle on a parallel texture line (the Rubik's
//!    cube's sticker rows) and the silhouette barely changes.
//!
//! Rule for the multi-start, measured on the simulator (scenes a and b, frames 0–8, 120 random
//! 3°/10° perturbations): on RGB-frame edges, refinements that found the right basin ended at mean
//! residuals of 0.39–0.61 px and wrong minima at 0.66–0.85 px, hence the 0.6 px default; event
//! windows sit at 2–4 px, so the multi-start runs on every event step (4 × 3 + 8 more LM
//! iterations at most). Set `multistart_every_k` to 2 or more, or `multistart_starts` to 0, where
//! that cost matters more than the recovery. Four starts, not six: the starts are most of a
//! tracking step's work (six: 70 % of its refinement iterations on scene a). Over 67 simulated
//! sequences, ADD(S) of the cube, L-block and wedge in scenes a and b measured 92.9 % with six
//! and 93.1 % with four; scene c 66.6 and 65.3 % (67.6 % with four and the tracker's hold of
//! windows that barely light the object).
//!
//! [`Rpf::step_stereo`] adds the right camera's observation to every refinement of 5–6 (residuals of
//! both eyes in one system, see [`refine::RightView`]): the hypotheses and scores stay the left
//! eye's, the Levenberg–Marquardt steps see both.
//!
//! All buffers are sized in [`Rpf::new`]; a step allocates nothing and its work is bounded by the
//! configuration (hypotheses, region size, edge samples, iterations).

pub mod observation;
pub mod refine;
pub mod score;
pub mod stereo_depth;

use alloc::vec::Vec;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use posestreamer_hal::StereoCalib;

use crate::model::Mesh;
use crate::raster::{Camera, Passes, Rasterizer, RenderTarget};
use crate::rng::Rng;
pub use observation::{
    EdgeExtent, IsolatedEdges, LookBack, Observation, ObservationError, RecentPixels,
};
pub use score::{ChamferScorer, RenderView, Scorer};
pub use stereo_depth::{DepthFix, StereoDepth, StereoDepthConfig};

/// How the depth offsets `x ∈ [−1, 1]` of the hypotheses are drawn (`[tracker] rpf_distribution`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Distribution {
    /// Uniform on [−1, 1] (the paper's).
    #[default]
    Uniform,
    /// Normal, σ = [`GAUSSIAN_SIGMA`], truncated to [−1, 1] by redrawing.
    Gaussian,
    /// Laplace, scale [`LAPLACE_SCALE`], truncated to [−1, 1] by redrawing.
    Laplace,
    /// `2·Beta(BETA_SHAPE, BETA_SHAPE) − 1`.
    Beta,
    /// One uniform draw in each of N equal strata of [−1, 1].
    Stratified,
}

/// σ of the gaussian offsets (in units of β).
pub const GAUSSIAN_SIGMA: f64 = 0.5;
/// Scale of the laplace offsets (in units of β).
pub const LAPLACE_SCALE: f64 = 0.3;
/// Both shape parameters of the beta offsets.
pub const BETA_SHAPE: f64 = 2.0;
/// Redraws of a truncated distribution before falling back to 0.
const MAX_REDRAWS: usize = 16;
/// Default distance cap of the refinement, pixels (see [`RpfConfig::refine_truncation_px`]).
///
/// Why shorter than the score's 8 px: an edge 6–8 px from a model edge sample is more often
/// another thing's than the object's own. On scene c, a board passing in front hides part of the
/// cube and its long edges cross the cube's outline; the outline samples behind it reached those
/// edges and pulled the cube smaller, too far in depth (12 % of scene c's tracked poses were more
/// than 3 cm too far). Measured against 8 px, ADD(S) on the A/B sets (3 s each): cube, L-block
/// and wedge in scenes a and b +0.14, +1.00 and +1.53 points (sets of 40, 40 and 24 sequences),
/// the 60° pendulum (8) +0.14; scene c +2.64, +2.64, +3.10 and −2.78 (sets of 8, 8, 24 and 16).
/// 5 px: +0.08 / +0.61 and scene c +4.03 / −0.55 / +1.76 (first three sets); 4 px: 0.00 / +1.38
/// and −1.53 / −0.14 / +1.11. Challengers refined at 8 px (a turned start lies farther from its
/// basin) lost most of the gain: scene c −1.67 / −1.53 / −0.28 against 8 px everywhere.
pub const DEFAULT_REFINE_TRUNCATION_PX: f32 = 6.0;
/// Default reach of the refinement's observation → model term, pixels (see
/// [`refine::RefineParams::obs_truncation_px`]). Measured: 4 px halves the along-ray bias of scene b
/// (2.5 → 1.6 mm) but not scene a's (4.0 → 4.6–5.1 mm, depending on the other settings), so the
/// full truncation stays: the refinement caps it at its own, [`DEFAULT_REFINE_TRUNCATION_PX`].
pub const DEFAULT_OBS_TRUNCATION_PX: f32 = 8.0;
/// Most hypotheses a filter can be configured with.
pub const MAX_HYPOTHESES: usize = 1024;

/// Configuration of the filter (the `[tracker] rpf_*` keys; others have defaults here).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RpfConfig {
    /// Depth hypotheses per step (`rpf_hypotheses`, 1..=[`MAX_HYPOTHESES`]). 64 by default, as the
    /// paper draws; the tracker draws fewer
    /// ([`crate::pipeline::TRACKING_RAY_HYPOTHESES`]).
    pub hypotheses: usize,
    /// Offset distribution (`rpf_distribution`).
    pub distribution: Distribution,
    /// Side of the render region, pixels (`rpf_roi_px`).
    pub roi_px: u32,
    /// Refinement iteration cap (`rpf_refine_iterations`).
    pub refine_iterations: u32,
    /// Seed of the hypothesis sampler (`seed`).
    pub seed: u64,
    /// Also score the unperturbed depth `d` as hypothesis 0 (not in the paper; default on).
    pub include_prior: bool,
    /// β as a multiple of the model's diameter (the paper: 1).
    pub beta_scale: f64,
    /// Chamfer truncation of the score, pixels.
    pub truncation_px: f32,
    /// The refinement's distance cap, pixels: its residuals and the observation → model term's
    /// reach are capped at this, and so is the mean residual it reports (which the tracker's
    /// loss and ray-search tests read). See [`DEFAULT_REFINE_TRUNCATION_PX`].
    pub refine_truncation_px: f32,
    /// Softmax temperature of the confidence, in score units (pixels).
    pub softmax_temperature_px: f32,
    /// Most edge samples per render.
    pub max_edge_samples: usize,
    /// Spacing of edge samples along projected edges, pixels.
    pub sample_spacing_px: f32,
    /// First step of the coordinate-descent search of ΔR around the pivot before the refinement,
    /// degrees (halved at each level; 0 disables).
    pub rotation_search_deg: f64,
    /// Levels of that search (each scores 6 rotations: ± about the camera's x, y, z).
    pub rotation_search_levels: u32,
    /// Image pixels per pixel of the hypotheses' mask / z-buffer (1 = full resolution; 2 is about
    /// four times cheaper and is what the region term and occlusion tests need).
    pub mask_scale: u32,
    /// Weight of crease samples relative to silhouette samples in the score (see
    /// [`ChamferScorer::crease_weight`]).
    pub crease_weight: f32,
    /// Weight of crease samples relative to silhouette samples in the refinement.
    pub refine_crease_weight: f32,
    /// Crease samples are matched at the mean distance `±` this along their normal, in the score
    /// and the refinement, pixels (see [`refine::RefineParams::crease_spread_px`]; 0 = off).
    pub crease_spread_px: f32,
    /// Observed edges farther than this from the silhouette are ignored by the refinement's
    /// observation → model term, pixels (see [`refine::RefineParams::obs_truncation_px`]).
    pub obs_truncation_px: f32,
    /// Weight of the refinement's observation → model term.
    pub obs_weight: f32,
    /// Rotation offset of the extra refinement starts, degrees (0 disables the multi-start): after
    /// the first refinement, starts rotated by this about axes perpendicular to the viewing ray,
    /// evenly spaced around it, are each refined `multistart_iterations` and the best score wins. Out-of-plane rotation errors are
    /// what the edge fit cannot see well: a crease can settle on a parallel texture line.
    pub multistart_deg: f64,
    /// Extra starts (at most 8), about axes evenly spaced around the ray.
    pub multistart_starts: u32,
    /// Refinement iterations of each extra start (the winner then gets `refine_iterations` more).
    pub multistart_iterations: u32,
    /// A start replaces the first refinement only when its score is higher by more than this
    /// (score units, pixels): near-ties are noise, not a better basin.
    pub multistart_margin_px: f32,
    /// The multi-start runs only when the first refinement's mean residual exceeds this, pixels
    /// (0 = always).
    pub multistart_residual_px: f64,
    /// Of the steps whose refinement qualifies for the multi-start (residual above
    /// `multistart_residual_px`), it runs on the first and every k-th after it (1 = on all of
    /// them, 0 = never): a board short of time can trade some accuracy for about an eighth of a
    /// tracking step. Measured with 2 against 1 on the A/B sequences: ADD(S)@0.1d of the cube,
    /// L-block and wedge in scenes a and b 94.96 -> 94.25 % (76 sequences; Switch 119 -> 114),
    /// scene c 70.12 -> 69.41 % (80; Switch 1241 -> 1281); `Tracker::step` 13.2 % fewer
    /// instructions (scene a seed 1).
    pub multistart_every_k: u32,
    /// Weight of the right camera's residuals in the refinements of [`Rpf::step_stereo`] and
    /// [`Rpf::challenge_stereo`], relative to the left camera's (0 = the left eye only). The two
    /// eyes see an occluder in front of the object, and the object's near-symmetric outlines, from
    /// 0.1 m apart, and the right eye's disparity pins the depth that the left eye only reads from
    /// the object's apparent size.
    pub stereo_weight: f64,
    /// Spacing of the right camera's edge samples, pixels, and the scale of its render mask (image
    /// pixels per mask pixel): coarser than the left's (2 px, 2), which costs less and, measured
    /// on 31 simulated sequences, lost nothing (the right eye only refines, it does not score).
    pub stereo_sample_spacing_px: f32,
    /// See [`RpfConfig::stereo_sample_spacing_px`].
    pub stereo_mask_scale: u32,
    /// Scale σ of the stereo gate, pixels (0 = off; see [`refine::RightView::gate_px`]): in a
    /// stereo refinement an eye's match counts with weight 1 / (1 + (d / σ)²), d being the other
    /// eye's distance at the same model point, so that an edge only one eye sees at that depth
    /// (clutter, a wrong pose's look-alike) pulls little, and a match one eye misses where the
    /// other sees it (hidden in that eye by something nearer) pulls nothing.
    pub stereo_gate_px: f32,
}

impl Default for RpfConfig {
    fn default() -> Self {
        Self {
            hypotheses: 64,
            distribution: Distribution::Uniform,
            roi_px: 96,
            refine_iterations: 8,
            seed: 7,
            include_prior: true,
            beta_scale: 1.0,
            truncation_px: score::DEFAULT_TRUNCATION_PX,
            refine_truncation_px: DEFAULT_REFINE_TRUNCATION_PX,
            softmax_temperature_px: 0.5,
            max_edge_samples: 256,
            sample_spacing_px: 2.0,
            mask_scale: 2,
            rotation_search_deg: 8.0,
            rotation_search_levels: 3,
            crease_weight: score::DEFAULT_CREASE_WEIGHT,
            refine_crease_weight: 1.0,
            crease_spread_px: score::DEFAULT_CREASE_SPREAD_PX,
            obs_truncation_px: DEFAULT_OBS_TRUNCATION_PX,
            obs_weight: 1.0,
            multistart_deg: 10.0,
            multistart_starts: 4,
            multistart_iterations: 3,
            multistart_residual_px: 0.6,
            multistart_every_k: 1,
            multistart_margin_px: 0.1,
            stereo_weight: 1.0,
            stereo_sample_spacing_px: 4.0,
            stereo_mask_scale: 4,
            stereo_gate_px: 2.0,
        }
    }
}

/// Outcome of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RpfResult {
    /// Refined pose, object → left camera (`p_cam = R · p_obj + t`, metres).
    pub pose: Isometry3<f64>,
    /// Softmax weight of the best hypothesis among all, 0..=1.
    pub confidence: f64,
    /// Scorer's score of the refined pose (higher is better; the analytic scorer's unit is pixels).
    pub score: f64,
    /// Score of the best hypothesis before refinement.
    pub hypothesis_score: f64,
    /// Depth of the best hypothesis, metres.
    pub hypothesis_depth_m: f64,
    /// Index of the best hypothesis.
    pub best_index: usize,
    /// Refinement iterations run.
    pub refine_iterations: u32,
    /// Mean truncated chamfer distance at the refined pose, pixels.
    pub mean_residual_px: f64,
    /// False when the centre could not be used (behind the camera, not finite): `pose` is then the
    /// input (`pivot`, `centre`) unchanged and `confidence` 0.
    pub valid: bool,
}

/// The Ray Pose Filter, sized for one model, calibration and configuration.
pub struct Rpf<S: Scorer = ChamferScorer> {
    config: RpfConfig,
    camera: Camera,
    mesh: Mesh,
    raster: Rasterizer,
    target: RenderTarget,
    scorer: S,
    rng: Rng,
    offsets: Vec<f64>,
    scores: Vec<f32>,
    /// Steps whose refinement qualified for the multi-start so far (see
    /// [`RpfConfig::multistart_every_k`]).
    multistart_qualified: u64,
    obs_points: Vec<[i32; 2]>,
    /// The right camera's renders of a stereo refinement, and its centre in the left frame.
    right_raster: Rasterizer,
    right_target: RenderTarget,
    baseline: Vector3<f64>,
    /// The refinements' candidate renders (see [`refine::Spare`]), made as `raster` and `target`.
    spare_raster: Rasterizer,
    spare_target: RenderTarget,
}

impl Rpf<ChamferScorer> {
    /// A filter with the analytic scorer (truncation from the config).
    pub fn new(config: RpfConfig, calib: StereoCalib, mesh: &Mesh) -> Self {
        let mut scorer = ChamferScorer::new(config.truncation_px);
        scorer.scale = config.mask_scale.max(1);
        scorer.crease_weight = config.crease_weight;
        scorer.crease_spread_px = config.crease_spread_px;
        Self::with_scorer(config, calib, mesh, scorer)
    }
}

impl<S: Scorer> Rpf<S> {
    /// A filter with a custom scorer. `config.hypotheses` is clamped to 1..=[`MAX_HYPOTHESES`].
    pub fn with_scorer(config: RpfConfig, calib: StereoCalib, mesh: &Mesh, scorer: S) -> Self {
        let mut config = config;
        config.hypotheses = config.hypotheses.clamp(1, MAX_HYPOTHESES);
        config.roi_px = config.roi_px.max(1);
        // The left eye's rasterizer and target, twice: one holds the current pose's render, the
        // other a refinement's candidate (see `refine::Spare`).
        let left_raster = || {
            let mut r = Rasterizer::new(mesh, config.max_edge_samples.max(1));
            r.sample_spacing_px = config.sample_spacing_px;
            r
        };
        let left_target =
            || RenderTarget::with_scale(config.roi_px, config.roi_px, config.mask_scale);
        // Built, not cloned: a clone would drop the sample buffers' reserved capacity.
        let mut right_raster = Rasterizer::new(mesh, config.max_edge_samples.max(1));
        right_raster.sample_spacing_px = config.stereo_sample_spacing_px;
        Self {
            config,
            camera: Camera::from_calib(&calib),
            mesh: mesh.clone(),
            raster: left_raster(),
            target: left_target(),
            scorer,
            rng: Rng::new(config.seed),
            offsets: alloc::vec![0.0; config.hypotheses],
            scores: alloc::vec![0.0; config.hypotheses],
            multistart_qualified: 0,
            obs_points: Vec::with_capacity(score::MAX_REGION_POINTS),
            right_raster,
            right_target: RenderTarget::with_scale(
                config.roi_px,
                config.roi_px,
                config.stereo_mask_scale.max(1),
            ),
            baseline: Vector3::new(calib.baseline_m, 0.0, 0.0),
            spare_raster: left_raster(),
            spare_target: left_target(),
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &RpfConfig {
        &self.config
    }

    /// The model.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// The scorer.
    pub fn scorer_mut(&mut self) -> &mut S {
        &mut self.scorer
    }

    /// The scores of the last step's hypotheses, in hypothesis order.
    pub fn last_scores(&self) -> &[f32] {
        &self.scores
    }

    /// The depth offsets (units of β) of the last step's hypotheses.
    pub fn last_offsets(&self) -> &[f64] {
        &self.offsets
    }

    fn draw_offsets(&mut self) {
        let n = self.offsets.len();
        for j in 0..n {
            let x = match self.config.distribution {
                Distribution::Uniform => self.rng.uniform_range(-1.0, 1.0),
                Distribution::Stratified => {
                    -1.0 + (2.0 * (j as f64 + self.rng.uniform())) / n as f64
                }
                Distribution::Beta => 2.0 * self.rng.beta(BETA_SHAPE, BETA_SHAPE) - 1.0,
                Distribution::Gaussian | Distribution::Laplace => {
                    let mut x = 0.0;
                    for _ in 0..MAX_REDRAWS {
                        let c = if self.config.distribution == Distribution::Gaussian {
                            GAUSSIAN_SIGMA * self.rng.gaussian()
                        } else {
                            self.rng.laplace(LAPLACE_SCALE)
                        };
                        if (-1.0..=1.0).contains(&c) {
                            x = c;
                            break;
                        }
                    }
                    x
                }
            };
            self.offsets[j] = x;
        }
        if self.config.include_prior {
            self.offsets[0] = 0.0;
        }
    }

    /// Whether the multi-start runs after a first refinement with mean residual `residual_px`:
    /// it is configured, the refinement qualifies, and this is the first or a
    /// `multistart_every_k`-th qualifying one (counted here).
    fn multistart_due(&mut self, residual_px: f64) -> bool {
        let ms = &self.config;
        let qualifies = ms.multistart_deg > 0.0
            && ms.multistart_starts > 0
            && ms.multistart_iterations > 0
            && ms.multistart_every_k > 0
            && residual_px > ms.multistart_residual_px;
        if !qualifies {
            return false;
        }
        let due = self.multistart_qualified % u64::from(ms.multistart_every_k) == 0;
        self.multistart_qualified += 1;
        due
    }

    /// Renders `pose` into the region and scores it.
    fn score_pose(&mut self, obs: &Observation, pose: &Isometry3<f64>) -> f32 {
        score::render_and_score(
            &mut self.raster,
            &mut self.target,
            &self.mesh,
            &self.camera,
            &mut self.scorer,
            obs,
            pose,
        )
    }

    /// The score of a refinement's pose, re-rendered only when the refinement's last render was
    /// of another pose.
    fn score_refined(&mut self, obs: &Observation, refined: &refine::Refined) -> f32 {
        if refined.rendered {
            score::score_rendered(&self.raster, &self.target, &mut self.scorer, obs)
        } else {
            self.score_pose(obs, &refined.pose)
        }
    }

    /// `result` challenged by the object turned by `turn` (object frame): the turned pose refined
    /// in the region of the last [`Rpf::step`], which must have been on `obs`, whatever it scores:
    /// the caller judges it against `result`.
    pub fn challenge(
        &mut self,
        obs: &Observation,
        result: &RpfResult,
        turn: &UnitQuaternion<f64>,
    ) -> RpfResult {
        self.challenge_stereo(obs, None, result, turn)
    }

    /// [`Rpf::challenge`] with the right camera's observation joining the refinement, as in
    /// [`Rpf::step_stereo`] (the tracker judges the result with both eyes, see
    /// `Tracker::judged_score`).
    pub fn challenge_stereo(
        &mut self,
        obs: &Observation,
        right: Option<&Observation>,
        result: &RpfResult,
        turn: &UnitQuaternion<f64>,
    ) -> RpfResult {
        let start = Isometry3::from_parts(result.pose.translation, result.pose.rotation * turn);
        let refined = self.refine(obs, right, start, self.config.refine_iterations, false);
        RpfResult {
            pose: refined.pose,
            score: f64::from(self.score_refined(obs, &refined)),
            refine_iterations: result.refine_iterations + refined.iterations,
            mean_residual_px: refined.mean_residual_px,
            ..*result
        }
    }

    /// At most `iterations` refinement steps from `start` (`probe`: distance transform only).
    fn refine(
        &mut self,
        obs: &Observation,
        right: Option<&Observation>,
        start: Isometry3<f64>,
        iterations: u32,
        probe: bool,
    ) -> refine::Refined {
        let right = right
            .filter(|_| self.config.stereo_weight > 0.0)
            .map(|r| refine::RightView {
                raster: &mut self.right_raster,
                target: &mut self.right_target,
                obs: r,
                baseline: self.baseline,
                weight: self.config.stereo_weight,
                roi_px: self.config.roi_px,
                gate_px: self.config.stereo_gate_px,
            });
        refine::refine(
            &mut self.raster,
            &mut self.target,
            &self.mesh,
            &self.camera,
            obs,
            &self.obs_points,
            start,
            &refine::RefineParams {
                iterations,
                truncation_px: self.config.refine_truncation_px,
                crease_weight: self.config.refine_crease_weight,
                crease_spread_px: self.config.crease_spread_px,
                obs_truncation_px: self.config.obs_truncation_px,
                obs_weight: self.config.obs_weight,
                subpixel_stage: !probe,
                passes: Passes::SCORE,
            },
            right,
            Some(refine::Spare {
                raster: &mut self.spare_raster,
                target: &mut self.spare_target,
            }),
        )
    }

    /// One filter step: hypotheses along the ray through `centre_cam_m` (left camera frame, metres)
    /// with rotation `pivot` (object → camera), scored against `obs`, the best refined.
    pub fn step(
        &mut self,
        obs: &Observation,
        centre_cam_m: Vector3<f64>,
        pivot: UnitQuaternion<f64>,
    ) -> RpfResult {
        self.step_stereo(obs, None, centre_cam_m, pivot)
    }

    /// [`Rpf::step`] with the right camera's observation `right` (its distance transform around
    /// the object) joining every refinement (see [`refine::RightView`]; `None` or
    /// [`RpfConfig::stereo_weight`] 0: the left eye only).
    pub fn step_stereo(
        &mut self,
        obs: &Observation,
        right: Option<&Observation>,
        centre_cam_m: Vector3<f64>,
        pivot: UnitQuaternion<f64>,
    ) -> RpfResult {
        let invalid = RpfResult {
            pose: Isometry3::from_parts(Translation3::from(centre_cam_m), pivot),
            confidence: 0.0,
            score: f64::NEG_INFINITY,
            hypothesis_score: f64::NEG_INFINITY,
            hypothesis_depth_m: centre_cam_m.z,
            best_index: 0,
            refine_iterations: 0,
            mean_residual_px: f64::from(self.config.truncation_px),
            valid: false,
        };
        let d = centre_cam_m.z;
        if !centre_cam_m.iter().all(|c| c.is_finite()) || d <= f64::from(self.raster.near_m) {
            return invalid;
        }
        let roi = self.camera.region_around(&centre_cam_m, self.config.roi_px);
        if !score::aim(
            &mut self.target,
            &mut self.scorer,
            &mut self.obs_points,
            obs,
            roi,
        ) {
            return invalid;
        }
        self.draw_offsets();
        let beta = self.config.beta_scale * self.mesh.diameter_m();
        let near = f64::from(self.raster.near_m) + self.mesh.radius_m();
        let mut best = (0usize, f32::NEG_INFINITY);
        for j in 0..self.offsets.len() {
            let dj = d + beta * self.offsets[j];
            let s = if dj <= near {
                f32::NEG_INFINITY
            } else {
                let pose =
                    Isometry3::from_parts(Translation3::from(centre_cam_m * (dj / d)), pivot);
                self.score_pose(obs, &pose)
            };
            self.scores[j] = s;
            if s > best.1 {
                best = (j, s);
            }
        }
        if best.1 == f32::NEG_INFINITY {
            return invalid;
        }
        // Softmax weight of the best, computed stably relative to it.
        let temp = f64::from(self.config.softmax_temperature_px.max(1e-6));
        let mut z = 0.0;
        for &s in &self.scores {
            if s > f32::NEG_INFINITY {
                z += libm::exp((f64::from(s) - f64::from(best.1)) / temp);
            }
        }
        let confidence = 1.0 / z;
        let dj = d + beta * self.offsets[best.0];
        let mut start = Isometry3::from_parts(Translation3::from(centre_cam_m * (dj / d)), pivot);
        // ΔR by coordinate descent on the score: ± steps about the camera axes, halving.
        let mut start_score = best.1;
        let mut step = self.config.rotation_search_deg.to_radians();
        for _ in 0..self.config.rotation_search_levels {
            if step <= 0.0 {
                break;
            }
            for axis in [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()] {
                for sign in [-1.0, 1.0] {
                    let rot = UnitQuaternion::from_axis_angle(&axis, sign * step) * start.rotation;
                    let cand = Isometry3::from_parts(start.translation, rot);
                    let sc = self.score_pose(obs, &cand);
                    if sc > start_score {
                        start_score = sc;
                        start = cand;
                    }
                }
            }
            step *= 0.5;
        }
        let mut refined = self.refine(obs, right, start, self.config.refine_iterations, false);
        let mut score = self.score_refined(obs, &refined);
        let mut iterations = refined.iterations;
        if self.multistart_due(refined.mean_residual_px) {
            let ms = &self.config;
            let ms_margin = ms.multistart_margin_px.max(0.0);
            let (starts, step, its) = (
                ms.multistart_starts.min(8),
                ms.multistart_deg.to_radians(),
                ms.multistart_iterations,
            );
            // Axes perpendicular to the ray through the refined centre.
            let ray = refined.pose.translation.vector.normalize();
            let e1 = (Vector3::x() - ray * ray.x).normalize();
            let e2 = ray.cross(&e1);
            let base = refined.pose;
            let mut best_ms: Option<(f32, refine::Refined)> = None;
            for k in 0..starts {
                let angle = f64::from(k) * core::f64::consts::TAU / f64::from(starts);
                let axis = e1 * libm::cos(angle) + e2 * libm::sin(angle);
                let rot = UnitQuaternion::from_scaled_axis(axis * step) * base.rotation;
                let cand = self.refine(
                    obs,
                    right,
                    Isometry3::from_parts(base.translation, rot),
                    its,
                    true,
                );
                iterations += cand.iterations;
                let sc = self.score_refined(obs, &cand);
                if sc > best_ms.map_or(score + ms_margin, |b| b.0) {
                    best_ms = Some((sc, cand));
                }
            }
            if let Some((sc_cand, cand)) = best_ms {
                let more = self.refine(obs, right, cand.pose, self.config.refine_iterations, false);
                iterations += more.iterations;
                let sc_more = self.score_refined(obs, &more);
                (score, refined) = if sc_more >= sc_cand {
                    (sc_more, more)
                } else {
                    (sc_cand, cand)
                };
            }
        }
        RpfResult {
            pose: refined.pose,
            confidence,
            score: f64::from(score),
            hypothesis_score: f64::from(best.1),
            hypothesis_depth_m: dj,
            best_index: best.0,
            refine_iterations: iterations,
            mean_residual_px: refined.mean_residual_px,
            valid: true,
        }
    }
}

#[cfg(test)]
pub(crate) mod test;
