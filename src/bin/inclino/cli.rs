//! The command line (docs/interfaces.md): parsing, dispatch, and the one-message error path.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

use crate::commands::{budget, calibrate, field};
use inclino::offline as process;

#[derive(Debug, Parser)]
#[command(
    name = "inclino",
    version,
    about = "Raw inclinometer signals to corrected orientation: zenith, azimuth, sighting angle, tilt",
    long_about = None
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the configured stages over a raw samples CSV, offline.
    Process {
        /// The site configuration (TOML).
        #[arg(long)]
        config: PathBuf,
        /// Raw samples CSV: channel,t_s,a1,a2,a3[,m1,m2,m3][,w1,w2,w3][,temp_c].
        #[arg(long)]
        input: PathBuf,
        /// Results CSV to write (appears only when complete).
        #[arg(long)]
        output: PathBuf,
        /// Events CSV to write (gaps, sensor-health episodes, anomalies, ...), as
        /// `inclino subscribe --events` writes it.
        #[arg(long)]
        events: Option<PathBuf>,
    },
    /// A site's baseline (reference tilts per channel) from a window of raw data
    /// (docs/monitoring.md); with --rebase, one channel's after a sensor swap.
    Baseline {
        /// The site configuration (TOML); its `movement` stage and baseline are not used.
        #[arg(long)]
        config: PathBuf,
        /// Raw samples CSV.
        #[arg(long, required_unless_present = "archive", conflicts_with = "archive")]
        input: Option<PathBuf>,
        /// An archive folder of `inclino record` instead of a CSV.
        #[arg(long)]
        archive: Option<PathBuf>,
        /// Start of the window: the data's t_s, or an ISO 8601 time (2026-12-16T08:00:00Z).
        #[arg(long, allow_hyphen_values = true)]
        start: String,
        /// Length of the window, s.
        #[arg(long)]
        duration: f64,
        /// The baseline file to write (appears only when complete).
        #[arg(long)]
        output: PathBuf,
        /// Fit the structure's thermal tilt (tilt against temperature, beside a linear
        /// trend) over the period from this start ...
        #[arg(
            long = "thermal-start",
            allow_hyphen_values = true,
            requires = "thermal_duration"
        )]
        thermal_start: Option<String>,
        /// ... of this length, s.
        #[arg(long = "thermal-duration", requires = "thermal_start")]
        thermal_duration: Option<f64>,
        /// Make this channel's baseline after its sensor was replaced: its change goes on
        /// from where the old sensor left it; the other channels keep the old baseline.
        #[arg(long, requires_all = ["previous_config", "previous_input"])]
        rebase: Option<u32>,
        /// With --rebase: the site file as it was with the old sensor (and its baseline).
        #[arg(long = "previous-config")]
        previous_config: Option<PathBuf>,
        /// With --rebase: raw samples of the old sensor up to the swap.
        #[arg(long = "previous-input")]
        previous_input: Option<PathBuf>,
        /// With --rebase: the old sensor's change is averaged over its last this many s.
        #[arg(long = "previous-window", default_value_t = 600.0)]
        previous_window: f64,
    },
    /// The live pipeline on shared memory. Without --config: the embedded default site
    /// (a simulated foundation).
    Run {
        /// The site configuration (TOML) with a [source] table.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stop after this many seconds (default: until SIGINT or SIGTERM, or the end of a
        /// csv source).
        #[arg(long)]
        duration: Option<f64>,
        /// Which part runs in this process.
        #[arg(long, value_enum, default_value_t = inclino::live::Role::All)]
        role: inclino::live::Role,
        /// No status line.
        #[arg(long)]
        quiet: bool,
        /// Create this file once the shared-memory ports are up.
        #[arg(long = "ready-file")]
        ready_file: Option<PathBuf>,
        /// Pipeline roles: keep the counters in this JSON file (rewritten at every status
        /// line and at the end; docs/live.md).
        #[arg(long = "status-json", value_name = "FILE")]
        status_json: Option<PathBuf>,
        /// Publisher role: wait until the raw service has this many subscribers.
        #[arg(long = "wait-for-subscribers", default_value_t = 0)]
        wait_for_subscribers: usize,
        /// Pipeline threads, each on its share of the channels (one core each; at most 16).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=16))]
        workers: u16,
        #[command(flatten)]
        resume: crate::commands::run::ResumeArgs,
        #[command(flatten)]
        rerun: crate::commands::run::RerunArgs,
        /// No Rerun recording (without --config, the embedded site writes one by default).
        #[arg(long = "no-rerun", conflicts_with_all = ["rrd", "viewer", "connect"])]
        no_rerun: bool,
        /// Run the notifier of this file (docs/notifications.md) on a thread of this
        /// process, as `inclino notify` would.
        #[arg(long, value_name = "NOTIFY.toml")]
        notify: Option<PathBuf>,
    },
    /// Deliver a site's alarm events to a webhook and/or a command, through a persistent
    /// spool, each exactly once (at least once, with an idempotency key); repeat an
    /// unacknowledged action alarm (docs/notifications.md).
    Notify {
        /// The site name (`[site] name`): listens on `inclino/<site>/events`.
        #[arg(long)]
        site: String,
        /// The notifier's file (TOML): spool, webhook, command, retry, repeat_action_s.
        #[arg(long, value_name = "NOTIFY.toml")]
        config: PathBuf,
        /// Stop after this many seconds (default: until SIGINT or SIGTERM).
        #[arg(long)]
        duration: Option<f64>,
        /// Keep the counters in this JSON file (rewritten every status interval and at exit).
        #[arg(long = "status-json", value_name = "FILE")]
        status_json: Option<PathBuf>,
        /// Create this file once subscribed and the spool is read.
        #[arg(long = "ready-file")]
        ready_file: Option<PathBuf>,
        /// No status lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Acknowledge a channel's alarm: appended to the ack journal and published as an
    /// `alarm_acknowledged` event (stops the repeats of an action alarm).
    Ack {
        /// The site name.
        #[arg(long)]
        site: String,
        #[arg(long)]
        channel: u32,
        /// The level acknowledged: alert, alarm or action.
        #[arg(long)]
        level: String,
        /// Who acknowledges.
        #[arg(long)]
        by: String,
        #[arg(long)]
        note: Option<String>,
        /// The notifier's file, whose `ack_journal` is appended to.
        #[arg(long, value_name = "NOTIFY.toml", required_unless_present = "journal")]
        config: Option<PathBuf>,
        /// The journal to append to (instead of the notifier file's).
        #[arg(long, value_name = "FILE", conflicts_with = "config")]
        journal: Option<PathBuf>,
    },
    /// Publish the rows of an events CSV on a site's events service (a drill of the
    /// notification chain).
    PublishEvents {
        /// The site name: publishes on `inclino/<site>/events`.
        #[arg(long)]
        site: String,
        /// Events CSV: t_s,seq,channel,kind,level,v1,...,v6 (as `process --events` writes).
        #[arg(long)]
        input: PathBuf,
        /// Wait this many ms between rows (0: all at once).
        #[arg(long = "interval-ms", default_value_t = 0)]
        interval_ms: u64,
        /// Wait until the events service has this many subscribers.
        #[arg(long = "wait-for-subscribers", default_value_t = 1)]
        wait_for_subscribers: usize,
    },
    /// Show a running site in Rerun: subscribe to its results and events from another
    /// process and write a recording (a file by default) or stream it to a viewer.
    View {
        /// The site file: its channels, their positions and the [rerun] options (default:
        /// the embedded default site).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Subscribe to this site name instead of the site file's (without --config:
        /// channels are drawn as they appear, on a row, with the default options).
        #[arg(long)]
        site: Option<String>,
        #[command(flatten)]
        rerun: crate::commands::run::RerunArgs,
        /// Stop after this many seconds (default: until SIGINT or SIGTERM).
        #[arg(long)]
        duration: Option<f64>,
        /// Create this file once subscribed.
        #[arg(long = "ready-file")]
        ready_file: Option<PathBuf>,
    },
    /// Subscribe to a site's results and events and write them as CSV.
    Subscribe {
        /// The site name (`[site] name`; the default site is `default`).
        #[arg(long)]
        site: String,
        /// Results CSV to write (complete when the command ends).
        #[arg(long)]
        output: PathBuf,
        /// Events CSV to write.
        #[arg(long)]
        events: Option<PathBuf>,
        /// Stop after this many samples.
        #[arg(long)]
        count: Option<u64>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Create this file once subscribed.
        #[arg(long = "ready-file")]
        ready_file: Option<PathBuf>,
        /// Act as a slow consumer: sleep this many ms after each batch.
        #[arg(long = "slow-ms", default_value_t = 0, hide = true)]
        slow_ms: u64,
        /// Batches this subscriber holds unread (at most the service's 64).
        #[arg(long, default_value_t = 64)]
        buffer: usize,
    },
    /// Record a site's raw service into rotating Arrow IPC files (a lossless archive).
    Record {
        /// The site name (`[site] name`): records `inclino/<site>/raw`.
        #[arg(long)]
        site: String,
        /// Folder for the archive files (created if needed).
        #[arg(long)]
        output: PathBuf,
        /// Close a file once it reaches this many MB.
        #[arg(long = "rotate-mb", default_value_t = 256.0)]
        rotate_mb: f64,
        /// Close a file before a sample this many seconds (sample time) after its first.
        #[arg(long = "rotate-s")]
        rotate_s: Option<f64>,
        /// Stop after this many wall seconds (default: until SIGINT or SIGTERM).
        #[arg(long)]
        duration: Option<f64>,
        /// Stop after this many samples.
        #[arg(long)]
        count: Option<u64>,
        /// Create this file once subscribed.
        #[arg(long = "ready-file")]
        ready_file: Option<PathBuf>,
        /// Write the samples received as a record batch at least this often (wall
        /// seconds): what a killed recorder can lose.
        #[arg(long = "flush-s", default_value_t = 1.0)]
        flush_s: f64,
        /// While the archive cannot be written (disk full), hold up to this many MB of
        /// samples in memory, written once it can be; samples beyond are counted lost.
        #[arg(long = "backlog-mb", default_value_t = 64.0)]
        backlog_mb: f64,
        /// Record the site's results and events instead, into day-partitioned Parquet
        /// files, each result once across pipeline restarts (docs/results-archive.md).
        #[arg(long)]
        results: bool,
    },
    /// A raw archive through the site's pipeline at full speed into a results archive.
    Reprocess {
        /// The site file.
        #[arg(long)]
        config: PathBuf,
        /// The raw archive folder (`inclino record --output`).
        #[arg(long)]
        archive: PathBuf,
        /// Folder of the results archive (created if needed).
        #[arg(long)]
        output: PathBuf,
        /// Only samples at or after this time: Unix seconds or a UTC date
        /// YYYY-MM-DD[THH:MM[:SS]].
        #[arg(long, value_parser = crate::commands::reprocess::parse_time)]
        from: Option<f64>,
        /// Only samples before this time.
        #[arg(long, value_parser = crate::commands::reprocess::parse_time)]
        to: Option<f64>,
        /// Close a results file once its journal reaches this many MB.
        #[arg(long = "rotate-mb", default_value_t = 256.0)]
        rotate_mb: f64,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
        /// From this time on, another site file (a sensor's new calibration),
        /// TIME=SITE.toml; repeatable. Its stages start fresh at that time.
        #[arg(long = "site-from", value_parser = crate::commands::reprocess::parse_site_from)]
        site_from: Vec<(f64, PathBuf)>,
    },
    /// Checks every file of an archive folder (results: schema and row group CRC-32s;
    /// raw: structure and record batch CRC-32s).
    Verify {
        /// The archive folder.
        #[arg(long)]
        archive: PathBuf,
    },
    /// Aggregates of result columns by channel and interval, from a results archive.
    Query {
        /// The results archive folder.
        #[arg(long)]
        archive: PathBuf,
        /// Channel ids and ranges, `1,5-9` (default: every channel).
        #[arg(long)]
        channels: Option<String>,
        /// Results at or after this time: Unix seconds or a UTC date YYYY-MM-DD[THH:MM[:SS]].
        #[arg(long, value_parser = crate::commands::reprocess::parse_time)]
        from: Option<f64>,
        /// Results before this time.
        #[arg(long, value_parser = crate::commands::reprocess::parse_time)]
        to: Option<f64>,
        /// The interval: `1h`, `1d`, `15m`, `30s` (aligned to the Unix epoch, UTC).
        #[arg(long)]
        every: String,
        /// Statistics: mean, min, max, pNN (percentiles).
        #[arg(long = "stat", default_value = "mean,min,max,p95")]
        stats: String,
        /// Result columns (the archive's names).
        #[arg(long, default_value = "tilt_change_deg,temp_c")]
        columns: String,
        /// A .csv or .parquet file.
        #[arg(long)]
        output: PathBuf,
    },
    /// A static HTML report of a period of a results archive: per channel the change since
    /// baseline with its alarm levels, temperature, availability and health, the alarm
    /// episodes with their acknowledgements, a site map (docs/results-archive.md, "Reports").
    Report {
        /// The results archive folder.
        #[arg(long)]
        archive: PathBuf,
        /// The site file: alarm levels, groups, positions (`position_m`), the unit.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Results at or after this time: Unix seconds or a UTC date YYYY-MM-DD[THH:MM[:SS]].
        #[arg(long, value_parser = crate::commands::reprocess::parse_time)]
        from: Option<f64>,
        /// Results before this time.
        #[arg(long, value_parser = crate::commands::reprocess::parse_time)]
        to: Option<f64>,
        /// The plots' interval: `1h`, `1d`, `15m` (aligned to the Unix epoch, as `query`).
        #[arg(long, default_value = "1h")]
        every: String,
        /// The notifier's acknowledgement journal (`ack_journal` of NOTIFY.toml): who
        /// acknowledged, and the note.
        #[arg(long)]
        acks: Option<PathBuf>,
        /// The unit of tilt change: deg, arcsec or mm_per_m (default: the site's tilt rule's).
        #[arg(long)]
        unit: Option<String>,
        /// Plots of every channel up to this many channels; beyond, of those that reached
        /// alert and the largest changes, this many in all.
        #[arg(long, default_value_t = inclino::report::DEFAULT_PLOTS)]
        plots: usize,
        /// The HTML file to write.
        #[arg(long)]
        output: PathBuf,
        /// Also print it to this PDF file with headless Chromium.
        #[arg(long)]
        pdf: Option<PathBuf>,
    },
    /// Import a raw samples CSV or a Campbell Scientific TOA5 file into the archive format.
    Import {
        /// The file to import.
        #[arg(long)]
        input: PathBuf,
        /// Folder for the archive files (created if needed).
        #[arg(long)]
        output: PathBuf,
        /// The input's format.
        #[arg(long, value_enum, default_value_t = crate::commands::import::ImportFormat::Csv)]
        format: crate::commands::import::ImportFormat,
        /// TOA5: our column names from the logger's field names, `a1=AccX,a2=AccY,...`
        /// (default: the fields carry our names).
        #[arg(long)]
        map: Option<String>,
        /// TOA5 without a `channel` field: the channel id of every row.
        #[arg(long, default_value_t = 1)]
        channel: u32,
        /// Close a file once it reaches this many MB.
        #[arg(long = "rotate-mb", default_value_t = 256.0)]
        rotate_mb: f64,
        /// Close a file before a sample this many seconds after its first.
        #[arg(long = "rotate-s")]
        rotate_s: Option<f64>,
    },
    /// Publish archived raw samples on a site's raw service.
    Replay {
        /// Archive files, replayed in the order given.
        #[arg(long, num_args = 1.., required = true)]
        recording: Vec<PathBuf>,
        /// The site name: publishes on `inclino/<site>/raw`.
        #[arg(long)]
        site: String,
        /// A factor on the recording's own timing (1, 10, ...) or `max`.
        #[arg(long, default_value = "1", value_parser = crate::commands::replay::parse_speed)]
        speed: inclino::live::Speed,
        /// Fan the recording out to this many channels, ids 1..=N.
        #[arg(long)]
        channels: Option<u32>,
        /// Play the recording this many times, time and sequence numbers going on.
        #[arg(long = "loop", default_value_t = 1)]
        loops: u64,
        /// Wait until the raw service has this many subscribers.
        #[arg(long = "wait-for-subscribers", default_value_t = 1)]
        wait_for_subscribers: usize,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
        /// Replay what a truncated, damaged or unclosed (`.partial`) file holds before
        /// the damage, with a warning for each such file (without it, such a file is an
        /// error and nothing is replayed).
        #[arg(long = "allow-damaged")]
        allow_damaged: bool,
    },
    /// Samples per second end to end on this machine, beside numpy, JSON over sockets,
    /// the shared-memory ceiling and memcpy, all measured in the same run.
    Bench {
        /// About a minute in all.
        #[arg(long)]
        quick: bool,
        /// Also write the figures to this JSON file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Channels of the benchmark site.
        #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
        channels: u32,
        /// Pipeline worker threads (default: one per core, at most 16).
        #[arg(long, value_parser = clap::value_parser!(u16).range(1..=16))]
        workers: Option<u16>,
        /// Instead: a year of a 500-channel site at 1 Hz, projected from a replay this many
        /// minutes long, with the pipeline's resident memory over it.
        #[arg(long = "year", value_name = "MINUTES")]
        year_minutes: Option<f64>,
        /// Instead: a soak run of this many minutes: --channels x --rate-hz from the
        /// simulator with every sensor fault, recorder, publisher, pipeline and
        /// subscribers as processes, one killed and restarted every minute or two; every
        /// archived sample must be in the results.
        #[arg(long = "soak", value_name = "MINUTES", conflicts_with_all = ["year_minutes", "quick"])]
        soak_minutes: Option<f64>,
        /// Soak: samples per second of each channel.
        #[arg(long = "rate-hz", default_value_t = 100.0, requires = "soak_minutes")]
        rate_hz: f64,
        /// Soak: the seed of the fault schedule (default: from the clock; printed).
        #[arg(long, requires = "soak_minutes")]
        seed: Option<u64>,
        /// Soak: work in this folder and keep it (archive, logs, site) instead of a
        /// temporary one.
        #[arg(long, requires = "soak_minutes")]
        dir: Option<PathBuf>,
        /// Soak: a fixed schedule: a process fault this many seconds after the previous
        /// one recovered, the pipeline first, then the publisher, the recorder and the
        /// subscribers in turn.
        #[arg(long = "fault-every-s", requires = "soak_minutes")]
        fault_every_s: Option<f64>,
        /// Soak: restart the pipeline without --checkpoint/--resume-from (what it then
        /// loses shows that the comparison catches a loss).
        #[arg(long = "no-resume", hide = true, requires = "soak_minutes")]
        no_resume: bool,
    },
    /// Fit calibration parameters from lab or site runs and write the sensor file.
    #[command(subcommand)]
    Calibrate(CalibrateCommand),
    /// The results and events CSV layout of `inclino subscribe`, as JSON, for
    /// subscribers in other languages (plugins/python/results_schema.json is its output).
    #[command(hide = true)]
    Schema,
    /// The Earth's magnetic field from the World Magnetic Model.
    Field {
        /// Latitude, degrees north (WGS 84).
        #[arg(long, allow_hyphen_values = true)]
        lat: f64,
        /// Longitude, degrees east (WGS 84).
        #[arg(long, allow_hyphen_values = true)]
        lon: f64,
        /// Height above the WGS 84 ellipsoid, metres.
        #[arg(long = "height-m", default_value_t = 0.0, allow_hyphen_values = true)]
        height_m: f64,
        /// Date, YYYY-MM-DD.
        #[arg(long)]
        date: String,
    },
    /// Accuracy budget of a sensor grade at a site: the paper's bounds and a Monte Carlo.
    Budget(budget::BudgetArgs),
    /// Modbus tools (docs/modbus.md).
    #[command(subcommand)]
    Modbus(ModbusCommand),
}

#[derive(Debug, Subcommand)]
pub enum ModbusCommand {
    /// Read registers from one unit and print them raw and decoded as every data type and
    /// word order (to find a sensor's register map on site).
    Probe(inclino::live::modbus::probe::ProbeArgs),
}

/// Which triad a rotary or thermal run calibrates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SensorArg {
    Accelerometer,
    Magnetometer,
    Gyro,
}

impl From<SensorArg> for inclino_sdk::TriadKind {
    fn from(s: SensorArg) -> Self {
        match s {
            SensorArg::Accelerometer => inclino_sdk::TriadKind::Accelerometer,
            SensorArg::Magnetometer => inclino_sdk::TriadKind::Magnetometer,
            SensorArg::Gyro => inclino_sdk::TriadKind::Gyro,
        }
    }
}

/// The reference field of a table run.
#[derive(Debug, Clone, clap::Args)]
pub struct ReferenceArgs {
    /// Reference magnitude: g for the accelerometer (default 1), nT for the magnetometer
    /// (required), deg/h for the gyro (default 15.041).
    #[arg(long, allow_hyphen_values = true)]
    pub field: Option<f64>,
    /// Magnetic dip at the table, degrees, positive down (magnetometer; required).
    #[arg(long, allow_hyphen_values = true)]
    pub dip: Option<f64>,
    /// Latitude of the table, degrees north (gyro; required).
    #[arg(long, allow_hyphen_values = true)]
    pub lat: Option<f64>,
}

#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Zero signals, transfer coefficients and misalignments from rotary-table positions.
    Rotary {
        /// Which triad of the sensor the run calibrates.
        #[arg(long, value_enum)]
        sensor: SensorArg,
        /// CSV: sighting_deg,zenith_deg,u1,u2,u3 (+ azimuth_deg for magnetometer and gyro).
        #[arg(long)]
        input: PathBuf,
        /// The sensor file (TOML) to write: the base file's sections with this fit's
        /// section replaced (written whole or not at all; never the --input).
        #[arg(long)]
        output: PathBuf,
        /// A sensor file to start from (its other sections are kept).
        #[arg(long)]
        base: Option<PathBuf>,
        /// Serial number to record when there is no base file.
        #[arg(long)]
        serial: Option<String>,
        #[command(flatten)]
        reference: ReferenceArgs,
    },
    /// Second-order temperature coefficients per axis from a thermal run.
    Thermal {
        /// Which triad of the sensor the run calibrates.
        #[arg(long, value_enum)]
        sensor: SensorArg,
        /// CSV: the rotary columns plus temp_c.
        #[arg(long)]
        input: PathBuf,
        /// The sensor file with the rotary calibration of this triad.
        /// The sensor file to build on (its other sections are kept).
        #[arg(long)]
        base: PathBuf,
        /// The sensor file (TOML) to write: the base file's sections with this fit's
        /// section replaced (written whole or not at all; never the --input).
        #[arg(long)]
        output: PathBuf,
        /// Reference temperature, Celsius (default: the base file's, else the rotary run's
        /// mean temperature, else 20).
        #[arg(long = "reference-c", allow_hyphen_values = true)]
        reference_c: Option<f64>,
        #[command(flatten)]
        reference: ReferenceArgs,
    },
    /// Constant body-fixed magnetic field from a 360 degree turn about axis 3.
    HardIron {
        /// CSV: m1,m2,m3 (optional turn_deg; optional a1,a2,a3 for the axis-3 part from the dip).
        #[arg(long)]
        input: PathBuf,
        /// The sensor file to build on (its other sections are kept).
        #[arg(long)]
        base: PathBuf,
        /// The sensor file (TOML) to write: the base file's sections with this fit's
        /// section replaced (written whole or not at all; never the --input).
        #[arg(long)]
        output: PathBuf,
        /// Reference total field, nT.
        #[arg(long)]
        field: Option<f64>,
        /// Reference dip, degrees.
        #[arg(long, allow_hyphen_values = true)]
        dip: Option<f64>,
        /// Also fit the turn's ellipse and write the in-plane soft-iron correction
        /// (`soft_iron`), the ellipse's centre as the hard iron's axes 1 and 2, and with
        /// --field and --dip its scale and axis 3 (docs/soft-iron.md).
        #[arg(long)]
        soft_iron: bool,
    },
    /// Accelerometer and magnetometer without a rotary table, from a log of still poses
    /// and a tumble (docs/calibration.md, "Calibration without a table").
    Field {
        /// CSV log: a1,a2,a3 (raw accelerometer), optional m1,m2,m3 (raw magnetometer),
        /// optional time_s; one row a sample, in time order.
        #[arg(long)]
        input: PathBuf,
        /// A sensor file to start from (its other sections are kept).
        #[arg(long)]
        base: Option<PathBuf>,
        /// The sensor file (TOML) to write: the base file's sections with the fitted triads
        /// replaced (written whole or not at all; never the --input).
        #[arg(long)]
        output: PathBuf,
        /// Serial number to record when there is no base file.
        #[arg(long)]
        serial: Option<String>,
        /// |g| in the accelerometer's unit (default 1 g).
        #[arg(long, default_value_t = 1.0)]
        gravity: f64,
        /// Total magnetic field, nT (required with magnetometer columns; `inclino field`).
        #[arg(long)]
        field: Option<f64>,
        /// Expected dip, degrees: only compared with the fitted one in the report.
        #[arg(long, allow_hyphen_values = true)]
        dip: Option<f64>,
        /// Still-pose window, samples.
        #[arg(long, default_value_t = 25)]
        window: usize,
        /// Still when every channel's window standard deviation is at most this many times
        /// its noise floor.
        #[arg(long, default_value_t = 3.0)]
        threshold: f64,
    },
    /// Deviation coefficients A..E from a swing.
    Deviation {
        /// CSV: reference_azimuth_deg,measured_azimuth_deg.
        #[arg(long)]
        input: PathBuf,
        /// The sensor file to build on (its other sections are kept).
        #[arg(long)]
        base: PathBuf,
        /// The sensor file (TOML) to write: the base file's sections with this fit's
        /// section replaced (written whole or not at all; never the --input).
        #[arg(long)]
        output: PathBuf,
    },
}

/// Why a command failed: the command's own error, which names the file, line or key and
/// what is wrong in one message (its causes inside it). Printed once, by `main`.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error(transparent)]
    Process(#[from] inclino::offline::ProcessError),
    #[error(transparent)]
    Baseline(#[from] crate::commands::baseline::BaselineCommandError),
    #[error(transparent)]
    Field(#[from] inclino::wmm::FieldError),
    #[error(transparent)]
    Run(#[from] crate::commands::run::RunCommandError),
    #[error(transparent)]
    NotifyConfig(#[from] inclino::notify::config::NotifyConfigError),
    #[error(transparent)]
    Notify(#[from] inclino::notify::NotifyError),
    #[error(transparent)]
    Ack(#[from] inclino::notify::ack::AckError),
    #[error(transparent)]
    PublishEvents(#[from] crate::commands::publish_events::PublishEventsError),
    #[error(transparent)]
    Subscribe(#[from] crate::commands::subscribe::SubscribeError),
    #[error(transparent)]
    Replay(#[from] crate::commands::replay::ReplayError),
    #[error(transparent)]
    Import(#[from] crate::commands::import::ImportError),
    #[error(transparent)]
    Record(#[from] crate::commands::record::RecordError),
    #[error(transparent)]
    Calibrate(#[from] crate::commands::calibrate::CalibrateError),
    #[error(transparent)]
    Budget(#[from] crate::commands::budget::BudgetError),
    #[error(transparent)]
    Probe(#[from] inclino::live::modbus::probe::ProbeError),
    #[error(transparent)]
    Report(#[from] inclino::report::ReportError),
    #[cfg(feature = "rerun")]
    #[error(transparent)]
    View(#[from] crate::commands::view::ViewError),
    #[error(transparent)]
    Reprocess(#[from] crate::commands::reprocess::ReprocessError),
    #[error(transparent)]
    Query(#[from] crate::commands::query::QueryError),
    #[error(transparent)]
    Verify(#[from] crate::commands::verify::VerifyError),
    /// What the command not yet typed says (bench), and the option checks made here.
    #[error("{0}")]
    Message(String),
}

impl From<String> for CliError {
    fn from(message: String) -> Self {
        CliError::Message(message)
    }
}

impl From<&str> for CliError {
    fn from(message: &str) -> Self {
        CliError::Message(message.to_string())
    }
}

/// Runs a parsed command; the error is one message for stderr. Long (one match arm a
/// command, each only moving the parsed flags into that command's options): a dispatch
/// table, not a function of many jobs.
pub fn run(cli: Cli) -> Result<String, CliError> {
    refuse_clobber(&cli.command)?;
    match cli.command {
        Command::Process {
            config,
            input,
            output,
            events,
        } => process::process_file_with_events(&config, &input, &output, events.as_deref())
            .map(|s| s.to_string())
            .map_err(CliError::from),
        Command::Baseline {
            config,
            input,
            archive,
            start,
            duration,
            output,
            thermal_start,
            thermal_duration,
            rebase,
            previous_config,
            previous_input,
            previous_window,
        } => {
            let rebase = match (rebase, previous_config, previous_input) {
                (Some(channel), Some(previous_config), Some(previous_input)) => {
                    Some(crate::commands::baseline::RebaseOptions {
                        channel,
                        previous_config,
                        previous_input: crate::commands::baseline::Input::Csv(previous_input),
                        previous_window_s: previous_window,
                    })
                }
                _ => None,
            };
            let input = match (input, archive) {
                (_, Some(dir)) => crate::commands::baseline::Input::Archive(dir),
                (Some(csv), None) => crate::commands::baseline::Input::Csv(csv),
                (None, None) => return Err("give --input RAW.csv or --archive DIR".into()),
            };
            let o = crate::commands::baseline::BaselineOptions {
                config,
                input,
                start,
                duration_s: duration,
                output,
                thermal: thermal_start.zip(thermal_duration),
                rebase,
            };
            crate::commands::baseline::run(&o).map_err(CliError::from)
        }
        Command::Field {
            lat,
            lon,
            height_m,
            date,
        } => field::field_report(lat, lon, height_m, &date).map_err(CliError::from),
        Command::Run {
            config,
            duration,
            role,
            quiet,
            ready_file,
            status_json,
            wait_for_subscribers,
            workers,
            resume,
            rerun,
            no_rerun,
            notify,
        } => {
            let opts = inclino::live::LiveOptions {
                role,
                duration_s: duration,
                quiet,
                ready_file,
                status_json,
                wait_for_subscribers,
                workers: usize::from(workers),
                before_close: None,
                resume: resume.options(role).map_err(CliError::from)?,
            };
            crate::commands::run::run(config.as_ref(), &opts, &rerun, no_rerun, notify.as_deref())
                .map_err(CliError::from)
        }
        Command::Notify {
            site,
            config,
            duration,
            status_json,
            ready_file,
            quiet,
        } => {
            let config = inclino::notify::config::load(&config).map_err(CliError::from)?;
            inclino::notify::notify(
                &inclino::notify::NotifyOptions {
                    site,
                    config,
                    duration_s: duration,
                    status_json,
                    ready_file,
                    quiet,
                },
                None,
            )
            .map(|s| format!("{s}\n"))
            .map_err(CliError::from)
        }
        Command::Ack {
            site,
            channel,
            level,
            by,
            note,
            config,
            journal,
        } => inclino::notify::ack::ack(&inclino::notify::ack::AckOptions {
            request: inclino::notify::ack::AckRequest {
                site,
                channel,
                level,
                by,
                note,
            },
            config,
            journal,
        })
        .map_err(CliError::from),
        Command::PublishEvents {
            site,
            input,
            interval_ms,
            wait_for_subscribers,
        } => crate::commands::publish_events::publish_events(
            &crate::commands::publish_events::PublishEventsOptions {
                site,
                input,
                interval_ms,
                wait_for_subscribers,
            },
        )
        .map_err(CliError::from),
        Command::Bench {
            quick,
            json,
            channels,
            workers,
            year_minutes,
            soak_minutes,
            rate_hz,
            seed,
            dir,
            fault_every_s,
            no_resume,
        } => crate::commands::bench::bench(
            quick,
            json,
            channels,
            workers,
            year_minutes,
            soak_minutes.map(|minutes| crate::commands::bench::SoakArgs {
                minutes,
                rate_hz,
                seed,
                dir,
                fault_every_s,
                resume: !no_resume,
            }),
        )
        .map_err(CliError::from),
        Command::View {
            config,
            site,
            rerun,
            duration,
            ready_file,
        } => {
            #[cfg(feature = "rerun")]
            {
                crate::commands::view::view(&crate::commands::view::ViewOptions {
                    config,
                    site,
                    rerun,
                    duration_s: duration,
                    ready_file,
                })
                .map_err(CliError::from)
            }
            #[cfg(not(feature = "rerun"))]
            {
                let _ = (config, site, rerun, duration, ready_file);
                Err("inclino view: this inclino was built without rerun (cargo build --no-default-features); build it with the default features to record or show a site in Rerun".into())
            }
        }
        Command::Subscribe {
            site,
            output,
            events,
            count,
            duration,
            ready_file,
            slow_ms,
            buffer,
        } => crate::commands::subscribe::subscribe(&crate::commands::subscribe::SubscribeOptions {
            site,
            output,
            events,
            count,
            duration_s: duration,
            ready_file,
            slow_ms,
            buffer,
        })
        .map_err(CliError::from),
        Command::Record {
            site,
            output,
            rotate_mb,
            rotate_s,
            duration,
            count,
            ready_file,
            flush_s,
            backlog_mb,
            results,
        } => {
            let o = crate::commands::record::RecordOptions {
                site,
                output,
                rotate_mb,
                rotate_s,
                duration_s: duration,
                count,
                ready_file,
                flush_s,
                backlog_mb,
            };
            if results {
                crate::commands::record::record_results(&o)
            } else {
                crate::commands::record::record(&o)
            }
            .map_err(CliError::from)
        }
        Command::Verify { archive } => {
            crate::commands::verify::verify(&archive).map_err(CliError::from)
        }
        Command::Query {
            archive,
            channels,
            from,
            to,
            every,
            stats,
            columns,
            output,
        } => crate::commands::query::query(&crate::commands::query::QueryOptions {
            archive,
            channels,
            from_s: from,
            to_s: to,
            every,
            stats,
            columns,
            output,
        })
        .map_err(CliError::from),
        Command::Report {
            archive,
            config,
            from,
            to,
            every,
            acks,
            unit,
            plots,
            output,
            pdf,
        } => crate::commands::report::report(&crate::commands::report::ReportOptions {
            archive,
            config,
            from_s: from,
            to_s: to,
            every,
            acks,
            unit,
            plots,
            output,
            pdf,
        })
        .map_err(CliError::from),
        Command::Reprocess {
            config,
            archive,
            output,
            from,
            to,
            rotate_mb,
            quiet,
            site_from,
        } => crate::commands::reprocess::reprocess(&crate::commands::reprocess::ReprocessOptions {
            config,
            archive,
            output,
            from_s: from,
            to_s: to,
            rotate_mb,
            quiet,
            site_from,
        })
        .map_err(CliError::from),
        Command::Import {
            input,
            output,
            format,
            map,
            channel,
            rotate_mb,
            rotate_s,
        } => {
            let rotation = crate::commands::record::rotation(rotate_mb, rotate_s)?;
            crate::commands::import::import(&crate::commands::import::ImportOptions {
                input,
                output,
                format,
                map,
                channel,
                rotation,
            })
            .map_err(CliError::from)
        }
        Command::Replay {
            recording,
            site,
            speed,
            channels,
            loops,
            wait_for_subscribers,
            quiet,
            allow_damaged,
        } => crate::commands::replay::replay(&crate::commands::replay::ReplayOptions {
            recording,
            site,
            speed,
            channels,
            loops,
            wait_for_subscribers,
            quiet,
            allow_damaged,
        })
        .map_err(CliError::from),
        Command::Calibrate(c) => calibrate::run(c).map_err(CliError::from),
        Command::Schema => Ok(inclino::schema::schema_text()),
        Command::Budget(args) => budget::run(&args).map_err(CliError::from),
        Command::Modbus(ModbusCommand::Probe(args)) => {
            inclino::live::modbus::probe::run(&args).map_err(CliError::from)
        }
    }
}

/// `inclino <subcommand>...` as far as the arguments name subcommands: where the help
/// for a bad argument is.
fn help_path() -> String {
    use clap::CommandFactory;
    let mut cmd = Cli::command();
    let mut path = vec!["inclino".to_string()];
    for a in std::env::args().skip(1) {
        let Some(sub) = cmd.find_subcommand(&a).cloned() else {
            continue;
        };
        path.push(a);
        cmd = sub;
    }
    path.join(" ")
}

/// The binary's entry point.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
                let _ = e.print();
                return ExitCode::SUCCESS;
            }
            if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                // `inclino` alone: the overview, but it did not do anything.
                let _ = e.print();
                return ExitCode::from(2);
            }
            // One line, like every other error: what clap found wrong, and where to look.
            // Its first paragraph: the complaint, with the arguments it names (a missing
            // argument is on the lines after it).
            let text = e.to_string();
            let first: Vec<&str> = text
                .lines()
                .take_while(|l| !l.trim().is_empty())
                .map(str::trim)
                .collect();
            let first = match first.join(" ") {
                t if t.is_empty() => "bad arguments".to_string(),
                t => t.trim_start_matches("error: ").to_string(),
            };
            eprintln!("inclino: error: {first} (see `{} --help`)", help_path());
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(out) => {
            print!("{out}");
            ExitCode::SUCCESS
        }
        Err(message) => {
            eprintln!("inclino: error: {message}");
            ExitCode::FAILURE
        }
    }
}

/// The outputs a command writes must not be its inputs nor each other.
fn refuse_clobber(command: &Command) -> Result<(), String> {
    use inclino::atomic::refuse_clobber as refuse;
    match command {
        Command::Process {
            input,
            output,
            events,
            config,
        } => {
            let mut outputs = vec![("--output", output.as_path())];
            if let Some(e) = events {
                outputs.push(("--events", e.as_path()));
            }
            refuse(
                &[("--input", input.as_path()), ("--config", config.as_path())],
                &outputs,
            )
        }
        Command::Baseline {
            config,
            input,
            output,
            previous_config,
            previous_input,
            ..
        } => {
            let mut inputs = vec![("--config", config.as_path())];
            if let Some(p) = input {
                inputs.push(("--input", p.as_path()));
            }
            if let Some(p) = previous_config {
                inputs.push(("--previous-config", p.as_path()));
            }
            if let Some(p) = previous_input {
                inputs.push(("--previous-input", p.as_path()));
            }
            refuse(&inputs, &[("--output", output.as_path())])
        }
        Command::Subscribe {
            output,
            events: Some(events),
            ..
        } => refuse(
            &[],
            &[
                ("--output", output.as_path()),
                ("--events", events.as_path()),
            ],
        ),
        Command::Calibrate(c) => {
            let (input, output) = match c {
                CalibrateCommand::Rotary { input, output, .. }
                | CalibrateCommand::Thermal { input, output, .. }
                | CalibrateCommand::HardIron { input, output, .. }
                | CalibrateCommand::Field { input, output, .. }
                | CalibrateCommand::Deviation { input, output, .. } => (input, output),
            };
            refuse(
                &[("--input", input.as_path())],
                &[("--output", output.as_path())],
            )
        }
        _ => Ok(()),
    }
}
