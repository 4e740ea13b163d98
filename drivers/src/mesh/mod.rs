//! Object meshes read from files (OBJ, PLY, STL): plain std data, converted to the tracker's
//! fixed-capacity model by the caller.

/// A triangle mesh as read from a file: vertices in metres, origin where the file put it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshData {
    /// Vertex positions, metres.
    pub positions: Vec<[f32; 3]>,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// One sRGB colour per triangle, when the file has face colours.
    pub face_colors: Option<Vec<[u8; 3]>>,
    /// One sRGB colour per vertex, when the file has vertex colours.
    pub vertex_colors: Option<Vec<[u8; 3]>>,
}
