//! inclino's integration tests: one binary, one module a concern.

mod access;
mod anomaly;
mod archive_faults;
mod bad_input;
mod bench;
mod budget;
mod common;
mod examples;
mod field;
mod fuzz;
mod golden;
mod health;
mod hot_path;
mod live;
mod monitoring;
mod plugins;
mod record;
mod rerun;
mod rerun_monitoring;
mod resume;
mod round_trip;
