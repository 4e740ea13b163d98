//! The simulator's configuration: scene, motion, cameras, event model, damage, ground truth.
//!
//! [`SimConfig::new`] gives the defaults of `firmware-config/boards/sim-default.toml` for a scene; every
//! field is public so callers can change calibration, frame rate, motion or noise before building a rig.

use core::fmt;
use core::str::FromStr;

use posestreamer_drivers::mesh::MeshData;
use posestreamer_hal::StereoCalib;

/// The benchmark scenes (MoCapCube6D's Table I).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SceneKind {
    /// The cube hangs still and spins about changing axes, the angular speed ramping through every bin.
    A,
    /// Pendulum swing (released from rest), the cube also spinning slowly about its string.
    B,
    /// Scene a with appearance damage: noise, salt and pepper, moving occluders, pixel replacement.
    C,
}

impl SceneKind {
    /// The scene's one-letter name ("a", "b", "c").
    pub const fn name(self) -> &'static str {
        match self {
            Self::A => "a",
            Self::B => "b",
            Self::C => "c",
        }
    }
}

impl fmt::Display for SceneKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SceneKind {
    type Err = crate::SimError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "a" => Ok(Self::A),
            "b" => Ok(Self::B),
            "c" => Ok(Self::C),
            _ => Err(crate::SimError::Invalid {
                key: "scene",
                value: s.to_string(),
                reason: "expected a, b or c",
            }),
        }
    }
}

/// RGB camera model (both eyes).
#[derive(Clone, Debug, PartialEq)]
pub struct RgbParams {
    /// Frame rate, Hz.
    pub fps: f64,
    /// Exposure time, µs (motion blur integrates over it; ≤ frame period).
    pub exposure_us: u32,
    /// Electrons at full scale for the reference exposure (sets the shot-noise level), e⁻.
    pub full_well_e: f64,
    /// Exposure the scene's brightness is referred to, µs (longer exposure = brighter frame).
    pub reference_exposure_us: u32,
    /// Read noise standard deviation, e⁻.
    pub read_noise_e: f64,
    /// Photon shot noise on (Gaussian approximation of Poisson).
    pub shot_noise: bool,
    /// Analogue gain (low-light gain amplifies signal and noise alike).
    pub gain: f64,
    /// Display gamma of the 8-bit encoding (1 = linear).
    pub gamma: f64,
}

impl Default for RgbParams {
    fn default() -> Self {
        Self {
            fps: 30.0,
            exposure_us: 8000,
            full_well_e: 6000.0,
            reference_exposure_us: 8000,
            read_noise_e: 6.0,
            shot_noise: true,
            gain: 1.0,
            gamma: 2.2,
        }
    }
}

/// Event camera model (ESIM / v2e on log intensity), both eyes.
#[derive(Clone, Debug, PartialEq)]
pub struct EventParams {
    /// Mean contrast threshold C (ON and OFF), log intensity.
    pub contrast_threshold: f64,
    /// Per-pixel threshold mismatch σ, log intensity (drawn once per pixel and polarity).
    pub contrast_sigma: f64,
    /// Smallest threshold a pixel may draw, log intensity.
    pub min_threshold: f64,
    /// Refractory period after an event, µs.
    pub refractory_us: u32,
    /// Background (shot) noise events per pixel, Hz (Poisson, random polarity).
    pub noise_rate_hz: f64,
    /// Leak events per pixel, Hz (Poisson, ON: the reference level drifting down).
    pub leak_rate_hz: f64,
    /// ε of `log(ε + I)`, I linear luminance with 1 = white under full light.
    pub log_eps: f64,
    /// Adaptive step, photometric part: the largest change of log intensity a global illumination
    /// change may cause between renders, in units of C (also the bound [`crate::EyeStats`] checks).
    pub max_log_step_fraction: f64,
    /// Adaptive step, geometric part: the largest image motion of any vertex between renders, px.
    pub max_motion_per_step_px: f64,
    /// Shortest render step, µs (caps the render rate where the fraction bound asks for more).
    pub min_step_us: u32,
    /// Longest render step, µs (≤ 500 µs gives the ≥ 2 kHz floor).
    pub max_step_us: u32,
}

impl Default for EventParams {
    fn default() -> Self {
        Self {
            contrast_threshold: 0.2,
            contrast_sigma: 0.03,
            min_threshold: 0.05,
            refractory_us: 500,
            noise_rate_hz: 0.1,
            leak_rate_hz: 0.01,
            log_eps: 1e-3,
            max_log_step_fraction: 0.5,
            max_motion_per_step_px: 0.2,
            min_step_us: 10,
            max_step_us: 500,
        }
    }
}

/// Rendering quality.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RenderParams {
    /// Anti-aliasing samples per pixel (1..=64, rank-1 lattice pattern).
    pub samples_per_pixel: u32,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            samples_per_pixel: 8,
        }
    }
}

/// Light, background and illumination.
#[derive(Clone, Debug, PartialEq)]
pub struct LightingParams {
    /// Ambient term (fraction of albedo).
    pub ambient: f64,
    /// Lambert term weight.
    pub diffuse: f64,
    /// Blinn–Phong specular weight (0 = matte).
    pub specular: f64,
    /// Blinn–Phong exponent.
    pub shininess: f64,
    /// Direction from the scene towards the light, left camera frame (normalised on use).
    pub light_dir_cam: [f64; 3],
    /// Overall illumination level (1 = normal; 0.1 = dim, use with `RgbParams::gain`).
    pub illumination: f64,
    /// Illumination ramp: `illumination · exp(rate · t)`, 1/s (0 = constant; ≠ 0 re-renders every pixel).
    pub illumination_log_rate_per_s: f64,
    /// Depth of the fronto-parallel textured background plane, metres.
    pub background_depth_m: f64,
    /// Mean albedo of the background texture.
    pub background_albedo: f64,
    /// Contrast of the background texture (0 = uniform).
    pub background_contrast: f64,
}

impl Default for LightingParams {
    fn default() -> Self {
        Self {
            ambient: 0.3,
            diffuse: 0.7,
            specular: 0.15,
            shininess: 24.0,
            light_dir_cam: [-0.45, -0.6, -0.66],
            illumination: 1.0,
            illumination_log_rate_per_s: 0.0,
            background_depth_m: 1.8,
            background_albedo: 0.35,
            background_contrast: 0.5,
        }
    }
}

/// Scene a: spin about changing axes, angular speed ramping log-linearly between min and max.
#[derive(Clone, Debug, PartialEq)]
pub struct SpinParams {
    /// Object centre in the left camera frame, metres.
    pub position_m: [f64; 3],
    /// Slowest angular speed (start of each ramp cycle), rad/s.
    pub omega_min_rad_s: f64,
    /// Fastest angular speed (middle of each ramp cycle), rad/s.
    pub omega_max_rad_s: f64,
    /// Duration of one slow → fast → slow cycle, s; a new pair of axes is drawn each cycle.
    pub ramp_period_s: f64,
    /// Precession: the spin axis turns about a second axis at this fraction of the spin rate.
    pub precession_ratio: f64,
}

impl Default for SpinParams {
    fn default() -> Self {
        Self {
            position_m: [0.0, 0.0, 0.45],
            omega_min_rad_s: 0.4,
            omega_max_rad_s: 110.0,
            ramp_period_s: 3.0,
            precession_ratio: 0.3,
        }
    }
}

/// Scene b: a damped pendulum (kinematic model with the large-amplitude frequency) whose twisted
/// string unwinds after release, so the object also spins about the string, back and forth.
#[derive(Clone, Debug, PartialEq)]
pub struct PendulumParams {
    /// Where the string hangs from, left camera frame, metres (default: midway between the cameras,
    /// so the object stays in both views).
    pub pivot_m: [f64; 3],
    /// String length to the object's centre, metres.
    pub length_m: f64,
    /// Release angle from the vertical, rad.
    pub amplitude_rad: f64,
    /// Decay rate of the swing and the twist, 1/s (amplitude · exp(−damping · t)).
    pub damping_per_s: f64,
    /// Swing plane azimuth about the vertical: 0 = parallel to the image plane, rad.
    pub swing_azimuth_rad: f64,
    /// Gravity, m/s².
    pub gravity_m_s2: f64,
    /// The object is held at the release angle until this time, s.
    pub release_s: f64,
    /// Twist of the string at release, rad: the object turns about the string by
    /// `twist · (1 − exp(−damping·τ) · cos(2π τ / twist_period))` after release.
    pub twist_rad: f64,
    /// Period of the torsional oscillation, s.
    pub twist_period_s: f64,
    /// Steady spin about the string after release, rad/s.
    pub spin_rad_s: f64,
}

impl Default for PendulumParams {
    fn default() -> Self {
        Self {
            pivot_m: [0.05, -0.17, 0.45],
            length_m: 0.2,
            amplitude_rad: 0.9,
            damping_per_s: 0.3,
            swing_azimuth_rad: 0.0,
            gravity_m_s2: 9.81,
            release_s: 0.3,
            twist_rad: 18.0,
            twist_period_s: 1.1,
            spin_rad_s: 0.0,
        }
    }
}

/// A motion with constant linear and angular velocity (tests, calibration runs).
#[derive(Clone, Debug, PartialEq)]
pub struct LinearParams {
    /// Object centre at t = 0, left camera frame, metres.
    pub position_m: [f64; 3],
    /// Velocity, m/s.
    pub velocity_m_s: [f64; 3],
    /// Orientation at t = 0 (object → camera), unit quaternion w, x, y, z.
    pub orientation_wxyz: [f64; 4],
    /// Angular velocity in the camera frame, rad/s.
    pub angular_velocity_rad_s: [f64; 3],
}

impl Default for LinearParams {
    fn default() -> Self {
        Self {
            position_m: [0.0, 0.0, 0.45],
            velocity_m_s: [0.0; 3],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            angular_velocity_rad_s: [0.0; 3],
        }
    }
}

/// How the object moves.
#[derive(Clone, Debug, PartialEq)]
pub enum MotionParams {
    /// Scene a's spin.
    Spin(SpinParams),
    /// Scene b's pendulum.
    Pendulum(PendulumParams),
    /// Constant velocity (zero velocity = a static scene).
    Linear(LinearParams),
}

/// Appearance damage of scene c.
#[derive(Clone, Debug, PartialEq)]
pub struct DamageParams {
    /// Additive Gaussian noise on RGB frames, σ as a fraction of full scale.
    pub gaussian_sigma: f64,
    /// Share of RGB pixels set to black or white (salt and pepper).
    pub salt_pepper_rate: f64,
    /// Share of RGB pixels replaced by a random colour.
    pub pixel_replacement_rate: f64,
    /// Number of moving occluders (flat boards between camera and object).
    pub occluders: u32,
    /// Occluder size (width, height), metres.
    pub occluder_size_m: [f64; 2],
    /// Occluder depth, metres (in front of the object).
    pub occluder_depth_m: f64,
    /// Occluder sweep speed scale: peak lateral speed, m/s.
    pub occluder_speed_m_s: f64,
    /// Extra background noise events per pixel, Hz (added to the event model's rate).
    pub extra_event_noise_hz: f64,
}

impl Default for DamageParams {
    fn default() -> Self {
        Self {
            gaussian_sigma: 0.03,
            salt_pepper_rate: 0.004,
            pixel_replacement_rate: 0.004,
            occluders: 2,
            occluder_size_m: [0.025, 0.12],
            occluder_depth_m: 0.3,
            occluder_speed_m_s: 0.25,
            extra_event_noise_hz: 1.0,
        }
    }
}

/// Ground truth output.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthParams {
    /// Rate of the regular truth grid written next to the frame times, Hz (≥ 1000).
    pub grid_hz: f64,
    /// MoCap-like position noise σ on the *recorded* truth, metres (0 = exact).
    pub mocap_position_sigma_m: f64,
    /// MoCap-like rotation noise σ on the recorded truth, rad (0 = exact).
    pub mocap_rotation_sigma_rad: f64,
}

impl Default for TruthParams {
    fn default() -> Self {
        Self {
            grid_hz: 1000.0,
            mocap_position_sigma_m: 0.0,
            mocap_rotation_sigma_rad: 0.0,
        }
    }
}

/// Everything that defines a simulated sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Which benchmark scene the motion and damage defaults came from.
    pub scene: SceneKind,
    /// Seed of every random stream (motion axes, textures, noise, thresholds).
    pub seed: u64,
    /// Sequence length, s.
    pub seconds: f64,
    /// Rectified stereo calibration shared by the RGB and event pairs.
    pub calib: StereoCalib,
    /// RGB cameras.
    pub rgb: RgbParams,
    /// Event cameras.
    pub events: EventParams,
    /// Rendering quality.
    pub render: RenderParams,
    /// Light and background.
    pub lighting: LightingParams,
    /// Object motion.
    pub motion: MotionParams,
    /// Appearance damage (scene c), `None` for a clean scene.
    pub damage: Option<DamageParams>,
    /// Ground-truth output.
    pub truth: TruthParams,
    /// The object mesh (metres, origin at its centre, colours per face or vertex); `None` = the Rubik's cube.
    pub object: Option<MeshData>,
}

/// The default calibration (`sim-default.toml`): 346×260, f = 300 px, centred, 0.1 m baseline.
pub const DEFAULT_CALIB: StereoCalib = StereoCalib {
    width: 346,
    height: 260,
    fx: 300.0,
    fy: 300.0,
    cx: 172.5,
    cy: 129.5,
    baseline_m: 0.1,
};

impl SimConfig {
    /// The defaults for `scene` with `seed`, 6 s long.
    pub fn new(scene: SceneKind, seed: u64) -> Self {
        let (motion, damage) = match scene {
            SceneKind::A => (MotionParams::Spin(SpinParams::default()), None),
            SceneKind::B => (MotionParams::Pendulum(PendulumParams::default()), None),
            SceneKind::C => (
                MotionParams::Spin(SpinParams::default()),
                Some(DamageParams::default()),
            ),
        };
        Self {
            scene,
            seed,
            seconds: 6.0,
            calib: DEFAULT_CALIB,
            rgb: RgbParams::default(),
            events: EventParams::default(),
            render: RenderParams::default(),
            lighting: LightingParams::default(),
            motion,
            damage,
            truth: TruthParams::default(),
            object: None,
        }
    }

    /// The same configuration with a sequence length of `seconds`.
    #[must_use]
    pub fn with_seconds(mut self, seconds: f64) -> Self {
        self.seconds = seconds;
        self
    }

    /// The same configuration with `calib`.
    #[must_use]
    pub const fn with_calib(mut self, calib: StereoCalib) -> Self {
        self.calib = calib;
        self
    }

    /// The same configuration watching `mesh` instead of the Rubik's cube.
    #[must_use]
    pub fn with_object(mut self, mesh: MeshData) -> Self {
        self.object = Some(mesh);
        self
    }

    /// The same configuration without any camera noise (no shot/read noise, no event noise, no damage
    /// noise): for tests of geometry.
    #[must_use]
    pub fn without_noise(mut self) -> Self {
        self.rgb.shot_noise = false;
        self.rgb.read_noise_e = 0.0;
        self.events.noise_rate_hz = 0.0;
        self.events.leak_rate_hz = 0.0;
        if let Some(d) = &mut self.damage {
            d.gaussian_sigma = 0.0;
            d.salt_pepper_rate = 0.0;
            d.pixel_replacement_rate = 0.0;
            d.extra_event_noise_hz = 0.0;
        }
        self
    }

    /// Sequence length, µs.
    pub fn duration_us(&self) -> u64 {
        (self.seconds * 1e6).round().max(0.0) as u64
    }

    /// Checks every value; the error names the field.
    pub fn validate(&self) -> Result<(), crate::SimError> {
        use crate::SimError;
        self.calib.validate().map_err(SimError::Calib)?;
        let bad = |key: &'static str, value: f64, reason: &'static str| SimError::Invalid {
            key,
            value: value.to_string(),
            reason,
        };
        let check = |key: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(bad(key, v, "out of range"))
            }
        };
        check("seconds", self.seconds, 0.0, 1e5)?;
        check("rgb.fps", self.rgb.fps, 0.1, 10_000.0)?;
        check("rgb.exposure_us", f64::from(self.rgb.exposure_us), 1.0, 1e6)?;
        if f64::from(self.rgb.exposure_us) > 1e6 / self.rgb.fps {
            return Err(bad(
                "rgb.exposure_us",
                f64::from(self.rgb.exposure_us),
                "longer than the frame period",
            ));
        }
        check("rgb.full_well_e", self.rgb.full_well_e, 1.0, 1e9)?;
        check("rgb.read_noise_e", self.rgb.read_noise_e, 0.0, 1e6)?;
        check("rgb.gain", self.rgb.gain, 1e-3, 1e4)?;
        check("rgb.gamma", self.rgb.gamma, 0.1, 10.0)?;
        let e = &self.events;
        check("events.contrast_threshold", e.contrast_threshold, 0.01, 5.0)?;
        check("events.contrast_sigma", e.contrast_sigma, 0.0, 1.0)?;
        check("events.min_threshold", e.min_threshold, 1e-3, 5.0)?;
        check("events.noise_rate_hz", e.noise_rate_hz, 0.0, 1e5)?;
        check("events.leak_rate_hz", e.leak_rate_hz, 0.0, 1e5)?;
        check("events.log_eps", e.log_eps, 1e-9, 1.0)?;
        check(
            "events.max_log_step_fraction",
            e.max_log_step_fraction,
            1e-3,
            10.0,
        )?;
        check(
            "events.max_motion_per_step_px",
            e.max_motion_per_step_px,
            1e-3,
            100.0,
        )?;
        if e.min_step_us == 0 || e.min_step_us > e.max_step_us {
            return Err(bad(
                "events.min_step_us",
                f64::from(e.min_step_us),
                "must be in 1..=max_step_us",
            ));
        }
        check(
            "render.samples_per_pixel",
            f64::from(self.render.samples_per_pixel),
            1.0,
            64.0,
        )?;
        check(
            "lighting.background_depth_m",
            self.lighting.background_depth_m,
            0.05,
            1e4,
        )?;
        check(
            "lighting.illumination",
            self.lighting.illumination,
            1e-6,
            1e3,
        )?;
        check("truth.grid_hz", self.truth.grid_hz, 1.0, 1e6)?;
        match &self.motion {
            MotionParams::Spin(s) => {
                check("motion.omega_min_rad_s", s.omega_min_rad_s, 1e-6, 1e4)?;
                check(
                    "motion.omega_max_rad_s",
                    s.omega_max_rad_s,
                    s.omega_min_rad_s,
                    1e4,
                )?;
                check("motion.ramp_period_s", s.ramp_period_s, 1e-3, 1e5)?;
            }
            MotionParams::Pendulum(p) => {
                check("motion.length_m", p.length_m, 1e-3, 100.0)?;
                check("motion.amplitude_rad", p.amplitude_rad, 0.0, 3.0)?;
                check("motion.damping_per_s", p.damping_per_s, 0.0, 100.0)?;
                check("motion.gravity_m_s2", p.gravity_m_s2, 1e-3, 1e3)?;
                check("motion.release_s", p.release_s, 0.0, 1e5)?;
                check("motion.twist_period_s", p.twist_period_s, 1e-3, 1e5)?;
            }
            MotionParams::Linear(l) => {
                let q = l.orientation_wxyz;
                let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
                check("motion.orientation_wxyz (norm)", n, 1e-6, 1e6)?;
            }
        }
        if let Some(d) = &self.damage {
            check("damage.gaussian_sigma", d.gaussian_sigma, 0.0, 1.0)?;
            check("damage.salt_pepper_rate", d.salt_pepper_rate, 0.0, 1.0)?;
            check(
                "damage.pixel_replacement_rate",
                d.pixel_replacement_rate,
                0.0,
                1.0,
            )?;
            check("damage.occluder_depth_m", d.occluder_depth_m, 0.02, 100.0)?;
            check(
                "damage.extra_event_noise_hz",
                d.extra_event_noise_hz,
                0.0,
                1e5,
            )?;
        }
        Ok(())
    }
}
