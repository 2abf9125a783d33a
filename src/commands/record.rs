//! `inclino record`: a lossless archive of a site's raw service, in rotating Arrow IPC
//! files (`crate::archive`). It subscribes with the service's largest buffer; the raw
//! publishers wait for it before dropping, and any batch it still misses is counted from
//! the batch sequence numbers and reported.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use inclino_ipc::{Limits, OpenError, RawTopic, ReceiveError, SiteServices};

use crate::archive::{ArchiveError, ArchiveWriter, Rotation};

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

pub fn record(o: &RecordOptions) -> Result<String, RecordError> {
    let rotation = rotation(o.rotate_mb, o.rotate_s).map_err(RecordError::Option)?;
    let mut archive = ArchiveWriter::create(&o.output, rotation)?;
    let (node, _) = inclino_ipc::node(&format!("inclino-record-{}", std::process::id()))?;
    let names = SiteServices::for_site(&o.site);
    let topic = RawTopic::open(&node, &names.raw, Limits::RAW)?;
    let mut sub = topic.subscriber(Limits::RAW.subscriber_buffer)?;
    let wakeups = topic.wakeups()?;
    if let Some(p) = &o.ready_file {
        let _ = std::fs::write(p, b"ready\n");
    }
    let started = Instant::now();
    let mut failed = None;
    loop {
        wakeups.wait(Duration::from_millis(100));
        sub.receive_all(|_, samples| {
            for s in samples {
                if failed.is_none()
                    && let Err(e) = archive.push(s)
                {
                    failed = Some(e);
                }
            }
        })?;
        if let Some(e) = failed.take() {
            return Err(e.into());
        }
        let done_count = o.count.is_some_and(|c| archive.samples() >= c);
        let out_of_time = o
            .duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d);
        if done_count || out_of_time || node.wait(Duration::ZERO).is_err() {
            break;
        }
    }
    let summary = archive.finish()?;
    let mut text = format!(
        "recorded {} samples in {} batches into {} file(s) in {}; missed {} batches\n",
        summary.samples,
        sub.batches,
        summary.files.len(),
        o.output.display(),
        sub.batches_missed
    );
    for f in &summary.files {
        text.push_str(&format!("  {}\n", f.display()));
    }
    if sub.batches_missed > 0 {
        eprintln!(
            "inclino record: warning: {} raw batches were published but never reached the recorder (its buffer was full)",
            sub.batches_missed
        );
    }
    Ok(text)
}
