//! Where a recording goes: a file, a viewer this process starts, or a remote viewer.

use std::path::{Path, PathBuf};

use rerun::{RecordingStream, RecordingStreamBuilder, RecordingStreamError};

/// Where the recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// An .rrd file, written as `<file>.partial` and renamed when the recording closes.
    Rrd(PathBuf),
    /// A Rerun viewer started from `rerun` on the PATH (or one already listening on the
    /// default port), over gRPC.
    Viewer,
    /// A viewer or server at `rerun+http://HOST:PORT/proxy`.
    Connect(String),
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Target::Rrd(p) => write!(f, "{}", p.display()),
            Target::Viewer => write!(f, "a Rerun viewer started here"),
            Target::Connect(url) => write!(f, "{url}"),
        }
    }
}

/// Why the recording could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum TargetError {
    #[error(
        "--viewer: no Rerun viewer is installed (`rerun` is not on the PATH); install it with \
         `pip install rerun-sdk==0.36.3`, or write a file with --rrd FILE"
    )]
    NoViewer,
    #[error("--viewer: cannot start the Rerun viewer: {0}")]
    Spawn(String),
    #[error(
        "--connect {url}: not a Rerun proxy address ({reason}); give rerun+http://HOST:PORT/proxy"
    )]
    BadUrl { url: String, reason: String },
    #[error("{path}: cannot write the recording: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("cannot open the recording: {0}")]
    Other(String),
}

/// The file a recording is written to while open.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".partial");
    PathBuf::from(name)
}

/// Opens a recording of `application` named `name` to `target`.
pub fn open(target: &Target, name: &str) -> Result<RecordingStream, TargetError> {
    // `enabled(true)`: an explicit request beats a stray `RERUN=off` in the environment.
    let builder = RecordingStreamBuilder::new("inclino")
        .recording_name(name)
        .enabled(true);
    match target {
        Target::Rrd(path) => {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
                && !dir.is_dir()
            {
                return Err(TargetError::File {
                    path: path.clone(),
                    reason: format!("folder {} does not exist", dir.display()),
                });
            }
            let partial = partial_path(path);
            builder.save(&partial).map_err(|e| TargetError::File {
                path: partial.clone(),
                reason: e.to_string(),
            })
        }
        Target::Viewer => builder.spawn().map_err(|e| match e {
            RecordingStreamError::SpawnViewer(rerun::SpawnError::ExecutableNotFoundInPath {
                ..
            }) => TargetError::NoViewer,
            other => TargetError::Spawn(one_line(&other.to_string())),
        }),
        Target::Connect(url) => builder.connect_grpc_opts(url.clone()).map_err(|e| match e {
            RecordingStreamError::UriError(_) | RecordingStreamError::NotAProxyEndpoint => {
                TargetError::BadUrl {
                    url: url.clone(),
                    reason: one_line(&e.to_string()),
                }
            }
            other => TargetError::Other(one_line(&other.to_string())),
        }),
    }
}

/// Renames a finished file recording into place.
pub fn commit(target: &Target) -> Result<(), TargetError> {
    if let Target::Rrd(path) = target {
        std::fs::rename(partial_path(path), path).map_err(|e| TargetError::File {
            path: path.clone(),
            reason: e.to_string(),
        })?;
    }
    Ok(())
}

fn one_line(s: &str) -> String {
    s.lines().next().unwrap_or("").trim().to_string()
}
