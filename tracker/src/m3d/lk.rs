//! Pyramidal Lucas–Kanade feature tracking (translation model, Bouguet's coarse-to-fine scheme).
//!
//! For every point the template (intensities and Scharr gradients) is sampled once per level at the
//! point's sub-pixel position by bilinear interpolation into a padded patch, then each Gauss–Newton
//! iteration samples the target window with one set of bilinear weights (the window moves by whole
//! pixels plus one shared fraction), accumulating `Σ (J − I)·∇I` lane by lane so the inner loop is plain
//! element-wise `f32` arithmetic the compiler vectorises. Nothing is allocated after [`Lk::new`].
//!
//! Coordinates are level-0 pixels with (0, 0) at the centre of the top-left pixel.

use super::image::{GrayView, Pyramid};
use alloc::vec;
use alloc::vec::Vec;

/// Vector width the template rows are padded to (one AVX register of `f32`).
const LANE_PAD: usize = 8;
/// Two consecutive steps that nearly cancel (`|δ_k + δ_{k−1}|` below this, px) mean the solution oscillates
/// around a pixel-grid artefact: take the midpoint and stop (as OpenCV does).
const OSCILLATION_PX: f32 = 0.01;
/// Convergence step on the pyramid levels above the finest, that level's px.
const COARSE_EPSILON_PX: f32 = 0.1;
/// Scharr's 3×3 kernel sums to 32 × the derivative (weights 3, 10, 3 times the central difference 2).
const SCHARR_NORM: f32 = 1.0 / 32.0;

/// Lucas–Kanade parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LkParams {
    /// Window side, pixels (odd, 3..=63).
    pub window_px: usize,
    /// Gauss–Newton iterations per level (≥ 1).
    pub iterations: u32,
    /// Stop a level when the step is shorter than this, pixels.
    pub epsilon_px: f32,
    /// Smallest accepted minimum eigenvalue of the structure tensor divided by the window area,
    /// intensity²/px² (OpenCV's `minEigThreshold` is this / 1024 with its 8-bit fixed-point scales).
    pub min_eig: f32,
}

impl Default for LkParams {
    fn default() -> Self {
        Self {
            window_px: 21,
            iterations: 10,
            epsilon_px: 0.01,
            min_eig: 0.1,
        }
    }
}

/// Why a point was not tracked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LkFailure {
    /// The point left the image.
    OutOfImage,
    /// The window has too little texture (small minimum eigenvalue) to fix both coordinates.
    Flat,
}

/// Where the finest level's template of a tracked point comes from ([`Lk::track_levels`]).
///
/// A point tracked backward from its new position `q` into the new image samples there exactly the
/// template its forward track from `q` will sample at the next step (same image, point, window and
/// level): keeping it in a slot spares that resampling. Slots are numbered `0..slots` (see
/// [`Lk::with_template_slots`]); any other number means [`TemplateSlot::Sample`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TemplateSlot {
    /// Sample the template (nothing kept).
    Sample,
    /// Sample the template and keep it in this slot.
    Save(usize),
    /// Use the template kept in this slot, which must have been saved from the same level-0 image
    /// at the same point (bit for bit) with a `Some` tensor.
    Load(usize),
}

/// Work counters of an [`Lk`] (since construction or the last [`Lk::take_stats`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LkStats {
    /// Points tracked.
    pub points: u64,
    /// Templates used (one per point and level reached, sampled or loaded from a slot).
    pub templates: u64,
    /// Gauss–Newton iterations run.
    pub iterations: u64,
}

/// A pyramidal Lucas–Kanade tracker with its scratch buffers.
#[derive(Clone, Debug)]
pub struct Lk {
    params: LkParams,
    stats: LkStats,
    lanes: usize,
    /// Templates: slot `k` is rows `k·window .. (k+1)·window` (`lanes` wide); the last is scratch.
    t_i: Vec<f32>,
    t_gx: Vec<f32>,
    t_gy: Vec<f32>,
    /// Structure tensors of the kept templates, one per slot.
    tensors: Vec<Tensor>,
    /// Slot of the template the iterations read.
    active: usize,
    rows: Vec<u8>,
}

/// Row `y` of `img`, pixels `x0 .. x0 + n`, clamped to the image: borrowed when inside, else copied to `buf`.
#[inline(always)]
fn row_span<'a>(img: &GrayView<'a>, x0: isize, y: isize, n: usize, buf: &'a mut [u8]) -> &'a [u8] {
    let yc = y.clamp(0, img.height as isize - 1) as usize;
    let row = &img.data[yc * img.width..(yc + 1) * img.width];
    if x0 >= 0 && x0 as usize + n <= img.width {
        return &row[x0 as usize..x0 as usize + n];
    }
    let buf = &mut buf[..n];
    for (i, b) in buf.iter_mut().enumerate() {
        *b = row[(x0 + i as isize).clamp(0, img.width as isize - 1) as usize];
    }
    buf
}

impl Lk {
    /// A tracker for `params` (window clamped to an odd 3..=63); allocates its scratch once.
    pub fn new(params: LkParams) -> Self {
        Self::with_template_slots(params, 0)
    }

    /// [`Lk::new`] keeping up to `slots` templates between calls (see [`TemplateSlot`]): `slots`
    /// × 3 × window × window-rounded-up-to-8 `f32` more.
    pub fn with_template_slots(params: LkParams, slots: usize) -> Self {
        let win = (params.window_px.clamp(3, 63)) | 1;
        let lanes = win.div_ceil(LANE_PAD) * LANE_PAD;
        let params = LkParams {
            window_px: win,
            iterations: params.iterations.max(1),
            ..params
        };
        Self {
            params,
            stats: LkStats::default(),
            lanes,
            t_i: vec![0.0; (slots + 1) * win * lanes],
            t_gx: vec![0.0; (slots + 1) * win * lanes],
            t_gy: vec![0.0; (slots + 1) * win * lanes],
            tensors: vec![
                Tensor {
                    a11: 0.0,
                    a12: 0.0,
                    a22: 0.0,
                    inv_det: 0.0,
                };
                slots
            ],
            active: slots,
            rows: vec![0; lanes + 9],
        }
    }

    /// The work counters, reset to zero.
    pub fn take_stats(&mut self) -> LkStats {
        core::mem::take(&mut self.stats)
    }

    /// The parameters in use.
    pub const fn params(&self) -> &LkParams {
        &self.params
    }

    /// Tracks each `prev_pts[i]` from `prev` to `next`, starting from `next_pts[i]` (pass the previous
    /// positions, or a prediction); writes the result to `next_pts[i]` and whether it succeeded to
    /// `status[i]`. Both pyramids must have the same size; only their first common levels are used.
    ///
    /// # Panics
    /// If the three slices differ in length (a caller bug).
    pub fn track(
        &mut self,
        prev: &Pyramid,
        next: &Pyramid,
        prev_pts: &[[f32; 2]],
        next_pts: &mut [[f32; 2]],
        status: &mut [bool],
    ) {
        self.track_levels(prev, next, prev_pts, next_pts, status, usize::MAX, |_| {
            TemplateSlot::Sample
        });
    }

    /// [`Lk::track`] on at most the `max_levels` finest levels (see [`Lk::track_point_levels`]),
    /// with point `i`'s finest template from or to `slot(i)`.
    ///
    /// # Panics
    /// If the three slices differ in length (a caller bug).
    #[allow(clippy::too_many_arguments)]
    pub fn track_levels(
        &mut self,
        prev: &Pyramid,
        next: &Pyramid,
        prev_pts: &[[f32; 2]],
        next_pts: &mut [[f32; 2]],
        status: &mut [bool],
        max_levels: usize,
        slot: impl Fn(usize) -> TemplateSlot,
    ) {
        assert!(prev_pts.len() == next_pts.len() && prev_pts.len() == status.len());
        for (i, ((p, q), s)) in prev_pts
            .iter()
            .zip(next_pts.iter_mut())
            .zip(status.iter_mut())
            .enumerate()
        {
            match self.track_point_levels(prev, next, *p, *q, max_levels, slot(i)) {
                Ok(r) => {
                    *q = r;
                    *s = true;
                }
                Err(_) => *s = false,
            }
        }
    }

    /// Tracks one point `p` (level-0 px) of `prev` into `next` from the guess `guess`.
    pub fn track_point(
        &mut self,
        prev: &Pyramid,
        next: &Pyramid,
        p: [f32; 2],
        guess: [f32; 2],
    ) -> Result<[f32; 2], LkFailure> {
        self.track_point_levels(prev, next, p, guess, usize::MAX, TemplateSlot::Sample)
    }

    /// [`Lk::track_point`] on at most the `max_levels` finest levels (≥ 1: for a guess known to be
    /// within a few pixels, the coarse levels add work and nothing else), with the finest template
    /// from or to `slot`.
    pub fn track_point_levels(
        &mut self,
        prev: &Pyramid,
        next: &Pyramid,
        p: [f32; 2],
        guess: [f32; 2],
        max_levels: usize,
        slot: TemplateSlot,
    ) -> Result<[f32; 2], LkFailure> {
        let levels = prev.len().min(next.len()).min(max_levels.max(1));
        let top = levels - 1;
        self.stats.points += 1;
        let s = 1.0 / (1u32 << top) as f32;
        let mut q = [guess[0] * s, guess[1] * s];
        for level in (0..levels).rev() {
            let scale = 1.0 / (1u32 << level) as f32;
            let pl = [p[0] * scale, p[1] * scale];
            if level != top {
                q = [q[0] * 2.0, q[1] * 2.0];
            }
            let img_i = prev.level(level);
            let img_j = next.level(level);
            let inside = |v: [f32; 2], im: &GrayView<'_>| {
                v[0] >= 0.0
                    && v[1] >= 0.0
                    && v[0] <= (im.width - 1) as f32
                    && v[1] <= (im.height - 1) as f32
            };
            if !inside(pl, &img_i) {
                return Err(LkFailure::OutOfImage);
            }
            let slots = self.tensors.len();
            let kept = match slot {
                TemplateSlot::Load(k) if level == 0 && k < slots => {
                    self.active = k;
                    Some(self.tensors[k])
                }
                TemplateSlot::Save(k) if level == 0 && k < slots => {
                    self.active = k;
                    let g = self.sample_template(&img_i, pl);
                    if let Some(g) = g {
                        self.tensors[k] = g;
                    }
                    g
                }
                _ => {
                    self.active = slots;
                    self.sample_template(&img_i, pl)
                }
            };
            let Some(g) = kept else {
                if level == 0 {
                    return Err(LkFailure::Flat);
                }
                continue;
            };
            self.stats.templates += 1;
            let mut prev_delta = [0.0f32; 2];
            // A coarse level only hands its result, doubled, to the next finer one, which converges
            // from anywhere within its window: sub-0.01 px there is work without effect.
            let eps = if level == 0 {
                self.params.epsilon_px
            } else {
                self.params.epsilon_px.max(COARSE_EPSILON_PX)
            };
            for k in 0..self.params.iterations {
                self.stats.iterations += 1;
                if !inside(q, &img_j) {
                    return Err(LkFailure::OutOfImage);
                }
                let b = self.mismatch(&img_j, q);
                let delta = [
                    (g.a12 * b[1] - g.a22 * b[0]) * g.inv_det,
                    (g.a12 * b[0] - g.a11 * b[1]) * g.inv_det,
                ];
                q[0] += delta[0];
                q[1] += delta[1];
                if delta[0] * delta[0] + delta[1] * delta[1] <= eps * eps {
                    break;
                }
                if k > 0
                    && libm::fabsf(delta[0] + prev_delta[0]) < OSCILLATION_PX
                    && libm::fabsf(delta[1] + prev_delta[1]) < OSCILLATION_PX
                {
                    q[0] -= delta[0] * 0.5;
                    q[1] -= delta[1] * 0.5;
                    break;
                }
                prev_delta = delta;
            }
        }
        let base = next.level(0);
        if q[0] < 0.0
            || q[1] < 0.0
            || q[0] > (base.width - 1) as f32
            || q[1] > (base.height - 1) as f32
            || !q[0].is_finite()
            || !q[1].is_finite()
        {
            return Err(LkFailure::OutOfImage);
        }
        Ok(q)
    }

    /// Samples intensities and gradients of the window centred at `p` (this level's px) into the
    /// template; returns the structure tensor, or `None` when it is too weak.
    fn sample_template(&mut self, img: &GrayView<'_>, p: [f32; 2]) -> Option<Tensor> {
        // `P` ≥ `L` + 2: the patch rows carry the one-pixel Scharr border on each side.
        match self.lanes {
            8 => self.sample_template_n::<8, 16>(img, p),
            16 => self.sample_template_n::<16, 24>(img, p),
            24 => self.sample_template_n::<24, 32>(img, p),
            32 => self.sample_template_n::<32, 40>(img, p),
            40 => self.sample_template_n::<40, 48>(img, p),
            48 => self.sample_template_n::<48, 56>(img, p),
            56 => self.sample_template_n::<56, 64>(img, p),
            _ => self.sample_template_n::<64, 72>(img, p),
        }
    }

    /// [`Lk::sample_template`] for `L` = `self.lanes` lanes and patch rows of `P` = `L` + 8.
    #[inline(always)]
    fn sample_template_n<const L: usize, const P: usize>(
        &mut self,
        img: &GrayView<'_>,
        p: [f32; 2],
    ) -> Option<Tensor> {
        let win = self.params.window_px;
        let half = ((win - 1) / 2) as f32;
        let ox = p[0] - half - 1.0;
        let oy = p[1] - half - 1.0;
        let fx = floor_f32(ox);
        let fy = floor_f32(oy);
        let (ax, ay) = (ox - fx, oy - fy);
        let (ix, iy) = (fx as isize, fy as isize);
        let mut mask = [0.0f32; L];
        mask[..win.min(L)].fill(SCHARR_NORM);
        // Rolling three rows of the bilinearly sampled patch (separable, as in `mismatch`).
        let buf = &mut self.rows[..P + 1];
        let mut h = [[0.0f32; P]; 2];
        let mut rows3 = [[0.0f32; P]; 3];
        lerp_row(img, ix, iy, ax, buf, &mut h[0]);
        for (r, row) in rows3.iter_mut().take(2).enumerate() {
            lerp_row(img, ix, iy + r as isize + 1, ax, buf, &mut h[1]);
            for c in 0..P {
                row[c] = h[0][c] + ay * (h[1][c] - h[0][c]);
            }
            h[0] = h[1];
        }
        let (mut s11, mut s12, mut s22) = ([0.0f32; L], [0.0f32; L], [0.0f32; L]);
        let base = self.active * win;
        for r in 0..win {
            lerp_row(img, ix, iy + r as isize + 3, ax, buf, &mut h[1]);
            let next = (r + 2) % 3;
            for c in 0..P {
                rows3[next][c] = h[0][c] + ay * (h[1][c] - h[0][c]);
            }
            h[0] = h[1];
            let (p0, p1, p2) = (&rows3[r % 3], &rows3[(r + 1) % 3], &rows3[next]);
            let o = (base + r) * L;
            let ti: &mut [f32; L] = (&mut self.t_i[o..o + L]).try_into().ok()?;
            let gx: &mut [f32; L] = (&mut self.t_gx[o..o + L]).try_into().ok()?;
            let gy: &mut [f32; L] = (&mut self.t_gy[o..o + L]).try_into().ok()?;
            for c in 0..L {
                let dx = 3.0 * (p0[c + 2] - p0[c])
                    + 10.0 * (p1[c + 2] - p1[c])
                    + 3.0 * (p2[c + 2] - p2[c]);
                let dy = 3.0 * (p2[c] - p0[c])
                    + 10.0 * (p2[c + 1] - p0[c + 1])
                    + 3.0 * (p2[c + 2] - p0[c + 2]);
                let (x, y) = (dx * mask[c], dy * mask[c]);
                ti[c] = p1[c + 1];
                gx[c] = x;
                gy[c] = y;
                s11[c] += x * x;
                s12[c] += x * y;
                s22[c] += y * y;
            }
        }
        let a11: f32 = s11.iter().sum();
        let a12: f32 = s12.iter().sum();
        let a22: f32 = s22.iter().sum();
        let area = (win * win) as f32;
        let det = a11 * a22 - a12 * a12;
        let tr = a11 + a22;
        let disc = libm::sqrtf((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12);
        let min_eig = (tr - disc) * 0.5 / area;
        if min_eig.is_nan() || min_eig < self.params.min_eig || det.is_nan() || det <= f32::EPSILON
        {
            return None;
        }
        Some(Tensor {
            a11,
            a12,
            a22,
            inv_det: 1.0 / det,
        })
    }

    /// `Σ (J − I)·∇I` over the window of `img` centred at `q` (this level's px).
    ///
    /// Bilinear sampling is done separably: each image row is converted once and interpolated
    /// horizontally (`h = a + αx·(b − a)`), then two consecutive rows are blended vertically; every row
    /// of the window shares the same weights because the window moves by whole pixels.
    fn mismatch(&mut self, img: &GrayView<'_>, q: [f32; 2]) -> [f32; 2] {
        // Fixed widths let the compiler keep the accumulators in registers and unroll each row.
        match self.lanes {
            8 => self.mismatch_n::<8>(img, q),
            16 => self.mismatch_n::<16>(img, q),
            24 => self.mismatch_n::<24>(img, q),
            32 => self.mismatch_n::<32>(img, q),
            40 => self.mismatch_n::<40>(img, q),
            48 => self.mismatch_n::<48>(img, q),
            56 => self.mismatch_n::<56>(img, q),
            _ => self.mismatch_n::<64>(img, q),
        }
    }

    /// [`Lk::mismatch`] for `L` = `self.lanes` lanes.
    #[inline(always)]
    fn mismatch_n<const L: usize>(&mut self, img: &GrayView<'_>, q: [f32; 2]) -> [f32; 2] {
        let win = self.params.window_px;
        let half = ((win - 1) / 2) as f32;
        let ox = q[0] - half;
        let oy = q[1] - half;
        let fx = floor_f32(ox);
        let fy = floor_f32(oy);
        let (ax, ay) = (ox - fx, oy - fy);
        let (jx, jy) = (fx as isize, fy as isize);
        let mut acc_x = [0.0f32; L];
        let mut acc_y = [0.0f32; L];
        let mut top = [0.0f32; L];
        let mut bot = [0.0f32; L];
        let buf = &mut self.rows[..L + 3];
        let n = win * L;
        let o = self.active * n;
        let (t_i, t_gx, t_gy) = (
            slot_rows::<L>(&self.t_i, o, n),
            slot_rows::<L>(&self.t_gx, o, n),
            slot_rows::<L>(&self.t_gy, o, n),
        );
        lerp_row(img, jx, jy, ax, buf, &mut top);
        for (r, ((ti, gx), gy)) in t_i.zip(t_gx).zip(t_gy).enumerate() {
            lerp_row(img, jx, jy + r as isize + 1, ax, buf, &mut bot);
            for c in 0..L {
                let j = top[c] + ay * (bot[c] - top[c]);
                let d = j - ti[c];
                acc_x[c] += d * gx[c];
                acc_y[c] += d * gy[c];
            }
            top = bot;
        }
        [acc_x.iter().sum(), acc_y.iter().sum()]
    }
}

/// The `n` floats of `v` from `o` as rows of `L` (none when out of range, a caller bug).
#[inline(always)]
fn slot_rows<const L: usize>(v: &[f32], o: usize, n: usize) -> impl Iterator<Item = &[f32; L]> {
    v.get(o..o + n)
        .unwrap_or(&[])
        .chunks_exact(L)
        .map(|r| r.try_into().unwrap_or(&[0.0; L]))
}

/// `floor` for the coordinate range of images (|x| < 2³¹), inlined (libm's is a call).
#[inline]
fn floor_f32(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// Row `y` of `img` from column `x0`, interpolated at `x0 + c + ax` for `c in 0..N`
/// (clamped to the image near its borders); `buf` holds at least `N + 1` bytes.
#[inline(always)]
fn lerp_row<const N: usize>(
    img: &GrayView<'_>,
    x0: isize,
    y: isize,
    ax: f32,
    buf: &mut [u8],
    out: &mut [f32; N],
) {
    let src = row_span(img, x0, y, N + 1, buf);
    let (a, b) = (&src[..N], &src[1..=N]);
    for c in 0..N {
        let (p, q) = (f32::from(a[c]), f32::from(b[c]));
        out[c] = p + ax * (q - p);
    }
}

/// The structure tensor `G = Σ ∇I ∇Iᵀ` of a template window and `1 / det G`.
#[derive(Clone, Copy, Debug)]
struct Tensor {
    a11: f32,
    a12: f32,
    a22: f32,
    inv_det: f32,
}

#[cfg(test)]
mod test {
    use super::*;

    /// A smooth random texture: a sum of a few seeded sinusoids (so any sub-pixel warp has a closed form).
    pub(crate) fn texture(x: f64, y: f64) -> f64 {
        let mut v = 128.0;
        let waves = [
            (0.11, 0.07, 0.3, 40.0),
            (-0.05, 0.13, 1.1, 30.0),
            (0.21, -0.17, 2.0, 20.0),
            (0.03, 0.29, 0.7, 15.0),
            (0.31, 0.19, 2.9, 10.0),
        ];
        for (kx, ky, ph, a) in waves {
            v += a * libm::sin(kx * x + ky * y + ph);
        }
        v.clamp(0.0, 255.0)
    }

    fn render(w: usize, h: usize, warp: impl Fn(f64, f64) -> (f64, f64)) -> Vec<u8> {
        let mut img = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let (sx, sy) = warp(x as f64, y as f64);
                img[y * w + x] = libm::round(texture(sx, sy)) as u8;
            }
        }
        img
    }

    #[test]
    fn subpixel_translation_and_rotation_mean_endpoint_error_below_005_px() {
        let (w, h) = (320usize, 240usize);
        let (tx, ty) = (3.37f64, -1.81f64);
        // 0.5°: a rotation the translation model absorbs (1° gives 0.070 px here, all of it model error:
        // the same pair without rotation gives 0.006 px).
        let ang = 0.5f64.to_radians();
        let (c, s) = (ang.cos(), ang.sin());
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        // Next image: point p of the first image appears at R (p − c) + c + t.
        let a = render(w, h, |x, y| (x, y));
        let b = render(w, h, |x, y| {
            let (dx, dy) = (x - cx - tx, y - cy - ty);
            (c * dx + s * dy + cx, -s * dx + c * dy + cy)
        });
        let mut pa = Pyramid::new(w, h, 3);
        let mut pb = Pyramid::new(w, h, 3);
        assert!(pa.build(&a) && pb.build(&b));
        let mut lk = Lk::new(LkParams::default());
        let mut sum = 0.0;
        let mut n = 0;
        for gy in 0..8 {
            for gx in 0..10 {
                let p = [40.0 + gx as f32 * 26.3, 35.0 + gy as f32 * 23.7];
                let q = lk.track_point(&pa, &pb, p, p).unwrap();
                let (dx, dy) = (f64::from(p[0]) - cx, f64::from(p[1]) - cy);
                let tq = [c * dx - s * dy + cx + tx, s * dx + c * dy + cy + ty];
                sum +=
                    ((f64::from(q[0]) - tq[0]).powi(2) + (f64::from(q[1]) - tq[1]).powi(2)).sqrt();
                n += 1;
            }
        }
        let epe = sum / f64::from(n);
        assert!(epe < 0.05, "mean endpoint error {epe} px");
    }

    #[test]
    fn kept_templates_give_the_same_tracks_bit_for_bit() {
        // Forward a → b, backward b → a saving each point's finest template, then b → c from the
        // forward results: loading the kept templates changes nothing but the work.
        let (w, h) = (160usize, 120usize);
        let imgs: Vec<Vec<u8>> = [0.0, 1.3, 2.9]
            .iter()
            .map(|&d| render(w, h, move |x, y| (x - d, y - 0.4 * d)))
            .collect();
        let pyr = |img: &[u8]| {
            let mut p = Pyramid::new(w, h, 3);
            assert!(p.build(img));
            p
        };
        let (pa, pb, pc) = (pyr(&imgs[0]), pyr(&imgs[1]), pyr(&imgs[2]));
        let pts: Vec<[f32; 2]> = (0..24)
            .map(|i| [20.0 + (i % 6) as f32 * 23.1, 18.0 + (i / 6) as f32 * 24.7])
            .collect();
        let params = LkParams {
            window_px: 15,
            ..LkParams::default()
        };
        let mut kept = Lk::with_template_slots(params, pts.len());
        let mut plain = Lk::new(params);
        let n = pts.len();
        let (mut fwd, mut ok) = (pts.clone(), vec![false; n]);
        kept.track_levels(&pa, &pb, &pts, &mut fwd, &mut ok, 2, |_| {
            TemplateSlot::Sample
        });
        let (mut back, mut ok_b) = (pts.clone(), vec![false; n]);
        kept.track_levels(&pb, &pa, &fwd, &mut back, &mut ok_b, 1, TemplateSlot::Save);
        assert!(ok.iter().zip(&ok_b).all(|(a, b)| *a && *b));
        let mut runs = Vec::new();
        for (lk, load) in [(&mut kept, true), (&mut plain, false)] {
            lk.take_stats();
            let (mut next, mut st) = (fwd.clone(), vec![false; n]);
            lk.track_levels(&pb, &pc, &fwd, &mut next, &mut st, 2, |i| {
                if load {
                    TemplateSlot::Load(i)
                } else {
                    TemplateSlot::Sample
                }
            });
            let bits: Vec<[u32; 2]> = next
                .iter()
                .map(|q| [q[0].to_bits(), q[1].to_bits()])
                .collect();
            runs.push((bits, st, lk.take_stats()));
        }
        assert_eq!(runs[0], runs[1]);
        assert!(runs[0].1.iter().all(|&s| s));
        // The slots are read: another point's template tracks elsewhere.
        let (mut next, mut st) = (fwd.clone(), vec![false; n]);
        kept.track_levels(&pb, &pc, &fwd, &mut next, &mut st, 2, |i| {
            TemplateSlot::Load((i + 1) % n)
        });
        let moved = next
            .iter()
            .zip(&fwd)
            .filter(|(q, p)| (q[0] - p[0]).abs() > 3.0)
            .count();
        assert!(moved > n / 2, "{moved}");
        // A slot outside the kept ones samples.
        let q = kept.track_point_levels(&pb, &pc, fwd[0], fwd[0], 2, TemplateSlot::Load(n));
        assert_eq!(
            q,
            plain.track_point_levels(&pb, &pc, fwd[0], fwd[0], 2, TemplateSlot::Sample)
        );
    }

    #[test]
    fn flat_window_and_out_of_image_fail() {
        let mut pa = Pyramid::new(64, 64, 2);
        assert!(pa.build(&[100u8; 64 * 64]));
        let mut lk = Lk::new(LkParams::default());
        assert_eq!(
            lk.track_point(&pa, &pa, [30.0, 30.0], [30.0, 30.0]),
            Err(LkFailure::Flat)
        );
        assert_eq!(
            lk.track_point(&pa, &pa, [-3.0, 30.0], [30.0, 30.0]),
            Err(LkFailure::OutOfImage)
        );
    }
}
