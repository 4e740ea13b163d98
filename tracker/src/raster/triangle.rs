//! The triangle core: fixed-point edge functions with the top-left fill rule, and polygon clipping
//! against planes in camera space.
//!
//! Screen coordinates here are pixels relative to the render target, x right, y down, with the centre
//! of pixel (0, 0) at (0, 0). Vertices are snapped to [`SUBPIXEL_BITS`] fractional bits; a pixel is
//! covered when its centre is inside the triangle, or exactly on a top or left edge. Two triangles
//! that share an edge (same snapped end points) therefore never both cover, nor both miss, a pixel
//! centre on it.

/// Fractional bits of the fixed-point vertex coordinates (1/256 px).
pub const SUBPIXEL_BITS: u32 = 8;
/// One pixel in fixed point.
pub const SUBPIXEL_ONE: i64 = 1 << SUBPIXEL_BITS;
/// Most vertices a clipped triangle can have (3 + one per clipping plane).
pub const MAX_CLIPPED_VERTICES: usize = 9;

/// A vertex ready to rasterize: snapped screen position and the reciprocal of its depth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScreenVertex {
    /// x, fixed point (pixels × 256), relative to the target.
    pub x: i64,
    /// y, fixed point (pixels × 256), relative to the target.
    pub y: i64,
    /// 1 / z, 1/metres (perspective-correct depth interpolates linearly in screen space).
    pub inv_z: f32,
}

impl ScreenVertex {
    /// Snaps a screen position in pixels (relative to the target) to fixed point.
    pub fn snap(x_px: f32, y_px: f32, inv_z: f32) -> Self {
        let s = SUBPIXEL_ONE as f32;
        Self {
            x: round_i64(x_px * s),
            y: round_i64(y_px * s),
            inv_z,
        }
    }
}

/// Nearest integer (halves up), saturating; NaN gives 0.
fn round_i64(x: f32) -> i64 {
    let t = f64::from(x) + 0.5;
    let i = t as i64;
    if (i as f64) > t {
        i - 1
    } else {
        i
    }
}

/// One covered pixel: its coordinates and the interpolated 1/z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fragment {
    /// Column in the target.
    pub x: u32,
    /// Row in the target.
    pub y: u32,
    /// Interpolated 1 / depth, 1/metres.
    pub inv_z: f32,
}

struct EdgeFn {
    a: i64,
    b: i64,
    /// Value at the first pixel centre of the bounding box, with the fill-rule bias folded in.
    row_start: i64,
}

impl EdgeFn {
    /// `E(p) = (y0 − y1)(px − x0) + (x1 − x0)(py − y0)`: ≥ 0 inside a positive-area triangle.
    fn new(p0: &ScreenVertex, p1: &ScreenVertex, x: i64, y: i64) -> Self {
        let a = p0.y - p1.y;
        let b = p1.x - p0.x;
        // Top-left rule: a centre exactly on the edge is inside when the inward gradient points
        // right (a left edge) or straight down (a top edge).
        let bias = if a > 0 || (a == 0 && b > 0) { 0 } else { -1 };
        Self {
            a,
            b,
            row_start: a * (x - p0.x) + b * (y - p0.y) + bias,
        }
    }
}

/// Calls `f` for every pixel of a `width × height` target whose centre the triangle covers (top-left
/// rule). Either winding is accepted; zero-area triangles cover nothing. Returns the pixels visited.
pub fn rasterize<F: FnMut(Fragment)>(
    v: [ScreenVertex; 3],
    width: u32,
    height: u32,
    mut f: F,
) -> u32 {
    let [p0, mut p1, mut p2] = v;
    let mut area = (p1.x - p0.x) * (p2.y - p0.y) - (p1.y - p0.y) * (p2.x - p0.x);
    if area == 0 || width == 0 || height == 0 {
        return 0;
    }
    if area < 0 {
        core::mem::swap(&mut p1, &mut p2);
        area = -area;
    }
    let one = SUBPIXEL_ONE;
    // Bounding box of pixel centres, clamped to the target.
    let min_x = p0.x.min(p1.x).min(p2.x);
    let max_x = p0.x.max(p1.x).max(p2.x);
    let min_y = p0.y.min(p1.y).min(p2.y);
    let max_y = p0.y.max(p1.y).max(p2.y);
    let x_lo = ((min_x + one - 1).div_euclid(one)).max(0);
    let x_hi = (max_x.div_euclid(one)).min(i64::from(width) - 1);
    let y_lo = ((min_y + one - 1).div_euclid(one)).max(0);
    let y_hi = (max_y.div_euclid(one)).min(i64::from(height) - 1);
    if x_lo > x_hi || y_lo > y_hi {
        return 0;
    }
    let (sx, sy) = (x_lo * one, y_lo * one);
    // e0 is opposite p0 (edge p1→p2), weight of p0; likewise e1, e2.
    let mut e0 = EdgeFn::new(&p1, &p2, sx, sy);
    let mut e1 = EdgeFn::new(&p2, &p0, sx, sy);
    let mut e2 = EdgeFn::new(&p0, &p1, sx, sy);
    let inv_area = 1.0 / area as f64;
    let (z0, z1, z2) = (
        f64::from(p0.inv_z),
        f64::from(p1.inv_z),
        f64::from(p2.inv_z),
    );
    // 1/z is affine in screen space: its step per pixel along x.
    let dz_dx =
        ((e0.a as f64) * z0 + (e1.a as f64) * z1 + (e2.a as f64) * z2) * inv_area * one as f64;
    let mut count = 0u32;
    let width_px = x_hi - x_lo + 1;
    let inv_step = |a: i64| if a == 0 { 0.0 } else { 1.0 / (a * one) as f64 };
    let inv_steps = [inv_step(e0.a), inv_step(e1.a), inv_step(e2.a)];
    for y in y_lo..=y_hi {
        // The covered span of this row, exactly: each edge's w(k) = w + a·one·k ≥ 0. The bound
        // is estimated in floating point and then corrected with exact integer tests.
        let (mut k_lo, mut k_hi) = (0i64, width_px - 1);
        for (e, inv) in [
            (&e0, inv_steps[0]),
            (&e1, inv_steps[1]),
            (&e2, inv_steps[2]),
        ] {
            let step = e.a * one;
            let w = e.row_start;
            if step > 0 {
                let est = -(w as f64) * inv;
                let mut k = est.clamp(0.0, width_px as f64) as i64;
                while k < width_px && w + step * k < 0 {
                    k += 1;
                }
                while k > 0 && w + step * (k - 1) >= 0 {
                    k -= 1;
                }
                k_lo = k_lo.max(k);
            } else if step < 0 {
                let est = -(w as f64) * inv;
                let mut k = est.clamp(-1.0, (width_px - 1) as f64) as i64;
                while k >= 0 && w + step * k < 0 {
                    k -= 1;
                }
                while k < width_px - 1 && w + step * (k + 1) >= 0 {
                    k += 1;
                }
                k_hi = k_hi.min(k);
            } else if w < 0 {
                k_hi = -1;
            }
        }
        if k_lo <= k_hi {
            let w0 = e0.row_start + e0.a * one * k_lo;
            let w1 = e1.row_start + e1.a * one * k_lo;
            let w2 = e2.row_start + e2.a * one * k_lo;
            let mut inv_z = ((w0 as f64) * z0 + (w1 as f64) * z1 + (w2 as f64) * z2) * inv_area;
            for k in k_lo..=k_hi {
                f(Fragment {
                    x: (x_lo + k) as u32,
                    y: y as u32,
                    inv_z: inv_z as f32,
                });
                inv_z += dz_dx;
            }
            count += (k_hi - k_lo + 1) as u32;
        }
        e0.row_start += e0.b * one;
        e1.row_start += e1.b * one;
        e2.row_start += e2.b * one;
    }
    count
}

/// A plane `n · p + d ≥ 0` (camera frame) that keeps the inside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipPlane {
    /// Normal (not necessarily unit).
    pub n: [f32; 3],
    /// Offset.
    pub d: f32,
}

impl ClipPlane {
    fn eval(&self, p: &[f32; 3]) -> f32 {
        self.n[0] * p[0] + self.n[1] * p[1] + self.n[2] * p[2] + self.d
    }
}

/// A convex polygon in camera space, at most [`MAX_CLIPPED_VERTICES`] vertices.
#[derive(Clone, Copy, Debug)]
pub struct Polygon {
    /// Vertices, camera frame, metres.
    pub v: [[f32; 3]; MAX_CLIPPED_VERTICES],
    /// Number of vertices in use.
    pub len: usize,
}

impl Polygon {
    /// A triangle.
    pub fn triangle(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> Self {
        let mut v = [[0.0; 3]; MAX_CLIPPED_VERTICES];
        v[0] = a;
        v[1] = b;
        v[2] = c;
        Self { v, len: 3 }
    }

    /// Clips against one plane (Sutherland–Hodgman). The intersection on an edge is always computed
    /// from its inside end point, so two polygons sharing that edge get the same new vertex.
    pub fn clip(&mut self, plane: &ClipPlane) {
        if self.len == 0 {
            return;
        }
        let mut out = [[0.0f32; 3]; MAX_CLIPPED_VERTICES];
        let mut n = 0;
        for i in 0..self.len {
            let a = self.v[i];
            let b = self.v[(i + 1) % self.len];
            let (da, db) = (plane.eval(&a), plane.eval(&b));
            let (a_in, b_in) = (da >= 0.0, db >= 0.0);
            if a_in && n < MAX_CLIPPED_VERTICES {
                out[n] = a;
                n += 1;
            }
            if a_in != b_in && n < MAX_CLIPPED_VERTICES {
                let (p, q, dp, dq) = if a_in { (a, b, da, db) } else { (b, a, db, da) };
                let t = dp / (dp - dq);
                out[n] = [
                    p[0] + (q[0] - p[0]) * t,
                    p[1] + (q[1] - p[1]) * t,
                    p[2] + (q[2] - p[2]) * t,
                ];
                n += 1;
            }
        }
        self.v = out;
        self.len = n;
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use proptest::prelude::*;

    fn sv(x: f32, y: f32) -> ScreenVertex {
        ScreenVertex::snap(x, y, 1.0)
    }

    #[test]
    fn axis_aligned_square_covers_exactly_its_pixels() {
        // A square from -0.5 to 3.5 covers the 4x4 pixel centres 0..=3 exactly once.
        let (a, b, c, d) = (sv(-0.5, -0.5), sv(3.5, -0.5), sv(3.5, 3.5), sv(-0.5, 3.5));
        let mut hits = [0u8; 64];
        for tri in [[a, b, c], [a, c, d]] {
            rasterize(tri, 8, 8, |f| hits[(f.y * 8 + f.x) as usize] += 1);
        }
        for y in 0..8 {
            for x in 0..8 {
                let want = u8::from(x < 4 && y < 4);
                assert_eq!(hits[y * 8 + x], want, "pixel {x},{y}");
            }
        }
        // Pixel centres exactly on the edges: x = 0..=3 edges at integer coordinates.
        let (a, b, c, d) = (sv(0.0, 0.0), sv(3.0, 0.0), sv(3.0, 3.0), sv(0.0, 3.0));
        let mut hits = [0u8; 64];
        for tri in [[a, b, c], [a, c, d]] {
            rasterize(tri, 8, 8, |f| hits[(f.y * 8 + f.x) as usize] += 1);
        }
        // Top-left rule: the top row and left column are in, the bottom row and right column out.
        assert_eq!(hits.iter().map(|&h| u32::from(h)).sum::<u32>(), 9);
        assert!(hits.iter().all(|&h| h <= 1));
        assert_eq!(hits[0], 1);
        assert_eq!(hits[3], 0);
    }

    #[test]
    fn clipping_keeps_the_inside_and_shares_new_vertices() {
        let near = ClipPlane {
            n: [0.0, 0.0, 1.0],
            d: -0.1,
        };
        let a = [0.0, 0.0, -1.0];
        let b = [1.0, 0.0, 1.0];
        let c = [0.0, 1.0, 1.0];
        let mut p = Polygon::triangle(a, b, c);
        p.clip(&near);
        assert_eq!(p.len, 4);
        assert!(p.v[..p.len].iter().all(|v| v[2] >= 0.1 - 1e-6));
        // The neighbour across edge a-b, traversed b→a, gets the same intersection point.
        let mut q = Polygon::triangle(b, a, [0.0, -1.0, 1.0]);
        q.clip(&near);
        let shared = p.v[..p.len]
            .iter()
            .find(|v| v[1] == 0.0 && v[2] < 0.5)
            .unwrap();
        assert!(q.v[..q.len].contains(shared));
        let mut gone = Polygon::triangle([0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [0.0, 1.0, -2.0]);
        gone.clip(&near);
        assert_eq!(gone.len, 0);
    }

    proptest! {
        /// A convex polygon cut into a fan from an interior point: every pixel centre is covered at
        /// most once, and every centre strictly inside (by more than the snapping error) exactly once.
        #[test]
        fn shared_edges_have_no_gaps_and_no_double_writes(
            cx in 8.0f32..24.0, cy in 8.0f32..24.0,
            radii in proptest::collection::vec(3.0f32..14.0, 3..12),
            phase in 0.0f32..core::f32::consts::TAU,
            ix in -0.3f32..0.3, iy in -0.3f32..0.3,
        ) {
            const W: u32 = 40;
            let n = radii.len();
            // A star-shaped polygon around (cx, cy), convex enough after sorting by angle.
            let pts: Vec<(f32, f32)> = (0..n).map(|k| {
                let ang = phase + core::f32::consts::TAU * k as f32 / n as f32;
                (cx + radii[k] * libm::cosf(ang), cy + radii[k] * libm::sinf(ang))
            }).collect();
            let centre = sv(cx + ix, cy + iy);
            let mut hits = [0u8; (W * W) as usize];
            for k in 0..n {
                let (x0, y0) = pts[k];
                let (x1, y1) = pts[(k + 1) % n];
                rasterize([centre, sv(x0, y0), sv(x1, y1)], W, W, |f| {
                    hits[(f.y * W + f.x) as usize] += 1;
                });
            }
            for y in 0..W {
                for x in 0..W {
                    let h = hits[(y * W + x) as usize];
                    prop_assert!(h <= 1, "pixel {x},{y} written {h} times");
                    // Inside the union of the fan triangles by a margin from the outer boundary
                    // (points on the inner, shared edges included).
                    let (px, py) = (x as f32, y as f32);
                    let (ax, ay) = (cx + ix, cy + iy);
                    let e = |ux: f32, uy: f32, vx: f32, vy: f32| {
                        let (dx, dy) = (vx - ux, vy - uy);
                        ((px - ux) * dy - (py - uy) * dx) / (dx * dx + dy * dy).sqrt()
                    };
                    let mut inside = false;
                    for k in 0..n {
                        let (x0, y0) = pts[k];
                        let (x1, y1) = pts[(k + 1) % n];
                        let orient = ((x0 - ax) * (y1 - ay) - (y0 - ay) * (x1 - ax)).signum();
                        let inner0 = -orient * e(ax, ay, x0, y0);
                        let outer = -orient * e(x0, y0, x1, y1);
                        let inner1 = -orient * e(x1, y1, ax, ay);
                        if inner0 >= -1e-4 && inner1 >= -1e-4 && outer > 0.01 {
                            inside = true;
                        }
                    }
                    if inside {
                        prop_assert_eq!(h, 1, "gap at pixel {},{}", x, y);
                    }
                }
            }
        }
    }
}
