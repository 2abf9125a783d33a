//! One module a command.

pub mod calibrate;
pub mod field;
pub mod process;
