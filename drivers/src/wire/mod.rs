//! Wire codecs of the pose stream (`DESIGN.md` §4.2): the native 64-byte frame, its CRC-32 and
//! COBS serial framing, and the MAVLink 2 messages.

pub mod cobs;
pub mod crc32;
pub mod mav;
pub mod native;
