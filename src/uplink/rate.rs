//! When an estimate becomes a record: at once when validity changes, at most `max_rate_hz`
//! while valid, and a heartbeat every `heartbeat_s` while not valid. It runs on the pipeline's
//! clock (monotonic live, the log's in a replay), so a replay publishes what the car would have.

/// Decides which offered estimates are published.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    min_interval: f64,
    heartbeat: f64,
    last: Option<(f64, bool)>,
}

impl RateLimiter {
    pub fn new(max_rate_hz: f64, heartbeat_s: f64) -> RateLimiter {
        RateLimiter {
            min_interval: 1.0 / max_rate_hz,
            heartbeat: heartbeat_s,
            last: None,
        }
    }

    /// True when an estimate at time `t` with this validity is to be published (and is then
    /// taken as published).
    pub fn admit(&mut self, t: f64, valid: bool) -> bool {
        let due = match self.last {
            None => true,
            Some((_, was_valid)) if was_valid != valid => true,
            // Time went back (a replay's next loop): start again.
            Some((last, _)) if t < last => true,
            Some((last, _)) => {
                let interval = if valid {
                    self.min_interval
                } else {
                    self.heartbeat
                };
                // A little slack, so a 10 Hz source at 10 Hz is not halved by rounding.
                t - last >= interval - 1e-9
            }
        };
        if due {
            self.last = Some((t, valid));
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The times admitted from an estimate every 10 ms, valid where `valid(t)`.
    fn admitted(limiter: &mut RateLimiter, seconds: f64, valid: impl Fn(f64) -> bool) -> Vec<f64> {
        let steps = (seconds * 100.0).round() as usize;
        (0..steps)
            .map(|i| i as f64 * 0.01)
            .filter(|&t| limiter.admit(t, valid(t)))
            .collect()
    }

    #[test]
    fn valid_estimates_are_published_at_the_maximum_rate() {
        let mut l = RateLimiter::new(2.0, 30.0);
        let times = admitted(&mut l, 3.0, |_| true);
        assert_eq!(times.len(), 6, "{times:?}");
        for w in times.windows(2) {
            assert!((w[1] - w[0] - 0.5).abs() < 0.011, "{times:?}");
        }
    }

    #[test]
    fn a_change_of_validity_is_published_at_once_and_invalid_ones_only_as_a_heartbeat() {
        let mut l = RateLimiter::new(1.0, 2.0);
        // Valid until 1.23 s, then not: 0 (first), 1.0, 1.23 (change), then 3.23, 5.23.
        let times = admitted(&mut l, 6.0, |t| t < 1.225);
        let expected = [0.0, 1.0, 1.23, 3.23, 5.23];
        assert_eq!(times.len(), expected.len(), "{times:?}");
        for (t, e) in times.iter().zip(expected) {
            assert!((t - e).abs() < 1e-9, "{times:?}");
        }
    }
}
