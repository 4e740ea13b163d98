//! The simulated benchmark: generates the MoCapCube6D-style sequences once, runs tracker
//! configurations on them, scores every run with [`crate::metrics`] and keeps the timings.
//!
//! Only this module (and `eval`) touches the truth: the tracker is fed the recorded sensor data, the
//! calibration and the model, nothing else.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use posestreamer_drivers::mesh::MeshData;
use posestreamer_hal::{PoseFlags, PoseSample, StereoCalib};
use posestreamer_sim::{SceneKind, SimConfig, SimRig};
use posestreamer_tracker::budget::{Stage, STAGE_COUNT};
use posestreamer_tracker::pipeline::{TrackStats, Tracker, TrackerConfig};
use posestreamer_tracker::symmetry::Symmetry;

use crate::metrics::{score_at_frames, EvalInput, EvalReport, Model, TimedPose};
use crate::recording::Recording;
use crate::runner::Runner;
use crate::setup::{build_tracker, truth_poses, StdClock};

/// One benchmark sequence: sensor data in memory plus what scoring needs.
pub struct BenchSequence {
    /// Display name (`a`, `b`, `c`, or `<scene>/<object>`).
    pub name: String,
    /// The recorded sensor data (all the tracker gets, with `calib` and `mesh`).
    pub recording: Recording,
    /// Calibration.
    pub calib: StereoCalib,
    /// The object mesh (metres).
    pub mesh: MeshData,
    /// The object's symmetry.
    pub symmetry: Symmetry,
    /// Ground truth on the simulator's grid (scoring only).
    pub truth: Vec<TimedPose>,
    /// RGB frame times, µs (the scoring instants).
    pub frame_times: Vec<u64>,
    /// Speed-bin counts of the truth, as the simulator computed them.
    pub bin_counts: [u64; 4],
    /// Seconds spent generating.
    pub generation_s: f64,
}

/// Why a benchmark step failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The simulator refused its configuration or failed.
    #[error("simulator: {0}")]
    Sim(String),
    /// The tracker could not be built (model or configuration).
    #[error("tracker: {0}")]
    Tracker(String),
    /// Feeding the tracker failed.
    #[error(transparent)]
    Run(#[from] crate::runner::RunError),
    /// Recording the simulated streams failed.
    #[error(transparent)]
    Record(#[from] crate::recording::RecordError),
    /// Scoring failed.
    #[error("metrics: {0}")]
    Metrics(String),
}

/// Generates a sequence of `scene` seen by cameras `calib` (optionally with another object than
/// the cube).
pub fn generate(
    name: &str,
    scene: SceneKind,
    seed: u64,
    seconds: f64,
    calib: StereoCalib,
    object: Option<(MeshData, Symmetry)>,
    progress: impl FnMut(u64),
) -> Result<BenchSequence, BenchError> {
    let t0 = std::time::Instant::now();
    let mut cfg = SimConfig::new(scene, seed)
        .with_seconds(seconds)
        .with_calib(calib);
    let symmetry = match object {
        Some((mesh, sym)) => {
            cfg = cfg.with_object(mesh);
            sym
        }
        None => Symmetry::Cube,
    };
    let rig = SimRig::new(cfg).map_err(|e| BenchError::Sim(e.to_string()))?;
    let calib = rig.calib();
    let mesh = rig.model().clone();
    let (frames, left, right, truth) = rig.split();
    let counts = truth.speed_bin_counts();
    let recording = Recording::record(frames, left, right, progress)?;
    let truth_poses = truth_poses(&truth);
    Ok(BenchSequence {
        name: name.to_string(),
        frame_times: recording.frame_times(),
        recording,
        calib,
        mesh,
        symmetry,
        truth: truth_poses,
        bin_counts: [counts.regular, counts.medium, counts.faster, counts.extreme],
        generation_s: t0.elapsed().as_secs_f64(),
    })
}

/// The outcome of one tracker configuration on one sequence.
pub struct RunResult {
    /// Scores at the RGB frame times.
    pub report: EvalReport,
    /// Every emitted estimate (lost ones excluded).
    pub estimates: Vec<TimedPose>,
    /// Steps run.
    pub steps: u64,
    /// Wall time inside `Tracker::step`, seconds (one core).
    pub track_s: f64,
    /// Per-step stage durations, µs.
    pub stage_us: Vec<[u32; STAGE_COUNT]>,
    /// Per-step total durations of tracking steps (flagged tracking: initialisation and lost /
    /// searching steps excluded), µs.
    pub step_us: Vec<u32>,
    /// Per tracking step (as `step_us`): whether it was fed an RGB pair, the steps that carry the
    /// frame work (pyramids, frame edges) on top of the event window's.
    pub step_had_pair: Vec<bool>,
    /// Durations of the initialisation steps, µs.
    pub init_us: Vec<u32>,
    /// Durations of the lost (searching) steps that did not initialise, µs.
    pub lost_us: Vec<u32>,
    /// Total duration of every step, in step order, µs.
    pub all_us: Vec<u32>,
    /// Re-initialisations after the first.
    pub reinits: u32,
    /// The tracker's losses by reason and its initialisation's candidates ([`TrackStats`]).
    pub track_stats: TrackStats,
    /// Steps with any budget overrun.
    pub overruns: u64,
    /// The core's memory: the heap the tracker holds after construction plus the tracker itself,
    /// bytes; `None` without the counting allocator ([`crate::heap`]).
    pub core_bytes: Option<u64>,
    /// Heap allocations inside the tracker's steps (the runner's reads included), summed over
    /// [`run_timed`]'s runs; `None` without the counting allocator.
    pub step_allocations: Option<u64>,
}

impl RunResult {
    /// Tracker steps per second of tracker time.
    pub fn steps_per_s(&self) -> f64 {
        if self.track_s > 0.0 {
            self.steps as f64 / self.track_s
        } else {
            0.0
        }
    }
}

/// The pose of a sample as an isometry.
pub fn sample_pose(s: &PoseSample) -> Isometry3<f64> {
    let [w, x, y, z] = s.orientation_wxyz;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Isometry3::from_parts(
        Translation3::new(s.position_m[0], s.position_m[1], s.position_m[2]),
        q,
    )
}

/// `config`'s tracker of `seq`'s object with cameras `calib`, and its core: the heap it holds
/// after construction plus the tracker itself, bytes (`None` without the counting allocator,
/// [`crate::heap`]).
pub fn build_measured(
    seq: &BenchSequence,
    config: TrackerConfig,
    calib: StereoCalib,
) -> Result<(Tracker, Option<u64>), BenchError> {
    let (tracker, heap) =
        crate::heap::measure(|| build_tracker(config, calib, &seq.mesh, seq.symmetry));
    let tracker = tracker.map_err(|e| BenchError::Tracker(e.to_string()))?;
    // What construction still holds is the tracker's (the mesh it builds from is freed again).
    let core_bytes =
        heap.map(|h| h.net_bytes.max(0) as u64 + std::mem::size_of_val(&tracker) as u64);
    Ok((tracker, core_bytes))
}

/// Runs `config` on `seq` and scores it.
pub fn run(seq: &BenchSequence, config: TrackerConfig) -> Result<RunResult, BenchError> {
    let (mut tracker, core_bytes) = build_measured(seq, config, seq.calib)?;
    let mut step_allocations = core_bytes.map(|_| 0);
    let (frames, left, right) = seq.recording.sources();
    let events = config.modules.events;
    let mut runner = Runner::new(
        frames,
        left,
        right,
        u64::from(WINDOW_US),
        config.m3d.event_window_max_events,
        0,
    )
    .with_modalities(events, true);
    let mut clock = StdClock::new();
    let (mut stage_us, mut step_us, mut init_us, mut lost_us, mut all_us, mut estimates) = (
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
    );
    let mut step_had_pair = Vec::new();
    let mut busy_us = 0u64;
    let mut pairs = 0;
    loop {
        let (out, heap) = crate::heap::measure(|| runner.step(&mut tracker, &mut clock));
        if let (Some(n), Some(h)) = (step_allocations.as_mut(), heap) {
            *n += h.allocations;
        }
        let Some(out) = out? else { break };
        let had_pair = runner.stats().frames > pairs;
        pairs = runner.stats().frames;
        busy_us += u64::from(out.timing.step_us);
        stage_us.push(out.timing.stage_us);
        all_us.push(out.timing.step_us);
        if out.initialised {
            init_us.push(out.timing.step_us);
        } else if out.sample.flags.contains(PoseFlags::LOST) {
            lost_us.push(out.timing.step_us);
        } else {
            step_us.push(out.timing.step_us);
            step_had_pair.push(had_pair);
        }
        if !out.sample.flags.contains(PoseFlags::LOST) {
            estimates.push(TimedPose {
                t_us: out.sample.t_us,
                pose: sample_pose(&out.sample),
            });
        }
    }
    let model = Model::from_mesh(&seq.mesh.positions, &seq.mesh.triangles)
        .map_err(|e| BenchError::Metrics(e.to_string()))?;
    let input = EvalInput {
        model: &model,
        gt: &seq.truth,
        est: &estimates,
        calib: &seq.calib,
        symmetry: seq.symmetry,
    };
    let report = score_at_frames(&input, &seq.frame_times)
        .map_err(|e| BenchError::Metrics(e.to_string()))?;
    Ok(RunResult {
        report,
        estimates,
        steps: tracker.steps(),
        track_s: busy_us as f64 * 1e-6,
        stage_us,
        step_us,
        step_had_pair,
        init_us,
        lost_us,
        all_us,
        reinits: tracker.reinit_count().saturating_sub(1),
        track_stats: *tracker.track_stats(),
        overruns: tracker.overruns().any,
        core_bytes,
        step_allocations,
    })
}

/// Runs `config` on `seq` `runs` times (at least once) and keeps, per step, the shortest of the
/// runs' durations (stages and totals): the tracker is deterministic, so every run does the same work
/// step by step and the minimum strips what other processes on a shared core added. Scores are
/// the first run's (all runs are bit-identical; a run that differs is an error).
pub fn run_timed(
    seq: &BenchSequence,
    config: TrackerConfig,
    runs: u32,
) -> Result<RunResult, BenchError> {
    let mut best = run(seq, config)?;
    for _ in 1..runs {
        let r = run(seq, config)?;
        let same = r.steps == best.steps
            && r.estimates.len() == best.estimates.len()
            && r.estimates
                .iter()
                .zip(&best.estimates)
                .all(|(a, b)| a.t_us == b.t_us && a.pose == b.pose);
        if !same {
            return Err(BenchError::Metrics(format!(
                "{}: repeated runs differ (the tracker must be deterministic)",
                seq.name
            )));
        }
        let min_into = |a: &mut Vec<u32>, b: &[u32]| {
            for (x, y) in a.iter_mut().zip(b) {
                *x = (*x).min(*y);
            }
        };
        for (x, y) in best.stage_us.iter_mut().zip(&r.stage_us) {
            for (a, b) in x.iter_mut().zip(y) {
                *a = (*a).min(*b);
            }
        }
        min_into(&mut best.step_us, &r.step_us);
        min_into(&mut best.init_us, &r.init_us);
        min_into(&mut best.lost_us, &r.lost_us);
        min_into(&mut best.all_us, &r.all_us);
        best.step_allocations = best
            .step_allocations
            .zip(r.step_allocations)
            .map(|(a, b)| a + b);
    }
    best.track_s = best.all_us.iter().map(|&v| f64::from(v)).sum::<f64>() * 1e-6;
    Ok(best)
}

/// Event window of the benchmark runs, µs (the default profile's).
pub const WINDOW_US: u32 = 2000;

/// Names of the stages as printed, in [`Stage::ALL`] order.
pub fn stage_names() -> [&'static str; STAGE_COUNT] {
    Stage::ALL.map(Stage::name)
}
