//! The RPF step and the initial search allocate nothing after construction (counting allocator).
#![allow(clippy::unwrap_used)]

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use posestreamer_hal::StereoCalib;
use posestreamer_tracker::init::{InitConfig, Initialiser};
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::raster::{Camera, Passes, Rasterizer, RenderTarget};
use posestreamer_tracker::rpf::{Distribution, Observation, Rpf, RpfConfig};

#[path = "support/alloc_counter.rs"]
mod alloc_counter;
use alloc_counter::counting;

const CALIB: StereoCalib = posestreamer_sim::DEFAULT_CALIB;

#[test]
fn steps_and_initialisation_do_not_allocate() {
    let mesh = Mesh::cube(0.057);
    let truth = Isometry3::from_parts(
        Translation3::new(0.02, -0.01, 0.45),
        UnitQuaternion::from_euler_angles(0.4, -0.6, 0.3),
    );
    let mut t = RenderTarget::new(CALIB.width, CALIB.height);
    let mut r = Rasterizer::new(&mesh, 64);
    r.render(
        &mesh,
        &truth,
        &Camera::from_calib(&CALIB),
        &mut t,
        Passes::ALL,
    );
    let edges = t.edges().to_vec();
    let counts: Vec<i16> = edges.iter().map(|&e| i16::from(e)).collect();
    let mut obs = Observation::new(CALIB.width, CALIB.height);
    let mut rpfs: Vec<Rpf> = [
        Distribution::Uniform,
        Distribution::Gaussian,
        Distribution::Laplace,
        Distribution::Beta,
        Distribution::Stratified,
    ]
    .into_iter()
    .map(|d| {
        Rpf::new(
            RpfConfig {
                distribution: d,
                ..RpfConfig::default()
            },
            CALIB,
            &mesh,
        )
    })
    .collect();
    let mut init = Initialiser::new(InitConfig::default(), CALIB, &mesh);
    let ((), allocs) = counting(|| {
        for k in 0..20 {
            obs.set_from_event_counts(&counts, CALIB.width, CALIB.height)
                .unwrap();
            let c = truth.translation.vector * (1.0 + 0.01 * f64::from(k % 5));
            for rpf in &mut rpfs {
                std::hint::black_box(rpf.step(&obs, c, truth.rotation));
            }
        }
        std::hint::black_box(init.initialise(&obs, truth.translation.vector));
    });
    assert_eq!(allocs, 0, "allocations during steps");
}
