//! Event windows to event frames: a time surface and the trace whose saturation is the 8-bit image
//! LK tracks.
//!
//! The tracking image is a *leaky* unsigned event count: every window the previous trace is halved
//! ([`TRACE_DECAY_SHIFT`]) and each new event adds the 3×3 binomial kernel `[1 2 1; 2 4 2; 1 2 1]`
//! times [`SPLAT_GAIN`]; the image is the trace saturated at 255. Why this image: LK needs a smooth
//! intensity with gradients that moves with the object. A moving edge fires a band of pixels whose
//! count per pixel depends on its contrast (not its speed), so the splatted count is a blurred edge
//! map that translates with the edge. A single 2 ms window is sparse (a pixel fires 0–2 times), so
//! consecutive windows alone differ by event noise more than by motion; the leak averages about two
//! windows, which makes consecutive images near-translates of each other (brightness constancy) at the
//! price of a known lag, [`TRACE_LAG_WINDOWS`], that M3D compensates with the cluster's velocity.
//! Polarity is dropped because it flips with the edge's direction of contrast, which would split one
//! edge into two of opposite sign. Per window the per-pixel work is one shift and one clamp (both
//! vectorised); the rest is proportional to the events. The time surface (last event time per pixel)
//! is kept for the Ray Pose Filter. The image is made where it is read, in the pyramid's base
//! ([`super::image::Pyramid::build_sparse_saturating`]): a frame holds 6 bytes a pixel.

use super::image::Span;
use crate::time_surface::{TimeSurface, TimeSurfaceBuf};
use alloc::vec;
use alloc::vec::Vec;
use posestreamer_hal::event::Event;

/// Weight of one event at the centre of its 3×3 splat is `4 × SPLAT_GAIN` (grey levels).
pub const SPLAT_GAIN: u16 = 8;
/// The trace is shifted right by this many bits per window (decay ½).
pub const TRACE_DECAY_SHIFT: u32 = 1;
/// Background-activity filter: an event enters the tracking image only when one of its 8 neighbours
/// fired within this many µs before it (edges fire in neighbouring pixels together; sensor noise is
/// isolated). The time surface keeps every event.
pub const SUPPORT_WINDOW_US: u64 = 5000;
/// Mean age of the tracking image's content behind the window's end, in windows: half a window for
/// events spread over the window plus `a / (1 − a)` = 1 for the decay a = ½.
pub const TRACE_LAG_WINDOWS: f32 = 1.5;

/// One camera's event frame for the current window.
#[derive(Clone, Debug)]
pub struct EventFrame {
    width: usize,
    height: usize,
    surface: TimeSurfaceBuf,
    trace: Vec<u16>,
    /// Per row, the columns outside of which `trace` is 0.
    spans: Vec<Span>,
    sites: Vec<u32>,
    /// Pixels this window's events fell on (repeats kept): the pixels later than the earlier
    /// windows on the time surface.
    touched: Vec<u32>,
    /// Some event pixel did not fit in `touched` (only when [`EventFrame::accumulate`] is given a
    /// larger cap than [`EventFrame::new`]): the view has no `recent` list.
    touched_all: bool,
    /// Latest event time of the windows before this one, µs (0 = none): no pixel outside
    /// `touched` holds a later time.
    older_max_t_us: u64,
    /// Latest event time of this window, µs (0 = none).
    max_t_us: u64,
    t_us: u64,
    used: usize,
    dropped: usize,
    isolated: usize,
}

/// A borrowed view of an event frame.
#[derive(Clone, Copy, Debug)]
pub struct EventFrameView<'a> {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Time surface: time of each pixel's latest event, row-major.
    pub time_surface: TimeSurface<'a>,
    /// The leaky splatted event count, row-major; the 8-bit tracking image is it saturated at 255.
    pub trace: &'a [u16],
    /// This window's event pixels (row-major indices, repeats kept); `None` when some did not fit
    /// the list.
    pub recent: Option<&'a [u32]>,
    /// Latest event time of the earlier windows, µs (0 = none): a pixel whose time surface is later
    /// is one of `recent`.
    pub older_max_t_us: u64,
    /// End time of the window, µs.
    pub t_us: u64,
    /// Events accumulated in this window (after the cap).
    pub used: usize,
    /// Events of the window skipped by the cap (or outside the sensor).
    pub dropped: usize,
    /// Events left out of the tracking image by the background-activity filter.
    pub isolated: usize,
}

impl EventFrame {
    /// An empty frame of `width × height` pixels remembering up to `max_events` event sites per
    /// window; allocates once.
    pub fn new(width: usize, height: usize, max_events: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            surface: TimeSurfaceBuf::new(n),
            trace: vec![0; n],
            spans: vec![[0, 0]; height],
            sites: Vec::with_capacity(max_events),
            touched: Vec::with_capacity(max_events.max(1)),
            touched_all: false,
            older_max_t_us: 0,
            max_t_us: 0,
            t_us: 0,
            used: 0,
            dropped: 0,
            isolated: 0,
        }
    }

    /// Replaces the window with `events` ending at `t_us`: at most `max_events` of them are used, chosen
    /// deterministically and evenly spread over the window (event `⌊k·n/max⌋` for k = 0..max). Events
    /// outside the sensor are skipped. The time surface keeps earlier windows' times.
    pub fn accumulate(&mut self, events: &[Event], max_events: usize, t_us: u64) {
        // The trace is 0 outside the row spans: the per-pixel work is done there only.
        self.touched.clear();
        self.touched_all = false;
        self.older_max_t_us = self.older_max_t_us.max(self.max_t_us);
        self.max_t_us = 0;
        let w = self.width;
        for (y, s) in self.spans.iter().enumerate() {
            for v in &mut self.trace[y * w + s[0]..y * w + s[1]] {
                *v >>= TRACE_DECAY_SHIFT;
            }
        }
        self.t_us = t_us;
        // The window's events are no later than its end (a later one saturates its tick).
        self.surface.prepare(t_us);
        let n = events.len();
        let take = n.min(max_events.max(1));
        self.used = 0;
        self.isolated = 0;
        self.sites.clear();
        self.dropped = n - take;
        for k in 0..take {
            let idx = if take == n {
                k
            } else {
                ((k as u64 * n as u64) / take as u64) as usize
            };
            let e = events[idx];
            let (x, y) = (usize::from(e.x), usize::from(e.y));
            if x >= self.width || y >= self.height {
                self.dropped += 1;
                continue;
            }
            self.used += 1;
            let i = y * self.width + x;
            if self.touched.len() < self.touched.capacity() {
                self.touched.push(i as u32);
            } else {
                self.touched_all = true;
            }
            let tick = self.surface.view().tick(e.t_us);
            let supported = self.has_recent_neighbour(x, y, tick);
            self.surface.set(i, tick);
            self.max_t_us = self.max_t_us.max(e.t_us);
            if !supported {
                self.isolated += 1;
                continue;
            }
            if self.sites.len() < self.sites.capacity() {
                self.sites.push(i as u32);
            }
            self.splat(x, y);
        }
        for (y, s) in self.spans.iter_mut().enumerate() {
            let (a, b) = (y * w + s[0], y * w + s[1]);
            // Shrink the span to the trace's non-zero pixels (the decay zeroes some).
            let row = &self.trace[a..b];
            let t = match row.iter().position(|&v| v != 0) {
                Some(lo) => [lo, row.iter().rposition(|&v| v != 0).map_or(lo, |i| i) + 1],
                None => [0, 0],
            };
            *s = if t[0] < t[1] {
                [s[0] + t[0], s[0] + t[1]]
            } else {
                [0, 0]
            };
        }
    }

    /// True when a pixel of the 8-neighbourhood of (x, y) fired in `[t − SUPPORT_WINDOW_US, t]`
    /// (`tick`: t on the time surface).
    fn has_recent_neighbour(&self, x: usize, y: usize, tick: u32) -> bool {
        // `t <= tick && tick - t <= window` in one comparison (a later t wraps to a huge age).
        let recent = |t: u32| t != 0 && u64::from(tick.wrapping_sub(t)) <= SUPPORT_WINDOW_US;
        let ticks = self.surface.view().ticks;
        let w = self.width;
        if x >= 1 && y >= 1 && x + 1 < w && y + 1 < self.height {
            // Interior: the three rows of the 3 × 3 block as slices, no test per neighbour.
            let i = y * w + x;
            let row = |c: usize| &ticks[c - 1..c + 2];
            let (up, mid, down) = (row(i - w), row(i), row(i + w));
            return up.iter().any(|&t| recent(t))
                || recent(mid[0])
                || recent(mid[2])
                || down.iter().any(|&t| recent(t));
        }
        let (x0, x1) = (x.saturating_sub(1), (x + 1).min(w - 1));
        let (y0, y1) = (y.saturating_sub(1), (y + 1).min(self.height - 1));
        for yy in y0..=y1 {
            for xx in x0..=x1 {
                if xx == x && yy == y {
                    continue;
                }
                if recent(ticks[yy * w + xx]) {
                    return true;
                }
            }
        }
        false
    }

    fn splat(&mut self, x: usize, y: usize) {
        const K: [[u16; 3]; 3] = [[1, 2, 1], [2, 4, 2], [1, 2, 1]];
        let w = self.width;
        if x >= 1 && y >= 1 && x + 1 < w && y + 1 < self.height {
            // Interior: the whole kernel, without a bounds test per pixel.
            let rows = self.spans[y - 1..y + 2].iter_mut().zip(&K).zip(y - 1..);
            for ((s, krow), yy) in rows {
                *s = if s[0] < s[1] {
                    [s[0].min(x - 1), s[1].max(x + 2)]
                } else {
                    [x - 1, x + 2]
                };
                if let Some(p) = self.trace[yy * w + x - 1..].first_chunk_mut::<3>() {
                    for (v, &k) in p.iter_mut().zip(krow) {
                        *v = v.saturating_add(k * SPLAT_GAIN);
                    }
                }
            }
            return;
        }
        let (x0, x1) = (x.saturating_sub(1), (x + 2).min(self.width));
        for (dy, krow) in K.iter().enumerate() {
            let yy = y + dy;
            if yy == 0 || yy > self.height {
                continue;
            }
            let s = &mut self.spans[yy - 1];
            *s = if s[0] < s[1] {
                [s[0].min(x0), s[1].max(x1)]
            } else {
                [x0, x1]
            };
            let row = (yy - 1) * self.width;
            let trace = &mut self.trace[row..row + self.width];
            for (dx, k) in krow.iter().enumerate() {
                let xx = x + dx;
                if xx == 0 || xx > self.width {
                    continue;
                }
                let p = &mut trace[xx - 1];
                *p = p.saturating_add(k * SPLAT_GAIN);
            }
        }
    }

    /// The current frame.
    pub fn view(&self) -> EventFrameView<'_> {
        EventFrameView {
            width: self.width,
            height: self.height,
            time_surface: self.surface.view(),
            trace: &self.trace,
            recent: (!self.touched_all).then_some(&self.touched[..]),
            older_max_t_us: self.older_max_t_us,
            t_us: self.t_us,
            used: self.used,
            dropped: self.dropped,
            isolated: self.isolated,
        }
    }

    /// Row-major pixel indices of this window's events (in event order, repeats kept).
    pub fn sites(&self) -> &[u32] {
        &self.sites
    }

    /// The leaky splatted event count, row-major (see the module's doc).
    pub fn trace(&self) -> &[u16] {
        &self.trace
    }

    /// Per row of the trace, the columns outside of which it is 0 (see [`Span`]).
    pub fn spans(&self) -> &[Span] {
        &self.spans
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use posestreamer_hal::event::Polarity;

    fn ev(t: u64, x: u16, y: u16, on: bool) -> Event {
        Event {
            t_us: t,
            x,
            y,
            polarity: if on { Polarity::On } else { Polarity::Off },
        }
    }

    #[test]
    fn time_surface_and_splat() {
        let mut f = EventFrame::new(8, 6, 100);
        f.accumulate(
            &[
                ev(5, 2, 3, true),
                ev(6, 3, 3, true),
                ev(7, 2, 3, false),
                ev(8, 0, 0, false),
                ev(9, 99, 0, true),
            ],
            100,
            10,
        );
        let v = f.view();
        assert_eq!(v.time_surface.time_us(3 * 8 + 2), Some(7));
        assert_eq!(v.time_surface.time_us(0), Some(8));
        // The first event and the lone one at (0, 0) have no recent neighbour: not in the image.
        assert_eq!((v.used, v.dropped, v.isolated), (4, 1, 2));
        assert_eq!(f.sites(), &[27, 26]);
        assert_eq!(v.trace[3 * 8 + 2], 6 * SPLAT_GAIN);
        assert_eq!(v.trace[3 * 8 + 3], 6 * SPLAT_GAIN);
        assert_eq!(v.trace[2 * 8 + 2], 3 * SPLAT_GAIN);
        assert_eq!(v.trace[0], 0);
        // A new window halves the trace and keeps the time surface.
        f.accumulate(&[], 100, 20);
        assert_eq!(f.view().trace[3 * 8 + 2], 3 * SPLAT_GAIN);
        assert_eq!(f.view().time_surface.time_us(3 * 8 + 2), Some(7));
    }

    #[test]
    fn sparse_bookkeeping_matches_the_dense_definition() {
        // From the start of a recording, across a rebase of the time surface, and late in one.
        use crate::time_surface::REBASE_AFTER_US;
        for t0 in [0, REBASE_AFTER_US - 41_000, 5_000_000_000] {
            bookkeeping_from(t0);
        }
    }

    /// Clusters of events that move, pause and vanish over many windows from `t0` µs on, on a
    /// frame whose cap is sometimes exceeded by the caller's: trace and time surface equal a
    /// whole-image recomputation, and the trace is 0 outside its spans.
    fn bookkeeping_from(t0: u64) {
        let (w, h) = (41usize, 23usize);
        let mut f = EventFrame::new(w, h, 60);
        let mut trace = vec![0u16; w * h];
        let mut last = vec![0u64; w * h];
        let mut s = 5u32;
        let mut rnd = |n: u32| {
            s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
            (s >> 8) % n
        };
        let (mut older_max, mut window_max) = (0u64, 0u64);
        for k in 0..40u64 {
            let t_end = t0 + 2000 * (k + 1);
            older_max = older_max.max(window_max);
            window_max = 0;
            let n = if k % 7 == 6 { 0 } else { rnd(90) };
            let (cx, cy) = (rnd(w as u32), rnd(h as u32));
            let events: Vec<Event> = (0..n)
                .map(|i| {
                    let x = (cx + rnd(7)).saturating_sub(3) as u16;
                    let y = (cy + rnd(5)).saturating_sub(2) as u16;
                    ev(t_end - 2000 + u64::from(i) * 20, x, y, rnd(2) == 0)
                })
                .collect();
            let cap = if k % 5 == 4 { 80 } else { 60 };
            f.accumulate(&events, cap, t_end);
            // The definition, over the whole image.
            for v in &mut trace {
                *v >>= TRACE_DECAY_SHIFT;
            }
            let take = events.len().min(cap);
            for j in 0..take {
                let e = events[(j * events.len()) / take];
                let (x, y) = (usize::from(e.x), usize::from(e.y));
                if x >= w || y >= h {
                    continue;
                }
                let mut support = false;
                for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                    for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                        let t = last[yy * w + xx];
                        support |= (xx, yy) != (x, y)
                            && t != 0
                            && t <= e.t_us
                            && e.t_us - t <= SUPPORT_WINDOW_US;
                    }
                }
                last[y * w + x] = e.t_us;
                window_max = window_max.max(e.t_us);
                if support {
                    for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                        for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                            let k = (2 - yy.abs_diff(y)) * (2 - xx.abs_diff(x));
                            let p = &mut trace[yy * w + xx];
                            *p = p.saturating_add(k as u16 * SPLAT_GAIN);
                        }
                    }
                }
            }
            let v = f.view();
            assert_eq!(v.trace, &trace[..], "window {k}");
            let times: Vec<u64> = (0..w * h)
                .map(|i| v.time_surface.time_us(i).unwrap_or(0))
                .collect();
            assert_eq!(times, last, "window {k}");
            // Every pixel later than the earlier windows is listed (while the list holds them).
            assert_eq!(v.older_max_t_us, older_max, "window {k}");
            assert!(take > 60 || v.recent.is_some(), "window {k}");
            if let Some(recent) = v.recent {
                for (i, &t) in last.iter().enumerate() {
                    assert!(t <= older_max || recent.contains(&(i as u32)), "window {k}");
                }
            }
            for (y, sp) in f.spans().iter().enumerate() {
                let row = &trace[y * w..(y + 1) * w];
                assert!(row
                    .iter()
                    .enumerate()
                    .all(|(x, &p)| p == 0 || (sp[0] <= x && x < sp[1])));
            }
        }
        assert!(trace.iter().any(|&v| v > 0));
    }

    #[test]
    fn cap_subsamples_evenly_and_deterministically() {
        let events: Vec<Event> = (0..1000).map(|i| ev(i, (i % 8) as u16, 0, true)).collect();
        let mut f = EventFrame::new(8, 1, 100);
        f.accumulate(&events, 100, 1000);
        let v = f.view();
        assert_eq!((v.used, v.dropped), (100, 900));
        // Indices 0, 10, 20, ... : x = 0, 2, 4, 6 repeating, the last one is event 990.
        let recent = v.recent.unwrap();
        assert_eq!(recent.len(), 100);
        assert_eq!(recent.iter().filter(|&&i| i == 0).count(), 25);
        assert!(recent.iter().all(|&i| i % 2 == 0));
        assert_eq!(v.time_surface.time_us(6), Some(990));
    }
}
