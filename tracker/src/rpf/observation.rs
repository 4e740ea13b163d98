//! The observation RPF compares renders with: a binary edge map of the image (event pixels or frame
//! gradient edges) and its Euclidean distance transform, both in image pixels.
//!
//! Buffers are sized for one image size at construction; setting a new observation allocates nothing.

use alloc::vec::Vec;
use core::fmt;

use posestreamer_hal::{ImageFrame, PixelFormat};

/// Distance stored where no edge exists anywhere in the image, pixels.
pub const DT_NO_EDGE_PX: f32 = 1.0e4;
/// Default: a pixel with at least this many events (either polarity, absolute count) is an edge.
pub const DEFAULT_EVENT_MIN_COUNT: i16 = 1;
/// Default Sobel gradient magnitude (|gx| + |gy| on 0..=255 luma, up to 2040) above which a
/// non-maximum-suppressed pixel is an edge.
pub const DEFAULT_FRAME_EDGE_THRESHOLD: f32 = 60.0;
/// Large value standing for "infinitely far" in the squared-distance passes, px².
const FAR_SQ: f32 = 1.0e10;

/// Most doublings of the event window [`Observation::set_from_time_surface`] looks back.
pub const MAX_LOOKBACK_DOUBLINGS: usize = 8;

/// How far back [`Observation::set_from_time_surface`] may look for event pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LookBack {
    /// The event window, µs: the first look-back.
    pub window_us: u64,
    /// Look further back (doubling) while fewer pixels than this are lit.
    pub min_pixels: usize,
    /// Most doublings (0 = the window only; capped at [`MAX_LOOKBACK_DOUBLINGS`]).
    pub max_doublings: u32,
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
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ObservationError {}

/// Edge evidence of one image and its distance transform (image pixels, (0, 0) = top-left centre).
#[derive(Clone, Debug)]
pub struct Observation {
    width: u32,
    height: u32,
    edges: Vec<u8>,
    dt: Vec<f32>,
    edge_count: usize,
    /// Index of the nearest edge pixel of each pixel (`u32::MAX` when there is none).
    nearest: Vec<u32>,
    /// Sub-pixel position of each edge pixel relative to its centre, pixels (0 for event edges).
    subpixel: Vec<[f32; 2]>,
    // Scratch, sized at construction.
    near_row: Vec<i32>,
    line_arg: Vec<i32>,
    mag: Vec<f32>,
    dir: Vec<u8>,
    sq: Vec<f32>,
    line_f: Vec<f32>,
    line_d: Vec<f32>,
    hull_v: Vec<i32>,
    hull_z: Vec<f32>,
    /// A pixel with `|count| >= event_min_count` events is an edge.
    pub event_min_count: i16,
    /// Gradient threshold for frame edges, see [`DEFAULT_FRAME_EDGE_THRESHOLD`].
    pub frame_edge_threshold: f32,
}

impl Observation {
    /// Buffers for `width × height` images; starts with no edges.
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        let m = width.max(height) as usize + 1;
        Self {
            width,
            height,
            edges: alloc::vec![0; n],
            dt: alloc::vec![DT_NO_EDGE_PX; n],
            edge_count: 0,
            nearest: alloc::vec![u32::MAX; n],
            subpixel: alloc::vec![[0.0; 2]; n],
            near_row: alloc::vec![0; n],
            line_arg: alloc::vec![0; m],
            mag: alloc::vec![0.0; n],
            dir: alloc::vec![0; n],
            sq: alloc::vec![0.0; n],
            line_f: alloc::vec![0.0; m],
            line_d: alloc::vec![0.0; m],
            hull_v: alloc::vec![0; m],
            hull_z: alloc::vec![0.0; m + 1],
            event_min_count: DEFAULT_EVENT_MIN_COUNT,
            frame_edge_threshold: DEFAULT_FRAME_EDGE_THRESHOLD,
        }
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

    /// Number of edge pixels.
    pub fn edge_count(&self) -> usize {
        self.edge_count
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
        Ok(())
    }

    /// Edges from an event frame: signed per-pixel event counts, row-major `width × height`.
    pub fn set_from_event_counts(
        &mut self,
        counts: &[i16],
        width: u32,
        height: u32,
    ) -> Result<(), ObservationError> {
        self.check(counts.len(), width, height)?;
        let min = self.event_min_count.max(1);
        for (e, &c) in self.edges.iter_mut().zip(counts) {
            *e = u8::from(c.unsigned_abs() >= min.unsigned_abs());
        }
        self.subpixel.fill([0.0; 2]);
        self.update_distance();
        Ok(())
    }

    /// Edges from a time surface (each pixel's latest event time, µs, 0 = never; row-major
    /// `width × height`): the pixels that fired in the last `window_us · 2^k` before `t_us`, for the
    /// smallest k allowed by `look` that lights at least `look.min_pixels`. A slow object fires few
    /// events per window; looking further back gives it a full outline instead of a fragment (it
    /// moved little meanwhile). Returns the look-back used, µs.
    pub fn set_from_time_surface(
        &mut self,
        last_t_us: &[u64],
        width: u32,
        height: u32,
        t_us: u64,
        look: LookBack,
    ) -> Result<u64, ObservationError> {
        self.check(last_t_us.len(), width, height)?;
        let levels = (look.max_doublings as usize).min(MAX_LOOKBACK_DOUBLINGS);
        let min_pixels = look.min_pixels;
        let window = look.window_us.max(1);
        // Pixels per look-back bucket k: age in [w·2^(k−1), w·2^k) (bucket 0: age < w).
        let mut per_bucket = [0usize; MAX_LOOKBACK_DOUBLINGS + 1];
        for &t in last_t_us {
            if t == 0 || t > t_us {
                continue;
            }
            let age = (t_us - t) / window;
            let k = if age == 0 {
                0
            } else {
                (u64::BITS - age.leading_zeros()) as usize
            };
            if k <= levels {
                per_bucket[k] += 1;
            }
        }
        let mut k_used = levels;
        let mut lit = 0;
        for (k, &c) in per_bucket.iter().enumerate().take(levels + 1) {
            lit += c;
            if lit >= min_pixels {
                k_used = k;
                break;
            }
        }
        let look_back = window << k_used;
        for (e, &t) in self.edges.iter_mut().zip(last_t_us) {
            *e = u8::from(t != 0 && t <= t_us && t_us - t < look_back);
        }
        self.subpixel.fill([0.0; 2]);
        self.update_distance();
        Ok(look_back)
    }

    /// Edges given directly (non-zero = edge), row-major `width × height`.
    pub fn set_from_edges(
        &mut self,
        edges: &[u8],
        width: u32,
        height: u32,
    ) -> Result<(), ObservationError> {
        self.check(edges.len(), width, height)?;
        for (e, &c) in self.edges.iter_mut().zip(edges) {
            *e = u8::from(c != 0);
        }
        self.subpixel.fill([0.0; 2]);
        self.update_distance();
        Ok(())
    }

    /// Edges from an RGB or grey frame: Sobel gradient, thinned by non-maximum suppression along the
    /// gradient direction, thresholded at `frame_edge_threshold`.
    pub fn set_from_frame(&mut self, frame: &ImageFrame<'_>) -> Result<(), ObservationError> {
        let (w, h) = (frame.width(), frame.height());
        self.check(w as usize * h as usize, w, h)?;
        let (wu, hu) = (w as usize, h as usize);
        // Luma into `sq` (reused as scratch before the distance transform).
        for y in 0..h {
            let row = frame.row(y);
            let out = &mut self.sq[y as usize * wu..(y as usize + 1) * wu];
            match frame.meta().format {
                PixelFormat::Gray8 => {
                    for (o, &p) in out.iter_mut().zip(row) {
                        *o = f32::from(p);
                    }
                }
                PixelFormat::Rgb8 => {
                    for (o, p) in out.iter_mut().zip(row.chunks_exact(3)) {
                        *o = 0.299 * f32::from(p[0])
                            + 0.587 * f32::from(p[1])
                            + 0.114 * f32::from(p[2]);
                    }
                }
            }
        }
        self.mag.fill(0.0);
        self.dir.fill(0);
        let l = &self.sq;
        for y in 1..hu.saturating_sub(1) {
            for x in 1..wu.saturating_sub(1) {
                let i = y * wu + x;
                let gx = (l[i - wu + 1] + 2.0 * l[i + 1] + l[i + wu + 1])
                    - (l[i - wu - 1] + 2.0 * l[i - 1] + l[i + wu - 1]);
                let gy = (l[i + wu - 1] + 2.0 * l[i + wu] + l[i + wu + 1])
                    - (l[i - wu - 1] + 2.0 * l[i - wu] + l[i - wu + 1]);
                self.mag[i] = gx.abs() + gy.abs();
                // Direction quantised to 0°, 45°, 90°, 135° (tan 22.5° ≈ 0.4142).
                let (ax, ay) = (gx.abs(), gy.abs());
                self.dir[i] = if ay <= 0.4142 * ax {
                    0
                } else if ax <= 0.4142 * ay {
                    2
                } else if (gx > 0.0) == (gy > 0.0) {
                    1
                } else {
                    3
                };
            }
        }
        let t = self.frame_edge_threshold;
        for y in 0..hu {
            for x in 0..wu {
                let i = y * wu + x;
                let m = self.mag[i];
                let mut edge = false;
                if m >= t && x > 0 && y > 0 && x + 1 < wu && y + 1 < hu {
                    let (a, b) = match self.dir[i] {
                        0 => (self.mag[i - 1], self.mag[i + 1]),
                        2 => (self.mag[i - wu], self.mag[i + wu]),
                        1 => (self.mag[i - wu - 1], self.mag[i + wu + 1]),
                        _ => (self.mag[i - wu + 1], self.mag[i + wu - 1]),
                    };
                    // Ties broken towards the lower index so a two-pixel plateau keeps one pixel.
                    edge = m > a && m >= b;
                    if edge {
                        // Peak of the parabola through (−1, a), (0, m), (1, b) along the direction.
                        let den = a - 2.0 * m + b;
                        let delta = if den < 0.0 {
                            (0.5 * (a - b) / den).clamp(-0.5, 0.5)
                        } else {
                            0.0
                        };
                        let dir: [f32; 2] = match self.dir[i] {
                            0 => [1.0, 0.0],
                            2 => [0.0, 1.0],
                            1 => [1.0, 1.0],
                            _ => [-1.0, 1.0],
                        };
                        self.subpixel[i] = [delta * dir[0], delta * dir[1]];
                    }
                }
                if !edge {
                    self.subpixel[i] = [0.0; 2];
                }
                self.edges[i] = u8::from(edge);
            }
        }
        self.update_distance();
        Ok(())
    }

    /// Recomputes the distance transform from the edge map (exact Euclidean, Felzenszwalb–Huttenlocher).
    fn update_distance(&mut self) {
        let (w, h) = (self.width as usize, self.height as usize);
        self.edge_count = self.edges.iter().filter(|&&e| e != 0).count();
        if self.edge_count == 0 {
            self.dt.fill(DT_NO_EDGE_PX);
            self.nearest.fill(u32::MAX);
            return;
        }
        // Columns, for a binary image: distance to the nearest edge above or below, by two
        // row-major scans (cache friendly), squared into `sq` (FAR_SQ where a column has none).
        const NONE: i32 = i32::MIN / 2;
        let last = &mut self.hull_v[..w];
        last.fill(NONE);
        for y in 0..h {
            let row = y * w;
            for (x, l) in last.iter_mut().enumerate() {
                if self.edges[row + x] != 0 {
                    *l = y as i32;
                }
                self.near_row[row + x] = *l;
                self.sq[row + x] = if *l == NONE {
                    FAR_SQ
                } else {
                    let d = (y as i32 - *l) as f32;
                    d * d
                };
            }
        }
        last.fill(NONE);
        for y in (0..h).rev() {
            let row = y * w;
            for (x, l) in last.iter_mut().enumerate() {
                if self.edges[row + x] != 0 {
                    *l = y as i32;
                }
                if *l != NONE {
                    let d = (*l - y as i32) as f32;
                    let d2 = d * d;
                    if d2 < self.sq[row + x] {
                        self.sq[row + x] = d2;
                        self.near_row[row + x] = *l;
                    }
                }
            }
        }
        // Rows.
        for y in 0..h {
            self.line_f[..w].copy_from_slice(&self.sq[y * w..(y + 1) * w]);
            edt_1d(
                &self.line_f[..w],
                &mut self.line_d[..w],
                &mut self.line_arg[..w],
                &mut self.hull_v,
                &mut self.hull_z,
            );
            for x in 0..w {
                let s = self.line_d[x];
                self.dt[y * w + x] = libm::sqrtf(s).min(DT_NO_EDGE_PX);
                let p = self.line_arg[x];
                self.nearest[y * w + x] = if s >= FAR_SQ || p < 0 {
                    u32::MAX
                } else {
                    let row = self.near_row[y * w + p as usize];
                    (row as usize * w + p as usize) as u32
                };
            }
        }
    }

    /// Distance from image point `(u, v)` to the sub-pixel position of the edge pixel nearest to
    /// the pixel `(u, v)` falls in, and the unit direction away from that edge point (pixels);
    /// `None` outside the image or without edges.
    pub fn sample(&self, u: f32, v: f32) -> Option<(f32, [f32; 2])> {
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
        let off = self.subpixel[e];
        let ex = (e % w) as f32 + off[0];
        let ey = (e / w) as f32 + off[1];
        let (dx, dy) = (u - ex, v - ey);
        let d = libm::sqrtf(dx * dx + dy * dy);
        let g = if d > 1e-6 { [dx / d, dy / d] } else { [0.0; 2] };
        Some((d, g))
    }

    /// Distance to the nearest edge pixel at image point `(u, v)`, bilinear in the distance transform,
    /// and its gradient (pixels): smooth, pixel-accurate; `None` outside the image.
    pub fn sample_bilinear(&self, u: f32, v: f32) -> Option<(f32, [f32; 2])> {
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let (x0, y0) = (u as usize, v as usize);
        let (w, h) = (self.width as usize, self.height as usize);
        if x0 + 1 >= w || y0 + 1 >= h {
            return None;
        }
        let (fx, fy) = (u - x0 as f32, v - y0 as f32);
        let i = y0 * w + x0;
        let (a, b, c, d) = (
            self.dt[i],
            self.dt[i + 1],
            self.dt[i + w],
            self.dt[i + w + 1],
        );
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

    /// True when pixel `(x, y)` is an edge (false outside the image).
    pub fn is_edge(&self, x: i32, y: i32) -> bool {
        x >= 0
            && y >= 0
            && (x as u32) < self.width
            && (y as u32) < self.height
            && self.edges[y as usize * self.width as usize + x as usize] != 0
    }
}

/// 1-D squared distance transform of sampled function `f` (lower envelope of the parabolas of the
/// finite samples; all [`FAR_SQ`] gives all [`FAR_SQ`]).
fn edt_1d(f: &[f32], d: &mut [f32], arg: &mut [i32], v: &mut [i32], z: &mut [f32]) {
    let n = f.len();
    let mut k: isize = -1;
    for q in 0..n {
        if f[q] >= FAR_SQ {
            continue;
        }
        if k < 0 {
            k = 0;
            v[0] = q as i32;
            z[0] = f32::NEG_INFINITY;
            z[1] = f32::INFINITY;
            continue;
        }
        let qf = q as f32;
        loop {
            let ku = k as usize;
            let p = v[ku] as usize;
            let pf = p as f32;
            let s = ((f[q] + qf * qf) - (f[p] + pf * pf)) / (2.0 * (qf - pf));
            if s <= z[ku] && ku > 0 {
                k -= 1;
                continue;
            }
            let ku = ku + 1;
            v[ku] = q as i32;
            z[ku] = s;
            z[ku + 1] = f32::INFINITY;
            k = ku as isize;
            break;
        }
    }
    if k < 0 {
        d.fill(FAR_SQ);
        arg.fill(-1);
        return;
    }
    let mut k = 0usize;
    for (q, dq) in d.iter_mut().enumerate() {
        let qf = q as f32;
        while z[k + 1] < qf {
            k += 1;
        }
        let p = v[k] as usize;
        let e = qf - p as f32;
        *dq = e * e + f[p];
        arg[q] = p as i32;
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use posestreamer_hal::FrameMeta;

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
    fn time_surface_looks_back_only_as_far_as_needed() {
        let (w, h) = (10u32, 10u32);
        // Pixel i fired last at 10 000 − 500·i µs (0..=99); pixel 99 never fired.
        let mut ts: alloc::vec::Vec<u64> = (0..100u64).map(|i| 10_000 - 500 * i).collect();
        ts[99] = 0;
        let mut o = Observation::new(w, h);
        // 1 ms windows ending at 10 ms: the first window holds pixels 0..=1 (ages 0 and 500 µs).
        let look = o
            .set_from_time_surface(
                &ts,
                w,
                h,
                10_000,
                LookBack {
                    window_us: 1000,
                    min_pixels: 2,
                    max_doublings: 3,
                },
            )
            .unwrap();
        assert_eq!((look, o.edge_count()), (1000, 2));
        // Five pixels need the 4 ms look-back (ages < 4000 µs: pixels 0..=7).
        let look = o
            .set_from_time_surface(
                &ts,
                w,
                h,
                10_000,
                LookBack {
                    window_us: 1000,
                    min_pixels: 5,
                    max_doublings: 3,
                },
            )
            .unwrap();
        assert_eq!((look, o.edge_count()), (4000, 8));
        // Capped at 2^3 windows (8 ms: pixels 0..=15) however many are asked for.
        let look = o
            .set_from_time_surface(
                &ts,
                w,
                h,
                10_000,
                LookBack {
                    window_us: 1000,
                    min_pixels: 90,
                    max_doublings: 3,
                },
            )
            .unwrap();
        assert_eq!((look, o.edge_count()), (8000, 16));
        assert!(o.is_edge(5, 1) && !o.is_edge(6, 1));
        // Events newer than the window end are not in it.
        let look = o
            .set_from_time_surface(
                &ts,
                w,
                h,
                9_000,
                LookBack {
                    window_us: 1000,
                    min_pixels: 1,
                    max_doublings: 0,
                },
            )
            .unwrap();
        assert_eq!((look, o.edge_count()), (1000, 2));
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
        let meta = FrameMeta {
            width: w,
            height: h,
            stride: w as usize,
            format: PixelFormat::Gray8,
            t_us: 0,
            exposure_us: 0,
        };
        let frame = ImageFrame::new(meta, &px).unwrap();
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
}
