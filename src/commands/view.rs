//! `inclino view`: the Rerun sink as its own process, attached to a running site.

use std::path::PathBuf;

use inclino_rerun::{Channels, SinkControl, SinkOptions, Target};

use crate::commands::run::{RerunArgs, announce, default_recording, default_site, sink_options};
use crate::site::{Site, SiteError};

#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error(transparent)]
    Site(#[from] SiteError),
    #[error(transparent)]
    Rerun(#[from] inclino_rerun::SinkError),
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
    opts.duration_s = o.duration_s;
    opts.ready_file = o.ready_file.clone();
    opts.stop_on_signal = true;
    eprintln!("[inclino] view: site `{name}`, services inclino/{name}/orientation and /events");
    eprintln!("{}", announce(&opts.target));
    let summary = inclino_rerun::run(&opts, &SinkControl::default(), &mut |_| {})?;
    Ok(summary.to_string())
}
