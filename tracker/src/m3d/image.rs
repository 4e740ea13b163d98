//! 8-bit grey images and Gaussian pyramids in fixed buffers.
//!
//! Pixel (0, 0) is the centre of the top-left pixel; rows are `width` bytes apart (no padding).

use alloc::vec;
use alloc::vec::Vec;
use posestreamer_hal::camera::{ImageFrame, PixelFormat};

/// A borrowed 8-bit grey image, row-major, `width` bytes per row.
#[derive(Clone, Copy, Debug)]
pub struct GrayView<'a> {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width × height` intensities, 0..=255.
    pub data: &'a [u8],
}

/// An owned 8-bit grey image whose buffer is sized once.
#[derive(Clone, Debug)]
pub struct GrayImage {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl GrayImage {
    /// A black image of `width × height` pixels (allocates once).
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    /// Width, pixels.
    pub const fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub const fn height(&self) -> usize {
        self.height
    }

    /// The pixels, row-major.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The pixels, row-major, writable.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// A borrowed view of the image.
    pub fn view(&self) -> GrayView<'_> {
        GrayView {
            width: self.width,
            height: self.height,
            data: &self.data,
        }
    }

    /// Fills the image with the luminance of `frame` (Rec. 601 for RGB); false when sizes differ.
    pub fn load_frame(&mut self, frame: &ImageFrame<'_>) -> bool {
        if frame.width() as usize != self.width || frame.height() as usize != self.height {
            return false;
        }
        for y in 0..self.height {
            let src = frame.row(y as u32);
            let dst = &mut self.data[y * self.width..(y + 1) * self.width];
            match frame.meta().format {
                PixelFormat::Gray8 => dst.copy_from_slice(src),
                PixelFormat::Rgb8 => {
                    for (d, p) in dst.iter_mut().zip(src.chunks_exact(3)) {
                        let l =
                            299 * u32::from(p[0]) + 587 * u32::from(p[1]) + 114 * u32::from(p[2]);
                        *d = ((l + 500) / 1000) as u8;
                    }
                }
            }
        }
        true
    }
}

/// Size of pyramid level `level` of a `width × height` image: each level halves, rounding up.
pub const fn level_size(width: usize, height: usize, level: usize) -> (usize, usize) {
    let mut w = width;
    let mut h = height;
    let mut l = 0;
    while l < level {
        w = w.div_ceil(2);
        h = h.div_ceil(2);
        l += 1;
    }
    (w, h)
}

/// Columns `[lo, hi)` of an image row outside of which every pixel is 0 (`lo == hi`: all of it).
pub type Span = [usize; 2];

/// The tight [`Span`] of the non-zero pixels of `row` (`[0, 0]` when all are 0), read 16 bytes at a time.
pub fn nonzero_span(row: &[u8]) -> Span {
    let Some(lo) = first_nonzero(row) else {
        return [0, 0];
    };
    [lo, last_nonzero(row).map_or(lo, |i| i) + 1]
}

/// Index of the first non-zero byte of `row`.
fn first_nonzero(row: &[u8]) -> Option<usize> {
    let mut chunks = row.chunks_exact(16);
    let mut base = 0;
    for c in &mut chunks {
        if let Ok(a) = <[u8; 16]>::try_from(c) {
            let v = u128::from_le_bytes(a);
            if v != 0 {
                return Some(base + (v.trailing_zeros() / 8) as usize);
            }
        }
        base += 16;
    }
    chunks
        .remainder()
        .iter()
        .position(|&b| b != 0)
        .map(|i| base + i)
}

/// Index of the last non-zero byte of `row`.
fn last_nonzero(row: &[u8]) -> Option<usize> {
    let mut chunks = row.rchunks_exact(16);
    let mut end = row.len();
    for c in &mut chunks {
        if let Ok(a) = <[u8; 16]>::try_from(c) {
            let v = u128::from_le_bytes(a);
            if v != 0 {
                return Some(end - 1 - (v.leading_zeros() / 8) as usize);
            }
        }
        end -= 16;
    }
    chunks.remainder().iter().rposition(|&b| b != 0)
}

/// Zeroes the pixels of `row` inside `old` but outside `new` (the rest of `row` outside `new` is
/// already 0 by the invariant of `old`).
fn clear_outside(row: &mut [u8], old: Span, new: Span) {
    if old[0] >= old[1] {
        return;
    }
    if new[0] >= new[1] {
        row[old[0]..old[1]].fill(0);
        return;
    }
    if old[0] < new[0] {
        row[old[0]..new[0].min(old[1])].fill(0);
    }
    if old[1] > new[1] {
        row[new[1].max(old[0])..old[1]].fill(0);
    }
}

/// A Gaussian pyramid: level 0 is the full image, each next level is blurred with the 5-tap binomial
/// kernel `[1 4 6 4 1] / 16` (separable, border reflected without repeating the edge) and halved.
///
/// Every row of every level carries a [`Span`] outside of which it is 0: the event images are
/// mostly black, and the blur of black is black, so only the columns near non-zero ones are
/// computed (the result is the same as blurring the whole image).
#[derive(Clone, Debug)]
pub struct Pyramid {
    levels: Vec<GrayImage>,
    spans: Vec<Vec<Span>>,
    row_acc: Vec<u16>,
    row_sum: Vec<u16>,
}

impl Pyramid {
    /// A pyramid of `levels` levels (≥ 1) for `width × height` images; allocates every level once.
    pub fn new(width: usize, height: usize, levels: usize) -> Self {
        let levels = levels.max(1);
        let imgs: Vec<GrayImage> = (0..levels)
            .map(|l| {
                let (w, h) = level_size(width, height, l);
                GrayImage::new(w, h)
            })
            .collect();
        let spans = imgs.iter().map(|im| vec![[0, 0]; im.height]).collect();
        Self {
            levels: imgs,
            spans,
            row_acc: vec![0; width.max(1)],
            row_sum: vec![0; width.max(1)],
        }
    }

    /// Number of levels.
    pub fn len(&self) -> usize {
        self.levels.len()
    }

    /// Always false: a pyramid has at least one level.
    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// Level `l` (0 = full resolution).
    ///
    /// # Panics
    /// If `l >= self.len()` (a caller bug).
    pub fn level(&self, l: usize) -> GrayView<'_> {
        self.levels[l].view()
    }

    /// Level 0, writable: fill it, then call [`Pyramid::rebuild`].
    pub fn base_mut(&mut self) -> &mut GrayImage {
        &mut self.levels[0]
    }

    /// Copies `src` (`width × height` of level 0) into level 0 and rebuilds the coarser levels;
    /// false (nothing changed) when the length does not match.
    pub fn build(&mut self, src: &[u8]) -> bool {
        let base = self.levels[0].data_mut();
        if src.len() != base.len() {
            return false;
        }
        base.copy_from_slice(src);
        self.rebuild();
        true
    }

    /// [`Pyramid::build`] from a frame's luma ([`GrayImage::load_frame`], converted straight into
    /// the base); false (nothing changed) when its size differs.
    pub fn build_from_frame(&mut self, frame: &ImageFrame<'_>) -> bool {
        if !self.levels[0].load_frame(frame) {
            return false;
        }
        self.rebuild();
        true
    }

    /// [`Pyramid::build`] from an event trace (saturated at 255: the tracking image) whose row `y`
    /// is 0 outside `spans[y]` (columns, see [`Span`]): only the spans are converted and blurred.
    /// False (nothing changed) when a length does not match or a span leaves the row.
    pub fn build_sparse_saturating(&mut self, src: &[u16], spans: &[Span]) -> bool {
        let (w, h) = (self.levels[0].width, self.levels[0].height);
        if src.len() != w * h || spans.len() != h || spans.iter().any(|s| s[0] > s[1] || s[1] > w) {
            return false;
        }
        let base = &mut self.levels[0].data;
        for (y, (&new, old)) in spans.iter().zip(self.spans[0].iter_mut()).enumerate() {
            let row = &mut base[y * w..(y + 1) * w];
            clear_outside(row, *old, new);
            let src = &src[y * w + new[0]..y * w + new[1]];
            for (o, &v) in row[new[0]..new[1]].iter_mut().zip(src) {
                *o = v.min(255) as u8;
            }
            *old = new;
        }
        self.rebuild_above_base();
        true
    }

    /// Recomputes levels 1.. from level 0.
    pub fn rebuild(&mut self) {
        let base = &self.levels[0];
        for (y, s) in self.spans[0].iter_mut().enumerate() {
            *s = nonzero_span(&base.data[y * base.width..(y + 1) * base.width]);
        }
        self.rebuild_above_base();
    }

    /// Levels 1.. from level 0 and its spans.
    fn rebuild_above_base(&mut self) {
        for l in 1..self.levels.len() {
            let (lo, hi) = self.levels.split_at_mut(l);
            let (slo, shi) = self.spans.split_at_mut(l);
            pyr_down(
                &lo[l - 1],
                &slo[l - 1],
                &mut hi[0],
                &mut shi[0],
                &mut self.row_acc,
                &mut self.row_sum,
            );
        }
    }
}

/// Reflects index `i` into `0..n` without repeating the edge (`-1 -> 1`, `n -> n-2`).
#[inline]
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let mut i = i;
    if i < 0 {
        i = -i;
    }
    if i >= n {
        i = 2 * n - 2 - i;
    }
    i.clamp(0, n - 1) as usize
}

/// Blurs `src` with `[1 4 6 4 1]/16` in both directions and keeps every second pixel, into `dst`
/// (whose size must be `ceil(w/2) × ceil(h/2)`); `src_spans` bound `src`'s non-zero pixels, and
/// `dst_spans` (which bound `dst`'s on entry) receive bounds of the result's. `acc` and `sum` hold
/// one row of `src` each.
///
/// Output pixel x reads source columns `2x − 2 ..= 2x + 2` (reflected at the borders into the same
/// range), so it is 0 unless that range meets a span; only those outputs are computed. Sums stay
/// in `u16`: a vertical sum is at most 16 · 255 and a full one 256 · 255 + 128 < 2¹⁶.
fn pyr_down(
    src: &GrayImage,
    src_spans: &[Span],
    dst: &mut GrayImage,
    dst_spans: &mut [Span],
    acc: &mut [u16],
    sum: &mut [u16],
) {
    let (sw, sh) = (src.width, src.height);
    let (dw, dh) = (dst.width, dst.height);
    let s = &src.data;
    let acc = &mut acc[..sw];
    let sum = &mut sum[..sw];
    for (y, dspan) in dst_spans.iter_mut().enumerate().take(dh) {
        let cy = 2 * y as isize;
        let r = [
            reflect101(cy - 2, sh),
            reflect101(cy - 1, sh),
            reflect101(cy, sh),
            reflect101(cy + 1, sh),
            reflect101(cy + 2, sh),
        ];
        let out = &mut dst.data[y * dw..(y + 1) * dw];
        let (mut lo, mut hi) = (usize::MAX, 0);
        for &ri in &r {
            let [a, b] = src_spans[ri];
            if a < b {
                lo = lo.min(a);
                hi = hi.max(b);
            }
        }
        if lo >= hi {
            clear_outside(out, *dspan, [0, 0]);
            *dspan = [0, 0];
            continue;
        }
        // Outputs whose taps meet [lo, hi), and the source columns they read.
        let (xa, xb) = (lo.saturating_sub(1) / 2, (hi.div_ceil(2) + 1).min(dw));
        let (ca, cb) = ((2 * xa).saturating_sub(2), (2 * xb + 1).min(sw));
        let r0 = &s[r[0] * sw..][ca..cb];
        let r1 = &s[r[1] * sw..][ca..cb];
        let r2 = &s[r[2] * sw..][ca..cb];
        let r3 = &s[r[3] * sw..][ca..cb];
        let r4 = &s[r[4] * sw..][ca..cb];
        let a = &mut acc[ca..cb];
        for (x, o) in a.iter_mut().enumerate() {
            *o = u16::from(r0[x])
                + u16::from(r4[x])
                + 4 * (u16::from(r1[x]) + u16::from(r3[x]))
                + 6 * u16::from(r2[x]);
        }
        // Horizontal sums at every interior column from the first to the last even one read (plain
        // element-wise, vectorised; the odd ones are dropped), then the border columns reflect.
        let (ia, ib) = ((2 * xa).max(2), (2 * xb - 1).min(sw.saturating_sub(2)));
        if ia < ib {
            let n = ib - ia;
            let (m2, m1, c0, p1, p2) = (
                &acc[ia - 2..][..n],
                &acc[ia - 1..][..n],
                &acc[ia..][..n],
                &acc[ia + 1..][..n],
                &acc[ia + 2..][..n],
            );
            for (i, o) in sum[ia..ib].iter_mut().enumerate() {
                *o = m2[i] + p2[i] + 4 * (m1[i] + p1[i]) + 6 * c0[i] + 128;
            }
        }
        let tap = |x: isize| acc[reflect101(x, sw)];
        for (x, o) in (xa..xb).zip(&mut out[xa..xb]) {
            let c = 2 * x;
            let v = if c >= 2 && c + 2 < sw {
                sum[c]
            } else {
                let c = c as isize;
                tap(c - 2) + tap(c + 2) + 4 * (tap(c - 1) + tap(c + 1)) + 6 * tap(c) + 128
            };
            *o = (v >> 8) as u8;
        }
        let new = [xa, xb];
        clear_outside(out, *dspan, new);
        *dspan = new;
    }
}

#[cfg(test)]
mod test {
    use super::*;

    /// The plain definition: blur with reflected borders, then keep the even pixels.
    fn pyr_down_reference(src: &GrayImage, w: usize, h: usize) -> Vec<u8> {
        let k = [1u32, 4, 6, 4, 1];
        let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
        let mut out = vec![0u8; dw * dh];
        for y in 0..dh {
            for x in 0..dw {
                let mut t = 0u32;
                for (j, kj) in k.iter().enumerate() {
                    for (i, ki) in k.iter().enumerate() {
                        let yy = reflect101(2 * y as isize + j as isize - 2, h);
                        let xx = reflect101(2 * x as isize + i as isize - 2, w);
                        t += kj * ki * u32::from(src.data[yy * w + xx]);
                    }
                }
                out[y * dw + x] = ((t + 128) >> 8) as u8;
            }
        }
        out
    }

    #[test]
    fn pyr_down_matches_the_definition() {
        for (w, h) in [(346, 260), (33, 20), (5, 5), (6, 7), (2, 3), (1, 1)] {
            let mut p = Pyramid::new(w, h, 2);
            let mut s = 7u32;
            let img: Vec<u8> = (0..w * h)
                .map(|_| {
                    s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
                    (s >> 23) as u8
                })
                .collect();
            assert!(p.build(&img));
            let want = pyr_down_reference(&p.levels[0], w, h);
            assert_eq!(p.level(1).data, &want[..], "{w}x{h}");
        }
    }

    #[test]
    fn sparse_images_in_sequence_match_the_definition() {
        // Blobs that move and vanish between builds: the spans grow, shrink and empty, and every
        // level (rebuilt from scanned or from given spans) equals the dense definition.
        for (w, h) in [(346, 260), (37, 21), (6, 7), (3, 2)] {
            let mut scan = Pyramid::new(w, h, 3);
            let mut given = Pyramid::new(w, h, 3);
            let mut s = 11u32;
            let mut rnd = |n: usize| {
                s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
                (s >> 8) as usize % n.max(1)
            };
            for round in 0..12 {
                let mut img = vec![0u16; w * h];
                for _ in 0..(round % 4) * 3 {
                    let (bx, by, bw, bh) = (rnd(w), rnd(h), 1 + rnd(w / 3), 1 + rnd(h / 3));
                    for y in by..(by + bh).min(h) {
                        for x in bx..(bx + bw).min(w) {
                            // Trace values, saturated at 255 by the sparse build.
                            img[y * w + x] = 1 + rnd(400) as u16;
                        }
                    }
                }
                let image: Vec<u8> = img.iter().map(|&v| v.min(255) as u8).collect();
                let spans: Vec<Span> = image.chunks(w).map(nonzero_span).collect();
                for (y, sp) in spans.iter().enumerate() {
                    let row = &image[y * w..(y + 1) * w];
                    let nz: Vec<usize> = (0..w).filter(|&x| row[x] != 0).collect();
                    let want = nz.first().map_or([0, 0], |&a| [a, nz[nz.len() - 1] + 1]);
                    assert_eq!(*sp, want, "{w}x{h} row {y}");
                }
                // A looser span is as good as a tight one.
                let loose: Vec<Span> = spans
                    .iter()
                    .map(|s| if round % 2 == 0 { *s } else { [0, w] })
                    .collect();
                assert!(scan.build(&image));
                assert!(given.build_sparse_saturating(&img, &loose));
                let mut want = Pyramid::new(w, h, 1);
                assert!(want.build(&image));
                let mut level = want.levels[0].clone();
                for l in 0..3 {
                    assert_eq!(
                        scan.level(l).data,
                        level.data(),
                        "{w}x{h} round {round} level {l}"
                    );
                    assert_eq!(
                        given.level(l).data,
                        level.data(),
                        "{w}x{h} round {round} level {l}"
                    );
                    let (lw, lh) = (level.width(), level.height());
                    let next = pyr_down_reference(&level, lw, lh);
                    level = GrayImage::new(lw.div_ceil(2), lh.div_ceil(2));
                    level.data_mut().copy_from_slice(&next);
                }
            }
            assert!(!given.build_sparse_saturating(&vec![0u16; w * h], &vec![[0, w + 1]; h]));
            assert!(!given.build_sparse_saturating(&vec![0u16; w * h], &vec![[0, 0]; h + 1]));
        }
    }

    #[test]
    fn level_sizes_round_up() {
        assert_eq!(level_size(346, 260, 0), (346, 260));
        assert_eq!(level_size(346, 260, 1), (173, 130));
        assert_eq!(level_size(346, 260, 2), (87, 65));
    }

    #[test]
    fn constant_image_stays_constant_and_ramp_halves() {
        let mut p = Pyramid::new(33, 20, 3);
        assert!(p.build(&[77u8; 33 * 20]));
        assert!(p.level(2).data.iter().all(|&v| v == 77));
        let ramp: Vec<u8> = (0..40 * 8).map(|i| (i % 40) as u8 * 4).collect();
        let mut p = Pyramid::new(40, 8, 2);
        assert!(p.build(&ramp));
        let l1 = p.level(1);
        // Interior: a linear ramp sampled at even pixels keeps its values (blur of a line is the line).
        for x in 2..18 {
            assert_eq!(l1.data[3 * 20 + x], (2 * x * 4) as u8, "x={x}");
        }
        assert!(!p.build(&[0u8; 3]));
    }
}
