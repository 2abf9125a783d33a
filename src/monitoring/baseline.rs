//! The baseline file (docs/monitoring.md, "The baseline file"): per channel the reference
//! tilts the change is measured from, with how they were made. Written by
//! `inclino baseline`, named by the site's `[site] baseline`, checked against the site when
//! it loads (every channel exists, each was made with the sensor the site now has).

use std::path::{Path, PathBuf};

use inclino_sdk::{ChannelBaseline, ThermalTilt};
use serde::{Deserialize, Serialize};

/// The layout's version, `[baseline] format`.
pub const FORMAT: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineFile {
    pub baseline: BaselineHeader,
    #[serde(default)]
    pub channels: Vec<BaselineChannel>,
}

/// How the file was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineHeader {
    pub format: u32,
    /// The site's `[site] name`.
    pub site: String,
    /// What the samples came from (a raw CSV or an archive folder).
    pub input: String,
    /// The window asked for, in the data's t_s.
    pub start_t_s: f64,
    pub duration_s: f64,
    /// The command and version that made it.
    pub made_by: String,
}

/// One channel's baseline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineChannel {
    pub id: u32,
    /// The sensor file's `serial` when the baseline was made: a channel whose sensor
    /// changed needs a rebase, not this baseline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_serial: Option<String>,
    /// The first and last sample used, t_s.
    pub first_t_s: f64,
    pub last_t_s: f64,
    /// Samples used, and samples of the window left out (flagged, invalid, anomalous,
    /// outliers of the robust mean).
    pub samples: u64,
    pub left_out: u64,
    /// The robust means, degrees, and their standard errors.
    pub tilt1_deg: f64,
    pub tilt2_deg: f64,
    pub tilt1_se_deg: f64,
    pub tilt2_se_deg: f64,
    /// The mean heading over the window, degrees, where the channel has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// The mean sensor temperature over the window, Celsius.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temp_c: Option<f64>,
    /// The change the structure had already shown here when this baseline was made (a
    /// rebase after a sensor swap), degrees.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub carried_tilt1_deg: f64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub carried_tilt2_deg: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rebase: Option<Rebase>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thermal: Option<Thermal>,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// A sensor swap the baseline continues across.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rebase {
    /// The old sensor's serial.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub previous_serial: Option<String>,
    /// The old sensor's change, averaged over its last samples before the swap, degrees.
    pub previous_tilt1_change_deg: f64,
    pub previous_tilt2_change_deg: f64,
    /// The old sensor's window: its last sample, t_s, and the span averaged, s.
    pub previous_last_t_s: f64,
    pub previous_window_s: f64,
}

/// The structure's thermal tilt, fitted over a period the user named.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Thermal {
    pub tilt1_deg_per_c: f64,
    pub tilt2_deg_per_c: f64,
    pub reference_temp_c: f64,
    pub fit_start_t_s: f64,
    pub fit_duration_s: f64,
    pub samples: u64,
}

impl BaselineChannel {
    /// What the `movement` stage needs of it.
    pub(crate) fn to_context(&self) -> ChannelBaseline {
        ChannelBaseline {
            tilt1_deg: self.tilt1_deg,
            tilt2_deg: self.tilt2_deg,
            carried_tilt1_deg: self.carried_tilt1_deg,
            carried_tilt2_deg: self.carried_tilt2_deg,
            thermal: self.thermal.as_ref().map(|t| ThermalTilt {
                tilt1_deg_per_c: t.tilt1_deg_per_c,
                tilt2_deg_per_c: t.tilt2_deg_per_c,
                reference_temp_c: t.reference_temp_c,
            }),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    #[error("baseline file {path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("baseline file {path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("baseline file {path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// A channel of a read file, with the line its table starts on.
#[derive(Debug, Clone)]
pub struct LoadedChannel {
    pub line: usize,
    pub channel: BaselineChannel,
}

#[derive(Deserialize)]
struct Spanned {
    baseline: BaselineHeader,
    #[serde(default)]
    channels: Vec<toml::Spanned<BaselineChannel>>,
}

/// Reads and checks a baseline file (numbers finite, ids once each, a known format).
pub fn load(path: &Path) -> Result<(BaselineHeader, Vec<LoadedChannel>), BaselineError> {
    let text = std::fs::read_to_string(path).map_err(|source| BaselineError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(path, &text)
}

pub fn parse(
    path: &Path,
    text: &str,
) -> Result<(BaselineHeader, Vec<LoadedChannel>), BaselineError> {
    let invalid = |message: String| BaselineError::Invalid {
        path: path.to_owned(),
        message,
    };
    let file: Spanned = toml::from_str(text)
        .map_err(|e| invalid(crate::toml_text::describe_toml_error(text, &e)))?;
    if file.baseline.format != FORMAT {
        return Err(invalid(format!(
            "[baseline] format = {}: this inclino reads format {FORMAT}",
            file.baseline.format
        )));
    }
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::with_capacity(file.channels.len());
    for spanned in file.channels {
        let line = crate::toml_text::line_of(text, spanned.span().start);
        let c = spanned.into_inner();
        if !seen.insert(c.id) {
            return Err(invalid(format!(
                "line {line}: channel {} is given twice",
                c.id
            )));
        }
        let numbers = [
            ("tilt1_deg", c.tilt1_deg),
            ("tilt2_deg", c.tilt2_deg),
            ("carried_tilt1_deg", c.carried_tilt1_deg),
            ("carried_tilt2_deg", c.carried_tilt2_deg),
        ];
        for (key, v) in numbers {
            if !v.is_finite() || v.abs() > 90.0 {
                return Err(invalid(format!(
                    "line {line}: channel {}: `{key}` = {v} is not a tilt in degrees",
                    c.id
                )));
            }
        }
        if let Some(t) = &c.thermal {
            for (key, v) in [
                ("thermal.tilt1_deg_per_c", t.tilt1_deg_per_c),
                ("thermal.tilt2_deg_per_c", t.tilt2_deg_per_c),
                ("thermal.reference_temp_c", t.reference_temp_c),
            ] {
                if !v.is_finite() {
                    return Err(invalid(format!(
                        "line {line}: channel {}: `{key}` = {v} is not a number",
                        c.id
                    )));
                }
            }
        }
        out.push(LoadedChannel { line, channel: c });
    }
    Ok((file.baseline, out))
}

/// Writes a baseline file whole or not at all.
pub fn write(path: &Path, file: &BaselineFile) -> Result<(), BaselineError> {
    let body = toml::to_string(file).map_err(|e| BaselineError::Write {
        path: path.to_owned(),
        source: std::io::Error::other(e.to_string()),
    })?;
    let text = format!(
        "# inclino baseline (docs/monitoring.md): the reference tilts the `movement` stage\n\
         # measures the change from. Made by `inclino baseline`; edit only with care.\n\n{body}"
    );
    crate::atomic::write_atomic(path, text.as_bytes()).map_err(|source| BaselineError::Write {
        path: path.to_owned(),
        source,
    })
}
