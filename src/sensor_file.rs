//! Sensor calibration files (TOML, docs/interfaces.md): reading with messages that name the
//! file, line and key; writing whole or not at all, keeping the `[fit.<kind>]` reports.

use std::path::{Path, PathBuf};

use inclino_sdk::{SensorCalibration, SensorKind, TriadCalibration};
use serde::{Deserialize, Serialize};

/// A sensor file as written: the calibration and the fit reports that produced it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorDocument {
    pub calibration: SensorCalibration,
    /// `[fit.<kind>]` tables, kept as they are.
    pub fit: toml::Table,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorFileRepr {
    /// `"triad"` (default) or `"tilt"` (a tilt-only instrument, docs/interfaces.md).
    #[serde(default, skip_serializing_if = "SensorKind::is_triad")]
    kind: SensorKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    serial: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    accelerometer: Option<TriadCalibration>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    magnetometer: Option<TriadCalibration>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    gyro: Option<TriadCalibration>,
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    fit: toml::Table,
}

#[derive(Debug, thiserror::Error)]
pub enum SensorFileError {
    #[error("sensor file {path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("sensor file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("sensor file {path}: [{section}]: {source}")]
    Invalid {
        path: PathBuf,
        section: &'static str,
        source: inclino_sdk::CalibrationError,
    },
    #[error("sensor file {path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Reads and validates a sensor file.
pub fn load(path: &Path) -> Result<SensorDocument, SensorFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| SensorFileError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(path, &text)
}

/// Parses and validates a sensor file's text; `path` names it in messages.
pub fn parse(path: &Path, text: &str) -> Result<SensorDocument, SensorFileError> {
    let repr: SensorFileRepr = toml::from_str(text).map_err(|e| SensorFileError::Parse {
        path: path.to_owned(),
        message: crate::toml_text::describe_toml_error(text, &e),
    })?;
    let doc = SensorDocument {
        calibration: SensorCalibration {
            kind: repr.kind,
            serial: repr.serial,
            accelerometer: repr.accelerometer,
            magnetometer: repr.magnetometer,
            gyro: repr.gyro,
        },
        fit: repr.fit,
    };
    if repr_kind_is_tilt(&doc.calibration) {
        let c = &doc.calibration;
        if let Some(section) = [
            ("accelerometer", c.accelerometer.is_some()),
            ("magnetometer", c.magnetometer.is_some()),
            ("gyro", c.gyro.is_some()),
        ]
        .iter()
        .find_map(|(name, present)| present.then_some(*name))
        {
            return Err(SensorFileError::Parse {
                path: path.to_owned(),
                message: format!(
                    "kind = \"tilt\": a tilt-only sensor delivers its angles, it has no [{section}] calibration (remove the section, or kind = \"triad\")"
                ),
            });
        }
    }
    doc.calibration
        .validate()
        .map_err(|(kind, source)| SensorFileError::Invalid {
            path: path.to_owned(),
            section: kind.name(),
            source,
        })?;
    Ok(doc)
}

fn repr_kind_is_tilt(c: &SensorCalibration) -> bool {
    c.kind == SensorKind::Tilt
}

/// The file's text.
pub fn to_toml(doc: &SensorDocument) -> String {
    let c = doc.calibration.clone();
    let repr = SensorFileRepr {
        kind: c.kind,
        serial: c.serial,
        accelerometer: c.accelerometer,
        magnetometer: c.magnetometer,
        gyro: c.gyro,
        fit: doc.fit.clone(),
    };
    toml::to_string(&repr).expect("a sensor calibration always serializes")
}

/// Writes the file atomically.
pub fn save(path: &Path, doc: &SensorDocument) -> Result<(), SensorFileError> {
    crate::atomic::write_atomic(path, to_toml(doc).as_bytes()).map_err(|source| {
        SensorFileError::Write {
            path: path.to_owned(),
            source,
        }
    })
}

/// The uncertainty inputs of a `[fit.field.<kind>]` report (`calibrate field`): the
/// per-axis covariance of `[o_i, S_i1, S_i2, S_i3]` (the marginal of the joint fit's), the
/// pooled noise of one reading `noise_raw` and the fit's `dof`.
fn field_uncertainty(
    path: &Path,
    doc: &SensorDocument,
    kind: &str,
) -> Result<Option<inclino_sdk::TriadUncertainty>, SensorFileError> {
    use inclino_misalignment::field::FieldFitSummary;
    let Some(table) = doc
        .fit
        .get("field")
        .and_then(|r| r.get(kind))
        .and_then(|t| t.as_table())
    else {
        return Ok(None);
    };
    let bad = |message: String| SensorFileError::Parse {
        path: path.to_owned(),
        message: format!("[fit.field.{kind}]: {message}"),
    };
    let s: FieldFitSummary = toml::Value::Table(table.clone())
        .try_into()
        .map_err(|e: toml::de::Error| bad(e.message().trim().to_string()))?;
    let Some(covariance) = s.covariance else {
        return Ok(None);
    };
    let finite = covariance.iter().flatten().flatten().all(|v| v.is_finite())
        && s.noise_raw.iter().all(|v| v.is_finite() && *v >= 0.0);
    if !finite || s.dof == 0 {
        return Err(bad(
            "covariance or noise_raw holds a value that is not finite (or a negative noise), \
             or dof is 0"
                .into(),
        ));
    }
    Ok(Some(inclino_sdk::TriadUncertainty {
        covariance,
        noise: s.noise_raw,
        dof: s.dof,
    }))
}

/// What the uncertainty stage needs from the `[fit.rotary.<kind>]` reports: per triad the
/// fit's per-axis covariance and the noise of one reading, its residual standard deviation
/// `residual_rms * sqrt(positions / dof)` (`residual_rms` divides by the positions, the
/// unbiased estimate by the degrees of freedom). A triad whose report is absent or has no
/// `covariance` (a file written before it was recorded, or a fit without redundancy) is
/// `None`; a `covariance` that is there but malformed is an error naming the table.
pub fn uncertainty(
    path: &Path,
    doc: &SensorDocument,
) -> Result<inclino_sdk::CalibrationUncertainty, SensorFileError> {
    use inclino_misalignment::RotaryFitSummary;
    use inclino_sdk::TriadUncertainty;
    let triad = |kind: &str| -> Result<Option<TriadUncertainty>, SensorFileError> {
        let Some(table) = doc
            .fit
            .get("rotary")
            .and_then(|r| r.get(kind))
            .and_then(|t| t.as_table())
        else {
            return field_uncertainty(path, doc, kind);
        };
        if !table.contains_key("covariance") {
            return Ok(None);
        }
        let bad = |message: String| SensorFileError::Parse {
            path: path.to_owned(),
            message: format!("[fit.rotary.{kind}]: {message}"),
        };
        let s: RotaryFitSummary = toml::Value::Table(table.clone())
            .try_into()
            .map_err(|e: toml::de::Error| bad(e.message().trim().to_string()))?;
        let Some(covariance) = s.covariance else {
            return Ok(None);
        };
        if s.dof == 0 || s.positions <= s.dof {
            return Err(bad(format!(
                "positions = {} and dof = {} cannot come from a fit with redundancy",
                s.positions, s.dof
            )));
        }
        let finite = covariance.iter().flatten().flatten().all(|v| v.is_finite())
            && s.residual_rms.iter().all(|v| v.is_finite() && *v >= 0.0);
        if !finite {
            return Err(bad(
                "covariance or residual_rms holds a value that is not finite (or a negative \
                 RMS)"
                    .into(),
            ));
        }
        let scale = (s.positions as f64 / s.dof as f64).sqrt();
        Ok(Some(TriadUncertainty {
            covariance,
            noise: s.residual_rms.map(|r| r * scale),
            dof: s.dof,
        }))
    };
    Ok(inclino_sdk::CalibrationUncertainty {
        accelerometer: triad("accelerometer")?,
        magnetometer: triad("magnetometer")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc_with(field_table: &str) -> SensorDocument {
        let mut doc = SensorDocument::default();
        let t: toml::Table = toml::from_str(field_table).unwrap();
        doc.fit.insert("field".into(), toml::Value::Table(t));
        doc
    }

    const ACCEL: &str = r#"
[accelerometer]
method = "field"
poses = 24
distinct_poses = 24
samples = 3780
window = 25
threshold = 3.0
dof = 15
reference_magnitude = 1.0
field_unit = "g"
residual_rms = 1e-4
condition_number = 4.0
noise_raw = [1e-3, 2e-3, 3e-3]
covariance = [
  [[1e-9, 0.0, 0.0, 0.0], [0.0, 2e-9, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]],
  [[1e-9, 0.0, 0.0, 0.0], [0.0, 2e-9, 0.0, 0.0], [0.0, 0.0, 3e-9, 0.0], [0.0, 0.0, 0.0, 0.0]],
  [[1e-9, 0.0, 0.0, 0.0], [0.0, 2e-9, 0.0, 0.0], [0.0, 0.0, 3e-9, 0.0], [0.0, 0.0, 0.0, 4e-9]],
]
"#;

    /// `[fit.field.<kind>]` feeds the uncertainty stage when there is no rotary report:
    /// its covariance, `noise_raw` and `dof` as written.
    #[test]
    fn the_field_report_gives_the_uncertainty_inputs() {
        let doc = doc_with(ACCEL);
        let u = uncertainty(Path::new("S.toml"), &doc).unwrap();
        let a = u.accelerometer.expect("the field report is read");
        assert_eq!(a.noise, [1e-3, 2e-3, 3e-3]);
        assert_eq!(a.dof, 15);
        assert_eq!(a.covariance[2][3][3], 4e-9);
        assert!(u.magnetometer.is_none());
        // Malformed: named by its table.
        let bad = ACCEL.replace(
            "noise_raw = [1e-3, 2e-3, 3e-3]",
            "noise_raw = [1e-3, -2e-3, 3e-3]",
        );
        let e = uncertainty(Path::new("S.toml"), &doc_with(&bad))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("S.toml") && e.contains("[fit.field.accelerometer]"),
            "{e}"
        );
        let bad = ACCEL.replace("dof = 15\n", "");
        let e = uncertainty(Path::new("S.toml"), &doc_with(&bad))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("[fit.field.accelerometer]") && e.contains("dof"),
            "{e}"
        );
    }
}
