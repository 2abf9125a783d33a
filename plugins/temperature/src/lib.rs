//! Second-order temperature compensation per sensing axis: the thermal-run fit (`thermal`)
//! and the stage that removes the drift (`stage`).

#![forbid(unsafe_code)]

pub mod stage;
pub mod thermal;

pub use stage::{TemperatureConfig, TemperatureStage};
pub use thermal::*;
