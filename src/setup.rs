//! Turns a validated board profile into the tracker's configuration, and the std clock the tracker's
//! stage timings use.

use posestreamer_tracker::amq::AmqBlend;
use posestreamer_tracker::budget::{Budgets, OverrunPolicy};
use posestreamer_tracker::pipeline::TrackerConfig;
use posestreamer_tracker::rpf::Distribution;

use nalgebra::{Isometry3, Translation3};
use posestreamer_drivers::mesh::MeshData;
use posestreamer_hal::StereoCalib;
use posestreamer_sim::{GroundTruth, MotionParams, SceneKind, SimConfig};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::pipeline::Tracker;
use posestreamer_tracker::symmetry::Symmetry;

use crate::cmd::CmdError;
use crate::metrics::TimedPose;
use crate::profile::{self, Profile};

/// The simulated rig a profile describes (`[sim]`, `[sensors]` frame rate and exposure,
/// `[calibration]`), with the scene and seed optionally overridden; validated.
pub fn sim_config(
    profile: &Profile,
    scene: Option<&str>,
    seed: Option<u64>,
    seconds: f64,
) -> Result<SimConfig, CmdError> {
    let scene: SceneKind = scene.unwrap_or(&profile.sim.scene).parse()?;
    let mut cfg = SimConfig::new(scene, seed.unwrap_or(profile.sim.seed))
        .with_seconds(seconds)
        .with_calib(profile.calibration.to_hal());
    cfg.rgb.fps = profile.sensors.rgb_fps;
    cfg.rgb.exposure_us = profile.sensors.rgb_exposure_us;
    cfg.events.contrast_threshold = profile.sim.contrast_threshold;
    cfg.events.contrast_sigma = profile.sim.contrast_sigma;
    cfg.events.refractory_us = profile.sim.refractory_us;
    cfg.events.noise_rate_hz = profile.sim.noise_rate_hz;
    if let MotionParams::Pendulum(p) = &mut cfg.motion {
        p.swing_azimuth_rad = profile.sim.pendulum_azimuth_deg.to_radians();
    }
    if let Some(d) = &mut cfg.damage {
        d.occluders = profile.sim.occluders;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// The tracker configuration a profile describes (every `[tracker]` and `[budget]` key).
pub fn tracker_config(p: &Profile) -> TrackerConfig {
    let t = &p.tracker;
    let mut c = TrackerConfig::default();
    let m = &mut c.m3d;
    m.max_features = t.max_features as usize;
    m.min_features = t.min_features as usize;
    m.feature_min_distance_px = t.feature_min_distance_px as f32;
    m.pyramid_levels = t.pyramid_levels as usize;
    m.lk_window_px = t.lk_window_px as usize;
    m.lk_iterations = t.lk_iterations;
    m.lk_epsilon_px = t.lk_epsilon_px as f32;
    m.lk_fb_threshold_px = t.lk_fb_threshold_px as f32;
    m.cluster_lambda = t.cluster_lambda as f32;
    m.cluster_tau = t.cluster_tau as f32;
    m.depth_min_m = t.depth_min_m;
    m.depth_max_m = t.depth_max_m;
    m.event_window_max_events = t.event_window_max_events as usize;
    m.stereo_max_points = m.stereo_max_points.min(m.max_features);
    c.rpf.hypotheses = t.rpf_hypotheses as usize;
    c.rpf.distribution = match t.rpf_distribution {
        profile::RpfDistribution::Uniform => Distribution::Uniform,
        profile::RpfDistribution::Gaussian => Distribution::Gaussian,
        profile::RpfDistribution::Laplace => Distribution::Laplace,
        profile::RpfDistribution::Beta => Distribution::Beta,
        profile::RpfDistribution::Stratified => Distribution::Stratified,
    };
    c.rpf.roi_px = t.rpf_roi_px;
    c.rpf.refine_iterations = t.rpf_refine_iterations;
    c.rpf.seed = t.seed;
    c.init.rotation_samples = t.init_rotation_samples as usize;
    c.amq_len = t.amq_len as usize;
    c.amq_alpha = t.amq_alpha;
    c.amq_blend = match t.amq_blend {
        profile::AmqBlend::Manifold => AmqBlend::Manifold,
        profile::AmqBlend::Euler => AmqBlend::Euler,
    };
    c.rpf_every_k = t.rpf_every_k;
    c.rpf.multistart_every_k = t.rpf_multistart_every_k;
    c.lost_min_confidence = t.lost_min_confidence;
    c.lost_max_jump_m = t.lost_max_jump_m;
    c.event_window_us = u64::from(t.event_window_us);
    c.event_look_back_us = u64::from(t.event_look_back_us);
    c.challenge_every_k = t.challenge_every_k;
    c.challenge_margin_px = t.challenge_margin_px;
    c.rpf.stereo_weight = t.stereo_refine_weight;
    let b = &p.budget;
    c.budgets = Budgets {
        stage_us: [b.events_us, b.m3d_us, b.amq_us, b.rpf_us],
        step_us: b.step_us,
        policy: match b.policy {
            profile::OverrunPolicy::Report => OverrunPolicy::Report,
            profile::OverrunPolicy::Degrade => OverrunPolicy::Degrade,
        },
    };
    c
}

/// The tracker for a model read from a file (`MeshData`, metres) with its symmetry.
pub fn build_tracker(
    config: TrackerConfig,
    calib: StereoCalib,
    mesh: &MeshData,
    symmetry: Symmetry,
) -> Result<Tracker, CmdError> {
    let model = Mesh::from_triangles(&mesh.positions, &mesh.triangles, symmetry);
    let model = match &mesh.face_colors {
        Some(colours) => model.and_then(|m| m.with_face_colours(colours)),
        None => model,
    };
    let mesh = model.map_err(|e| format!("object model: {e}"))?;
    Ok(Tracker::new(config, calib, &mesh)?)
}

/// The simulator's ground truth on its grid (1 kHz plus the frame times), for scoring only.
pub fn truth_poses(truth: &GroundTruth) -> Vec<TimedPose> {
    truth
        .truth_times()
        .iter()
        .map(|&t| {
            let (r, p) = truth.pose_at(t);
            TimedPose {
                t_us: t,
                pose: Isometry3::from_parts(Translation3::from(p), r),
            }
        })
        .collect()
}

/// A monotonic clock in µs since its creation, from `std::time::Instant`.
#[derive(Clone, Copy, Debug)]
pub struct StdClock {
    origin: std::time::Instant,
}

impl StdClock {
    /// A clock whose zero is now.
    pub fn new() -> Self {
        Self {
            origin: std::time::Instant::now(),
        }
    }
}

impl Default for StdClock {
    fn default() -> Self {
        Self::new()
    }
}

impl posestreamer_hal::Clock for StdClock {
    fn now_us(&mut self) -> u64 {
        u64::try_from(self.origin.elapsed().as_micros()).unwrap_or(u64::MAX)
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use posestreamer_sim::Motion;

    /// Scene b's centre depth over its first 2 s, least and greatest, metres.
    fn pendulum_depth_range(azimuth_deg: f64) -> (f64, f64) {
        let mut p = Profile::default();
        p.sim.pendulum_azimuth_deg = azimuth_deg;
        let cfg = sim_config(&p, Some("b"), Some(3), 2.0).expect("valid profile");
        let m = Motion::new(&cfg.motion, cfg.seed, cfg.seconds);
        (0..=2000)
            .map(|ms| m.pose_at_s(f64::from(ms) * 1e-3).1.z)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| {
                (lo.min(z), hi.max(z))
            })
    }

    #[test]
    fn the_pendulum_azimuth_swings_scene_b_in_depth() {
        // The default keeps the object at the pivot's depth (every built-in scene does).
        let (lo, hi) = pendulum_depth_range(0.0);
        assert!(hi - lo < 1e-9, "depth {lo}..{hi} m at azimuth 0");
        // At 60° the release point (string 0.2 m at 0.9 rad) lies 0.2 · sin 0.9 · sin 60° = 0.136 m
        // behind the pivot's 0.45 m, and half a swing later (damped to about 0.79 rad) 0.123 m in
        // front of it.
        let (lo, hi) = pendulum_depth_range(60.0);
        assert!(lo < 0.34 && hi > 0.58, "depth {lo}..{hi} m at azimuth 60°");
    }

    #[test]
    fn the_profile_sets_scene_cs_occluders() {
        let occluders = |n: u32, scene: &str| {
            let mut p = Profile::default();
            p.sim.occluders = n;
            sim_config(&p, Some(scene), Some(3), 1.0)
                .expect("valid profile")
                .damage
                .map(|d| d.occluders)
        };
        assert_eq!(occluders(2, "c"), Some(2));
        assert_eq!(occluders(0, "c"), Some(0));
        assert_eq!(occluders(5, "c"), Some(5));
        // Scenes a and b have no damage to set.
        assert_eq!(occluders(0, "a"), None);
    }
}
