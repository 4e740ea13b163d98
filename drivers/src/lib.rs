//! Drivers that connect PoseStreamer's core to real data: replay of recorded files (`replay`),
//! pose sinks over UDP and serial (`sink`) and the wire codecs they speak (`wire`).
