//! Zero signals, transfer coefficients and misalignments of a triad: the rotary-table fit
//! (`rotary`) and the stage that applies `v = S^-1 (u - o)` (`stage`).
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `field`: calibration without a rotary table.
//! - `field_sim`: simulated field-calibration logs.
//! - `rotary`: the rotary-table fit of one triad.
//! - `stage`: the misalignment stage.
//! - `rotary::*`: every public item of `rotary`, re-exported at the root.
//! - `MisalignmentConfig`, `MisalignmentStage`: re-exported from `stage`.

#![forbid(unsafe_code)]

pub mod field;
pub mod field_sim;
pub mod rotary;
pub mod stage;

pub use rotary::*;
pub use stage::{MisalignmentConfig, MisalignmentStage};
