//! A sink that keeps every pose in memory, for tests and closed-loop runs.

use core::convert::Infallible;

use posestreamer_hal::{ErrorType, PoseSample, PoseSink};

use super::PoseMessage;

/// Records every pose handed to it, in order, with no transform and no rate limit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordingSink {
    /// The poses received (latency 0 when sent through [`PoseSink::send`]).
    pub poses: Vec<PoseMessage>,
    /// Times [`PoseSink::flush`] was called.
    pub flushes: usize,
}

impl RecordingSink {
    /// An empty recording.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a pose with its latency, µs.
    pub fn send_with_latency(&mut self, pose: &PoseSample, latency_us: u32) {
        self.poses.push(PoseMessage {
            sample: *pose,
            latency_us,
        });
    }

    /// The recorded samples.
    pub fn samples(&self) -> impl Iterator<Item = &PoseSample> {
        self.poses.iter().map(|m| &m.sample)
    }
}

impl ErrorType for RecordingSink {
    type Error = Infallible;
}

impl PoseSink for RecordingSink {
    fn send(&mut self, pose: &PoseSample) -> Result<(), Infallible> {
        self.send_with_latency(pose, 0);
        Ok(())
    }

    fn flush(&mut self) -> Result<(), Infallible> {
        self.flushes += 1;
        Ok(())
    }
}
