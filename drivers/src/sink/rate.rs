//! Output rate limit on the poses' sensor time.

/// Passes at most `rate_hz` poses per second of sensor time (`t_us`), on a fixed grid so that the
/// long-run rate is exactly `rate_hz` when poses come faster; the rest are skipped (counted by the
/// sink as rate-limited, not lost).
///
/// Sensor time, not wall time, so that a replay run with `--fast` sends the same poses as a live
/// run. A pose earlier than the last one passed (a restarted recording) restarts the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RateLimiter {
    interval_us: u64,
    next_us: Option<u64>,
    last_us: u64,
}

impl RateLimiter {
    /// At most `rate_hz` per second; a rate that is not positive and finite, or above 1 MHz,
    /// means no limit.
    pub fn new(rate_hz: f64) -> Self {
        let interval_us = if rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1e6 {
            (1e6 / rate_hz).round() as u64
        } else {
            0
        };
        Self {
            interval_us,
            next_us: None,
            last_us: 0,
        }
    }

    /// The least spacing of passed poses, µs (0 = no limit).
    pub fn interval_us(&self) -> u64 {
        self.interval_us
    }

    /// True when a pose at sensor time `t_us` may be sent.
    pub fn admit(&mut self, t_us: u64) -> bool {
        if self.interval_us == 0 {
            return true;
        }
        let pass = match self.next_us {
            None => true,
            Some(_) if t_us < self.last_us => true,
            Some(next) => t_us >= next,
        };
        if pass {
            let on_grid = match self.next_us {
                Some(next) if t_us >= self.last_us => next.saturating_add(self.interval_us),
                _ => 0,
            };
            // Fell more than one interval behind (a pause): restart the grid at this pose.
            self.next_us = Some(if on_grid > t_us {
                on_grid
            } else {
                t_us.saturating_add(self.interval_us)
            });
            self.last_us = t_us;
        }
        pass
    }
}

#[cfg(test)]
mod test {
    use super::*;

    fn passed(l: &mut RateLimiter, times: impl Iterator<Item = u64>) -> Vec<u64> {
        times.filter(|&t| l.admit(t)).collect()
    }

    #[test]
    fn five_hundred_hz_becomes_one_hundred() {
        let mut l = RateLimiter::new(100.0);
        let got = passed(&mut l, (0..500).map(|i| i * 2000));
        assert_eq!(got.len(), 100);
        assert!(got.windows(2).all(|w| w[1] - w[0] == 10_000));
    }

    #[test]
    fn irregular_steps_keep_the_long_run_rate() {
        // 3 s of 3 ms steps: the grid passes 100 per simulated second (300), not 1e6 / 12000 = 83.
        let mut l = RateLimiter::new(100.0);
        let got = passed(&mut l, (0..1000).map(|i| i * 3000));
        assert_eq!(got.len(), 300);
        assert!(got.windows(2).all(|w| w[1] - w[0] >= 9000));
    }

    #[test]
    fn pauses_and_restarts() {
        let mut l = RateLimiter::new(10.0);
        assert!(l.admit(0));
        assert!(!l.admit(50_000));
        assert!(l.admit(5_000_000)); // a pause: no burst afterwards
        assert!(!l.admit(5_050_000));
        assert!(l.admit(5_100_000));
        assert!(l.admit(1000)); // time went back: restart
        assert!(!l.admit(2000));
    }

    #[test]
    fn no_limit() {
        for r in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let mut l = RateLimiter::new(r);
            assert!((0..10).all(|_| l.admit(5)));
        }
    }
}
