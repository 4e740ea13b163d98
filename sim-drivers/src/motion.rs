//! Object motions in closed form: the pose (object → left camera) at any instant, exact.

use nalgebra::{Unit, UnitQuaternion, Vector3};

use crate::config::{LinearParams, MotionParams, PendulumParams, SpinParams};
use crate::rng::SplitMix64;

/// A rigid pose: `p_cam = rotation · p_obj + translation` (metres, left camera frame).
pub type Pose = (UnitQuaternion<f64>, Vector3<f64>);

/// One ramp cycle of the spin motion: its axes and its starting orientation.
#[derive(Clone, Debug)]
struct SpinCycle {
    start: UnitQuaternion<f64>,
    spin_axis: Unit<Vector3<f64>>,
    precession_axis: Unit<Vector3<f64>>,
}

/// A motion model, built from [`MotionParams`] and the seed; evaluating it is pure.
#[derive(Clone, Debug)]
pub struct Motion(Kind);

#[derive(Clone, Debug)]
enum Kind {
    /// Spin about changing axes with a log-linear speed ramp; cycles keep the orientation continuous.
    Spin {
        params: SpinParams,
        cycles: Vec<SpinCycle>,
    },
    /// Damped pendulum; `rest` is the hanging orientation, `omega` the swing frequency (rad/s).
    Pendulum {
        params: PendulumParams,
        rest: UnitQuaternion<f64>,
        omega: f64,
    },
    /// Constant linear and angular velocity.
    Linear(LinearParams),
}

/// Arithmetic-geometric mean (large-amplitude pendulum period).
fn agm(mut a: f64, mut b: f64) -> f64 {
    for _ in 0..30 {
        let (na, nb) = (0.5 * (a + b), (a * b).sqrt());
        a = na;
        b = nb;
        if (a - b).abs() < 1e-15 * a {
            break;
        }
    }
    a
}

fn unit(v: [f64; 3]) -> Unit<Vector3<f64>> {
    Unit::new_normalize(Vector3::new(v[0], v[1], v[2]))
}

/// Spin angle since the start of a cycle at local time `tau` (s) and the cycle's total angle.
fn spin_angle(p: &SpinParams, tau: f64) -> f64 {
    let period = p.ramp_period_s;
    let half = 0.5 * period;
    let k = (p.omega_max_rad_s / p.omega_min_rad_s).ln();
    if k < 1e-12 {
        return p.omega_min_rad_s * tau;
    }
    // ω(τ) = ω_min · exp(k · τ / half) on the way up, mirrored on the way down.
    let up = |s: f64| p.omega_min_rad_s * half / k * ((k * s / half).exp() - 1.0);
    if tau <= half {
        up(tau)
    } else {
        let total_half = up(half);
        2.0 * total_half - up(period - tau)
    }
}

/// Angular speed of the spin at local time `tau` (s), rad/s.
fn spin_rate(p: &SpinParams, tau: f64) -> f64 {
    let half = 0.5 * p.ramp_period_s;
    let k = (p.omega_max_rad_s / p.omega_min_rad_s).ln();
    let s = if tau <= half {
        tau
    } else {
        p.ramp_period_s - tau
    };
    p.omega_min_rad_s * (k * s / half).exp()
}

impl Motion {
    /// Builds the motion for a sequence of `horizon_s` seconds (it stays defined beyond).
    pub fn new(params: &MotionParams, seed: u64, horizon_s: f64) -> Self {
        let mut rng = SplitMix64::derive(seed, "motion", 0);
        match params {
            MotionParams::Spin(p) => {
                let n = ((horizon_s.max(0.0) + 1.0) / p.ramp_period_s).ceil() as usize + 1;
                let n = n.min(100_000);
                let mut cycles = Vec::with_capacity(n);
                let mut start = random_rotation(&mut rng);
                for _ in 0..n {
                    let c = SpinCycle {
                        start,
                        spin_axis: unit(rng.unit_vector()),
                        precession_axis: unit(rng.unit_vector()),
                    };
                    start = spin_pose(p, &c, p.ramp_period_s);
                    cycles.push(c);
                }
                Self(Kind::Spin {
                    params: p.clone(),
                    cycles,
                })
            }
            MotionParams::Pendulum(p) => {
                let omega =
                    (p.gravity_m_s2 / p.length_m).sqrt() * agm(1.0, (0.5 * p.amplitude_rad).cos());
                Self(Kind::Pendulum {
                    params: p.clone(),
                    rest: random_rotation(&mut rng),
                    omega,
                })
            }
            MotionParams::Linear(l) => Self(Kind::Linear(l.clone())),
        }
    }

    /// The exact pose at `t` seconds.
    pub fn pose_at_s(&self, t: f64) -> Pose {
        match &self.0 {
            Kind::Spin { params, cycles } => {
                let t = t.max(0.0);
                let idx = ((t / params.ramp_period_s).floor() as usize).min(cycles.len() - 1);
                let tau = t - idx as f64 * params.ramp_period_s;
                let r = spin_pose(params, &cycles[idx], tau);
                let [x, y, z] = params.position_m;
                (r, Vector3::new(x, y, z))
            }
            Kind::Pendulum {
                params: p,
                rest,
                omega,
            } => {
                let tau = (t - p.release_s).max(0.0);
                let phi = p.amplitude_rad * (-p.damping_per_s * tau).exp() * (omega * tau).cos();
                let down = Vector3::new(0.0, 1.0, 0.0);
                let h = Vector3::new(p.swing_azimuth_rad.cos(), 0.0, p.swing_azimuth_rad.sin());
                let swing_axis = Unit::new_normalize(down.cross(&h));
                let dir = h * phi.sin() + down * phi.cos();
                let [px, py, pz] = p.pivot_m;
                let centre = Vector3::new(px, py, pz) + dir * p.length_m;
                let spin =
                    UnitQuaternion::from_axis_angle(&Unit::new_unchecked(down), p.spin_rad_s * tau);
                let r = UnitQuaternion::from_axis_angle(&swing_axis, phi) * spin * rest;
                (r, centre)
            }
            Kind::Linear(l) => {
                let [w, x, y, z] = l.orientation_wxyz;
                let q0 = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
                let av = Vector3::from(l.angular_velocity_rad_s);
                let r = UnitQuaternion::from_scaled_axis(av * t) * q0;
                let p = Vector3::from(l.position_m) + Vector3::from(l.velocity_m_s) * t;
                (r, p)
            }
        }
    }

    /// The pose at `t_us` µs.
    pub fn pose_at_us(&self, t_us: u64) -> Pose {
        self.pose_at_s(t_us as f64 * 1e-6)
    }

    /// Instantaneous angular speed of the motion model where known in closed form, rad/s.
    pub fn nominal_angular_speed(&self, t: f64) -> Option<f64> {
        match &self.0 {
            Kind::Spin { params, .. } => {
                let tau = t.max(0.0) % params.ramp_period_s;
                Some(spin_rate(params, tau) * (1.0 + params.precession_ratio))
            }
            _ => None,
        }
    }
}

fn spin_pose(p: &SpinParams, c: &SpinCycle, tau: f64) -> UnitQuaternion<f64> {
    let theta = spin_angle(p, tau);
    let prec = UnitQuaternion::from_axis_angle(&c.precession_axis, p.precession_ratio * theta);
    let spin = UnitQuaternion::from_axis_angle(&c.spin_axis, theta);
    prec * spin * c.start
}

/// A uniformly random rotation (Shoemake).
pub fn random_rotation(rng: &mut SplitMix64) -> UnitQuaternion<f64> {
    let (u1, u2, u3) = (rng.next_f64(), rng.next_f64(), rng.next_f64());
    let tau = core::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let q = nalgebra::Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    );
    UnitQuaternion::from_quaternion(q)
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn spin_is_continuous_across_cycles_and_matches_its_rate() {
        let p = SpinParams::default();
        let m = Motion::new(&MotionParams::Spin(p.clone()), 5, 10.0);
        for k in 1..3 {
            let t = k as f64 * p.ramp_period_s;
            let (a, _) = m.pose_at_s(t - 1e-7);
            let (b, _) = m.pose_at_s(t + 1e-7);
            assert!(a.angle_to(&b) < 1e-3, "jump at cycle {k}");
        }
        // Numerical derivative of the spin angle equals the closed-form rate.
        for tau in [0.1, 0.7, 1.4, 2.2, 2.9] {
            let h = 1e-6;
            let d = (spin_angle(&p, tau + h) - spin_angle(&p, tau - h)) / (2.0 * h);
            assert!((d - spin_rate(&p, tau)).abs() < 1e-4 * d.max(1.0), "{tau}");
        }
    }

    #[test]
    fn pendulum_hangs_at_length_from_pivot() {
        let p = PendulumParams::default();
        let m = Motion::new(&MotionParams::Pendulum(p.clone()), 1, 5.0);
        for t in [0.0, 0.5, 1.3, 4.0] {
            let (_, c) = m.pose_at_s(t);
            let d = (c - Vector3::from(p.pivot_m)).norm();
            assert!((d - p.length_m).abs() < 1e-12);
        }
        let (a, _) = m.pose_at_s(0.0);
        let (b, _) = m.pose_at_s(p.release_s);
        assert!(a.angle_to(&b) < 1e-12, "held still before release");
    }
}
