//! The magnetic deviation curve (docs/math.md "Magnetic deviation"; the paper's formula):
//! `delta(a) = A + B sin a + C cos a + D sin 2a + E cos 2a`, `a` the measured azimuth, and the
//! corrected azimuth `a + delta(a)`. B and C are the semicircular (hard-iron) terms, A, D and
//! E the constant and quadrantal (soft-iron) ones. All in degrees.
//!
//! The fit takes pairs (reference azimuth, measured azimuth) at any, unequal, headings and
//! solves the five coefficients by SVD least squares (`lsq::solve`).

use std::fmt::Write as _;

use inclino_sdk::lsq::{self, LsqError};
use inclino_sdk::model::{wrap_180, wrap_360};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// `delta(a) = A + B sin a + C cos a + D sin 2a + E cos 2a`, degrees, `a` the measured
/// azimuth in degrees; `coefficients = [A, B, C, D, E]` in degrees.
pub fn deviation_deg(coefficients: &[f64; 5], measured_azimuth_deg: f64) -> f64 {
    let (s1, c1) = measured_azimuth_deg.to_radians().sin_cos();
    // The stages' hot path: sin 2a and cos 2a from the double-angle identities, one
    // sin_cos a sample instead of two; equal to libm's to a few ulp (the fits keep libm's,
    // `harmonics`; tests/integration/hot_path.rs holds the stage to 1e-9 deg of it).
    let (s2, c2) = (2.0 * s1 * c1, (c1 - s1) * (c1 + s1));
    let c = coefficients;
    c[0] + c[1] * s1 + c[2] * c1 + c[3] * s2 + c[4] * c2
}

/// `wrap_360(a + delta(a))`, degrees.
pub fn corrected_azimuth_deg(coefficients: &[f64; 5], measured_deg: f64) -> f64 {
    wrap_360(measured_deg + deviation_deg(coefficients, measured_deg))
}

/// `[1, sin a, cos a, sin 2a, cos 2a]`.
fn harmonics(a_deg: f64) -> [f64; 5] {
    let a = a_deg.to_radians();
    let (s1, c1) = a.sin_cos();
    let (s2, c2) = (2.0 * a).sin_cos();
    [1.0, s1, c1, s2, c2]
}

/// One heading of a swing: the true (reference) azimuth and what the sensor gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviationPair {
    pub reference_azimuth_deg: f64,
    pub measured_azimuth_deg: f64,
}

/// A solved deviation fit.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviationFit {
    /// `[A, B, C, D, E]`, degrees: the value for `[magnetometer] deviation`.
    pub coefficients: [f64; 5],
    /// RMS of the residual deviation, degrees.
    pub residual_rms_deg: f64,
    /// Condition number of the column-equilibrated design.
    pub condition_number: f64,
    /// 1-sigma of `[A, B, C, D, E]`, degrees; `None` without redundancy (5 pairs).
    pub std_errors: Option<[f64; 5]>,
    /// Distinct measured headings (more than `HEADING_TOL_DEG` apart).
    pub headings: usize,
    pub pairs: usize,
    /// Pairs minus 5.
    pub dof: usize,
    /// Largest `|reference - measured|` of the input, degrees.
    pub max_abs_deviation_deg: f64,
    /// Residuals `delta - delta_fit(a)` per pair, degrees.
    pub residuals_deg: Vec<f64>,
}

/// The `[fit.magnetometer]` deviation part for the sensor file: plain numbers only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviationFitSummary {
    /// `"deviation"`.
    pub method: String,
    pub pairs: usize,
    pub headings: usize,
    pub residual_rms_deg: f64,
    pub condition_number: f64,
    pub max_abs_deviation_deg: f64,
    /// 1-sigma of `[A, B, C, D, E]`, degrees; absent without redundancy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coefficients_se_deg: Option<[f64; 5]>,
}

/// Why a swing cannot give the deviation curve.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviationError {
    #[error("pair {pair} (counting data rows from 1): {what} is not finite")]
    NotFinite { pair: usize, what: &'static str },
    #[error(
        "{distinct} distinct heading(s) among {given} pair(s) (measured azimuths within \
         {HEADING_TOL_DEG} deg count as one): at least 5 are needed for the five coefficients \
         A..E; add headings spread around the circle (e.g. every 45 deg)"
    )]
    TooFewHeadings { given: usize, distinct: usize },
    #[error(
        "the headings are bunched (they span only {span_deg:.1} deg; condition number \
         {condition_number:.3e}), so the five coefficients cannot be separated; spread the \
         headings around the whole circle"
    )]
    Bunched {
        span_deg: f64,
        condition_number: f64,
    },
    #[error("the fit overflowed (azimuths too large for the arithmetic): give them in degrees")]
    Overflow,
}

/// Measured azimuths closer than this (degrees, after wrapping) are one heading.
pub const HEADING_TOL_DEG: f64 = 0.5;

/// Fits `[A, B, C, D, E]` from (reference, measured) pairs: `delta = wrap_180(reference -
/// measured)` against the harmonics of the measured azimuth.
pub fn fit_deviation(pairs: &[DeviationPair]) -> Result<DeviationFit, DeviationError> {
    for (k, p) in pairs.iter().enumerate() {
        if !p.reference_azimuth_deg.is_finite() {
            return Err(DeviationError::NotFinite {
                pair: k + 1,
                what: "reference_azimuth_deg",
            });
        }
        if !p.measured_azimuth_deg.is_finite() {
            return Err(DeviationError::NotFinite {
                pair: k + 1,
                what: "measured_azimuth_deg",
            });
        }
    }
    let n = pairs.len();
    let headings = distinct_headings(pairs.iter().map(|p| p.measured_azimuth_deg));
    if headings.len() < 5 {
        return Err(DeviationError::TooFewHeadings {
            given: n,
            distinct: headings.len(),
        });
    }
    let deltas: Vec<f64> = pairs
        .iter()
        .map(|p| wrap_180(wrap_360(p.reference_azimuth_deg) - wrap_360(p.measured_azimuth_deg)))
        .collect();
    let mut a = DMatrix::<f64>::zeros(n, 5);
    for (k, p) in pairs.iter().enumerate() {
        for (j, h) in harmonics(p.measured_azimuth_deg).into_iter().enumerate() {
            a[(k, j)] = h;
        }
    }
    let y = DVector::from_vec(deltas.clone());
    let fit = lsq::solve(&a, &y).map_err(|e| match e {
        LsqError::Degenerate {
            condition_number, ..
        } => DeviationError::Bunched {
            span_deg: span_of(&headings),
            condition_number,
        },
        // Five distinct headings rule this out.
        LsqError::TooFewRows { .. } => DeviationError::TooFewHeadings {
            given: n,
            distinct: headings.len(),
        },
        LsqError::NotFinite => DeviationError::Overflow,
    })?;
    if !fit.params.iter().all(|v| v.is_finite()) || !fit.residual_rms.is_finite() {
        return Err(DeviationError::Overflow);
    }
    let mut coefficients = [0.0; 5];
    coefficients.copy_from_slice(fit.params.as_slice());
    let std_errors = fit.std_errors().map(|s| {
        let mut out = [0.0; 5];
        out.copy_from_slice(&s);
        out
    });
    Ok(DeviationFit {
        coefficients,
        residual_rms_deg: fit.residual_rms,
        condition_number: fit.condition_number,
        std_errors,
        headings: headings.len(),
        pairs: n,
        dof: fit.dof,
        max_abs_deviation_deg: deltas.iter().fold(0.0, |m, d| m.max(d.abs())),
        residuals_deg: fit.residuals.iter().copied().collect(),
    })
}

/// Distinct headings (wrapped, ascending): a new one starts more than `HEADING_TOL_DEG`
/// above the first of the current group; the last group joins the first across 360.
fn distinct_headings(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.map(wrap_360).collect();
    v.sort_by(f64::total_cmp);
    let mut out: Vec<f64> = Vec::new();
    for a in v {
        match out.last() {
            Some(&first) if a - first <= HEADING_TOL_DEG => {}
            _ => out.push(a),
        }
    }
    if out.len() > 1
        && let (Some(&first), Some(&last)) = (out.first(), out.last())
        && first + 360.0 - last <= HEADING_TOL_DEG
    {
        out.pop();
    }
    out
}

/// Angular span of sorted headings: 360 minus the largest gap.
fn span_of(sorted: &[f64]) -> f64 {
    let (Some(&first), Some(&last)) = (sorted.first(), sorted.last()) else {
        return 0.0;
    };
    let gap = sorted
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(first + 360.0 - last, f64::max);
    360.0 - gap
}

impl DeviationFit {
    /// A readable multi-line report for the technician.
    pub fn report(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "deviation fit: {} pairs at {} distinct headings; largest deviation in the input \
             {:.3} deg",
            self.pairs, self.headings, self.max_abs_deviation_deg
        );
        let names = [
            ("A", "constant (soft iron)"),
            ("B", "sin a, semicircular (hard iron)"),
            ("C", "cos a, semicircular (hard iron)"),
            ("D", "sin 2a, quadrantal (soft iron)"),
            ("E", "cos 2a, quadrantal (soft iron)"),
        ];
        for (k, (name, what)) in names.iter().enumerate() {
            let value = self.coefficients[k];
            let _ = match self.std_errors {
                Some(se) => writeln!(s, "  {name} = {value:.5} ± {:.5} deg: {what}", se[k]),
                None => writeln!(s, "  {name} = {value:.5} deg: {what}"),
            };
        }
        let _ = writeln!(
            s,
            "  residual RMS {:.5} deg; condition number {:.3}",
            self.residual_rms_deg, self.condition_number
        );
        if self.std_errors.is_none() {
            let _ = writeln!(
                s,
                "  no redundancy (5 pairs for 5 coefficients): standard errors are not available \
                 and the residuals say nothing; add headings"
            );
        } else if let Some((k, r)) = self
            .residuals_deg
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        {
            let _ = writeln!(
                s,
                "  largest residual: pair {} (counting from 1), {r:.5} deg",
                k + 1
            );
        }
        s
    }

    /// The flat table for the sensor file.
    pub fn summary(&self) -> DeviationFitSummary {
        DeviationFitSummary {
            method: "deviation".to_string(),
            pairs: self.pairs,
            headings: self.headings,
            residual_rms_deg: self.residual_rms_deg,
            condition_number: self.condition_number,
            max_abs_deviation_deg: self.max_abs_deviation_deg,
            coefficients_se_deg: self.std_errors,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::Orientation;
    use inclino_sdk::model::{angles, field_fixed, gravity_fixed};
    use proptest::prelude::*;

    /// A small deterministic generator (xorshift64* and Box-Muller).
    struct Rng(u64);
    impl Rng {
        fn next_f64(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next_f64()
        }
        fn gauss(&mut self) -> f64 {
            let u1 = self.next_f64().max(1e-300);
            let u2 = self.next_f64();
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    fn uneven(rng: &mut Rng, count: usize, offset: f64) -> Vec<f64> {
        let step = 360.0 / count as f64;
        (0..count)
            .map(|k| offset + step * (k as f64 + rng.uniform(-0.35, 0.35)))
            .collect()
    }

    fn angle_diff_deg(a: f64, b: f64) -> f64 {
        wrap_180(a - b).abs()
    }

    /// Mostly plausible numbers, sometimes anything (NaN, infinities, huge, subnormal).
    fn any_number() -> impl Strategy<Value = f64> {
        prop_oneof![4 => -400.0f64..400.0, 1 => proptest::num::f64::ANY]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Any input: an answer or an error, never a panic, and an answer holds only finite
        /// numbers.
        #[test]
        fn arbitrary_input_never_panics(raw in proptest::collection::vec((any_number(), any_number()), 0..16)) {
            let pairs: Vec<DeviationPair> = raw
                .iter()
                .map(|&(r, m)| DeviationPair { reference_azimuth_deg: r, measured_azimuth_deg: m })
                .collect();
            if let Ok(fit) = fit_deviation(&pairs) {
                prop_assert!(fit.coefficients.iter().all(|v| v.is_finite()));
                prop_assert!(fit.residual_rms_deg.is_finite());
                let _ = fit.report();
            }
            for &(_, m) in &raw {
                let _ = corrected_azimuth_deg(&[0.1, 0.2, 0.3, 0.4, 0.5], m);
            }
        }

        /// Any curve, sampled at unequal headings (and written in any turn of the circle):
        /// the coefficients back to 1e-9 deg, the corrected azimuth equal to the reference.
        #[test]
        fn coefficients_and_azimuths_are_recovered(
            seed in any::<u64>(),
            count in 5usize..25,
            turns in -2i32..3,
        ) {
            let mut rng = Rng(seed | 1);
            let c = [
                rng.uniform(-2.0, 2.0),
                rng.uniform(-10.0, 10.0),
                rng.uniform(-10.0, 10.0),
                rng.uniform(-3.0, 3.0),
                rng.uniform(-3.0, 3.0),
            ];
            let start = rng.uniform(0.0, 360.0);
            let measured = uneven(&mut rng, count, start);
            let pairs: Vec<DeviationPair> = measured
                .iter()
                .map(|&a| DeviationPair {
                    reference_azimuth_deg: wrap_360(a + deviation_deg(&c, a)),
                    measured_azimuth_deg: a + 360.0 * turns as f64,
                })
                .collect();
            let fit = fit_deviation(&pairs).unwrap();
            for k in 0..5 {
                prop_assert!((fit.coefficients[k] - c[k]).abs() < 1e-9, "{:?} vs {:?}", fit.coefficients, c);
            }
            prop_assert_eq!(fit.headings, count);
            for _ in 0..20 {
                let a = rng.uniform(-360.0, 720.0);
                let reference = a + deviation_deg(&c, a);
                let corrected = corrected_azimuth_deg(&fit.coefficients, a);
                prop_assert!((0.0..360.0).contains(&corrected));
                prop_assert!(angle_diff_deg(corrected, reference) < 1e-6);
            }
        }
    }

    /// Physics: a level magnetometer with a small hard iron `(h1, h2)` and soft iron
    /// `M` in the horizontal plane. To first order in `h / H` and `M`, the deviation of the
    /// measured heading is `B = h1 / H, C = h2 / H, A = (m21 - m12) / 2, D = (m11 - m22) / 2,
    /// E = (m12 + m21) / 2` (radians); the fit must find them to second order.
    #[test]
    fn hard_and_soft_iron_give_the_expected_coefficients() {
        let dip = 66.0_f64.to_radians();
        let t = field_fixed(50_000.0, dip);
        let horizontal = 50_000.0 * dip.cos();
        let (h1, h2) = (0.002 * horizontal, -0.0015 * horizontal);
        let (m11, m12, m21, m22) = (0.0012, 0.0007, -0.0004, -0.0009);
        let g = gravity_fixed(1.0);
        let mut rng = Rng(99);
        let pairs: Vec<DeviationPair> = uneven(&mut rng, 16, 3.0)
            .into_iter()
            .map(|heading| {
                // Level: zenith 0, heading = azimuth + sighting; split it anyhow.
                let o = Orientation::from_deg(heading - 30.0, 0.0, 30.0);
                let e = o.to_body(&t);
                let b = nalgebra::Vector3::new(
                    (1.0 + m11) * e[0] + m12 * e[1] + h1,
                    m21 * e[0] + (1.0 + m22) * e[1] + h2,
                    e[2],
                );
                let measured = angles(&o.to_body(&g), Some(&b))
                    .heading_rad
                    .unwrap()
                    .to_degrees();
                DeviationPair {
                    reference_azimuth_deg: wrap_360(heading),
                    measured_azimuth_deg: measured,
                }
            })
            .collect();
        let fit = fit_deviation(&pairs).unwrap();
        let expected = [
            (m21 - m12) / 2.0,
            h1 / horizontal,
            h2 / horizontal,
            (m11 - m22) / 2.0,
            (m12 + m21) / 2.0,
        ]
        .map(f64::to_degrees);
        for (k, (got, want)) in fit.coefficients.iter().zip(expected).enumerate() {
            // Second-order terms: about (2e-3)^2 rad.
            assert!(
                (got - want).abs() < 1e-5_f64.to_degrees(),
                "coefficient {k}: {got} vs {want}"
            );
        }
        assert!(fit.residual_rms_deg < 1e-5_f64.to_degrees());
    }

    #[test]
    fn too_few_headings_are_refused() {
        // Six pairs, but 10.2 is 10 again and 359.8 is 0 again: four headings.
        let pairs: Vec<DeviationPair> = [0.0, 10.0, 10.2, 100.0, 200.0, 359.8]
            .iter()
            .map(|&a| DeviationPair {
                reference_azimuth_deg: a + 1.0,
                measured_azimuth_deg: a,
            })
            .collect();
        let e = fit_deviation(&pairs).unwrap_err();
        assert_eq!(
            e,
            DeviationError::TooFewHeadings {
                given: 6,
                distinct: 4
            }
        );
        let m = e.to_string();
        assert!(
            m.contains("4 distinct heading(s) among 6 pair(s)") && m.contains("at least 5"),
            "{m}"
        );
        assert!(matches!(
            fit_deviation(&[]),
            Err(DeviationError::TooFewHeadings {
                given: 0,
                distinct: 0
            })
        ));
    }

    #[test]
    fn bunched_headings_are_refused() {
        let pairs: Vec<DeviationPair> = (0..6)
            .map(|k| DeviationPair {
                reference_azimuth_deg: k as f64 * 0.6 + 1.0,
                measured_azimuth_deg: k as f64 * 0.6,
            })
            .collect();
        let e = fit_deviation(&pairs).unwrap_err();
        assert!(matches!(e, DeviationError::Bunched { .. }), "{e}");
        assert!(e.to_string().contains("spread the headings"), "{e}");
    }

    #[test]
    fn non_finite_input_is_refused() {
        let mut pairs: Vec<DeviationPair> = (0..8)
            .map(|k| DeviationPair {
                reference_azimuth_deg: k as f64 * 45.0,
                measured_azimuth_deg: k as f64 * 45.0,
            })
            .collect();
        pairs[6].measured_azimuth_deg = f64::NAN;
        assert_eq!(
            fit_deviation(&pairs),
            Err(DeviationError::NotFinite {
                pair: 7,
                what: "measured_azimuth_deg"
            })
        );
    }

    #[test]
    fn deviation_wraps_across_north() {
        // Reference 1 deg, measured 359 deg: the deviation is +2 deg, not -358.
        let pairs: Vec<DeviationPair> = (0..8)
            .map(|k| {
                let a = wrap_360(k as f64 * 45.0 - 1.0);
                DeviationPair {
                    reference_azimuth_deg: wrap_360(a + 2.0),
                    measured_azimuth_deg: a,
                }
            })
            .collect();
        let fit = fit_deviation(&pairs).unwrap();
        assert!((fit.coefficients[0] - 2.0).abs() < 1e-12);
        assert!(fit.coefficients[1..].iter().all(|c| c.abs() < 1e-12));
        assert!((corrected_azimuth_deg(&fit.coefficients, 359.0) - 1.0).abs() < 1e-9);
    }

    /// With noise on the measured azimuths, the coefficient errors must match the reported
    /// standard errors.
    #[test]
    fn standard_errors_describe_the_noise() {
        let mut rng = Rng(0xabcd_ef01_2345_6789);
        let (mut sum_sq, mut count) = (0.0, 0usize);
        for _ in 0..80 {
            let c = [
                rng.uniform(-2.0, 2.0),
                rng.uniform(-10.0, 10.0),
                rng.uniform(-10.0, 10.0),
                rng.uniform(-3.0, 3.0),
                rng.uniform(-3.0, 3.0),
            ];
            let pairs: Vec<DeviationPair> = uneven(&mut rng, 36, 0.0)
                .into_iter()
                .map(|a| DeviationPair {
                    reference_azimuth_deg: wrap_360(a + deviation_deg(&c, a) + 0.05 * rng.gauss()),
                    measured_azimuth_deg: a,
                })
                .collect();
            let fit = fit_deviation(&pairs).unwrap();
            let se = fit.std_errors.unwrap();
            for k in 0..5 {
                let z = (fit.coefficients[k] - c[k]) / se[k];
                assert!(z.abs() < 5.0, "coefficient {k}: {z} sigma");
                sum_sq += z * z;
                count += 1;
            }
        }
        let mean = sum_sq / count as f64;
        assert!(
            (0.75..1.3).contains(&mean),
            "mean squared normalised error {mean}"
        );
    }

    #[test]
    fn report_and_summary() {
        let c = [0.5, 2.0, -1.0, 0.3, -0.2];
        let pairs: Vec<DeviationPair> = [0.0, 50.0, 95.0, 170.0, 230.0, 300.0]
            .iter()
            .map(|&a| DeviationPair {
                reference_azimuth_deg: wrap_360(a + deviation_deg(&c, a)),
                measured_azimuth_deg: a,
            })
            .collect();
        let fit = fit_deviation(&pairs).unwrap();
        let r = fit.report();
        assert!(
            r.contains("6 pairs at 6 distinct headings") && r.contains("hard iron"),
            "{r}"
        );
        let s = fit.summary();
        assert_eq!(
            (s.method.as_str(), s.pairs, s.headings),
            ("deviation", 6, 6)
        );
        assert!(s.coefficients_se_deg.is_some());
        let fit = fit_deviation(&pairs[..5]).unwrap();
        assert!(fit.summary().coefficients_se_deg.is_none());
        assert!(fit.report().contains("no redundancy"));
    }

    #[test]
    fn distinct_headings_wrap() {
        assert_eq!(
            distinct_headings([0.0, 360.0, 359.8, 0.3, -0.1].into_iter()).len(),
            1
        );
        assert_eq!(distinct_headings([0.0, 0.6, 1.2].into_iter()).len(), 3);
    }
}
