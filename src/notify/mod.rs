//! The notifier (docs/notifications.md): takes a site's alarm events from its events
//! service (and acknowledgements from the journal) into a persistent spool, then delivers
//! each, in order, to a webhook and/or a command, retrying with back-off until delivered.
//! Exactly once = delivery at least once + an idempotency key the receiver de-duplicates
//! by. Runs as `inclino notify` or as a thread of `inclino run --notify`.

pub mod ack;
pub mod body;
pub mod config;
pub mod deliver;
pub mod spool;

use std::collections::{HashSet, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use inclino_ipc::{EventSample, EventTopic, Limits, OpenError, ReceiveError, SiteServices};
use inclino_sdk::EventKind;

use self::body::{Notification, dedupe_key};
use self::config::{NotifyConfig, RetryPolicy};
use self::deliver::Target;
use self::spool::{Entry, Origin, Spool, SpoolError, State};

/// Entries kept after every target finished them: they say which events were taken, so
/// one handed over again (a restarted pipeline, the service's history) is dropped.
const KEEP_FINISHED: usize = 4096;
/// Dedupe keys remembered in memory.
const SEEN_WINDOW: usize = 1 << 16;

#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    #[error(transparent)]
    Config(#[from] config::NotifyConfigError),
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error(transparent)]
    Spool(#[from] SpoolError),
    #[error("--status-json {path}: {source}")]
    Status {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What to notify and for how long.
#[derive(Debug, Clone)]
pub struct NotifyOptions {
    pub site: String,
    pub config: NotifyConfig,
    pub duration_s: Option<f64>,
    pub status_json: Option<PathBuf>,
    pub ready_file: Option<PathBuf>,
    pub quiet: bool,
}

#[derive(Debug, Default)]
struct TargetCounters {
    delivered: AtomicU64,
    retried: AtomicU64,
    failed: AtomicU64,
    /// Every entry up to this id is finished.
    done_through: AtomicU64,
}

/// Between the taker and the delivery threads.
struct Shared {
    stop: AtomicBool,
    queues: Mutex<Vec<VecDeque<u64>>>,
    wake: Condvar,
    targets: Vec<TargetCounters>,
}

impl Shared {
    fn stopped(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }

    fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
        self.wake.notify_all();
    }

    /// The next id target `t` is to deliver (it stays queued until `finished`).
    fn next(&self, t: usize) -> Option<u64> {
        let mut q = self.queues.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            if self.stopped() {
                return None;
            }
            if let Some(id) = q[t].front() {
                return Some(*id);
            }
            q = self
                .wake
                .wait_timeout(q, Duration::from_millis(200))
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    fn finished(&self, t: usize, id: u64) {
        let mut q = self.queues.lock().unwrap_or_else(|e| e.into_inner());
        if q[t].front() == Some(&id) {
            q[t].pop_front();
        }
        self.targets[t].done_through.store(id, Ordering::SeqCst);
    }

    /// Waits `d` unless stopped first; true when stopped.
    fn sleep(&self, d: Duration) -> bool {
        let deadline = Instant::now() + d;
        let mut q = self.queues.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            let now = Instant::now();
            if self.stopped() {
                return true;
            }
            if now >= deadline {
                return false;
            }
            q = self
                .wake
                .wait_timeout(q, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    fn pending(&self) -> Vec<usize> {
        let q = self.queues.lock().unwrap_or_else(|e| e.into_inner());
        q.iter().map(VecDeque::len).collect()
    }
}

/// A notifier running beside something else (`inclino run --notify`): stopped by
/// `finish`, which first lets it deliver what it holds for a while.
#[derive(Debug, Default)]
pub struct Control {
    stop: AtomicBool,
    drain: Mutex<Option<Instant>>,
    /// Passes of the taker's loop (each receives what the service holds).
    passes: AtomicU64,
}

impl Control {
    /// Asks the notifier to stop once its spool is delivered, or at `deadline`.
    pub(crate) fn finish_by(&self, deadline: Instant) {
        *self.drain.lock().unwrap_or_else(|e| e.into_inner()) = Some(deadline);
    }

    /// Waits (up to `limit`) until the notifier has received what was published before
    /// this call: a publisher's samples are gone once it closes, so the pipeline calls
    /// this before closing its ports.
    pub fn sync(&self, limit: Duration) {
        let start = Instant::now();
        let target = self.passes.load(Ordering::SeqCst) + 2;
        while self.passes.load(Ordering::SeqCst) < target && start.elapsed() < limit {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// What a notifier did, per target.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TargetSummary {
    pub name: String,
    pub delivered: u64,
    pub retried: u64,
    pub failed: u64,
    pub pending: u64,
}

/// What a notifier did; also its `--status-json`.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Summary {
    pub site: String,
    pub spool: String,
    /// Notifications taken into the spool this run (events, journal acks, repeats).
    pub taken: u64,
    /// Of them, repeats of unacknowledged action alarms.
    pub repeats: u64,
    /// Events handed over again (a restarted pipeline, the service's history): dropped.
    pub duplicates_dropped: u64,
    /// Alarm events of kinds the file's `kinds` leaves out.
    pub kinds_skipped: u64,
    /// Event batches of the service that never reached this notifier (its buffer full).
    pub event_batches_missed: u64,
    /// Action alarms being repeated now.
    pub unacknowledged_action: u64,
    pub targets: Vec<TargetSummary>,
    pub updated_unix_s: f64,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "notify {}: taken {} (repeats {}), duplicates dropped {}, kinds skipped {}, event batches missed {}, unacknowledged action alarms {}",
            self.site,
            self.taken,
            self.repeats,
            self.duplicates_dropped,
            self.kinds_skipped,
            self.event_batches_missed,
            self.unacknowledged_action
        )?;
        for t in &self.targets {
            write!(
                f,
                "; {}: delivered {}, retried {}, failed {}, pending {}",
                t.name, t.delivered, t.retried, t.failed, t.pending
            )?;
        }
        Ok(())
    }
}

/// Dedupe keys of the recent entries.
struct Seen {
    set: HashSet<String>,
    order: VecDeque<String>,
}

impl Seen {
    fn insert(&mut self, key: String) -> bool {
        if !self.set.insert(key.clone()) {
            return false;
        }
        self.order.push_back(key);
        if self.order.len() > SEEN_WINDOW
            && let Some(old) = self.order.pop_front()
        {
            self.set.remove(&old);
        }
        true
    }
}

/// The taker: everything but the delivery threads.
struct Taker<'a> {
    o: &'a NotifyOptions,
    spool: Arc<Spool>,
    shared: Arc<Shared>,
    state: State,
    seen: Seen,
    next_id: u64,
    journal_len: Option<u64>,
    journal_error: Option<String>,
    summary: Summary,
    since_checkpoint: u64,
}

impl Taker<'_> {
    fn delivers(&self, kind_code: u32) -> bool {
        self.o.config.kinds.iter().any(|k| *k as u32 == kind_code)
    }

    /// Writes the entry durably, then hands it to the targets.
    fn take(
        &mut self,
        dedupe: String,
        origin: Origin,
        body: Notification,
    ) -> Result<(), SpoolError> {
        let entry = Entry {
            id: self.next_id,
            dedupe,
            origin,
            body,
        };
        self.spool.put(&entry)?;
        self.next_id += 1;
        self.state.apply(&entry);
        self.summary.taken += 1;
        self.since_checkpoint += 1;
        if origin == Origin::Repeat {
            self.summary.repeats += 1;
        }
        if self.delivers(entry.body.kind_code) {
            let mut q = self.shared.queues.lock().unwrap_or_else(|e| e.into_inner());
            for queue in q.iter_mut() {
                queue.push_back(entry.id);
            }
            self.shared.wake.notify_all();
        } else {
            self.summary.kinds_skipped += 1;
        }
        Ok(())
    }

    fn take_event(&mut self, e: &EventSample) -> Result<(), SpoolError> {
        if e.kind == EventKind::AlarmAcknowledged as u32 {
            // The journal has who and why: read it first; the event alone if it lacks it.
            self.take_journal()?;
            let number = e.values[1];
            if number.is_finite() && number as u64 > self.state.max_ack {
                let body = Notification::from_event(&self.o.site, e, None, ack::now_unix_s());
                return self.take(dedupe_key(e), Origin::Event, body);
            }
            return Ok(());
        }
        if !self.seen.insert(dedupe_key(e)) {
            self.summary.duplicates_dropped += 1;
            return Ok(());
        }
        let body = Notification::from_event(&self.o.site, e, None, ack::now_unix_s());
        self.take(dedupe_key(e), Origin::Event, body)
    }

    /// Takes the journal's acknowledgements of this site not taken yet.
    fn take_journal(&mut self) -> Result<(), SpoolError> {
        let path = &self.o.config.ack_journal;
        let len = std::fs::metadata(path).ok().map(|m| m.len());
        if len.is_none() || len == self.journal_len {
            return Ok(());
        }
        let records = match ack::read_journal(path) {
            Ok(r) => r,
            Err(e) => {
                let message = e.to_string();
                if self.journal_error.as_ref() != Some(&message) {
                    eprintln!(
                        "[inclino notify] {message}; acknowledgements are taken from the events service alone until it is readable"
                    );
                    self.journal_error = Some(message);
                }
                return Ok(());
            }
        };
        self.journal_error = None;
        self.journal_len = len;
        for r in records {
            if r.number <= self.state.max_ack || r.site != self.o.site {
                continue;
            }
            let event = r.event();
            let body =
                Notification::from_event(&self.o.site, &event, Some(r.info()), ack::now_unix_s());
            self.take(dedupe_key(&event), Origin::Journal, body)?;
        }
        Ok(())
    }

    /// Repeats each unacknowledged action alarm whose interval has passed.
    fn take_repeats(&mut self, now_unix_s: f64) -> Result<(), SpoolError> {
        let Some(every) = self.o.config.repeat_action else {
            return Ok(());
        };
        let due: Vec<Notification> = self
            .state
            .action
            .values()
            .filter(|a| now_unix_s - a.last_sent_unix_s >= every.as_secs_f64())
            .map(|a| a.body.repeated(a.repeats + 1, now_unix_s))
            .collect();
        for body in due {
            let dedupe = format!("repeat:{}", body.idempotency_key);
            self.take(dedupe, Origin::Repeat, body)?;
        }
        Ok(())
    }

    fn finished_through(&self) -> u64 {
        self.shared
            .targets
            .iter()
            .map(|t| t.done_through.load(Ordering::SeqCst))
            .min()
            .unwrap_or(0)
    }

    fn summary(&self, names: &[&'static str]) -> Summary {
        let pending = self.shared.pending();
        let mut s = self.summary.clone();
        s.unacknowledged_action = self.state.action.len() as u64;
        s.updated_unix_s = ack::now_unix_s();
        s.targets = names
            .iter()
            .enumerate()
            .map(|(t, name)| {
                let c = &self.shared.targets[t];
                TargetSummary {
                    name: name.to_string(),
                    delivered: c.delivered.load(Ordering::SeqCst),
                    retried: c.retried.load(Ordering::SeqCst),
                    failed: c.failed.load(Ordering::SeqCst),
                    pending: pending[t] as u64,
                }
            })
            .collect();
        s
    }
}

/// Delivers target `t`'s queue in order, each notification until delivered (or given up
/// after `max_attempts`), its cursor written after each.
fn deliver_loop(
    t: usize,
    target: Target,
    spool: Arc<Spool>,
    shared: Arc<Shared>,
    policy: RetryPolicy,
    quiet: bool,
) {
    let name = target.name();
    let counters = &shared.targets[t];
    while let Some(id) = shared.next(t) {
        let entry = match spool.read(id) {
            Ok(e) => e,
            Err(e) => {
                eprintln!("[inclino notify] {name}: {e}: counted failed");
                counters.failed.fetch_add(1, Ordering::SeqCst);
                shared.finished(t, id);
                continue;
            }
        };
        let mut attempt = 0u32;
        let mut last_why = String::new();
        loop {
            attempt += 1;
            let Err(why) = target.send(&entry.body, attempt) else {
                counters.delivered.fetch_add(1, Ordering::SeqCst);
                break;
            };
            if policy.max_attempts > 0 && attempt >= policy.max_attempts {
                eprintln!(
                    "[inclino notify] {name}: {}: {why}; given up after {attempt} attempts (kept in the spool's failed/)",
                    entry.body.idempotency_key
                );
                if let Err(e) = spool.fail(t, &entry, &why) {
                    eprintln!("[inclino notify] {e}");
                }
                counters.failed.fetch_add(1, Ordering::SeqCst);
                break;
            }
            counters.retried.fetch_add(1, Ordering::SeqCst);
            let wait = policy.delay(attempt - 1, fastrand::f64());
            // Said the first time, when the reason changes, and every tenth attempt.
            if !quiet && (attempt == 1 || last_why != why || attempt.is_multiple_of(10)) {
                eprintln!(
                    "[inclino notify] {name}: {}: {why}; attempt {attempt}, next in {:.1} s",
                    entry.body.idempotency_key,
                    wait.as_secs_f64()
                );
            }
            last_why = why;
            if shared.sleep(wait) {
                // Stopped: it stays in the spool, delivered on the next start.
                return;
            }
        }
        // A cursor not written means this one is sent again, with its key, next start.
        if let Err(e) = spool.set_cursor(t, id) {
            eprintln!("[inclino notify] {name}: {e}");
        }
        shared.finished(t, id);
    }
}

fn write_status(path: &Option<PathBuf>, s: &Summary) -> Result<(), NotifyError> {
    if let Some(p) = path {
        let text = serde_json::to_vec_pretty(s).map_err(|e| NotifyError::Status {
            path: p.clone(),
            source: std::io::Error::other(e),
        })?;
        crate::atomic::write_atomic(p, &text).map_err(|source| NotifyError::Status {
            path: p.clone(),
            source,
        })?;
    }
    Ok(())
}

/// Runs the notifier until the duration, a termination signal or `control` stops it.
pub fn notify(o: &NotifyOptions, control: Option<&Control>) -> Result<Summary, NotifyError> {
    let cfg = &o.config;
    let mut targets = Vec::new();
    if let Some(w) = &cfg.webhook {
        targets.push(Target::webhook(w.clone()));
    }
    if let Some(c) = &cfg.command {
        targets.push(Target::Command(c.clone()));
    }
    let names: Vec<&'static str> = targets.iter().map(Target::name).collect();
    let (spool, rec) = Spool::open(&cfg.spool, &names)?;
    let spool = Arc::new(spool);
    let delivers = |e: &Entry| cfg.kinds.iter().any(|k| *k as u32 == e.body.kind_code);
    let queues = rec
        .cursors
        .iter()
        .map(|c| {
            rec.entries
                .iter()
                .filter(|e| e.id > *c && delivers(e))
                .map(|e| e.id)
                .collect()
        })
        .collect();
    let shared = Arc::new(Shared {
        stop: AtomicBool::new(false),
        queues: Mutex::new(queues),
        wake: Condvar::new(),
        targets: rec
            .cursors
            .iter()
            .map(|c| TargetCounters {
                done_through: AtomicU64::new(*c),
                ..Default::default()
            })
            .collect(),
    });
    let last = rec
        .entries
        .last()
        .map_or(0, |e| e.id)
        .max(rec.state.last_id);
    let mut seen = Seen {
        set: HashSet::new(),
        order: VecDeque::new(),
    };
    for e in &rec.entries {
        seen.insert(e.dedupe.clone());
    }
    let recovered = rec.entries.len();
    let mut taker = Taker {
        o,
        spool: spool.clone(),
        shared: shared.clone(),
        state: rec.state,
        seen,
        next_id: last + 1,
        journal_len: None,
        journal_error: None,
        summary: Summary {
            site: o.site.clone(),
            spool: cfg.spool.display().to_string(),
            ..Default::default()
        },
        since_checkpoint: 0,
    };

    let (node, _) = inclino_ipc::node(&format!("inclino-notify-{}", std::process::id()))?;
    let services = SiteServices::for_site(&o.site);
    let topic = EventTopic::open(&node, &services.events, Limits::EVENTS)?;
    let mut sub = topic.subscriber(Limits::EVENTS.subscriber_buffer)?;
    let wakeups = topic.wakeups()?;

    let threads: Vec<_> = targets
        .into_iter()
        .enumerate()
        .map(|(t, target)| {
            let (spool, shared, policy, quiet) =
                (spool.clone(), shared.clone(), cfg.retry, o.quiet);
            std::thread::Builder::new()
                .name(format!("notify-{}", names[t]))
                .spawn(move || deliver_loop(t, target, spool, shared, policy, quiet))
        })
        .collect::<Result<_, _>>()
        .map_err(|e| SpoolError::Io {
            path: cfg.spool.clone(),
            source: e,
        })?;
    if !o.quiet {
        let pending: usize = shared.pending().iter().sum();
        eprintln!(
            "[inclino notify] site `{}`: {} -> {}; spool {} ({recovered} entries kept, {pending} to deliver)",
            o.site,
            services.events,
            names.join(" + "),
            cfg.spool.display()
        );
    }
    let result = take_loop(&mut taker, &mut sub, &wakeups, &node, &names, control);
    shared.stop();
    for t in threads {
        let _ = t.join();
    }
    let mut summary = taker.summary(&names);
    summary.event_batches_missed = sub.batches_missed;
    // The state is saved whatever stopped the loop.
    let saved = spool.checkpoint(&taker.state, taker.finished_through(), KEEP_FINISHED);
    write_status(&o.status_json, &summary)?;
    result?;
    saved?;
    Ok(summary)
}

fn take_loop(
    taker: &mut Taker<'_>,
    sub: &mut inclino_ipc::BatchSubscriber<EventSample>,
    wakeups: &inclino_ipc::Wakeups,
    node: &inclino_ipc::iceoryx2::node::Node<inclino_ipc::iceoryx2::prelude::ipc::Service>,
    names: &[&'static str],
    control: Option<&Control>,
) -> Result<(), NotifyError> {
    let o = taker.o;
    let started = Instant::now();
    let mut last_status = Instant::now();
    let mut last_journal = Instant::now() - Duration::from_secs(10);
    let mut last_checkpoint = Instant::now();
    let mut batch: Vec<EventSample> = Vec::new();
    let mut ready = o.ready_file.clone();
    let mut last_line = String::new();
    let mut last_line_at = Instant::now();
    loop {
        wakeups.wait(Duration::from_millis(100));
        batch.clear();
        sub.receive_all(|_, events| {
            batch.extend(events.iter().filter(|e| (40..=45).contains(&e.kind)));
        })?;
        for e in &batch {
            taker.take_event(e)?;
        }
        if let Some(c) = control {
            c.passes.fetch_add(1, Ordering::SeqCst);
        }
        if last_journal.elapsed() >= Duration::from_secs(1) {
            taker.take_journal()?;
            last_journal = Instant::now();
        }
        taker.take_repeats(ack::now_unix_s())?;
        if let Some(p) = ready.take() {
            let _ = std::fs::write(p, b"ready\n");
        }
        if last_status.elapsed() >= o.config.status_interval {
            let mut s = taker.summary(names);
            s.event_batches_missed = sub.batches_missed;
            // The line when something changed, else once a minute (a quiet site's log
            // is not filled with the same line).
            let line = s.to_string();
            if !o.quiet && (line != last_line || last_line_at.elapsed() >= Duration::from_secs(60))
            {
                eprintln!("[inclino notify] {line}");
                last_line = line;
                last_line_at = Instant::now();
            }
            write_status(&o.status_json, &s)?;
            last_status = Instant::now();
        }
        if taker.since_checkpoint >= 256 || last_checkpoint.elapsed() >= Duration::from_secs(10) {
            taker
                .spool
                .checkpoint(&taker.state, taker.finished_through(), KEEP_FINISHED)?;
            taker.since_checkpoint = 0;
            last_checkpoint = Instant::now();
        }
        let out_of_time = o
            .duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d);
        let stopped = control.is_some_and(|c| {
            let deadline = *c.drain.lock().unwrap_or_else(|e| e.into_inner());
            c.stop.load(Ordering::SeqCst)
                || deadline.is_some_and(|d| {
                    Instant::now() >= d || taker.shared.pending().iter().all(|p| *p == 0)
                })
        });
        if out_of_time || stopped || node.wait(Duration::ZERO).is_err() {
            return Ok(());
        }
    }
}

/// `inclino run --notify`: the notifier on a thread of the pipeline's process.
pub struct NotifierThread {
    control: Arc<Control>,
    handle: std::thread::JoinHandle<Result<Summary, NotifyError>>,
}

impl NotifierThread {
    pub fn control(&self) -> Arc<Control> {
        self.control.clone()
    }

    pub fn start(o: NotifyOptions) -> std::io::Result<NotifierThread> {
        let control = Arc::new(Control::default());
        let c = control.clone();
        let handle = std::thread::Builder::new()
            .name("notify".into())
            .spawn(move || notify(&o, Some(&c)))?;
        Ok(NotifierThread { control, handle })
    }

    /// Lets it deliver what it holds for up to `drain`, then stops it.
    pub fn finish(self, drain: Duration) -> Result<Summary, NotifyError> {
        self.control.finish_by(Instant::now() + drain);
        match self.handle.join() {
            Ok(r) => r,
            Err(_) => Err(NotifyError::Status {
                path: PathBuf::from("(notifier thread)"),
                source: std::io::Error::other("the notifier thread panicked"),
            }),
        }
    }
}
