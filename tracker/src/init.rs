//! Initialisation of an unseen object's pose: a global rotation search seeded by the 3D centre.
//!
//! A uniform grid of rotations over SO(3) (super-Fibonacci spirals, Alexa 2022) is reduced to one
//! representative per symmetry class (the grid points nearest the identity among their equivalents:
//! about `rotation_samples / |G|` remain). Each is rendered at the given centre and scored; the best
//! `refine_top_k` are refined (rotation and centre) by Levenberg–Marquardt, with a caller's prior
//! rotation (the last tracked one after a loss) as one more start, and the best refined pose wins.
//!
//! With `template_points > 0` (the default) the grid is not rendered at initialisation: each grid
//! rotation's edge template, rendered once at construction ([`templates`]), is scored against the
//! observation's distance transform (truncated chamfer, no rendering; the grid is turned with the
//! line of sight to the centre, so each template is seen as it was rendered), the best
//! `template_rescore` are rendered and scored exactly, and the best `refine_top_k` of those are
//! refined as above. The score returned is always the exact scorer's. `template_points: 0` renders
//! and scores every grid rotation instead (the exhaustive reference).
//!
//! The given centre may be off (a stereo proposal's by up to a fifth of the object): without a
//! prior, the templates are also read at centres moved across the line of sight on a small grid
//! (`centre_search_px`), and that search's best `refine_top_k` are refined beside the given
//! centre's. [`Initialiser::new`] allocates; [`Initialiser::initialise`] does not.

pub mod proposal;
pub mod templates;

use alloc::vec::Vec;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use posestreamer_hal::StereoCalib;

use crate::model::Mesh;
use crate::raster::{Camera, Rasterizer, RenderTarget};
use crate::rpf::refine::{refine, RefineParams};
use crate::rpf::score::{
    render_and_score, ChamferScorer, Scorer, DEFAULT_CREASE_SPREAD_PX, DEFAULT_TRUNCATION_PX,
};
use crate::rpf::Observation;
use crate::symmetry::SymmetryGroup;
use templates::{line_of_sight, EdgeTemplates, Placement, TemplateCost};

/// The constant ψ of super-Fibonacci spirals: the real root of ψ⁴ = ψ + 4.
const SUPER_FIBONACCI_PSI: f64 = 1.533_751_168_755_204_3;
/// Most refined candidates.
pub const MAX_TOP_K: usize = 32;
/// Most template candidates re-scored exactly.
pub const MAX_RESCORE: usize = 128;
/// Default edge samples kept per template (see [`InitConfig::template_points`]): 4608 templates
/// take 1.2 MB. Measured over the 247 initialisations of eight simulated sequences (cube, L-block,
/// wedge), 48, 64 and 96 points end worse than rendering every grid rotation (final exact score
/// lower by > 0.05 px) equally often: 18 times.
pub const DEFAULT_TEMPLATE_POINTS: usize = 64;
/// Default template candidates re-scored exactly (see [`InitConfig::template_rescore`]). Measured
/// as above: with 32 the search ends worse than rendering every grid rotation in 38 of 255
/// initialisations (better in 40), with 64 in 18 of 247 (better in 31); 64 renders cost ~1 ms.
pub const DEFAULT_TEMPLATE_RESCORE: usize = 64;
/// Most heap bytes the grid templates may take: a larger grid keeps fewer points per template.
pub const MAX_TEMPLATE_BYTES: usize = 2 << 20;
/// Default half-width of the centre search, pixels (see [`InitConfig::centre_search_px`]).
/// Stereo depth's centre proposals were measured 6–42 mm off the true centre at 0.45 m (4–28 px
/// in the image), mostly sideways; at such a centre the right rotation's template lands off the
/// object and a look-alike wins. On the A/B sequences (33 besides scene c; c pooled over 54) a
/// throw-away oracle's true centre raised ADD(S) from 91.2 to 93.3 % (c's 13: 56.5 to 63.6 %);
/// this search, ±18 px in 6 px steps at the first initialisation, to 91.8 % (c: 54.8 to 56.1 %).
pub const DEFAULT_CENTRE_SEARCH_PX: u32 = 18;
/// Default spacing of the centre search, pixels (see [`InitConfig::centre_step_px`]).
pub const DEFAULT_CENTRE_STEP_PX: u32 = 6;
/// Most steps of the centre search each way from the given centre (a 13 × 13 grid at most).
pub const MAX_CENTRE_STEPS: u32 = 6;
/// Every how many template samples the shifted centres' pass reads: it reads the whole grid
/// `(2k + 1)² − 1` more times, so a coarser cost (measured on the A/B sequences: 92.0 % against
/// 92.1 % reading every sample).
const CENTRE_SEARCH_STRIDE: usize = 4;
/// Fewest points per template: a grid too large to keep this many within [`MAX_TEMPLATE_BYTES`]
/// is searched exhaustively instead.
pub const MIN_TEMPLATE_POINTS: usize = 16;

/// Configuration of the initial search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitConfig {
    /// Grid size over all of SO(3), before the symmetry reduction (`[tracker] init_rotation_samples`).
    pub rotation_samples: usize,
    /// Best grid candidates refined (1..=[`MAX_TOP_K`]).
    pub refine_top_k: usize,
    /// Refinement iteration cap per candidate.
    pub refine_iterations: u32,
    /// Render region side, pixels (the object should fit: ≥ ~1.5× its projected diameter).
    pub roi_px: u32,
    /// Chamfer truncation, pixels.
    pub truncation_px: f32,
    /// Most edge samples per render.
    pub max_edge_samples: usize,
    /// Image pixels per mask pixel (see `RpfConfig::mask_scale`).
    pub mask_scale: u32,
    /// Crease spread of the score and the refinement, pixels (see `RpfConfig::crease_spread_px`).
    pub crease_spread_px: f32,
    /// Edge samples kept per precomputed grid template (0 = no templates: render and score every
    /// grid rotation at initialisation). Capped so the templates fit [`MAX_TEMPLATE_BYTES`]; below
    /// [`MIN_TEMPLATE_POINTS`] the search is exhaustive.
    pub template_points: usize,
    /// Half-width of the lateral centre search, pixels (0: the given centre only). With templates,
    /// the grid is also placed at centres shifted across the line of sight (same depth) every
    /// `centre_step_px` within ±this (at most [`MAX_CENTRE_STEPS`] steps each way); the best
    /// `refine_top_k` of those shifted candidates are refined beside the given centre's own, so
    /// that a shifted look-alike cannot crowd those out. Only a search without a prior runs it
    /// (the first initialisation: nothing is tracked yet, so it has time, and its centre is a
    /// stereo proposal's); a re-initialisation after a loss starts from M3D's centre or the
    /// track's last and stays quick (searching there too measured 54.4 % on scene c's 54 A/B
    /// sequences, against 56.1 % without). Unused by the exhaustive search.
    pub centre_search_px: u32,
    /// Spacing of the centre search, pixels (≥ 1).
    pub centre_step_px: u32,
    /// Best template candidates rendered and scored exactly (`refine_top_k..=`[`MAX_RESCORE`]).
    pub template_rescore: usize,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            rotation_samples: 4608,
            refine_top_k: 8,
            refine_iterations: 20,
            roi_px: 128,
            truncation_px: DEFAULT_TRUNCATION_PX,
            max_edge_samples: 256,
            mask_scale: 2,
            crease_spread_px: DEFAULT_CREASE_SPREAD_PX,
            template_points: DEFAULT_TEMPLATE_POINTS,
            template_rescore: DEFAULT_TEMPLATE_RESCORE,
            centre_search_px: DEFAULT_CENTRE_SEARCH_PX,
            centre_step_px: DEFAULT_CENTRE_STEP_PX,
        }
    }
}

/// The initial pose found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitResult {
    /// Pose, object → left camera (metres).
    pub pose: Isometry3<f64>,
    /// Scorer's score of the pose (higher is better).
    pub score: f64,
    /// Score of the runner-up refined candidate that is not symmetric-equivalent (−∞ if none).
    pub runner_up_score: f64,
    /// Grid rotations scored.
    pub candidates: usize,
    /// False when the centre was unusable (behind the camera or not finite).
    pub valid: bool,
}

/// `n` rotations spread uniformly over SO(3) (super-Fibonacci spiral), deterministic.
pub fn rotation_grid(n: usize) -> impl Iterator<Item = UnitQuaternion<f64>> {
    let phi = core::f64::consts::SQRT_2;
    let nf = n as f64;
    (0..n).map(move |i| {
        let s = i as f64 + 0.5;
        let r = libm::sqrt(s / nf);
        let big_r = libm::sqrt(1.0 - s / nf);
        let alpha = core::f64::consts::TAU * s / phi;
        let beta = core::f64::consts::TAU * s / SUPER_FIBONACCI_PSI;
        UnitQuaternion::from_quaternion(Quaternion::new(
            big_r * libm::cos(beta),
            r * libm::sin(alpha),
            r * libm::cos(alpha),
            big_r * libm::sin(beta),
        ))
    })
}

/// The global search, sized for one model and calibration.
pub struct Initialiser<S: Scorer = ChamferScorer> {
    config: InitConfig,
    camera: Camera,
    mesh: Mesh,
    group: SymmetryGroup,
    rotations: Vec<UnitQuaternion<f64>>,
    raster: Rasterizer,
    target: RenderTarget,
    scorer: S,
    top: Vec<(f32, usize)>,
    obs_points: Vec<[i32; 2]>,
    /// Grid edge templates (`None` when `template_points` is 0).
    templates: Option<EdgeTemplates>,
    /// Template candidates of the last initialisation at its given centre: (template cost, grid
    /// index), best first.
    rescore: Vec<(f32, usize)>,
    /// As `rescore`, at the shifted centres of the centre search: (template cost,
    /// `shift · grid + index`), best first.
    rescore_shifted: Vec<(f32, usize)>,
    /// The shifted candidates' best exact scores, as `top`.
    top_shifted: Vec<(f32, usize)>,
    /// One template's samples projected at the given centre, pixels (the centre search's scratch).
    projected: Vec<[i32; 2]>,
    /// Rotation of the template frame into the camera frame at the last initialisation.
    view: UnitQuaternion<f64>,
    /// The grid index the next [`Initialiser::scan_turn`] slice starts at.
    scan_next: usize,
    /// The best template of the current scan pass: (cost, object-frame turn from the track).
    scan_best: Option<(f32, UnitQuaternion<f64>)>,
}

/// Inserts `(s, i)` into `top` (sorted by descending `s`) when it is among the best `k`; never
/// grows `top` beyond `k`.
fn keep_best(top: &mut Vec<(f32, usize)>, k: usize, s: f32, i: usize) {
    if top.len() < k || s > top[top.len() - 1].0 {
        if top.len() == k {
            top.pop();
        }
        let at = top.iter().position(|&(t, _)| s > t).unwrap_or(top.len());
        top.insert(at, (s, i));
    }
}

/// Every how many template samples a tracking scan reads ([`Initialiser::scan_turn`]).
pub const SCAN_STRIDE: usize = 2;

/// Calls one pass of the tracking scan over the whole grid is spread over ([`Initialiser::scan_turn`]).
pub const SCAN_PASS_STEPS: usize = 4;

/// Smallest turn a scanned challenger must make, radians (nearer is the track's own basin).
/// Swept against 0.5 on the A/B sets (76 sequences of the cube, L-block and wedge in scenes a and
/// b / 48 of scene c, seeds 201–248), ADD(S)@0.1d % (Switch): 0.5: 94.96 (119) / 70.10 (731);
/// 0.4: 94.93 (119) / 69.72 (713); 0.3: 95.10 (112) / 70.89 (711); 0.2: 95.25 (102) / 70.09
/// (687); 0.1: 95.05 (118) / 70.09 (720). The best of five noisy settings is not a measurement:
/// 0.2 on the bench's own 25 sequences (seeds 1–5) left the headline ADD(S) at 93.1 % and raised
/// its Switch 99 → 108 (scene b 20 → 29), so 0.5 stays.
pub const SCAN_MIN_TURN_RAD: f64 = 0.5;

impl Initialiser<ChamferScorer> {
    /// A search with the analytic scorer.
    pub fn new(config: InitConfig, calib: StereoCalib, mesh: &Mesh) -> Self {
        let mut scorer = ChamferScorer::new(config.truncation_px);
        scorer.scale = config.mask_scale.max(1);
        scorer.crease_spread_px = config.crease_spread_px;
        Self::with_scorer(config, calib, mesh, scorer)
    }
}

impl<S: Scorer> Initialiser<S> {
    /// A search with a custom scorer.
    pub fn with_scorer(config: InitConfig, calib: StereoCalib, mesh: &Mesh, scorer: S) -> Self {
        let mut config = config;
        config.refine_top_k = config.refine_top_k.clamp(1, MAX_TOP_K);
        config.roi_px = config.roi_px.max(1);
        config.template_rescore = config
            .template_rescore
            .clamp(config.refine_top_k, MAX_RESCORE);
        config.centre_step_px = config.centre_step_px.max(1);
        let group = SymmetryGroup::new(mesh.symmetry());
        let rotations: Vec<UnitQuaternion<f64>> = rotation_grid(config.rotation_samples.max(1))
            .filter(|q| {
                // Keep the representative nearest the identity among q's equivalents.
                let w = q.w.abs();
                group
                    .rotations()
                    .iter()
                    .all(|s| (q * s).w.abs() <= w + 1e-12)
            })
            .collect();
        let camera = Camera::from_calib(&calib);
        let mut raster = Rasterizer::new(mesh, config.max_edge_samples.max(1));
        let mut target = RenderTarget::with_scale(config.roi_px, config.roi_px, config.mask_scale);
        // Fixed memory whatever the grid size: fewer points per template, or none.
        let per_template =
            MAX_TEMPLATE_BYTES / (EdgeTemplates::BYTES_PER_POINT * rotations.len().max(1));
        config.template_points = config.template_points.min(per_template);
        if config.template_points < MIN_TEMPLATE_POINTS {
            config.template_points = 0;
        }
        let templates = (config.template_points > 0).then(|| {
            EdgeTemplates::new(
                &rotations,
                mesh,
                &camera,
                &mut raster,
                &mut target,
                config.roi_px,
                config.template_points,
            )
        });
        let projected = templates
            .as_ref()
            .map_or(0, |t| t.max_points().div_ceil(CENTRE_SEARCH_STRIDE));
        Self {
            config,
            camera,
            mesh: mesh.clone(),
            group,
            rotations,
            raster,
            target,
            scorer,
            top: Vec::with_capacity(MAX_TOP_K),
            obs_points: Vec::with_capacity(crate::rpf::score::MAX_REGION_POINTS),
            templates,
            rescore: Vec::with_capacity(MAX_RESCORE),
            rescore_shifted: Vec::with_capacity(MAX_RESCORE),
            top_shifted: Vec::with_capacity(MAX_TOP_K),
            projected: alloc::vec![[0; 2]; projected],
            view: UnitQuaternion::identity(),
            scan_next: 0,
            scan_best: None,
        }
    }

    /// The template cost of the initialiser's truncation, reading every `stride`-th sample.
    fn template_cost(&self, stride: usize) -> TemplateCost {
        TemplateCost {
            truncation_px: self.config.truncation_px,
            crease_weight: crate::rpf::score::DEFAULT_CREASE_WEIGHT,
            stride,
        }
    }

    /// One slice of a scan of the whole grid while tracking: the next `⌈grid /`
    /// [`SCAN_PASS_STEPS`]`⌉` templates placed at `pose`'s centre and scored against `obs`
    /// (render-free, every [`SCAN_STRIDE`]-th sample), the best kept as the object-frame turn
    /// `pose.rotation⁻¹ · R` from `pose` (turns within [`SCAN_MIN_TURN_RAD`] of it, modulo
    /// symmetry, are the track's own basin and skipped). Kept as a turn, a pass's best stays valid
    /// while the object spins: a track in the wrong basin is off by a fixed turn of the object.
    /// Returns the pass's best turn on the slice that completes a pass, else `None`; always
    /// `None` without templates.
    pub fn scan_turn(
        &mut self,
        obs: &Observation,
        pose: &Isometry3<f64>,
    ) -> Option<UnitQuaternion<f64>> {
        let templates = self.templates.as_ref()?;
        let n = self.rotations.len();
        let centre = pose.translation.vector;
        if n == 0 || centre.z <= f64::from(self.raster.near_m) {
            return None;
        }
        let at = templates.placement(&self.camera, &centre);
        let end = (self.scan_next + n.div_ceil(SCAN_PASS_STEPS)).min(n);
        let inverse = pose.rotation.inverse();
        for i in self.scan_next..end {
            let bound = self.scan_best.map_or(f32::INFINITY, |b| b.0);
            let cost = templates.chamfer(i, &at, obs, &self.template_cost(SCAN_STRIDE), bound);
            if cost < bound {
                let rotation = at.view * self.rotations[i];
                if self.group.angle(&rotation, &pose.rotation) > SCAN_MIN_TURN_RAD {
                    self.scan_best = Some((cost, inverse * rotation));
                }
            }
        }
        self.scan_next = if end == n { 0 } else { end };
        if self.scan_next == 0 {
            self.scan_best.take().map(|b| b.1)
        } else {
            None
        }
    }

    /// The grid edge templates (`None` when `template_points` is 0).
    pub fn templates(&self) -> Option<&EdgeTemplates> {
        self.templates.as_ref()
    }

    /// The template candidates of the last initialisation, best first: (template chamfer cost,
    /// pixels; rotation object → camera). Empty for the exhaustive search.
    pub fn template_candidates(&self) -> impl Iterator<Item = (f32, UnitQuaternion<f64>)> + '_ {
        self.rescore
            .iter()
            .map(|&(s, i)| (-s, self.view * self.rotations[i]))
    }

    /// The grid rotations searched (one per symmetry class).
    pub fn rotations(&self) -> &[UnitQuaternion<f64>] {
        &self.rotations
    }

    fn score_pose(&mut self, obs: &Observation, pose: &Isometry3<f64>) -> f32 {
        render_and_score(
            &mut self.raster,
            &mut self.target,
            &self.mesh,
            &self.camera,
            &mut self.scorer,
            obs,
            pose,
        )
    }

    /// The centre search's render-free pass (see [`InitConfig::centre_search_px`]): every template,
    /// projected once by the given centre's placement `at`, read at every other centre of the
    /// search's grid (a coarse cost); the best `template_rescore` go to `rescore_shifted`.
    fn search_centres(&mut self, obs: &Observation, at: &Placement) {
        let Some(templates) = &self.templates else {
            return;
        };
        let m = self.config.template_rescore;
        let side = 2 * self.centre_steps() as usize + 1;
        let coarse = self.template_cost(CENTRE_SEARCH_STRIDE);
        for i in 0..self.rotations.len() {
            let n = templates.project(i, at, CENTRE_SEARCH_STRIDE, &mut self.projected);
            let projected = &self.projected[..n];
            for shift in (0..side * side).filter(|&s| s != side * side / 2) {
                let d = self.shift_px(shift);
                let bound = if self.rescore_shifted.len() < m {
                    f32::INFINITY
                } else {
                    -self.rescore_shifted[self.rescore_shifted.len() - 1].0
                };
                let cost = templates.chamfer_projected(i, projected, d, obs, &coarse, bound);
                let j = shift * self.rotations.len() + i;
                keep_best(&mut self.rescore_shifted, m, -cost, j);
            }
        }
    }

    /// Steps of the centre search each way from the given centre (0: no search).
    fn centre_steps(&self) -> u32 {
        (self.config.centre_search_px / self.config.centre_step_px).min(MAX_CENTRE_STEPS)
    }

    /// Image offset of centre `shift` of the centre search's grid, pixels (row-major over the
    /// `(2k + 1)²` grid, its middle the given centre): whole steps of `centre_step_px`.
    fn shift_px(&self, shift: usize) -> [i32; 2] {
        let k = self.centre_steps() as i32;
        let side = 2 * k + 1;
        let step = self.config.centre_step_px as i32;
        let shift = shift as i32;
        [(shift % side - k) * step, (shift / side - k) * step]
    }

    /// Centre `shift` of the centre search's grid about `centre_cam_m`: moved across the line of
    /// sight by [`Initialiser::shift_px`] at the centre's depth.
    fn shifted_centre(&self, centre_cam_m: &Vector3<f64>, shift: usize) -> Vector3<f64> {
        let [dx, dy] = self.shift_px(shift);
        let z = centre_cam_m.z;
        centre_cam_m
            + Vector3::new(
                f64::from(dx) * z / f64::from(self.camera.fx),
                f64::from(dy) * z / f64::from(self.camera.fy),
                0.0,
            )
    }

    /// The pose of shifted candidate `j` (`shift · grid + index`, see `rescore_shifted`).
    fn shifted_pose(&self, centre_cam_m: &Vector3<f64>, j: usize) -> Isometry3<f64> {
        let n = self.rotations.len();
        let c = self.shifted_centre(centre_cam_m, j / n);
        Isometry3::from_parts(
            Translation3::from(c),
            line_of_sight(&c) * self.rotations[j % n],
        )
    }

    /// Searches the rotation at centre `centre_cam_m` (left camera frame, metres) that best explains `obs`.
    pub fn initialise(&mut self, obs: &Observation, centre_cam_m: Vector3<f64>) -> InitResult {
        self.initialise_with_prior(obs, centre_cam_m, None)
    }

    /// As [`Initialiser::initialise`], with `prior` (a rotation believed likely, such as the last
    /// tracked one after a loss) refined as one more start beside the grid's best: a
    /// re-initialisation then keeps the track's own rotation when the observation explains it at
    /// least as well as the grid's, instead of a near-symmetric look-alike the grid happened to
    /// reach first. With a prior the centre is not searched (see
    /// [`InitConfig::centre_search_px`]).
    pub fn initialise_with_prior(
        &mut self,
        obs: &Observation,
        centre_cam_m: Vector3<f64>,
        prior: Option<UnitQuaternion<f64>>,
    ) -> InitResult {
        let mut result = InitResult {
            pose: Isometry3::from_parts(
                Translation3::from(centre_cam_m),
                UnitQuaternion::identity(),
            ),
            score: f64::NEG_INFINITY,
            runner_up_score: f64::NEG_INFINITY,
            candidates: 0,
            valid: false,
        };
        let d = centre_cam_m.z;
        if !centre_cam_m.iter().all(|c| c.is_finite()) || d <= f64::from(self.raster.near_m) {
            return result;
        }
        let roi = self.camera.region_around(&centre_cam_m, self.config.roi_px);
        if !crate::rpf::score::aim(
            &mut self.target,
            &mut self.scorer,
            &mut self.obs_points,
            obs,
            roi,
        ) {
            return result;
        }
        self.top.clear();
        self.rescore.clear();
        self.top_shifted.clear();
        self.rescore_shifted.clear();
        self.view = UnitQuaternion::identity();
        let k = self.config.refine_top_k;
        let translation = Translation3::from(centre_cam_m);
        if let Some(templates) = &self.templates {
            // Render-free pass over the grid, then the best few exactly.
            let at = templates.placement(&self.camera, &centre_cam_m);
            self.view = at.view;
            let m = self.config.template_rescore;
            for i in 0..self.rotations.len() {
                // A template can only enter the list by beating its worst member.
                let bound = if self.rescore.len() < m {
                    f32::INFINITY
                } else {
                    -self.rescore[self.rescore.len() - 1].0
                };
                let cost = templates.chamfer(i, &at, obs, &self.template_cost(1), bound);
                keep_best(&mut self.rescore, m, -cost, i);
            }
            if prior.is_none() {
                self.search_centres(obs, &at);
            }
            for n in 0..self.rescore.len() {
                let i = self.rescore[n].1;
                let pose = Isometry3::from_parts(translation, self.view * self.rotations[i]);
                let s = self.score_pose(obs, &pose);
                keep_best(&mut self.top, k, s, i);
            }
            for n in 0..self.rescore_shifted.len() {
                let j = self.rescore_shifted[n].1;
                let pose = self.shifted_pose(&centre_cam_m, j);
                let s = self.score_pose(obs, &pose);
                keep_best(&mut self.top_shifted, k, s, j);
            }
        } else {
            for i in 0..self.rotations.len() {
                let pose = Isometry3::from_parts(translation, self.rotations[i]);
                let s = self.score_pose(obs, &pose);
                keep_best(&mut self.top, k, s, i);
            }
        }
        result.candidates = self.rotations.len();
        let mut best: Option<(f32, Isometry3<f64>)> = None;
        let mut runner: f32 = f32::NEG_INFINITY;
        let (given, shifted) = (self.top.len(), self.top_shifted.len());
        for n in 0..given + shifted + usize::from(prior.is_some()) {
            let start = if let Some(&(_, i)) = self.top.get(n) {
                Isometry3::from_parts(translation, self.view * self.rotations[i])
            } else if let Some(&(_, j)) = self.top_shifted.get(n - given) {
                self.shifted_pose(&centre_cam_m, j)
            } else if let Some(q) = prior {
                Isometry3::from_parts(translation, q)
            } else {
                break;
            };
            let refined = refine(
                &mut self.raster,
                &mut self.target,
                &self.mesh,
                &self.camera,
                obs,
                &self.obs_points,
                start,
                &RefineParams {
                    iterations: self.config.refine_iterations,
                    truncation_px: self.config.truncation_px,
                    crease_weight: 1.0,
                    crease_spread_px: self.config.crease_spread_px,
                    obs_truncation_px: crate::rpf::DEFAULT_OBS_TRUNCATION_PX,
                    ..RefineParams::default()
                },
                None,
                None,
            );
            let s = self.score_pose(obs, &refined.pose);
            match best {
                Some((bs, bp)) if s <= bs => {
                    if self.group.angle(&refined.pose.rotation, &bp.rotation) > 0.1 {
                        runner = runner.max(s);
                    }
                }
                Some((bs, bp)) => {
                    if self.group.angle(&refined.pose.rotation, &bp.rotation) > 0.1 {
                        runner = runner.max(bs);
                    }
                    best = Some((s, refined.pose));
                }
                None => best = Some((s, refined.pose)),
            }
        }
        if let Some((s, pose)) = best {
            result.pose = pose;
            result.score = f64::from(s);
            result.runner_up_score = f64::from(runner);
            result.valid = true;
        }
        result
    }
}

/// One-shot convenience: builds an [`Initialiser`] (allocates) and runs it.
pub fn initialise(
    config: InitConfig,
    calib: StereoCalib,
    mesh: &Mesh,
    obs: &Observation,
    centre_cam_m: Vector3<f64>,
) -> InitResult {
    Initialiser::new(config, calib, mesh).initialise(obs, centre_cam_m)
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::raster::Passes;
    use crate::rpf::test::{synthetic_observation, true_pose, CALIB};
    use crate::symmetry::Symmetry;

    #[test]
    fn a_scan_pass_finds_the_turn_back_from_a_flipped_track() {
        let mesh = crate::model::test_meshes::lblock();
        let truth = true_pose();
        let obs = synthetic_observation(&mesh, &truth);
        let mut init = Initialiser::new(InitConfig::default(), CALIB, &mesh);
        let steps = SCAN_PASS_STEPS;
        for (k, axis) in mesh.principal_axes().iter().enumerate() {
            // The track sits on the object half a turn about a principal axis from the truth.
            let half = UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(*axis),
                core::f64::consts::PI,
            );
            let track = Isometry3::from_parts(truth.translation, truth.rotation * half);
            let turns: Vec<_> = (0..steps).map(|_| init.scan_turn(&obs, &track)).collect();
            // Only the slice that completes the pass answers.
            assert!(turns[..steps - 1].iter().all(Option::is_none), "axis {k}");
            let turn = turns[steps - 1].unwrap();
            let e = (track.rotation * turn)
                .angle_to(&truth.rotation)
                .to_degrees();
            // Measured 12.3° for each axis, the nearest grid rotation (4608 rotations fill SO(3)
            // about 15° apart): within the refinement's basin.
            assert!(
                e < 15.0,
                "axis {k}: the turned track is {e}° from the truth"
            );
        }
        // A track on the truth is offered no turn back onto itself.
        for _ in 0..steps - 1 {
            assert_eq!(init.scan_turn(&obs, &truth), None);
        }
        let turn = init.scan_turn(&obs, &truth).unwrap();
        assert!(turn.angle() > SCAN_MIN_TURN_RAD);
    }

    #[test]
    fn grid_is_uniform_and_reduced_by_symmetry() {
        let mesh = Mesh::cube(0.057);
        let init = Initialiser::new(InitConfig::default(), CALIB, &mesh);
        let n = init.rotations().len();
        assert!((150..=240).contains(&n), "{n} of 4608 / 24 = 192 kept");
        // Every random rotation is within 15° of a grid rotation (measured 13.1°) (modulo symmetry).
        let g = SymmetryGroup::new(Symmetry::Cube);
        let mut rng = crate::rng::Rng::new(3);
        let mut worst = 0.0f64;
        for _ in 0..200 {
            let q = UnitQuaternion::from_quaternion(Quaternion::new(
                rng.gaussian(),
                rng.gaussian(),
                rng.gaussian(),
                rng.gaussian(),
            ));
            let near = init
                .rotations()
                .iter()
                .map(|r| g.angle(r, &q))
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(near);
        }
        assert!(
            worst.to_degrees() < 15.0,
            "covering radius {}°",
            worst.to_degrees()
        );
    }

    #[test]
    fn a_prior_rotation_is_kept_when_the_grid_misses() {
        let mesh = Mesh::cube(0.057);
        let g = SymmetryGroup::new(Symmetry::Cube);
        let mut truth = true_pose();
        truth.rotation = UnitQuaternion::from_euler_angles(0.45, -0.35, 0.3);
        let obs = synthetic_observation(&mesh, &truth);
        // A grid too coarse to reach the truth: the search alone ends elsewhere.
        let config = InitConfig {
            rotation_samples: 24,
            refine_top_k: 1,
            ..InitConfig::default()
        };
        let mut init = Initialiser::new(config, CALIB, &mesh);
        let c = truth.translation.vector;
        let alone = init.initialise(&obs, c);
        let e_alone = g.angle(&alone.pose.rotation, &truth.rotation).to_degrees();
        assert!(e_alone > 10.0, "the grid alone found it ({e_alone}°)");
        // The last tracked rotation, 6° off, wins and converges.
        let prior =
            UnitQuaternion::from_scaled_axis(Vector3::new(0.06, -0.06, 0.05)) * truth.rotation;
        let r = init.initialise_with_prior(&obs, c, Some(prior));
        let e = g.angle(&r.pose.rotation, &truth.rotation).to_degrees();
        assert!(
            r.valid && e < 2.0 && r.score > alone.score,
            "{e}°, {} vs {}",
            r.score,
            alone.score
        );
    }

    #[test]
    fn finds_the_rotation_of_a_synthetic_cube() {
        let mesh = Mesh::cube(0.057);
        let g = SymmetryGroup::new(Symmetry::Cube);
        for template_points in [DEFAULT_TEMPLATE_POINTS, 0] {
            let config = InitConfig {
                template_points,
                ..InitConfig::default()
            };
            for k in 0..4 {
                let mut truth = true_pose();
                truth.rotation = UnitQuaternion::from_euler_angles(
                    0.7 * k as f64,
                    1.1 - 0.5 * k as f64,
                    0.2 + k as f64,
                );
                let obs = synthetic_observation(&mesh, &truth);
                let r = initialise(config, CALIB, &mesh, &obs, truth.translation.vector);
                let e = g.angle(&r.pose.rotation, &truth.rotation).to_degrees();
                let et = (r.pose.translation.vector - truth.translation.vector).norm();
                assert!(
                    r.valid && e < 2.0 && et < 0.003,
                    "{template_points} template points, case {k}: {e}° {et} m"
                );
            }
        }
    }

    fn random_rotation(rng: &mut crate::rng::Rng) -> UnitQuaternion<f64> {
        UnitQuaternion::from_quaternion(Quaternion::new(
            rng.gaussian(),
            rng.gaussian(),
            rng.gaussian(),
            rng.gaussian(),
        ))
    }

    #[test]
    fn templates_keep_the_true_rotation_of_an_asymmetric_object() {
        let mesh = crate::model::test_meshes::lblock();
        let mut init = Initialiser::new(InitConfig::default(), CALIB, &mesh);
        assert_eq!(init.rotations().len(), 4608);
        let mut rng = crate::rng::Rng::new(11);
        let g = SymmetryGroup::new(Symmetry::None);
        // On and off the optical axis (up to 20°), near and far. Measured: nearest candidate
        // 5–11°, final 0.2–0.9° and 1.3–4.8 mm (the exhaustive search: 0.2–0.9°, 0.4–4.6 mm; the
        // centre error grows with depth).
        let centres = [
            Vector3::new(0.02, -0.01, 0.45),
            Vector3::new(0.15, 0.08, 0.45),
            Vector3::new(-0.12, 0.07, 0.35),
            Vector3::new(0.05, -0.1, 0.6),
        ];
        for (k, c) in centres.iter().cycle().take(8).enumerate() {
            let truth = Isometry3::from_parts(Translation3::from(*c), random_rotation(&mut rng));
            let obs = synthetic_observation(&mesh, &truth);
            let r = init.initialise(&obs, *c);
            let nearest = init
                .template_candidates()
                .map(|(_, q)| g.angle(&q, &truth.rotation).to_degrees())
                .fold(f64::INFINITY, f64::min);
            let e = g.angle(&r.pose.rotation, &truth.rotation).to_degrees();
            let et = (r.pose.translation.vector - c).norm();
            assert!(
                nearest < 15.0 && r.valid && e < 2.0 && et < 0.006,
                "case {k}: nearest candidate {nearest}°, final {e}° {et} m"
            );
        }
    }

    #[test]
    fn the_centre_search_finds_an_object_beside_the_given_centre() {
        let mesh = crate::model::test_meshes::lblock();
        let g = SymmetryGroup::new(Symmetry::None);
        let mut with = Initialiser::new(InitConfig::default(), CALIB, &mesh);
        let alone = InitConfig {
            centre_search_px: 0,
            ..InitConfig::default()
        };
        let mut without = Initialiser::new(alone, CALIB, &mesh);
        let mut rng = crate::rng::Rng::new(17);
        let c = Vector3::new(0.02, -0.01, 0.45);
        let (mut found_with, mut found_without) = (0, 0);
        for k in 0..12 {
            let truth = Isometry3::from_parts(Translation3::from(c), random_rotation(&mut rng));
            let obs = synthetic_observation(&mesh, &truth);
            // Given 20 mm (13 px) to the side, as a stereo proposal can be.
            let side = k as f64;
            let given = c + 0.02 * Vector3::new(libm::cos(side), libm::sin(side), 0.0);
            let found = |r: &InitResult| {
                let e = g.angle(&r.pose.rotation, &truth.rotation).to_degrees();
                usize::from(r.valid && e < 2.0 && (r.pose.translation.vector - c).norm() < 0.006)
            };
            found_with += found(&with.initialise(&obs, given));
            found_without += found(&without.initialise(&obs, given));
        }
        // Measured: 11 of 12 with the search (the 12th is the half-turn look-alike, 178° off,
        // which the tracker's challengers turn back), 0 of 12 from the given centre alone.
        assert!(
            found_with >= 11 && found_without <= 1,
            "found {found_with} of 12 with the search, {found_without} without"
        );
    }

    #[test]
    fn templates_fit_their_memory_cap() {
        let mesh = crate::model::test_meshes::lblock();
        let many = InitConfig {
            template_points: 1000,
            ..InitConfig::default()
        };
        let init = Initialiser::new(many, CALIB, &mesh);
        let t = init.templates().unwrap();
        assert_eq!(t.len(), 4608);
        assert!(
            t.bytes() <= MAX_TEMPLATE_BYTES + 4 * 4608,
            "{} bytes",
            t.bytes()
        );
        assert_eq!(init.config.template_points, MAX_TEMPLATE_BYTES / (4 * 4608));
        // A grid too large for MIN_TEMPLATE_POINTS per template is searched exhaustively.
        let huge = InitConfig {
            rotation_samples: 40_000,
            ..InitConfig::default()
        };
        let init = Initialiser::new(huge, CALIB, &mesh);
        assert!(init.templates().is_none() && init.config.template_points == 0);
    }

    /// Spearman rank correlation of two equally long lists (no tie correction).
    fn rank_correlation(a: &[f32], b: &[f32]) -> f64 {
        let ranks = |x: &[f32]| {
            let mut idx: Vec<usize> = (0..x.len()).collect();
            idx.sort_by(|&i, &j| x[i].total_cmp(&x[j]));
            let mut r = alloc::vec![0.0f64; x.len()];
            for (rank, &i) in idx.iter().enumerate() {
                r[i] = rank as f64;
            }
            r
        };
        let (ra, rb) = (ranks(a), ranks(b));
        let n = a.len() as f64;
        let d2: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - y) * (x - y)).sum();
        1.0 - 6.0 * d2 / (n * (n * n - 1.0))
    }

    #[test]
    fn templates_rank_the_true_neighbourhood_like_the_exact_scorer() {
        let mesh = crate::model::test_meshes::lblock();
        let mut init = Initialiser::new(InitConfig::default(), CALIB, &mesh);
        let mut rng = crate::rng::Rng::new(5);
        let g = SymmetryGroup::new(Symmetry::None);
        let mut worst = f64::INFINITY;
        for c in [
            Vector3::new(0.02, -0.01, 0.45),
            Vector3::new(0.14, 0.09, 0.4),
        ] {
            let truth = Isometry3::from_parts(Translation3::from(c), random_rotation(&mut rng));
            let obs = synthetic_observation(&mesh, &truth);
            let templates = init.templates().unwrap().clone();
            let at = templates.placement(&init.camera, &c);
            let roi = init.camera.region_around(&c, init.config.roi_px);
            init.target.set_roi(roi).unwrap();
            // Grid rotations (as placed at c) within 40° of the truth.
            let (mut cost, mut exact) = (Vec::new(), Vec::new());
            for j in 0..init.rotations().len() {
                let q = at.view * init.rotations()[j];
                if g.angle(&q, &truth.rotation).to_degrees() > 40.0 {
                    continue;
                }
                let tau = init.config.truncation_px;
                let all = TemplateCost {
                    truncation_px: tau,
                    crease_weight: 1.0,
                    stride: 1,
                };
                cost.push(templates.chamfer(j, &at, &obs, &all, f32::INFINITY));
                let pose = Isometry3::from_parts(Translation3::from(c), q);
                init.raster
                    .render(&mesh, &pose, &init.camera, &mut init.target, Passes::SCORE);
                exact.push(init.scorer.chamfer(init.raster.samples(), &obs));
            }
            assert!(cost.len() > 50, "{} neighbours", cost.len());
            worst = worst.min(rank_correlation(&cost, &exact));
        }
        // Measured: 0.989 (the scale and perspective approximations of the templates).
        assert!(worst > 0.95, "rank correlation {worst}");
    }
}
