//! Hard iron (the constant, body-fixed field of the sensor's own carrier, docs/math.md "Magnetic
//! deviation") from a turn about body axis 3.
//!
//! The raw magnetometer is first corrected with the base calibration, ignoring any hard iron
//! it holds: `v = S^-1 (m - o) = t_earth + h`. Turning about axis 3 by `psi` rotates the
//! Earth part as `A3(psi)` (turning increases the sighting angle phi), while `h` turns with
//! the body, so `(v1, v2)` trace a circle centred on `(h1, h2)`:
//! `v1 = h1 + c cos psi + s sin psi`, `v2 = h2 - c sin psi + s cos psi`.
//! With the turn angles known this is linear least squares in `(h1, h2, c, s)`; without them
//! an algebraic (Kasa) circle fit. Both are exact without noise and allow unequal steps.
//!
//! `v3 = h3 + t3_earth` is constant over the turn, so `h3` needs outside knowledge: the dip
//! (`g . t_earth = |g| F sin I`, with the accelerometer), or the total field
//! (`t3_earth = +-sqrt(F^2 - r^2)`, assuming `|h3| < |t3_earth|`), or it is left 0 and the
//! report says so.

use std::fmt::Write as _;

use inclino_sdk::lsq::{self, LsqError};
use inclino_sdk::model::wrap_360;
use inclino_sdk::{CalibrationError, Mat3, SensorCalibration, TriadCalibration, TriadKind, Vec3};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// One reading of the turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnRow {
    /// Raw magnetometer signals.
    pub m: [f64; 3],
    /// Turn angle about axis 3, degrees, increasing with the sighting angle (optional; give it
    /// on every row or on none).
    pub turn_deg: Option<f64>,
    /// Raw accelerometer signals (optional).
    pub accel: Option<[f64; 3]>,
}

/// What is known of the Earth field at the turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceField {
    /// Total intensity F, nT.
    pub field_nt: f64,
    /// Dip I, degrees, positive down.
    pub dip_deg: Option<f64>,
}

/// How the axis-3 component of the hard iron was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis3Method {
    /// From the dip and the accelerometer: `g . t_earth = |g| F sin I`.
    FromDip,
    /// From the total field: `t3_earth = +-sqrt(F^2 - r^2)`, the sign that makes `|h3|`
    /// smallest.
    FromTotalField,
    /// Not determined: `h3 = 0`.
    NotDetermined,
}

impl Axis3Method {
    pub fn name(self) -> &'static str {
        match self {
            Axis3Method::FromDip => "from_dip",
            Axis3Method::FromTotalField => "from_total_field",
            Axis3Method::NotDetermined => "not_determined",
        }
    }
}

/// How the circle was fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CircleMethod {
    /// Linear least squares with the given turn angles.
    TurnAngles,
    /// Algebraic (Kasa) circle fit, no angles needed.
    Circle,
}

impl CircleMethod {
    pub fn name(self) -> &'static str {
        match self {
            CircleMethod::TurnAngles => "turn_angles",
            CircleMethod::Circle => "circle",
        }
    }
}

/// A solved hard-iron fit.
#[derive(Debug, Clone, PartialEq)]
pub struct HardIronFit {
    /// h, nT, body frame: the value for `[magnetometer] hard_iron`.
    pub hard_iron: [f64; 3],
    /// 1-sigma of `(h1, h2)`, nT; `None` without redundancy. For the Kasa fit an
    /// approximation (algebraic, valid for small noise).
    pub centre_se_nt: Option<[f64; 2]>,
    /// 1-sigma of `h3`, nT; `None` when not determined or without redundancy.
    pub axis3_se_nt: Option<f64>,
    pub axis3: Axis3Method,
    pub circle: CircleMethod,
    /// The turn angles ran against the sighting angle; they were fitted with that sense.
    pub turn_reversed: bool,
    /// Circle radius: the Earth field in the axis-1/axis-2 plane, nT.
    pub radius_nt: f64,
    /// RMS distance of the readings from the fitted circle, nT.
    pub residual_rms_nt: f64,
    /// Condition number of the circle fit's (equilibrated) design.
    pub condition_number: f64,
    /// Angular span of the readings about the centre, degrees (360 minus the largest gap).
    pub arc_deg: f64,
    pub rows: usize,
    /// Rows whose accelerometer reading was used.
    pub accel_rows: usize,
    /// The reference that was given.
    pub reference: Option<ReferenceField>,
    /// Mean `|v - h|` when h3 was determined, nT (compare with F).
    pub earth_field_nt: Option<f64>,
    /// Mean dip seen after removing h, degrees, when h3 was determined and gravity is known.
    pub dip_seen_deg: Option<f64>,
    /// Sentences the report must carry (assumptions, ignored inputs, warnings).
    pub notes: Vec<String>,
}

/// The `[fit.magnetometer]` hard-iron part for the sensor file: plain numbers only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HardIronFitSummary {
    /// `"hard_iron"`.
    pub method: String,
    pub rows: usize,
    /// `"turn_angles"` or `"circle"`.
    pub circle_fit: String,
    pub turn_reversed: bool,
    /// `"from_dip"`, `"from_total_field"` or `"not_determined"`.
    pub axis3: String,
    pub arc_deg: f64,
    pub radius_nt: f64,
    pub residual_rms_nt: f64,
    pub condition_number: f64,
    pub accel_rows: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre_se_nt: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis3_se_nt: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field_nt: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dip_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub earth_field_nt: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dip_seen_deg: Option<f64>,
}

/// Why a turn cannot give the hard iron.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HardIronError {
    #[error(
        "the base calibration has no [magnetometer] section: fit the magnetometer on the rotary \
         table first (inclino calibrate rotary --sensor magnetometer)"
    )]
    NoMagnetometer,
    #[error("the base calibration of the {kind} cannot be used: {source}")]
    Base {
        kind: &'static str,
        source: CalibrationError,
    },
    #[error(
        "the turn has {given} reading(s): at least 4 are needed (better 8 or more over a full \
         360 deg turn about axis 3)"
    )]
    TooFewRows { given: usize },
    #[error("reading {row} (counting data rows from 1): {what} is not finite")]
    NotFinite { row: usize, what: &'static str },
    #[error(
        "turn_deg is given on {given} of {rows} readings (missing first at reading {first_missing}): \
         give it on every reading or on none"
    )]
    PartialTurnAngles {
        given: usize,
        rows: usize,
        first_missing: usize,
    },
    #[error(
        "the reference field must be a positive total field in nT and a finite dip in degrees \
         (got F = {field_nt}, dip = {dip_deg:?})"
    )]
    BadReference { field_nt: f64, dip_deg: Option<f64> },
    #[error(
        "the turn covers only {arc_deg:.0} deg; turn the sensor through at least 180 deg, \
         ideally 360"
    )]
    ArcTooShort { arc_deg: f64 },
    #[error(
        "the axis-1 and axis-2 readings do not trace a circle ({detail}): check that the \
         sensor was turned about its axis 3 during the readings"
    )]
    NotACircle { detail: String },
    #[error(
        "the circle radius ({radius_nt:.0} nT, the Earth field across axis 3) exceeds the \
         reference total field ({field_nt:.0} nT): check the reference field and the \
         magnetometer calibration"
    )]
    RadiusExceedsField { radius_nt: f64, field_nt: f64 },
    #[error(
        "the fit overflowed (the readings are too large for the arithmetic): check the units \
         and the columns of the input"
    )]
    Overflow,
}

/// The shortest turn accepted, degrees.
pub const MIN_ARC_DEG: f64 = 180.0;
/// Rounding allowance on `MIN_ARC_DEG` (a half turn measured about a fitted centre).
const ARC_SLACK_DEG: f64 = 1e-6;
/// The accelerometer gives axis 3 from the dip only when `rms(g3 / |g|)` exceeds this.
pub const MIN_AXIS3_GRAVITY: f64 = 0.1;

/// Fits the hard iron of the magnetometer from readings over a turn about axis 3.
pub fn fit_hard_iron(
    base: &SensorCalibration,
    rows: &[TurnRow],
    reference: Option<ReferenceField>,
) -> Result<HardIronFit, HardIronError> {
    let (mag, given) = checked_inputs(base, rows, reference)?;
    let n = rows.len();
    let mut notes = Vec::new();
    let v: Vec<Vec3> = {
        let inv = inverse(mag);
        let o = mag.offset_vector();
        rows.iter().map(|r| inv * (Vec3::from(r.m) - o)).collect()
    };
    if mag.hard_iron.is_some() {
        notes.push(
            "the hard iron already in the base calibration was ignored and is replaced".to_string(),
        );
    }
    let circle = turn_circle(&v, rows, given == n, &mut notes)?;
    let [h1, h2] = circle.centre;

    let gravity = body_gravity(base, rows, &mut notes);
    let (axis3, h3, axis3_se) = axis3_hard_iron(&v, &gravity, &circle, reference, &mut notes)?;
    let h = Vec3::new(h1, h2, h3);
    let finite = h.iter().all(|x| x.is_finite())
        && circle.radius.is_finite()
        && circle.residual_rms.is_finite()
        && circle.condition_number.is_finite()
        && circle
            .centre_se
            .is_none_or(|e| e.iter().all(|x| x.is_finite()))
        && axis3_se.is_none_or(f64::is_finite);
    if !finite {
        return Err(HardIronError::Overflow);
    }
    let (earth_field_nt, dip_seen_deg) = if axis3 == Axis3Method::NotDetermined {
        (None, None)
    } else {
        let mean_field = v.iter().map(|x| (x - h).norm()).sum::<f64>() / n as f64;
        let dip = (!gravity.is_empty()).then(|| {
            gravity
                .iter()
                .map(|(k, g)| {
                    let t = v[*k] - h;
                    (g.dot(&t) / (g.norm() * t.norm()))
                        .clamp(-1.0, 1.0)
                        .asin()
                        .to_degrees()
                })
                .sum::<f64>()
                / gravity.len() as f64
        });
        (Some(mean_field), dip)
    };

    Ok(HardIronFit {
        hard_iron: [h1, h2, h3],
        centre_se_nt: circle.centre_se,
        axis3_se_nt: axis3_se,
        axis3,
        circle: circle.method,
        turn_reversed: circle.reversed,
        radius_nt: circle.radius,
        residual_rms_nt: circle.residual_rms,
        condition_number: circle.condition_number,
        arc_deg: circle.arc_deg,
        rows: n,
        accel_rows: if axis3 == Axis3Method::FromDip {
            gravity.len()
        } else {
            0
        },
        reference,
        earth_field_nt,
        dip_seen_deg,
        notes,
    })
}

/// The circle the turn draws in the axis-1/axis-2 plane: with the turn angles where every
/// row gives one (refused under half a turn), else algebraically; checked to be a circle,
/// with notes where the readings stray from it or turn against the sighting angle.
fn turn_circle(
    v: &[Vec3],
    rows: &[TurnRow],
    with_angles: bool,
    notes: &mut Vec<String>,
) -> Result<Circle, HardIronError> {
    let circle = if with_angles {
        let psi: Vec<f64> = rows
            .iter()
            .map(|r| r.turn_deg.unwrap_or(0.0).to_radians())
            .collect();
        let arc_deg = arc_of(psi.iter().map(|p| p.to_degrees()));
        if arc_deg < MIN_ARC_DEG - ARC_SLACK_DEG {
            return Err(HardIronError::ArcTooShort { arc_deg });
        }
        fit_with_angles(v, &psi, arc_deg)?
    } else {
        fit_circle(v)?
    };
    let largest = v.iter().map(|x| x.norm()).fold(0.0, f64::max);
    if circle.radius.is_nan() || circle.radius <= 1e-6 * largest {
        return Err(HardIronError::NotACircle {
            detail: format!(
                "the circle radius is {:.3e} nT: the axis-1/axis-2 field did not change",
                circle.radius
            ),
        });
    }
    if circle.residual_rms > 0.05 * circle.radius {
        notes.push(format!(
            "the readings stray from the circle by {:.1} nT RMS ({:.1} % of its radius): the \
             sensor may have wobbled off axis 3, or the field changed during the turn",
            circle.residual_rms,
            100.0 * circle.residual_rms / circle.radius
        ));
    }
    if circle.reversed {
        notes.push(
            "turn_deg runs against the sighting angle (docs/math.md: turning increases phi); it was \
             fitted with that sense"
                .to_string(),
        );
    }
    Ok(circle)
}

/// The checks before any arithmetic: the base calibration, the reference, every cell of
/// every row and the turn angles given for all rows or none. Returns the magnetometer's
/// calibration and how many rows give `turn_deg`.
fn checked_inputs<'a>(
    base: &'a SensorCalibration,
    rows: &[TurnRow],
    reference: Option<ReferenceField>,
) -> Result<(&'a TriadCalibration, usize), HardIronError> {
    let mag = base
        .magnetometer
        .as_ref()
        .ok_or(HardIronError::NoMagnetometer)?;
    mag.validate(true).map_err(|source| HardIronError::Base {
        kind: TriadKind::Magnetometer.name(),
        source,
    })?;
    if let Some(acc) = &base.accelerometer {
        acc.validate(false).map_err(|source| HardIronError::Base {
            kind: TriadKind::Accelerometer.name(),
            source,
        })?;
    }
    if let Some(r) = reference {
        let ok = r.field_nt.is_finite() && r.field_nt > 0.0 && r.dip_deg.is_none_or(f64::is_finite);
        if !ok {
            return Err(HardIronError::BadReference {
                field_nt: r.field_nt,
                dip_deg: r.dip_deg,
            });
        }
    }
    for (k, r) in rows.iter().enumerate() {
        let row = k + 1;
        let names = [("m1", "a1"), ("m2", "a2"), ("m3", "a3")];
        for (j, (mn, an)) in names.iter().enumerate() {
            if !r.m[j].is_finite() {
                return Err(HardIronError::NotFinite { row, what: mn });
            }
            if let Some(a) = r.accel
                && !a[j].is_finite()
            {
                return Err(HardIronError::NotFinite { row, what: an });
            }
        }
        if let Some(t) = r.turn_deg
            && !t.is_finite()
        {
            return Err(HardIronError::NotFinite {
                row,
                what: "turn_deg",
            });
        }
    }
    let n = rows.len();
    if n < 4 {
        return Err(HardIronError::TooFewRows { given: n });
    }
    let given = rows.iter().filter(|r| r.turn_deg.is_some()).count();
    if given != 0 && given != n {
        let first_missing = rows
            .iter()
            .position(|r| r.turn_deg.is_none())
            .map_or(0, |k| k + 1);
        return Err(HardIronError::PartialTurnAngles {
            given,
            rows: n,
            first_missing,
        });
    }

    Ok((mag, given))
}

/// Gravity in the body for each row with accelerometer readings, where the base has an
/// accelerometer calibration (row index, g).
fn body_gravity(
    base: &SensorCalibration,
    rows: &[TurnRow],
    notes: &mut Vec<String>,
) -> Vec<(usize, Vec3)> {
    match &base.accelerometer {
        Some(acc) => {
            let inv = inverse(acc);
            let o = acc.offset_vector();
            rows.iter()
                .enumerate()
                .filter_map(|(k, r)| r.accel.map(|a| (k, inv * (Vec3::from(a) - o))))
                .filter(|(_, g)| g.norm() > 0.0)
                .collect()
        }
        None => {
            if rows.iter().any(|r| r.accel.is_some()) {
                notes.push(
                    "the accelerometer readings were ignored: the base calibration has no \
                     [accelerometer] section"
                        .to_string(),
                );
            }
            Vec::new()
        }
    }
}

/// Axis 3 of the hard iron, which a turn about it cannot show: from the dip with the
/// accelerometer where it can, else from the total field (the smaller of two roots), else
/// not determined. Returns the method, h3 and its standard error.
fn axis3_hard_iron(
    v: &[Vec3],
    gravity: &[(usize, Vec3)],
    circle: &Circle,
    reference: Option<ReferenceField>,
    notes: &mut Vec<String>,
) -> Result<(Axis3Method, f64, Option<f64>), HardIronError> {
    let n = v.len();
    let [h1, h2] = circle.centre;
    let mut axis3 = Axis3Method::NotDetermined;
    let mut h3 = 0.0;
    let mut axis3_se = None;
    if let Some(r) = reference {
        let f = r.field_nt;
        let mut from_dip = None;
        if let Some(dip_deg) = r.dip_deg {
            let share = if gravity.is_empty() {
                0.0
            } else {
                (gravity
                    .iter()
                    .map(|(_, g)| (g[2] / g.norm()).powi(2))
                    .sum::<f64>()
                    / gravity.len() as f64)
                    .sqrt()
            };
            if gravity.is_empty() {
                notes.push(
                    "the dip was given but no accelerometer readings could be used, so axis 3 \
                     came from the total field instead"
                        .to_string(),
                );
            } else if share <= MIN_AXIS3_GRAVITY {
                notes.push(format!(
                    "axis 3 was near the horizontal (rms g3/|g| = {share:.3}), where the dip \
                     says little about it, so axis 3 came from the total field instead"
                ));
            } else {
                from_dip = Some(axis3_from_dip(
                    v,
                    gravity,
                    [h1, h2],
                    f,
                    dip_deg.to_radians(),
                ));
            }
        }
        match from_dip {
            Some((value, se)) => {
                axis3 = Axis3Method::FromDip;
                h3 = value;
                axis3_se = se;
            }
            None => {
                if circle.radius > 1.02 * f {
                    return Err(HardIronError::RadiusExceedsField {
                        radius_nt: circle.radius,
                        field_nt: f,
                    });
                }
                let t3 = (f * f - circle.radius * circle.radius).max(0.0).sqrt();
                let m3 = v.iter().map(|x| x[2]).sum::<f64>() / n as f64;
                let (a, b) = (m3 - t3, m3 + t3);
                let (chosen, other) = if a.abs() <= b.abs() { (a, b) } else { (b, a) };
                axis3 = Axis3Method::FromTotalField;
                h3 = chosen;
                notes.push(format!(
                    "axis 3 from the total field assumes |h3| < |t3| (the hard iron along axis 3 \
                     is smaller than the Earth field along it, here {t3:.0} nT); the other \
                     solution would be h3 = {other:.1} nT"
                ));
                if t3 < 0.1 * f {
                    notes.push(
                        "the Earth field along axis 3 is small here, so its sign, and h3, are \
                         poorly determined: give the dip and accelerometer readings, or turn \
                         with axis 3 closer to the field"
                            .to_string(),
                    );
                }
                // Spread of v3 over the turn and the radius uncertainty, first order.
                let var3 = v.iter().map(|x| (x[2] - m3).powi(2)).sum::<f64>() / (n as f64 - 1.0);
                axis3_se = circle.radius_se.and_then(|sr| {
                    (t3 > 0.01 * f)
                        .then(|| (var3 / n as f64 + (circle.radius / t3 * sr).powi(2)).sqrt())
                });
            }
        }
    } else {
        notes.push(
            "axis 3 was not determined (no reference field given): h3 is set to 0; give the \
             total field (and the dip, with accelerometer readings) to determine it"
                .to_string(),
        );
    }

    Ok((axis3, h3, axis3_se))
}

/// S^-1 of a validated triad (validation guarantees it exists).
fn inverse(t: &TriadCalibration) -> Mat3 {
    t.sensitivity().try_inverse().unwrap_or_else(Mat3::identity)
}

/// Angular span of a set of angles (degrees): 360 minus the largest gap between neighbours.
fn arc_of(angles_deg: impl Iterator<Item = f64>) -> f64 {
    let mut a: Vec<f64> = angles_deg.map(wrap_360).collect();
    a.sort_by(f64::total_cmp);
    let (Some(&first), Some(&last)) = (a.first(), a.last()) else {
        return 0.0;
    };
    let largest_gap = a
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(first + 360.0 - last, f64::max);
    360.0 - largest_gap
}

struct Circle {
    method: CircleMethod,
    centre: [f64; 2],
    centre_se: Option<[f64; 2]>,
    radius: f64,
    radius_se: Option<f64>,
    residual_rms: f64,
    condition_number: f64,
    arc_deg: f64,
    reversed: bool,
}

/// Linear LS `v1 = h1 + c cos psi + s sin psi, v2 = h2 - c sin psi + s cos psi`, in both
/// senses of psi; the better one wins.
fn fit_with_angles(v: &[Vec3], psi: &[f64], arc_deg: f64) -> Result<Circle, HardIronError> {
    let n = v.len();
    let solve_sense = |sense: f64| {
        let mut a = DMatrix::<f64>::zeros(2 * n, 4);
        let mut y = DVector::<f64>::zeros(2 * n);
        for k in 0..n {
            let (s, c) = (sense * psi[k]).sin_cos();
            a[(2 * k, 0)] = 1.0;
            a[(2 * k, 2)] = c;
            a[(2 * k, 3)] = s;
            y[2 * k] = v[k][0];
            a[(2 * k + 1, 1)] = 1.0;
            a[(2 * k + 1, 2)] = -s;
            a[(2 * k + 1, 3)] = c;
            y[2 * k + 1] = v[k][1];
        }
        lsq::solve(&a, &y)
    };
    let forward = solve_sense(1.0);
    let backward = solve_sense(-1.0);
    let (fit, reversed) = match (forward, backward) {
        (Ok(f), Ok(b)) => {
            if b.residuals.norm_squared() < 0.25 * f.residuals.norm_squared() {
                (b, true)
            } else {
                (f, false)
            }
        }
        (Ok(f), Err(_)) => (f, false),
        (Err(_), Ok(b)) => (b, true),
        (Err(e), Err(_)) => return Err(not_a_circle(e)),
    };
    let p = &fit.params;
    let radius = p[2].hypot(p[3]);
    let se = fit.std_errors();
    let radius_se = fit.covariance.as_ref().and_then(|c| {
        (radius > 0.0).then(|| {
            let var =
                (p[2] * p[2] * c[(2, 2)] + p[3] * p[3] * c[(3, 3)] + 2.0 * p[2] * p[3] * c[(2, 3)])
                    / (radius * radius);
            var.max(0.0).sqrt()
        })
    });
    Ok(Circle {
        method: CircleMethod::TurnAngles,
        centre: [p[0], p[1]],
        centre_se: se.map(|s| [s[0], s[1]]),
        radius,
        radius_se,
        residual_rms: (fit.residuals.norm_squared() / n as f64).sqrt(),
        condition_number: fit.condition_number,
        arc_deg,
        reversed,
    })
}

/// Algebraic (Kasa) fit of `x^2 + y^2 = A x + B y + C` on the centred readings.
fn fit_circle(v: &[Vec3]) -> Result<Circle, HardIronError> {
    let n = v.len();
    let mx = v.iter().map(|p| p[0]).sum::<f64>() / n as f64;
    let my = v.iter().map(|p| p[1]).sum::<f64>() / n as f64;
    let mut a = DMatrix::<f64>::zeros(n, 3);
    let mut y = DVector::<f64>::zeros(n);
    for (k, p) in v.iter().enumerate() {
        let (x, z) = (p[0] - mx, p[1] - my);
        a[(k, 0)] = x;
        a[(k, 1)] = z;
        a[(k, 2)] = 1.0;
        y[k] = x * x + z * z;
    }
    let fit = lsq::solve(&a, &y).map_err(not_a_circle)?;
    let (ca, cb) = (fit.params[0] / 2.0, fit.params[1] / 2.0);
    let r2 = fit.params[2] + ca * ca + cb * cb;
    if r2.is_nan() || r2 <= 0.0 {
        return Err(HardIronError::NotACircle {
            detail: "the fitted circle has no real radius".to_string(),
        });
    }
    let radius = r2.sqrt();
    let centre = [mx + ca, my + cb];
    let distances: Vec<f64> = v
        .iter()
        .map(|p| (p[0] - centre[0]).hypot(p[1] - centre[1]) - radius)
        .collect();
    let rss: f64 = distances.iter().map(|d| d * d).sum();
    let arc_deg = arc_of(
        v.iter()
            .map(|p| (p[1] - centre[1]).atan2(p[0] - centre[0]).to_degrees()),
    );
    if arc_deg < MIN_ARC_DEG - ARC_SLACK_DEG {
        return Err(HardIronError::ArcTooShort { arc_deg });
    }
    let se = fit.std_errors();
    Ok(Circle {
        method: CircleMethod::Circle,
        centre,
        centre_se: se.map(|s| [s[0] / 2.0, s[1] / 2.0]),
        radius,
        radius_se: (n > 3).then(|| (rss / (n as f64 - 3.0) / n as f64).sqrt()),
        residual_rms: (rss / n as f64).sqrt(),
        condition_number: fit.condition_number,
        arc_deg,
        reversed: false,
    })
}

fn not_a_circle(e: LsqError) -> HardIronError {
    match e {
        LsqError::Degenerate {
            condition_number, ..
        } => HardIronError::NotACircle {
            detail: format!(
                "the readings are all alike or lie on a line; condition number \
                 {condition_number:.3e}"
            ),
        },
        LsqError::TooFewRows { rows, params } => HardIronError::NotACircle {
            detail: format!("{rows} readings for {params} unknowns"),
        },
        LsqError::NotFinite => HardIronError::Overflow,
    }
}

/// `h3` from `g . (v - h) = |g| F sin I` over the rows with gravity, as least squares in
/// `h3` (each row weighs by `g3^2`); with its standard error when there are two rows or more.
fn axis3_from_dip(
    v: &[Vec3],
    gravity: &[(usize, Vec3)],
    centre: [f64; 2],
    f: f64,
    dip: f64,
) -> (f64, Option<f64>) {
    let fs = f * dip.sin();
    let ys: Vec<(f64, f64)> = gravity
        .iter()
        .map(|(k, g)| {
            let t = v[*k];
            let y =
                g[0] * (t[0] - centre[0]) + g[1] * (t[1] - centre[1]) + g[2] * t[2] - g.norm() * fs;
            (g[2], y)
        })
        .collect();
    let sgg: f64 = ys.iter().map(|(g3, _)| g3 * g3).sum();
    let h3 = ys.iter().map(|(g3, y)| g3 * y).sum::<f64>() / sgg;
    let m = ys.len();
    let se = (m > 1).then(|| {
        let rss: f64 = ys.iter().map(|(g3, y)| (y - g3 * h3).powi(2)).sum();
        (rss / (m as f64 - 1.0) / sgg).sqrt()
    });
    (h3, se)
}

impl HardIronFit {
    /// `base` with this hard iron.
    pub fn apply_to(&self, base: &TriadCalibration) -> TriadCalibration {
        TriadCalibration {
            hard_iron: Some(self.hard_iron),
            ..base.clone()
        }
    }

    /// A readable multi-line report for the technician.
    pub fn report(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "hard-iron fit of the magnetometer from a turn about axis 3: {} readings covering {:.0} \
             deg ({})",
            self.rows,
            self.arc_deg,
            match self.circle {
                CircleMethod::TurnAngles => "circle fitted with the given turn angles",
                CircleMethod::Circle => "circle fitted without turn angles",
            }
        );
        let h = self.hard_iron;
        let se12 = |i: usize| {
            self.centre_se_nt
                .map(|e| format!(" ± {:.1}", e[i]))
                .unwrap_or_default()
        };
        let se3 = self
            .axis3_se_nt
            .map(|e| format!(" ± {e:.1}"))
            .unwrap_or_default();
        let _ = writeln!(
            s,
            "  hard iron h = [{:.2}{}, {:.2}{}, {:.2}{}] nT (body axes 1, 2, 3)",
            h[0],
            se12(0),
            h[1],
            se12(1),
            h[2],
            se3
        );
        let _ = writeln!(
            s,
            "  circle radius (Earth field across axis 3) {:.2} nT; residual RMS {:.3} nT; \
             condition number {:.3}",
            self.radius_nt, self.residual_rms_nt, self.condition_number
        );
        let axis3 = match (self.axis3, self.reference) {
            (
                Axis3Method::FromDip,
                Some(ReferenceField {
                    field_nt,
                    dip_deg: Some(dip),
                }),
            ) => format!(
                "axis 3 from the dip: g . T = |g| F sin I with F = {field_nt} nT and dip {dip} \
                 deg, over {} accelerometer readings",
                self.accel_rows
            ),
            (Axis3Method::FromTotalField, Some(r)) => format!(
                "axis 3 from the total field F = {} nT: t3 = +-sqrt(F^2 - r^2), the sign giving \
                 the smaller |h3| (see the note)",
                r.field_nt
            ),
            _ => "axis 3 not determined: h3 = 0".to_string(),
        };
        let _ = writeln!(s, "  {axis3}");
        if let Some(f) = self.earth_field_nt {
            let _ = write!(s, "  check: Earth field after removing h {f:.1} nT");
            if let Some(r) = self.reference {
                let _ = write!(s, " (reference {} nT)", r.field_nt);
            }
            if let Some(d) = self.dip_seen_deg {
                let _ = write!(s, "; dip seen {d:.3} deg");
                if let Some(rd) = self.reference.and_then(|r| r.dip_deg) {
                    let _ = write!(s, " (reference {rd} deg)");
                }
            }
            let _ = writeln!(s);
        }
        for note in &self.notes {
            let _ = writeln!(s, "  note: {note}");
        }
        s
    }

    /// The flat table for the sensor file.
    pub fn summary(&self) -> HardIronFitSummary {
        HardIronFitSummary {
            method: "hard_iron".to_string(),
            rows: self.rows,
            circle_fit: self.circle.name().to_string(),
            turn_reversed: self.turn_reversed,
            axis3: self.axis3.name().to_string(),
            arc_deg: self.arc_deg,
            radius_nt: self.radius_nt,
            residual_rms_nt: self.residual_rms_nt,
            condition_number: self.condition_number,
            accel_rows: self.accel_rows,
            centre_se_nt: self.centre_se_nt,
            axis3_se_nt: self.axis3_se_nt,
            field_nt: self.reference.map(|r| r.field_nt),
            dip_deg: self.reference.and_then(|r| r.dip_deg),
            earth_field_nt: self.earth_field_nt,
            dip_seen_deg: self.dip_seen_deg,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::Orientation;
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
        fn gauss(&mut self) -> f64 {
            let u1 = self.next_f64().max(1e-300);
            let u2 = self.next_f64();
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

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

    /// A hard iron of random direction and size up to `max` of F.
    fn random_hard_iron(rng: &mut Rng, max: f64) -> [f64; 3] {
        let d = Vec3::new(rng.gauss(), rng.gauss(), rng.gauss()).normalize()
            * rng.uniform(0.0, max)
            * F;
        [d[0], d[1], d[2]]
    }

    /// Turn angles over a full turn at unequal steps.
    fn uneven_turn(rng: &mut Rng, count: usize, span: f64) -> Vec<f64> {
        let step = span / count as f64;
        (0..count)
            .map(|k| step * (k as f64 + rng.uniform(-0.4, 0.4)))
            .collect()
    }

    struct Setup {
        mag: TriadCalibration,
        acc: TriadCalibration,
        h: [f64; 3],
        azimuth: f64,
        zenith: f64,
        sighting0: f64,
    }

    fn setup(rng: &mut Rng, zenith_max: f64) -> Setup {
        let amp_m = rng.uniform(0.1, 2.0);
        let amp_a = rng.uniform(0.5, 3.0);
        Setup {
            mag: random_triad(rng, amp_m, F),
            acc: random_triad(rng, amp_a, 1.0),
            h: random_hard_iron(rng, 0.2),
            azimuth: rng.uniform(0.0, 360.0),
            zenith: rng.uniform(0.0, zenith_max),
            sighting0: rng.uniform(0.0, 360.0),
        }
    }

    /// Readings over the turn from the forward model: `m = o + S (t_earth + h)`, `a = o_a + S_a g`.
    fn turn(s: &Setup, turns: &[f64], with_angles: bool, with_accel: bool) -> Vec<TurnRow> {
        let truth = TriadCalibration {
            hard_iron: Some(s.h),
            ..s.mag.clone()
        };
        let t = field_fixed(F, DIP_DEG.to_radians());
        turns
            .iter()
            .map(|&psi| {
                let o = Orientation::from_deg(s.azimuth, s.zenith, s.sighting0 + psi);
                let m = truth.forward(&o.to_body(&t));
                let a = s.acc.forward(&o.to_body(&gravity_fixed(1.0)));
                TurnRow {
                    m: [m[0], m[1], m[2]],
                    turn_deg: with_angles.then_some(psi),
                    accel: with_accel.then_some([a[0], a[1], a[2]]),
                }
            })
            .collect()
    }

    /// The base the fit starts from: the rotary-table calibrations, with a stale hard iron that
    /// the fit must ignore.
    fn base_of(s: &Setup) -> SensorCalibration {
        SensorCalibration {
            kind: Default::default(),
            magnetometer: Some(TriadCalibration {
                hard_iron: Some([1234.0, -987.0, 555.0]),
                ..s.mag.clone()
            }),
            accelerometer: Some(s.acc.clone()),
            ..Default::default()
        }
    }

    fn reference(dip: bool) -> Option<ReferenceField> {
        Some(ReferenceField {
            field_nt: F,
            dip_deg: dip.then_some(DIP_DEG),
        })
    }

    fn assert_h(fit: &HardIronFit, h: &[f64; 3], axes: usize) {
        for (i, (got, want)) in fit.hard_iron.iter().zip(h).take(axes).enumerate() {
            assert!(
                (got - want).abs() <= 1e-9 * F,
                "h{}: {got} vs {want}",
                i + 1
            );
        }
    }

    /// The azimuth of fresh orientations, corrected with the fitted hard iron, matches.
    fn assert_azimuths(s: &Setup, fit: &HardIronFit, rng: &mut Rng) {
        let truth = TriadCalibration {
            hard_iron: Some(s.h),
            ..s.mag.clone()
        };
        let corrected = fit.apply_to(&s.mag);
        let inv = corrected.sensitivity().try_inverse().unwrap();
        let t = field_fixed(F, DIP_DEG.to_radians());
        for _ in 0..10 {
            let o = Orientation::from_deg(
                rng.uniform(0.0, 360.0),
                rng.uniform(3.0, 177.0),
                rng.uniform(0.0, 360.0),
            );
            let u = truth.forward(&o.to_body(&t));
            let v = inv * (u - corrected.offset_vector()) - Vec3::from(fit.hard_iron);
            let a = angles(&o.to_body(&gravity_fixed(1.0)), Some(&v));
            let d = wrap_two_pi(a.azimuth_rad.unwrap() - o.azimuth_rad).to_degrees();
            assert!(d.min(360.0 - d) < 1e-6, "azimuth off by {d} deg");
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
            raw in proptest::collection::vec(
                (any_number(), any_number(), any_number(), proptest::option::of(any_number()), proptest::option::of((any_number(), any_number(), any_number()))),
                0..12,
            ),
            same_angles in any::<bool>(),
            reference in proptest::option::of((any_number(), proptest::option::of(any_number()))),
        ) {
            let rows: Vec<TurnRow> = raw
                .iter()
                .map(|&(m1, m2, m3, t, a)| TurnRow {
                    m: [m1 * 100.0, m2 * 100.0, m3 * 100.0],
                    turn_deg: if same_angles { Some(t.unwrap_or(0.0)) } else { t },
                    accel: a.map(|a| [a.0, a.1, a.2]),
                })
                .collect();
            let base = SensorCalibration {
                kind: Default::default(),
                magnetometer: Some(TriadCalibration::default()),
                accelerometer: Some(TriadCalibration::default()),
                ..Default::default()
            };
            let reference = reference.map(|(f, d)| ReferenceField { field_nt: f * 200.0, dip_deg: d });
            if let Ok(fit) = fit_hard_iron(&base, &rows, reference) {
                prop_assert!(fit.hard_iron.iter().all(|v| v.is_finite()));
                prop_assert!(fit.radius_nt.is_finite() && fit.residual_rms_nt.is_finite());
                let _ = fit.report();
            }
        }

        /// With the accelerometer and the dip, at any zenith up to 80 deg: all three components
        /// of h back to 1e-9 F, with and without turn angles, and azimuths to 1e-6 deg.
        #[test]
        fn hard_iron_from_the_dip_is_recovered(seed in any::<u64>(), count in 5usize..16, reversed in any::<bool>()) {
            let mut rng = Rng(seed | 1);
            let s = setup(&mut rng, 80.0);
            let turns = uneven_turn(&mut rng, count, 360.0);
            let mut rows = turn(&s, &turns, true, true);
            if reversed {
                for r in &mut rows { r.turn_deg = r.turn_deg.map(|t| -t); }
            }
            let base = base_of(&s);
            let fit = fit_hard_iron(&base, &rows, reference(true)).unwrap();
            prop_assert_eq!(fit.axis3, Axis3Method::FromDip);
            prop_assert_eq!(fit.circle, CircleMethod::TurnAngles);
            prop_assert_eq!(fit.turn_reversed, reversed);
            assert_h(&fit, &s.h, 3);
            prop_assert!(fit.residual_rms_nt < 1e-6);
            prop_assert!((fit.earth_field_nt.unwrap() - F).abs() < 1e-6);
            prop_assert!((fit.dip_seen_deg.unwrap() - DIP_DEG).abs() < 1e-9);
            assert_azimuths(&s, &fit, &mut rng);

            let rows = turn(&s, &turns, false, true);
            let fit = fit_hard_iron(&base, &rows, reference(true)).unwrap();
            prop_assert_eq!(fit.circle, CircleMethod::Circle);
            assert_h(&fit, &s.h, 3);
            assert_azimuths(&s, &fit, &mut rng);
        }

        /// Without the accelerometer, the total field gives axis 3 while |h3| < |t3|
        /// (zenith up to 30 deg keeps t3 above 0.58 F; |h| is at most 0.2 F).
        #[test]
        fn hard_iron_from_the_total_field_is_recovered(seed in any::<u64>(), count in 4usize..16, angles_given in any::<bool>()) {
            let mut rng = Rng(seed | 1);
            let s = setup(&mut rng, 30.0);
            let turns = uneven_turn(&mut rng, count, 360.0);
            let rows = turn(&s, &turns, angles_given, false);
            let fit = fit_hard_iron(&base_of(&s), &rows, reference(false)).unwrap();
            prop_assert_eq!(fit.axis3, Axis3Method::FromTotalField);
            assert_h(&fit, &s.h, 3);
            assert_azimuths(&s, &fit, &mut rng);
            prop_assert!(fit.report().contains("assumes |h3| < |t3|"));
        }
    }

    #[test]
    fn without_a_reference_axis_3_is_not_determined() {
        let mut rng = Rng(77);
        let s = setup(&mut rng, 40.0);
        let turns = uneven_turn(&mut rng, 9, 360.0);
        let rows = turn(&s, &turns, true, true);
        let fit = fit_hard_iron(&base_of(&s), &rows, None).unwrap();
        assert_eq!(fit.axis3, Axis3Method::NotDetermined);
        assert_h(&fit, &s.h, 2);
        assert_eq!(fit.hard_iron[2], 0.0);
        let r = fit.report();
        assert!(
            r.contains("axis 3 not determined") && r.contains("h3 is set to 0"),
            "{r}"
        );
        assert!(
            r.contains("already in the base calibration was ignored"),
            "{r}"
        );
        assert_eq!(fit.summary().axis3, "not_determined");
        assert!(fit.summary().axis3_se_nt.is_none());
    }

    #[test]
    fn a_horizontal_axis_3_falls_back_to_the_total_field() {
        let mut rng = Rng(78);
        let mut s = setup(&mut rng, 1.0);
        // Axis 3 horizontal, pointing 20 deg from magnetic north: t3 = F cos I cos 20 deg = 0.38 F.
        s.zenith = 90.0;
        s.azimuth = 20.0;
        s.h = [3000.0, -4000.0, 2500.0];
        let turns = uneven_turn(&mut rng, 10, 360.0);
        let rows = turn(&s, &turns, true, true);
        let fit = fit_hard_iron(&base_of(&s), &rows, reference(true)).unwrap();
        assert_eq!(fit.axis3, Axis3Method::FromTotalField);
        assert_h(&fit, &s.h, 3);
        assert!(
            fit.report().contains("near the horizontal"),
            "{}",
            fit.report()
        );
    }

    #[test]
    fn short_turns_are_refused() {
        let mut rng = Rng(79);
        let s = setup(&mut rng, 20.0);
        let turns: Vec<f64> = (0..8).map(|k| k as f64 * 40.0 / 7.0).collect();
        for with_angles in [true, false] {
            let rows = turn(&s, &turns, with_angles, false);
            let e = fit_hard_iron(&base_of(&s), &rows, reference(false)).unwrap_err();
            let m = e.to_string();
            assert!(m.contains("the turn covers only 40 deg"), "{m}");
            assert!(m.contains("at least 180 deg, ideally 360"), "{m}");
        }
        // Half a turn is enough.
        let turns: Vec<f64> = (0..7).map(|k| k as f64 * 30.0).collect();
        let rows = turn(&s, &turns, false, false);
        assert!(fit_hard_iron(&base_of(&s), &rows, reference(false)).is_ok());
    }

    #[test]
    fn bad_inputs_are_refused() {
        let mut rng = Rng(80);
        let s = setup(&mut rng, 20.0);
        let turns = uneven_turn(&mut rng, 8, 360.0);
        let mut rows = turn(&s, &turns, true, true);
        let base = base_of(&s);
        assert_eq!(
            fit_hard_iron(&base, &rows[..3], None),
            Err(HardIronError::TooFewRows { given: 3 })
        );
        assert_eq!(
            fit_hard_iron(&SensorCalibration::default(), &rows, None),
            Err(HardIronError::NoMagnetometer)
        );
        rows[2].turn_deg = None;
        let e = fit_hard_iron(&base, &rows, None).unwrap_err();
        assert!(
            e.to_string()
                .contains("turn_deg is given on 7 of 8 readings"),
            "{e}"
        );
        rows[2].turn_deg = Some(f64::NAN);
        assert_eq!(
            fit_hard_iron(&base, &rows, None),
            Err(HardIronError::NotFinite {
                row: 3,
                what: "turn_deg"
            })
        );
        rows[2].turn_deg = Some(10.0);
        rows[5].m[1] = f64::INFINITY;
        assert_eq!(
            fit_hard_iron(&base, &rows, None),
            Err(HardIronError::NotFinite { row: 6, what: "m2" })
        );
        rows[5].m[1] = 0.0;
        let bad = Some(ReferenceField {
            field_nt: -1.0,
            dip_deg: None,
        });
        assert!(matches!(
            fit_hard_iron(&base, &rows, bad),
            Err(HardIronError::BadReference { .. })
        ));
        // A sensor that was not turned.
        let still = vec![rows[0]; 6];
        let still: Vec<TurnRow> = still
            .into_iter()
            .map(|r| TurnRow {
                turn_deg: None,
                ..r
            })
            .collect();
        let e = fit_hard_iron(&base, &still, None).unwrap_err();
        assert!(matches!(e, HardIronError::NotACircle { .. }), "{e}");
        // A reference field smaller than the circle.
        let rows = turn(&s, &turns, true, false);
        let small = Some(ReferenceField {
            field_nt: 1000.0,
            dip_deg: None,
        });
        assert!(matches!(
            fit_hard_iron(&base, &rows, small),
            Err(HardIronError::RadiusExceedsField { .. })
        ));
    }

    #[test]
    fn accelerometer_readings_without_an_accelerometer_section_are_ignored_and_said() {
        let mut rng = Rng(81);
        let s = setup(&mut rng, 20.0);
        let turns = uneven_turn(&mut rng, 8, 360.0);
        let rows = turn(&s, &turns, true, true);
        let mut base = base_of(&s);
        base.accelerometer = None;
        let fit = fit_hard_iron(&base, &rows, reference(true)).unwrap();
        assert_eq!(fit.axis3, Axis3Method::FromTotalField);
        assert!(
            fit.report().contains("accelerometer readings were ignored"),
            "{}",
            fit.report()
        );
    }

    /// With noise on the magnetometer, the errors of h must match the reported standard errors.
    #[test]
    fn standard_errors_describe_the_noise() {
        let mut rng = Rng(0xfeed_beef_1234_5679);
        let (mut sum_sq, mut count) = (0.0, 0usize);
        for trial in 0..60 {
            let mut s = setup(&mut rng, 10.0);
            s.mag.matrix = [[1.0, 0.01, 0.0], [0.0, 0.98, -0.02], [0.01, 0.0, 1.02]];
            let turns = uneven_turn(&mut rng, 24, 360.0);
            let sigma = 20.0;
            let with_angles = trial % 2 == 0;
            let mut rows = turn(&s, &turns, with_angles, true);
            for r in &mut rows {
                for m in &mut r.m {
                    *m += sigma * rng.gauss();
                }
            }
            let fit = fit_hard_iron(&base_of(&s), &rows, reference(true)).unwrap();
            let se = fit.centre_se_nt.unwrap();
            let mut zs = vec![
                (fit.hard_iron[0] - s.h[0]) / se[0],
                (fit.hard_iron[1] - s.h[1]) / se[1],
            ];
            zs.push((fit.hard_iron[2] - s.h[2]) / fit.axis3_se_nt.unwrap());
            for z in zs {
                assert!(z.abs() < 5.0, "trial {trial}: {z} sigma");
                sum_sq += z * z;
                count += 1;
            }
        }
        let mean = sum_sq / count as f64;
        assert!(
            (0.6..1.5).contains(&mean),
            "mean squared normalised error {mean}"
        );
    }

    #[test]
    fn arcs_are_measured_over_the_largest_gap() {
        assert!((arc_of([0.0, 90.0, 180.0, 270.0].into_iter()) - 270.0).abs() < 1e-12);
        assert!((arc_of([350.0, 10.0, 30.0].into_iter()) - 40.0).abs() < 1e-9);
        assert!((arc_of([0.0, 360.0, 720.0].into_iter())).abs() < 1e-12);
    }
}
