//! inclino's Rerun sink: a site's results and events, as a Rerun recording for the viewer
//! or an .rrd file.
//!
//! It is a subscriber like any other (`inclino subscribe`, a SCADA bridge): it runs on its
//! own thread inside `inclino run`, or as its own process (`inclino view`), and never on
//! the pipeline's path. The pipeline publishes results with drop-for-slow-subscriber
//! delivery, so a slow sink loses batches at its own subscriber and nobody else does; it
//! counts what it lost and writes that into the recording.
//!
//! What is in a recording (entity paths in `layout`):
//! - `series/<quantity>`: zenith, azimuth, tilt 1 and 2, |g|, |T|, dip and temperature,
//!   one entity per quantity with the channels as its instances (one chunk per quantity
//!   per send, whatever the number of channels), decimated to a display rate
//!   (`decimate`): each point the last sample of its interval; `envelope/<quantity>/min`
//!   and `/max` hold the interval's extremes where it held more than one sample;
//!   `series/tilt_change_deg` (since the channel's first sample) and `series/flags` (the
//!   OR of the interval's flag bits);
//! - `events/ch<id>`: every event as a text line with its level;
//! - `structure/...`: the sensors at their site positions with their body axes from the
//!   measured angles (`structure`), coloured by tilt change; channels flagged `anomaly`
//!   and the anomaly vectors the anomaly stage estimated;
//! - `summary/...`: the tilt change of every channel as a bar chart, channels flagged per
//!   flag word (from the sdk's flag list, so a new flag appears by itself);
//! - `sink/...`: what the sink received, missed and decimated, and its log.
//!
//! Every row is on one timeline, `sample_time`, from the samples' own `t_s`; the blueprint
//! (`blueprint`) puts an overview first.
//!
//! This is the only crate of the workspace that depends on `rerun`.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `blueprint`: the layout sent with a recording.
//! - `config`: the site file's `[rerun]` table.
//! - `decimate`: decimation to a display rate with min/max envelopes.
//! - `layout`: entity paths, quantities and the channel table.
//! - `monitor`: a monitoring site's state, as the overview shows it.
//! - `sink`: the sink: a subscriber that writes a Rerun recording.
//! - `structure`: the 3D picture of a sensor.
//! - `target`: where a recording goes.
//! - `ConfigError`, `RerunConfig`, `TimelineKind`: re-exported from `config`.
//! - `Channels`: re-exported from `layout`.
//! - `SinkControl`, `SinkCounters`, `SinkError`, `SinkOptions`, `SinkSummary`, `SinkThread`, `run`:
//!   re-exported from `sink`.
//! - `Target`, `TargetError`: re-exported from `target`.

pub mod blueprint;
pub mod config;
pub mod decimate;
pub mod layout;
pub mod monitor;
pub mod sink;
pub mod structure;
pub mod target;

pub use config::{ConfigError, RerunConfig, TimelineKind};
pub use layout::Channels;
pub use sink::{SinkControl, SinkCounters, SinkError, SinkOptions, SinkSummary, SinkThread, run};
pub use target::{Target, TargetError};
