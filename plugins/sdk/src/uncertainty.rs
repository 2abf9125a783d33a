//! What a channel's calibration reports say about the uncertainty of its corrected triads
//! (the runtime reads it from the sensor file's `[fit.rotary.<kind>]` tables): the rotary
//! fit's parameter covariance per sensing axis and the noise of one reading.
//!
//! Forward model per axis `u_i = o_i + S_i . v + n_i`: the fit's error in `(o_i, S_i)` and
//! the reading's noise `n_i` give the raw-signal variance `n_i^2 + x^T C_i x` with
//! `x = (1, v)`, independent between axes (each axis is its own least-squares problem) and
//! between triads (separate runs).

/// One triad's uncertainty inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct TriadUncertainty {
    /// Per sensing axis i, the covariance of `[o_i, S_i1, S_i2, S_i3]` (raw units; raw per
    /// field unit), as the rotary fit estimated it.
    pub covariance: [[[f64; 4]; 4]; 3],
    /// Per sensing axis, the 1-sigma white noise of one reading, raw units: the rotary fit's
    /// residual standard deviation `sqrt(RSS / dof)`.
    pub noise: [f64; 3],
    /// Degrees of freedom of the fit (positions - 4): how well `noise` and `covariance` are
    /// themselves known.
    pub dof: usize,
}

impl TriadUncertainty {
    /// Raw-signal variance of axis `i` seeing the field `v` (body frame, field unit, with any
    /// hard iron added), reading noise scaled by `noise_factor`: the predictive variance
    /// `(noise^2 + x^T C x) dof / (dof - 2)`.
    ///
    /// Both terms scale with the fit's estimate `s^2 = RSS / dof` of the noise variance. An
    /// error divided by a sigma so estimated follows Student's t with `dof` degrees of
    /// freedom, whose variance is `dof / (dof - 2)`, not 1: with the 31 of a 35-position
    /// table, 3 sigma would cover 99.47 % instead of 99.73 %. The factor makes the reported
    /// sigma the error's actual standard deviation (it is `RSS / (dof - 2)` in place of
    /// `RSS / dof`); it tends to 1 for large runs. Infinite for `dof <= 2` (a t with that
    /// few degrees of freedom has no variance).
    pub fn raw_variance(&self, i: usize, v: &[f64; 3], noise_factor: f64) -> f64 {
        let x = [1.0, v[0], v[1], v[2]];
        let c = &self.covariance[i];
        let mut p = 0.0;
        for r in 0..4 {
            for k in 0..4 {
                p += x[r] * c[r][k] * x[k];
            }
        }
        let n = noise_factor * self.noise[i];
        (n * n + p.max(0.0)) * self.predictive_factor()
    }

    /// `dof / (dof - 2)`; infinite for `dof <= 2`.
    pub fn predictive_factor(&self) -> f64 {
        if self.dof > 2 {
            self.dof as f64 / (self.dof - 2) as f64
        } else {
            f64::INFINITY
        }
    }
}

/// A channel's uncertainty inputs; a triad without a rotary-fit covariance is `None`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CalibrationUncertainty {
    pub accelerometer: Option<TriadUncertainty>,
    pub magnetometer: Option<TriadUncertainty>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_variance_is_noise_plus_prediction_variance() {
        let mut covariance = [[[0.0; 4]; 4]; 3];
        // Axis 0: var(o) = 4, var(S_01) = 1, cov(o, S_01) = -1.
        covariance[0][0][0] = 4.0;
        covariance[0][1][1] = 1.0;
        covariance[0][0][1] = -1.0;
        covariance[0][1][0] = -1.0;
        let t = TriadUncertainty {
            covariance,
            noise: [0.5, 0.0, 0.0],
            dof: 12,
        };
        // x = (1, 2, 0, 0): 4 + 2 * 2 * (-1) + 4 * 1 = 4; plus noise 0.25 (factor 1) or 1 (2);
        // times 12 / 10.
        assert!((t.raw_variance(0, &[2.0, 0.0, 0.0], 1.0) - 4.25 * 1.2).abs() < 1e-14);
        assert!((t.raw_variance(0, &[2.0, 0.0, 0.0], 2.0) - 5.0 * 1.2).abs() < 1e-14);
        assert_eq!(t.raw_variance(1, &[2.0, 0.0, 0.0], 1.0), 0.0);
        let few = TriadUncertainty { dof: 2, ..t };
        assert!(few.raw_variance(0, &[2.0, 0.0, 0.0], 1.0).is_infinite());
    }
}
