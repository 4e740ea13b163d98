//! Drivers that connect PoseStreamer's core to real data: event recordings (`events`), trajectories
//! (`tum`), and, as they land, sequence replay, pose sinks over UDP and serial and their wire codecs.

pub mod events;
pub mod frame;
pub mod mesh;
pub mod sink;
pub mod timefmt;
pub mod tum;
pub mod wire;
