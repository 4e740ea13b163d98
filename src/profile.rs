//! Board profiles: the TOML file that describes a rig (sensors, calibration, tracker parameters, time
//! budgets, output), parsed strictly and validated before anything starts (`DESIGN.md` §4.3).
//!
//! Every key has a default (the built-in simulated rig, `firmware-config/boards/sim-default.toml`), so a
//! profile only needs the keys it changes; unknown keys are errors, and every number is range-checked.

use serde::{Deserialize, Serialize};
use std::fmt::{self, Display};
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

/// The built-in simulated rig, the profile used when none is given.
pub const DEFAULT_PROFILE_TOML: &str = include_str!("../firmware-config/boards/sim-default.toml");
/// The name the default profile is reported under in messages.
pub const DEFAULT_PROFILE_NAME: &str = "firmware-config/boards/sim-default.toml";
/// Most moving occluders `sim.occluders` may ask for (scene c has 2).
pub const MAX_SIM_OCCLUDERS: u32 = 8;

/// Why a profile was rejected; every variant names the file and, where there is one, the key.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// The file could not be read.
    #[error("{file}: cannot read profile: {source}")]
    Read {
        /// The profile's path.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML is malformed, a key is unknown or a value has the wrong type.
    #[error("{file}:{line}: {}{message}", key.as_ref().map(|k| format!("{k}: ")).unwrap_or_default())]
    Parse {
        /// The profile's path.
        file: PathBuf,
        /// 1-based line of the problem (0 when unknown).
        line: usize,
        /// The dotted key at fault, when it could be located.
        key: Option<String>,
        /// The parser's explanation.
        message: String,
    },
    /// A value is outside its allowed range (or NaN).
    #[error("{file}: {key} = {value} is out of range {range}")]
    OutOfRange {
        /// The profile's path.
        file: PathBuf,
        /// The dotted key (`tracker.amq_len`).
        key: String,
        /// The rejected value as written.
        value: String,
        /// The allowed range or set.
        range: String,
    },
    /// A value is well-typed and in range but inconsistent with another.
    #[error("{file}: {key}: {message}")]
    Inconsistent {
        /// The profile's path.
        file: PathBuf,
        /// The dotted key at fault.
        key: String,
        /// What is wrong.
        message: String,
    },
}

/// A whole board profile.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Profile {
    /// Who this profile is for.
    pub board: Board,
    /// Where frames and events come from.
    pub sensors: Sensors,
    /// Parameters of the built-in simulated rig (used when `sensors.source = "sim"`).
    pub sim: Sim,
    /// Rectified stereo calibration shared by the RGB and event pairs.
    pub calibration: Calibration,
    /// Every tracker parameter, with its unit.
    pub tracker: Tracker,
    /// Per-stage time budgets and the overrun policy.
    pub budget: Budget,
    /// Where poses go.
    pub output: Output,
}

/// Identification of the board.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Board {
    /// Short name.
    pub name: String,
    /// Free text.
    pub description: String,
}

impl Default for Board {
    fn default() -> Self {
        Self {
            name: "sim-default".into(),
            description: "built-in simulated stereo RGB + stereo event rig (346x260)".into(),
        }
    }
}

/// Where sensor data comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorSource {
    /// The built-in simulated rig.
    Sim,
    /// A recorded sequence directory (`DESIGN.md` §4.1).
    Replay,
    /// Live devices.
    Device,
}

/// Sensor configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sensors {
    /// Data source.
    pub source: SensorSource,
    /// Sequence directory for `source = "replay"`.
    pub replay_path: String,
    /// Left and right event camera device paths (`source = "device"`).
    pub event_devices: [String; 2],
    /// Left and right RGB camera device paths (`source = "device"`).
    pub rgb_devices: [String; 2],
    /// RGB frame rate, Hz.
    pub rgb_fps: f64,
    /// RGB exposure time, µs.
    pub rgb_exposure_us: u32,
}

impl Default for Sensors {
    fn default() -> Self {
        Self {
            source: SensorSource::Sim,
            replay_path: String::new(),
            event_devices: [String::new(), String::new()],
            rgb_devices: [String::new(), String::new()],
            rgb_fps: 30.0,
            rgb_exposure_us: 8000,
        }
    }
}

/// The simulated rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sim {
    /// Scene: "a" (spin), "b" (pendulum), "c" (a with appearance damage).
    pub scene: String,
    /// RNG seed of the scene, the noise and the event model.
    pub seed: u64,
    /// Mean contrast threshold of the event pixels (log intensity).
    pub contrast_threshold: f64,
    /// Standard deviation of the per-pixel threshold mismatch (log intensity).
    pub contrast_sigma: f64,
    /// Refractory period of an event pixel, µs.
    pub refractory_us: u32,
    /// Background (shot) noise events per pixel per second, Hz.
    pub noise_rate_hz: f64,
    /// Scene b only: azimuth of the pendulum's swing plane about the vertical, degrees. 0 swings
    /// parallel to the image, so the object stays at one depth (every built-in scene does); 90
    /// swings towards and away from the camera.
    pub pendulum_azimuth_deg: f64,
    /// Scene c only: moving occluders (boards sweeping between the camera and the object).
    /// 0 keeps scene c's other damage (noise, salt and pepper, pixel replacement) without them.
    pub occluders: u32,
}

impl Default for Sim {
    fn default() -> Self {
        Self {
            scene: "a".into(),
            seed: 1,
            contrast_threshold: 0.2,
            contrast_sigma: 0.03,
            refractory_us: 500,
            noise_rate_hz: 0.1,
            pendulum_azimuth_deg: 0.0,
            occluders: 2,
        }
    }
}

/// Rectified stereo calibration (pixels, metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Calibration {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels ((0,0) = centre of the top-left pixel).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Right camera at +baseline along x, metres.
    pub baseline_m: f64,
}

impl Default for Calibration {
    fn default() -> Self {
        Self {
            width: 346,
            height: 260,
            fx: 300.0,
            fy: 300.0,
            cx: 172.5,
            cy: 129.5,
            baseline_m: 0.1,
        }
    }
}

impl Calibration {
    /// The hal calibration these values describe.
    pub fn to_hal(&self) -> posestreamer_hal::StereoCalib {
        posestreamer_hal::StereoCalib {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            baseline_m: self.baseline_m,
        }
    }
}

/// How AMQ blends the remembered rotations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AmqBlend {
    /// Sign-aligned weighted quaternion mean, symmetry-aware (cannot wrap or gimbal-lock).
    Manifold,
    /// The paper's blend of Euler angles.
    Euler,
}

/// How RPF draws its depth hypotheses along the ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RpfDistribution {
    /// U(−1, 1).
    Uniform,
    /// N(0, 1/3²) clipped to ±1.
    Gaussian,
    /// Laplace, clipped to ±1.
    Laplace,
    /// Beta(2, 2) on (−1, 1).
    Beta,
    /// One uniform draw per equal stratum of (−1, 1).
    Stratified,
}

/// Every tracker parameter (`DESIGN.md` §3); each bounds a step's work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Tracker {
    /// Seed of the tracker's own RNG (hypothesis sampling).
    pub seed: u64,
    /// Event window length, µs.
    pub event_window_us: u32,
    /// Shortest look-back of an event step's edges, µs (doubled while too few pixels light).
    pub event_look_back_us: u32,
    /// Most events accumulated per window and camera; beyond it, deterministic subsampling.
    pub event_window_max_events: u32,
    /// Most feature points tracked.
    pub max_features: u32,
    /// Re-detect features when fewer than this many survive.
    pub min_features: u32,
    /// Minimum distance between detected features, pixels.
    pub feature_min_distance_px: f64,
    /// Pyramid levels (1 = no pyramid).
    pub pyramid_levels: u32,
    /// Lucas–Kanade window side, pixels (odd).
    pub lk_window_px: u32,
    /// Lucas–Kanade iterations per level.
    pub lk_iterations: u32,
    /// Lucas–Kanade convergence threshold, pixels.
    pub lk_epsilon_px: f64,
    /// Forward–backward error above which a track is dropped, pixels.
    pub lk_fb_threshold_px: f64,
    /// Weight λ of the normalised position in the clustering feature (paper: 0.3).
    pub cluster_lambda: f64,
    /// Linking distance τ in z-scored feature space.
    pub cluster_tau: f64,
    /// Nearest accepted centre depth, metres.
    pub depth_min_m: f64,
    /// Farthest accepted centre depth, metres.
    pub depth_max_m: f64,
    /// AMQ length N (0 = no memory).
    pub amq_len: u32,
    /// AMQ decay weight α per step back in time.
    pub amq_alpha: f64,
    /// AMQ blend mode.
    pub amq_blend: AmqBlend,
    /// RPF depth hypotheses per step (default: the tracker's, `TRACKING_RAY_HYPOTHESES`).
    pub rpf_hypotheses: u32,
    /// RPF sampling distribution.
    pub rpf_distribution: RpfDistribution,
    /// RPF region of interest side, pixels.
    pub rpf_roi_px: u32,
    /// RPF refinement iterations (fixed cap).
    pub rpf_refine_iterations: u32,
    /// Run RPF every k-th step (1 = every step).
    pub rpf_every_k: u32,
    /// Run the refinement's multi-start on every k-th step that qualifies for it (1 = all, 0 =
    /// never; see `RpfConfig::multistart_every_k`).
    pub rpf_multistart_every_k: u32,
    /// Rotations tried by the initial global search (before symmetry reduction).
    pub init_rotation_samples: u32,
    /// Confidence below which the track is declared lost.
    pub lost_min_confidence: f64,
    /// Centre jump between steps above which the track is declared lost, metres.
    pub lost_max_jump_m: f64,
    /// Challenge the tracked pose every k-th step with the object turned (by a grid scan's best
    /// turn or about a principal axis; 0 = never).
    pub challenge_every_k: u32,
    /// How much better a challenger must score to replace the tracked pose, pixels.
    pub challenge_margin_px: f64,
    /// Weight of the right camera's residuals in the tracking refinement, relative to the left
    /// camera's (0 = the left eye only; the right eye's depth search still runs).
    pub stereo_refine_weight: f64,
}

impl Default for Tracker {
    fn default() -> Self {
        Self {
            seed: 7,
            event_window_us: 2000,
            event_look_back_us: 500,
            event_window_max_events: 20_000,
            max_features: 256,
            min_features: 48,
            feature_min_distance_px: 5.0,
            pyramid_levels: 3,
            lk_window_px: 21,
            lk_iterations: 10,
            lk_epsilon_px: 0.01,
            lk_fb_threshold_px: 1.0,
            cluster_lambda: 0.3,
            cluster_tau: 0.5,
            depth_min_m: 0.1,
            depth_max_m: 5.0,
            amq_len: 4,
            amq_alpha: 0.5,
            amq_blend: AmqBlend::Manifold,
            rpf_hypotheses: posestreamer_tracker::pipeline::TRACKING_RAY_HYPOTHESES as u32,
            rpf_distribution: RpfDistribution::Uniform,
            rpf_roi_px: 96,
            rpf_refine_iterations: 8,
            rpf_every_k: 1,
            rpf_multistart_every_k: posestreamer_tracker::rpf::RpfConfig::default()
                .multistart_every_k,
            init_rotation_samples: 4608,
            lost_min_confidence: 0.2,
            lost_max_jump_m: 0.1,
            challenge_every_k: 1,
            challenge_margin_px: 0.3,
            stereo_refine_weight: 1.0,
        }
    }
}

/// What the tracker does when a stage runs past its budget.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OverrunPolicy {
    /// Flag and count overruns; the output does not depend on timing (deterministic).
    Report,
    /// Also skip optional work on the next steps; the output then depends on the clock.
    Degrade,
}

/// Per-stage time budgets, µs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Budget {
    /// What happens on an overrun.
    pub policy: OverrunPolicy,
    /// The observation (edge map + distance transform), µs.
    pub events_us: u32,
    /// M3D (event accumulation, features, LK, clustering, triangulation), µs.
    pub m3d_us: u32,
    /// AMQ, µs.
    pub amq_us: u32,
    /// RPF (hypotheses, rendering, scoring, refinement), µs.
    pub rpf_us: u32,
    /// Whole step, µs.
    pub step_us: u32,
}

impl Default for Budget {
    fn default() -> Self {
        Self {
            policy: OverrunPolicy::Report,
            events_us: 150,
            m3d_us: 450,
            amq_us: 20,
            rpf_us: 350,
            step_us: 1000,
        }
    }
}

/// Transport of the pose stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    /// One message per UDP datagram.
    Udp,
    /// A serial port (native frames COBS-framed).
    Serial,
    /// Poses are not sent.
    None,
}

/// Encoding of the pose stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    /// The 64-byte native frame (`DESIGN.md` §4.2).
    Native,
    /// MAVLink 2 `ODOMETRY`, `VISION_POSITION_ESTIMATE` and `ATT_POS_MOCAP`.
    Mavlink,
}

/// A rigid transform, camera frame to world frame: `p_world = R(q) · p_cam + t`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Transform {
    /// Translation t, metres.
    pub translation_m: [f64; 3],
    /// Rotation q as a unit quaternion, order w, x, y, z.
    pub rotation_wxyz: [f64; 4],
}

impl Default for Transform {
    fn default() -> Self {
        Self {
            translation_m: [0.0; 3],
            rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
        }
    }
}

/// Where poses go.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Output {
    /// Transport.
    pub transport: Transport,
    /// `udp://HOST:PORT` or `serial:///dev/ttyX?baud=N`.
    pub address: String,
    /// Encoding.
    pub encoding: Encoding,
    /// Most poses sent per second, Hz (the tracker runs faster than a controller wants).
    pub rate_hz: f64,
    /// Poses buffered for a slow receiver before new ones are dropped (and counted).
    pub queue_len: u32,
    /// MAVLink system id.
    pub mavlink_system_id: u8,
    /// MAVLink component id (197 = `MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY`).
    pub mavlink_component_id: u8,
    /// Camera-to-world transform applied before sending.
    pub camera_to_world: Transform,
}

impl Default for Output {
    fn default() -> Self {
        Self {
            transport: Transport::Udp,
            address: "udp://127.0.0.1:14550".into(),
            encoding: Encoding::Native,
            rate_hz: 100.0,
            queue_len: 64,
            mavlink_system_id: 1,
            mavlink_component_id: 197,
            camera_to_world: Transform::default(),
        }
    }
}

impl Profile {
    /// Reads, parses and validates the profile at `path`.
    pub fn load(path: &Path) -> Result<Self, ProfileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ProfileError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// The profile at `path`, or the built-in default when there is none.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, ProfileError> {
        path.map_or_else(|| Ok(Self::builtin_default()), Self::load)
    }

    /// The built-in default profile (the simulated rig).
    pub fn builtin_default() -> Self {
        // The embedded file is checked by a test, so failing here is a build defect.
        #[allow(clippy::expect_used)]
        Self::parse(DEFAULT_PROFILE_TOML, Path::new(DEFAULT_PROFILE_NAME))
            .expect("the built-in default profile is valid")
    }

    /// Parses and validates profile text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Self, ProfileError> {
        let profile: Self = toml::from_str(text).map_err(|e| parse_error(text, file, &e))?;
        profile.validate(file)?;
        Ok(profile)
    }

    /// The profile as TOML, every key resolved.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot print profile: {e}\n"))
    }

    /// Checks every value against its range and the cross-key rules.
    pub fn validate(&self, file: &Path) -> Result<(), ProfileError> {
        let v = Validator { file };
        let s = &self.sensors;
        v.float("sensors.rgb_fps", s.rgb_fps, 1.0..=1000.0)?;
        v.int("sensors.rgb_exposure_us", s.rgb_exposure_us, 10..=100_000)?;
        if f64::from(s.rgb_exposure_us) > 1e6 / s.rgb_fps {
            v.inconsistent(
                "sensors.rgb_exposure_us",
                "exposure is longer than the frame period",
            )?;
        }
        match s.source {
            SensorSource::Replay if s.replay_path.is_empty() => {
                v.inconsistent(
                    "sensors.replay_path",
                    "source = \"replay\" needs a sequence path",
                )?;
            }
            SensorSource::Device if s.event_devices.iter().any(String::is_empty) => {
                v.inconsistent(
                    "sensors.event_devices",
                    "source = \"device\" needs both devices",
                )?;
            }
            _ => {}
        }

        let sim = &self.sim;
        if !matches!(sim.scene.as_str(), "a" | "b" | "c") {
            v.out_of_range(
                "sim.scene",
                format!("{:?}", sim.scene),
                "\"a\" | \"b\" | \"c\"",
            )?;
        }
        v.float("sim.contrast_threshold", sim.contrast_threshold, 0.01..=2.0)?;
        v.float("sim.contrast_sigma", sim.contrast_sigma, 0.0..=0.5)?;
        v.int("sim.refractory_us", sim.refractory_us, 0..=100_000)?;
        v.float("sim.noise_rate_hz", sim.noise_rate_hz, 0.0..=1000.0)?;
        v.float(
            "sim.pendulum_azimuth_deg",
            sim.pendulum_azimuth_deg,
            -90.0..=90.0,
        )?;
        v.int("sim.occluders", sim.occluders, 0..=MAX_SIM_OCCLUDERS)?;

        let c = &self.calibration;
        v.int("calibration.width", c.width, 16..=8192)?;
        v.int("calibration.height", c.height, 16..=8192)?;
        v.float("calibration.fx", c.fx, 1.0..=1e5)?;
        v.float("calibration.fy", c.fy, 1.0..=1e5)?;
        v.float("calibration.cx", c.cx, -0.5..=f64::from(c.width) - 0.5)?;
        v.float("calibration.cy", c.cy, -0.5..=f64::from(c.height) - 0.5)?;
        v.float("calibration.baseline_m", c.baseline_m, 1e-3..=10.0)?;

        let t = &self.tracker;
        v.int("tracker.event_window_us", t.event_window_us, 100..=100_000)?;
        v.int(
            "tracker.event_look_back_us",
            t.event_look_back_us,
            50..=t.event_window_us,
        )?;
        v.int(
            "tracker.event_window_max_events",
            t.event_window_max_events,
            100..=1_000_000,
        )?;
        v.int("tracker.max_features", t.max_features, 8..=512)?;
        v.int("tracker.min_features", t.min_features, 1..=t.max_features)?;
        v.float(
            "tracker.feature_min_distance_px",
            t.feature_min_distance_px,
            1.0..=100.0,
        )?;
        v.int("tracker.pyramid_levels", t.pyramid_levels, 1..=6)?;
        v.int("tracker.lk_window_px", t.lk_window_px, 5..=41)?;
        if t.lk_window_px % 2 == 0 {
            v.out_of_range(
                "tracker.lk_window_px",
                t.lk_window_px.to_string(),
                "odd 5..=41",
            )?;
        }
        v.int("tracker.lk_iterations", t.lk_iterations, 1..=100)?;
        v.float("tracker.lk_epsilon_px", t.lk_epsilon_px, 1e-6..=1.0)?;
        v.float(
            "tracker.lk_fb_threshold_px",
            t.lk_fb_threshold_px,
            0.01..=20.0,
        )?;
        v.float("tracker.cluster_lambda", t.cluster_lambda, 0.0..=10.0)?;
        v.float("tracker.cluster_tau", t.cluster_tau, 1e-3..=10.0)?;
        v.float("tracker.depth_min_m", t.depth_min_m, 0.01..=100.0)?;
        v.float("tracker.depth_max_m", t.depth_max_m, t.depth_min_m..=100.0)?;
        v.int("tracker.amq_len", t.amq_len, 0..=8)?;
        v.float("tracker.amq_alpha", t.amq_alpha, 0.0..=1.0)?;
        v.int("tracker.rpf_hypotheses", t.rpf_hypotheses, 1..=256)?;
        v.int("tracker.rpf_roi_px", t.rpf_roi_px, 16..=256)?;
        v.int(
            "tracker.rpf_refine_iterations",
            t.rpf_refine_iterations,
            0..=50,
        )?;
        v.int("tracker.rpf_every_k", t.rpf_every_k, 1..=1000)?;
        v.int(
            "tracker.rpf_multistart_every_k",
            t.rpf_multistart_every_k,
            0..=1000,
        )?;
        v.int(
            "tracker.init_rotation_samples",
            t.init_rotation_samples,
            24..=100_000,
        )?;
        v.float(
            "tracker.lost_min_confidence",
            t.lost_min_confidence,
            0.0..=1.0,
        )?;
        v.float("tracker.lost_max_jump_m", t.lost_max_jump_m, 1e-3..=10.0)?;
        v.int("tracker.challenge_every_k", t.challenge_every_k, 0..=1000)?;
        v.float(
            "tracker.challenge_margin_px",
            t.challenge_margin_px,
            0.0..=8.0,
        )?;
        v.float(
            "tracker.stereo_refine_weight",
            t.stereo_refine_weight,
            0.0..=4.0,
        )?;

        let b = &self.budget;
        for (key, us) in [
            ("budget.events_us", b.events_us),
            ("budget.m3d_us", b.m3d_us),
            ("budget.amq_us", b.amq_us),
            ("budget.rpf_us", b.rpf_us),
            ("budget.step_us", b.step_us),
        ] {
            v.int(key, us, 1..=10_000_000)?;
        }

        let o = &self.output;
        match o.transport {
            Transport::Udp if !o.address.starts_with("udp://") => {
                v.inconsistent(
                    "output.address",
                    "transport = \"udp\" needs udp://HOST:PORT",
                )?;
            }
            Transport::Serial if !o.address.starts_with("serial://") => {
                v.inconsistent(
                    "output.address",
                    "transport = \"serial\" needs serial:///dev/X?baud=N",
                )?;
            }
            _ => {}
        }
        v.float("output.rate_hz", o.rate_hz, 0.1..=100_000.0)?;
        v.int("output.queue_len", o.queue_len, 1..=65_536)?;
        v.int("output.mavlink_system_id", o.mavlink_system_id, 1..=255)?;
        for (i, x) in o.camera_to_world.translation_m.iter().enumerate() {
            v.float(
                &format!("output.camera_to_world.translation_m[{i}]"),
                *x,
                -1e4..=1e4,
            )?;
        }
        let q = o.camera_to_world.rotation_wxyz;
        for (i, x) in q.iter().enumerate() {
            v.float(
                &format!("output.camera_to_world.rotation_wxyz[{i}]"),
                *x,
                -1.0..=1.0,
            )?;
        }
        let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            v.inconsistent(
                "output.camera_to_world.rotation_wxyz",
                &format!("quaternion norm {norm} is not 1 (±1e-3)"),
            )?;
        }
        Ok(())
    }
}

struct Validator<'a> {
    file: &'a Path,
}

impl Validator<'_> {
    fn out_of_range(&self, key: &str, value: String, range: &str) -> Result<(), ProfileError> {
        Err(ProfileError::OutOfRange {
            file: self.file.to_path_buf(),
            key: key.into(),
            value,
            range: range.into(),
        })
    }

    fn inconsistent(&self, key: &str, message: &str) -> Result<(), ProfileError> {
        Err(ProfileError::Inconsistent {
            file: self.file.to_path_buf(),
            key: key.into(),
            message: message.into(),
        })
    }

    fn int<T: PartialOrd + Display>(
        &self,
        key: &str,
        value: T,
        range: RangeInclusive<T>,
    ) -> Result<(), ProfileError> {
        if range.contains(&value) {
            return Ok(());
        }
        self.out_of_range(key, value.to_string(), &format_range(&range))
    }

    fn float(&self, key: &str, value: f64, range: RangeInclusive<f64>) -> Result<(), ProfileError> {
        // NaN fails `contains`, so it is rejected here too.
        if value.is_finite() && range.contains(&value) {
            return Ok(());
        }
        self.out_of_range(key, value.to_string(), &format_range(&range))
    }
}

fn format_range<T: Display>(r: &RangeInclusive<T>) -> String {
    format!("{}..={}", r.start(), r.end())
}

/// Turns a toml error into one naming the line and, where it can be found, the dotted key.
fn parse_error(text: &str, file: &Path, e: &toml::de::Error) -> ProfileError {
    let (line, key) = match e.span() {
        Some(span) => locate_key(text, span.start),
        None => (0, None),
    };
    ProfileError::Parse {
        file: file.to_path_buf(),
        line,
        key,
        message: e.message().trim().to_string(),
    }
}

/// The 1-based line of byte `offset` and the dotted key written on that line (table prefix included).
fn locate_key(text: &str, offset: usize) -> (usize, Option<String>) {
    let offset = offset.min(text.len());
    let line_no = text[..offset].matches('\n').count() + 1;
    let mut table = String::new();
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if i + 1 == line_no {
            let key = l
                .split_once('=')
                .map(|(k, _)| k.trim().trim_matches('"').to_string());
            let key = key.filter(|k| !k.is_empty()).map(|k| {
                if table.is_empty() {
                    k
                } else {
                    format!("{table}.{k}")
                }
            });
            let key = key.or_else(|| (!table.is_empty()).then(|| table.clone()));
            return (line_no, key);
        }
        if l.starts_with('[') {
            table = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        }
    }
    (line_no, None)
}

impl fmt::Display for Profile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_toml())
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn key_is_located_with_its_table() {
        let text = "[board]\nname = \"x\"\n\n[tracker]\namq_len = \"four\"\n";
        let off = text.find("\"four\"").unwrap();
        assert_eq!(locate_key(text, off), (5, Some("tracker.amq_len".into())));
    }
}
