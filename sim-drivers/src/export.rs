//! Writes a simulated sequence to a sequence directory (`DESIGN.md` §4.1), streaming.

use std::path::Path;

use posestreamer_drivers::seq::{SeqError, SequenceInfo, SequenceWriter, Side};
use posestreamer_drivers::tum::TumPose;
use posestreamer_hal::{Event, EventSource, StereoFrameSource};

use crate::rig::{to_sample, SimRig};
use crate::speed::SpeedBinCounts;
use crate::{EyeStats, SimError};

/// Simulated time read per round of the export loop, µs.
pub const EXPORT_CHUNK_US: u64 = 5_000;

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Writing the directory failed.
    #[error(transparent)]
    Seq(#[from] SeqError),
}

/// What an export wrote.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ExportSummary {
    /// Stereo frame pairs.
    pub frames: u64,
    /// Events of the left and right camera.
    pub events: [u64; 2],
    /// Ground-truth poses.
    pub truth_poses: u64,
    /// Speed bins over the frame instants.
    pub bins: SpeedBinCounts,
    /// Render timeline counters of the left and right eye.
    pub eye_stats: [EyeStats; 2],
}

/// Writes everything `rig` produces to `dir`; `progress(t_us, duration_us)` is called per chunk.
pub fn write_sequence(
    rig: SimRig,
    dir: &Path,
    name: &str,
    mut progress: impl FnMut(u64, u64),
) -> Result<ExportSummary, ExportError> {
    let cfg = rig.config().clone();
    let info = SequenceInfo {
        name: name.to_string(),
        scene: cfg.scene.name().to_string(),
        seed: cfg.seed,
        model: posestreamer_drivers::seq::names::MODEL.to_string(),
        symmetry: if cfg.object.is_none() { "cube" } else { "none" }.to_string(),
        diameter_m: rig.scene().diameter_m(),
        seconds: cfg.seconds,
        exposure_us: cfg.rgb.exposure_us,
        generator: format!("posestreamer-sim {}", env!("CARGO_PKG_VERSION")),
    };
    let mut w = SequenceWriter::create(dir, &info, &rig.calib(), rig.model())?;
    let mut summary = ExportSummary {
        bins: rig.speed_bin_counts(),
        ..ExportSummary::default()
    };
    let (mut frames, mut left, mut right, truth) = rig.split();
    for t in truth.truth_times() {
        let s = to_sample(t, &truth.recorded_pose_at(t));
        w.write_truth(&TumPose {
            t_us: t,
            position_m: s.position_m,
            orientation_wxyz: s.orientation_wxyz,
        })?;
        summary.truth_poses += 1;
    }
    let duration = truth.duration_us();
    let len = frames.frame_len();
    let (mut lbuf, mut rbuf) = (vec![0u8; len], vec![0u8; len]);
    let mut events = vec![Event::default(); 16_384];
    let mut until = 0u64;
    loop {
        until = if until > duration {
            u64::MAX
        } else {
            until + EXPORT_CHUNK_US
        };
        for (i, (src, side)) in [(&mut left, Side::Left), (&mut right, Side::Right)]
            .into_iter()
            .enumerate()
        {
            loop {
                let n = src.read(&mut events, until)?;
                w.write_events(side, &events[..n])?;
                summary.events[i] += n as u64;
                if n < events.len() {
                    break;
                }
            }
        }
        while frames.peek_t_us()?.is_some_and(|t| t < until) {
            if let Some(meta) = frames.capture(&mut lbuf, &mut rbuf)? {
                w.write_frame(&meta, &lbuf, &rbuf)?;
                summary.frames += 1;
            }
        }
        progress(until.min(duration), duration);
        if until == u64::MAX
            || (left.is_finished() && right.is_finished() && frames.peek_t_us()?.is_none())
        {
            break;
        }
    }
    summary.eye_stats = [left.stats(), right.stats()];
    w.finish()?;
    Ok(summary)
}
