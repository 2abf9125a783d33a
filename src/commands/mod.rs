//! One module a command.

pub mod budget;
pub mod calibrate;
pub mod field;
pub mod process;
pub mod run;
pub mod subscribe;
