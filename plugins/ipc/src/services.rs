//! The three services of a site (docs/interfaces.md) and the ports on them: slices of samples
//! with a `BatchHeader` on publish-subscribe services, each paired with an event service
//! of the same name that wakes subscribers, so nobody busy-polls.
//!
//! Delivery policy: the services disable iceoryx2's safe overflow, and each publisher says
//! what happens at a full subscriber buffer (`Delivery`): raw samples and results wait for
//! a slow consumer up to a grace period (a short stall beats a lost sample; a subscriber
//! that stays full is then struck and dropped for at once, so it costs one grace, not one
//! a batch), events are dropped for that subscriber at once; either way only that
//! subscriber misses anything. Nothing is lost unseen: the publisher
//! counts every delivery it could not make (connected subscribers minus recipients, per
//! batch), and the subscriber counts the batches it missed from the header's sequence
//! numbers.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{PortFactory, event, publish_subscribe};

use crate::payload::{BatchHeader, EventSample, OrientationSample, RawSample};

/// The service names of a site: `inclino/<site>/raw`, `.../orientation`, `.../events`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SiteServices {
    pub raw: String,
    pub orientation: String,
    pub events: String,
}

impl SiteServices {
    pub fn for_site(site: &str) -> Self {
        Self {
            raw: format!("inclino/{site}/raw"),
            orientation: format!("inclino/{site}/orientation"),
            events: format!("inclino/{site}/events"),
        }
    }
}

/// Sizes of a service; every subscriber and publisher of it must agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
    /// Batches a subscriber can hold unread before its publisher must decide.
    pub subscriber_buffer: usize,
    /// Batches a late subscriber gets on connecting.
    pub history: usize,
}

impl Limits {
    /// Raw samples: a few acquisition publishers; the pipeline, the recorder, tools.
    pub const RAW: Limits = Limits {
        max_publishers: 8,
        max_subscribers: 8,
        max_nodes: 32,
        subscriber_buffer: 64,
        history: 0,
    };
    /// Results: the pipeline's workers (up to 16), many consumers.
    pub const ORIENTATION: Limits = Limits {
        max_publishers: 16,
        max_subscribers: 16,
        max_nodes: 32,
        subscriber_buffer: 64,
        history: 0,
    };
    /// Events: rare, small; a late subscriber sees the recent ones.
    pub const EVENTS: Limits = Limits {
        max_publishers: 24,
        max_subscribers: 16,
        max_nodes: 32,
        subscriber_buffer: 1024,
        history: 64,
    };
}

/// Why a node, service or port could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("`{name}` is not a valid iceoryx2 name: {reason}")]
    Name { name: String, reason: String },
    #[error("cannot create the iceoryx2 node: {0}")]
    Node(String),
    #[error("cannot open service `{service}`: {reason}")]
    Service { service: String, reason: String },
    #[error("cannot create a {port} on `{service}`: {reason}")]
    Port {
        service: String,
        port: &'static str,
        reason: String,
    },
}

/// Why a batch could not be published.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    #[error("`{service}`: cannot loan {samples} samples: {reason}")]
    Loan {
        service: String,
        samples: usize,
        reason: String,
    },
    #[error("`{service}`: cannot send: {reason}")]
    Send { service: String, reason: String },
}

/// Why receiving failed.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    #[error("`{service}`: cannot receive: {reason}")]
    Receive { service: String, reason: String },
}

fn service_name(name: &str) -> Result<ServiceName, OpenError> {
    ServiceName::new(name).map_err(|e| OpenError::Name {
        name: name.to_string(),
        reason: format!("{e:?}"),
    })
}

/// Removes what processes that died left behind (their nodes, ports and segments);
/// returns how many dead nodes were cleaned up.
pub fn cleanup_dead_nodes(config: &Config) -> usize {
    let mut cleaned = 0;
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state
            && view.try_remove_stale_resources().is_ok()
        {
            cleaned += 1;
        }
        CallbackProgression::Continue
    });
    cleaned
}

/// How long a publisher process stays up after its last batch: iceoryx2 discards the
/// samples of a publisher that left before its subscribers took them. A workaround with a
/// margin, not a guarantee (a subscriber stalled longer still loses the end).
pub const PUBLISHER_LINGER: std::time::Duration = std::time::Duration::from_secs(1);

/// Stays up `PUBLISHER_LINGER` (or until a termination signal) so the last batches arrive.
pub fn linger(node: &Node<ipc::Service>) {
    let _ = node.wait(PUBLISHER_LINGER);
}

/// The names of nodes whose process died and whose resources are still there.
pub fn dead_node_names(config: &Config) -> Vec<String> {
    use iceoryx2::node::NodeView;
    let mut names = Vec::new();
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state
            && let Some(d) = view.details()
        {
            names.push(d.name().to_string());
        }
        CallbackProgression::Continue
    });
    names
}

/// A node for this process, after cleaning up dead nodes. iceoryx2's defaults are used
/// explicitly (no config-file lookup in the working directory).
pub fn node(name: &str) -> Result<(Node<ipc::Service>, usize), OpenError> {
    let config = Config::default();
    let cleaned = cleanup_dead_nodes(&config);
    let node_name = NodeName::new(name).map_err(|e| OpenError::Name {
        name: name.to_string(),
        reason: format!("{e:?}"),
    })?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| OpenError::Node(explain_node_error(&config, &format!("{e:?}"))))?;
    // iceoryx2 installs its SIGINT/SIGTERM handler at the first termination check, not
    // when the node is made: until then a SIGTERM kills the process at once (a pipeline
    // busy catching up from its archive died so, unsummarised). Check once now.
    let _ = node.wait(std::time::Duration::ZERO);
    for warning in crate::access::harden_shared_memory(&config) {
        eprintln!("inclino: warning: {warning}");
    }
    Ok((node, cleaned))
}

/// iceoryx2's own word ("InternalError"), with the usual cause when it is one: the
/// shared-memory folder belongs to another user (everything in it is owner-only).
fn explain_node_error(config: &Config, reason: &str) -> String {
    let root = std::path::PathBuf::from(config.global.root_path().to_string());
    match crate::access::foreign_owner(&root) {
        Some(owner) => format!(
            "{reason}: {} belongs to user id {owner}, and inclino's shared memory is owner-only: \
             run as the user that runs the site",
            root.display()
        ),
        None => reason.to_string(),
    }
}

/// A publish-subscribe service of slices of `T` and its wake-up event service.
pub struct Topic<T: Debug + ZeroCopySend + 'static> {
    pub name: String,
    pub limits: Limits,
    pubsub: Arc<publish_subscribe::PortFactory<ipc::Service, [T], BatchHeader>>,
    event: event::PortFactory<ipc::Service>,
}

use core::fmt::Debug;

impl<T: Debug + ZeroCopySend + Copy + 'static> Topic<T> {
    /// Opens the service, or creates it with `limits`.
    pub fn open(node: &Node<ipc::Service>, name: &str, limits: Limits) -> Result<Self, OpenError> {
        let sn = service_name(name)?;
        let err = |reason: String| OpenError::Service {
            service: name.to_string(),
            reason,
        };
        let pubsub = node
            .service_builder(&sn)
            .publish_subscribe::<[T]>()
            .user_header::<BatchHeader>()
            .enable_safe_overflow(false)
            .max_publishers(limits.max_publishers)
            .max_subscribers(limits.max_subscribers)
            .max_nodes(limits.max_nodes)
            .subscriber_max_buffer_size(limits.subscriber_buffer)
            .history_size(limits.history)
            .subscriber_max_borrowed_samples(4)
            .open_or_create()
            .map_err(|e| err(format!("{e:?}")))?;
        let event = node
            .service_builder(&sn)
            .event()
            .max_notifiers(limits.max_publishers + 4)
            .max_listeners(limits.max_subscribers + 4)
            .max_nodes(limits.max_nodes)
            .open_or_create()
            .map_err(|e| err(format!("event service: {e:?}")))?;
        Ok(Self {
            name: name.to_string(),
            limits,
            pubsub: Arc::new(pubsub),
            event,
        })
    }

    /// Subscribers connected now.
    pub fn subscribers(&self) -> usize {
        self.pubsub.dynamic_config().number_of_subscribers()
    }

    /// Waits until at least `n` subscribers are connected; `false` when `keep_waiting`
    /// says stop or a termination signal arrives first.
    pub fn wait_for_subscribers(
        &self,
        node: &Node<ipc::Service>,
        n: usize,
        mut keep_waiting: impl FnMut() -> bool,
    ) -> bool {
        while self.subscribers() < n {
            if !keep_waiting() || node.wait(std::time::Duration::from_millis(10)).is_err() {
                return false;
            }
        }
        true
    }

    /// A publisher that sends batches of up to `max_batch` samples (it grows if needed).
    pub fn publisher(
        &self,
        source_id: u64,
        max_batch: usize,
        delivery: Delivery,
    ) -> Result<BatchPublisher<T>, OpenError> {
        let err = |port: &'static str, reason: String| OpenError::Port {
            service: self.name.clone(),
            port,
            reason,
        };
        // What the backpressure handler discarded: the rest of a send's missed deliveries
        // went to subscribers not yet attached (see `BatchPublisher::publish_with`).
        let discards = Arc::new(AtomicU64::new(0));
        let builder = self
            .pubsub
            .publisher_builder()
            .initial_max_slice_len(max_batch.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo);
        let builder = match delivery {
            Delivery::DropForSlowSubscriber => {
                builder.backpressure_strategy(BackpressureStrategy::DiscardData)
            }
            Delivery::WaitForSlowSubscriber(grace) => {
                // A subscriber that let a grace run out is struck: while its buffer stays
                // full (a process that died or hangs), each further batch is dropped for it
                // at once instead of after another grace, so it cannot slow the publisher
                // to one batch a grace. Once it takes batches again its buffer has room,
                // no full buffer is reported, the strike ages out and it gets a grace again.
                let strikes: std::sync::Mutex<HashMap<u128, std::time::Instant>> =
                    std::sync::Mutex::new(HashMap::new());
                let discards = discards.clone();
                builder
                    .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                    .set_backpressure_handler(move |info: &BackpressureInfo| {
                        let mut strikes = strikes.lock().unwrap_or_else(|e| e.into_inner());
                        let now = std::time::Instant::now();
                        let struck = strikes
                            .get(&info.receiver_port_id)
                            .is_some_and(|t| now.duration_since(*t) < 2 * grace);
                        if struck || info.elapsed_time >= grace {
                            strikes.insert(info.receiver_port_id, now);
                            discards.fetch_add(1, Ordering::Relaxed);
                            BackpressureAction::DiscardData
                        } else {
                            BackpressureAction::Retry
                        }
                    })
            }
        };
        let publisher = builder
            .create()
            .map_err(|e| err("publisher", format!("{e:?}")))?;
        let notifier = self
            .event
            .notifier_builder()
            .create()
            .map_err(|e| err("notifier", format!("{e:?}")))?;
        Ok(BatchPublisher {
            service: self.name.clone(),
            publisher,
            notifier,
            source_id,
            batch_seq: 0,
            factory: self.pubsub.clone(),
            drops: DropCounter::default(),
            attach_grace: match delivery {
                Delivery::DropForSlowSubscriber => None,
                Delivery::WaitForSlowSubscriber(grace) => Some(grace),
            },
            discards,
            unattached_struck_at: None,
        })
    }

    /// Wake-ups: a listener that fires when a publisher sent a batch (attach it to a
    /// `WaitSet`, then call `drain` and receive).
    pub fn wakeups(&self) -> Result<Wakeups, OpenError> {
        let listener = self
            .event
            .listener_builder()
            .create()
            .map_err(|e| OpenError::Port {
                service: self.name.clone(),
                port: "listener",
                reason: format!("{e:?}"),
            })?;
        Ok(Wakeups(listener))
    }

    /// A subscriber that holds up to `buffer` unread batches (at most the service's limit).
    pub fn subscriber(&self, buffer: usize) -> Result<BatchSubscriber<T>, OpenError> {
        let err = |port: &'static str, reason: String| OpenError::Port {
            service: self.name.clone(),
            port,
            reason,
        };
        let subscriber = self
            .pubsub
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, self.limits.subscriber_buffer))
            .create()
            .map_err(|e| err("subscriber", format!("{e:?}")))?;
        Ok(BatchSubscriber {
            service: self.name.clone(),
            subscriber,
            next_batch: HashMap::new(),
            batches_missed: 0,
            batches_repeated: 0,
            batches: 0,
            samples: 0,
        })
    }
}

/// What a publisher does when a subscriber's buffer is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Drop the batch for that subscriber at once (counted).
    DropForSlowSubscriber,
    /// Wait up to this long for it to make room, then drop for it (counted).
    WaitForSlowSubscriber(std::time::Duration),
}

/// Deliveries a publisher could not make because a subscriber's buffer was full.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct DropCounter {
    /// Batches not delivered, summed over subscribers.
    pub batches: u64,
    /// Samples in them.
    pub samples: u64,
}

/// A loaned slice of `T`, not yet written.
type Loan<T> = iceoryx2::sample_mut_uninit::SampleMutUninit<
    ipc::Service,
    [core::mem::MaybeUninit<T>],
    BatchHeader,
>;
/// A loaned slice of `T`, written, to send.
type Written<T> = iceoryx2::sample_mut::SampleMut<ipc::Service, [T], BatchHeader>;

/// Publishes batches (slices) of `T` with a header, then wakes the subscribers.
pub struct BatchPublisher<T: Debug + ZeroCopySend + 'static> {
    service: String,
    publisher: Publisher<ipc::Service, [T], BatchHeader>,
    notifier: Notifier<ipc::Service>,
    source_id: u64,
    batch_seq: u64,
    factory: Arc<publish_subscribe::PortFactory<ipc::Service, [T], BatchHeader>>,
    drops: DropCounter,
    /// `WaitForSlowSubscriber`'s grace: how long a batch is sent again for a subscriber
    /// not yet attached; `None`: dropped for it at once.
    attach_grace: Option<std::time::Duration>,
    /// Deliveries the backpressure handler discarded, all time.
    discards: Arc<AtomicU64>,
    /// When a subscriber last stayed unattached for a whole grace (it never receives):
    /// for twice the grace after, it is dropped for at once, as the handler's strikes do.
    unattached_struck_at: Option<std::time::Instant>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> BatchPublisher<T> {
    /// Sends one batch of `n` samples made by `fill(i)`; returns the batch sequence number.
    ///
    /// iceoryx2 attaches a subscriber's end of a connection only when that subscriber next
    /// receives; a publisher made after its subscribers (a replay started while the
    /// pipeline waits) finds the buffer of one that has not woken yet full with "no
    /// connected receiver" and the batch is discarded for it at once, whatever the
    /// backpressure strategy. With `WaitForSlowSubscriber` the same batch (same
    /// `batch_seq`) is then sent again until every subscriber took it or the grace ran
    /// out; those that had it already see its `batch_seq` again and `BatchSubscriber`
    /// skips it. So `fill` may be called more than once for the same `i`.
    pub fn publish_with(
        &mut self,
        n: usize,
        mut fill: impl FnMut(usize) -> T,
    ) -> Result<u64, PublishError> {
        self.publish_written(n, |sample| sample.write_from_fn(&mut fill))
    }

    /// Sends a batch copied from a slice (one copy, no work a sample).
    pub fn publish(&mut self, samples: &[T]) -> Result<u64, PublishError> {
        self.publish_written(samples.len(), |sample| sample.write_from_slice(samples))
    }

    /// `publish_with` with the loaned slice written by `write` (maybe more than once).
    fn publish_written(
        &mut self,
        n: usize,
        mut write: impl FnMut(Loan<T>) -> Written<T>,
    ) -> Result<u64, PublishError> {
        let mut first_try: Option<std::time::Instant> = None;
        let mut pause = std::time::Duration::from_micros(200);
        loop {
            let discards = self.discards.load(Ordering::Relaxed);
            let subscribers = self.factory.dynamic_config().number_of_subscribers();
            let recipients = self.send_once(n, &mut write)?;
            // A subscriber that connected or left during the send can skew one batch's
            // count by one; a full buffer is what this counts.
            let missed = subscribers.saturating_sub(recipients) as u64;
            let discarded = self.discards.load(Ordering::Relaxed) - discards;
            let unattached = missed.saturating_sub(discarded);
            if unattached > 0
                && let Some(grace) = self.attach_grace
            {
                let now = std::time::Instant::now();
                let struck = self
                    .unattached_struck_at
                    .is_some_and(|t| now.duration_since(t) < 2 * grace);
                let started = *first_try.get_or_insert(now);
                if !struck && now.duration_since(started) < grace {
                    // Its wake-up is pending (the notifications of the batches in its
                    // buffer): give it the core. Each try puts a repeat in the buffers of
                    // the others, so the tries thin out (at most one per 5 ms).
                    std::thread::sleep(pause);
                    pause = (pause * 2).min(std::time::Duration::from_millis(5));
                    continue;
                }
                if !struck {
                    self.unattached_struck_at = Some(now);
                }
            } else if unattached == 0 {
                self.unattached_struck_at = None;
            }
            self.drops.batches += missed;
            self.drops.samples += missed * n as u64;
            break;
        }
        let seq = self.batch_seq;
        self.batch_seq += 1;
        // A subscriber that misses a wake-up still finds the batch on its next one.
        let _ = self.notifier.notify();
        Ok(seq)
    }

    /// One send of batch `self.batch_seq`; returns its recipients.
    fn send_once(
        &mut self,
        n: usize,
        write: &mut impl FnMut(Loan<T>) -> Written<T>,
    ) -> Result<usize, PublishError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(n)
            .map_err(|e| PublishError::Loan {
                service: self.service.clone(),
                samples: n,
                reason: format!("{e:?}"),
            })?;
        let seq = self.batch_seq;
        *sample.user_header_mut() = BatchHeader {
            batch_seq: seq,
            source_id: self.source_id,
            sample_count: n as u32,
            reserved: 0,
        };
        write(sample).send().map_err(|e| PublishError::Send {
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })
    }

    /// Batches dropped for full subscribers so far.
    pub fn drops(&self) -> DropCounter {
        self.drops
    }

    pub fn batches_sent(&self) -> u64 {
        self.batch_seq
    }
}

/// A listener for a topic's wake-ups.
pub struct Wakeups(pub Listener<ipc::Service>);

impl Wakeups {
    /// Consumes pending wake-ups (after the waitset reported them).
    pub fn drain(&self) {
        let _ = self.0.try_wait(|_| {});
    }

    /// Waits up to `timeout` for a wake-up (for simple loops without a WaitSet).
    pub fn wait(&self, timeout: std::time::Duration) {
        let _ = self.0.timed_wait(|_| {}, timeout);
    }
}

/// Receives batches, counting any it missed (from each publisher's batch sequence).
pub struct BatchSubscriber<T: Debug + ZeroCopySend + 'static> {
    service: String,
    subscriber: Subscriber<ipc::Service, [T], BatchHeader>,
    next_batch: HashMap<u64, u64>,
    /// Batches of known publishers that never arrived here.
    pub batches_missed: u64,
    /// Batches that arrived again (a publisher's resend for another subscriber), skipped.
    pub batches_repeated: u64,
    pub batches: u64,
    pub samples: u64,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> BatchSubscriber<T> {
    /// Hands every pending batch to `f(header, samples)`; returns how many batches.
    pub fn receive_all(
        &mut self,
        mut f: impl FnMut(&BatchHeader, &[T]),
    ) -> Result<usize, ReceiveError> {
        let mut n = 0;
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| ReceiveError::Receive {
                    service: self.service.clone(),
                    reason: format!("{e:?}"),
                })?;
            let Some(sample) = sample else { break };
            let header = *sample.user_header();
            let expected = self
                .next_batch
                .entry(header.source_id)
                .or_insert(header.batch_seq);
            if header.batch_seq < *expected {
                // Sent again for a subscriber that was not attached yet
                // (`BatchPublisher::publish_with`): this one has it already.
                self.batches_repeated += 1;
                continue;
            }
            if header.batch_seq > *expected {
                self.batches_missed += header.batch_seq - *expected;
            }
            *expected = header.batch_seq + 1;
            self.batches += 1;
            self.samples += sample.payload().len() as u64;
            f(&header, sample.payload());
            n += 1;
        }
        Ok(n)
    }
}

/// The raw service of a site.
pub type RawTopic = Topic<RawSample>;
/// The orientation service of a site.
pub type OrientationTopic = Topic<OrientationSample>;
/// The events service of a site.
pub type EventTopic = Topic<EventSample>;

#[cfg(test)]
mod tests {
    use super::*;

    fn unique(tag: &str) -> String {
        format!(
            "inclino-test/{tag}/{}/{}",
            std::process::id(),
            fastrand_suffix()
        )
    }

    fn fastrand_suffix() -> u64 {
        use std::time::{SystemTime, UNIX_EPOCH};
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0)
    }

    fn raw(seq: u64) -> RawSample {
        RawSample {
            t_s: seq as f64 * 0.1,
            seq,
            channel: 3,
            flags: 0,
            accel_raw: [0.0, 0.0, 1.0],
            mag_raw: [0.2, 0.0, 0.5],
            gyro_raw: [0.0; 3],
            temp_c: 20.0,
        }
    }

    #[test]
    fn batches_arrive_whole_and_in_order() {
        let (node, _) = node("inclino-test-node").unwrap();
        let topic = RawTopic::open(&node, &unique("order"), Limits::RAW).unwrap();
        let mut sub = topic.subscriber(16).unwrap();
        let mut publisher = topic
            .publisher(7, 8, Delivery::DropForSlowSubscriber)
            .unwrap();
        for b in 0..5u64 {
            let samples: Vec<RawSample> = (0..(b + 1) * 3).map(|i| raw(b * 100 + i)).collect();
            assert_eq!(publisher.publish(&samples).unwrap(), b);
        }
        let mut got = Vec::new();
        sub.receive_all(|h, s| {
            assert_eq!(h.source_id, 7);
            assert_eq!(h.sample_count as usize, s.len());
            got.push((h.batch_seq, s.to_vec()));
        })
        .unwrap();
        assert_eq!(got.len(), 5);
        for (b, (seq, samples)) in got.iter().enumerate() {
            assert_eq!(*seq, b as u64);
            assert_eq!(samples.len(), (b + 1) * 3);
            assert_eq!(samples[0], raw(b as u64 * 100));
        }
        assert_eq!(sub.batches_missed, 0);
    }

    #[test]
    fn a_subscriber_that_pauses_shorter_than_the_grace_loses_nothing() {
        // What `inclino bench` hit once in fourteen runs ("4096 samples missing"): the
        // results subscriber descheduled while its buffer filled. Dropping at once loses
        // the batches; waiting up to a grace delivers them all.
        let (node, _) = node("inclino-test-node").unwrap();
        for (delivery, expect_lost) in [
            (Delivery::DropForSlowSubscriber, true),
            (
                Delivery::WaitForSlowSubscriber(std::time::Duration::from_secs(5)),
                false,
            ),
        ] {
            let name = unique("pause");
            let topic = RawTopic::open(&node, &name, Limits::RAW).unwrap();
            let mut publisher = topic.publisher(3, 4, delivery).unwrap();
            // Ports stay on the thread that made them: the reader opens its own.
            let (ready_tx, ready_rx) = std::sync::mpsc::channel();
            let (paused_tx, paused_rx) = std::sync::mpsc::channel();
            let reader = std::thread::spawn(move || {
                let (reader_node, _) = super::node("inclino-test-reader").unwrap();
                let topic = RawTopic::open(&reader_node, &name, Limits::RAW).unwrap();
                let mut sub = topic.subscriber(2).unwrap();
                ready_tx.send(()).unwrap();
                // The pause: nothing taken for 50 ms while 10 batches are published.
                std::thread::sleep(std::time::Duration::from_millis(50));
                let mut seen = Vec::new();
                let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
                while !seen.contains(&10) && std::time::Instant::now() < until {
                    sub.receive_all(|h, _| seen.push(h.batch_seq)).unwrap();
                    if seen.len() >= 2 {
                        let _ = paused_tx.send(());
                    }
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
                (seen, sub.batches_missed)
            });
            ready_rx.recv().unwrap();
            for b in 0..10u64 {
                publisher.publish(&[raw(b)]).unwrap();
            }
            // The last batch once the reader is reading again: it marks the end.
            paused_rx.recv().unwrap();
            publisher.publish(&[raw(10)]).unwrap();
            let (seen, missed) = reader.join().unwrap();
            if expect_lost {
                assert_eq!(seen, vec![0, 1, 10], "{delivery:?}");
                assert_eq!(missed, 8, "{delivery:?}");
                assert_eq!(publisher.drops().batches, 8, "{delivery:?}");
            } else {
                assert_eq!(seen, (0..=10).collect::<Vec<_>>(), "{delivery:?}");
                assert_eq!(missed, 0);
                assert_eq!(publisher.drops(), DropCounter::default());
            }
        }
    }

    /// The bench's "4096 samples missing" (issue 16): the pipeline subscribes first, then
    /// `inclino replay` makes its publisher. iceoryx2 attaches the subscriber's end of that
    /// connection only at the subscriber's next receive; until then a full buffer is
    /// "no connected receiver" and the batch is discarded at once, whatever the
    /// backpressure strategy. A replay at full speed fills the 64 batches before a pipeline
    /// descheduled for ~30 ms wakes, and lost the next batch (4096 samples). Here the
    /// buffer is 2 and the subscriber first receives 100 ms after the third batch is due:
    /// it must still get all three, and nothing is counted dropped. A subscriber attached
    /// from the start gets the third batch once, its resends skipped.
    #[test]
    fn a_publisher_that_comes_after_its_subscriber_waits_for_it_to_attach() {
        let name = unique("late-publisher");
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let reader_name = name.clone();
        let reader = std::thread::spawn(move || {
            let (reader_node, _) = super::node("inclino-test-reader").unwrap();
            let topic = RawTopic::open(&reader_node, &reader_name, Limits::RAW).unwrap();
            let mut sub = topic.subscriber(2).unwrap();
            ready_tx.send(()).unwrap();
            go_rx.recv().unwrap();
            // The pipeline slow to wake: the publisher is at its third batch by now.
            std::thread::sleep(std::time::Duration::from_millis(100));
            let mut seen = Vec::new();
            loop {
                sub.receive_all(|h, _| seen.push(h.batch_seq)).unwrap();
                if seen.contains(&2) {
                    break;
                }
                if done_rx.try_recv().is_ok() {
                    sub.receive_all(|h, _| seen.push(h.batch_seq)).unwrap();
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            (seen, sub.batches_missed)
        });
        ready_rx.recv().unwrap();
        // The publisher made after the subscriber, as the replay's after the pipeline's.
        let (node, _) = node("inclino-test-node").unwrap();
        let topic = RawTopic::open(&node, &name, Limits::RAW).unwrap();
        let mut publisher = topic
            .publisher(
                5,
                4,
                Delivery::WaitForSlowSubscriber(std::time::Duration::from_secs(30)),
            )
            .unwrap();
        // A subscriber made after the publisher (attached at once) that keeps reading.
        let (attached_tx, attached_rx) = std::sync::mpsc::channel();
        let (stop_tx, stop_rx) = std::sync::mpsc::channel::<()>();
        let attached_name = name.clone();
        let attached = std::thread::spawn(move || {
            let (node, _) = super::node("inclino-test-attached").unwrap();
            let topic = RawTopic::open(&node, &attached_name, Limits::RAW).unwrap();
            let mut sub = topic.subscriber(16).unwrap();
            attached_tx.send(()).unwrap();
            let mut seen = Vec::new();
            loop {
                let stop = stop_rx.try_recv().is_ok();
                sub.receive_all(|h, s| seen.push((h.batch_seq, s[0].seq)))
                    .unwrap();
                if stop {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            (seen, sub.batches_repeated, sub.batches_missed)
        });
        attached_rx.recv().unwrap();
        publisher.publish(&[raw(0)]).unwrap();
        publisher.publish(&[raw(1)]).unwrap();
        go_tx.send(()).unwrap();
        publisher.publish(&[raw(2)]).unwrap();
        done_tx.send(()).unwrap();
        let (seen, missed) = reader.join().unwrap();
        assert_eq!(seen, vec![0, 1, 2]);
        assert_eq!(missed, 0);
        assert_eq!(publisher.drops(), DropCounter::default());
        stop_tx.send(()).unwrap();
        let (attached_seen, repeated, attached_missed) = attached.join().unwrap();
        assert_eq!(attached_seen, vec![(0, 0), (1, 1), (2, 2)]);
        assert!(repeated >= 1, "{repeated}");
        assert_eq!(attached_missed, 0);
    }

    #[test]
    fn a_subscriber_that_never_reads_costs_one_grace_then_is_dropped_for() {
        let (node, _) = node("inclino-test-node").unwrap();
        let name = unique("hung");
        let topic = RawTopic::open(&node, &name, Limits::RAW).unwrap();
        let (hung_node, _) = super::node("inclino-test-hung").unwrap();
        let hung_topic = RawTopic::open(&hung_node, &name, Limits::RAW).unwrap();
        let mut hung = hung_topic.subscriber(2).unwrap();
        let grace = std::time::Duration::from_millis(100);
        let mut publisher = topic
            .publisher(4, 4, Delivery::WaitForSlowSubscriber(grace))
            .unwrap();
        // It takes the first batch (so it is connected), then hangs.
        publisher.publish(&[raw(0)]).unwrap();
        hung.receive_all(|_, _| {}).unwrap();
        let start = std::time::Instant::now();
        for b in 1..51u64 {
            publisher.publish(&[raw(b)]).unwrap();
        }
        let took = start.elapsed();
        // Two fit its buffer; the third waits out the grace; the rest are dropped at once
        // while it stays struck (not a grace each: 48 graces would be 4.8 s).
        assert!(took >= grace, "{took:?}");
        assert!(took < 20 * grace, "{took:?}");
        assert_eq!(
            publisher.drops(),
            DropCounter {
                batches: 48,
                samples: 48
            }
        );
    }

    #[test]
    fn a_slow_subscriber_loses_only_its_own_batches_and_it_is_counted() {
        let (node, _) = node("inclino-test-node").unwrap();
        let limits = Limits {
            subscriber_buffer: 16,
            ..Limits::RAW
        };
        let topic = RawTopic::open(&node, &unique("slow"), limits).unwrap();
        let mut fast = topic.subscriber(16).unwrap();
        let mut slow = topic.subscriber(2).unwrap();
        let mut publisher = topic
            .publisher(1, 4, Delivery::DropForSlowSubscriber)
            .unwrap();
        let mut fast_seen = Vec::new();
        for b in 0..10u64 {
            publisher.publish(&[raw(b)]).unwrap();
            // The fast one keeps up.
            fast.receive_all(|h, _| fast_seen.push(h.batch_seq))
                .unwrap();
        }
        assert_eq!(fast_seen, (0..10).collect::<Vec<_>>());
        // The slow one kept its first two; the publisher dropped the other eight for it.
        let mut slow_seen = Vec::new();
        slow.receive_all(|h, _| slow_seen.push(h.batch_seq))
            .unwrap();
        assert_eq!(slow_seen, vec![0, 1]);
        assert_eq!(
            publisher.drops(),
            DropCounter {
                batches: 8,
                samples: 8
            }
        );
        // When it catches up it sees the jump and counts what it missed.
        publisher.publish(&[raw(10)]).unwrap();
        fast.receive_all(|h, _| fast_seen.push(h.batch_seq))
            .unwrap();
        assert_eq!(fast.batches_missed, 0);
        slow.receive_all(|h, _| slow_seen.push(h.batch_seq))
            .unwrap();
        assert_eq!(*slow_seen.last().unwrap(), 10);
        assert_eq!(slow.batches_missed, 8);
    }
}
