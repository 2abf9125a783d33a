//! Uncertainty of every sample: the 1-sigma of zenith, azimuth and sighting angle from the
//! calibration fits' parameter covariance and the sensor noise, propagated linearly through
//! the angle functions (`propagate`), applied per sample by the stage (`stage`).
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `propagate`: first-order propagation of the calibration covariance.
//! - `stage`: the uncertainty stage.
//! - `UncertaintyConfig`, `UncertaintyStage`: re-exported from `stage`.

#![forbid(unsafe_code)]

pub mod propagate;
pub mod stage;

pub use stage::{UncertaintyConfig, UncertaintyStage};
