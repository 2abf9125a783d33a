//! inclino's plugin SDK: the contract shared by the runtime and every stage.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `alarm`: alarm levels, quantities and units.
//! - `batch`: the structure-of-arrays batch stages work on.
//! - `calibration`: a sensor's calibration and its forward model.
//! - `event`: events and their kinds and levels.
//! - `flags`: per-sample flag bits and their words.
//! - `lsq`: least squares with the statistics fit reports need.
//! - `model`: frames, the Euler-Krylov rotation and the angles (docs/math.md).
//! - `monitoring`: baselines, gauge lengths and alarm rules as the site resolves them.
//! - `rng`: a small reproducible random generator.
//! - `stage`: the `Stage` lifecycle, declarations and the context a stage is built against.
//! - `uncertainty`: a channel's calibration covariance and noise.
//! - `AlarmLevel`, `AlarmQuantity`, `AlarmUnit`: re-exported from `alarm`.
//! - `Batch`, `EVENTS_PER_BATCH`, `RawInput`, `Results`, `TriadColumns`: re-exported from `batch`.
//! - `CalibrationError`, `SensorCalibration`, `SensorKind`, `TemperatureCoefficients`,
//!   `TriadCalibration`, `TriadKind`: re-exported from `calibration`.
//! - `Event`, `EventKind`, `EventLevel`: re-exported from `event`.
//! - `FLAG_WORDS`, `Flag`, `flag_words`: re-exported from `flags`.
//! - `Angles`, `Mat3`, `Orientation`, `Vec3`: re-exported from `model`.
//! - `AlarmRule`, `ChannelBaseline`, `ChannelMonitoring`, `Monitoring`, `ThermalTilt`: re-exported
//!   from `monitoring`.
//! - `Access`, `BuildError`, `ChannelContext`, `ChannelShare`, `Columns`, `InputColumns`,
//!   `ReferenceSource`, `SiteContext`, `SiteReference`, `Stage`, `StageError`, `StagePlugin`:
//!   re-exported from `stage`.
//! - `CalibrationUncertainty`, `TriadUncertainty`: re-exported from `uncertainty`.

#![forbid(unsafe_code)]

pub mod alarm;
pub mod batch;
pub mod calibration;
pub mod event;
pub mod flags;
pub mod lsq;
pub mod model;
pub mod monitoring;
pub mod rng;
pub mod stage;
pub mod uncertainty;

pub use alarm::{AlarmLevel, AlarmQuantity, AlarmUnit};
pub use batch::{Batch, EVENTS_PER_BATCH, RawInput, Results, TriadColumns};
pub use calibration::{
    CalibrationError, SensorCalibration, SensorKind, TemperatureCoefficients, TriadCalibration,
    TriadKind,
};
pub use event::{Event, EventKind, EventLevel};
pub use flags::{FLAG_WORDS, Flag, flag_words};
pub use model::{Angles, Mat3, Orientation, Vec3};
pub use monitoring::{AlarmRule, ChannelBaseline, ChannelMonitoring, Monitoring, ThermalTilt};
pub use stage::{
    Access, BuildError, ChannelContext, ChannelShare, Columns, InputColumns, ReferenceSource,
    SiteContext, SiteReference, Stage, StageError, StagePlugin,
};
pub use uncertainty::{CalibrationUncertainty, TriadUncertainty};
