//! The rectified stereo calibration shared by the RGB pair and the event pair.
//!
//! Conventions: camera frame x right, y down, z forward (OpenCV), metres. Pixel coordinates have
//! (0, 0) at the centre of the top-left pixel, so a centred principal point is `cx = (width − 1) / 2`.
//! The right camera sits at `+baseline_m` along the left camera's x axis, with the same intrinsics and
//! orientation (rectified): a point at depth z appears `d = fx · b / z` pixels further left in the right view.

use core::fmt;

/// Rectified stereo intrinsics, shared by both eyes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoCalib {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Distance from the left to the right optical centre along x, metres (> 0).
    pub baseline_m: f64,
}

/// Which calibration value is invalid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CalibError {
    /// Width or height is zero.
    EmptyImage,
    /// A value is NaN, infinite or not positive where it must be.
    Invalid {
        /// The field's name (`fx`, `baseline_m`, ...).
        field: &'static str,
        /// The rejected value.
        value: f64,
    },
}

impl fmt::Display for CalibError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::EmptyImage => f.write_str("calibration has a zero width or height"),
            Self::Invalid { field, value } => write!(f, "calibration {field} = {value} is invalid"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for CalibError {}

impl StereoCalib {
    /// Checks that sizes are non-zero, focal lengths and baseline positive and everything finite.
    pub fn validate(&self) -> Result<(), CalibError> {
        if self.width == 0 || self.height == 0 {
            return Err(CalibError::EmptyImage);
        }
        for (field, value, positive) in [
            ("fx", self.fx, true),
            ("fy", self.fy, true),
            ("cx", self.cx, false),
            ("cy", self.cy, false),
            ("baseline_m", self.baseline_m, true),
        ] {
            if !value.is_finite() || (positive && value <= 0.0) {
                return Err(CalibError::Invalid { field, value });
            }
        }
        Ok(())
    }

    /// Projects a point of the left camera frame (metres) into the left image (pixels);
    /// `None` when the point is not in front of the camera (z ≤ 0).
    pub fn project(&self, p_cam: [f64; 3]) -> Option<[f64; 2]> {
        let [x, y, z] = p_cam;
        if z.is_nan() || z <= 0.0 {
            return None;
        }
        Some([self.fx * x / z + self.cx, self.fy * y / z + self.cy])
    }

    /// Projects a point of the left camera frame (metres) into the right image (pixels).
    pub fn project_right(&self, p_cam: [f64; 3]) -> Option<[f64; 2]> {
        self.project([p_cam[0] - self.baseline_m, p_cam[1], p_cam[2]])
    }

    /// The point of the left camera frame (metres) seen at left pixel `uv` at depth `z_m` (along z).
    pub fn unproject(&self, uv: [f64; 2], z_m: f64) -> [f64; 3] {
        [
            (uv[0] - self.cx) * z_m / self.fx,
            (uv[1] - self.cy) * z_m / self.fy,
            z_m,
        ]
    }

    /// Depth (metres) of a point with disparity `d_px = u_left − u_right`; `None` for d ≤ 0 or non-finite.
    pub fn depth_from_disparity(&self, d_px: f64) -> Option<f64> {
        if !d_px.is_finite() || d_px <= 0.0 {
            return None;
        }
        Some(self.fx * self.baseline_m / d_px)
    }

    /// Disparity (pixels) of a point at depth `z_m` (metres).
    pub fn disparity_from_depth(&self, z_m: f64) -> f64 {
        self.fx * self.baseline_m / z_m
    }

    /// Triangulates a point (left camera frame, metres) from its left and right pixels.
    ///
    /// This is the paper's Eq. (2), `C = b/d · [u_L − cx, v_L − cy, fx]`, written for fx ≠ fy; the row
    /// is the mean of both views' rows (equal after rectification, averaged against noise).
    /// `None` when the disparity `u_L − u_R` is not positive.
    pub fn triangulate(&self, uv_left: [f64; 2], uv_right: [f64; 2]) -> Option<[f64; 3]> {
        let z = self.depth_from_disparity(uv_left[0] - uv_right[0])?;
        let v = 0.5 * (uv_left[1] + uv_right[1]);
        Some(self.unproject([uv_left[0], v], z))
    }

    /// True when the pixel `uv` lies inside the image (pixel centres span 0..=width−1).
    pub fn contains(&self, uv: [f64; 2]) -> bool {
        uv[0] >= -0.5
            && uv[1] >= -0.5
            && uv[0] < f64::from(self.width) - 0.5
            && uv[1] < f64::from(self.height) - 0.5
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use proptest::prelude::*;

    const CALIB: StereoCalib = StereoCalib {
        width: 346,
        height: 260,
        fx: 280.0,
        fy: 281.5,
        cx: 172.5,
        cy: 129.5,
        baseline_m: 0.12,
    };

    fn rel_err(a: [f64; 3], b: [f64; 3]) -> f64 {
        let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        let n = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
        d / n
    }

    proptest! {
        #[test]
        fn project_unproject_round_trip(x in -2.0f64..2.0, y in -2.0f64..2.0, z in 0.05f64..20.0) {
            let p = [x, y, z];
            let uv = CALIB.project(p).unwrap();
            let q = CALIB.unproject(uv, z);
            prop_assert!(rel_err(q, p) < 1e-9, "{p:?} -> {uv:?} -> {q:?}");
        }

        #[test]
        fn triangulation_recovers_the_point(x in -1.0f64..1.0, y in -1.0f64..1.0, z in 0.1f64..10.0) {
            let p = [x, y, z];
            let l = CALIB.project(p).unwrap();
            let r = CALIB.project_right(p).unwrap();
            let q = CALIB.triangulate(l, r).unwrap();
            prop_assert!(rel_err(q, p) < 1e-9, "{p:?} -> {q:?}");
        }
    }

    #[test]
    fn rejects_points_behind_and_non_positive_disparity() {
        assert_eq!(CALIB.project([0.0, 0.0, -1.0]), None);
        assert_eq!(CALIB.project([0.0, 0.0, 0.0]), None);
        assert_eq!(CALIB.triangulate([100.0, 50.0], [100.0, 50.0]), None);
        assert_eq!(CALIB.triangulate([100.0, 50.0], [101.0, 50.0]), None);
        assert_eq!(CALIB.depth_from_disparity(f64::NAN), None);
    }

    #[test]
    fn validate_names_the_bad_field() {
        assert!(CALIB.validate().is_ok());
        let bad = StereoCalib {
            baseline_m: 0.0,
            ..CALIB
        };
        assert_eq!(
            bad.validate(),
            Err(CalibError::Invalid {
                field: "baseline_m",
                value: 0.0
            })
        );
        let nan = StereoCalib {
            fx: f64::NAN,
            ..CALIB
        };
        assert!(matches!(
            nan.validate(),
            Err(CalibError::Invalid { field: "fx", .. })
        ));
        assert_eq!(
            StereoCalib { width: 0, ..CALIB }.validate(),
            Err(CalibError::EmptyImage)
        );
    }
}
