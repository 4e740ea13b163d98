//! Object meshes read from files (OBJ, PLY ASCII / binary, STL ASCII / binary): plain std data,
//! converted to the tracker's fixed-capacity model by the caller
//! (`posestreamer_tracker::model::Mesh::from_triangles(&m.positions, &m.triangles, symmetry)`).
//!
//! Units are the file's, taken as metres; the origin is the file's, taken as the object's centre.
//! Polygons are fan-triangulated. Malformed input (truncation, wrong counts, NaN / infinite values,
//! out-of-range indices) gives a [`MeshError`] that names the line or byte offset, never a panic.

mod obj;
mod ply;
mod stl;

use std::path::{Path, PathBuf};

pub use crate::events::Location;
pub use obj::{parse_obj, parse_obj_with, MaterialLibraries};
pub use ply::parse_ply;
pub use stl::parse_stl;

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

/// Why a mesh file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read.
    #[error("cannot read mesh {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file's extension is not one of obj, ply, stl.
    #[error("mesh {path}: unknown extension (expected .obj, .ply or .stl)")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// The data is malformed.
    #[error("{format} mesh, {at}: {message}")]
    Parse {
        /// "OBJ", "PLY" or "STL".
        format: &'static str,
        /// Where the damage is.
        at: Location,
        /// What is wrong.
        message: String,
    },
    /// A face refers to a vertex that does not exist.
    #[error("{format} mesh, {at}: vertex index {index} out of range (the file has {vertex_count} vertices)")]
    IndexOutOfRange {
        /// "OBJ" or "PLY".
        format: &'static str,
        /// Where the face is.
        at: Location,
        /// The index as written in the file.
        index: i64,
        /// Vertices in the file.
        vertex_count: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{format} mesh, {at}: non-finite coordinate")]
    NonFinite {
        /// "OBJ", "PLY" or "STL".
        format: &'static str,
        /// Where the value is.
        at: Location,
    },
    /// An OBJ file's material library is malformed.
    #[error("material library {library}, {at}: {message}")]
    Material {
        /// The library's name as the OBJ file's `mtllib` gives it.
        library: String,
        /// Where the damage is.
        at: Location,
        /// What is wrong.
        message: String,
    },
    /// The file has no triangles.
    #[error("{format} mesh has no triangles")]
    Empty {
        /// "OBJ", "PLY" or "STL".
        format: &'static str,
    },
}

impl MeshError {
    fn parse(format: &'static str, at: Location, message: impl Into<String>) -> Self {
        Self::Parse {
            format,
            at,
            message: message.into(),
        }
    }
}

/// Reads a mesh file, choosing the parser by extension (`.obj`, `.ply`, `.stl`, any case).
pub fn load_mesh(path: &Path) -> Result<MeshData, MeshError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let parse: fn(&[u8]) -> Result<MeshData, MeshError> = match ext.as_deref() {
        Some("obj") => {
            let bytes = read(path)?;
            let dir = path.parent().unwrap_or(Path::new(""));
            // A library is looked for beside the OBJ file, as exporters write it.
            return parse_obj_with(&bytes, &mut |name| {
                let lib = dir.join(name);
                match std::fs::read(&lib) {
                    Ok(b) => Ok(Some(b)),
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
                    Err(source) => Err(MeshError::Io { path: lib, source }),
                }
            });
        }
        Some("ply") => parse_ply,
        Some("stl") => parse_stl,
        _ => {
            return Err(MeshError::UnknownFormat {
                path: path.to_path_buf(),
            })
        }
    };
    parse(&read(path)?)
}

fn read(path: &Path) -> Result<Vec<u8>, MeshError> {
    std::fs::read(path).map_err(|source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Fan-triangulates polygon `poly` (vertex indices) into `out`.
fn push_fan(poly: &[u32], out: &mut Vec<[u32; 3]>) {
    for k in 1..poly.len().saturating_sub(1) {
        out.push([poly[0], poly[k], poly[k + 1]]);
    }
}

/// An sRGB byte from a colour component: floats in 0..=1 scale by 255, integers pass through.
fn colour_byte(v: f64, is_float: bool) -> u8 {
    let x = if is_float { v * 255.0 } else { v };
    x.round().clamp(0.0, 255.0) as u8
}
