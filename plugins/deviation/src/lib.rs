//! Magnetic deviation of the sensor's own body ("type 1"): the hard-iron fit from a turn
//! about axis 3 (`hard_iron`), the A..E deviation curve and its fit (`curve`), and the stage
//! that corrects the azimuth (`stage`).

#![forbid(unsafe_code)]

pub mod curve;
pub mod hard_iron;
pub mod soft_iron;
pub mod stage;

pub use curve::*;
pub use hard_iron::*;
pub use stage::{DeviationConfig, DeviationStage};
