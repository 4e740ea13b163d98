//! Scoring a render against the observation: the [`Scorer`] trait (a learned scorer can implement it
//! later) and the analytic default, [`ChamferScorer`].

use alloc::vec::Vec;

use nalgebra::Isometry3;

use super::observation::Observation;
use crate::model::{Mesh, NO_FACE};
use crate::raster::{
    round_px, Camera, EdgeSample, Passes, Rasterizer, RenderStats, RenderTarget, Roi,
};

/// What a scorer sees of one rendered hypothesis.
#[derive(Clone, Copy, Debug)]
pub struct RenderView<'a> {
    /// Depth, face ids and edge map of the region of interest.
    pub target: &'a RenderTarget,
    /// Points along the visible projected model edges (image pixels).
    pub samples: &'a [EdgeSample],
    /// Counts from the render.
    pub stats: RenderStats,
}

/// Scores rendered hypotheses against an observation; higher is better.
pub trait Scorer {
    /// Called once per step before the hypotheses of region `roi` are scored (for per-step caches).
    fn prepare(&mut self, obs: &Observation, roi: Roi) {
        let _ = (obs, roi);
    }

    /// The score of one render; higher is better, comparable between the renders of one step.
    fn score(&mut self, render: &RenderView<'_>, obs: &Observation) -> f32;
}

impl<T: Scorer + ?Sized> Scorer for &mut T {
    fn prepare(&mut self, obs: &Observation, roi: Roi) {
        T::prepare(self, obs, roi);
    }
    fn score(&mut self, render: &RenderView<'_>, obs: &Observation) -> f32 {
        T::score(self, render, obs)
    }
}

/// Renders `mesh` at `pose` (object → camera) into `target`'s region and scores it with `scorer`
/// against `obs`: one hypothesis of the ray search or of the initial rotation search.
pub(crate) fn render_and_score<S: Scorer>(
    raster: &mut Rasterizer,
    target: &mut RenderTarget,
    mesh: &Mesh,
    camera: &Camera,
    scorer: &mut S,
    obs: &Observation,
    pose: &Isometry3<f64>,
) -> f32 {
    let stats = raster.render(mesh, pose, camera, target, Passes::SCORE);
    let view = RenderView {
        target,
        samples: raster.samples(),
        stats,
    };
    scorer.score(&view, obs)
}

/// Aims `target` at `roi` and prepares `scorer` and the observed edge points `obs_points` there
/// (what every render-and-score search does first); false when the target cannot take the region.
pub(crate) fn aim<S: Scorer>(
    target: &mut RenderTarget,
    scorer: &mut S,
    obs_points: &mut Vec<[i32; 2]>,
    obs: &Observation,
    roi: Roi,
) -> bool {
    if target.set_roi(roi).is_err() {
        return false;
    }
    scorer.prepare(obs, roi);
    collect_edge_points(obs, roi, obs_points);
    true
}

/// Scores the render `raster` and `target` hold (as [`render_and_score`] without rendering):
/// for a pose a refinement just rendered with [`Passes::SCORE`].
pub(crate) fn score_rendered<S: Scorer>(
    raster: &Rasterizer,
    target: &RenderTarget,
    scorer: &mut S,
    obs: &Observation,
) -> f32 {
    let view = RenderView {
        target,
        samples: raster.samples(),
        stats: raster.last_stats(),
    };
    scorer.score(&view, obs)
}

/// Default truncation of chamfer distances, pixels.
pub const DEFAULT_TRUNCATION_PX: f32 = 8.0;
/// Default weight of the region term, in units of the truncation distance.
pub const DEFAULT_REGION_WEIGHT: f32 = 1.0;
/// Default distance within which an observed edge pixel counts as explained by the mask, pixels.
pub const DEFAULT_REGION_TOLERANCE_PX: i32 = 2;
/// Default weight of crease samples in the chamfer.
pub const DEFAULT_CREASE_WEIGHT: f32 = 1.0;
/// Default spread of crease samples (see [`super::refine::RefineParams::crease_spread_px`]), pixels:
/// off. Measured: 0.5 px cuts the RGB-frame rotation failures (> 2° from 3°/10° perturbations,
/// scenes a and b) from 16 to 2–4 of 120, but the full tracker on event windows loses accuracy
/// (quick bench, scene a regular bin: ADD(S) 92.3 → 76.9 %), so it stays opt-in.
pub const DEFAULT_CREASE_SPREAD_PX: f32 = 0.0;
/// Most observed edge pixels of the region kept for the region term (subsampled beyond).
pub const MAX_REGION_POINTS: usize = 512;

/// Collects the observed edge pixels of `roi` into `out` (cleared), subsampled evenly to at most
/// `out.capacity()` (image pixels). Never grows `out`.
pub fn collect_edge_points(obs: &Observation, roi: Roi, out: &mut Vec<[i32; 2]>) {
    out.clear();
    let cap = out.capacity();
    for_sampled_edges(obs, roi, cap, |x, y| out.push([x, y]));
}

/// Calls `f` with the observed edge pixels of `roi` (image pixels, row by row), every `stride`-th
/// one with the stride that keeps at most `cap` of them.
fn for_sampled_edges(obs: &Observation, roi: Roi, cap: usize, mut f: impl FnMut(i32, i32)) {
    if cap == 0 {
        return;
    }
    let x_lo = roi.x0.max(0);
    let y_lo = roi.y0.max(0);
    let x_hi = (roi.x0 + roi.width as i32).min(obs.width() as i32);
    let y_hi = (roi.y0 + roi.height as i32).min(obs.height() as i32);
    let stride = edge_count(obs, x_lo, x_hi, y_lo, y_hi).div_ceil(cap).max(1);
    let (mut k, mut kept) = (0usize, 0usize);
    for y in y_lo..y_hi {
        for x in edges_of_row(obs, y, x_lo, x_hi) {
            if k % stride == 0 && kept < cap {
                f(x, y);
                kept += 1;
            }
            k += 1;
        }
    }
}

/// Edge pixels of the rows `y_lo..y_hi`, columns `x_lo..x_hi` of `obs`.
fn edge_count(obs: &Observation, x_lo: i32, x_hi: i32, y_lo: i32, y_hi: i32) -> usize {
    (y_lo..y_hi)
        .map(|y| edges_of_row(obs, y, x_lo, x_hi).count())
        .sum()
}

/// The columns of the edge pixels of row `y` between columns `x_lo` and `x_hi` (exclusive).
fn edges_of_row(obs: &Observation, y: i32, x_lo: i32, x_hi: i32) -> impl Iterator<Item = i32> + '_ {
    let x0 = x_lo.max(0);
    obs.edge_row(y, x_lo, x_hi)
        .iter()
        .enumerate()
        .filter(|(_, &e)| e != 0)
        .map(move |(i, _)| x0 + i as i32)
}

/// Analytic render-and-compare score, in pixels (negated, so higher is better):
///
/// `score = −( mean_i min(DT(uv_i), τ) + w · τ · unexplained )`
///
/// where `DT` is the observation's distance transform at each model edge sample, `τ` the truncation
/// and `unexplained` the share of observed edge pixels in the region farther than the tolerance from
/// the rendered object mask (it stops smaller, farther hypotheses from matching inner edges).
#[derive(Clone, Debug)]
pub struct ChamferScorer {
    /// Chamfer distances are capped at this, pixels.
    pub truncation_px: f32,
    /// Weight of the region term (× truncation).
    pub region_weight: f32,
    /// An observed edge pixel within this many pixels of the mask is explained.
    pub region_tolerance_px: i32,
    /// Weight of crease samples relative to silhouette samples in the chamfer (creases inside the
    /// object compete with texture edges; silhouettes have background on one side).
    pub crease_weight: f32,
    /// A crease sample's distance is the mean of the distances this far either side along its
    /// normal, pixels (see [`super::refine::RefineParams::crease_spread_px`]).
    pub crease_spread_px: f32,
    /// Observed edge pixels of the region, as buffer indices of the render target: the pixel itself
    /// and its four neighbours at the tolerance (`usize::MAX` where outside the region).
    points: Vec<[usize; 5]>,
    roi: Roi,
    /// Scale of the render targets the region term reads (image pixels per mask pixel).
    pub scale: u32,
}

impl Default for ChamferScorer {
    fn default() -> Self {
        Self::new(DEFAULT_TRUNCATION_PX)
    }
}

impl ChamferScorer {
    /// A scorer with truncation `truncation_px` and default region settings (mask scale 2).
    pub fn new(truncation_px: f32) -> Self {
        Self {
            truncation_px,
            region_weight: DEFAULT_REGION_WEIGHT,
            region_tolerance_px: DEFAULT_REGION_TOLERANCE_PX,
            crease_weight: DEFAULT_CREASE_WEIGHT,
            crease_spread_px: DEFAULT_CREASE_SPREAD_PX,
            points: Vec::with_capacity(MAX_REGION_POINTS),
            roi: Roi::default(),
            scale: 2,
        }
    }

    /// Mean truncated chamfer distance of the samples, pixels (τ when there are none).
    pub fn chamfer(&self, samples: &[EdgeSample], obs: &Observation) -> f32 {
        let tau = self.truncation_px;
        if samples.is_empty() {
            return tau;
        }
        let mut sum = 0.0f32;
        let mut weight = 0.0f32;
        let at = |u: f32, v: f32| obs.distance_at(round_px(u), round_px(v)).unwrap_or(tau);
        let h = self.crease_spread_px.max(0.0);
        for s in samples {
            let (u, v) = (s.uv[0], s.uv[1]);
            let (d, w) = if s.silhouette {
                (at(u, v), 1.0)
            } else if h > 0.0 {
                let [nx, ny] = s.normal;
                (
                    0.5 * (at(u + h * nx, v + h * ny) + at(u - h * nx, v - h * ny)),
                    self.crease_weight,
                )
            } else {
                (at(u, v), self.crease_weight)
            };
            sum += w * d.min(tau);
            weight += w;
        }
        if weight > 0.0 {
            sum / weight
        } else {
            tau
        }
    }

    /// Share (0..=1) of the prepared observed edge pixels not explained by the rendered mask.
    /// `target` must have the region and scale given to [`Scorer::prepare`] (else returns 0).
    pub fn unexplained(&self, target: &RenderTarget) -> f32 {
        if self.points.is_empty() || target.roi() != self.roi || target.scale() != self.scale {
            return 0.0;
        }
        let face = target.face();
        let covered = |i: usize| i != usize::MAX && face[i] != NO_FACE;
        let mut miss = 0usize;
        for p in &self.points {
            let hit = p.iter().any(|&i| covered(i));
            miss += usize::from(!hit);
        }
        miss as f32 / self.points.len() as f32
    }

    /// Prepares the region term for renders into targets of scale `scale` (image pixels per mask pixel).
    pub fn prepare_scaled(&mut self, obs: &Observation, roi: Roi, scale: u32) {
        self.points.clear();
        self.roi = roi;
        self.scale = scale.max(1);
        let s = self.scale as i32;
        let bw = roi.width.div_ceil(self.scale) as usize;
        let index = |x: i32, y: i32| {
            if roi.contains(x, y) {
                ((y - roi.y0) / s) as usize * bw + ((x - roi.x0) / s) as usize
            } else {
                usize::MAX
            }
        };
        let t = self.region_tolerance_px;
        let points = &mut self.points;
        for_sampled_edges(obs, roi, MAX_REGION_POINTS, |x, y| {
            points.push([
                index(x, y),
                index(x - t, y),
                index(x + t, y),
                index(x, y - t),
                index(x, y + t),
            ]);
        });
    }
}

impl Scorer for ChamferScorer {
    fn prepare(&mut self, obs: &Observation, roi: Roi) {
        self.prepare_scaled(obs, roi, self.scale);
    }

    fn score(&mut self, render: &RenderView<'_>, obs: &Observation) -> f32 {
        let chamfer = self.chamfer(render.samples, obs);
        let region = self.unexplained(render.target);
        -(chamfer + self.region_weight * self.truncation_px * region)
    }
}
