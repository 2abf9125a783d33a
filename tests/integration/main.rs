//! inclino's integration tests: one binary, one module a concern.

mod anomaly;
mod bad_input;
mod budget;
mod common;
mod examples;
mod field;
mod golden;
mod live;
mod plugins;
mod record;
mod rerun;
mod round_trip;
