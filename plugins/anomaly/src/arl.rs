//! Average run lengths of the CUSUM, for choosing its drift `k` and threshold `h` from a
//! false-alarm budget rather than by guess.
//!
//! For a one-sided CUSUM `S_n = max(0, S_{n-1} + z_n - k)` that alarms when `S_n > h`, with
//! independent `z_n ~ N(mu, 1)`, Siegmund's approximation (Siegmund 1985, "Sequential
//! Analysis", eq. 2.58) of the average number of samples to an alarm is
//!
//! `ARL = (exp(-2 d b) + 2 d b - 1) / (2 d^2)`, `d = mu - k`, `b = h + 1.166`
//!
//! (and `b^2` when `d = 0`). In control (`mu = 0`) it is the mean time between false
//! alarms of one side; a detector of `m` independent one-sided statistics raises false
//! alarms at about `m / ARL_0` per sample (the alarm times are close to exponential when
//! `ARL_0` is large). `examples/anomaly_performance.rs` checks the approximation against
//! simulated quiet data at low thresholds, where alarms are frequent enough to count.

/// Siegmund's approximation of the average run length for a mean shift `mu` (in sigma).
pub fn arl(mu: f64, k: f64, h: f64) -> f64 {
    let d = mu - k;
    let b = h + 1.166;
    if d.abs() < 1e-9 {
        return b * b;
    }
    ((-2.0 * d * b).exp() + 2.0 * d * b - 1.0) / (2.0 * d * d)
}

/// In-control average run length of one side (samples between false alarms).
pub fn arl0(k: f64, h: f64) -> f64 {
    arl(0.0, k, h)
}

/// Expected false alarms per channel-day of a detector of `one_sided` statistics at
/// `rate_hz` samples per second, from `arl0`.
pub fn false_alarms_per_day(k: f64, h: f64, one_sided: usize, rate_hz: f64) -> f64 {
    one_sided as f64 / arl0(k, h) * rate_hz * 86_400.0
}

/// Expected false alarms per channel-day of `pairs` two-sided CUSUMs when each statistic's
/// reference mean and sigma are learned from `n` samples (`reference = "learn"`): the
/// known-sigma rate averaged over the sampling errors of the learned mean (`N(0, 1/n)` in
/// sigma) and of the learned sigma (`N(1, 1/(2 (n - 1)))` relative). A reference learned a
/// little off raises the rate of one side far more than it lowers the other's, so this is
/// higher than `false_alarms_per_day` (about 3 times for the defaults).
pub fn false_alarms_per_day_learned(k: f64, h: f64, pairs: usize, rate_hz: f64, n: u64) -> f64 {
    let n = n.max(2) as f64;
    let (sd_mean, sd_sigma) = (1.0 / n.sqrt(), 1.0 / (2.0 * (n - 1.0)).sqrt());
    // Simpson's rule over +-6 standard deviations of both errors.
    let steps = 120;
    let weight = |i: usize| match i {
        0 => 1.0,
        i if i == steps => 1.0,
        i if i % 2 == 1 => 4.0,
        _ => 2.0,
    };
    let normal = |x: f64| (-0.5 * x * x).exp() / (std::f64::consts::TAU).sqrt();
    let dx = 12.0 / steps as f64;
    let mut per_sample = 0.0;
    for i in 0..=steps {
        let u = -6.0 + i as f64 * dx;
        let delta = u * sd_mean;
        for j in 0..=steps {
            let v = -6.0 + j as f64 * dx;
            let s = 1.0 + v * sd_sigma;
            if s <= 0.0 {
                continue;
            }
            // z = (x - delta) / s: the CUSUM on z with (k, h) is the CUSUM on s z ~ N(-delta, 1)
            // with (k s, h s).
            let pair = 1.0 / arl(-delta, k * s, h * s) + 1.0 / arl(delta, k * s, h * s);
            per_sample += weight(i) * weight(j) * normal(u) * normal(v) * pair;
        }
    }
    per_sample *= (dx / 3.0) * (dx / 3.0);
    pairs as f64 * per_sample * rate_hz * 86_400.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small Gaussian source for the check (SplitMix64 + Box-Muller).
    struct Rng(u64);
    impl Rng {
        fn unit(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let u1 = self.unit().max(f64::MIN_POSITIVE);
            let u2 = self.unit();
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    fn simulated_arl(mu: f64, k: f64, h: f64, runs: usize, rng: &mut Rng) -> f64 {
        let mut total = 0u64;
        for _ in 0..runs {
            let mut s: f64 = 0.0;
            let mut n = 0u64;
            loop {
                n += 1;
                s = (s + mu + rng.normal() - k).max(0.0);
                if s > h {
                    break;
                }
            }
            total += n;
        }
        total as f64 / runs as f64
    }

    /// The approximation against a simulation where run lengths are short enough to count.
    #[test]
    fn siegmund_matches_simulation() {
        let mut rng = Rng(11);
        for &(mu, k, h, runs) in &[
            (0.0, 1.0, 3.0, 4000),
            (0.0, 0.5, 4.0, 4000),
            (2.0, 1.0, 10.0, 4000),
            (5.0, 1.0, 10.0, 4000),
        ] {
            let predicted = arl(mu, k, h);
            let simulated = simulated_arl(mu, k, h, runs, &mut rng);
            // In control within 8 %; a run of a few samples also has the discreteness of
            // its integer length (the approximation is continuous): 0.3 samples more.
            let err = (simulated - predicted).abs();
            assert!(
                err < 0.08 * predicted + if mu > 0.0 { 0.3 } else { 0.0 },
                "mu {mu} k {k} h {h}: simulated {simulated:.1}, Siegmund {predicted:.1}"
            );
        }
    }

    #[test]
    fn default_budget() {
        // k = 1, h = 10: the defaults. Six one-sided statistics (|T|, dip, east) at 10 Hz.
        let per_day = false_alarms_per_day(1.0, 10.0, 6, 10.0);
        assert!(per_day < 0.01, "{per_day}");
        // A 3-sigma step is found in about (h + 1.166) / (3 - k) samples, 5.5.
        let delay = arl(3.0, 1.0, 10.0);
        assert!((5.0..6.0).contains(&delay), "{delay}");
        // With the reference learned from 600 samples, still far below 1 a day.
        let learned = false_alarms_per_day_learned(1.0, 10.0, 3, 10.0, 600);
        assert!(
            learned > per_day && learned < 0.05,
            "{learned} vs {per_day}"
        );
        // A reference learned from very many samples is the known one.
        let exact = false_alarms_per_day_learned(1.0, 10.0, 3, 10.0, 100_000_000);
        assert!((exact / per_day - 1.0).abs() < 0.01, "{exact} vs {per_day}");
    }
}
