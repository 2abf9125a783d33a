//! Zero signals, transfer coefficients and misalignments of a triad: the rotary-table fit
//! (`rotary`) and the stage that applies `v = S^-1 (u - o)` (`stage`).

#![forbid(unsafe_code)]

pub mod field;
pub mod field_sim;
pub mod rotary;
pub mod stage;

pub use rotary::*;
pub use stage::{MisalignmentConfig, MisalignmentStage};
