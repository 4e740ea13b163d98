//! The simulated rig: one shared engine behind the hal frame source, two event sources and the truth.

use std::sync::{Arc, Mutex, MutexGuard};

use nalgebra::{UnitQuaternion, Vector3};
use posestreamer_drivers::mesh::MeshData;
use posestreamer_hal::{
    ErrorType, Event, EventSource, FrameMeta, PixelFormat, PoseFlags, PoseSample, StereoCalib,
    StereoFrameSource, StereoMeta,
};

use crate::config::SimConfig;
use crate::eye::{EyeSim, EyeStats};
use crate::motion::{Motion, Pose};
use crate::raster::{Mode, Raster, Rect};
use crate::rng::{mix, SplitMix64};
use crate::scene::Scene;
use crate::speed::{mean_vertex_speed_px_s, SpeedBinCounts, SPEED_HALF_WINDOW_US};
use crate::world::World;
use crate::SimError;

/// Which camera of the stereo pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Eye {
    /// The reference camera (origin of the pose frame).
    Left,
    /// The camera at +baseline along x.
    Right,
}

impl Eye {
    const fn index(self) -> usize {
        match self {
            Self::Left => 0,
            Self::Right => 1,
        }
    }
}

struct Engine {
    world: World,
    eyes: [EyeSim; 2],
}

type Shared = Arc<Mutex<Engine>>;

fn lock(e: &Shared) -> Result<MutexGuard<'_, Engine>, SimError> {
    e.lock().map_err(|_| SimError::Poisoned)
}

/// A simulated stereo RGB + stereo event rig watching a moving object.
pub struct SimRig {
    engine: Shared,
    calib: StereoCalib,
    scene: Scene,
    truth: GroundTruth,
    cfg: SimConfig,
}

impl SimRig {
    /// Builds the rig (validates the configuration; renders the first instant of both eyes).
    pub fn new(cfg: SimConfig) -> Result<Self, SimError> {
        cfg.validate()?;
        let scene = match &cfg.object {
            Some(mesh) => Scene::from_mesh(mesh.clone())?,
            None => Scene::rubiks_cube(),
        };
        let world = World::new(cfg.clone(), scene.clone());
        let truth = GroundTruth::new(&world);
        let eyes = [EyeSim::new(&world, 0), EyeSim::new(&world, 1)];
        Ok(Self {
            engine: Arc::new(Mutex::new(Engine { world, eyes })),
            calib: cfg.calib,
            scene,
            truth,
            cfg,
        })
    }

    /// The rectified stereo calibration of both pairs.
    pub const fn calib(&self) -> StereoCalib {
        self.calib
    }

    /// The object model (metres, origin at its centre; the cube as 12 triangles with face colours).
    pub const fn model(&self) -> &MeshData {
        self.scene.model()
    }

    /// The scene (model, diameter).
    pub const fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The configuration the rig was built from.
    pub const fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The exact ground truth (a cheap clone).
    pub fn truth(&self) -> GroundTruth {
        self.truth.clone()
    }

    /// Speed bin counts over the RGB frame instants.
    pub fn speed_bin_counts(&self) -> SpeedBinCounts {
        self.truth.speed_bin_counts()
    }

    /// Object coverage (0..=1 per pixel, row-major, full frame) of `eye` at `t_us`, without blur or
    /// noise; occluders hide the object. For tests of the renderer against the truth.
    pub fn render_object_mask(&self, eye: Eye, t_us: u64) -> Result<Vec<f32>, SimError> {
        let e = lock(&self.engine)?;
        let w = &e.world;
        let eye_x = if eye == Eye::Left {
            0.0
        } else {
            self.calib.baseline_m
        };
        let inst = w.instances(t_us, eye_x);
        let full = Rect::full(self.calib.width, self.calib.height);
        let bg = vec![[0.0f32; 3]; full.area()];
        let mut raster = Raster::new(w.cfg.render.samples_per_pixel);
        let mut out = Vec::new();
        raster.render(
            &self.calib,
            &inst,
            &w.light,
            1.0,
            Mode::Mask,
            full,
            &bg,
            0.0,
            &mut out,
        );
        Ok(out.iter().map(|c| c[0]).collect())
    }

    /// Splits the rig into its streams: the stereo frame source, the left and right event sources and
    /// the ground truth. They share one render timeline per eye; a handle that runs ahead buffers the
    /// others' output, and dropping a handle stops its output from being produced.
    pub fn split(self) -> (SimFrames, SimEvents, SimEvents, GroundTruth) {
        let frames = SimFrames {
            engine: Arc::clone(&self.engine),
            calib: self.calib,
            next: 0,
            exposure_us: self.cfg.rgb.exposure_us,
        };
        let left = SimEvents {
            engine: Arc::clone(&self.engine),
            eye: Eye::Left,
            resolution: (self.calib.width as u16, self.calib.height as u16),
            finished: false,
        };
        let right = SimEvents {
            engine: self.engine,
            eye: Eye::Right,
            resolution: left.resolution,
            finished: false,
        };
        (frames, left, right, self.truth)
    }
}

/// The simulated stereo RGB pair (8-bit sRGB-like gamma, `t_us` = mid-exposure).
pub struct SimFrames {
    engine: Shared,
    calib: StereoCalib,
    next: u64,
    exposure_us: u32,
}

impl SimFrames {
    /// Number of frames the sequence holds.
    pub fn frame_count(&self) -> u64 {
        lock(&self.engine).map_or(0, |e| e.world.frame_count)
    }
}

impl ErrorType for SimFrames {
    type Error = SimError;
}

impl StereoFrameSource for SimFrames {
    fn frame_layout(&self) -> FrameMeta {
        FrameMeta {
            width: self.calib.width,
            height: self.calib.height,
            stride: self.calib.width as usize * 3,
            format: PixelFormat::Rgb8,
            t_us: 0,
            exposure_us: 0,
        }
    }

    fn peek_t_us(&mut self) -> Result<Option<u64>, SimError> {
        let e = lock(&self.engine)?;
        Ok((self.next < e.world.frame_count).then(|| e.world.frame_time(self.next)))
    }

    fn capture(
        &mut self,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<Option<StereoMeta>, SimError> {
        let needed = self.frame_len();
        for b in [&*left, &*right] {
            if b.len() < needed {
                return Err(SimError::BufferTooSmall {
                    len: b.len(),
                    needed,
                });
            }
        }
        let mut guard = lock(&self.engine)?;
        let e = &mut *guard;
        if self.next >= e.world.frame_count {
            return Ok(None);
        }
        let k = self.next;
        for (i, buf) in [left, right].into_iter().enumerate() {
            let eye = &mut e.eyes[i];
            loop {
                // Drop frames older than the one wanted (cannot happen unless frames were skipped).
                while eye.frame_queue.front().is_some_and(|(j, _)| *j < k) {
                    eye.frame_queue.pop_front();
                }
                if eye.frame_queue.front().is_some_and(|(j, _)| *j == k) {
                    break;
                }
                if eye.done(&e.world) {
                    return Err(SimError::Internal("frame missing at end of timeline"));
                }
                eye.step(&e.world);
            }
            if let Some((_, img)) = eye.frame_queue.pop_front() {
                buf[..needed].copy_from_slice(&img[..needed]);
            }
        }
        self.next += 1;
        let meta = FrameMeta {
            t_us: e.world.frame_time(k),
            exposure_us: self.exposure_us,
            ..self.frame_layout()
        };
        Ok(Some(StereoMeta {
            left: meta,
            right: meta,
        }))
    }
}

impl Drop for SimFrames {
    fn drop(&mut self) {
        if let Ok(mut e) = self.engine.lock() {
            for eye in &mut e.eyes {
                eye.frames_on = false;
                eye.frame_queue.clear();
            }
        }
    }
}

/// One simulated event camera (left or right).
pub struct SimEvents {
    engine: Shared,
    eye: Eye,
    resolution: (u16, u16),
    finished: bool,
}

impl SimEvents {
    /// Which eye this is.
    pub const fn eye(&self) -> Eye {
        self.eye
    }

    /// Counters of this eye's render timeline and event model.
    pub fn stats(&self) -> EyeStats {
        lock(&self.engine).map_or_else(|_| EyeStats::default(), |e| e.eyes[self.eye.index()].stats)
    }
}

impl ErrorType for SimEvents {
    type Error = SimError;
}

impl EventSource for SimEvents {
    fn resolution(&self) -> (u16, u16) {
        self.resolution
    }

    fn read(&mut self, out: &mut [Event], until_us: u64) -> Result<usize, SimError> {
        let mut guard = lock(&self.engine)?;
        let e = &mut *guard;
        let eye = &mut e.eyes[self.eye.index()];
        let mut n = 0;
        loop {
            while n < out.len() {
                match eye.ev_queue.front() {
                    Some(ev) if ev.t_us < until_us => {
                        out[n] = *ev;
                        n += 1;
                        eye.ev_queue.pop_front();
                    }
                    _ => break,
                }
            }
            if n == out.len() || !eye.ev_queue.is_empty() {
                break;
            }
            // Queue empty: every later event has t > eye.t_us.
            if eye.done(&e.world) {
                self.finished = true;
                break;
            }
            if eye.t_us + 1 >= until_us {
                break;
            }
            eye.step(&e.world);
        }
        Ok(n)
    }

    fn is_finished(&self) -> bool {
        self.finished
            && lock(&self.engine).map_or(true, |e| e.eyes[self.eye.index()].ev_queue.is_empty())
    }
}

impl Drop for SimEvents {
    fn drop(&mut self) {
        if let Ok(mut e) = self.engine.lock() {
            let eye = &mut e.eyes[self.eye.index()];
            eye.events_on = false;
            eye.ev_queue.clear();
        }
    }
}

/// The exact pose of the object in the left camera frame, from the motion model (tests, eval and
/// bench only — never the tracker).
#[derive(Clone, Debug)]
pub struct GroundTruth {
    motion: Motion,
    calib: StereoCalib,
    model_points: Vec<[f64; 3]>,
    diameter_m: f64,
    frame_times: Vec<u64>,
    duration_us: u64,
    grid_hz: f64,
    mocap_pos_sigma_m: f64,
    mocap_rot_sigma_rad: f64,
    seed: u64,
}

impl GroundTruth {
    fn new(w: &World) -> Self {
        Self {
            motion: w.motion.clone(),
            calib: w.cfg.calib,
            model_points: w.scene.model_points(),
            diameter_m: w.scene.diameter_m(),
            frame_times: (0..w.frame_count).map(|k| w.frame_time(k)).collect(),
            duration_us: w.duration_us,
            grid_hz: w.cfg.truth.grid_hz,
            mocap_pos_sigma_m: w.cfg.truth.mocap_position_sigma_m,
            mocap_rot_sigma_rad: w.cfg.truth.mocap_rotation_sigma_rad,
            seed: w.cfg.seed,
        }
    }

    /// Exact pose at `t_us`: `p_cam = R · p_obj + t` (object → left camera, metres).
    pub fn pose_at(&self, t_us: u64) -> Pose {
        self.motion.pose_at_us(t_us)
    }

    /// Exact pose at `t_s` seconds.
    pub fn pose_at_s(&self, t_s: f64) -> Pose {
        self.motion.pose_at_s(t_s)
    }

    /// Exact pose at `t_us` as a hal pose sample (confidence 1, tracking).
    pub fn pose_sample(&self, t_us: u64) -> PoseSample {
        to_sample(t_us, &self.pose_at(t_us))
    }

    /// The pose as a `MoCap` system would record it: the exact pose plus seeded noise (deterministic in
    /// `t_us`; exact when the configured σ are 0).
    pub fn recorded_pose_at(&self, t_us: u64) -> Pose {
        let (r, t) = self.pose_at(t_us);
        if self.mocap_pos_sigma_m == 0.0 && self.mocap_rot_sigma_rad == 0.0 {
            return (r, t);
        }
        let mut rng = SplitMix64::new(mix(self.seed ^ 0x006d_6f63_6170) ^ mix(t_us));
        let dp = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * self.mocap_pos_sigma_m;
        let dr = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * self.mocap_rot_sigma_rad;
        (UnitQuaternion::from_scaled_axis(dr) * r, t + dp)
    }

    /// Mid-exposure times of the RGB frames, µs.
    pub fn frame_times(&self) -> &[u64] {
        &self.frame_times
    }

    /// Sequence length, µs.
    pub const fn duration_us(&self) -> u64 {
        self.duration_us
    }

    /// The instants truth is recorded at: a `grid_hz` grid over the sequence merged with the frame
    /// times, sorted, without duplicates.
    pub fn truth_times(&self) -> Vec<u64> {
        let step = 1e6 / self.grid_hz;
        let n = (self.duration_us as f64 / step).floor() as u64;
        let mut v: Vec<u64> = (0..=n).map(|i| (i as f64 * step).round() as u64).collect();
        v.extend_from_slice(&self.frame_times);
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Model vertices, object frame, metres.
    pub fn model_points(&self) -> &[[f64; 3]] {
        &self.model_points
    }

    /// Largest distance between two model vertices, metres.
    pub const fn diameter_m(&self) -> f64 {
        self.diameter_m
    }

    /// v at `t_us`: mean projected vertex speed in the left camera, px/s (central difference ±0.5 ms).
    pub fn speed_px_s(&self, t_us: u64) -> f64 {
        let a = t_us.saturating_sub(SPEED_HALF_WINDOW_US);
        let b = t_us + SPEED_HALF_WINDOW_US;
        mean_vertex_speed_px_s(
            &self.calib,
            &self.model_points,
            &self.pose_at(a),
            &self.pose_at(b),
            (b - a) as f64 * 1e-6,
        )
    }

    /// Speed bin counts over the RGB frame instants.
    pub fn speed_bin_counts(&self) -> SpeedBinCounts {
        let mut c = SpeedBinCounts::default();
        for &t in &self.frame_times {
            c.add(self.speed_px_s(t));
        }
        c
    }
}

/// A pose as a hal sample at `t_us` (confidence 1, tracking).
pub fn to_sample(t_us: u64, pose: &Pose) -> PoseSample {
    let q = pose.0.quaternion();
    PoseSample {
        t_us,
        position_m: [pose.1.x, pose.1.y, pose.1.z],
        orientation_wxyz: [q.w, q.i, q.j, q.k],
        confidence: 1.0,
        flags: PoseFlags::TRACKING,
    }
}
