//! A sequence held in memory: recorded once from any hal sources (the simulated rig), then replayed
//! as often as needed — the benchmark runs many tracker configurations on the same data.

use std::convert::Infallible;

use posestreamer_hal::{ErrorType, Event, EventSource, FrameMeta, StereoFrameSource, StereoMeta};

/// Everything the sensors delivered, in memory.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// Frame geometry and layout.
    pub layout: Option<FrameMeta>,
    /// Stereo pairs: description, left pixels, right pixels.
    pub frames: Vec<(StereoMeta, Vec<u8>, Vec<u8>)>,
    /// Left and right event streams, time ordered.
    pub events: [Vec<Event>; 2],
    /// Event sensor resolution (width, height), pixels.
    pub resolution: (u16, u16),
}

/// Why recording failed: the source's error, as text.
#[derive(Debug, thiserror::Error)]
#[error("recording {what}: {message}")]
pub struct RecordError {
    /// Which stream.
    pub what: &'static str,
    /// The driver's error.
    pub message: String,
}

impl Recording {
    /// Drains the sources into memory; `progress` is called with the sensor time reached, µs.
    pub fn record<F: StereoFrameSource, L: EventSource, R: EventSource>(
        mut frames: F,
        mut left: L,
        mut right: R,
        mut progress: impl FnMut(u64),
    ) -> Result<Self, RecordError> {
        let layout = frames.frame_layout();
        let mut rec = Self {
            layout: Some(layout),
            resolution: left.resolution(),
            ..Self::default()
        };
        let err = |what| {
            move |e: &dyn std::fmt::Display| RecordError {
                what,
                message: e.to_string(),
            }
        };
        let mut buf = vec![Event::default(); 1 << 15];
        let mut t = 0u64;
        loop {
            t += 10_000;
            for (i, src) in [&mut left as &mut dyn EventDrain, &mut right]
                .into_iter()
                .enumerate()
            {
                src.drain(&mut buf, t, &mut rec.events[i])
                    .map_err(|m| RecordError {
                        what: "events",
                        message: m,
                    })?;
            }
            while let Some(ft) = frames.peek_t_us().map_err(|e| err("frames")(&e))? {
                if ft >= t {
                    break;
                }
                let mut l = vec![0u8; layout.buffer_len()];
                let mut r = vec![0u8; layout.buffer_len()];
                match frames
                    .capture(&mut l, &mut r)
                    .map_err(|e| err("frames")(&e))?
                {
                    Some(m) => rec.frames.push((m, l, r)),
                    None => break,
                }
            }
            progress(t);
            let frames_done = frames.peek_t_us().map_err(|e| err("frames")(&e))?.is_none();
            if frames_done && left.is_finished() && right.is_finished() {
                return Ok(rec);
            }
        }
    }

    /// Fresh sources over the recording: frames, left events, right events.
    pub fn sources(&self) -> (RecordedFrames<'_>, RecordedEvents<'_>, RecordedEvents<'_>) {
        (
            RecordedFrames { rec: self, next: 0 },
            RecordedEvents {
                events: &self.events[0],
                next: 0,
                resolution: self.resolution,
            },
            RecordedEvents {
                events: &self.events[1],
                next: 0,
                resolution: self.resolution,
            },
        )
    }

    /// Mid-exposure times of the frames, µs.
    pub fn frame_times(&self) -> Vec<u64> {
        self.frames.iter().map(|(m, _, _)| m.left.t_us).collect()
    }

    /// Time of the last event or frame, µs.
    pub fn end_us(&self) -> u64 {
        let e = self
            .events
            .iter()
            .filter_map(|v| v.last())
            .map(|e| e.t_us)
            .max()
            .unwrap_or(0);
        let f = self.frames.last().map_or(0, |(m, _, _)| m.left.t_us);
        e.max(f)
    }
}

/// Drains one event source up to a time into a vector (object-safe helper for `record`).
trait EventDrain {
    fn drain(&mut self, buf: &mut [Event], until: u64, out: &mut Vec<Event>) -> Result<(), String>;
}

impl<S: EventSource> EventDrain for S {
    fn drain(&mut self, buf: &mut [Event], until: u64, out: &mut Vec<Event>) -> Result<(), String> {
        loop {
            let n = self.read(buf, until).map_err(|e| e.to_string())?;
            out.extend_from_slice(&buf[..n]);
            if n < buf.len() {
                return Ok(());
            }
        }
    }
}

/// Frames of a [`Recording`].
#[derive(Debug)]
pub struct RecordedFrames<'a> {
    rec: &'a Recording,
    next: usize,
}

impl ErrorType for RecordedFrames<'_> {
    type Error = Infallible;
}

impl StereoFrameSource for RecordedFrames<'_> {
    fn frame_layout(&self) -> FrameMeta {
        self.rec.layout.unwrap_or(FrameMeta {
            width: 0,
            height: 0,
            stride: 0,
            format: posestreamer_hal::PixelFormat::Gray8,
            t_us: 0,
            exposure_us: 0,
        })
    }

    fn peek_t_us(&mut self) -> Result<Option<u64>, Infallible> {
        Ok(self.rec.frames.get(self.next).map(|(m, _, _)| m.left.t_us))
    }

    fn capture(
        &mut self,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<Option<StereoMeta>, Infallible> {
        let Some((m, l, r)) = self.rec.frames.get(self.next) else {
            return Ok(None);
        };
        self.next += 1;
        let n = l.len().min(left.len());
        left[..n].copy_from_slice(&l[..n]);
        let n = r.len().min(right.len());
        right[..n].copy_from_slice(&r[..n]);
        Ok(Some(*m))
    }
}

/// One event stream of a [`Recording`].
#[derive(Debug)]
pub struct RecordedEvents<'a> {
    events: &'a [Event],
    next: usize,
    resolution: (u16, u16),
}

impl ErrorType for RecordedEvents<'_> {
    type Error = Infallible;
}

impl EventSource for RecordedEvents<'_> {
    fn resolution(&self) -> (u16, u16) {
        self.resolution
    }

    fn read(&mut self, out: &mut [Event], until_us: u64) -> Result<usize, Infallible> {
        let rest = &self.events[self.next..];
        let avail = rest.partition_point(|e| e.t_us < until_us).min(out.len());
        out[..avail].copy_from_slice(&rest[..avail]);
        self.next += avail;
        Ok(avail)
    }

    fn is_finished(&self) -> bool {
        self.next >= self.events.len()
    }
}
