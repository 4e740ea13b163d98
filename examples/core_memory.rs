//! The core's memory split by component, a hand-run tool (it prints, it asserts nothing;
//! `tests/tracker_guarantees.rs` holds DESIGN §6's 16 MiB bound and `bench` reports the totals):
//! the heap each part of the tracker holds after construction, at the default rig's 346 × 260 and
//! at `bench`'s 640 × 480, for finding what to shrink when the bound gets close.
//!
//! `cargo run --release --example core_memory [MODEL]`: the default configuration's tracker of the
//! OBJ / PLY model (its face colours included, no symmetry), or without one of the simulator's
//! Rubik's cube (its model, colours and symmetry, as `bench` builds it).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use posestreamer::cmd::bench::VGA_CALIB;
use posestreamer::heap::{self, CountingAllocator};
use posestreamer_drivers::mesh::load_mesh;
use posestreamer_hal::StereoCalib;
use posestreamer_sim::scene::Scene;
use posestreamer_sim::DEFAULT_CALIB;
use posestreamer_tracker::colour::ColourJudge;
use posestreamer_tracker::init::proposal::{ProposalConfig, Proposer};
use posestreamer_tracker::init::Initialiser;
use posestreamer_tracker::m3d::M3d;
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::pipeline::{Tracker, TrackerConfig};
use posestreamer_tracker::rpf::observation::Observation;
use posestreamer_tracker::rpf::stereo_depth::StereoDepth;
use posestreamer_tracker::rpf::Rpf;
use posestreamer_tracker::symmetry::Symmetry;

#[global_allocator]
static HEAP: CountingAllocator = CountingAllocator;

/// MiB the heap grew by while `build` ran, and what it built (kept until the caller drops it, so
/// that its bytes are counted as held).
fn held<R>(build: impl FnOnce() -> R) -> (R, f64) {
    let (r, used) = heap::measure(build);
    let bytes = used.expect("the counting allocator is installed").net_bytes;
    (r, bytes as f64 / (1024.0 * 1024.0))
}

fn model() -> Mesh {
    match std::env::args().nth(1) {
        Some(path) => {
            let m = load_mesh(path.as_ref()).unwrap_or_else(|e| panic!("{path}: {e}"));
            let mesh = Mesh::from_triangles(&m.positions, &m.triangles, Symmetry::None).unwrap();
            match &m.face_colors {
                Some(c) => mesh.with_face_colours(c).unwrap(),
                None => mesh,
            }
        }
        None => {
            let m = Scene::rubiks_cube().model().clone();
            let colours = m.face_colors.expect("the simulated cube has face colours");
            Mesh::from_triangles(&m.positions, &m.triangles, Symmetry::Cube)
                .and_then(|mesh| mesh.with_face_colours(&colours))
                .unwrap()
        }
    }
}

fn main() {
    let mesh = model();
    let c = TrackerConfig::default();
    for calib in [DEFAULT_CALIB, VGA_CALIB] {
        let StereoCalib { width, height, .. } = calib;
        println!("== {width}x{height}, MiB held after construction");
        let rows: [(&str, f64); 8] = [
            (
                "left observation",
                held(|| Observation::new(width, height)).1,
            ),
            (
                "right observation (scratch lent)",
                held(|| Observation::distance_only_sharing_scratch(width, height)).1,
            ),
            ("M3D", held(|| M3d::new(c.m3d, calib).unwrap()).1),
            ("RPF (one of two)", held(|| Rpf::new(c.rpf, calib, &mesh)).1),
            (
                "initialiser",
                held(|| Initialiser::new(c.init, calib, &mesh)).1,
            ),
            (
                "stereo depth",
                held(|| StereoDepth::new(c.stereo_depth, calib, &mesh)).1,
            ),
            (
                "stereo proposer",
                held(|| Proposer::new(ProposalConfig::default(), calib, 2)).1,
            ),
            ("colour judge", held(|| ColourJudge::new(&mesh, &calib)).1),
        ];
        for (name, mib) in rows {
            println!("{name:34} {mib:7.3}");
        }
        let (tracker, mib) = held(|| Tracker::new(c, calib, &mesh).unwrap());
        let total = mib + std::mem::size_of_val(&tracker) as f64 / (1024.0 * 1024.0);
        println!("{:34} {total:7.3}", "tracker (heap + struct)");
    }
}
