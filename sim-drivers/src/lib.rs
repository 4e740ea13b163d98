//! The simulated rig: a scene (object, background, light), stereo RGB cameras with blur and noise, and
//! stereo event cameras with the ESIM / v2e pixel model, all implementing the hal source traits.
//!
//! ```no_run
//! use posestreamer_sim::{SceneKind, SimConfig, SimRig};
//! let rig = SimRig::new(SimConfig::new(SceneKind::A, 1).with_seconds(2.0))?;
//! let calib = rig.calib();
//! let (frames, ev_left, ev_right, truth) = rig.split();
//! # let _ = (calib, frames, ev_left, ev_right, truth);
//! # Ok::<(), posestreamer_sim::SimError>(())
//! ```
//!
//! Modules: `config` (every parameter), `scene` (cube, meshes, background), `motion` (closed-form
//! trajectories), `raster` (the shading rasterizer), `eye` (RGB integration + event model per eye),
//! `rig` (the hal sources and the truth), `speed` (speed bins).

pub mod config;
mod eye;
pub mod motion;
mod raster;
mod rig;
pub mod rng;
pub mod scene;
pub mod speed;
mod world;

pub use config::{
    DamageParams, EventParams, LightingParams, LinearParams, MotionParams, PendulumParams,
    RenderParams, RgbParams, SceneKind, SimConfig, SpinParams, TruthParams, DEFAULT_CALIB,
};
pub use eye::EyeStats;
pub use motion::{Motion, Pose};
pub use rig::{to_sample, Eye, GroundTruth, SimEvents, SimFrames, SimRig};
pub use scene::Scene;
pub use speed::{mean_vertex_speed_px_s, SpeedBin, SpeedBinCounts};

/// Why the simulator cannot run or deliver.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A configuration value is out of range.
    #[error("sim config {key} = {value}: {reason}")]
    Invalid {
        /// The field (`rgb.fps`, `events.min_step_us`, ...).
        key: &'static str,
        /// The rejected value.
        value: String,
        /// Why.
        reason: &'static str,
    },
    /// The calibration is invalid.
    #[error("sim calibration: {0}")]
    Calib(posestreamer_hal::calib::CalibError),
    /// The object mesh is unusable.
    #[error("sim object mesh: {0}")]
    Mesh(String),
    /// A caller buffer is too small.
    #[error("frame buffer of {len} B is shorter than the {needed} B needed")]
    BufferTooSmall {
        /// Bytes given.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// Another handle panicked while holding the shared engine.
    #[error("the simulator engine was poisoned by a panic in another handle")]
    Poisoned,
    /// An internal invariant failed (a simulator bug).
    #[error("simulator internal error: {0}")]
    Internal(&'static str),
}

impl posestreamer_hal::Error for SimError {
    fn kind(&self) -> posestreamer_hal::ErrorKind {
        match self {
            Self::BufferTooSmall { .. } => posestreamer_hal::ErrorKind::BufferTooSmall,
            _ => posestreamer_hal::ErrorKind::Other,
        }
    }
}
