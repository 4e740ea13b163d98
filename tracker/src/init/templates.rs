//! Precomputed edge templates of the grid rotations, for a render-free first pass of the search.
//!
//! At construction every grid rotation `Q` is rendered once at a canonical pose (object centre on
//! the optical axis at a reference distance) and its edge samples are kept as offsets from the
//! projected centre (fixed point, at most `max_points` per template, silhouette samples first).
//! At initialisation a template stands for the rotation `R_c · Q` at the measured centre `c`, where
//! `R_c` turns the optical axis onto the ray through `c`: the object is then seen along the same
//! line of sight as in the template, so its projection is the template's seen through a rotated
//! camera (a homography) and scaled by the ratio of distances. Only the scale is approximate (the
//! object's depth extent is not rescaled), which the exact re-score of the best few absorbs.

use alloc::vec::Vec;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::model::Mesh;
use crate::raster::{round_px, Camera, Passes, Rasterizer, RenderTarget};
use crate::rpf::Observation;

/// Template offsets are stored in units of 1 / `SUBPIXEL` pixel.
const SUBPIXEL: f32 = 16.0;
/// The running cost is compared with the caller's bound every this many samples.
const EARLY_OUT_EVERY: usize = 8;
/// Where a template sample behind the camera lands, pixels: outside any image, even shifted.
const BEHIND_PX: i32 = -1 << 20;
/// Share of the render region the object's diameter spans at the reference distance.
const REFERENCE_FILL: f64 = 0.5;

/// Edge templates of a rotation grid: `rotations × max_points` offsets, sized at construction.
#[derive(Clone, Debug)]
pub struct EdgeTemplates {
    /// Offsets from the projected centre at the reference distance, 1/`SUBPIXEL` pixels;
    /// template `j` owns `points[j * max_points..]`, silhouette samples first.
    points: Vec<[i16; 2]>,
    /// Per template: samples kept, and how many of them (the first) are on the silhouette.
    counts: Vec<(u16, u16)>,
    max_points: usize,
    /// Distance of the object centre from the camera in the templates, metres.
    reference_m: f64,
}

/// How [`EdgeTemplates::chamfer`] weighs a template's samples.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TemplateCost {
    /// Distances are truncated here, pixels.
    pub truncation_px: f32,
    /// Weight of a crease sample (a silhouette sample weighs 1).
    pub crease_weight: f32,
    /// Every `stride`-th sample only (1: all; more: a cheaper, coarser cost).
    pub stride: usize,
}

/// How the templates land in the image for one centre: the homography from template offsets
/// (pixels) to image pixels, and the rotation that turns the optical axis onto the centre's ray.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Placement {
    h: [[f32; 3]; 3],
    /// Rotation of the template frame into the camera frame (`R_c`).
    pub view: UnitQuaternion<f64>,
}

/// The rotation that turns the optical axis onto the ray through `centre_cam_m` (`R_c`: a
/// template stands for `R_c · Q` at that centre).
pub(crate) fn line_of_sight(centre_cam_m: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::z(), centre_cam_m)
        .unwrap_or_else(UnitQuaternion::identity)
}

impl EdgeTemplates {
    /// Heap bytes per stored template point.
    pub const BYTES_PER_POINT: usize = core::mem::size_of::<[i16; 2]>();

    /// Renders one template per rotation of `rotations` (allocates `rotations × max_points` offsets).
    ///
    /// `raster` and `target` are scratch (the target's region is moved); `roi_px` is the side of
    /// the render region in use, which sets the reference distance (the object's diameter spans
    /// half of it).
    pub fn new(
        rotations: &[UnitQuaternion<f64>],
        mesh: &Mesh,
        camera: &Camera,
        raster: &mut Rasterizer,
        target: &mut RenderTarget,
        roi_px: u32,
        max_points: usize,
    ) -> Self {
        let max_points = max_points.clamp(1, usize::from(u16::MAX));
        let focal = f64::from(camera.fx.max(camera.fy));
        let reference_m = (focal * mesh.diameter_m() / (REFERENCE_FILL * f64::from(roi_px)))
            .max(4.0 * mesh.radius_m())
            .max(1.0e-3);
        let mut points = alloc::vec![[0i16; 2]; rotations.len() * max_points];
        let mut counts = alloc::vec![(0u16, 0u16); rotations.len()];
        let (cx, cy) = (camera.cx, camera.cy);
        let translation = Translation3::new(0.0, 0.0, reference_m);
        let placed = target
            .set_roi(camera.region_around(&translation.vector, roi_px))
            .is_ok();
        let fixed = |x: f32| {
            let v = libm::roundf(x * SUBPIXEL);
            v.clamp(f32::from(i16::MIN), f32::from(i16::MAX)) as i16
        };
        for (j, q) in rotations.iter().enumerate() {
            if !placed {
                break;
            }
            raster.render(
                mesh,
                &Isometry3::from_parts(translation, *q),
                camera,
                target,
                Passes::SCORE,
            );
            let samples = raster.samples();
            let n = samples.len();
            let keep = n.min(max_points);
            let out = &mut points[j * max_points..(j + 1) * max_points];
            let mut written = 0usize;
            // Evenly spread picks, silhouette ones first, then creases.
            for pass_silhouette in [true, false] {
                for k in 0..keep {
                    let s = &samples[k * n / keep];
                    if s.silhouette == pass_silhouette {
                        out[written] = [fixed(s.uv[0] - cx), fixed(s.uv[1] - cy)];
                        written += 1;
                    }
                }
                if pass_silhouette {
                    counts[j].1 = written as u16;
                }
            }
            counts[j].0 = written as u16;
        }
        Self {
            points,
            counts,
            max_points,
            reference_m,
        }
    }

    /// Templates held (one per grid rotation).
    pub fn len(&self) -> usize {
        self.counts.len()
    }

    /// True when there are no templates.
    pub fn is_empty(&self) -> bool {
        self.counts.is_empty()
    }

    /// Distance of the object centre from the camera in the templates, metres.
    pub fn reference_m(&self) -> f64 {
        self.reference_m
    }

    /// Most samples a template keeps.
    pub(crate) fn max_points(&self) -> usize {
        self.max_points
    }

    /// Heap bytes of the stored templates.
    pub fn bytes(&self) -> usize {
        self.points.len() * core::mem::size_of::<[i16; 2]>()
            + self.counts.len() * core::mem::size_of::<(u16, u16)>()
    }

    /// Where the templates land for an object centred at `centre_cam_m` (camera frame, metres, in
    /// front of the camera).
    pub(crate) fn placement(&self, camera: &Camera, centre_cam_m: &Vector3<f64>) -> Placement {
        let distance = centre_cam_m.norm();
        let view = line_of_sight(centre_cam_m);
        // Template offset (ox, oy) → ray (s·ox/fx, s·oy/fy, 1) in the template frame, rotated
        // into the camera and projected: image = K · R_c · diag(s/fx, s/fy, 1) · (ox, oy, 1).
        let s = self.reference_m / distance;
        let (fx, fy) = (f64::from(camera.fx), f64::from(camera.fy));
        let k = Matrix3::new(
            fx,
            0.0,
            f64::from(camera.cx),
            0.0,
            fy,
            f64::from(camera.cy),
            0.0,
            0.0,
            1.0,
        );
        let scale = Matrix3::from_diagonal(&Vector3::new(
            s / fx / f64::from(SUBPIXEL),
            s / fy / f64::from(SUBPIXEL),
            1.0,
        ));
        let m = k * view.to_rotation_matrix().matrix() * scale;
        let mut h = [[0.0f32; 3]; 3];
        for (r, row) in h.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = m[(r, c)] as f32;
            }
        }
        Placement { h, view }
    }

    /// Truncated chamfer cost of template `j` placed by `at`: the weighted mean of
    /// `min(DT, truncation_px)` over its samples, pixels (creases weighted `crease_weight`;
    /// `truncation_px` when empty), as [`crate::rpf::score::ChamferScorer::chamfer`] computes it.
    /// Stops early and returns a cost above `bound` once the cost is sure to exceed it (every
    /// term is ≥ 0); pass `f32::INFINITY` for the exact cost.
    pub(crate) fn chamfer(
        &self,
        j: usize,
        at: &Placement,
        obs: &Observation,
        cost: &TemplateCost,
        bound: f32,
    ) -> f32 {
        let Some(samples) = self.samples(j, cost.stride) else {
            return cost.truncation_px;
        };
        chamfer_of(samples, cost, bound, |p| {
            truncated_distance(obs, at.pixel(p), cost.truncation_px)
        })
    }

    /// Template `j`'s samples placed by `at` and rounded to pixels, every `stride`-th, into the
    /// front of `out` (a sample behind the camera lands far outside the image): how many.
    pub(crate) fn project(
        &self,
        j: usize,
        at: &Placement,
        stride: usize,
        out: &mut [[i32; 2]],
    ) -> usize {
        let Some(samples) = self.samples(j, stride) else {
            return 0;
        };
        out.iter_mut()
            .zip(samples.points.iter().step_by(samples.stride))
            .map(|(o, p)| *o = at.pixel(p))
            .count()
    }

    /// As [`EdgeTemplates::chamfer`], for template `j`'s samples already projected by
    /// [`EdgeTemplates::project`] (with the same stride) and moved by `shift` pixels: a template
    /// placed at a centre moved across the line of sight by that much lands there, up to the
    /// small turn of the line of sight, which the exact re-score absorbs.
    pub(crate) fn chamfer_projected(
        &self,
        j: usize,
        projected: &[[i32; 2]],
        shift: [i32; 2],
        obs: &Observation,
        cost: &TemplateCost,
        bound: f32,
    ) -> f32 {
        let Some(samples) = self.samples(j, cost.stride) else {
            return cost.truncation_px;
        };
        let mut next = projected.iter();
        chamfer_of(samples, cost, bound, |_| match next.next() {
            Some(&[x, y]) => {
                truncated_distance(obs, [x + shift[0], y + shift[1]], cost.truncation_px)
            }
            None => cost.truncation_px,
        })
    }

    /// Template `j`'s stored samples, read every `stride`-th (`None`: no such template).
    fn samples(&self, j: usize, stride: usize) -> Option<Samples<'_>> {
        let &(n, n_sil) = self.counts.get(j)?;
        let stride = stride.max(1);
        let (n, n_sil) = (usize::from(n), usize::from(n_sil));
        // Samples k = 0, stride, 2·stride, …: the silhouette's come first.
        let (taken, taken_sil) = (n.div_ceil(stride), n_sil.div_ceil(stride));
        Some(Samples {
            points: &self.points[j * self.max_points..j * self.max_points + n],
            stride,
            taken,
            taken_sil,
        })
    }
}

/// The samples of one template that a cost reads.
struct Samples<'a> {
    points: &'a [[i16; 2]],
    stride: usize,
    /// Samples read, and of those the first `taken_sil` are on the silhouette.
    taken: usize,
    taken_sil: usize,
}

/// The observation's distance at pixel `(x, y)`, capped at `truncation_px` (which it also is
/// outside the image).
fn truncated_distance(obs: &Observation, [x, y]: [i32; 2], truncation_px: f32) -> f32 {
    let (w, h) = (obs.width() as i32, obs.height() as i32);
    if x < 0 || y < 0 || x >= w || y >= h {
        return truncation_px;
    }
    obs.distance()[y as usize * w as usize + x as usize].min(truncation_px)
}

/// The weighted mean of `distance(sample)` over `samples` (silhouette 1, creases
/// `crease_weight`), with [`EdgeTemplates::chamfer`]'s early exit above `bound`.
fn chamfer_of(
    samples: Samples<'_>,
    cost: &TemplateCost,
    bound: f32,
    mut distance: impl FnMut(&[i16; 2]) -> f32,
) -> f32 {
    let weight =
        samples.taken_sil as f32 + cost.crease_weight * (samples.taken - samples.taken_sil) as f32;
    if weight <= 0.0 {
        return cost.truncation_px;
    }
    let limit = bound * weight;
    let mut sum = 0.0f32;
    for (m, p) in samples.points.iter().step_by(samples.stride).enumerate() {
        let d = distance(p);
        sum += if m < samples.taken_sil {
            d
        } else {
            cost.crease_weight * d
        };
        if m % EARLY_OUT_EVERY == EARLY_OUT_EVERY - 1 && sum > limit {
            return sum / weight;
        }
    }
    sum / weight
}

impl Placement {
    /// The pixel a template offset (1/`SUBPIXEL` pixels) lands on; far outside any image when
    /// it is behind the camera.
    fn pixel(&self, p: &[i16; 2]) -> [i32; 2] {
        let h = &self.h;
        let (ox, oy) = (f32::from(p[0]), f32::from(p[1]));
        let z = h[2][0] * ox + h[2][1] * oy + h[2][2];
        if z <= 0.0 {
            return [BEHIND_PX; 2];
        }
        let inv = 1.0 / z;
        [
            round_px((h[0][0] * ox + h[0][1] * oy + h[0][2]) * inv),
            round_px((h[1][0] * ox + h[1][1] * oy + h[1][2]) * inv),
        ]
    }
}
