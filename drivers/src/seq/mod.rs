//! The sequence directory of `DESIGN.md` §4.1: what `sim` writes and `track` reads.
//!
//! ```text
//! SEQ/sequence.toml  calib.toml  model.obj (+ model.mtl)  gt.tum
//!     left/frames.csv  left/frames/000000.png ...  left/events.txt
//!     right/...
//! ```
//! [`SequenceWriter`] writes one; [`SequenceDir`] opens one and yields the hal streams again: frames
//! through [`ImageSequenceSource`] (also the generic "image files + timestamp CSV" replay driver) and
//! events through [`crate::events::text::TextEventReader`], both with bounded memory.

mod frames;
mod obj;

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use posestreamer_hal::calib::CalibError;
use posestreamer_hal::{Event, StereoCalib, StereoMeta};
use serde::{Deserialize, Serialize};

use crate::events::text::{TextEventReader, TextEventWriter};
use crate::mesh::MeshData;
use crate::tum::{self, TumPose};

pub use frames::ImageSequenceSource;
pub use obj::write_obj;

/// File names inside a sequence directory.
pub mod names {
    /// Sequence metadata.
    pub const SEQUENCE: &str = "sequence.toml";
    /// Stereo calibration.
    pub const CALIB: &str = "calib.toml";
    /// Object model.
    pub const MODEL: &str = "model.obj";
    /// Ground truth trajectory.
    pub const GT: &str = "gt.tum";
    /// Left camera folder.
    pub const LEFT: &str = "left";
    /// Right camera folder.
    pub const RIGHT: &str = "right";
    /// Frame index inside a camera folder.
    pub const FRAMES_CSV: &str = "frames.csv";
    /// Frame images folder inside a camera folder.
    pub const FRAMES_DIR: &str = "frames";
    /// Events inside a camera folder.
    pub const EVENTS: &str = "events.txt";
}

/// Why a sequence directory could not be written or read; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum SeqError {
    /// A file could not be created, read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A text file is malformed.
    #[error("{}{}: {message}", file.display(), at_line(*line))]
    Parse {
        /// The file.
        file: PathBuf,
        /// 1-based line (0 when unknown).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// An image could not be decoded or encoded, or has the wrong size.
    #[error("{file}: {message}")]
    Image {
        /// The image file.
        file: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A caller buffer is too small for a frame.
    #[error("frame buffer of {len} B is shorter than the {needed} B needed")]
    BufferTooSmall {
        /// Bytes given.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
}

impl posestreamer_hal::Error for SeqError {
    fn kind(&self) -> posestreamer_hal::ErrorKind {
        match self {
            Self::Io { .. } => posestreamer_hal::ErrorKind::Io,
            Self::BufferTooSmall { .. } => posestreamer_hal::ErrorKind::BufferTooSmall,
            _ => posestreamer_hal::ErrorKind::Corrupt,
        }
    }
}

/// `:LINE` for a known line, nothing for 0 (unknown).
fn at_line(line: usize) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(":{line}")
    }
}

/// The 1-based line of `text` that sets `key` (`key = ...`), 0 when none does.
fn key_line(text: &str, key: &str) -> usize {
    text.lines()
        .position(|l| {
            l.trim_start()
                .strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map_or(0, |i| i + 1)
}

fn io_err(file: &Path) -> impl FnOnce(std::io::Error) -> SeqError + '_ {
    move |source| SeqError::Io {
        file: file.to_path_buf(),
        source,
    }
}

/// `sequence.toml`: what the sequence is. Unknown keys and tables are ignored when reading.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceInfo {
    /// Short name.
    #[serde(default)]
    pub name: String,
    /// Scene label (free text; the simulator writes "a", "b" or "c").
    #[serde(default)]
    pub scene: String,
    /// Seed the sequence was generated with (0 for recordings).
    #[serde(default)]
    pub seed: u64,
    /// Object model file, relative to the directory.
    #[serde(default = "default_model")]
    pub model: String,
    /// Object symmetry: "cube" or "none".
    #[serde(default = "default_symmetry")]
    pub symmetry: String,
    /// Object diameter (largest vertex distance), metres.
    #[serde(default)]
    pub diameter_m: f64,
    /// Sequence length, s (0 when unknown).
    #[serde(default)]
    pub seconds: f64,
    /// RGB exposure, µs (0 when unknown; `frames.csv` does not carry it).
    #[serde(default)]
    pub exposure_us: u32,
    /// Who wrote it (free text).
    #[serde(default)]
    pub generator: String,
}

fn default_model() -> String {
    names::MODEL.into()
}

fn default_symmetry() -> String {
    "none".into()
}

impl Default for SequenceInfo {
    fn default() -> Self {
        Self {
            name: String::new(),
            scene: String::new(),
            seed: 0,
            model: default_model(),
            symmetry: default_symmetry(),
            diameter_m: 0.0,
            seconds: 0.0,
            exposure_us: 0,
            generator: String::new(),
        }
    }
}

/// `calib.toml`: the rectified stereo calibration (unknown keys ignored).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibFile {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels ((0, 0) = centre of the top-left pixel).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Right camera at +baseline along x, metres.
    pub baseline_m: f64,
}

impl From<StereoCalib> for CalibFile {
    fn from(c: StereoCalib) -> Self {
        Self {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            baseline_m: c.baseline_m,
        }
    }
}

impl From<CalibFile> for StereoCalib {
    fn from(c: CalibFile) -> Self {
        Self {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            baseline_m: c.baseline_m,
        }
    }
}

/// Which camera of the pair a file belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left (reference) camera.
    Left,
    /// The right camera.
    Right,
}

impl Side {
    /// The camera's folder name.
    pub const fn dir(self) -> &'static str {
        match self {
            Self::Left => names::LEFT,
            Self::Right => names::RIGHT,
        }
    }
}

struct CameraWriter {
    dir: PathBuf,
    csv: BufWriter<File>,
    csv_path: PathBuf,
    events: TextEventWriter<BufWriter<File>>,
    events_path: PathBuf,
}

impl CameraWriter {
    fn create(root: &Path, side: Side) -> Result<Self, SeqError> {
        let dir = root.join(side.dir());
        let frames = dir.join(names::FRAMES_DIR);
        std::fs::create_dir_all(&frames).map_err(io_err(&frames))?;
        let csv_path = dir.join(names::FRAMES_CSV);
        let mut csv = BufWriter::new(File::create(&csv_path).map_err(io_err(&csv_path))?);
        writeln!(csv, "t_us,file").map_err(io_err(&csv_path))?;
        let events_path = dir.join(names::EVENTS);
        let events = TextEventWriter::new(BufWriter::new(
            File::create(&events_path).map_err(io_err(&events_path))?,
        ));
        Ok(Self {
            dir,
            csv,
            csv_path,
            events,
            events_path,
        })
    }
}

/// Writes a sequence directory, streaming: frames, events and truth as they come.
pub struct SequenceWriter {
    root: PathBuf,
    calib: StereoCalib,
    cams: [CameraWriter; 2],
    gt: BufWriter<File>,
    gt_path: PathBuf,
    frame_index: u64,
}

impl SequenceWriter {
    /// Creates `root` (and parents) and writes `sequence.toml`, `calib.toml` and the model; the
    /// model goes to `info.model` (OBJ with an MTL of its face colours).
    pub fn create(
        root: &Path,
        info: &SequenceInfo,
        calib: &StereoCalib,
        model: &MeshData,
    ) -> Result<Self, SeqError> {
        std::fs::create_dir_all(root).map_err(io_err(root))?;
        let write_toml = |name: &str, text: Result<String, toml::ser::Error>| {
            let path = root.join(name);
            let text = text.map_err(|e| SeqError::Parse {
                file: path.clone(),
                line: 0,
                message: e.to_string(),
            })?;
            std::fs::write(&path, text).map_err(io_err(&path))
        };
        write_toml(names::SEQUENCE, toml::to_string(info))?;
        write_toml(names::CALIB, toml::to_string(&CalibFile::from(*calib)))?;
        let model_path = root.join(&info.model);
        write_obj(&model_path, model)?;
        let gt_path = root.join(names::GT);
        let mut gt = BufWriter::new(File::create(&gt_path).map_err(io_err(&gt_path))?);
        writeln!(
            gt,
            "# t tx ty tz qx qy qz qw (object -> left camera, metres)"
        )
        .map_err(io_err(&gt_path))?;
        Ok(Self {
            root: root.to_path_buf(),
            calib: *calib,
            cams: [
                CameraWriter::create(root, Side::Left)?,
                CameraWriter::create(root, Side::Right)?,
            ],
            gt,
            gt_path,
            frame_index: 0,
        })
    }

    /// The directory being written.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Writes one stereo pair as PNG (Rgb8 or Gray8, tightly packed or strided) and its CSV rows.
    pub fn write_frame(
        &mut self,
        meta: &StereoMeta,
        left: &[u8],
        right: &[u8],
    ) -> Result<(), SeqError> {
        let rel = format!("{}/{:06}.png", names::FRAMES_DIR, self.frame_index);
        for (cam, (m, data)) in self
            .cams
            .iter_mut()
            .zip([(&meta.left, left), (&meta.right, right)])
        {
            let path = cam.dir.join(&rel);
            frames::write_png(&path, m, data)?;
            writeln!(cam.csv, "{},{rel}", m.t_us).map_err(io_err(&cam.csv_path))?;
        }
        self.frame_index += 1;
        Ok(())
    }

    /// Appends events of one camera (time ordered).
    pub fn write_events(&mut self, side: Side, events: &[Event]) -> Result<(), SeqError> {
        let cam = &mut self.cams[side as usize];
        cam.events.write(events).map_err(io_err(&cam.events_path))
    }

    /// Appends one ground-truth pose.
    pub fn write_truth(&mut self, pose: &TumPose) -> Result<(), SeqError> {
        tum::write_tum_line(&mut self.gt, pose).map_err(io_err(&self.gt_path))
    }

    /// Flushes every file.
    pub fn finish(self) -> Result<(), SeqError> {
        let _ = self.calib;
        for cam in self.cams {
            let CameraWriter {
                mut csv,
                csv_path,
                events,
                events_path,
                ..
            } = cam;
            csv.flush().map_err(io_err(&csv_path))?;
            events.finish().map_err(io_err(&events_path))?;
        }
        let mut gt = self.gt;
        gt.flush().map_err(io_err(&self.gt_path))
    }
}

/// An opened sequence directory.
#[derive(Clone, Debug)]
pub struct SequenceDir {
    root: PathBuf,
    info: SequenceInfo,
    calib: StereoCalib,
}

/// Reads and parses a TOML file; returns its text too, for the lines of later checks.
fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<(T, String), SeqError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let value = toml::from_str(&text).map_err(|e| {
        let line = e.span().map_or(0, |s| {
            text[..s.start.min(text.len())].matches('\n').count() + 1
        });
        SeqError::Parse {
            file: path.to_path_buf(),
            line,
            message: e.message().trim().to_string(),
        }
    })?;
    Ok((value, text))
}

impl SequenceDir {
    /// Opens `root`: reads `sequence.toml` (optional; defaults when absent) and `calib.toml`.
    pub fn open(root: &Path) -> Result<Self, SeqError> {
        let seq_path = root.join(names::SEQUENCE);
        let info = if seq_path.exists() {
            read_toml(&seq_path)?.0
        } else {
            SequenceInfo::default()
        };
        let calib_path = root.join(names::CALIB);
        let (calib, text) = read_toml::<CalibFile>(&calib_path)?;
        let calib = StereoCalib::from(calib);
        calib.validate().map_err(|e| SeqError::Parse {
            file: calib_path.clone(),
            line: match e {
                CalibError::Invalid { field, .. } => key_line(&text, field),
                CalibError::EmptyImage => {
                    key_line(&text, if calib.width == 0 { "width" } else { "height" })
                }
            },
            message: e.to_string(),
        })?;
        Ok(Self {
            root: root.to_path_buf(),
            info,
            calib,
        })
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `sequence.toml`.
    pub const fn info(&self) -> &SequenceInfo {
        &self.info
    }

    /// `calib.toml`.
    pub const fn calib(&self) -> StereoCalib {
        self.calib
    }

    /// Path of the object model.
    pub fn model_path(&self) -> PathBuf {
        self.root.join(&self.info.model)
    }

    /// Path of a camera's file (`frames.csv`, `events.txt`).
    pub fn camera_file(&self, side: Side, name: &str) -> PathBuf {
        self.root.join(side.dir()).join(name)
    }

    /// The stereo frame stream (`left/frames.csv` + `right/frames.csv`).
    pub fn frames(&self) -> Result<ImageSequenceSource, SeqError> {
        Ok(ImageSequenceSource::open(
            &self.camera_file(Side::Left, names::FRAMES_CSV),
            &self.camera_file(Side::Right, names::FRAMES_CSV),
            self.calib.width,
            self.calib.height,
        )?
        .with_exposure_us(self.info.exposure_us))
    }

    /// A camera's event stream (`events.txt`, RPG text).
    pub fn events(&self, side: Side) -> Result<TextEventReader<BufReader<File>>, SeqError> {
        let path = self.camera_file(side, names::EVENTS);
        let f = File::open(&path).map_err(io_err(&path))?;
        let res = (self.calib.width as u16, self.calib.height as u16);
        Ok(TextEventReader::new(BufReader::new(f), res))
    }

    /// The ground truth (`gt.tum`).
    pub fn truth(&self) -> Result<Vec<TumPose>, SeqError> {
        let path = self.root.join(names::GT);
        tum::read_tum(&path).map_err(|e| match e {
            tum::TumError::Io { source, .. } => SeqError::Io { file: path, source },
            tum::TumError::Parse { line, message, .. } => SeqError::Parse {
                file: path,
                line,
                message,
            },
        })
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn sequence_toml_ignores_unknown_keys() {
        let info: SequenceInfo =
            toml::from_str("name = \"x\"\nscene = \"lab 3\"\nfuture = 1\n[extra]\nk = \"v\"\n")
                .unwrap();
        assert_eq!(info.name, "x");
        assert_eq!(info.scene, "lab 3");
        assert_eq!(info.model, "model.obj");
    }

    #[test]
    fn bad_calib_names_file_and_line() {
        let dir = std::env::temp_dir().join(format!("seq_badcalib_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join(names::CALIB),
            "width = 10\nheight = 10\nfx = \"a\"\nfy = 1.0\ncx = 1.0\ncy = 1.0\nbaseline_m = 0.1\n",
        )
        .unwrap();
        let e = SequenceDir::open(&dir).unwrap_err().to_string();
        assert!(e.contains("calib.toml:3"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
