//! PLY (ASCII, binary little- and big-endian): the `vertex` element's `x y z` (and `red green blue`),
//! the `face` element's `vertex_indices` / `vertex_index` list (and colours); other elements and
//! properties are read and skipped.

use super::{colour_byte, push_fan, Location, MeshData, MeshError};

const FORMAT: &str = "PLY";
/// Most vertices per face accepted.
const MAX_FACE_VERTICES: usize = 1024;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }
}

#[derive(Clone, Debug)]
struct Property {
    name: String,
    /// `Some(count type)` for a list.
    list: Option<Scalar>,
    ty: Scalar,
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

#[derive(Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    Little,
    Big,
}

/// Reads values in sequence from the body, ASCII tokens or binary.
struct Body<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: u64,
    encoding: Encoding,
}

impl Body<'_> {
    /// Where the next value starts (ASCII: after skipping whitespace).
    fn at(&mut self) -> Location {
        self.skip_ws();
        match self.encoding {
            Encoding::Ascii => Location::Line(self.line),
            _ => Location::Byte(self.pos as u64),
        }
    }

    fn skip_ws(&mut self) {
        if self.encoding != Encoding::Ascii {
            return;
        }
        while self.pos < self.bytes.len() && self.bytes[self.pos].is_ascii_whitespace() {
            if self.bytes[self.pos] == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
    }

    fn read(&mut self, ty: Scalar) -> Result<f64, MeshError> {
        if self.encoding == Encoding::Ascii {
            self.skip_ws();
            let start = self.pos;
            while self.pos < self.bytes.len() && !self.bytes[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            if start == self.pos {
                return Err(MeshError::parse(FORMAT, self.at(), "data ends early"));
            }
            let s = std::str::from_utf8(&self.bytes[start..self.pos]).unwrap_or("?");
            let v: f64 = if ty.is_float() {
                s.parse().ok()
            } else {
                s.parse::<i64>().ok().map(|i| i as f64)
            }
            .ok_or_else(|| {
                MeshError::parse(FORMAT, self.at(), format!("bad {ty:?} value {s:?}"))
            })?;
            return Ok(v);
        }
        let n = ty.size();
        let Some(b) = self.bytes.get(self.pos..self.pos + n) else {
            return Err(MeshError::parse(FORMAT, self.at(), "data ends early"));
        };
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(b);
        if self.encoding == Encoding::Big {
            a[..n].reverse();
        }
        self.pos += n;
        Ok(match ty {
            Scalar::I8 => f64::from(a[0] as i8),
            Scalar::U8 => f64::from(a[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes([a[0], a[1]])),
            Scalar::U16 => f64::from(u16::from_le_bytes([a[0], a[1]])),
            Scalar::I32 => f64::from(i32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::U32 => f64::from(u32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::F32 => f64::from(f32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::F64 => f64::from_le_bytes(a),
        })
    }
}

fn header(bytes: &[u8]) -> Result<(Encoding, Vec<Element>, usize, u64), MeshError> {
    let mut pos = 0;
    let mut line = 0u64;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        line += 1;
        let at = Location::Line(line);
        let Some(end) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            return Err(MeshError::parse(
                FORMAT,
                at,
                "header ends without end_header",
            ));
        };
        let text = std::str::from_utf8(&bytes[pos..pos + end])
            .map_err(|_| MeshError::parse(FORMAT, at, "header is not text"))?
            .trim_end_matches('\r');
        pos += end + 1;
        let tok: Vec<&str> = text.split_ascii_whitespace().collect();
        if line == 1 {
            if text != "ply" {
                return Err(MeshError::parse(FORMAT, at, "missing the `ply` magic"));
            }
            continue;
        }
        match tok.as_slice() {
            ["format", f, _version] => {
                encoding = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::Little,
                    "binary_big_endian" => Encoding::Big,
                    _ => {
                        return Err(MeshError::parse(
                            FORMAT,
                            at,
                            format!("unknown format {f:?}"),
                        ))
                    }
                });
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => {
                let count = count.parse().map_err(|_| {
                    MeshError::parse(FORMAT, at, format!("bad element count {count:?}"))
                })?;
                elements.push(Element {
                    name: (*name).to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            ["property", "list", ct, it, name] => {
                let (Some(ct), Some(it)) = (Scalar::parse(ct), Scalar::parse(it)) else {
                    return Err(MeshError::parse(FORMAT, at, "unknown list property type"));
                };
                let Some(e) = elements.last_mut() else {
                    return Err(MeshError::parse(FORMAT, at, "property before any element"));
                };
                e.props.push(Property {
                    name: (*name).to_string(),
                    list: Some(ct),
                    ty: it,
                });
            }
            ["property", ty, name] => {
                let Some(ty) = Scalar::parse(ty) else {
                    return Err(MeshError::parse(
                        FORMAT,
                        at,
                        format!("unknown property type {ty:?}"),
                    ));
                };
                let Some(e) = elements.last_mut() else {
                    return Err(MeshError::parse(FORMAT, at, "property before any element"));
                };
                e.props.push(Property {
                    name: (*name).to_string(),
                    list: None,
                    ty,
                });
            }
            ["end_header"] => break,
            _ => {
                return Err(MeshError::parse(
                    FORMAT,
                    at,
                    format!("unexpected header line {text:?}"),
                ))
            }
        }
    }
    let Some(encoding) = encoding else {
        return Err(MeshError::parse(
            FORMAT,
            Location::Line(line),
            "no format line",
        ));
    };
    Ok((encoding, elements, pos, line))
}

/// Parses a PLY file (any of the three encodings).
pub fn parse_ply(bytes: &[u8]) -> Result<MeshData, MeshError> {
    let (encoding, elements, start, header_lines) = header(bytes)?;
    let mut body = Body {
        bytes,
        pos: start,
        line: header_lines + 1,
        encoding,
    };
    let mut m = MeshData::default();
    let mut vcol: Vec<[u8; 3]> = Vec::new();
    let mut fcol: Vec<[u8; 3]> = Vec::new();
    let mut face_at: Vec<Location> = Vec::new();
    let mut raw: Vec<i64> = Vec::new();
    let mut poly: Vec<u32> = Vec::new();
    let mut vertex_count = 0usize;
    let mut saw_faces = false;
    // Every value occupies at least one byte: bound reservations by what the file can hold.
    let cap = |n: usize| n.min(bytes.len());
    for e in &elements {
        let is_vertex = e.name == "vertex";
        let is_face = e.name == "face";
        let find = |n: &str| e.props.iter().position(|p| p.name == n && p.list.is_none());
        let (ix, iy, iz) = (find("x"), find("y"), find("z"));
        let (ir, ig, ib) = (find("red"), find("green"), find("blue"));
        let il = e.props.iter().position(|p| {
            p.list.is_some() && (p.name == "vertex_indices" || p.name == "vertex_index")
        });
        if is_vertex {
            if ix.is_none() || iy.is_none() || iz.is_none() {
                return Err(MeshError::parse(
                    FORMAT,
                    Location::Line(1),
                    "vertex element lacks x, y or z",
                ));
            }
            m.positions.reserve(cap(e.count));
            vertex_count = e.count;
        }
        if is_face {
            if il.is_none() {
                return Err(MeshError::parse(
                    FORMAT,
                    Location::Line(1),
                    "face element lacks vertex_indices",
                ));
            }
            saw_faces = true;
        }
        let mut vals = vec![0.0f64; e.props.len()];
        // An element without properties has no data, whatever its count.
        let count = if e.props.is_empty() { 0 } else { e.count };
        for _ in 0..count {
            let at = body.at();
            for (k, p) in e.props.iter().enumerate() {
                if let Some(ct) = p.list {
                    let n = body.read(ct)?;
                    if !(0.0..=MAX_FACE_VERTICES as f64).contains(&n) || n.fract() != 0.0 {
                        return Err(MeshError::parse(
                            FORMAT,
                            body.at(),
                            format!("bad list length {n}"),
                        ));
                    }
                    let keep = Some(k) == il;
                    if keep {
                        raw.clear();
                    }
                    for _ in 0..n as usize {
                        let v = body.read(p.ty)?;
                        if keep {
                            raw.push(v as i64);
                        }
                    }
                } else {
                    vals[k] = body.read(p.ty)?;
                }
            }
            if is_vertex {
                let p = [
                    vals[ix.unwrap_or(0)],
                    vals[iy.unwrap_or(0)],
                    vals[iz.unwrap_or(0)],
                ]
                .map(|v| v as f32);
                if !p.iter().all(|c| c.is_finite()) {
                    return Err(MeshError::NonFinite { format: FORMAT, at });
                }
                m.positions.push(p);
                if let (Some(r), Some(g), Some(b)) = (ir, ig, ib) {
                    let f = e.props[r].ty.is_float();
                    vcol.push([vals[r], vals[g], vals[b]].map(|v| colour_byte(v, f)));
                }
            }
            if is_face {
                if raw.len() < 3 {
                    return Err(MeshError::parse(
                        FORMAT,
                        at,
                        format!("face with {} vertices", raw.len()),
                    ));
                }
                poly.clear();
                for &i in &raw {
                    if i < 0 || i as usize >= vertex_count {
                        return Err(MeshError::IndexOutOfRange {
                            format: FORMAT,
                            at,
                            index: i,
                            vertex_count,
                        });
                    }
                    poly.push(i as u32);
                }
                let before = m.triangles.len();
                push_fan(&poly, &mut m.triangles);
                if let (Some(r), Some(g), Some(b)) = (ir, ig, ib) {
                    let f = e.props[r].ty.is_float();
                    let c = [vals[r], vals[g], vals[b]].map(|v| colour_byte(v, f));
                    fcol.extend(std::iter::repeat(c).take(m.triangles.len() - before));
                }
                face_at.push(at);
            }
        }
    }
    if !saw_faces || m.triangles.is_empty() {
        return Err(MeshError::Empty { format: FORMAT });
    }
    if !vcol.is_empty() {
        m.vertex_colors = Some(vcol);
    }
    if !fcol.is_empty() {
        m.face_colors = Some(fcol);
    }
    Ok(m)
}

#[cfg(test)]
pub(crate) mod test {
    use super::*;

    /// A unit square (two triangles from one quad) in the given encoding.
    pub(crate) fn square(encoding: &str) -> Vec<u8> {
        let mut out = format!(
            "ply\nformat {encoding} 1.0\ncomment test\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        )
        .into_bytes();
        let v = [
            [0.0f32, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ];
        match encoding {
            "ascii" => {
                for p in v {
                    out.extend(format!("{} {} {} 10 20 30\n", p[0], p[1], p[2]).bytes());
                }
                out.extend(b"4 0 1 2 3\n");
            }
            _ => {
                let big = encoding == "binary_big_endian";
                for p in v {
                    for c in p {
                        out.extend(if big {
                            c.to_be_bytes()
                        } else {
                            c.to_le_bytes()
                        });
                    }
                    out.extend([10, 20, 30]);
                }
                out.push(4);
                for i in 0..4i32 {
                    out.extend(if big {
                        i.to_be_bytes()
                    } else {
                        i.to_le_bytes()
                    });
                }
            }
        }
        out
    }

    #[test]
    fn reads_all_three_encodings_alike() {
        let a = parse_ply(&square("ascii")).unwrap();
        assert_eq!(a.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(a.positions[2], [1.0, 1.0, 0.0]);
        assert_eq!(a.vertex_colors.as_ref().unwrap()[0], [10, 20, 30]);
        assert_eq!(parse_ply(&square("binary_little_endian")).unwrap(), a);
        assert_eq!(parse_ply(&square("binary_big_endian")).unwrap(), a);
    }

    #[test]
    fn errors_name_the_place() {
        let mut s = square("ascii");
        let t = String::from_utf8(s.clone())
            .unwrap()
            .replace("4 0 1 2 3", "4 0 1 2 9");
        let e = parse_ply(t.as_bytes()).unwrap_err();
        assert!(
            matches!(
                e,
                MeshError::IndexOutOfRange {
                    index: 9,
                    vertex_count: 4,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("line 18"), "{e}");
        let t = String::from_utf8(s.clone())
            .unwrap()
            .replace("element vertex 4", "element vertex 5");
        assert!(parse_ply(t.as_bytes()).is_err());
        let t = String::from_utf8(s.clone())
            .unwrap()
            .replace("1 1 0 10", "nan 1 0 10");
        assert!(matches!(
            parse_ply(t.as_bytes()),
            Err(MeshError::NonFinite { .. })
        ));
        let b = square("binary_little_endian");
        let e = parse_ply(&b[..b.len() - 2]).unwrap_err();
        assert!(e.to_string().contains("byte offset"), "{e}");
        s.truncate(20);
        assert!(parse_ply(&s).is_err());
    }
}
