//! Uncertainty of every sample: the 1-sigma of zenith, azimuth and sighting angle from the
//! calibration fits' parameter covariance and the sensor noise, propagated linearly through
//! the angle functions (`propagate`), applied per sample by the stage (`stage`).

#![forbid(unsafe_code)]

pub mod propagate;
pub mod stage;

pub use stage::{UncertaintyConfig, UncertaintyStage};
