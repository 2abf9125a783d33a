//! Zenith, azimuth, sighting angle, heading, biaxial tilt and the quality figures from
//! corrected body components.

#![forbid(unsafe_code)]

pub mod kernel;
pub mod stage;

pub use stage::{OrientationConfig, OrientationStage};
