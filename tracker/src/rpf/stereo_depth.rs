//! Stereo depth along the ray: a 1-D search that moves a refined pose along the left camera's ray
//! until the model's edges land on the right camera's observation.
//!
//! Why: the left-eye refinement pins rotation and the image position well, but depth only through
//! the object's apparent size, and edges just inside the silhouette pull that size down (a Rubik's
//! cube's black border around the stickers makes the strongest edges ~1 mm inside the outline: the
//! left-only depth comes out about +10 mm, measured on scene a). Along the left ray the left image
//! does not change except in scale, while the right image shifts by the disparity `f·b/z`; an
//! inward bias on opposite sides of the outline cancels in that shift, so the right eye measures
//! depth nearly unbiased (+2 to +3 mm on the same windows).
//!
//! Cost: one render in the right camera, then per candidate depth a projection of the edge samples
//! and a lookup in the right observation's distance transform; no allocation after construction.

use alloc::vec::Vec;

use nalgebra::{Isometry3, Translation3, Vector3};
use posestreamer_hal::StereoCalib;

use super::observation::Observation;
use crate::model::Mesh;
use crate::raster::{Camera, Passes, Rasterizer, RenderTarget};

/// Parameters of [`StereoDepth`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoDepthConfig {
    /// Search half-range along the ray, metres.
    pub range_m: f64,
    /// When the best depth of the `± range_m` search lies at its end, the coarse search goes on in
    /// that direction up to this far from the pose, metres (no further than `range_m`: none). An
    /// untextured object's left-eye depth is off by more than `range_m` on 5–13 % of the steps
    /// (measured on the L-block and the wedge, against 1 % for the cube); a wider search from the
    /// start picked wrong depths in the cluttered right views of the pendulum scene instead.
    pub extended_range_m: f64,
    /// Coarse step of the search, metres.
    pub coarse_step_m: f64,
    /// Fine step around the coarse minimum, metres.
    pub fine_step_m: f64,
    /// Distances beyond this count as this, pixels.
    pub truncation_px: f32,
    /// The shift is taken only when the right view's mean distance at the best depth is below this,
    /// pixels (the right eye must see the object).
    pub max_cost_px: f32,
    /// The shift is taken only when the right view singles out its depth by at least this much
    /// ([`DepthFix::contrast_px`]): below 0.4 px a cluttered right view (dense events around the
    /// object) made the depth worse about as often as better, measured on scenes a and b.
    pub min_contrast_px: f32,
    /// Fewest model edge samples visible in the right view for a search.
    pub min_samples: usize,
    /// Side of the right-view render region, pixels.
    pub roi_px: u32,
    /// Most model edge samples.
    pub max_samples: usize,
}

impl Default for StereoDepthConfig {
    fn default() -> Self {
        Self {
            range_m: 0.03,
            extended_range_m: 0.08,
            coarse_step_m: 0.002,
            fine_step_m: 0.00025,
            truncation_px: 8.0,
            max_cost_px: 2.5,
            min_contrast_px: 0.4,
            min_samples: 24,
            roi_px: 160,
            max_samples: 256,
        }
    }
}

impl StereoDepthConfig {
    /// Farthest depth shift the search can try, metres (where the right view must be observed).
    pub fn reach_m(&self) -> f64 {
        self.range_m.max(self.extended_range_m)
    }
}

/// A depth correction found by [`StereoDepth::search`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthFix {
    /// The pose moved along the left ray, object → left camera.
    pub pose: Isometry3<f64>,
    /// How far it moved along the ray (positive = farther), metres.
    pub shift_m: f64,
    /// Mean truncated distance of the right view at the new depth, pixels.
    pub cost_px: f32,
    /// The same at the pose given, pixels.
    pub cost_before_px: f32,
    /// Mean cost over the coarse search minus the best: how sharply the right view singles out
    /// one depth (a cluttered view is flat everywhere), pixels.
    pub contrast_px: f32,
}

/// The right-eye depth search with its buffers, sized for one mesh and calibration.
#[derive(Clone, Debug)]
pub struct StereoDepth {
    config: StereoDepthConfig,
    /// The right camera's centre in the left camera frame, metres.
    right_centre: Vector3<f64>,
    camera: Camera,
    raster: Rasterizer,
    target: RenderTarget,
    /// Object-frame points of the edge samples visible in the right view.
    points: Vec<Vector3<f64>>,
}

impl StereoDepth {
    /// Buffers for `mesh` and `calib` (the right camera shares the left intrinsics).
    pub fn new(config: StereoDepthConfig, calib: StereoCalib, mesh: &Mesh) -> Self {
        let max_samples = config.max_samples.max(1);
        let roi = config.roi_px.max(8);
        Self {
            config,
            right_centre: Vector3::new(calib.baseline_m, 0.0, 0.0),
            camera: Camera::from_calib(&calib),
            raster: Rasterizer::new(mesh, max_samples),
            target: RenderTarget::new(roi, roi),
            points: Vec::with_capacity(max_samples),
        }
    }

    /// Renders `mesh` at `pose` (object → left camera) in the right camera, its region centred on
    /// the object there; `None` when the pose is not finite and in front of the camera or the
    /// region does not fit. The samples are then `self.raster.samples()`.
    fn render_in_right(&mut self, mesh: &Mesh, pose: &Isometry3<f64>) -> Option<()> {
        let t = pose.translation.vector - self.right_centre;
        if !(t.iter().all(|v| v.is_finite()) && t.z > 0.0) {
            return None;
        }
        self.target
            .set_roi(self.camera.region_around(&t, self.config.roi_px.max(8)))
            .ok()?;
        self.raster.render(
            mesh,
            &Isometry3::from_parts(Translation3::from(t), pose.rotation),
            &self.camera,
            &mut self.target,
            Passes::SCORE,
        );
        Some(())
    }

    /// Mean truncated distance of `pose`'s edge samples in the right view `right` (pose: object →
    /// left camera), pixels; `None` when fewer than `min_samples` are visible there. One render.
    pub fn cost(&mut self, mesh: &Mesh, pose: &Isometry3<f64>, right: &Observation) -> Option<f32> {
        self.render_in_right(mesh, pose)?;
        let c = &self.config;
        let samples = self.raster.samples();
        if samples.len() < c.min_samples {
            return None;
        }
        let sum: f32 = samples
            .iter()
            .map(|s| {
                right
                    .sample_bilinear(s.uv[0], s.uv[1])
                    .map_or(c.truncation_px, |(d, _)| d.min(c.truncation_px))
            })
            .sum();
        Some(sum / samples.len() as f32)
    }

    /// Moves `pose` (object → left camera) along the left ray to where its edges best match `right`
    /// (the right camera's observation); `None` when the right view cannot decide (too few visible
    /// edges, the object off the right image, the best match poor, not distinct or at the end of
    /// the range).
    pub fn search(
        &mut self,
        mesh: &Mesh,
        pose: &Isometry3<f64>,
        right: &Observation,
    ) -> Option<DepthFix> {
        let c = &self.config;
        let t = pose.translation.vector;
        let dist = t.norm();
        if !(dist.is_finite() && t.z > 0.0 && c.coarse_step_m > 0.0 && c.fine_step_m > 0.0) {
            return None;
        }
        let to_right = self.right_centre;
        self.render_in_right(mesh, pose)?;
        let c = &self.config;
        self.points.clear();
        for s in self.raster.samples() {
            if self.points.len() == self.points.capacity() {
                break;
            }
            let p = Vector3::new(
                f64::from(s.p_obj[0]),
                f64::from(s.p_obj[1]),
                f64::from(s.p_obj[2]),
            );
            self.points.push(pose.rotation * p);
        }
        if self.points.len() < c.min_samples {
            return None;
        }
        let ray = t / dist;
        let cost_at = |shift: f64| -> f32 {
            let centre = t + ray * shift - to_right;
            let mut sum = 0.0f32;
            for q in &self.points {
                let p = q + centre;
                let d = if p.z <= 0.0 {
                    c.truncation_px
                } else {
                    let x = self.camera.fx * (p.x / p.z) as f32 + self.camera.cx;
                    let y = self.camera.fy * (p.y / p.z) as f32 + self.camera.cy;
                    right
                        .sample_bilinear(x, y)
                        .map_or(c.truncation_px, |(d, _)| d.min(c.truncation_px))
                };
                sum += d;
            }
            sum / self.points.len() as f32
        };
        let steps = libm::floor(c.range_m / c.coarse_step_m) as i32;
        let mut best = (0.0f64, cost_at(0.0));
        let cost_before = best.1;
        let mut best_k = 0;
        let mut sum = best.1;
        for k in -steps..=steps {
            if k == 0 {
                continue;
            }
            let s = f64::from(k) * c.coarse_step_m;
            let cost = cost_at(s);
            sum += cost;
            if cost < best.1 {
                best = (s, cost);
                best_k = k;
            }
        }
        // A minimum at the end of the range is no minimum: the right view does not bracket it.
        let mut count = 2 * steps + 1;
        if best_k.abs() == steps {
            let last = libm::floor(c.extended_range_m / c.coarse_step_m) as i32;
            let dir = best_k.signum();
            for k in steps + 1..=last {
                let s = f64::from(k * dir) * c.coarse_step_m;
                let cost = cost_at(s);
                sum += cost;
                count += 1;
                if cost < best.1 {
                    best = (s, cost);
                    best_k = k * dir;
                }
            }
            if best_k.abs() >= steps.max(last) {
                return None;
            }
        }
        let contrast = sum / count as f32 - best.1;
        let centre = best.0;
        let fine = libm::floor(c.coarse_step_m / c.fine_step_m) as i32;
        for k in -fine..=fine {
            let s = centre + f64::from(k) * c.fine_step_m;
            let cost = cost_at(s);
            if cost < best.1 {
                best = (s, cost);
            }
        }
        if best.1 > c.max_cost_px || contrast < c.min_contrast_px {
            return None;
        }
        Some(DepthFix {
            pose: Isometry3::from_parts(Translation3::from(t + ray * best.0), pose.rotation),
            shift_m: best.0,
            cost_px: best.1,
            cost_before_px: cost_before,
            contrast_px: contrast,
        })
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::rpf::test::{along_ray, right_eye_observation, true_pose, CALIB};

    /// The test cube at its true pose, the right eye's observation of it and a default search.
    fn cube_seen_by_the_right_eye() -> (Mesh, Isometry3<f64>, Observation, StereoDepth) {
        let mesh = Mesh::cube(0.057);
        let truth = true_pose();
        let right = right_eye_observation(&mesh, &truth);
        let sd = StereoDepth::new(StereoDepthConfig::default(), CALIB, &mesh);
        (mesh, truth, right, sd)
    }

    #[test]
    fn recovers_a_depth_error_along_the_ray_from_the_right_view() {
        let (mesh, truth, right, mut sd) = cube_seen_by_the_right_eye();
        for err in [-0.02, -0.008, 0.0, 0.005, 0.015] {
            let t = truth.translation.vector;
            let moved = along_ray(&truth, err);
            let fix = sd.search(&mesh, &moved, &right).unwrap();
            let e = (fix.pose.translation.vector - t).norm();
            assert!(e < 0.001, "start {err} m: {e} m off");
            assert!(fix.cost_px <= fix.cost_before_px);
        }
    }

    /// The right view tells a wrong scale apart: the model 1.5 × as far along the same left ray
    /// (it then covers two thirds of the cube's outline in the left image) misses the right eye's
    /// edges by the disparity change (44 against 66 px).
    #[test]
    fn right_view_cost_is_low_at_the_truth_and_high_at_a_wrong_scale() {
        let (mesh, truth, right, mut sd) = cube_seen_by_the_right_eye();
        let at_truth = sd.cost(&mesh, &truth, &right).unwrap();
        let t = truth.translation.vector;
        let far = along_ray(&truth, 0.5 * t.norm());
        let at_far = sd.cost(&mesh, &far, &right).unwrap();
        assert!(at_truth < 0.5, "{at_truth} px at the truth");
        assert!(at_far > 4.0, "{at_far} px at 1.5 × the depth");
        let empty = Observation::new(CALIB.width, CALIB.height);
        assert_eq!(sd.cost(&mesh, &truth, &empty), Some(8.0));
        let behind = Isometry3::from_parts(Translation3::new(0.0, 0.0, -0.5), truth.rotation);
        assert_eq!(sd.cost(&mesh, &behind, &right), None);
    }

    #[test]
    fn declines_when_the_right_view_is_empty_or_the_minimum_is_out_of_range() {
        let (mesh, truth, right, mut sd) = cube_seen_by_the_right_eye();
        let empty = Observation::new(CALIB.width, CALIB.height);
        assert!(sd.search(&mesh, &truth, &empty).is_none());
        // Beyond the extended range too.
        let far = along_ray(&truth, 0.1);
        assert!(sd.search(&mesh, &far, &right).is_none());
    }

    #[test]
    fn goes_on_past_the_range_only_when_the_minimum_lies_beyond_it() {
        let mesh = Mesh::cube(0.057);
        let truth = true_pose();
        let right = right_eye_observation(&mesh, &truth);
        let t = truth.translation.vector;
        let config = StereoDepthConfig::default();
        assert!(config.extended_range_m > 0.05 && config.range_m < 0.05);
        let mut sd = StereoDepth::new(config, CALIB, &mesh);
        let mut fixed = StereoDepth::new(
            StereoDepthConfig {
                extended_range_m: 0.0,
                ..config
            },
            CALIB,
            &mesh,
        );
        for err in [-0.05, 0.05] {
            let moved = along_ray(&truth, err);
            let fix = sd.search(&mesh, &moved, &right).unwrap();
            let e = (fix.pose.translation.vector - t).norm();
            assert!(e < 0.001, "start {err} m: {e} m off");
            assert!(fixed.search(&mesh, &moved, &right).is_none());
        }
    }
}
