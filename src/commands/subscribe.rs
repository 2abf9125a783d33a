//! `inclino subscribe`: a subscriber process for a site's results (and events), writing
//! the results CSV. What a SCADA bridge or an alarm script does, in its simplest form.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use inclino_ipc::{EventTopic, Limits, OpenError, OrientationTopic, ReceiveError, SiteServices};
use inclino_sdk::Batch;

use crate::atomic::AtomicFile;
use crate::live::convert::push_orientation;
use crate::pipeline::already_taken;
use crate::results_csv::{ResultColumns, ResultsWriter};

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
    let columns: ResultColumns = crate::schema::SUBSCRIBE;
    let mut writer = ResultsWriter::new(file, columns).map_err(out_error(&o.output))?;
    let mut event_lines = String::from(crate::events_csv::HEADER);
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
                crate::events_csv::push_row(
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
        crate::atomic::write_atomic(p, event_lines.as_bytes()).map_err(out_error(p))?;
    }
    Ok(format!(
        "received {received} samples in {} batches; missed {} batches; repeats dropped {}; events repeated dropped {}\n",
        sub.batches, sub.batches_missed, repeats.dropped, event_repeats.dropped
    ))
}

/// Results seen again (a restarted pipeline publishes again up to a checkpoint interval
/// of them): dropped by `pipeline::already_taken`, the rule the pipeline takes samples
/// by, so each sample's result is written once.
#[derive(Debug, Default)]
pub struct Repeats {
    /// Per channel: (newest seq, newest t_s).
    positions: std::collections::HashMap<u32, (u64, f64)>,
    pub dropped: u64,
}

impl Repeats {
    /// Whether this result is new (and note it); a repeat is counted.
    pub fn is_new(&mut self, channel: u32, seq: u64, t_s: f64) -> bool {
        match self.positions.entry(channel) {
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert((seq, t_s));
                true
            }
            std::collections::hash_map::Entry::Occupied(mut o) => {
                let p = o.get_mut();
                if already_taken(*p, seq, t_s) {
                    self.dropped += 1;
                    return false;
                }
                // Newest time kept, as the intake does (a step back in time is flagged,
                // not a new position).
                *p = (seq, if t_s > p.1 { t_s } else { p.1 });
                true
            }
        }
    }
}

/// Events seen again: a restarted pipeline raises again, identically, the events of the
/// samples it publishes again. The same event (every field to the bit) among the last
/// `EVENT_WINDOW` is dropped and counted.
#[derive(Debug, Default)]
pub struct EventRepeats {
    seen: std::collections::HashSet<[u64; 10]>,
    order: std::collections::VecDeque<[u64; 10]>,
    pub dropped: u64,
}

/// Events remembered (far more than a checkpoint interval raises).
pub(crate) const EVENT_WINDOW: usize = 1 << 16;

impl EventRepeats {
    pub fn is_new(&mut self, e: &inclino_ipc::EventSample) -> bool {
        let mut key = [0u64; 10];
        key[0] = e.t_s.to_bits();
        key[1] = e.seq;
        key[2] = (u64::from(e.channel) << 32) | u64::from(e.kind);
        key[3] = u64::from(e.level);
        for (k, v) in key[4..].iter_mut().zip(&e.values) {
            *k = v.to_bits();
        }
        if !self.seen.insert(key) {
            self.dropped += 1;
            return false;
        }
        self.order.push_back(key);
        if self.order.len() > EVENT_WINDOW
            && let Some(old) = self.order.pop_front()
        {
            self.seen.remove(&old);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_results_are_dropped_and_a_restarted_source_is_not() {
        let mut r = Repeats::default();
        assert!(r.is_new(1, 10, 100.0));
        assert!(r.is_new(1, 11, 100.1));
        assert!(r.is_new(2, 11, 100.1), "another channel");
        assert!(!r.is_new(1, 10, 100.0), "published again after a restart");
        assert!(!r.is_new(1, 11, 100.1));
        assert!(
            r.is_new(1, 12, 100.05),
            "time backwards: flagged upstream, kept"
        );
        assert!(!r.is_new(1, 12, 100.05));
        assert!(
            r.is_new(1, 0, 200.0),
            "a restarted source: seq again from 0"
        );
        assert!(r.is_new(1, 1, 200.1));
        assert_eq!(r.dropped, 3);
    }

    #[test]
    fn an_event_raised_again_is_dropped_and_a_different_one_kept() {
        let e = |t_s: f64, value: f64| inclino_ipc::EventSample {
            t_s,
            seq: 7,
            channel: 3,
            kind: 1,
            level: 2,
            reserved: 0,
            values: [value, 0.0, 0.0, 0.0, 0.0, f64::NAN],
        };
        let mut r = EventRepeats::default();
        assert!(r.is_new(&e(1.0, 5.0)));
        assert!(!r.is_new(&e(1.0, 5.0)));
        assert!(r.is_new(&e(1.0, 5.5)), "another value: another event");
        assert!(r.is_new(&e(2.0, 5.0)));
        for k in 0..EVENT_WINDOW {
            assert!(r.is_new(&e(10.0 + k as f64, 0.0)));
        }
        assert!(r.is_new(&e(1.0, 5.0)), "forgotten beyond the window");
        assert_eq!(r.dropped, 1);
    }
}
