//! PLY meshes: never panic, whatever the bytes (built with `--features mesh`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = posestreamer_drivers::mesh::parse_ply(data);
});
