//! iniVation AEDAT 4: headers, packet headers, LZ4 / Zstd frames and flatbuffers never panic;
//! delivered events keep the hal contract.
#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;
use posestreamer_drivers::events::aedat4::{Aedat4Reader, Aedat4Writer, Compression};

fuzz_target!(|data: &[u8]| {
    let seed = data.first().copied().unwrap_or(0);
    if let Ok(mut r) = Aedat4Reader::new(data, Some((346, 260))) {
        common::drain(&mut r, seed);
    }
    // Behind a valid header of each compression, the input is the packet stream.
    let compression =
        [Compression::None, Compression::Lz4, Compression::Zstd][usize::from(seed % 3)];
    let Ok(w) = Aedat4Writer::new(Vec::new(), (346, 260), compression) else {
        return;
    };
    let Ok(mut v) = w.finish() else { return };
    v.extend_from_slice(data);
    if let Ok(mut r) = Aedat4Reader::new(v.as_slice(), None) {
        common::drain(&mut r, seed);
    }
});
