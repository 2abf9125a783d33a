//! The paper's analytic error bounds (Ryzhkov 2020, "Mathematical model of the inclinometer
//! taking into account the instrumental errors"), evaluated over a working range. They
//! are printed with gaps and misprints; each reading taken here is stated where it is
//! used, so a disagreement with the Monte Carlo can be traced to a formula, not to a guess.
//!
//! - Accelerometer misalignment: `|d theta| <= |eps32| + |eps31|` and
//!   `|d phi| <= |eps13| + |eps23| + (|eps21| + |eps12|) |ctg theta|` (the paper prints
//!   `... + (|eps21| + |eps12|) + |ctg theta*|`, which adds a pure number to angles; the
//!   cotangent is read as the factor of the bracket, the growth "as ctg theta" the text
//!   describes).
//! - Azimuth, misalignment: `|d alpha| <= 2 sqrt3 {[(3 + 2b) + (2 + b) b3*/sqrt(b1*^2 +
//!   b2*^2)] eps + (2 + b) mu}`. `b1*, b2*, b3*` are read as the gravity direction in the
//!   body, the paper's `b_jk` of the rotary-table section, so the ratio is `|ctg theta|`;
//!   eps is the accelerometer's and mu the magnetometer's misalignment.
//! - Gimbal frames: `|d alpha| = |d delta| b* + |d beta| (1 + b*)`. For a magnetometer whose
//!   frame sits at zenith `theta + d delta` and sighting `phi + d beta` while the angles are
//!   computed with `theta, phi`, the rotation model gives, to first order,
//!   `d alpha = tan I sin alpha d delta + (cos theta - tan I sin theta cos alpha) d beta`;
//!   bounding each factor gives exactly the paper's form with `b* = tan I`
//!   (`DipTerm::Tan`).
//! - Zero signals and transfer ratios: `D^2 alpha <= {[sum |U_i0/U_im| + sqrt(1 + b^2)
//!   (3 |d theta| + 2 |d phi|)]^2 + [|U_10/U_1m| + |U_20/U_2m| + 2 sqrt(1 + b^2) |d phi|]^2}
//!   / (1 - d^2 alpha / 12)`, with `d theta = arccos((U3 - U30)/U3m) - arccos(U3/U3m)` and
//!   `d phi` the change of the sighting angle from the zero signals of axes 1 and 2 and the
//!   ratio `U2m/U1m`. The printed `d phi` takes an arccos of `-ctg phi`, which is undefined
//!   for most phi; it is read as the change of the sighting angle `arcctg(-(U1/U2)(U2m/U1m))`
//!   the zero signals and a transfer-ratio mismatch cause. Both are evaluated at their worst
//!   over the working range; the implicit `d alpha` of the denominator is solved for.
//!   The paper gives no term for temperature: the drift over the range is added to the
//!   zero ratio (`r + c_0 dT_max`) and, since the elements may drift with opposite signs,
//!   twice to the mismatch (`k + 2 c_K dT_max`). Noise has no bound (Monte Carlo only).
//!
//! Every bound is in radians; a bound that the formulas make infinite (a cotangent at
//! zenith 0) is `f64::INFINITY`.

use crate::spec::{Angle, DipTerm, Grade, WorkingRange};

/// One angle's bound, split by the error that causes it (radians).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Terms {
    pub misalignment_rad: f64,
    pub gimbal_rad: f64,
    pub zero_and_gain_rad: f64,
}

impl Terms {
    pub fn total_rad(&self) -> f64 {
        self.misalignment_rad + self.gimbal_rad + self.zero_and_gain_rad
    }
}

/// The paper's bounds for a grade, a dip and a working range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperBounds {
    pub zenith: Terms,
    pub azimuth: Terms,
    pub sighting: Terms,
    /// The value used for the dip terms `b` and `b*`.
    pub b: f64,
    /// Largest `|ctg theta|` of the range.
    pub max_abs_cot: f64,
    /// Zero ratio and transfer-ratio mismatch including the temperature drift.
    pub zero_ratio: f64,
    pub gain_mismatch: f64,
    /// The paper's `d theta` and `d phi` (zero signals, transfer ratios), radians.
    pub delta_theta_rad: f64,
    pub delta_phi_rad: f64,
}

impl PaperBounds {
    pub fn angle(&self, a: Angle) -> &Terms {
        match a {
            Angle::Zenith => &self.zenith,
            Angle::Azimuth => &self.azimuth,
            Angle::Sighting => &self.sighting,
        }
    }
}

/// `a * b`, but 0 when `a` is 0 (an absent error times an infinite factor is no error).
fn times(a: f64, b: f64) -> f64 {
    if a == 0.0 { 0.0 } else { a * b }
}

/// `|d theta| <= |eps32| + |eps31|` with every eps at its limit.
pub fn zenith_misalignment(eps: f64) -> f64 {
    2.0 * eps
}

/// `|d phi| <= |eps13| + |eps23| + (|eps21| + |eps12|) |ctg theta|`.
pub fn sighting_misalignment(eps: f64, abs_cot: f64) -> f64 {
    2.0 * eps + times(2.0 * eps, abs_cot)
}

/// `2 sqrt3 {[(3 + 2b) + (2 + b) |ctg theta|] eps + (2 + b) mu}`.
pub fn azimuth_misalignment(eps: f64, mu: f64, b: f64, abs_cot: f64) -> f64 {
    let k = 2.0 * 3f64.sqrt();
    k * ((3.0 + 2.0 * b) * eps + times(eps, (2.0 + b) * abs_cot) + (2.0 + b) * mu)
}

/// `|d delta| b* + |d beta| (1 + b*)`.
pub fn gimbal(delta: f64, beta: f64, b_star: f64) -> f64 {
    delta * b_star + beta * (1.0 + b_star)
}

/// Points of the zenith range for the worst-case searches, both ends included.
fn zenith_grid(range: &WorkingRange, n: usize) -> impl Iterator<Item = f64> + '_ {
    let (lo, hi) = (range.zenith_min_rad, range.zenith_max_rad);
    (0..=n).map(move |k| lo + (hi - lo) * k as f64 / n as f64)
}

/// The paper's `d theta = arccos((U3 - U30)/U3m) - arccos(U3/U3m)` at its worst over the
/// range, for a zero ratio `r` of either sign.
pub fn delta_theta(r: f64, range: &WorkingRange) -> f64 {
    if r == 0.0 {
        return 0.0;
    }
    zenith_grid(range, 2000)
        .flat_map(|t| [-1.0, 1.0].map(|s| ((t.cos() - s * r).clamp(-1.0, 1.0).acos() - t).abs()))
        .fold(0.0, f64::max)
}

/// The change of the sighting angle `phi = atan2(g2, -g1)` from zero signals `+-r` on axes
/// 1 and 2 and transfer ratios that differ by `k`, at its worst over the range (the worst
/// zenith is the end of the range nearest the vertical; phi on a 0.1 deg grid).
pub fn delta_phi(r: f64, k: f64, range: &WorkingRange) -> f64 {
    if r == 0.0 && k == 0.0 {
        return 0.0;
    }
    let s = range.zenith_min_rad.sin().min(range.zenith_max_rad.sin());
    if r > 0.0 && s <= 0.0 {
        return f64::INFINITY;
    }
    let mut worst: f64 = 0.0;
    for step in 0..3600 {
        let phi = (step as f64 * 0.1).to_radians();
        let (sp, cp) = phi.sin_cos();
        for sk in [-1.0, 1.0] {
            for s1 in [-1.0, 1.0] {
                for s2 in [-1.0, 1.0] {
                    let g1 = -s * cp * (1.0 - sk * k / 2.0) + s1 * r;
                    let g2 = s * sp * (1.0 + sk * k / 2.0) + s2 * r;
                    let d = g2.atan2(-g1) - phi;
                    let d = (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                        - std::f64::consts::PI;
                    worst = worst.max(d.abs());
                }
            }
        }
    }
    worst
}

/// The paper's zero-signal and transfer-ratio bound of the azimuth, solved for the implicit
/// `d alpha` of its denominator: `x (1 - x / 12) = A` with `x = D^2 alpha`.
pub fn azimuth_zero_and_gain(r: f64, delta_theta: f64, delta_phi: f64, b: f64) -> f64 {
    let sec = (1.0 + b * b).sqrt();
    let first = 3.0 * r + sec * (3.0 * delta_theta + 2.0 * delta_phi);
    let second = 2.0 * r + 2.0 * sec * delta_phi;
    let a = first * first + second * second;
    // NaN (a bound that is not a number) counts as unbounded too.
    if a.is_nan() || a > 3.0 {
        return f64::INFINITY;
    }
    // x = 6 (1 - sqrt(1 - A/3)), written without the cancellation for small A.
    (2.0 * a / (1.0 + (1.0 - a / 3.0).sqrt())).sqrt()
}

/// Every bound of the paper for the grade at dip `dip_rad` over `range`.
pub fn paper_bounds(
    grade: &Grade,
    dip_rad: f64,
    range: &WorkingRange,
    dip_term: DipTerm,
) -> PaperBounds {
    let b = dip_term.value(dip_rad);
    let cot = range.max_abs_cot();
    let eps = grade.misalignment_rad;
    let dt = range.max_delta_t();
    let r = grade.zero_ratio + grade.temp_zero_per_k * dt;
    let k = grade.gain_mismatch + 2.0 * grade.temp_gain_per_k * dt;
    let d_theta = delta_theta(r, range);
    let d_phi = delta_phi(r, k, range);
    PaperBounds {
        zenith: Terms {
            misalignment_rad: zenith_misalignment(eps),
            gimbal_rad: 0.0,
            zero_and_gain_rad: d_theta,
        },
        azimuth: Terms {
            misalignment_rad: azimuth_misalignment(eps, eps, b, cot),
            gimbal_rad: gimbal(grade.gimbal_rad, grade.gimbal_rad, b),
            zero_and_gain_rad: azimuth_zero_and_gain(r, d_theta, d_phi, b),
        },
        sighting: Terms {
            misalignment_rad: sighting_misalignment(eps, cot),
            gimbal_rad: 0.0,
            zero_and_gain_rad: d_phi,
        },
        b,
        max_abs_cot: cot,
        zero_ratio: r,
        gain_mismatch: k,
        delta_theta_rad: d_theta,
        delta_phi_rad: d_phi,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::model::{self, Orientation};

    fn range(zmin: f64, zmax: f64) -> WorkingRange {
        WorkingRange {
            zenith_min_rad: zmin.to_radians(),
            zenith_max_rad: zmax.to_radians(),
            temp_min_c: 20.0,
            temp_max_c: 20.0,
            reference_c: 20.0,
        }
    }

    #[test]
    fn no_error_no_bound() {
        let p = paper_bounds(&Grade::default(), 1.0, &range(0.0, 180.0), DipTerm::Tan);
        for a in Angle::ALL {
            assert_eq!(p.angle(a).total_rad(), 0.0, "{}", a.name());
        }
    }

    #[test]
    fn gimbal_formula_with_tan_dip_is_the_first_order_bound_of_the_rotation_model() {
        // The first-order expression the module documents, against the rotation model.
        let dip = 66.2f64.to_radians();
        let d = 1e-5;
        for (az, ze, si) in [
            (30.0, 40.0, 10.0),
            (200.0, 100.0, 250.0),
            (95.0, 150.0, 77.0),
        ] {
            let o = Orientation::from_deg(az, ze, si);
            let t_of = |dd: f64, db: f64| {
                Orientation {
                    zenith_rad: o.zenith_rad + dd,
                    sighting_rad: o.sighting_rad + db,
                    ..o
                }
                .to_body(&model::field_fixed(1.0, dip))
            };
            let az_of = |t: &model::Vec3| model::azimuth_rad(t, o.zenith_rad, o.sighting_rad);
            let a = o.azimuth_rad;
            let (sa, ca) = a.sin_cos();
            let (st, ct) = o.zenith_rad.sin_cos();
            let got_delta = (az_of(&t_of(d, 0.0)) - a) / d;
            let got_beta = (az_of(&t_of(0.0, d)) - a) / d;
            assert!((got_delta - dip.tan() * sa).abs() < 1e-4, "{got_delta}");
            assert!(
                (got_beta - (ct - dip.tan() * st * ca)).abs() < 1e-4,
                "{got_beta}"
            );
            // Hence the paper's form with b* = tan I bounds it.
            assert!(got_delta.abs() <= dip.tan() + 1e-4);
            assert!(got_beta.abs() <= 1.0 + dip.tan() + 1e-4);
        }
        let g = gimbal(1.0, 1.0, dip.tan());
        assert!((g - (1.0 + 2.0 * dip.tan())).abs() < 1e-12);
    }

    #[test]
    fn misalignment_terms() {
        let eps = 1e-3;
        assert_eq!(zenith_misalignment(eps), 2e-3);
        // At zenith 90 deg only: cot = 0.
        let p = paper_bounds(
            &Grade {
                misalignment_rad: eps,
                ..Default::default()
            },
            66.2f64.to_radians(),
            &range(90.0, 90.0),
            DipTerm::Tan,
        );
        let b = 66.2f64.to_radians().tan();
        assert!(p.max_abs_cot < 1e-15);
        let want = 2.0 * 3f64.sqrt() * ((3.0 + 2.0 * b) * eps + (2.0 + b) * eps);
        assert!((p.azimuth.misalignment_rad - want).abs() < 1e-15);
        assert!((p.sighting.misalignment_rad - 2.0 * eps).abs() < 1e-15);
        // Down to zenith 0 the cotangent makes sighting and azimuth unbounded.
        let p = paper_bounds(
            &Grade {
                misalignment_rad: eps,
                ..Default::default()
            },
            1.0,
            &range(0.0, 90.0),
            DipTerm::Tan,
        );
        assert!(p.sighting.total_rad().is_infinite() && p.azimuth.total_rad().is_infinite());
        assert_eq!(p.zenith.total_rad(), 2.0 * eps);
    }

    #[test]
    fn zero_and_gain_terms_have_their_small_error_forms() {
        // d theta ~ r / sin theta at the worst end; d phi ~ k / 2 + r / sin theta.
        let r = 1e-5;
        let z = range(30.0, 90.0);
        let dt = delta_theta(r, &z);
        assert!(
            (dt - r / 30f64.to_radians().sin()).abs() < 1e-3 * dt,
            "{dt}"
        );
        let k = 4e-3;
        let dp = delta_phi(0.0, k, &z);
        assert!((dp - k / 2.0).abs() < 1e-3 * dp, "{dp}");
        let dp = delta_phi(r, 0.0, &z);
        assert!((dp - 2f64.sqrt() * r / 0.5).abs() < 2e-3 * dp, "{dp}");
        // The implicit denominator is solved: x (1 - x / 12) = A with x = d^2 alpha; it
        // matters only for large values.
        let a = azimuth_zero_and_gain(r, dt, 0.0, 2.0);
        let big_a = (3.0 * r + 5f64.sqrt() * 3.0 * dt).powi(2) + (2.0 * r).powi(2);
        let x = a * a;
        assert!((x * (1.0 - x / 12.0) - big_a).abs() < 1e-12 * big_a);
        assert!((a - big_a.sqrt()).abs() < 1e-6 * a);
        assert!(azimuth_zero_and_gain(1.0, 1.0, 1.0, 2.0).is_infinite());
    }

    #[test]
    fn temperature_widens_zero_and_mismatch() {
        let p = paper_bounds(
            &Grade {
                zero_ratio: 1e-4,
                gain_mismatch: 1e-3,
                temp_zero_per_k: 1e-6,
                temp_gain_per_k: 1e-5,
                ..Default::default()
            },
            1.0,
            &WorkingRange {
                temp_min_c: 0.0,
                temp_max_c: 60.0,
                ..range(10.0, 170.0)
            },
            DipTerm::Tan,
        );
        assert!((p.zero_ratio - (1e-4 + 40.0 * 1e-6)).abs() < 1e-15);
        assert!((p.gain_mismatch - (1e-3 + 2.0 * 40.0 * 1e-5)).abs() < 1e-15);
    }
}
