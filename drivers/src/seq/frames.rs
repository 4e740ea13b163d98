//! Frames as image files listed in a timestamp CSV (`t_us,file`), one CSV per camera: the stereo
//! frame source of sequence directories and of any "image sequence + timestamps" recording.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use posestreamer_hal::{ErrorType, FrameMeta, PixelFormat, StereoFrameSource, StereoMeta};

use super::{io_err, SeqError};

/// One camera's CSV, read a row at a time.
struct CsvStream {
    path: PathBuf,
    dir: PathBuf,
    lines: std::io::Lines<BufReader<File>>,
    line: usize,
    last_t: u64,
}

impl CsvStream {
    fn open(path: &Path) -> Result<Self, SeqError> {
        let f = File::open(path).map_err(io_err(path))?;
        Ok(Self {
            path: path.to_path_buf(),
            dir: path.parent().map(Path::to_path_buf).unwrap_or_default(),
            lines: BufReader::new(f).lines(),
            line: 0,
            last_t: 0,
        })
    }

    fn parse_err(&self, message: String) -> SeqError {
        SeqError::Parse {
            file: self.path.clone(),
            line: self.line,
            message,
        }
    }

    /// The next row `(t_us, image path, line)`; `None` at end of file.
    fn next_row(&mut self) -> Result<Option<(u64, PathBuf, usize)>, SeqError> {
        loop {
            let Some(l) = self.lines.next() else {
                return Ok(None);
            };
            self.line += 1;
            let l = l.map_err(io_err(&self.path))?;
            let l = l.trim();
            if l.is_empty() || l.starts_with('#') || (self.line == 1 && l.starts_with("t_us")) {
                continue;
            }
            let mut it = l.split(',').map(str::trim);
            let (Some(t), Some(file)) = (it.next(), it.next()) else {
                return Err(self.parse_err(format!("expected `t_us,file`, found {l:?}")));
            };
            let t: u64 = t
                .parse()
                .map_err(|_| self.parse_err(format!("bad t_us {t:?}")))?;
            if t < self.last_t {
                return Err(self.parse_err(format!(
                    "time goes backwards ({t} µs after {} µs)",
                    self.last_t
                )));
            }
            if file.is_empty() {
                return Err(self.parse_err("empty file name".into()));
            }
            self.last_t = t;
            return Ok(Some((t, self.dir.join(file), self.line)));
        }
    }
}

/// A stereo frame source reading PNG / JPEG files listed in a left and a right `frames.csv`.
///
/// Rows are paired in order; their times must agree. Images are delivered as `Rgb8` (grey images
/// are expanded) and must have the declared size. Memory is bounded: one row per camera is buffered.
pub struct ImageSequenceSource {
    csv: [CsvStream; 2],
    pending: Option<[(u64, PathBuf, usize); 2]>,
    width: u32,
    height: u32,
    exposure_us: u32,
    finished: bool,
}

impl ImageSequenceSource {
    /// Opens the two CSVs; images must be `width × height`.
    pub fn open(
        left_csv: &Path,
        right_csv: &Path,
        width: u32,
        height: u32,
    ) -> Result<Self, SeqError> {
        Ok(Self {
            csv: [CsvStream::open(left_csv)?, CsvStream::open(right_csv)?],
            pending: None,
            width,
            height,
            exposure_us: 0,
            finished: false,
        })
    }

    /// The same source reporting `exposure_us` µs per frame (the CSV does not carry it).
    #[must_use]
    pub const fn with_exposure_us(mut self, exposure_us: u32) -> Self {
        self.exposure_us = exposure_us;
        self
    }

    fn fill(&mut self) -> Result<(), SeqError> {
        if self.pending.is_some() || self.finished {
            return Ok(());
        }
        let l = self.csv[0].next_row()?;
        let r = self.csv[1].next_row()?;
        match (l, r) {
            (None, None) => self.finished = true,
            (Some(l), Some(r)) => {
                if l.0 != r.0 {
                    return Err(self.csv[1].parse_err(format!(
                        "right frame at {} µs does not match left frame at {} µs ({}:{})",
                        r.0,
                        l.0,
                        self.csv[0].path.display(),
                        l.2
                    )));
                }
                self.pending = Some([l, r]);
            }
            (Some(_), None) => {
                return Err(self.csv[1].parse_err("fewer rows than the left camera's".into()))
            }
            (None, Some(_)) => {
                return Err(self.csv[0].parse_err("fewer rows than the right camera's".into()))
            }
        }
        Ok(())
    }

    fn decode(&self, path: &Path, out: &mut [u8]) -> Result<(), SeqError> {
        let img = image::open(path).map_err(|e| SeqError::Image {
            file: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if img.width() != self.width || img.height() != self.height {
            return Err(SeqError::Image {
                file: path.to_path_buf(),
                message: format!(
                    "image is {}x{}, the sequence is {}x{}",
                    img.width(),
                    img.height(),
                    self.width,
                    self.height
                ),
            });
        }
        let rgb = img.into_rgb8();
        let raw = rgb.as_raw();
        out[..raw.len()].copy_from_slice(raw);
        Ok(())
    }
}

impl ErrorType for ImageSequenceSource {
    type Error = SeqError;
}

impl StereoFrameSource for ImageSequenceSource {
    fn frame_layout(&self) -> FrameMeta {
        FrameMeta {
            width: self.width,
            height: self.height,
            stride: self.width as usize * 3,
            format: PixelFormat::Rgb8,
            t_us: 0,
            exposure_us: 0,
        }
    }

    fn peek_t_us(&mut self) -> Result<Option<u64>, SeqError> {
        self.fill()?;
        Ok(self.pending.as_ref().map(|p| p[0].0))
    }

    fn capture(
        &mut self,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<Option<StereoMeta>, SeqError> {
        let needed = self.frame_len();
        for b in [&*left, &*right] {
            if b.len() < needed {
                return Err(SeqError::BufferTooSmall {
                    len: b.len(),
                    needed,
                });
            }
        }
        self.fill()?;
        let Some([l, r]) = self.pending.take() else {
            return Ok(None);
        };
        self.decode(&l.1, left)?;
        self.decode(&r.1, right)?;
        let meta = FrameMeta {
            t_us: l.0,
            exposure_us: self.exposure_us,
            ..self.frame_layout()
        };
        Ok(Some(StereoMeta {
            left: meta,
            right: meta,
        }))
    }
}

/// Writes one frame (Rgb8 or Gray8, any stride) as PNG.
pub(super) fn write_png(path: &Path, meta: &FrameMeta, data: &[u8]) -> Result<(), SeqError> {
    let err = |message: String| SeqError::Image {
        file: path.to_path_buf(),
        message,
    };
    let frame = posestreamer_hal::ImageFrame::new(*meta, data).map_err(|e| err(e.to_string()))?;
    let mut packed = Vec::with_capacity(meta.width as usize * meta.height as usize * 3);
    for y in 0..meta.height {
        packed.extend_from_slice(frame.row(y));
    }
    let color = match meta.format {
        PixelFormat::Rgb8 => image::ExtendedColorType::Rgb8,
        PixelFormat::Gray8 => image::ExtendedColorType::L8,
    };
    image::save_buffer_with_format(
        path,
        &packed,
        meta.width,
        meta.height,
        color,
        image::ImageFormat::Png,
    )
    .map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn mismatched_times_and_bad_rows_name_file_and_line() {
        let dir = std::env::temp_dir().join(format!("imgseq_test_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let l = dir.join("l.csv");
        let r = dir.join("r.csv");
        std::fs::write(&l, "t_us,file\n100,a.png\n200,b.png\n").unwrap();
        std::fs::write(&r, "t_us,file\n100,a.png\n201,b.png\n").unwrap();
        let mut s = ImageSequenceSource::open(&l, &r, 4, 4).unwrap();
        assert_eq!(s.peek_t_us().unwrap(), Some(100));
        // The image is missing: the error names it.
        let mut buf = vec![0u8; 48];
        let mut buf2 = vec![0u8; 48];
        let e = s.capture(&mut buf, &mut buf2).unwrap_err().to_string();
        assert!(e.contains("a.png"), "{e}");
        let e = s.peek_t_us().unwrap_err().to_string();
        assert!(e.contains("r.csv:3") && e.contains("does not match"), "{e}");
        std::fs::write(&l, "t_us,file\n100,a.png\nx,b.png\n").unwrap();
        let mut s = ImageSequenceSource::open(&l, &l, 4, 4).unwrap();
        s.peek_t_us().unwrap();
        s.pending = None;
        let e = s.peek_t_us().unwrap_err().to_string();
        assert!(e.contains("l.csv:3: bad t_us"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
