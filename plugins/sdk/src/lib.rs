//! inclino's plugin SDK: the contract shared by the runtime and every stage.
//!
//! - `model`: frames, the Euler-Krylov rotation and the angles (docs/math.md).
//! - `calibration`: a sensor's calibration file and its forward model.
//! - `alarm`: alarm levels, quantities and units (the `movement` stage, the notifier).
//! - `batch`: the structure-of-arrays batch that stages work on.
//! - `stage`: the `Stage` lifecycle and the context a stage is built against.
//! - `flags`: per-sample flag bits and their words.
//! - `lsq`: least squares with the statistics calibration reports need.
//! - `monitoring`: baselines, gauge lengths and alarm rules, as the site resolves them.
//! - `rng`: a small reproducible random generator for simulations.
//! - `uncertainty`: a channel's calibration covariance and noise, for the uncertainty stage.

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
