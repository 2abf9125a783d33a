//! Zenith, azimuth, sighting angle, heading, biaxial tilt and the quality figures from
//! corrected body components.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `kernel`: the angles over columns, four samples at a time.
//! - `stage`: the orientation stage.
//! - `OrientationConfig`, `OrientationStage`: re-exported from `stage`.

#![forbid(unsafe_code)]

pub mod kernel;
pub mod stage;

pub use stage::{OrientationConfig, OrientationStage};
