//! The stage contract: a small lifecycle (build from config, then process batches) and the
//! site context a stage is built against.

use serde::de::DeserializeOwned;

use crate::batch::Batch;
use crate::calibration::SensorCalibration;
use crate::uncertainty::CalibrationUncertainty;

/// One processing step, owned by the thread that runs the pipeline (a stage may hold
/// shared-memory ports, which stay on their thread). The hot path (`process`) allocates
/// nothing, does no I/O (an out-of-process stage excepted: that is its job), never
/// panics on data and never reads the clock: time comes from the samples.
pub trait Stage {
    /// The `type` name it was built from.
    fn type_name(&self) -> &'static str;
    /// Works on every sample of the batch in place.
    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError>;

    /// What the stage learned from the data that a restarted pipeline must not learn
    /// again from newer data (the anomaly detector's reference field of each channel: a
    /// disturbance present at the restart would be learned as normal): per channel slot
    /// one line of text, pushed to `out`. Kept in the pipeline's checkpoint. Not on the
    /// hot path (about once a second). Most stages learn nothing.
    fn learned(&self, out: &mut Vec<(u32, String)>) {
        let _ = out;
    }

    /// Takes back a line `learned` gave for `slot`; a line it cannot read is an error
    /// (said in words).
    fn restore(&mut self, slot: u32, line: &str) -> Result<(), String> {
        let _ = (slot, line);
        Err(format!(
            "stage `{}` keeps nothing to restore",
            self.type_name()
        ))
    }
}

/// A failure inside `process` that stops the pipeline (data problems are flags, not errors).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StageError {
    #[error("stage `{stage}`: sample of channel slot {slot} is outside the site's channel table")]
    UnknownSlot { stage: &'static str, slot: u32 },
}

/// A failure to build a stage from its configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    #[error("stage `{stage}`: key `{key}`: {reason}")]
    BadOption {
        stage: &'static str,
        key: &'static str,
        reason: String,
    },
    #[error("stage `{stage}` needs {what}")]
    MissingInput { stage: &'static str, what: String },
}

/// The parts of a batch a stage can read or write, for the runtime's checks of the stage
/// order and for what the results carry (docs/architecture.md, "Adding a stage"). Flags
/// and events are not listed: any stage may raise them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Columns {
    /// The sensor triads as acquired. A stage that reads them must come before every
    /// stage that writes `CorrectedTriads` or `CalibratedTriads`.
    RawTriads,
    /// The triads as the stages before left them; a stage that writes them corrects them
    /// (the temperature drift).
    CorrectedTriads,
    /// The triads with the sensor file's calibration (offset, matrix, hard iron) applied:
    /// ideal body components. The stage that writes them applies the sensor calibration
    /// (without one the angles come from the raw signals: a warning, not an error).
    CalibratedTriads,
    /// Zenith, azimuth, sighting, heading, |g|, |T|, dip and the gyro azimuth.
    Angles,
    /// Tilt1 and tilt2.
    Tilts,
    /// The 1-sigma columns of zenith, azimuth and sighting.
    Uncertainty,
    /// The change since the baseline, its rate, the displacement and the alarm level.
    Movement,
}

impl Columns {
    /// In words, for messages.
    pub fn words(self) -> &'static str {
        match self {
            Columns::RawTriads => "the raw signals",
            Columns::CorrectedTriads => "the corrected signals",
            Columns::CalibratedTriads => "the calibrated signals",
            Columns::Angles => "the angles",
            Columns::Tilts => "the tilts",
            Columns::Uncertainty => "the uncertainty columns",
            Columns::Movement => "the movement columns",
        }
    }

    /// A result column group (not triads): one a stage reads must be written by a stage
    /// before it.
    pub fn is_result(self) -> bool {
        !matches!(
            self,
            Columns::RawTriads | Columns::CorrectedTriads | Columns::CalibratedTriads
        )
    }
}

/// What a stage reads and writes (`StagePlugin::ACCESS`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Access {
    pub reads: &'static [Columns],
    pub writes: &'static [Columns],
}

impl Access {
    /// Declares nothing: the runtime checks nothing about the stage's place.
    pub const NONE: Access = Access {
        reads: &[],
        writes: &[],
    };

    pub fn reads(&self, c: Columns) -> bool {
        self.reads.contains(&c)
    }

    pub fn writes(&self, c: Columns) -> bool {
        self.writes.contains(&c)
    }

    /// Whether it changes the triads (a stage that reads the raw ones must come before).
    pub fn corrects(&self) -> bool {
        self.writes(Columns::CorrectedTriads) || self.writes(Columns::CalibratedTriads)
    }
}

/// A stage type that can be built from its TOML table (the registry's entry).
pub trait StagePlugin {
    /// The `type` name in `[[stages]]`.
    const TYPE: &'static str;
    /// What its `process` reads and writes; the runtime refuses a stage order that
    /// contradicts it. The default declares nothing (nothing is checked).
    const ACCESS: Access = Access::NONE;
    /// Its options; `#[serde(deny_unknown_fields)]`, every field with a default.
    type Config: DeserializeOwned;
    fn build(config: Self::Config, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError>;
}

/// Where the site's reference field values came from.
#[derive(Debug, Clone, PartialEq)]
pub enum ReferenceSource {
    /// `[site.reference]`, measured at installation.
    Measured,
    /// The World Magnetic Model for the site's position and date.
    Wmm { model: String },
    /// No location and no measurement: only gravity (G = 1) is known.
    None,
}

/// The reference vectors at the site (docs/math.md, "External stationary anomaly").
#[derive(Debug, Clone, PartialEq)]
pub struct SiteReference {
    /// |g| in g.
    pub gravity: f64,
    /// |T| in nT, when known.
    pub field_nt: Option<f64>,
    /// Dip in degrees, positive down, when known.
    pub dip_deg: Option<f64>,
    /// Magnetic declination D in degrees (true = magnetic + D), when known.
    pub declination_deg: Option<f64>,
    /// Site latitude, degrees, when known (Earth rate).
    pub latitude_deg: Option<f64>,
    pub source: ReferenceSource,
}

impl Default for SiteReference {
    fn default() -> Self {
        Self {
            gravity: 1.0,
            field_nt: None,
            dip_deg: None,
            declination_deg: None,
            latitude_deg: None,
            source: ReferenceSource::None,
        }
    }
}

/// One configured channel, by slot.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelContext {
    pub id: u32,
    /// Where its calibration came from (for messages).
    pub sensor_path: String,
    pub sensor: SensorCalibration,
    pub installation_azimuth_deg: Option<f64>,
    /// The calibration fits' covariance and noise (from the sensor file's `[fit]` tables),
    /// for the uncertainty stage; empty when the file records none.
    pub uncertainty: CalibrationUncertainty,
}

/// Which optional input columns the data source carries.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InputColumns {
    pub magnetometer: bool,
    pub gyro: bool,
    pub temperature: bool,
}

/// What a stage is built against.
#[derive(Debug, Clone, Default)]
pub struct SiteContext {
    pub name: String,
    pub reference: SiteReference,
    /// The channel table; `Batch::slot` indexes it.
    pub channels: Vec<ChannelContext>,
    pub inputs: InputColumns,
    /// The channels this pipeline takes (a live pipeline's workers share them out): a
    /// stage that watches for channels missing ignores the others.
    pub share: ChannelShare,
    /// Baselines, groups, gauge lengths and alarm rules (the `movement` stage).
    pub monitoring: crate::monitoring::Monitoring,
}

/// The slots `slot % of == index` of a site's channel table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelShare {
    pub index: u32,
    pub of: u32,
}

impl Default for ChannelShare {
    /// Every channel.
    fn default() -> Self {
        Self { index: 0, of: 1 }
    }
}

impl ChannelShare {
    #[inline]
    pub fn takes(&self, slot: u32) -> bool {
        self.of <= 1 || slot % self.of == self.index
    }
}
