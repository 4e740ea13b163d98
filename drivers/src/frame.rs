//! The output frame: the camera-to-world transform applied to every pose before it is sent.
//!
//! Conventions, exactly:
//! - The tracker's [`PoseSample`] is `T_cam_obj`: `p_cam = R_cam_obj · p_obj + t_cam_obj`, metres;
//!   the left camera's axes are x right, y down, z forward (OpenCV).
//! - The profile's `[output.camera_to_world]` is `T_world_cam`: `p_world = R · p_cam + t` with
//!   `t = translation_m` (the camera origin in world coordinates, metres) and `R = rotation_wxyz`
//!   (unit quaternion, order w, x, y, z, rotating camera axes into world axes).
//! - What goes on the wire is `T_world_obj = T_world_cam ∘ T_cam_obj`:
//!   position = `R · t_cam_obj + t` (the object's centre in world coordinates, metres) and
//!   orientation = `R · R_cam_obj` (object axes → world axes), quaternion order w, x, y, z
//!   (MAVLink's order too; ROS would write x, y, z, w), renormalised, sign chosen so that w ≥ 0.
//! - For MAVLink the world frame is declared `MAV_FRAME_LOCAL_FRD` (x forward, y right, z down)
//!   and the object frame `MAV_FRAME_BODY_FRD`: the profile's transform must map the camera into
//!   such a frame (e.g. `rotation_wxyz = [0.5, 0.5, 0.5, 0.5]` takes camera x right / y down /
//!   z forward to x forward / y right / z down).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use posestreamer_hal::PoseSample;

/// Largest accepted deviation of the given rotation quaternion's norm from 1.
pub const ROTATION_NORM_TOLERANCE: f64 = 1e-3;

/// Why a camera-to-world transform is refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum Error {
    /// A component is NaN or infinite.
    #[error("camera_to_world: {key} holds a non-finite value")]
    NotFinite {
        /// `translation_m` or `rotation_wxyz`.
        key: &'static str,
    },
    /// The rotation quaternion is not of unit length.
    #[error("camera_to_world.rotation_wxyz has norm {norm}, not 1 (±{ROTATION_NORM_TOLERANCE})")]
    NotUnit {
        /// The norm found.
        norm: f64,
    },
}

/// `T_world_cam`: maps left-camera coordinates to the output (world) frame, `p_world = R · p_cam + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraToWorld {
    rotation: UnitQuaternion<f64>,
    translation_m: Vector3<f64>,
}

impl Default for CameraToWorld {
    fn default() -> Self {
        Self::identity()
    }
}

impl CameraToWorld {
    /// The identity: the world frame is the left camera frame.
    pub fn identity() -> Self {
        Self {
            rotation: UnitQuaternion::identity(),
            translation_m: Vector3::zeros(),
        }
    }

    /// From the profile's `translation_m` (metres) and `rotation_wxyz` (unit quaternion w, x, y, z).
    pub fn new(translation_m: [f64; 3], rotation_wxyz: [f64; 4]) -> Result<Self, Error> {
        if translation_m.iter().any(|v| !v.is_finite()) {
            return Err(Error::NotFinite {
                key: "translation_m",
            });
        }
        if rotation_wxyz.iter().any(|v| !v.is_finite()) {
            return Err(Error::NotFinite {
                key: "rotation_wxyz",
            });
        }
        let [w, x, y, z] = rotation_wxyz;
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        if (norm - 1.0).abs() > ROTATION_NORM_TOLERANCE {
            return Err(Error::NotUnit { norm });
        }
        Ok(Self {
            rotation: UnitQuaternion::from_quaternion(q),
            translation_m: Vector3::from(translation_m),
        })
    }

    /// Maps a point from camera to world coordinates, metres.
    pub fn transform_point(&self, p_cam: [f64; 3]) -> [f64; 3] {
        (self.rotation * Vector3::from(p_cam) + self.translation_m).into()
    }

    /// `T_world_obj` from the tracker's `T_cam_obj`; time, confidence and flags are kept.
    pub fn apply(&self, pose: &PoseSample) -> PoseSample {
        let [w, x, y, z] = pose.orientation_wxyz;
        let r_cam_obj = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let r = self.rotation * r_cam_obj;
        let mut q = [r.w, r.i, r.j, r.k];
        if q[0] < 0.0 {
            q = q.map(|c| -c);
        }
        PoseSample {
            position_m: self.transform_point(pose.position_m),
            orientation_wxyz: q,
            ..*pose
        }
    }
}

/// Roll, pitch, yaw (radians; intrinsic z-y'-x'' as MAVLink's attitude messages use) of a unit
/// quaternion w, x, y, z.
pub fn euler_rpy(q_wxyz: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q_wxyz;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

#[cfg(test)]
mod test {
    use super::*;
    use posestreamer_hal::PoseFlags;

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn camera_to_frd_maps_axes_as_the_profile_says() {
        // The Jetson profile's rotation: camera z (forward) -> FRD x, camera x (right) -> FRD y,
        // camera y (down) -> FRD z.
        let t = CameraToWorld::new([0.10, 0.0, 0.05], [0.5, 0.5, 0.5, 0.5]).unwrap();
        assert!(close(
            &t.transform_point([0.0, 0.0, 1.0]),
            &[1.10, 0.0, 0.05]
        ));
        assert!(close(
            &t.transform_point([1.0, 0.0, 0.0]),
            &[0.10, 1.0, 0.05]
        ));
        assert!(close(
            &t.transform_point([0.0, 1.0, 0.0]),
            &[0.10, 0.0, 1.05]
        ));
    }

    #[test]
    fn apply_composes_object_to_world() {
        let t = CameraToWorld::new([0.10, 0.0, 0.05], [0.5, 0.5, 0.5, 0.5]).unwrap();
        // The object 2 m in front of the camera, rotated 90° about the camera's z axis.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let pose = PoseSample {
            t_us: 42,
            position_m: [0.0, 0.0, 2.0],
            orientation_wxyz: [h, 0.0, 0.0, h],
            confidence: 0.5,
            flags: PoseFlags::TRACKING,
        };
        let out = t.apply(&pose);
        assert_eq!(
            (out.t_us, out.confidence, out.flags),
            (42, 0.5, PoseFlags::TRACKING)
        );
        assert!(close(&out.position_m, &[2.10, 0.0, 0.05]));
        // Object axes: x -> camera y -> world z (down); y -> camera -x -> world -y; z -> camera z
        // -> world x: a half turn about (1, 0, 1)/sqrt 2, q = (0, h, 0, h).
        assert!(
            close(&out.orientation_wxyz, &[0.0, h, 0.0, h]),
            "{:?}",
            out.orientation_wxyz
        );
        // Any object point lands where camera-then-world says.
        let [w, x, y, z] = out.orientation_wxyz;
        let r_wo = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let p_obj = Vector3::new(0.1, 0.2, -0.3);
        let p_cam = Vector3::new(-0.2, 0.1, 2.0 - 0.3); // 90 deg about camera z: (x, y) -> (-y, x).
        let via_world = r_wo * p_obj + Vector3::from(out.position_m);
        assert!(close(
            via_world.as_slice(),
            &t.transform_point(p_cam.into())
        ));
    }

    #[test]
    fn rejects_bad_transforms() {
        assert_eq!(
            CameraToWorld::new([0.0; 3], [1.0, 1.0, 0.0, 0.0]),
            Err(Error::NotUnit { norm: 2f64.sqrt() })
        );
        assert!(matches!(
            CameraToWorld::new([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
            Err(Error::NotFinite { .. })
        ));
    }

    #[test]
    fn euler_of_simple_rotations() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q90 = std::f64::consts::FRAC_PI_2;
        assert!(close(&euler_rpy([h, h, 0.0, 0.0]), &[q90, 0.0, 0.0]));
        let (c, sn) = (15f64.to_radians().cos(), 15f64.to_radians().sin());
        assert!(close(
            &euler_rpy([c, 0.0, sn, 0.0]),
            &[0.0, 30f64.to_radians(), 0.0]
        ));
        assert!(close(&euler_rpy([h, 0.0, 0.0, h]), &[0.0, 0.0, q90]));
    }
}
