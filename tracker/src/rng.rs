//! The tracker's seeded random number generator: PCG32 (XSH-RR) seeded through `SplitMix64`, with the
//! few distributions the tracker samples (uniform, gaussian, laplace, beta).
//!
//! Same seed => same sequence on every platform (integer state, `libm` math), so tracker runs are
//! bit-reproducible.

/// `SplitMix64` step: advances `state` and returns the next 64-bit output (used to expand seeds).
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const PCG_MULTIPLIER: u64 = 6_364_136_223_846_793_005;

/// A PCG32 generator (64-bit state, 32-bit output), seeded deterministically from one `u64`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rng {
    state: u64,
    increment: u64,
    /// A second gaussian from the last Box–Muller pair, if unused.
    spare_gaussian: Option<u64>,
}

impl Rng {
    /// A generator whose whole sequence is determined by `seed`.
    pub fn new(seed: u64) -> Self {
        let mut sm = seed;
        let state = splitmix64(&mut sm);
        let increment = splitmix64(&mut sm) | 1;
        let mut rng = Self {
            state: 0,
            increment,
            spare_gaussian: None,
        };
        rng.next_u32();
        rng.state = rng.state.wrapping_add(state);
        rng.next_u32();
        rng
    }

    /// The next 32 uniformly distributed bits.
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old
            .wrapping_mul(PCG_MULTIPLIER)
            .wrapping_add(self.increment);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// The next 64 uniformly distributed bits.
    pub fn next_u64(&mut self) -> u64 {
        (u64::from(self.next_u32()) << 32) | u64::from(self.next_u32())
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `(0, 1)` (never 0, for logarithms).
    pub fn uniform_open(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in `0..n` (`n > 0`; returns 0 for `n == 0`), by Lemire's multiply-shift.
    pub fn below(&mut self, n: u32) -> u32 {
        ((u64::from(self.next_u32()) * u64::from(n)) >> 32) as u32
    }

    /// Standard normal N(0, 1) by the Box–Muller transform.
    pub fn gaussian(&mut self) -> f64 {
        if let Some(bits) = self.spare_gaussian.take() {
            return f64::from_bits(bits);
        }
        let u1 = self.uniform_open();
        let u2 = self.uniform();
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let a = core::f64::consts::TAU * u2;
        self.spare_gaussian = Some((r * libm::sin(a)).to_bits());
        r * libm::cos(a)
    }

    /// Laplace (double exponential) with location 0 and scale `b` (variance 2b²).
    pub fn laplace(&mut self, b: f64) -> f64 {
        let u = self.uniform_open() - 0.5;
        let s = if u < 0.0 { -1.0 } else { 1.0 };
        -b * s * libm::log(1.0 - 2.0 * u.abs())
    }

    /// Gamma(shape, 1) by Marsaglia–Tsang (shape > 0; shape < 1 boosted by `U^(1/shape)`).
    pub fn gamma(&mut self, shape: f64) -> f64 {
        if shape.is_nan() || shape <= 0.0 || !shape.is_finite() {
            return 0.0;
        }
        if shape < 1.0 {
            let u = self.uniform_open();
            return self.gamma(shape + 1.0) * libm::pow(u, 1.0 / shape);
        }
        let d = shape - 1.0 / 3.0;
        let c = 1.0 / libm::sqrt(9.0 * d);
        loop {
            let x = self.gaussian();
            let v = 1.0 + c * x;
            if v <= 0.0 {
                continue;
            }
            let v = v * v * v;
            let u = self.uniform_open();
            if libm::log(u) < 0.5 * x * x + d - d * v + d * libm::log(v) {
                return d * v;
            }
        }
    }

    /// Beta(a, b) in `[0, 1]` from two gamma variates.
    pub fn beta(&mut self, a: f64, b: f64) -> f64 {
        let x = self.gamma(a);
        let y = self.gamma(b);
        if x + y > 0.0 {
            x / (x + y)
        } else {
            0.5
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;

    fn moments(mut f: impl FnMut() -> f64, n: usize) -> (f64, f64) {
        let mut s = 0.0;
        let mut s2 = 0.0;
        for _ in 0..n {
            let x = f();
            s += x;
            s2 += x * x;
        }
        let m = s / n as f64;
        (m, s2 / n as f64 - m * m)
    }

    #[test]
    fn same_seed_same_sequence_different_seed_different() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let mut c = Rng::new(8);
        let va: [u32; 8] = core::array::from_fn(|_| a.next_u32());
        let vb: [u32; 8] = core::array::from_fn(|_| b.next_u32());
        let vc: [u32; 8] = core::array::from_fn(|_| c.next_u32());
        assert_eq!(va, vb);
        assert_ne!(va, vc);
    }

    #[test]
    fn distributions_have_the_right_moments() {
        let n = 200_000;
        let mut r = Rng::new(1);
        let (m, v) = moments(|| r.uniform_range(-1.0, 1.0), n);
        assert!(m.abs() < 0.01 && (v - 1.0 / 3.0).abs() < 0.01, "{m} {v}");
        let (m, v) = moments(|| r.gaussian(), n);
        assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.02, "{m} {v}");
        let (m, v) = moments(|| r.laplace(0.5), n);
        assert!(m.abs() < 0.01 && (v - 0.5).abs() < 0.02, "{m} {v}");
        // Beta(2, 3): mean 0.4, variance 6 / (25 * 6) = 0.04.
        let (m, v) = moments(|| r.beta(2.0, 3.0), n);
        assert!(
            (m - 0.4).abs() < 0.005 && (v - 0.04).abs() < 0.002,
            "{m} {v}"
        );
        for _ in 0..1000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            assert!(r.below(5) < 5);
        }
    }
}
