//! Timestamped image frames and the stereo frame source.

use crate::error::ErrorType;
use core::fmt;

/// The pixel layout of a frame buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// One byte per pixel, linear 0..=255 intensity.
    Gray8,
    /// Three bytes per pixel, R, G, B in that order.
    Rgb8,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Gray8 => 1,
            Self::Rgb8 => 3,
        }
    }
}

/// Describes a frame without its pixels: geometry, layout and timing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameMeta {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Bytes from the start of one row to the start of the next (≥ width × bytes per pixel).
    pub stride: usize,
    /// Pixel layout.
    pub format: PixelFormat,
    /// Sensor time at the middle of the exposure, µs.
    pub t_us: u64,
    /// Exposure duration, µs (motion blur spans `t_us ± exposure_us / 2`).
    pub exposure_us: u32,
}

impl FrameMeta {
    /// Bytes of buffer needed to hold the frame: `stride × (height − 1) + width × bpp`.
    pub const fn buffer_len(&self) -> usize {
        if self.height == 0 {
            return 0;
        }
        self.stride * (self.height as usize - 1)
            + self.width as usize * self.format.bytes_per_pixel()
    }
}

/// Why a buffer cannot be viewed as a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// The stride is smaller than one row of pixels.
    StrideTooSmall {
        /// The stride given, bytes.
        stride: usize,
        /// The minimum stride, bytes.
        min: usize,
    },
    /// The buffer is shorter than the frame it should hold.
    BufferTooShort {
        /// Bytes given.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::StrideTooSmall { stride, min } => {
                write!(f, "stride {stride} B is below one row of {min} B")
            }
            Self::BufferTooShort { len, needed } => {
                write!(
                    f,
                    "frame buffer of {len} B is shorter than the {needed} B needed"
                )
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for FrameError {}

/// A frame whose pixels live in a caller-owned buffer.
#[derive(Clone, Copy, Debug)]
pub struct ImageFrame<'a> {
    meta: FrameMeta,
    data: &'a [u8],
}

impl<'a> ImageFrame<'a> {
    /// Views `data` as a frame described by `meta`, checking that stride and length fit.
    pub fn new(meta: FrameMeta, data: &'a [u8]) -> Result<Self, FrameError> {
        let min = meta.width as usize * meta.format.bytes_per_pixel();
        if meta.stride < min {
            return Err(FrameError::StrideTooSmall {
                stride: meta.stride,
                min,
            });
        }
        let needed = meta.buffer_len();
        if data.len() < needed {
            return Err(FrameError::BufferTooShort {
                len: data.len(),
                needed,
            });
        }
        Ok(Self { meta, data })
    }

    /// Geometry, layout and timing.
    pub const fn meta(&self) -> &FrameMeta {
        &self.meta
    }

    /// Width in pixels.
    pub const fn width(&self) -> u32 {
        self.meta.width
    }

    /// Height in pixels.
    pub const fn height(&self) -> u32 {
        self.meta.height
    }

    /// Mid-exposure sensor time, µs.
    pub const fn t_us(&self) -> u64 {
        self.meta.t_us
    }

    /// The raw buffer, rows `stride` bytes apart.
    pub const fn data(&self) -> &'a [u8] {
        self.data
    }

    /// Row `y` (0 = top) without the stride padding.
    ///
    /// # Panics
    /// If `y >= height` (a caller bug).
    pub fn row(&self, y: u32) -> &'a [u8] {
        assert!(
            y < self.meta.height,
            "row {y} outside a frame of height {}",
            self.meta.height
        );
        let start = y as usize * self.meta.stride;
        let len = self.meta.width as usize * self.meta.format.bytes_per_pixel();
        &self.data[start..start + len]
    }

    /// Luminance of pixel (x, y) in 0..=255 (Rec. 601 weights for RGB).
    ///
    /// # Panics
    /// If the pixel lies outside the frame (a caller bug).
    pub fn luma(&self, x: u32, y: u32) -> u8 {
        let row = self.row(y);
        match self.meta.format {
            PixelFormat::Gray8 => row[x as usize],
            PixelFormat::Rgb8 => {
                let p = &row[x as usize * 3..x as usize * 3 + 3];
                let l = 299 * u32::from(p[0]) + 587 * u32::from(p[1]) + 114 * u32::from(p[2]);
                ((l + 500) / 1000) as u8
            }
        }
    }
}

/// What one stereo capture delivered: the left and right frame descriptions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StereoMeta {
    /// The left (reference) camera's frame.
    pub left: FrameMeta,
    /// The right camera's frame (at +baseline along x).
    pub right: FrameMeta,
}

/// A rectified, synchronised stereo pair of frame cameras.
///
/// Frames come in non-decreasing `t_us` order. The source writes pixels into the caller's buffers,
/// which must each hold at least [`StereoFrameSource::frame_len`] bytes.
pub trait StereoFrameSource: ErrorType {
    /// The geometry and layout every frame of this source has (its `t_us` and exposure are 0).
    fn frame_layout(&self) -> FrameMeta;

    /// Mid-exposure time of the next pair, µs, without consuming it; `Ok(None)` at end of stream.
    fn peek_t_us(&mut self) -> Result<Option<u64>, Self::Error>;

    /// Fills `left` and `right` with the next pair and returns its description;
    /// `Ok(None)` at end of stream (the buffers are then untouched).
    fn capture(
        &mut self,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<Option<StereoMeta>, Self::Error>;

    /// Bytes each caller buffer needs.
    fn frame_len(&self) -> usize {
        self.frame_layout().buffer_len()
    }
}

impl<T: StereoFrameSource + ?Sized> StereoFrameSource for &mut T {
    fn frame_layout(&self) -> FrameMeta {
        T::frame_layout(self)
    }
    fn peek_t_us(&mut self) -> Result<Option<u64>, Self::Error> {
        T::peek_t_us(self)
    }
    fn capture(
        &mut self,
        left: &mut [u8],
        right: &mut [u8],
    ) -> Result<Option<StereoMeta>, Self::Error> {
        T::capture(self, left, right)
    }
}

#[cfg(test)]
mod test {
    use super::*;

    fn meta(w: u32, h: u32, stride: usize, format: PixelFormat) -> FrameMeta {
        FrameMeta {
            width: w,
            height: h,
            stride,
            format,
            t_us: 0,
            exposure_us: 0,
        }
    }

    #[test]
    fn frame_checks_stride_and_length() {
        let buf = [0u8; 30];
        assert_eq!(
            ImageFrame::new(meta(4, 3, 3, PixelFormat::Gray8), &buf).unwrap_err(),
            FrameError::StrideTooSmall { stride: 3, min: 4 }
        );
        assert_eq!(
            ImageFrame::new(meta(4, 3, 12, PixelFormat::Rgb8), &buf).unwrap_err(),
            FrameError::BufferTooShort {
                len: 30,
                needed: 36
            }
        );
        // The last row needs no padding.
        assert!(ImageFrame::new(meta(4, 3, 13, PixelFormat::Rgb8), &[0u8; 38]).is_ok());
    }

    #[test]
    fn rows_skip_padding_and_luma_weights_rgb() {
        let mut buf = [0u8; 2 * 8];
        buf[8..14].copy_from_slice(&[255, 0, 0, 0, 0, 255]);
        let f = ImageFrame::new(meta(2, 2, 8, PixelFormat::Rgb8), &buf).unwrap();
        assert_eq!(f.row(1), &[255, 0, 0, 0, 0, 255]);
        assert_eq!(f.luma(0, 1), 76);
        assert_eq!(f.luma(1, 1), 29);
    }
}
