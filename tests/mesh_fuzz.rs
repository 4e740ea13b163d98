//! Mesh loaders against damaged files: every truncation and byte mutation of valid OBJ, PLY (three
//! encodings) and STL (two encodings) files gives a result or an error, never a panic; and what parses
//! converts to the tracker's model or is rejected there, also without a panic.
#![allow(clippy::unwrap_used)]

use posestreamer_drivers::mesh::{load_mesh, parse_obj, parse_ply, parse_stl, MeshData, MeshError};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::symmetry::Symmetry;
use proptest::prelude::*;

/// Cube of side 0.057 m: 8 vertices, 6 quads (counter-clockwise from outside).
fn cube() -> (Vec<[f32; 3]>, Vec<[u32; 4]>) {
    let h = 0.0285f32;
    let v: Vec<[f32; 3]> = (0..8)
        .map(|i| {
            [
                if i & 1 != 0 { h } else { -h },
                if i & 2 != 0 { h } else { -h },
                if i & 4 != 0 { h } else { -h },
            ]
        })
        .collect();
    let q = vec![
        [1, 3, 7, 5],
        [0, 4, 6, 2],
        [2, 6, 7, 3],
        [0, 1, 5, 4],
        [4, 5, 7, 6],
        [0, 2, 3, 1],
    ];
    (v, q)
}

fn obj() -> Vec<u8> {
    let (v, q) = cube();
    let mut s = String::from("# cube\no cube\n");
    for p in &v {
        s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    s += "vn 0 0 1\n";
    for f in &q {
        s += &format!(
            "f {}//1 {}//1 {}//1 {}//1\n",
            f[0] + 1,
            f[1] + 1,
            f[2] + 1,
            f[3] + 1
        );
    }
    s.into_bytes()
}

fn ply(encoding: &str) -> Vec<u8> {
    let (v, q) = cube();
    let mut out = format!(
        "ply\nformat {encoding} 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 6\nproperty list uchar int vertex_indices\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    .into_bytes();
    let big = encoding == "binary_big_endian";
    for p in &v {
        if encoding == "ascii" {
            out.extend(format!("{} {} {}\n", p[0], p[1], p[2]).bytes());
        } else {
            for c in p {
                out.extend(if big {
                    c.to_be_bytes()
                } else {
                    c.to_le_bytes()
                });
            }
        }
    }
    for f in &q {
        if encoding == "ascii" {
            out.extend(format!("4 {} {} {} {} 200 10 10\n", f[0], f[1], f[2], f[3]).bytes());
        } else {
            out.push(4);
            for &i in f {
                let i = i as i32;
                out.extend(if big {
                    i.to_be_bytes()
                } else {
                    i.to_le_bytes()
                });
            }
            out.extend([200, 10, 10]);
        }
    }
    out
}

fn triangles() -> Vec<[[f32; 3]; 3]> {
    let (v, q) = cube();
    q.iter()
        .flat_map(|f| {
            [
                [v[f[0] as usize], v[f[1] as usize], v[f[2] as usize]],
                [v[f[0] as usize], v[f[2] as usize], v[f[3] as usize]],
            ]
        })
        .collect()
}

fn stl_ascii() -> Vec<u8> {
    let mut s = String::from("solid cube\n");
    for t in triangles() {
        s += "facet normal 0 0 0\n outer loop\n";
        for p in t {
            s += &format!("  vertex {} {} {}\n", p[0], p[1], p[2]);
        }
        s += " endloop\nendfacet\n";
    }
    s += "endsolid cube\n";
    s.into_bytes()
}

fn stl_binary() -> Vec<u8> {
    let t = triangles();
    let mut b = vec![0u8; 80];
    b.extend((t.len() as u32).to_le_bytes());
    for tri in t {
        b.extend([0u8; 12]);
        for p in tri {
            for c in p {
                b.extend(c.to_le_bytes());
            }
        }
        b.extend([0, 0]);
    }
    b
}

type Parser = fn(&[u8]) -> Result<MeshData, MeshError>;

fn corpus() -> Vec<(&'static str, Parser, Vec<u8>)> {
    vec![
        ("obj", parse_obj as Parser, obj()),
        ("ply-ascii", parse_ply, ply("ascii")),
        ("ply-le", parse_ply, ply("binary_little_endian")),
        ("ply-be", parse_ply, ply("binary_big_endian")),
        ("stl-ascii", parse_stl, stl_ascii()),
        ("stl-binary", parse_stl, stl_binary()),
    ]
}

/// Parses and, if that works, converts; returns whether a valid tracker mesh came out.
fn exercise(parse: Parser, bytes: &[u8]) -> bool {
    match parse(bytes) {
        Ok(m) => {
            // Indices the parser returns are always in range.
            assert!(m
                .triangles
                .iter()
                .flatten()
                .all(|&i| (i as usize) < m.positions.len()));
            assert!(m.positions.iter().flatten().all(|c| c.is_finite()));
            Mesh::from_triangles(&m.positions, &m.triangles, Symmetry::Cube).is_ok()
        }
        Err(e) => {
            // Every error says where, except "no triangles" and I/O.
            let s = e.to_string();
            assert!(
                s.contains("line") || s.contains("byte offset") || s.contains("no triangles"),
                "{s}"
            );
            false
        }
    }
}

#[test]
fn valid_files_give_the_cube() {
    for (name, parse, bytes) in corpus() {
        let m = parse(&bytes).unwrap();
        assert_eq!(m.triangles.len(), 12, "{name}");
        let mesh = Mesh::from_triangles(&m.positions, &m.triangles, Symmetry::Cube).unwrap();
        assert_eq!(mesh.edges().len(), 12, "{name}");
        assert!(
            (mesh.diameter_m() - 0.057 * 3f64.sqrt()).abs() < 1e-6,
            "{name}"
        );
    }
}

#[test]
fn every_truncation_is_handled() {
    for (name, parse, bytes) in corpus() {
        for len in 0..bytes.len() {
            let ok = exercise(parse, &bytes[..len]);
            // Binary files and PLY cannot lose bytes and stay valid (ASCII STL and OBJ may lose
            // whitespace at the very end only, or whole trailing lines for OBJ).
            if matches!(name, "ply-le" | "ply-be" | "stl-binary") {
                assert!(
                    !ok || parse(&bytes[..len]).unwrap().triangles.len() == 12,
                    "{name} at {len}"
                );
            }
        }
    }
}

#[test]
fn every_byte_mutation_is_handled() {
    for (_, parse, bytes) in corpus() {
        for at in 0..bytes.len() {
            for v in [0x00u8, 0xFF, b'9', b'-', b'n', b' ', b'\n', 0x7F] {
                let mut b = bytes.clone();
                b[at] = v;
                exercise(parse, &b);
            }
        }
    }
}

#[test]
fn wrong_counts_nan_and_bad_indices_are_errors() {
    let p = String::from_utf8(ply("ascii")).unwrap();
    for bad in [
        p.replace("element vertex 8", "element vertex 9"),
        p.replace("element face 6", "element face 7"),
        p.replace("4 0 2 3 1", "4 0 2 3 8"),
        p.replace("4 0 2 3 1", "4 0 2 3 -1"),
        p.replacen("-0.0285 -0.0285 -0.0285", "NaN -0.0285 -0.0285", 1),
    ] {
        assert!(parse_ply(bad.as_bytes()).is_err(), "{bad}");
    }
    let o = String::from_utf8(obj()).unwrap();
    for bad in [
        o.replace("f 1//1", "f 9//1"),
        o.replace("v -0.0285", "v inf"),
    ] {
        assert!(parse_obj(bad.as_bytes()).is_err());
    }
    let mut b = stl_binary();
    b[80] = 13; // count 13, 12 present
    assert!(parse_stl(&b).is_err());
}

#[test]
fn load_mesh_dispatches_by_extension() {
    let dir = std::env::temp_dir().join(format!("ps-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (ext, bytes) in [
        ("OBJ", obj()),
        ("ply", ply("binary_little_endian")),
        ("stl", stl_binary()),
    ] {
        let p = dir.join(format!("cube.{ext}"));
        std::fs::write(&p, bytes).unwrap();
        assert_eq!(load_mesh(&p).unwrap().triangles.len(), 12);
    }
    // An OBJ file's material library is read from beside it.
    let coloured = dir.join("coloured.obj");
    std::fs::write(
        &coloured,
        format!(
            "mtllib coloured.mtl\nusemtl c\n{}",
            String::from_utf8(obj()).unwrap()
        ),
    )
    .unwrap();
    assert_eq!(
        load_mesh(&coloured).unwrap().face_colors,
        None,
        "no library yet"
    );
    std::fs::write(dir.join("coloured.mtl"), "newmtl c\nKd 0 1 0\n").unwrap();
    assert_eq!(
        load_mesh(&coloured).unwrap().face_colors,
        Some(vec![[0, 255, 0]; 12])
    );
    assert!(matches!(
        load_mesh(&dir.join("cube.3ds")),
        Err(MeshError::UnknownFormat { .. })
    ));
    assert!(matches!(
        load_mesh(&dir.join("missing.obj")),
        Err(MeshError::Io { .. })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn random_multi_byte_damage_is_handled(which in 0usize..6, edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8)) {
        let (_, parse, mut bytes) = corpus().swap_remove(which);
        for (i, v) in edits {
            let at = i.index(bytes.len());
            bytes[at] = v;
        }
        exercise(parse, &bytes);
    }
}
