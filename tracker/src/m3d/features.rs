//! Shi–Tomasi feature selection (minimum eigenvalue of the 3×3-summed structure tensor), spread over
//! the image with a minimum distance, in fixed buffers.

use super::image::GrayView;
use alloc::vec;
use alloc::vec::Vec;

/// Keep corners whose response is at least this share of the strongest one (OpenCV's `qualityLevel`).
pub const QUALITY_LEVEL: f32 = 0.01;
/// Points per distance-grid cell; with cells of `min_distance` side at most 4 points fit one cell.
const CELL_SLOTS: usize = 4;
/// Marks an empty slot of the distance grid.
const EMPTY: u16 = u16::MAX;

/// A Shi–Tomasi detector for images of one size.
#[derive(Clone, Debug)]
pub struct Detector {
    width: usize,
    height: usize,
    /// The gradient products of the last three image rows (row `y` at `y % 3`), for the
    /// full-image pass's 3×3 sums: 36 bytes a column instead of 16 bytes a pixel of full maps.
    gxx: Vec<f32>,
    gxy: Vec<f32>,
    gyy: Vec<f32>,
    candidates: Vec<(f32, u32)>,
    cell_best: Vec<(f32, u32)>,
    grid: Vec<[u16; CELL_SLOTS]>,
    /// One bit per pixel: scored already in this call (a window's sites repeat pixels).
    scored: Vec<u64>,
    points: Vec<[f32; 2]>,
    cell: f32,
    gw: usize,
    gh: usize,
}

impl Detector {
    /// A detector for `width × height` images spacing features `min_distance_px` (≥ 1) apart and
    /// holding up to `capacity` points (existing + new); allocates once.
    pub fn new(width: usize, height: usize, min_distance_px: f32, capacity: usize) -> Self {
        let cell = min_distance_px.max(1.0);
        let gw = (width as f32 / cell) as usize + 1;
        let gh = (height as f32 / cell) as usize + 1;
        let n = width * height;
        Self {
            width,
            height,
            gxx: vec![0.0; 3 * width],
            gxy: vec![0.0; 3 * width],
            gyy: vec![0.0; 3 * width],
            candidates: Vec::with_capacity(gw * gh),
            cell_best: vec![(0.0, 0); gw * gh],
            grid: vec![[EMPTY; CELL_SLOTS]; gw * gh],
            scored: vec![0; n.div_ceil(64)],
            points: Vec::with_capacity(capacity),
            cell,
            gw,
            gh,
        }
    }

    /// Appends to `out` (up to its capacity) the strongest corners of `img` that lie at least
    /// `border_px` from the image edge and at least the minimum distance from each other and from
    /// every point of `existing`; returns how many it added. Only `img`'s size must match.
    pub fn detect(
        &mut self,
        img: &GrayView<'_>,
        existing: &[[f32; 2]],
        border_px: usize,
        out: &mut Vec<[f32; 2]>,
    ) -> usize {
        self.detect_at(img, None, existing, border_px, out)
    }

    /// [`Detector::detect`], scoring only the pixels `sites` (row-major indices, e.g. where events
    /// fired) when given: the cost is then proportional to the sites, not the image.
    pub fn detect_at(
        &mut self,
        img: &GrayView<'_>,
        sites: Option<&[u32]>,
        existing: &[[f32; 2]],
        border_px: usize,
        out: &mut Vec<[f32; 2]>,
    ) -> usize {
        if img.width != self.width || img.height != self.height {
            return 0;
        }
        let (w, h) = (self.width, self.height);
        let border = border_px.max(2);
        if w <= 2 * border || h <= 2 * border {
            return 0;
        }
        // Per cell, the strongest pixel; then keep those above the quality level.
        self.cell_best.fill((0.0, 0));
        match sites {
            None => self.best_per_cell(img, border),
            Some(sites) => {
                for &i in sites {
                    let (x, y) = (i as usize % w, i as usize / w);
                    if x < border || y < border || x >= w - border || y >= h - border {
                        continue;
                    }
                    // A repeat scores the same and cannot beat itself (the test is strict).
                    let (word, bit) = (i as usize / 64, 1u64 << (i % 64));
                    if self.scored[word] & bit != 0 {
                        continue;
                    }
                    self.scored[word] |= bit;
                    let r = point_response(img, x, y);
                    let (gx, gy) = self.cell_of([x as f32, y as f32]);
                    let c = &mut self.cell_best[gy * self.gw + gx];
                    if r > c.0 {
                        *c = (r, i);
                    }
                }
                for &i in sites {
                    if let Some(word) = self.scored.get_mut(i as usize / 64) {
                        *word = 0;
                    }
                }
            }
        }
        self.candidates.clear();
        let mut best_all = 0.0f32;
        for &c in &self.cell_best {
            if c.0 > 0.0 && self.candidates.len() < self.candidates.capacity() {
                self.candidates.push(c);
                best_all = best_all.max(c.0);
            }
        }
        let floor = best_all * QUALITY_LEVEL;
        self.candidates.retain(|c| c.0 >= floor);
        // Strongest first; ties by pixel index so the order is deterministic.
        self.candidates
            .sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        for c in &mut self.grid {
            *c = [EMPTY; CELL_SLOTS];
        }
        self.points.clear();
        for &p in existing {
            self.insert(p);
        }
        let mut added = 0;
        for i in 0..self.candidates.len() {
            if out.len() >= out.capacity() || self.points.len() >= self.points.capacity() {
                break;
            }
            let idx = self.candidates[i].1 as usize;
            let p = [(idx % w) as f32, (idx / w) as f32];
            if self.is_free(p) {
                self.insert(p);
                out.push(p);
                added += 1;
            }
        }
        added
    }

    /// The full-image pass: each cell's strongest minimum-eigenvalue response (Sobel gradients,
    /// 3×3 box sum) over the pixels `border` from the edge, row by row.
    fn best_per_cell(&mut self, img: &GrayView<'_>, border: usize) {
        let (w, h) = (self.width, self.height);
        self.gradient_products(img, border - 1, border);
        self.gradient_products(img, border, border);
        for y in border..h - border {
            self.gradient_products(img, y + 1, border);
            // The rows y − 1, y, y + 1 in the sums' order (above first).
            let rows = [(y - 1) % 3, y % 3, (y + 1) % 3].map(|k| k * w);
            for x in border..w - border {
                let (mut a, mut b, mut c) = (0.0f32, 0.0f32, 0.0f32);
                for i in rows {
                    for xx in x - 1..=x + 1 {
                        a += self.gxx[i + xx];
                        b += self.gxy[i + xx];
                        c += self.gyy[i + xx];
                    }
                }
                let r = min_eigenvalue(a, b, c);
                let (gx, gy) = self.cell_of([x as f32, y as f32]);
                let best = &mut self.cell_best[gy * self.gw + gx];
                if r > best.0 {
                    *best = (r, (y * w + x) as u32);
                }
            }
        }
    }

    /// The Sobel gradient products of image row `y` (1 ≤ y < height − 1), for the columns
    /// `border − 1 ..= width − border`, into the row slot `y % 3`.
    fn gradient_products(&mut self, img: &GrayView<'_>, y: usize, border: usize) {
        let w = self.width;
        let d = img.data;
        let (r0, r1, r2) = (
            &d[(y - 1) * w..y * w],
            &d[y * w..(y + 1) * w],
            &d[(y + 1) * w..(y + 2) * w],
        );
        let slot = (y % 3) * w;
        for x in border - 1..w - border + 1 {
            let px = |r: &[u8], i: usize| f32::from(r[i]);
            let gx = (px(r0, x + 1) - px(r0, x - 1))
                + 2.0 * (px(r1, x + 1) - px(r1, x - 1))
                + (px(r2, x + 1) - px(r2, x - 1));
            let gy = (px(r2, x - 1) - px(r0, x - 1))
                + 2.0 * (px(r2, x) - px(r0, x))
                + (px(r2, x + 1) - px(r0, x + 1));
            self.gxx[slot + x] = gx * gx;
            self.gxy[slot + x] = gx * gy;
            self.gyy[slot + x] = gy * gy;
        }
    }

    fn cell_of(&self, p: [f32; 2]) -> (usize, usize) {
        let gx = ((p[0].max(0.0) / self.cell) as usize).min(self.gw - 1);
        let gy = ((p[1].max(0.0) / self.cell) as usize).min(self.gh - 1);
        (gx, gy)
    }

    fn is_free(&self, p: [f32; 2]) -> bool {
        let (gx, gy) = self.cell_of(p);
        let d2 = self.cell * self.cell;
        for cy in gy.saturating_sub(1)..=(gy + 1).min(self.gh - 1) {
            for cx in gx.saturating_sub(1)..=(gx + 1).min(self.gw - 1) {
                for &s in &self.grid[cy * self.gw + cx] {
                    if s == EMPTY {
                        break;
                    }
                    let q = self.points[usize::from(s)];
                    let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
                    if dx * dx + dy * dy < d2 {
                        return false;
                    }
                }
            }
        }
        true
    }

    fn insert(&mut self, p: [f32; 2]) {
        if self.points.len() >= self.points.capacity() {
            return;
        }
        let (gx, gy) = self.cell_of(p);
        let id = self.points.len() as u16;
        self.points.push(p);
        if let Some(slot) = self.grid[gy * self.gw + gx]
            .iter_mut()
            .find(|s| **s == EMPTY)
        {
            *slot = id;
        }
    }
}

/// Minimum eigenvalue of the Sobel structure tensor summed over the 3×3 block around (x, y)
/// (the same value the full-image pass computes there); (x, y) must be ≥ 2 px from the edge.
fn point_response(img: &GrayView<'_>, x: usize, y: usize) -> f32 {
    let w = img.width;
    let d = img.data;
    let px = |xx: usize, yy: usize| f32::from(d[yy * w + xx]);
    let (mut a, mut b, mut c) = (0.0f32, 0.0f32, 0.0f32);
    for yy in y - 1..=y + 1 {
        for xx in x - 1..=x + 1 {
            let gx = (px(xx + 1, yy - 1) - px(xx - 1, yy - 1))
                + 2.0 * (px(xx + 1, yy) - px(xx - 1, yy))
                + (px(xx + 1, yy + 1) - px(xx - 1, yy + 1));
            let gy = (px(xx - 1, yy + 1) - px(xx - 1, yy - 1))
                + 2.0 * (px(xx, yy + 1) - px(xx, yy - 1))
                + (px(xx + 1, yy + 1) - px(xx + 1, yy - 1));
            a += gx * gx;
            b += gx * gy;
            c += gy * gy;
        }
    }
    min_eigenvalue(a, b, c)
}

/// The smaller eigenvalue of the symmetric 2 × 2 matrix `[a b; b c]` (the Shi–Tomasi response
/// of a summed structure tensor).
#[inline]
fn min_eigenvalue(a: f32, b: f32, c: f32) -> f32 {
    let disc = libm::sqrtf((a - c) * (a - c) + 4.0 * b * b);
    0.5 * (a + c - disc)
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn finds_the_corners_of_squares_with_spacing() {
        let (w, h) = (80usize, 60usize);
        let mut img = vec![20u8; w * h];
        for y in 20..40 {
            for x in 30..50 {
                img[y * w + x] = 220;
            }
        }
        let view = GrayView {
            width: w,
            height: h,
            data: &img,
        };
        let mut det = Detector::new(w, h, 5.0, 16);
        let mut out = Vec::with_capacity(16);
        let n = det.detect(&view, &[], 4, &mut out);
        assert!(n >= 4, "{out:?}");
        for c in [[30.0, 20.0], [49.0, 20.0], [30.0, 39.0], [49.0, 39.0]] {
            assert!(
                out.iter()
                    .any(|p| (p[0] - c[0]).abs() <= 1.5 && (p[1] - c[1]).abs() <= 1.5),
                "corner {c:?} missing from {out:?}"
            );
        }
        for (i, a) in out.iter().enumerate() {
            for b in &out[i + 1..] {
                assert!((a[0] - b[0]).hypot(a[1] - b[1]) >= 5.0);
            }
        }
        // Scoring only given sites gives the same corners when the sites cover them.
        let sites: Vec<u32> = (0..(w * h) as u32).collect();
        let mut out_sites = Vec::with_capacity(16);
        det.detect_at(&view, Some(&sites), &[], 4, &mut out_sites);
        assert_eq!(out_sites, out);
        // Existing points block their neighbourhood.
        let mut out2 = Vec::with_capacity(16);
        det.detect(&view, &out, 4, &mut out2);
        for p in &out2 {
            assert!(out.iter().all(|q| (p[0] - q[0]).hypot(p[1] - q[1]) >= 5.0));
        }
    }

    #[test]
    fn the_full_image_pass_scores_every_pixel_as_a_site_would() {
        // A textured image: many corners of every strength.
        let (w, h) = (97usize, 71usize);
        let mut state = 0x2545_f491_u32;
        let img: Vec<u8> = (0..w * h)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                (state >> 24) as u8
            })
            .collect();
        let view = GrayView {
            width: w,
            height: h,
            data: &img,
        };
        let mut det = Detector::new(w, h, 3.0, 200);
        let mut full = Vec::with_capacity(200);
        det.detect(&view, &[], 4, &mut full);
        let sites: Vec<u32> = (0..(w * h) as u32).collect();
        let mut at_sites = Vec::with_capacity(200);
        det.detect_at(&view, Some(&sites), &[], 4, &mut at_sites);
        assert!(full.len() > 100, "{}", full.len());
        assert_eq!(full, at_sites);
    }
}
