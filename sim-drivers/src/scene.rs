//! What the cameras look at: the object mesh with its colours (the Rubik's cube or any mesh), the
//! moving occluders of scene c and the static textured background plane.

use nalgebra::Vector3;
use posestreamer_drivers::mesh::MeshData;

use crate::config::LightingParams;
use crate::rng::SplitMix64;
use crate::SimError;

/// Edge of the Rubik's cube, metres.
pub const CUBE_EDGE_M: f64 = 0.057;
/// Width of the black band between two stickers, as a share of one sticker cell.
pub const CUBE_GAP_CELL_FRACTION: f32 = 0.12;
/// Albedo of the cube's black plastic (linear).
pub const CUBE_PLASTIC_ALBEDO: f32 = 0.03;

/// The six standard face colours (sRGB): +x red, −x orange, +y yellow, −y white, +z green, −z blue.
pub const CUBE_FACE_COLORS: [[u8; 3]; 6] = [
    [183, 18, 52],
    [255, 88, 0],
    [255, 213, 0],
    [255, 255, 255],
    [0, 155, 72],
    [0, 70, 173],
];

/// sRGB byte to linear reflectance (0..=1).
pub fn srgb_to_linear(c: u8) -> f32 {
    let x = f32::from(c) / 255.0;
    if x <= 0.04045 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
}

/// One triangle as the rasterizer needs it (object frame).
#[derive(Clone, Debug)]
pub(crate) struct RenderTri {
    /// Vertex indices.
    pub v: [u32; 3],
    /// Linear albedo per corner.
    pub albedo: [[f32; 3]; 3],
    /// Face texture coordinates per corner (used by the sticker pattern).
    pub uv: [[f32; 2]; 3],
    /// The 3×3 sticker pattern with black gaps applies (albedo = sticker colour).
    pub stickers: bool,
    /// Unit normal, object frame.
    pub normal: [f32; 3],
    /// All corners share one albedo and there is no texture: constant radiance per triangle.
    pub flat: bool,
}

/// A mesh ready to render.
#[derive(Clone, Debug)]
pub(crate) struct RenderMesh {
    /// Vertices, object frame, metres.
    pub positions: Vec<[f64; 3]>,
    /// Triangles.
    pub tris: Vec<RenderTri>,
}

impl RenderMesh {
    fn from_parts(positions: Vec<[f64; 3]>, tris: Vec<RenderTri>) -> Self {
        Self { positions, tris }
    }
}

fn tri_normal(p: &[[f64; 3]], v: [u32; 3]) -> Option<[f32; 3]> {
    let a = Vector3::from(p[v[0] as usize]);
    let b = Vector3::from(p[v[1] as usize]);
    let c = Vector3::from(p[v[2] as usize]);
    let n = (b - a).cross(&(c - a));
    let len = n.norm();
    (len > 1e-15).then(|| {
        let n = n / len;
        [n.x as f32, n.y as f32, n.z as f32]
    })
}

/// The object the cameras watch: its geometry for the tracker and its appearance for the renderer.
#[derive(Clone, Debug)]
pub struct Scene {
    pub(crate) object: RenderMesh,
    model: MeshData,
}

impl Scene {
    /// The 57 mm Rubik's cube: 12 triangles (8 corners) for the model, stickers in the rendering.
    pub fn rubiks_cube() -> Self {
        let h = CUBE_EDGE_M / 2.0;
        let mut positions = Vec::with_capacity(8);
        for i in 0..8u32 {
            let s = |b: u32| if i & b != 0 { h } else { -h };
            positions.push([s(1), s(2), s(4)]);
        }
        // Faces as (axis, sign); corners listed counter-clockwise seen from outside.
        let idx = |x: u32, y: u32, z: u32| x | (y << 1) | (z << 2);
        let faces: [[u32; 4]; 6] = [
            [idx(1, 0, 0), idx(1, 1, 0), idx(1, 1, 1), idx(1, 0, 1)], // +x
            [idx(0, 0, 0), idx(0, 0, 1), idx(0, 1, 1), idx(0, 1, 0)], // −x
            [idx(0, 1, 0), idx(0, 1, 1), idx(1, 1, 1), idx(1, 1, 0)], // +y
            [idx(0, 0, 0), idx(1, 0, 0), idx(1, 0, 1), idx(0, 0, 1)], // −y
            [idx(0, 0, 1), idx(1, 0, 1), idx(1, 1, 1), idx(0, 1, 1)], // +z
            [idx(0, 0, 0), idx(0, 1, 0), idx(1, 1, 0), idx(1, 0, 0)], // −z
        ];
        let quad_uv = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let mut triangles = Vec::with_capacity(12);
        let mut face_colors = Vec::with_capacity(12);
        let mut tris = Vec::with_capacity(12);
        for (f, q) in faces.iter().enumerate() {
            let col = CUBE_FACE_COLORS[f];
            let lin = col.map(|c| 0.85 * srgb_to_linear(c));
            for (a, b, c) in [(0, 1, 2), (0, 2, 3)] {
                let v = [q[a], q[b], q[c]];
                triangles.push(v);
                face_colors.push(col);
                let normal = tri_normal(&positions, v).unwrap_or([0.0, 0.0, 1.0]);
                tris.push(RenderTri {
                    v,
                    albedo: [lin; 3],
                    uv: [quad_uv[a], quad_uv[b], quad_uv[c]],
                    stickers: true,
                    normal,
                    flat: false,
                });
            }
        }
        let model = MeshData {
            positions: positions
                .iter()
                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                .collect(),
            triangles,
            face_colors: Some(face_colors),
            vertex_colors: None,
        };
        Self {
            object: RenderMesh::from_parts(positions, tris),
            model,
        }
    }

    /// Any mesh (metres, origin at its centre, counter-clockwise triangles seen from outside) with its
    /// face colours, else vertex colours, else a uniform light grey.
    pub fn from_mesh(mesh: MeshData) -> Result<Self, SimError> {
        let n = mesh.positions.len();
        if mesh.triangles.is_empty() {
            return Err(SimError::Mesh("mesh has no triangles".into()));
        }
        if let Some((i, p)) = mesh
            .positions
            .iter()
            .enumerate()
            .find(|(_, p)| p.iter().any(|x| !x.is_finite()))
        {
            return Err(SimError::Mesh(format!("vertex {i} is not finite: {p:?}")));
        }
        if let Some(fc) = &mesh.face_colors {
            if fc.len() != mesh.triangles.len() {
                return Err(SimError::Mesh(format!(
                    "{} face colours for {} triangles",
                    fc.len(),
                    mesh.triangles.len()
                )));
            }
        }
        if let Some(vc) = &mesh.vertex_colors {
            if vc.len() != n {
                return Err(SimError::Mesh(format!(
                    "{} vertex colours for {n} vertices",
                    vc.len()
                )));
            }
        }
        let positions: Vec<[f64; 3]> = mesh.positions.iter().map(|p| p.map(f64::from)).collect();
        let grey = [0.6f32; 3];
        let mut tris = Vec::with_capacity(mesh.triangles.len());
        for (t, v) in mesh.triangles.iter().enumerate() {
            if let Some(&bad) = v.iter().find(|&&i| i as usize >= n) {
                return Err(SimError::Mesh(format!(
                    "triangle {t} uses vertex {bad} of {n}"
                )));
            }
            let Some(normal) = tri_normal(&positions, *v) else {
                continue; // degenerate: covers no area
            };
            let albedo = if let Some(fc) = &mesh.face_colors {
                [fc[t].map(srgb_to_linear); 3]
            } else if let Some(vc) = &mesh.vertex_colors {
                v.map(|i| vc[i as usize].map(srgb_to_linear))
            } else {
                [grey; 3]
            };
            let flat = albedo[0] == albedo[1] && albedo[1] == albedo[2];
            tris.push(RenderTri {
                v: *v,
                albedo,
                uv: [[0.0; 2]; 3],
                stickers: false,
                normal,
                flat,
            });
        }
        Ok(Self {
            object: RenderMesh::from_parts(positions, tris),
            model: mesh,
        })
    }

    /// The object's geometry and colours (metres, origin at its centre), as given to the tracker.
    pub const fn model(&self) -> &MeshData {
        &self.model
    }

    /// Model vertices in metres (f64), for metrics.
    pub fn model_points(&self) -> Vec<[f64; 3]> {
        self.object.positions.clone()
    }

    /// Largest distance between two model vertices, metres.
    pub fn diameter_m(&self) -> f64 {
        let p = &self.object.positions;
        let mut d2 = 0.0f64;
        for (i, a) in p.iter().enumerate() {
            for b in &p[i + 1..] {
                let e = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2);
                d2 = d2.max(e);
            }
        }
        d2.sqrt()
    }
}

/// A flat board (two triangles) facing the camera, used as an occluder.
pub(crate) fn occluder_mesh(size_m: [f64; 2], albedo: [f32; 3]) -> RenderMesh {
    let (w, h) = (size_m[0] / 2.0, size_m[1] / 2.0);
    // Facing −z (towards the camera): counter-clockwise seen from the camera side.
    let positions = vec![[-w, -h, 0.0], [-w, h, 0.0], [w, h, 0.0], [w, -h, 0.0]];
    let mut tris = Vec::new();
    for v in [[0, 1, 2], [0, 2, 3]] {
        let normal = tri_normal(&positions, v).unwrap_or([0.0, 0.0, -1.0]);
        tris.push(RenderTri {
            v,
            albedo: [albedo; 3],
            uv: [[0.0; 2]; 3],
            stickers: false,
            normal,
            flat: true,
        });
    }
    RenderMesh::from_parts(positions, tris)
}

/// Albedo of the cube's sticker pattern at face coordinates `uv` (0..1), given the sticker albedo.
#[inline]
pub(crate) fn sticker_albedo(uv: [f32; 2], sticker: [f32; 3]) -> [f32; 3] {
    let half_gap = 0.5 * CUBE_GAP_CELL_FRACTION;
    let inside = |x: f32| {
        let c = (x * 3.0).clamp(0.0, 2.999_999);
        let f = c - c.floor();
        f > half_gap && f < 1.0 - half_gap
    };
    if inside(uv[0]) && inside(uv[1]) {
        sticker
    } else {
        [CUBE_PLASTIC_ALBEDO; 3]
    }
}

/// The static background plane's smooth random texture (seeded gratings).
#[derive(Clone, Debug)]
pub(crate) struct Background {
    /// (kx, ky rad/m, phase, per-channel amplitude).
    gratings: Vec<([f64; 2], f64, [f64; 3])>,
    albedo: f64,
    contrast: f64,
    /// Depth of the plane, metres.
    pub depth_m: f64,
}

impl Background {
    pub(crate) fn new(seed: u64, lighting: &LightingParams) -> Self {
        let mut rng = SplitMix64::derive(seed, "background", 0);
        let n = 8;
        let gratings = (0..n)
            .map(|_| {
                let wavelength = rng.uniform(0.08, 0.6);
                let ang = rng.uniform(0.0, core::f64::consts::TAU);
                let k = core::f64::consts::TAU / wavelength;
                let amp = [
                    rng.uniform(0.3, 1.0),
                    rng.uniform(0.3, 1.0),
                    rng.uniform(0.3, 1.0),
                ];
                (
                    [k * ang.cos(), k * ang.sin()],
                    rng.uniform(0.0, core::f64::consts::TAU),
                    amp,
                )
            })
            .collect();
        Self {
            gratings,
            albedo: lighting.background_albedo,
            contrast: lighting.background_contrast,
            depth_m: lighting.background_depth_m,
        }
    }

    /// Linear albedo at plane point (X, Y) metres (left camera frame).
    pub(crate) fn albedo_at(&self, x: f64, y: f64) -> [f64; 3] {
        let mut s = [0.0f64; 3];
        let norm = 1.0 / (self.gratings.len() as f64).sqrt();
        for (k, ph, amp) in &self.gratings {
            let w = (k[0] * x + k[1] * y + ph).sin();
            for c in 0..3 {
                s[c] += amp[c] * w * norm;
            }
        }
        s.map(|v| (self.albedo * (1.0 + self.contrast * v.tanh())).clamp(0.0, 1.0))
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn cube_is_closed_with_outward_normals() {
        let s = Scene::rubiks_cube();
        assert_eq!(s.model().triangles.len(), 12);
        assert!((s.diameter_m() - CUBE_EDGE_M * 3f64.sqrt()).abs() < 1e-12);
        for t in &s.object.tris {
            let c: Vec<f64> = (0..3)
                .map(|k| {
                    t.v.iter()
                        .map(|&i| s.object.positions[i as usize][k])
                        .sum::<f64>()
                        / 3.0
                })
                .collect();
            let dot: f64 = (0..3).map(|k| c[k] * f64::from(t.normal[k])).sum();
            assert!(dot > 0.0, "normal points inwards");
        }
    }

    #[test]
    fn from_mesh_rejects_bad_indices() {
        let m = MeshData {
            positions: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            triangles: vec![[0, 1, 3]],
            ..MeshData::default()
        };
        let e = Scene::from_mesh(m).unwrap_err().to_string();
        assert!(e.contains("triangle 0 uses vertex 3"), "{e}");
    }
}
