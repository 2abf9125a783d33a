//! Magnetic deviation of the sensor's own body ("type 1"): the hard-iron fit from a turn
//! about axis 3 (`hard_iron`), the A..E deviation curve and its fit (`curve`), and the stage
//! that corrects the azimuth (`stage`).
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `curve`: the A..E deviation curve and its fit.
//! - `hard_iron`: hard iron from a turn about axis 3.
//! - `soft_iron`: the turn's ellipse and the in-plane soft-iron correction.
//! - `stage`: the deviation stage.
//! - `curve::*`: every public item of `curve`, re-exported at the root.
//! - `hard_iron::*`: every public item of `hard_iron`, re-exported at the root.
//! - `DeviationConfig`, `DeviationStage`: re-exported from `stage`.

#![forbid(unsafe_code)]

pub mod curve;
pub mod hard_iron;
pub mod soft_iron;
pub mod stage;

pub use curve::*;
pub use hard_iron::*;
pub use stage::{DeviationConfig, DeviationStage};
