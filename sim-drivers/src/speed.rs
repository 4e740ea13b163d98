//! Speed bins of `DESIGN.md` §5: v = mean over model vertices of their projected speed (px/s) in the
//! left camera under the true motion.

use nalgebra::Vector3;
use posestreamer_hal::StereoCalib;

use crate::motion::Pose;

/// Upper bound of the Regular bin, px/s.
pub const REGULAR_MAX_PX_S: f64 = 45.0;
/// Upper bound of the Medium bin (lower bound of Faster), px/s.
pub const MEDIUM_MAX_PX_S: f64 = 180.0;
/// Lower bound of the Extreme bin (a subset of Faster), px/s.
pub const EXTREME_MIN_PX_S: f64 = 1000.0;
/// Half-width of the central difference used for the speed at an instant, µs.
pub const SPEED_HALF_WINDOW_US: u64 = 500;

/// Mean over `model_points` (object frame, metres) of the left-image distance travelled between
/// `pose_a` and `pose_b`, divided by `dt_s`: px/s. Points behind the camera count as not moving.
pub fn mean_vertex_speed_px_s(
    calib: &StereoCalib,
    model_points: &[[f64; 3]],
    pose_a: &Pose,
    pose_b: &Pose,
    dt_s: f64,
) -> f64 {
    if model_points.is_empty() || dt_s <= 0.0 {
        return 0.0;
    }
    let mut sum = 0.0;
    for p in model_points {
        let p = Vector3::from(*p);
        let a = pose_a.0 * p + pose_a.1;
        let b = pose_b.0 * p + pose_b.1;
        if let (Some(ua), Some(ub)) = (
            calib.project([a.x, a.y, a.z]),
            calib.project([b.x, b.y, b.z]),
        ) {
            sum += ((ub[0] - ua[0]).powi(2) + (ub[1] - ua[1]).powi(2)).sqrt();
        }
    }
    sum / model_points.len() as f64 / dt_s
}

/// Which speed bin a speed falls in (Extreme is reported as its own bin and also counts as Faster).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SpeedBin {
    /// v < 45 px/s.
    Regular,
    /// 45 ≤ v < 180 px/s.
    Medium,
    /// v ≥ 180 px/s.
    Faster,
}

impl SpeedBin {
    /// The bin of speed `v_px_s`.
    pub fn of(v_px_s: f64) -> Self {
        if v_px_s < REGULAR_MAX_PX_S {
            Self::Regular
        } else if v_px_s < MEDIUM_MAX_PX_S {
            Self::Medium
        } else {
            Self::Faster
        }
    }
}

/// Number of instants per bin; `extreme` (v ≥ 1000 px/s) is a subset of `faster`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SpeedBinCounts {
    /// v < 45 px/s.
    pub regular: u64,
    /// 45 ≤ v < 180 px/s.
    pub medium: u64,
    /// v ≥ 180 px/s (Extreme included).
    pub faster: u64,
    /// v ≥ 1000 px/s.
    pub extreme: u64,
}

impl SpeedBinCounts {
    /// Counts one instant of speed `v_px_s`.
    pub fn add(&mut self, v_px_s: f64) {
        match SpeedBin::of(v_px_s) {
            SpeedBin::Regular => self.regular += 1,
            SpeedBin::Medium => self.medium += 1,
            SpeedBin::Faster => self.faster += 1,
        }
        if v_px_s >= EXTREME_MIN_PX_S {
            self.extreme += 1;
        }
    }

    /// True when every bin (Extreme included) holds at least one instant.
    pub const fn all_populated(&self) -> bool {
        self.regular > 0 && self.medium > 0 && self.faster > 0 && self.extreme > 0
    }
}

impl core::fmt::Display for SpeedBinCounts {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "Regular {} | Medium {} | Faster {} (Extreme {})",
            self.regular, self.medium, self.faster, self.extreme
        )
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn translation_speed_is_focal_times_velocity_over_depth() {
        let calib = crate::config::DEFAULT_CALIB;
        let pts = [[0.01, 0.0, 0.0], [-0.01, 0.0, 0.0]];
        let a = (UnitQuaternion::identity(), Vector3::new(0.0, 0.0, 0.5));
        let b = (UnitQuaternion::identity(), Vector3::new(0.001, 0.0, 0.5));
        let v = mean_vertex_speed_px_s(&calib, &pts, &a, &b, 0.001);
        assert!((v - 300.0 * 1.0 / 0.5).abs() < 1e-9, "{v}");
        let mut c = SpeedBinCounts::default();
        for v in [10.0, 50.0, 200.0, 1500.0] {
            c.add(v);
        }
        assert_eq!((c.regular, c.medium, c.faster, c.extreme), (1, 1, 2, 1));
    }
}
