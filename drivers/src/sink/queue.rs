//! The queued sink: the tracker's side transforms, rate-limits and enqueues (never blocks); a
//! sender thread encodes and writes to the link.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use posestreamer_hal::{PoseFlags, PoseSample, PoseSink};

use super::link::{Framing, Link};
use super::rate::RateLimiter;
use super::{Encoding, PoseMessage, SinkError, SinkStats, Submit};
use crate::frame::CameraToWorld;
use crate::wire::mav::{self, MessageKind};
use crate::wire::native::{self, FrameRepr};

/// Flags that a skipped or dropped pose hands on to the next pose sent, so the receiver still
/// learns that a re-initialisation or an overrun happened.
pub const STICKY_FLAGS: PoseFlags =
    PoseFlags(PoseFlags::REINITIALISED.0 | PoseFlags::BUDGET_OVERRUN.0);

/// How the tracker side of a [`QueuedSink`] behaves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QueueConfig {
    /// Poses waiting for the link before new ones are dropped (at least 1).
    pub queue_len: usize,
    /// Most poses sent per second of sensor time (0 or non-finite = no limit), Hz.
    pub rate_hz: f64,
    /// Camera → output-frame transform applied to every pose.
    pub camera_to_world: CameraToWorld,
}

/// A pose on its way to the sender thread (already in the output frame).
#[derive(Clone, Copy, Debug)]
struct Queued {
    pose: PoseSample,
    latency_us: u32,
    sequence: u32,
    reset_counter: u8,
    enqueued: Instant,
}

#[derive(Debug, Default)]
struct Counters {
    sent: AtomicU64,
    dropped: AtomicU64,
    rate_limited: AtomicU64,
    errors: AtomicU64,
    reconnects: AtomicU64,
    bytes: AtomicU64,
    messages: AtomicU64,
    withheld: AtomicU64,
}

impl Counters {
    fn add(c: &AtomicU64, n: u64) {
        c.fetch_add(n, Ordering::Relaxed);
    }

    fn snapshot(&self) -> SinkStats {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        SinkStats {
            sent: g(&self.sent),
            dropped: g(&self.dropped),
            rate_limited: g(&self.rate_limited),
            errors: g(&self.errors),
            reconnects: g(&self.reconnects),
            bytes_sent: g(&self.bytes),
            messages_sent: g(&self.messages),
            withheld_lost: g(&self.withheld),
        }
    }
}

/// A pose sink whose `send` only copies the pose into a bounded queue; a thread of its own writes
/// the queue to the [`Link`]. A full queue drops the new pose and counts it (`dropped`); the
/// native sequence number still advances, so the receiver sees the gap.
///
/// Sequence numbers: the native frame's `sequence` (u32, wraps) counts poses that passed the rate
/// limit; MAVLink's packet sequence (u8, wraps) counts packets written. `reset_counter` (u8,
/// wraps) counts poses flagged re-initialised, including skipped ones.
#[derive(Debug)]
pub struct QueuedSink {
    tx: Option<SyncSender<Queued>>,
    counters: Arc<Counters>,
    last_error: Arc<Mutex<Option<String>>>,
    done: Receiver<()>,
    thread: Option<thread::JoinHandle<()>>,
    limiter: RateLimiter,
    camera_to_world: CameraToWorld,
    sequence: u32,
    reset_counter: u8,
    pending_flags: PoseFlags,
}

impl QueuedSink {
    /// Starts the sender thread on `link`.
    pub fn spawn<L: Link>(
        link: L,
        encoding: Encoding,
        config: QueueConfig,
    ) -> Result<Self, SinkError> {
        let (tx, rx) = mpsc::sync_channel::<Queued>(config.queue_len.max(1));
        let (done_tx, done) = mpsc::channel();
        let counters = Arc::new(Counters::default());
        let last_error = Arc::new(Mutex::new(None));
        let sender = Sender {
            link,
            encoding,
            mav: match encoding {
                Encoding::Mavlink(o) => Some(mav::Encoder::new(o)),
                Encoding::Native => None,
            },
            counters: Arc::clone(&counters),
            last_error: Arc::clone(&last_error),
        };
        let thread = thread::Builder::new()
            .name("pose-sink".into())
            .spawn(move || {
                sender.run(&rx);
                let _ = done_tx.send(());
            })
            .map_err(|source| SinkError::Io {
                what: "starting the pose sender thread".into(),
                source,
            })?;
        Ok(Self {
            tx: Some(tx),
            counters,
            last_error,
            done,
            thread: Some(thread),
            limiter: RateLimiter::new(config.rate_hz),
            camera_to_world: config.camera_to_world,
            sequence: 0,
            reset_counter: 0,
            pending_flags: PoseFlags::empty(),
        })
    }

    /// Hands one pose to the sink: transform, rate limit, enqueue. Never blocks; a full queue
    /// drops the pose (counted). Errs only when the sender thread has stopped.
    pub fn submit(&mut self, msg: &PoseMessage) -> Result<Submit, SinkError> {
        if msg.sample.flags.contains(PoseFlags::REINITIALISED) {
            self.reset_counter = self.reset_counter.wrapping_add(1);
        }
        self.pending_flags
            .insert(PoseFlags(msg.sample.flags.0 & STICKY_FLAGS.0));
        if !self.limiter.admit(msg.sample.t_us) {
            Counters::add(&self.counters.rate_limited, 1);
            return Ok(Submit::RateLimited);
        }
        let Some(tx) = self.tx.as_ref() else {
            return Err(SinkError::Closed);
        };
        let mut pose = self.camera_to_world.apply(&msg.sample);
        pose.flags.insert(self.pending_flags);
        let item = Queued {
            pose,
            latency_us: msg.latency_us,
            sequence: self.sequence,
            reset_counter: self.reset_counter,
            enqueued: Instant::now(),
        };
        self.sequence = self.sequence.wrapping_add(1);
        match tx.try_send(item) {
            Ok(()) => {
                self.pending_flags = PoseFlags::empty();
                Ok(Submit::Queued)
            }
            Err(TrySendError::Full(_)) => {
                Counters::add(&self.counters.dropped, 1);
                Ok(Submit::Dropped)
            }
            Err(TrySendError::Disconnected(_)) => Err(SinkError::Closed),
        }
    }

    /// [`Self::submit`] of a pose with its latency (newest input used → now, µs).
    pub fn send_with_latency(
        &mut self,
        pose: &PoseSample,
        latency_us: u32,
    ) -> Result<Submit, SinkError> {
        self.submit(&PoseMessage {
            sample: *pose,
            latency_us,
        })
    }

    /// Sets the native sequence number the next pose that passes the rate limit gets (it starts
    /// at 0 and wraps at 2³²).
    pub fn set_next_sequence(&mut self, sequence: u32) {
        self.sequence = sequence;
    }

    /// The counters now.
    pub fn stats(&self) -> SinkStats {
        self.counters.snapshot()
    }

    /// The last link error the sender saw, for status lines.
    pub fn last_error(&self) -> Option<String> {
        self.last_error.lock().ok().and_then(|g| g.clone())
    }

    /// Stops taking poses, lets the sender write what is queued for up to `timeout`, and returns
    /// the final counters (poses still queued after the timeout are abandoned, not counted).
    pub fn close(mut self, timeout: Duration) -> SinkStats {
        self.tx = None;
        if self.done.recv_timeout(timeout).is_ok() {
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
        self.counters.snapshot()
    }
}

impl Drop for QueuedSink {
    fn drop(&mut self) {
        // Closing the channel ends the sender thread once it has written the queue; never wait
        // here (the link may be stuck).
        self.tx = None;
    }
}

impl posestreamer_hal::ErrorType for QueuedSink {
    type Error = SinkError;
}

impl PoseSink for QueuedSink {
    /// Submits with latency 0; drops and rate-limit skips are counted, not errors.
    fn send(&mut self, pose: &PoseSample) -> Result<(), SinkError> {
        self.send_with_latency(pose, 0).map(|_| ())
    }
}

/// The sender thread's state.
struct Sender<L> {
    link: L,
    encoding: Encoding,
    mav: Option<mav::Encoder>,
    counters: Arc<Counters>,
    last_error: Arc<Mutex<Option<String>>>,
}

impl<L: Link> Sender<L> {
    fn run(mut self, rx: &Receiver<Queued>) {
        while let Ok(item) = rx.recv() {
            match self.write(&item) {
                Ok((0, _)) => Counters::add(&self.counters.withheld, 1),
                Ok((messages, bytes)) => {
                    Counters::add(&self.counters.sent, 1);
                    Counters::add(&self.counters.messages, messages);
                    Counters::add(&self.counters.bytes, bytes);
                }
                Err(e) => {
                    Counters::add(&self.counters.errors, 1);
                    if let Ok(mut g) = self.last_error.lock() {
                        *g = Some(e.to_string());
                    }
                }
            }
            Counters::add(&self.counters.reconnects, self.link.take_reconnects());
        }
    }

    /// Writes one pose; returns (messages, bytes).
    fn write(&mut self, item: &Queued) -> std::io::Result<(u64, u64)> {
        let queued_us = u32::try_from(item.enqueued.elapsed().as_micros()).unwrap_or(u32::MAX);
        match self.encoding {
            Encoding::Native => {
                let p = &item.pose;
                let repr = FrameRepr {
                    flags: p.flags,
                    sequence: item.sequence,
                    t_us: p.t_us,
                    position_m: p.position_m.map(|v| v as f32),
                    orientation_wxyz: p.orientation_wxyz.map(|v| v as f32),
                    confidence: p.confidence,
                    latency_us: item.latency_us.saturating_add(queued_us),
                };
                let mut buf = [0u8; native::SERIAL_FRAME_MAX_LEN];
                let n = match self.link.framing() {
                    Framing::Datagram => {
                        buf[..native::FRAME_LEN].copy_from_slice(&repr.to_bytes());
                        native::FRAME_LEN
                    }
                    Framing::Stream => native::encode_serial(&repr, &mut buf)
                        .map_err(|e| std::io::Error::other(e.to_string()))?,
                };
                self.link.send(&buf[..n])?;
                Ok((1, n as u64))
            }
            Encoding::Mavlink(options) => {
                let Some(enc) = self.mav.as_mut() else {
                    return Err(std::io::Error::other("MAVLink encoder missing"));
                };
                let (mut messages, mut bytes) = (0, 0);
                let kinds: [Option<MessageKind>; 3] = {
                    let mut k = options.messages.kinds();
                    [k.next(), k.next(), k.next()]
                };
                for kind in kinds.into_iter().flatten() {
                    if !enc.sends(kind, &item.pose) {
                        continue;
                    }
                    let raw = enc.encode(kind, &item.pose, item.reset_counter);
                    let b = raw.raw_bytes();
                    self.link.send(b)?;
                    messages += 1;
                    bytes += b.len() as u64;
                }
                Ok((messages, bytes))
            }
        }
    }
}
