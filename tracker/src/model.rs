//! The tracked object's model: a triangle mesh in the object frame (metres, origin at the object's
//! centre), with the edges that can appear in an edge image precomputed at construction.
//!
//! Storage is allocated once, in [`Mesh::from_triangles`], and never grows afterwards.
//! Edges: a *silhouette candidate* is an edge between two faces that are not coplanar (or an edge on
//! the mesh boundary); it is on the silhouette for a given view when one neighbour faces the camera and
//! the other does not. A *crease* is a silhouette candidate whose dihedral angle exceeds
//! [`CREASE_ANGLE_DEG`]; it is drawn whenever one of its faces is visible.

use alloc::vec::Vec;
use core::fmt;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::symmetry::Symmetry;

/// Most vertices a mesh may hold.
pub const MAX_VERTICES: usize = 1 << 20;
/// Most triangles a mesh may hold.
pub const MAX_FACES: usize = 1 << 21;
/// Angle between the normals of two neighbouring faces above which their shared edge is a crease, degrees.
pub const CREASE_ANGLE_DEG: f32 = 30.0;
/// Below this angle between face normals (degrees) two faces count as coplanar: their edge never shows.
pub const COPLANAR_ANGLE_DEG: f32 = 1.0;
/// Marks the missing second face of a boundary edge.
pub const NO_FACE: u32 = u32::MAX;
/// Up to this many vertices the diameter is exact (all pairs); above, a lower bound by farthest points.
const EXACT_DIAMETER_MAX_VERTICES: usize = 4096;

/// Why a mesh was rejected.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ModelError {
    /// No vertices or no triangles.
    Empty,
    /// More vertices than [`MAX_VERTICES`].
    TooManyVertices {
        /// Vertices given.
        count: usize,
    },
    /// More triangles than [`MAX_FACES`].
    TooManyFaces {
        /// Triangles given.
        count: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    NonFinite {
        /// Index of the vertex.
        vertex: usize,
    },
    /// A triangle refers to a vertex that does not exist.
    IndexOutOfRange {
        /// Index of the triangle.
        face: usize,
        /// The bad vertex index.
        index: u32,
        /// Number of vertices.
        vertex_count: usize,
    },
    /// Every triangle has zero area.
    Degenerate,
    /// Face colours were given, but not one per triangle.
    FaceColourCount {
        /// Colours given.
        colours: usize,
        /// Triangles of the mesh.
        faces: usize,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Empty => f.write_str("mesh has no vertices or no triangles"),
            Self::TooManyVertices { count } => {
                write!(f, "mesh has {count} vertices, more than {MAX_VERTICES}")
            }
            Self::TooManyFaces { count } => {
                write!(f, "mesh has {count} triangles, more than {MAX_FACES}")
            }
            Self::NonFinite { vertex } => write!(f, "vertex {vertex} has a non-finite coordinate"),
            Self::IndexOutOfRange {
                face,
                index,
                vertex_count,
            } => write!(
                f,
                "triangle {face} refers to vertex {index}, but there are only {vertex_count}"
            ),
            Self::Degenerate => f.write_str("every triangle of the mesh has zero area"),
            Self::FaceColourCount { colours, faces } => {
                write!(f, "{colours} face colours for {faces} triangles")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ModelError {}

/// An edge that can show in an edge image (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MeshEdge {
    /// The two vertex indices.
    pub vertices: [u32; 2],
    /// The two neighbouring faces; the second is [`NO_FACE`] on a boundary.
    pub faces: [u32; 2],
    /// True when the dihedral angle exceeds [`CREASE_ANGLE_DEG`] (or on a boundary).
    pub crease: bool,
}

/// A triangle mesh in the object frame (metres, origin at the object's centre).
#[derive(Clone, Debug)]
pub struct Mesh {
    vertices: Vec<[f32; 3]>,
    faces: Vec<[u32; 3]>,
    normals: Vec<[f32; 3]>,
    edges: Vec<MeshEdge>,
    diameter_m: f64,
    radius_m: f64,
    symmetry: Symmetry,
    /// One sRGB colour per face, when the model has them (see [`crate::colour`]).
    face_colours: Option<Vec<[u8; 3]>>,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn dist2(a: [f32; 3], b: [f32; 3]) -> f64 {
    let d = sub(a, b);
    let (x, y, z) = (f64::from(d[0]), f64::from(d[1]), f64::from(d[2]));
    x * x + y * y + z * z
}

impl Mesh {
    /// Builds a mesh from vertex positions (object frame, metres) and counter-clockwise triangles
    /// (seen from outside). The origin is taken as the object's centre, as the file gives it.
    ///
    /// Vertices with bit-identical positions are treated as one for edge adjacency (STL files repeat
    /// vertices per triangle). Zero-area triangles are kept but never drawn.
    pub fn from_triangles(
        positions: &[[f32; 3]],
        triangles: &[[u32; 3]],
        symmetry: Symmetry,
    ) -> Result<Self, ModelError> {
        if positions.is_empty() || triangles.is_empty() {
            return Err(ModelError::Empty);
        }
        if positions.len() > MAX_VERTICES {
            return Err(ModelError::TooManyVertices {
                count: positions.len(),
            });
        }
        if triangles.len() > MAX_FACES {
            return Err(ModelError::TooManyFaces {
                count: triangles.len(),
            });
        }
        for (vertex, p) in positions.iter().enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(ModelError::NonFinite { vertex });
            }
        }
        for (face, t) in triangles.iter().enumerate() {
            for &index in t {
                if index as usize >= positions.len() {
                    return Err(ModelError::IndexOutOfRange {
                        face,
                        index,
                        vertex_count: positions.len(),
                    });
                }
            }
        }
        let normals: Vec<[f32; 3]> = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| positions[i as usize]);
                let n = cross(sub(b, a), sub(c, a));
                let len = libm::sqrtf(dot(n, n));
                if len > 0.0 && len.is_finite() {
                    [n[0] / len, n[1] / len, n[2] / len]
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        if normals.iter().all(|n| *n == [0.0; 3]) {
            return Err(ModelError::Degenerate);
        }
        let edges = build_edges(positions, triangles, &normals);
        let radius_m = positions
            .iter()
            .map(|p| libm::sqrt(dist2(*p, [0.0; 3])))
            .fold(0.0, f64::max);
        Ok(Self {
            vertices: positions.to_vec(),
            faces: triangles.to_vec(),
            normals,
            edges,
            diameter_m: diameter(positions),
            radius_m,
            symmetry,
            face_colours: None,
        })
    }

    /// A cube of side `side_m` metres centred at the origin, faces normal to the axes, 12 triangles.
    pub fn cube(side_m: f32) -> Self {
        let h = 0.5 * side_m;
        let mut v = [[0.0f32; 3]; 8];
        for (i, p) in v.iter_mut().enumerate() {
            *p = [
                if i & 1 != 0 { h } else { -h },
                if i & 2 != 0 { h } else { -h },
                if i & 4 != 0 { h } else { -h },
            ];
        }
        // Quads counter-clockwise seen from outside.
        const QUADS: [[u32; 4]; 6] = [
            [1, 3, 7, 5], // +x
            [0, 4, 6, 2], // -x
            [2, 6, 7, 3], // +y
            [0, 1, 5, 4], // -y
            [4, 5, 7, 6], // +z
            [0, 2, 3, 1], // -z
        ];
        let mut t = [[0u32; 3]; 12];
        for (i, q) in QUADS.iter().enumerate() {
            t[2 * i] = [q[0], q[1], q[2]];
            t[2 * i + 1] = [q[0], q[2], q[3]];
        }
        // The cube is valid by construction; fall back to an empty-edged copy can't happen.
        match Self::from_triangles(&v, &t, Symmetry::Cube) {
            Ok(m) => m,
            Err(_) => unreachable_mesh(),
        }
    }

    /// The mesh with one sRGB colour per face (in the order of its triangles), which the tracker
    /// compares with RGB frames ([`crate::colour`]).
    pub fn with_face_colours(mut self, colours: &[[u8; 3]]) -> Result<Self, ModelError> {
        if colours.len() != self.faces.len() {
            return Err(ModelError::FaceColourCount {
                colours: colours.len(),
                faces: self.faces.len(),
            });
        }
        self.face_colours = Some(colours.to_vec());
        Ok(self)
    }

    /// One sRGB colour per face, when the model has them.
    pub fn face_colours(&self) -> Option<&[[u8; 3]]> {
        self.face_colours.as_deref()
    }

    /// Vertex positions, object frame, metres.
    pub fn vertices(&self) -> &[[f32; 3]] {
        &self.vertices
    }

    /// Triangles (vertex indices, counter-clockwise seen from outside).
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// Unit outward face normals, object frame (zero for zero-area faces).
    pub fn normals(&self) -> &[[f32; 3]] {
        &self.normals
    }

    /// Silhouette-candidate edges (creases flagged).
    pub fn edges(&self) -> &[MeshEdge] {
        &self.edges
    }

    /// Largest distance between two vertices, metres.
    pub fn diameter_m(&self) -> f64 {
        self.diameter_m
    }

    /// Largest distance of a vertex from the origin, metres.
    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }

    /// The object's rotational symmetry.
    pub fn symmetry(&self) -> Symmetry {
        self.symmetry
    }

    /// The principal axes of the surface (unit vectors in the object frame): the eigenvectors of
    /// its area-weighted second moment `∫ p pᵀ dA` about the origin, the direction the surface spreads
    /// least first (the inertia tensor's axes, in reverse order). An axis of rotational symmetry is
    /// always one of them.
    pub fn principal_axes(&self) -> [Vector3<f64>; 3] {
        let v = |i: u32| {
            let p = self.vertices[i as usize];
            Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
        };
        let mut moment = Matrix3::zeros();
        for f in &self.faces {
            let (a, b, c) = (v(f[0]), v(f[1]), v(f[2]));
            let area = 0.5 * (b - a).cross(&(c - a)).norm();
            // ∫ p pᵀ dA over a triangle = A/12 · (s sᵀ + a aᵀ + b bᵀ + c cᵀ), s = a + b + c.
            let s = a + b + c;
            moment +=
                (s * s.transpose() + a * a.transpose() + b * b.transpose() + c * c.transpose())
                    * (area / 12.0);
        }
        let eig = SymmetricEigen::new(moment);
        let order = {
            let e = eig.eigenvalues;
            let mut o = [0usize, 1, 2];
            o.sort_by(|&i, &j| e[i].total_cmp(&e[j]));
            o
        };
        let axis = |k: usize| eig.eigenvectors.column(order[k]).normalize();
        [axis(0), axis(1), axis(2)]
    }
}

/// Never reached: `Mesh::cube` is valid by construction. Returns a one-triangle mesh.
fn unreachable_mesh() -> Mesh {
    Mesh {
        vertices: alloc::vec![[0.0; 3]; 3],
        faces: alloc::vec![[0, 1, 2]],
        normals: alloc::vec![[0.0; 3]],
        edges: Vec::new(),
        diameter_m: 0.0,
        radius_m: 0.0,
        symmetry: Symmetry::None,
        face_colours: None,
    }
}

fn diameter(p: &[[f32; 3]]) -> f64 {
    let mut best = 0.0f64;
    if p.len() <= EXACT_DIAMETER_MAX_VERTICES {
        for (i, a) in p.iter().enumerate() {
            for b in &p[i + 1..] {
                best = best.max(dist2(*a, *b));
            }
        }
    } else {
        // Farthest-point iterations from a few starts: a lower bound, exact for most shapes.
        for start in [0, p.len() / 3, 2 * p.len() / 3] {
            let mut a = p[start];
            for _ in 0..4 {
                let (mut far, mut d) = (a, 0.0);
                for q in p {
                    let dq = dist2(a, *q);
                    if dq > d {
                        d = dq;
                        far = *q;
                    }
                }
                best = best.max(d);
                a = far;
            }
        }
    }
    libm::sqrt(best)
}

/// Welded vertex id: the smallest index with a bit-identical position.
fn weld(positions: &[[f32; 3]]) -> Vec<u32> {
    let key = |i: u32| positions[i as usize].map(f32::to_bits);
    let mut order: Vec<u32> = (0..positions.len() as u32).collect();
    order.sort_unstable_by_key(|&i| (key(i), i));
    let mut id: Vec<u32> = alloc::vec![0; positions.len()];
    let mut k = 0;
    while k < order.len() {
        let first = order[k];
        let mut j = k;
        while j < order.len() && key(order[j]) == key(first) {
            id[order[j] as usize] = first;
            j += 1;
        }
        k = j;
    }
    id
}

fn build_edges(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    normals: &[[f32; 3]],
) -> Vec<MeshEdge> {
    let id = weld(positions);
    // (low welded vertex, high welded vertex, face, original a, original b)
    let mut half: Vec<(u32, u32, u32, u32, u32)> = Vec::with_capacity(triangles.len() * 3);
    for (f, t) in triangles.iter().enumerate() {
        if normals[f] == [0.0; 3] {
            continue;
        }
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let (wa, wb) = (id[a as usize], id[b as usize]);
            if wa == wb {
                continue;
            }
            half.push((wa.min(wb), wa.max(wb), f as u32, a, b));
        }
    }
    half.sort_unstable();
    let cos_crease = libm::cosf(CREASE_ANGLE_DEG.to_radians());
    let cos_coplanar = libm::cosf(COPLANAR_ANGLE_DEG.to_radians());
    let mut edges = Vec::new();
    let mut k = 0;
    while k < half.len() {
        let mut j = k + 1;
        while j < half.len() && half[j].0 == half[k].0 && half[j].1 == half[k].1 {
            j += 1;
        }
        let (_, _, f0, a, b) = half[k];
        if j - k == 2 {
            let f1 = half[k + 1].2;
            let c = dot(normals[f0 as usize], normals[f1 as usize]);
            if c < cos_coplanar {
                edges.push(MeshEdge {
                    vertices: [a, b],
                    faces: [f0, f1],
                    crease: c < cos_crease,
                });
            }
        } else {
            // Boundary (one face) or non-manifold (three or more): each face's copy stands alone.
            for &(_, _, f, a, b) in &half[k..j] {
                edges.push(MeshEdge {
                    vertices: [a, b],
                    faces: [f, NO_FACE],
                    crease: true,
                });
            }
        }
        k = j;
    }
    edges.shrink_to_fit();
    edges
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn cube_has_twelve_crease_edges_and_the_right_diameter() {
        let m = Mesh::cube(0.057);
        assert_eq!(m.vertices().len(), 8);
        assert_eq!(m.faces().len(), 12);
        assert_eq!(m.edges().len(), 12);
        assert!(m.edges().iter().all(|e| e.crease && e.faces[1] != NO_FACE));
        assert!((m.diameter_m() - 0.057 * 3f64.sqrt()).abs() < 1e-6);
        // Normals point outward.
        for (t, n) in m.faces().iter().zip(m.normals()) {
            let c = m.vertices()[t[0] as usize];
            assert!(dot(*n, c) > 0.0);
        }
    }

    #[test]
    fn stl_style_unwelded_cube_finds_the_same_edges() {
        let m = Mesh::cube(1.0);
        let mut p = Vec::new();
        let mut t = Vec::new();
        for f in m.faces() {
            let base = p.len() as u32;
            for &i in f {
                p.push(m.vertices()[i as usize]);
            }
            t.push([base, base + 1, base + 2]);
        }
        let w = Mesh::from_triangles(&p, &t, Symmetry::Cube).unwrap();
        assert_eq!(w.edges().len(), 12);
    }

    #[test]
    fn rejects_bad_input_with_the_culprit() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert_eq!(
            Mesh::from_triangles(&p, &[[0, 1, 3]], Symmetry::None).unwrap_err(),
            ModelError::IndexOutOfRange {
                face: 0,
                index: 3,
                vertex_count: 3
            }
        );
        let mut q = p;
        q[1][2] = f32::NAN;
        assert_eq!(
            Mesh::from_triangles(&q, &[[0, 1, 2]], Symmetry::None).unwrap_err(),
            ModelError::NonFinite { vertex: 1 }
        );
        assert_eq!(
            Mesh::from_triangles(&p, &[], Symmetry::None).unwrap_err(),
            ModelError::Empty
        );
        assert_eq!(
            Mesh::from_triangles(&p, &[[0, 0, 1]], Symmetry::None).unwrap_err(),
            ModelError::Degenerate
        );
        // A single triangle: three boundary edges.
        let one = Mesh::from_triangles(&p, &[[0, 1, 2]], Symmetry::None).unwrap();
        assert_eq!(one.edges().len(), 3);
    }

    #[test]
    fn principal_axes_of_a_box_are_its_edges_and_of_the_l_block_its_extrusion_axis() {
        // A 10 × 40 × 20 mm box turned by a known rotation: the surface spreads least along x.
        let turn = nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1);
        let cube = Mesh::cube(1.0);
        let scale = [0.01f32, 0.04, 0.02];
        let p: Vec<[f32; 3]> = cube
            .vertices()
            .iter()
            .map(|v| {
                let q = turn
                    * Vector3::new(
                        f64::from(v[0] * scale[0]),
                        f64::from(v[1] * scale[1]),
                        f64::from(v[2] * scale[2]),
                    );
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        let boxed = Mesh::from_triangles(&p, cube.faces(), Symmetry::None).unwrap();
        let axes = boxed.principal_axes();
        for (axis, side) in axes.iter().zip([Vector3::x(), Vector3::z(), Vector3::y()]) {
            let want = turn * side;
            assert!(axis.dot(&want).abs() > 1.0 - 1e-5, "{axis} against {want}");
        }
        // The L-block is a prism: its extrusion axis is one of its principal axes.
        let l = test_meshes::lblock().principal_axes();
        assert!(
            l.iter().any(|a| a.z.abs() > 1.0 - 1e-6),
            "extrusion axis: {l:?}"
        );
    }
}

/// Meshes the core's tests share.
#[cfg(test)]
pub(crate) mod test_meshes {
    use super::*;

    /// The L-block of `firmware-config/objects/lblock.obj` (no rotational symmetry).
    pub(crate) fn lblock() -> Mesh {
        let m = posestreamer_drivers::mesh::parse_obj(include_bytes!(
            "../../firmware-config/objects/lblock.obj"
        ))
        .unwrap();
        Mesh::from_triangles(&m.positions, &m.triangles, Symmetry::None).unwrap()
    }
}
