//! One end-to-end measurement with the real commands: `inclino replay` (a process) ->
//! the raw service -> `inclino run --role pipeline` (a process, every stage of the site)
//! -> the orientation service -> a subscriber (this process), which counts every result
//! and checks that each channel's sequence numbers arrive complete and in order.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use inclino_ipc::{Limits, OrientationTopic, SiteServices};

use super::BenchError;
use inclino::procfs::{cpu_seconds, rss_kib};

/// What to run.
pub struct EndToEndSpec<'a> {
    pub exe: &'a Path,
    pub site_path: &'a Path,
    pub site_name: &'a str,
    pub recording: &'a Path,
    /// Fan the recording out to this many channels (ids 1..=N).
    pub channels: u32,
    pub loops: u64,
    /// Samples the replay publishes in all.
    pub expected: u64,
    /// Stop measuring after this long (the replay is then stopped).
    pub max_duration: Duration,
    /// Pipeline worker threads (`run --workers`).
    pub workers: usize,
    /// Working directory for ready files and logs.
    pub dir: &'a Path,
}

/// What it measured.
#[derive(Debug, Clone, Default)]
pub struct EndToEnd {
    /// Results received.
    pub received: u64,
    /// From the first result received to the last, seconds.
    pub seconds: f64,
    pub samples_per_s: f64,
    /// Samples whose sequence number was skipped (never arrived) or arrived twice.
    pub missing: u64,
    pub repeated: u64,
    /// CPU seconds (user + system) of the pipeline and replay processes and of this one.
    pub pipeline_cpu_s: f64,
    pub replay_cpu_s: f64,
    pub subscriber_cpu_s: f64,
    /// The pipeline's resident memory, (seconds since the first result, KiB).
    pub pipeline_rss_kib: Vec<(f64, u64)>,
    /// The replay finished (rather than being stopped at `max_duration`).
    pub complete: bool,
    /// The pipeline's summary (its stdout).
    pub pipeline_summary: String,
    /// The replay's output (its summary and warnings).
    pub replay_summary: String,
}

/// A child process stopped (SIGTERM, then SIGKILL) on drop.
pub(crate) struct Proc {
    child: Child,
    what: &'static str,
    log: PathBuf,
    status: Option<std::process::ExitStatus>,
}

impl Proc {
    pub(crate) fn spawn(
        mut cmd: Command,
        what: &'static str,
        log: PathBuf,
    ) -> Result<Proc, BenchError> {
        let file = std::fs::File::create(&log).map_err(|e| BenchError::Io {
            path: log.clone(),
            reason: e.to_string(),
        })?;
        let err = file.try_clone().map_err(|e| BenchError::Io {
            path: log.clone(),
            reason: e.to_string(),
        })?;
        let child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::from(file))
            .stderr(Stdio::from(err))
            .spawn()
            .map_err(|e| BenchError::Spawn {
                what,
                reason: e.to_string(),
            })?;
        Ok(Proc {
            child,
            what,
            log,
            status: None,
        })
    }

    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    pub(crate) fn exited(&mut self) -> bool {
        self.exit_status().is_some()
    }

    /// How it ended, once it has.
    pub(crate) fn exit_status(&mut self) -> Option<std::process::ExitStatus> {
        if self.status.is_none()
            && let Ok(Some(s)) = self.child.try_wait()
        {
            self.status = Some(s);
        }
        self.status
    }

    /// SIGKILL, and wait for it to be gone.
    pub(crate) fn kill(&mut self) {
        let _ = self.child.kill();
        if let Ok(s) = self.child.wait() {
            self.status = Some(s);
        }
    }

    /// Its log so far, for an error message.
    pub(crate) fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// SIGTERM and wait up to `patience`; then SIGKILL.
    pub(crate) fn stop(&mut self, patience: Duration) {
        if self.exited() {
            return;
        }
        let _ = Command::new("kill")
            .args(["-TERM", &self.pid().to_string()])
            .status();
        let until = Instant::now() + patience;
        while Instant::now() < until {
            if self.exited() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill();
    }

    pub(crate) fn failed(&self, reason: &str) -> BenchError {
        BenchError::Child {
            what: self.what,
            reason: reason.to_string(),
            log: self.log_text(),
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(2));
    }
}

pub(crate) fn wait_for_file(
    path: &Path,
    proc: &mut Proc,
    patience: Duration,
) -> Result<(), BenchError> {
    let until = Instant::now() + patience;
    while !path.exists() {
        if proc.exited() {
            return Err(proc.failed("exited before it was ready"));
        }
        if Instant::now() > until {
            return Err(proc.failed("not ready after 30 s"));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(())
}

/// Runs one measurement; `progress(received, expected)` about once a second.
pub fn run(
    spec: &EndToEndSpec,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<EndToEnd, BenchError> {
    let ready = spec.dir.join("pipeline.ready");
    let _ = std::fs::remove_file(&ready);
    let mut pipeline_cmd = Command::new(spec.exe);
    pipeline_cmd
        .arg("run")
        .arg("--config")
        .arg(spec.site_path)
        .args(["--role", "pipeline", "--quiet", "--workers"])
        .arg(spec.workers.to_string())
        .arg("--ready-file")
        .arg(&ready);
    let mut pipeline = Proc::spawn(pipeline_cmd, "the pipeline", spec.dir.join("pipeline.log"))?;
    wait_for_file(&ready, &mut pipeline, Duration::from_secs(30))?;

    let (node, _) = inclino_ipc::node(&format!("inclino-bench-{}", std::process::id()))?;
    let names = SiteServices::for_site(spec.site_name);
    let topic = OrientationTopic::open(&node, &names.orientation, Limits::ORIENTATION)?;
    let mut subscriber = topic.subscriber(Limits::ORIENTATION.subscriber_buffer)?;
    let wakeups = topic.wakeups()?;

    let mut replay_cmd = Command::new(spec.exe);
    replay_cmd
        .arg("replay")
        .arg("--recording")
        .arg(spec.recording)
        .args(["--site", spec.site_name, "--speed", "max", "--quiet"])
        .args(["--channels", &spec.channels.to_string()])
        .args(["--loop", &spec.loops.to_string()])
        .args(["--wait-for-subscribers", "1"]);
    let mut replay = Proc::spawn(replay_cmd, "the replay", spec.dir.join("replay.log"))?;
    let replay_pid = replay.pid().to_string();
    let pipeline_pid = pipeline.pid().to_string();

    let mut next_seq: Vec<Option<u64>> = vec![None; spec.channels as usize + 1];
    let mut out = EndToEnd::default();
    let mut first: Option<(Instant, u64)> = None;
    let mut last = Instant::now();
    let mut last_progress = Instant::now();
    let mut last_rss = Instant::now() - Duration::from_secs(3600);
    let mut replay_cpu = 0.0;
    let self_cpu_start = cpu_seconds("self").unwrap_or(0.0);
    let started = Instant::now();
    let mut replay_done_at: Option<Instant> = None;
    loop {
        wakeups.wait(Duration::from_millis(50));
        let mut received = 0u64;
        subscriber.receive_all(|_, samples| {
            received += samples.len() as u64;
            for s in samples {
                let Some(next) = next_seq.get_mut(s.channel as usize) else {
                    out.repeated += 1;
                    continue;
                };
                match *next {
                    Some(n) if s.seq > n => out.missing += s.seq - n,
                    Some(n) if s.seq < n => {
                        out.repeated += 1;
                        continue;
                    }
                    _ => {}
                }
                *next = Some(s.seq + 1);
            }
        })?;
        let now = Instant::now();
        if received > 0 {
            if first.is_none() {
                first = Some((now, received));
            }
            out.received += received;
            last = now;
        }
        if let Some(c) = cpu_seconds(&replay_pid) {
            replay_cpu = c;
        }
        if first.is_some() && now.duration_since(last_rss) >= Duration::from_secs(1) {
            last_rss = now;
            if let (Some(kib), Some((t0, _))) = (rss_kib(pipeline.pid()), first) {
                out.pipeline_rss_kib
                    .push((now.duration_since(t0).as_secs_f64(), kib));
            }
        }
        if now.duration_since(last_progress) >= Duration::from_secs(1) {
            last_progress = now;
            progress(out.received, spec.expected);
        }
        if out.received >= spec.expected {
            out.complete = true;
            break;
        }
        if pipeline.exited() {
            return Err(pipeline.failed("exited during the measurement"));
        }
        if replay.exited() {
            // The last results are at most a few batches behind the replay's end.
            let done = *replay_done_at.get_or_insert(now);
            if now.duration_since(done) > Duration::from_secs(5) {
                break;
            }
        }
        if now.duration_since(started) > spec.max_duration {
            break;
        }
    }
    out.pipeline_cpu_s = cpu_seconds(&pipeline_pid).unwrap_or(0.0);
    out.replay_cpu_s = replay_cpu;
    out.subscriber_cpu_s = cpu_seconds("self").unwrap_or(0.0) - self_cpu_start;
    if let Some((t0, first_batch)) = first {
        out.seconds = last.duration_since(t0).as_secs_f64();
        if out.seconds > 0.0 {
            out.samples_per_s = (out.received - first_batch) as f64 / out.seconds;
        }
    }
    replay.stop(Duration::from_secs(5));
    pipeline.stop(Duration::from_secs(10));
    out.pipeline_summary = pipeline.log_text();
    out.replay_summary = replay.log_text();
    if out.received == 0 {
        return Err(replay.failed("no result arrived"));
    }
    Ok(out)
}
