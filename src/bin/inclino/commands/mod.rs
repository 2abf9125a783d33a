//! One module a command.

pub mod baseline;
pub mod bench;
pub mod budget;
pub mod calibrate;
pub mod field;
pub mod import;
pub mod publish_events;
pub mod query;
pub mod record;
pub mod replay;
pub mod report;
pub mod reprocess;
pub mod run;
pub mod subscribe;
pub mod verify;
#[cfg(feature = "rerun")]
pub mod view;
