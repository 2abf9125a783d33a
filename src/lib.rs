//! inclino: raw inclinometer signals to trustworthy orientation.
//!
//! The runtime around the stages of `plugins/`: configuration (`site`, `sensor_file`), file
//! formats (`table`, `raw_csv`, `results_csv`, `events_csv`, `toa5`), the stage `registry`
//! and the `pipeline`, the offline path (`offline`) and the live one (`live`), the archives
//! (`archive`, `results_archive`), monitoring and notifications (`monitoring`, `notify`), and
//! the Earth field (`wmm`). The command line is the binary's (src/bin/inclino), not this
//! library's.

#![forbid(unsafe_code)]

pub mod archive;
pub mod atomic;
pub mod convert;
pub mod events_csv;
pub mod external;
pub mod live;
pub mod monitoring;
pub mod notify;
pub mod offline;
pub mod pipeline;
pub mod procfs;
pub mod raw_csv;
pub mod registry;
pub mod repeats;
pub mod report;
pub mod results_archive;
pub mod results_csv;
pub mod schema;
pub mod sensor_file;
pub mod sim;
pub mod site;
pub mod table;
pub mod toa5;
pub mod toml_text;
pub mod wmm;
pub mod workload;

pub use inclino_ipc as ipc;
pub use inclino_sdk as sdk;
pub use pipeline::Pipeline;
pub use registry::Registry;
pub use site::Site;
