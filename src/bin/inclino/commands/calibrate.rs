//! `inclino calibrate rotary|thermal|hard-iron|deviation`: read a run, fit, write the sensor
//! file (with a `[fit.<method>...]` report table) and print a readable report.

use std::path::{Path, PathBuf};

use inclino_deviation::soft_iron;
use inclino_deviation::{DeviationPair, ReferenceField, TurnRow, fit_deviation, fit_hard_iron};
use inclino_misalignment::field::{FieldReference, LogSample, StillRule, fit_field};
use inclino_misalignment::{RotaryPosition, fit_rotary};
use inclino_sdk::model::{self, Vec3};
use inclino_sdk::{TriadCalibration, TriadKind};
use inclino_temperature::{ThermalRow, fit_thermal};
use serde::Serialize;

use crate::cli::{CalibrateCommand, ReferenceArgs};
use inclino::sensor_file::{self, SensorDocument, SensorFileError};
use inclino::table::{TableError, TableReader};

#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error(transparent)]
    Input(#[from] TableError),
    #[error(transparent)]
    Sensor(#[from] SensorFileError),
    #[error("{0}")]
    Usage(String),
    #[error("{path}: {message}")]
    Fit { path: PathBuf, message: String },
    #[error("{path}: the base file has no [{section}] section to build on")]
    NoBase {
        path: PathBuf,
        section: &'static str,
    },
}

/// Runs one calibrate command; returns the report to print.
pub fn run(command: CalibrateCommand) -> Result<String, CalibrateError> {
    match command {
        CalibrateCommand::Rotary {
            sensor,
            input,
            output,
            base,
            serial,
            reference,
        } => rotary(
            sensor.into(),
            &input,
            &output,
            base.as_deref(),
            serial,
            &reference,
        ),
        CalibrateCommand::Thermal {
            sensor,
            input,
            base,
            output,
            reference_c,
            reference,
        } => thermal(
            sensor.into(),
            &input,
            &base,
            &output,
            reference_c,
            &reference,
        ),
        CalibrateCommand::HardIron {
            input,
            base,
            output,
            field,
            dip,
            soft_iron,
        } => hard_iron(&input, &base, &output, field, dip, soft_iron),
        CalibrateCommand::Deviation {
            input,
            base,
            output,
        } => deviation(&input, &base, &output),
        CalibrateCommand::Field {
            input,
            base,
            output,
            serial,
            gravity,
            field: field_nt,
            dip,
            window,
            threshold,
        } => field(
            &input,
            base.as_deref(),
            &output,
            serial,
            FieldReference { gravity, field_nt },
            dip,
            StillRule { window, threshold },
        ),
    }
}

/// The reference vector in the fixed frame for a triad kind.
pub fn reference_vector(kind: TriadKind, r: &ReferenceArgs) -> Result<Vec3, CalibrateError> {
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(CalibrateError::Usage(format!(
                "--{name} {v}: give a positive number"
            )))
        }
    };
    match kind {
        TriadKind::Accelerometer => Ok(model::gravity_fixed(positive(
            "field",
            r.field.unwrap_or(1.0),
        )?)),
        TriadKind::Magnetometer => {
            let (Some(f), Some(dip)) = (r.field, r.dip) else {
                return Err(CalibrateError::Usage(
                    "a magnetometer run needs the table's field: --field NT --dip DEG \
                     (`inclino field` gives them from WMM)"
                        .into(),
                ));
            };
            if !(-90.0..=90.0).contains(&dip) {
                return Err(CalibrateError::Usage(format!(
                    "--dip {dip} is outside [-90, 90]"
                )));
            }
            Ok(model::field_fixed(positive("field", f)?, dip.to_radians()))
        }
        TriadKind::Gyro => {
            let Some(lat) = r.lat else {
                return Err(CalibrateError::Usage(
                    "a gyro run needs the table's latitude: --lat DEG".into(),
                ));
            };
            if !(-90.0..=90.0).contains(&lat) {
                return Err(CalibrateError::Usage(format!(
                    "--lat {lat} is outside [-90, 90]"
                )));
            }
            let rate = positive("field", r.field.unwrap_or(model::EARTH_RATE_DEG_PER_H))?;
            Ok(model::earth_rate_fixed(lat.to_radians()) * (rate / model::EARTH_RATE_DEG_PER_H))
        }
    }
}

/// Table-position columns shared by rotary and thermal runs.
struct PositionColumns {
    sighting: usize,
    zenith: usize,
    azimuth: Option<usize>,
    u: [usize; 3],
    temp: Option<usize>,
}

fn position_columns(
    t: &TableReader,
    kind: TriadKind,
    temp_required: bool,
) -> Result<PositionColumns, TableError> {
    t.refuse_unknown_columns(&[
        "sighting_deg",
        "zenith_deg",
        "azimuth_deg",
        "u1",
        "u2",
        "u3",
        "temp_c",
    ])?;
    let azimuth = if kind == TriadKind::Accelerometer {
        t.column("azimuth_deg")?
    } else {
        Some(t.required_column("azimuth_deg")?)
    };
    Ok(PositionColumns {
        sighting: t.required_column("sighting_deg")?,
        zenith: t.required_column("zenith_deg")?,
        azimuth,
        u: [
            t.required_column("u1")?,
            t.required_column("u2")?,
            t.required_column("u3")?,
        ],
        temp: if temp_required {
            Some(t.required_column("temp_c")?)
        } else {
            t.column("temp_c")?
        },
    })
}

struct PositionRow {
    sighting_deg: f64,
    zenith_deg: f64,
    azimuth_deg: f64,
    u: [f64; 3],
    temp_c: Option<f64>,
}

fn read_positions(
    path: &Path,
    kind: TriadKind,
    temp_required: bool,
) -> Result<Vec<PositionRow>, TableError> {
    let mut t = TableReader::open(path)?;
    let c = position_columns(&t, kind, temp_required)?;
    let mut rows = Vec::new();
    while t.next_row()? {
        rows.push(PositionRow {
            sighting_deg: t.number(c.sighting)?,
            zenith_deg: t.number(c.zenith)?,
            azimuth_deg: match c.azimuth {
                Some(a) => t.number(a)?,
                None => 0.0,
            },
            u: [t.number(c.u[0])?, t.number(c.u[1])?, t.number(c.u[2])?],
            temp_c: match c.temp {
                Some(col) => Some(t.number(col)?),
                None => None,
            },
        });
    }
    Ok(rows)
}

fn load_or_new(
    base: Option<&Path>,
    serial: Option<String>,
) -> Result<SensorDocument, CalibrateError> {
    let mut doc = match base {
        Some(p) => sensor_file::load(p)?,
        None => SensorDocument::default(),
    };
    if serial.is_some() {
        doc.calibration.serial = serial;
    }
    Ok(doc)
}

/// Puts a fit report under `[fit.<method>]` or `[fit.<method>.<kind>]`.
fn record_fit<S: Serialize>(
    doc: &mut SensorDocument,
    method: &str,
    kind: Option<TriadKind>,
    summary: &S,
) {
    let value = toml::Value::try_from(summary).unwrap_or_else(|e| {
        toml::Value::String(format!("the fit report could not be recorded: {e}"))
    });
    match kind {
        None => {
            doc.fit.insert(method.into(), value);
        }
        Some(kind) => {
            let entry = doc
                .fit
                .entry(method.to_string())
                .or_insert_with(|| toml::Value::Table(Default::default()));
            if !entry.is_table() {
                *entry = toml::Value::Table(Default::default());
            }
            if let Some(t) = entry.as_table_mut() {
                t.insert(kind.name().into(), value);
            }
        }
    }
}

fn finish(doc: &SensorDocument, output: &Path, report: String) -> Result<String, CalibrateError> {
    // The written file must load as it will at run time.
    doc.calibration
        .validate()
        .map_err(|(kind, e)| CalibrateError::Fit {
            path: output.to_owned(),
            message: format!("the fitted [{}] is not usable: {e}", kind.name()),
        })?;
    sensor_file::save(output, doc)?;
    Ok(format!("{report}\nwrote {}\n", output.display()))
}

fn fit_error(path: &Path, e: impl std::fmt::Display) -> CalibrateError {
    CalibrateError::Fit {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

fn rotary(
    kind: TriadKind,
    input: &Path,
    output: &Path,
    base: Option<&Path>,
    serial: Option<String>,
    reference: &ReferenceArgs,
) -> Result<String, CalibrateError> {
    let reference_fixed = reference_vector(kind, reference)?;
    let rows = read_positions(input, kind, false)?;
    let positions: Vec<RotaryPosition> = rows
        .iter()
        .map(|r| RotaryPosition {
            sighting_deg: r.sighting_deg,
            zenith_deg: r.zenith_deg,
            azimuth_deg: r.azimuth_deg,
            u: r.u,
        })
        .collect();
    let fit = fit_rotary(kind, &positions, reference_fixed).map_err(|e| fit_error(input, e))?;
    let warnings = rotary_warnings(input, &fit);
    for w in &warnings {
        eprintln!("inclino: warning: {w}");
    }
    let mut doc = load_or_new(base, serial)?;
    let slot = doc.calibration.triad_mut(kind);
    let mut triad = slot.take().unwrap_or_default();
    triad.offset = fit.offset;
    triad.matrix = fit.matrix;
    *slot = Some(triad);
    record_fit(&mut doc, "rotary", Some(kind), &fit.summary());
    let temps: Vec<f64> = rows.iter().filter_map(|r| r.temp_c).collect();
    if !temps.is_empty()
        && let Some(toml::Value::Table(t)) = doc.fit.get_mut("rotary")
        && let Some(toml::Value::Table(k)) = t.get_mut(kind.name())
    {
        k.insert(
            "temperature_c".into(),
            toml::Value::Float(temps.iter().sum::<f64>() / temps.len() as f64),
        );
    }
    finish(&doc, output, fit.report())
}

/// A rotary fit whose residual is more than this part of the signal (the transfer
/// coefficient times the reference field) does not describe the triad: the wrong triad's
/// file, a table that moved, a sensor that saturated (docs/operating-mistakes.md).
pub const RESIDUAL_WARN_FRACTION: f64 = 0.01;
/// A condition number above this: the table positions barely separate the parameters, so
/// noise moves the fitted ones by that much more.
pub const CONDITION_WARN: f64 = 100.0;
/// The axes of one triad are the same kind of sensor: transfer coefficients that differ
/// by more than this factor are a wiring or a file mix-up more often than a sensor.
pub const K_SPREAD_WARN: f64 = 1.5;

/// What in a rotary fit looks wrong, in words; empty when nothing does.
fn rotary_warnings(input: &Path, fit: &inclino_misalignment::RotaryFit) -> Vec<String> {
    let mut out = Vec::new();
    let k: Vec<f64> = fit
        .matrix
        .iter()
        .map(|row| row.iter().map(|x| x * x).sum::<f64>().sqrt())
        .collect();
    let unit = fit.kind.field_unit();
    for (axis, (stats, k_axis)) in fit.axes.iter().zip(&k).enumerate() {
        let signal = k_axis * fit.reference_magnitude;
        let fraction = stats.residual_rms / signal;
        if fraction.is_nan() || fraction > RESIDUAL_WARN_FRACTION {
            out.push(format!(
                "{}: axis {}: the fit's residual is {:.1} % of the signal (RMS {:.4e} raw for K = {:.4e} raw/{unit}; more than {} % means the file is not this triad's rotary run, or the run went wrong)",
                input.display(),
                axis + 1,
                100.0 * fraction,
                stats.residual_rms,
                k_axis,
                100.0 * RESIDUAL_WARN_FRACTION
            ));
        }
        if stats.condition_number.is_nan() || stats.condition_number > CONDITION_WARN {
            out.push(format!(
                "{}: axis {}: condition number {:.0} (over {CONDITION_WARN}): the {} positions barely separate the parameters; use more, better spread positions",
                input.display(),
                axis + 1,
                stats.condition_number,
                fit.positions
            ));
        }
    }
    let (lo, hi) = k.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
        (lo.min(*v), hi.max(*v))
    });
    if hi.is_nan() || hi > K_SPREAD_WARN * lo {
        out.push(format!(
            "{}: the axes' transfer coefficients K differ by a factor {:.2} ({}; over {K_SPREAD_WARN}): one triad's axes should agree; is this the {} run?",
            input.display(),
            hi / lo,
            k.iter()
                .map(|v| format!("{v:.4e} raw/{unit}"))
                .collect::<Vec<_>>()
                .join(", "),
            fit.kind.name()
        ));
    }
    out
}

fn thermal(
    kind: TriadKind,
    input: &Path,
    base: &Path,
    output: &Path,
    reference_c: Option<f64>,
    reference: &ReferenceArgs,
) -> Result<String, CalibrateError> {
    let reference_fixed = reference_vector(kind, reference)?;
    let mut doc = sensor_file::load(base)?;
    let triad: TriadCalibration =
        doc.calibration
            .triad(kind)
            .cloned()
            .ok_or(CalibrateError::NoBase {
                path: base.to_owned(),
                section: kind.name(),
            })?;
    let rotary_temp = doc
        .fit
        .get("rotary")
        .and_then(|r| r.get(kind.name()))
        .and_then(|k| k.get("temperature_c"))
        .and_then(|v| v.as_float());
    let reference_c = reference_c
        .or(triad.temperature.as_ref().map(|t| t.reference_c))
        .or(rotary_temp)
        .unwrap_or(20.0);
    let rows: Vec<ThermalRow> = read_positions(input, kind, true)?
        .into_iter()
        .map(|r| ThermalRow {
            sighting_deg: r.sighting_deg,
            zenith_deg: r.zenith_deg,
            azimuth_deg: r.azimuth_deg,
            u: r.u,
            temp_c: r.temp_c.unwrap_or(f64::NAN),
        })
        .collect();
    let fit = fit_thermal(kind, &triad, &rows, reference_fixed, reference_c)
        .map_err(|e| fit_error(input, e))?;
    let mut updated = triad;
    updated.temperature = Some(fit.coefficients.clone());
    *doc.calibration.triad_mut(kind) = Some(updated);
    record_fit(&mut doc, "thermal", Some(kind), &fit.summary());
    finish(&doc, output, fit.report())
}

fn hard_iron(
    input: &Path,
    base: &Path,
    output: &Path,
    field: Option<f64>,
    dip: Option<f64>,
    soft_iron: bool,
) -> Result<String, CalibrateError> {
    let mut doc = sensor_file::load(base)?;
    if doc.calibration.magnetometer.is_none() {
        return Err(CalibrateError::NoBase {
            path: base.to_owned(),
            section: "magnetometer",
        });
    }
    let rows = read_turn(input)?;
    if let Some(f) = field
        && !(f.is_finite() && f > 0.0)
    {
        return Err(CalibrateError::Usage(format!(
            "--field {f}: give a positive number of nT"
        )));
    }
    let reference = field.map(|field_nt| ReferenceField {
        field_nt,
        dip_deg: dip,
    });
    let mut base_calibration = doc.calibration.clone();
    let mut had_soft_iron = false;
    if let Some(mag) = base_calibration.magnetometer.as_mut() {
        // The turn is judged by the base's gains, not by a soft iron fitted before.
        had_soft_iron = mag.soft_iron.take().is_some();
    }
    let mut fit =
        fit_hard_iron(&base_calibration, &rows, reference).map_err(|e| fit_error(input, e))?;
    // How far the turn is from a circle (docs/soft-iron.md).
    let ellipse = soft_iron::in_plane(&base_calibration, &rows)
        .as_deref()
        .and_then(soft_iron::fit_ellipse);
    if ellipse
        .as_ref()
        .is_some_and(|e| e.significant(fit.residual_rms_nt))
    {
        // An ellipse explains the residual: not a wobble or a changing field.
        fit.notes
            .retain(|n| !n.starts_with("the readings stray from the circle"));
    }
    let mut report = fit.report();
    if had_soft_iron && !soft_iron {
        report += "  note: the soft iron in the base calibration was ignored and removed (the new \
                   hard iron is a circle's centre); give --soft-iron to fit it again\n";
    }
    match &ellipse {
        Some(e) => report += &e.report(fit.residual_rms_nt, soft_iron),
        None => {
            report += "  turn shape: no ellipse could be fitted (fewer than 6 readings, or they do not determine one)\n";
            if soft_iron {
                return Err(CalibrateError::Fit {
                    path: input.to_owned(),
                    message: "--soft-iron needs an ellipse through the turn: give at least 6 readings spread round it".into(),
                });
            }
        }
    }
    let mut hard = fit.hard_iron;
    let mut written = None;
    if soft_iron && let Some(e) = &ellipse {
        let (w, summary, said) =
            soft_iron_correction(&base_calibration, &rows, e, (field, dip), &fit, &mut hard);
        report += &said;
        written = Some((w, summary));
    }
    // The turn-shape report is recorded only with the correction it describes, so a file
    // calibrated without --soft-iron is written as before.
    doc.fit.remove("soft_iron");
    if let Some(mag) = doc.calibration.magnetometer.as_mut() {
        mag.hard_iron = Some(hard);
        mag.soft_iron = written.as_ref().map(|(w, _)| *w);
    }
    record_fit(&mut doc, "hard_iron", None, &fit.summary());
    if let Some((_, summary)) = &written {
        record_fit(&mut doc, "soft_iron", None, summary);
    }
    finish(&doc, output, report)
}

/// `--soft-iron`: the ellipse's 2x2 correction scaled (by the dip and field where known),
/// the hard iron's axes moved to its centre (`hard`, in place); the correction, its fit
/// report for the sensor file and the lines it adds to the report.
fn soft_iron_correction(
    base_calibration: &inclino_sdk::SensorCalibration,
    rows: &[TurnRow],
    e: &soft_iron::TurnEllipse,
    (field, dip): (Option<f64>, Option<f64>),
    fit: &inclino_deviation::HardIronFit,
    hard: &mut [f64; 3],
) -> ([[f64; 2]; 2], soft_iron::TurnEllipseSummary, String) {
    let (s, method) = soft_iron::scale(base_calibration, rows, e, field, dip, fit.radius_nt);
    let w = e.soft_iron.map(|r| r.map(|x| s * x));
    hard[0] = e.centre_nt[0];
    hard[1] = e.centre_nt[1];
    let how = match method {
        soft_iron::ScaleMethod::DipAndField { t3_nt } => {
            // Axis 3 again, with the corrected in-plane field (docs/soft-iron.md).
            let mean_v3 = soft_iron::mean_axis3(base_calibration, rows).unwrap_or(hard[2]);
            hard[2] = mean_v3 - t3_nt;
            format!(
                "its scale {s:.6} and the hard iron's axis 3 ({:.1} nT) from the dip and the \
                 total field",
                hard[2]
            )
        }
        soft_iron::ScaleMethod::Field => format!(
            "its scale {s:.6} keeps the circle's radius ({:.1} nT; no dip, or no accelerometer \
             in the turn file)",
            fit.radius_nt
        ),
        soft_iron::ScaleMethod::None => {
            "det W = 1 (no --field: the in-plane gain is the geometric mean of axes 1 and 2's)"
                .to_string()
        }
    };
    let mut report = format!(
        "  soft iron written: W = [[{:.6}, {:.6}], [{:.6}, {:.6}]] (axes 1 and 2), {how}; the \
         hard iron's axes 1 and 2 from the ellipse's centre ({:.1}, {:.1} nT); the corrected \
         turn is a circle to {:.3} nT RMS\n",
        w[0][0],
        w[0][1],
        w[1][0],
        w[1][1],
        hard[0],
        hard[1],
        s * e.residual_rms_nt
    );
    if base_calibration
        .magnetometer
        .as_ref()
        .is_some_and(|m| m.deviation.is_some())
    {
        report += "  note: the deviation curve in the base calibration was fitted before this \
                   correction and is kept; fit it again (`calibrate deviation`) with the new \
                   file\n";
    }
    let summary = e.summary(fit.rows, fit.residual_rms_nt, s, method);
    (w, summary, report)
}

/// The turn file: magnetometer readings, the turn angle and the accelerometer where given.
fn read_turn(input: &Path) -> Result<Vec<TurnRow>, CalibrateError> {
    let mut t = TableReader::open(input)?;
    t.refuse_unknown_columns(&["m1", "m2", "m3", "turn_deg", "a1", "a2", "a3"])?;
    let m = [
        t.required_column("m1")?,
        t.required_column("m2")?,
        t.required_column("m3")?,
    ];
    let turn = t.column("turn_deg")?;
    let a = [t.column("a1")?, t.column("a2")?, t.column("a3")?];
    let accel = match a {
        [Some(x), Some(y), Some(z)] => Some([x, y, z]),
        [None, None, None] => None,
        _ => {
            return Err(t
                .header_error("accelerometer columns a1, a2, a3: give all three or none".into())
                .into());
        }
    };
    let mut rows = Vec::new();
    while t.next_row()? {
        rows.push(TurnRow {
            m: [t.number(m[0])?, t.number(m[1])?, t.number(m[2])?],
            turn_deg: match turn {
                Some(c) => Some(t.number(c)?),
                None => None,
            },
            accel: match accel {
                Some([x, y, z]) => Some([t.number(x)?, t.number(y)?, t.number(z)?]),
                None => None,
            },
        });
    }
    Ok(rows)
}

fn deviation(input: &Path, base: &Path, output: &Path) -> Result<String, CalibrateError> {
    let mut doc = sensor_file::load(base)?;
    if doc.calibration.magnetometer.is_none() {
        return Err(CalibrateError::NoBase {
            path: base.to_owned(),
            section: "magnetometer",
        });
    }
    let mut t = TableReader::open(input)?;
    t.refuse_unknown_columns(&["reference_azimuth_deg", "measured_azimuth_deg"])?;
    let r = t.required_column("reference_azimuth_deg")?;
    let m = t.required_column("measured_azimuth_deg")?;
    let mut pairs = Vec::new();
    while t.next_row()? {
        pairs.push(DeviationPair {
            reference_azimuth_deg: t.number(r)?,
            measured_azimuth_deg: t.number(m)?,
        });
    }
    let fit = fit_deviation(&pairs).map_err(|e| fit_error(input, e))?;
    if let Some(mag) = doc.calibration.magnetometer.as_mut() {
        mag.deviation = Some(fit.coefficients);
    }
    record_fit(&mut doc, "deviation", None, &fit.summary());
    finish(&doc, output, fit.report())
}

/// Reads a field-calibration log: a1..a3, optional m1..m3 and time_s.
fn read_log(path: &Path) -> Result<Vec<LogSample>, TableError> {
    let mut t = TableReader::open(path)?;
    t.refuse_unknown_columns(&["time_s", "a1", "a2", "a3", "m1", "m2", "m3"])?;
    let a = [
        t.required_column("a1")?,
        t.required_column("a2")?,
        t.required_column("a3")?,
    ];
    let m = match [t.column("m1")?, t.column("m2")?, t.column("m3")?] {
        [Some(x), Some(y), Some(z)] => Some([x, y, z]),
        [None, None, None] => None,
        _ => {
            return Err(
                t.header_error("magnetometer columns m1, m2, m3: give all three or none".into())
            );
        }
    };
    let time = t.column("time_s")?;
    let mut rows = Vec::new();
    let mut last_time = f64::NEG_INFINITY;
    while t.next_row()? {
        if let Some(c) = time {
            let s = t.number(c)?;
            if s <= last_time {
                return Err(t.cell_error(c, "is not after the previous row's time"));
            }
            last_time = s;
        }
        rows.push(LogSample {
            a: [t.number(a[0])?, t.number(a[1])?, t.number(a[2])?],
            m: match m {
                Some([x, y, z]) => Some([t.number(x)?, t.number(y)?, t.number(z)?]),
                None => None,
            },
        });
    }
    Ok(rows)
}

fn field(
    input: &Path,
    base: Option<&Path>,
    output: &Path,
    serial: Option<String>,
    reference: FieldReference,
    dip: Option<f64>,
    rule: StillRule,
) -> Result<String, CalibrateError> {
    if let Some(d) = dip
        && !(-90.0..=90.0).contains(&d)
    {
        return Err(CalibrateError::Usage(format!(
            "--dip {d} is outside [-90, 90]"
        )));
    }
    let samples = read_log(input)?;
    let fit = fit_field(&samples, &rule, reference).map_err(|e| fit_error(input, e))?;
    let mut doc = load_or_new(base, serial)?;
    let mut report = fit.report();
    let acc = doc
        .calibration
        .accelerometer
        .get_or_insert_with(Default::default);
    acc.offset = fit.accelerometer.offset;
    acc.matrix = fit.accelerometer.matrix;
    let mut kinds = vec![TriadKind::Accelerometer];
    if fit.magnetometer.is_none() && doc.calibration.magnetometer.is_some() {
        report += "  note: the base file's magnetometer is kept as it was; it was calibrated \
                   against the housing, while this accelerometer is in its own frame: log the \
                   magnetometer too to align the two\n";
    }
    if let Some(m) = &fit.magnetometer {
        kinds.push(TriadKind::Magnetometer);
        let mag = doc
            .calibration
            .magnetometer
            .get_or_insert_with(Default::default);
        // c holds the zero signal and the hard iron, M the gains, soft iron and alignment.
        mag.offset = m.offset;
        mag.matrix = m.matrix;
        mag.hard_iron = None;
        mag.soft_iron = None;
        if mag.deviation.take().is_some() {
            report += "  note: the base file's deviation curve was fitted with the old \
                       magnetometer calibration and is removed; fit it again with this file\n";
        }
        for stale in ["hard_iron", "soft_iron", "deviation"] {
            doc.fit.remove(stale);
        }
        if let (Some(given), Some(fitted), Some(se)) = (dip, fit.dip_rad, fit.dip_se_rad) {
            let diff = fitted.to_degrees() - given;
            report += &format!(
                "  dip given {given} deg, fitted {:.4} ± {:.4} deg: difference {diff:.4} deg \
                 ({:.1} sigma)\n",
                fitted.to_degrees(),
                se.to_degrees(),
                diff.abs() / se.to_degrees()
            );
        }
    }
    // A rotary report of a replaced triad describes the old calibration.
    if let Some(toml::Value::Table(t)) = doc.fit.get_mut("rotary") {
        for k in &kinds {
            t.remove(k.name());
        }
        if t.is_empty() {
            doc.fit.remove("rotary");
        }
    }
    for k in &kinds {
        if let Some(summary) = fit.summary(*k == TriadKind::Magnetometer) {
            record_fit(&mut doc, "field", Some(*k), &summary);
        }
    }
    finish(&doc, output, report)
}
