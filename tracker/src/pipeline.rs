//! The end-to-end tracker: one [`Tracker::step`] per event window runs M3D → AMQ → RPF → AMQ update
//! and returns a pose sample with confidence and flags.
//!
//! Per step (full configuration):
//! 1. **events**: the left and right event windows are accumulated by M3D into event frames, and the
//!    left one becomes RPF's observation (edges where events fired recently: the object's moving edges,
//!    not the static background: pixels whose latest event is within
//!    [`TrackerConfig::event_look_back_us`], further back when that lights too few, see
//!    [`EVENT_LOOKBACK_MAX_WINDOWS`]); a step with a stereo RGB pair observes the frames' edges
//!    instead (median-filtered first when noisy, see [`crate::rpf::Observation::set_from_frame`]);
//! 2. **m3d**: features are tracked, clustered and triangulated into the centre `C` (while tracking,
//!    only until M3D's outline filter locks: the locked filter gives the centre on its own, see
//!    [`M3d::step_events_for_centre`]); when a stereo RGB pair is due, M3D also runs on it while
//!    searching or without events (the event centre wins when both exist, it is newer). While
//!    tracking, M3D's centre only seeds the ray search, which a frame step never runs, so a frame
//!    step leaves the frame M3D alone: run there, it made the step's M3D up to ten times an event
//!    step's (the latency tail) and changed no pose (a re-detecting step runs it, for the pair's
//!    proposals, see below);
//!    the observation (edges and distance transform) is then computed only in the region where this
//!    step's renders can land (the projection of the model's bounding sphere about the predicted
//!    centre, or about the initialisation's centre, grown by the truncation and margins; the ray search
//!    extends it when it runs): the poses are those of a whole-image observation
//!    (`TrackerConfig::observation_region = false`) as long as no refinement moves the model more
//!    than [`REGION_MOTION_MARGIN_PX`] beyond its start, at a fraction of the cost. Two rules read
//!    the region itself and so differ from the whole image's: the object's own event count
//!    ([`MIN_OBJECT_EVENT_PIXELS_PER_CIRCUMFERENCE_PX`]) and the background activity measured
//!    outside the region ([`EVENT_NOISE_HIGH_HZ`]). Measured on five sequences of the simulated
//!    benchmark: a1 and b1 bit for bit; c1, la1 and wa1 differ, and are bit for bit once those two
//!    rules read the region in the whole-image run too;
//! 3. **amq**: the pivot rotation `R̂` from the pose history, seeded with a constant-rate
//!    prediction (the history carried forward at its mean rate once it is one run of refined
//!    steps);
//! 4. **rpf**: refinement from the predicted pose, and when that leaves the observation
//!    unexplained, depth hypotheses along the ray through `C`, rendered with `R̂`, scored, refined,
//!    the better of the two judged by both eyes (the right eye's cost added to the left's score);
//!    then (ours, [`Modules::stereo_depth`]) the refined pose's depth along the ray is taken from
//!    the right eye's observation ([`crate::rpf::stereo_depth`]) when that view singles one out;
//!    with that module the refinements from the prediction also read the right eye's observation
//!    ([`crate::rpf::Rpf::step_stereo`], weight [`crate::rpf::RpfConfig::stereo_weight`]);
//!    before that (ours, every [`TrackerConfig::challenge_every_k`]-th step) one challenger, the
//!    refined pose turned by the best turn of a scan of the initialiser's grid templates (spread
//!    over [`crate::init::SCAN_PASS_STEPS`] steps, [`Initialiser::scan_turn`]) when a pass ends, else, for an
//!    object without symmetry, about one of its principal axes ([`crate::challenge`]), is refined
//!    in the same region and replaces the pose when it scores better by
//!    [`TrackerConfig::challenge_margin_px`] (for an object without symmetry, only when the same
//!    turn wins again on the next challenged step, see `Tracker::challenge`); on a step with an RGB
//!    pair, a model with face colours whose tracked pose's colours disagree with the frame, and
//!    that no challenger turned, is challenged once more from the grid rotation whose colours
//!    agree best ([`TrackerConfig::colour_search`], `Tracker::colour_search`, [`crate::colour`]);
//! 5. the refined rotation goes into the AMQ (turned first with a winning challenger's turn).
//!
//! Until the first centre is known the tracker reports `LOST`; the first centre triggers the global
//! initialisation (flag `REINITIALISED`; one whose pose the observation does not explain is rejected
//! and retried [`INIT_RETRY_STEPS`] later). M3D finds the object by its motion, so a still object
//! (a slow start) gives it nothing: while searching, each stereo RGB pair also proposes centres by
//! stereo depth alone ([`crate::init::proposal`], [`TrackerConfig::stereo_proposals`]), tried after
//! M3D's centre; an initial pose found at a proposal is refined with both eyes and kept only when
//! the right eye agrees with it ([`PROPOSAL_MAX_RIGHT_COST_PX`]; without the right eye's
//! observation, never; one found at M3D's centre, when the right eye is observed, to a looser
//! [`M3D_INIT_MAX_RIGHT_COST_PX`]). No candidate counts where the object would project too small
//! for the chamfer to tell it from texture ([`INIT_MIN_PROJECTED_TRUNCATIONS`]). A track whose
//! refined pose stays unexplained by the observation, or whose centre jumps implausibly, is
//! declared lost and re-initialised from the next centre (for [`REINIT_AT_LAST_STEPS`] steps, its
//! own last centre when M3D has none), the last tracked rotation competing with the global
//! search's candidates. A track that left the object can keep a residual too low for those rules:
//! one whose last RGB pair's refined pose left a mean residual above
//! [`REDETECT_RESIDUAL_FRACTION`] of the truncation re-detects on the next pair, running the
//! initial search at its predicted centre and at the pair's proposals; a pose found there that
//! the right eye confirms and both eyes judge better than the track by
//! [`TrackerConfig::challenge_margin_px`] replaces it (flag `REINITIALISED`). Each step says why
//! it lost the track ([`StepOutput::lost`]), and [`Tracker::track_stats`] counts the losses by
//! [`LossReason`], the candidates each check rejected and the re-detections. A step whose
//! observation is too sparse to refine, over the image ([`MIN_EVENT_PIXELS`]) or around the
//! predicted object
//! ([`MIN_OBJECT_EVENT_PIXELS_PER_CIRCUMFERENCE_PX`]), holds the prediction, the measured motion
//! fading by [`HOLD_MOTION_DECAY`] per held step. The prediction carries the translation velocity
//! smoothed over refined steps ([`VELOCITY_GAIN`]), the rotation rate the AMQ history's mean turn.
//!
//! The paper's Baseline is a configuration ([`Modules::BASELINE`]): RGB frames only, no events, no M3D,
//! no AMQ, no ray hypotheses — frame-to-frame refinement from the last pose (it is still initialised
//! by the same global search, from one M3D centre measured on the first frames).
//!
//! Time: every stage is timed with the caller's clock against the budgets ([`crate::budget`]). With
//! [`OverrunPolicy::Report`] the poses never depend on timing; with [`OverrunPolicy::Degrade`] a step
//! that overran makes the next step skip RPF's hypotheses (refinement from the pivot only), its
//! challenger and any re-detection and, if the overrun was in RPF, RPF altogether — the output
//! then depends on the clock.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use posestreamer_hal::{Clock, Event, ImageFrame, PoseFlags, PoseSample, StereoCalib};

use crate::amq::{Amq, AmqBlend, AmqError};
use crate::budget::{Budgets, OverrunCounters, OverrunPolicy, Stage, StepClock, StepTiming};
use crate::challenge::Challengers;
use crate::colour::ColourJudge;
use crate::init::proposal::{ProposalConfig, Proposer, MAX_PROPOSALS};
use crate::init::templates::line_of_sight;
use crate::init::{InitConfig, InitResult, Initialiser};
use crate::m3d::{M3d, M3dConfig, M3dError, M3dOutput, Side};
use crate::model::Mesh;
use crate::raster::Roi;
use crate::rpf::observation::{MAX_LOOKBACK_DOUBLINGS, REGION_MARGIN_PX};
use crate::rpf::{
    EdgeExtent, LookBack, Observation, RecentPixels, Rpf, RpfConfig, RpfResult, StereoDepth,
    StereoDepthConfig,
};

/// Which modules run (the cumulative ablation of the paper's Table IV).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Modules {
    /// Event windows drive the steps and feed M3D and the observation; off = RGB frames only.
    pub events: bool,
    /// M3D's centre is measured every step; off = the last pose's centre.
    pub m3d: bool,
    /// The pivot comes from the AMQ; off = the last pose's rotation.
    pub amq: bool,
    /// RPF samples depth hypotheses along the ray; off = refinement of the pivot pose only.
    pub rpf: bool,
    /// Ours, beyond the paper: the refined pose's depth is corrected along the ray against the right
    /// camera's observation ([`crate::rpf::stereo_depth`]).
    pub stereo_depth: bool,
}

impl Modules {
    /// Everything on: PoseStreamer.
    pub const FULL: Self = Self {
        events: true,
        m3d: true,
        amq: true,
        rpf: true,
        stereo_depth: true,
    };
    /// The paper's Baseline: RGB frames only, frame-to-frame refinement from the last pose.
    pub const BASELINE: Self = Self {
        events: false,
        m3d: false,
        amq: false,
        rpf: false,
        stereo_depth: false,
    };
}

/// Everything the tracker needs besides calibration and model.
#[derive(Clone, Copy, Debug)]
pub struct TrackerConfig {
    /// M3D parameters.
    pub m3d: M3dConfig,
    /// RPF parameters.
    pub rpf: RpfConfig,
    /// Right-eye depth search parameters (used when [`Modules::stereo_depth`] is on).
    pub stereo_depth: StereoDepthConfig,
    /// Initial global search parameters.
    pub init: InitConfig,
    /// AMQ length N (0..=8).
    pub amq_len: usize,
    /// AMQ decay weight α (0..=1).
    pub amq_alpha: f64,
    /// AMQ blend mode.
    pub amq_blend: AmqBlend,
    /// Run RPF every k-th step (1 = every step); in between the pose is the pivot at M3D's centre.
    pub rpf_every_k: u32,
    /// Time budgets and the overrun policy.
    pub budgets: Budgets,
    /// Below this RPF confidence a step counts as unexplained (0..=1).
    pub lost_min_confidence: f64,
    /// A refined centre that moves more than this in one step means the track is lost, metres.
    pub lost_max_jump_m: f64,
    /// Which modules run.
    pub modules: Modules,
    /// Length of one event window (the step period on events), µs; the observation's look-back is
    /// [`TrackerConfig::event_look_back_us`].
    pub event_window_us: u64,
    /// Shortest look-back of an event step's observation, µs: its edges are the pixels whose
    /// latest event is this recent, the look-back doubling (up to [`EVENT_LOOKBACK_MAX_WINDOWS`]
    /// windows) while fewer than [`MIN_EVENT_PIXELS`] light. Shorter than the window, a fast
    /// object's outline smears over less of its turn.
    pub event_look_back_us: u64,
    /// Compute the observation only where this step's renders can land (see the module docs); off
    /// = the whole image every step (the reference the region reproduces, but for the two rules
    /// that count the region's own events).
    pub observation_region: bool,
    /// Challenge the tracked pose every k-th step (0 = never) with the object turned: by a grid
    /// scan's best turn or about a principal axis (see the module docs and `crate::challenge`).
    pub challenge_every_k: u32,
    /// How much better a challenger must score to replace the tracked pose, pixels (the scorer's
    /// unit: mean truncated chamfer distance).
    pub challenge_margin_px: f64,
    /// While searching, an RGB pair proposes initialisation centres by stereo depth alone (see
    /// [`crate::init::proposal`]), tried after M3D's centre.
    pub stereo_proposals: bool,
    /// For a model with face colours, an RGB pair whose colours disagree with the tracked pose
    /// searches the rotation by colour (see `Tracker::colour_search` and [`crate::colour`]).
    pub colour_search: bool,
}

impl TrackerConfig {
    /// How an event step's observation looks back: [`TrackerConfig::event_look_back_us`] first,
    /// doubling while fewer than [`MIN_EVENT_PIXELS`] light, never beyond
    /// [`EVENT_LOOKBACK_MAX_WINDOWS`] event windows.
    pub fn event_look_back(&self) -> LookBack {
        let first = self.event_look_back_us.max(1);
        let longest = EVENT_LOOKBACK_MAX_WINDOWS.saturating_mul(self.event_window_us);
        LookBack {
            window_us: first,
            min_pixels: MIN_EVENT_PIXELS,
            max_doublings: (0..MAX_LOOKBACK_DOUBLINGS as u32)
                .take_while(|&k| first.saturating_mul(2 << k) <= longest)
                .count() as u32,
        }
    }

    /// How far from an edge any stage still tells distances apart, pixels: the largest
    /// truncation of the scores, refinements, initialisation and depth search, plus twice the
    /// largest crease spread (a crease sample reads that far to each side). The observations'
    /// distance transforms are capped beyond it ([`Observation::set_distance_cap`]), which
    /// changes no pose.
    fn observation_reach_px(&self) -> f32 {
        let truncation = [
            self.rpf.truncation_px,
            self.rpf.refine_truncation_px,
            self.init.truncation_px,
            self.stereo_depth.truncation_px,
        ]
        .into_iter()
        .fold(0.0f32, f32::max);
        let spread = self.rpf.crease_spread_px.max(self.init.crease_spread_px);
        truncation + 2.0 * spread.max(0.0)
    }
}

/// Colour mismatch of the tracked pose ([`crate::colour`], 0..=1) above which an RGB pair searches
/// its rotation by colour (`Tracker::colour_search`). Measured in the tracker on 3 scene c
/// sequences: at the RGB pairs with a mismatch below 0.3 the track was more than 15° off in 0–12 %
/// of them, at 0.4–0.5 in 67–100 %. ADD(S)@0.1d on 80 scene c sequences: 71.95 % without the
/// search, 73.82 % at 0.25, 73.76 % at 0.3 (fewer searches), 71.89 % at 0.4 (with an edge slack of
/// 1 px in place of the challenge margin, 72.59 % at 0.3).
pub const COLOUR_SEARCH_ABOVE: f64 = 0.3;
/// How much lower than the track's a colour search's mismatch must be, both at the grid rotation
/// it starts from and once refined (0..=1). 80 scene c sequences (with an edge slack of 1 px in
/// place of the challenge margin): 0.05 71.73 %, 0.1 72.59 %, 0.15 72.18 %.
pub const COLOUR_SEARCH_MARGIN: f64 = 0.1;

/// The tracker's RPF depth hypotheses per ray search, where the paper draws 64: the search runs
/// only when a refinement from the prediction fails (in the benchmark, under scene c's
/// occluders), and the refinement of the best hypothesis decides the outcome, not their density.
/// On 48 scene c sequences ADD(S)@0.1d measured 67.0 % with 64, 67.3 % with 32, 68.1 % with 16
/// and 68.0 % with 8 (the other scenes never search); 16 runs 7 % fewer instructions per step
/// than 64 on a scene c sequence.
pub const TRACKING_RAY_HYPOTHESES: usize = 16;

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            m3d: M3dConfig::default(),
            rpf: RpfConfig {
                hypotheses: TRACKING_RAY_HYPOTHESES,
                ..RpfConfig::default()
            },
            stereo_depth: StereoDepthConfig::default(),
            init: InitConfig::default(),
            amq_len: 4,
            amq_alpha: 0.5,
            amq_blend: AmqBlend::Manifold,
            rpf_every_k: 1,
            budgets: Budgets::default(),
            lost_min_confidence: 0.2,
            lost_max_jump_m: 0.1,
            modules: Modules::FULL,
            event_window_us: 2000,
            event_look_back_us: 500,
            observation_region: true,
            challenge_every_k: 1,
            challenge_margin_px: 0.3,
            stereo_proposals: true,
            colour_search: true,
        }
    }
}

/// Why a tracker could not be built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrackerError {
    /// The M3D configuration or calibration is invalid.
    M3d(M3dError),
    /// The AMQ configuration is invalid.
    Amq(AmqError),
}

impl core::fmt::Display for TrackerError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::M3d(e) => write!(f, "m3d: {e}"),
            Self::Amq(e) => write!(f, "amq: {e}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for TrackerError {}

/// One step's input: the event windows of both cameras and, when one is due, a stereo RGB pair.
#[derive(Clone, Copy, Debug)]
pub struct StepInput<'a> {
    /// End of the event window (exclusive), µs: the sensor time of the newest data.
    pub t_us: u64,
    /// Left camera events of the window, time ordered.
    pub events_left: &'a [Event],
    /// Right camera events of the window, time ordered.
    pub events_right: &'a [Event],
    /// A stereo RGB pair whose mid-exposure lies in this window, if any.
    pub frames: Option<(ImageFrame<'a>, ImageFrame<'a>)>,
}

/// What one step produced.
#[derive(Clone, Copy, Debug)]
pub struct StepOutput {
    /// The pose (object → left camera) with confidence and flags; `t_us` = newest data used.
    pub sample: PoseSample,
    /// Stage timings of this step.
    pub timing: StepTiming,
    /// M3D's measurement (default when M3D did not run).
    pub m3d: M3dOutput,
    /// True when the global initialisation ran on this step.
    pub initialised: bool,
    /// RPF's result when it ran on this step.
    pub rpf: Option<RpfResult>,
    /// Why this step declared the track lost (`None`: it did not).
    pub lost: Option<LossReason>,
}

/// Why a track was declared lost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LossReason {
    /// The refined centre moved farther than [`TrackerConfig::lost_max_jump_m`] in one step.
    Jump,
    /// [`LOST_AFTER_STEPS`] refined steps in a row left the observation unexplained.
    Unexplained,
    /// The pose was not finite, or its centre lay nearer than RPF's nearest hypothesis (a
    /// refinement drifting through the camera).
    Implausible,
}

/// What the lost-track detection and the (re-)initialisation did since the tracker was built:
/// how often each [`LossReason`] ended a track, and what became of the initialisation's candidate
/// centres. For the summary of a run ("why did it lose the object, and why did it not find it
/// again?"); the tracker's output does not depend on it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrackStats {
    /// Tracks lost by [`LossReason::Jump`].
    pub lost_jump: u32,
    /// Tracks lost by [`LossReason::Unexplained`].
    pub lost_unexplained: u32,
    /// Tracks lost by [`LossReason::Implausible`].
    pub lost_implausible: u32,
    /// Candidate centres an initial search ran at (M3D's, the last tracked centre, an RGB
    /// pair's proposals).
    pub init_candidates: u32,
    /// Candidates whose best pose was invalid, cost more than [`INIT_MAX_COST_FRACTION`] (at
    /// M3D's centre) or [`PROPOSAL_MAX_COST_FRACTION`] (at a proposal) of the truncation, or
    /// projected too small ([`INIT_MIN_PROJECTED_TRUNCATIONS`]).
    pub init_rejected_fit: u32,
    /// Candidates whose pose fitted the left eye but that the right eye disagreed with
    /// ([`M3D_INIT_MAX_RIGHT_COST_PX`], [`PROPOSAL_MAX_RIGHT_COST_PX`]).
    pub init_rejected_right_eye: u32,
    /// Tracks replaced by a pose a re-detection found ([`REDETECT_RESIDUAL_FRACTION`]).
    pub redetections: u32,
    /// RGB pairs on which the tracked pose's colours disagreed with the frame enough to search its
    /// rotation by colour ([`COLOUR_SEARCH_ABOVE`]).
    pub colour_searches: u32,
    /// Tracks a colour search turned.
    pub colour_turns: u32,
}

impl TrackStats {
    /// Tracks lost, for any reason.
    pub const fn losses(&self) -> u32 {
        self.lost_jump
            .saturating_add(self.lost_unexplained)
            .saturating_add(self.lost_implausible)
    }
}

/// Counts one more of a [`TrackStats`] count (saturating: a count never wraps to 0).
fn tally(count: &mut u32) {
    *count = count.saturating_add(1);
}

/// Field by field, saturating: the counts of several runs together (a benchmark's seeds).
impl core::ops::Add for TrackStats {
    type Output = Self;

    fn add(self, other: Self) -> Self {
        Self {
            lost_jump: self.lost_jump.saturating_add(other.lost_jump),
            lost_unexplained: self.lost_unexplained.saturating_add(other.lost_unexplained),
            lost_implausible: self.lost_implausible.saturating_add(other.lost_implausible),
            init_candidates: self.init_candidates.saturating_add(other.init_candidates),
            init_rejected_fit: self
                .init_rejected_fit
                .saturating_add(other.init_rejected_fit),
            init_rejected_right_eye: self
                .init_rejected_right_eye
                .saturating_add(other.init_rejected_right_eye),
            redetections: self.redetections.saturating_add(other.redetections),
            colour_searches: self.colour_searches.saturating_add(other.colour_searches),
            colour_turns: self.colour_turns.saturating_add(other.colour_turns),
        }
    }
}

impl core::iter::Sum for TrackStats {
    fn sum<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::default(), |a, b| a + b)
    }
}

impl core::fmt::Display for TrackStats {
    /// One line for a run's summary: losses by reason, then the initialisation's candidates, then
    /// the re-detections and colour searches.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "losses: {} (jump {}, unexplained {}, implausible {}); initialisation candidates: \
             {} tried, {} fitted poorly, {} rejected by the right eye; re-detections: {}; \
             colour searches: {} ({} turned the track)",
            self.losses(),
            self.lost_jump,
            self.lost_unexplained,
            self.lost_implausible,
            self.init_candidates,
            self.init_rejected_fit,
            self.init_rejected_right_eye,
            self.redetections,
            self.colour_searches,
            self.colour_turns
        )
    }
}

/// Consecutive unexplained steps after which the track is declared lost.
pub const LOST_AFTER_STEPS: u32 = 25;
/// Mean chamfer residual above which a refined pose counts as unexplained, in units of the truncation.
pub const LOST_RESIDUAL_FRACTION: f64 = 0.6;
/// Fewest observed edge pixels for RPF to run; below, the pose is held (nothing to compare with).
pub const MIN_OBSERVED_EDGES: usize = 24;
/// The initial search's best pose at M3D's centre (or, just after a loss, the last tracked one) is
/// accepted when its cost (−score) is below this share of the chamfer truncation (good fits
/// measure 0.5–2 px of 8 on clean frames, fits to nothing ≈ 8). M3D finds a centre by motion, and
/// in scene c that is often a moving board: at 0.7 a pose on one passed
/// (`no_pose_is_streamed_on_a_moving_occluder`, 18 cm from the cube).
pub const INIT_MAX_COST_FRACTION: f64 = 0.5;
/// [`INIT_MAX_COST_FRACTION`] for a start at an RGB pair's stereo proposal and for a
/// re-detection's candidates, which the right eye vets closely ([`PROPOSAL_MAX_RIGHT_COST_PX`],
/// [`REDETECT_MAX_RIGHT_COST_PX`]). Scene c's noisy frames (σ 3 %, salt and pepper) fit the cube
/// at 4–5 px: at 0.5 the tracker stayed lost on seed 206 for 1098 of 2001 steps (365 of 396
/// candidates fitted poorly), at 0.7 for 618 (200 of 228). On the A/B sets (ADD(S)@0.1d %,
/// Switch in brackets; 76 sequences of the cube, L-block and wedge in scenes a and b / 80 of
/// scene c), against 94.96 (119) / 70.12 (1241) at 0.5: 95.73 (114) / 71.95 (1239). With every
/// candidate at the one fraction (M3D's centre too): 0.6 95.31 / 71.24, 0.7 95.73 / 72.54, 0.8
/// 95.76 / 71.48, 0.9 95.78 / 71.50, but 0.7 started a track on the board above; with only the
/// proposals at 0.7, 95.73 / 70.27.
pub const PROPOSAL_MAX_COST_FRACTION: f64 = 0.7;
/// The ray search runs when the refined pose's residual exceeds this share of the lost threshold.
pub const RAY_SEARCH_RESIDUAL_FRACTION: f64 = 0.5;
/// Fewest event pixels of a window for RPF to run on it; below, the pose is held (predicted).
pub const MIN_EVENT_PIXELS: usize = 300;
/// Fewest event pixels of a window around the predicted object for RPF to run on it, per pixel of
/// the circumference of the object's projected bounding circle (0.75 × 2π × 33 px ≈ 155 for the
/// cube at 0.45 m); below, the pose is held. The whole image's count ([`MIN_EVENT_PIXELS`]) is
/// met by any other moving thing: on scene c, a slow cube lit about 50 pixels of a window whose
/// 300 were mostly the occluders', and the refinement on it left the cube by 3.5 cm in three steps.
pub const MIN_OBJECT_EVENT_PIXELS_PER_CIRCUMFERENCE_PX: f64 = 0.75;
/// Background activity (isolated event pixels per pixel and second, see
/// [`Tracker::event_noise_hz`]) above which a sparse event window counts only its edge pixels
/// that have a lit neighbour towards [`MIN_EVENT_PIXELS`]. With a noisy sensor the noise alone
/// lights that many pixels within a few windows, however still the object (scene c's 1.1 Hz
/// lights 300 pixels in 3 ms of 346 × 260), and a refinement on such a window drifts (bench scene
/// c: the cube's depth 0.45 → 0.52 → 0.30 m in 0.2 s, then lost for 1.2 s) where holding the
/// prediction until the next frame or a fuller window keeps it. The simulator's sensors measure
/// 0.1 Hz (scenes a, b) and 1.1 Hz (scene c).
pub const EVENT_NOISE_HIGH_HZ: f64 = 0.5;
/// Weight of a new sparse window in the background activity's running mean.
pub const EVENT_NOISE_SMOOTHING: f64 = 0.1;
/// A look-back lighting fewer than [`MIN_EVENT_PIXELS`] doubles up to this many event windows
/// (slow motion: the object moved little meanwhile, and a full outline beats a fragment).
pub const EVENT_LOOKBACK_MAX_WINDOWS: u64 = 8;
/// Fewest observed edge pixels for the global initialisation to run. 100, not 200: a small, plain
/// object on a smooth background shows under 200 frame edge pixels (the L-block's first frame at
/// 0.45 m: 189), and the initialisation's own score rejects a centre without an object.
pub const MIN_INIT_EDGES: usize = 100;
/// After a rejected initialisation, the next attempt comes this many steps later. A global search
/// costs several event windows of time (the benchmark's initialisations take 19–33 ms), and the
/// next window's centre is rarely a better one: scene c's occluders held M3D's centre for up to
/// 0.5 s, and retrying on every step searched 486 times in 4 s. A step whose RGB pair proposes
/// centres (see [`crate::init::proposal`]) searches without waiting: the proposals are new places
/// to look, and a wait on M3D's every 4th window can miss every pair (A/B sequence c2: attempts at
/// 4, 12, 20, ... ms, pairs at 38, 72, 104, ... ms, and the still cube beside the moving occluders
/// that M3D followed was not tried again until 172 ms).
pub const INIT_RETRY_STEPS: u32 = 4;
/// An initial pose found at a stereo proposal (not M3D's centre) is accepted only when the right
/// eye's mean truncated edge distance at it, after the right eye's depth fix, is at most this,
/// pixels. Right initial poses measure 0.3–2.3 px: low-contrast or noisy frames raise it (a
/// still grey wedge on a grey background 2.2, scene c's noisy cube 2.3), and 1.5 rejected them
/// frame after frame (the wedge of A/B sequence w7 waited 0.3 s). Wrong ones measure 0.7–4.3 px,
/// so this check alone cannot tell them apart: the ones it admits at 2.5 were placed 2 m deep and
/// about 15 px wide, which [`INIT_MIN_PROJECTED_TRUNCATIONS`] now rules out. Together, on the 47
/// A/B sequences: the 34 of a/b objects ADD(S) 91.8 → 92.9 % (Regular 86.6 → 90.5), the 13 of
/// scene c 56.7 → 63.6 % (20 more of scene c: 60.3 → 65.4 %); 2.0 measured 92.2 and 57.4 %,
/// 3.0 the same as 2.5.
pub const PROPOSAL_MAX_RIGHT_COST_PX: f64 = 2.5;
/// The right eye's check of an initial pose found at M3D's centre (or a lost track's last), pixels
/// as [`PROPOSAL_MAX_RIGHT_COST_PX`]. Looser, because such a pose is mostly found on an event
/// window of a moving object, whose right eye lags or blurs: right re-initialisations measured up
/// to 3.5 px. In scene c M3D's centre is often a moving occluder's: of 45 initial poses found at
/// it on the 13 A/B sequences, 37 were wrong, and all 8 above 4 px were. With this check (and
/// the pair's proposals tried without waiting, see [`INIT_RETRY_STEPS`]), scene c over 33
/// sequences: ADD(S) 64.7 → 66.6 %, Switch 420 → 382 (3 px: 65.8 %, 5 px: 63.6 %); the a/b
/// objects' sequences are unchanged.
pub const M3D_INIT_MAX_RIGHT_COST_PX: f64 = 4.0;
/// An initialisation candidate (a centre to search at, or the pose found there) counts only
/// where the model's bounding sphere projects at least this many init chamfer truncations wide.
/// A narrower projection lies within about one truncation of any edge near its centre, so it
/// fits a textured background about as well as the object: a 9 cm wedge placed 2 m deep (15 px)
/// scored −1.9 px where the true pose scored −3.6 px, and its right eye agreed to 1.6 px.
pub const INIT_MIN_PROJECTED_TRUNCATIONS: f64 = 2.0;

/// A track whose last RGB pair left a mean residual above this share of the RPF truncation
/// (2.4 px of 8) looks for the object again on the next pair ([`Tracker::redetect`]). A track that
/// left the object keeps a residual too low for the loss rules: after an occluder board crossed
/// the cube of scene c seed 202 the track sat beside it, on the textured background and then on a
/// board, for 1.6 s. The residual alone cannot tell: above 2.4 px lie 56 % of the wrong frame
/// steps and 7 % of the right ones (scene c seeds 201–208), so a re-detection must also find a
/// better pose. Scene c, 48 A/B sequences (seeds 201–248): ADD(S)@0.1d 68.06 → 70.14 %, Switch
/// 751 → 733 (seed 202 43.3 → 63.3 %, 233 30.8 → 60.0 %, 238 30.0 → 76.7 %; the worst, 201,
/// 69.2 → 57.5 %: a pose on a board), with [`REDETECT_RETRY_PAIRS`] (70.68 % re-detecting on
/// every doubtful pair); the cube, L-block and wedge of scenes a and b (76 sequences)
/// byte-identical.
pub const REDETECT_RESIDUAL_FRACTION: f64 = 0.3;
/// The right eye's check of a re-detected pose, pixels as [`PROPOSAL_MAX_RIGHT_COST_PX`]. Scene c
/// seed 201's pose on a board passed at 2.46 px; 1.5 px kept it out, and others too (48 scene c
/// sequences, re-detecting on every doubtful pair: 70.30 %, against 70.68 % at 2.5 px).
pub const REDETECT_MAX_RIGHT_COST_PX: f64 = PROPOSAL_MAX_RIGHT_COST_PX;
/// After a re-detection, this many doubtful RGB pairs pass before the next one. A re-detection
/// runs the initial search at two to four centres (tens of ms, the step's latency); tried on every
/// doubtful pair, scene c's bench sequences tried it on up to a third of their pairs, and their
/// tracking steps' p99 rose 3.1 → 18.5 ms (the bench's tracking steps with an RGB pair, all
/// scenes: 2.5 → 38 ms).
pub const REDETECT_RETRY_PAIRS: u32 = 3;

/// Share of the translation velocity and rotation rate a held step (no refinement) keeps.
pub const HOLD_MOTION_DECAY: f64 = 0.5;

/// Share of a refined step's measured displacement that goes into the translation velocity; the
/// rest is the velocity before (exponential smoothing, about two steps of memory).
///
/// Why: one step's displacement carries that step's measurement error whole, and the depth, which
/// the left eye reads from the object's apparent size, is off by up to a centimetre from one window
/// to the next. Taken as the velocity, that error went into the next prediction and the next
/// refinement started there; on the pendulum scene, a run of such steps carried a still cube
/// from 0.47 to 0.65 m deep in 80 ms. At 0.5 the error carried over is halved; a change of speed
/// is followed within a few 2 ms steps. Measured on two sets of 40 three-second sequences (cube,
/// L-block and wedge on scenes a and b): ADD(S) 90.92 → 91.19 % and 90.47 → 90.92 %, Switch
/// 168 → 183 and 208 → 166, the Extreme bin +0.9 and +1.1 points, Faster +0.3 and +0.7; 40 scene
/// c sequences: no change (−3.1, 0.0 and +1.0 points on sets of 8, 8 and 24). The same rule
/// rounded otherwise (`v·(1 − g) + m·g`) measured +0.7 and +0.6 points: gains of that size are
/// near this comparison's noise, only their sign on both sets and in the fast bins counts. A gain
/// of 0.25 gained less on the second set.
pub const VELOCITY_GAIN: f64 = 0.5;

/// For this many steps after a loss (0.25 s at 2 ms), a step without M3D's centre re-initialises
/// at the last tracked centre.
pub const REINIT_AT_LAST_STEPS: u32 = 125;

#[derive(Clone, Copy, Debug, PartialEq)]
enum TrackState {
    /// No pose yet (or lost): waiting for a centre to initialise from.
    Searching,
    /// Tracking from `pose`.
    Tracking,
}

/// The tracker, sized for one calibration, model and configuration at construction.
pub struct Tracker {
    config: TrackerConfig,
    calib: StereoCalib,
    m3d: M3d,
    amq: Amq,
    rpf: Rpf,
    refine_only: Rpf,
    init: Initialiser,
    obs: Observation,
    /// The right camera's observation, for the depth search.
    obs_right: Observation,
    stereo: StereoDepth,
    state: TrackState,
    pose: Isometry3<f64>,
    /// Rotation per step of the last two refined poses (the constant-rate prediction until the
    /// AMQ's history gives a steadier one).
    rate: UnitQuaternion<f64>,
    /// Translation per step.
    velocity: Vector3<f64>,
    unexplained: u32,
    steps: u64,
    counters: OverrunCounters,
    degrade_next: Option<Stage>,
    confidence: f64,
    reinit_count: u32,
    /// The previous step's pose came from RPF (so the step-to-step motion is a rate).
    refined_last: bool,
    /// Consecutive refined steps (0 after a held step or a loss): how far back the AMQ's history
    /// is one unbroken run of steps.
    refined_run: usize,
    /// Largest distance of a model vertex from its origin, metres (observation region).
    model_radius_m: f64,
    /// RPF's depth spread β, metres (observation region).
    ray_beta_m: f64,
    /// Nearest depth of an RPF hypothesis's centre, metres (observation region).
    ray_near_m: f64,
    /// Steps to wait before the next initialisation attempt ([`INIT_RETRY_STEPS`]).
    init_wait: u32,
    /// See [`Tracker::event_noise_hz`]: updated on the sparse windows (those that look back
    /// further than the first look-back).
    event_noise_hz: f64,
    /// The turns the tracked pose is challenged with.
    challengers: Challengers,
    /// A turn that won its challenge once and is tried again on the next challenged step (see
    /// [`Tracker::challenge`]).
    pending_turn: Option<UnitQuaternion<f64>>,
    /// Mean residual of the last RGB pair's refined pose, pixels (0 before any): above
    /// [`REDETECT_RESIDUAL_FRACTION`] of the truncation, the next pair re-detects.
    last_pair_residual_px: f64,
    /// Doubtful RGB pairs to let pass before the next re-detection ([`REDETECT_RETRY_PAIRS`]).
    redetect_wait: u32,
    /// Centre proposals from a still RGB pair, while searching.
    proposer: Proposer,
    /// How far the object's centre lies behind its visible surface, metres (M3D's offset).
    centre_behind_surface_m: f64,
    /// Steps searched since the track was lost.
    lost_steps: u32,
    /// See [`Tracker::track_stats`].
    stats: TrackStats,
    /// Judges poses by the model's face colours on RGB pairs (`None`: the model has none).
    colour: Option<ColourJudge>,
}

impl Tracker {
    /// Builds a tracker; every buffer is allocated here, none in [`Tracker::step`].
    pub fn new(
        config: TrackerConfig,
        calib: StereoCalib,
        mesh: &Mesh,
    ) -> Result<Self, TrackerError> {
        let mut m3d_config = config.m3d;
        // Features lie on the visible surface; the centre is about one inscribed radius behind it.
        m3d_config.centre_depth_offset_m = 0.5 * mesh.radius_m() * core::f64::consts::FRAC_1_SQRT_2;
        let m3d = M3d::new(m3d_config, calib).map_err(TrackerError::M3d)?;
        let amq = Amq::new(
            config.amq_len,
            config.amq_alpha,
            config.amq_blend,
            mesh.symmetry(),
        )
        .map_err(TrackerError::Amq)?;
        let rpf = Rpf::new(config.rpf, calib, mesh);
        // The refinement from a prediction starts at the prediction itself: no ray hypotheses and
        // no coordinate descent of the rotation on the score. That descent's ±8° steps jumped to
        // wrong local optima of the cube's near-symmetric outline (half of scenes a and b's
        // switches) and cost 18 renders per step; the ray search keeps it.
        let refine_only = Rpf::new(
            RpfConfig {
                hypotheses: 1,
                include_prior: true,
                rotation_search_levels: 0,
                ..config.rpf
            },
            calib,
            mesh,
        );
        let init = Initialiser::new(config.init, calib, mesh);
        let mut obs = Observation::new(calib.width, calib.height);
        // The right eye's observation is updated after the left one's, never at once: it borrows
        // the left one's scratch (8 bytes a pixel: 2.3 MiB at 640 × 480).
        let mut obs_right = Observation::distance_only_sharing_scratch(calib.width, calib.height);
        let cap_px = config.observation_reach_px() + REGION_MARGIN_PX as f32;
        obs.set_distance_cap(cap_px);
        obs_right.set_distance_cap(cap_px);
        let stereo = StereoDepth::new(config.stereo_depth, calib, mesh);
        Ok(Self {
            config,
            calib,
            m3d,
            amq,
            rpf,
            refine_only,
            init,
            obs,
            obs_right,
            stereo,
            state: TrackState::Searching,
            pose: Isometry3::identity(),
            rate: UnitQuaternion::identity(),
            velocity: Vector3::zeros(),
            unexplained: 0,
            steps: 0,
            counters: OverrunCounters::default(),
            degrade_next: None,
            confidence: 0.0,
            reinit_count: 0,
            refined_last: false,
            refined_run: 0,
            model_radius_m: mesh.radius_m(),
            ray_beta_m: config.rpf.beta_scale * mesh.diameter_m(),
            ray_near_m: f64::from(crate::raster::DEFAULT_NEAR_M) + mesh.radius_m(),
            init_wait: 0,
            event_noise_hz: 0.0,
            challengers: Challengers::new(mesh),
            pending_turn: None,
            last_pair_residual_px: 0.0,
            redetect_wait: 0,
            lost_steps: 0,
            stats: TrackStats::default(),
            // The proposals match the frames' first pyramid level (see `Tracker::step`).
            proposer: Proposer::new(
                ProposalConfig::default(),
                calib,
                1 << u32::from(config.m3d.pyramid_levels > 1),
            ),
            centre_behind_surface_m: m3d_config.centre_depth_offset_m,
            colour: ColourJudge::new(mesh, &calib),
        })
    }

    /// The configuration.
    pub const fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Overruns counted since construction.
    pub const fn overruns(&self) -> &OverrunCounters {
        &self.counters
    }

    /// Steps run since construction.
    pub const fn steps(&self) -> u64 {
        self.steps
    }

    /// How many times the tracker (re-)initialised.
    pub const fn reinit_count(&self) -> u32 {
        self.reinit_count
    }

    /// Losses by reason and the initialisation's rejected candidates since construction.
    pub const fn track_stats(&self) -> &TrackStats {
        &self.stats
    }

    /// The left event camera's measured background activity, Hz: isolated event pixels outside the
    /// object's region per pixel and second (a lower bound of the noise rate), running mean over
    /// the sparse event windows (see [`EVENT_NOISE_HIGH_HZ`]); 0 until one was seen.
    pub const fn event_noise_hz(&self) -> f64 {
        self.event_noise_hz
    }

    /// The current RPF observation (edge map and distance transform), for overlays.
    pub const fn observation(&self) -> &Observation {
        &self.obs
    }

    /// One step; see the module docs. `clock` only times the stages.
    pub fn step<C: Clock>(&mut self, input: &StepInput<'_>, clock: &mut C) -> StepOutput {
        let mut sc = StepClock::start(clock, self.config.budgets);
        let modules = self.config.modules;
        let searching = self.state == TrackState::Searching;
        let mut out_m3d = M3dOutput::default();
        let mut flags = PoseFlags::empty();
        let mut initialised = false;
        let mut rpf_out: Option<RpfResult> = None;
        // The object-frame turn of a challenger that replaced this step's refined pose.
        let mut turned: Option<UnitQuaternion<f64>> = None;
        let degrade = self.degrade_next.take();
        // A doubtful track looks for the object again on an RGB pair (see `Tracker::redetect`),
        // every `REDETECT_RETRY_PAIRS + 1`-th while it finds nothing; never on a degraded step,
        // and only with the right eye (the Baseline and the ablations without it keep their
        // observation region, which a re-detecting step widens to the search's).
        let doubtful = modules.stereo_depth
            && !searching
            && input.frames.is_some()
            && self.last_pair_residual_px
                > REDETECT_RESIDUAL_FRACTION * f64::from(self.config.rpf.truncation_px);
        let redetect = doubtful && self.redetect_wait == 0 && degrade.is_none();
        if doubtful && !redetect {
            self.redetect_wait = self.redetect_wait.saturating_sub(1);
        }

        // Events and M3D. M3D also runs while searching, whatever the modules: it gives the centre
        // the initialisation starts from.
        // M3D accumulates the windows into its event frames itself, so its time includes that; the
        // events stage is the observation (edges + distance transform) RPF scores against.
        if modules.events {
            sc.begin();
            let (l, r) = (input.events_left, input.events_right);
            // While tracking, the centre only seeds a ray search, and a locked outline gives it
            // without the features. While searching, the features always run: a lost outline is
            // seeded again from their cluster at once, not a window later (resting them while
            // searching as well measured 2.4 points lower over 54 scene c sequences).
            out_m3d = if searching {
                self.m3d.step_events(l, r, input.t_us)
            } else {
                self.m3d.step_events_for_centre(l, r, input.t_us)
            };
            sc.end(Stage::M3d);
        }
        let mut frames_loaded = false;
        if let Some((left, right)) = &input.frames {
            // A re-detection proposes centres from the pair's pyramids, as a search does.
            if !modules.events || searching || redetect {
                sc.begin();
                let f = self.m3d.step_frames(left, right);
                sc.end(Stage::M3d);
                frames_loaded = !f.rejected_input;
                if out_m3d.centre_cam_m.is_none() {
                    out_m3d = f;
                }
            } else {
                self.m3d.skip_frames();
            }
        }
        let centre = out_m3d.centre_cam_m;
        // Where an initialisation starts: M3D's centre or, without one (a slow object fires too
        // few events for it), where a track lost moments ago was last.
        let init_centre = if searching {
            self.lost_steps = self.lost_steps.saturating_add(1);
            let recent = self.reinit_count > 0 && self.lost_steps <= REINIT_AT_LAST_STEPS;
            centre
                .or(recent.then_some(self.pose.translation.vector))
                .filter(|c| self.wide_enough_to_initialise(c))
        } else {
            None
        };
        // While searching (or re-detecting), an RGB pair also proposes centres by depth alone (see
        // `crate::init::proposal`): M3D's centre needs motion, and a still object has none.
        let mut proposals = [Vector3::zeros(); MAX_PROPOSALS];
        let n_proposals =
            if (searching || redetect) && frames_loaded && self.config.stereo_proposals {
                sc.begin();
                let (left, right) = self.m3d.frame_pyramids();
                // The first level (a quarter of the blocks) when there is one: `Proposer::new`'s.
                let level = usize::from(left.len() > 1);
                let n = self.proposer.propose(
                    &left.level(level),
                    &right.level(level),
                    1 << level,
                    self.model_radius_m,
                    (self.config.m3d.depth_min_m, self.config.m3d.depth_max_m),
                    self.centre_behind_surface_m,
                    &mut proposals,
                );
                sc.end(Stage::M3d);
                n
            } else {
                0
            };
        // M3D's centre first; then the proposals that are not the same place.
        let mut init_candidates: heapless::Vec<Vector3<f64>, { MAX_PROPOSALS + 1 }> =
            heapless::Vec::new();
        if let Some(c) = init_centre {
            let _ = init_candidates.push(c);
        }
        // Where the track is headed first, when it re-detects.
        let predicted_centre = self.pose.translation.vector + self.velocity;
        if redetect {
            let _ = init_candidates.push(predicted_centre);
        }
        for p in &proposals[..n_proposals] {
            if !self.wide_enough_to_initialise(p) {
                continue;
            }
            let apart = |c: &Vector3<f64>| (c - p).norm() > 2.0 * self.model_radius_m;
            if init_candidates.iter().all(apart) {
                let _ = init_candidates.push(*p);
            }
        }
        let centre_in = if modules.m3d {
            centre.unwrap_or(predicted_centre)
        } else {
            self.pose.translation.vector
        };
        // A step with an RGB pair observes the frame's edges, any other the event window's. The
        // frame was once taken only when the window lit few pixels (slow motion leaves it sharp,
        // fast motion blurs it); taking every frame measured better in every speed bin, Faster and
        // Extreme included (the frame's outline is whole, an event window's only where edges
        // moved), and noise or an occluder's events no longer decide the choice. Only the chosen
        // observation is computed.
        let mut have_obs = false;
        let mut have_right = false;
        let mut obs_from_frame = false;
        sc.begin();
        let (w, h) = (self.calib.width, self.calib.height);
        let use_frame = input.frames.is_some();
        let view = self.m3d.event_frame(Side::Left);
        // The left eye's event edges first; the distance transform follows once the region is known.
        let look = self.config.event_look_back();
        let event_edges = if modules.events && !use_frame {
            let recent = view.recent.map(|pixels| RecentPixels {
                pixels,
                others_until_us: view.older_max_t_us,
            });
            self.obs
                .set_edges_from_time_surface(view.time_surface, w, h, input.t_us, look, recent)
                .ok()
        } else {
            None
        };
        let look_back_us = event_edges.map_or(0, |(look_back_us, _)| look_back_us);
        // The refinement from the prediction reads around the predicted centre; the ray search
        // (rare: only when that refinement fails) extends the region when it runs. Frame edges are
        // only detected where asked, so they are also detected over the render square, whose
        // edges the region term reads (event edges cover the whole image); the distance transform
        // covers the model's projection only, as for events.
        // Where this step's renders can land: the observation is only computed there. Renders
        // start at every initialisation candidate while searching or re-detecting, else at the
        // prediction.
        let (centres, roi_px) = if searching || redetect {
            (&init_candidates[..], self.config.init.roi_px)
        } else {
            (
                core::slice::from_ref(&predicted_centre),
                self.config.rpf.roi_px,
            )
        };
        let region_with = |roi_px: u32| {
            self.config.observation_region.then(|| {
                self.observation_region(centres.iter().map(|&c| RegionSource::at(c, roi_px)))
            })
        };
        let region = region_with(0);
        // `None` (no region): the whole image is the region already.
        let render_squares = if use_frame {
            region_with(roi_px).unwrap_or_default()
        } else {
            Roi::default()
        };
        // The right eye's observation, for the depth search: around the same centres seen from the
        // right camera, over the search's depth range.
        let right_region = self.config.observation_region.then(|| {
            self.observation_region(centres.iter().flat_map(|&c| self.stereo_region_sources(c)))
        });
        // A sparse window's isolated pixels: the sensor's noise, see `EVENT_NOISE_HIGH_HZ`.
        let mut sparse_isolated = 0;
        if modules.events && !use_frame {
            have_obs = event_edges.is_some();
            self.obs.compute_distance(region);
            if have_obs && look_back_us > look.window_us {
                let isolated = self.obs.isolated_edges();
                if let Some(hz) = isolated.rate_hz(look_back_us) {
                    self.event_noise_hz += EVENT_NOISE_SMOOTHING * (hz - self.event_noise_hz);
                }
                sparse_isolated = isolated.total();
            }
            if modules.stereo_depth {
                // The same look-back in both eyes: a moving object's edges then lag equally and
                // the disparity stays that of one instant.
                self.obs_right.set_region(right_region);
                let view = self.m3d.event_frame(Side::Right);
                have_right = self
                    .obs_right
                    .with_scratch_of(&mut self.obs, |right| {
                        right.set_from_time_surface(
                            view.time_surface,
                            w,
                            h,
                            input.t_us,
                            look_back_us,
                            // Only the depth search reads it, through the region's distance
                            // transform.
                            EdgeExtent::Region,
                        )
                    })
                    .is_ok();
            }
        }
        if let Some(judge) = self.colour.as_mut() {
            // Classified where this step renders (the whole image without a region).
            let left = input.frames.as_ref().map(|(left, _)| left);
            judge.observe(left.filter(|_| self.config.colour_search), render_squares);
        }
        if let Some((left, right)) = &input.frames {
            self.obs.set_region(region);
            have_obs = self
                .obs
                .set_from_frame_with_edges_in(left, render_squares)
                .is_ok();
            obs_from_frame = have_obs;
            if modules.stereo_depth {
                self.obs_right.set_region(right_region);
                have_right = self
                    .obs_right
                    .with_scratch_of(&mut self.obs, |obs| obs.set_from_frame(right))
                    .is_ok();
            }
        }
        sc.end(Stage::Events);

        let result = if searching {
            if !init_candidates.is_empty()
                && have_obs
                && self.obs.edge_count() >= MIN_INIT_EDGES
                && (self.init_wait == 0 || n_proposals > 0)
            {
                sc.begin();
                // After a loss, the last tracked rotation is one more candidate.
                let prior = (self.reinit_count > 0).then_some(self.pose.rotation);
                // An initial pose that leaves the observation unexplained (a centre on the
                // background, say) is no pose: the next candidate is tried, then the search goes on.
                let mut found = None;
                for (i, &c) in init_candidates.iter().enumerate() {
                    tally(&mut self.stats.init_candidates);
                    let mut r = self.init.initialise_with_prior(&self.obs, c, prior);
                    let proposed = i > 0 || init_centre.is_none();
                    if proposed && have_right && r.valid {
                        // A still object's outline fits a wrong rotation at a wrong depth about
                        // as well (one eye reads depth from size): refine with both eyes, then
                        // demand that the right eye agrees closely.
                        let right = Some(&self.obs_right);
                        let t = self.refine_only.step_stereo(
                            &self.obs,
                            right,
                            r.pose.translation.vector,
                            r.pose.rotation,
                        );
                        if t.valid {
                            r.pose = t.pose;
                            r.score = t.score;
                        }
                    }
                    let fraction = if proposed {
                        PROPOSAL_MAX_COST_FRACTION
                    } else {
                        INIT_MAX_COST_FRACTION
                    };
                    if !self.fits_initially(&r, fraction) {
                        tally(&mut self.stats.init_rejected_fit);
                        continue;
                    }
                    // Settled before the right eye judges a proposal: its check is of the
                    // object as it will be tracked.
                    let pose = self.settled_start(&r.pose, have_right);
                    let max_right_px = if proposed {
                        PROPOSAL_MAX_RIGHT_COST_PX
                    } else {
                        M3D_INIT_MAX_RIGHT_COST_PX
                    };
                    // A proposal needs the right eye; M3D's centre (found by motion) only where
                    // the right eye observed edges at all.
                    let checked =
                        proposed || (have_right && self.obs_right.edge_count() >= MIN_INIT_EDGES);
                    if checked && !(have_right && self.right_eye_cost(&pose) <= max_right_px) {
                        tally(&mut self.stats.init_rejected_right_eye);
                        continue;
                    }
                    found = Some(pose);
                    break;
                }
                sc.end(Stage::Rpf);
                match found {
                    Some(pose) => {
                        self.restart_at(pose);
                        self.amq.push(self.pose.rotation);
                        self.state = TrackState::Tracking;
                        self.unexplained = 0;
                        self.confidence = 1.0;
                        self.reinit_count += 1;
                        initialised = true;
                        flags.insert(PoseFlags::REINITIALISED);
                    }
                    None => self.init_wait = INIT_RETRY_STEPS.saturating_sub(1),
                }
            } else {
                self.init_wait = self.init_wait.saturating_sub(1);
            }
            None
        } else {
            // AMQ: pivot from the history, seeded with a constant-rate prediction. Once every
            // stored rotation comes from one run of refined steps (the first after a (re)start,
            // which may still correct the initial pose, left out), the history's mean turn per
            // step is the rate: steadier than the last step's, and the history is carried forward
            // at it, so that the blend smooths a fast turn without trailing it.
            sc.begin();
            let history_rate = if self.refined_run > self.amq.len() {
                self.amq.mean_rate()
            } else {
                None
            };
            let predicted = history_rate.unwrap_or(self.rate) * self.pose.rotation;
            let pivot = if modules.amq {
                let carry = history_rate.unwrap_or_else(UnitQuaternion::identity);
                self.amq
                    .pivot_carried(Some(&predicted), &carry)
                    .unwrap_or(predicted)
            } else {
                self.pose.rotation
            };
            sc.end(Stage::Amq);

            let due = self.steps % u64::from(self.config.rpf_every_k.max(1)) == 0;
            let skip_rpf = degrade == Some(Stage::Rpf);
            // A sparse event window (slow motion) says little about the pose: hold the prediction
            // until it fills or a frame arrives. From a noisy sensor, a sparse window's lone
            // pixels are its noise and do not count.
            let needed = if obs_from_frame {
                MIN_OBSERVED_EDGES
            } else {
                MIN_EVENT_PIXELS
            };
            let noise = if self.event_noise_hz > EVENT_NOISE_HIGH_HZ {
                sparse_isolated
            } else {
                0
            };
            // The region's count last: it is a pass over the region, the others are read.
            let enough = have_obs
                && self.obs.edge_count().saturating_sub(noise) >= needed
                && (obs_from_frame
                    || self.obs.region_edge_count() as f64
                        >= MIN_OBJECT_EVENT_PIXELS_PER_CIRCUMFERENCE_PX
                            * core::f64::consts::PI
                            * self.projected_diameter_px(&predicted_centre));
            sc.begin();
            if due && enough && !skip_rpf {
                // First the cheap, precise step: refinement from the predicted pose. At 500 Hz the
                // object moves little per window, so this tracks; a sharp frame is refined this way
                // only (its texture edges make a ray search ambiguous). When the refined pose leaves
                // the observation unexplained, RPF's ray hypotheses around M3D's centre take over.
                // Both eyes refine it: the right eye's disparity pins the depth, and it sees an
                // occluder or a near-symmetric outline from 0.1 m to the side.
                let right = have_right.then_some(&self.obs_right);
                let track = self
                    .refine_only
                    .step_stereo(&self.obs, right, predicted_centre, pivot);
                let lost_px = LOST_RESIDUAL_FRACTION * f64::from(self.config.rpf.truncation_px);
                let search = modules.rpf
                    && degrade.is_none()
                    && !obs_from_frame
                    && (!track.valid
                        || track.mean_residual_px > RAY_SEARCH_RESIDUAL_FRACTION * lost_px);
                rpf_out = Some(if search {
                    // The ray's hypotheses span d ± β (no nearer than RPF's own limit): extend
                    // the observation over them (timed as the events stage).
                    sc.end(Stage::Rpf);
                    sc.begin();
                    if self.config.observation_region {
                        let ray_region = self.observation_region([self.ray_source(centre_in)]);
                        self.obs.extend_region(ray_region);
                    }
                    sc.end(Stage::Events);
                    sc.begin();
                    let ray = self.rpf.step(&self.obs, centre_in, pivot);
                    // Both eyes judge: the left eye alone can prefer a wrong scale (a Rubik's
                    // cube's 2 × 2 sticker block at 1.5 × the depth fits its edges about as well
                    // as the whole cube), which the right eye's disparity rules out.
                    let ray_wins = ray.valid
                        && self.judged_score(&ray, have_right)
                            > self.judged_score(&track, have_right);
                    if ray_wins {
                        ray
                    } else {
                        track
                    }
                } else {
                    track
                });
                let k = self.config.challenge_every_k;
                if modules.rpf && degrade.is_none() && k > 0 && self.steps % u64::from(k) == 0 {
                    if let Some(r) = rpf_out.as_mut().filter(|r| r.valid) {
                        turned = self.challenge(r, have_right);
                        if turned.is_none() && obs_from_frame {
                            turned = self.colour_search(r, have_right);
                        }
                    }
                }
                // Depth along the ray from the right eye (the left eye's is biased by inner edges).
                if let Some(r) = rpf_out.as_mut().filter(|r| have_right && r.valid) {
                    r.pose = self.right_eye_depth(r.pose);
                }
                if obs_from_frame {
                    // An invalid refinement is the most doubtful of all.
                    self.last_pair_residual_px = rpf_out
                        .filter(|r| r.valid)
                        .map_or(f64::INFINITY, |r| r.mean_residual_px);
                    if redetect && have_right && self.obs.edge_count() >= MIN_INIT_EDGES {
                        let found = self.redetect(&init_candidates, rpf_out.as_ref());
                        self.redetect_wait = REDETECT_RETRY_PAIRS;
                        if let Some(found) = found {
                            tally(&mut self.stats.redetections);
                            flags.insert(PoseFlags::REINITIALISED);
                            // A fresh start: no challenger's turn applies to it.
                            turned = None;
                            self.restart_at(found.pose);
                            self.last_pair_residual_px = found.mean_residual_px;
                            rpf_out = Some(found);
                        }
                    }
                }
            }
            sc.end(Stage::Rpf);
            Some(rpf_out.unwrap_or_else(|| hold(predicted_centre, pivot)))
        };

        let lost = result.and_then(|r| self.update_track(&r, rpf_out.is_some(), turned));
        if self.state == TrackState::Tracking && !initialised {
            flags.insert(PoseFlags::TRACKING);
        }
        if self.state == TrackState::Searching {
            flags.insert(PoseFlags::LOST);
        }

        let timing = sc.finish(&mut self.counters);
        if timing.overran() {
            flags.insert(PoseFlags::BUDGET_OVERRUN);
            if self.config.budgets.policy == OverrunPolicy::Degrade {
                let rpf_over = timing.overrun_mask & (1 << Stage::Rpf.index()) != 0;
                self.degrade_next = Some(if rpf_over { Stage::Rpf } else { Stage::M3d });
            }
        }
        self.steps += 1;

        let q = self.pose.rotation;
        let t = self.pose.translation.vector;
        let sample = PoseSample {
            t_us: input.t_us,
            position_m: [t.x, t.y, t.z],
            orientation_wxyz: [q.w, q.i, q.j, q.k],
            confidence: if self.state == TrackState::Tracking {
                self.confidence as f32
            } else {
                0.0
            },
            flags,
        };
        StepOutput {
            sample,
            timing,
            m3d: out_m3d,
            initialised,
            rpf: rpf_out,
            lost,
        }
    }

    /// Where RPF's ray search through `centre` renders: its hypotheses span `d ± β`, no nearer than
    /// RPF's own limit.
    fn ray_source(&self, centre: Vector3<f64>) -> RegionSource {
        let d = centre.z;
        let beta = self.ray_beta_m;
        let (depth_lo, depth_hi) = if d > 0.0 {
            (
                ((d - beta) / d).max(self.ray_near_m / d).min(1.0),
                ((d + beta) / d).max(1.0),
            )
        } else {
            (1.0, 1.0)
        };
        RegionSource {
            centre,
            // The search runs on event observations only, whose edges cover the whole image.
            roi_px: 0,
            depth_lo,
            depth_hi,
        }
    }

    /// The observation region of this step: the union, over the given centres, of where the
    /// model's edge samples can land (the projection of the model's bounding sphere about the
    /// centre, at the nearest and farthest depth hypothesis along the centre's ray) and of the
    /// `roi_px` render square (where the region term reads edges; 0 = none), grown by the largest
    /// truncation, [`REGION_MARGIN_PX`] and [`REGION_MOTION_MARGIN_PX`], so that every
    /// distance a render reads equals the whole-image one (see [`crate::rpf::observation`]).
    /// Unusable centres (behind the camera, not finite) add nothing; none gives an empty region.
    fn observation_region(&self, sources: impl IntoIterator<Item = RegionSource>) -> Roi {
        let trunc = self
            .config
            .rpf
            .truncation_px
            .max(self.config.init.truncation_px)
            .clamp(0.0, 1.0e4);
        let margin = f64::from(libm::ceilf(trunc))
            + f64::from(REGION_MARGIN_PX)
            + f64::from(REGION_MOTION_MARGIN_PX);
        let (fx, fy) = (
            f64::from(self.calib.fx as f32),
            f64::from(self.calib.fy as f32),
        );
        let (cx, cy) = (
            f64::from(self.calib.cx as f32),
            f64::from(self.calib.cy as f32),
        );
        let (w, h) = (f64::from(self.calib.width), f64::from(self.calib.height));
        let r = self.model_radius_m;
        // Union as x0, y0, x1, y1 (image pixels, exclusive ends), clamped to the image.
        let mut union: Option<[f64; 4]> = None;
        for src in sources {
            let c = src.centre;
            if !c.iter().all(|v| v.is_finite()) || c.z <= 1.0e-6 {
                continue;
            }
            let mut b = if src.roi_px > 0 {
                let roi = Roi::centred(fx * c.x / c.z + cx, fy * c.y / c.z + cy, src.roi_px);
                [
                    f64::from(roi.x0),
                    f64::from(roi.y0),
                    f64::from(roi.x0) + f64::from(roi.width),
                    f64::from(roi.y0) + f64::from(roi.height),
                ]
            } else {
                [
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                ]
            };
            let mut behind = false;
            for s in [src.depth_lo, src.depth_hi] {
                let p = c * s;
                // The model lies in the sphere of radius r about the centre: its projection lies
                // between the planes through the camera tangent to that sphere (tighter than the
                // corners of the sphere's bounding cube, which reach 1.2 × as far at 0.45 m).
                if p.z - r <= 1.0e-3 {
                    behind = true;
                    continue;
                }
                let (u_lo, u_hi) = tangent_slopes(p.x, p.z, r);
                let (v_lo, v_hi) = tangent_slopes(p.y, p.z, r);
                b = [
                    b[0].min(fx * u_lo + cx),
                    b[1].min(fy * v_lo + cy),
                    b[2].max(fx * u_hi + cx + 1.0),
                    b[3].max(fy * v_hi + cy + 1.0),
                ];
            }
            if behind {
                // The model reaches the camera plane: it can project anywhere.
                b = [0.0, 0.0, w, h];
            }
            let b = [
                libm::floor(b[0] - margin).clamp(0.0, w),
                libm::floor(b[1] - margin).clamp(0.0, h),
                libm::ceil(b[2] + margin).clamp(0.0, w),
                libm::ceil(b[3] + margin).clamp(0.0, h),
            ];
            if b[0] >= b[2] || b[1] >= b[3] {
                continue;
            }
            union = Some(match union {
                None => b,
                Some(u) => [
                    u[0].min(b[0]),
                    u[1].min(b[1]),
                    u[2].max(b[2]),
                    u[3].max(b[3]),
                ],
            });
        }
        match union {
            Some([x0, y0, x1, y1]) => Roi {
                x0: x0 as i32,
                y0: y0 as i32,
                width: (x1 - x0) as u32,
                height: (y1 - y0) as u32,
            },
            None => Roi::default(),
        }
    }

    /// Takes the step's refined (or held) pose, updates the motion model, the AMQ and the lost test.
    /// `turned`: the object-frame turn by which a challenger replaced the refined pose; the last
    /// pose and the history turn with it, so that the rate and the pivot stay those of one object.
    /// Returns why it declared the track lost, if it did.
    fn update_track(
        &mut self,
        r: &RpfResult,
        refined: bool,
        turned: Option<UnitQuaternion<f64>>,
    ) -> Option<LossReason> {
        let refined_before = core::mem::replace(&mut self.refined_last, refined);
        self.refined_run = if refined { self.refined_run + 1 } else { 0 };
        if let Some(turn) = turned {
            self.pose.rotation *= turn;
            self.amq.turn_object(&turn);
        }
        let jump = (r.pose.translation.vector - self.pose.translation.vector).norm();
        // A pose whose centre is not in front of the camera by the object's radius is none: a
        // frame-to-frame refinement can otherwise drift through the camera in small steps.
        if !r.pose.translation.vector.iter().all(|c| c.is_finite())
            || r.pose.translation.z < self.ray_near_m
        {
            return Some(self.lose(LossReason::Implausible));
        }
        // No object moves this far in one step: the refinement or the ray search settled on
        // something else (or the track was already off, and this is its correction).
        if jump > self.config.lost_max_jump_m {
            return Some(self.lose(LossReason::Jump));
        }
        if refined {
            let unexplained = !r.valid
                || r.mean_residual_px
                    > LOST_RESIDUAL_FRACTION * f64::from(self.config.rpf.truncation_px);
            self.unexplained = if unexplained { self.unexplained + 1 } else { 0 };
            if self.unexplained >= LOST_AFTER_STEPS {
                return Some(self.lose(LossReason::Unexplained));
            }
            self.confidence = r.confidence.max(if unexplained {
                0.0
            } else {
                self.config.lost_min_confidence
            });
            if refined_before {
                self.rate = r.pose.rotation * self.pose.rotation.inverse();
                let measured = r.pose.translation.vector - self.pose.translation.vector;
                self.velocity += (measured - self.velocity) * VELOCITY_GAIN;
            } else {
                self.rate = UnitQuaternion::identity();
                self.velocity = Vector3::zeros();
            }
            self.amq.push(r.pose.rotation);
        } else {
            // A held step extrapolates the last measured motion; without a new measurement that
            // motion fades, so that one noisy step's velocity cannot carry the pose away.
            self.velocity *= HOLD_MOTION_DECAY;
            self.rate = UnitQuaternion::identity().slerp(&self.rate, HOLD_MOTION_DECAY);
        }
        self.pose = r.pose;
        None
    }

    /// A refined pose's score as both eyes judge it: the left eye's score less the right eye's
    /// cost ([`Tracker::right_eye_cost`]) when the right eye is observed, else the score alone.
    /// From one eye, a wrong scale (a Rubik's cube's 2 × 2 sticker block at 1.5 × the depth) or
    /// a near-symmetric object turned about a principal axis fits the edges about as well; from
    /// 0.1 m to the side it does not.
    fn judged_score(&mut self, r: &RpfResult, have_right: bool) -> f64 {
        if have_right {
            r.score - self.right_eye_cost(&r.pose)
        } else {
            r.score
        }
    }

    /// On an RGB pair, a tracked pose whose colours disagree with the frame (mismatch above
    /// [`COLOUR_SEARCH_ABOVE`], see [`crate::colour`]) is challenged from the initialiser's grid
    /// rotation (one per symmetry class) whose colours, placed at the track's centre, agree best:
    /// refined as any challenger, it replaces the pose when its colours still agree better by
    /// [`COLOUR_SEARCH_MARGIN`] and both eyes judge it better by
    /// [`TrackerConfig::challenge_margin_px`]. Returns its object-frame turn then.
    ///
    /// The edges alone prefer a wrong rotation where the boards hide part of the cube (scene c),
    /// and the cube's scan proposes the truth there almost never; its colours tell the truth
    /// apart (in the tracker, on 4 scene c sequences at the RGB pairs where the track was more
    /// than 20° off: mismatch median 0.45–0.52 for the track, 0.22–0.37 for the truth, truth
    /// lower in 78–95 % of them). So colour proposes and the edges still judge: letting the
    /// colours judge too (a score term of 8 px per unit of mismatch) lost 1.4 points on 80 scene c
    /// sequences, since a render's mismatch is lower the less of it reaches past the outline,
    /// which a smaller, farther pose does; refined tilts of the track (25° and 40° about eight
    /// axes across the ray), judged with colour, turned the track away from the truth as often as
    /// towards it. How the refined pose must fare with the edges (80 scene c sequences): judged up
    /// to 1 px worse 72.59 %, 0.3 px worse 72.90 %, no worse 73.24 %, better by the challenge
    /// margin (0.3 px) 73.76 %, by 0.6 px 73.24 %; refining the three best grid rotations instead
    /// of the best, 72.33 %. The cube, L-block and wedge of scenes a and b (76 sequences) measured
    /// 95.73 → 95.72 % (Switch 114 → 111).
    fn colour_search(
        &mut self,
        r: &mut RpfResult,
        have_right: bool,
    ) -> Option<UnitQuaternion<f64>> {
        let mismatch = self.colour_mismatch(&r.pose)?;
        if mismatch <= COLOUR_SEARCH_ABOVE {
            return None;
        }
        tally(&mut self.stats.colour_searches);
        let centre = r.pose.translation;
        let view = line_of_sight(&centre.vector);
        let mut best: Option<(f64, UnitQuaternion<f64>)> = None;
        for i in 0..self.init.rotations().len() {
            let rotation = view * self.init.rotations()[i];
            let m = self.colour_mismatch(&Isometry3::from_parts(centre, rotation));
            if let Some(m) = m.filter(|&m| best.map_or(true, |(b, _)| m < b)) {
                best = Some((m, rotation));
            }
        }
        let agrees_better = |m: f64| m <= mismatch - COLOUR_SEARCH_MARGIN;
        let (_, rotation) = best.filter(|&(m, _)| agrees_better(m))?;
        let turn = r.pose.rotation.inverse() * rotation;
        let (c, judged) = self.judged_challenger(r, &turn, have_right);
        let wins = c.valid
            && judged > self.judged_score(r, have_right) + self.config.challenge_margin_px
            && self.colour_mismatch(&c.pose).is_some_and(agrees_better);
        if !wins {
            return None;
        }
        tally(&mut self.stats.colour_turns);
        let turned = r.pose.rotation.inverse() * c.pose.rotation;
        *r = c;
        Some(turned)
    }

    /// The colour mismatch (0..=1) of `pose` in this step's RGB frame ([`crate::colour`]); `None`
    /// without colours, a classified frame or enough classified pixels.
    fn colour_mismatch(&mut self, pose: &Isometry3<f64>) -> Option<f64> {
        let judge = self.colour.as_mut()?;
        judge.mismatch(self.rpf.mesh(), pose).map(f64::from)
    }

    /// `r` turned by `turn` (object frame) and refined ([`crate::rpf::Rpf::challenge_stereo`]),
    /// with its [`Tracker::judged_score`].
    fn judged_challenger(
        &mut self,
        r: &RpfResult,
        turn: &UnitQuaternion<f64>,
        have_right: bool,
    ) -> (RpfResult, f64) {
        let right = have_right.then_some(&self.obs_right);
        let c = self.refine_only.challenge_stereo(&self.obs, right, r, turn);
        let judged = self.judged_score(&c, have_right);
        (c, judged)
    }

    /// One challenger for the refined `r`: the grid scan's best turn when a pass ends, else the next
    /// principal turn, refined in the region the refinement from the prediction aimed at (the
    /// challenger shares its centre). It replaces `r` when both eyes judge it better by
    /// [`TrackerConfig::challenge_margin_px`] ([`Tracker::judged_score`]); returns its object-frame
    /// turn then.
    ///
    /// For an object without symmetry (one with principal-axis challengers) a win turns nothing
    /// yet: the same object-frame turn is tried again on the next challenged step, in place of
    /// the scan's slice or the cycle's next turn, and turns the pose only if it wins again. A
    /// near-symmetric outline lets a wrong half turn win on one window: on six wedge sequences 48
    /// of the 58 Switch events (every emitted pose) were such turns, most undone by the turn back
    /// 8–40 ms later. Three A/B sets of 24 L-block and wedge sequences: ADD(S) +0.61, +0.47 and
    /// +0.79 points, Switch at frame times 127 → 126, 173 → 140 and 145 → 107 (over every emitted
    /// pose 219 → 132, 248 → 140 and 234 → 147). The cube's turns (the scan's, none of them a
    /// look-alike) still turn at once: confirming them too cost scene c 4 points on two sets.
    ///
    /// Judged by the left eye's score alone, as before, ADD(S) on 40 scene c sequences measured
    /// 2.0 points lower (+3.8, +1.5 and +1.6 points on sets of 8, 8 and 24 for both eyes); the
    /// cube, L-block and wedge on scenes a and b were unchanged (+0.1 and −0.1 on two sets of 40).
    fn challenge(&mut self, r: &mut RpfResult, have_right: bool) -> Option<UnitQuaternion<f64>> {
        let needs_confirmation = !self.challengers.turns().is_empty();
        let pending = self.pending_turn.take();
        let turn = pending
            .or_else(|| self.init.scan_turn(&self.obs, &r.pose))
            .or_else(|| self.challengers.next_turn())?;
        let (c, judged) = self.judged_challenger(r, &turn, have_right);
        let margin = self.config.challenge_margin_px;
        let wins = judged > self.judged_score(r, have_right) + margin;
        if !wins {
            return None;
        }
        if needs_confirmation && pending.is_none() {
            self.pending_turn = Some(turn);
            return None;
        }
        let turned = r.pose.rotation.inverse() * c.pose.rotation;
        *r = c;
        Some(turned)
    }

    /// The best of an initial `pose`'s challengers when both eyes judge one better than the pose
    /// itself ([`Tracker::judged_score`]), else `None`: every turn is tried at once, where the
    /// track tries one per step. A near-symmetric object's outline fits the object turned about a
    /// principal axis about as well from one eye, and a track that starts turned keeps its turn
    /// until the cycle reaches the turn that undoes it.
    fn challenge_start(
        &mut self,
        pose: &Isometry3<f64>,
        have_right: bool,
    ) -> Option<Isometry3<f64>> {
        if self.challengers.turns().is_empty() {
            return None;
        }
        let right = have_right.then_some(&self.obs_right);
        let start =
            self.refine_only
                .step_stereo(&self.obs, right, pose.translation.vector, pose.rotation);
        if !start.valid {
            return None;
        }
        // No track to protect yet: the best judged score wins, without the tracking challenger's
        // margin (which kept a flipped L-block start at -2.15 against its true turn's -1.87).
        let mut best: Option<RpfResult> = None;
        let mut to_beat = self.judged_score(&start, have_right);
        for k in 0..self.challengers.turns().len() {
            let turn = self.challengers.turns()[k];
            let (c, judged) = self.judged_challenger(&start, &turn, have_right);
            if judged > to_beat {
                (to_beat, best) = (judged, Some(c));
            }
        }
        best.map(|b| b.pose)
    }

    /// Looks for the object again around a doubtful track (see [`REDETECT_RESIDUAL_FRACTION`]):
    /// the initial search at each of `candidates` (the predicted centre, then the RGB pair's
    /// proposals). A pose found there that fits as firmly as an initial one must, that the right
    /// eye confirms ([`REDETECT_MAX_RIGHT_COST_PX`]) and that, refined with both eyes, beats the
    /// `track`'s [`Tracker::judged_score`] by [`TrackerConfig::challenge_margin_px`] is returned
    /// (refined) to replace the track.
    ///
    /// Without it, a track that left the object stayed off until it was lost: in scene c seed 202
    /// the initial search at the proposals found nothing acceptable while a board covered the cube
    /// (costs 4.5–6.5 px), then, at 2.80 s, the cube itself (left cost 3.3 px, right 0.7 px; judged
    /// −2.8 px against the track's −10.4 px), 11 cm from the track.
    fn redetect(
        &mut self,
        candidates: &[Vector3<f64>],
        track: Option<&RpfResult>,
    ) -> Option<RpfResult> {
        let track = track.filter(|r| r.valid);
        let to_beat = track.map_or(f64::NEG_INFINITY, |r| self.judged_score(r, true));
        let track_centre =
            track.map_or(self.pose.translation.vector, |r| r.pose.translation.vector);
        // An object without symmetry found turned where it is tracked is the challengers' to
        // judge: they turn a track only when the same turn wins twice, because its look-alikes
        // fit both eyes about as well. Re-detected there, such turns (35–177°, within 5 cm of the
        // track) bettered 4 of the 76 A/B sequences of the cube, L-block and wedge of scenes a and
        // b and worsened 5 (ADD(S) 94.96 → 95.02 %, one bench seed 98.3 → 95.0 %); every scene c
        // re-detection that helped by more than 5 points moved the track 10–20 cm but one (3 cm,
        // 39°).
        let has_look_alikes = !self.challengers.turns().is_empty();
        let mut best: Option<(f64, RpfResult)> = None;
        for &c in candidates {
            let r = self.init.initialise_with_prior(&self.obs, c, None);
            if !self.fits_initially(&r, PROPOSAL_MAX_COST_FRACTION) {
                continue;
            }
            let pose = self.settled_start(&r.pose, true);
            if self.right_eye_cost(&pose) > REDETECT_MAX_RIGHT_COST_PX {
                continue;
            }
            let found = self.refine_only.step_stereo(
                &self.obs,
                Some(&self.obs_right),
                pose.translation.vector,
                pose.rotation,
            );
            if !found.valid
                || (has_look_alikes
                    && (found.pose.translation.vector - track_centre).norm() <= self.model_radius_m)
            {
                continue;
            }
            let judged = self.judged_score(&found, true);
            if best.as_ref().map_or(true, |(b, _)| judged > *b) {
                best = Some((judged, found));
            }
        }
        best.filter(|(judged, _)| *judged > to_beat + self.config.challenge_margin_px)
            .map(|(_, found)| found)
    }

    /// An initial search's `pose` as the track will start from it: turned back by the challengers
    /// ([`Tracker::challenge_start`]) and, with the right eye, at the depth it singles out.
    fn settled_start(&mut self, pose: &Isometry3<f64>, have_right: bool) -> Isometry3<f64> {
        let pose = self.challenge_start(pose, have_right).unwrap_or(*pose);
        if have_right {
            self.right_eye_depth(pose)
        } else {
            pose
        }
    }

    /// Whether the initial search's result `r` fits as an initial pose must: valid, costing at
    /// most `max_cost_fraction` of the truncation ([`INIT_MAX_COST_FRACTION`] or
    /// [`PROPOSAL_MAX_COST_FRACTION`], by where the search started), and wide enough for the chamfer
    /// ([`Tracker::wide_enough_to_initialise`]).
    fn fits_initially(&self, r: &InitResult, max_cost_fraction: f64) -> bool {
        let max_cost = max_cost_fraction * f64::from(self.config.init.truncation_px);
        r.valid && r.score > -max_cost && self.wide_enough_to_initialise(&r.pose.translation.vector)
    }

    /// Starts the track afresh at `pose`: no motion, no history, no pending turn, no wait for a
    /// re-detection, and no doubt from the last RGB pair (the old track's residual must not send
    /// a new track to re-detection on its first pair).
    fn restart_at(&mut self, pose: Isometry3<f64>) {
        self.redetect_wait = 0;
        self.last_pair_residual_px = 0.0;
        self.pose = pose;
        self.rate = UnitQuaternion::identity();
        self.velocity = Vector3::zeros();
        self.amq.clear();
        self.pending_turn = None;
    }

    /// `pose` moved along its ray to the depth the right eye's observation singles out, if any.
    fn right_eye_depth(&mut self, pose: Isometry3<f64>) -> Isometry3<f64> {
        self.stereo
            .search(self.rpf.mesh(), &pose, &self.obs_right)
            .map_or(pose, |fix| fix.pose)
    }

    /// Whether the model centred at `centre` (left camera frame, metres) projects wide enough
    /// for the initialisation's chamfer, see [`INIT_MIN_PROJECTED_TRUNCATIONS`].
    fn wide_enough_to_initialise(&self, centre: &Vector3<f64>) -> bool {
        let min_px = INIT_MIN_PROJECTED_TRUNCATIONS * f64::from(self.config.init.truncation_px);
        centre.z > 0.0 && self.projected_diameter_px(centre) >= min_px
    }

    /// Diameter of the model's bounding sphere projected at `centre` (left camera frame, metres;
    /// depth floored at 1 mm), pixels.
    fn projected_diameter_px(&self, centre: &Vector3<f64>) -> f64 {
        2.0 * self.model_radius_m * self.calib.fx / centre.z.max(1.0e-3)
    }

    /// Mean truncated distance of `pose`'s edges in the right eye's observation, pixels (the
    /// truncation when too little of the model is in view there).
    fn right_eye_cost(&mut self, pose: &Isometry3<f64>) -> f64 {
        self.stereo
            .cost(self.rpf.mesh(), pose, &self.obs_right)
            .map_or(f64::from(self.config.stereo_depth.truncation_px), f64::from)
    }

    /// Declares the track lost for `reason` (counted in [`Tracker::track_stats`]); returns it.
    fn lose(&mut self, reason: LossReason) -> LossReason {
        tally(match reason {
            LossReason::Jump => &mut self.stats.lost_jump,
            LossReason::Unexplained => &mut self.stats.lost_unexplained,
            LossReason::Implausible => &mut self.stats.lost_implausible,
        });
        self.pending_turn = None;
        self.state = TrackState::Searching;
        self.lost_steps = 0;
        self.init_wait = 0;
        self.unexplained = 0;
        self.confidence = 0.0;
        self.amq.clear();
        self.refined_run = 0;
        reason
    }
}

/// Pixels the refinement may move the model's projection beyond its start, on top of the
/// observation region's truncation margin (a larger move reads "far" at the region's edge).
pub const REGION_MOTION_MARGIN_PX: i32 = 4;

/// One centre whose renders the observation region must cover.
#[derive(Clone, Copy, Debug)]
struct RegionSource {
    /// The centre (left camera frame, metres).
    centre: Vector3<f64>,
    /// Side of the render square around its projection, pixels.
    roi_px: u32,
    /// Nearest and farthest hypothesis along the ray, as factors of the centre's depth.
    depth_lo: f64,
    depth_hi: f64,
}

impl RegionSource {
    /// Renders at the centre only.
    const fn at(centre: Vector3<f64>, roi_px: u32) -> Self {
        Self {
            centre,
            roi_px,
            depth_lo: 1.0,
            depth_hi: 1.0,
        }
    }
}

impl Tracker {
    /// Where the right eye's depth search reads: `centre` (left camera frame) moved along the
    /// left camera's ray over the search's depth range (as [`StereoDepth::search`] moves it),
    /// seen from the right camera. Its two ends bound the region: along that line the projected
    /// centre and the sphere's projected radius change (nearly) linearly in the reciprocal depth,
    /// so each side of their box is farthest out at an end. (Scaling the centre
    /// about the right camera instead, the search's near end read up to 8 px short of its
    /// truncation at the region's edge.)
    fn stereo_region_sources(&self, centre: Vector3<f64>) -> [RegionSource; 2] {
        let to_right = Vector3::new(self.calib.baseline_m, 0.0, 0.0);
        let d = centre.norm();
        let rel = if d > 0.0 {
            self.config.stereo_depth.reach_m() / d
        } else {
            0.0
        };
        [1.0 - rel, 1.0 + rel].map(|s| RegionSource::at(centre * s - to_right, 0))
    }
}

/// The least and greatest slope `x / z` over a disc of radius `r` about `(x, z)` (metres, the
/// disc in front of the camera: `z > r`): the slopes of the two lines through the origin tangent
/// to it, the roots of `(x − m z)² = r² (1 + m²)`.
fn tangent_slopes(x: f64, z: f64, r: f64) -> (f64, f64) {
    let den = z * z - r * r;
    let spread = r * libm::sqrt((x * x + den).max(0.0));
    ((x * z - spread) / den, (x * z + spread) / den)
}

/// The pose held when RPF does not run: the pivot at the centre.
fn hold(centre: Vector3<f64>, pivot: UnitQuaternion<f64>) -> RpfResult {
    RpfResult {
        pose: Isometry3::from_parts(Translation3::from(centre), pivot),
        confidence: 0.0,
        score: 0.0,
        hypothesis_score: 0.0,
        hypothesis_depth_m: centre.z,
        best_index: 0,
        refine_iterations: 0,
        mean_residual_px: 0.0,
        valid: true,
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::raster::Camera;
    use crate::rpf::test::CALIB;

    #[test]
    fn tangent_slopes_bound_the_disc_and_touch_it() {
        for (x, z, r) in [(0.0, 0.45, 0.0866), (0.2, 0.45, 0.0866), (-0.3, 0.2, 0.15)] {
            let (lo, hi) = tangent_slopes(x, z, r);
            let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
            for k in 0..100_000 {
                let a = f64::from(k) * core::f64::consts::TAU / 100_000.0;
                let m = (x + r * libm::cos(a)) / (z + r * libm::sin(a));
                min = min.min(m);
                max = max.max(m);
            }
            assert!(
                lo <= min + 1e-12 && max <= hi + 1e-12,
                "{lo} {min} {max} {hi}"
            );
            assert!(min - lo < 1e-6 && hi - max < 1e-6, "{lo} {min} {max} {hi}");
        }
    }

    #[test]
    fn the_distance_cap_reaches_past_every_stages_truncation_and_crease_spread() {
        let base = TrackerConfig::default();
        assert_eq!(
            base.observation_reach_px(),
            8.0,
            "the defaults: truncation 8, no spread"
        );
        let widened: [fn(&mut TrackerConfig); 4] = [
            |c| c.rpf.truncation_px = 30.0,
            |c| c.rpf.refine_truncation_px = 30.0,
            |c| c.init.truncation_px = 30.0,
            |c| c.stereo_depth.truncation_px = 30.0,
        ];
        for widen in widened {
            let mut c = base;
            widen(&mut c);
            assert_eq!(c.observation_reach_px(), 30.0);
        }
        let mut c = base;
        c.rpf.crease_spread_px = 1.5;
        assert_eq!(c.observation_reach_px(), 11.0);
        c.init.crease_spread_px = 2.5;
        assert_eq!(c.observation_reach_px(), 13.0);
    }

    #[test]
    fn the_right_region_covers_the_depth_search_along_the_left_ray() {
        let mesh = Mesh::cube(0.057);
        let t = Tracker::new(TrackerConfig::default(), CALIB, &mesh).unwrap();
        let camera = Camera::from_calib(&CALIB);
        let reach = t.config.stereo_depth.reach_m();
        // The search reads the right observation's distance transform up to its truncation
        // beyond a sample, plus the bilinear neighbour and rounding.
        let need = f64::from(t.config.stereo_depth.truncation_px) + f64::from(REGION_MARGIN_PX);
        let baseline = Vector3::new(CALIB.baseline_m, 0.0, 0.0);
        for centre in [
            Vector3::new(0.0, 0.0, 0.45),
            Vector3::new(0.08, -0.04, 0.45),
            Vector3::new(-0.05, 0.03, 0.3),
        ] {
            let region = t.observation_region(t.stereo_region_sources(centre));
            let ray = centre.normalize();
            for shift in [-reach, -0.5 * reach, 0.0, 0.5 * reach, reach] {
                let p = centre + ray * shift - baseline;
                let turns = [0.0, 0.4, 0.8].map(|a| {
                    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), a)
                        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a)
                });
                let vertices = mesh
                    .vertices()
                    .iter()
                    .map(|v| Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])));
                for q in turns
                    .iter()
                    .flat_map(|r| vertices.clone().map(move |v| p + r * v))
                {
                    let [u, w] = camera.project([q.x as f32, q.y as f32, q.z as f32]);
                    let (u, w) = (f64::from(u), f64::from(w));
                    // The region is clamped to the image (beyond it a sample reads nothing).
                    let (x1, y1) = (
                        region.x0 + region.width as i32,
                        region.y0 + region.height as i32,
                    );
                    let inside = (region.x0 == 0 || u - need >= f64::from(region.x0))
                        && (x1 == CALIB.width as i32 || u + need <= f64::from(x1))
                        && (region.y0 == 0 || w - need >= f64::from(region.y0))
                        && (y1 == CALIB.height as i32 || w + need <= f64::from(y1));
                    assert!(
                        inside,
                        "{centre:?} shift {shift} m: ({u}, {w}) px, {region:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn event_look_backs_double_up_to_eight_windows() {
        let at = |first_us: u64| {
            let l = TrackerConfig {
                event_look_back_us: first_us,
                ..TrackerConfig::default()
            }
            .event_look_back();
            (l.window_us, l.window_us << l.max_doublings)
        };
        // 2 ms windows: 500 µs doubles five times to 16 ms; a whole window, three times.
        assert_eq!(at(500), (500, 16_000));
        assert_eq!(at(2000), (2000, 16_000));
        // Not a power-of-two fraction: the last doubling that stays within 16 ms.
        assert_eq!(at(700), (700, 11_200));
        // Longer than the longest: no doubling (and no overflow).
        assert_eq!(at(u64::MAX), (u64::MAX, u64::MAX));
    }

    /// The row-major pixels of `mesh`'s edges at `pose` in the left camera.
    fn edge_pixels(mesh: &Mesh, pose: &Isometry3<f64>) -> Vec<usize> {
        crate::rpf::test::render_whole_image(mesh, pose)
            .edges()
            .iter()
            .enumerate()
            .filter(|(_, &e)| e != 0)
            .map(|(i, _)| i)
            .collect()
    }

    /// One event at each of the row-major `pixels` of a `CALIB`-sized image, all at `t_us`.
    fn events_at(pixels: impl Iterator<Item = usize>, t_us: u64) -> Vec<Event> {
        let w = CALIB.width as usize;
        pixels
            .map(|i| Event {
                t_us,
                x: (i % w) as u16,
                y: (i / w) as u16,
                polarity: posestreamer_hal::Polarity::On,
            })
            .collect()
    }

    /// A tracker of the default configuration and a 57 mm cube, tracking at `pose`.
    fn tracking_at(pose: Isometry3<f64>) -> Tracker {
        let mut t = Tracker::new(TrackerConfig::default(), CALIB, &Mesh::cube(0.057)).unwrap();
        t.state = TrackState::Tracking;
        t.pose = pose;
        t
    }

    /// A tracking tracker at `pose`, fed one refined result at `next`: is it still tracking?
    fn tracks_after(pose: Isometry3<f64>, next: Isometry3<f64>) -> bool {
        let mut t = tracking_at(pose);
        t.update_track(&refined_at(next), true, None);
        t.state == TrackState::Tracking
    }

    /// A valid refined result at `pose`.
    fn refined_at(pose: Isometry3<f64>) -> RpfResult {
        RpfResult {
            pose,
            ..hold(pose.translation.vector, pose.rotation)
        }
    }

    #[test]
    fn a_colour_search_turns_back_a_track_whose_colours_disagree() {
        use crate::colour::test::{coloured_cube, frame_of, meta};
        let mesh = coloured_cube();
        let truth = Isometry3::from_parts(
            Translation3::new(0.01, -0.005, 0.35),
            UnitQuaternion::from_euler_angles(0.4, -0.5, 0.3),
        );
        let pixels = frame_of(&mesh, &truth, 0.8);
        let frame = ImageFrame::new(meta(posestreamer_hal::PixelFormat::Rgb8), &pixels).unwrap();
        let mut t = Tracker::new(TrackerConfig::default(), CALIB, &mesh).unwrap();
        t.obs.set_from_frame(&frame).unwrap();
        t.colour
            .as_mut()
            .unwrap()
            .observe(Some(&frame), Roi::default());
        // The track turned 45° about an axis across the ray, refined there: the edges settle it
        // 52° off (turned by 30°, or about the other axis across the ray, they turn it back).
        let axis = Vector3::y_axis();
        let off = UnitQuaternion::from_axis_angle(&axis, 45f64.to_radians()) * truth.rotation;
        let start = t
            .refine_only
            .step_stereo(&t.obs, None, truth.translation.vector, off);
        let group = crate::symmetry::SymmetryGroup::new(mesh.symmetry());
        let err_deg = |r: &RpfResult| group.angle(&r.pose.rotation, &truth.rotation).to_degrees();
        assert!(start.valid && err_deg(&start) > 15.0, "{}", err_deg(&start));
        let mut r = start;
        let turned = t.colour_search(&mut r, false);
        assert!(turned.is_some());
        assert_eq!((t.stats.colour_searches, t.stats.colour_turns), (1, 1));
        assert!(err_deg(&r) < 3.0, "{}° from the truth", err_deg(&r));
        // The turn is the one from the track to the result.
        let turn = turned.unwrap();
        assert!((start.pose.rotation * turn).angle_to(&r.pose.rotation) < 1.0e-9);
        // A track that agrees with the colours is not searched; nor is any without a frame.
        assert_eq!(t.colour_search(&mut r.clone(), false), None);
        t.colour.as_mut().unwrap().observe(None, Roi::default());
        assert_eq!(t.colour_search(&mut start.clone(), false), None);
    }

    #[test]
    fn the_velocity_follows_a_steady_motion_and_halves_a_one_step_error() {
        let mut t = tracking_at(Isometry3::translation(0.0, 0.0, 0.45));
        let refine_to = |t: &mut Tracker, c: Vector3<f64>| {
            let r = hold(c, t.pose.rotation);
            t.update_track(&r, true, None);
        };
        // 1 m/s sideways: 2 mm per step.
        let step = Vector3::new(0.002, 0.0, 0.0);
        for _ in 0..30 {
            let next = t.pose.translation.vector + step;
            refine_to(&mut t, next);
        }
        assert!((t.velocity - step).norm() < 1e-9, "{:?}", t.velocity);
        // One step measured 1 cm too deep: the prediction from it is off by half the error in
        // depth, where the last step's displacement as the velocity carried all of it.
        let true_next = t.pose.translation.vector + step;
        refine_to(&mut t, true_next + Vector3::new(0.0, 0.0, 0.01));
        let predicted = t.pose.translation.vector + t.velocity;
        let carried = predicted.z - (true_next.z + 0.01);
        assert!((carried - 0.005).abs() < 1e-9, "{carried} m");
    }

    #[test]
    fn held_steps_let_the_motion_fade() {
        let mut t = tracking_at(Isometry3::translation(0.0, 0.0, 0.45));
        // One noisy step measured 1.3 cm/step in depth and 10°/step about z.
        let v = Vector3::new(0.0, 0.0, 0.013);
        t.velocity = v;
        t.rate = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 10f64.to_radians());
        let start = t.pose;
        for _ in 0..50 {
            let predicted = t.rate * t.pose.rotation;
            let r = hold(t.pose.translation.vector + t.velocity, predicted);
            t.update_track(&r, false, None);
        }
        // Without the decay the pose would have moved 50 × 1.3 cm and 500°; with it at most twice
        // the first step (the geometric series of halves).
        let drift = (t.pose.translation.vector - start.translation.vector).norm();
        assert!(drift <= 2.0 * v.norm() + 1e-12, "{drift} m");
        let turned = t.pose.rotation.angle_to(&start.rotation).to_degrees();
        assert!(turned <= 20.0 + 1e-9, "{turned}°");
        assert!(t.velocity.norm() < 1e-12 && t.rate.angle() < 1e-12);
    }

    #[test]
    fn a_track_lost_moments_ago_reinitialises_where_it_was_without_a_centre() {
        let mesh = Mesh::cube(0.057);
        let truth = crate::rpf::test::true_pose();
        // One window of events on the object's edges: M3D needs more than one to give a centre.
        let events = events_at(edge_pixels(&mesh, &truth).into_iter(), 1000);
        assert!(
            events.len() > MIN_EVENT_PIXELS,
            "{} edge pixels",
            events.len()
        );
        let input = StepInput {
            t_us: 2000,
            events_left: &events,
            events_right: &[],
            frames: None,
        };
        let run = |lost_before: bool| {
            let mut t = Tracker::new(TrackerConfig::default(), CALIB, &mesh).unwrap();
            if lost_before {
                t.reinit_count = 1;
                t.pose = Isometry3::from_parts(
                    Translation3::new(0.025, -0.012, 0.46),
                    UnitQuaternion::from_euler_angles(0.45, -0.55, 0.35),
                );
                // The lost track's last RGB pair fitted nothing.
                t.last_pair_residual_px = f64::INFINITY;
                t.lose(LossReason::Unexplained);
            }
            let out = t.step(&input, &mut posestreamer_hal::ManualClock::new(0, 1));
            assert!(out.m3d.centre_cam_m.is_none());
            // The loss was the step before's: this step's output does not repeat it.
            assert_eq!(out.lost, None);
            (out, t.pose, t.last_pair_residual_px)
        };
        // Never tracked: without a centre there is nowhere to start.
        let (out, _, _) = run(false);
        assert!(!out.initialised && out.sample.flags.contains(PoseFlags::LOST));
        // Lost moments ago, 1 cm and 5° off: re-initialised at its last centre, onto the truth.
        let (out, pose, pair_residual_px) = run(true);
        assert!(out.initialised);
        // The new track's first RGB pair is judged by its own fit, not the lost track's.
        assert_eq!(pair_residual_px, 0.0);
        let group = crate::symmetry::SymmetryGroup::new(mesh.symmetry());
        let e = group.angle(&pose.rotation, &truth.rotation).to_degrees();
        let et = (pose.translation.vector - truth.translation.vector).norm();
        assert!(e < 2.0 && et < 0.01, "{e}° {et} m");
    }

    #[test]
    fn a_re_detection_replaces_a_track_beside_the_object_only_where_both_eyes_see_it() {
        use crate::rpf::test::{right_eye_observation, synthetic_observation};
        let mesh = Mesh::cube(0.057);
        let truth = crate::rpf::test::true_pose();
        let c = truth.translation.vector;
        let mut t = tracking_at(truth);
        // Both eyes observe the cube at the truth, as from an RGB pair.
        t.obs = synthetic_observation(&mesh, &truth);
        t.obs_right = right_eye_observation(&mesh, &truth);
        let refined = |t: &mut Tracker, centre: Vector3<f64>| {
            let right = Some(&t.obs_right);
            t.refine_only
                .step_stereo(&t.obs, right, centre, truth.rotation)
        };
        // The track 4 cm beside the cube; the candidates are its centre and a proposal 1 cm off.
        let beside = refined(&mut t, c + Vector3::new(0.04, 0.0, 0.0));
        let proposal = c + Vector3::new(0.005, 0.0, 0.01);
        let candidates = [beside.pose.translation.vector, proposal];
        let found = t
            .redetect(&candidates, Some(&beside))
            .expect("the cube re-detected");
        let group = crate::symmetry::SymmetryGroup::new(mesh.symmetry());
        let e_r = group
            .angle(&found.pose.rotation, &truth.rotation)
            .to_degrees();
        let e_t = (found.pose.translation.vector - c).norm();
        assert!(
            e_r < 2.0 && e_t < 0.005,
            "re-detected {e_r}° and {e_t} m off"
        );
        // A track on the cube is kept: nothing found beats it by the margin.
        let on = refined(&mut t, c);
        assert!(t.redetect(&[c, proposal], Some(&on)).is_none());
        // Nor is a track replaced where the right eye sees nothing of what the left one found.
        let mut nothing = Observation::distance_only(CALIB.width, CALIB.height);
        let blank = vec![0u8; CALIB.width as usize * CALIB.height as usize];
        nothing
            .set_from_edges(&blank, CALIB.width, CALIB.height)
            .unwrap();
        t.obs_right = nothing;
        assert!(t.redetect(&candidates, Some(&beside)).is_none());
    }

    #[test]
    fn a_re_detection_leaves_a_look_alike_turn_to_the_challengers() {
        let mesh = crate::model::test_meshes::lblock();
        let truth = crate::rpf::test::true_pose();
        let c = truth.translation.vector;
        let (mut t, _) = flipped_l_block(&truth);
        t.obs_right = crate::rpf::test::right_eye_observation(&mesh, &truth);
        let refined = |t: &mut Tracker, centre: Vector3<f64>, rotation| {
            let right = Some(&t.obs_right);
            let r = t.refine_only.step_stereo(&t.obs, right, centre, rotation);
            (t.judged_score(&r, true), r)
        };
        // The track turned half about a principal axis, at the truth's centre.
        let turned = truth.rotation * t.challengers.turns()[0].inverse();
        let (judged, flipped) = refined(&mut t, c, turned);
        assert!((flipped.pose.translation.vector - c).norm() < t.model_radius_m);
        let (true_judged, _) = refined(&mut t, c, truth.rotation);
        assert!(
            true_judged > judged + t.config.challenge_margin_px,
            "judged: truth {true_judged}, turned {judged}"
        );
        // Turned where it is tracked: not re-detected, though the truth scores better.
        assert!(t.redetect(&[c], Some(&flipped)).is_none());
        // The same turn tracked 10 cm away, beyond the model's radius: re-detected.
        let away = RpfResult {
            pose: Isometry3::from_parts(
                Translation3::from(c + Vector3::new(0.1, 0.0, 0.0)),
                flipped.pose.rotation,
            ),
            ..flipped
        };
        let found = t.redetect(&[c], Some(&away)).expect("re-detected");
        assert!((found.pose.translation.vector - c).norm() < 0.005);
    }

    /// An L-block tracker whose track is the truth turned by the inverse of its first challenger
    /// (a half turn), observing `observed`: the tracker and the refined flipped pose.
    fn flipped_l_block(observed: &Isometry3<f64>) -> (Tracker, RpfResult) {
        let mesh = crate::model::test_meshes::lblock();
        let truth = crate::rpf::test::true_pose();
        let mut t = Tracker::new(TrackerConfig::default(), CALIB, &mesh).unwrap();
        t.state = TrackState::Tracking;
        t.obs = crate::rpf::test::synthetic_observation(&mesh, observed);
        let flipped = truth.rotation * t.challengers.turns()[0].inverse();
        let r = t
            .refine_only
            .step_stereo(&t.obs, None, truth.translation.vector, flipped);
        assert!(r.valid);
        (t, r)
    }

    #[test]
    fn a_challenger_turns_a_near_symmetric_track_only_when_it_wins_twice_in_a_row() {
        let truth = crate::rpf::test::true_pose();
        let (mut t, mut r) = flipped_l_block(&truth);
        let stuck = r.pose.rotation.angle_to(&truth.rotation).to_degrees();
        assert!(stuck > 150.0, "{stuck}°");
        // The first win only marks the turn; the second, on the next challenged step, turns.
        assert_eq!(t.challenge(&mut r, false), None);
        assert_eq!(t.pending_turn, Some(t.challengers.turns()[0]));
        assert!(r.pose.rotation.angle_to(&truth.rotation).to_degrees() > 150.0);
        let turned = t.challenge(&mut r, false);
        assert!(turned.is_some() && t.pending_turn.is_none());
        // The turn lands in the truth's basin (measured 16°: the challenger's refinement reaches
        // 6 px, see `DEFAULT_REFINE_TRUNCATION_PX`), and the next step's refinement on it.
        let e = r.pose.rotation.angle_to(&truth.rotation).to_degrees();
        assert!(e < 30.0, "{e}°");
        let next =
            t.refine_only
                .step_stereo(&t.obs, None, r.pose.translation.vector, r.pose.rotation);
        let e = next.pose.rotation.angle_to(&truth.rotation).to_degrees();
        assert!(e < 2.0, "{e}°");

        // A win the next window does not repeat turns nothing: here the observation changes to
        // the flipped pose itself, which its turn no longer beats.
        let (mut t, mut r) = flipped_l_block(&truth);
        assert_eq!(t.challenge(&mut r, false), None);
        assert!(t.pending_turn.is_some());
        let at = r.pose;
        t.obs = crate::rpf::test::synthetic_observation(t.rpf.mesh(), &at);
        let mut r = t
            .refine_only
            .step_stereo(&t.obs, None, at.translation.vector, at.rotation);
        let before = r.pose;
        assert_eq!(t.challenge(&mut r, false), None);
        assert!(t.pending_turn.is_none());
        assert_eq!(r.pose, before);
    }

    #[test]
    fn a_noisy_sensor_holds_a_sparse_window_that_a_quiet_one_refines() {
        let mesh = Mesh::cube(0.057);
        let truth = crate::rpf::test::true_pose();
        let w = CALIB.width as usize;
        // 200 pixels of the object's outline, fewer than MIN_EVENT_PIXELS, and 250 lone pixels
        // in the top rows, far from it (every 6th pixel of every 6th row).
        let outline = edge_pixels(&mesh, &truth).into_iter().take(200);
        let noise = (0..250).map(|k| (2 + 6 * (k / 50)) * w + 3 + 6 * (k % 50));
        // Fired at 1.2 ms: the step at 2 ms lights them at its second look-back (1 ms), a sparse
        // window.
        let events = events_at(outline.chain(noise), 1200);
        let input = StepInput {
            t_us: 2000,
            events_left: &events,
            events_right: &[],
            frames: None,
        };
        let run = |noise_hz: f64| {
            let mut t = Tracker::new(TrackerConfig::default(), CALIB, &mesh).unwrap();
            t.state = TrackState::Tracking;
            t.pose = truth;
            t.event_noise_hz = noise_hz;
            let out = t.step(&input, &mut posestreamer_hal::ManualClock::new(0, 1));
            (out.rpf.is_some(), t.event_noise_hz())
        };
        // A quiet sensor so far: the 250 lone pixels raise its estimate (to about 0.1 × 3 Hz,
        // the mean's weight times this window's rate) but not past the limit; 450 lit pixels are
        // enough to refine on.
        let (refined, hz) = run(0.0);
        assert!(refined);
        assert!((0.2..EVENT_NOISE_HIGH_HZ).contains(&hz), "{hz} Hz");
        // A noisy one: only the 200 pixels with a lit neighbour count, too few; the pose is held.
        let (refined, hz) = run(1.0);
        assert!(!refined);
        assert!(hz > EVENT_NOISE_HIGH_HZ, "{hz} Hz");
    }

    #[test]
    fn another_moving_thing_does_not_make_a_window_of_the_object() {
        let mesh = Mesh::cube(0.057);
        let truth = crate::rpf::test::true_pose();
        let w = CALIB.width as usize;
        let outline = edge_pixels(&mesh, &truth);
        // A bar passing far from the object: a solid 10 × 60 px block (no isolated pixels) at the
        // image's left edge, rows 100–159.
        let bar = || (0..600).map(|k| (100 + k / 10) * w + k % 10);
        let run = |object_pixels: usize| {
            let events = events_at(
                outline.iter().copied().take(object_pixels).chain(bar()),
                1500,
            );
            let input = StepInput {
                t_us: 2000,
                events_left: &events,
                events_right: &[],
                frames: None,
            };
            let mut t = Tracker::new(TrackerConfig::default(), CALIB, &mesh).unwrap();
            t.state = TrackState::Tracking;
            t.pose = truth;
            let out = t.step(&input, &mut posestreamer_hal::ManualClock::new(0, 1));
            assert!(out.sample.flags.contains(PoseFlags::TRACKING));
            out.rpf.is_some()
        };
        // 650 lit pixels, over MIN_EVENT_PIXELS, but only 50 of them the object's: held.
        assert!(!run(50));
        // The object's whole outline with the same bar: refined.
        assert!(outline.len() > 200, "{} outline pixels", outline.len());
        assert!(run(outline.len()));
    }

    #[test]
    fn a_loss_says_why() {
        let at = |z: f64| Isometry3::translation(0.0, 0.0, z);
        // A jump over the limit in one step.
        let mut t = tracking_at(at(0.45));
        let far = 0.45 + 1.5 * t.config.lost_max_jump_m;
        let lost = t.update_track(&refined_at(at(far)), true, None);
        assert_eq!(t.state, TrackState::Searching);
        assert_eq!(lost, Some(LossReason::Jump));
        // Through the camera in steps under the jump limit.
        let mut t = tracking_at(at(0.03));
        let lost = t.update_track(&refined_at(at(0.01)), true, None);
        assert_eq!(lost, Some(LossReason::Implausible));
        // Unexplained steps: the loss comes on the last of them, not before.
        let mut t = tracking_at(at(0.45));
        let unexplained = RpfResult {
            valid: false,
            ..refined_at(at(0.45))
        };
        for _ in 1..LOST_AFTER_STEPS {
            let lost = t.update_track(&unexplained, true, None);
            assert_eq!((t.state, lost), (TrackState::Tracking, None));
        }
        let lost = t.update_track(&unexplained, true, None);
        assert_eq!(lost, Some(LossReason::Unexplained));
        let e = t.track_stats();
        assert_eq!((e.losses(), e.lost_unexplained), (1, 1));
        assert!(e
            .to_string()
            .starts_with("losses: 1 (jump 0, unexplained 1, implausible 0)"));
    }

    #[test]
    fn track_stats_add_field_by_field_and_saturate() {
        let one = TrackStats {
            lost_jump: 1,
            lost_unexplained: 2,
            lost_implausible: 3,
            init_candidates: 4,
            init_rejected_fit: 5,
            init_rejected_right_eye: 6,
            redetections: 7,
            colour_searches: 8,
            colour_turns: 9,
        };
        let two: TrackStats = [one, one].into_iter().sum();
        assert_eq!(
            two,
            TrackStats {
                lost_jump: 2,
                lost_unexplained: 4,
                lost_implausible: 6,
                init_candidates: 8,
                init_rejected_fit: 10,
                init_rejected_right_eye: 12,
                redetections: 14,
                colour_searches: 16,
                colour_turns: 18,
            }
        );
        assert_eq!(two.losses(), 12);
        let full = TrackStats {
            init_candidates: u32::MAX,
            ..one
        };
        assert_eq!((full + one).init_candidates, u32::MAX);
        assert_eq!(
            core::iter::empty::<TrackStats>().sum::<TrackStats>(),
            TrackStats::default()
        );
    }

    #[test]
    fn a_pose_through_the_camera_loses_the_track() {
        let at = |z: f64| Isometry3::translation(0.0, 0.0, z);
        // Small steps, each under the jump limit: towards the camera, then through it.
        assert!(tracks_after(at(0.30), at(0.27)));
        assert!(!tracks_after(at(0.05), at(0.02)));
        assert!(!tracks_after(at(0.01), at(-0.02)));
    }
}
