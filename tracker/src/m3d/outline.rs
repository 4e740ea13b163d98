//! The object's outline in an event window and a constant-velocity filter for its centre.
//!
//! A moving object fires events along all its edges, its silhouette included, so the robust box of a
//! window's events around the object spans the object's projection. For a centrally symmetric convex
//! object (the cube) the silhouette is symmetric about the projection of the 3D centre up to
//! perspective, and perspective is undone by bisecting the *angles* of the box edges rather than
//! their pixel positions (exact for a sphere, whose silhouette cone is symmetric about the ray through
//! its centre). The quantiles come from per-row and per-column histograms of the event sites (integer
//! pixels, each site spread over its pixel), so a box costs O(events + box side) and no sort.

use alloc::vec;
use alloc::vec::Vec;

/// A robust box of event sites: edges at the `q` and `1 − q` quantiles in x and y, px.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutlineBox {
    /// `[x_min, y_min, x_max, y_max]`, px.
    pub rect: [f32; 4],
    /// Event sites inside the region the box was taken from.
    pub n: usize,
}

impl OutlineBox {
    /// Width and height, px.
    pub fn size(&self) -> [f32; 2] {
        [self.rect[2] - self.rect[0], self.rect[3] - self.rect[1]]
    }

    /// The box grown by `rel` × its size plus `abs_px` on every side, px.
    pub fn grown(&self, rel: f32, abs_px: f32) -> [f32; 4] {
        grow(self.rect, rel, abs_px)
    }
}

/// `r` grown by `rel` × its size plus `abs_px` on every side, px.
pub fn grow(r: [f32; 4], rel: f32, abs_px: f32) -> [f32; 4] {
    let mx = (r[2] - r[0]) * rel + abs_px;
    let my = (r[3] - r[1]) * rel + abs_px;
    [r[0] - mx, r[1] - my, r[2] + mx, r[3] + my]
}

/// Histogram buffers for robust boxes of event sites, sized for one image at construction.
#[derive(Clone, Debug)]
pub struct Outliner {
    width: usize,
    height: usize,
    hx: Vec<u32>,
    hy: Vec<u32>,
}

impl Outliner {
    /// Buffers for a `width × height` image (allocates once).
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            hx: vec![0; width],
            hy: vec![0; height],
        }
    }

    /// The robust box (quantile `q`, 0..0.5) of the `sites` (row-major pixel indices) inside `roi`
    /// `[x0, y0, x1, y1]` (px, clipped to the image); `None` with fewer than `min_n` sites inside.
    pub fn robust_box(
        &mut self,
        sites: &[u32],
        roi: [f32; 4],
        q: f32,
        min_n: usize,
    ) -> Option<OutlineBox> {
        let (w, h) = (self.width, self.height);
        let clip = |v: f32, hi: usize| {
            if v <= 0.0 {
                0
            } else {
                (libm::ceilf(v) as usize).min(hi)
            }
        };
        let (x0, y0) = (clip(roi[0], w), clip(roi[1], h));
        let (x1, y1) = (
            clip(libm::floorf(roi[2]) + 1.0, w),
            clip(libm::floorf(roi[3]) + 1.0, h),
        );
        if x1 <= x0 || y1 <= y0 {
            return None;
        }
        let mut n = 0usize;
        for &i in sites {
            let i = i as usize;
            let (x, y) = (i % w, i / w);
            if x >= x0 && x < x1 && y >= y0 && y < y1 {
                self.hx[x] += 1;
                self.hy[y] += 1;
                n += 1;
            }
        }
        let out = if n >= min_n.max(1) {
            let m = q.clamp(0.0, 0.5) * n as f32;
            let (ax, bx) = quantile_pair(&self.hx[x0..x1], m);
            let (ay, by) = quantile_pair(&self.hy[y0..y1], m);
            Some(OutlineBox {
                rect: [
                    ax + x0 as f32,
                    ay + y0 as f32,
                    bx + x0 as f32,
                    by + y0 as f32,
                ],
                n,
            })
        } else {
            None
        };
        self.hx[x0..x1].fill(0);
        self.hy[y0..y1].fill(0);
        out
    }

    /// [`Self::robust_box`] from `seed`, then again inside the box grown by `rel` / `abs_px`, until
    /// the box stops changing by more than half a pixel (at most `rounds` boxes): a seed that holds
    /// only part of the object grows to all of it, one that holds background shrinks to the object.
    pub fn settle(
        &mut self,
        sites: &[u32],
        seed: [f32; 4],
        q: f32,
        min_n: usize,
        rounds: usize,
        grow_by: (f32, f32),
    ) -> Option<OutlineBox> {
        let mut b = self.robust_box(sites, seed, q, min_n)?;
        for _ in 1..rounds {
            let next = self.robust_box(sites, b.grown(grow_by.0, grow_by.1), q, min_n)?;
            let moved = (0..4).any(|k| libm::fabsf(next.rect[k] - b.rect[k]) > 0.5);
            b = next;
            if !moved {
                break;
            }
        }
        Some(b)
    }
}

/// Positions (bin coordinates, bin k spans k − ½ … k + ½) where the cumulative count of `hist`
/// reaches `m` from the low end and from the high end.
fn quantile_pair(hist: &[u32], m: f32) -> (f32, f32) {
    let find = |it: &mut dyn Iterator<Item = (usize, u32)>| -> f32 {
        let mut cum = 0.0f32;
        for (k, c) in it {
            if c == 0 {
                continue;
            }
            let c = c as f32;
            if cum + c >= m {
                return k as f32 - 0.5 + (m - cum) / c;
            }
            cum += c;
        }
        0.0
    };
    let lo = find(&mut hist.iter().copied().enumerate());
    let last = hist.len() as f32 - 1.0;
    let hi = last - find(&mut hist.iter().rev().copied().enumerate());
    (lo, hi)
}

/// The image coordinate of the ray bisecting the rays through `a` and `b` (px), for a pinhole with
/// focal length `f` (px) and principal point `c` (px): the silhouette centre undistorted by
/// perspective.
pub fn bisect(a: f64, b: f64, f: f64, c: f64) -> f64 {
    let ta = libm::atan((a - c) / f);
    let tb = libm::atan((b - c) / f);
    c + f * libm::tan(0.5 * (ta + tb))
}

/// A constant-velocity Kalman filter of one coordinate (px, px/s) under white acceleration noise.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cv1 {
    /// Position, px.
    pub x: f64,
    /// Velocity, px/s.
    pub v: f64,
    /// Covariance `[[pxx, pxv], [pxv, pvv]]`.
    p: [f64; 3],
}

impl Cv1 {
    /// A filter at `x` (variance `r`, px²) with unknown velocity (variance `v_var`, px²/s²).
    pub const fn new(x: f64, r: f64, v_var: f64) -> Self {
        Self {
            x,
            v: 0.0,
            p: [r, 0.0, v_var],
        }
    }

    /// Advances by `dt` s with acceleration spectral density `q` (px²/s³).
    pub fn predict(&mut self, dt: f64, q: f64) {
        let [a, b, c] = self.p;
        self.x += self.v * dt;
        let dt2 = dt * dt;
        self.p = [
            a + 2.0 * dt * b + dt2 * c + q * dt2 * dt / 3.0,
            b + dt * c + q * dt2 / 2.0,
            c + q * dt,
        ];
    }

    /// Normalised innovation² of a measurement `z` with variance `r`.
    pub fn nis(&self, z: f64, r: f64) -> f64 {
        let e = z - self.x;
        e * e / (self.p[0] + r)
    }

    /// Fuses a measurement `z` (px) of variance `r` (px²).
    pub fn update(&mut self, z: f64, r: f64) {
        let [a, b, c] = self.p;
        let s = a + r;
        let (ka, kb) = (a / s, b / s);
        let e = z - self.x;
        self.x += ka * e;
        self.v += kb * e;
        self.p = [(1.0 - ka) * a, (1.0 - ka) * b, c - kb * b];
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn box_of_a_filled_rectangle_and_bisector() {
        let (w, h) = (40, 30);
        let mut sites = Vec::new();
        for y in 10..=19 {
            for x in 5..=24 {
                sites.push((y * w + x) as u32);
            }
        }
        // A far stray site outside the grown seed does not matter.
        sites.push((29 * w + 39) as u32);
        let mut o = Outliner::new(w, h);
        let b = o
            .settle(&sites, [8.0, 12.0, 12.0, 14.0], 0.0, 4, 6, (0.5, 3.0))
            .unwrap();
        assert_eq!(b.n, 200);
        // Quantile 0: the edges of the outer pixels.
        assert!(
            (b.rect[0] - 4.5).abs() < 1e-4 && (b.rect[2] - 24.5).abs() < 1e-4,
            "{b:?}"
        );
        assert!(
            (b.rect[1] - 9.5).abs() < 1e-4 && (b.rect[3] - 19.5).abs() < 1e-4,
            "{b:?}"
        );
        // The histograms are cleared for the next call.
        assert!(o.hx.iter().all(|&v| v == 0) && o.hy.iter().all(|&v| v == 0));
        // Symmetric angles about the optical axis bisect to the principal point.
        assert!((bisect(-30.0, 30.0, 100.0, 0.0)).abs() < 1e-12);
        // Off axis the bisector lies inside the pixel midpoint.
        let m = bisect(100.0, 200.0, 300.0, 0.0);
        assert!(m < 150.0 && m > 140.0, "{m}");
    }

    #[test]
    fn kalman_follows_a_ramp() {
        let mut f = Cv1::new(0.0, 1.0, 1e6);
        for k in 1..200 {
            f.predict(0.002, 1e4);
            f.update(100.0 * 0.002 * f64::from(k), 0.25);
        }
        assert!((f.v - 100.0).abs() < 5.0, "{f:?}");
        assert!((f.x - 100.0 * 0.002 * 199.0).abs() < 0.1, "{f:?}");
    }
}
