//! The live pipeline on shared memory (`inclino run`): a source publishes raw samples on
//! the site's raw service; the pipeline subscribes, runs the stages and publishes results
//! and events; any number of other processes subscribe. The roles can run in one process
//! (two threads, still through iceoryx2, so there is one code path) or in separate ones.
//!
//! Waiting is on iceoryx2 events (a WaitSet), never a busy poll; time stamps come from the
//! samples; the wall clock only paces sources, prints status and ends a `--duration`.

pub mod alarm_board;
pub mod modbus;
pub mod resume;
pub mod source;
pub mod status;
pub mod toa5_tail;

use std::collections::HashMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use inclino_ipc::iceoryx2::prelude::{WaitSetBuilder, ipc};
use inclino_ipc::iceoryx2::waitset::WaitSetRunResult;
use inclino_ipc::{
    Delivery, EventTopic, Limits, OpenError, OrientationTopic, PublishError, RawTopic,
    ReceiveError, SiteServices,
};
use inclino_sdk::{
    Batch, ChannelShare, Event, EventKind, EventLevel, InputColumns, RawInput, StageError,
};

use crate::convert;
use crate::pipeline::{Admission, Intake, Pipeline, already_taken};
use crate::registry::{Registry, StageBuildError};
use crate::site::Site;
use crate::table::TableError;

pub use resume::{Checkpoint, CheckpointError};
pub use source::{CsvReplay, Pacer, Simulator, Source, SourceConfig, Speed};
pub use status::{Counters, HealthBoard};

/// Which parts run in this process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// Source and pipeline (two threads, through shared memory).
    All,
    /// Only the source: publishes raw samples.
    Publisher,
    /// Only the pipeline: subscribes to raw samples, publishes results and events.
    Pipeline,
}

/// How `inclino run` runs.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    pub role: Role,
    /// Stop after this many wall seconds.
    pub duration_s: Option<f64>,
    /// No status line (the summary is still returned).
    pub quiet: bool,
    /// Created once this process's ports are up (for scripts and tests to wait on).
    pub ready_file: Option<PathBuf>,
    /// Pipeline roles: the counters as JSON (`status::StatusSnapshot`), rewritten
    /// atomically at every status interval and at the end, for programs to read.
    pub status_json: Option<PathBuf>,
    /// The publisher waits until the raw service has this many subscribers.
    pub wait_for_subscribers: usize,
    /// Pipeline threads; each takes the channels whose slot modulo `workers` is its index.
    pub workers: usize,
    /// Called by the pipeline after it published its last results, before its ports close
    /// (iceoryx2 discards a departed publisher's unread samples): an in-process consumer,
    /// such as the Rerun sink thread, takes what it was sent.
    pub before_close: Option<BeforeClose>,
    /// Pipeline roles: keep a checkpoint, and resume from it (and an archive) on start.
    pub resume: Option<ResumeOptions>,
}

/// `run --checkpoint FILE [--resume-from ARCHIVE] [--warmup-s S] [--resume-wait-s S]`
/// (`resume` says what each does).
#[derive(Debug, Clone)]
pub struct ResumeOptions {
    pub checkpoint: PathBuf,
    pub archive: Option<PathBuf>,
    /// Archive seconds before each channel's checkpoint taken through the stages again,
    /// unpublished.
    pub warmup_s: f64,
    /// How long the catch-up waits for the archive to reach the live stream, s.
    pub wait_s: f64,
}

/// A callback for `LiveOptions::before_close`.
#[derive(Clone)]
pub struct BeforeClose(pub Arc<dyn Fn() + Send + Sync>);

impl std::fmt::Debug for BeforeClose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("BeforeClose")
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Publish(#[from] PublishError),
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error(transparent)]
    Stage(#[from] StageError),
    #[error("site file {path}: {source}")]
    Build {
        path: PathBuf,
        source: StageBuildError,
    },
    #[error(transparent)]
    Source(#[from] TableError),
    #[error("site file {path}: [source]: {message}")]
    SourceConfig { path: PathBuf, message: String },
    #[error("waiting on shared memory failed: {0}")]
    Wait(String),
    #[error("the source thread stopped unexpectedly")]
    SourceThread,
    #[error("a pipeline worker thread stopped unexpectedly")]
    WorkerThread,
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("resuming from the archive: {0}")]
    Archive(#[from] crate::archive::ArchiveError),
    #[error(transparent)]
    SiteLock(#[from] inclino_ipc::SiteLockError),
    #[error(transparent)]
    Modbus(#[from] modbus::ModbusError),
    #[error(transparent)]
    Toa5Tail(#[from] toa5_tail::TailError),
}

/// What a run did.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    pub counters: Counters,
    /// The channels unhealthy at the end (pipeline roles).
    pub health: HealthBoard,
    /// Raw samples the source published (when this process ran one).
    pub published: u64,
    /// What the source says it did (the simulator: the faults it injected).
    pub source_report: String,
    pub wall_s: f64,
    pub dead_nodes_cleaned: usize,
}

impl std::fmt::Display for RunSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "inclino run: {:.1} s", self.wall_s)?;
        if self.published > 0 {
            writeln!(f, "  raw samples published      {}", self.published)?;
        }
        write!(f, "{}", self.source_report)?;
        if self.dead_nodes_cleaned > 0 {
            writeln!(
                f,
                "  stale resources of {} dead process(es) cleaned up",
                self.dead_nodes_cleaned
            )?;
        }
        write!(f, "{}", self.counters)?;
        if self.counters.received > 0 {
            write!(f, "{}", self.health)?;
        }
        Ok(())
    }
}

fn touch(path: &Option<PathBuf>) {
    if let Some(p) = path {
        let _ = std::fs::write(p, b"ready\n");
    }
}

/// The source a site's `[source]` table describes (`None` for `ipc`).
pub fn open_source(site: &Site, t0_s: f64) -> Result<Option<Box<dyn Source>>, RunError> {
    let config_error = |message: String| RunError::SourceConfig {
        path: site.path.clone(),
        message,
    };
    let Some(config) = site.source.clone() else {
        return Err(config_error("no [source] table: say where raw samples come from (type = \"simulator\", \"csv\", \"modbus\", \"toa5_tail\" or \"ipc\")".into()));
    };
    match config {
        SourceConfig::Ipc {} => Ok(None),
        SourceConfig::Modbus(_) => Ok(Some(Box::new(modbus::open(site)?))),
        SourceConfig::Toa5Tail(_) => Ok(Some(Box::new(toa5_tail::open(site)?))),
        SourceConfig::Simulator(c) => {
            let sim =
                Simulator::new(c, &site.context, &site.positions, t0_s).map_err(config_error)?;
            Ok(Some(Box::new(sim)))
        }
        SourceConfig::Csv(c) => {
            let base = site.path.parent().unwrap_or(std::path::Path::new("."));
            let ids: Vec<u32> = site.context.channels.iter().map(|c| c.id).collect();
            let replay = CsvReplay::open(&base.join(&c.path), &ids, c.speed, 0.01)?;
            Ok(Some(Box::new(replay)))
        }
    }
}

/// The site locks `role` needs (`inclino_ipc::site_lock`): results for a pipeline, raw
/// samples for a publisher, both for `all` with a source of its own. Held until dropped.
pub fn lock_site(site: &Site, role: Role) -> Result<Vec<inclino_ipc::SiteLock>, RunError> {
    use inclino_ipc::Publishes;
    let name = &site.context.name;
    let own_source = site
        .source
        .as_ref()
        .is_some_and(|s| !matches!(s, SourceConfig::Ipc {}));
    let mut locks = Vec::new();
    if matches!(role, Role::Publisher) || (matches!(role, Role::All) && own_source) {
        locks.push(inclino_ipc::lock_site(name, Publishes::Raw)?);
    }
    if matches!(role, Role::Pipeline | Role::All) {
        locks.push(inclino_ipc::lock_site(name, Publishes::Results)?);
    }
    Ok(locks)
}

/// Runs `inclino run` for a site.
pub fn run(site: &Site, registry: &Registry, opts: &LiveOptions) -> Result<RunSummary, RunError> {
    let start = Instant::now();
    let t0_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0);
    let stop = Arc::new(AtomicBool::new(false));
    let source_done = Arc::new(AtomicBool::new(false));
    let mut summary = RunSummary::default();
    match opts.role {
        Role::Publisher => {
            let source = open_source(site, t0_s)?.ok_or_else(|| RunError::SourceConfig {
                path: site.path.clone(),
                message: "type = \"ipc\" has nothing to publish; run the publisher role with a simulator, csv, modbus or toa5_tail source".into(),
            })?;
            let (published, report, cleaned) =
                publisher_loop(source, &site.context.name, opts, &stop, &source_done)?;
            summary.published = published;
            summary.source_report = report;
            summary.dead_nodes_cleaned = cleaned;
        }
        Role::Pipeline => {
            let (counters, health, cleaned) = pipeline_loop(site, registry, opts, &stop, None)?;
            summary.counters = counters;
            summary.health = health;
            summary.dead_nodes_cleaned = cleaned;
        }
        Role::All => {
            let source = open_source(site, t0_s)?;
            let publisher = source.map(|source| {
                let name = site.context.name.clone();
                let opts = LiveOptions {
                    ready_file: None,
                    // Every worker subscribes before the first batch.
                    wait_for_subscribers: opts.workers.max(1),
                    ..opts.clone()
                };
                let (stop, done) = (stop.clone(), source_done.clone());
                std::thread::spawn(move || publisher_loop(source, &name, &opts, &stop, &done))
            });
            let result = pipeline_loop(
                site,
                registry,
                opts,
                &stop,
                publisher.as_ref().map(|_| source_done.as_ref()),
            );
            stop.store(true, Ordering::SeqCst);
            if let Some(handle) = publisher {
                let (published, report, _) =
                    handle.join().map_err(|_| RunError::SourceThread)??;
                summary.published = published;
                summary.source_report = report;
            }
            let (counters, health, cleaned) = result?;
            summary.counters = counters;
            summary.health = health;
            summary.dead_nodes_cleaned = cleaned;
        }
    }
    summary.wall_s = start.elapsed().as_secs_f64();
    if opts.role != Role::Publisher {
        let rate = summary.counters.processed as f64 / summary.wall_s.max(1e-9);
        write_status_json(
            opts,
            &summary.counters,
            &summary.health,
            summary.wall_s,
            rate,
        );
    }
    Ok(summary)
}

/// `--status-json`: the counters for programs (the soak), beside the human status line.
/// A file that cannot be written is said on stderr and the run goes on: the counters
/// are a report, not the data.
fn write_status_json(
    opts: &LiveOptions,
    counters: &Counters,
    health: &HealthBoard,
    elapsed_s: f64,
    rate: f64,
) {
    let Some(path) = &opts.status_json else {
        return;
    };
    let snapshot = status::StatusSnapshot::new(counters, health, elapsed_s, rate);
    let written = serde_json::to_vec_pretty(&snapshot)
        .map_err(std::io::Error::other)
        .and_then(|text| crate::atomic::write_atomic(path, &text));
    if let Err(e) = written {
        eprintln!("[inclino] warning: status file {}: {e}", path.display());
    }
}

/// How long a raw publisher waits for a full subscriber before dropping for it.
pub const RAW_GRACE: Duration = Duration::from_millis(500);

/// How long the pipeline waits for a full results subscriber before dropping for it. A
/// subscriber descheduled for a few tens of milliseconds (2 cores, a replay at full speed)
/// used to lose whole batches (`inclino bench`: "4096 samples missing"); one that hangs or
/// died costs this once, then is struck (plugins/ipc `Delivery`). Shorter than `RAW_GRACE`,
/// so a stalled results subscriber never makes the raw publisher drop for the pipeline.
pub(crate) const RESULTS_GRACE: Duration = Duration::from_millis(300);

fn pid_source_id(role: u64) -> u64 {
    (u64::from(std::process::id()) << 8) | role
}

/// Publishes a source's ticks on the raw service, paced by the source's own time.
fn publisher_loop(
    mut source: Box<dyn Source>,
    site_name: &str,
    opts: &LiveOptions,
    stop: &AtomicBool,
    done: &AtomicBool,
) -> Result<(u64, String, usize), RunError> {
    let (node, cleaned) = inclino_ipc::node(&format!("inclino-source-{}", std::process::id()))?;
    let names = SiteServices::for_site(site_name);
    let raw = RawTopic::open(&node, &names.raw, Limits::RAW)?;
    // Acquisition waits a little for a slow consumer rather than lose a sample.
    let mut publisher = raw.publisher(
        pid_source_id(1),
        1024,
        Delivery::WaitForSlowSubscriber(RAW_GRACE),
    )?;
    // A source that raises events of its own (a Modbus poller's failed polls) says them
    // on the events service, beside the pipeline's.
    let mut source_events = if source.emits_events() {
        let topic = EventTopic::open(&node, &names.events, Limits::EVENTS)?;
        Some(topic.publisher(pid_source_id(3), 64, Delivery::DropForSlowSubscriber)?)
    } else {
        None
    };
    let mut events_buffer: Vec<Event> = Vec::new();
    touch(&opts.ready_file);
    let started = Instant::now();
    let out_of_time = |started: Instant| {
        opts.duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
    };
    let waiting = raw.wait_for_subscribers(&node, opts.wait_for_subscribers, || {
        !stop.load(Ordering::SeqCst) && !out_of_time(started)
    });
    if !waiting {
        done.store(true, Ordering::SeqCst);
        return Ok((0, String::new(), cleaned));
    }
    let (tick_s, wall_per_s) = source.pacing();
    let pacer = Pacer::new(tick_s, wall_per_s);
    let mut ticks: u64 = 0;
    let mut published: u64 = 0;
    let mut buffer: Vec<RawInput> = Vec::with_capacity(4096);
    let mut ended = false;
    while !stop.load(Ordering::SeqCst) && !out_of_time(started) {
        if !source.next_tick(&mut buffer)? {
            ended = true;
            break;
        }
        for chunk in buffer.chunks(4096) {
            publisher.publish_with(chunk.len(), |i| convert::raw_sample(&chunk[i]))?;
            published += chunk.len() as u64;
        }
        source.published()?;
        if let Some(events) = source_events.as_mut() {
            source.take_events(&mut events_buffer);
            if !events_buffer.is_empty() {
                let batch = &events_buffer;
                events.publish_with(batch.len(), |i| convert::event_sample(&batch[i]))?;
                events_buffer.clear();
            }
        }
        ticks += 1;
        if !pacer.wait_for(&node, ticks) {
            break;
        }
    }
    if ended {
        inclino_ipc::linger(&node);
    }
    done.store(true, Ordering::SeqCst);
    Ok((published, source.report(), cleaned))
}

/// Channel id to slot: a direct table when the ids are small (the usual case: 1..N), a
/// hash map otherwise. Looked up once per sample on the hot path.
enum SlotTable {
    Dense(Vec<u32>),
    Sparse(HashMap<u32, u32>),
}

impl SlotTable {
    const DENSE_LIMIT: u32 = 1 << 20;
    const NONE: u32 = u32::MAX;

    fn new(ids: impl Iterator<Item = u32> + Clone) -> Self {
        let max = ids.clone().max().unwrap_or(0);
        if max < Self::DENSE_LIMIT {
            let mut table = vec![Self::NONE; max as usize + 1];
            for (slot, id) in ids.enumerate() {
                table[id as usize] = slot as u32;
            }
            SlotTable::Dense(table)
        } else {
            SlotTable::Sparse(ids.enumerate().map(|(s, id)| (id, s as u32)).collect())
        }
    }

    #[inline]
    fn get(&self, id: u32) -> Option<u32> {
        match self {
            SlotTable::Dense(t) => t.get(id as usize).copied().filter(|s| *s != Self::NONE),
            SlotTable::Sparse(m) => m.get(&id).copied(),
        }
    }
}

/// The pipeline's state between wake-ups.
struct Worker {
    /// This worker takes the slots `slot % of == index`.
    partition: ChannelShare,
    pipeline: Pipeline,
    batch: Batch,
    slots: SlotTable,
    intake: Intake,
    counters: Counters,
    health: HealthBoard,
    /// While resuming (the catch-up): per slot, the checkpoint's position (seq, t_s);
    /// results at or before it were published by the pipeline before this one and are
    /// not again, and the repeats the intake drops are the overlap of the archive and
    /// the live stream, not the source's.
    marks: Option<Positions>,
    /// Scratch: the rows of a batch to publish while resuming.
    publish_rows: Vec<u32>,
    /// Data time of the last `subscriber_overflow` event (NaN before one).
    overflow_said_t_s: f64,
    /// While resuming: per batch row, a warm-up sample (not to publish); per slot, the
    /// archive has passed its mark (`before_mark`).
    warm_rows: Vec<bool>,
    past_mark: Vec<bool>,
}

/// A subscriber that keeps losing results is said to every this many seconds of data time.
const OVERFLOW_EVENT_EVERY_S: f64 = 10.0;

impl Worker {
    fn take(&mut self, s: &inclino_ipc::RawSample) {
        let Some(slot) = self.slots.get(s.channel) else {
            // Counted once, by the first worker.
            if self.partition.index == 0 {
                self.counters.received += 1;
                self.counters.unknown_channel += 1;
            }
            return;
        };
        if !self.partition.takes(slot) {
            return;
        }
        self.counters.received += 1;
        self.admit(s, slot, false);
    }

    /// The batch should be processed now: full, or half its events' room taken.
    fn full(&self) -> bool {
        self.batch.len() >= crate::pipeline::BATCH_SAMPLES || self.batch.events_half_full()
    }

    /// A sample from the archive while resuming: those older than the warm-up before
    /// their channel's mark are passed over.
    fn take_archived(&mut self, s: &inclino_ipc::RawSample, warmup_s: f64) {
        let Some(slot) = self.slots.get(s.channel) else {
            return;
        };
        if !self.partition.takes(slot) {
            return;
        }
        let mark = self.marks.as_ref().and_then(|m| m[slot as usize]);
        if mark.is_some_and(|m| s.t_s < m.1 - warmup_s) {
            return;
        }
        self.counters.from_archive += 1;
        let warm = self.before_mark(s, slot);
        self.admit(s, slot, warm);
    }

    /// Whether an archived sample of `slot` came before its mark: published by the
    /// pipeline before this one. The archive holds the samples in the order they arrived,
    /// the order that pipeline took them in: those up to the mark's own sample (its seq
    /// at its time) are before it, and so is any earlier in time, whatever its seq (a
    /// source restarted within the warm-up has another stream's numbers); the first
    /// later in time, or the one after the mark's own, is after it, and so is every
    /// sample from then on (a step back in time after the mark is new).
    fn before_mark(&mut self, s: &inclino_ipc::RawSample, slot: u32) -> bool {
        let slot = slot as usize;
        let Some(mark) = self.marks.as_ref().and_then(|m| m[slot]) else {
            return false;
        };
        if self.past_mark[slot] {
            return false;
        }
        if s.t_s > mark.1 {
            self.past_mark[slot] = true;
            return false;
        }
        // The mark's own sample (its seq at the newest time: another stream in the
        // warm-up may have had that seq too, at another time): the last before it.
        if s.seq == mark.0 && s.t_s.to_bits() == mark.1.to_bits() {
            self.past_mark[slot] = true;
        }
        true
    }

    /// Checks a sample of this worker's `slot` and adds it to the batch; `warm`: a
    /// warm-up sample (before the mark), taken through the stages but not published, what
    /// it says counted by the pipeline before this one.
    fn admit(&mut self, s: &inclino_ipc::RawSample, slot: u32, warm: bool) {
        let mark = self.marks.as_ref().and_then(|m| m[slot as usize]);
        if let Some(mark) = mark
            && !warm
        {
            // A sample after the checkpoint on a channel the archive did not bring up to
            // it: continue from the checkpoint, so what is missing between is a gap.
            let behind = self
                .intake
                .position(slot as usize)
                .is_none_or(|p| p.1 < mark.1);
            if behind && !already_taken(mark, s.seq, s.t_s) {
                self.intake.resume_at(slot as usize, mark.0, mark.1);
            }
        }
        let mut input = convert::raw_input(s, slot);
        match self.intake.admit(&mut input, &mut self.batch) {
            Admission::Duplicate if self.marks.is_some() => {
                self.counters.resume_overlap += 1;
                return;
            }
            Admission::Duplicate => {
                self.counters.duplicates += 1;
                return;
            }
            // Time that does not advance is flagged `time_backwards` and kept: a live
            // pipeline never stops for a logger's clock.
            Admission::Take { .. } if warm => {}
            Admission::Take {
                missing, restarted, ..
            } => {
                if missing > 0 {
                    self.counters.gaps += 1;
                    self.counters.missing += missing;
                }
                self.counters.source_restarts += u64::from(restarted);
            }
        }
        self.batch.push(&input);
        if self.marks.is_some() {
            self.warm_rows.push(warm);
        }
    }

    fn flush(
        &mut self,
        out: &mut inclino_ipc::BatchPublisher<inclino_ipc::OrientationSample>,
        events: &mut inclino_ipc::BatchPublisher<inclino_ipc::EventSample>,
    ) -> Result<(), RunError> {
        if self.batch.is_empty() {
            return Ok(());
        }
        self.pipeline.process(&mut self.batch)?;
        // Resuming: the warm-up's results (at or before a channel's mark) were published
        // by the pipeline before this one; only the rest go out.
        let marks = self.marks.as_deref();
        let slots = &self.slots;
        let mark_of =
            |channel: u32| marks.and_then(|m| slots.get(channel).and_then(|s| m[s as usize]));
        let b = &self.batch;
        let rows = &mut self.publish_rows;
        rows.clear();
        if marks.is_some() {
            let warm = &self.warm_rows;
            rows.extend(
                (0..b.len() as u32).filter(|&i| !warm.get(i as usize).copied().unwrap_or(false)),
            );
        }
        let published = if marks.is_some() { rows.len() } else { b.len() };
        if published > 0 {
            if marks.is_some() {
                out.publish_with(published, |k| {
                    convert::orientation_sample(b, rows[k] as usize)
                })?;
                for &i in rows.iter() {
                    self.counters
                        .count_flags(&b.flags[i as usize..i as usize + 1]);
                }
            } else {
                out.publish_with(published, |i| convert::orientation_sample(b, i))?;
                self.counters.count_flags(&b.flags);
            }
        }
        self.counters.processed += published as u64;
        self.counters.warmed_up += (b.len() - published) as u64;
        let drops = out.drops();
        let t_s = b.t_s[0];
        let said = self.overflow_said_t_s;
        let due = said.is_nan() || t_s < said || t_s - said >= OVERFLOW_EVENT_EVERY_S;
        if drops.batches > self.counters.subscriber_batches_dropped && published > 0 && due {
            // A subscriber lost results: said on the events service, not only counted; a
            // subscriber that stays slow is said again every 10 s of data time (the
            // counts are totals), not at every batch, which would crowd out the rest.
            self.overflow_said_t_s = t_s;
            let (seq, channel) = (b.seq[0], b.channel[0]);
            self.batch.push_event(
                Event::new(
                    EventKind::SubscriberOverflow,
                    EventLevel::Warning,
                    channel,
                    seq,
                    t_s,
                )
                .with_values(&[drops.batches as f64, drops.samples as f64]),
            );
        }
        self.counters.subscriber_batches_dropped = drops.batches;
        self.counters.subscriber_samples_dropped = drops.samples;
        let b = &self.batch;
        // An event dated at or before its channel's mark was published before.
        let new_event = |e: &Event| mark_of(e.channel).is_none_or(|m| e.t_s > m.1);
        let mut n = 0;
        for e in &b.events {
            if let Some(slot) = slots.get(e.channel) {
                self.health.observe(slot as usize, e);
            }
            if new_event(e) {
                self.counters.count_event(e);
                n += 1;
            }
        }
        if n > 0 {
            let mut kept = b.events.iter().filter(|e| new_event(e));
            events.publish_with(n, |_| {
                convert::event_sample(kept.next().expect("as many events as counted"))
            })?;
            self.counters.events += n as u64;
        }
        self.counters.events_dropped += b.events_dropped;
        self.batch.clear();
        self.warm_rows.clear();
        Ok(())
    }
}

/// Takes every pending raw batch through the pipeline, a full batch at a time.
fn drain(
    raw_in: &mut inclino_ipc::BatchSubscriber<inclino_ipc::RawSample>,
    worker: &mut Worker,
    out: &mut inclino_ipc::BatchPublisher<inclino_ipc::OrientationSample>,
    events: &mut inclino_ipc::BatchPublisher<inclino_ipc::EventSample>,
) -> Result<(), RunError> {
    let mut failed = None;
    raw_in.receive_all(|_, samples| {
        for s in samples {
            worker.take(s);
            if worker.full()
                && failed.is_none()
                && let Err(e) = worker.flush(out, events)
            {
                failed = Some(e);
            }
        }
    })?;
    if let Some(e) = failed {
        return Err(e);
    }
    worker.flush(out, events)
}

/// Runs `opts.workers` pipeline threads (each on its share of the channels) until
/// stopped; their counters add up to the run's.
fn pipeline_loop(
    site: &Site,
    registry: &Registry,
    opts: &LiveOptions,
    stop: &AtomicBool,
    source_done: Option<&AtomicBool>,
) -> Result<(Counters, HealthBoard, usize), RunError> {
    let of = opts.workers.max(1) as u32;
    let ids: Vec<u32> = site.context.channels.iter().map(|c| c.id).collect();
    let progress = match &opts.resume {
        Some(r) => resume::Progress::load(&r.checkpoint, &site.context.name, &ids, opts.quiet)?,
        None => resume::Progress::none(ids.len()),
    };
    let shared = Shared {
        snapshots: std::sync::Mutex::new(vec![Default::default(); of as usize]),
        ready: std::sync::Barrier::new(of as usize),
        progress,
    };
    type WorkerResult = Result<(Counters, HealthBoard, usize), RunError>;
    let results: Vec<WorkerResult> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..of)
            .map(|index| {
                let shared = &shared;
                scope.spawn(move || {
                    let partition = ChannelShare { index, of };
                    let r = worker_loop(site, registry, opts, stop, source_done, partition, shared);
                    // One worker stopping (signal, error, end of input) stops them all.
                    stop.store(true, Ordering::SeqCst);
                    r
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or(Err(RunError::WorkerThread)))
            .collect()
    });
    if let Some(r) = &opts.resume {
        // After every worker published its last results: the checkpoint they cover.
        shared
            .progress
            .save(&r.checkpoint, &site.context.name, &ids)?;
    }
    let mut total = Counters::default();
    let mut health = HealthBoard::default();
    let mut cleaned = 0;
    for r in results {
        let (c, h, n) = r?;
        total.add(&c);
        health.merge(&h);
        cleaned += n;
    }
    Ok((total, health, cleaned))
}

/// What pipeline workers share: their latest counters and health boards (for one status
/// line), the barrier they meet at once their ports are up, and what the checkpoint
/// gave and will keep.
struct Shared {
    snapshots: std::sync::Mutex<Vec<(Counters, HealthBoard)>>,
    ready: std::sync::Barrier,
    progress: resume::Progress,
}

/// Per slot, a channel's newest sample (seq, t_s), `None` before its first.
pub(crate) type Positions = Vec<Option<(u64, f64)>>;

/// How often the checkpoint is written: what a SIGKILL can make a restart publish again.
const CHECKPOINT_EVERY: Duration = Duration::from_secs(1);

/// One worker's shared-memory ports: raw samples in, results and events out (the raw
/// wake-ups apart: the wait set holds them). The topics are kept for as long as the ports.
struct WorkerPorts {
    /// The node the ports live on (dropped last, with them).
    _node: inclino_ipc::iceoryx2::node::Node<ipc::Service>,
    /// Stale nodes of dead processes cleaned when the node was made.
    cleaned: usize,
    _topics: (RawTopic, OrientationTopic, EventTopic),
    raw_in: inclino_ipc::BatchSubscriber<inclino_ipc::RawSample>,
    out: inclino_ipc::BatchPublisher<inclino_ipc::OrientationSample>,
    events: inclino_ipc::BatchPublisher<inclino_ipc::EventSample>,
}

impl WorkerPorts {
    fn open(
        site: &Site,
        partition: ChannelShare,
    ) -> Result<(Self, inclino_ipc::Wakeups), RunError> {
        let (node, cleaned) = inclino_ipc::node(&format!(
            "inclino-pipeline-{}-{}",
            std::process::id(),
            partition.index
        ))?;
        let names = SiteServices::for_site(&site.context.name);
        let raw = RawTopic::open(&node, &names.raw, Limits::RAW)?;
        let orientation = OrientationTopic::open(&node, &names.orientation, Limits::ORIENTATION)?;
        let event_topic = EventTopic::open(&node, &names.events, Limits::EVENTS)?;
        let raw_in = raw.subscriber(Limits::RAW.subscriber_buffer)?;
        let raw_wakeups = raw.wakeups()?;
        // A slow consumer of results stalls the pipeline at most RESULTS_GRACE once; of
        // events, never.
        // Each worker is its own source: subscribers follow each one's batch sequence.
        let source = pid_source_id(if partition.index == 0 {
            2
        } else {
            0x10 + u64::from(partition.index)
        });
        let out =
            orientation.publisher(source, 4096, Delivery::WaitForSlowSubscriber(RESULTS_GRACE))?;
        let events = event_topic.publisher(source, 64, Delivery::DropForSlowSubscriber)?;
        let ports = WorkerPorts {
            _node: node,
            cleaned,
            _topics: (raw, orientation, event_topic),
            raw_in,
            out,
            events,
        };
        Ok((ports, raw_wakeups))
    }

    /// Whatever has arrived, processed and published.
    fn drain(&mut self, worker: &mut Worker) -> Result<(), RunError> {
        drain(&mut self.raw_in, worker, &mut self.out, &mut self.events)?;
        worker.counters.raw_batches_missed = self.raw_in.batches_missed;
        Ok(())
    }
}

impl Worker {
    /// A worker of its share of the site's channels, with the stages built for it.
    fn for_share(
        site: &Site,
        registry: &Registry,
        partition: ChannelShare,
    ) -> Result<Self, RunError> {
        // Live input may carry any triad; a sensor file decides which it has.
        let inputs = InputColumns {
            magnetometer: true,
            gyro: true,
            temperature: true,
        };
        let pipeline =
            Pipeline::build_for_share(site, inputs, partition, registry).map_err(|source| {
                RunError::Build {
                    path: site.path.clone(),
                    source,
                }
            })?;
        Ok(Worker {
            partition,
            pipeline,
            batch: Batch::with_capacity(crate::pipeline::BATCH_SAMPLES),
            slots: SlotTable::new(site.context.channels.iter().map(|c| c.id)),
            intake: Intake::new(&site.context, site.gap_factor, inputs),
            counters: Counters::default(),
            health: HealthBoard::new(site.context.channels.iter().map(|c| c.id).collect())
                .with_alarms(!site.context.monitoring.alarms.is_empty()),
            marks: None,
            publish_rows: Vec::with_capacity(crate::pipeline::BATCH_SAMPLES),
            overflow_said_t_s: f64::NAN,
            warm_rows: Vec::with_capacity(crate::pipeline::BATCH_SAMPLES),
            past_mark: vec![false; site.context.channels.len()],
        })
    }

    /// From the checkpoint (`--checkpoint` with `--resume-from`): what the stages had
    /// learned, and where each channel had got to: the marks the catch-up from the
    /// archive stops at, or, without an archive, where the intake counts a gap from.
    fn resume_from_checkpoint(
        &mut self,
        opts: &LiveOptions,
        shared: &Shared,
    ) -> Result<(), RunError> {
        if let Some(r) = &opts.resume {
            shared
                .progress
                .restore_learned(self, &r.checkpoint, opts.quiet)?;
        }
        let with_archive = opts.resume.as_ref().is_some_and(|r| r.archive.is_some());
        match (&shared.progress.marks, with_archive) {
            (Some(marks), true) => self.marks = Some(marks.clone()),
            // A checkpoint alone: what came while no pipeline ran is a counted gap.
            (Some(marks), false) => {
                for (slot, m) in marks.iter().enumerate() {
                    if let Some((seq, t_s)) = m {
                        self.intake.resume_at(slot, *seq, *t_s);
                    }
                }
            }
            (None, _) => {}
        }
        Ok(())
    }
}

/// The catch-up of a resumed worker from the raw archive, and what it says of it.
fn catch_up_and_say(
    worker: &mut Worker,
    ports: &mut WorkerPorts,
    opts: &LiveOptions,
    stop: &AtomicBool,
) -> Result<(), RunError> {
    let (Some(r), true) = (&opts.resume, worker.marks.is_some()) else {
        return Ok(());
    };
    let Some(archive) = &r.archive else {
        return Ok(());
    };
    let done = resume::catch_up(
        worker,
        &mut ports.raw_in,
        &mut ports.out,
        &mut ports.events,
        archive,
        r,
        stop,
    )?;
    if opts.quiet {
        return Ok(());
    }
    eprintln!(
        "[inclino] worker {}: resumed from {}{} in {:.1} s: {} archived samples taken ({} of them warm-up, unpublished), {} live ones it had given dropped{}",
        worker.partition.index,
        archive.display(),
        if archive.is_dir() {
            ""
        } else {
            " (no such folder: nothing archived)"
        },
        done.seconds,
        worker.counters.from_archive,
        worker.counters.warmed_up,
        worker.counters.resume_overlap,
        if done.not_reached > 0 {
            format!(
                "; on {} channel(s) the archive did not reach the live stream within {} s: the samples between are counted missing",
                done.not_reached, r.wait_s
            )
        } else {
            String::new()
        }
    );
    for d in &done.damaged {
        eprintln!("[inclino] resume: warning: {d}; read up to the damage");
    }
    Ok(())
}

/// A worker's periodic duties between batches: the checkpoint (worker 0 writes it, every
/// `CHECKPOINT_EVERY`) and the status line and file (the sum of all workers').
struct Duties {
    started: Instant,
    last_checkpoint: Instant,
    checkpoint_failed: bool,
    tty: bool,
    status_every: Duration,
    last_status: Instant,
    last_processed: u64,
}

impl Duties {
    fn new() -> Self {
        let tty = std::io::stderr().is_terminal();
        Duties {
            started: Instant::now(),
            last_checkpoint: Instant::now(),
            checkpoint_failed: false,
            tty,
            status_every: if tty {
                Duration::from_secs(1)
            } else {
                Duration::from_secs(10)
            },
            last_status: Instant::now(),
            last_processed: 0,
        }
    }

    fn checkpoint(&mut self, worker: &Worker, site: &Site, opts: &LiveOptions, shared: &Shared) {
        let Some(r) = &opts.resume else { return };
        if self.last_checkpoint.elapsed() < CHECKPOINT_EVERY {
            return;
        }
        self.last_checkpoint = Instant::now();
        shared.progress.note(worker);
        if worker.partition.index != 0 {
            return;
        }
        let ids: Vec<u32> = site.context.channels.iter().map(|c| c.id).collect();
        match shared
            .progress
            .save(&r.checkpoint, &site.context.name, &ids)
        {
            Ok(()) => self.checkpoint_failed = false,
            // Monitoring goes on; a restart would publish more again (repeats).
            Err(e) if !self.checkpoint_failed => {
                self.checkpoint_failed = true;
                eprintln!("[inclino] warning: {e}; retrying every second");
            }
            Err(_) => {}
        }
    }

    fn status(&mut self, worker: &Worker, opts: &LiveOptions, shared: &Shared) {
        if self.last_status.elapsed() < self.status_every {
            return;
        }
        let index = worker.partition.index;
        let mut snapshots = shared.snapshots.lock().unwrap_or_else(|e| e.into_inner());
        snapshots[index as usize] = (worker.counters, worker.health.clone());
        let mut total = Counters::default();
        let mut board = HealthBoard::default();
        for (c, h) in snapshots.iter() {
            total.add(c);
            board.merge(h);
        }
        drop(snapshots);
        let dt = self.last_status.elapsed().as_secs_f64();
        let rate = (total.processed - self.last_processed) as f64 / dt;
        self.last_processed = total.processed;
        self.last_status = Instant::now();
        let ran_s = self.started.elapsed().as_secs_f64();
        let line = total.status_line(ran_s, rate, &board);
        if index == 0 {
            write_status_json(opts, &total, &board, ran_s, rate);
        }
        if opts.quiet || index != 0 {
            // Only the first worker prints, the sum of all.
        } else if self.tty {
            eprint!("\r{line}");
        } else {
            eprintln!("{line}");
        }
    }
}

/// One pipeline worker: subscribes to raw samples, takes its share of the channels and
/// publishes their results until stopped.
fn worker_loop(
    site: &Site,
    registry: &Registry,
    opts: &LiveOptions,
    stop: &AtomicBool,
    source_done: Option<&AtomicBool>,
    partition: ChannelShare,
    shared: &Shared,
) -> Result<(Counters, HealthBoard, usize), RunError> {
    let (mut ports, raw_wakeups) = WorkerPorts::open(site, partition)?;
    let mut worker = Worker::for_share(site, registry, partition)?;
    worker.resume_from_checkpoint(opts, shared)?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| RunError::Wait(format!("{e:?}")))?;
    let _raw_guard = waitset
        .attach_notification(&raw_wakeups.0)
        .map_err(|e| RunError::Wait(format!("{e:?}")))?;
    let tick = Duration::from_millis(100);
    let _tick_guard = waitset
        .attach_interval(tick)
        .map_err(|e| RunError::Wait(format!("{e:?}")))?;
    if shared.ready.wait().is_leader() {
        touch(&opts.ready_file);
    }
    catch_up_and_say(&mut worker, &mut ports, opts, stop)?;
    let mut duties = Duties::new();
    loop {
        let result = waitset
            .wait_and_process_once(|_| {
                inclino_ipc::iceoryx2::prelude::CallbackProgression::Continue
            })
            .map_err(|e| RunError::Wait(format!("{e:?}")))?;
        raw_wakeups.drain();
        let before = worker.counters.received;
        ports.drain(&mut worker)?;
        let idle = worker.counters.received == before;
        duties.checkpoint(&worker, site, opts, shared);
        duties.status(&worker, opts, shared);
        let signalled = matches!(
            result,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        );
        let out_of_time = opts
            .duration_s
            .is_some_and(|d| duties.started.elapsed().as_secs_f64() >= d);
        let source_ended = source_done.is_some_and(|d| d.load(Ordering::SeqCst)) && idle;
        if signalled || out_of_time || source_ended || stop.load(Ordering::SeqCst) {
            break;
        }
    }
    // Whatever arrived last is processed and published before stopping.
    ports.drain(&mut worker)?;
    if opts.resume.is_some() {
        shared.progress.note(&worker);
    }
    if let Some(hook) = &opts.before_close {
        (hook.0)();
    }
    if !opts.quiet && duties.tty && partition.index == 0 {
        eprintln!();
    }
    Ok((worker.counters, worker.health, ports.cleaned))
}

#[cfg(test)]
mod tests {
    use super::SlotTable;

    #[test]
    fn slot_tables_agree() {
        for ids in [vec![1u32, 2, 3, 7], vec![5, 4_000_000_000, 17]] {
            let t = SlotTable::new(ids.iter().copied());
            for (slot, id) in ids.iter().enumerate() {
                assert_eq!(t.get(*id), Some(slot as u32));
            }
            assert_eq!(t.get(6), None);
            assert_eq!(t.get(0), None);
            assert_eq!(t.get(u32::MAX - 1), None);
        }
    }
}
