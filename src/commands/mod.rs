//! One module a command.

pub mod baseline;
pub mod bench;
pub mod budget;
pub mod calibrate;
pub mod field;
pub mod import;
pub mod process;
pub mod publish_events;
pub mod record;
pub mod replay;
pub mod run;
pub mod subscribe;
#[cfg(feature = "rerun")]
pub mod view;
