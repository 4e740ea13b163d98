//! Feeds the tracker from any hal sources: slices both event streams into fixed windows, attaches the
//! stereo RGB pair whose mid-exposure falls into a window (its end included), and runs one tracker
//! step per window.
//!
//! The buffers are sized once; a window with more events than the buffer holds keeps the first ones and
//! counts the rest as dropped (the tracker subsamples beyond its own cap anyway), so nothing is lost
//! silently.

use posestreamer_drivers::seq::Side;
use posestreamer_hal::{
    Clock, Event, EventSource, FrameMeta, ImageFrame, StereoFrameSource, StereoMeta,
};
use posestreamer_tracker::pipeline::{StepInput, StepOutput, Tracker};

/// Events buffered per window and camera, at least this many.
pub const MIN_WINDOW_BUFFER: usize = 1 << 16;

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The frame source failed.
    #[error("frames: {0}")]
    Frames(String),
    /// An event source failed.
    #[error("{} events: {message}", side.dir())]
    Events {
        /// Which camera's.
        side: Side,
        /// The driver's error.
        message: String,
    },
    /// A frame does not fit the buffers sized from the source's layout.
    #[error("frame of {got} B does not fit the {expected} B layout")]
    FrameLayout {
        /// Bytes the layout needs.
        expected: usize,
        /// Bytes the frame reported.
        got: usize,
    },
}

/// Counters of what the runner fed and dropped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunStats {
    /// Steps run.
    pub steps: u64,
    /// Events fed, both cameras.
    pub events: u64,
    /// Events dropped because a window overflowed the buffer.
    pub events_dropped: u64,
    /// Stereo pairs fed.
    pub frames: u64,
}

/// Slices sources into tracker steps.
pub struct Runner<F, L, R> {
    frames: F,
    left: L,
    right: R,
    window_us: u64,
    t_us: u64,
    end_us: Option<u64>,
    buf_left: Vec<Event>,
    buf_right: Vec<Event>,
    scratch: Vec<Event>,
    img_left: Vec<u8>,
    img_right: Vec<u8>,
    layout: FrameMeta,
    use_frames: bool,
    use_events: bool,
    stats: RunStats,
}

impl<F, L, R> Runner<F, L, R>
where
    F: StereoFrameSource,
    L: EventSource,
    R: EventSource,
{
    /// A runner with windows of `window_us` (µs) starting at `start_us`, buffers for `max_events` events
    /// per window and camera. `use_events` / `use_frames` select the modalities fed (the Baseline uses
    /// frames only; its steps then come one per frame).
    pub fn new(
        frames: F,
        left: L,
        right: R,
        window_us: u64,
        max_events: usize,
        start_us: u64,
    ) -> Self {
        let layout = frames.frame_layout();
        let cap = max_events.max(MIN_WINDOW_BUFFER);
        Self {
            frames,
            left,
            right,
            window_us: window_us.max(1),
            t_us: start_us,
            end_us: None,
            buf_left: vec![Event::default(); cap],
            buf_right: vec![Event::default(); cap],
            scratch: vec![Event::default(); 4096],
            img_left: vec![0; layout.buffer_len()],
            img_right: vec![0; layout.buffer_len()],
            layout,
            use_frames: true,
            use_events: true,
            stats: RunStats::default(),
        }
    }

    /// Chooses the modalities fed to the tracker.
    pub fn with_modalities(mut self, events: bool, frames: bool) -> Self {
        self.use_events = events;
        self.use_frames = frames;
        self
    }

    /// Stops after the window that ends at or after `end_us`.
    pub fn with_end(mut self, end_us: u64) -> Self {
        self.end_us = Some(end_us);
        self
    }

    /// What was fed so far.
    pub const fn stats(&self) -> RunStats {
        self.stats
    }

    /// Sensor time at the end of the last window, µs.
    pub const fn now_us(&self) -> u64 {
        self.t_us
    }

    /// Reads the next window and runs one tracker step on it; `Ok(None)` at the end of the data.
    pub fn step<C: Clock>(
        &mut self,
        tracker: &mut Tracker,
        clock: &mut C,
    ) -> Result<Option<StepOutput>, RunError> {
        if self.end_us.is_some_and(|e| self.t_us >= e) {
            return Ok(None);
        }
        let frames_left = self
            .frames
            .peek_t_us()
            .map_err(|e| RunError::Frames(e.to_string()))?;
        let events_done = self.left.is_finished() && self.right.is_finished();
        if !self.use_events {
            // Frames only: one step per frame, the window ending at the frame's time.
            let Some(t_frame) = frames_left else {
                return Ok(None);
            };
            self.t_us = self.t_us.max(t_frame + 1);
        } else {
            if events_done && frames_left.is_none() {
                return Ok(None);
            }
            self.t_us += self.window_us;
        }
        let until = self.t_us;
        let (mut nl, mut nr) = (0, 0);
        if self.use_events {
            let (kept, dl) =
                read_window(&mut self.left, &mut self.buf_left, &mut self.scratch, until).map_err(
                    |message| RunError::Events {
                        side: Side::Left,
                        message,
                    },
                )?;
            nl = kept;
            let (kept, dr) = read_window(
                &mut self.right,
                &mut self.buf_right,
                &mut self.scratch,
                until,
            )
            .map_err(|message| RunError::Events {
                side: Side::Right,
                message,
            })?;
            nr = kept;
            self.stats.events += (nl + nr) as u64;
            self.stats.events_dropped += dl + dr;
        }

        let mut meta: Option<StereoMeta> = None;
        // Every pair whose mid-exposure lies at or before the window's end is due (the step's pose
        // is stamped with that end, so a pair exposed then belongs to it: the first pair, at 4 ms,
        // once waited for the 6 ms step and its instant went unscored); when several are (a slow
        // event stream), the newest wins and the older ones are skipped.
        while let Some(t) = self
            .frames
            .peek_t_us()
            .map_err(|e| RunError::Frames(e.to_string()))?
        {
            if t > until {
                break;
            }
            meta = self
                .frames
                .capture(&mut self.img_left, &mut self.img_right)
                .map_err(|e| RunError::Frames(e.to_string()))?;
            if meta.is_none() {
                break;
            }
        }
        let frames = match (&meta, self.use_frames) {
            (Some(m), true) => {
                self.stats.frames += 1;
                let l =
                    ImageFrame::new(m.left, &self.img_left).map_err(|_| RunError::FrameLayout {
                        expected: self.layout.buffer_len(),
                        got: m.left.buffer_len(),
                    })?;
                let r = ImageFrame::new(m.right, &self.img_right).map_err(|_| {
                    RunError::FrameLayout {
                        expected: self.layout.buffer_len(),
                        got: m.right.buffer_len(),
                    }
                })?;
                Some((l, r))
            }
            _ => None,
        };
        let input = StepInput {
            t_us: until,
            events_left: &self.buf_left[..nl],
            events_right: &self.buf_right[..nr],
            frames,
        };
        let out = tracker.step(&input, clock);
        self.stats.steps += 1;
        Ok(Some(out))
    }
}

/// Reads every event before `until` into `buf`; events beyond its capacity are read into `scratch`
/// and counted as dropped. Returns (kept, dropped).
fn read_window<S: EventSource>(
    src: &mut S,
    buf: &mut [Event],
    scratch: &mut [Event],
    until: u64,
) -> Result<(usize, u64), String> {
    let mut n = 0;
    loop {
        let got = src.read(&mut buf[n..], until).map_err(|e| e.to_string())?;
        n += got;
        if n < buf.len() {
            return Ok((n, 0));
        }
        if got == 0 {
            break;
        }
    }
    let mut dropped = 0u64;
    loop {
        let got = src.read(scratch, until).map_err(|e| e.to_string())?;
        dropped += got as u64;
        if got < scratch.len() {
            return Ok((n, dropped));
        }
    }
}
