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

/// A Gaussian pyramid: level 0 is the full image, each next level is blurred with the 5-tap binomial
/// kernel `[1 4 6 4 1] / 16` (separable, border reflected without repeating the edge) and halved.
#[derive(Clone, Debug)]
pub struct Pyramid {
    levels: Vec<GrayImage>,
    row_acc: Vec<u16>,
}

impl Pyramid {
    /// A pyramid of `levels` levels (≥ 1) for `width × height` images; allocates every level once.
    pub fn new(width: usize, height: usize, levels: usize) -> Self {
        let levels = levels.max(1);
        let imgs = (0..levels)
            .map(|l| {
                let (w, h) = level_size(width, height, l);
                GrayImage::new(w, h)
            })
            .collect();
        Self {
            levels: imgs,
            row_acc: vec![0; width.max(1)],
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

    /// Recomputes levels 1.. from level 0.
    pub fn rebuild(&mut self) {
        for l in 1..self.levels.len() {
            let (lo, hi) = self.levels.split_at_mut(l);
            pyr_down(&lo[l - 1], &mut hi[0], &mut self.row_acc);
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
/// (whose size must be `ceil(w/2) × ceil(h/2)`); `acc` holds one row of `src`.
fn pyr_down(src: &GrayImage, dst: &mut GrayImage, acc: &mut [u16]) {
    let (sw, sh) = (src.width, src.height);
    let (dw, dh) = (dst.width, dst.height);
    let s = &src.data;
    let acc = &mut acc[..sw];
    for y in 0..dh {
        let cy = 2 * y as isize;
        let r = [
            reflect101(cy - 2, sh),
            reflect101(cy - 1, sh),
            reflect101(cy, sh),
            reflect101(cy + 1, sh),
            reflect101(cy + 2, sh),
        ];
        let r0 = &s[r[0] * sw..][..sw];
        let r1 = &s[r[1] * sw..][..sw];
        let r2 = &s[r[2] * sw..][..sw];
        let r3 = &s[r[3] * sw..][..sw];
        let r4 = &s[r[4] * sw..][..sw];
        for x in 0..sw {
            acc[x] = u16::from(r0[x])
                + u16::from(r4[x])
                + 4 * (u16::from(r1[x]) + u16::from(r3[x]))
                + 6 * u16::from(r2[x]);
        }
        let out = &mut dst.data[y * dw..(y + 1) * dw];
        let tap = |x: isize| u32::from(acc[reflect101(x, sw)]);
        // Border columns reflect; the interior reads directly.
        for (x, o) in out.iter_mut().enumerate() {
            let cx = 2 * x as isize;
            let v = if cx >= 2 && (cx as usize) + 2 < sw {
                let c = cx as usize;
                u32::from(acc[c - 2])
                    + u32::from(acc[c + 2])
                    + 4 * (u32::from(acc[c - 1]) + u32::from(acc[c + 1]))
                    + 6 * u32::from(acc[c])
            } else {
                tap(cx - 2) + tap(cx + 2) + 4 * (tap(cx - 1) + tap(cx + 1)) + 6 * tap(cx)
            };
            *o = ((v + 128) >> 8) as u8;
        }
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
