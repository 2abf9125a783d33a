//! `inclino run`: the live pipeline. Without `--config`, the embedded default site: a
//! simulated foundation, so a new user sees it work with no files.

use std::path::{Path, PathBuf};
use std::sync::Arc;

#[cfg(feature = "rerun")]
use inclino_rerun::{Channels, SinkOptions, SinkThread, Target};

use inclino::live::{self, BeforeClose, LiveOptions, Role, RunError, RunSummary};
use inclino::registry::Registry;
use inclino::site::{Site, SiteError, default_site};

#[derive(Debug, thiserror::Error)]
pub enum RunCommandError {
    #[error(transparent)]
    Site(#[from] SiteError),
    #[error(transparent)]
    Run(#[from] RunError),
    #[cfg(feature = "rerun")]
    #[error(transparent)]
    Rerun(#[from] inclino_rerun::SinkError),
    #[cfg(not(feature = "rerun"))]
    #[error(
        "{0}: this inclino was built without rerun (cargo build --no-default-features); build it with the default features for Rerun recordings, or leave {0} out"
    )]
    WithoutRerun(&'static str),
    #[error(transparent)]
    NotifyConfig(#[from] inclino::notify::config::NotifyConfigError),
    #[error(transparent)]
    Notify(#[from] inclino::notify::NotifyError),
    #[error("--notify: cannot start the notifier thread: {0}")]
    NotifyThread(std::io::Error),
    #[error(
        "--notify: the publisher role raises no alarms; give it to the pipeline (--role pipeline or all), or run `inclino notify`"
    )]
    PublisherNotify,
    #[cfg(feature = "rerun")]
    #[error(
        "--role publisher has no results to record; give --rrd, --viewer or --connect to the pipeline (--role pipeline or all), or run `inclino view`"
    )]
    PublisherRecording,
}

/// How a pipeline survives its own restart (`inclino::live::resume`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ResumeArgs {
    /// Keep this checkpoint (the newest published sample of each channel, written about
    /// every second and at exit) and start from it: a restart continues where the
    /// results stopped, what came meanwhile a counted gap unless --resume-from has it.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// On start, publish what `inclino record` archived in this folder after the
    /// checkpoint, then the live samples: every sample's result exactly once (a
    /// subscriber drops the few repeats by sequence number, as `inclino subscribe` does).
    #[arg(
        long = "resume-from",
        value_name = "ARCHIVE_DIR",
        requires = "checkpoint"
    )]
    pub resume_from: Option<PathBuf>,
    /// Archive seconds before each channel's checkpoint run through the stages again,
    /// unpublished, so their memory (spike medians, stuck runs, rate windows) is restored.
    #[arg(
        long = "warmup-s",
        value_name = "S",
        default_value_t = 60.0,
        requires = "resume_from"
    )]
    pub warmup_s: f64,
    /// How long the catch-up waits for the recorder to archive up to the live stream.
    #[arg(
        long = "resume-wait-s",
        value_name = "S",
        default_value_t = 5.0,
        requires = "resume_from"
    )]
    pub resume_wait_s: f64,
}

impl ResumeArgs {
    /// The options, checked for the role.
    pub fn options(&self, role: Role) -> Result<Option<inclino::live::ResumeOptions>, String> {
        let Some(checkpoint) = &self.checkpoint else {
            return Ok(None);
        };
        if role == Role::Publisher {
            return Err("--checkpoint: the publisher role keeps no checkpoint; give it to the pipeline (--role pipeline or all)".into());
        }
        for (key, v) in [
            ("--warmup-s", self.warmup_s),
            ("--resume-wait-s", self.resume_wait_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{key} {v}: give seconds, 0 or more"));
            }
        }
        Ok(Some(inclino::live::ResumeOptions {
            checkpoint: checkpoint.clone(),
            archive: self.resume_from.clone(),
            warmup_s: self.warmup_s,
            wait_s: self.resume_wait_s,
        }))
    }
}

/// Where `inclino run` (or `inclino view`) sends the Rerun recording.
#[derive(Debug, Clone, Default, clap::Args)]
#[group(multiple = false)]
pub struct RerunArgs {
    /// Write the Rerun recording to this .rrd file (as FILE.partial until it closes).
    #[arg(long, value_name = "FILE")]
    pub rrd: Option<PathBuf>,
    /// Stream the recording to a Rerun viewer started here (`rerun` on the PATH).
    #[arg(long)]
    pub viewer: bool,
    /// Stream the recording to a Rerun viewer at rerun+http://HOST:PORT/proxy.
    #[arg(long, value_name = "URL")]
    pub connect: Option<String>,
}

impl RerunArgs {
    /// The option given, if any (for the message of a build without Rerun).
    #[cfg(not(feature = "rerun"))]
    pub fn given(&self) -> Option<&'static str> {
        if self.rrd.is_some() {
            Some("--rrd")
        } else if self.viewer {
            Some("--viewer")
        } else {
            self.connect.as_ref().map(|_| "--connect")
        }
    }

    /// The target asked for, if any.
    #[cfg(feature = "rerun")]
    pub fn target(&self) -> Option<Target> {
        if let Some(p) = &self.rrd {
            Some(Target::Rrd(p.clone()))
        } else if self.viewer {
            Some(Target::Viewer)
        } else {
            self.connect.clone().map(Target::Connect)
        }
    }
}

#[cfg(feature = "rerun")]
/// How long the pipeline waits, before it closes its results service, for the sink to
/// take what was published to it; and then for the sink to close its recording. A viewer
/// that stopped reading holds the sink, and a stop must come anyway
/// (docs/operating-mistakes.md).
pub const SINK_DRAIN: std::time::Duration = std::time::Duration::from_secs(5);
#[cfg(feature = "rerun")]
pub const SINK_CLOSE: std::time::Duration = std::time::Duration::from_secs(5);

#[cfg(feature = "rerun")]
/// Stops the sink and waits for its recording to close: a file as long as it takes, a
/// viewer at most `SINK_CLOSE`.
pub fn close_sink(
    sink: SinkThread,
    target: &Target,
) -> Result<inclino_rerun::SinkSummary, inclino_rerun::SinkError> {
    match target {
        Target::Rrd(_) => sink.finish(),
        _ => sink.finish_within(SINK_CLOSE, target),
    }
}

#[cfg(feature = "rerun")]
/// `inclino-<site>-<UTC time>.rrd` in the recordings folder (`recordings_dir`): a new
/// name each run, so a recording is never overwritten, and none lands in the working
/// folder (a demo run from a clone must not fill the source tree).
pub fn default_recording(site: &str) -> PathBuf {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let stamp = time::OffsetDateTime::from_unix_timestamp(now)
        .map(|t| {
            format!(
                "{:04}{:02}{:02}T{:02}{:02}{:02}Z",
                t.year(),
                t.month() as u8,
                t.day(),
                t.hour(),
                t.minute(),
                t.second()
            )
        })
        .unwrap_or_else(|_| now.to_string());
    let name = format!("inclino-{site}-{stamp}.rrd");
    match recordings_dir() {
        Some(dir) => dir.join(name),
        None => PathBuf::from(name),
    }
}

/// Where unasked-for recordings go: `$XDG_STATE_HOME/inclino/recordings`, else
/// `~/.local/state/inclino/recordings` (the XDG base directory rule for state a program
/// keeps between runs). Made if missing; `None` (the current folder) only when neither
/// variable is set or the folder cannot be made, which the caller's printed path shows.
#[cfg(feature = "rerun")]
fn recordings_dir() -> Option<PathBuf> {
    let absolute = |v: std::ffi::OsString| Some(PathBuf::from(v)).filter(|p| p.is_absolute());
    let state = std::env::var_os("XDG_STATE_HOME")
        .and_then(absolute)
        .or_else(|| {
            std::env::var_os("HOME")
                .and_then(absolute)
                .map(|h| h.join(".local/state"))
        })?;
    let dir = state.join("inclino").join("recordings");
    std::fs::create_dir_all(&dir).ok()?;
    Some(dir)
}

#[cfg(feature = "rerun")]
/// The sink's options for a site.
pub fn sink_options(site: &Site, target: Target) -> SinkOptions {
    let ids: Vec<u32> = site.context.channels.iter().map(|c| c.id).collect();
    SinkOptions {
        site: site.context.name.clone(),
        channels: Channels::new(&ids, &site.positions),
        monitoring: site.context.monitoring.clone(),
        config: rerun_config(site),
        target,
        duration_s: None,
        ready_file: None,
        stop_on_signal: false,
    }
}

#[cfg(feature = "rerun")]
/// The site's `[rerun]` table; its smoothing, where it says none, the `movement` stage's
/// (so the overview ranks on the median the alarms are decided on).
fn rerun_config(site: &Site) -> inclino_rerun::RerunConfig {
    let mut config = site.rerun.clone().unwrap_or_default();
    if config.smoothing_samples.is_none() {
        config.smoothing_samples = site
            .stages
            .iter()
            .find(|s| s.type_name == "movement")
            .and_then(|s| s.options.get("smoothing_samples")?.as_integer())
            .and_then(|n| usize::try_from(n).ok());
    }
    config
}

#[cfg(feature = "rerun")]
/// What to tell the user about where the recording goes.
pub fn announce(target: &Target) -> String {
    match target {
        Target::Rrd(p) => format!(
            "[inclino] rerun: recording to {} ({} until it closes); open it with `rerun {}` (pip install rerun-sdk==0.36.3)",
            p.display(),
            inclino_rerun::target::partial_path(p).display(),
            p.display()
        ),
        other => format!("[inclino] rerun: streaming to {other}"),
    }
}

/// Says what runs: the site, its channels and stages, and its services.
fn say_site(site: &Site) {
    eprintln!(
        "[inclino] site `{}`: {} channels, stages {}; services inclino/{}/raw, /orientation, /events",
        site.context.name,
        site.context.channels.len(),
        site.stages
            .iter()
            .map(|s| s.type_name.as_str())
            .collect::<Vec<_>>()
            .join(" -> "),
        site.context.name
    );
}

/// Runs the live pipeline for `config` (or the default site), with the Rerun sink on its
/// own thread when a target is given, or by default for the embedded site.
pub fn run(
    config: Option<&PathBuf>,
    opts: &LiveOptions,
    rerun: &RerunArgs,
    no_rerun: bool,
    notify: Option<&Path>,
) -> Result<String, RunCommandError> {
    let site = match config {
        Some(p) => Site::load(p)?,
        None => default_site()?,
    };
    let notify_config = match notify {
        Some(_) if opts.role == Role::Publisher => return Err(RunCommandError::PublisherNotify),
        Some(p) => Some(inclino::notify::config::load(p)?),
        None => None,
    };
    #[cfg(feature = "rerun")]
    let target = match (rerun.target(), opts.role) {
        (Some(_), Role::Publisher) => return Err(RunCommandError::PublisherRecording),
        (Some(t), _) => Some(t),
        // The embedded site is a demonstration: it leaves a recording to open. A site
        // file records only when asked (a plant runs for months).
        (None, Role::All | Role::Pipeline) if config.is_none() && !no_rerun => {
            Some(Target::Rrd(default_recording(&site.context.name)))
        }
        (None, _) => None,
    };
    #[cfg(not(feature = "rerun"))]
    {
        if let Some(flag) = rerun.given() {
            return Err(RunCommandError::WithoutRerun(flag));
        }
        if config.is_none() && !no_rerun && !opts.quiet && opts.role != Role::Publisher {
            eprintln!(
                "[inclino] rerun: not built in (cargo build --no-default-features): no recording"
            );
        }
    }
    if config.is_some() {
        for w in site.warnings(&Registry::builtin().declarations()) {
            eprintln!("inclino: warning: {w}");
        }
    }
    // One publisher of each kind a site: refused before anything is written.
    let _locks = live::lock_site(&site, opts.role)?;
    // The sink starts first, so a bad target is refused before anything runs, and so it
    // is subscribed before the first results.
    #[cfg(feature = "rerun")]
    let sink = match &target {
        Some(t) => Some(SinkThread::start(sink_options(&site, t.clone()))?),
        None => None,
    };
    if !opts.quiet {
        say_site(&site);
        #[cfg(feature = "rerun")]
        if let Some(t) = &target {
            eprintln!("{}", announce(t));
        }
    }
    // Like the sink, the notifier subscribes before the first events.
    let notifier = match notify_config {
        Some(config) => Some(
            inclino::notify::NotifierThread::start(inclino::notify::NotifyOptions {
                site: site.context.name.clone(),
                config,
                duration_s: None,
                status_json: None,
                ready_file: None,
                quiet: opts.quiet,
            })
            .map_err(RunCommandError::NotifyThread)?,
        ),
        None => None,
    };
    let mut opts = opts.clone();
    #[cfg(feature = "rerun")]
    let sink_control = sink.as_ref().map(|s| s.control());
    #[cfg(not(feature = "rerun"))]
    let sink_control: Option<std::convert::Infallible> = None;
    let notify_control = notifier.as_ref().map(|n| n.control());
    if sink_control.is_some() || notify_control.is_some() {
        opts.before_close = Some(BeforeClose(Arc::new(move || {
            #[cfg(feature = "rerun")]
            if let Some(c) = &sink_control {
                c.drain(SINK_DRAIN);
            }
            // The pipeline's events are gone once its ports close: taken before that.
            if let Some(c) = &notify_control {
                c.sync(std::time::Duration::from_secs(5));
            }
        })));
    }
    let result = live::run(&site, &Registry::builtin(), &opts);
    // The sink closes its recording and the notifier delivers what it holds (for a
    // while; the rest stays in its spool) whatever happened to the pipeline.
    #[cfg(feature = "rerun")]
    let sink_summary = match (sink, &target) {
        (Some(s), Some(t)) => Some(close_sink(s, t)).transpose(),
        _ => Ok(None),
    };
    let notify_summary = notifier
        .map(|n| n.finish(std::time::Duration::from_secs(10)))
        .transpose();
    let summary: RunSummary = result?;
    #[cfg_attr(not(feature = "rerun"), allow(unused_mut))]
    let mut out = summary.to_string();
    #[cfg(feature = "rerun")]
    match sink_summary {
        Ok(Some(s)) => out.push_str(&s.to_string()),
        Ok(None) => {}
        // The pipeline's own work is done and reported; the viewer's loss is said.
        Err(e @ inclino_rerun::SinkError::Stalled { .. }) => {
            out.push_str(&format!("  rerun: NOT DELIVERED: {e}\n"));
        }
        Err(e) => return Err(e.into()),
    }
    if let Some(s) = notify_summary? {
        out.push_str(&format!("{s}\n"));
    }
    Ok(out)
}
