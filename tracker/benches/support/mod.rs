//! What the RPF and initialisation benches share: the synthetic 346×260 stereo camera, the object
//! pose, edge observations rendered by the rasterizer, and the shipped L-block.
#![allow(dead_code, clippy::unwrap_used, missing_docs)]

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use posestreamer_hal::StereoCalib;
use posestreamer_tracker::model::Mesh;
use posestreamer_tracker::raster::{Camera, Passes, Rasterizer, RenderTarget};
use posestreamer_tracker::rpf::Observation;
use posestreamer_tracker::symmetry::Symmetry;

/// The simulator's default camera: 346×260, f = 300 px, centred, 0.1 m baseline.
pub const CALIB: StereoCalib = posestreamer_sim::DEFAULT_CALIB;

/// The object's pose in the benches, object → left camera.
pub fn truth() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.02, -0.01, 0.45),
        UnitQuaternion::from_euler_angles(0.4, -0.6, 0.3),
    )
}

/// The left camera's edge map of `mesh` at `pose` over the whole image (non-zero = edge).
pub fn edge_map(mesh: &Mesh, pose: &Isometry3<f64>) -> Vec<u8> {
    let mut t = RenderTarget::new(CALIB.width, CALIB.height);
    Rasterizer::new(mesh, 64).render(mesh, pose, &Camera::from_calib(&CALIB), &mut t, Passes::ALL);
    t.edges().to_vec()
}

/// [`edge_map`] as an observation.
pub fn edge_observation(mesh: &Mesh, pose: &Isometry3<f64>) -> Observation {
    let mut o = Observation::new(CALIB.width, CALIB.height);
    o.set_from_edges(&edge_map(mesh, pose), CALIB.width, CALIB.height)
        .unwrap();
    o
}

/// The L-block of `firmware-config/objects/lblock.obj` (no rotational symmetry).
pub fn lblock() -> Mesh {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../firmware-config/objects/lblock.obj"
    );
    let m = posestreamer_drivers::mesh::load_mesh(std::path::Path::new(path)).unwrap();
    Mesh::from_triangles(&m.positions, &m.triangles, Symmetry::None).unwrap()
}
