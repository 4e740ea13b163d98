//! The observation RPF compares renders with: a binary edge map of the image (event pixels or frame
//! gradient edges) and its Euclidean distance transform, both in image pixels.
//!
//! Buffers are sized for one image size at construction; setting a new observation allocates nothing.
//!
//! The distance transform (and, for frames, the edge detection) covers only the observation's
//! *region* ([`Observation::set_region`]; the whole image by default): a tracker that knows where the
//! object can be pays for that rectangle only. Outside the region the distance reads
//! [`DT_NO_EDGE_PX`] ("far", beyond any truncation) and [`Observation::sample`] finds no edge. Inside
//! the region the distance is exact with respect to the region's edges, so at points farther than
//! `m` pixels from the region's border every distance below `m` equals the whole-image one: a
//! consumer that truncates at `τ` and reads no farther out than its own render region sees the
//! whole-image result when the region is its render region grown by [`REGION_MARGIN_PX`] + `τ`.
//! The distances are capped in the same spirit ([`Observation::set_distance_cap`]): exact below the
//! cap, at least the cap beyond it, which is all a consumer truncating below the cap can tell.

use alloc::vec::Vec;
use core::fmt;

use posestreamer_hal::{ImageFrame, PixelFormat};

use crate::raster::Roi;
use crate::time_surface::TimeSurface;

/// The step to the neighbour across a frame edge pixel along its quantised gradient direction
/// (0°, 90°, 45°, 135°), by the pixel's 2-bit direction code: its sub-pixel offset is a multiple
/// of it.
const EDGE_STEPS: [[f32; 2]; 4] = [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [-1.0, 1.0]];

/// Distance stored where no edge exists anywhere in the image, pixels.
pub const DT_NO_EDGE_PX: f32 = 1.0e4;
/// Default: a pixel with at least this many events (either polarity, absolute count) is an edge.
pub const DEFAULT_EVENT_MIN_COUNT: i16 = 1;
/// Default Sobel gradient magnitude (|gx| + |gy| on 0..=255 luma, up to 2040) above which a
/// non-maximum-suppressed pixel is an edge.
pub const DEFAULT_FRAME_EDGE_THRESHOLD: f32 = 60.0;
/// Default noise level of a frame's luma (σ, grey levels of 0..=255) above which the frame is
/// median-filtered (3 × 3) before edge detection. Measured on the simulated benchmark: clean frames
/// estimate 1.1–2.4 (camera shot and read noise, the cube's sticker texture), scene c's damaged
/// frames (σ 0.03 Gaussian noise, salt and pepper, replaced pixels) 7.3–7.5. Unfiltered, their
/// noise passes the edge threshold everywhere and the RGB-only Baseline never initialises there.
pub const DEFAULT_FRAME_DENOISE_ABOVE_SIGMA: f32 = 4.0;
/// [`Observation::frame_noise_sigma`] samples every `NOISE_ROW_STEP`-th row of the region.
const NOISE_ROW_STEP: usize = 2;
/// Large value standing for "infinitely far" in the squared-distance passes, px².
const FAR_SQ: f32 = 1.0e10;
/// Pixels to add to a consumer's truncation when growing its render region into an observation
/// region: the bilinear neighbour (1 px), the sub-pixel edge offset (< 1 px) and rounding (1 px), px.
pub const REGION_MARGIN_PX: i32 = 3;
/// Extra rows/columns of luma, gradient and suppression computed around a frame region so that its
/// edges equal the whole-image ones (Sobel 1 px + non-maximum suppression 1 px + the edges' 1 px);
/// luma has one more for the median filter's radius.
const FRAME_HALO_PX: usize = 3;

/// A clamped pixel rectangle `x0..x1 × y0..y1` (exclusive ends).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Rect {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Rect {
    const EMPTY: Self = Self {
        x0: 0,
        y0: 0,
        x1: 0,
        y1: 0,
    };

    fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }

    /// Grown by `d` on every side, clamped to `w × h` (empty stays empty).
    fn grown(&self, d: usize, w: usize, h: usize) -> Self {
        if self.is_empty() {
            return Self::EMPTY;
        }
        Self {
            x0: self.x0.saturating_sub(d),
            y0: self.y0.saturating_sub(d),
            x1: (self.x1 + d).min(w),
            y1: (self.y1 + d).min(h),
        }
    }

    /// The smallest rectangle covering both (an empty one adds nothing).
    fn union(&self, other: Self) -> Self {
        if self.is_empty() {
            return other;
        }
        if other.is_empty() {
            return *self;
        }
        Self {
            x0: self.x0.min(other.x0),
            y0: self.y0.min(other.y0),
            x1: self.x1.max(other.x1),
            y1: self.y1.max(other.y1),
        }
    }

    fn contains(&self, x: usize, y: usize) -> bool {
        (self.x0..self.x1).contains(&x) && (self.y0..self.y1).contains(&y)
    }

    fn area(&self) -> usize {
        if self.is_empty() {
            0
        } else {
            (self.x1 - self.x0) * (self.y1 - self.y0)
        }
    }
}

/// Most doublings of the event window [`Observation::set_from_time_surface`] looks back.
pub const MAX_LOOKBACK_DOUBLINGS: usize = 8;

/// How far back [`Observation::set_from_time_surface`] may look for event pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LookBack {
    /// The first look-back, µs.
    pub window_us: u64,
    /// Look further back (doubling) while fewer pixels than this are lit.
    pub min_pixels: usize,
    /// Most doublings (0 = the window only; capped at [`MAX_LOOKBACK_DOUBLINGS`]).
    pub max_doublings: u32,
}

/// Where [`Observation::set_from_time_surface`] sets edges.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EdgeExtent {
    /// Every pixel ([`Observation::edge_count`] counts the whole image).
    Image,
    /// The region only (none elsewhere; the edge count is the region's).
    Region,
}

/// The pixels of a time surface's latest window, when known (an event frame's list): the first
/// look-back of [`Observation::set_edges_from_time_surface`] then visits only them instead of the
/// whole surface.
#[derive(Clone, Copy, Debug)]
pub struct RecentPixels<'a> {
    /// Row-major pixel indices (repeats allowed).
    pub pixels: &'a [u32],
    /// Every pixel whose time is later than this, µs, is one of `pixels`.
    pub others_until_us: u64,
}

/// The pixels a look-back lights on a time surface: those whose latest event time `last` (a
/// tick of the surface, 0 = never) satisfies `now − look_back < last ≤ now`.
#[derive(Clone, Copy)]
struct Lit {
    /// `t_us` on the surface.
    now: u32,
    /// `now − look_back`, saturated at 0 (which also leaves out "never").
    after: u32,
    /// `now − after`.
    span: u32,
}

impl Lit {
    fn new(surface: &TimeSurface<'_>, t_us: u64, look_back_us: u64) -> Self {
        let now = surface.tick(t_us);
        let after = u64::from(now).saturating_sub(look_back_us) as u32;
        Self {
            now,
            after,
            span: now - after,
        }
    }

    /// One wrapping subtraction and compare (`after < last ≤ now`): the passes over the whole
    /// surface stay cheap.
    #[inline(always)]
    fn test(self, last: u32) -> bool {
        last.wrapping_sub(self.after.wrapping_add(1)) < self.span
    }
}

/// Isolated edge pixels of an observation ([`Observation::isolated_edges`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IsolatedEdges {
    /// Inside the distance transform's region (where the object's renders land).
    pub inside: usize,
    /// Outside it.
    pub outside: usize,
    /// Pixels of the image outside the region.
    pub outside_area: usize,
    /// Pixels of the image.
    pub image_area: usize,
}

impl IsolatedEdges {
    /// Both counts together.
    pub fn total(&self) -> usize {
        self.inside + self.outside
    }

    /// Background activity of an event observation that looked back `look_back_us`: isolated
    /// pixels outside the object's region per pixel and second, Hz. A lower bound of the noise
    /// rate (noise pixels that happen to touch, or to repeat, are not counted). `None` when less
    /// than a quarter of the image is outside the region, or for no look-back.
    pub fn rate_hz(&self, look_back_us: u64) -> Option<f64> {
        let enough_outside = self.outside_area > 0 && self.outside_area * 4 >= self.image_area;
        (look_back_us > 0 && enough_outside).then(|| {
            self.outside as f64 / (self.outside_area as f64 * look_back_us as f64 * 1.0e-6)
        })
    }
}

/// Why an observation could not be set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObservationError {
    /// The input's size differs from the size the observation was built for.
    SizeMismatch {
        /// Built for, width × height.
        expected: (u32, u32),
        /// Given, width × height.
        got: (u32, u32),
    },
    /// The buffer holds fewer values than width × height.
    BufferTooShort {
        /// Values given.
        len: usize,
        /// Values needed.
        needed: usize,
    },
    /// An observation built without scratch was updated outside
    /// [`Observation::with_scratch_of`], or with a lender smaller than itself.
    NoScratch,
}

impl fmt::Display for ObservationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::SizeMismatch { expected, got } => write!(
                f,
                "observation is {}x{} but the input is {}x{}",
                expected.0, expected.1, got.0, got.1
            ),
            Self::BufferTooShort { len, needed } => {
                write!(f, "input holds {len} values, {needed} needed")
            }
            Self::NoScratch => f.write_str(
                "observation has no scratch of its own: update it through with_scratch_of",
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ObservationError {}

/// An observation's per-pixel scratch (row-major `width × height`), holding nothing between
/// updates.
#[derive(Clone, Debug, Default)]
struct Scratch {
    /// A frame's luma, then the column pass's squared distances.
    sq: Vec<f32>,
    /// Median-filtered luma of a noisy frame; a clean frame's gradient magnitudes.
    smooth: Vec<f32>,
}

/// Edge evidence of one image and its distance transform (image pixels, (0, 0) = top-left centre).
#[derive(Clone, Debug)]
pub struct Observation {
    width: u32,
    height: u32,
    edges: Vec<u8>,
    dt: Vec<f32>,
    edge_count: usize,
    /// Index of the nearest edge pixel of each pixel (`u32::MAX` when there is none); empty
    /// without `keep_nearest`.
    nearest: Vec<u32>,
    /// Sub-pixel position of each frame edge pixel relative to its centre, as a multiple of its
    /// direction's step ([`EDGE_STEPS`] by `subpixel_dir`): 4.25 bytes a pixel, the same floats as
    /// a `[f32; 2]`'s 8. Only edge pixels are read, each written with its edge (so neither buffer
    /// is cleared); not read for event and given edges, which sit on pixel centres; empty without
    /// `keep_nearest`.
    subpixel_delta: Vec<f32>,
    /// Each frame edge pixel's direction code, four pixels a byte (pixel `i` in bits
    /// `2 (i mod 4)`, see [`Observation::subpixel_offset`]).
    subpixel_dir: Vec<u8>,
    // Scratch, sized at construction.
    /// One row of the column pass's nearest edge rows, for the row pass (which overwrites them
    /// in `nearest`, where the column pass keeps them).
    near_row: Vec<u32>,
    /// The per-pixel scratch; lent by another observation for
    /// [`Observation::distance_only_sharing_scratch`].
    scratch: Scratch,
    /// The last frame's luma noise σ, grey levels (see [`Observation::frame_noise_sigma`]).
    frame_noise: f32,
    /// Each column's last edge row in a column scan.
    column_last: Vec<i32>,
    /// A row's lower envelope in the row pass.
    envelope: Vec<Parabola>,
    /// Where the next `set_from_*` computes the distance transform (clamped to the image).
    region: Rect,
    /// Where the last distance transform was computed (everything else holds "far").
    dt_region: Rect,
    /// Where the edge map is valid (whole image for events and given edges, the grown region for
    /// frames).
    edges_rect: Rect,
    /// Where the edge map may be non-zero (everything outside is zero).
    nonzero_rect: Rect,
    /// Each pixel's nearest edge pixel is kept for [`Observation::sample`] (false: see
    /// [`Observation::distance_only`]).
    keep_nearest: bool,
    /// The edges sit on pixel centres (events, given edges): zero sub-pixel offsets.
    centred_edges: bool,
    /// Squared distance from which the row pass no longer looks for an edge, px² (see
    /// [`Observation::set_distance_cap`]).
    cap_sq: f32,
    /// A pixel with `|count| >= event_min_count` events is an edge.
    pub event_min_count: i16,
    /// Gradient threshold for frame edges, see [`DEFAULT_FRAME_EDGE_THRESHOLD`].
    pub frame_edge_threshold: f32,
    /// Luma noise σ above which a frame is median-filtered before edge detection, grey levels
    /// (see [`DEFAULT_FRAME_DENOISE_ABOVE_SIGMA`]; infinite = never).
    pub frame_denoise_above_sigma: f32,
}

impl Observation {
    /// Buffers for `width × height` images; starts with no edges.
    pub fn new(width: u32, height: u32) -> Self {
        Self::with_buffers(width, height, true, true)
    }

    /// [`Observation::new`]; without `keep_nearest` the per-pixel nearest edges and their
    /// sub-pixel offsets are not kept, without `own_scratch` the per-pixel scratch is lent (see
    /// [`Observation::with_scratch_of`]).
    fn with_buffers(width: u32, height: u32, keep_nearest: bool, own_scratch: bool) -> Self {
        let n = width as usize * height as usize;
        let scratch_n = if own_scratch { n } else { 0 };
        let m = width.max(height) as usize + 1;
        let nearest_n = if keep_nearest { n } else { 0 };
        Self {
            width,
            height,
            edges: alloc::vec![0; n],
            dt: alloc::vec![DT_NO_EDGE_PX; n],
            edge_count: 0,
            nearest: alloc::vec![u32::MAX; nearest_n],
            subpixel_delta: alloc::vec![0.0; nearest_n],
            subpixel_dir: alloc::vec![0; nearest_n.div_ceil(4)],
            near_row: alloc::vec![0; width as usize],
            scratch: Scratch {
                sq: alloc::vec![0.0; scratch_n],
                smooth: alloc::vec![0.0; scratch_n],
            },
            frame_noise: 0.0,
            column_last: alloc::vec![0; m],
            envelope: alloc::vec![Parabola::default(); m],
            region: Rect {
                x0: 0,
                y0: 0,
                x1: width as usize,
                y1: height as usize,
            },
            dt_region: Rect::EMPTY,
            edges_rect: Rect::EMPTY,
            nonzero_rect: Rect::EMPTY,
            centred_edges: true,
            cap_sq: FAR_SQ,
            event_min_count: DEFAULT_EVENT_MIN_COUNT,
            keep_nearest,
            frame_edge_threshold: DEFAULT_FRAME_EDGE_THRESHOLD,
            frame_denoise_above_sigma: DEFAULT_FRAME_DENOISE_ABOVE_SIGMA,
        }
    }

    /// As [`Observation::new`], keeping only the distance transform: [`Observation::sample`] finds
    /// no edge, [`Observation::sample_bilinear`] and [`Observation::distance_at`] work. Cheaper, for
    /// a consumer that reads nothing else (the right eye's depth search), and 9.25 bytes a pixel
    /// smaller (no nearest edges or sub-pixel offsets).
    pub fn distance_only(width: u32, height: u32) -> Self {
        Self::with_buffers(width, height, false, true)
    }

    /// As [`Observation::distance_only`], without per-pixel scratch of its own (8 bytes a pixel
    /// smaller again): it is updated through [`Observation::with_scratch_of`], with the scratch of
    /// an observation updated at other times (the left eye's, for the right eye's). Its `set_from_*`
    /// called directly return [`ObservationError::NoScratch`], and its
    /// [`Observation::compute_distance`] leaves every distance far.
    pub fn distance_only_sharing_scratch(width: u32, height: u32) -> Self {
        Self::with_buffers(width, height, false, false)
    }

    /// Runs `update` on this observation with `lender`'s per-pixel scratch, which holds nothing
    /// between updates: `lender`'s edges and distances are untouched, and two observations that
    /// are never updated at once need one scratch between them. An update whose scratch is too
    /// small for this observation (a smaller lender) returns [`ObservationError::NoScratch`].
    pub fn with_scratch_of<R>(
        &mut self,
        lender: &mut Self,
        update: impl FnOnce(&mut Self) -> R,
    ) -> R {
        core::mem::swap(&mut self.scratch, &mut lender.scratch);
        let r = update(self);
        core::mem::swap(&mut self.scratch, &mut lender.scratch);
        r
    }

    /// Caps the distance transform at `cap_px`: a distance below it stays exact (bit for bit), a
    /// pixel at least that far from every edge reads at least `cap_px` (often [`DT_NO_EDGE_PX`],
    /// and [`Observation::sample`] may find no edge there). A consumer that truncates at `τ` and
    /// reads within `h` of a point (a crease spread) sees the uncapped result when the cap is at
    /// least `τ + h +` [`REGION_MARGIN_PX`]. The row pass then skips every column whose nearest
    /// edge is that far: most of a region lies far from the object's edges. Infinite (the
    /// default), non-finite or not positive: no cap.
    pub fn set_distance_cap(&mut self, cap_px: f32) {
        self.cap_sq = if cap_px.is_finite() && cap_px > 0.0 {
            (cap_px * cap_px).min(FAR_SQ)
        } else {
            FAR_SQ
        };
    }

    /// Image width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The edge map, row-major, 1 = edge.
    pub fn edges(&self) -> &[u8] {
        &self.edges
    }

    /// Distance from each pixel to the nearest edge pixel, pixels, row-major.
    pub fn distance(&self) -> &[f32] {
        &self.dt
    }

    /// Number of edge pixels: of the whole image for event counts and given edges, of where they
    /// were detected (the region and any extra rectangle, grown by one pixel) for frames.
    pub fn edge_count(&self) -> usize {
        self.edge_count
    }

    /// Sets the region the next `set_from_*` computes the distance transform in (image pixels,
    /// clamped to the image; an empty rectangle computes none); `None` = the whole image.
    pub fn set_region(&mut self, roi: Option<Roi>) {
        self.region = self.clamped(roi);
    }

    /// `roi` clamped to the image (`None` = the whole image).
    fn clamped(&self, roi: Option<Roi>) -> Rect {
        let (w, h) = (i64::from(self.width), i64::from(self.height));
        match roi {
            None => Rect {
                x0: 0,
                y0: 0,
                x1: w as usize,
                y1: h as usize,
            },
            Some(r) => {
                let x0 = i64::from(r.x0).clamp(0, w);
                let y0 = i64::from(r.y0).clamp(0, h);
                let x1 = (i64::from(r.x0) + i64::from(r.width)).clamp(0, w);
                let y1 = (i64::from(r.y0) + i64::from(r.height)).clamp(0, h);
                if x0 >= x1 || y0 >= y1 {
                    Rect::EMPTY
                } else {
                    Rect {
                        x0: x0 as usize,
                        y0: y0 as usize,
                        x1: x1 as usize,
                        y1: y1 as usize,
                    }
                }
            }
        }
    }

    /// Grows the current observation's region to also cover `roi` (clamped to where its edges were
    /// detected: the whole image for event counts and given edges) and recomputes the distance
    /// transform there if that added anything; returns true when it did. Allocates nothing.
    pub fn extend_region(&mut self, roi: Roi) -> bool {
        let current = self.region;
        self.set_region(Some(roi));
        let e = self.edges_rect;
        let add = Rect {
            x0: self.region.x0.max(e.x0),
            y0: self.region.y0.max(e.y0),
            x1: self.region.x1.min(e.x1),
            y1: self.region.y1.min(e.y1),
        };
        if add.is_empty()
            || (!current.is_empty()
                && add.x0 >= current.x0
                && add.y0 >= current.y0
                && add.x1 <= current.x1
                && add.y1 <= current.y1)
        {
            self.region = current;
            return false;
        }
        self.region = current.union(add);
        self.update_distance();
        true
    }

    /// The region the last distance transform covers (image pixels; width 0 when none).
    pub fn region(&self) -> Roi {
        let r = self.dt_region;
        if r.is_empty() {
            return Roi::default();
        }
        Roi {
            x0: r.x0 as i32,
            y0: r.y0 as i32,
            width: (r.x1 - r.x0) as u32,
            height: (r.y1 - r.y0) as u32,
        }
    }

    /// Edge pixels inside the region of the last distance transform (while tracking: the
    /// predicted object's neighbourhood). One pass over the region; allocates nothing.
    pub fn region_edge_count(&self) -> usize {
        let r = self.dt_region;
        let w = self.width as usize;
        (r.y0..r.y1)
            .map(|y| {
                self.edges[y * w + r.x0..y * w + r.x1]
                    .iter()
                    .filter(|&&e| e != 0)
                    .count()
            })
            .sum()
    }

    /// The edge pixels without an edge among their 8 neighbours, counted inside the region of
    /// the last distance transform and outside it. Lines of events, or of a frame's edges, have
    /// neighbours; an event camera's background activity (noise) lights isolated pixels. One pass
    /// over the edge map; allocates nothing.
    pub fn isolated_edges(&self) -> IsolatedEdges {
        // A sparse window's map is nearly empty: runs of this many unlit pixels are skipped at once.
        const RUN: usize = 16;
        let (w, h) = (self.width as usize, self.height as usize);
        let r = self.nonzero_rect;
        let mut count = IsolatedEdges::default();
        for y in r.y0..r.y1 {
            let (ya, yb) = (y.saturating_sub(1), (y + 2).min(h));
            let row = &self.edges[y * w + r.x0..y * w + r.x1];
            for (c, run) in row.chunks(RUN).enumerate() {
                if run.iter().fold(0, |any, &e| any | e) == 0 {
                    continue;
                }
                for (j, _) in run.iter().enumerate().filter(|(_, &e)| e != 0) {
                    let x = r.x0 + c * RUN + j;
                    let (xa, xb) = (x.saturating_sub(1), (x + 2).min(w));
                    // Alone: the pixel itself is the only lit one of its 3 × 3 block.
                    let lit: usize = (ya..yb)
                        .map(|yy| self.edges[yy * w + xa..yy * w + xb].iter())
                        .map(|block_row| block_row.filter(|&&e| e != 0).count())
                        .sum();
                    if lit == 1 {
                        if self.dt_region.contains(x, y) {
                            count.inside += 1;
                        } else {
                            count.outside += 1;
                        }
                    }
                }
            }
        }
        count.image_area = w * h;
        count.outside_area = count.image_area - self.dt_region.area();
        count
    }

    /// Pixels of the region the next `set_from_*` computes the distance transform in.
    pub fn region_area(&self) -> usize {
        self.region.area()
    }

    fn full_rect(&self) -> Rect {
        Rect {
            x0: 0,
            y0: 0,
            x1: self.width as usize,
            y1: self.height as usize,
        }
    }

    fn check(&self, len: usize, width: u32, height: u32) -> Result<(), ObservationError> {
        if (width, height) != (self.width, self.height) {
            return Err(ObservationError::SizeMismatch {
                expected: (self.width, self.height),
                got: (width, height),
            });
        }
        let needed = width as usize * height as usize;
        if len < needed {
            return Err(ObservationError::BufferTooShort { len, needed });
        }
        if !self.has_scratch() {
            return Err(ObservationError::NoScratch);
        }
        Ok(())
    }

    /// The scratch covers the image.
    fn has_scratch(&self) -> bool {
        let n = self.width as usize * self.height as usize;
        self.scratch.sq.len() >= n && self.scratch.smooth.len() >= n
    }

    /// Edges from an event frame: signed per-pixel event counts, row-major `width × height`.
    pub fn set_from_event_counts(
        &mut self,
        counts: &[i16],
        width: u32,
        height: u32,
    ) -> Result<(), ObservationError> {
        self.check(counts.len(), width, height)?;
        let min = self.event_min_count.max(1).unsigned_abs();
        let mut count = 0usize;
        // Chunks with a narrow counter, so the loop vectorises.
        for (ec, cc) in self.edges.chunks_mut(256).zip(counts.chunks(256)) {
            let mut n = 0u16;
            for (e, &c) in ec.iter_mut().zip(cc) {
                let edge = u8::from(c.unsigned_abs() >= min);
                *e = edge;
                n += u16::from(edge);
            }
            count += usize::from(n);
        }
        self.edge_count = count;
        self.edges_rect = self.full_rect();
        self.nonzero_rect = self.edges_rect;
        self.centred_edges = true;
        self.update_distance();
        Ok(())
    }

    /// Edges over the whole image from a time surface (each pixel's latest event time; row-major
    /// `width × height`), looking back `window_us · 2^k` up to `t_us` for the
    /// smallest k allowed by `look` that lights at least `look.min_pixels` (a slow object fires few
    /// events per window; looking further back gives it a full outline instead of a fragment, it
    /// moved little meanwhile). Returns the look-back, µs, and the pixels it lights
    /// (= [`Observation::edge_count`]).
    ///
    /// With `recent` (the surface's latest window, see [`RecentPixels`]) and a first look-back
    /// that reaches no earlier window, only those pixels are visited (fast motion: the common case);
    /// the result is the same.
    ///
    /// Only the edges are set: the region is emptied (every distance far) until
    /// [`Observation::compute_distance`] computes the distance transform, because a caller may need
    /// the pixel count to choose the region.
    pub fn set_edges_from_time_surface(
        &mut self,
        surface: TimeSurface<'_>,
        width: u32,
        height: u32,
        t_us: u64,
        look: LookBack,
        recent: Option<RecentPixels<'_>>,
    ) -> Result<(u64, usize), ObservationError> {
        self.check(surface.len(), width, height)?;
        let levels = (look.max_doublings as usize).min(MAX_LOOKBACK_DOUBLINGS);
        let window = look.window_us.max(1);
        let look_back = |k: usize| window.saturating_mul(1 << k);
        let lit_by = |k: usize| Lit::new(&surface, t_us, look_back(k));
        let n = width as usize * height as usize;
        let ticks = &surface.ticks[..n];
        let full = self.full_rect();
        let sparse = recent.filter(|r| t_us.saturating_sub(look_back(0)) >= r.others_until_us);
        let mut lit = match sparse {
            Some(r) => self.write_recent_edges(ticks, r.pixels, lit_by(0)),
            None => {
                self.nonzero_rect = full;
                write_lit(&mut self.edges[..n], ticks, lit_by(0))
            }
        };
        // A sparse window counts the longer look-backs (all in one pass), takes the shortest that
        // lights enough and rewrites the edges.
        let mut k = 0;
        if lit < look.min_pixels && levels > 0 {
            let counts = count_lit_levels(ticks, levels, lit_by);
            while lit < look.min_pixels && k < levels {
                k += 1;
                lit = counts[k];
            }
        }
        if k > 0 {
            write_lit(&mut self.edges[..n], ticks, lit_by(k));
            self.nonzero_rect = full;
        }
        self.edge_count = lit;
        self.edges_rect = full;
        self.centred_edges = true;
        self.region = Rect::EMPTY;
        self.update_distance();
        Ok((look_back(k), lit))
    }

    /// Sets the edges of the `pixels` lit by `lit` (every other pixel unlit: cleared) and returns
    /// how many distinct pixels that is.
    fn write_recent_edges(&mut self, surface: &[u32], pixels: &[u32], lit: Lit) -> usize {
        self.clear_edges();
        let (mut count, mut first, mut last) = (0, usize::MAX, 0);
        for &i in pixels {
            let i = i as usize;
            match (self.edges.get_mut(i), surface.get(i)) {
                (Some(e), Some(&t)) if *e == 0 && lit.test(t) => {
                    *e = 1;
                    count += 1;
                    first = first.min(i);
                    last = last.max(i);
                }
                _ => {}
            }
        }
        let w = self.width as usize;
        self.nonzero_rect = if count == 0 {
            Rect::EMPTY
        } else {
            Rect {
                x0: 0,
                y0: first / w,
                x1: w,
                y1: last / w + 1,
            }
        };
        count
    }

    /// Sets the region (as [`Observation::set_region`]) and computes the distance transform there
    /// from the current edges (after [`Observation::set_edges_from_time_surface`]).
    pub fn compute_distance(&mut self, roi: Option<Roi>) {
        self.set_region(roi);
        self.update_distance();
    }

    /// Zeroes the edge map where it may hold edges.
    fn clear_edges(&mut self) {
        let r = self.nonzero_rect;
        if r == self.full_rect() {
            self.edges.fill(0);
        } else if !r.is_empty() {
            let w = self.width as usize;
            for y in r.y0..r.y1 {
                self.edges[y * w + r.x0..y * w + r.x1].fill(0);
            }
        }
    }

    /// Edges from a time surface (each pixel's latest event time; row-major `width × height`):
    /// the pixels that fired in the last `look_back_us` up to `t_us`
    /// (the look-back of [`Observation::set_edges_from_time_surface`], say), over the whole image
    /// or, with [`EdgeExtent::Region`], only inside the region (for a consumer that reads nothing but the
    /// distance transform, which only the region's edges shape anyway).
    pub fn set_from_time_surface(
        &mut self,
        surface: TimeSurface<'_>,
        width: u32,
        height: u32,
        t_us: u64,
        look_back_us: u64,
        extent: EdgeExtent,
    ) -> Result<(), ObservationError> {
        self.check(surface.len(), width, height)?;
        let rect = match extent {
            EdgeExtent::Image => self.full_rect(),
            EdgeExtent::Region => {
                self.clear_edges();
                self.region
            }
        };
        let w = width as usize;
        let lit = Lit::new(&surface, t_us, look_back_us);
        let mut count = 0usize;
        for y in rect.y0..rect.y1 {
            let span = y * w + rect.x0..y * w + rect.x1;
            count += write_lit(&mut self.edges[span.clone()], &surface.ticks[span], lit);
        }
        self.edge_count = count;
        self.edges_rect = rect;
        self.nonzero_rect = self.edges_rect;
        self.centred_edges = true;
        self.update_distance();
        Ok(())
    }

    /// Edges given directly (non-zero = edge), row-major `width × height`.
    pub fn set_from_edges(
        &mut self,
        edges: &[u8],
        width: u32,
        height: u32,
    ) -> Result<(), ObservationError> {
        self.check(edges.len(), width, height)?;
        let mut count = 0usize;
        for (e, &c) in self.edges.iter_mut().zip(edges) {
            *e = u8::from(c != 0);
            count += usize::from(c != 0);
        }
        self.edge_count = count;
        self.edges_rect = self.full_rect();
        self.nonzero_rect = self.edges_rect;
        self.centred_edges = true;
        self.update_distance();
        Ok(())
    }

    /// Noise σ of the last frame's luma over its region, grey levels: Immerkær's estimate, the
    /// mean absolute response of a mask that cancels planar and linear intensity
    /// (`[1 −2 1; −2 4 −2; 1 −2 1]`), scaled to σ for Gaussian noise. Edges raise it a little (the
    /// benchmark's clean frames: 1.1–2.4). Set by [`Observation::set_from_frame`] (0 before, and
    /// for an empty region).
    pub fn frame_noise_sigma(&self) -> f32 {
        self.frame_noise
    }

    /// [`Observation::frame_noise_sigma`] of the luma in `sq` over `r`.
    fn estimate_frame_noise(&self, r: Rect) -> f32 {
        let (w, h) = (self.width as usize, self.height as usize);
        let l = &self.scratch.sq;
        let mut sum = 0.0f64;
        let mut n = 0usize;
        let (x0, x1) = (r.x0.max(1), r.x1.min(w.saturating_sub(1)));
        // Every other row: the estimate only decides whether to denoise, and the benchmark's
        // frames sit far from that threshold on either side (clean 1.1–2.4, scene c 7.3–7.5),
        // so half the samples decide the same at half the cost.
        for y in (r.y0.max(1)..r.y1.min(h.saturating_sub(1))).step_by(NOISE_ROW_STEP) {
            if x0 >= x1 {
                break;
            }
            // Windows of the rows above, at and below (as in the gradient pass): no bounds tests.
            let row = |yy: usize| &l[yy * w + x0 - 1..yy * w + x1 + 1];
            let (up, mid, down) = (row(y - 1), row(y), row(y + 1));
            for ((u, c), d) in up.windows(3).zip(mid.windows(3)).zip(down.windows(3)) {
                let corners = u[0] + u[2] + d[0] + d[2];
                let sides = u[1] + c[0] + c[2] + d[1];
                sum += f64::from((corners - 2.0 * sides + 4.0 * c[1]).abs());
                n += 1;
            }
        }
        if n == 0 {
            return 0.0;
        }
        (libm::sqrt(core::f64::consts::FRAC_PI_2) * sum / (6.0 * n as f64)) as f32
    }

    /// Edges from an RGB or grey frame: Sobel gradient, thinned by non-maximum suppression along the
    /// gradient direction, thresholded at `frame_edge_threshold`; detected in the region (grown by
    /// one pixel) only, identical there to a whole-image detection; none elsewhere. A frame whose
    /// luma noise in the region ([`Observation::frame_noise_sigma`]) exceeds
    /// `frame_denoise_above_sigma` is median-filtered (3 × 3) first: the median removes salt and
    /// pepper and thins Gaussian noise while keeping step edges where they are.
    pub fn set_from_frame(&mut self, frame: &ImageFrame<'_>) -> Result<(), ObservationError> {
        self.set_from_frame_with_edges_in(frame, Roi::default())
    }

    /// [`Observation::set_from_frame`], with edges detected over `edges` too (clamped to the
    /// image; the noise σ and the edge count are then those of the region and `edges` together):
    /// for a consumer that reads edges farther out than distances. The distance transform covers
    /// the region only, from the region's edges, so it costs no more than the region's.
    pub fn set_from_frame_with_edges_in(
        &mut self,
        frame: &ImageFrame<'_>,
        edges: Roi,
    ) -> Result<(), ObservationError> {
        let (w, h) = (frame.width(), frame.height());
        self.check(w as usize * h as usize, w, h)?;
        let (wu, hu) = (w as usize, h as usize);
        self.clear_edges();
        let detect = self.region.union(self.clamped(Some(edges)));
        let edge_rect = detect.grown(1, wu, hu);
        self.edges_rect = edge_rect;
        self.nonzero_rect = self.edges_rect;
        self.centred_edges = false;
        if edge_rect.is_empty() {
            self.edge_count = 0;
            self.frame_noise = 0.0;
            self.update_distance();
            return Ok(());
        }
        let mag_rect = detect.grown(FRAME_HALO_PX - 1, wu, hu);
        let filtered_rect = detect.grown(FRAME_HALO_PX, wu, hu);
        let luma_rect = detect.grown(FRAME_HALO_PX + 1, wu, hu);
        // Luma into `sq` (reused as scratch before the distance transform).
        let format = frame.meta().format;
        for y in luma_rect.y0..luma_rect.y1 {
            let row = frame.row(y as u32);
            let out = &mut self.scratch.sq[y * wu + luma_rect.x0..y * wu + luma_rect.x1];
            match format {
                PixelFormat::Gray8 => {
                    for (o, &p) in out.iter_mut().zip(&row[luma_rect.x0..]) {
                        *o = f32::from(p);
                    }
                }
                PixelFormat::Rgb8 => {
                    for (o, p) in out.iter_mut().zip(row[3 * luma_rect.x0..].chunks_exact(3)) {
                        *o = 0.299 * f32::from(p[0])
                            + 0.587 * f32::from(p[1])
                            + 0.114 * f32::from(p[2]);
                    }
                }
            }
        }
        self.frame_noise = self.estimate_frame_noise(detect);
        let denoise = self.frame_noise > self.frame_denoise_above_sigma;
        if denoise {
            median_3x3(
                &self.scratch.sq,
                &mut self.scratch.smooth,
                filtered_rect,
                wu,
                hu,
            );
        }
        // Gradient magnitude of the interior pixels of the halo (0 on the image border), into
        // whichever scratch does not hold the luma it reads: the raw luma is not read again
        // once filtered, and the filtered is not made for a clean frame.
        let (l, mag) = if denoise {
            (&self.scratch.smooth, &mut self.scratch.sq)
        } else {
            (&self.scratch.sq, &mut self.scratch.smooth)
        };
        zero_image_border(mag, mag_rect, wu, hu);
        let (x0, x1) = (mag_rect.x0.max(1), mag_rect.x1.min(wu.saturating_sub(1)));
        for y in mag_rect.y0.max(1)..mag_rect.y1.min(hu.saturating_sub(1)) {
            if x0 >= x1 {
                break;
            }
            // Rows above, at and below, from x0 − 1 to x1 (inclusive): shifted slices instead of
            // indices let the loop run without bounds checks, and vectorise.
            let out = &mut mag[y * wu + x0..y * wu + x1];
            let n = out.len();
            let row = |yy: usize, dx: usize| &l[yy * wu + x0 - 1 + dx..][..n];
            let (ul, uc, ur) = (row(y - 1, 0), row(y - 1, 1), row(y - 1, 2));
            let (cl, cr) = (row(y, 0), row(y, 2));
            let (dl, dc, dr) = (row(y + 1, 0), row(y + 1, 1), row(y + 1, 2));
            for (k, m) in out.iter_mut().enumerate() {
                let gx = (ur[k] + 2.0 * cr[k] + dr[k]) - (ul[k] + 2.0 * cl[k] + dl[k]);
                let gy = (dl[k] + 2.0 * dc[k] + dr[k]) - (ul[k] + 2.0 * uc[k] + ur[k]);
                *m = gx.abs() + gy.abs();
            }
        }
        let t = self.frame_edge_threshold;
        let mut count = 0usize;
        for y in edge_rect.y0..edge_rect.y1 {
            let row = y * wu + edge_rect.x0..y * wu + edge_rect.x1;
            // Most pixels are below the threshold: they are cleared a row at a time and only the
            // others are visited (and their gradient direction computed again, the same floats).
            self.edges[row.clone()].fill(0);
            for (x, &m) in (edge_rect.x0..).zip(&mag[row]) {
                if m < t {
                    continue;
                }
                let i = y * wu + x;
                let mut edge = false;
                if x > 0 && y > 0 && x + 1 < wu && y + 1 < hu {
                    let at = |k: usize| l[k];
                    let gx = (at(i - wu + 1) + 2.0 * at(i + 1) + at(i + wu + 1))
                        - (at(i - wu - 1) + 2.0 * at(i - 1) + at(i + wu - 1));
                    let gy = (at(i + wu - 1) + 2.0 * at(i + wu) + at(i + wu + 1))
                        - (at(i - wu - 1) + 2.0 * at(i - wu) + at(i - wu + 1));
                    // Direction quantised to 0°, 45°, 90°, 135° (tan 22.5° ≈ 0.4142): the
                    // neighbours across the edge, and the unit step towards the second.
                    let (ax, ay) = (gx.abs(), gy.abs());
                    let (across, dir) = if ay <= 0.4142 * ax {
                        (1, 0)
                    } else if ax <= 0.4142 * ay {
                        (wu, 1)
                    } else if (gx > 0.0) == (gy > 0.0) {
                        (wu + 1, 2)
                    } else {
                        (wu - 1, 3)
                    };
                    let (a, b) = (mag[i - across], mag[i + across]);
                    // Ties broken towards the lower index so a two-pixel plateau keeps one pixel.
                    edge = m > a && m >= b;
                    if edge && self.keep_nearest {
                        // Peak of the parabola through (−1, a), (0, m), (1, b) along the direction.
                        let den = a - 2.0 * m + b;
                        let delta = if den < 0.0 {
                            (0.5 * (a - b) / den).clamp(-0.5, 0.5)
                        } else {
                            0.0
                        };
                        self.subpixel_delta[i] = delta;
                        let (byte, shift) = (i / 4, 2 * (i % 4));
                        self.subpixel_dir[byte] =
                            (self.subpixel_dir[byte] & !(3 << shift)) | (dir << shift);
                    }
                }
                self.edges[i] = u8::from(edge);
                count += usize::from(edge);
            }
        }
        self.edge_count = count;
        self.update_distance();
        Ok(())
    }

    /// Recomputes the distance transform of the region from the region's edges (exact Euclidean,
    /// Felzenszwalb–Huttenlocher); the previous region is reset to "far" first.
    fn update_distance(&mut self) {
        if self.keep_nearest {
            self.update_distance_with::<true>();
        } else {
            self.update_distance_with::<false>();
        }
    }

    /// [`Observation::update_distance`], keeping each pixel's nearest edge when `NEAREST`.
    fn update_distance_with<const NEAREST: bool>(&mut self) {
        let w = self.width as usize;
        let old = core::mem::replace(&mut self.dt_region, Rect::EMPTY);
        if !old.is_empty() {
            for y in old.y0..old.y1 {
                self.dt[y * w + old.x0..y * w + old.x1].fill(DT_NO_EDGE_PX);
                if NEAREST {
                    self.nearest[y * w + old.x0..y * w + old.x1].fill(u32::MAX);
                }
            }
        }
        let r = self.region;
        if r.is_empty() || !self.has_scratch() {
            return;
        }
        let any = (r.y0..r.y1).any(|y| self.edges[y * w + r.x0..y * w + r.x1].contains(&1));
        if !any {
            return;
        }
        self.dt_region = r;
        let rw = r.x1 - r.x0;
        // Columns, for a binary image: distance to the nearest edge above or below, by two
        // row-major scans (cache friendly), squared into `sq` (FAR_SQ where a column has none).
        // Selects instead of branches (measured: 4 % fewer instructions than branching on edges).
        const NONE: i32 = i32::MIN / 2;
        let last = &mut self.column_last[..rw];
        last.fill(NONE);
        for y in r.y0..r.y1 {
            let row = y * w + r.x0;
            let yi = y as i32;
            let edges = &self.edges[row..row + rw];
            // Each pixel's nearest edge row goes where its nearest edge will (the row pass moves
            // a row of them to `near_row` first); without NEAREST, a row of scratch takes none.
            let near = if NEAREST {
                &mut self.nearest[row..row + rw]
            } else {
                &mut self.near_row[..rw]
            };
            let sq = &mut self.scratch.sq[row..row + rw];
            for (((l, &e), n), s) in last.iter_mut().zip(edges).zip(near).zip(sq) {
                let at = if e != 0 { yi } else { *l };
                *l = at;
                if NEAREST {
                    *n = at as u32;
                }
                let d = (yi - at) as f32;
                *s = if at == NONE { FAR_SQ } else { d * d };
            }
        }
        last.fill(NONE);
        for y in (r.y0..r.y1).rev() {
            let row = y * w + r.x0;
            let yi = y as i32;
            let edges = &self.edges[row..row + rw];
            let near = if NEAREST {
                &mut self.nearest[row..row + rw]
            } else {
                &mut self.near_row[..rw]
            };
            let sq = &mut self.scratch.sq[row..row + rw];
            for (((l, &e), n), s) in last.iter_mut().zip(edges).zip(near).zip(sq) {
                let at = if e != 0 { yi } else { *l };
                *l = at;
                let d = (at - yi) as f32;
                let d2 = d * d;
                let closer = at != NONE && d2 < *s;
                *s = if closer { d2 } else { *s };
                if NEAREST {
                    *n = if closer { at as u32 } else { *n };
                }
            }
        }
        // Rows.
        for y in r.y0..r.y1 {
            let row = y * w + r.x0..y * w + r.x0 + rw;
            let (nearest, near_row): (&mut [u32], &[u32]) = if NEAREST {
                let near_row = &mut self.near_row[..rw];
                near_row.copy_from_slice(&self.nearest[row.clone()]);
                (&mut self.nearest[row.clone()], near_row)
            } else {
                (&mut [], &[])
            };
            edt_row::<NEAREST>(
                &self.scratch.sq[row.clone()],
                &mut self.dt[row],
                nearest,
                near_row,
                w,
                r.x0,
                self.cap_sq,
                &mut self.envelope,
            );
        }
    }

    /// The sub-pixel offset of frame edge pixel `e` from its centre, pixels.
    fn subpixel_offset(&self, e: usize) -> [f32; 2] {
        let dir = (self.subpixel_dir[e / 4] >> (2 * (e % 4))) & 3;
        let step = EDGE_STEPS[usize::from(dir)];
        let delta = self.subpixel_delta[e];
        [delta * step[0], delta * step[1]]
    }

    /// Distance from image point `(u, v)` to the sub-pixel position of the edge pixel nearest to
    /// the pixel `(u, v)` falls in, and the unit direction away from that edge point (pixels);
    /// `None` outside the image or without edges.
    pub fn sample(&self, u: f32, v: f32) -> Option<(f32, [f32; 2])> {
        if !self.keep_nearest {
            return None;
        }
        let (x, y) = (crate::raster::round_px(u), crate::raster::round_px(v));
        if x < 0 || y < 0 || x as u32 >= self.width || y as u32 >= self.height {
            return None;
        }
        let w = self.width as usize;
        let e = self.nearest[y as usize * w + x as usize];
        if e == u32::MAX {
            return None;
        }
        let e = e as usize;
        // Event and given edges sit on pixel centres (their offsets are not stored).
        let off = if self.centred_edges {
            [0.0; 2]
        } else {
            self.subpixel_offset(e)
        };
        let ex = (e % w) as f32 + off[0];
        let ey = (e / w) as f32 + off[1];
        let (dx, dy) = (u - ex, v - ey);
        let d = libm::sqrtf(dx * dx + dy * dy);
        let g = if d > 1e-6 { [dx / d, dy / d] } else { [0.0; 2] };
        Some((d, g))
    }

    /// Distance to the nearest edge pixel at image point `(u, v)`, bilinear in the distance transform,
    /// and its gradient (pixels): smooth, pixel-accurate; `None` outside the image.
    #[inline]
    pub fn sample_bilinear(&self, u: f32, v: f32) -> Option<(f32, [f32; 2])> {
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        // Non-negative here: the signed conversion is the cheap one (saturating, like unsigned,
        // so a huge coordinate still falls outside), and so is its conversion back to f32.
        let (xi, yi) = (u as i32, v as i32);
        let (x0, y0) = (xi as usize, yi as usize);
        let (w, h) = (self.width as usize, self.height as usize);
        if x0 + 1 >= w || y0 + 1 >= h {
            return None;
        }
        let (fx, fy) = (u - xi as f32, v - yi as f32);
        let i = y0 * w + x0;
        // The cell's two rows as pairs (in the image by the test above).
        let &[a, b] = self.dt[i..].first_chunk::<2>()?;
        let &[c, d] = self.dt[i + w..].first_chunk::<2>()?;
        let top = a + (b - a) * fx;
        let bottom = c + (d - c) * fx;
        let value = top + (bottom - top) * fy;
        let gx = (b - a) * (1.0 - fy) + (d - c) * fy;
        let gy = bottom - top;
        Some((value, [gx, gy]))
    }

    /// Distance at pixel `(x, y)`, pixels; `None` outside the image.
    pub fn distance_at(&self, x: i32, y: i32) -> Option<f32> {
        if x < 0 || y < 0 || x as u32 >= self.width || y as u32 >= self.height {
            return None;
        }
        Some(self.dt[y as usize * self.width as usize + x as usize])
    }

    /// The edge map of row `y` from column `x0` to `x1` (exclusive), clamped to the image: non-zero
    /// at an edge pixel. For scans of a region, which would bounds-test every pixel through
    /// [`Observation::is_edge`].
    pub fn edge_row(&self, y: i32, x0: i32, x1: i32) -> &[u8] {
        let (w, h) = (self.width as i32, self.height as i32);
        let (x0, x1) = (x0.clamp(0, w), x1.clamp(0, w));
        if y < 0 || y >= h || x0 >= x1 {
            return &[];
        }
        let row = y as usize * w as usize;
        &self.edges[row + x0 as usize..row + x1 as usize]
    }

    /// True when pixel `(x, y)` is an edge (false outside the image).
    pub fn is_edge(&self, x: i32, y: i32) -> bool {
        x >= 0
            && y >= 0
            && (x as u32) < self.width
            && (y as u32) < self.height
            && self.edges[y as usize * self.width as usize + x as usize] != 0
    }
}

/// Zeroes the pixels of `rect` that lie on the border of the `w × h` image (row-major `buf`).
fn zero_image_border(buf: &mut [f32], rect: Rect, w: usize, h: usize) {
    if rect.is_empty() {
        return;
    }
    for y in [0, h - 1] {
        if (rect.y0..rect.y1).contains(&y) {
            buf[y * w + rect.x0..y * w + rect.x1].fill(0.0);
        }
    }
    for x in [0, w - 1] {
        if (rect.x0..rect.x1).contains(&x) {
            for y in rect.y0..rect.y1 {
                buf[y * w + x] = 0.0;
            }
        }
    }
}

/// `out` = the 3 × 3 median of `luma` over `rect` (row-major `w × h`); pixels on the image
/// border, which lack a full neighbourhood, are copied.
///
/// Each column of three is sorted once and shared by the three windows it belongs to; a window's
/// median is then the median of its columns' largest minimum, median middle and smallest maximum
/// (an exact identity for nine values). Every step is a select, not a branch: noisy luma made a
/// compare-and-swap network mispredict about half its exchanges.
fn median_3x3(luma: &[f32], out: &mut [f32], rect: Rect, w: usize, h: usize) {
    for y in rect.y0..rect.y1 {
        let row = y * w;
        if y == 0 || y + 1 >= h {
            out[row + rect.x0..row + rect.x1].copy_from_slice(&luma[row + rect.x0..row + rect.x1]);
            continue;
        }
        let (x0, x1) = (rect.x0.max(1), rect.x1.min(w - 1));
        for x in [rect.x0, rect.x1 - 1] {
            if x < x0 || x >= x1 {
                out[row + x] = luma[row + x];
            }
        }
        if x0 >= x1 {
            continue;
        }
        let column = |x: usize| sort3(luma[row - w + x], luma[row + x], luma[row + w + x]);
        let (mut left, mut centre) = (column(x0 - 1), column(x0));
        for (x, o) in (x0..x1).zip(&mut out[row + x0..row + x1]) {
            let right = column(x + 1);
            let largest_min = max(max(left[0], centre[0]), right[0]);
            let middle = median3(left[1], centre[1], right[1]);
            let smallest_max = min(min(left[2], centre[2]), right[2]);
            *o = median3(largest_min, middle, smallest_max);
            (left, centre) = (centre, right);
        }
    }
}

/// The smaller of two values, as a select.
fn min(a: f32, b: f32) -> f32 {
    if b < a {
        b
    } else {
        a
    }
}

/// The larger of two values, as a select.
fn max(a: f32, b: f32) -> f32 {
    if b < a {
        a
    } else {
        b
    }
}

/// The median of three values.
fn median3(a: f32, b: f32, c: f32) -> f32 {
    max(min(a, b), min(max(a, b), c))
}

/// Three values in ascending order.
fn sort3(a: f32, b: f32, c: f32) -> [f32; 3] {
    let (a, b) = (min(a, b), max(a, b));
    let (b, c) = (min(b, c), max(b, c));
    [min(a, b), max(a, b), c]
}

/// Sets `edges` to the pixels of `surface` that `lit` lights, returns their number. Narrow
/// per-chunk counters let the pass vectorise.
fn write_lit(edges: &mut [u8], surface: &[u32], lit: Lit) -> usize {
    edges
        .chunks_mut(256)
        .zip(surface.chunks(256))
        .map(|(ec, tc)| {
            let mut c = 0u16;
            for (e, &t) in ec.iter_mut().zip(tc) {
                let edge = u8::from(lit.test(t));
                *e = edge;
                c += u16::from(edge);
            }
            usize::from(c)
        })
        .sum()
}

/// The pixels `lit_by(k)` lights, for every k in `0..=levels` (≤ [`MAX_LOOKBACK_DOUBLINGS`]),
/// in one pass: the look-backs are nested (the same `now`, longer spans), so each lit pixel is
/// counted at the shortest that lights it and the counts summed up.
fn count_lit_levels(
    surface: &[u32],
    levels: usize,
    lit_by: impl Fn(usize) -> Lit,
) -> [usize; MAX_LOOKBACK_DOUBLINGS + 1] {
    let levels = levels.min(MAX_LOOKBACK_DOUBLINGS);
    let spans: [u32; MAX_LOOKBACK_DOUBLINGS + 1] =
        core::array::from_fn(|k| lit_by(k.min(levels)).span);
    let widest = lit_by(levels);
    let mut counts = [0usize; MAX_LOOKBACK_DOUBLINGS + 1];
    for &t in surface {
        if widest.test(t) {
            // Lit by look-back k exactly when its age is below k's span (`after < t ≤ now`).
            let age = widest.now - t;
            let k = spans[..levels].iter().take_while(|&&s| age >= s).count();
            counts[k] += 1;
        }
    }
    for k in 1..=levels {
        counts[k] += counts[k - 1];
    }
    counts
}

/// A parabola of a row's lower envelope (see [`edt_row`]).
#[derive(Clone, Copy, Debug, Default)]
struct Parabola {
    /// Its sample (column of the row).
    v: i32,
    /// `f[v] + v²`, the intersection test's constant.
    h: f32,
    /// Where it starts to be the lowest (−∞ for the first).
    z: f32,
}

/// One row of the distance transform from the column pass's squared distances `f` (the lower
/// envelope of the parabolas of the finite samples, Felzenszwalb–Huttenlocher): `dt` gets each
/// pixel's distance (capped at [`DT_NO_EDGE_PX`]), and with `NEAREST` `nearest` its nearest edge
/// pixel (`near_row`: each column's nearest edge row; `w`, `x0`: the image width and the row's
/// first column, for the pixel index; `u32::MAX` for none). Each envelope parabola's pixels are
/// written as one run, so the per-pixel work has no search and no index test. Samples at or
/// beyond `cap_sq` (px², see [`Observation::set_distance_cap`]) are left out: no pixel nearer
/// than the cap has its nearest edge there.
#[allow(clippy::too_many_arguments)]
fn edt_row<const NEAREST: bool>(
    f: &[f32],
    dt: &mut [f32],
    nearest: &mut [u32],
    near_row: &[u32],
    w: usize,
    x0: usize,
    cap_sq: f32,
    envelope: &mut [Parabola],
) {
    // `k` parabolas in the envelope so far.
    let mut k = 0usize;
    for (q, &fq) in f.iter().enumerate() {
        if fq >= cap_sq {
            continue;
        }
        let qf = q as f32;
        let hq = fq + qf * qf;
        let mut z = f32::NEG_INFINITY;
        while k > 0 {
            let top = envelope[k - 1];
            z = (hq - top.h) / (2.0 * (qf - top.v as f32));
            if z <= top.z && k > 1 {
                k -= 1;
            } else {
                break;
            }
        }
        envelope[k] = Parabola {
            v: q as i32,
            h: hq,
            z,
        };
        k += 1;
    }
    if k == 0 {
        // No edge in any column: "far" (what √FAR_SQ capped at DT_NO_EDGE_PX gives).
        dt.fill(DT_NO_EDGE_PX);
        if NEAREST {
            nearest.fill(u32::MAX);
        }
        return;
    }
    // Parabola j is the lowest at the pixels q with z_j < q <= z_(j+1) (z increases).
    let n = f.len();
    let mut start = 0;
    for j in 0..k {
        let zr = if j + 1 < k {
            envelope[j + 1].z
        } else {
            f32::INFINITY
        };
        let end = if zr >= n as f32 {
            n
        } else if zr < 0.0 {
            0
        } else {
            zr as usize + 1
        };
        // Empty when the next parabola takes over before this one's first pixel.
        if end <= start {
            continue;
        }
        let p = envelope[j].v as usize;
        let (pf, fp) = (p as f32, f[p]);
        for (q, d) in (start..end).zip(&mut dt[start..end]) {
            let e = q as f32 - pf;
            *d = libm::sqrtf(e * e + fp).min(DT_NO_EDGE_PX);
        }
        if NEAREST {
            nearest[start..end].fill((near_row[p] as usize * w + x0 + p) as u32);
        }
        start = end;
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use posestreamer_hal::FrameMeta;

    #[test]
    fn isolated_edges_are_the_lit_pixels_without_a_lit_neighbour() {
        let (w, h) = (32u32, 24u32);
        let mut e = alloc::vec![0u8; (w * h) as usize];
        let mut light = |x: u32, y: u32| e[(y * w + x) as usize] = 1;
        for x in 10..15 {
            light(x, 10); // a line: no pixel of it is alone
        }
        light(20, 5); // a diagonal pair: each has the other
        light(21, 6);
        light(12, 13); // alone inside the region (two rows below the line)
        light(18, 14);
        light(2, 20); // alone outside it, the image's corners included
        light(0, 0);
        light(31, 23);
        let mut o = Observation::new(w, h);
        o.set_region(Some(Roi {
            x0: 8,
            y0: 8,
            width: 12,
            height: 8,
        }));
        o.set_from_edges(&e, w, h).unwrap();
        assert_eq!(
            o.isolated_edges(),
            IsolatedEdges {
                inside: 2,
                outside: 3,
                outside_area: 32 * 24 - 12 * 8,
                image_area: 32 * 24,
            }
        );
        assert_eq!(o.isolated_edges().total(), 5);
    }

    #[test]
    fn isolated_edges_measure_the_background_activity_of_a_noisy_time_surface() {
        // Poisson noise at 1.1 Hz per pixel (the simulator's scene c), a 4 ms look-back.
        let (w, h) = (640u32, 480u32);
        let (rate_hz, t_us, look_back_us) = (1.1, 100_000u64, 4000u64);
        let mut rng = crate::rng::Rng::new(7);
        let ticks: Vec<u32> = (0..w * h)
            .map(|_| {
                // The latest event before t_us: exponential waiting time back from t_us.
                let age_s = -libm::log(rng.uniform_open()) / rate_hz;
                t_us.saturating_sub((age_s * 1.0e6) as u64) as u32
            })
            .collect();
        let surface = TimeSurface {
            epoch_us: 0,
            ticks: &ticks,
        };
        let mut o = Observation::new(w, h);
        let look = LookBack {
            window_us: look_back_us,
            min_pixels: 0,
            max_doublings: 0,
        };
        let (_, lit) = o
            .set_edges_from_time_surface(surface, w, h, t_us, look, None)
            .unwrap();
        o.compute_distance(Some(Roi {
            x0: 300,
            y0: 200,
            width: 60,
            height: 60,
        }));
        // About 1 − e^(−1.1 · 0.004) = 0.44 % of the pixels are lit, nearly all of them alone.
        let share = lit as f64 / f64::from(w * h);
        assert!((0.0040..0.0048).contains(&share), "{share}");
        let isolated = o.isolated_edges();
        let measured = isolated.rate_hz(look_back_us).unwrap();
        // A lower bound: a noise pixel with a lit neighbour (8 × 0.44 %) is not counted.
        assert!(
            (0.92 * rate_hz..=rate_hz).contains(&measured),
            "{measured} Hz"
        );
        // No estimate with less than a quarter of the image outside the region, or without a
        // look-back.
        for outside_area in [0, isolated.image_area / 4 - 1] {
            let covered = IsolatedEdges {
                outside_area,
                ..isolated
            };
            assert_eq!(covered.rate_hz(look_back_us), None);
        }
        assert_eq!(isolated.rate_hz(0), None);
    }

    #[test]
    fn distance_transform_is_exact_euclidean() {
        let (w, h) = (37u32, 23u32);
        let pts: [(i32, i32); 4] = [(3, 4), (30, 20), (17, 11), (0, 22)];
        let mut e = alloc::vec![0u8; (w * h) as usize];
        for (x, y) in pts {
            e[(y as u32 * w + x as u32) as usize] = 1;
        }
        let mut o = Observation::new(w, h);
        o.set_from_edges(&e, w, h).unwrap();
        assert_eq!(o.edge_count(), 4);
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                let want = pts
                    .iter()
                    .map(|&(px, py)| (((x - px).pow(2) + (y - py).pow(2)) as f32).sqrt())
                    .fold(f32::INFINITY, f32::min);
                let got = o.distance_at(x, y).unwrap();
                assert!((got - want).abs() < 1e-3, "{x},{y}: {got} vs {want}");
            }
        }
        let (v, g) = o.sample(5.0, 4.0).unwrap();
        assert!((v - 2.0).abs() < 1e-5 && g[0] > 0.9);
        let (v, _) = o.sample(16.0, 11.5).unwrap();
        assert!((v - (1.0f32 + 0.25).sqrt()).abs() < 1e-5);
        assert!(o.sample(-1.0, 0.0).is_none() && o.sample(37.0, 0.0).is_none());
    }

    #[test]
    fn distance_transform_matches_brute_force_on_random_edge_maps() {
        // Empty, one pixel, sparse, medium and dense maps, over the whole image and over a region
        // (whose distances are those to the region's own edges): every distance is bit for bit the
        // square root of the brute-force squared distance, every nearest edge is at that distance.
        let (w, h) = (41u32, 29u32);
        let mut rng = crate::rng::Rng::new(11);
        let regions = [
            None,
            Some(Roi {
                x0: 5,
                y0: 3,
                width: 27,
                height: 19,
            }),
        ];
        for density in [0.0, -1.0, 0.005, 0.05, 0.3] {
            let edges: alloc::vec::Vec<u8> = (0..w * h)
                .map(|i| {
                    let one = density < 0.0 && i == 17 * w + 9;
                    u8::from(one || rng.uniform() < density)
                })
                .collect();
            for roi in regions {
                let mut o = Observation::new(w, h);
                o.set_region(roi);
                o.set_from_edges(&edges, w, h).unwrap();
                let r = o.region();
                let inside = |x: i32, y: i32| {
                    x >= r.x0
                        && y >= r.y0
                        && x < r.x0 + r.width as i32
                        && y < r.y0 + r.height as i32
                };
                let pts: alloc::vec::Vec<(i32, i32)> = (0..h as i32)
                    .flat_map(|y| (0..w as i32).map(move |x| (x, y)))
                    .filter(|&(x, y)| {
                        edges[(y as u32 * w + x as u32) as usize] != 0 && inside(x, y)
                    })
                    .collect();
                for y in 0..h as i32 {
                    for x in 0..w as i32 {
                        let got = o.distance_at(x, y).unwrap();
                        let best = pts
                            .iter()
                            .map(|&(px, py)| (x - px).pow(2) + (y - py).pow(2))
                            .min();
                        let want = match best {
                            Some(d2) if inside(x, y) => libm::sqrtf(d2 as f32),
                            _ => DT_NO_EDGE_PX,
                        };
                        assert_eq!(got.to_bits(), want.to_bits(), "{density} {roi:?} {x},{y}");
                        match o.sample(x as f32, y as f32) {
                            Some((d, _)) => assert!((d - want).abs() < 1e-4, "{x},{y}: {d}"),
                            None => assert_eq!(want, DT_NO_EDGE_PX, "{x},{y}"),
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_capped_distance_transform_is_exact_below_the_cap_and_at_least_it_beyond() {
        // Random maps, whole image and region, distance-only and with nearest edges: below the
        // cap every distance is bit for bit the uncapped one and the nearest edge the same
        // distance away; from the cap on, the distance is at least the cap.
        let (w, h) = (53u32, 37u32);
        let cap = 4.5f32;
        let mut rng = crate::rng::Rng::new(23);
        let region = Some(Roi {
            x0: 4,
            y0: 6,
            width: 40,
            height: 25,
        });
        let mut far = 0;
        for density in [0.0, 0.002, 0.01, 0.05, 0.3] {
            let edges: alloc::vec::Vec<u8> = (0..w * h)
                .map(|_| u8::from(rng.uniform() < density))
                .collect();
            for roi in [None, region] {
                for nearest in [true, false] {
                    let make = |capped: bool| {
                        let mut o = if nearest {
                            Observation::new(w, h)
                        } else {
                            Observation::distance_only(w, h)
                        };
                        if capped {
                            o.set_distance_cap(cap);
                        }
                        o.set_region(roi);
                        o.set_from_edges(&edges, w, h).unwrap();
                        o
                    };
                    let (exact, capped) = (make(false), make(true));
                    for y in 0..h as i32 {
                        for x in 0..w as i32 {
                            let want = exact.distance_at(x, y).unwrap();
                            let got = capped.distance_at(x, y).unwrap();
                            let at = format!("{density} {roi:?} {nearest} {x},{y}");
                            if want < cap {
                                assert_eq!(got.to_bits(), want.to_bits(), "{at}");
                                let (p, q) = (x as f32, y as f32);
                                assert_eq!(capped.sample(p, q), exact.sample(p, q), "{at}");
                            } else {
                                assert!(got >= cap, "{at}: {got} below the cap");
                                far += 1;
                            }
                        }
                    }
                }
            }
        }
        assert!(
            far > 1000,
            "only {far} pixels beyond the cap: the test tests nothing"
        );
    }

    #[test]
    fn distance_only_keeps_the_same_distances_and_no_nearest_edge() {
        let (w, h) = (31u32, 19u32);
        let edges: alloc::vec::Vec<u8> = (0..w * h).map(|i| u8::from(i % 37 == 5)).collect();
        let mut full = Observation::new(w, h);
        let mut lean = Observation::distance_only(w, h);
        for roi in [None, Some(Roi::centred(12.0, 8.0, 10)), None] {
            full.set_region(roi);
            lean.set_region(roi);
            full.set_from_edges(&edges, w, h).unwrap();
            lean.set_from_edges(&edges, w, h).unwrap();
            assert_eq!(full.distance(), lean.distance());
            assert!(full.sample(12.0, 8.0).is_some() && lean.sample(12.0, 8.0).is_none());
            assert_eq!(
                full.sample_bilinear(12.3, 8.6),
                lean.sample_bilinear(12.3, 8.6)
            );
        }
        // A frame's edges (whose sub-pixel offsets only the full one keeps): the same edges and
        // distances, in a region and over the whole image.
        let mut rng = crate::rng::Rng::new(9);
        let px: Vec<u8> = (0..w * h).map(|_| (rng.uniform() * 255.0) as u8).collect();
        let frame = ImageFrame::new(grey_meta(w, h), &px).unwrap();
        for roi in [Some(Roi::centred(15.0, 9.0, 12)), None] {
            full.set_region(roi);
            lean.set_region(roi);
            full.set_from_frame(&frame).unwrap();
            lean.set_from_frame(&frame).unwrap();
            assert!(full.edge_count() > 20, "{} frame edges", full.edge_count());
            assert_eq!(full.edge_count(), lean.edge_count());
            assert_eq!(full.distance(), lean.distance());
            assert!(lean.sample(15.0, 9.0).is_none());
        }
    }

    #[test]
    fn an_observation_without_scratch_updates_with_a_lent_one_as_with_its_own() {
        let (w, h) = (31u32, 19u32);
        let mut rng = crate::rng::Rng::new(4);
        let mut frame_px =
            || -> Vec<u8> { (0..w * h).map(|_| (rng.uniform() * 255.0) as u8).collect() };
        let (a, b) = (frame_px(), frame_px());
        let frame_a = ImageFrame::new(grey_meta(w, h), &a).unwrap();
        let frame_b = ImageFrame::new(grey_meta(w, h), &b).unwrap();
        let edges: Vec<u8> = (0..w * h).map(|i| u8::from(i % 23 == 3)).collect();
        let mut own = Observation::distance_only(w, h);
        let mut sharing = Observation::distance_only_sharing_scratch(w, h);
        // Updated directly it refuses, and its distances stay far.
        assert_eq!(
            sharing.set_from_edges(&edges, w, h),
            Err(ObservationError::NoScratch)
        );
        assert_eq!(
            sharing.set_from_frame(&frame_b),
            Err(ObservationError::NoScratch)
        );
        sharing.compute_distance(None);
        assert!(sharing.distance().iter().all(|&d| d == DT_NO_EDGE_PX));
        let mut lender = Observation::new(w, h);
        lender.set_region(Some(Roi::centred(14.0, 9.0, 14)));
        lender.set_from_frame(&frame_a).unwrap();
        let (lent_dt, lent_sample) = (lender.distance().to_vec(), lender.sample(14.2, 9.7));
        for roi in [Some(Roi::centred(16.0, 10.0, 12)), None] {
            own.set_region(roi);
            sharing.set_region(roi);
            own.set_from_frame(&frame_b).unwrap();
            sharing
                .with_scratch_of(&mut lender, |o| o.set_from_frame(&frame_b))
                .unwrap();
            assert!(own.edge_count() > 20, "{} frame edges", own.edge_count());
            assert_eq!(sharing.edge_count(), own.edge_count());
            assert_eq!(sharing.distance(), own.distance());
            own.set_from_edges(&edges, w, h).unwrap();
            sharing
                .with_scratch_of(&mut lender, |o| o.set_from_edges(&edges, w, h))
                .unwrap();
            assert_eq!(sharing.distance(), own.distance());
        }
        // The lender's own results are untouched, and its scratch is back: it updates as before.
        assert_eq!(lender.distance(), &lent_dt[..]);
        assert_eq!(lender.sample(14.2, 9.7), lent_sample);
        let mut fresh = Observation::new(w, h);
        lender.set_region(None);
        lender.set_from_frame(&frame_b).unwrap();
        fresh.set_from_frame(&frame_b).unwrap();
        assert_eq!(lender.distance(), fresh.distance());
        // A lender of a smaller image lends too little.
        let mut small = Observation::new(w - 1, h);
        assert_eq!(
            sharing.with_scratch_of(&mut small, |o| o.set_from_edges(&edges, w, h)),
            Err(ObservationError::NoScratch)
        );
    }

    #[test]
    fn one_pass_counts_every_look_back_as_its_own_pass_would() {
        let mut rng = crate::rng::Rng::new(5);
        // Never (0), long ago, recent, exactly on a look-back's bound, and after `t_us`.
        let t_us = 40_000u64;
        let mut ticks: alloc::vec::Vec<u32> = (0..5000)
            .map(|_| match rng.below(6) {
                0 => 0,
                1 => t_us + u64::from(rng.below(100)),
                2 => t_us - 500 * (1 << rng.below(7)),
                _ => t_us - u64::from(rng.below(40_000)),
            } as u32)
            .collect();
        ticks.push(t_us as u32);
        let surface = TimeSurface {
            epoch_us: 0,
            ticks: &ticks,
        };
        for (first, levels) in [(500u64, 5usize), (2000, 3), (300, 0), (100, 8)] {
            let lit_by = |k: usize| Lit::new(&surface, t_us, first << k);
            let counts = count_lit_levels(&ticks, levels, lit_by);
            for (k, &count) in counts.iter().enumerate().take(levels + 1) {
                let lit = lit_by(k);
                let want = ticks.iter().filter(|&&t| lit.test(t)).count();
                assert_eq!(count, want, "look-back {} µs", first << k);
            }
        }
    }

    #[test]
    fn time_surface_looks_back_only_as_far_as_needed() {
        // The same ticks read the same whatever the surface's epoch (a late recording's).
        for epoch_us in [0, 5_000_000_000] {
            looks_back_only_as_far_as_needed(epoch_us);
        }
    }

    fn looks_back_only_as_far_as_needed(epoch_us: u64) {
        let (w, h) = (10u32, 10u32);
        // Pixel i fired last at 10 000 − 500·i µs after the epoch (0..=99); pixel 99 never fired.
        let mut ticks: alloc::vec::Vec<u32> = (0..100u32).map(|i| 10_000 - 500 * i).collect();
        ticks[99] = 0;
        let ts = TimeSurface {
            epoch_us,
            ticks: &ticks,
        };
        let mut o = Observation::new(w, h);
        // Reused across calls: its sparse writes must clear what the previous call left.
        let mut sparse = Observation::new(w, h);
        let mut observe = |t_us: u64, min_pixels: usize, max_doublings: u32| {
            let t_us = epoch_us + t_us;
            let look = LookBack {
                window_us: 1000,
                min_pixels,
                max_doublings,
            };
            let (back, lit) = o
                .set_edges_from_time_surface(ts, w, h, t_us, look, None)
                .unwrap();
            assert_eq!(lit, o.edge_count());
            let edges = o.edges().to_vec();
            // Given the latest window's pixels (repeated, with an older one and one off the
            // image), the same result.
            let others_until_us = t_us - 1000;
            let mut recent: alloc::vec::Vec<u32> = (0..100u32)
                .filter(|&i| ts.time_us(i as usize).is_some_and(|t| t > others_until_us))
                .flat_map(|i| [i, i])
                .collect();
            recent.extend([40, 1000]);
            let r = RecentPixels {
                pixels: &recent,
                others_until_us,
            };
            let got = sparse
                .set_edges_from_time_surface(ts, w, h, t_us, look, Some(r))
                .unwrap();
            assert_eq!((got, sparse.edges()), ((back, lit), edges.as_slice()));
            // The same edges as the fixed look-back's, and the same distances once computed.
            let mut fixed = Observation::new(w, h);
            fixed
                .set_from_time_surface(ts, w, h, t_us, back, EdgeExtent::Image)
                .unwrap();
            assert_eq!((edges.as_slice(), lit), (fixed.edges(), fixed.edge_count()));
            assert!(o.distance().iter().all(|&d| d == DT_NO_EDGE_PX));
            o.compute_distance(None);
            assert_eq!(o.distance(), fixed.distance());
            (back, lit, o.is_edge(5, 1), o.is_edge(6, 1))
        };
        // 1 ms windows ending at 10 ms: the first window holds pixels 0..=1 (ages 0 and 500 µs).
        assert_eq!(observe(10_000, 2, 3), (1000, 2, false, false));
        // Five pixels need the 4 ms look-back (ages < 4000 µs: pixels 0..=7).
        assert_eq!(observe(10_000, 5, 3), (4000, 8, false, false));
        // Capped at 2^3 windows (8 ms: pixels 0..=15) however many are asked for.
        assert_eq!(observe(10_000, 90, 3), (8000, 16, true, false));
        // Events newer than the window end are not in it.
        assert_eq!(observe(9_000, 1, 0), (1000, 2, false, false));
    }

    #[test]
    fn frame_edges_are_thin_and_on_the_step() {
        let (w, h) = (40u32, 30u32);
        let mut px = alloc::vec![20u8; (w * h) as usize];
        for y in 0..h {
            for x in 20..w {
                px[(y * w + x) as usize] = 200;
            }
        }
        let frame = ImageFrame::new(grey_meta(w, h), &px).unwrap();
        let mut o = Observation::new(w, h);
        o.set_from_frame(&frame).unwrap();
        // One column of edge pixels at the step (x = 19 or 20), rows 1..h-1.
        for y in 1..h as i32 - 1 {
            let n = (0..w as i32).filter(|&x| o.is_edge(x, y)).count();
            assert_eq!(n, 1, "row {y}");
            assert!(o.is_edge(19, y) || o.is_edge(20, y));
        }
        assert_eq!(
            o.set_from_event_counts(&[0; 10], 5, 2),
            Err(ObservationError::SizeMismatch {
                expected: (40, 30),
                got: (5, 2)
            })
        );
        assert_eq!(
            o.set_from_event_counts(&[0; 10], 40, 30),
            Err(ObservationError::BufferTooShort {
                len: 10,
                needed: 1200
            })
        );
    }

    /// A region's distances equal the whole image's wherever they matter: at points at least
    /// `τ + REGION_MARGIN_PX` inside the region, every distance below `τ` (and the nearest edge of
    /// every sample below `τ`); outside the region everything is far.
    #[test]
    fn region_distance_matches_the_whole_image_inside() {
        let (w, h) = (120u32, 90u32);
        let mut rng = crate::rng::Rng::new(7);
        let mut counts = alloc::vec![0i16; (w * h) as usize];
        for c in counts.iter_mut() {
            if rng.uniform() < 0.03 {
                *c = 1;
            }
        }
        let mut full = Observation::new(w, h);
        full.set_from_event_counts(&counts, w, h).unwrap();
        let mut part = Observation::new(w, h);
        // A first region elsewhere, to check it is reset.
        part.set_region(Some(Roi {
            x0: 0,
            y0: 0,
            width: 30,
            height: 30,
        }));
        part.set_from_event_counts(&counts, w, h).unwrap();
        let roi = Roi {
            x0: 40,
            y0: 20,
            width: 50,
            height: 44,
        };
        part.set_region(Some(roi));
        part.set_from_event_counts(&counts, w, h).unwrap();
        assert_eq!(part.edge_count(), full.edge_count());
        assert_eq!(part.region(), roi);
        let tau = 8.0f32;
        let m = tau as i32 + REGION_MARGIN_PX;
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                let inside = roi.contains(x, y);
                let inner = x >= roi.x0 + m
                    && y >= roi.y0 + m
                    && x < roi.x0 + roi.width as i32 - m
                    && y < roi.y0 + roi.height as i32 - m;
                let (a, b) = (full.distance_at(x, y), part.distance_at(x, y));
                if !inside {
                    assert_eq!(b, Some(DT_NO_EDGE_PX), "{x},{y}");
                    assert!(part.sample(x as f32, y as f32).is_none());
                } else if inner {
                    let (a, b) = (a.unwrap().min(tau), b.unwrap().min(tau));
                    assert_eq!(a.to_bits(), b.to_bits(), "{x},{y}");
                    let (sa, sb) = (
                        full.sample(x as f32 + 0.3, y as f32 - 0.2),
                        part.sample(x as f32 + 0.3, y as f32 - 0.2),
                    );
                    if sa.is_some_and(|s| s.0 < tau) {
                        assert_eq!(sa, sb, "{x},{y}");
                    }
                }
            }
        }
        // Extending to a larger region equals computing it directly.
        let big = Roi {
            x0: 10,
            y0: 5,
            width: 100,
            height: 70,
        };
        assert!(part.extend_region(big));
        assert!(!part.extend_region(roi), "already covered");
        let mut direct = Observation::new(w, h);
        direct.set_region(Some(big));
        direct.set_from_event_counts(&counts, w, h).unwrap();
        assert_eq!(part.distance(), direct.distance());
        assert_eq!(part.region(), big);
        // An empty region computes nothing: everything far.
        part.set_region(Some(Roi::default()));
        part.set_from_event_counts(&counts, w, h).unwrap();
        assert_eq!(part.distance_at(60, 40), Some(DT_NO_EDGE_PX));
        assert_eq!(part.region(), Roi::default());
    }

    /// Frame edges of a region equal the whole-image detection inside it.
    #[test]
    fn region_frame_edges_match_the_whole_image() {
        let (w, h) = (64u32, 48u32);
        let mut rng = crate::rng::Rng::new(3);
        let px: Vec<u8> = (0..w * h * 3)
            .map(|_| (rng.uniform() * 255.0) as u8)
            .collect();
        let meta = FrameMeta {
            width: w,
            height: h,
            stride: 3 * w as usize,
            format: PixelFormat::Rgb8,
            t_us: 0,
            exposure_us: 0,
        };
        let frame = ImageFrame::new(meta, &px).unwrap();
        // Uniform noise is far above the denoising level: both detections filter it, or (with the
        // level at infinity) neither does.
        for denoise_above in [DEFAULT_FRAME_DENOISE_ABOVE_SIGMA, f32::INFINITY] {
            let mut full = Observation::new(w, h);
            full.frame_denoise_above_sigma = denoise_above;
            full.set_from_frame(&frame).unwrap();
            let mut part = Observation::new(w, h);
            part.frame_denoise_above_sigma = denoise_above;
            let roi = Roi {
                x0: -5,
                y0: 10,
                width: 40,
                height: 30,
            };
            part.set_region(Some(roi));
            part.set_from_frame(&frame).unwrap();
            assert!(part.frame_noise_sigma() > 30.0);
            let mut n = 0;
            for y in 10..40 {
                for x in 0..35 {
                    assert_eq!(part.is_edge(x, y), full.is_edge(x, y), "{x},{y}");
                    n += usize::from(full.is_edge(x, y));
                }
            }
            assert!(n > 50, "{n} edges");
            assert!(!part.is_edge(50, 5) && part.distance_at(50, 5) == Some(DT_NO_EDGE_PX));
        }
    }

    /// Edges detected beyond the region are the whole image's there, and leave the region's
    /// distances as the region's own edges make them.
    #[test]
    fn frame_edges_beyond_the_region_leave_its_distances_alone() {
        let (w, h) = (64u32, 48u32);
        let mut rng = crate::rng::Rng::new(4);
        let px: Vec<u8> = (0..w * h).map(|_| (rng.uniform() * 255.0) as u8).collect();
        let frame = ImageFrame::new(grey_meta(w, h), &px).unwrap();
        let mut full = Observation::new(w, h);
        full.set_from_frame(&frame).unwrap();
        let region = Some(Roi {
            x0: 20,
            y0: 15,
            width: 16,
            height: 12,
        });
        let edges = Roi {
            x0: 8,
            y0: 4,
            width: 40,
            height: 36,
        };
        let mut alone = Observation::new(w, h);
        alone.set_region(region);
        alone.set_from_frame(&frame).unwrap();
        let mut wide = Observation::new(w, h);
        wide.set_region(region);
        wide.set_from_frame_with_edges_in(&frame, edges).unwrap();
        let mut both = Observation::new(w, h);
        both.set_region(Some(edges));
        both.set_from_frame(&frame).unwrap();
        assert_eq!(wide.frame_noise_sigma(), both.frame_noise_sigma());
        assert_eq!(wide.edge_count(), both.edge_count());
        assert_eq!(wide.distance(), alone.distance());
        assert_eq!(wide.region(), alone.region());
        let mut n = 0;
        for y in 4..40 {
            for x in 8..48 {
                assert_eq!(wide.is_edge(x, y), full.is_edge(x, y), "{x},{y}");
                n += usize::from(full.is_edge(x, y));
            }
        }
        assert!(n > 100 && alone.edge_count() < n, "{n} edges");
    }

    #[test]
    fn median_3x3_is_the_middle_of_each_sorted_window() {
        let (w, h) = (13usize, 9usize);
        let mut rng = crate::rng::Rng::new(11);
        // Few distinct values, so that ties are exercised too.
        let luma: Vec<f32> = (0..w * h).map(|_| rng.below(6) as f32).collect();
        let rects = [
            Rect {
                x0: 0,
                y0: 0,
                x1: w,
                y1: h,
            },
            Rect {
                x0: 3,
                y0: 2,
                x1: 7,
                y1: 5,
            },
            Rect {
                x0: 12,
                y0: 8,
                x1: 13,
                y1: 9,
            },
            Rect {
                x0: 0,
                y0: 4,
                x1: 1,
                y1: 5,
            },
        ];
        for rect in rects {
            let mut out = vec![-1.0f32; w * h];
            median_3x3(&luma, &mut out, rect, w, h);
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let expected = if !rect.contains(x, y) {
                        -1.0
                    } else if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
                        luma[i]
                    } else {
                        let mut v: Vec<f32> = (0..9)
                            .map(|k| luma[i + (k / 3) * w + k % 3 - w - 1])
                            .collect();
                        v.sort_by(f32::total_cmp);
                        v[4]
                    };
                    assert_eq!(out[i], expected, "({x}, {y}) of {rect:?}");
                }
            }
        }
    }

    /// A grey frame: a vertical step from 60 to 190 at x = 32, plus Gaussian noise of `sigma` and
    /// salt and pepper on a share `impulses` of the pixels.
    fn noisy_step(w: u32, h: u32, sigma: f64, impulses: f64, seed: u64) -> Vec<u8> {
        let mut rng = crate::rng::Rng::new(seed);
        (0..w * h)
            .map(|i| {
                let base = if i % w < 32 { 60.0 } else { 190.0 };
                if rng.uniform() < impulses {
                    if rng.uniform() < 0.5 {
                        0
                    } else {
                        255
                    }
                } else {
                    (base + sigma * rng.gaussian()).round().clamp(0.0, 255.0) as u8
                }
            })
            .collect()
    }

    fn grey_meta(w: u32, h: u32) -> FrameMeta {
        FrameMeta {
            width: w,
            height: h,
            stride: w as usize,
            format: PixelFormat::Gray8,
            t_us: 0,
            exposure_us: 0,
        }
    }

    #[test]
    fn frame_noise_sigma_measures_gaussian_noise() {
        let (w, h) = (64u32, 48u32);
        for sigma in [0.0, 4.0, 8.0] {
            let px = noisy_step(w, h, sigma, 0.0, 5);
            let frame = ImageFrame::new(grey_meta(w, h), &px).unwrap();
            let mut o = Observation::new(w, h);
            o.set_from_frame(&frame).unwrap();
            let est = f64::from(o.frame_noise_sigma());
            // The step adds a little: it is one column of 62 measured.
            assert!(
                (est - sigma).abs() < 0.12 * sigma + 0.6,
                "σ {sigma}: estimated {est}"
            );
        }
    }

    /// The damage of the benchmark's scene c (σ 7.65 grey levels, 0.8 % impulses): unfiltered, noise
    /// edges outnumber the step's; median-filtered, nearly every edge is on the step.
    #[test]
    fn a_noisy_frame_is_denoised_before_edge_detection() {
        let (w, h) = (64u32, 48u32);
        let px = noisy_step(w, h, 7.65, 0.008, 9);
        let frame = ImageFrame::new(grey_meta(w, h), &px).unwrap();
        let off_step = |o: &Observation| {
            let (mut on, mut off) = (0, 0);
            for y in 0..h as i32 {
                for x in 0..w as i32 {
                    if o.is_edge(x, y) {
                        if (30..=33).contains(&x) {
                            on += 1;
                        } else {
                            off += 1;
                        }
                    }
                }
            }
            (on, off)
        };
        let mut raw = Observation::new(w, h);
        raw.frame_denoise_above_sigma = f32::INFINITY;
        raw.set_from_frame(&frame).unwrap();
        let mut filtered = Observation::new(w, h);
        filtered.set_from_frame(&frame).unwrap();
        let (raw_on, raw_off) = off_step(&raw);
        let (on, off) = off_step(&filtered);
        assert!(raw.frame_noise_sigma() > DEFAULT_FRAME_DENOISE_ABOVE_SIGMA);
        assert!(
            raw_off > raw_on,
            "unfiltered: {raw_on} on the step, {raw_off} off"
        );
        assert!(on >= h as usize - 4, "filtered: {on} on the step");
        assert!(
            off < on && off * 4 < raw_off,
            "filtered: {on} on, {off} off; unfiltered {raw_off} off"
        );
    }
}
