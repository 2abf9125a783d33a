//! Thermal-run fit of one triad (docs/math.md "Temperature"): second-order offset and scale drift
//! of each sensing axis on its own, so that axes drifting with opposite signs are each
//! compensated (the paper's point).
//!
//! Model, per axis i, with `dT = T - T_ref` and `p_i = (S (v + h))_i` from the base
//! (rotary-table) calibration:
//! `u_i = o_i + o1 dT + o2 dT^2 + (1 + s1 dT + s2 dT^2) p_i`, so the drift
//! `u_i - o_i - p_i = o1 dT + o2 dT^2 + s1 dT p_i + s2 dT^2 p_i` is linear in the four
//! coefficients and is solved by SVD (`lsq::solve`). The base's own temperature terms, if
//! any, are ignored: this fit replaces them.
//!
//! Offset drift and scale drift can only be told apart when `p_i` changes between rows (two
//! or more orientations as this axis sees them). When it does not, only `o1, o2` are fitted,
//! they carry the total drift at that orientation, and the report says so.

use std::fmt::Write as _;

use inclino_sdk::lsq::{self, LsqError, fmt_sig};
use inclino_sdk::{
    CalibrationError, Orientation, TemperatureCoefficients, TriadCalibration, TriadKind, Vec3,
};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// One reading of a thermal run: the table position, the raw signals and the temperature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThermalRow {
    pub sighting_deg: f64,
    pub zenith_deg: f64,
    /// Table azimuth; irrelevant for the accelerometer.
    pub azimuth_deg: f64,
    /// Raw signals of axes 1..3.
    pub u: [f64; 3],
    /// Sensor temperature, Celsius.
    pub temp_c: f64,
}

/// Fit statistics of one sensing axis; parameters `[o1, o2, s1, s2]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalAxisStats {
    /// The field on this axis did not change between rows: only the offset terms were fitted
    /// and they carry the total drift.
    pub offset_only: bool,
    /// Spread (max - min) of `p_i` over the rows as a fraction of the axis' full range
    /// `|S_i| |v + h|`.
    pub field_spread: f64,
    /// RMS of the residuals, raw units.
    pub residual_rms: f64,
    /// Condition number of the column-equilibrated design.
    pub condition_number: f64,
    /// Rows minus fitted coefficients.
    pub dof: usize,
    /// 1-sigma of `[o1, o2, s1, s2]` (0 for terms not fitted); `None` without redundancy.
    pub std_errors: Option<[f64; 4]>,
}

/// A solved thermal fit.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalFit {
    pub kind: TriadKind,
    /// The fitted coefficients, ready for `[<kind>.temperature]`.
    pub coefficients: TemperatureCoefficients,
    /// True when at least one axis was fitted offset-only (see `axes[i].offset_only`).
    pub offset_only: bool,
    pub axes: [ThermalAxisStats; 3],
    /// Distinct temperatures (readings more than `TEMPERATURE_TOL_C` apart).
    pub temperatures: usize,
    /// Distinct orientations, counted as distinct field vectors in the body.
    pub orientations: usize,
    pub rows: usize,
    pub temp_min_c: f64,
    pub temp_max_c: f64,
}

/// The `[fit.<kind>]` table (thermal part) for the sensor file: plain numbers only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThermalFitSummary {
    /// `"thermal"`.
    pub method: String,
    pub rows: usize,
    pub temperatures: usize,
    pub orientations: usize,
    pub reference_c: f64,
    pub temp_min_c: f64,
    pub temp_max_c: f64,
    /// Per axis: the total drift was attributed to the offset.
    pub offset_only: [bool; 3],
    pub residual_rms: [f64; 3],
    pub condition_number: [f64; 3],
    /// 1-sigma of `offset` per axis `[o1, o2]`; absent when an axis has no redundancy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_se: Option<[[f64; 2]; 3]>,
    /// 1-sigma of `scale` per axis `[s1, s2]` (0 where not fitted); absent when an axis has no
    /// redundancy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_se: Option<[[f64; 2]; 3]>,
}

/// Why a thermal run cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ThermalError {
    #[error(
        "the thermal run has {given} row(s): at least 3 are needed, at three or more \
         temperatures"
    )]
    TooFewRows { given: usize },
    #[error("row {row} (counting data rows from 1): {what} is not finite")]
    NotFinite { row: usize, what: &'static str },
    #[error("the reference temperature is not finite")]
    BadReferenceTemperature,
    #[error(
        "the reference vector is zero or not finite: give the field magnitude (and dip) of the run"
    )]
    BadReference,
    #[error("the base calibration of the {kind} cannot be used: {source}")]
    Base {
        kind: &'static str,
        source: CalibrationError,
    },
    #[error(
        "the thermal run has {count} distinct temperature(s) ({list} C; readings within \
         {TEMPERATURE_TOL_C} C count as one): at least 3 are needed for a second-order fit; \
         add readings at further temperatures across the working range"
    )]
    TooFewTemperatures { count: usize, list: String },
    #[error(
        "axis {axis}: the run cannot separate the offset drift from the scale drift \
         ({detail}); read the sensor at two or more orientations at each of three or more \
         temperatures"
    )]
    Degenerate { axis: usize, detail: String },
    #[error(
        "the fit overflowed (the readings or temperatures are too large for the arithmetic): \
         check the units and the columns of the input"
    )]
    Overflow,
}

/// Temperatures closer than this (Celsius) to the first of a group count as one.
pub const TEMPERATURE_TOL_C: f64 = 0.5;
/// An axis whose field spread (fraction of its range) is below this is fitted offset-only.
pub const MIN_FIELD_SPREAD: f64 = 1e-3;

/// Fits second-order temperature coefficients of one triad from a thermal run.
///
/// `base` is the triad's calibration at `reference_c` (offset, matrix and, for the
/// magnetometer, hard iron); `reference_fixed` the reference vector of the run in the fixed
/// frame (as for the rotary fit).
pub fn fit_thermal(
    kind: TriadKind,
    base: &TriadCalibration,
    rows: &[ThermalRow],
    reference_fixed: Vec3,
    reference_c: f64,
) -> Result<ThermalFit, ThermalError> {
    let (magnitude, temps) = checked_run(kind, base, rows, &reference_fixed, reference_c)?;
    let n = rows.len();

    let s = base.sensitivity();
    let o = base.offset_vector();
    let h = Vec3::from(base.hard_iron.unwrap_or([0.0; 3]));
    let fields: Vec<Vec3> = rows
        .iter()
        .map(|r| {
            Orientation::from_deg(r.azimuth_deg, r.zenith_deg, r.sighting_deg)
                .to_body(&reference_fixed)
                + h
        })
        .collect();
    let p: Vec<Vec3> = fields.iter().map(|v| s * v).collect();
    let largest_field = fields.iter().map(|v| v.norm()).fold(0.0, f64::max);
    let dts: Vec<f64> = rows.iter().map(|r| r.temp_c - reference_c).collect();

    let fit = |i: usize| {
        let range = s.row(i).norm() * largest_field;
        fit_axis(i, rows, &p, &dts, o[i], range)
    };
    let fits = [fit(0)?, fit(1)?, fit(2)?];
    let mut coefficients = TemperatureCoefficients {
        reference_c,
        offset: [[0.0; 2]; 3],
        scale: [[0.0; 2]; 3],
    };
    for (i, (params, _)) in fits.iter().enumerate() {
        coefficients.offset[i] = [params[0], params[1]];
        coefficients.scale[i] = [params[2], params[3]];
    }
    let axes = fits.map(|(_, stats)| stats);
    let (temp_min_c, temp_max_c) = rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
            (lo.min(r.temp_c), hi.max(r.temp_c))
        });
    Ok(ThermalFit {
        kind,
        coefficients,
        offset_only: axes.iter().any(|a| a.offset_only),
        axes,
        temperatures: temps.len(),
        orientations: distinct_vectors(&fields, 1e-6 * magnitude),
        rows: n,
        temp_min_c,
        temp_max_c,
    })
}

/// The checks before any arithmetic: the base calibration, the reference temperature and
/// vector, every cell of every row, at least 3 rows at 3 distinct temperatures. Returns
/// `|reference_fixed|` and the distinct temperatures.
fn checked_run(
    kind: TriadKind,
    base: &TriadCalibration,
    rows: &[ThermalRow],
    reference_fixed: &Vec3,
    reference_c: f64,
) -> Result<(f64, Vec<f64>), ThermalError> {
    base.validate(kind == TriadKind::Magnetometer)
        .map_err(|source| ThermalError::Base {
            kind: kind.name(),
            source,
        })?;
    if !reference_c.is_finite() {
        return Err(ThermalError::BadReferenceTemperature);
    }
    let magnitude = reference_fixed.norm();
    if !(magnitude.is_finite() && magnitude > 0.0) {
        return Err(ThermalError::BadReference);
    }
    for (k, r) in rows.iter().enumerate() {
        let checks = [
            (r.sighting_deg, "sighting_deg"),
            (r.zenith_deg, "zenith_deg"),
            (r.azimuth_deg, "azimuth_deg"),
            (r.u[0], "u1"),
            (r.u[1], "u2"),
            (r.u[2], "u3"),
            (r.temp_c, "temp_c"),
        ];
        if let Some((_, what)) = checks.iter().find(|(v, _)| !v.is_finite()) {
            return Err(ThermalError::NotFinite { row: k + 1, what });
        }
    }
    let n = rows.len();
    if n < 3 {
        return Err(ThermalError::TooFewRows { given: n });
    }
    let temps = distinct_temperatures(rows.iter().map(|r| r.temp_c));
    if temps.len() < 3 {
        return Err(ThermalError::TooFewTemperatures {
            count: temps.len(),
            list: temps
                .iter()
                .map(|t| format!("{t:.2}"))
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    Ok((magnitude, temps))
}

/// The drift of sensing axis `i` on its own: `[o1, o2, s1, s2]` by least squares (offset
/// terms only when the axis' field `p_i` spreads less than [`MIN_FIELD_SPREAD`] of its
/// `range`), with the axis' statistics.
fn fit_axis(
    i: usize,
    rows: &[ThermalRow],
    p: &[Vec3],
    dts: &[f64],
    offset: f64,
    range: f64,
) -> Result<([f64; 4], ThermalAxisStats), ThermalError> {
    let n = rows.len();
    let (lo, hi) = p
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v[i]), hi.max(v[i]))
        });
    let field_spread = if range > 0.0 { (hi - lo) / range } else { 0.0 };
    let offset_only = field_spread.is_nan() || field_spread < MIN_FIELD_SPREAD;
    let cols = if offset_only { 2 } else { 4 };
    let mut a = DMatrix::<f64>::zeros(n, cols);
    for k in 0..n {
        let dt = dts[k];
        a[(k, 0)] = dt;
        a[(k, 1)] = dt * dt;
        if !offset_only {
            a[(k, 2)] = dt * p[k][i];
            a[(k, 3)] = dt * dt * p[k][i];
        }
    }
    let y = DVector::from_iterator(n, rows.iter().zip(p).map(|(r, pk)| r.u[i] - offset - pk[i]));
    let fit = lsq::solve(&a, &y).map_err(|e| match e {
        LsqError::TooFewRows { rows, params } => ThermalError::Degenerate {
            axis: i + 1,
            detail: format!("{rows} readings for {params} coefficients"),
        },
        LsqError::Degenerate {
            condition_number, ..
        } => ThermalError::Degenerate {
            axis: i + 1,
            detail: format!("condition number {condition_number:.3e}"),
        },
        LsqError::NotFinite => ThermalError::Overflow,
    })?;
    if !fit.is_finite() {
        return Err(ThermalError::Overflow);
    }
    let mut params = [0.0; 4];
    params[..cols].copy_from_slice(fit.params.as_slice());
    let std_errors = fit.std_errors().map(|se| {
        let mut out = [0.0; 4];
        out[..cols].copy_from_slice(&se);
        out
    });
    Ok((
        params,
        ThermalAxisStats {
            offset_only,
            field_spread,
            residual_rms: fit.residual_rms,
            condition_number: fit.condition_number,
            dof: fit.dof,
            std_errors,
        },
    ))
}

/// Groups of temperatures: sorted, a new group starts more than `TEMPERATURE_TOL_C` above
/// the first of the current group (so a slow ramp counts as many temperatures). Returns the
/// first of each group.
fn distinct_temperatures(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    let mut out: Vec<f64> = Vec::new();
    for t in v {
        match out.last() {
            Some(&first) if t - first <= TEMPERATURE_TOL_C => {}
            _ => out.push(t),
        }
    }
    out
}

/// Number of distinct vectors (farther apart than `tol`).
fn distinct_vectors(vs: &[Vec3], tol: f64) -> usize {
    let mut seen: Vec<Vec3> = Vec::new();
    for v in vs {
        if !seen.iter().any(|s| (s - v).norm() <= tol) {
            seen.push(*v);
        }
    }
    seen.len()
}

impl ThermalFit {
    /// `base` with these temperature coefficients.
    pub fn apply_to(&self, base: &TriadCalibration) -> TriadCalibration {
        TriadCalibration {
            temperature: Some(self.coefficients.clone()),
            ..base.clone()
        }
    }

    /// A readable multi-line report for the technician.
    pub fn report(&self) -> String {
        let mut s = String::new();
        let c = &self.coefficients;
        let _ = writeln!(
            s,
            "thermal fit of the {}: {} rows at {} distinct temperatures ({:.2} .. {:.2} C) and \
             {} distinct orientation(s); reference temperature {} C",
            self.kind.name(),
            self.rows,
            self.temperatures,
            self.temp_min_c,
            self.temp_max_c,
            self.orientations,
            c.reference_c,
        );
        let pm = |v: f64, se: Option<f64>| match se {
            Some(e) => format!("{} ± {}", fmt_sig(v), format_args!("{e:.2e}")),
            None => fmt_sig(v),
        };
        for (i, a) in self.axes.iter().enumerate() {
            let se = a.std_errors;
            let [o1, o2] = c.offset[i];
            let [s1, s2] = c.scale[i];
            let _ = write!(
                s,
                "  axis {}: offset drift o1 = {} raw/K, o2 = {} raw/K^2",
                i + 1,
                pm(o1, se.map(|e| e[0])),
                pm(o2, se.map(|e| e[1])),
            );
            if !a.offset_only {
                let _ = write!(
                    s,
                    "; scale drift s1 = {} ppm/K, s2 = {} ppm/K^2",
                    pm(s1 * 1e6, se.map(|e| e[2] * 1e6)),
                    pm(s2 * 1e6, se.map(|e| e[3] * 1e6)),
                );
            }
            let _ = writeln!(
                s,
                "; residual RMS {} raw; condition number {:.3}",
                fmt_sig(a.residual_rms),
                a.condition_number
            );
            if a.offset_only {
                let _ = writeln!(
                    s,
                    "    axis {} saw one orientation only (its field changed by {:.3} % of its \
                     range between rows): the total drift was attributed to the offset and the \
                     scale drift set to 0, which is right only at that orientation; to separate \
                     them, repeat the run at a second orientation that changes this axis' \
                     reading (e.g. turned over by 180 deg)",
                    i + 1,
                    a.field_spread * 100.0
                );
            }
            if se.is_none() {
                let _ = writeln!(
                    s,
                    "    no redundancy on axis {}: standard errors are not available",
                    i + 1
                );
            }
        }
        s
    }

    /// The flat `[fit.<kind>]` table for the sensor file.
    pub fn summary(&self) -> ThermalFitSummary {
        let se: Option<Vec<[f64; 4]>> = self.axes.iter().map(|a| a.std_errors).collect();
        ThermalFitSummary {
            method: "thermal".to_string(),
            rows: self.rows,
            temperatures: self.temperatures,
            orientations: self.orientations,
            reference_c: self.coefficients.reference_c,
            temp_min_c: self.temp_min_c,
            temp_max_c: self.temp_max_c,
            offset_only: [
                self.axes[0].offset_only,
                self.axes[1].offset_only,
                self.axes[2].offset_only,
            ],
            residual_rms: [
                self.axes[0].residual_rms,
                self.axes[1].residual_rms,
                self.axes[2].residual_rms,
            ],
            condition_number: [
                self.axes[0].condition_number,
                self.axes[1].condition_number,
                self.axes[2].condition_number,
            ],
            offset_se: se
                .as_ref()
                .map(|s| [[s[0][0], s[0][1]], [s[1][0], s[1][1]], [s[2][0], s[2][1]]]),
            scale_se: se
                .as_ref()
                .map(|s| [[s[0][2], s[0][3]], [s[1][2], s[1][3]], [s[2][2], s[2][3]]]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::model::{angles, field_fixed, gravity_fixed, wrap_two_pi};
    use proptest::prelude::*;

    const F: f64 = 50_000.0;
    const DIP_DEG: f64 = 66.0;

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
        fn sign(&mut self) -> f64 {
            if self.next_f64() < 0.5 { -1.0 } else { 1.0 }
        }
        fn gauss(&mut self) -> f64 {
            let u1 = self.next_f64().max(1e-300);
            let u2 = self.next_f64();
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    /// A base calibration across the promised space (gains 1 +- 5 %, offsets up to 5 % of the
    /// amplitude, misalignments up to 2 deg; hard iron up to 20 % of the field if asked).
    fn random_base(rng: &mut Rng, amp: f64, magnitude: f64, hard_iron: bool) -> TriadCalibration {
        let mut m = [[0.0; 3]; 3];
        let mut offset = [0.0; 3];
        for i in 0..3 {
            let k = amp * rng.uniform(0.95, 1.05);
            for (j, mij) in m[i].iter_mut().enumerate() {
                *mij = if i == j {
                    k
                } else {
                    k * rng.uniform(-2.0, 2.0).to_radians().sin()
                };
            }
            offset[i] = rng.uniform(-0.05, 0.05) * amp * magnitude;
        }
        let hard_iron = hard_iron.then(|| {
            let d = Vec3::new(rng.gauss(), rng.gauss(), rng.gauss()).normalize();
            let h = d * rng.uniform(0.0, 0.2) * magnitude;
            [h[0], h[1], h[2]]
        });
        TriadCalibration {
            offset,
            matrix: m,
            hard_iron,
            ..Default::default()
        }
    }

    /// Drift coefficients of either sign per axis: offset drift up to 1e-3 of the amplitude
    /// per K, scale drift up to 300 ppm/K, quadratic terms to match over +-40 K.
    fn random_coefficients(
        rng: &mut Rng,
        amplitude: f64,
        reference_c: f64,
    ) -> TemperatureCoefficients {
        let mut c = TemperatureCoefficients {
            reference_c,
            offset: [[0.0; 2]; 3],
            scale: [[0.0; 2]; 3],
        };
        for i in 0..3 {
            c.offset[i] = [
                rng.sign() * rng.uniform(0.0, 1e-3) * amplitude,
                rng.sign() * rng.uniform(0.0, 1e-5) * amplitude,
            ];
            c.scale[i] = [
                rng.sign() * rng.uniform(0.0, 3e-4),
                rng.sign() * rng.uniform(0.0, 5e-6),
            ];
        }
        c
    }

    fn run(
        truth: &TriadCalibration,
        reference: &Vec3,
        temps: &[f64],
        orientations: &[(f64, f64, f64)],
    ) -> Vec<ThermalRow> {
        let mut rows = Vec::new();
        for &t in temps {
            for &(az, z, s) in orientations {
                let v = Orientation::from_deg(az, z, s).to_body(reference);
                let u = truth.forward_at(&v, t);
                rows.push(ThermalRow {
                    sighting_deg: s,
                    zenith_deg: z,
                    azimuth_deg: az,
                    u: [u[0], u[1], u[2]],
                    temp_c: t,
                });
            }
        }
        rows
    }

    /// Inverse of the forward model with temperature: the ideal field from raw signals.
    fn correct(cal: &TriadCalibration, u: &Vec3, temp_c: f64) -> Vec3 {
        let t = cal.temperature.as_ref().expect("temperature terms");
        let dt = temp_c - t.reference_c;
        let mut p = Vec3::zeros();
        for i in 0..3 {
            let [o1, o2] = t.offset[i];
            let [s1, s2] = t.scale[i];
            p[i] = (u[i] - cal.offset[i] - o1 * dt - o2 * dt * dt) / (1.0 + s1 * dt + s2 * dt * dt);
        }
        let h = Vec3::from(cal.hard_iron.unwrap_or([0.0; 3]));
        cal.sensitivity().lu().solve(&p).expect("invertible") - h
    }

    fn angle_diff_deg(a: f64, b: f64) -> f64 {
        let d = wrap_two_pi(a - b).to_degrees();
        d.min(360.0 - d)
    }

    /// Unequal temperatures spanning about [-20, 60] C.
    fn uneven_temps(rng: &mut Rng, count: usize) -> Vec<f64> {
        let step = 80.0 / count as f64;
        (0..count)
            .map(|k| -20.0 + step * (k as f64 + 0.5 + rng.uniform(-0.4, 0.4)))
            .collect()
    }

    fn assert_coefficients(
        fit: &TemperatureCoefficients,
        truth: &TemperatureCoefficients,
        amplitude: f64,
    ) {
        // Compared by the drift they give over 40 K, against 1e-9 of the amplitude (offset)
        // or 1e-9 relative (scale).
        let d = 40.0;
        for i in 0..3 {
            let e_o1 = (fit.offset[i][0] - truth.offset[i][0]).abs() * d;
            let e_o2 = (fit.offset[i][1] - truth.offset[i][1]).abs() * d * d;
            let e_s1 = (fit.scale[i][0] - truth.scale[i][0]).abs() * d;
            let e_s2 = (fit.scale[i][1] - truth.scale[i][1]).abs() * d * d;
            assert!(
                e_o1 <= 1e-9 * amplitude && e_o2 <= 1e-9 * amplitude,
                "axis {} offset {:?} vs {:?}",
                i + 1,
                fit.offset[i],
                truth.offset[i]
            );
            assert!(
                e_s1 <= 1e-9 && e_s2 <= 1e-9,
                "axis {} scale {:?} vs {:?}",
                i + 1,
                fit.scale[i],
                truth.scale[i]
            );
        }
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
        fn arbitrary_input_never_panics(
            raw in proptest::collection::vec((any_number(), any_number(), any_number(), any_number(), any_number(), any_number(), any_number()), 0..12),
            reference_c in any_number(),
        ) {
            let rows: Vec<ThermalRow> = raw
                .iter()
                .map(|&(s, z, a, u1, u2, u3, t)| ThermalRow { sighting_deg: s, zenith_deg: z, azimuth_deg: a, u: [u1, u2, u3], temp_c: t })
                .collect();
            let base = TriadCalibration { hard_iron: Some([100.0, 0.0, -50.0]), ..Default::default() };
            let t = field_fixed(F, DIP_DEG.to_radians());
            if let Ok(fit) = fit_thermal(TriadKind::Magnetometer, &base, &rows, t, reference_c) {
                let c = &fit.coefficients;
                prop_assert!(c.offset.iter().chain(&c.scale).flatten().all(|v| v.is_finite()));
                prop_assert!(fit.axes.iter().all(|a| a.residual_rms.is_finite() && a.condition_number.is_finite()));
                let _ = fit.report();
            }
        }

        /// Accelerometer: random base and drift of both signs, 3..6 unequal temperatures, 3..5
        /// random orientations; coefficients back to 1e-9 and angles at a fresh orientation
        /// and temperature to 1e-6 deg.
        #[test]
        fn accelerometer_drift_is_recovered(seed in any::<u64>(), nt in 3usize..7, no in 3usize..6, reference_c in 0.0f64..30.0) {
            let mut rng = Rng(seed | 1);
            let g = gravity_fixed(1.0);
            let amp = rng.uniform(0.5, 3.0);
            let base = random_base(&mut rng, amp, 1.0, false);
            let truth = TriadCalibration { temperature: Some(random_coefficients(&mut rng, amp, reference_c)), ..base.clone() };
            let temps = uneven_temps(&mut rng, nt);
            let orientations: Vec<_> = (0..no).map(|_| (0.0, rng.uniform(0.0, 180.0), rng.uniform(0.0, 360.0))).collect();
            let rows = run(&truth, &g, &temps, &orientations);
            let fit = fit_thermal(TriadKind::Accelerometer, &base, &rows, g, reference_c).unwrap();
            prop_assert!(!fit.offset_only);
            prop_assert_eq!(fit.temperatures, nt);
            prop_assert_eq!(fit.orientations, no);
            assert_coefficients(&fit.coefficients, truth.temperature.as_ref().unwrap(), amp);
            let corrected = fit.apply_to(&base);
            for _ in 0..10 {
                let o = Orientation::from_deg(0.0, rng.uniform(1.0, 179.0), rng.uniform(0.0, 360.0));
                let t = rng.uniform(-20.0, 60.0);
                let v = correct(&corrected, &truth.forward_at(&o.to_body(&g), t), t);
                let a = angles(&v, None);
                prop_assert!((a.zenith_rad - o.zenith_rad).abs().to_degrees() < 1e-6);
                prop_assert!(angle_diff_deg(a.sighting_rad, o.sighting_rad) < 1e-6);
            }
        }

        /// Magnetometer with hard iron up to 20 % of the field: the same, and the azimuth back.
        #[test]
        fn magnetometer_drift_is_recovered(seed in any::<u64>(), nt in 3usize..6, no in 3usize..5) {
            let mut rng = Rng(seed | 1);
            let t = field_fixed(F, DIP_DEG.to_radians());
            let amp = rng.uniform(0.1, 2.0);
            let base = random_base(&mut rng, amp, F, true);
            let truth = TriadCalibration { temperature: Some(random_coefficients(&mut rng, amp * F, 25.0)), ..base.clone() };
            let temps = uneven_temps(&mut rng, nt);
            let orientations: Vec<_> = (0..no)
                .map(|_| (rng.uniform(0.0, 360.0), rng.uniform(0.0, 180.0), rng.uniform(0.0, 360.0)))
                .collect();
            let rows = run(&truth, &t, &temps, &orientations);
            let fit = fit_thermal(TriadKind::Magnetometer, &base, &rows, t, 25.0).unwrap();
            assert_coefficients(&fit.coefficients, truth.temperature.as_ref().unwrap(), amp * F);
            let corrected = fit.apply_to(&base);
            let g = gravity_fixed(1.0);
            for _ in 0..10 {
                let o = Orientation::from_deg(rng.uniform(0.0, 360.0), rng.uniform(3.0, 177.0), rng.uniform(0.0, 360.0));
                let temp = rng.uniform(-20.0, 60.0);
                let v = correct(&corrected, &truth.forward_at(&o.to_body(&t), temp), temp);
                let a = angles(&o.to_body(&g), Some(&v));
                prop_assert!(angle_diff_deg(a.azimuth_rad.unwrap(), o.azimuth_rad) < 1e-6);
            }
        }
    }

    #[test]
    fn axes_drifting_with_opposite_signs_are_each_recovered() {
        let base = TriadCalibration {
            matrix: [[2.0, 0.01, 0.0], [0.0, 2.1, -0.02], [0.01, 0.0, 1.9]],
            offset: [0.02, -0.01, 0.005],
            ..Default::default()
        };
        let coefficients = TemperatureCoefficients {
            reference_c: 20.0,
            offset: [[2e-4, 1e-6], [-3e-4, -2e-6], [1e-4, -1e-6]],
            scale: [[1.5e-4, 2e-7], [-2e-4, -3e-7], [-5e-5, 4e-7]],
        };
        let truth = TriadCalibration {
            temperature: Some(coefficients.clone()),
            ..base.clone()
        };
        let g = gravity_fixed(1.0);
        let rows = run(
            &truth,
            &g,
            &[-10.0, 5.0, 22.0, 47.0],
            &[
                (0.0, 0.0, 0.0),
                (0.0, 90.0, 30.0),
                (0.0, 120.0, 200.0),
                (0.0, 180.0, 0.0),
            ],
        );
        let fit = fit_thermal(TriadKind::Accelerometer, &base, &rows, g, 20.0).unwrap();
        assert_coefficients(&fit.coefficients, &coefficients, 2.0);
        assert!(fit.coefficients.scale[0][0] > 0.0 && fit.coefficients.scale[1][0] < 0.0);
    }

    #[test]
    fn one_orientation_attributes_the_drift_to_the_offset() {
        let base = TriadCalibration {
            matrix: [[2.0, 0.01, 0.0], [0.0, 2.1, -0.02], [0.01, 0.0, 1.9]],
            offset: [0.02, -0.01, 0.005],
            ..Default::default()
        };
        let coefficients = TemperatureCoefficients {
            reference_c: 20.0,
            offset: [[2e-4, 1e-6], [-3e-4, -2e-6], [1e-4, -1e-6]],
            scale: [[1.5e-4, 2e-7], [-2e-4, -3e-7], [-5e-5, 4e-7]],
        };
        let truth = TriadCalibration {
            temperature: Some(coefficients.clone()),
            ..base.clone()
        };
        let g = gravity_fixed(1.0);
        let position = (0.0, 60.0, 135.0);
        // Several rows per temperature, all at one orientation.
        let rows = run(
            &truth,
            &g,
            &[-10.0, 0.0, 5.0, 22.0, 47.0],
            &[position, position],
        );
        let fit = fit_thermal(TriadKind::Accelerometer, &base, &rows, g, 20.0).unwrap();
        assert!(fit.offset_only);
        assert!(fit.axes.iter().all(|a| a.offset_only));
        assert_eq!(fit.orientations, 1);
        // The fitted offset drift is the total drift at that orientation.
        let p = base.sensitivity()
            * Orientation::from_deg(position.0, position.1, position.2).to_body(&g);
        for i in 0..3 {
            let [o1, o2] = coefficients.offset[i];
            let [s1, s2] = coefficients.scale[i];
            assert!((fit.coefficients.offset[i][0] - (o1 + s1 * p[i])).abs() < 1e-12);
            assert!((fit.coefficients.offset[i][1] - (o2 + s2 * p[i])).abs() < 1e-14);
            assert_eq!(fit.coefficients.scale[i], [0.0, 0.0]);
        }
        let report = fit.report();
        assert!(
            report.contains("the total drift was attributed to the offset"),
            "{report}"
        );
        assert_eq!(fit.summary().offset_only, [true, true, true]);
    }

    #[test]
    fn offset_only_is_decided_per_axis() {
        // Zenith 90 at sightings 0 and 180: gravity along -axis 1 then +axis 1; axes 2 and 3
        // see no field in either, so only axis 1 can separate the scale drift.
        let base = TriadCalibration {
            matrix: [[2.0, 0.0, 0.0], [0.0, 2.1, 0.0], [0.0, 0.0, 1.9]],
            ..Default::default()
        };
        let coefficients = TemperatureCoefficients {
            reference_c: 20.0,
            offset: [[2e-4, 1e-6], [-3e-4, -2e-6], [1e-4, -1e-6]],
            scale: [[1.5e-4, 2e-7], [-2e-4, -3e-7], [-5e-5, 4e-7]],
        };
        let truth = TriadCalibration {
            temperature: Some(coefficients.clone()),
            ..base.clone()
        };
        let g = gravity_fixed(1.0);
        let rows = run(
            &truth,
            &g,
            &[0.0, 20.0, 40.0, 60.0],
            &[(0.0, 90.0, 0.0), (0.0, 90.0, 180.0)],
        );
        let fit = fit_thermal(TriadKind::Accelerometer, &base, &rows, g, 20.0).unwrap();
        assert!(fit.offset_only);
        assert_eq!(fit.summary().offset_only, [false, true, true]);
        assert!((fit.coefficients.scale[0][0] - 1.5e-4).abs() < 1e-12);
        assert!((fit.coefficients.offset[1][0] + 3e-4).abs() < 1e-12);
        let report = fit.report();
        assert!(
            report.contains("axis 2 saw one orientation only"),
            "{report}"
        );
        assert!(
            !report.contains("axis 1 saw one orientation only"),
            "{report}"
        );
    }

    #[test]
    fn too_few_temperatures_are_refused() {
        let base = TriadCalibration::default();
        let g = gravity_fixed(1.0);
        let rows = run(
            &base,
            &g,
            &[20.0, 20.3, 40.0],
            &[(0.0, 0.0, 0.0), (0.0, 90.0, 0.0)],
        );
        let e = fit_thermal(TriadKind::Accelerometer, &base, &rows, g, 20.0).unwrap_err();
        let m = e.to_string();
        assert!(
            matches!(e, ThermalError::TooFewTemperatures { count: 2, .. }),
            "{m}"
        );
        assert!(
            m.contains("2 distinct temperature(s)") && m.contains("at least 3"),
            "{m}"
        );
        assert_eq!(
            fit_thermal(TriadKind::Accelerometer, &base, &rows[..2], g, 20.0),
            Err(ThermalError::TooFewRows { given: 2 })
        );
    }

    #[test]
    fn a_run_that_ties_orientation_to_temperature_is_refused() {
        // Orientation A only at 0 and 40 C, orientation B only at 60 C: three distinct rows for
        // four coefficients however many repeats.
        let base = TriadCalibration::default();
        let g = gravity_fixed(1.0);
        let mut rows = run(&base, &g, &[0.0, 40.0], &[(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]);
        rows.extend(run(&base, &g, &[60.0, 60.0], &[(0.0, 180.0, 0.0)]));
        let e = fit_thermal(TriadKind::Accelerometer, &base, &rows, g, 20.0).unwrap_err();
        assert!(matches!(e, ThermalError::Degenerate { axis: 3, .. }), "{e}");
        assert!(e.to_string().contains("two or more orientations"), "{e}");
    }

    #[test]
    fn bad_inputs_are_refused() {
        let base = TriadCalibration::default();
        let g = gravity_fixed(1.0);
        let mut rows = run(
            &base,
            &g,
            &[0.0, 20.0, 40.0],
            &[(0.0, 0.0, 0.0), (0.0, 90.0, 0.0)],
        );
        rows[3].temp_c = f64::NAN;
        assert_eq!(
            fit_thermal(TriadKind::Accelerometer, &base, &rows, g, 20.0),
            Err(ThermalError::NotFinite {
                row: 4,
                what: "temp_c"
            })
        );
        rows[3].temp_c = 20.0;
        assert_eq!(
            fit_thermal(TriadKind::Accelerometer, &base, &rows, g, f64::INFINITY),
            Err(ThermalError::BadReferenceTemperature)
        );
        assert_eq!(
            fit_thermal(
                TriadKind::Accelerometer,
                &base,
                &rows,
                Vec3::new(f64::NAN, 0.0, 1.0),
                20.0
            ),
            Err(ThermalError::BadReference)
        );
        let singular = TriadCalibration {
            matrix: [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            ..Default::default()
        };
        let e = fit_thermal(TriadKind::Accelerometer, &singular, &rows, g, 20.0).unwrap_err();
        assert!(matches!(e, ThermalError::Base { .. }), "{e}");
        assert!(e.to_string().contains("singular"), "{e}");
    }

    /// With noise, the coefficient errors must match the reported standard errors.
    #[test]
    fn standard_errors_describe_the_noise() {
        let mut rng = Rng(0x0dd_ba11_cafe_f00d);
        let g = gravity_fixed(1.0);
        let sigma = 1e-4;
        let (mut sum_sq, mut count) = (0.0, 0usize);
        for _ in 0..40 {
            let base = random_base(&mut rng, 2.0, 1.0, false);
            let coefficients = random_coefficients(&mut rng, 2.0, 20.0);
            let truth = TriadCalibration {
                temperature: Some(coefficients.clone()),
                ..base.clone()
            };
            let temps = uneven_temps(&mut rng, 6);
            let orientations: Vec<_> = (0..6)
                .map(|_| (0.0, rng.uniform(0.0, 180.0), rng.uniform(0.0, 360.0)))
                .collect();
            let mut rows = run(&truth, &g, &temps, &orientations);
            for r in &mut rows {
                for u in &mut r.u {
                    *u += sigma * rng.gauss();
                }
            }
            let fit = fit_thermal(TriadKind::Accelerometer, &base, &rows, g, 20.0).unwrap();
            for i in 0..3 {
                let se = fit.axes[i].std_errors.unwrap();
                let est = [
                    fit.coefficients.offset[i][0],
                    fit.coefficients.offset[i][1],
                    fit.coefficients.scale[i][0],
                    fit.coefficients.scale[i][1],
                ];
                let tru = [
                    coefficients.offset[i][0],
                    coefficients.offset[i][1],
                    coefficients.scale[i][0],
                    coefficients.scale[i][1],
                ];
                for k in 0..4 {
                    let z = (est[k] - tru[k]) / se[k];
                    // t with 32 dof: beyond 5 sigma about once in 50000.
                    assert!(z.abs() < 5.0, "axis {} coefficient {k}: {z} sigma", i + 1);
                    sum_sq += z * z;
                    count += 1;
                }
            }
        }
        let mean = sum_sq / count as f64;
        assert!(
            (0.75..1.3).contains(&mean),
            "mean squared normalised error {mean}"
        );
    }

    #[test]
    fn distinct_temperatures_group_close_readings() {
        assert_eq!(
            distinct_temperatures([20.0, 20.4, 20.1, 30.0, 45.0].into_iter()).len(),
            3
        );
        // A slow ramp counts as many temperatures, not one chained group.
        assert_eq!(
            distinct_temperatures((0..100).map(|k| k as f64 * 0.2)).len(),
            34
        );
    }
}
