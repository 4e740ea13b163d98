//! RPG text events: never panic; delivered events keep the hal contract.
#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;
use posestreamer_drivers::events::text::TextEventReader;

fuzz_target!(|data: &[u8]| {
    let seed = data.first().copied().unwrap_or(0);
    let mut r = TextEventReader::new(data, (346, 260));
    common::drain(&mut r, seed);
});
