//! inclino's integration tests: one binary, one module a concern.

mod anomaly;
mod archive_faults;
mod bad_input;
mod budget;
mod common;
mod examples;
mod field;
mod fuzz;
mod golden;
mod live;
mod plugins;
mod record;
mod round_trip;
