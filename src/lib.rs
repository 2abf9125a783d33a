//! inclino: raw inclinometer signals to trustworthy orientation.
//!
//! The runtime around the stages of `plugins/`: configuration (`site`, `sensor_file`), file
//! formats (`table`, `raw_csv`, `results_csv`, `events_csv`), the stage `registry` and the `pipeline`,
//! the Earth field (`wmm`), and the commands (`commands`, `cli`).

#![forbid(unsafe_code)]

pub mod archive;
pub mod atomic;
pub mod bench;
pub mod cli;
pub mod commands;
pub mod events_csv;
pub mod external;
pub mod live;
pub mod monitoring;
pub mod notify;
pub mod pipeline;
pub mod raw_csv;
pub mod registry;
pub mod report;
pub mod results_archive;
pub mod results_csv;
pub mod schema;
pub mod sensor_file;
pub mod sim;
pub mod site;
pub mod table;
pub mod toa5;
pub mod wmm;

pub use inclino_ipc as ipc;
pub use inclino_sdk as sdk;
pub use pipeline::Pipeline;
pub use registry::Registry;
pub use site::Site;
