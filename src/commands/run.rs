//! `inclino run`: the live pipeline. Without `--config`, the embedded default site: a
//! simulated foundation, so a new user sees it work with no files.

use std::path::{Path, PathBuf};

use crate::live::{self, LiveOptions, RunError, RunSummary};
use crate::registry::Registry;
use crate::site::{Site, SiteError};

/// The embedded default site and its sensor files (config/default*).
pub const DEFAULT_SITE: &str = include_str!("../../config/default.toml");
const DEFAULT_SENSORS: &[(&str, &str)] = &[
    (
        "SIM-A.toml",
        include_str!("../../config/default/sensors/SIM-A.toml"),
    ),
    (
        "SIM-B.toml",
        include_str!("../../config/default/sensors/SIM-B.toml"),
    ),
    (
        "SIM-C.toml",
        include_str!("../../config/default/sensors/SIM-C.toml"),
    ),
    (
        "SIM-D.toml",
        include_str!("../../config/default/sensors/SIM-D.toml"),
    ),
];

/// The embedded default site, resolved.
pub fn default_site() -> Result<Site, SiteError> {
    let read = |p: &Path| -> Result<String, std::io::Error> {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        DEFAULT_SENSORS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, text)| text.to_string())
            .ok_or_else(|| {
                std::io::Error::new(std::io::ErrorKind::NotFound, "not an embedded sensor file")
            })
    };
    Site::from_text_with(
        Path::new("(embedded) config/default.toml"),
        DEFAULT_SITE,
        &read,
    )
}

#[derive(Debug, thiserror::Error)]
pub enum RunCommandError {
    #[error(transparent)]
    Site(#[from] SiteError),
    #[error(transparent)]
    Run(#[from] RunError),
}

/// Runs the live pipeline for `config` (or the default site).
pub fn run(config: Option<&PathBuf>, opts: &LiveOptions) -> Result<RunSummary, RunCommandError> {
    let site = match config {
        Some(p) => Site::load(p)?,
        None => default_site()?,
    };
    if !opts.quiet {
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
    Ok(live::run(&site, &Registry::builtin(), opts)?)
}
