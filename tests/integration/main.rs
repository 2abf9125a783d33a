//! inclino's integration tests: one binary, one module a concern.

mod bad_input;
mod common;
mod examples;
mod field;
mod golden;
mod round_trip;
