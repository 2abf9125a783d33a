//! inclino: raw inclinometer signals to trustworthy orientation.
//!
//! The runtime around the stages of `plugins/`: configuration (`site`, `sensor_file`), file
//! formats (`table`, `raw_csv`, `results_csv`, `events_csv`, `toa5`), the stage `registry`
//! and the `pipeline`, the offline path (`offline`) and the live one (`live`), the archives
//! (`archive`, `results_archive`), monitoring and notifications (`monitoring`, `notify`), and
//! the Earth field (`wmm`). The command line is the binary's (src/bin/inclino), not this
//! library's.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `archive`: the raw archive: Arrow IPC files of raw samples, written, read, sealed and checked.
//! - `atomic`: output files that appear whole or not at all.
//! - `convert`: between the shared-memory payloads and the stages' batch.
//! - `events_csv`: the events CSV.
//! - `external`: the out-of-process stage (`type = "external"`).
//! - `live`: the live pipeline on shared memory (`inclino run`): sources, workers, checkpoints,
//!   status.
//! - `monitoring`: baselines and the site's `[[alarms]]`, resolved for the `movement` stage.
//! - `notify`: the notifier: alarm events to a spool, delivered to webhooks and commands.
//! - `offline`: `inclino process`: the stages over a raw samples CSV.
//! - `pipeline`: the configured stages in order over each batch, and the intake checks.
//! - `procfs`: CPU time and resident memory of a process, from /proc.
//! - `raw_csv`: the raw samples CSV.
//! - `registry`: stage `type` names to their builders and declarations.
//! - `repeats`: the repeat rule across pipeline restarts.
//! - `report`: `inclino report`: the static HTML report of a results archive.
//! - `results_archive`: the results archive: Parquet by day, written, read, checked and aggregated.
//! - `results_csv`: the results CSV.
//! - `schema`: the columns and flags of the CSVs, for subscribers in other languages.
//! - `sensor_file`: sensor calibration files: read, checked and written.
//! - `sim`: synthetic sensors and runs from the forward model.
//! - `site`: the site file, resolved into the runtime's `SiteContext`.
//! - `source_config`: the site's `[source]` table, read and checked with the site.
//! - `table`: a CSV reader that names the file and line of every cell.
//! - `toa5`: Campbell Scientific TOA5 logger files.
//! - `toml_text`: TOML errors as one message with the line and key.
//! - `wmm`: the Earth's field at a site and date (World Magnetic Model).
//! - `workload`: the benchmark's seeded data and exchange files.
//! - `ipc`: the crate `inclino_ipc`, re-exported.
//! - `sdk`: the crate `inclino_sdk`, re-exported.
//! - `Pipeline`: re-exported from `pipeline`.
//! - `Registry`: re-exported from `registry`.
//! - `Site`: re-exported from `site`.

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
pub mod source_config;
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
