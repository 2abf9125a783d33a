//! `inclino subscribe`: a subscriber process for a site's results (and events), writing
//! the results CSV. What a SCADA bridge or an alarm script does, in its simplest form.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use inclino_ipc::{EventTopic, Limits, OpenError, OrientationTopic, ReceiveError, SiteServices};
use inclino_sdk::Batch;

use inclino::atomic::AtomicFile;
use inclino::convert::push_orientation;
use inclino::repeats::{EventRepeats, Repeats};
use inclino::results_csv::{ResultColumns, ResultsWriter};

#[derive(Debug, thiserror::Error)]
pub enum SubscribeError {
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error("{path}: cannot write: {source}")]
    Output {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What to subscribe to and when to stop.
#[derive(Debug, Clone)]
pub struct SubscribeOptions {
    pub site: String,
    pub output: PathBuf,
    pub events: Option<PathBuf>,
    pub count: Option<u64>,
    pub duration_s: Option<f64>,
    pub ready_file: Option<PathBuf>,
    /// Sleep this long after each batch (to act as a slow consumer in tests).
    pub slow_ms: u64,
    /// Batches held unread.
    pub buffer: usize,
}

/// Runs until `count` samples, the duration, or SIGINT/SIGTERM; returns a summary.
pub fn subscribe(o: &SubscribeOptions) -> Result<String, SubscribeError> {
    let (node, _) = inclino_ipc::node(&format!("inclino-subscribe-{}", std::process::id()))?;
    if let Some(w) = inclino_ipc::not_running_warning(&o.site, inclino_ipc::Publishes::Results) {
        eprintln!("inclino: warning: {w}");
    }
    let names = SiteServices::for_site(&o.site);
    let topic = OrientationTopic::open(&node, &names.orientation, Limits::ORIENTATION)?;
    let mut sub = topic.subscriber(o.buffer)?;
    let wakeups = topic.wakeups()?;
    let event_topic = EventTopic::open(&node, &names.events, Limits::EVENTS)?;
    let mut event_sub = event_topic.subscriber(Limits::EVENTS.subscriber_buffer)?;
    let out_error = |path: &Path| {
        let path = path.to_owned();
        move |source| SubscribeError::Output {
            path: path.clone(),
            source,
        }
    };
    let file = AtomicFile::create(&o.output).map_err(out_error(&o.output))?;
    let columns: ResultColumns = inclino::schema::SUBSCRIBE;
    let mut writer = ResultsWriter::new(file, columns).map_err(out_error(&o.output))?;
    let mut event_lines = String::from(inclino::events_csv::HEADER);
    if let Some(p) = &o.ready_file {
        let _ = std::fs::write(p, b"ready\n");
    }
    let started = Instant::now();
    let mut batch = Batch::with_capacity(4096);
    let mut received: u64 = 0;
    let mut repeats = Repeats::default();
    let mut event_repeats = EventRepeats::default();
    let mut failed = None;
    loop {
        wakeups.wait(Duration::from_millis(100));
        sub.receive_all(|_, samples| {
            batch.clear();
            for s in samples {
                if repeats.is_new(s.channel, s.seq, s.t_s) {
                    push_orientation(&mut batch, s);
                }
            }
            received += samples.len() as u64;
            if failed.is_none()
                && let Err(e) = writer.write_batch(&batch)
            {
                failed = Some(e);
            }
            if o.slow_ms > 0 {
                std::thread::sleep(Duration::from_millis(o.slow_ms));
            }
        })?;
        if let Some(e) = failed.take() {
            return Err(out_error(&o.output)(e));
        }
        event_sub.receive_all(|_, events| {
            for e in events {
                if !event_repeats.is_new(e) {
                    continue;
                }
                inclino::events_csv::push_row(
                    &mut event_lines,
                    e.t_s,
                    e.seq,
                    e.channel,
                    e.kind,
                    e.level,
                    &e.values,
                );
            }
        })?;
        let done_count = o.count.is_some_and(|c| received - repeats.dropped >= c);
        let out_of_time = o
            .duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d);
        if done_count || out_of_time || node.wait(Duration::ZERO).is_err() {
            break;
        }
    }
    let mut file = writer.into_inner();
    file.flush().map_err(out_error(&o.output))?;
    file.commit().map_err(out_error(&o.output))?;
    if let Some(p) = &o.events {
        inclino::atomic::write_atomic(p, event_lines.as_bytes()).map_err(out_error(p))?;
    }
    Ok(format!(
        "received {received} samples in {} batches; missed {} batches; repeats dropped {}; events repeated dropped {}\n",
        sub.batches, sub.batches_missed, repeats.dropped, event_repeats.dropped
    ))
}
