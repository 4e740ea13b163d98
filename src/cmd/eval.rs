//! `posestreamer eval`: compare an estimated trajectory with the ground truth (`DESIGN.md` §5).

use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};

use super::CmdError;
use crate::metrics::{score_all, score_at_frames, EvalInput, EvalReport, Model, TimedPose};
use crate::report::table::eval_table;
use posestreamer_drivers::mesh::{load_mesh, MeshData, MeshError};
use posestreamer_drivers::tum::{read_tum_prefix, TumError};
use posestreamer_hal::StereoCalib;
use posestreamer_tracker::symmetry::Symmetry;

/// Arguments of `posestreamer eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Ground truth, TUM (`t tx ty tz qx qy qz qw`, object → left camera).
    #[arg(long)]
    pub gt: PathBuf,
    /// Estimated trajectory, TUM.
    #[arg(long)]
    pub est: PathBuf,
    /// Object mesh in metres (OBJ, PLY or STL).
    #[arg(long)]
    pub model: PathBuf,
    /// Object symmetry; default: `symmetry` of the sequence's `sequence.toml`, else none.
    #[arg(long, value_enum)]
    pub symmetry: Option<SymmetryArg>,
    /// Stereo calibration (TOML: width, height, fx, fy, cx, cy, `baseline_m`); default: `calib.toml` next
    /// to the ground truth.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// RGB frame times (`t_us,file` CSV); default: `left/frames.csv` next to the ground truth.
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// Write the metrics as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Also score every emitted pose against interpolated truth.
    #[arg(long)]
    pub all: bool,
}

/// The object symmetry on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SymmetryArg {
    /// The cube's 24 rotations (ADD-S, `e_r` modulo symmetry).
    Cube,
    /// No symmetry (ADD).
    None,
}

impl From<SymmetryArg> for Symmetry {
    fn from(s: SymmetryArg) -> Self {
        match s {
            SymmetryArg::Cube => Self::Cube,
            SymmetryArg::None => Self::None,
        }
    }
}

/// Why the inputs of `eval` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file failed to open or read.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line of a text file is malformed.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// 1-based line (0: the whole file).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A needed input was not given and has no default.
    #[error("{what}: {path} does not exist; give {flag}")]
    Missing {
        /// What is missing.
        what: &'static str,
        /// The default path tried.
        path: String,
        /// The flag to pass.
        flag: &'static str,
    },
}

/// Runs `posestreamer eval`.
pub fn run(args: EvalArgs) -> Result<(), CmdError> {
    let seq_dir = args.gt.parent().map(Path::to_path_buf).unwrap_or_default();
    let (mut gt, gt_cut) = read_trajectory(&args.gt)?;
    let (est, est_cut) = read_trajectory(&args.est)?;
    // A cut estimate is scored over the span it covers: later instants would be scored with its
    // last pose, as if the tracker had stopped there.
    if est_cut.is_some() {
        let end_us = est.last().map_or(0, |p| p.t_us);
        gt.retain(|g| g.t_us <= end_us);
    }
    let mesh = load_model(&args.model)?;
    let model = Model::from_mesh(&mesh.positions, &mesh.triangles)
        .map_err(|e| format!("{}: {e}", args.model.display()))?;
    let symmetry = match args.symmetry {
        Some(s) => s.into(),
        None => sequence_symmetry(&seq_dir.join("sequence.toml"))?,
    };
    let calib_path = args.calib.unwrap_or_else(|| seq_dir.join("calib.toml"));
    if !calib_path.exists() {
        return Err(EvalError::Missing {
            what: "calibration",
            path: calib_path.display().to_string(),
            flag: "--calib",
        }
        .into());
    }
    let calib = read_calib(&calib_path)?;
    let input = EvalInput {
        model: &model,
        gt: &gt,
        est: &est,
        calib: &calib,
        symmetry,
    };

    let frames_path = args
        .frames
        .clone()
        .unwrap_or_else(|| seq_dir.join("left").join("frames.csv"));
    let at_frames = if frames_path.exists() {
        let times = read_frame_times(&frames_path)?;
        Some(score_at_frames(&input, &times).map_err(|e| format!("{}: {e}", args.gt.display()))?)
    } else if args.frames.is_some() || !args.all {
        return Err(EvalError::Missing {
            what: "RGB frame times",
            path: frames_path.display().to_string(),
            flag: "--frames (or --all to score every estimate)",
        }
        .into());
    } else {
        None
    };
    let all = if args.all {
        Some(score_all(&input).map_err(|e| format!("{}: {e}", args.gt.display()))?)
    } else {
        None
    };

    println!(
        "# {} vs {} (model {}, diameter {:.4} m, {} points, symmetry {})",
        args.est.display(),
        args.gt.display(),
        args.model.display(),
        model.diameter_m(),
        model.points().len(),
        crate::metrics::symmetry_name(symmetry)
    );
    println!(
        "# speed bins by the true mean projected vertex speed v (left camera): Regular v < {} px/s, \
         Medium < {} px/s, Faster ≥ {} px/s, Extreme ≥ {} px/s (part of Faster)",
        crate::metrics::REGULAR_MAX_PX_S,
        crate::metrics::MEDIUM_MAX_PX_S,
        crate::metrics::MEDIUM_MAX_PX_S,
        crate::metrics::EXTREME_MIN_PX_S
    );
    if let Some(r) = &at_frames {
        print_report("At RGB frame times (latest estimate ≤ t + 1 ms)", r);
    }
    if let Some(r) = &all {
        print_report("Every emitted pose (interpolated truth)", r);
    }
    // Why the scores cover only part of the input (a corrupt or truncated file).
    let cuts: Vec<String> = [gt_cut, est_cut]
        .iter()
        .flatten()
        .map(ToString::to_string)
        .collect();
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "input_errors": cuts,
            "gt": args.gt.display().to_string(),
            "est": args.est.display().to_string(),
            "model": args.model.display().to_string(),
            "at_frames": at_frames,
            "all": all,
        });
        let text = serde_json::to_string_pretty(&json)?;
        std::fs::write(path, text + "\n").map_err(|source| EvalError::Io {
            file: path.display().to_string(),
            source,
        })?;
        println!("wrote {}", path.display());
    }
    if cuts.is_empty() {
        return Ok(());
    }
    Err(format!(
        "{} (the metrics above score the poses before it{})",
        cuts.join("; "),
        if gt.is_empty() {
            "; no truth was left"
        } else {
            ""
        }
    )
    .into())
}

/// A trajectory's valid poses and, when it is corrupt or truncated after at least one pose, the
/// error that cut it; a file without a single valid pose is an error.
fn read_trajectory(path: &Path) -> Result<(Vec<TimedPose>, Option<TumError>), CmdError> {
    let read = read_tum_prefix(path);
    match read.error {
        Some(e) if read.poses.is_empty() => Err(e.into()),
        error => Ok((read.poses.iter().map(TimedPose::from_tum).collect(), error)),
    }
}

fn print_report(title: &str, r: &EvalReport) {
    println!("\n## {title}\n");
    print!("{}", eval_table(r));
    if r.outside_truth > 0 {
        println!(
            "\n{} instants lie outside the ground truth's time span and are not scored.",
            r.outside_truth
        );
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> EvalError + '_ {
    move |source| EvalError::Io {
        file: path.display().to_string(),
        source,
    }
}

/// Reads `calib.toml`: flat keys width, height, fx, fy, cx, cy, `baseline_m` (or the same keys in a
/// `[calibration]` table, as in a board profile); other keys are ignored.
pub fn read_calib(path: &Path) -> Result<StereoCalib, EvalError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let parse = |message: String| EvalError::Parse {
        file: file.clone(),
        line: 0,
        message,
    };
    let value: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].lines().count().max(1))
            .unwrap_or(0);
        EvalError::Parse {
            file: file.clone(),
            line,
            message: e.message().to_string(),
        }
    })?;
    let table = match value.get("calibration").and_then(toml::Value::as_table) {
        Some(t) if !value.contains_key("fx") => t,
        _ => &value,
    };
    let num = |key: &str| -> Result<f64, EvalError> {
        match table.get(key) {
            Some(toml::Value::Float(f)) => Ok(*f),
            Some(toml::Value::Integer(i)) => Ok(*i as f64),
            Some(other) => Err(parse(format!("key `{key}` = {other} is not a number"))),
            None => Err(parse(format!("missing key `{key}`"))),
        }
    };
    let size = |key: &str| -> Result<u32, EvalError> {
        let v = num(key)?;
        if v.fract() != 0.0 || !(1.0..=f64::from(u32::MAX)).contains(&v) {
            return Err(parse(format!(
                "key `{key}` = {v} is not a positive integer"
            )));
        }
        Ok(v as u32)
    };
    let calib = StereoCalib {
        width: size("width")?,
        height: size("height")?,
        fx: num("fx")?,
        fy: num("fy")?,
        cx: num("cx")?,
        cy: num("cy")?,
        baseline_m: num("baseline_m")?,
    };
    calib.validate().map_err(|e| parse(e.to_string()))?;
    Ok(calib)
}

/// Reads `frames.csv` (header `t_us,file`): the frame times, µs, in file order (must not decrease).
pub fn read_frame_times(path: &Path) -> Result<Vec<u64>, EvalError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let mut times: Vec<u64> = Vec::new();
    let mut lines = text.lines().enumerate();
    let err = |line: usize, message: String| EvalError::Parse {
        file: file.clone(),
        line,
        message,
    };
    match lines.next() {
        Some((_, h)) if h.trim().split(',').next().map(str::trim) == Some("t_us") => {}
        Some((_, h)) => return Err(err(1, format!("expected header `t_us,file`, found {h:?}"))),
        None => return Err(err(1, "empty file, expected header `t_us,file`".into())),
    }
    for (i, line) in lines {
        let l = line.trim();
        if l.is_empty() {
            continue;
        }
        let field = l.split(',').next().unwrap_or("").trim();
        let t: u64 = field
            .parse()
            .map_err(|_| err(i + 1, format!("bad t_us {field:?}")))?;
        if let Some(&prev) = times.last() {
            if t < prev {
                return Err(err(
                    i + 1,
                    format!("time goes backwards ({t} µs after {prev} µs)"),
                ));
            }
        }
        times.push(t);
    }
    Ok(times)
}

/// The `symmetry` of a `sequence.toml` (top level or in an `[object]` table); none when the file or the
/// key is absent.
fn sequence_symmetry(path: &Path) -> Result<Symmetry, EvalError> {
    if !path.exists() {
        return Ok(Symmetry::None);
    }
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| EvalError::Parse {
            file: file.clone(),
            line: 0,
            message: e.message().to_string(),
        })?;
    let value = table.get("symmetry").or_else(|| {
        table
            .get("object")
            .and_then(toml::Value::as_table)
            .and_then(|t| t.get("symmetry"))
    });
    match value.map(|v| v.as_str()) {
        None => Ok(Symmetry::None),
        Some(Some("cube")) => Ok(Symmetry::Cube),
        Some(Some("none")) => Ok(Symmetry::None),
        Some(other) => Err(EvalError::Parse {
            file,
            line: 0,
            message: format!("symmetry = {other:?}: expected \"cube\" or \"none\""),
        }),
    }
}

/// Reads the mesh with `posestreamer_drivers::mesh::load_mesh` (OBJ, PLY, STL); errors name the file.
fn load_model(path: &Path) -> Result<MeshData, CmdError> {
    load_mesh(path).map_err(|e| match e {
        MeshError::Io { .. } | MeshError::UnknownFormat { .. } => e.into(),
        other => format!("{}: {other}", path.display()).into(),
    })
}
