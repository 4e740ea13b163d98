//! Prophesee RAW EVT 2.0: the header and the words never panic; delivered events keep the hal
//! contract (ordered, inside the sensor, before the time bound).
#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;
use posestreamer_drivers::events::evt2::Evt2Reader;

fuzz_target!(|data: &[u8]| {
    let seed = data.last().copied().unwrap_or(0);
    // With the input as it is (header or not) and behind a valid header.
    if let Ok(mut r) = Evt2Reader::new(data, Some((640, 480))) {
        common::drain(&mut r, seed);
    }
    let mut v = b"% evt 2.0\n% geometry 1280x720\n".to_vec();
    v.extend_from_slice(data);
    if let Ok(mut r) = Evt2Reader::new(v.as_slice(), None) {
        common::drain(&mut r, seed);
    }
});
