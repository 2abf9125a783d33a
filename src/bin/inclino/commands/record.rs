//! `inclino record`: a lossless archive of a site's raw service, in rotating Arrow IPC
//! files (`inclino::archive`). It subscribes with the service's largest buffer; the raw
//! publishers wait for it before dropping, and any batch it still misses is counted from
//! the batch sequence numbers and reported.
//!
//! Faults (docs/record-replay-resume.md): rows go to disk as a record batch at least every
//! `--flush-s`, so a killed recorder loses at most that much, and its `.partial` file is
//! sealed when a recorder next starts on the folder. When the disk fills (or any write
//! fails) the recorder does not exit: it says so on stderr, seals the file up to its last
//! complete batch, keeps receiving, holds up to `--backlog-mb` of samples in memory and
//! counts the rest lost, retries every second, and continues in a new file once it can
//! write. It ends with exit status 1 when any sample was not archived.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use inclino_ipc::{Limits, OpenError, RawTopic, ReceiveError, SiteServices};

use inclino::archive::{ArchiveError, ArchiveWriter, ROW_BYTES, Rotation, WriteSummary};

/// How often a failed write is tried again.
const RETRY_EVERY: Duration = Duration::from_secs(1);
/// How often, while writes fail, the recorder says it still cannot write.
const STATUS_EVERY: Duration = Duration::from_secs(10);

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error(transparent)]
    Archive(#[from] ArchiveError),
    #[error("{0}")]
    Option(String),
    #[error("{lost} samples were not archived ({reason}); the summary above says what was")]
    NotArchived { lost: u64, reason: String },
}

#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub site: String,
    pub output: PathBuf,
    pub rotate_mb: f64,
    pub rotate_s: Option<f64>,
    pub duration_s: Option<f64>,
    pub count: Option<u64>,
    pub ready_file: Option<PathBuf>,
    /// Rows are written as a record batch at least this often, wall seconds.
    pub flush_s: f64,
    /// Samples held in memory at most while the archive cannot be written, MB.
    pub backlog_mb: f64,
}

/// Checks the rotation options.
pub fn rotation(rotate_mb: f64, rotate_s: Option<f64>) -> Result<Rotation, String> {
    if !(rotate_mb.is_finite() && rotate_mb > 0.0) {
        return Err(format!(
            "--rotate-mb {rotate_mb}: give a size in MB above 0"
        ));
    }
    if let Some(s) = rotate_s
        && !(s.is_finite() && s > 0.0)
    {
        return Err(format!("--rotate-s {s}: give a time in seconds above 0"));
    }
    Ok(Rotation {
        max_bytes: (rotate_mb * 1024.0 * 1024.0) as u64,
        max_span_s: rotate_s,
    })
}

/// What a write error means for the operator.
fn explain(e: &ArchiveError) -> String {
    explain_write(e, e.io_error())
}

/// A write error, with what a full disk means said where it is one.
fn explain_write(e: &dyn std::fmt::Display, io: Option<&std::io::Error>) -> String {
    let full = io.is_some_and(|io| {
        matches!(
            io.kind(),
            std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded
        )
    });
    if full {
        format!("{e} [ENOSPC: the disk is full]")
    } else {
        e.to_string()
    }
}

pub fn record(o: &RecordOptions) -> Result<String, RecordError> {
    let rotation = rotation(o.rotate_mb, o.rotate_s).map_err(RecordError::Option)?;
    if !(o.flush_s.is_finite() && o.flush_s > 0.0) {
        return Err(RecordError::Option(format!(
            "--flush-s {}: give a time in seconds above 0",
            o.flush_s
        )));
    }
    if !(o.backlog_mb.is_finite() && o.backlog_mb >= 0.0) {
        return Err(RecordError::Option(format!(
            "--backlog-mb {}: give a size in MB, 0 or more",
            o.backlog_mb
        )));
    }
    let backlog_rows = (o.backlog_mb * 1024.0 * 1024.0 / ROW_BYTES as f64) as u64;
    let mut archive = ArchiveWriter::create(&o.output, rotation)?.with_backlog_rows(backlog_rows);
    for (path, outcome) in archive.recovered() {
        eprintln!(
            "inclino record: {} was left by a recorder that stopped without closing it: {outcome}",
            path.display()
        );
    }
    let (node, _) = inclino_ipc::node(&format!("inclino-record-{}", std::process::id()))?;
    let names = SiteServices::for_site(&o.site);
    let topic = RawTopic::open(&node, &names.raw, Limits::RAW)?;
    let mut sub = topic.subscriber(Limits::RAW.subscriber_buffer)?;
    let wakeups = topic.wakeups()?;
    if let Some(p) = &o.ready_file {
        let _ = std::fs::write(p, b"ready\n");
    }
    let started = Instant::now();
    let flush_every = Duration::from_secs_f64(o.flush_s);
    let mut last_flush = Instant::now();
    let mut last_retry = Instant::now();
    let mut last_status = Instant::now();
    let mut stopped: Option<ArchiveError> = None;
    let mut failure_reason: Option<String> = None;
    loop {
        wakeups.wait(Duration::from_millis(100));
        sub.receive_all(|_, samples| {
            for s in samples {
                if let Err(e) = archive.push(s) {
                    stopped = Some(e);
                }
            }
        })?;
        if archive.failure().is_none() && last_flush.elapsed() >= flush_every {
            last_flush = Instant::now();
            if let Err(e) = archive.flush() {
                stopped = Some(e);
            }
        }
        if let Some(e) = stopped.take() {
            let why = explain(&e);
            eprintln!(
                "inclino record: error: {why}; {}; recording goes on: up to {} MB of samples are held in memory (then counted lost) and the write is tried again every {} s",
                archive.last_seal().unwrap_or("no file was open"),
                o.backlog_mb,
                RETRY_EVERY.as_secs()
            );
            failure_reason = Some(why);
            last_retry = Instant::now();
            last_status = Instant::now();
        } else if archive.failure().is_some() && last_retry.elapsed() >= RETRY_EVERY {
            last_retry = Instant::now();
            match archive.retry() {
                Ok(()) => {
                    let s = archive.summary();
                    eprintln!(
                        "inclino record: writing again: the archive goes on in a new file; {} samples were lost while it could not be written",
                        s.lost
                    );
                }
                Err(e) if last_status.elapsed() >= STATUS_EVERY => {
                    last_status = Instant::now();
                    eprintln!(
                        "inclino record: still cannot write ({}); {} samples held in memory, {} lost so far",
                        explain(&e),
                        archive.queued_rows(),
                        archive.summary().lost
                    );
                }
                Err(_) => {}
            }
        }
        let done_count = o.count.is_some_and(|c| archive.samples() >= c);
        let out_of_time = o
            .duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d);
        if done_count || out_of_time || node.wait(Duration::ZERO).is_err() {
            break;
        }
    }
    let (summary, last_error) = archive.finish_all();
    let text = report(o, &summary, sub.batches, sub.batches_missed);
    if sub.batches_missed > 0 {
        eprintln!(
            "inclino record: warning: {} raw batches were published but never reached the recorder (its buffer was full)",
            sub.batches_missed
        );
    }
    if summary.lost > 0 || last_error.is_some() {
        print!("{text}");
        let reason = match (&last_error, failure_reason) {
            (Some(e), _) => explain(e),
            (None, Some(r)) => r,
            (None, None) => "the archive could not be written".into(),
        };
        return Err(RecordError::NotArchived {
            lost: summary.lost,
            reason,
        });
    }
    Ok(text)
}

fn report(o: &RecordOptions, summary: &WriteSummary, batches: u64, missed: u64) -> String {
    let mut text = format!(
        "recorded {} samples in {} batches into {} file(s) in {}; missed {} batches; archived {} samples, not archived {}",
        summary.samples,
        batches,
        summary.files.len(),
        o.output.display(),
        missed,
        summary.archived,
        summary.lost
    );
    if let Some((a, b)) = summary.lost_t_s {
        text.push_str(&format!(" (t_s {a} to {b})"));
    }
    text.push('\n');
    for f in &summary.files {
        text.push_str(&format!("  {}\n", f.display()));
    }
    for f in &summary.unsealed {
        text.push_str(&format!(
            "  {} (not sealed: it seals when a recorder next starts on the folder)\n",
            f.display()
        ));
    }
    text
}

/// `inclino record --results`: a site's results and events into the results archive
/// (`inclino::results_archive`), each result once across pipeline restarts (the repeat rule
/// of `inclino subscribe`), each event once (an event equal to one of the last 65 536).
pub fn record_results(o: &RecordOptions) -> Result<String, RecordError> {
    use inclino::repeats::{EventRepeats, Repeats};
    use inclino::results_archive::ResultsArchiveWriter;
    use inclino_ipc::{EventTopic, OrientationTopic};

    let (rotation, backlog_rows) = results_options(o)?;
    let mut archive = ResultsArchiveWriter::create(&o.output, rotation.max_bytes)
        .map_err(|e| RecordError::Option(e.to_string()))?
        .with_backlog_rows(backlog_rows);
    for said in archive.recovered() {
        eprintln!("inclino record: {said}");
    }
    let (node, _) = inclino_ipc::node(&format!("inclino-record-{}", std::process::id()))?;
    let names = SiteServices::for_site(&o.site);
    let topic = OrientationTopic::open(&node, &names.orientation, Limits::ORIENTATION)?;
    let mut sub = topic.subscriber(Limits::ORIENTATION.subscriber_buffer)?;
    let wakeups = topic.wakeups()?;
    let event_topic = EventTopic::open(&node, &names.events, Limits::EVENTS)?;
    let mut event_sub = event_topic.subscriber(Limits::EVENTS.subscriber_buffer)?;
    if let Some(p) = &o.ready_file {
        let _ = std::fs::write(p, b"ready\n");
    }
    let started = Instant::now();
    let mut flusher = Flusher {
        every: Duration::from_secs_f64(o.flush_s),
        last_flush: Instant::now(),
        last_status: Instant::now(),
        failing: false,
    };
    let mut repeats = Repeats::default();
    let mut event_repeats = EventRepeats::default();
    let mut received = 0u64;
    loop {
        wakeups.wait(Duration::from_millis(100));
        sub.receive_all(|_, samples| {
            received += samples.len() as u64;
            for s in samples {
                if repeats.is_new(s.channel, s.seq, s.t_s) {
                    archive.push_result(s);
                }
            }
        })?;
        event_sub.receive_all(|_, events| {
            for e in events {
                if event_repeats.is_new(e) {
                    archive.push_event(e);
                }
            }
        })?;
        flusher.tick(&mut archive, o.backlog_mb);
        let kept = received - repeats.dropped;
        let done_count = o.count.is_some_and(|c| kept >= c);
        let out_of_time = o
            .duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d);
        if done_count || out_of_time || node.wait(Duration::ZERO).is_err() {
            break;
        }
    }
    // The events of the last results received may have come after them.
    event_sub.receive_all(|_, events| {
        for e in events {
            if event_repeats.is_new(e) {
                archive.push_event(e);
            }
        }
    })?;
    let (summary, error) = archive.finish();
    let mut text = format!(
        "recorded {} results (repeats dropped {}) and {} events (events repeated dropped {}) into {} file(s) in {}; missed {} result batches; archived {} rows, not archived {}\n",
        summary.results,
        repeats.dropped,
        summary.events,
        event_repeats.dropped,
        summary.files.len(),
        o.output.display(),
        sub.batches_missed,
        summary.archived,
        summary.lost
    );
    for f in &summary.files {
        text.push_str(&format!("  {}\n", f.display()));
    }
    if sub.batches_missed > 0 {
        eprintln!(
            "inclino record: warning: {} result batches were published but never reached the recorder (its buffer was full)",
            sub.batches_missed
        );
    }
    if summary.lost > 0 || error.is_some() {
        print!("{text}");
        return Err(RecordError::NotArchived {
            lost: summary.lost,
            reason: error.map_or_else(
                || "the archive could not be written".into(),
                |e| explain_results(&e),
            ),
        });
    }
    Ok(text)
}

/// `--results`' options checked: the rotation and the rows the backlog may hold.
fn results_options(o: &RecordOptions) -> Result<(Rotation, u64), RecordError> {
    if o.rotate_s.is_some() {
        return Err(RecordError::Option(
            "--rotate-s: not with --results (its files are a day's, or --rotate-mb's)".into(),
        ));
    }
    let rotation = rotation(o.rotate_mb, None).map_err(RecordError::Option)?;
    if !(o.flush_s.is_finite() && o.flush_s > 0.0) {
        return Err(RecordError::Option(format!(
            "--flush-s {}: give a time in seconds above 0",
            o.flush_s
        )));
    }
    if !(o.backlog_mb.is_finite() && o.backlog_mb >= 0.0) {
        return Err(RecordError::Option(format!(
            "--backlog-mb {}: give a size in MB, 0 or more",
            o.backlog_mb
        )));
    }
    let row_bytes = std::mem::size_of::<inclino_ipc::OrientationSample>() as f64;
    let backlog_rows = (o.backlog_mb * 1024.0 * 1024.0 / row_bytes) as u64;
    Ok((rotation, backlog_rows))
}

/// When the results archive is flushed: every `--flush-s`, or every `RETRY_EVERY` while
/// writes fail (said once, then every `STATUS_EVERY`, and when they work again).
struct Flusher {
    every: Duration,
    last_flush: Instant,
    last_status: Instant,
    failing: bool,
}

impl Flusher {
    fn tick(
        &mut self,
        archive: &mut inclino::results_archive::ResultsArchiveWriter,
        backlog_mb: f64,
    ) {
        let due = if self.failing {
            self.last_flush.elapsed() >= RETRY_EVERY
        } else {
            self.last_flush.elapsed() >= self.every
        };
        if due {
            self.last_flush = Instant::now();
            match archive.flush() {
                Ok(()) if self.failing => {
                    self.failing = false;
                    eprintln!(
                        "inclino record: writing again; {} results and events were lost while it could not be written",
                        archive.summary().lost
                    );
                }
                Ok(()) => {}
                Err(e) if !self.failing => {
                    self.failing = true;
                    self.last_status = Instant::now();
                    eprintln!(
                        "inclino record: error: {}; recording goes on: up to {} MB of results are held in memory (then counted lost) and the write is tried again every {} s",
                        explain_results(&e),
                        backlog_mb,
                        RETRY_EVERY.as_secs()
                    );
                }
                Err(e) if self.last_status.elapsed() >= STATUS_EVERY => {
                    self.last_status = Instant::now();
                    eprintln!(
                        "inclino record: still cannot write ({}); {} rows held in memory, {} lost so far",
                        explain_results(&e),
                        archive.pending_rows(),
                        archive.summary().lost
                    );
                }
                Err(_) => {}
            }
        }
    }
}

fn explain_results(e: &inclino::results_archive::ResultsArchiveError) -> String {
    explain_write(e, e.io_error())
}
