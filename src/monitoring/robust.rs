//! A robust mean for baselines: the median, then the mean of the values within
//! `TRIM_SIGMAS` robust sigmas (1.4826 x the median absolute deviation) of it, with its
//! standard error. A reading that escaped the health stage's flags (a spike below its
//! threshold, a few samples of a passing vibration) cannot pull a baseline.

/// Values farther than this many robust sigmas from the median are left out.
pub(crate) const TRIM_SIGMAS: f64 = 3.0;

/// A robust mean, its standard error and how many values it used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustMean {
    pub mean: f64,
    /// sd / sqrt(n) of the values kept. Neighbouring samples of a real sensor are
    /// correlated, so this is a lower bound of the mean's uncertainty (docs/monitoring.md).
    pub standard_error: f64,
    pub used: usize,
    /// Values left out as outliers.
    pub trimmed: usize,
}

fn median_of(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    }
}

/// The robust mean of `values` (finite ones; `None` when fewer than 2).
pub fn robust_mean(values: &[f64]) -> Option<RobustMean> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < 2 {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let median = median_of(&v);
    let mut deviations: Vec<f64> = v.iter().map(|x| (x - median).abs()).collect();
    deviations.sort_by(f64::total_cmp);
    let sigma = 1.4826 * median_of(&deviations);
    // A quantised, quiet sensor can have a MAD of 0: then only exact outliers go.
    let limit = if sigma > 0.0 {
        TRIM_SIGMAS * sigma
    } else {
        f64::INFINITY
    };
    let kept: Vec<f64> = v
        .iter()
        .copied()
        .filter(|x| (x - median).abs() <= limit)
        .collect();
    let n = kept.len();
    let mean = kept.iter().sum::<f64>() / n as f64;
    let variance = kept.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0).max(1.0);
    Some(RobustMean {
        mean,
        standard_error: (variance / n as f64).sqrt(),
        used: n,
        trimmed: v.len() - n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outliers_do_not_pull_the_mean() {
        let mut v: Vec<f64> = (0..1000)
            .map(|k| ((k * 7919) % 101) as f64 * 1e-3)
            .collect();
        let clean = robust_mean(&v).unwrap();
        v.extend([50.0, -50.0, 80.0]);
        let with = robust_mean(&v).unwrap();
        assert_eq!(with.trimmed, 3);
        assert!((with.mean - clean.mean).abs() < 1e-12);
        assert_eq!(clean.used, 1000);
        // Uniform on [0, 0.1]: sd 0.0289, se 0.0289 / sqrt(1000).
        assert!((clean.standard_error - 0.1 / 12f64.sqrt() / 1000f64.sqrt()).abs() < 2e-5);
    }

    #[test]
    fn a_quiet_quantised_sensor() {
        let v = vec![0.25; 100];
        let m = robust_mean(&v).unwrap();
        assert_eq!((m.mean, m.standard_error, m.used), (0.25, 0.0, 100));
        assert!(robust_mean(&[1.0]).is_none());
    }
}
