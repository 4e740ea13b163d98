//! Wavefront OBJ output of a mesh (with an MTL file holding its face colours).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use super::SeqError;
use crate::mesh::MeshData;

/// Writes `mesh` as OBJ to `path` (metres, 1-based indices). Face colours go to a sibling `.mtl` file
/// (one material `c_RRGGBB` per colour, `Kd` in 0..1); vertex colours as the common `v x y z r g b`
/// extension.
pub fn write_obj(path: &Path, mesh: &MeshData) -> Result<(), SeqError> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# PoseStreamer object model, metres, origin at the object's centre"
    );
    let mtl_path = path.with_extension("mtl");
    if mesh.face_colors.is_some() {
        let name = mtl_path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let _ = writeln!(s, "mtllib {name}");
    }
    for (i, p) in mesh.positions.iter().enumerate() {
        match &mesh.vertex_colors {
            Some(vc) if i < vc.len() => {
                let c = vc[i].map(|x| f32::from(x) / 255.0);
                let _ = writeln!(s, "v {} {} {} {} {} {}", p[0], p[1], p[2], c[0], c[1], c[2]);
            }
            _ => {
                let _ = writeln!(s, "v {} {} {}", p[0], p[1], p[2]);
            }
        }
    }
    let mut materials = BTreeMap::new();
    let mut current: Option<[u8; 3]> = None;
    for (i, t) in mesh.triangles.iter().enumerate() {
        if let Some(fc) = &mesh.face_colors {
            if let Some(&c) = fc.get(i) {
                if current != Some(c) {
                    let name = format!("c_{:02X}{:02X}{:02X}", c[0], c[1], c[2]);
                    let _ = writeln!(s, "usemtl {name}");
                    materials.insert(name, c);
                    current = Some(c);
                }
            }
        }
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    std::fs::write(path, s).map_err(|source| SeqError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    if !materials.is_empty() {
        let mut m = String::new();
        for (name, c) in &materials {
            let k = c.map(|x| f32::from(x) / 255.0);
            let _ = writeln!(m, "newmtl {name}\nKd {} {} {}\n", k[0], k[1], k[2]);
        }
        std::fs::write(&mtl_path, m).map_err(|source| SeqError::Io {
            file: mtl_path.clone(),
            source,
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn writes_vertices_faces_and_materials() {
        let mesh = MeshData {
            positions: vec![[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.25, 0.0]],
            triangles: vec![[0, 1, 2]],
            face_colors: Some(vec![[255, 0, 16]]),
            vertex_colors: None,
        };
        let dir = std::env::temp_dir().join(format!("obj_test_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("m.obj");
        write_obj(&p, &mesh).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(
            text.contains(
                "mtllib m.mtl\nv 0 0 0\nv 0.5 0 0\nv 0 0.25 0\nusemtl c_FF0010\nf 1 2 3\n"
            ),
            "{text}"
        );
        let mtl = std::fs::read_to_string(dir.join("m.mtl")).unwrap();
        assert!(mtl.starts_with("newmtl c_FF0010\nKd 1 0 0.0627"), "{mtl}");
        // What is written reads back, colours included.
        assert_eq!(crate::mesh::load_mesh(&p).unwrap(), mesh);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
