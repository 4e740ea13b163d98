//! The `posestreamer` command-line program: argument parsing and the wiring of drivers → tracker →
//! sinks. No algorithms live here; they are in `posestreamer-tracker`.

pub mod bench;
pub mod cli;
pub mod cmd;
pub mod heap;
pub mod metrics;
pub mod profile;
pub mod recording;
pub mod report;
pub mod runner;
pub mod setup;
