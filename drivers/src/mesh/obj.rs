//! Wavefront OBJ: `v x y z [w | r g b]` and `f i[/t[/n]] ...` (1-based or negative, relative
//! indices), and the diffuse colours (`Kd`) of the materials its faces use (`mtllib`, `usemtl`)
//! as face colours; everything else (normals, texture coordinates, groups, other material
//! properties) is ignored.

use std::collections::HashMap;

use super::{colour_byte, push_fan, Location, MeshData, MeshError};

const FORMAT: &str = "OBJ";

/// Reads a material library's bytes by the name an `mtllib` gives (`None`: no such file).
pub type MaterialLibraries<'a> = dyn FnMut(&str) -> Result<Option<Vec<u8>>, MeshError> + 'a;

/// Parses OBJ text without its material libraries (no face colours).
pub fn parse_obj(bytes: &[u8]) -> Result<MeshData, MeshError> {
    parse_obj_with(bytes, &mut |_| Ok(None))
}

/// Parses OBJ text, reading the material libraries it names through `libraries`. The faces get
/// colours when every face uses a material whose diffuse colour a library gives (a missing
/// library or material leaves the mesh uncoloured; a malformed library is an error).
pub fn parse_obj_with(
    bytes: &[u8],
    libraries: &mut MaterialLibraries<'_>,
) -> Result<MeshData, MeshError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count() as u64
            + 1;
        MeshError::parse(FORMAT, Location::Line(line), "not valid UTF-8")
    })?;
    let mut m = MeshData::default();
    let mut colours: Vec<[u8; 3]> = Vec::new();
    let mut any_colour = false;
    // (line, index as written) of every face corner, checked once all vertices are known.
    let mut pending: Vec<(u64, i64)> = Vec::new();
    let mut poly: Vec<u32> = Vec::new();
    let mut library_names: Vec<&str> = Vec::new();
    let mut material_names: Vec<&str> = Vec::new();
    // The material index of each triangle, `None` before any `usemtl`.
    let mut face_material: Vec<Option<usize>> = Vec::new();
    let mut material: Option<usize> = None;
    for (n, raw) in text.lines().enumerate() {
        let line = n as u64 + 1;
        let at = Location::Line(line);
        let content = raw.split('#').next().unwrap_or("");
        let mut tok = content.split_ascii_whitespace();
        match tok.next() {
            Some("v") => {
                let vals: Vec<&str> = tok.collect();
                if vals.len() < 3 {
                    return Err(MeshError::parse(FORMAT, at, "vertex needs x y z"));
                }
                let mut p = [0.0f32; 3];
                for (k, s) in vals[..3].iter().enumerate() {
                    p[k] = parse_f32(s, at)?;
                }
                m.positions.push(p);
                if vals.len() >= 6 {
                    let mut c = [0u8; 3];
                    for (k, s) in vals[3..6].iter().enumerate() {
                        c[k] = colour_byte(f64::from(parse_f32(s, at)?), true);
                    }
                    colours.push(c);
                    any_colour = true;
                } else {
                    colours.push([255; 3]);
                }
            }
            Some("f") => {
                poly.clear();
                for corner in tok {
                    let first = corner.split('/').next().unwrap_or("");
                    let index: i64 = first.parse().map_err(|_| {
                        MeshError::parse(FORMAT, at, format!("bad vertex index {first:?}"))
                    })?;
                    let resolved = if index < 0 {
                        m.positions.len() as i64 + index
                    } else {
                        index - 1
                    };
                    if index == 0 || resolved < 0 || resolved > i64::from(u32::MAX) {
                        return Err(MeshError::IndexOutOfRange {
                            format: FORMAT,
                            at,
                            index,
                            vertex_count: m.positions.len(),
                        });
                    }
                    pending.push((line, index));
                    poly.push(resolved as u32);
                }
                if poly.len() < 3 {
                    return Err(MeshError::parse(
                        FORMAT,
                        at,
                        format!("face with {} vertices", poly.len()),
                    ));
                }
                push_fan(&poly, &mut m.triangles);
                face_material.resize(m.triangles.len(), material);
            }
            Some("mtllib") => library_names.extend(tok),
            Some("usemtl") => {
                let name = tok.next().unwrap_or("");
                let k = material_names.iter().position(|&n| n == name);
                material = Some(k.unwrap_or_else(|| {
                    material_names.push(name);
                    material_names.len() - 1
                }));
            }
            _ => {}
        }
    }
    // Forward references are legal only if the vertex exists by the end of the file.
    let n = m.positions.len();
    for (line, index) in pending {
        if index > 0 && index as usize > n {
            return Err(MeshError::IndexOutOfRange {
                format: FORMAT,
                at: Location::Line(line),
                index,
                vertex_count: n,
            });
        }
    }
    if m.triangles.is_empty() {
        return Err(MeshError::Empty { format: FORMAT });
    }
    if any_colour {
        m.vertex_colors = Some(colours);
    }
    if !material_names.is_empty() {
        let mut diffuse: HashMap<String, [u8; 3]> = HashMap::new();
        for name in library_names {
            if let Some(text) = libraries(name)? {
                parse_mtl(name, &text, &mut diffuse)?;
            }
        }
        m.face_colors = face_material
            .iter()
            .map(|k| k.and_then(|k| diffuse.get(material_names[k]).copied()))
            .collect();
    }
    Ok(m)
}

/// Reads the `Kd r g b` (0..=1) of each `newmtl` of material library `library` into `diffuse`.
fn parse_mtl(
    library: &str,
    bytes: &[u8],
    diffuse: &mut HashMap<String, [u8; 3]>,
) -> Result<(), MeshError> {
    let error = |line: usize, message: String| MeshError::Material {
        library: library.to_owned(),
        at: Location::Line(line as u64 + 1),
        message,
    };
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        error(line, "not valid UTF-8".into())
    })?;
    let mut current: Option<&str> = None;
    for (n, raw) in text.lines().enumerate() {
        let mut tok = raw.split('#').next().unwrap_or("").split_ascii_whitespace();
        match tok.next() {
            Some("newmtl") => current = tok.next(),
            Some("Kd") => {
                let Some(name) = current else {
                    return Err(error(n, "Kd before any newmtl".into()));
                };
                let vals: Vec<&str> = tok.collect();
                // `Kd spectral file` and `Kd xyz x y z` give no sRGB colour: that material has none.
                if matches!(vals.first(), Some(&"spectral") | Some(&"xyz")) {
                    continue;
                }
                // `Kd r` alone is a grey (the format's rule: g and b default to r).
                let rgb = match vals[..] {
                    [r] => [r, r, r],
                    [r, g, b] => [r, g, b],
                    _ => {
                        return Err(error(
                            n,
                            format!("Kd needs r [g b], got {} values", vals.len()),
                        ))
                    }
                };
                let mut c = [0u8; 3];
                for (k, s) in rgb.iter().enumerate() {
                    match s.parse::<f32>() {
                        Ok(v) if (0.0..=1.0).contains(&v) => c[k] = colour_byte(f64::from(v), true),
                        _ => {
                            return Err(error(
                                n,
                                format!("Kd component {s:?} is not a number in 0..=1"),
                            ))
                        }
                    }
                }
                diffuse.insert(name.to_owned(), c);
            }
            _ => {}
        }
    }
    Ok(())
}

fn parse_f32(s: &str, at: Location) -> Result<f32, MeshError> {
    let v: f32 = s
        .parse()
        .map_err(|_| MeshError::parse(FORMAT, at, format!("bad number {s:?}")))?;
    if !v.is_finite() {
        return Err(MeshError::NonFinite { format: FORMAT, at });
    }
    Ok(v)
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn reads_vertices_faces_colours_and_relative_indices() {
        let src = b"# cube-ish\nv 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 1 1 0 0 0 1\nv 0 1 0 1 1 1\nvn 0 0 1\nf 1//1 2//1 3//1 4//1\nf -4 -2 -1\n";
        let m = parse_obj(src).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);
        assert_eq!(m.vertex_colors.unwrap()[1], [0, 255, 0]);
    }

    const TWO_MATERIALS: &[u8] = b"mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl red\nf 1 2 3 4\nusemtl blue\nf 1 3 4\n";

    fn library(text: &'static [u8]) -> impl FnMut(&str) -> Result<Option<Vec<u8>>, MeshError> {
        move |name| Ok((name == "m.mtl").then(|| text.to_vec()))
    }

    #[test]
    fn face_colours_come_from_the_materials_diffuse_colours() {
        let mtl = b"# two\nnewmtl red\nKd 1 0 0.0627\nKs 1 1 1\n\nnewmtl blue\nKd 0 0 1\n";
        let m = parse_obj_with(TWO_MATERIALS, &mut library(mtl)).unwrap();
        assert_eq!(
            m.face_colors.unwrap(),
            vec![[255, 0, 16], [255, 0, 16], [0, 0, 255]]
        );
        // Without its library, or with a face of a material it lacks, the mesh is uncoloured.
        assert_eq!(parse_obj(TWO_MATERIALS).unwrap().face_colors, None);
        // `Kd r` is a grey; a spectral or CIE XYZ colour gives the material none.
        let grey = b"newmtl red\nKd 0.5\nnewmtl blue\nKd 0 0 1\n";
        let m = parse_obj_with(TWO_MATERIALS, &mut library(grey)).unwrap();
        assert_eq!(m.face_colors.unwrap()[0], [128, 128, 128]);
        let xyz = b"newmtl red\nKd xyz 0.4 0.2 0.1\nnewmtl blue\nKd 0 0 1\n";
        let m = parse_obj_with(TWO_MATERIALS, &mut library(xyz)).unwrap();
        assert_eq!(m.face_colors, None);
        let only_red = b"newmtl red\nKd 1 0 0\n";
        let m = parse_obj_with(TWO_MATERIALS, &mut library(only_red)).unwrap();
        assert_eq!(m.face_colors, None);
        assert_eq!(m.triangles.len(), 3);
    }

    #[test]
    fn a_malformed_material_library_names_itself_and_the_line() {
        for (mtl, says) in [
            (
                &b"newmtl red\nKd 1 0\n"[..],
                "Kd needs r [g b], got 2 values",
            ),
            (b"newmtl red\nKd 1 0 2\n", "\"2\" is not a number in 0..=1"),
            (b"newmtl red\nKd 1 0 nan\n", "\"nan\""),
            (b"Kd 1 0 0\n", "before any newmtl"),
        ] {
            let e = parse_obj_with(TWO_MATERIALS, &mut library(mtl)).unwrap_err();
            let text = e.to_string();
            assert!(text.starts_with("material library m.mtl, line "), "{text}");
            assert!(text.contains(says), "{text}");
        }
        let e =
            parse_obj_with(TWO_MATERIALS, &mut library(b"newmtl red\n\nKd x 0 0\n")).unwrap_err();
        assert!(
            matches!(
                e,
                MeshError::Material {
                    at: Location::Line(3),
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n").unwrap_err();
        assert!(
            matches!(
                e,
                MeshError::IndexOutOfRange {
                    at: Location::Line(4),
                    index: 4,
                    vertex_count: 3,
                    ..
                }
            ),
            "{e}"
        );
        let e = parse_obj(b"v 0 0 0\nv nan 0 0\n").unwrap_err();
        assert!(matches!(
            e,
            MeshError::NonFinite {
                at: Location::Line(2),
                ..
            }
        ));
        let e = parse_obj(b"v 0 0 0\nv 1 0\n").unwrap_err();
        assert!(matches!(
            e,
            MeshError::Parse {
                at: Location::Line(2),
                ..
            }
        ));
        let e = parse_obj(b"v 0 0 0\nv 1 0 0\nf 1 2\n").unwrap_err();
        assert!(e.to_string().contains("line 3"), "{e}");
        assert!(matches!(
            parse_obj(b"v 0 0 0\n"),
            Err(MeshError::Empty { .. })
        ));
        assert!(parse_obj(b"v 0 0 0\nf 0 1 1\n").is_err());
    }
}
