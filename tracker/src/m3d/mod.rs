//! M3D, the multi-modal 3D centre tracker (paper §III-B): feature points tracked with pyramidal
//! Lucas–Kanade, clustered by motion consistency (Eq. 1), the dominant moving cluster triangulated
//! into the object's 3D centre (Eq. 2, with per-feature epipolar matching and a robust median).
//!
//! Modality-agnostic: an event window becomes an 8-bit tracking image ([`event_frame`]), an RGB or grey
//! frame becomes its luminance, and from there the same code runs on both. Each modality keeps its own
//! pyramids and tracks (LK between an event frame and an RGB frame would compare unlike images), so
//! [`M3d::step_events`] can run at the event-window rate (500 Hz for 2 ms windows) and
//! [`M3d::step_frames`] at the RGB rate, interleaved.
//!
//! Frames and units: pixels of the rectified left (or right) image, (0, 0) at the centre of the
//! top-left pixel; the centre is in the left camera frame (x right, y down, z forward), metres.
//! On event windows the centre itself comes from the object's event outline in both eyes
//! ([`outline`]), filtered over windows; the features give the outline's first region and the
//! cluster. Everything is allocated in [`M3d::new`]; a step allocates nothing and its work is
//! bounded by the configuration (features, levels, iterations, window, events per window).

pub mod cluster;
pub mod event_frame;
pub mod features;
pub mod image;
pub mod lk;
pub mod outline;

use alloc::vec;
use alloc::vec::Vec;
use cluster::Clusterer;
use core::fmt;
use event_frame::{EventFrame, EventFrameView};
use features::Detector;
use image::{GrayView, Pyramid};
use lk::{Lk, LkParams, TemplateSlot};
use nalgebra::Vector3;
use posestreamer_hal::calib::{CalibError, StereoCalib};
use posestreamer_hal::camera::ImageFrame;
use posestreamer_hal::event::Event;

/// A stereo match must land within this many pixels of the left point's row (rectified images).
pub const EPIPOLAR_TOL_PX: f32 = 1.0;
/// Fewest matched points for a disparity median, and fewest points of a dominant cluster.
pub const MIN_CLUSTER_POINTS: usize = 4;
/// Grey level of the event tracking image below which a pixel counts as without recent events
/// (one event's splat decays below it after about four windows).
const EVENT_MIN_SUPPORT: u8 = 4;
/// [`Centre2d::BoxCentre`] spans the `BOX_QUANTILE` … `1 − BOX_QUANTILE` quantiles of the points in
/// x and y, so a few stray points do not stretch the box.
const BOX_QUANTILE: f32 = 0.1;
/// Outline boxes span the `SILHOUETTE_QUANTILE` … `1 − SILHOUETTE_QUANTILE` quantiles of the events.
const SILHOUETTE_QUANTILE: f32 = 0.03;
/// Left and right outline centres must lie within this many rows of each other (rectified), px.
const SILHOUETTE_ROW_TOL_PX: f32 = 3.0;
/// Fewest events in an outline region.
const MIN_OUTLINE_EVENTS: usize = 20;
/// The first outline is sought in the cluster's box grown by this share of its size (+ [`OUTLINE_SEED_PX`]).
const OUTLINE_SEED_REL: f32 = 0.5;
/// Absolute growth of the first outline's seed region on each side, px.
const OUTLINE_SEED_PX: f32 = 8.0;
/// Later outlines are sought in the last one, moved, grown by this share of its size (+ px below).
const OUTLINE_GROW_REL: f32 = 0.3;
/// Absolute growth of an outline region on each side, px.
const OUTLINE_GROW_PX: f32 = 4.0;
/// Most boxes per outline while it settles.
const OUTLINE_ROUNDS: usize = 4;
/// Variance of one outline centre coordinate from [`OUTLINE_REF_EVENTS`] or more events, px².
const OUTLINE_VAR_PX2: f64 = 1.0;
/// With fewer events the variance grows as `OUTLINE_REF_EVENTS / n`.
const OUTLINE_REF_EVENTS: f64 = 1000.0;
/// Acceleration noise of the outline filters, px²/s³.
const OUTLINE_Q_PX2_S3: f64 = 1.0e5;
/// Prior velocity spread of a new outline filter, px/s.
const OUTLINE_V0_PX_S: f64 = 300.0;
/// Measurements whose normalised innovation² exceeds this (any axis) are dropped as outliers.
const OUTLINE_GATE_NIS: f64 = 25.0;
/// After this many dropped measurements in a row the filter restarts.
const OUTLINE_MAX_MISSES: u32 = 5;
/// The filter's prediction is reported at most this long after its last measurement, µs.
const OUTLINE_HOLD_US: u64 = 50_000;
/// Pyramid levels of the backward track of the forward–backward check. It starts from the forward
/// result minus the point's last motion, within a pixel or two of the start for a correct forward
/// track, so the finest level converges; from a wrong forward match the coarse levels are not
/// needed to fail the check (the round trip ends far from the start either way).
const FB_LEVELS: usize = 1;
/// Pyramid levels of the forward track on event windows. A window lasts a few ms, so a point moves
/// a few pixels beyond its constant-velocity prediction at most (the cube's fastest vertices in
/// scene a: about 3 px per 2 ms in all), well inside the ±2 · window / 2 px that two levels
/// capture; the RGB track keeps the configured pyramid for its larger inter-frame motion.
const EVENT_LK_LEVELS: usize = 2;
/// Largest LK window on event frames, px. The event image is a blurred edge map (edges a few px
/// wide): a 15 px window holds enough of an edge crossing to fix both coordinates, and costs about
/// half of a 21 px one (16 lanes × 15 rows against 24 × 21); the RGB track keeps `lk_window_px`.
pub const EVENT_LK_WINDOW_PX: usize = 15;
/// Event points whose finest LK template is kept between windows (see [`lk::TemplateSlot`]); a
/// point beyond samples it again, the same floats. Simulated event windows (scene a's cube and
/// L-block, scene c's cube, seed 201) track 11–53 points on average and at most 86: 64 slots keep
/// nearly all, in 0.19 MiB instead of the 0.74 of one per [`M3dConfig::max_features`].
const EVENT_LK_TEMPLATE_SLOTS: usize = 64;
/// Points of the dominant cluster used by the global disparity search when no prior exists.
const SEARCH_POINTS: usize = 32;
/// Half side of the search patches at the top pyramid level, px.
const SEARCH_HALF: usize = 4;

/// How the dominant cluster's 2D centre is taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Centre2d {
    /// The mean of the cluster's points (the paper's centroid).
    Mean,
    /// The midpoint of the cluster's robust bounding box (10 % … 90 % quantiles in x and y): features
    /// (texture corners, event-frame edges) are not spread evenly over the object, so their mean leans
    /// towards the busier side, while the outer points sit near the silhouette, whose box is centred
    /// on the object's projection.
    #[default]
    BoxCentre,
}

/// M3D's parameters; names and units follow the `[tracker]` keys of the board profiles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct M3dConfig {
    /// Most feature points tracked per modality (8..=512).
    pub max_features: usize,
    /// Re-detect features when fewer are tracked (1..=`max_features`).
    pub min_features: usize,
    /// Minimum spacing of detected features, px (1..=100).
    pub feature_min_distance_px: f32,
    /// LK pyramid levels, 1 = none (1..=6).
    pub pyramid_levels: usize,
    /// LK window side, px, odd (5..=41); event frames use at most [`EVENT_LK_WINDOW_PX`].
    pub lk_window_px: usize,
    /// LK iterations per level (1..=100).
    pub lk_iterations: u32,
    /// LK convergence step, px (1e-6..=1).
    pub lk_epsilon_px: f32,
    /// Forward–backward error that drops a track, px (0.01..=20).
    pub lk_fb_threshold_px: f32,
    /// Weight λ of the normalised position in Eq. (1) (paper: 0.3), 0..=10.
    pub cluster_lambda: f32,
    /// Linking distance τ of Eq. (1) in z-scored feature space (0.001..=10).
    pub cluster_tau: f32,
    /// Nearest accepted centre depth, m (> 0).
    pub depth_min_m: f64,
    /// Farthest accepted centre depth, m (> `depth_min_m`).
    pub depth_max_m: f64,
    /// Cap of events per window and camera (100..=1 000 000); beyond it events are subsampled evenly.
    pub event_window_max_events: usize,
    /// A cluster is moving (a target candidate) when its mean |Δp| per step is at least this, px.
    /// Static background has |Δp| ≈ 0 and never becomes the target; see [`M3d`].
    pub cluster_min_motion_px: f32,
    /// Smallest spread of Δp the z-score of Eq. (1) divides by, px per step (0 = Eq. (1) verbatim);
    /// keeps a target with only sub-pixel internal motion differences in one piece.
    pub cluster_motion_std_floor_px: f32,
    /// The Δp spread floor is also at least this times the mean |Δp| of all points (0 = off): a
    /// spinning object's points differ in motion by about their mean speed, which must not split it,
    /// while a moving object over static background has a spread of the same order as the mean
    /// (so the floor leaves Eq. (1) as written there).
    pub cluster_motion_std_floor_rel: f32,
    /// Most points of the dominant cluster matched left → right per step (1..=`max_features`).
    pub stereo_max_points: usize,
    /// Distance from the visible surface (where features lie) to the object's centre along the view
    /// ray, m (0 = report the surface centroid); the integration sets it from the object model.
    pub centre_depth_offset_m: f64,
    /// Smallest LK structure-tensor minimum eigenvalue per window pixel, intensity²/px².
    pub lk_min_eig: f32,
    /// Which 2D centre of the dominant cluster is triangulated.
    pub centre_2d: Centre2d,
    /// On event windows, triangulate the centres of the left and right event outlines around the
    /// cluster (unbiased for centrally symmetric objects) instead of the feature centre at the
    /// features' median depth; see `Engine::silhouette_centre`.
    pub centre_from_events: bool,
}

impl Default for M3dConfig {
    /// The values of `firmware-config/boards/sim-default.toml` (and conservative extras).
    fn default() -> Self {
        Self {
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
            event_window_max_events: 20000,
            cluster_min_motion_px: 0.01,
            cluster_motion_std_floor_px: 0.5,
            cluster_motion_std_floor_rel: 1.0,
            stereo_max_points: 32,
            centre_depth_offset_m: 0.0,
            lk_min_eig: 0.1,
            centre_2d: Centre2d::BoxCentre,
            centre_from_events: true,
        }
    }
}

/// Why M3D could not be built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum M3dError {
    /// A configuration value is outside its range.
    InvalidConfig {
        /// The `[tracker]` key.
        key: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// The calibration is invalid.
    Calib(CalibError),
    /// The image is too small for the pyramid and window (or larger than 65 535 px a side).
    ImageSize {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
}

impl fmt::Display for M3dError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::InvalidConfig { key, value } => {
                write!(f, "tracker.{key} = {value} is out of range")
            }
            Self::Calib(e) => write!(f, "{e}"),
            Self::ImageSize { width, height } => {
                write!(
                    f,
                    "image {width}x{height} is too small for the M3D pyramid and window"
                )
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for M3dError {}

impl M3dConfig {
    /// Checks every value against its range, naming the first bad key.
    pub fn validate(&self) -> Result<(), M3dError> {
        let bad = |key, value: f64| Err(M3dError::InvalidConfig { key, value });
        let mf = self.max_features;
        let checks: [(&'static str, f64, f64, f64); 15] = [
            ("max_features", mf as f64, 8.0, 512.0),
            ("min_features", self.min_features as f64, 1.0, mf as f64),
            (
                "feature_min_distance_px",
                f64::from(self.feature_min_distance_px),
                1.0,
                100.0,
            ),
            ("pyramid_levels", self.pyramid_levels as f64, 1.0, 6.0),
            ("lk_window_px", self.lk_window_px as f64, 5.0, 41.0),
            ("lk_iterations", f64::from(self.lk_iterations), 1.0, 100.0),
            ("lk_epsilon_px", f64::from(self.lk_epsilon_px), 1e-6, 1.0),
            (
                "lk_fb_threshold_px",
                f64::from(self.lk_fb_threshold_px),
                0.01,
                20.0,
            ),
            ("cluster_lambda", f64::from(self.cluster_lambda), 0.0, 10.0),
            ("cluster_tau", f64::from(self.cluster_tau), 0.001, 10.0),
            (
                "event_window_max_events",
                self.event_window_max_events as f64,
                100.0,
                1e6,
            ),
            (
                "stereo_max_points",
                self.stereo_max_points as f64,
                1.0,
                mf as f64,
            ),
            (
                "cluster_min_motion_px",
                f64::from(self.cluster_min_motion_px),
                0.0,
                100.0,
            ),
            (
                "cluster_motion_std_floor_px",
                f64::from(self.cluster_motion_std_floor_px),
                0.0,
                100.0,
            ),
            (
                "cluster_motion_std_floor_rel",
                f64::from(self.cluster_motion_std_floor_rel),
                0.0,
                10.0,
            ),
        ];
        for (key, v, lo, hi) in checks {
            if !(v >= lo && v <= hi) {
                return bad(key, v);
            }
        }
        if self.lk_window_px % 2 == 0 {
            return bad("lk_window_px", self.lk_window_px as f64);
        }
        if !(self.depth_min_m > 0.0 && self.depth_min_m.is_finite()) {
            return bad("depth_min_m", self.depth_min_m);
        }
        if !(self.depth_max_m > self.depth_min_m && self.depth_max_m.is_finite()) {
            return bad("depth_max_m", self.depth_max_m);
        }
        if !self.centre_depth_offset_m.is_finite() || self.centre_depth_offset_m.abs() >= 10.0 {
            return bad("centre_depth_offset_m", self.centre_depth_offset_m);
        }
        if !(self.lk_min_eig >= 0.0 && self.lk_min_eig.is_finite()) {
            return bad("lk_min_eig", f64::from(self.lk_min_eig));
        }
        Ok(())
    }
}

/// Which camera of the stereo pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// The left (reference) camera.
    Left,
    /// The right camera (at +baseline along x).
    Right,
}

/// What one M3D step measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct M3dOutput {
    /// Sensor time of the input, µs (end of the event window, or the left frame's mid-exposure).
    pub t_us: u64,
    /// The object's 3D centre in the left camera frame at `t_us`, m; `None` without a dominant
    /// cluster, enough stereo matches, a positive disparity or a depth in the configured range. On
    /// event windows with [`M3dConfig::centre_from_events`], once an outline was measured: the outline
    /// filter's centre predicted to the window's end (see `Engine::silhouette_centre`).
    pub centre_cam_m: Option<Vector3<f64>>,
    /// Centroid of the dominant cluster in the left image, px.
    pub centroid_left_px: Option<[f64; 2]>,
    /// Median left − right disparity of the cluster's matched points, px (> 0).
    pub disparity_px: Option<f64>,
    /// Points in the dominant cluster.
    pub cluster_len: usize,
    /// Points tracked through this step (forward–backward check passed).
    pub tracked: usize,
    /// Cluster points matched in the right image.
    pub stereo_matches: usize,
    /// Bounding box of the dominant cluster in the left image `[x_min, y_min, x_max, y_max]`, px.
    pub bbox_left_px: Option<[f32; 4]>,
    /// Points newly detected this step.
    pub detected: usize,
    /// True when the input did not fit the calibration (wrong frame size): nothing was done.
    pub rejected_input: bool,
}

/// One tracked feature point.
#[derive(Clone, Copy, Debug, Default)]
struct Feature {
    /// Position in the newest left image, px.
    pos: [f32; 2],
    /// Last displacement, px per step (the prediction for the next step).
    vel: [f32; 2],
    /// Last left − right disparity, px; NaN when unknown.
    disp: f32,
    /// Member of the target cluster at the last step that had one.
    object: bool,
    /// LK template slot holding this point's finest template in the newest left image (kept by
    /// the backward track of the last step, see [`TemplateSlot`]); `None` for a new point.
    template: Option<u16>,
}

/// Per-modality state: pyramids of the previous and current left image and of the current right
/// one, and the tracks.
#[derive(Clone, Debug)]
struct Track {
    left: [Pyramid; 2],
    /// Only the current right image is read (stereo matching); rebuilt with each new left one.
    right: Pyramid,
    cur: usize,
    have_prev: bool,
    feats: Vec<Feature>,
    prev_pts: Vec<[f32; 2]>,
    next_pts: Vec<[f32; 2]>,
    back_pts: Vec<[f32; 2]>,
    ok_fwd: Vec<bool>,
    ok_back: Vec<bool>,
    motion: Vec<[f32; 2]>,
    members: Vec<u16>,
    disps: Vec<f32>,
    new_pts: Vec<[f32; 2]>,
    last_disp: Option<f32>,
    /// Event frames: the outline filter, live after the first outline measurement.
    outline: Option<OutlineFilter>,
    /// End time of the last step, µs.
    last_t_us: Option<u64>,
    /// How many steps the tracking image lags behind the step's time (see [`event_frame`]).
    lag_steps: f32,
    /// Event frames only: a track whose 3×3 neighbourhood in the new image is all below this grey
    /// level sits where no event fired recently (it slid off the moving edges) and is dropped; 0 = off.
    min_support: u8,
    /// Pyramid levels of the forward track (event windows: at most [`EVENT_LK_LEVELS`]).
    fwd_levels: usize,
    /// The event track (LK with the event window, see [`EVENT_LK_WINDOW_PX`]).
    events: bool,
}

impl Track {
    fn new(w: usize, h: usize, cfg: &M3dConfig, lag_steps: f32, min_support: u8) -> Self {
        let n = cfg.max_features;
        let pyr = || Pyramid::new(w, h, cfg.pyramid_levels);
        Self {
            left: [pyr(), pyr()],
            right: pyr(),
            cur: 0,
            have_prev: false,
            feats: Vec::with_capacity(n),
            prev_pts: vec![[0.0; 2]; n],
            next_pts: vec![[0.0; 2]; n],
            back_pts: vec![[0.0; 2]; n],
            ok_fwd: vec![false; n],
            ok_back: vec![false; n],
            motion: vec![[0.0; 2]; n],
            members: Vec::with_capacity(n),
            disps: Vec::with_capacity(n),
            new_pts: Vec::with_capacity(n),
            last_disp: None,
            outline: None,
            last_t_us: None,
            lag_steps,
            min_support,
            fwd_levels: usize::MAX,
            events: false,
        }
    }
}

/// Constant-velocity filters of the outline's left centre and disparity (see
/// `Engine::silhouette_centre`).
#[derive(Clone, Copy, Debug)]
struct OutlineFilter {
    /// u, v (left, px) and d (px), at `t_us`.
    axes: [outline::Cv1; 3],
    /// Time of the last fused measurement, µs.
    t_us: u64,
    /// The last left and right outline boxes, px.
    boxes: [[f32; 4]; 2],
    /// Measurements dropped in a row by the gate.
    misses: u32,
    /// The last window's measurement was fused (the filter is locked on the outline).
    fused_last: bool,
}

impl OutlineFilter {
    /// Whether [`Engine::silhouette_centre`] drops the filter at the window ending `t_us`: no
    /// measurement fused for [`OUTLINE_HOLD_US`], or [`OUTLINE_MAX_MISSES`] rejected in a row.
    fn is_stale(&self, t_us: u64) -> bool {
        t_us.saturating_sub(self.t_us) > OUTLINE_HOLD_US || self.misses >= OUTLINE_MAX_MISSES
    }
}

/// One window's outline measurement (see `Engine::outline_measure`).
#[derive(Clone, Copy, Debug)]
struct OutlineMeasurement {
    /// u, v of the left outline centre and the outline disparity d, px.
    z: [f64; 3],
    /// Their variances, px².
    var: [f64; 3],
    /// The left and right outline boxes, px.
    boxes: [[f32; 4]; 2],
}

/// The shared machinery both modalities run through.
#[derive(Clone, Debug)]
struct Engine {
    cfg: M3dConfig,
    calib: StereoCalib,
    lk: Lk,
    /// LK of the event track: window at most [`EVENT_LK_WINDOW_PX`].
    lk_events: Lk,
    clusterer: Clusterer,
    detector: Detector,
    search_cost: Vec<u32>,
    qx: Vec<f32>,
    qy: Vec<f32>,
    outliner: outline::Outliner,
    d_min_px: f32,
    d_max_px: f32,
}

/// The multi-modal 3D centre tracker.
///
/// Static background is kept out of the target as follows: Eq. (1) clusters all tracked points;
/// a cluster is a target candidate only when its mean |Δp| is at least
/// [`M3dConfig::cluster_min_motion_px`], and among candidates the one with the largest
/// `len × mean |Δp|` wins (size alone could pick a large static background cluster; motion alone a
/// few outliers). When no cluster moves (the object paused), the points that were in the target at the
/// last step that had one are used. On event frames the background fires no events, so it has no
/// features in the first place.
#[derive(Clone, Debug)]
pub struct M3d {
    engine: Engine,
    ev_left: EventFrame,
    ev_right: EventFrame,
    events: Track,
    frames: Track,
}

impl M3d {
    /// Validates `config` and `calib` and allocates every buffer (pyramids, event frames, tracks).
    pub fn new(config: M3dConfig, calib: StereoCalib) -> Result<Self, M3dError> {
        config.validate()?;
        calib.validate().map_err(M3dError::Calib)?;
        let (w, h) = (calib.width as usize, calib.height as usize);
        let (tw, th) = image::level_size(w, h, config.pyramid_levels - 1);
        if w > usize::from(u16::MAX)
            || h > usize::from(u16::MAX)
            || tw < 8
            || th < 8
            || w <= config.lk_window_px + 4
            || h <= config.lk_window_px + 4
        {
            return Err(M3dError::ImageSize {
                width: calib.width,
                height: calib.height,
            });
        }
        let fb = calib.fx * calib.baseline_m;
        let d_min_px = (fb / config.depth_max_m) as f32;
        let d_max_px = ((fb / config.depth_min_m) as f32).min(w as f32);
        let top = 1usize << (config.pyramid_levels - 1);
        let lk = Lk::new(LkParams {
            window_px: config.lk_window_px,
            iterations: config.lk_iterations,
            epsilon_px: config.lk_epsilon_px,
            min_eig: config.lk_min_eig,
        });
        let lk_events = Lk::with_template_slots(
            LkParams {
                window_px: config.lk_window_px.min(EVENT_LK_WINDOW_PX),
                ..*lk.params()
            },
            config.max_features.min(EVENT_LK_TEMPLATE_SLOTS),
        );
        Ok(Self {
            engine: Engine {
                cfg: config,
                calib,
                lk,
                lk_events,
                clusterer: Clusterer::new(config.max_features),
                detector: Detector::new(w, h, config.feature_min_distance_px, config.max_features),
                search_cost: vec![0; 2 * ((d_max_px as usize) / top + 2)],
                qx: Vec::with_capacity(config.max_features),
                qy: Vec::with_capacity(config.max_features),
                outliner: outline::Outliner::new(w, h),
                d_min_px,
                d_max_px,
            },
            ev_left: EventFrame::new(w, h, config.event_window_max_events),
            ev_right: EventFrame::new(w, h, config.event_window_max_events),
            events: Track {
                fwd_levels: EVENT_LK_LEVELS,
                events: true,
                ..Track::new(
                    w,
                    h,
                    &config,
                    event_frame::TRACE_LAG_WINDOWS,
                    EVENT_MIN_SUPPORT,
                )
            },
            frames: Track::new(w, h, &config, 0.0, 0),
        })
    }

    /// LK work counters since the last call (points, templates, iterations), reset to zero.
    pub fn take_lk_stats(&mut self) -> lk::LkStats {
        let (a, b) = (
            self.engine.lk.take_stats(),
            self.engine.lk_events.take_stats(),
        );
        lk::LkStats {
            points: a.points + b.points,
            templates: a.templates + b.templates,
            iterations: a.iterations + b.iterations,
        }
    }

    /// The configuration in use.
    pub const fn config(&self) -> &M3dConfig {
        &self.engine.cfg
    }

    /// One event window per camera, ending at `t_us` (µs): accumulate, track, cluster, triangulate.
    /// Events beyond the sensor are skipped; beyond `event_window_max_events` they are subsampled.
    pub fn step_events(&mut self, left: &[Event], right: &[Event], t_us: u64) -> M3dOutput {
        self.step_events_with(left, right, t_us, false)
    }

    /// As [`M3d::step_events`] for a caller that needs only the centre: while the outline filter
    /// is locked (it fused the last window's outline, see [`M3dConfig::centre_from_events`]), the
    /// window's outline alone updates it and the features rest. A locked filter's centre does not
    /// depend on them (they only seed an outline), so that centre is the one `step_events` gives
    /// from the same filter, for a fraction of the work (tracking, clustering and re-detecting up
    /// to [`M3dConfig::max_features`] points). The features are detected afresh on the window
    /// after the filter fails to fuse one, and seed the next outline a window later than
    /// continuous tracks would; the output's feature fields are empty while they rest.
    pub fn step_events_for_centre(
        &mut self,
        left: &[Event],
        right: &[Event],
        t_us: u64,
    ) -> M3dOutput {
        self.step_events_with(left, right, t_us, true)
    }

    fn step_events_with(
        &mut self,
        left: &[Event],
        right: &[Event],
        t_us: u64,
        centre_only: bool,
    ) -> M3dOutput {
        let cap = self.engine.cfg.event_window_max_events;
        self.ev_left.accumulate(left, cap, t_us);
        self.ev_right.accumulate(right, cap, t_us);
        let t = &mut self.events;
        let sites = [self.ev_left.sites(), self.ev_right.sites()];
        if centre_only && self.engine.outline_locked(t, t_us) {
            return self.engine.step_outline(t, sites, t_us);
        }
        let nxt = t.cur ^ 1;
        let ok = t.left[nxt].build_sparse_saturating(self.ev_left.trace(), self.ev_left.spans())
            && t.right
                .build_sparse_saturating(self.ev_right.trace(), self.ev_right.spans());
        if !ok {
            return M3dOutput {
                t_us,
                rejected_input: true,
                ..M3dOutput::default()
            };
        }
        self.engine.step(t, t_us, Some(sites))
    }

    /// One stereo pair of RGB or grey frames (the calibration's size); timed by the left frame.
    pub fn step_frames(&mut self, left: &ImageFrame<'_>, right: &ImageFrame<'_>) -> M3dOutput {
        let t_us = left.t_us();
        let t = &mut self.frames;
        let nxt = t.cur ^ 1;
        let ok = t.left[nxt].build_from_frame(left) && t.right.build_from_frame(right);
        if !ok {
            return M3dOutput {
                t_us,
                rejected_input: true,
                ..M3dOutput::default()
            };
        }
        self.engine.step(t, t_us, None)
    }

    /// The pyramids (left, right) of the last RGB pair that [`M3d::step_frames`] loaded.
    pub fn frame_pyramids(&self) -> (&Pyramid, &Pyramid) {
        let t = &self.frames;
        (&t.left[t.cur], &t.right)
    }

    /// The current event frame of one camera (time surface, trace, recent pixels), for the
    /// Ray Pose Filter to score against.
    pub fn event_frame(&self, side: Side) -> EventFrameView<'_> {
        match side {
            Side::Left => self.ev_left.view(),
            Side::Right => self.ev_right.view(),
        }
    }

    /// Forgets every track of both modalities (the next step starts afresh).
    pub fn reset(&mut self) {
        self.events.forget();
        self.frames.forget();
    }

    /// Tells M3D that a stereo pair went by without [`M3d::step_frames`]: the RGB tracks, which
    /// LK continues from one pair to the next, are forgotten, so the next pair starts afresh
    /// instead of matching against an older pair.
    pub fn skip_frames(&mut self) {
        self.frames.forget();
    }
}

impl Track {
    /// Drops the features and the history (the next step detects afresh).
    fn forget(&mut self) {
        self.feats.clear();
        self.have_prev = false;
        self.last_disp = None;
        self.outline = None;
        self.last_t_us = None;
    }
}

impl Engine {
    /// Whether `t`'s outline filter is locked at the window ending `t_us`: it fused the last
    /// window's outline and [`Engine::silhouette_centre`] will not drop it.
    fn outline_locked(&self, t: &Track, t_us: u64) -> bool {
        self.cfg.centre_from_events
            && t.outline
                .as_ref()
                .is_some_and(|f| f.fused_last && !f.is_stale(t_us))
    }

    /// One event step of a locked outline filter (see [`M3d::step_events_for_centre`]): the
    /// window's outline updates the centre; the features are dropped, to be detected afresh once
    /// the filter loses the outline.
    fn step_outline(&mut self, t: &mut Track, sites: [&[u32]; 2], t_us: u64) -> M3dOutput {
        let mut out = M3dOutput {
            t_us,
            ..M3dOutput::default()
        };
        t.feats.clear();
        t.members.clear();
        self.silhouette_centre(t, sites, t_us, &mut out);
        // As in `triangulate`: the filter's disparity is the prior for when features are matched
        // again.
        if let Some(f) = &t.outline {
            t.last_disp = Some(f.axes[2].x as f32);
        }
        out
    }

    /// Runs one step on `t`, whose `left[cur ^ 1]` and `right` hold the new pyramids.
    /// `sites` (event pixels of the left and right window) restrict re-detection to where events
    /// fired and give the silhouettes for the centre.
    fn step(&mut self, t: &mut Track, t_us: u64, sites: Option<[&[u32]; 2]>) -> M3dOutput {
        let mut out = M3dOutput {
            t_us,
            ..M3dOutput::default()
        };
        let (prev, cur) = (t.cur, t.cur ^ 1);
        t.cur = cur;
        let n = t.feats.len();
        if t.have_prev && n > 0 {
            self.track_features(t, prev, cur);
            out.tracked = t.feats.len();
            self.select_target(t);
            out.cluster_len = t.members.len();
            self.triangulate(t, cur, sites.is_some(), &mut out);
        } else {
            t.members.clear();
        }
        if let (Some(s), true) = (sites, self.cfg.centre_from_events) {
            self.silhouette_centre(t, s, t_us, &mut out);
        }
        t.have_prev = true;
        if t.feats.len() < self.cfg.min_features {
            out.detected = self.detect(t, cur, sites.map(|s| s[0]));
        }
        out
    }

    /// Forward LK prev → cur from a constant-velocity guess, backward LK cur → prev, drop tracks whose
    /// round trip misses by more than `lk_fb_threshold_px`; fills `motion` with Δp and keeps `prev_pts`
    /// (p^t) of the survivors.
    fn track_features(&mut self, t: &mut Track, prev: usize, cur: usize) {
        let n = t.feats.len();
        for (i, f) in t.feats.iter().enumerate() {
            t.prev_pts[i] = f.pos;
            t.next_pts[i] = [f.pos[0] + f.vel[0], f.pos[1] + f.vel[1]];
        }
        let lk = if t.events {
            &mut self.lk_events
        } else {
            &mut self.lk
        };
        // The finest template of a point at p is the one its backward track sampled at the last
        // step (same image and point; on event windows, whose LK keeps slots).
        let feats = &t.feats;
        lk.track_levels(
            &t.left[prev],
            &t.left[cur],
            &t.prev_pts[..n],
            &mut t.next_pts[..n],
            &mut t.ok_fwd[..n],
            t.fwd_levels,
            |i| {
                feats[i]
                    .template
                    .map_or(TemplateSlot::Sample, |k| TemplateSlot::Load(usize::from(k)))
            },
        );
        // The backward track starts from the same constant-velocity prediction, reversed, never from
        // the known answer p (which would pull a wrong forward match back and pass the check); it
        // runs on the finest [`FB_LEVELS`] only.
        for (i, f) in t.feats.iter().enumerate() {
            t.back_pts[i] = [t.next_pts[i][0] - f.vel[0], t.next_pts[i][1] - f.vel[1]];
        }
        lk.track_levels(
            &t.left[cur],
            &t.left[prev],
            &t.next_pts[..n],
            &mut t.back_pts[..n],
            &mut t.ok_back[..n],
            FB_LEVELS,
            TemplateSlot::Save,
        );
        let fb2 = self.cfg.lk_fb_threshold_px * self.cfg.lk_fb_threshold_px;
        let img = t.left[cur].level(0);
        let mut k = 0;
        for i in 0..n {
            let (p, q, b) = (t.prev_pts[i], t.next_pts[i], t.back_pts[i]);
            let e2 = (b[0] - p[0]) * (b[0] - p[0]) + (b[1] - p[1]) * (b[1] - p[1]);
            if !(t.ok_fwd[i] && t.ok_back[i] && e2 <= fb2) {
                continue;
            }
            if t.min_support > 0 && !has_support(&img, q, t.min_support) {
                continue;
            }
            let mut f = t.feats[i];
            f.vel = [q[0] - p[0], q[1] - p[1]];
            f.pos = q;
            // The backward track sampled q's finest template of the new image into slot i.
            f.template = Some(i as u16);
            t.feats[k] = f;
            t.prev_pts[k] = p;
            t.motion[k] = f.vel;
            k += 1;
        }
        t.feats.truncate(k);
    }

    /// Eq. (1) on the survivors, then the dominant moving cluster into `members` (see [`M3d`]).
    fn select_target(&mut self, t: &mut Track) {
        let n = t.feats.len();
        t.members.clear();
        if n < MIN_CLUSTER_POINTS {
            return;
        }
        let (w, h) = (self.calib.width as usize, self.calib.height as usize);
        let mean_motion = t.motion[..n]
            .iter()
            .map(|m| libm::hypotf(m[0], m[1]))
            .sum::<f32>()
            / n as f32;
        let floor = self
            .cfg
            .cluster_motion_std_floor_px
            .max(self.cfg.cluster_motion_std_floor_rel * mean_motion);
        let params = cluster::ClusterParams {
            lambda: self.cfg.cluster_lambda,
            tau: self.cfg.cluster_tau,
            motion_std_floor: floor,
        };
        self.clusterer
            .cluster(&t.prev_pts[..n], &t.motion[..n], w, h, &params);
        let mut best: Option<(f32, usize)> = None;
        for c in self.clusterer.clusters() {
            if c.len < MIN_CLUSTER_POINTS || c.mean_motion_px < self.cfg.cluster_min_motion_px {
                continue;
            }
            let score = c.len as f32 * c.mean_motion_px;
            if best.map_or(true, |b| score > b.0) {
                best = Some((score, c.root));
            }
        }
        match best {
            Some((_, root)) => {
                for i in 0..n {
                    let inside = self.clusterer.label(i) == root;
                    t.feats[i].object = inside;
                    if inside {
                        t.members.push(i as u16);
                    }
                }
            }
            None => {
                for (i, f) in t.feats.iter().enumerate() {
                    if f.object {
                        t.members.push(i as u16);
                    }
                }
                if t.members.len() < MIN_CLUSTER_POINTS {
                    t.members.clear();
                }
            }
        }
    }

    /// Matches the cluster's points left → right along the epipolar line (LK from the last disparity),
    /// takes the median disparity and triangulates the centroid with Eq. (2). `events`: an event
    /// window (see the outline filter below).
    fn triangulate(&mut self, t: &mut Track, cur: usize, events: bool, out: &mut M3dOutput) {
        if t.members.len() < MIN_CLUSTER_POINTS {
            return;
        }
        let mut bb = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
        for &m in &t.members {
            let p = t.feats[usize::from(m)].pos;
            bb = [
                bb[0].min(p[0]),
                bb[1].min(p[1]),
                bb[2].max(p[0]),
                bb[3].max(p[1]),
            ];
        }
        // The image content is `lag_steps` behind the step's time: move the 2D centre forward by the
        // centre's own velocity (its displacement since the last step, from the same points) over that
        // lag. Not the points' mean velocity: on a spinning object the visible surface moves while the
        // centre stays.
        let c_new = self.centre_2d(&t.members, &t.feats, |f, _| f.pos, &t.prev_pts);
        let c_old = self.centre_2d(&t.members, &t.feats, |_, p| p, &t.prev_pts);
        let lag = f64::from(t.lag_steps);
        let centroid = [
            c_new[0] + lag * (c_new[0] - c_old[0]),
            c_new[1] + lag * (c_new[1] - c_old[1]),
        ];
        out.centroid_left_px = Some(centroid);
        out.bbox_left_px = Some(bb);
        // A live outline filter gives the event window's centre and disparity (see
        // `silhouette_centre`): the feature disparities would be overwritten, so they are not
        // measured. The filter's disparity is the prior for when they are needed again (the
        // object's surface is within its size of the centre: the full pyramid refines it).
        if let Some(f) = t
            .outline
            .as_ref()
            .filter(|_| events && self.cfg.centre_from_events)
        {
            for &m in &t.members {
                t.feats[usize::from(m)].disp = f32::NAN;
            }
            t.last_disp = Some(f.axes[2].x as f32);
            return;
        }
        let prior = match t.last_disp {
            Some(d) => Some(d),
            None => self.search_disparity(t, cur),
        };
        t.disps.clear();
        let step = t.members.len().div_ceil(self.cfg.stereo_max_points).max(1);
        for k in (0..t.members.len()).step_by(step) {
            let i = usize::from(t.members[k]);
            let f = t.feats[i];
            // A point's own last disparity is within a pixel or so: one level suffices. A cluster-wide
            // prior may be off by the object's depth extent: the full pyramid.
            let (guess_d, levels) = if f.disp.is_finite() {
                (f.disp, 1)
            } else if let Some(d) = prior {
                (d, usize::MAX)
            } else {
                continue;
            };
            let guess = [f.pos[0] - guess_d, f.pos[1]];
            let lk = if t.events {
                &mut self.lk_events
            } else {
                &mut self.lk
            };
            let m = lk.track_point_levels(
                &t.left[cur],
                &t.right,
                f.pos,
                guess,
                levels,
                TemplateSlot::Sample,
            );
            let d = match m {
                Ok(q) if libm::fabsf(q[1] - f.pos[1]) <= EPIPOLAR_TOL_PX => f.pos[0] - q[0],
                _ => f32::NAN,
            };
            let d = if d >= self.d_min_px && d <= self.d_max_px {
                d
            } else {
                f32::NAN
            };
            t.feats[i].disp = d;
            if d.is_finite() {
                t.disps.push(d);
            }
        }
        out.stereo_matches = t.disps.len();
        if t.disps.len() < MIN_CLUSTER_POINTS {
            t.last_disp = None;
            return;
        }
        let mid = t.disps.len() / 2;
        let (_, med, _) = t.disps.select_nth_unstable_by(mid, f32::total_cmp);
        let d = f64::from(*med);
        t.last_disp = Some(*med);
        out.disparity_px = Some(d);
        // Eq. (2): C = b/d · [u_L − c_x, v_L − c_y, f_x] (with f_y for the row when fx ≠ fy).
        let Some(z) = self.calib.depth_from_disparity(d) else {
            return;
        };
        let c = self.calib.unproject(centroid, z);
        let zc = z + self.cfg.centre_depth_offset_m;
        if !(zc >= self.cfg.depth_min_m && zc <= self.cfg.depth_max_m) {
            return;
        }
        let s = zc / z;
        out.centre_cam_m = Some(Vector3::new(c[0] * s, c[1] * s, c[2] * s));
    }

    /// Event windows: the paper's Eq. (2) on silhouette centres. For a centrally symmetric convex
    /// object (the cube) the outline in each view is (up to perspective) symmetric about the projection
    /// of the object's centre, so the centres of the left and right event outlines are the projections
    /// of the 3D centre, and their disparity is the centre's — not the visible surface's, which the
    /// feature disparities measure (a surface is up to half the object nearer). Each outline is the
    /// robust box ([`outline`]) of this window's filtered events, settled from a seed region: the
    /// last outline moved by the filter's velocity, or at the start the cluster's box (left) and that
    /// box shifted by the feature disparity (right). Its centre is the angle bisector of the box edges
    /// (perspective-free for a sphere).
    ///
    /// One window's outline is noisy (a few hundred to thousands of events on integer pixels, the
    /// quantiles move with which edges fired), so the left centre and the disparity, (u, v, d), feed
    /// constant-velocity Kalman filters; a window's events describe the object on average at its
    /// mid-time, so the measurement is taken there and the output is the filter's prediction for the
    /// window's end, `t_us`. Without a measurement the prediction is held for [`OUTLINE_HOLD_US`].
    fn silhouette_centre(
        &mut self,
        t: &mut Track,
        sites: [&[u32]; 2],
        t_us: u64,
        out: &mut M3dOutput,
    ) {
        let window_us = t.last_t_us.map_or(0, |p| t_us.saturating_sub(p));
        t.last_t_us = Some(t_us);
        let t_meas = t_us - window_us / 2;
        if let Some(f) = &mut t.outline {
            f.fused_last = false;
            if f.is_stale(t_us) {
                t.outline = None;
            }
        }
        if let Some(OutlineMeasurement { z, var: r, boxes }) =
            self.outline_measure(t, sites, t_meas, out)
        {
            match &mut t.outline {
                Some(f) if t_meas >= f.t_us => {
                    let dt = (t_meas - f.t_us) as f64 * 1e-6;
                    let mut pred = f.axes;
                    for a in &mut pred {
                        a.predict(dt, OUTLINE_Q_PX2_S3);
                    }
                    let nis = (0..3).map(|k| pred[k].nis(z[k], r[k])).fold(0.0, f64::max);
                    if nis <= OUTLINE_GATE_NIS {
                        for k in 0..3 {
                            pred[k].update(z[k], r[k]);
                        }
                        f.axes = pred;
                        f.t_us = t_meas;
                        f.boxes = boxes;
                        f.misses = 0;
                        f.fused_last = true;
                    } else {
                        f.misses += 1;
                    }
                }
                Some(_) => {}
                None => {
                    let v_var = OUTLINE_V0_PX_S * OUTLINE_V0_PX_S;
                    t.outline = Some(OutlineFilter {
                        axes: [
                            outline::Cv1::new(z[0], r[0], v_var),
                            outline::Cv1::new(z[1], r[1], v_var),
                            outline::Cv1::new(z[2], r[2], v_var),
                        ],
                        t_us: t_meas,
                        boxes,
                        misses: 0,
                        fused_last: true,
                    });
                }
            }
        }
        let Some(f) = &t.outline else {
            return;
        };
        let dt = t_us.saturating_sub(f.t_us) as f64 * 1e-6;
        let at = |k: usize| f.axes[k].x + f.axes[k].v * dt;
        let (c, d) = ([at(0), at(1)], at(2));
        let z = self.calib.depth_from_disparity(d);
        match z {
            Some(z) if z >= self.cfg.depth_min_m && z <= self.cfg.depth_max_m => {
                let p = self.calib.unproject(c, z);
                out.centroid_left_px = Some(c);
                out.disparity_px = Some(d);
                out.centre_cam_m = Some(Vector3::new(p[0], p[1], p[2]));
            }
            _ => out.centre_cam_m = None,
        }
    }

    /// This window's outline measurement: (u, v) of the left outline centre and the outline
    /// disparity d (px), their variances (px²) and the two boxes; `None` when an outline is missing,
    /// cut by the image border, or the two disagree in row or disparity.
    fn outline_measure(
        &mut self,
        t: &Track,
        sites: [&[u32]; 2],
        t_meas: u64,
        out: &M3dOutput,
    ) -> Option<OutlineMeasurement> {
        let (seed_l, seed_r) = match &t.outline {
            Some(f) => {
                let dt = t_meas.saturating_sub(f.t_us) as f32 * 1e-6;
                let (du, dv) = (f.axes[0].v as f32 * dt, f.axes[1].v as f32 * dt);
                let dd = f.axes[2].v as f32 * dt;
                let mv = |r: [f32; 4], dx: f32| {
                    outline::grow(
                        [r[0] + dx, r[1] + dv, r[2] + dx, r[3] + dv],
                        OUTLINE_GROW_REL,
                        OUTLINE_GROW_PX,
                    )
                };
                (mv(f.boxes[0], du), mv(f.boxes[1], du - dd))
            }
            None => {
                let (bb, d0) = (out.bbox_left_px?, out.disparity_px? as f32);
                let l = outline::grow(bb, OUTLINE_SEED_REL, OUTLINE_SEED_PX);
                let dx = 0.1 * d0 + 2.0;
                (l, [l[0] - d0 - dx, l[1], l[2] - d0 + dx, l[3]])
            }
        };
        let q = SILHOUETTE_QUANTILE;
        let g = (OUTLINE_GROW_REL, OUTLINE_GROW_PX);
        let bl =
            self.outliner
                .settle(sites[0], seed_l, q, MIN_OUTLINE_EVENTS, OUTLINE_ROUNDS, g)?;
        let br =
            self.outliner
                .settle(sites[1], seed_r, q, MIN_OUTLINE_EVENTS, OUTLINE_ROUNDS, g)?;
        // An outline cut by the image border is not centred on the object: no measurement.
        let (wf, hf) = (
            self.calib.width as f32 - 1.0,
            self.calib.height as f32 - 1.0,
        );
        let inside = |r: [f32; 4]| r[0] > 1.0 && r[1] > 1.0 && r[2] < wf - 1.0 && r[3] < hf - 1.0;
        if !inside(bl.rect) || !inside(br.rect) {
            return None;
        }
        let (fx, fy, cx, cy) = (self.calib.fx, self.calib.fy, self.calib.cx, self.calib.cy);
        let centre = |r: [f32; 4]| {
            [
                outline::bisect(f64::from(r[0]), f64::from(r[2]), fx, cx),
                outline::bisect(f64::from(r[1]), f64::from(r[3]), fy, cy),
            ]
        };
        let (cl, cr) = (centre(bl.rect), centre(br.rect));
        let d = cl[0] - cr[0];
        if (cl[1] - cr[1]).abs() > f64::from(SILHOUETTE_ROW_TOL_PX)
            || !(d >= f64::from(self.d_min_px) && d <= f64::from(self.d_max_px))
        {
            return None;
        }
        let var = |n: usize| OUTLINE_VAR_PX2 * (OUTLINE_REF_EVENTS / n as f64).max(1.0);
        let (vl, vr) = (var(bl.n), var(br.n));
        Some(OutlineMeasurement {
            z: [cl[0], 0.5 * (cl[1] + cr[1]), d],
            var: [vl, 0.5 * (vl + vr), vl + vr],
            boxes: [bl.rect, br.rect],
        })
    }

    /// The 2D centre ([`Centre2d`]) of the member points, each read by `at(feature, previous position)`.
    fn centre_2d(
        &mut self,
        members: &[u16],
        feats: &[Feature],
        at: impl Fn(&Feature, [f32; 2]) -> [f32; 2],
        prev: &[[f32; 2]],
    ) -> [f64; 2] {
        self.qx.clear();
        self.qy.clear();
        for &m in members {
            let i = usize::from(m);
            let p = at(&feats[i], prev[i]);
            self.qx.push(p[0]);
            self.qy.push(p[1]);
        }
        let n = self.qx.len();
        if n == 0 {
            return [f64::NAN; 2];
        }
        match self.cfg.centre_2d {
            Centre2d::Mean => [
                self.qx.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64,
                self.qy.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64,
            ],
            Centre2d::BoxCentre => {
                let lo = ((n - 1) as f32 * BOX_QUANTILE + 0.5) as usize;
                let hi = n - 1 - lo;
                let mid = |v: &mut [f32]| {
                    let a = *v.select_nth_unstable_by(lo, f32::total_cmp).1;
                    let b = *v.select_nth_unstable_by(hi, f32::total_cmp).1;
                    0.5 * (f64::from(a) + f64::from(b))
                };
                [mid(&mut self.qx), mid(&mut self.qy)]
            }
        }
    }

    /// One disparity for the whole cluster when no prior exists: the sum over up to [`SEARCH_POINTS`]
    /// cluster points of the SAD between (2·[`SEARCH_HALF`]+1)² patches at the top pyramid level,
    /// minimised over every integer disparity of the depth range; LK then refines per point.
    fn search_disparity(&mut self, t: &Track, cur: usize) -> Option<f32> {
        let top = t.left[cur].len() - 1;
        let scale = (1usize << top) as f32;
        let (l, r) = (t.left[cur].level(top), t.right.level(top));
        let lo = (self.d_min_px / scale) as usize;
        let hi = ((self.d_max_px / scale) as usize).min(self.search_cost.len() - 1);
        if hi <= lo {
            return None;
        }
        let half_len = self.search_cost.len() / 2;
        let (cost, count) = self.search_cost.split_at_mut(half_len);
        let (cost, count) = (&mut cost[..=hi], &mut count[..=hi]);
        cost.fill(0);
        count.fill(0);
        let hw = SEARCH_HALF;
        let step = t.members.len().div_ceil(SEARCH_POINTS).max(1);
        let mut used = 0;
        for k in (0..t.members.len()).step_by(step) {
            let p = t.feats[usize::from(t.members[k])].pos;
            let (x, y) = ((p[0] / scale + 0.5) as usize, (p[1] / scale + 0.5) as usize);
            if x < hw + lo || x + hw >= l.width || y < hw || y + hw >= l.height {
                continue;
            }
            used += 1;
            let d_hi = hi.min(x - hw);
            for d in lo..=d_hi {
                cost[d] += sad(&l, &r, x, y, x - d, hw);
                count[d] += 1;
            }
        }
        // Mean SAD per disparity, over at least half of the points (near the left edge fewer fit).
        let mut best: Option<(u64, usize)> = None;
        for d in lo..=hi {
            if count[d] == 0 || 2 * count[d] < used {
                continue;
            }
            let mean = (u64::from(cost[d]) << 16) / u64::from(count[d]);
            if best.map_or(true, |b| mean < b.0) {
                best = Some((mean, d));
            }
        }
        let best = best?;
        Some(best.1 as f32 * scale)
    }

    /// Adds new Shi–Tomasi corners of the current left image (away from existing tracks).
    fn detect(&mut self, t: &mut Track, cur: usize, sites: Option<&[u32]>) -> usize {
        t.new_pts.clear();
        for (i, f) in t.feats.iter().enumerate() {
            t.prev_pts[i] = f.pos;
        }
        let n = t.feats.len();
        let room = self.cfg.max_features - n;
        let border = self.cfg.lk_window_px / 2 + 2;
        let img: GrayView<'_> = t.left[cur].level(0);
        self.detector
            .detect_at(&img, sites, &t.prev_pts[..n], border, &mut t.new_pts);
        let mut added = 0;
        for &p in t.new_pts.iter().take(room) {
            t.feats.push(Feature {
                pos: p,
                vel: [0.0; 2],
                disp: f32::NAN,
                object: false,
                template: None,
            });
            added += 1;
        }
        added
    }
}

/// True when some pixel of the 3×3 neighbourhood of `p` (px) in `img` reaches `level`.
fn has_support(img: &GrayView<'_>, p: [f32; 2], level: u8) -> bool {
    let (x, y) = ((p[0] + 0.5) as usize, (p[1] + 0.5) as usize);
    let (x0, x1) = (x.saturating_sub(1), (x + 1).min(img.width - 1));
    let (y0, y1) = (y.saturating_sub(1), (y + 1).min(img.height - 1));
    (y0..=y1).any(|yy| {
        img.data[yy * img.width + x0..=yy * img.width + x1]
            .iter()
            .any(|&v| v >= level)
    })
}

/// Sum of absolute differences of the (2h+1)² patches of `a` at (xa, y) and `b` at (xb, y).
fn sad(a: &GrayView<'_>, b: &GrayView<'_>, xa: usize, y: usize, xb: usize, h: usize) -> u32 {
    let mut s = 0u32;
    for yy in y - h..=y + h {
        let ra = &a.data[yy * a.width + xa - h..=yy * a.width + xa + h];
        let rb = &b.data[yy * b.width + xb - h..=yy * b.width + xb + h];
        for (p, q) in ra.iter().zip(rb) {
            s += u32::from(p.abs_diff(*q));
        }
    }
    s
}
