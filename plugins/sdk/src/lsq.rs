//! Linear least squares by SVD, with the figures a calibration report needs: residual RMS,
//! condition number, standard errors and the parameter covariance. Never the normal
//! equations: they square the condition number.

use nalgebra::{DMatrix, DVector};

/// A solved least-squares problem `y ~ A x`.
#[derive(Debug, Clone)]
pub struct LeastSquares {
    pub params: DVector<f64>,
    pub residuals: DVector<f64>,
    /// sqrt(sum r^2 / n).
    pub residual_rms: f64,
    /// Ratio of largest to smallest singular value of the column-equilibrated design
    /// (each column scaled to unit norm), so units do not inflate it.
    pub condition_number: f64,
    /// Degrees of freedom, rows minus parameters.
    pub dof: usize,
    /// Parameter covariance `s^2 (A^T A)^-1` with `s^2 = RSS / dof`; `None` when dof = 0.
    pub covariance: Option<DMatrix<f64>>,
}

impl LeastSquares {
    /// Every number of the solved fit is finite (huge inputs can overflow the arithmetic):
    /// a fit that is not is refused, never written into a sensor file.
    pub fn is_finite(&self) -> bool {
        self.params.iter().all(|v| v.is_finite())
            && self.residual_rms.is_finite()
            && self.condition_number.is_finite()
            && self
                .covariance
                .as_ref()
                .is_none_or(|c| c.iter().all(|v| v.is_finite()))
    }

    /// 1-sigma standard error of each parameter; `None` when there is no redundancy.
    pub fn std_errors(&self) -> Option<Vec<f64>> {
        self.covariance
            .as_ref()
            .map(|c| (0..c.nrows()).map(|i| c[(i, i)].max(0.0).sqrt()).collect())
    }
}

/// A fit report's number: seven significant digits, plain decimals where readable.
pub fn fmt_sig(x: f64) -> String {
    let a = x.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        format!("{x:.6e}")
    } else {
        let decimals = if a == 0.0 {
            6
        } else {
            (6 - a.log10().floor() as i32).clamp(0, 9) as usize
        };
        format!("{x:.decimals$}")
    }
}

/// Why a design cannot be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LsqError {
    #[error("{rows} rows for {params} parameters: at least {params} are needed")]
    TooFewRows { rows: usize, params: usize },
    #[error(
        "the design cannot separate the parameters (condition number {condition_number:.3e}); \
         the combination that is not determined weighs the parameters {null_vector:?}"
    )]
    Degenerate {
        condition_number: f64,
        /// The right singular vector of the smallest singular value, over the scaled columns:
        /// which parameters the data cannot tell apart.
        null_vector: Vec<f64>,
    },
    #[error("the data contain a value that is not finite")]
    NotFinite,
}

/// The largest condition number (of the equilibrated design) still accepted.
pub const MAX_CONDITION: f64 = 1e8;

/// Solves `y ~ A x` by SVD of the column-equilibrated design.
pub fn solve(a: &DMatrix<f64>, y: &DVector<f64>) -> Result<LeastSquares, LsqError> {
    let (n, p) = a.shape();
    if n < p {
        return Err(LsqError::TooFewRows { rows: n, params: p });
    }
    if a.iter().chain(y.iter()).any(|v| !v.is_finite()) {
        return Err(LsqError::NotFinite);
    }
    let scales: Vec<f64> = (0..p)
        .map(|j| {
            let s = a.column(j).norm();
            if s > 0.0 { s } else { 1.0 }
        })
        .collect();
    let mut scaled = a.clone();
    for (j, s) in scales.iter().enumerate() {
        scaled.column_mut(j).unscale_mut(*s);
    }
    let svd = scaled.clone().svd(true, true);
    let sv = &svd.singular_values;
    let (imin, smin) = sv.argmin();
    let smax = sv.max();
    let condition_number = if smin > 0.0 {
        smax / smin
    } else {
        f64::INFINITY
    };
    let v_t = svd.v_t.as_ref().expect("SVD asked for V^T");
    // NaN (an unusable design) must fail too, hence no plain `>`.
    if condition_number.is_nan() || condition_number > MAX_CONDITION {
        let null_vector = v_t.row(imin).iter().copied().collect();
        return Err(LsqError::Degenerate {
            condition_number,
            null_vector,
        });
    }
    let z = svd.solve(y, 0.0).map_err(|_| LsqError::NotFinite)?;
    let params = DVector::from_iterator(p, z.iter().zip(&scales).map(|(z, s)| z / s));
    let residuals = y - a * &params;
    let rss = residuals.norm_squared();
    let dof = n - p;
    let covariance = (dof > 0).then(|| {
        // (A^T A)^-1 of the scaled design is V S^-2 V^T; unscale both sides.
        let s2 = rss / dof as f64;
        let mut c = DMatrix::zeros(p, p);
        for k in 0..p {
            let w = 1.0 / (sv[k] * sv[k]);
            for i in 0..p {
                for j in 0..p {
                    c[(i, j)] += v_t[(k, i)] * v_t[(k, j)] * w;
                }
            }
        }
        for i in 0..p {
            for j in 0..p {
                c[(i, j)] *= s2 / (scales[i] * scales[j]);
            }
        }
        c
    });
    Ok(LeastSquares {
        residual_rms: (rss / n as f64).sqrt(),
        params,
        residuals,
        condition_number,
        dof,
        covariance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_a_line_with_known_standard_errors() {
        // y = 2 + 3 x with residuals +-0.1 alternating: closed-form check.
        let xs: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let a = DMatrix::from_fn(10, 2, |i, j| if j == 0 { 1.0 } else { xs[i] });
        let y = DVector::from_fn(10, |i, _| {
            2.0 + 3.0 * xs[i] + if i % 2 == 0 { 0.1 } else { -0.1 }
        });
        let fit = solve(&a, &y).unwrap();
        // Closed form from the normal equations, computed independently here.
        let n = 10.0;
        let sx: f64 = xs.iter().sum();
        let sxx: f64 = xs.iter().map(|x| x * x).sum();
        let sy: f64 = y.iter().sum();
        let sxy: f64 = xs.iter().zip(y.iter()).map(|(x, y)| x * y).sum();
        let det = n * sxx - sx * sx;
        let slope = (n * sxy - sx * sy) / det;
        let icept = (sxx * sy - sx * sxy) / det;
        assert!((fit.params[0] - icept).abs() < 1e-12);
        assert!((fit.params[1] - slope).abs() < 1e-12);
        let s2 = fit.residuals.norm_squared() / 8.0;
        let se_slope = (s2 * n / det).sqrt();
        assert!((fit.std_errors().unwrap()[1] - se_slope).abs() < 1e-12);
    }

    #[test]
    fn collinear_design_is_refused_with_its_null_vector() {
        let a = DMatrix::from_fn(6, 2, |_, _| 1.0);
        let y = DVector::from_element(6, 1.0);
        match solve(&a, &y) {
            Err(LsqError::Degenerate { null_vector, .. }) => {
                assert!((null_vector[0].abs() - null_vector[1].abs()).abs() < 1e-9);
            }
            other => panic!("expected Degenerate, got {other:?}"),
        }
    }
}
