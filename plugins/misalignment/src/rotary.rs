//! Rotary-table fit of one triad (docs/math.md "Calibration"; the paper's
//! "methods for determining the parameters"): the zero signals `o` and the matrix `S`
//! (transfer coefficients on its diagonal, misalignments off it) from readings at known
//! table positions.
//!
//! Each sensing axis i is its own linear least-squares problem in four unknowns,
//! `u_i = o_i + S_i1 b1 + S_i2 b2 + S_i3 b3`, where `b` is the reference vector as the ideal
//! body sees it at that position, `Orientation::from_deg(azimuth, zenith, sighting)
//! .to_body(reference_fixed)` (for gravity `(0, 0, G)` this is the paper's `b` times `G`).
//! The paper solves it through 4x4 normal equations; here it goes through an SVD
//! (`lsq::solve`), positions need not be evenly spaced, and a design that cannot separate
//! the unknowns is refused with the angles it is missing.

use std::fmt::Write as _;

use inclino_sdk::lsq::{self, LsqError, fmt_sig};
use inclino_sdk::model::wrap_360;
use inclino_sdk::{Mat3, Orientation, TriadCalibration, TriadKind, Vec3};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// One table position and the raw triad reading there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotaryPosition {
    pub sighting_deg: f64,
    pub zenith_deg: f64,
    /// Table azimuth; 0 (or anything) for the accelerometer, whose reference is vertical.
    pub azimuth_deg: f64,
    /// Raw signals of axes 1..3.
    pub u: [f64; 3],
}

/// Fit statistics of one sensing axis; the parameters are `[o_i, S_i1, S_i2, S_i3]`.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisStats {
    /// RMS of the residuals, raw units.
    pub residual_rms: f64,
    /// Condition number of the column-equilibrated design (`lsq::solve`).
    pub condition_number: f64,
    /// 1-sigma standard errors of `[o_i, S_i1, S_i2, S_i3]`; `None` without redundancy.
    pub std_errors: Option<[f64; 4]>,
    /// Covariance of `[o_i, S_i1, S_i2, S_i3]`; `None` without redundancy.
    pub covariance: Option<[[f64; 4]; 4]>,
    /// Degrees of freedom: positions minus 4.
    pub dof: usize,
}

/// The paper's small misalignment angles `mu_ij` (sensor i about axis j), radians, first
/// order: `mu13 = C12, mu12 = -C13, mu23 = -C21, mu21 = C23, mu32 = C31, mu31 = -C32`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mu {
    pub mu12: f64,
    pub mu13: f64,
    pub mu21: f64,
    pub mu23: f64,
    pub mu31: f64,
    pub mu32: f64,
}

impl Mu {
    /// From the relative cross-sensitivities `C_ij = S_ij / S_ii`.
    pub fn from_c(c: &[[f64; 3]; 3]) -> Self {
        Self {
            mu12: -c[0][2],
            mu13: c[0][1],
            mu21: c[1][2],
            mu23: -c[1][0],
            mu31: -c[2][1],
            mu32: c[2][0],
        }
    }

    /// `[mu12, mu13, mu21, mu23, mu31, mu32]`.
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.mu12, self.mu13, self.mu21, self.mu23, self.mu31, self.mu32,
        ]
    }

    /// The names in the order of `to_array`.
    pub const NAMES: [&'static str; 6] = ["mu12", "mu13", "mu21", "mu23", "mu31", "mu32"];
}

/// A solved rotary-table fit.
#[derive(Debug, Clone, PartialEq)]
pub struct RotaryFit {
    pub kind: TriadKind,
    /// Zero signals o, raw units.
    pub offset: [f64; 3],
    /// S, rows per sensing axis, raw units per unit field.
    pub matrix: [[f64; 3]; 3],
    pub axes: [AxisStats; 3],
    /// Number of positions used.
    pub positions: usize,
    /// `|reference_fixed|`, in the field unit of `kind`.
    pub reference_magnitude: f64,
    /// Distinct zenith angles of the run, degrees, ascending.
    pub zeniths_deg: Vec<f64>,
    /// Distinct sighting angles of the run, degrees in [0, 360), ascending.
    pub sightings_deg: Vec<f64>,
    /// Distinct azimuths of the run, degrees in [0, 360), ascending.
    pub azimuths_deg: Vec<f64>,
    /// Residuals `u - o - S b` per position, raw units.
    pub residuals: Vec<[f64; 3]>,
}

/// The `[fit.<kind>]` table of the sensor file: plain numbers only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RotaryFitSummary {
    /// `"rotary"`.
    pub method: String,
    pub positions: usize,
    /// Degrees of freedom per axis (positions - 4).
    pub dof: usize,
    /// `|reference|` in `field_unit`.
    pub reference_magnitude: f64,
    pub field_unit: String,
    pub residual_rms: [f64; 3],
    pub condition_number: [f64; 3],
    /// K_i = S_ii, raw per unit field.
    pub transfer_coefficients: [f64; 3],
    /// 1-sigma of the zero signals; absent without redundancy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_se: Option<[f64; 3]>,
    /// 1-sigma of the matrix elements; absent without redundancy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matrix_se: Option<[[f64; 3]; 3]>,
    /// Per sensing axis i, the covariance of `[o_i, S_i1, S_i2, S_i3]` (raw units, raw per
    /// field unit): what the uncertainty stage propagates. Absent without redundancy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<[[[f64; 4]; 4]; 3]>,
    /// The paper's misalignments, arcmin, in the order mu12, mu13, mu21, mu23, mu31, mu32.
    pub mu12_arcmin: f64,
    pub mu13_arcmin: f64,
    pub mu21_arcmin: f64,
    pub mu23_arcmin: f64,
    pub mu31_arcmin: f64,
    pub mu32_arcmin: f64,
    /// 1-sigma of `[mu12, mu13, mu21, mu23, mu31, mu32]`, arcmin; absent without redundancy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu_se_arcmin: Option<[f64; 6]>,
    /// Distinct zenith, sighting and azimuth angles of the run.
    pub zenith_angles: usize,
    pub sighting_angles: usize,
    pub azimuths: usize,
}

/// Why a rotary-table run cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RotaryError {
    #[error(
        "only {given} table position(s): at least 4 are needed, and a good run has three or \
         more sighting angles at two or more zenith angles"
    )]
    TooFewPositions { given: usize },
    #[error("position {position} (counting data rows from 1): {what} is not finite")]
    NotFinite { position: usize, what: &'static str },
    #[error(
        "the reference vector is zero or not finite: give the field magnitude (and dip) of the run"
    )]
    BadReference,
    #[error(
        "every position is at zenith {zeniths} deg: the horizontal axes are not excited; add \
         positions at zenith angles between 0 and 180 deg (e.g. 90) at three or more sighting \
         angles"
    )]
    HorizontalAxesNotExcited { zeniths: String },
    #[error(
        "the reference vector lies along axis 3 at every position, so axes 1 and 2 are not \
         excited; add positions at other zenith angles (e.g. 90 deg) at three or more sighting \
         angles"
    )]
    AlongAxis3Everywhere,
    #[error(
        "all positions share zenith {zenith_deg} deg: the axis-3 sensitivity cannot be \
         separated from its zero signal; add positions at a second zenith angle (e.g. \
         {suggested_deg} deg)"
    )]
    SingleZenith { zenith_deg: f64, suggested_deg: f64 },
    #[error(
        "the reference component along axis 3 is the same at every position, so the axis-3 \
         sensitivity cannot be separated from its zero signal; add positions at another zenith \
         angle"
    )]
    Axis3Constant,
    #[error(
        "fewer than 3 distinct sighting angles among the tilted positions ({count} given: \
         {list} deg): the axis-1 and axis-2 terms cannot be separated; add positions at three \
         or more sighting angles (e.g. every 90 deg) at each zenith angle, or a third zenith \
         angle"
    )]
    FewSightings { count: usize, list: String },
    #[error(
        "the table positions cannot separate the parameters (condition number \
         {condition_number:.3e}): the combination they leave undetermined weighs {weights}; \
         add positions at more zenith, sighting (and, for a magnetometer or gyro, azimuth) \
         angles"
    )]
    Degenerate {
        condition_number: f64,
        weights: String,
    },
    #[error(
        "the fit overflowed (the readings or angles are too large for the arithmetic): check \
         the units and the columns of the input"
    )]
    Overflow,
    #[error(
        "axis {axis} shows almost no response to the field (its sensitivity is {ratio:.1e} of \
         the strongest axis): check the wiring and the channel order of the input"
    )]
    AxisNotResponding { axis: usize, ratio: f64 },
    #[error(
        "axis {axis} responds more to the field along axis {other} than along its own \
         (S{axis}{axis} = {own:.4e}, S{axis}{other} = {cross:.4e}): the channels are probably \
         swapped or the sensor is mounted turned on the table; fix the column order or the \
         table angles"
    )]
    AxisSwapped {
        axis: usize,
        other: usize,
        own: f64,
        cross: f64,
    },
}

/// Body components below this fraction of `|reference|` count as not excited.
const EXCITATION_TOL: f64 = 1e-7;
/// Angles closer than this (degrees) count as the same angle.
const ANGLE_TOL_DEG: f64 = 1e-6;

/// Fits zero signals and the matrix S of one triad from rotary-table positions.
///
/// `reference_fixed` is the reference vector in the fixed frame: `model::gravity_fixed(G)`,
/// `model::field_fixed(F, dip)` or `model::earth_rate_fixed(lat)`; its unit is the unit of S's
/// denominator.
pub fn fit_rotary(
    kind: TriadKind,
    positions: &[RotaryPosition],
    reference_fixed: Vec3,
) -> Result<RotaryFit, RotaryError> {
    let magnitude = checked_positions(positions, &reference_fixed)?;
    let n = positions.len();

    let b: Vec<Vec3> = positions
        .iter()
        .map(|p| {
            Orientation::from_deg(p.azimuth_deg, p.zenith_deg, p.sighting_deg)
                .to_body(&reference_fixed)
        })
        .collect();
    check_excitation(positions, &b, magnitude)?;
    let fits = axis_fits(positions, &b, magnitude)?;
    let mut offset = [0.0; 3];
    let mut matrix = [[0.0; 3]; 3];
    let mut residuals = vec![[0.0; 3]; n];
    for (i, fit) in fits.iter().enumerate() {
        offset[i] = fit.params[0];
        matrix[i].copy_from_slice(&fit.params.as_slice()[1..4]);
        for (k, r) in residuals.iter_mut().enumerate() {
            r[i] = fit.residuals[k];
        }
    }
    let axes = fits.map(|fit| AxisStats {
        residual_rms: fit.residual_rms,
        condition_number: fit.condition_number,
        std_errors: fit.std_errors().map(|s| [s[0], s[1], s[2], s[3]]),
        covariance: fit.covariance.as_ref().map(|c| {
            let mut out = [[0.0; 4]; 4];
            for (r, row) in out.iter_mut().enumerate() {
                for (col, v) in row.iter_mut().enumerate() {
                    *v = c[(r, col)];
                }
            }
            out
        }),
        dof: fit.dof,
    });
    check_axes(&matrix)?;

    Ok(RotaryFit {
        kind,
        offset,
        matrix,
        axes,
        positions: n,
        reference_magnitude: magnitude,
        zeniths_deg: distinct(positions.iter().map(|p| p.zenith_deg), false),
        sightings_deg: distinct(positions.iter().map(|p| p.sighting_deg), true),
        azimuths_deg: distinct(positions.iter().map(|p| p.azimuth_deg), true),
        residuals,
    })
}

/// The checks before any arithmetic: the reference, every angle and reading finite, at
/// least 4 positions. Returns `|reference_fixed|`.
fn checked_positions(
    positions: &[RotaryPosition],
    reference_fixed: &Vec3,
) -> Result<f64, RotaryError> {
    let magnitude = reference_fixed.norm();
    if !(magnitude.is_finite() && magnitude > 0.0) {
        return Err(RotaryError::BadReference);
    }
    for (k, p) in positions.iter().enumerate() {
        let position = k + 1;
        let checks = [
            (p.sighting_deg, "sighting_deg"),
            (p.zenith_deg, "zenith_deg"),
            (p.azimuth_deg, "azimuth_deg"),
            (p.u[0], "u1"),
            (p.u[1], "u2"),
            (p.u[2], "u3"),
        ];
        if let Some((_, what)) = checks.iter().find(|(v, _)| !v.is_finite()) {
            return Err(RotaryError::NotFinite { position, what });
        }
    }
    let n = positions.len();
    if n < 4 {
        return Err(RotaryError::TooFewPositions { given: n });
    }
    Ok(magnitude)
}

/// The physical check before the fit: the positions must excite every term, judged on the
/// design over unit directions `b / |reference|`; else refused naming the missing angles.
fn check_excitation(
    positions: &[RotaryPosition],
    b: &[Vec3],
    magnitude: f64,
) -> Result<(), RotaryError> {
    let n = positions.len();
    // Not equilibrated: equilibration would blow a column of rounding noise, e.g.
    // sin(180 deg), up to a full column.
    let mut unit = DMatrix::<f64>::zeros(n, 4);
    for (k, bk) in b.iter().enumerate() {
        unit[(k, 0)] = 1.0;
        for j in 0..3 {
            unit[(k, j + 1)] = bk[j] / magnitude;
        }
    }
    let scaled = &unit / (n as f64).sqrt();
    let svd = scaled.svd(false, true);
    let (imin, smin) = svd.singular_values.argmin();
    if smin.is_nan() || smin <= EXCITATION_TOL {
        let null = svd
            .v_t
            .as_ref()
            .map(|v| v.row(imin).iter().copied().collect::<Vec<_>>())
            .unwrap_or_default();
        let smax = svd.singular_values.max();
        let condition = if smin > 0.0 {
            smax / smin
        } else {
            f64::INFINITY
        };
        return Err(diagnose(positions, b, magnitude, condition, &null));
    }
    Ok(())
}

/// The least-squares fit of `u_i = o_i + S_i . b` for each sensing axis i.
fn axis_fits(
    positions: &[RotaryPosition],
    b: &[Vec3],
    magnitude: f64,
) -> Result<[lsq::LeastSquares; 3], RotaryError> {
    let n = positions.len();
    let mut design = DMatrix::<f64>::zeros(n, 4);
    for (k, bk) in b.iter().enumerate() {
        design[(k, 0)] = 1.0;
        for j in 0..3 {
            design[(k, j + 1)] = bk[j];
        }
    }
    let fit_axis = |i: usize| -> Result<lsq::LeastSquares, RotaryError> {
        let y = DVector::from_iterator(n, positions.iter().map(|p| p.u[i]));
        lsq::solve(&design, &y)
            .map_err(|e| match e {
                LsqError::Degenerate {
                    condition_number,
                    null_vector,
                } => diagnose(positions, b, magnitude, condition_number, &null_vector),
                LsqError::TooFewRows { .. } => RotaryError::TooFewPositions { given: n },
                LsqError::NotFinite => RotaryError::Overflow,
            })
            .and_then(|fit| {
                if fit.is_finite() {
                    Ok(fit)
                } else {
                    Err(RotaryError::Overflow)
                }
            })
    };
    Ok([fit_axis(0)?, fit_axis(1)?, fit_axis(2)?])
}

/// A usable S has each axis most sensitive along its own direction: refused when an axis
/// barely responds or responds more along another axis (swapped channels, a turned mount).
fn check_axes(matrix: &[[f64; 3]; 3]) -> Result<(), RotaryError> {
    let norms: Vec<f64> = matrix
        .iter()
        .map(|r| (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt())
        .collect();
    let strongest = norms.iter().copied().fold(0.0, f64::max);
    for i in 0..3 {
        let ratio = norms[i] / strongest;
        if ratio.is_nan() || ratio <= 1e-6 {
            return Err(RotaryError::AxisNotResponding { axis: i + 1, ratio });
        }
        let (other, cross) = (0..3).filter(|&j| j != i).map(|j| (j, matrix[i][j])).fold(
            (i, 0.0_f64),
            |acc, (j, v)| {
                if v.abs() > acc.1.abs() { (j, v) } else { acc }
            },
        );
        if matrix[i][i].abs() <= cross.abs() {
            return Err(RotaryError::AxisSwapped {
                axis: i + 1,
                other: other + 1,
                own: matrix[i][i],
                cross,
            });
        }
    }
    Ok(())
}

/// Distinct values (within `ANGLE_TOL_DEG`), ascending; `circular` wraps into [0, 360) first
/// and treats 359.9999999 and 0 as one.
fn distinct(values: impl Iterator<Item = f64>, circular: bool) -> Vec<f64> {
    let mut v: Vec<f64> = values
        .map(|x| if circular { wrap_360(x) } else { x })
        .collect();
    v.sort_by(f64::total_cmp);
    let mut out: Vec<f64> = Vec::new();
    for x in v {
        match out.last() {
            Some(&last) if x - last <= ANGLE_TOL_DEG => {}
            _ => out.push(x),
        }
    }
    if circular
        && out.len() > 1
        && let (Some(&first), Some(&last)) = (out.first(), out.last())
        && first + 360.0 - last <= ANGLE_TOL_DEG
    {
        out.pop();
    }
    out
}

/// The angles, or their range when there are too many to read.
fn list_deg(values: &[f64]) -> String {
    if values.len() > 8 {
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        return format!("{} .. {}", fmt_angle(lo), fmt_angle(hi));
    }
    values
        .iter()
        .map(|v| fmt_angle(*v))
        .collect::<Vec<_>>()
        .join(", ")
}

fn fmt_angle(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

/// Names the missing angles of a design the SVD found degenerate.
fn diagnose(
    positions: &[RotaryPosition],
    b: &[Vec3],
    magnitude: f64,
    condition_number: f64,
    null_vector: &[f64],
) -> RotaryError {
    let tol = EXCITATION_TOL * magnitude;
    let zeniths = distinct(positions.iter().map(|p| p.zenith_deg), false);
    let horizontal = b.iter().map(|v| v[0].hypot(v[1])).fold(0.0, f64::max);
    if horizontal <= tol {
        let all_vertical = zeniths
            .iter()
            .all(|z| z.to_radians().sin().abs() <= EXCITATION_TOL);
        if all_vertical {
            return RotaryError::HorizontalAxesNotExcited {
                zeniths: zeniths
                    .iter()
                    .map(|z| fmt_angle(*z))
                    .collect::<Vec<_>>()
                    .join(" or "),
            };
        }
        return RotaryError::AlongAxis3Everywhere;
    }
    let (lo, hi) = b
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v[2]), hi.max(v[2]))
        });
    if hi - lo <= tol {
        if let [z] = zeniths.as_slice() {
            let suggested_deg = if *z < 90.0 { z + 90.0 } else { z - 90.0 };
            return RotaryError::SingleZenith {
                zenith_deg: *z,
                suggested_deg,
            };
        }
        return RotaryError::Axis3Constant;
    }
    let tilted = distinct(
        positions
            .iter()
            .filter(|p| p.zenith_deg.to_radians().sin().abs() > EXCITATION_TOL)
            .map(|p| p.sighting_deg),
        true,
    );
    if tilted.len() < 3 {
        return RotaryError::FewSightings {
            count: tilted.len(),
            list: list_deg(&tilted),
        };
    }
    let names = ["zero signal", "axis-1 term", "axis-2 term", "axis-3 term"];
    let weights = names
        .iter()
        .zip(null_vector.iter().chain(std::iter::repeat(&0.0)))
        .map(|(n, w)| format!("{n} {w:.3}"))
        .collect::<Vec<_>>()
        .join(", ");
    RotaryError::Degenerate {
        condition_number,
        weights,
    }
}

const ARCMIN_PER_RAD: f64 = 180.0 * 60.0 / std::f64::consts::PI;

impl RotaryFit {
    /// K_i = S_ii, raw units per unit field (the paper's `U_mi / |g|`).
    pub fn transfer_coefficients(&self) -> [f64; 3] {
        [self.matrix[0][0], self.matrix[1][1], self.matrix[2][2]]
    }

    /// `C_ij = S_ij / S_ii`, diagonal 1: the sensitivity of sensor i to axis j relative to its
    /// own.
    pub fn misalignment_c(&self) -> [[f64; 3]; 3] {
        let mut c = [[0.0; 3]; 3];
        for (i, row) in c.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = if i == j {
                    1.0
                } else {
                    self.matrix[i][j] / self.matrix[i][i]
                };
            }
        }
        c
    }

    /// 1-sigma of `C_ij` (first-order propagation of the axis covariance; 0 on the diagonal);
    /// `None` without redundancy.
    pub fn misalignment_c_se(&self) -> Option<[[f64; 3]; 3]> {
        let mut out = [[0.0; 3]; 3];
        for (i, row) in out.iter_mut().enumerate() {
            let cov = self.axes[i].covariance.as_ref()?;
            let sii = self.matrix[i][i];
            for (j, v) in row.iter_mut().enumerate() {
                if i == j {
                    continue;
                }
                let c = self.matrix[i][j] / sii;
                let (a, d) = (j + 1, i + 1);
                let var = (cov[a][a] - 2.0 * c * cov[a][d] + c * c * cov[d][d]) / (sii * sii);
                *v = var.max(0.0).sqrt();
            }
        }
        Some(out)
    }

    /// The paper's misalignment angles, radians, first order.
    pub fn misalignment_mu_rad(&self) -> Mu {
        Mu::from_c(&self.misalignment_c())
    }

    /// 1-sigma of the misalignment angles, radians (same order as `Mu::to_array`).
    pub fn misalignment_mu_se_rad(&self) -> Option<[f64; 6]> {
        let se = self.misalignment_c_se()?;
        Some([se[0][2], se[0][1], se[1][2], se[1][0], se[2][1], se[2][0]])
    }

    /// The triad calibration this fit gives: offset and matrix, nothing else set.
    pub fn to_triad(&self) -> TriadCalibration {
        TriadCalibration {
            offset: self.offset,
            matrix: self.matrix,
            ..Default::default()
        }
    }

    /// S as a matrix.
    pub fn sensitivity(&self) -> Mat3 {
        self.to_triad().sensitivity()
    }

    /// Degrees of freedom of each axis' fit.
    pub fn dof(&self) -> usize {
        self.axes[0].dof
    }

    /// A readable multi-line report for the technician.
    pub fn report(&self) -> String {
        let unit = self.kind.field_unit();
        let mut s = String::new();
        let _ = writeln!(
            s,
            "rotary-table fit of the {}: {} positions ({} zenith angle(s): {} deg; {} sighting \
             angle(s); {} azimuth(s)); reference magnitude {} {unit}",
            self.kind.name(),
            self.positions,
            self.zeniths_deg.len(),
            list_deg(&self.zeniths_deg),
            self.sightings_deg.len(),
            self.azimuths_deg.len(),
            fmt_sig(self.reference_magnitude),
        );
        let has_se = self.axes.iter().all(|a| a.std_errors.is_some());
        if !has_se {
            let _ = writeln!(
                s,
                "  no redundancy ({} positions for 4 unknowns per axis): standard errors are not \
                 available and the residuals say nothing; add positions",
                self.positions
            );
        }
        let pm = |v: f64, se: Option<f64>| match se {
            Some(e) => format!("{} ± {}", fmt_sig(v), fmt_se(e)),
            None => fmt_sig(v),
        };
        for i in 0..3 {
            let a = &self.axes[i];
            let se = a.std_errors;
            let _ = writeln!(
                s,
                "  axis {}: zero signal {} raw; transfer coefficient K = {} raw/{unit}; residual \
                 RMS {} raw; condition number {:.3}",
                i + 1,
                pm(self.offset[i], se.map(|e| e[0])),
                pm(self.matrix[i][i], se.map(|e| e[i + 1])),
                fmt_sig(a.residual_rms),
                a.condition_number,
            );
        }
        let mu = self.misalignment_mu_rad().to_array();
        let mu_se = self.misalignment_mu_se_rad();
        let _ = writeln!(
            s,
            "  misalignments (the paper's mu_ij, first order), arcmin:"
        );
        for (k, name) in Mu::NAMES.iter().enumerate() {
            let _ = writeln!(
                s,
                "    {name} = {}",
                match mu_se {
                    Some(e) => format!(
                        "{:.4} ± {:.4}",
                        mu[k] * ARCMIN_PER_RAD,
                        e[k] * ARCMIN_PER_RAD
                    ),
                    None => format!("{:.4}", mu[k] * ARCMIN_PER_RAD),
                }
            );
        }
        let _ = writeln!(s, "  matrix S (raw per {unit}), rows per sensing axis:");
        for row in &self.matrix {
            let _ = writeln!(
                s,
                "    [{}, {}, {}]",
                fmt_sig(row[0]),
                fmt_sig(row[1]),
                fmt_sig(row[2])
            );
        }
        if has_se
            && let Some((k, i, r)) = self
                .residuals
                .iter()
                .enumerate()
                .flat_map(|(k, r)| (0..3).map(move |i| (k, i, r[i])))
                .max_by(|a, b| a.2.abs().total_cmp(&b.2.abs()))
        {
            let _ = writeln!(
                s,
                "  largest residual: position {} (counting from 1), axis {}: {} raw ({:.1} x the \
                 axis RMS)",
                k + 1,
                i + 1,
                fmt_sig(r),
                if self.axes[i].residual_rms > 0.0 {
                    r.abs() / self.axes[i].residual_rms
                } else {
                    0.0
                }
            );
        }
        s
    }

    /// The flat `[fit.<kind>]` table for the sensor file.
    pub fn summary(&self) -> RotaryFitSummary {
        let mu = self.misalignment_mu_rad();
        let se: Option<Vec<[f64; 4]>> = self.axes.iter().map(|a| a.std_errors).collect();
        let offset_se = se.as_ref().map(|s| [s[0][0], s[1][0], s[2][0]]);
        let matrix_se = se.as_ref().map(|s| {
            let mut m = [[0.0; 3]; 3];
            for (i, row) in m.iter_mut().enumerate() {
                row.copy_from_slice(&s[i][1..4]);
            }
            m
        });
        RotaryFitSummary {
            method: "rotary".to_string(),
            positions: self.positions,
            dof: self.dof(),
            reference_magnitude: self.reference_magnitude,
            field_unit: self.kind.field_unit().to_string(),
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
            transfer_coefficients: self.transfer_coefficients(),
            offset_se,
            matrix_se,
            covariance: match [
                self.axes[0].covariance,
                self.axes[1].covariance,
                self.axes[2].covariance,
            ] {
                [Some(a), Some(b), Some(c)] => Some([a, b, c]),
                _ => None,
            },
            mu12_arcmin: mu.mu12 * ARCMIN_PER_RAD,
            mu13_arcmin: mu.mu13 * ARCMIN_PER_RAD,
            mu21_arcmin: mu.mu21 * ARCMIN_PER_RAD,
            mu23_arcmin: mu.mu23 * ARCMIN_PER_RAD,
            mu31_arcmin: mu.mu31 * ARCMIN_PER_RAD,
            mu32_arcmin: mu.mu32 * ARCMIN_PER_RAD,
            mu_se_arcmin: self
                .misalignment_mu_se_rad()
                .map(|e| e.map(|x| x * ARCMIN_PER_RAD)),
            zenith_angles: self.zeniths_deg.len(),
            sighting_angles: self.sightings_deg.len(),
            azimuths: self.azimuths_deg.len(),
        }
    }
}

/// A standard error: three significant digits.
fn fmt_se(x: f64) -> String {
    format!("{x:.2e}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::model::{
        self, angles, earth_rate_fixed, field_fixed, gravity_fixed, wrap_two_pi,
    };
    use proptest::prelude::*;

    const F: f64 = 50_000.0;
    const DIP_DEG: f64 = 66.0;

    /// A small deterministic generator for noise (xorshift64* and Box-Muller).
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

    /// A triad with errors across the promised space: gains `amp (1 +- 5 %)`, offsets up to 5 %
    /// of the amplitude (`amp * |reference|`), misalignments up to 2 deg.
    fn random_triad(rng: &mut Rng, amp: f64, magnitude: f64) -> TriadCalibration {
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
        TriadCalibration {
            offset,
            matrix: m,
            ..Default::default()
        }
    }

    /// `count` distinct angles in [lo, hi) at unequal steps: an even grid with each point moved
    /// by up to 40 % of its step.
    fn uneven(rng: &mut Rng, count: usize, lo: f64, hi: f64) -> Vec<f64> {
        let step = (hi - lo) / count as f64;
        (0..count)
            .map(|k| lo + step * (k as f64 + 0.5 + rng.uniform(-0.4, 0.4)))
            .collect()
    }

    fn table_run(
        cal: &TriadCalibration,
        reference: &Vec3,
        zeniths: &[f64],
        sightings: &[f64],
        azimuths: &[f64],
    ) -> Vec<RotaryPosition> {
        let mut out = Vec::new();
        for &az in azimuths {
            for &z in zeniths {
                for &s in sightings {
                    let v = Orientation::from_deg(az, z, s).to_body(reference);
                    let u = cal.forward(&v);
                    out.push(RotaryPosition {
                        sighting_deg: s,
                        zenith_deg: z,
                        azimuth_deg: az,
                        u: [u[0], u[1], u[2]],
                    });
                }
            }
        }
        out
    }

    fn correct(fit: &RotaryFit, u: &Vec3) -> Vec3 {
        let s = fit.sensitivity();
        s.lu()
            .solve(&(u - Vec3::from(fit.offset)))
            .expect("fitted S is invertible")
    }

    fn angle_diff_deg(a: f64, b: f64) -> f64 {
        let d = wrap_two_pi(a - b).to_degrees();
        d.min(360.0 - d)
    }

    fn assert_recovered(fit: &RotaryFit, cal: &TriadCalibration, rel: f64) {
        let scale = cal
            .matrix
            .iter()
            .flatten()
            .fold(0.0_f64, |m, v| m.max(v.abs()));
        for i in 0..3 {
            for j in 0..3 {
                let e = (fit.matrix[i][j] - cal.matrix[i][j]).abs();
                assert!(
                    e <= rel * scale,
                    "S{}{}: {} vs {}",
                    i + 1,
                    j + 1,
                    fit.matrix[i][j],
                    cal.matrix[i][j]
                );
            }
            let e = (fit.offset[i] - cal.offset[i]).abs();
            assert!(
                e <= rel * scale * fit.reference_magnitude,
                "o{}: {} vs {}",
                i + 1,
                fit.offset[i],
                cal.offset[i]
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
            raw in proptest::collection::vec((any_number(), any_number(), any_number(), any_number(), any_number(), any_number()), 0..12),
            reference in (any_number(), any_number(), any_number()),
        ) {
            let positions: Vec<RotaryPosition> = raw
                .iter()
                .map(|&(s, z, a, u1, u2, u3)| RotaryPosition { sighting_deg: s, zenith_deg: z, azimuth_deg: a, u: [u1, u2, u3] })
                .collect();
            let reference = Vec3::new(reference.0, reference.1, reference.2);
            if let Ok(fit) = fit_rotary(TriadKind::Magnetometer, &positions, reference) {
                let s = fit.summary();
                prop_assert!(fit.offset.iter().chain(fit.matrix.iter().flatten()).all(|v| v.is_finite()));
                prop_assert!(s.residual_rms.iter().chain(&s.condition_number).all(|v| v.is_finite()));
                prop_assert!([s.mu12_arcmin, s.mu13_arcmin, s.mu21_arcmin, s.mu23_arcmin, s.mu31_arcmin, s.mu32_arcmin].iter().all(|v| v.is_finite()));
                let _ = fit.report();
            }
        }

        /// Accelerometer on a two-axis table: random errors, uneven zenith and sighting steps;
        /// parameters back to 1e-9 and zenith/sighting of fresh orientations to 1e-6 deg.
        #[test]
        fn accelerometer_parameters_and_angles_are_recovered(
            seed in any::<u64>(),
            nz in 2usize..5,
            ns in 3usize..9,
            with_vertical in any::<bool>(),
        ) {
            let mut rng = Rng(seed | 1);
            let g = gravity_fixed(1.0);
            let amp = rng.uniform(0.5, 3.0);
            let cal = random_triad(&mut rng, amp, 1.0);
            let mut zeniths = uneven(&mut rng, nz, 10.0, 170.0);
            if with_vertical { zeniths.push(0.0); }
            let sightings = uneven(&mut rng, ns, 0.0, 360.0);
            let run = table_run(&cal, &g, &zeniths, &sightings, &[0.0]);
            let fit = fit_rotary(TriadKind::Accelerometer, &run, g).unwrap();
            assert_recovered(&fit, &cal, 1e-9);
            for a in &fit.axes { prop_assert!(a.residual_rms <= 1e-9 * 3.0); }
            for _ in 0..20 {
                let o = Orientation::from_deg(0.0, rng.uniform(1.0, 179.0), rng.uniform(0.0, 360.0));
                let u = cal.forward(&o.to_body(&g));
                let v = correct(&fit, &u);
                let a = angles(&v, None);
                prop_assert!((a.zenith_rad - o.zenith_rad).abs().to_degrees() < 1e-6);
                prop_assert!(angle_diff_deg(a.sighting_rad, o.sighting_rad) < 1e-6);
            }
            // The paper's misalignments are the first-order form of C.
            let c = fit.misalignment_c();
            let mu = fit.misalignment_mu_rad();
            prop_assert_eq!(mu.mu13, c[0][1]);
            prop_assert_eq!(mu.mu12, -c[0][2]);
            prop_assert!((c[1][0] - cal.matrix[1][0] / cal.matrix[1][1]).abs() < 1e-9);
        }

        /// Magnetometer turned through azimuths, zeniths and sightings in the Earth field
        /// (F = 50000 nT, dip 66 deg): S and o back, and the azimuth of fresh orientations
        /// (with an ideal accelerometer) to 1e-6 deg.
        #[test]
        fn magnetometer_parameters_and_azimuth_are_recovered(
            seed in any::<u64>(),
            nz in 2usize..4,
            ns in 3usize..6,
            na in 1usize..4,
        ) {
            let mut rng = Rng(seed | 1);
            let t = field_fixed(F, DIP_DEG.to_radians());
            let amp = rng.uniform(0.1, 2.0);
            let cal = random_triad(&mut rng, amp, F);
            let zeniths = uneven(&mut rng, nz, 5.0, 175.0);
            let sightings = uneven(&mut rng, ns, 0.0, 360.0);
            let azimuths = uneven(&mut rng, na, 0.0, 360.0);
            let run = table_run(&cal, &t, &zeniths, &sightings, &azimuths);
            let fit = fit_rotary(TriadKind::Magnetometer, &run, t).unwrap();
            assert_recovered(&fit, &cal, 1e-9);
            let g = gravity_fixed(1.0);
            for _ in 0..20 {
                let o = Orientation::from_deg(rng.uniform(0.0, 360.0), rng.uniform(3.0, 177.0), rng.uniform(0.0, 360.0));
                let u = cal.forward(&o.to_body(&t));
                let v = correct(&fit, &u);
                let a = angles(&o.to_body(&g), Some(&v));
                prop_assert!(angle_diff_deg(a.azimuth_rad.unwrap(), o.azimuth_rad) < 1e-6);
            }
        }

        /// Gyro in the Earth rate at a random latitude: the same fit, the geographic azimuth back.
        #[test]
        fn gyro_parameters_are_recovered(seed in any::<u64>(), lat in -70.0f64..70.0) {
            let mut rng = Rng(seed | 1);
            let w = earth_rate_fixed(lat.to_radians());
            let amp = rng.uniform(0.01, 1.0);
            let cal = random_triad(&mut rng, amp, model::EARTH_RATE_DEG_PER_H);
            let zeniths = uneven(&mut rng, 3, 5.0, 175.0);
            let sightings = uneven(&mut rng, 4, 0.0, 360.0);
            let azimuths = uneven(&mut rng, 2, 0.0, 360.0);
            let run = table_run(&cal, &w, &zeniths, &sightings, &azimuths);
            let fit = fit_rotary(TriadKind::Gyro, &run, w).unwrap();
            assert_recovered(&fit, &cal, 1e-9);
            let g = gravity_fixed(1.0);
            let o = Orientation::from_deg(rng.uniform(0.0, 360.0), rng.uniform(10.0, 170.0), rng.uniform(0.0, 360.0));
            let v = correct(&fit, &cal.forward(&o.to_body(&w)));
            let a = angles(&o.to_body(&g), Some(&v));
            prop_assert!(angle_diff_deg(a.azimuth_rad.unwrap(), o.azimuth_rad) < 1e-6);
        }
    }

    /// With noise the errors of the fitted parameters must match the reported standard errors:
    /// no error beyond 5 sigma, and the mean squared normalised error near 1 (over 720).
    #[test]
    fn standard_errors_describe_the_noise() {
        let mut rng = Rng(0x1234_5678_9abc_def1);
        let g = gravity_fixed(1.0);
        let mut sum_sq = 0.0;
        let mut count = 0usize;
        for _ in 0..60 {
            let cal = random_triad(&mut rng, 2.5, 1.0);
            let zeniths = uneven(&mut rng, 4, 10.0, 170.0);
            let sightings = uneven(&mut rng, 8, 0.0, 360.0);
            let sigma = 1e-3;
            let mut run = table_run(&cal, &g, &zeniths, &sightings, &[0.0]);
            for p in &mut run {
                for u in &mut p.u {
                    *u += sigma * rng.gauss();
                }
            }
            let fit = fit_rotary(TriadKind::Accelerometer, &run, g).unwrap();
            for i in 0..3 {
                let se = fit.axes[i].std_errors.unwrap();
                let truth = [
                    cal.offset[i],
                    cal.matrix[i][0],
                    cal.matrix[i][1],
                    cal.matrix[i][2],
                ];
                let est = [
                    fit.offset[i],
                    fit.matrix[i][0],
                    fit.matrix[i][1],
                    fit.matrix[i][2],
                ];
                for k in 0..4 {
                    let z = (est[k] - truth[k]) / se[k];
                    // t-distributed with 28 dof: beyond 5 sigma about once in 40000.
                    assert!(z.abs() < 5.0, "axis {} parameter {k}: {z} sigma", i + 1);
                    sum_sq += z * z;
                    count += 1;
                }
                // E[RMS] = sigma sqrt(dof / n) = 0.94 sigma; its spread is about 0.13 sigma.
                let ratio = fit.axes[i].residual_rms / sigma;
                assert!((0.5..1.4).contains(&ratio), "residual RMS {ratio} sigma");
            }
        }
        let mean = sum_sq / count as f64;
        assert!(
            (0.75..1.3).contains(&mean),
            "mean squared normalised error {mean}"
        );
    }

    fn run_at(zeniths: &[f64], sightings: &[f64]) -> Vec<RotaryPosition> {
        let cal = TriadCalibration {
            offset: [0.01, -0.02, 0.03],
            matrix: [[2.5, 0.01, -0.02], [0.015, 2.4, 0.01], [-0.01, 0.02, 2.6]],
            ..Default::default()
        };
        table_run(&cal, &gravity_fixed(1.0), zeniths, sightings, &[0.0])
    }

    fn message(r: Result<RotaryFit, RotaryError>) -> String {
        match r {
            Ok(_) => panic!("the design should have been refused"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn every_position_at_zenith_zero_is_refused() {
        let run = run_at(&[0.0], &[0.0, 45.0, 90.0, 200.0, 300.0]);
        let m = message(fit_rotary(
            TriadKind::Accelerometer,
            &run,
            gravity_fixed(1.0),
        ));
        assert!(m.contains("every position is at zenith 0 deg"), "{m}");
        assert!(m.contains("horizontal axes are not excited"), "{m}");
        // Upside down as well: sin(180 deg) is rounding noise, not excitation.
        let run = run_at(&[0.0, 180.0], &[0.0, 90.0, 180.0, 270.0]);
        let m = message(fit_rotary(
            TriadKind::Accelerometer,
            &run,
            gravity_fixed(1.0),
        ));
        assert!(
            m.contains("every position is at zenith 0 or 180 deg"),
            "{m}"
        );
    }

    #[test]
    fn a_single_zenith_is_refused() {
        let run = run_at(&[90.0], &[0.0, 70.0, 150.0, 260.0]);
        let m = message(fit_rotary(
            TriadKind::Accelerometer,
            &run,
            gravity_fixed(1.0),
        ));
        assert!(m.contains("all positions share zenith 90 deg"), "{m}");
        assert!(m.contains("second zenith angle"), "{m}");
        let run = run_at(&[37.5], &[0.0, 70.0, 150.0, 260.0]);
        let m = message(fit_rotary(
            TriadKind::Accelerometer,
            &run,
            gravity_fixed(1.0),
        ));
        assert!(m.contains("all positions share zenith 37.5 deg"), "{m}");
    }

    #[test]
    fn a_magnetometer_at_zenith_zero_only_lacks_axis_3() {
        let t = field_fixed(F, DIP_DEG.to_radians());
        let cal = TriadCalibration::default();
        let run = table_run(&cal, &t, &[0.0], &[0.0, 90.0, 180.0, 270.0], &[0.0, 40.0]);
        let m = message(fit_rotary(TriadKind::Magnetometer, &run, t));
        assert!(m.contains("all positions share zenith 0 deg"), "{m}");
    }

    #[test]
    fn too_few_sighting_angles_are_refused() {
        // Two sightings at two zeniths: the rows leave one combination undetermined.
        let run = run_at(&[45.0, 90.0], &[0.0, 90.0]);
        let m = message(fit_rotary(
            TriadKind::Accelerometer,
            &run,
            gravity_fixed(1.0),
        ));
        assert!(m.contains("fewer than 3 distinct sighting angles"), "{m}");
        assert!(m.contains("2 given: 0, 90 deg"), "{m}");
        // Opposite sightings excite only one horizontal axis, whatever the zeniths.
        let run = run_at(&[30.0, 60.0, 90.0, 120.0], &[0.0, 180.0]);
        let m = message(fit_rotary(
            TriadKind::Accelerometer,
            &run,
            gravity_fixed(1.0),
        ));
        assert!(m.contains("fewer than 3 distinct sighting angles"), "{m}");
        // The same sighting written as 0 and 360 is one angle.
        let run = run_at(&[30.0, 60.0, 90.0], &[0.0, 360.0]);
        let m = message(fit_rotary(
            TriadKind::Accelerometer,
            &run,
            gravity_fixed(1.0),
        ));
        assert!(m.contains("1 given: 0 deg"), "{m}");
    }

    #[test]
    fn two_sightings_at_three_zeniths_are_enough() {
        // Not a degenerate design: the SVD, not the count, decides.
        let run = run_at(&[30.0, 75.0, 140.0], &[10.0, 100.0]);
        assert!(fit_rotary(TriadKind::Accelerometer, &run, gravity_fixed(1.0)).is_ok());
    }

    #[test]
    fn a_degenerate_magnetometer_run_names_the_parameters() {
        // One azimuth and one sighting at every zenith: only a plane of directions is seen.
        let t = field_fixed(F, DIP_DEG.to_radians());
        let run = table_run(
            &TriadCalibration::default(),
            &t,
            &[20.0, 60.0, 100.0, 140.0],
            &[30.0],
            &[10.0],
        );
        let m = message(fit_rotary(TriadKind::Magnetometer, &run, t));
        assert!(
            m.contains("fewer than 3 distinct sighting angles") || m.contains("weighs"),
            "{m}"
        );
    }

    #[test]
    fn bad_inputs_are_refused() {
        let g = gravity_fixed(1.0);
        let mut run = run_at(&[30.0, 90.0], &[0.0, 120.0, 240.0]);
        assert_eq!(
            fit_rotary(TriadKind::Accelerometer, &run[..3], g),
            Err(RotaryError::TooFewPositions { given: 3 })
        );
        run[2].u[1] = f64::NAN;
        assert_eq!(
            fit_rotary(TriadKind::Accelerometer, &run, g),
            Err(RotaryError::NotFinite {
                position: 3,
                what: "u2"
            })
        );
        run[2].u[1] = 0.0;
        run[4].zenith_deg = f64::INFINITY;
        assert!(matches!(
            fit_rotary(TriadKind::Accelerometer, &run, g),
            Err(RotaryError::NotFinite {
                position: 5,
                what: "zenith_deg"
            })
        ));
        assert_eq!(
            fit_rotary(TriadKind::Accelerometer, &run, Vec3::zeros()),
            Err(RotaryError::BadReference)
        );
        assert_eq!(
            fit_rotary(TriadKind::Accelerometer, &[], g),
            Err(RotaryError::TooFewPositions { given: 0 })
        );
    }

    #[test]
    fn swapped_channels_are_named() {
        let mut run = run_at(&[30.0, 90.0, 150.0], &[0.0, 120.0, 240.0]);
        for p in &mut run {
            p.u.swap(0, 1);
        }
        let m = message(fit_rotary(
            TriadKind::Accelerometer,
            &run,
            gravity_fixed(1.0),
        ));
        assert!(m.contains("swapped"), "{m}");
    }

    #[test]
    fn report_and_summary_hold_the_figures() {
        let run = run_at(&[30.0, 90.0, 150.0], &[0.0, 100.0, 230.0]);
        let fit = fit_rotary(TriadKind::Accelerometer, &run, gravity_fixed(1.0)).unwrap();
        let r = fit.report();
        for word in [
            "accelerometer",
            "9 positions",
            "zero signal",
            "transfer coefficient",
            "mu13",
            "condition number",
            "residual",
        ] {
            assert!(r.contains(word), "{word} missing from\n{r}");
        }
        let s = fit.summary();
        assert_eq!(s.method, "rotary");
        assert_eq!(s.positions, 9);
        assert_eq!(s.dof, 5);
        assert!(s.offset_se.is_some() && s.matrix_se.is_some() && s.mu_se_arcmin.is_some());
        // The full covariance per axis: its diagonal is the square of the standard errors.
        let cov = s.covariance.expect("covariance with redundancy");
        for (i, c) in cov.iter().enumerate() {
            let se = fit.axes[i].std_errors.unwrap();
            for (k, row) in c.iter().enumerate() {
                assert!((row[k].sqrt() - se[k]).abs() <= 1e-12 * se[k].max(1e-300));
                for (l, v) in row.iter().enumerate() {
                    assert_eq!(*v, c[l][k]);
                }
            }
        }
        let mu = fit.misalignment_mu_rad();
        assert!((s.mu13_arcmin - mu.mu13 * ARCMIN_PER_RAD).abs() < 1e-12);
        // mu13 = C12 = S12 / S11 of the generating matrix.
        assert!((mu.mu13 - 0.01 / 2.5).abs() < 1e-12);
        assert!((mu.mu31 + 0.02 / 2.6).abs() < 1e-12);

        // Exactly 4 positions: a solution, no redundancy, no standard errors in the summary.
        let run = run_at(&[30.0, 120.0], &[0.0, 120.0]);
        let mut four: Vec<_> = run.clone();
        four.truncate(3);
        four.push(run_at(&[80.0], &[240.0])[0]);
        let fit = fit_rotary(TriadKind::Accelerometer, &four, gravity_fixed(1.0)).unwrap();
        assert_eq!(fit.dof(), 0);
        let s = fit.summary();
        assert!(s.offset_se.is_none() && s.matrix_se.is_none() && s.mu_se_arcmin.is_none());
        assert!(s.covariance.is_none());
        assert!(fit.report().contains("no redundancy"));
    }

    #[test]
    fn distinct_angles_wrap() {
        assert_eq!(
            distinct([0.0, 360.0, 720.0, -360.0].into_iter(), true),
            vec![0.0]
        );
        assert_eq!(
            distinct([10.0, 370.0, 20.0].into_iter(), true),
            vec![10.0, 20.0]
        );
        assert_eq!(distinct([359.9999999999, 0.0].into_iter(), true).len(), 1);
    }
}
