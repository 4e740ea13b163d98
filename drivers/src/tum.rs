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

/// Reads a whole TUM file (trajectories are small: one line per pose). Lines starting with `#` are skipped.
/// Times must not decrease; quaternions are normalised and must not be zero.
pub fn read_tum(path: &Path) -> Result<Vec<TumPose>, TumError> {
    let file = path.display().to_string();
    let f = std::fs::File::open(path).map_err(|source| TumError::Io {
        file: file.clone(),
        source,
    })?;
    parse_tum(std::io::BufReader::new(f), &file)
}

/// Parses TUM text from any reader; `file` names it in errors.
pub fn parse_tum(input: impl BufRead, file: &str) -> Result<Vec<TumPose>, TumError> {
    let mut out: Vec<TumPose> = Vec::new();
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
    Ok(out)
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
}
