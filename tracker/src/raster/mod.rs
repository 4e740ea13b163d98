//! CPU software rasterizer: renders a [`Mesh`] at a pose into a caller-owned region of interest.
//!
//! Outputs per pixel of the [`RenderTarget`]: a z-buffer (stored as inverse depth, 1/metres along the
//! camera's z, 0 = empty; [`RenderTarget::depth_at`] gives metres), the id of
//! the visible face (its normal is `mesh.normals()[id]`, object frame), and an edge map of silhouette
//! and crease edges. It also returns [`EdgeSample`]s, points spaced along the visible projected edges,
//! which the render-and-compare scorer and the refinement use (a sparse render).
//!
//! Conventions: the pose maps object to camera (`p_cam = R · p_obj + t`, metres); camera x right, y
//! down, z forward; image pixel (0, 0) has its centre at (0, 0). The target covers image pixels
//! `x0..x0 + width`, `y0..y0 + height` (its [`Roi`]). Triangles: edge functions on vertices snapped to
//! 1/256 px, top-left fill rule, back faces culled, polygons clipped against the near plane and a
//! guard band around the target. No allocation after construction.

pub mod triangle;

use alloc::vec::Vec;
use core::fmt;

use nalgebra::{Isometry3, Matrix3, Vector3};
use posestreamer_hal::StereoCalib;

use crate::model::{Mesh, NO_FACE};
use triangle::{ClipPlane, Polygon, ScreenVertex};

/// Default near plane, metres.
pub const DEFAULT_NEAR_M: f32 = 0.01;
/// Guard band around the target, pixels: triangles are clipped this far outside it.
pub const GUARD_BAND_PX: f32 = 4.0;
/// Empty depth value.
pub const EMPTY_DEPTH: f32 = f32::INFINITY;
/// Edge-map value of a silhouette pixel.
pub const EDGE_SILHOUETTE: u8 = 1;
/// Edge-map value of a crease pixel (not on the silhouette).
pub const EDGE_CREASE: u8 = 2;
/// An edge sample is hidden when the z-buffer is nearer than its depth by more than this, metres.
pub const EDGE_OCCLUSION_TOLERANCE_M: f32 = 0.002;

/// Pinhole intrinsics, pixels (pixel (0, 0) centred at (0, 0)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Focal length x, pixels.
    pub fx: f32,
    /// Focal length y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
}

impl Camera {
    /// The (left) camera of a rectified calibration.
    pub fn from_calib(calib: &StereoCalib) -> Self {
        Self {
            fx: calib.fx as f32,
            fy: calib.fy as f32,
            cx: calib.cx as f32,
            cy: calib.cy as f32,
        }
    }

    /// Projects a camera-frame point (metres) to image pixels; meaningful for z > 0.
    pub fn project(&self, p: [f32; 3]) -> [f32; 2] {
        [
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
        ]
    }

    /// The `side × side` region centred on the projection of camera-frame point `p` (metres,
    /// z > 0): where a render of an object centred at `p` lands.
    pub fn region_around(&self, p: &Vector3<f64>, side: u32) -> Roi {
        let u = f64::from(self.fx) * p.x / p.z + f64::from(self.cx);
        let v = f64::from(self.fy) * p.y / p.z + f64::from(self.cy);
        Roi::centred(u, v, side)
    }
}

/// A rectangle of image pixels: columns `x0..x0 + width`, rows `y0..y0 + height` (may exceed the image).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Roi {
    /// First column, image pixels.
    pub x0: i32,
    /// First row, image pixels.
    pub y0: i32,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

impl Roi {
    /// A `size × size` square whose centre pixel is nearest to `(u, v)` (image pixels).
    pub fn centred(u: f64, v: f64, size: u32) -> Self {
        let half = (size / 2) as i32;
        Self {
            x0: libm::round(u) as i32 - half,
            y0: libm::round(v) as i32 - half,
            width: size,
            height: size,
        }
    }

    /// True when image pixel `(x, y)` lies in the rectangle.
    pub fn contains(&self, x: i32, y: i32) -> bool {
        x >= self.x0
            && y >= self.y0
            && (x - self.x0) < self.width as i32
            && (y - self.y0) < self.height as i32
    }
}

/// Why a render target cannot take a region.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RasterError {
    /// The region is larger than the target's capacity.
    RoiTooLarge {
        /// Requested width × height, pixels.
        requested: (u32, u32),
        /// Capacity width × height, pixels.
        capacity: (u32, u32),
    },
}

impl fmt::Display for RasterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::RoiTooLarge {
                requested,
                capacity,
            } => write!(
                f,
                "render region {}x{} exceeds the target's {}x{}",
                requested.0, requested.1, capacity.0, capacity.1
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for RasterError {}

/// Caller-owned render buffers for a region of interest, sized once.
#[derive(Clone, Debug)]
pub struct RenderTarget {
    roi: Roi,
    capacity: (u32, u32),
    /// Image pixels per buffer pixel along x and y (1 = full resolution).
    scale: u32,
    /// `log2(scale)` when the scale is a power of two: the per-pixel lookups shift instead of
    /// dividing (an integer division costs tens of cycles).
    scale_shift: Option<u32>,
    /// Buffer pixels per row of the current region (`roi.width / scale`, rounded up).
    buffer_width: u32,
    inv_depth: Vec<f32>,
    face: Vec<u32>,
    edges: Vec<u8>,
    /// Rectangle (region pixels, inclusive) written since the last clear; `None` when clean.
    dirty: Option<[u32; 4]>,
}

impl RenderTarget {
    /// Buffers for regions up to `max_width × max_height` pixels; the region starts as that size at (0, 0).
    pub fn new(max_width: u32, max_height: u32) -> Self {
        Self::with_scale(max_width, max_height, 1)
    }

    /// Like [`RenderTarget::new`], but each buffer pixel covers `scale × scale` image pixels (a coarse
    /// mask and z-buffer, e.g. for scoring many hypotheses; edge samples stay at full precision).
    pub fn with_scale(max_width: u32, max_height: u32, scale: u32) -> Self {
        let scale = scale.max(1);
        let n = max_width.div_ceil(scale) as usize * max_height.div_ceil(scale) as usize;
        Self {
            scale,
            scale_shift: scale.is_power_of_two().then(|| scale.trailing_zeros()),
            buffer_width: max_width.div_ceil(scale),
            roi: Roi {
                x0: 0,
                y0: 0,
                width: max_width,
                height: max_height,
            },
            capacity: (max_width, max_height),
            inv_depth: alloc::vec![0.0; n],
            face: alloc::vec![NO_FACE; n],
            edges: alloc::vec![0; n],
            dirty: None,
        }
    }

    /// Moves / resizes the region (image pixels). Buffers are cleared by the next render.
    pub fn set_roi(&mut self, roi: Roi) -> Result<(), RasterError> {
        if roi.width > self.capacity.0
            || roi.height > self.capacity.1
            || roi.width.div_ceil(self.scale) as usize * roi.height.div_ceil(self.scale) as usize
                > self.inv_depth.len()
        {
            return Err(RasterError::RoiTooLarge {
                requested: (roi.width, roi.height),
                capacity: self.capacity,
            });
        }
        if (
            roi.width.div_ceil(self.scale),
            roi.height.div_ceil(self.scale),
        ) != self.buffer_size()
        {
            // A new shape re-lays the buffers: everything is dirty.
            self.inv_depth.fill(0.0);
            self.face.fill(NO_FACE);
            self.edges.fill(0);
            self.dirty = None;
        }
        self.roi = roi;
        self.buffer_width = roi.width.div_ceil(self.scale);
        Ok(())
    }

    /// The region this target covers, image pixels.
    pub fn roi(&self) -> Roi {
        self.roi
    }

    /// Image pixels per buffer pixel.
    pub fn scale(&self) -> u32 {
        self.scale
    }

    /// Buffer width and height, buffer pixels (the region's size divided by the scale, rounded up).
    pub fn buffer_size(&self) -> (u32, u32) {
        (
            self.roi.width.div_ceil(self.scale),
            self.roi.height.div_ceil(self.scale),
        )
    }

    fn len(&self) -> usize {
        let (w, h) = self.buffer_size();
        w as usize * h as usize
    }

    /// Buffer index of image pixel `(x, y)`, or `None` outside the region.
    fn index(&self, x: i32, y: i32) -> Option<usize> {
        if !self.roi.contains(x, y) {
            return None;
        }
        let (bx, by) = (
            self.to_buffer((x - self.roi.x0) as u32),
            self.to_buffer((y - self.roi.y0) as u32),
        );
        Some((by * self.buffer_width + bx) as usize)
    }

    /// Region pixels to buffer pixels along one axis.
    fn to_buffer(&self, v: u32) -> u32 {
        match self.scale_shift {
            Some(k) => v >> k,
            None => v / self.scale,
        }
    }

    /// Clears depth, face ids and edges of the region (only the part the last render touched).
    pub fn clear(&mut self) {
        let Some([x0, y0, x1, y1]) = self.dirty.take() else {
            return;
        };
        let w = self.buffer_size().0 as usize;
        for y in y0 as usize..=y1 as usize {
            let r = y * w + x0 as usize..=y * w + x1 as usize;
            self.inv_depth[r.clone()].fill(0.0);
            self.face[r.clone()].fill(NO_FACE);
            self.edges[r].fill(0);
        }
    }

    fn mark(&mut self, x: u32, y: u32) {
        self.dirty = Some(match self.dirty {
            None => [x, y, x, y],
            Some([a, b, c, d]) => [a.min(x), b.min(y), c.max(x), d.max(y)],
        });
    }

    /// Inverse depth per buffer pixel, 1/metres along z (0 where empty), row-major over the region.
    pub fn inv_depth(&self) -> &[f32] {
        &self.inv_depth[..self.len()]
    }

    /// Visible face id per buffer pixel ([`NO_FACE`] where empty), row-major over the region.
    pub fn face(&self) -> &[u32] {
        &self.face[..self.len()]
    }

    /// Edge map per buffer pixel: 0, [`EDGE_SILHOUETTE`] or [`EDGE_CREASE`], row-major over the region.
    pub fn edges(&self) -> &[u8] {
        &self.edges[..self.len()]
    }

    /// True when image pixel `(x, y)` is inside the region and covered by the object.
    pub fn covered(&self, x: i32, y: i32) -> bool {
        self.index(x, y).is_some_and(|i| self.face[i] != NO_FACE)
    }

    /// Depth at image pixel `(x, y)`, metres ([`EMPTY_DEPTH`] outside the region or object).
    pub fn depth_at(&self, x: i32, y: i32) -> f32 {
        match self.index(x, y) {
            Some(i) if self.inv_depth[i] > 0.0 => 1.0 / self.inv_depth[i],
            _ => EMPTY_DEPTH,
        }
    }

    /// Number of buffer pixels covered by the object.
    pub fn covered_count(&self) -> usize {
        self.face().iter().filter(|&&f| f != NO_FACE).count()
    }
}

/// A point on a visible projected model edge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeSample {
    /// The point in the object frame, metres.
    pub p_obj: [f32; 3],
    /// Its projection, image pixels.
    pub uv: [f32; 2],
    /// Unit normal of the projected edge, image plane.
    pub normal: [f32; 2],
    /// Depth, metres.
    pub z: f32,
    /// True on the silhouette, false on a crease seen from the front.
    pub silhouette: bool,
}

/// A visible silhouette edge of the last render, clipped to the near plane (occlusion not tested).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SilhouetteSegment {
    /// End points in the object frame, metres.
    pub obj: [[f32; 3]; 2],
    /// End points projected, image pixels.
    pub uv: [[f32; 2]; 2],
    /// `uv[1] − uv[0]`, pixels (kept: the refinement's search for the segment nearest an observed
    /// pixel reads it for every pixel).
    pub d: [f32; 2],
    /// `|d|²`, pixels².
    pub len2: f32,
}

/// A visible edge of the current render, clipped to the near plane and projected.
#[derive(Clone, Copy, Debug)]
struct VisibleEdge {
    /// The mesh edge's vertex indices.
    vertices: [u32; 2],
    /// End points in the camera frame, metres.
    cam: [[f32; 3]; 2],
    /// End points projected, image pixels.
    uv: [[f32; 2]; 2],
    /// `uv[1] − uv[0]`, pixels.
    d: [f32; 2],
    /// `|d|`, pixels.
    len: f32,
    /// Where the end points lie on the mesh edge (0 = its first vertex, 1 = its second).
    ta: (f32, f32),
    /// True on the silhouette, false on a crease seen from the front.
    silhouette: bool,
}

/// What a render computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Passes {
    /// Fill depth and face ids (needed for occlusion tests of edge samples and for masks).
    pub fill: bool,
    /// Draw the edge map.
    pub edge_map: bool,
    /// Produce edge samples.
    pub samples: bool,
}

impl Passes {
    /// Everything.
    pub const ALL: Self = Self {
        fill: true,
        edge_map: true,
        samples: true,
    };
    /// Fill and samples (what scoring needs).
    pub const SCORE: Self = Self {
        fill: true,
        edge_map: false,
        samples: true,
    };
    /// Samples only, visibility by face orientation (exact for convex objects).
    pub const SAMPLES: Self = Self {
        fill: false,
        edge_map: false,
        samples: true,
    };
}

/// Counts from one render.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RenderStats {
    /// Front-facing triangles rasterized (after clipping, fan pieces counted once per source triangle).
    pub triangles: u32,
    /// Pixels whose centre a triangle covered (before the depth test).
    pub fragments: u32,
    /// Edge samples produced.
    pub samples: u32,
    /// Visible edges that did not fit the sample capacity at the minimum spacing (sampled sparser).
    pub sparse_edges: u32,
}

/// Renderer state sized for one mesh: camera-frame vertices, face orientations, edge samples.
#[derive(Clone, Debug)]
pub struct Rasterizer {
    cam: Vec<[f32; 3]>,
    front: Vec<bool>,
    samples: Vec<EdgeSample>,
    max_samples: usize,
    segments: Vec<SilhouetteSegment>,
    /// The last render's visible edges, projected (scratch of [`Rasterizer::edges`]).
    visible: Vec<VisibleEdge>,
    last_stats: RenderStats,
    /// Near plane, metres (> 0).
    pub near_m: f32,
    /// Spacing of edge samples along projected edges, pixels.
    pub sample_spacing_px: f32,
}

impl Rasterizer {
    /// State for meshes of up to `mesh`'s size, keeping at most `max_samples` edge samples.
    pub fn new(mesh: &Mesh, max_samples: usize) -> Self {
        Self {
            cam: alloc::vec![[0.0; 3]; mesh.vertices().len()],
            front: alloc::vec![false; mesh.faces().len()],
            samples: Vec::with_capacity(max_samples),
            max_samples,
            segments: Vec::with_capacity(mesh.edges().len()),
            // A smaller mesh than this one may have more edges, never more than three per face.
            visible: Vec::with_capacity(mesh.edges().len().max(3 * mesh.faces().len())),
            last_stats: RenderStats::default(),
            near_m: DEFAULT_NEAR_M,
            sample_spacing_px: 2.0,
        }
    }

    /// The edge samples of the last render.
    pub fn samples(&self) -> &[EdgeSample] {
        &self.samples
    }

    /// The counts of the last render.
    pub const fn last_stats(&self) -> RenderStats {
        self.last_stats
    }

    /// The visible silhouette segments of the last render (when samples were produced).
    pub fn silhouette_segments(&self) -> &[SilhouetteSegment] {
        &self.segments
    }

    /// Renders `mesh` at `pose` (object → camera) through `camera` into `target`.
    ///
    /// `mesh` must be the mesh given to [`Rasterizer::new`] or a smaller one; with a larger one the
    /// render is empty.
    pub fn render(
        &mut self,
        mesh: &Mesh,
        pose: &Isometry3<f64>,
        camera: &Camera,
        target: &mut RenderTarget,
        passes: Passes,
    ) -> RenderStats {
        let mut stats = RenderStats::default();
        self.last_stats = stats;
        self.samples.clear();
        self.segments.clear();
        if passes.fill || passes.edge_map {
            target.clear();
        }
        if mesh.vertices().len() > self.cam.len() || mesh.faces().len() > self.front.len() {
            return stats;
        }
        let r: Matrix3<f32> = pose.rotation.to_rotation_matrix().matrix().cast::<f32>();
        let t: Vector3<f32> = pose.translation.vector.cast::<f32>();
        for (c, p) in self.cam.iter_mut().zip(mesh.vertices()) {
            let q = r * Vector3::new(p[0], p[1], p[2]) + t;
            *c = [q.x, q.y, q.z];
        }
        let cam = &self.cam[..mesh.vertices().len()];
        for ((front, f), n) in self.front.iter_mut().zip(mesh.faces()).zip(mesh.normals()) {
            let nc = r * Vector3::new(n[0], n[1], n[2]);
            let v0 = cam[f[0] as usize];
            // Facing the camera (at the origin) when the normal points back towards it.
            *front = (nc.x * v0[0] + nc.y * v0[1] + nc.z * v0[2]) < 0.0;
        }
        let roi = target.roi();
        let planes = clip_planes(camera, roi, self.near_m);
        // Buffer pixel (i, j) is centred on image pixel x0 + s·i + (s − 1)/2.
        let scale = target.scale();
        let inv_scale = 1.0 / scale as f32;
        let offset = (scale as f32 - 1.0) * 0.5;
        let (bw, bh) = target.buffer_size();
        if passes.fill {
            for (fi, f) in mesh.faces().iter().enumerate() {
                if !self.front[fi] {
                    continue;
                }
                let [a, b, c] = f.map(|i| cam[i as usize]);
                let mut poly = Polygon::triangle(a, b, c);
                let all_inside = planes.iter().all(|pl| {
                    [a, b, c]
                        .iter()
                        .all(|p| pl.n[0] * p[0] + pl.n[1] * p[1] + pl.n[2] * p[2] + pl.d >= 0.0)
                });
                if !all_inside {
                    for pl in &planes {
                        poly.clip(pl);
                    }
                    if poly.len < 3 {
                        continue;
                    }
                }
                stats.triangles += 1;
                let mut sv = [ScreenVertex {
                    x: 0,
                    y: 0,
                    inv_z: 0.0,
                }; triangle::MAX_CLIPPED_VERTICES];
                for (s, p) in sv.iter_mut().zip(&poly.v[..poly.len]) {
                    let uv = camera.project(*p);
                    *s = ScreenVertex::snap(
                        (uv[0] - roi.x0 as f32 - offset) * inv_scale,
                        (uv[1] - roi.y0 as f32 - offset) * inv_scale,
                        1.0 / p[2],
                    );
                }
                let (w, bh) = (bw, bh);
                let inv_depth = &mut target.inv_depth;
                let face = &mut target.face;
                for k in 1..poly.len - 1 {
                    stats.fragments +=
                        triangle::rasterize([sv[0], sv[k], sv[k + 1]], w, bh, |fr| {
                            let i = (fr.y * w + fr.x) as usize;
                            if fr.inv_z > inv_depth[i] {
                                inv_depth[i] = fr.inv_z;
                                face[i] = fi as u32;
                            }
                        });
                }
                // Mark the polygon's pixel bounding box, clamped to the region.
                let one = triangle::SUBPIXEL_ONE;
                let (mut bx0, mut by0, mut bx1, mut by1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
                for v in &sv[..poly.len] {
                    bx0 = bx0.min(v.x.div_euclid(one));
                    by0 = by0.min(v.y.div_euclid(one));
                    bx1 = bx1.max(v.x.div_euclid(one) + 1);
                    by1 = by1.max(v.y.div_euclid(one) + 1);
                }
                let bbox = [
                    bx0.clamp(0, i64::from(w) - 1) as u32,
                    by0.clamp(0, i64::from(bh) - 1) as u32,
                    bx1.clamp(0, i64::from(w) - 1) as u32,
                    by1.clamp(0, i64::from(bh) - 1) as u32,
                ];
                target.mark(bbox[0], bbox[1]);
                target.mark(bbox[2], bbox[3]);
            }
        }
        if passes.edge_map || passes.samples {
            self.edges(mesh, camera, target, passes, &mut stats);
        }
        stats.samples = self.samples.len() as u32;
        self.last_stats = stats;
        stats
    }

    /// Visible edges: silhouettes (one neighbour front-facing, the other not) and creases with a
    /// front-facing neighbour, clipped to the near plane; drawn and / or sampled.
    fn edges(
        &mut self,
        mesh: &Mesh,
        camera: &Camera,
        target: &mut RenderTarget,
        passes: Passes,
        stats: &mut RenderStats,
    ) {
        let roi = target.roi();
        let occlusion = passes.fill;
        // First the visible edges, projected once, and their total length, which spreads the
        // sample budget.
        let mut total_px = 0.0f32;
        let visible_edges = &mut self.visible;
        visible_edges.clear();
        for_visible_edges(
            mesh,
            &self.front,
            &self.cam,
            self.near_m,
            |e, a, b, ta, silhouette| {
                let (pa, pb) = (camera.project(a), camera.project(b));
                let d = [pb[0] - pa[0], pb[1] - pa[1]];
                let len = libm::hypotf(d[0], d[1]);
                total_px += len;
                if visible_edges.len() < visible_edges.capacity() {
                    visible_edges.push(VisibleEdge {
                        vertices: e.vertices,
                        cam: [a, b],
                        uv: [pa, pb],
                        d,
                        len,
                        ta,
                        silhouette,
                    });
                }
            },
        );
        let mut spacing = self.sample_spacing_px.max(0.25);
        if passes.samples && total_px / spacing > self.max_samples as f32 {
            spacing = total_px / self.max_samples as f32;
            stats.sparse_edges += 1;
        }
        let max_samples = self.max_samples;
        let samples = &mut self.samples;
        let segments = &mut self.segments;
        let verts = mesh.vertices();
        let visible = |p: [f32; 3], uv: [f32; 2], target: &RenderTarget| {
            if !occlusion {
                return true;
            }
            let (x, y) = (round_px(uv[0]), round_px(uv[1]));
            let d = target.depth_at(x, y);
            d.is_nan() || d >= p[2] - EDGE_OCCLUSION_TOLERANCE_M
        };
        for edge in &self.visible {
            let &VisibleEdge {
                vertices,
                cam: [a, b],
                uv: [pa, pb],
                d: [dx, dy],
                len,
                ta,
                silhouette,
            } = edge;
            if len.is_nan() || len <= 1e-6 || !len.is_finite() {
                continue;
            }
            let normal = [-dy / len, dx / len];
            let oa = verts[vertices[0] as usize];
            let ob = verts[vertices[1] as usize];
            if silhouette && passes.samples && segments.len() < segments.capacity() {
                segments.push(SilhouetteSegment {
                    obj: [lerp3(oa, ob, ta.0), lerp3(oa, ob, ta.1)],
                    uv: [pa, pb],
                    d: [dx, dy],
                    len2: dx * dx + dy * dy,
                });
            }
            if passes.samples {
                let n = (libm::ceilf(len / spacing) as usize).max(1);
                for k in 0..n {
                    if samples.len() >= max_samples {
                        break;
                    }
                    let s = (k as f32 + 0.5) / n as f32;
                    let p = lerp3(a, b, s);
                    if p[2] <= 0.0 {
                        continue;
                    }
                    let uv = camera.project(p);
                    if !visible(p, uv, target) {
                        continue;
                    }
                    let to = ta.0 + (ta.1 - ta.0) * s;
                    samples.push(EdgeSample {
                        p_obj: lerp3(oa, ob, to),
                        uv,
                        normal,
                        z: p[2],
                        silhouette,
                    });
                }
            }
            if passes.edge_map {
                let n = (libm::ceilf(len * 2.0) as usize).max(1);
                for k in 0..=n {
                    let s = k as f32 / n as f32;
                    let p = lerp3(a, b, s);
                    let uv = camera.project(p);
                    let (x, y) = (round_px(uv[0]), round_px(uv[1]));
                    if !roi.contains(x, y) || !visible(p, uv, target) {
                        continue;
                    }
                    let i = ((y - roi.y0) as u32 * roi.width + (x - roi.x0) as u32) as usize;
                    let v = if silhouette {
                        EDGE_SILHOUETTE
                    } else {
                        EDGE_CREASE
                    };
                    if target.edges[i] == 0 || v == EDGE_SILHOUETTE {
                        target.edges[i] = v;
                    }
                }
            }
        }
    }
}

/// Nearest integer pixel of a coordinate (halves round up), saturating; NaN gives 0.
/// Faster than `libm::roundf`, which is a software routine in `no_std` builds.
pub fn round_px(x: f32) -> i32 {
    let t = x + 0.5;
    let i = t as i32;
    if (i as f32) > t {
        i - 1
    } else {
        i
    }
}

fn lerp3(a: [f32; 3], b: [f32; 3], s: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * s,
        a[1] + (b[1] - a[1]) * s,
        a[2] + (b[2] - a[2]) * s,
    ]
}

/// Calls `f(edge, a_cam, b_cam, (t_a, t_b), silhouette)` for every visible edge clipped to z ≥ near,
/// where `t_a, t_b` locate the clipped end points on the original edge.
fn for_visible_edges<F>(mesh: &Mesh, front: &[bool], cam: &[[f32; 3]], near: f32, mut f: F)
where
    F: FnMut(&crate::model::MeshEdge, [f32; 3], [f32; 3], (f32, f32), bool),
{
    for e in mesh.edges() {
        let f0 = front[e.faces[0] as usize];
        let f1 = if e.faces[1] == NO_FACE {
            !f0
        } else {
            front[e.faces[1] as usize]
        };
        let silhouette = f0 != f1;
        if !(silhouette || (e.crease && f0 && f1)) {
            continue;
        }
        let mut a = cam[e.vertices[0] as usize];
        let mut b = cam[e.vertices[1] as usize];
        let (mut ta, mut tb) = (0.0f32, 1.0f32);
        if a[2] < near && b[2] < near {
            continue;
        }
        if a[2] < near || b[2] < near {
            let t = (near - a[2]) / (b[2] - a[2]);
            let p = lerp3(a, b, t);
            if a[2] < near {
                a = p;
                ta = t;
            } else {
                b = p;
                tb = t;
            }
        }
        f(e, a, b, (ta, tb), silhouette);
    }
}

/// Near plane and guard-band side planes of the region, in camera space (`n · p + d ≥ 0` inside).
fn clip_planes(camera: &Camera, roi: Roi, near: f32) -> [ClipPlane; 5] {
    let g = GUARD_BAND_PX;
    let left = camera.cx - roi.x0 as f32 + g; // u_roi >= -g  <=>  fx·x + left·z >= 0
    let right = roi.width as f32 - 1.0 + g - camera.cx + roi.x0 as f32;
    let top = camera.cy - roi.y0 as f32 + g;
    let bottom = roi.height as f32 - 1.0 + g - camera.cy + roi.y0 as f32;
    [
        ClipPlane {
            n: [0.0, 0.0, 1.0],
            d: -near,
        },
        ClipPlane {
            n: [camera.fx, 0.0, left],
            d: 0.0,
        },
        ClipPlane {
            n: [-camera.fx, 0.0, right],
            d: 0.0,
        },
        ClipPlane {
            n: [0.0, camera.fy, top],
            d: 0.0,
        },
        ClipPlane {
            n: [0.0, -camera.fy, bottom],
            d: 0.0,
        },
    ]
}

#[cfg(test)]
mod test;
