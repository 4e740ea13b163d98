#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]

pub mod calib;
pub mod camera;
pub mod clock;
pub mod error;
pub mod event;
pub mod pose;

pub use calib::StereoCalib;
pub use camera::{FrameMeta, ImageFrame, PixelFormat, StereoFrameSource, StereoMeta};
pub use clock::{Clock, ManualClock};
pub use error::{Error, ErrorKind, ErrorType};
pub use event::{Event, EventSource, Polarity};
pub use pose::{PoseFlags, PoseSample, PoseSink};
