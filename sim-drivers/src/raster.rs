//! The simulator's shading rasterizer: perspective-correct, sub-pixel exact, supersampled.
//!
//! Pixel (i, j) covers `[i − 0.5, i + 0.5) × [j − 0.5, j + 0.5)` (its centre at integer coordinates).
//! Each pixel holds `spp` samples on a rank-1 lattice (every sample its own row and column, so an edge
//! sweeping across a pixel changes its value in `spp` steps). Samples not covered by any triangle show
//! the background. Shared edges follow the top-left rule, so no sample is drawn twice or missed.

use nalgebra::{Matrix3, Vector3};
use posestreamer_hal::StereoCalib;

use crate::config::LightingParams;
use crate::scene::{sticker_albedo, RenderMesh};

/// Triangles with a vertex closer than this to the eye are skipped (no near-plane clipping), metres.
pub const NEAR_M: f64 = 0.01;

/// A rectangle of pixels, `x0..x1` × `y0..y1` (exclusive ends).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Rect {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

impl Rect {
    pub const fn width(&self) -> u32 {
        self.x1 - self.x0
    }
    pub const fn height(&self) -> u32 {
        self.y1 - self.y0
    }
    pub const fn area(&self) -> usize {
        self.width() as usize * self.height() as usize
    }
    pub fn union(a: Option<Self>, b: Option<Self>) -> Option<Self> {
        match (a, b) {
            (Some(a), Some(b)) => Some(Self {
                x0: a.x0.min(b.x0),
                y0: a.y0.min(b.y0),
                x1: a.x1.max(b.x1),
                y1: a.y1.max(b.y1),
            }),
            (a, None) => a,
            (None, b) => b,
        }
    }
    pub const fn intersects(&self, o: &Self) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
    pub const fn full(w: u32, h: u32) -> Self {
        Self {
            x0: 0,
            y0: 0,
            x1: w,
            y1: h,
        }
    }
}

/// One mesh placed in the scene: `p_eye = rot · p_obj + trans` (eye frame, metres).
pub(crate) struct Instance<'a> {
    pub mesh: &'a RenderMesh,
    pub rot: Matrix3<f64>,
    pub trans: Vector3<f64>,
    /// Value written in mask mode.
    pub mask_value: f32,
}

/// What a render writes per pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Mode {
    /// Shaded linear radiance.
    Shaded,
    /// Coverage-weighted `mask_value` of each instance, background 0 (no shading).
    Mask,
}

/// Lighting constants resolved for one render.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Light {
    pub dir: Vector3<f64>,
    pub ambient: f64,
    pub diffuse: f64,
    pub specular: f64,
    pub shininess: f64,
}

impl Light {
    pub fn new(l: &LightingParams) -> Self {
        let d = Vector3::from(l.light_dir_cam);
        let n = d.norm();
        Self {
            dir: if n > 0.0 {
                d / n
            } else {
                Vector3::new(0.0, 0.0, -1.0)
            },
            ambient: l.ambient,
            diffuse: l.diffuse,
            specular: l.specular,
            shininess: l.shininess,
        }
    }
}

/// The rasterizer with its sample buffers (grown on demand, reused across renders).
pub(crate) struct Raster {
    spp: usize,
    offsets: Vec<[f32; 2]>,
    inv_z: Vec<f32>,
    col: Vec<[f32; 3]>,
}

/// Rank-1 lattice of `n` points in the unit square, every point its own row and column.
fn lattice(n: usize) -> Vec<[f32; 2]> {
    if n == 1 {
        return vec![[0.5, 0.5]];
    }
    let gcd = |mut a: usize, mut b: usize| {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    let mut g = ((n as f64) * 0.618_034).round() as usize;
    while gcd(g, n) != 1 {
        g += 1;
    }
    (0..n)
        .map(|k| {
            [
                (k as f32 + 0.5) / n as f32,
                (((k * g) % n) as f32 + 0.5) / n as f32,
            ]
        })
        .collect()
}

/// A triangle projected to the region's pixel frame.
struct ScreenTri {
    p: [[f32; 2]; 3],
    inv_z: [f32; 3],
}

impl Raster {
    pub fn new(spp: u32) -> Self {
        let spp = spp.clamp(1, 64) as usize;
        Self {
            spp,
            offsets: lattice(spp),
            inv_z: Vec::new(),
            col: Vec::new(),
        }
    }

    /// Pixel bounding box of the instances in an eye (`None` when nothing is in view), padded by 1 px.
    pub fn bbox(calib: &StereoCalib, instances: &[Instance<'_>]) -> Option<Rect> {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for inst in instances {
            for p in &inst.mesh.positions {
                let q = inst.rot * Vector3::from(*p) + inst.trans;
                if q.z < NEAR_M {
                    continue;
                }
                let u = calib.fx * q.x / q.z + calib.cx;
                let v = calib.fy * q.y / q.z + calib.cy;
                x0 = x0.min(u);
                y0 = y0.min(v);
                x1 = x1.max(u);
                y1 = y1.max(v);
            }
        }
        if x0 > x1 {
            return None;
        }
        let (w, h) = (f64::from(calib.width), f64::from(calib.height));
        let lo = |a: f64, m: f64| (a - 1.5).floor().clamp(0.0, m) as u32;
        let hi = |a: f64, m: f64| (a + 2.5).ceil().clamp(0.0, m) as u32;
        let r = Rect {
            x0: lo(x0, w),
            y0: lo(y0, h),
            x1: hi(x1, w),
            y1: hi(y1, h),
        };
        (r.x1 > r.x0 && r.y1 > r.y0).then_some(r)
    }

    /// Renders `region` of an eye into `out` (row-major, region-sized, linear RGB).
    ///
    /// `bg` is the eye's full-frame background radiance; it is multiplied by `bg_scale`. Radiance of
    /// the instances is multiplied by `illum`.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &mut self,
        calib: &StereoCalib,
        instances: &[Instance<'_>],
        light: &Light,
        illum: f32,
        mode: Mode,
        region: Rect,
        bg: &[[f32; 3]],
        bg_scale: f32,
        out: &mut Vec<[f32; 3]>,
    ) {
        let (rw, rh) = (region.width() as usize, region.height() as usize);
        let n = rw * rh * self.spp;
        self.inv_z.clear();
        self.inv_z.resize(n, 0.0);
        if self.col.len() < n {
            self.col.resize(n, [0.0; 3]);
        }
        for inst in instances {
            self.draw_instance(calib, inst, light, illum, mode, region);
        }
        // Resolve: covered samples' colours, the rest background.
        out.clear();
        out.reserve(rw * rh);
        let width = calib.width as usize;
        let inv_spp = 1.0 / self.spp as f32;
        for y in 0..rh {
            for x in 0..rw {
                let base = (y * rw + x) * self.spp;
                let b = if mode == Mode::Shaded {
                    let b = bg[(y + region.y0 as usize) * width + x + region.x0 as usize];
                    [b[0] * bg_scale, b[1] * bg_scale, b[2] * bg_scale]
                } else {
                    [0.0; 3]
                };
                let mut s = [0.0f32; 3];
                for k in 0..self.spp {
                    let c = if self.inv_z[base + k] > 0.0 {
                        self.col[base + k]
                    } else {
                        b
                    };
                    s[0] += c[0];
                    s[1] += c[1];
                    s[2] += c[2];
                }
                out.push([s[0] * inv_spp, s[1] * inv_spp, s[2] * inv_spp]);
            }
        }
    }

    fn draw_instance(
        &mut self,
        calib: &StereoCalib,
        inst: &Instance<'_>,
        light: &Light,
        illum: f32,
        mode: Mode,
        region: Rect,
    ) {
        let mesh = inst.mesh;
        let cam: Vec<Vector3<f64>> = mesh
            .positions
            .iter()
            .map(|p| inst.rot * Vector3::from(*p) + inst.trans)
            .collect();
        for tri in &mesh.tris {
            let q = tri.v.map(|i| cam[i as usize]);
            if q.iter().any(|p| p.z < NEAR_M) {
                continue;
            }
            let n = inst.rot * Vector3::from(tri.normal.map(f64::from));
            let centroid = (q[0] + q[1] + q[2]) / 3.0;
            if n.dot(&centroid) >= 0.0 {
                continue; // back face
            }
            let (d, s) = if mode == Mode::Shaded {
                let view = -centroid.normalize();
                let ndl = n.dot(&light.dir).max(0.0);
                let h = (light.dir + view).normalize();
                let spec = if ndl > 0.0 {
                    light.specular * n.dot(&h).max(0.0).powf(light.shininess)
                } else {
                    0.0
                };
                (
                    (light.ambient + light.diffuse * ndl) as f32 * illum,
                    spec as f32 * illum,
                )
            } else {
                (0.0, 0.0)
            };
            let st = ScreenTri {
                p: q.map(|p| {
                    [
                        (calib.fx * p.x / p.z + calib.cx - f64::from(region.x0)) as f32,
                        (calib.fy * p.y / p.z + calib.cy - f64::from(region.y0)) as f32,
                    ]
                }),
                inv_z: q.map(|p| (1.0 / p.z) as f32),
            };
            self.fill(&st, tri, d, s, mode, inst.mask_value, region);
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn fill(
        &mut self,
        st: &ScreenTri,
        tri: &crate::scene::RenderTri,
        diffuse: f32,
        spec: f32,
        mode: Mode,
        mask_value: f32,
        region: Rect,
    ) {
        let [a, mut b, mut c] = st.p;
        let mut iz = st.inv_z;
        let mut albedo = tri.albedo;
        let mut uv = tri.uv;
        let mut area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if area.abs() < 1e-12 {
            return;
        }
        if area < 0.0 {
            core::mem::swap(&mut b, &mut c);
            iz.swap(1, 2);
            albedo.swap(1, 2);
            uv.swap(1, 2);
            area = -area;
        }
        let (rw, rh) = (region.width() as i64, region.height() as i64);
        // Pixel i spans [i - 0.5, i + 0.5).
        let minx = a[0].min(b[0]).min(c[0]);
        let maxx = a[0].max(b[0]).max(c[0]);
        let miny = a[1].min(b[1]).min(c[1]);
        let maxy = a[1].max(b[1]).max(c[1]);
        let px0 = ((minx + 0.5).floor() as i64).max(0);
        let px1 = ((maxx + 0.5).floor() as i64).min(rw - 1);
        let py0 = ((miny + 0.5).floor() as i64).max(0);
        let py1 = ((maxy + 0.5).floor() as i64).min(rh - 1);
        if px0 > px1 || py0 > py1 {
            return;
        }
        // Edge e_k(p) = (v1 − v0) × (p − v0), positive inside for a counter-clockwise (y-down) triangle;
        // edge k is opposite vertex k.
        let verts = [a, b, c];
        let mut ea = [0.0f32; 3];
        let mut eb = [0.0f32; 3];
        let mut ec = [0.0f32; 3];
        let mut top_left = [false; 3];
        for k in 0..3 {
            let v0 = verts[(k + 1) % 3];
            let v1 = verts[(k + 2) % 3];
            // e(x, y) = ea·x + eb·y + ec
            ea[k] = -(v1[1] - v0[1]);
            eb[k] = v1[0] - v0[0];
            ec[k] = (v1[1] - v0[1]) * v0[0] - (v1[0] - v0[0]) * v0[1];
            let (dx, dy) = (v1[0] - v0[0], v1[1] - v0[1]);
            // y down, counter-clockwise on screen: a top edge is horizontal with dx < 0 ... use the
            // standard rule for this orientation: top edge dy == 0 && dx > 0 is not ours; pick one
            // consistent convention so shared edges are owned by exactly one side.
            top_left[k] = (dy == 0.0 && dx < 0.0) || dy > 0.0;
        }
        let inv_area = 1.0 / area;
        let spp = self.spp;
        let offs = &self.offsets;
        let half_extent: [f32; 3] = core::array::from_fn(|k| 0.5 * (ea[k].abs() + eb[k].abs()));
        let flat = tri.flat && !tri.stickers;
        let flat_col = [
            albedo[0][0] * diffuse + spec,
            albedo[0][1] * diffuse + spec,
            albedo[0][2] * diffuse + spec,
        ];
        for py in py0..=py1 {
            let cy = py as f32;
            for px in px0..=px1 {
                let cx = px as f32;
                let ce: [f32; 3] = core::array::from_fn(|k| ea[k] * cx + eb[k] * cy + ec[k]);
                if (0..3).any(|k| ce[k] < -half_extent[k]) {
                    continue; // pixel wholly outside an edge
                }
                let base = (py as usize * rw as usize + px as usize) * spp;
                for (s, o) in offs.iter().enumerate() {
                    let sx = cx - 0.5 + o[0];
                    let sy = cy - 0.5 + o[1];
                    let mut inside = true;
                    let mut w = [0.0f32; 3];
                    for k in 0..3 {
                        let e = ea[k] * sx + eb[k] * sy + ec[k];
                        if e < 0.0 || (e == 0.0 && !top_left[k]) {
                            inside = false;
                            break;
                        }
                        w[k] = e * inv_area;
                    }
                    if !inside {
                        continue;
                    }
                    let z = w[0] * iz[0] + w[1] * iz[1] + w[2] * iz[2];
                    let slot = base + s;
                    if z <= self.inv_z[slot] {
                        continue;
                    }
                    self.inv_z[slot] = z;
                    self.col[slot] = if mode == Mode::Mask {
                        [mask_value; 3]
                    } else if flat {
                        flat_col
                    } else {
                        // Perspective-correct weights.
                        let inv = 1.0 / z;
                        let pw = [w[0] * iz[0] * inv, w[1] * iz[1] * inv, w[2] * iz[2] * inv];
                        let mut al = [0.0f32; 3];
                        for (k, alb) in albedo.iter().enumerate() {
                            al[0] += pw[k] * alb[0];
                            al[1] += pw[k] * alb[1];
                            al[2] += pw[k] * alb[2];
                        }
                        if tri.stickers {
                            let u = pw[0] * uv[0][0] + pw[1] * uv[1][0] + pw[2] * uv[2][0];
                            let v = pw[0] * uv[0][1] + pw[1] * uv[1][1] + pw[2] * uv[2][1];
                            al = sticker_albedo([u, v], al);
                        }
                        [
                            al[0] * diffuse + spec,
                            al[1] * diffuse + spec,
                            al[2] * diffuse + spec,
                        ]
                    };
                }
            }
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::scene::occluder_mesh;
    use proptest::prelude::*;

    const CALIB: StereoCalib = crate::config::DEFAULT_CALIB;

    #[test]
    fn lattice_has_distinct_rows_and_columns() {
        for n in [4, 8, 9, 16] {
            let l = lattice(n);
            let mut xs: Vec<_> = l.iter().map(|p| (p[0] * n as f32) as usize).collect();
            let mut ys: Vec<_> = l.iter().map(|p| (p[1] * n as f32) as usize).collect();
            xs.sort_unstable();
            ys.sort_unstable();
            xs.dedup();
            ys.dedup();
            assert_eq!((xs.len(), ys.len()), (n, n));
        }
    }

    proptest! {
        /// A board split into two triangles covers its area exactly once: the mask sum equals the
        /// projected area to within the sampling error, and no pixel exceeds full coverage.
        #[test]
        fn shared_edges_are_drawn_once(x in -0.05f64..0.05, y in -0.05f64..0.05, w in 0.01f64..0.05) {
            let mesh = occluder_mesh([w, w * 0.7], [0.5; 3]);
            let inst = Instance { mesh: &mesh, rot: Matrix3::identity(),
                trans: Vector3::new(x, y, 0.5), mask_value: 1.0 };
            let mut r = Raster::new(16);
            let region = Rect::full(CALIB.width, CALIB.height);
            let bg = vec![[0.0; 3]; region.area()];
            let mut out = Vec::new();
            r.render(&CALIB, &[inst], &Light::new(&LightingParams::default()), 1.0, Mode::Mask,
                region, &bg, 1.0, &mut out);
            let sum: f64 = out.iter().map(|p| f64::from(p[0])).sum();
            let area = (w * CALIB.fx / 0.5) * (w * 0.7 * CALIB.fy / 0.5);
            prop_assert!(out.iter().all(|p| p[0] <= 1.0 + 1e-6));
            let perimeter = 2.0 * (w + w * 0.7) * CALIB.fx / 0.5;
            prop_assert!((sum - area).abs() < 0.05 * perimeter + 0.5, "{sum} vs {area}");
        }
    }
}
