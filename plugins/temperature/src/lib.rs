//! Second-order temperature compensation per sensing axis: the thermal-run fit (`thermal`)
//! and the stage that removes the drift (`stage`).
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `stage`: the temperature stage.
//! - `thermal`: the thermal fit.
//! - `TemperatureConfig`, `TemperatureStage`: re-exported from `stage`.
//! - `thermal::*`: every public item of `thermal`, re-exported at the root.

#![forbid(unsafe_code)]

pub mod stage;
pub mod thermal;

pub use stage::{TemperatureConfig, TemperatureStage};
pub use thermal::*;
