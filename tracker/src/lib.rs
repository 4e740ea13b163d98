//! PoseStreamer's core: from event windows and stereo frames to a 6-DoF pose, in fixed memory.
//!
//! Data flow of one step (see `DESIGN.md` §3):
//! 1. the event windows of both cameras become event frames;
//! 2. `m3d` tracks feature points with pyramidal Lucas–Kanade, clusters them by motion consistency and
//!    triangulates the dominant cluster's 3D centre;
//! 3. `amq` gives the pivot rotation from the recent pose history;
//! 4. `rpf` samples depth hypotheses along the ray through the centre, renders them with `raster`,
//!    scores them against the observation and refines the best;
//! 5. the refined pose goes back into `amq` and out as a [`posestreamer_hal::PoseSample`].
//!
//! The crate is `no_std`; every buffer is sized at construction and the per-step loop never allocates.
//! Time is an argument: the core never reads a clock or touches files, sockets or threads.
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]

// Buffers are sized once at construction (`alloc`); the per-step loop never allocates (tests count it).
extern crate alloc;

pub mod amq;
pub mod budget;
pub mod challenge;
pub mod colour;
pub mod init;
pub mod m3d;
pub mod model;
pub mod pipeline;
pub mod raster;
pub mod rng;
pub mod rpf;
pub mod symmetry;
pub mod time_surface;
