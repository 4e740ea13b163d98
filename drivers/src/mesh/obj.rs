//! Wavefront OBJ: `v x y z [w | r g b]` and `f i[/t[/n]] ...` (1-based or negative, relative
//! indices); everything else (normals, texture coordinates, groups, materials) is ignored.

use super::{colour_byte, push_fan, Location, MeshData, MeshError};

const FORMAT: &str = "OBJ";

/// Parses OBJ text.
pub fn parse_obj(bytes: &[u8]) -> Result<MeshData, MeshError> {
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
    Ok(m)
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
