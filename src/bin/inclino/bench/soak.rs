//! `inclino bench --soak MINUTES`: a site of N channels x R Hz from the simulator with
//! every sensor fault injected at random, run for MINUTES by real processes of this
//! binary — `inclino record` (the archive), `inclino run --role publisher` (the source),
//! `inclino run --role pipeline` (resuming from its checkpoint and the archive), a slow
//! `inclino subscribe` and a disposable one — while process faults are injected at random
//! times from a seeded generator: the pipeline, the publisher, the recorder or a
//! subscriber killed with SIGKILL and restarted 1-5 s later, one at a time, so that the
//! pipeline and the recorder are never down together.
//!
//! A verifying subscriber in this process keeps every result's (channel, seq, t_s) as
//! compressed coverage (`coverage.rs`), dropping duplicates. At the end everything is
//! stopped gracefully (publisher, then pipeline, then recorder), the archive is read back
//! into the same coverage and the two are compared: a sample the archive holds and the
//! results lack is a loss and fails the run. Resident memory and CPU of every process
//! are sampled every 5 s.

use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use inclino_ipc::{EventTopic, Limits, OrientationTopic, SiteServices};
use inclino_sdk::EventKind;
use inclino_sdk::rng::Rng;

use super::coverage::{self, Coverage, Lack};
use super::end_to_end::{Proc, wait_for_file};
use super::{BenchError, TempDir, say};
use inclino::archive::{ArchiveError, ArchiveReader};
use inclino::procfs::{cpu_seconds, rss_kib};

/// How `inclino bench --soak` runs.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    pub minutes: f64,
    pub channels: u32,
    pub rate_hz: f64,
    /// The fault schedule's seed (default: from the clock; printed).
    pub seed: Option<u64>,
    pub json: Option<PathBuf>,
    /// Working folder, kept (default: a temporary one, removed).
    pub dir: Option<PathBuf>,
    /// A fixed schedule instead of the random one: a fault this many seconds after the
    /// previous one recovered, the kinds in turn, the pipeline first.
    pub fault_every_s: Option<f64>,
    /// Restart the pipeline with `--checkpoint` and `--resume-from` (off only to show
    /// that the comparison catches what a pipeline without them loses).
    pub resume: bool,
    pub workers: usize,
    pub exe: PathBuf,
}

/// The report, and what failed (empty: the run passed).
pub struct SoakOutcome {
    pub report: String,
    pub failures: Vec<String>,
}

/// The processes of the soak.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Role {
    Pipeline,
    Publisher,
    Recorder,
    Subscriber,
    SlowSubscriber,
}

impl Role {
    const ALL: [Role; 5] = [
        Role::Pipeline,
        Role::Publisher,
        Role::Recorder,
        Role::Subscriber,
        Role::SlowSubscriber,
    ];

    fn name(self) -> &'static str {
        match self {
            Role::Pipeline => "pipeline",
            Role::Publisher => "publisher",
            Role::Recorder => "recorder",
            Role::Subscriber => "subscriber",
            Role::SlowSubscriber => "slow_subscriber",
        }
    }

    fn what(self) -> &'static str {
        match self {
            Role::Pipeline => "the pipeline",
            Role::Publisher => "the publisher",
            Role::Recorder => "the recorder",
            Role::Subscriber => "the disposable subscriber",
            Role::SlowSubscriber => "the slow subscriber",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Faults a sensor kind is injected at: this many of each over the run.
const SENSOR_FAULTS_PER_KIND: f64 = 50.0;
/// The slow subscriber's sleep after each batch, and its buffer.
const SLOW_MS: u64 = 1000;
/// How often resident memory and CPU are sampled.
const SAMPLE_EVERY: Duration = Duration::from_secs(5);
/// A process not ready after this long has failed.
const READY_PATIENCE: Duration = Duration::from_secs(60);
/// A restarted pipeline or publisher without a new result after this long has failed.
const RECOVERY_PATIENCE: Duration = Duration::from_secs(120);

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

fn io_error(path: &Path, e: std::io::Error) -> BenchError {
    BenchError::Io {
        path: path.to_owned(),
        reason: e.to_string(),
    }
}

/// What the verifying subscriber shows the orchestration while it runs.
#[derive(Debug, Default)]
struct LiveView {
    /// Results received (duplicates included).
    received: u64,
    /// The newest result time stamp, s.
    newest_t_s: f64,
    /// Per pipeline process id, when its first result arrived (Unix s).
    first_by_pid: HashMap<u32, f64>,
    /// A termination signal reached this process.
    interrupted: bool,
}

/// What the verifying subscriber kept.
struct Verified {
    coverage: Coverage,
    received: u64,
    batches_missed: u64,
    /// Events by kind, each (channel, seq, kind, t_s) once.
    events: HashMap<&'static str, u64>,
    event_duplicates: u64,
}

/// Subscribes to the site's results and events until `stop`.
fn verifier(
    site_name: &str,
    channels: u32,
    rate_hz: f64,
    tolerance_s: f64,
    live: &Mutex<LiveView>,
    stop: &AtomicBool,
    ready: std::sync::mpsc::Sender<()>,
) -> Result<Verified, BenchError> {
    let (node, _) = inclino_ipc::node(&format!("inclino-soak-{}", std::process::id()))?;
    let names = SiteServices::for_site(site_name);
    let topic = OrientationTopic::open(&node, &names.orientation, Limits::ORIENTATION)?;
    let mut results = topic.subscriber(Limits::ORIENTATION.subscriber_buffer)?;
    let wakeups = topic.wakeups()?;
    let event_topic = EventTopic::open(&node, &names.events, Limits::EVENTS)?;
    let mut events = event_topic.subscriber(Limits::EVENTS.subscriber_buffer)?;
    let _ = ready.send(());
    let mut cov = Coverage::new(channels as usize, 1.0 / rate_hz, tolerance_s);
    let mut received = 0u64;
    let mut newest = f64::NEG_INFINITY;
    let mut pids: HashMap<u32, f64> = HashMap::new();
    let mut new_pids: Vec<(u32, f64)> = Vec::new();
    let mut seen_events: HashSet<(u32, u64, u32, u64)> = HashSet::new();
    let mut by_kind: HashMap<&'static str, u64> = HashMap::new();
    let mut event_duplicates = 0u64;
    let mut stopping = false;
    loop {
        wakeups.wait(Duration::from_millis(20));
        let mut n = 0u64;
        results.receive_all(|header, samples| {
            let pid = (header.source_id >> 8) as u32;
            if let std::collections::hash_map::Entry::Vacant(e) = pids.entry(pid) {
                let now = unix_now();
                e.insert(now);
                new_pids.push((pid, now));
            }
            n += samples.len() as u64;
            for s in samples {
                cov.insert(s.channel, s.seq, s.t_s);
                if s.t_s > newest {
                    newest = s.t_s;
                }
            }
        })?;
        received += n;
        events.receive_all(|_, samples| {
            for e in samples {
                if seen_events.insert((e.channel, e.seq, e.kind, e.t_s.to_bits())) {
                    let name = EventKind::from_u32(e.kind).map_or("unknown", |k| k.name());
                    *by_kind.entry(name).or_default() += 1;
                } else {
                    event_duplicates += 1;
                }
            }
        })?;
        let interrupted = node.wait(Duration::ZERO).is_err();
        {
            let mut v = live.lock().unwrap_or_else(|e| e.into_inner());
            v.received = received;
            v.newest_t_s = newest;
            for (pid, t) in new_pids.drain(..) {
                v.first_by_pid.insert(pid, t);
            }
            v.interrupted |= interrupted;
        }
        if stopping {
            break;
        }
        // One more pass after the stop, for what arrived meanwhile.
        stopping = stop.load(Ordering::SeqCst);
    }
    Ok(Verified {
        coverage: cov,
        received,
        batches_missed: results.batches_missed,
        events: by_kind,
        event_duplicates,
    })
}

/// One sample of a process's resident memory and CPU.
#[derive(Debug, Clone, serde::Serialize)]
struct Usage {
    /// Seconds since the soak began.
    t_s: f64,
    process: &'static str,
    pid: u32,
    rss_kib: u64,
    cpu_s: f64,
}

/// Samples every process in `pids` (and this one) every `SAMPLE_EVERY` until `stop`.
fn sampler(pids: &Mutex<[Option<u32>; 5]>, start: Instant, stop: &AtomicBool) -> Vec<Usage> {
    let mut out = Vec::new();
    let mut next = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        if Instant::now() >= next {
            next += SAMPLE_EVERY;
            let t_s = start.elapsed().as_secs_f64();
            let current = *pids.lock().unwrap_or_else(|e| e.into_inner());
            for role in Role::ALL {
                if let Some(pid) = current[role.index()]
                    && let (Some(rss), Some(cpu)) = (rss_kib(pid), cpu_seconds(&pid.to_string()))
                {
                    out.push(Usage {
                        t_s,
                        process: role.name(),
                        pid,
                        rss_kib: rss,
                        cpu_s: cpu,
                    });
                }
            }
            if let (Some(rss), Some(cpu)) = (rss_kib(std::process::id()), cpu_seconds("self")) {
                out.push(Usage {
                    t_s,
                    process: "harness",
                    pid: std::process::id(),
                    rss_kib: rss,
                    cpu_s: cpu,
                });
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    out
}

/// One injected process fault and how the site recovered.
#[derive(Debug, Clone, serde::Serialize)]
struct Fault {
    process: &'static str,
    /// Seconds since the soak began, and Unix time, of the SIGKILL.
    at_s: f64,
    killed_unix: f64,
    /// How long it stayed down, s.
    down_s: f64,
    restarted_unix: f64,
    /// From the restart to its ready file (its ports up), s.
    ready_s: Option<f64>,
    /// From the restart to its first result (pipeline), or to the first result of the
    /// new stream (publisher), s.
    first_result_s: Option<f64>,
    /// From the restart to the first result stamped after the restart (the pipeline had
    /// worked through the archive and was live again), s.
    caught_up_s: Option<f64>,
}

/// One process instance, for the report.
#[derive(Debug, Clone)]
struct Instance {
    role: Role,
    n: usize,
    pid: u32,
    log: PathBuf,
    started_s: f64,
    ended_s: Option<f64>,
    /// Killed by the fault schedule (rather than stopped at the end).
    killed: bool,
}

struct Soak<'a> {
    o: &'a SoakOptions,
    dir: PathBuf,
    site_path: PathBuf,
    site_text: String,
    site_name: String,
    archive: PathBuf,
    checkpoint: PathBuf,
    procs: [Option<Proc>; 5],
    spawned: [usize; 5],
    instances: Vec<Instance>,
    pids: Arc<Mutex<[Option<u32>; 5]>>,
    live: Arc<Mutex<LiveView>>,
    start: Instant,
    start_unix: f64,
    faults: Vec<Fault>,
    failures: Vec<String>,
    rng: Rng,
    seed: u64,
}

impl Soak<'_> {
    fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn log(&self, line: &str) {
        say(&format!("[{:7.1} s] {line}", self.elapsed_s()));
    }

    fn command(&mut self, role: Role, n: usize, ready: &Path) -> Command {
        let mut cmd = Command::new(&self.o.exe);
        // iceoryx2 looks for its config in ./config: the working folder has none.
        cmd.current_dir(&self.dir);
        match role {
            Role::Recorder => {
                cmd.args(["record", "--site", &self.site_name, "--output"])
                    .arg(&self.archive);
            }
            Role::Pipeline => {
                cmd.args(["run", "--role", "pipeline", "--config"])
                    .arg(&self.site_path)
                    .args(["--workers", &self.o.workers.to_string()])
                    .arg("--status-json")
                    .arg(status_path(&self.dir, n));
                if self.o.resume {
                    cmd.arg("--checkpoint")
                        .arg(&self.checkpoint)
                        .arg("--resume-from")
                        .arg(&self.archive);
                }
            }
            Role::Publisher => {
                cmd.args(["run", "--role", "publisher", "--config"])
                    .arg(&self.site_path)
                    .args(["--wait-for-subscribers", &(1 + self.o.workers).to_string()]);
            }
            Role::Subscriber | Role::SlowSubscriber => {
                let tag = role.name();
                cmd.args(["subscribe", "--site", &self.site_name, "--output"])
                    .arg(self.dir.join("subscribers").join(format!("{tag}-{n}.csv")));
                if role == Role::SlowSubscriber {
                    cmd.args(["--slow-ms", &SLOW_MS.to_string(), "--buffer", "1"]);
                }
            }
        }
        cmd.arg("--ready-file").arg(ready);
        cmd
    }

    /// Starts a process of `role` and waits for its ready file.
    fn spawn(&mut self, role: Role) -> Result<f64, BenchError> {
        let n = self.spawned[role.index()] + 1;
        self.spawned[role.index()] = n;
        if role == Role::Publisher {
            // Each publisher draws its own sensor faults.
            let text = self.site_text.replace(
                "[source.faults]\nseed = 0",
                &format!(
                    "[source.faults]\nseed = {}",
                    self.seed.wrapping_add(n as u64)
                ),
            );
            inclino::atomic::write_atomic(&self.site_path, text.as_bytes())
                .map_err(|e| io_error(&self.site_path, e))?;
        }
        let ready = self.dir.join(format!("{}-{n}.ready", role.name()));
        let _ = std::fs::remove_file(&ready);
        let cmd = self.command(role, n, &ready);
        let log = self
            .dir
            .join("logs")
            .join(format!("{}-{n}.log", role.name()));
        let t0 = unix_now();
        let mut proc = Proc::spawn(cmd, role.what(), log.clone())?;
        let pid = proc.pid();
        self.instances.push(Instance {
            role,
            n,
            pid,
            log,
            started_s: self.elapsed_s(),
            ended_s: None,
            killed: false,
        });
        wait_for_file(&ready, &mut proc, READY_PATIENCE)?;
        let ready_s = unix_now() - t0;
        self.pids.lock().unwrap_or_else(|e| e.into_inner())[role.index()] = Some(pid);
        self.procs[role.index()] = Some(proc);
        Ok(ready_s)
    }

    fn ended(&mut self, role: Role, killed: bool) {
        self.pids.lock().unwrap_or_else(|e| e.into_inner())[role.index()] = None;
        let now = self.elapsed_s();
        if let Some(i) = self.instances.iter_mut().rev().find(|i| i.role == role) {
            i.ended_s = Some(now);
            i.killed = killed;
        }
    }

    fn kill(&mut self, role: Role) {
        if let Some(mut p) = self.procs[role.index()].take() {
            p.kill();
        }
        self.ended(role, true);
    }

    /// SIGTERM, and wait up to `patience`; a failure when it did not end well.
    fn stop(&mut self, role: Role, patience: Duration) {
        if let Some(mut p) = self.procs[role.index()].take() {
            p.stop(patience);
            match p.exit_status() {
                Some(s) if s.success() => {}
                s => self.failures.push(format!(
                    "{} (pid {}) did not stop cleanly on SIGTERM ({}); its log: {}",
                    role.what(),
                    p.pid(),
                    s.map_or("still running".into(), |s| s.to_string()),
                    tail(&p.log_text(), 5)
                )),
            }
        }
        self.ended(role, false);
    }

    /// A process that exited by itself is a failure; it is started again.
    fn check(&mut self) -> Result<(), BenchError> {
        for role in Role::ALL {
            let Some(p) = self.procs[role.index()].as_mut() else {
                continue;
            };
            if let Some(status) = p.exit_status() {
                let text = format!(
                    "{} (pid {}) exited unexpectedly ({status}) at {:.1} s; its log: {}",
                    role.what(),
                    p.pid(),
                    self.start.elapsed().as_secs_f64(),
                    tail(&p.log_text(), 5)
                );
                self.log(&text);
                self.failures.push(text);
                self.procs[role.index()] = None;
                self.ended(role, false);
                self.spawn(role)?;
            }
        }
        Ok(())
    }

    fn interrupted(&self) -> bool {
        self.live
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .interrupted
    }

    /// Sleeps `s` seconds, watching the processes.
    fn watch(&mut self, s: f64) -> Result<(), BenchError> {
        let until = Instant::now() + Duration::from_secs_f64(s.max(0.0));
        while Instant::now() < until && !self.interrupted() {
            self.check()?;
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(())
    }

    /// Waits until `done` (checked every 20 ms) or `patience`; when it happened, Unix s.
    fn wait_until(
        &mut self,
        patience: Duration,
        mut done: impl FnMut(&LiveView) -> bool,
    ) -> Result<Option<f64>, BenchError> {
        let until = Instant::now() + patience;
        let mut last_check = Instant::now();
        while Instant::now() < until && !self.interrupted() {
            if done(&self.live.lock().unwrap_or_else(|e| e.into_inner())) {
                return Ok(Some(unix_now()));
            }
            if last_check.elapsed() >= Duration::from_millis(200) {
                last_check = Instant::now();
                self.check()?;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(None)
    }

    /// Clears the disposable subscribers' output (results CSVs at the full rate).
    fn clear_subscriber_output(&self, role: Role) {
        let dir = self.dir.join("subscribers");
        if let Ok(entries) = std::fs::read_dir(&dir) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let prefix = format!("{}-", role.name());
                // Its CSVs and the partial files of killed ones (`.NAME.partial-PID`).
                if name.starts_with(&prefix) || name.starts_with(&format!(".{prefix}")) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }

    /// Kills `role`, keeps it down 1-5 s, restarts it and measures the recovery.
    fn inject(&mut self, role: Role) -> Result<(), BenchError> {
        if role == Role::Subscriber {
            // The disposable subscriber lives for its fault: up 5-15 s, killed,
            // restarted, up 5 s, stopped.
            self.spawn(role)?;
            let up = self.rng.uniform(5.0, 15.0);
            self.watch(up)?;
        }
        let down_s = self.rng.uniform(1.0, 5.0);
        let at_s = self.elapsed_s();
        let killed_unix = unix_now();
        let pid = self.procs[role.index()].as_ref().map_or(0, |p| p.pid());
        self.kill(role);
        self.log(&format!(
            "fault: SIGKILL {} (pid {pid}); restart in {down_s:.1} s",
            role.what()
        ));
        self.watch(down_s)?;
        let restarted_unix = unix_now();
        let ready_s = self.spawn(role)?;
        let new_pid = self.procs[role.index()].as_ref().map_or(0, |p| p.pid());
        let mut fault = Fault {
            process: role.name(),
            at_s,
            killed_unix,
            down_s,
            restarted_unix,
            ready_s: Some(ready_s),
            first_result_s: None,
            caught_up_s: None,
        };
        match role {
            Role::Pipeline => {
                let first =
                    self.wait_until(RECOVERY_PATIENCE, |v| v.first_by_pid.contains_key(&new_pid))?;
                let first = first.and(
                    self.live
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .first_by_pid
                        .get(&new_pid)
                        .copied(),
                );
                fault.first_result_s = first.map(|t| t - restarted_unix);
                let caught =
                    self.wait_until(RECOVERY_PATIENCE, |v| v.newest_t_s >= restarted_unix)?;
                fault.caught_up_s = caught.map(|t| t - restarted_unix);
            }
            Role::Publisher => {
                let first =
                    self.wait_until(RECOVERY_PATIENCE, |v| v.newest_t_s >= restarted_unix)?;
                fault.first_result_s = first.map(|t| t - restarted_unix);
                fault.caught_up_s = fault.first_result_s;
            }
            Role::Subscriber => {
                self.watch(5.0)?;
                self.stop(role, Duration::from_secs(10));
                self.clear_subscriber_output(role);
            }
            Role::Recorder | Role::SlowSubscriber => {}
        }
        let say_s = |v: Option<f64>| v.map_or("never".into(), |v| format!("{v:.2} s"));
        let results = if matches!(role, Role::Pipeline | Role::Publisher) {
            format!(
                ", first result {}, caught up {}",
                say_s(fault.first_result_s),
                say_s(fault.caught_up_s)
            )
        } else {
            String::new()
        };
        self.log(&format!(
            "  {} (pid {new_pid}) back: ready {}{results}",
            role.what(),
            say_s(fault.ready_s),
        ));
        if matches!(role, Role::Pipeline | Role::Publisher) && fault.caught_up_s.is_none() {
            self.failures.push(format!(
                "{} restarted at {:.1} s gave no new result within {} s",
                role.what(),
                restarted_unix - killed_unix + at_s,
                RECOVERY_PATIENCE.as_secs()
            ));
        }
        self.faults.push(fault);
        Ok(())
    }
}

/// The last `n` lines of a log, on one line.
fn tail(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join(" | ")
}

/// The soak's site: `channels` channels on the default site's four sensors, the simulator
/// at `rate_hz` with every sensor fault, the default site's stages.
fn site_toml(name: &str, channels: u32, rate_hz: f64, minutes: f64) -> String {
    let channel_hours = f64::from(channels) * minutes / 60.0;
    let per_h = SENSOR_FAULTS_PER_KIND / channel_hours.max(1e-9);
    let mut s = format!(
        "[site]\nname = \"{name}\"\nlatitude_deg = 48.46\nlongitude_deg = 35.04\n\
         height_m = 100.0\ndate = \"2026-12-13\"\n\n\
         [source]\ntype = \"simulator\"\nrate_hz = {rate_hz:?}\nspeed = 1.0\nseed = 1\n\n\
         # About {SENSOR_FAULTS_PER_KIND} faults of each kind over the run (the harness sets\n\
         # the seed of each publisher it starts).\n\
         [source.faults]\nseed = 0\nvanish_s = 10.0\n"
    );
    for key in [
        "invalid_per_h",
        "spike_per_h",
        "saturation_per_h",
        "stuck_per_h",
        "dropout_per_h",
        "vanish_per_h",
        "time_backwards_per_h",
    ] {
        let _ = writeln!(s, "{key} = {per_h:?}");
    }
    s.push('\n');
    for c in 0..channels {
        let _ = writeln!(
            s,
            "[[channels]]\nid = {}\nsensor = \"sensors/SIM-{}.toml\"\n",
            c + 1,
            ["A", "B", "C", "D"][c as usize % 4]
        );
    }
    s.push_str(
        "[[stages]]\ntype = \"health\"\naccelerometer_full_scale_g = 2.0\n\
         magnetometer_full_scale_nt = 100000.0\ngyro_full_scale_deg_per_h = 360000.0\n\
         stuck_samples = 10\nspike_sigmas = 20.0\nspike_window = 9\nvanish_periods = 20.0\n\
         clear_samples = 100\n\n[[stages]]\ntype = \"temperature\"\n\n\
         [[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n\n\
         [[stages]]\ntype = \"deviation\"\n\n[[stages]]\ntype = \"anomaly\"\n",
    );
    s
}

/// What the archive holds.
struct ArchiveRead {
    coverage: Coverage,
    files: usize,
    bytes: u64,
    damaged: Vec<String>,
    seconds: f64,
}

fn archive_files(dir: &Path) -> Result<Vec<PathBuf>, BenchError> {
    let files = inclino::archive::list_files(dir).map_err(|e| io_error(dir, e))?;
    Ok(files.into_iter().map(|(_, path)| path).collect())
}

fn read_archive(
    dir: &Path,
    channels: u32,
    rate_hz: f64,
    tolerance_s: f64,
) -> Result<ArchiveRead, BenchError> {
    let started = Instant::now();
    let mut cov = Coverage::new(channels as usize, 1.0 / rate_hz, tolerance_s);
    let files = archive_files(dir)?;
    let mut damaged = Vec::new();
    let mut bytes = 0;
    let mut batch = Vec::new();
    for (k, path) in files.iter().enumerate() {
        bytes += std::fs::metadata(path).map_or(0, |m| m.len());
        if path.to_string_lossy().ends_with(".partial") {
            damaged.push(format!("{}: left unsealed", path.display()));
        }
        let mut reader = match ArchiveReader::open(path) {
            Ok(r) => r,
            Err(e) => {
                damaged.push(e.to_string());
                continue;
            }
        };
        loop {
            batch.clear();
            match reader.next_batch(&mut batch) {
                Ok(true) => {
                    for s in &batch {
                        cov.insert(s.channel, s.seq, s.t_s);
                    }
                }
                Ok(false) => break,
                Err(e @ ArchiveError::Damaged { .. }) => {
                    damaged.push(e.to_string());
                    break;
                }
                Err(e) => return Err(e.into()),
            }
        }
        if (k + 1) % 10 == 0 {
            say(&format!(
                "  read {} of {} archive files, {} samples",
                k + 1,
                files.len(),
                cov.samples
            ));
        }
    }
    Ok(ArchiveRead {
        coverage: cov,
        files: files.len(),
        bytes,
        damaged,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Where pipeline instance `n` keeps its counters (`run --status-json`).
fn status_path(dir: &Path, n: usize) -> PathBuf {
    dir.join(format!("pipeline-{n}.status.json"))
}

/// A pipeline's counters from its status file (rewritten every 10 s and at the end, so a
/// killed instance leaves its last interval's).
#[derive(Debug, Clone, Default, serde::Serialize)]
struct PipelineCounts {
    results: u64,
    gaps: u64,
    missing: u64,
    duplicates: u64,
    raw_batches_missed: u64,
    subscriber_samples_dropped: u64,
    fault_episodes: u64,
}

fn last_status(path: &Path) -> Option<PipelineCounts> {
    let text = std::fs::read(path).ok()?;
    let s: inclino::live::status::StatusSnapshot = serde_json::from_slice(&text).ok()?;
    let c = &s.counters;
    Some(PipelineCounts {
        results: c.processed,
        gaps: c.gaps,
        missing: c.missing,
        duplicates: c.duplicates,
        raw_batches_missed: c.raw_batches_missed,
        subscriber_samples_dropped: c.subscriber_samples_dropped,
        fault_episodes: s.fault_episodes.values().sum(),
    })
}

/// Attributes lacking samples to the fault whose window holds their time.
fn attribute(lacks: &[Lack], faults: &[Fault], step_s: f64) -> (Vec<u64>, u64) {
    let mut per_fault = vec![0u64; faults.len()];
    let mut other = 0;
    for l in lacks {
        let (t, _) = l.t_s(step_s);
        // The latest fault killed before it (2 s of margin: a recorder's unflushed
        // second), if it came back less than a minute before.
        match faults
            .iter()
            .rposition(|f| t >= f.killed_unix - 2.0)
            .filter(|&i| t <= faults[i].restarted_unix + 60.0)
        {
            Some(i) => per_fault[i] += l.samples(),
            None => other += l.samples(),
        }
    }
    (per_fault, other)
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// The soak's folder (`--dir`, or a temporary one, removed when dropped) with its
/// subfolders and the default sensor files.
fn working_folder(o: &SoakOptions) -> Result<(PathBuf, Option<TempDir>), BenchError> {
    let (dir, tmp) = match &o.dir {
        Some(d) => {
            std::fs::create_dir_all(d).map_err(|e| io_error(d, e))?;
            (d.clone(), None)
        }
        None => {
            let tmp = TempDir::new()?;
            (tmp.0.clone(), Some(tmp))
        }
    };
    for sub in ["logs", "subscribers", "sensors"] {
        let p = dir.join(sub);
        std::fs::create_dir_all(&p).map_err(|e| io_error(&p, e))?;
    }
    for (name, text) in inclino::site::DEFAULT_SENSORS {
        let p = dir.join("sensors").join(name);
        std::fs::write(&p, text).map_err(|e| io_error(&p, e))?;
    }
    Ok((dir, tmp))
}

/// Runs the soak.
pub fn run(o: &SoakOptions) -> Result<SoakOutcome, BenchError> {
    if !(o.minutes.is_finite() && o.minutes > 0.0) {
        return Err(BenchError::Io {
            path: PathBuf::from("--soak"),
            reason: format!("{}: give the minutes to run, above 0", o.minutes),
        });
    }
    // A temporary folder lives until the end of the run.
    let (dir, _tmp) = working_folder(o)?;
    let seed = o.seed.unwrap_or_else(|| {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(1, |d| d.as_nanos() as u64)
    });
    let site_name = format!("inclino-soak-{}", std::process::id());
    let site_text = site_toml(&site_name, o.channels, o.rate_hz, o.minutes);
    let site_path = dir.join("site.toml");
    inclino::atomic::write_atomic(
        &site_path,
        site_text
            .replace(
                "[source.faults]\nseed = 0",
                &format!("[source.faults]\nseed = {seed}"),
            )
            .as_bytes(),
    )
    .map_err(|e| io_error(&site_path, e))?;
    // Streams are told apart by origin: within this of each other (an early stamp lowers
    // a sample's origin by its step back, 1 s).
    let tolerance_s = 1.5;
    let live = Arc::new(Mutex::new(LiveView {
        newest_t_s: f64::NEG_INFINITY,
        ..Default::default()
    }));
    let pids = Arc::new(Mutex::new([None; 5]));
    let mut s = Soak {
        o,
        archive: dir.join("archive"),
        checkpoint: dir.join("pipeline.ckpt"),
        dir: dir.clone(),
        site_path,
        site_text,
        site_name: site_name.clone(),
        procs: Default::default(),
        spawned: [0; 5],
        instances: Vec::new(),
        pids: pids.clone(),
        live: live.clone(),
        start: Instant::now(),
        start_unix: unix_now(),
        faults: Vec::new(),
        failures: Vec::new(),
        rng: Rng::new(seed),
        seed,
    };
    s.say_plan();
    s.spawn(Role::Recorder)?;
    s.spawn(Role::Pipeline)?;
    let stop_verifier = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let verifier_handle = {
        let (live, stop, name) = (live.clone(), stop_verifier.clone(), site_name.clone());
        let (channels, rate_hz) = (o.channels, o.rate_hz);
        std::thread::spawn(move || {
            verifier(
                &name,
                channels,
                rate_hz,
                tolerance_s,
                &live,
                &stop,
                ready_tx,
            )
        })
    };
    if ready_rx.recv_timeout(READY_PATIENCE).is_err() {
        stop_verifier.store(true, Ordering::SeqCst);
        return match verifier_handle.join() {
            Ok(Err(e)) => Err(e),
            _ => Err(BenchError::Thread("verifying subscriber")),
        };
    }
    let stop_sampler = Arc::new(AtomicBool::new(false));
    let sampler_handle = {
        let (pids, stop, start) = (pids.clone(), stop_sampler.clone(), s.start);
        std::thread::spawn(move || sampler(&pids, start, &stop))
    };
    s.spawn(Role::SlowSubscriber)?;
    s.spawn(Role::Publisher)?;
    if s.wait_until(READY_PATIENCE, |v| v.received > 0)?.is_none() {
        s.failures.push("no result arrived within 60 s".into());
    }
    let first_result_s = s.elapsed_s();
    s.log("first result: the soak runs");

    let ran_s = s.fault_schedule(first_result_s);
    s.wind_down();
    stop_verifier.store(true, Ordering::SeqCst);
    let verified = verifier_handle
        .join()
        .map_err(|_| BenchError::Thread("verifying subscriber"))??;
    stop_sampler.store(true, Ordering::SeqCst);
    let usage = sampler_handle
        .join()
        .map_err(|_| BenchError::Thread("sampler"))?;

    s.log("reading the archive back");
    let archive = read_archive(&s.archive, o.channels, o.rate_hz, tolerance_s)?;
    s.log(&format!(
        "archive: {} files, {:.2} GB, {} samples, read in {:.0} s",
        archive.files,
        archive.bytes as f64 / 1e9,
        archive.coverage.samples,
        archive.seconds
    ));
    let outcome = report(&mut s, &verified, &archive, &usage, ran_s)?;
    Ok(outcome)
}

impl Soak<'_> {
    /// Says what the soak will do.
    fn say_plan(&self) {
        let o = self.o;
        say(&format!(
            "soak: {} channels x {} Hz for {} min, {} pipeline worker(s), resume {}, seed {}, in {}",
            o.channels,
            o.rate_hz,
            o.minutes,
            o.workers,
            if o.resume { "on" } else { "OFF" },
            self.seed,
            self.dir.display()
        ));
        match o.fault_every_s {
            Some(e) => say(&format!(
                "faults: one {e} s after the previous recovered, in turn: pipeline, publisher, recorder, subscriber, slow subscriber"
            )),
            None => say(
                "faults: one 45-105 s after the previous recovered, each round of five a random order of pipeline, publisher, recorder, subscriber, slow subscriber",
            ),
        }
    }

    /// Injects faults, one kind at a time, until the minutes are over, the run is
    /// interrupted or a failure is seen; the seconds it ran since the first result.
    fn fault_schedule(&mut self, first_result_s: f64) -> f64 {
        let o = self.o;
        let s = self;
        let end_s = first_result_s + o.minutes * 60.0;
        let mut round: Vec<Role> = Vec::new();
        let mut next_s = first_result_s
            + match o.fault_every_s {
                Some(e) => e,
                None => s.rng.uniform(20.0, 60.0),
            };
        let mut last_report = Instant::now();
        while s.elapsed_s() < end_s && !s.interrupted() && s.failures.is_empty() {
            if s.elapsed_s() >= next_s {
                if round.is_empty() {
                    round = vec![
                        Role::SlowSubscriber,
                        Role::Subscriber,
                        Role::Recorder,
                        Role::Publisher,
                        Role::Pipeline,
                    ];
                    if o.fault_every_s.is_none() {
                        // Fisher-Yates from the seeded generator.
                        for i in (1..round.len()).rev() {
                            let j = (s.rng.unit() * (i + 1) as f64) as usize % (i + 1);
                            round.swap(i, j);
                        }
                    }
                }
                let role = round.pop().unwrap_or(Role::Pipeline);
                // A fault the site did not recover from ends the schedule, not the report.
                if let Err(e) = s.inject(role) {
                    s.log(&format!("{} did not recover: {e}", role.what()));
                    s.failures
                        .push(format!("{} did not recover: {e}", role.what()));
                    break;
                }
                next_s = s.elapsed_s()
                    + match o.fault_every_s {
                        Some(e) => e,
                        None => s.rng.uniform(45.0, 105.0),
                    };
            }
            if let Err(e) = s.watch(0.25) {
                s.failures.push(e.to_string());
                break;
            }
            if last_report.elapsed() >= Duration::from_secs(60) {
                last_report = Instant::now();
                let v = s.live.lock().unwrap_or_else(|e| e.into_inner()).received;
                s.log(&format!("{v} results so far"));
            }
        }
        s.elapsed_s() - first_result_s
    }

    /// The end: the source first, then the pipeline once it has drained, then the rest.
    fn wind_down(&mut self) {
        let s = self;
        s.log("stopping: the publisher, then the pipeline, then the recorder");
        if s.procs[Role::Subscriber.index()].is_some() {
            s.stop(Role::Subscriber, Duration::from_secs(10));
            s.clear_subscriber_output(Role::Subscriber);
        }
        s.stop(Role::Publisher, Duration::from_secs(15));
        let mut last = (u64::MAX, Instant::now());
        let quiet_until = Instant::now() + Duration::from_secs(60);
        while Instant::now() < quiet_until {
            let n = s.live.lock().unwrap_or_else(|e| e.into_inner()).received;
            if n != last.0 {
                last = (n, Instant::now());
            } else if last.1.elapsed() >= Duration::from_secs(2) {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        s.stop(Role::Pipeline, Duration::from_secs(30));
        std::thread::sleep(Duration::from_millis(500));
        s.stop(Role::Recorder, Duration::from_secs(30));
        s.stop(Role::SlowSubscriber, Duration::from_secs(15));
        s.clear_subscriber_output(Role::SlowSubscriber);
    }
}

/// What the report's parts share: the comparison of the archive with the results, counted
/// once.
struct Tally {
    step_s: f64,
    /// Archived but not in the results (must be none).
    missing: Vec<Lack>,
    missing_n: u64,
    /// In the results but not archived (the recorder down, or its last unflushed second).
    not_archived: Vec<Lack>,
    not_archived_n: u64,
    /// `missing` per fault of the schedule, and outside every fault's window.
    missing_by_fault: (Vec<u64>, u64),
    unarchived_by_fault: (Vec<u64>, u64),
    /// (holes, samples in them) inside each stream.
    archive_holes: (u64, u64),
    result_holes: (u64, u64),
}

impl Tally {
    fn new(s: &Soak, v: &Verified, a: &ArchiveRead) -> Self {
        let step_s = 1.0 / s.o.rate_hz;
        let missing = coverage::lacking(&a.coverage, &v.coverage);
        let not_archived = coverage::lacking(&v.coverage, &a.coverage);
        Tally {
            step_s,
            missing_n: missing.iter().map(Lack::samples).sum(),
            not_archived_n: not_archived.iter().map(Lack::samples).sum(),
            missing_by_fault: attribute(&missing, &s.faults, step_s),
            unarchived_by_fault: attribute(&not_archived, &s.faults, step_s),
            missing,
            not_archived,
            archive_holes: a.coverage.holes(),
            result_holes: v.coverage.holes(),
        }
    }
}

/// The report and the JSON document, part by part.
fn report(
    s: &mut Soak,
    v: &Verified,
    a: &ArchiveRead,
    usage: &[Usage],
    ran_s: f64,
) -> Result<SoakOutcome, BenchError> {
    let t = Tally::new(s, v, a);
    let failures = failures(std::mem::take(&mut s.failures), v, a, &t);
    let mut r = String::new();
    write_header(&mut r, s, ran_s);
    write_fault_table(&mut r, s, &t);
    write_fault_schedule(&mut r, &s.faults);
    write_streams(&mut r, s, v, a, &t);
    let pipeline_counts = write_pipeline_instances(&mut r, s);
    write_last_summaries(&mut r, s, v);
    write_memory(&mut r, usage);
    if failures.is_empty() {
        let _ = writeln!(
            r,
            "PASS: every archived sample is in the results, and no process failed unexpectedly"
        );
    } else {
        for f in &failures {
            let _ = writeln!(r, "FAIL: {f}");
        }
    }
    if let Some(path) = &s.o.json {
        let mut doc = json_document(s, v, a, &t);
        doc["ran_s"] = serde_json::json!(ran_s);
        doc["usage"] = serde_json::json!(usage);
        doc["pipelines"] = serde_json::Value::Array(pipeline_counts);
        doc["failures"] = serde_json::json!(failures);
        inclino::atomic::write_atomic(path, format!("{doc:#}\n").as_bytes())
            .map_err(|e| io_error(path, e))?;
    }
    Ok(SoakOutcome {
        report: r,
        failures,
    })
}

/// The run's failures: those seen while it ran, then what the comparison finds.
fn failures(mut failures: Vec<String>, v: &Verified, a: &ArchiveRead, t: &Tally) -> Vec<String> {
    if t.missing_n > 0 {
        failures.push(format!(
            "{} archived samples are missing from the results ({} runs; the first: channel {}, seq {}..={})",
            t.missing_n,
            t.missing.len(),
            t.missing[0].channel,
            t.missing[0].first_seq,
            t.missing[0].last_seq
        ));
    }
    if !a.damaged.is_empty() {
        failures.push(format!(
            "archive files damaged or unsealed: {}",
            a.damaged.join("; ")
        ));
    }
    if v.coverage.samples == 0 {
        failures.push("no result arrived".into());
    }
    failures
}

fn write_header(r: &mut String, s: &Soak, ran_s: f64) {
    let o = s.o;
    let _ = writeln!(
        r,
        "inclino bench --soak {}: {} channels x {} Hz, {} pipeline worker(s), seed {}, {:.1} min run (faults {}), pipeline resume {}",
        o.minutes,
        o.channels,
        o.rate_hz,
        o.workers,
        s.seed,
        ran_s / 60.0,
        o.fault_every_s.map_or(
            "at random, one 45-105 s after the previous recovered".into(),
            |e| format!("every {e} s after the previous recovered")
        ),
        if o.resume {
            "on (--checkpoint, --resume-from)"
        } else {
            "OFF"
        }
    );
    let _ = writeln!(r);
}

/// Per kind of process killed: how fast it came back and what was lost in its window.
fn write_fault_table(r: &mut String, s: &Soak, t: &Tally) {
    let _ = writeln!(
        r,
        "process fault (SIGKILL, restart after 1-5 s)  injected  ready after restart (median, max)  first result (median, max)  caught up (median, max)  lost: archived, not in results  not archived"
    );
    for role in Role::ALL {
        let idx: Vec<usize> = (0..s.faults.len())
            .filter(|&i| s.faults[i].process == role.name())
            .collect();
        let stat = |f: &dyn Fn(&Fault) -> Option<f64>| {
            let mut xs: Vec<f64> = idx.iter().filter_map(|&i| f(&s.faults[i])).collect();
            let max = xs.iter().copied().fold(f64::NAN, f64::max);
            match median(&mut xs) {
                Some(m) => format!("{m:.2} s, {max:.2} s"),
                None => "-".into(),
            }
        };
        // The median and max, and how many never got there.
        let stat_never = |f: &dyn Fn(&Fault) -> Option<f64>| {
            let never = idx.iter().filter(|&&i| f(&s.faults[i]).is_none()).count();
            if never > 0 {
                format!("{} ({never} never)", stat(f))
            } else {
                stat(f)
            }
        };
        let (first, caught) = match role {
            Role::Pipeline | Role::Publisher => (
                stat_never(&|f| f.first_result_s),
                stat_never(&|f| f.caught_up_s),
            ),
            _ => ("-".into(), "-".into()),
        };
        let lost: u64 = idx.iter().map(|&i| t.missing_by_fault.0[i]).sum();
        let unarchived: u64 = idx.iter().map(|&i| t.unarchived_by_fault.0[i]).sum();
        let _ = writeln!(
            r,
            "{:<46} {:>8}  {:>33}  {:>26}  {:>23}  {:>31}  {:>12}",
            role.name(),
            idx.len(),
            stat(&|f| f.ready_s),
            first,
            caught,
            lost,
            unarchived
        );
    }
    let _ = writeln!(
        r,
        "{:<46} {:>8}  {:>33}  {:>26}  {:>23}  {:>31}  {:>12}",
        "(outside any fault's window)",
        "",
        "",
        "",
        "",
        t.missing_by_fault.1,
        t.unarchived_by_fault.1
    );
    let _ = writeln!(r);
}

fn write_fault_schedule(r: &mut String, faults: &[Fault]) {
    let _ = writeln!(r, "fault schedule (s since the start):");
    for f in faults {
        let _ = writeln!(
            r,
            "  {:7.1}  {:<16} down {:.1} s, ready {}, first result {}, caught up {}",
            f.at_s,
            f.process,
            f.down_s,
            f.ready_s.map_or("-".into(), |x| format!("{x:.2} s")),
            f.first_result_s.map_or("-".into(), |x| format!("{x:.2} s")),
            f.caught_up_s.map_or("-".into(), |x| format!("{x:.2} s"))
        );
    }
    let _ = writeln!(r);
}

/// The results and the archive compared: what each holds and what one lacks.
fn write_streams(r: &mut String, s: &Soak, v: &Verified, a: &ArchiveRead, t: &Tally) {
    let rc = &v.coverage;
    let _ = writeln!(
        r,
        "results (the verifying subscriber): {} received, {} unique, {} duplicates removed, {} out of order, {} of unknown channels; batches it missed (its own buffer full): {}",
        v.received, rc.samples, rc.duplicates, rc.out_of_order, rc.unknown, v.batches_missed
    );
    let _ = writeln!(
        r,
        "archive: {} files, {:.2} GB, {} samples ({} duplicates), read back in {:.0} s{}",
        a.files,
        a.bytes as f64 / 1e9,
        a.coverage.samples,
        a.coverage.duplicates,
        a.seconds,
        if a.damaged.is_empty() {
            ", none damaged".to_string()
        } else {
            format!(", damaged: {}", a.damaged.join("; "))
        }
    );
    let _ = writeln!(
        r,
        "archived but not in the results: {} samples in {} runs (must be 0)",
        t.missing_n,
        t.missing.len()
    );
    for l in t.missing.iter().take(10) {
        let (t0, t1) = l.t_s(t.step_s);
        let _ = writeln!(
            r,
            "  channel {} seq {}..={} ({} samples, t_s {t0:.2}..{t1:.2}, {:.1} s after the start)",
            l.channel,
            l.first_seq,
            l.last_seq,
            l.samples(),
            t0 - s.start_unix
        );
    }
    let _ = writeln!(
        r,
        "in the results but not archived: {} samples in {} runs (published while the recorder was down or in its last unflushed second)",
        t.not_archived_n,
        t.not_archived.len()
    );
    let publisher_starts = s.spawned[Role::Publisher.index()];
    let _ = writeln!(
        r,
        "source streams (a publisher start each, per channel): archive {}, results {} ({} publisher starts x {} channels = {})",
        a.coverage.streams(),
        rc.streams(),
        publisher_starts,
        s.o.channels,
        publisher_starts as u64 * u64::from(s.o.channels)
    );
    let ((a_holes, a_hole_samples), (r_holes, r_hole_samples)) = (t.archive_holes, t.result_holes);
    let _ = writeln!(
        r,
        "sequence holes inside streams (dropouts and vanishings the simulator injected): archive {a_holes} holes, {a_hole_samples} samples; results {r_holes} holes, {r_hole_samples} samples"
    );
    let _ = writeln!(r);
}

/// Each pipeline instance's counters from its status file, and their sum; the instances
/// for the JSON document.
fn write_pipeline_instances(r: &mut String, s: &Soak) -> Vec<serde_json::Value> {
    let _ = writeln!(
        r,
        "pipeline instances (counters from the last status line, every 10 s, of a killed one; the summary of the last):"
    );
    let _ = writeln!(
        r,
        "  {:<4} {:>8} {:>8} {:>8}  {:>12} {:>8} {:>10} {:>10} {:>10} {:>14} {:>8}",
        "#",
        "pid",
        "from s",
        "to s",
        "results",
        "gaps",
        "missing",
        "duplicates",
        "raw missed",
        "sub. dropped",
        "faults"
    );
    let mut pipeline_counts = Vec::new();
    let mut total = PipelineCounts::default();
    for i in s.instances.iter().filter(|i| i.role == Role::Pipeline) {
        let c = last_status(&status_path(&s.dir, i.n)).unwrap_or_default();
        total.results += c.results;
        total.gaps += c.gaps;
        total.missing += c.missing;
        total.duplicates += c.duplicates;
        total.raw_batches_missed += c.raw_batches_missed;
        total.fault_episodes += c.fault_episodes;
        let _ = writeln!(
            r,
            "  {:<4} {:>8} {:>8.1} {:>8} {:>12} {:>8} {:>10} {:>10} {:>10} {:>14} {:>8}{}",
            i.n,
            i.pid,
            i.started_s,
            i.ended_s.map_or("-".into(), |e| format!("{e:.1}")),
            c.results,
            c.gaps,
            c.missing,
            c.duplicates,
            c.raw_batches_missed,
            c.subscriber_samples_dropped,
            c.fault_episodes,
            if i.killed { "  killed" } else { "" }
        );
        pipeline_counts.push(serde_json::json!({
            "n": i.n, "pid": i.pid, "started_s": i.started_s, "ended_s": i.ended_s,
            "killed": i.killed, "counters": c,
        }));
    }
    let _ = writeln!(
        r,
        "  sum: results {}, gaps {} (missing {}), duplicates {}, raw batches missed {}, fault episodes {}",
        total.results,
        total.gaps,
        total.missing,
        total.duplicates,
        total.raw_batches_missed,
        total.fault_episodes
    );
    pipeline_counts
}

/// The sensor-fault events the verifying subscriber saw, and the summaries the last
/// pipeline, publisher and recorder printed.
fn write_last_summaries(r: &mut String, s: &Soak, v: &Verified) {
    let last_of = |role: Role| {
        s.instances
            .iter()
            .rev()
            .find(|i| i.role == role)
            .map(|i| std::fs::read_to_string(&i.log).unwrap_or_default())
            .unwrap_or_default()
    };
    let summary_of = |text: &str| -> String {
        text.lines()
            .skip_while(|l| !l.starts_with("inclino run:") && !l.starts_with("recorded "))
            .map(|l| format!("    {l}\n"))
            .collect()
    };
    let pipeline_log = last_of(Role::Pipeline);
    // The publisher's own lines (its counters block is a pipeline's, all zero).
    let publisher_log: String = last_of(Role::Publisher)
        .lines()
        .filter(|l| {
            l.starts_with("inclino run:")
                || l.contains("raw samples published")
                || l.contains("faults injected")
        })
        .map(|l| format!("{l}\n"))
        .collect();
    let recorder_log = last_of(Role::Recorder);
    let _ = writeln!(r);
    let _ = writeln!(
        r,
        "sensor-fault events seen by the verifying subscriber over the whole run (each once; {} repeats removed):",
        v.event_duplicates
    );
    let mut kinds: Vec<(&&str, &u64)> = v.events.iter().collect();
    kinds.sort();
    let _ = writeln!(
        r,
        "  {}",
        kinds
            .iter()
            .map(|(k, n)| format!("{k} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(r, "the last pipeline's summary (since its start):");
    r.push_str(&summary_of(&pipeline_log));
    let _ = writeln!(r, "the last publisher's summary (since its start):");
    r.push_str(&summary_of(&publisher_log));
    let _ = writeln!(r, "the last recorder's summary (since its start):");
    r.push_str(&summary_of(&recorder_log));
    let _ = writeln!(r);
}

/// Memory per process at the start, 5 min, 15 min, the end, and the largest; CPU at the
/// end.
fn write_memory(r: &mut String, usage: &[Usage]) {
    let _ = writeln!(
        r,
        "resident memory, MB (sampled every {} s; a restarted process starts again), and CPU s at the end:",
        SAMPLE_EVERY.as_secs()
    );
    let marks = [0.0, 300.0, 900.0];
    let _ = writeln!(
        r,
        "  {:<16} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10}",
        "process", "start", "5 min", "15 min", "end", "max", "CPU s"
    );
    let mut names: Vec<&'static str> = Role::ALL.iter().map(|r| r.name()).collect();
    names.push("harness");
    for name in names {
        let series: Vec<&Usage> = usage.iter().filter(|u| u.process == name).collect();
        if series.is_empty() {
            continue;
        }
        let at = |t: f64| {
            series
                .iter()
                .find(|u| u.t_s >= t)
                .map_or("-".into(), |u| format!("{:.1}", u.rss_kib as f64 / 1024.0))
        };
        let last = series.last().map_or(0, |u| u.rss_kib);
        let max = series.iter().map(|u| u.rss_kib).max().unwrap_or(0);
        // CPU of each instance at its last sample, summed.
        let mut cpu: HashMap<u32, f64> = HashMap::new();
        for u in &series {
            cpu.insert(u.pid, u.cpu_s);
        }
        let _ = writeln!(
            r,
            "  {:<16} {:>8} {:>8} {:>8} {:>8.1} {:>8.1} {:>10.1}",
            name,
            at(marks[0]),
            at(marks[1]),
            at(marks[2]),
            last as f64 / 1024.0,
            max as f64 / 1024.0,
            cpu.values().sum::<f64>()
        );
    }
    let _ = writeln!(r);
}

/// `--json`: the run's options and the comparison of results and archive (the report
/// adds the run time, usage, pipeline instances and failures).
fn json_document(s: &Soak, v: &Verified, a: &ArchiveRead, t: &Tally) -> serde_json::Value {
    let o = s.o;
    let rc = &v.coverage;
    let runs = |lacks: &[Lack]| {
        lacks
            .iter()
            .take(1000)
            .map(|l| {
                serde_json::json!({
                    "channel": l.channel, "origin_t_s": l.origin_t_s,
                    "first_seq": l.first_seq, "last_seq": l.last_seq,
                })
            })
            .collect::<Vec<_>>()
    };
    serde_json::json!({
        "minutes": o.minutes,
        "channels": o.channels,
        "rate_hz": o.rate_hz,
        "workers": o.workers,
        "seed": s.seed,
        "fault_every_s": o.fault_every_s,
        "resume": o.resume,
        "faults": s.faults,
        "results": {
            "received": v.received,
            "unique": rc.samples,
            "duplicates": rc.duplicates,
            "out_of_order": rc.out_of_order,
            "unknown_channel": rc.unknown,
            "batches_missed": v.batches_missed,
            "streams": rc.streams(),
            "holes": t.result_holes.0,
            "hole_samples": t.result_holes.1,
        },
        "archive": {
            "files": a.files,
            "bytes": a.bytes,
            "samples": a.coverage.samples,
            "duplicates": a.coverage.duplicates,
            "streams": a.coverage.streams(),
            "holes": t.archive_holes.0,
            "hole_samples": t.archive_holes.1,
            "damaged": a.damaged,
            "read_s": a.seconds,
        },
        "archived_not_in_results": t.missing_n,
        "archived_not_in_results_runs": runs(&t.missing),
        "results_not_archived": t.not_archived_n,
        "results_not_archived_runs": runs(&t.not_archived),
        "publisher_starts": s.spawned[Role::Publisher.index()],
        "events": v.events,
        "event_repeats": v.event_duplicates,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_file_is_read_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let counters = inclino::live::Counters {
            processed: 123,
            gaps: 6,
            missing: 78,
            duplicates: 9,
            raw_batches_missed: 1,
            subscriber_samples_dropped: 22,
            episodes: [1, 0, 1, 0, 0],
            vanished: 1,
            ..Default::default()
        };
        let snapshot = inclino::live::status::StatusSnapshot::new(
            &counters,
            &inclino::live::HealthBoard::default(),
            10.0,
            45.0,
        );
        let path = status_path(dir.path(), 3);
        std::fs::write(&path, serde_json::to_vec(&snapshot).unwrap()).unwrap();
        let c = last_status(&path).unwrap();
        assert_eq!(
            (
                c.results,
                c.gaps,
                c.missing,
                c.duplicates,
                c.raw_batches_missed,
                c.subscriber_samples_dropped,
                c.fault_episodes
            ),
            (123, 6, 78, 9, 1, 22, 3)
        );
        assert!(last_status(&dir.path().join("none.json")).is_none());
        std::fs::write(&path, b"{not json").unwrap();
        assert!(last_status(&path).is_none());
    }

    #[test]
    fn the_site_loads() {
        let dir = std::env::temp_dir().join(format!("inclino-soak-site-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sensors")).unwrap();
        for (name, text) in inclino::site::DEFAULT_SENSORS {
            std::fs::write(dir.join("sensors").join(name), text).unwrap();
        }
        let path = dir.join("site.toml");
        std::fs::write(&path, site_toml("soak-test", 10, 100.0, 30.0)).unwrap();
        let site = inclino::site::Site::load(&path).unwrap();
        assert_eq!(site.context.channels.len(), 10);
        let source = inclino::live::open_source(&site, 0.0).unwrap();
        assert!(source.is_some());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
