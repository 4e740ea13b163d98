//! TUM trajectory files: `t tx ty tz qx qy qz qw` per line, t in seconds, metres, quaternion x,y,z,w.
//!
//! In this project a TUM pose maps object coordinates to left-camera coordinates (`DESIGN.md` §4.1).

use std::io::{BufRead, Write};
use std::path::Path;

use crate::timefmt::{format_seconds_us, parse_seconds_us};

/// One timestamped pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TumPose {
    /// Time, µs.
    pub t_us: u64,
    /// Translation, metres.
    pub position_m: [f64; 3],
    /// Unit quaternion, order w, x, y, z (the file stores x, y, z, w).
    pub orientation_wxyz: [f64; 4],
}

/// Why a TUM file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TumError {
    /// The file failed.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line is malformed.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// What a TUM file holds up to its first bad line: the poses before it, and the error (`None`: the
/// whole file was read).
#[derive(Debug)]
pub struct TumPrefix {
    /// The valid poses before the error, in file order.
    pub poses: Vec<TumPose>,
    /// Why reading stopped early.
    pub error: Option<TumError>,
}

impl TumPrefix {
    /// The poses when the whole file was valid, else the error.
    pub fn into_result(self) -> Result<Vec<TumPose>, TumError> {
        match self.error {
            None => Ok(self.poses),
            Some(e) => Err(e),
        }
    }
}

/// Reads a whole TUM file (trajectories are small: one line per pose). Lines starting with `#` are skipped.
/// Times must not decrease; quaternions are normalised and must not be zero.
pub fn read_tum(path: &Path) -> Result<Vec<TumPose>, TumError> {
    read_tum_prefix(path).into_result()
}

/// [`read_tum`] that keeps the valid poses before a corrupt or truncated line.
pub fn read_tum_prefix(path: &Path) -> TumPrefix {
    let file = path.display().to_string();
    match std::fs::File::open(path) {
        Ok(f) => parse_tum_prefix(std::io::BufReader::new(f), &file),
        Err(source) => TumPrefix {
            poses: Vec::new(),
            error: Some(TumError::Io { file, source }),
        },
    }
}

/// Parses TUM text from any reader; `file` names it in errors.
pub fn parse_tum(input: impl BufRead, file: &str) -> Result<Vec<TumPose>, TumError> {
    parse_tum_prefix(input, file).into_result()
}

/// [`parse_tum`] that keeps the valid poses before a corrupt or truncated line.
pub fn parse_tum_prefix(input: impl BufRead, file: &str) -> TumPrefix {
    let mut poses = Vec::new();
    let error = parse_into(input, file, &mut poses).err();
    TumPrefix { poses, error }
}

fn parse_into(input: impl BufRead, file: &str, out: &mut Vec<TumPose>) -> Result<(), TumError> {
    for (i, line) in input.lines().enumerate() {
        let line = line.map_err(|source| TumError::Io {
            file: file.into(),
            source,
        })?;
        let err = |message: String| TumError::Parse {
            file: file.into(),
            line: i + 1,
            message,
        };
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = l.split_ascii_whitespace().collect();
        if f.len() != 8 {
            return Err(err(format!(
                "expected 8 fields `t tx ty tz qx qy qz qw`, found {}",
                f.len()
            )));
        }
        let t_us = parse_seconds_us(f[0]).ok_or_else(|| err(format!("bad time {:?}", f[0])))?;
        let mut v = [0.0f64; 7];
        for (k, s) in f[1..].iter().enumerate() {
            v[k] = s.parse().map_err(|_| err(format!("bad number {s:?}")))?;
            if !v[k].is_finite() {
                return Err(err(format!("non-finite value {s:?}")));
            }
        }
        let n = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
        if n < 1e-9 {
            return Err(err("zero quaternion".into()));
        }
        if let Some(prev) = out.last() {
            if t_us < prev.t_us {
                return Err(err(format!(
                    "time goes backwards ({} µs after {} µs)",
                    t_us, prev.t_us
                )));
            }
        }
        out.push(TumPose {
            t_us,
            position_m: [v[0], v[1], v[2]],
            orientation_wxyz: [v[6] / n, v[3] / n, v[4] / n, v[5] / n],
        });
    }
    Ok(())
}

/// Writes poses as TUM text (9 significant decimals for metres and quaternions).
pub fn write_tum(mut out: impl Write, poses: &[TumPose]) -> std::io::Result<()> {
    for p in poses {
        write_tum_line(&mut out, p)?;
    }
    out.flush()
}

/// Writes one pose as a TUM line.
pub fn write_tum_line(out: &mut impl Write, p: &TumPose) -> std::io::Result<()> {
    let [w, x, y, z] = p.orientation_wxyz;
    let [tx, ty, tz] = p.position_m;
    writeln!(
        out,
        "{} {tx:.9} {ty:.9} {tz:.9} {x:.9} {y:.9} {z:.9} {w:.9}",
        format_seconds_us(p.t_us)
    )
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let poses = vec![
            TumPose {
                t_us: 1,
                position_m: [0.1, -0.2, 0.5],
                orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            },
            TumPose {
                t_us: 2_000_001,
                position_m: [0.0, 0.0, 1.0],
                orientation_wxyz: [0.5, 0.5, 0.5, 0.5],
            },
        ];
        let mut buf = Vec::new();
        write_tum(&mut buf, &poses).unwrap();
        let back = parse_tum(&buf[..], "x.tum").unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].t_us, 2_000_001);
        for (a, b) in back.iter().zip(&poses) {
            for k in 0..3 {
                assert!((a.position_m[k] - b.position_m[k]).abs() < 1e-9);
            }
            for k in 0..4 {
                assert!((a.orientation_wxyz[k] - b.orientation_wxyz[k]).abs() < 1e-9);
            }
        }
        let e =
            parse_tum(&b"# c\n1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n"[..], "g.tum").unwrap_err();
        assert_eq!(
            e.to_string(),
            "g.tum:3: time goes backwards (500000 µs after 1000000 µs)"
        );
        let e = parse_tum(&b"1.0 0 0 nan 0 0 0 1\n"[..], "g.tum").unwrap_err();
        assert!(e.to_string().starts_with("g.tum:1: non-finite"));
        assert!(parse_tum(&b"1.0 0 0 0 0 0 0\n"[..], "g.tum").is_err());
        assert!(parse_tum(&b"1.0 0 0 0 0 0 0 0\n"[..], "g.tum").is_err());
    }

    #[test]
    fn a_truncated_file_keeps_the_poses_before_the_cut() {
        let text =
            b"# t tx ty tz qx qy qz qw\n0.001 0 0 0.5 0 0 0 1\n0.002 0 0 0.6 0 0 0 1\n0.003 0 0";
        let p = parse_tum_prefix(&text[..], "cut.tum");
        let t: Vec<u64> = p.poses.iter().map(|q| q.t_us).collect();
        assert_eq!(t, [1000, 2000]);
        assert_eq!(
            p.error.map(|e| e.to_string()).as_deref(),
            Some("cut.tum:4: expected 8 fields `t tx ty tz qx qy qz qw`, found 3")
        );
    }
}
