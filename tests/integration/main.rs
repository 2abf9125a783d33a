//! inclino's integration tests: one binary, one module a concern.

mod access;
mod anomaly;
mod archive_faults;
mod bad_input;
mod bench;
mod budget;
mod common;
mod docs;
mod examples;
mod field;
mod field_calibration;
mod fuzz;
mod golden;
mod health;
mod hot_path;
mod layering;
mod live;
mod mistakes;
mod mistakes_settings;
mod modbus;
mod modbus_rig;
mod monitoring;
mod monitoring_example;
mod notify;
mod plugins;
mod process;
mod record;
mod report;
#[cfg(feature = "rerun")]
mod rerun;
#[cfg(feature = "rerun")]
mod rerun_monitoring;
mod results_archive;
mod resume;
mod round_trip;
mod soft_iron;
mod tilt;
mod toa5_tail;
#[cfg(not(feature = "rerun"))]
mod without_rerun;
