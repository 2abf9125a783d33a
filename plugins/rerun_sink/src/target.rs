//! Where a recording goes: a file, a viewer this process starts, or a remote viewer.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use rerun::external::re_uri;
use rerun::sink::{GrpcSink, GrpcSinkConnectionState, LogSink, SinkFlushError};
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

/// Messages handed to the gRPC client while it has not yet connected: its own queue holds
/// 100 commands (messages and flushes) and then blocks its caller, so past this many the
/// messages are counted as undelivered instead (docs/operating-mistakes.md).
pub const QUEUED_WHILE_CONNECTING: u64 = 64;

/// The connection to a remote viewer (`--connect`), watched: the Rerun SDK's gRPC client
/// blocks whoever logs once its queue is full, for as long as the viewer does not answer,
/// and blocks its drop on a flush without end. So nothing is handed to it beyond what its
/// queue holds until it has connected; what could not be delivered is counted.
pub struct Delivery {
    grpc: GrpcSink,
    url: String,
    queued_while_connecting: AtomicU64,
    undelivered: AtomicU64,
    /// Milliseconds since `epoch` at which the send under way began (0: none under way):
    /// a viewer that accepted the connection and does not read holds a send for ever.
    sending_since_ms: AtomicU64,
    epoch: Instant,
}

/// What the connection is doing, in words for the operator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Link {
    Connecting,
    Connected,
    Disconnected(String),
}

impl Delivery {
    /// The state of the connection.
    pub fn link(&self) -> Link {
        match self.grpc.status() {
            GrpcSinkConnectionState::Connecting { .. } => Link::Connecting,
            GrpcSinkConnectionState::Connected => Link::Connected,
            GrpcSinkConnectionState::Disconnected(Ok(())) => {
                Link::Disconnected("the viewer closed the connection".into())
            }
            GrpcSinkConnectionState::Disconnected(Err(e)) => Link::Disconnected(e.to_string()),
        }
    }

    /// Messages (chunks of rows, blueprint parts) that were not handed to the viewer.
    pub fn undelivered(&self) -> u64 {
        self.undelivered.load(Ordering::SeqCst)
    }

    /// The address given.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// How long the send under way has been blocked (zero when none is).
    pub fn blocked_for(&self) -> Duration {
        match self.sending_since_ms.load(Ordering::SeqCst) {
            0 => Duration::ZERO,
            since => self
                .epoch
                .elapsed()
                .saturating_sub(Duration::from_millis(since)),
        }
    }

    fn may_send(&self) -> bool {
        match self.grpc.status() {
            GrpcSinkConnectionState::Connected => true,
            GrpcSinkConnectionState::Connecting { .. } => {
                self.queued_while_connecting.fetch_add(1, Ordering::SeqCst)
                    < QUEUED_WHILE_CONNECTING
            }
            GrpcSinkConnectionState::Disconnected(_) => false,
        }
    }
}

/// The `LogSink` the recording stream writes to: the watched gRPC client.
struct Watched(Arc<Delivery>);

impl LogSink for Watched {
    fn send(&self, msg: rerun::log::LogMsg) {
        if self.0.may_send() {
            let now_ms = (self.0.epoch.elapsed().as_millis() as u64).max(1);
            self.0.sending_since_ms.store(now_ms, Ordering::SeqCst);
            self.0.grpc.send(msg);
            self.0.sending_since_ms.store(0, Ordering::SeqCst);
        } else {
            self.0.undelivered.fetch_add(1, Ordering::SeqCst);
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        // A flush while not connected would wait for a connection that may never come.
        match self.0.link() {
            Link::Connected => self.0.grpc.flush_blocking(timeout),
            Link::Connecting => Err(SinkFlushError::failed(format!(
                "{}: the viewer has not answered",
                self.0.url
            ))),
            Link::Disconnected(why) => {
                Err(SinkFlushError::failed(format!("{}: {why}", self.0.url)))
            }
        }
    }

    fn default_batcher_config(&self) -> rerun::log::ChunkBatcherConfig {
        self.0.grpc.default_batcher_config()
    }
}

/// Opens a recording of `application` named `name` to `target`; for `--connect`, also
/// the watched connection.
pub fn open(
    target: &Target,
    name: &str,
) -> Result<(RecordingStream, Option<Arc<Delivery>>), TargetError> {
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
            let rec = builder.save(&partial).map_err(|e| TargetError::File {
                path: partial.clone(),
                reason: e.to_string(),
            })?;
            Ok((rec, None))
        }
        Target::Viewer => builder.spawn().map(|rec| (rec, None)).map_err(|e| match e {
            RecordingStreamError::SpawnViewer(rerun::SpawnError::ExecutableNotFoundInPath {
                ..
            }) => TargetError::NoViewer,
            other => TargetError::Spawn(one_line(&other.to_string())),
        }),
        Target::Connect(url) => {
            let bad = |reason: String| TargetError::BadUrl {
                url: url.clone(),
                reason,
            };
            let uri = match url.parse::<re_uri::RedapUri>() {
                Ok(re_uri::RedapUri::Proxy(uri)) => uri,
                Ok(_) => {
                    return Err(bad(one_line(
                        &RecordingStreamError::NotAProxyEndpoint.to_string(),
                    )));
                }
                Err(e) => return Err(bad(one_line(&e.to_string()))),
            };
            let delivery = Arc::new(Delivery {
                grpc: GrpcSink::new(uri),
                url: url.clone(),
                queued_while_connecting: AtomicU64::new(0),
                undelivered: AtomicU64::new(0),
                sending_since_ms: AtomicU64::new(0),
                epoch: Instant::now(),
            });
            let rec = builder
                .buffered()
                .map_err(|e| TargetError::Other(one_line(&e.to_string())))?;
            rec.set_sink(Box::new(Watched(delivery.clone())));
            Ok((rec, Some(delivery)))
        }
    }
}

/// Starts the thread that says what the connection does; it ends when the flag returned
/// is cleared.
pub fn watch(delivery: Arc<Delivery>) -> Arc<AtomicBool> {
    let watching = Arc::new(AtomicBool::new(true));
    let flag = watching.clone();
    let _ = std::thread::Builder::new()
        .name("inclino-rerun-watch".into())
        .spawn(move || {
            let mut w = Watch::new(&delivery);
            while flag.load(Ordering::SeqCst) {
                w.tell();
                std::thread::sleep(Duration::from_millis(200));
            }
        });
    watching
}

/// Says on stderr what the connection to a remote viewer does: once it has not answered
/// for `Watch::QUIET_S`, when it connects, when it ends.
struct Watch<'a> {
    delivery: &'a Delivery,
    since: Instant,
    last: Link,
    told_waiting: bool,
    told_blocked: bool,
}

impl<'a> Watch<'a> {
    const QUIET_S: f64 = 3.0;

    fn new(delivery: &'a Delivery) -> Self {
        Self {
            delivery,
            since: Instant::now(),
            last: Link::Connecting,
            told_waiting: false,
            told_blocked: false,
        }
    }

    fn tell(&mut self) {
        let link = self.delivery.link();
        let url = self.delivery.url();
        let blocked = self.delivery.blocked_for();
        if blocked.as_secs_f64() >= Self::QUIET_S && !self.told_blocked {
            eprintln!(
                "[inclino] rerun: {url} accepted the connection but has not taken data for {} s; the recording waits (the pipeline does not), and a stop will not wait for it",
                blocked.as_secs()
            );
            self.told_blocked = true;
        } else if blocked.is_zero() && self.told_blocked {
            eprintln!("[inclino] rerun: {url} takes data again");
            self.told_blocked = false;
        }
        if link != self.last {
            match &link {
                Link::Connected => eprintln!("[inclino] rerun: connected to {url}"),
                Link::Disconnected(why) => eprintln!(
                    "[inclino] rerun: the connection to {url} ended ({why}); results are no longer delivered ({} messages so far)",
                    self.delivery.undelivered()
                ),
                Link::Connecting => {}
            }
            self.last = link;
        } else if link == Link::Connecting
            && !self.told_waiting
            && self.since.elapsed().as_secs_f64() >= Self::QUIET_S
        {
            eprintln!(
                "[inclino] rerun: {url} has not answered for {} s; still trying, the results meanwhile are not delivered (counted); is a Rerun viewer running there?",
                Self::QUIET_S
            );
            self.told_waiting = true;
        }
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
