//! The site configuration (TOML, docs/interfaces.md): read into `deny_unknown_fields` structs,
//! then resolved into the runtime's `SiteContext` (sensor files loaded, reference field
//! from measurement or WMM) and the stage tables the registry builds from.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use inclino_sdk::{
    Access, ChannelContext, Columns, ReferenceSource, SensorCalibration, SiteContext, SiteReference,
};
use serde::Deserialize;

use crate::sensor_file::{self, SensorFileError};
use crate::wmm::{self, FieldError};

/// The site file's `[rerun]` table: the sink's options, checked against the channels.
#[cfg(feature = "rerun")]
pub(crate) type RerunTable = inclino_rerun::RerunConfig;
/// Built without Rerun (`--no-default-features`): the `[rerun]` table is taken as written,
/// unchecked and unused (`Site::warnings` says so).
#[cfg(not(feature = "rerun"))]
pub(crate) type RerunTable = toml::Table;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SiteFile {
    site: SiteSection,
    #[serde(default)]
    channels: Vec<ChannelSection>,
    #[serde(default)]
    stages: Vec<toml::Spanned<toml::Table>>,
    /// Where `inclino run` takes raw samples from (docs/interfaces.md, "Site file").
    source: Option<toml::Spanned<crate::source_config::SourceConfig>>,
    /// How the Rerun sink decimates and lays out a recording (plugins/rerun_sink).
    rerun: Option<RerunTable>,
    /// Alarm levels on the change since baseline (the `movement` stage; docs/monitoring.md).
    #[serde(default)]
    alarms: Vec<toml::Spanned<crate::monitoring::alarms::AlarmSection>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SiteSection {
    name: String,
    latitude_deg: Option<f64>,
    longitude_deg: Option<f64>,
    #[serde(default)]
    height_m: f64,
    /// For WMM, `YYYY-MM-DD`.
    date: Option<String>,
    reference: Option<ReferenceSection>,
    /// The baseline file (docs/monitoring.md), relative to the site file.
    baseline: Option<String>,
    /// A time step longer than this many nominal steps flags `gap` (0 turns it off).
    #[serde(default = "default_gap_factor")]
    gap_factor: f64,
}

fn default_gap_factor() -> f64 {
    1.5
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReferenceSection {
    #[serde(default = "one")]
    gravity: f64,
    field_nt: Option<f64>,
    dip_deg: Option<f64>,
    declination_deg: Option<f64>,
}

fn one() -> f64 {
    1.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ChannelSection {
    id: u32,
    sensor: String,
    installation_azimuth_deg: Option<f64>,
    /// Where the sensor sits on the structure, metres (site frame: x north, y east, z down).
    position_m: Option<[f64; 3]>,
    /// A zone of the structure (overviews group channels by it).
    group: Option<String>,
    /// The length the tilt change is turned into a displacement over, m.
    gauge_length_m: Option<f64>,
}

/// One `[[stages]]` entry, not yet built.
#[derive(Debug, Clone)]
pub struct StageSpec {
    /// Its position in the file, from 1.
    pub index: usize,
    /// Line of the `[[stages]]` table in the site file.
    pub line: usize,
    pub type_name: String,
    /// The options (the table without `type`).
    pub options: toml::Table,
}

/// A resolved site.
#[derive(Debug, Clone)]
pub struct Site {
    pub path: PathBuf,
    pub context: SiteContext,
    pub stages: Vec<StageSpec>,
    pub gap_factor: f64,
    /// Per channel slot: its position on the structure, metres, when configured.
    pub positions: Vec<Option<[f64; 3]>>,
    /// The `[source]` table for `inclino run`, when given, read and checked.
    pub source: Option<crate::source_config::SourceConfig>,
    /// The site file's text when it has a `[source]`: sources that read their table with
    /// spans (a Modbus register map) name the line of a mistake.
    pub source_text: Option<String>,
    /// The `[rerun]` table, when given (checked against the channels).
    pub rerun: Option<RerunTable>,
    /// `[site] baseline`, resolved against the site file's folder.
    pub baseline: Option<PathBuf>,
}

/// How a site's sensor files are read: from disk, or from texts built into the binary.
pub(crate) type SensorReader<'a> = &'a dyn Fn(&Path) -> Result<String, std::io::Error>;

fn read_from_disk(path: &Path) -> Result<String, std::io::Error> {
    std::fs::read_to_string(path)
}

#[derive(Debug, thiserror::Error)]
pub enum SiteError {
    #[error("site file {path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("site file {path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("site file {path}: channel {channel}: {source}")]
    Sensor {
        path: PathBuf,
        channel: u32,
        source: SensorFileError,
    },
    #[error("site file {path}: [site]: {source}")]
    Field { path: PathBuf, source: FieldError },
    /// Alarm tables, channel monitoring keys or the baseline file (the message names
    /// the file and line).
    #[error("{0}")]
    Monitoring(Box<crate::monitoring::alarms::MonitoringError>),
}

/// The line of `key` in the `[[channels]]` table whose `id` is `id` (for messages about a
/// channel's keys), else the line of its `id`, else 0.
fn channel_key_line(text: &str, id: u32, key: &str) -> usize {
    let id_line = channel_line(text, id);
    if id_line == 0 {
        return 0;
    }
    // The table's lines around its `id`: back to its header, on to the next header.
    let lines: Vec<&str> = text.lines().collect();
    let start = (0..id_line)
        .rev()
        .find(|&n| lines[n].trim_start().starts_with('['))
        .unwrap_or(0);
    let end = (id_line..lines.len())
        .find(|&n| lines[n].trim_start().starts_with('['))
        .unwrap_or(lines.len());
    (start..end)
        .find(|&n| {
            lines[n]
                .trim_start()
                .strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map_or(id_line, |n| n + 1)
}

/// The line of the `id = ` key of the `[[channels]]` table whose `id` is `id`, or 0.
fn channel_line(text: &str, id: u32) -> usize {
    let mut table_line = 0;
    for (n, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if l.starts_with("[[channels]]") {
            table_line = n + 1;
        }
        if table_line > 0
            && let Some(v) = l.strip_prefix("id")
            && let Some(v) = v.trim_start().strip_prefix('=')
            && v.split('#').next().map(str::trim) == Some(&id.to_string())
        {
            return n + 1;
        }
    }
    0
}

impl Site {
    /// A site built in code rather than read from a file (simulations, tests, benchmarks):
    /// one channel per sensor, ids from 1, stages by type name with their default options.
    pub fn in_memory(
        name: &str,
        reference: SiteReference,
        sensors: Vec<SensorCalibration>,
        stages: &[&str],
    ) -> Site {
        let channels: Vec<ChannelContext> = sensors
            .into_iter()
            .enumerate()
            .map(|(i, sensor)| ChannelContext {
                id: i as u32 + 1,
                sensor_path: format!("(in memory) {name}"),
                sensor,
                installation_azimuth_deg: None,
                uncertainty: Default::default(),
            })
            .collect();
        Site {
            path: PathBuf::from(format!("(in memory) {name}")),
            positions: vec![None; channels.len()],
            context: SiteContext {
                name: name.to_string(),
                reference,
                channels,
                inputs: Default::default(),
                share: Default::default(),
                monitoring: Default::default(),
            },
            stages: stages
                .iter()
                .enumerate()
                .map(|(i, t)| StageSpec {
                    index: i + 1,
                    line: 0,
                    type_name: t.to_string(),
                    options: Default::default(),
                })
                .collect(),
            gap_factor: 0.0,
            source: None,
            source_text: None,
            rerun: None,
            baseline: None,
        }
    }

    /// Reads the site file at `path` and everything it refers to.
    pub fn load(path: &Path) -> Result<Site, SiteError> {
        let text = std::fs::read_to_string(path).map_err(|source| SiteError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_text(path, &text)
    }

    /// Resolves a site from its text; `path` names it and anchors relative sensor paths.
    pub(crate) fn from_text(path: &Path, text: &str) -> Result<Site, SiteError> {
        Self::from_text_with(path, text, &read_from_disk)
    }

    /// Reads the site file at `path` without its baseline file (`inclino baseline`, which
    /// makes it): the channels have no baseline.
    pub fn load_without_baseline(path: &Path) -> Result<Site, SiteError> {
        let text = std::fs::read_to_string(path).map_err(|source| SiteError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::resolve(path, &text, &read_from_disk, false)
    }

    /// The baseline file the site names, resolved against the site file's folder.
    pub fn baseline_path(&self) -> Option<PathBuf> {
        self.baseline.clone()
    }

    /// Like `from_text`, with sensor files read by `read_sensor`.
    pub fn from_text_with(
        path: &Path,
        text: &str,
        read_sensor: SensorReader<'_>,
    ) -> Result<Site, SiteError> {
        Self::resolve(path, text, read_sensor, true)
    }

    fn resolve(
        path: &Path,
        text: &str,
        read_sensor: SensorReader<'_>,
        with_baseline: bool,
    ) -> Result<Site, SiteError> {
        let invalid = |message: String| SiteError::Invalid {
            path: path.to_owned(),
            message,
        };
        let file: SiteFile = toml::from_str(text)
            .map_err(|e| invalid(crate::toml_text::describe_toml_error(text, &e)))?;
        let base = path.parent().unwrap_or(Path::new("."));

        let s = &file.site;
        let gap_factor = s.gap_factor;
        if !(s.gap_factor.is_finite() && (s.gap_factor == 0.0 || s.gap_factor > 1.0)) {
            return Err(invalid(format!(
                "[site] gap_factor = {}: give a number above 1, or 0 to turn gap flags off",
                s.gap_factor
            )));
        }
        let reference = resolve_reference(s).map_err(|e| match e {
            Resolve::Field(source) => SiteError::Field {
                path: path.to_owned(),
                source,
            },
            Resolve::Invalid(m) => invalid(m),
        })?;

        let mut seen = HashSet::new();
        let mut channels = Vec::with_capacity(file.channels.len());
        for c in &file.channels {
            if !seen.insert(c.id) {
                return Err(invalid(format!("channel id {} is configured twice", c.id)));
            }
            channels.push(channel(path, c, read_sensor)?);
        }
        if channels.is_empty() {
            return Err(invalid("no [[channels]] are configured".into()));
        }
        #[cfg(feature = "rerun")]
        if let Some(r) = &file.rerun {
            let ids: Vec<u32> = channels.iter().map(|c| c.id).collect();
            r.validate(&ids).map_err(|e| invalid(e.to_string()))?;
        }

        let stages = stage_specs(text, file.stages).map_err(invalid)?;
        if let Some(source) = &file.source
            && let crate::source_config::SourceConfig::Simulator(sim) = source.get_ref()
        {
            sim.check().map_err(|m| {
                invalid(format!(
                    "line {}: {m}",
                    crate::toml_text::line_of(text, source.span().start)
                ))
            })?;
        }

        let keys: Vec<crate::monitoring::alarms::ChannelKeys> = file
            .channels
            .iter()
            .map(|c| crate::monitoring::alarms::ChannelKeys {
                line: channel_key_line(text, c.id, "gauge_length_m"),
                group: c.group.clone(),
                gauge_length_m: c.gauge_length_m,
            })
            .collect();
        let monitoring = crate::monitoring::alarms::resolve(crate::monitoring::alarms::Sources {
            site_path: path,
            site_text: text,
            site_name: &file.site.name,
            channels: &channels,
            keys: &keys,
            alarms: file.alarms,
            baseline: file.site.baseline.as_deref().filter(|_| with_baseline),
        })
        .map_err(|e| SiteError::Monitoring(Box::new(e)))?;

        Ok(Site {
            path: path.to_owned(),
            context: SiteContext {
                name: file.site.name,
                reference,
                channels,
                inputs: Default::default(),
                share: Default::default(),
                monitoring,
            },
            stages,
            gap_factor,
            positions: file.channels.iter().map(|c| c.position_m).collect(),
            source_text: file.source.as_ref().map(|_| text.to_string()),
            source: file.source.map(toml::Spanned::into_inner),
            rerun: file.rerun,
            baseline: file.site.baseline.as_ref().map(|b| base.join(b)),
        })
    }
}

/// One `[[channels]]` table with its sensor file read (by `read_sensor`) and checked.
fn channel(
    path: &Path,
    c: &ChannelSection,
    read_sensor: SensorReader<'_>,
) -> Result<ChannelContext, SiteError> {
    let invalid = |message: String| SiteError::Invalid {
        path: path.to_owned(),
        message,
    };
    let base = path.parent().unwrap_or(Path::new("."));
    let sensor_path = base.join(&c.sensor);
    let sensor_error = |source| SiteError::Sensor {
        path: path.to_owned(),
        channel: c.id,
        source,
    };
    let sensor_text = read_sensor(&sensor_path).map_err(|source| {
        sensor_error(SensorFileError::Io {
            path: sensor_path.clone(),
            source,
        })
    })?;
    let doc = sensor_file::parse(&sensor_path, &sensor_text).map_err(sensor_error)?;
    if let Some(p) = c.position_m
        && !p.iter().all(|x| x.is_finite())
    {
        return Err(invalid(format!(
            "channel {}: position_m is not finite",
            c.id
        )));
    }
    if doc.calibration.accelerometer.is_none()
        && doc.calibration.kind != inclino_sdk::SensorKind::Tilt
    {
        return Err(invalid(format!(
            "channel {}: sensor file {} has no [accelerometer] section; an inclinometer \
             channel needs one (an empty `[accelerometer]` means an ideal triad; a tilt-only instrument is `kind = \"tilt\"`)",
            c.id,
            sensor_path.display()
        )));
    }
    if let Some(a) = c.installation_azimuth_deg
        && !a.is_finite()
    {
        return Err(invalid(format!(
            "channel {}: installation_azimuth_deg is not finite",
            c.id
        )));
    }
    let uncertainty = sensor_file::uncertainty(&sensor_path, &doc).map_err(sensor_error)?;
    Ok(ChannelContext {
        id: c.id,
        sensor_path: sensor_path.display().to_string(),
        sensor: doc.calibration,
        installation_azimuth_deg: c.installation_azimuth_deg,
        uncertainty,
    })
}

/// The `[[stages]]` tables in order, each with its `type` taken out of its options.
fn stage_specs(
    text: &str,
    tables: Vec<toml::Spanned<toml::Table>>,
) -> Result<Vec<StageSpec>, String> {
    let mut stages = Vec::with_capacity(tables.len());
    for (i, spanned) in tables.into_iter().enumerate() {
        let line = crate::toml_text::line_of(text, spanned.span().start);
        let mut options = spanned.into_inner();
        let type_name = match options.remove("type") {
            Some(toml::Value::String(t)) => t,
            Some(other) => {
                return Err(format!(
                    "line {line}: stage {}: `type` must be a string, not {other}",
                    i + 1
                ));
            }
            None => {
                return Err(format!("line {line}: stage {} has no `type`", i + 1));
            }
        };
        stages.push(StageSpec {
            index: i + 1,
            line,
            type_name,
            options,
        });
    }

    Ok(stages)
}

enum Resolve {
    Field(FieldError),
    Invalid(String),
}

fn resolve_reference(s: &SiteSection) -> Result<SiteReference, Resolve> {
    let location = match (s.latitude_deg, s.longitude_deg, &s.date) {
        (Some(lat), Some(lon), Some(date)) => Some((lat, lon, date)),
        (None, None, _) => None,
        _ => {
            return Err(Resolve::Invalid(
                "[site]: give latitude_deg and longitude_deg together (and a date for the \
                 World Magnetic Model)"
                    .into(),
            ));
        }
    };
    if let Some(lat) = s.latitude_deg
        && !(-90.0..=90.0).contains(&lat)
    {
        return Err(Resolve::Invalid(format!(
            "[site] latitude_deg = {lat} is outside [-90, 90]"
        )));
    }
    let wmm = match location {
        Some((lat, lon, date)) => {
            let date = wmm::parse_date(date).map_err(Resolve::Field)?;
            Some(wmm::earth_field(lat, lon, s.height_m, date).map_err(Resolve::Field)?)
        }
        None => None,
    };
    let measured = s.reference.as_ref();
    if let Some(m) = measured {
        if !(m.gravity.is_finite() && m.gravity > 0.0) {
            return Err(Resolve::Invalid(format!(
                "[site.reference] gravity = {} is not a positive number",
                m.gravity
            )));
        }
        if m.field_nt.is_some() != m.dip_deg.is_some() {
            return Err(Resolve::Invalid(
                "[site.reference]: give field_nt and dip_deg together".into(),
            ));
        }
    }
    let measured_field = measured.and_then(|m| m.field_nt.zip(m.dip_deg));
    let (field_nt, dip_deg, source) = match (measured_field, &wmm) {
        (Some((f, d)), _) => (Some(f), Some(d), ReferenceSource::Measured),
        (None, Some(w)) => (
            Some(w.f_nt),
            Some(w.inclination_deg),
            ReferenceSource::Wmm {
                model: "World Magnetic Model (world_magnetic_model 1.2025)".into(),
            },
        ),
        (None, None) => (None, None, ReferenceSource::None),
    };
    Ok(SiteReference {
        gravity: measured.map_or(1.0, |m| m.gravity),
        field_nt,
        dip_deg,
        declination_deg: measured
            .and_then(|m| m.declination_deg)
            .or(wmm.map(|w| w.declination_deg)),
        latitude_deg: s.latitude_deg,
        source,
    })
}

/// The identity calibration of a triad: what a sensor file without one means.
fn is_identity(t: &inclino_sdk::TriadCalibration) -> bool {
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    t.offset == [0.0; 3] && t.matrix == identity
}

impl Site {
    /// Settings that run but are probably not what was meant (docs/operating-mistakes.md):
    /// said at the start of `run` and `process`, never refused. `declared`: the stage
    /// types with what they read and write (`Registry::declarations`).
    pub fn warnings(&self, declared: &[(&'static str, Access)]) -> Vec<String> {
        let mut out = Vec::new();
        #[cfg(not(feature = "rerun"))]
        if self.rerun.is_some() {
            out.push(format!(
                "{}: the [rerun] table is ignored: this inclino was built without rerun (cargo build --no-default-features)",
                self.path.display()
            ));
        }
        let access = |t: &str| declared.iter().find(|(n, _)| *n == t).map(|(_, a)| *a);
        let calibrated_by = |a: &Access| a.writes(Columns::CalibratedTriads);
        let applied = self
            .stages
            .iter()
            .any(|s| access(&s.type_name).is_some_and(|a| calibrated_by(&a)));
        // The type that applies the sensor calibration, and the first stage that wants it
        // applied (the site's, else the first registered type's).
        let applier = declared.iter().find(|(_, a)| calibrated_by(a));
        let reads = |a: &Access| a.reads(Columns::CalibratedTriads);
        let reader = self
            .stages
            .iter()
            .map(|s| s.type_name.as_str())
            .find(|t| access(t).is_some_and(|a| reads(&a)))
            .or_else(|| declared.iter().find(|(_, a)| reads(a)).map(|(n, _)| *n));
        if !applied && let Some((applier, _)) = applier {
            let calibrated: Vec<String> = self
                .context
                .channels
                .iter()
                .filter(|c| {
                    [
                        &c.sensor.accelerometer,
                        &c.sensor.magnetometer,
                        &c.sensor.gyro,
                    ]
                    .into_iter()
                    .flatten()
                    .any(|t| !is_identity(t))
                })
                .map(|c| c.id.to_string())
                .collect();
            if !calibrated.is_empty() {
                let before = reader.map(|r| format!(" before `{r}`")).unwrap_or_default();
                out.push(format!(
                    "site file {}: there is no `{applier}` stage, so the calibrations in the sensor files of channel(s) {} (offset, matrix) are not applied: the angles come from the raw signals. Add [[stages]] type = \"{applier}\"{before}",
                    self.path.display(),
                    calibrated.join(", ")
                ));
            }
        }
        out
    }
}

/// The embedded default site and its sensor files (config/default*).
pub const DEFAULT_SITE: &str = include_str!("../config/default.toml");
pub const DEFAULT_SENSORS: &[(&str, &str)] = &[
    (
        "SIM-A.toml",
        include_str!("../config/default/sensors/SIM-A.toml"),
    ),
    (
        "SIM-B.toml",
        include_str!("../config/default/sensors/SIM-B.toml"),
    ),
    (
        "SIM-C.toml",
        include_str!("../config/default/sensors/SIM-C.toml"),
    ),
    (
        "SIM-D.toml",
        include_str!("../config/default/sensors/SIM-D.toml"),
    ),
];

/// The embedded default site, resolved.
pub fn default_site() -> Result<Site, SiteError> {
    let read = |p: &Path| -> Result<String, std::io::Error> {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        DEFAULT_SENSORS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, text)| text.to_string())
            .ok_or_else(|| {
                std::io::Error::new(std::io::ErrorKind::NotFound, "not an embedded sensor file")
            })
    };
    Site::from_text_with(
        Path::new("(embedded) config/default.toml"),
        DEFAULT_SITE,
        &read,
    )
}
