//! `inclino view`: the Rerun sink as its own process, attached to a running site.

use std::path::PathBuf;

use std::time::{Duration, Instant};

use inclino_rerun::{Channels, SinkOptions, SinkThread, Target};

use crate::commands::run::{RerunArgs, announce, close_sink, default_recording, sink_options};
use inclino::site::{Site, SiteError, default_site};

#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error(transparent)]
    Site(#[from] SiteError),
    #[error(transparent)]
    Rerun(#[from] inclino_rerun::SinkError),
    #[error(transparent)]
    Open(#[from] inclino_ipc::OpenError),
}

/// What to show and where.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    pub config: Option<PathBuf>,
    pub site: Option<String>,
    pub rerun: RerunArgs,
    pub duration_s: Option<f64>,
    pub ready_file: Option<PathBuf>,
}

/// Runs until the duration or SIGINT/SIGTERM; returns the sink's summary.
pub fn view(o: &ViewOptions) -> Result<String, ViewError> {
    let site: Option<Site> = match (&o.config, &o.site) {
        (Some(p), _) => Some(Site::load(p)?),
        (None, None) => Some(default_site()?),
        (None, Some(_)) => None,
    };
    let name = o
        .site
        .clone()
        .or_else(|| site.as_ref().map(|s| s.context.name.clone()))
        .unwrap_or_default();
    let target = o
        .rerun
        .target()
        .unwrap_or_else(|| Target::Rrd(default_recording(&name)));
    let mut opts = match &site {
        Some(s) => sink_options(s, target),
        None => SinkOptions {
            site: name.clone(),
            channels: Channels::default(),
            monitoring: Default::default(),
            config: Default::default(),
            target,
            duration_s: None,
            ready_file: None,
            stop_on_signal: true,
        },
    };
    opts.site = name.clone();
    opts.ready_file = o.ready_file.clone();
    // The sink runs on its own thread and this one watches the clock and the signals: a
    // sink held by a viewer that stopped reading cannot hold the stop.
    opts.duration_s = None;
    opts.stop_on_signal = false;
    let target = opts.target.clone();
    eprintln!("[inclino] view: site `{name}`, services inclino/{name}/orientation and /events");
    if let Some(w) = inclino_ipc::not_running_warning(&name, inclino_ipc::Publishes::Results) {
        eprintln!("inclino: warning: {w}");
    }
    eprintln!("{}", announce(&target));
    let sink = SinkThread::start(opts)?;
    let (node, _) = inclino_ipc::node(&format!("inclino-view-{}", std::process::id()))?;
    let started = Instant::now();
    while !sink.is_finished() {
        let signalled = node.wait(Duration::from_millis(50)).is_err();
        let out_of_time = o
            .duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d);
        if signalled || out_of_time {
            break;
        }
    }
    match close_sink(sink, &target) {
        Ok(summary) => Ok(summary.to_string()),
        Err(e @ inclino_rerun::SinkError::Stalled { .. }) => {
            Ok(format!("  rerun: NOT DELIVERED: {e}\n"))
        }
        Err(e) => Err(e.into()),
    }
}
