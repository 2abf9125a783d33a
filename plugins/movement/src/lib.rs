//! The `movement` stage: what a monitoring engineer asks of a structure. Per sample, the
//! change of tilt since the channel's baseline (tilt1, tilt2, the resultant and its
//! direction, the displacement over a gauge length, the rate of change) and, per channel
//! and alarm rule, a level (normal, alert, alarm, action) decided on a moving median with
//! persistence and hysteresis, plus a no-data state. docs/monitoring.md is its manual.
//!
//! Flagged samples (invalid, saturated, stuck, spike, time going back, |g| wrong, a
//! magnetic anomaly) get their change computed but never move the smoothing, so a spike,
//! a crane standing by a sensor or a failing element cannot raise a level.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `EXCLUDED_FLAGS`, `MovementConfig`, `MovementStage`: re-exported from `stage`.

#![forbid(unsafe_code)]

mod rate;
mod rule;
mod smoothing;
mod stage;

pub use stage::{EXCLUDED_FLAGS, MovementConfig, MovementStage};
