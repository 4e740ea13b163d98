//! STL, ASCII (`solid` … `facet` / `outer loop` / 3 × `vertex` / `endloop` / `endfacet` … `endsolid`)
//! and binary (80-byte header, u32 count, 50 bytes per triangle). A file is binary when its length is
//! exactly `84 + 50 · count`, ASCII when it starts with `solid` otherwise. Vertices are not shared
//! between triangles (the tracker's model welds identical positions).

use super::{Location, MeshData, MeshError};

const FORMAT: &str = "STL";
const HEADER_LEN: usize = 80;
const TRIANGLE_LEN: usize = 50;

/// Parses an STL file (ASCII or binary).
pub fn parse_stl(bytes: &[u8]) -> Result<MeshData, MeshError> {
    if bytes.len() >= HEADER_LEN + 4 {
        let count = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        let binary_len = (count as u64) * TRIANGLE_LEN as u64 + (HEADER_LEN + 4) as u64;
        if binary_len == bytes.len() as u64 {
            return parse_binary(bytes, count);
        }
        if !bytes.starts_with(b"solid") {
            return Err(MeshError::parse(
                FORMAT,
                Location::Byte(80),
                format!(
                    "binary STL declares {count} triangles ({binary_len} bytes) but the file has {} bytes",
                    bytes.len()
                ),
            ));
        }
    }
    if bytes.starts_with(b"solid") {
        return parse_ascii(bytes);
    }
    Err(MeshError::parse(
        FORMAT,
        Location::Byte(0),
        "neither `solid` text nor a complete binary header",
    ))
}

fn parse_binary(bytes: &[u8], count: usize) -> Result<MeshData, MeshError> {
    let mut m = MeshData::default();
    m.positions.reserve(count * 3);
    m.triangles.reserve(count);
    for i in 0..count {
        let base = HEADER_LEN + 4 + i * TRIANGLE_LEN;
        for k in 0..3 {
            let off = base + 12 + k * 12;
            let mut p = [0.0f32; 3];
            for (c, v) in p.iter_mut().enumerate() {
                let o = off + 4 * c;
                *v = f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
                if !v.is_finite() {
                    return Err(MeshError::NonFinite {
                        format: FORMAT,
                        at: Location::Byte(o as u64),
                    });
                }
            }
            m.positions.push(p);
        }
        let v = (3 * i) as u32;
        m.triangles.push([v, v + 1, v + 2]);
    }
    if m.triangles.is_empty() {
        return Err(MeshError::Empty { format: FORMAT });
    }
    Ok(m)
}

fn parse_ascii(bytes: &[u8]) -> Result<MeshData, MeshError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count() as u64
            + 1;
        MeshError::parse(FORMAT, Location::Line(line), "not valid UTF-8")
    })?;
    let mut m = MeshData::default();
    let mut in_facet = false;
    let mut corners = 0;
    let mut ended = false;
    let mut last = 0u64;
    for (n, raw) in text.lines().enumerate() {
        let line = n as u64 + 1;
        last = line;
        let at = Location::Line(line);
        let mut tok = raw.split_ascii_whitespace();
        let Some(word) = tok.next() else { continue };
        if ended {
            // Some exporters concatenate solids.
            if word == "solid" {
                ended = false;
                continue;
            }
            return Err(MeshError::parse(FORMAT, at, "text after endsolid"));
        }
        match word {
            "solid" if n == 0 => {}
            "facet" => {
                if in_facet {
                    return Err(MeshError::parse(FORMAT, at, "facet inside a facet"));
                }
                in_facet = true;
                corners = 0;
            }
            "outer" | "endloop" => {}
            "vertex" => {
                if !in_facet || corners >= 3 {
                    return Err(MeshError::parse(
                        FORMAT,
                        at,
                        "vertex outside a facet or a fourth vertex",
                    ));
                }
                let mut p = [0.0f32; 3];
                for c in &mut p {
                    let s = tok
                        .next()
                        .ok_or_else(|| MeshError::parse(FORMAT, at, "vertex needs x y z"))?;
                    *c = s
                        .parse()
                        .map_err(|_| MeshError::parse(FORMAT, at, format!("bad number {s:?}")))?;
                    if !c.is_finite() {
                        return Err(MeshError::NonFinite { format: FORMAT, at });
                    }
                }
                m.positions.push(p);
                corners += 1;
            }
            "endfacet" => {
                if !in_facet || corners != 3 {
                    return Err(MeshError::parse(
                        FORMAT,
                        at,
                        format!("facet with {corners} vertices"),
                    ));
                }
                let v = (m.positions.len() - 3) as u32;
                m.triangles.push([v, v + 1, v + 2]);
                in_facet = false;
            }
            "endsolid" => {
                if in_facet {
                    return Err(MeshError::parse(FORMAT, at, "endsolid inside a facet"));
                }
                ended = true;
            }
            other => {
                return Err(MeshError::parse(
                    FORMAT,
                    at,
                    format!("unexpected {other:?}"),
                ));
            }
        }
    }
    if !ended {
        return Err(MeshError::parse(
            FORMAT,
            Location::Line(last),
            "file ends before endsolid",
        ));
    }
    if m.triangles.is_empty() {
        return Err(MeshError::Empty { format: FORMAT });
    }
    Ok(m)
}

#[cfg(test)]
mod test {
    use super::*;

    const ASCII: &str = "solid t\nfacet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n  vertex 0 1 0\n endloop\nendfacet\nendsolid t\n";

    fn binary(tris: &[[[f32; 3]; 3]]) -> Vec<u8> {
        let mut b = vec![0u8; 80];
        b.extend((tris.len() as u32).to_le_bytes());
        for t in tris {
            b.extend([0u8; 12]);
            for p in t {
                for c in p {
                    b.extend(c.to_le_bytes());
                }
            }
            b.extend([0u8; 2]);
        }
        b
    }

    #[test]
    fn ascii_and_binary_agree() {
        let a = parse_stl(ASCII.as_bytes()).unwrap();
        assert_eq!(a.triangles, vec![[0, 1, 2]]);
        let b = parse_stl(&binary(&[[
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
        ]]))
        .unwrap();
        assert_eq!(a, b);
        // A binary file whose header happens to start with "solid" is still binary.
        let mut s = binary(&[[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]);
        s[..5].copy_from_slice(b"solid");
        assert_eq!(parse_stl(&s).unwrap(), a);
    }

    #[test]
    fn errors_name_the_place() {
        let e = parse_stl(ASCII.replace("vertex 1 0 0", "vertex 1 nan 0").as_bytes()).unwrap_err();
        assert!(
            matches!(
                e,
                MeshError::NonFinite {
                    at: Location::Line(5),
                    ..
                }
            ),
            "{e}"
        );
        let e = parse_stl(ASCII.replace("  vertex 0 1 0\n", "").as_bytes()).unwrap_err();
        assert!(e.to_string().contains("line 7"), "{e}");
        let mut b = binary(&[[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]; 2]);
        b.pop();
        let e = parse_stl(&b).unwrap_err();
        assert!(e.to_string().contains("byte offset 80"), "{e}");
        let mut b = binary(&[[[0.0, 0.0, 0.0], [1.0, f32::INFINITY, 0.0], [0.0, 1.0, 0.0]]]);
        assert!(matches!(
            parse_stl(&b),
            Err(MeshError::NonFinite {
                at: Location::Byte(112),
                ..
            })
        ));
        b.truncate(10);
        assert!(parse_stl(&b).is_err());
    }
}
