//! How far a turn about body axis 3 is from a circle, and the in-plane soft-iron
//! correction that makes it one (docs/soft-iron.md).
//!
//! With the base calibration, `v = S^-1 (m - o)`; turning about axis 3, `(v1, v2)` trace a
//! circle when the magnetometer's axes 1 and 2 have the gains the base says. A gain
//! mismatch between them, or in-plane soft iron of the carrier (a field induced by the
//! Earth field, turning with it), makes the trace an ellipse; a circle fitted to it leaves
//! a residual the noise does not explain, and the heading read from it errs by up to
//! `(a - b) / (a + b)` radians (semi-axes `a >= b`).
//!
//! The ellipse is fitted algebraically, `A x^2 + B x y + C y^2 + D x + E y = 1` on the
//! readings less their mean (linear least squares, five unknowns, exact without noise): its
//! centre `c` (the in-plane hard iron) and shape `N` (`q^T N q = 1` for `q = v - c` on the
//! ellipse). The correction is `W = r N^(1/2)` with `r = (a b)^(1/2)`: `|W q| = r` on the
//! ellipse, so the corrected horizontal field is a circle of the ellipse's mean radius, `W`
//! is symmetric (a stretch, no rotation: the heading's zero stays where the base put it).

use inclino_sdk::lsq;
use inclino_sdk::{Mat3, SensorCalibration, Vec3};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::hard_iron::TurnRow;

/// Axis ratio beyond which the ellipse matters (0.5 %: a heading error of 0.07 deg).
pub const SIGNIFICANT_RATIO: f64 = 1.005;
/// The circle must leave this many times the ellipse's residual for the ellipse to be
/// significant (else the difference is noise).
pub const SIGNIFICANT_RESIDUAL: f64 = 3.0;

/// The ellipse of a turn.
#[derive(Debug, Clone, PartialEq)]
pub struct TurnEllipse {
    /// Centre (h1, h2), nT.
    pub centre_nt: [f64; 2],
    /// Semi-axes, nT, longer first.
    pub semi_axes_nt: [f64; 2],
    /// Direction of the longer semi-axis from body axis 1 towards axis 2, degrees.
    pub major_axis_deg: f64,
    /// The longer semi-axis over the shorter.
    pub axis_ratio: f64,
    /// RMS of `|W (v - c)| - r`, nT: the noise with the ellipse removed.
    pub residual_rms_nt: f64,
    /// The in-plane correction `W` (rows for axes 1 and 2).
    pub soft_iron: [[f64; 2]; 2],
    /// The largest heading error the ellipse causes uncorrected, degrees.
    pub heading_error_deg: f64,
}

/// The `[fit.soft_iron]` table for the sensor file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TurnEllipseSummary {
    pub method: String,
    pub rows: usize,
    pub axis_ratio: f64,
    pub semi_axes_nt: [f64; 2],
    pub major_axis_deg: f64,
    pub ellipse_residual_rms_nt: f64,
    pub circle_residual_rms_nt: f64,
    pub heading_error_deg: f64,
    /// The scale `s` of the written `s W` and how it was found.
    pub scale: f64,
    pub scale_method: String,
}

impl TurnEllipse {
    /// Whether the ellipse is significant against a circle that left `circle_rms_nt`.
    pub fn significant(&self, circle_rms_nt: f64) -> bool {
        self.axis_ratio > SIGNIFICANT_RATIO
            && circle_rms_nt > SIGNIFICANT_RESIDUAL * self.residual_rms_nt
    }

    /// The report's lines; `circle_rms_nt` what the circle fit left.
    pub fn report(&self, circle_rms_nt: f64, applied: bool) -> String {
        let mut s = format!(
            "  turn shape: axis ratio {:.4} (semi-axes {:.1} and {:.1} nT, the longer at {:.1} deg \
             from axis 1); the circle leaves {:.3} nT RMS, the ellipse {:.3} nT RMS (the noise)\n",
            self.axis_ratio,
            self.semi_axes_nt[0],
            self.semi_axes_nt[1],
            self.major_axis_deg,
            circle_rms_nt,
            self.residual_rms_nt
        );
        if !applied && self.significant(circle_rms_nt) {
            s += &format!(
                "  warning: the turn is an ellipse, not a circle: in-plane soft iron of the carrier \
                 or a gain mismatch of {:.1} % between magnetometer axes 1 and 2; uncorrected it \
                 turns the field's direction across axis 3 by up to {:.2} deg (the azimuth's error \
                 can be larger on a tilted sensor). `calibrate hard-iron --soft-iron` fits and \
                 writes the correction (or recalibrate the magnetometer's gains)\n",
                100.0 * (self.axis_ratio - 1.0),
                self.heading_error_deg
            );
        }
        s
    }

    pub fn summary(
        &self,
        rows: usize,
        circle_rms_nt: f64,
        scale: f64,
        scale_method: ScaleMethod,
    ) -> TurnEllipseSummary {
        TurnEllipseSummary {
            method: "soft_iron".into(),
            rows,
            axis_ratio: self.axis_ratio,
            semi_axes_nt: self.semi_axes_nt,
            major_axis_deg: self.major_axis_deg,
            ellipse_residual_rms_nt: self.residual_rms_nt,
            circle_residual_rms_nt: circle_rms_nt,
            heading_error_deg: self.heading_error_deg,
            scale,
            scale_method: scale_method.name().into(),
        }
    }
}

/// How the corrected in-plane field's scale was set (the ellipse gives its shape only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScaleMethod {
    /// From the dip and the total field: `W` and the Earth field along axis 3 together.
    DipAndField { t3_nt: f64 },
    /// From the total field: the in-plane radius kept at the circle fit's.
    Field,
    /// No reference: `det W = 1`, the geometric mean of the axes' gains.
    None,
}

impl ScaleMethod {
    pub fn name(&self) -> &'static str {
        match self {
            ScaleMethod::DipAndField { .. } => "dip_and_field",
            ScaleMethod::Field => "field",
            ScaleMethod::None => "unit_determinant",
        }
    }
}

/// The scale `s` of the written correction `s W`, and how it was found.
///
/// With the dip `I` and the total field `F` (and the accelerometer in the turn file), each
/// reading must satisfy `s (g1 q1 + g2 q2) / |g| + g3 t3 / |g| = F sin I` (the dip) and
/// `s^2 |q|^2 + t3^2 = F^2` (the total field), `q = W (v - c)`: Gauss-Newton in `(s, t3)`,
/// which the total field alone determines on a level turn and the dip on a tilted one.
/// With `F` alone, `s` keeps the circle fit's radius `circle_radius_nt` (what the hard
/// iron's axis 3 was found from). Without a reference, `s = 1`.
pub fn scale(
    base: &SensorCalibration,
    rows: &[TurnRow],
    e: &TurnEllipse,
    field_nt: Option<f64>,
    dip_deg: Option<f64>,
    circle_radius_nt: f64,
) -> (f64, ScaleMethod) {
    let r = (e.semi_axes_nt[0] * e.semi_axes_nt[1]).sqrt();
    let Some(f) = field_nt else {
        return (1.0, ScaleMethod::None);
    };
    let from_field = (circle_radius_nt / r, ScaleMethod::Field);
    let (Some(dip), Some(acc), Some(mag)) = (
        dip_deg,
        base.accelerometer.as_ref(),
        base.magnetometer.as_ref(),
    ) else {
        return from_field;
    };
    let (Some(a_inv), Some(m_inv)) = (
        acc.sensitivity().try_inverse(),
        mag.sensitivity().try_inverse(),
    ) else {
        return from_field;
    };
    let w = Matrix2::new(
        e.soft_iron[0][0],
        e.soft_iron[0][1],
        e.soft_iron[1][0],
        e.soft_iron[1][1],
    );
    // Per reading: (g1 q1 + g2 q2) / |g|, g3 / |g|, |q|^2.
    let terms: Vec<(f64, f64, f64)> = rows
        .iter()
        .filter_map(|row| {
            let g = a_inv * (Vec3::from(row.accel?) - acc.offset_vector());
            let n = g.norm();
            if n.is_nan() || n <= 0.0 {
                return None;
            }
            let v = m_inv * (Vec3::from(row.m) - mag.offset_vector());
            let q = w * Vector2::new(v[0] - e.centre_nt[0], v[1] - e.centre_nt[1]);
            Some(((g[0] * q[0] + g[1] * q[1]) / n, g[2] / n, q.norm_squared()))
        })
        .collect();
    if terms.is_empty() {
        return from_field;
    }
    let sin_i = dip.to_radians().sin();
    let mean_g3 = terms.iter().map(|t| t.1).sum::<f64>() / terms.len() as f64;
    let (mut s, mut t3) = (1.0, f * sin_i / mean_g3);
    if !t3.is_finite() || t3.abs() >= f {
        t3 = 0.0;
    }
    for _ in 0..20 {
        // Normal equations of the two residuals per reading (both in nT).
        let (mut jtj, mut jtr) = (Matrix2::<f64>::zeros(), Vector2::<f64>::zeros());
        for &(gq, g3, q2) in &terms {
            let dip_res = s * gq + g3 * t3 - f * sin_i;
            let norm = (s * s * q2 + t3 * t3).sqrt();
            let field_res = norm - f;
            for (res, j) in [
                (dip_res, Vector2::new(gq, g3)),
                (field_res, Vector2::new(s * q2 / norm, t3 / norm)),
            ] {
                jtj += j * j.transpose();
                jtr += j * res;
            }
        }
        let Some(step) = jtj.try_inverse().map(|m| m * jtr) else {
            return from_field;
        };
        s -= step[0];
        t3 -= step[1];
        if step[0].abs() < 1e-12 && step[1].abs() < 1e-9 * f {
            break;
        }
    }
    if s.is_finite() && s > 0.5 && s < 2.0 && t3.is_finite() {
        (s, ScaleMethod::DipAndField { t3_nt: t3 })
    } else {
        from_field
    }
}

/// The mean of `v3 = (S^-1 (m - o))_3` over the turn (the base, no hard iron).
pub fn mean_axis3(base: &SensorCalibration, rows: &[TurnRow]) -> Option<f64> {
    let mag = base.magnetometer.as_ref()?;
    let inv: Mat3 = mag.sensitivity().try_inverse()?;
    let o = mag.offset_vector();
    if rows.is_empty() {
        return None;
    }
    Some(
        rows.iter()
            .map(|r| (inv * (Vec3::from(r.m) - o))[2])
            .sum::<f64>()
            / rows.len() as f64,
    )
}

/// The in-plane field of each reading, by the base calibration (no hard or soft iron).
pub fn in_plane(base: &SensorCalibration, rows: &[TurnRow]) -> Option<Vec<[f64; 2]>> {
    let mag = base.magnetometer.as_ref()?;
    let inv: Mat3 = mag.sensitivity().try_inverse()?;
    let o = mag.offset_vector();
    Some(
        rows.iter()
            .map(|r| {
                let v = inv * (Vec3::from(r.m) - o);
                [v[0], v[1]]
            })
            .collect(),
    )
}

/// The ellipse through in-plane readings; `None` when they do not determine one (fewer
/// than 6, on a line, or a conic that is not an ellipse).
pub fn fit_ellipse(p: &[[f64; 2]]) -> Option<TurnEllipse> {
    let n = p.len();
    if n < 6 {
        return None;
    }
    let mx = p.iter().map(|q| q[0]).sum::<f64>() / n as f64;
    let my = p.iter().map(|q| q[1]).sum::<f64>() / n as f64;
    // Scaled for conditioning: coordinates in units of their RMS distance from the mean.
    let scale = (p
        .iter()
        .map(|q| (q[0] - mx).powi(2) + (q[1] - my).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let mut a = DMatrix::<f64>::zeros(n, 5);
    let y = DVector::<f64>::from_element(n, 1.0);
    for (k, q) in p.iter().enumerate() {
        let (x, z) = ((q[0] - mx) / scale, (q[1] - my) / scale);
        a[(k, 0)] = x * x;
        a[(k, 1)] = x * z;
        a[(k, 2)] = z * z;
        a[(k, 3)] = x;
        a[(k, 4)] = z;
    }
    let fit = lsq::solve(&a, &y).ok()?;
    let c = &fit.params;
    let m = Matrix2::new(c[0], c[1] / 2.0, c[1] / 2.0, c[2]);
    let b = Vector2::new(c[3], c[4]);
    let centre = -0.5 * m.try_inverse()? * b;
    let g = 1.0 - (centre.dot(&(m * centre)) + b.dot(&centre));
    if g.is_nan() || g <= 0.0 {
        return None;
    }
    // Shape in nT: q^T N q = 1 for q in nT.
    let shape = m / (g * scale * scale);
    let eig = shape.symmetric_eigen();
    let (l0, l1) = (eig.eigenvalues[0], eig.eigenvalues[1]);
    if l0.is_nan() || l1.is_nan() || l0 <= 0.0 || l1 <= 0.0 {
        return None;
    }
    let (a0, a1) = (1.0 / l0.sqrt(), 1.0 / l1.sqrt());
    let (major, minor, major_k) = if a0 >= a1 { (a0, a1, 0) } else { (a1, a0, 1) };
    let r = (major * minor).sqrt();
    let sqrt_shape = eig.eigenvectors
        * Matrix2::new(l0.sqrt(), 0.0, 0.0, l1.sqrt())
        * eig.eigenvectors.transpose();
    let w = r * sqrt_shape;
    let centre_nt = [mx + centre[0] * scale, my + centre[1] * scale];
    let rss: f64 = p
        .iter()
        .map(|q| {
            let d = Vector2::new(q[0] - centre_nt[0], q[1] - centre_nt[1]);
            ((w * d).norm() - r).powi(2)
        })
        .sum();
    let v = eig.eigenvectors.column(major_k);
    let ratio = major / minor;
    let ellipse = TurnEllipse {
        centre_nt,
        semi_axes_nt: [major, minor],
        major_axis_deg: v[1].atan2(v[0]).to_degrees().rem_euclid(180.0),
        axis_ratio: ratio,
        residual_rms_nt: (rss / n as f64).sqrt(),
        soft_iron: [[w[(0, 0)], w[(0, 1)]], [w[(1, 0)], w[(1, 1)]]],
        heading_error_deg: ((major - minor) / (major + minor)).asin().to_degrees(),
    };
    let finite = ellipse.centre_nt.iter().all(|x| x.is_finite())
        && ellipse.soft_iron.iter().flatten().all(|x| x.is_finite())
        && ellipse.residual_rms_nt.is_finite();
    finite.then_some(ellipse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::TriadCalibration;
    use inclino_sdk::rng::Rng;

    /// A turn of a magnetometer whose axis 1 reads 12 % high (its base calibration says it
    /// does not), horizontal field 20 000 nT, hard iron (300, -200), 1 nT of noise, 72
    /// readings; the base is the identity.
    fn mismatched_turn(seed: u64) -> (Vec<TurnRow>, Vec<f64>) {
        let mut rng = Rng::new(seed);
        let (horizontal, down) = (20_000.0, 45_000.0);
        let h = [300.0, -200.0, 50.0];
        let mut rows = Vec::new();
        let mut heading = Vec::new();
        for k in 0..72 {
            let psi = (k as f64 * 5.0).to_radians();
            // The Earth field in the body as the turn carries it.
            let t = [horizontal * psi.cos(), -horizontal * psi.sin(), down];
            let m = [
                1.12 * (t[0] + h[0]) + rng.normal(),
                t[1] + h[1] + rng.normal(),
                t[2] + h[2] + rng.normal(),
            ];
            rows.push(TurnRow {
                m,
                turn_deg: None,
                accel: None,
            });
            heading.push(psi);
        }
        (rows, heading)
    }

    fn base() -> SensorCalibration {
        SensorCalibration {
            magnetometer: Some(TriadCalibration::default()),
            ..Default::default()
        }
    }

    /// The ellipse of the 12 % mismatch: axis ratio 1.12 along axis 1; its correction makes
    /// the horizontal magnitude flat to the noise, and the heading error falls from
    /// about 3.2 deg to the noise's (1 nT over 20 000: 0.003 deg a reading).
    #[test]
    fn a_gain_mismatch_is_an_ellipse_and_its_correction_a_circle() {
        let (rows, truth) = mismatched_turn(1);
        let p = in_plane(&base(), &rows).unwrap();
        let e = fit_ellipse(&p).unwrap();
        assert!((e.axis_ratio - 1.12).abs() < 1e-3, "{e:?}");
        assert!(e.major_axis_deg < 0.5 || e.major_axis_deg > 179.5, "{e:?}");
        assert!((e.centre_nt[0] - 1.12 * 300.0).abs() < 1.0, "{e:?}");
        assert!((e.centre_nt[1] + 200.0).abs() < 1.0, "{e:?}");
        let heading = |q: [f64; 2]| (-q[1]).atan2(q[0]);
        let err = |a: f64, b: f64| {
            (a - b + 3.0 * std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI
        };
        let w = Matrix2::new(
            e.soft_iron[0][0],
            e.soft_iron[0][1],
            e.soft_iron[1][0],
            e.soft_iron[1][1],
        );
        let (mut before, mut after): (f64, f64) = (0.0, 0.0);
        let mut magnitudes = Vec::new();
        let mut raw_magnitudes = Vec::new();
        for (q, psi) in p.iter().zip(&truth) {
            let d = Vector2::new(q[0] - e.centre_nt[0], q[1] - e.centre_nt[1]);
            let c = w * d;
            magnitudes.push(c.norm());
            raw_magnitudes.push(d.norm());
            before = before.max(err(heading([d[0], d[1]]), *psi).abs());
            after = after.max(err(heading([c[0], c[1]]), *psi).abs());
        }
        let sd_of = |xs: &[f64]| {
            let mean = xs.iter().sum::<f64>() / xs.len() as f64;
            (xs.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / xs.len() as f64).sqrt()
        };
        let (sd, sd_raw) = (sd_of(&magnitudes), sd_of(&raw_magnitudes));
        // The corrected magnitude scatters like the noise (1 nT; about 1.1 through the
        // 1.12 gain), the uncorrected one by 12 % / (2 sqrt 2) of the radius.
        println!(
            "12 % gain mismatch: horizontal magnitude sd {sd_raw:.1} nT uncorrected, {sd:.2} nT \
             corrected; heading error {:.3} deg uncorrected, {:.4} deg corrected; ellipse \
             residual {:.2} nT",
            before.to_degrees(),
            after.to_degrees(),
            e.residual_rms_nt
        );
        assert!(sd < 1.5, "{sd}");
        assert!(before.to_degrees() > 3.0, "{}", before.to_degrees());
        assert!(after.to_degrees() < 0.02, "{}", after.to_degrees());
        assert!(
            (e.heading_error_deg - before.to_degrees()).abs() < 0.2,
            "{e:?}"
        );
    }

    /// Round trip: points on a known ellipse (centre, semi-axes, a tilted major axis,
    /// unequal steps over 300 deg) give that ellipse back, and `W` is symmetric, of
    /// determinant 1, and maps every point to the circle of radius `sqrt(a b)`.
    #[test]
    fn a_known_ellipse_round_trips() {
        let (cx, cy, a, b, tilt) = (-420.0, 815.0, 23_400.0, 19_100.0, 33.0f64.to_radians());
        let p: Vec<[f64; 2]> = (0..40)
            .map(|k| {
                let t = (k as f64 * 7.5 + 0.05 * (k * k) as f64).to_radians();
                let (x, y) = (a * t.cos(), b * t.sin());
                [
                    cx + x * tilt.cos() - y * tilt.sin(),
                    cy + x * tilt.sin() + y * tilt.cos(),
                ]
            })
            .collect();
        let e = fit_ellipse(&p).unwrap();
        let close = |x: f64, y: f64, tol: f64| (x - y).abs() <= tol;
        assert!(
            close(e.centre_nt[0], cx, 1e-6) && close(e.centre_nt[1], cy, 1e-6),
            "{e:?}"
        );
        assert!(
            close(e.semi_axes_nt[0], a, 1e-6) && close(e.semi_axes_nt[1], b, 1e-6),
            "{e:?}"
        );
        assert!(close(e.major_axis_deg, 33.0, 1e-9), "{e:?}");
        assert!(close(e.axis_ratio, a / b, 1e-12), "{e:?}");
        assert!(e.residual_rms_nt < 1e-6, "{e:?}");
        let k = a / b;
        assert!(close(
            e.heading_error_deg,
            ((k - 1.0) / (k + 1.0)).asin().to_degrees(),
            1e-9
        ));
        let w = Matrix2::new(
            e.soft_iron[0][0],
            e.soft_iron[0][1],
            e.soft_iron[1][0],
            e.soft_iron[1][1],
        );
        assert!(close(w[(0, 1)], w[(1, 0)], 1e-12), "W is symmetric: {w}");
        assert!(
            close(w.determinant(), 1.0, 1e-12),
            "det W = {}",
            w.determinant()
        );
        let r = (a * b).sqrt();
        for q in &p {
            let c = w * Vector2::new(q[0] - cx, q[1] - cy);
            assert!(close(c.norm(), r, 1e-6), "{} vs {r}", c.norm());
        }
        // The correction along the major axis shrinks by sqrt(b / a), across it grows.
        let major = Vector2::new(tilt.cos(), tilt.sin());
        assert!(close((w * major).norm(), (b / a).sqrt(), 1e-12));
        assert!(
            close((w * major).normalize().dot(&major), 1.0, 1e-12),
            "no rotation"
        );
    }

    /// The scale from the dip and the total field: on a noise-free turn of a sensor whose
    /// axis 1 reads 12 % high, tilted (zenith 35 deg) and level (zenith 0), `s W` is the
    /// true correction `diag(1 / 1.12, 1)` and `t3` the Earth field along axis 3.
    #[test]
    fn the_scale_from_the_dip_and_field_recovers_the_true_gain() {
        use inclino_sdk::model::{self, Orientation};
        let (f, dip) = (50_000.0, 66.0f64);
        for zenith in [35.0, 0.0] {
            let h = [400.0, -250.0, 150.0];
            let mut rows = Vec::new();
            let mut t3 = 0.0;
            for k in 0..36 {
                let o = Orientation::from_deg(72.0, zenith, 10.0 * k as f64);
                let g = o.to_body(&model::gravity_fixed(1.0));
                let t = o.to_body(&model::field_fixed(f, dip.to_radians()));
                t3 = t[2];
                rows.push(TurnRow {
                    m: [1.12 * (t[0] + h[0]), t[1] + h[1], t[2] + h[2]],
                    turn_deg: None,
                    accel: Some([g[0], g[1], g[2]]),
                });
            }
            let cal = SensorCalibration {
                accelerometer: Some(TriadCalibration::default()),
                magnetometer: Some(TriadCalibration::default()),
                ..Default::default()
            };
            let p = in_plane(&cal, &rows).unwrap();
            let e = fit_ellipse(&p).unwrap();
            let (s, method) = scale(&cal, &rows, &e, Some(f), Some(dip), 0.0);
            let ScaleMethod::DipAndField { t3_nt } = method else {
                panic!("zenith {zenith}: {method:?}");
            };
            let w = e.soft_iron.map(|r| r.map(|x| s * x));
            let want = [[1.0 / 1.12, 0.0], [0.0, 1.0]];
            for i in 0..2 {
                for j in 0..2 {
                    assert!(
                        (w[i][j] - want[i][j]).abs() < 1e-9,
                        "zenith {zenith}: {w:?}"
                    );
                }
            }
            assert!(
                (t3_nt - t3).abs() < 1e-5,
                "zenith {zenith}: {t3_nt} vs {t3}"
            );
            assert!((mean_axis3(&cal, &rows).unwrap() - t3_nt - h[2]).abs() < 1e-5);
            // Without the dip, the circle's radius is kept; without F, det W = 1.
            assert_eq!(
                scale(&cal, &rows, &e, Some(f), None, 123.0),
                (
                    123.0 / (e.semi_axes_nt[0] * e.semi_axes_nt[1]).sqrt(),
                    ScaleMethod::Field
                )
            );
            assert_eq!(
                scale(&cal, &rows, &e, None, Some(dip), 123.0),
                (1.0, ScaleMethod::None)
            );
        }
    }

    /// A circle (no mismatch) is an ellipse of ratio 1 within the noise and is not
    /// significant; readings on a line or too few give none.
    #[test]
    fn a_circle_is_not_significant_and_a_line_is_no_ellipse() {
        let mut rng = Rng::new(2);
        let p: Vec<[f64; 2]> = (0..72)
            .map(|k| {
                let psi = (k as f64 * 5.0).to_radians();
                [
                    100.0 + 20_000.0 * psi.cos() + rng.normal(),
                    -50.0 + 20_000.0 * psi.sin() + rng.normal(),
                ]
            })
            .collect();
        let e = fit_ellipse(&p).unwrap();
        assert!(e.axis_ratio < 1.0005, "{e:?}");
        assert!(!e.significant(1.0), "{e:?}");
        let line: Vec<[f64; 2]> = (0..10).map(|k| [k as f64, 2.0 * k as f64]).collect();
        assert!(fit_ellipse(&line).is_none());
        assert!(fit_ellipse(&p[..5]).is_none());
    }
}
