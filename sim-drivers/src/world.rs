//! Everything both eyes share: the object and its motion, the occluders, the light, the frame schedule.

use nalgebra::{UnitQuaternion, Vector3};
use posestreamer_hal::StereoCalib;

use crate::config::{DamageParams, SimConfig};
use crate::motion::{Motion, Pose};
use crate::raster::{Instance, Light};
use crate::rng::SplitMix64;
use crate::scene::{occluder_mesh, Background, RenderMesh, Scene};

/// A moving occluder: a board sweeping sideways in front of the object.
#[derive(Clone, Debug)]
pub(crate) struct Occluder {
    mesh: RenderMesh,
    centre: [f64; 3],
    amplitude_m: [f64; 2],
    omega: [f64; 2],
    phase: [f64; 2],
    tilt: UnitQuaternion<f64>,
}

impl Occluder {
    fn pose_at(&self, t: f64) -> Pose {
        let x = self.centre[0] + self.amplitude_m[0] * (self.omega[0] * t + self.phase[0]).sin();
        let y = self.centre[1] + self.amplitude_m[1] * (self.omega[1] * t + self.phase[1]).sin();
        (self.tilt, Vector3::new(x, y, self.centre[2]))
    }
}

fn make_occluders(d: &DamageParams, seed: u64, object_at: [f64; 3]) -> Vec<Occluder> {
    let mut rng = SplitMix64::derive(seed, "occluders", 0);
    (0..d.occluders)
        .map(|_| {
            let grey = rng.uniform(0.05, 0.5) as f32;
            let tint = [
                grey * rng.uniform(0.8, 1.2) as f32,
                grey,
                grey * rng.uniform(0.7, 1.1) as f32,
            ];
            // The sweep passes in front of the object at its depth's line of sight.
            let s = d.occluder_depth_m / object_at[2].max(1e-3);
            let amp = [rng.uniform(0.06, 0.1), rng.uniform(0.0, 0.02)];
            let omega = [
                d.occluder_speed_m_s / amp[0] * rng.uniform(0.5, 1.0),
                rng.uniform(0.5, 2.0),
            ];
            Occluder {
                mesh: occluder_mesh(d.occluder_size_m, tint),
                centre: [
                    object_at[0] * s + rng.uniform(-0.01, 0.01),
                    object_at[1] * s + rng.uniform(-0.02, 0.02),
                    d.occluder_depth_m,
                ],
                amplitude_m: amp,
                omega,
                phase: [
                    rng.uniform(0.0, core::f64::consts::TAU),
                    rng.uniform(0.0, core::f64::consts::TAU),
                ],
                tilt: UnitQuaternion::from_euler_angles(0.0, 0.0, rng.uniform(-0.4, 0.4)),
            }
        })
        .collect()
}

/// The shared, immutable description of the simulated world.
#[derive(Clone, Debug)]
pub(crate) struct World {
    pub cfg: SimConfig,
    pub scene: Scene,
    pub motion: Motion,
    pub occluders: Vec<Occluder>,
    pub background: Background,
    pub light: Light,
    pub duration_us: u64,
    pub frame_count: u64,
}

impl World {
    pub fn new(cfg: SimConfig, scene: Scene) -> Self {
        let duration_us = cfg.duration_us();
        let motion = Motion::new(&cfg.motion, cfg.seed, cfg.seconds);
        let (_, c0) = motion.pose_at_s(0.0);
        let occluders = cfg
            .damage
            .as_ref()
            .map(|d| make_occluders(d, cfg.seed, [c0.x, c0.y, c0.z]))
            .unwrap_or_default();
        let background = Background::new(cfg.seed, &cfg.lighting);
        let light = Light::new(&cfg.lighting);
        let mut w = Self {
            cfg,
            scene,
            motion,
            occluders,
            background,
            light,
            duration_us,
            frame_count: 0,
        };
        let mut k = 0;
        while w.exposure_of(k).1 <= duration_us {
            k += 1;
        }
        w.frame_count = k;
        w
    }

    /// (start, end) of frame `k`'s exposure, µs.
    pub fn exposure_of(&self, k: u64) -> (u64, u64) {
        let start = (k as f64 * 1e6 / self.cfg.rgb.fps).round() as u64;
        (start, start + u64::from(self.cfg.rgb.exposure_us))
    }

    /// Mid-exposure time of frame `k`, µs.
    pub fn frame_time(&self, k: u64) -> u64 {
        self.exposure_of(k).0 + u64::from(self.cfg.rgb.exposure_us) / 2
    }

    /// Illumination factor at `t_us`.
    pub fn illumination(&self, t_us: u64) -> f64 {
        let l = &self.cfg.lighting;
        l.illumination * (l.illumination_log_rate_per_s * t_us as f64 * 1e-6).exp()
    }

    /// True when the whole image changes over time (an illumination ramp).
    pub fn global_change(&self) -> bool {
        self.cfg.lighting.illumination_log_rate_per_s != 0.0
    }

    /// The meshes placed for an eye at `eye_x` metres along the left camera's x, at `t_us`.
    pub fn instances(&self, t_us: u64, eye_x: f64) -> Vec<Instance<'_>> {
        let t = t_us as f64 * 1e-6;
        let shift = Vector3::new(eye_x, 0.0, 0.0);
        let mut v = Vec::with_capacity(1 + self.occluders.len());
        let (r, p) = self.motion.pose_at_s(t);
        v.push(Instance {
            mesh: &self.scene.object,
            rot: r.to_rotation_matrix().into_inner(),
            trans: p - shift,
            mask_value: 1.0,
        });
        for o in &self.occluders {
            let (r, p) = o.pose_at(t);
            v.push(Instance {
                mesh: &o.mesh,
                rot: r.to_rotation_matrix().into_inner(),
                trans: p - shift,
                mask_value: 0.0,
            });
        }
        v
    }

    /// The background radiance of an eye (full frame, linear RGB, before the illumination factor).
    pub fn background_image(&self, calib: &StereoCalib, eye_x: f64) -> Vec<[f32; 3]> {
        let z = self.background.depth_m;
        let l = &self.light;
        // The plane faces the camera: normal (0, 0, −1).
        let shade = l.ambient + l.diffuse * (-l.dir.z).max(0.0);
        let mut out = Vec::with_capacity(calib.width as usize * calib.height as usize);
        for v in 0..calib.height {
            for u in 0..calib.width {
                let x = (f64::from(u) - calib.cx) * z / calib.fx + eye_x;
                let y = (f64::from(v) - calib.cy) * z / calib.fy;
                let a = self.background.albedo_at(x, y);
                out.push(a.map(|c| (c * shade) as f32));
            }
        }
        out
    }

    /// Largest image displacement (px) of any vertex of the object or an occluder between `t0_us` and
    /// `t1_us`, in the eye at `eye_x`.
    pub fn max_displacement_px(
        &self,
        calib: &StereoCalib,
        t0_us: u64,
        t1_us: u64,
        eye_x: f64,
    ) -> f64 {
        let a = self.instances(t0_us, eye_x);
        let b = self.instances(t1_us, eye_x);
        let mut m = 0.0f64;
        for (ia, ib) in a.iter().zip(&b) {
            for p in &ia.mesh.positions {
                let p = Vector3::from(*p);
                let qa = ia.rot * p + ia.trans;
                let qb = ib.rot * p + ib.trans;
                if qa.z < crate::raster::NEAR_M || qb.z < crate::raster::NEAR_M {
                    continue;
                }
                let du = calib.fx * (qb.x / qb.z - qa.x / qa.z);
                let dv = calib.fy * (qb.y / qb.z - qa.y / qa.z);
                m = m.max((du * du + dv * dv).sqrt());
            }
        }
        m
    }
}
