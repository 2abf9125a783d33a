//! The Modbus poller (docs/modbus.md): polls each device on its own schedule over one
//! link (a TCP connection, or a serial bus), one request at a time, on a current-thread
//! tokio runtime inside the source's thread. Every poll slot is accounted for: answered,
//! failed (timeout, exception, CRC, connection, malformed) or not attempted (the link
//! down, the device not answering and waiting for its retry, or the slot already past).

use std::collections::BTreeMap;
use std::time::{Duration, Instant, SystemTime};

use inclino_sdk::{Event, EventKind, EventLevel, RawInput};
use tokio_modbus::client::{Context, Reader};
use tokio_modbus::slave::{Slave, SlaveContext};

use super::config::{Link, ModbusConfig, Table};
use super::plan::DevicePlan;

/// Why a poll failed (the `why` of a `poll_failed` event).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Failure {
    Timeout = 1,
    Exception = 2,
    Crc = 3,
    Connection = 4,
    Malformed = 5,
}

/// What one device's polls came to.
#[derive(Debug, Clone, Default)]
pub(crate) struct DeviceStats {
    pub polls: u64,
    pub answered: u64,
    pub timeouts: u64,
    pub exceptions: u64,
    /// Per exception code, how many.
    pub exception_codes: BTreeMap<u8, u64>,
    pub crc: u64,
    pub connection: u64,
    pub malformed: u64,
    /// Not attempted: the link was down and waiting to be reopened.
    pub skipped_link_down: u64,
    /// Not attempted: the device had stopped answering and was waiting for its retry.
    pub skipped_not_answering: u64,
    /// Not attempted: the slot had passed before the bus was free (the bus is overloaded).
    pub skipped_late: u64,
}

impl DeviceStats {
    pub(crate) fn failed(&self) -> u64 {
        self.timeouts + self.exceptions + self.crc + self.connection + self.malformed
    }
    pub(crate) fn skipped(&self) -> u64 {
        self.skipped_link_down + self.skipped_not_answering + self.skipped_late
    }
}

/// A fault episode: from a device's first failed poll to its next answered one.
#[derive(Debug, Clone, Copy)]
struct Episode {
    start_t_s: f64,
    polls: u64,
    /// Whether it last failed by timeout (then it is tried only every `retry_s`).
    silent: bool,
}

struct Device {
    plan: DevicePlan,
    period: Duration,
    next_due: Instant,
    seq: u64,
    last_t_s: f64,
    episode: Option<Episode>,
    next_attempt: Instant,
    stats: DeviceStats,
}

impl Device {
    /// A fault episode begins at `t_s`: its event (`poll_failed`: the unit, why, the
    /// exception code, the failed polls so far).
    fn begin_episode(
        &mut self,
        t_s: f64,
        silent: bool,
        (channel, seq): (u32, u64),
        why: Failure,
        code: Option<u8>,
    ) -> Event {
        self.episode = Some(Episode {
            start_t_s: t_s,
            polls: 1,
            silent,
        });
        Event::new(
            EventKind::PollFailed,
            EventLevel::Warning,
            channel,
            seq,
            t_s,
        )
        .with_values(&[
            f64::from(self.plan.unit),
            why as u32 as f64,
            code.map_or(f64::NAN, f64::from),
            self.stats.failed() as f64,
        ])
    }
}

/// The link's connection and its reopening.
struct Connection {
    ctx: Option<Context>,
    /// RTU: the bytes received since the last request.
    seen: Option<super::serial::Seen>,
    next_try: Instant,
    backoff_s: f64,
    opened: u64,
    lost: u64,
    failed_opens: u64,
}

const FIRST_BACKOFF_S: f64 = 0.1;

enum Outcome {
    Answered(RawInput),
    Failed(Failure, Option<u8>),
    LinkDown,
    NotAnswering,
}

/// Polls a source's devices.
pub(crate) struct Poller {
    config: ModbusConfig,
    rt: tokio::runtime::Runtime,
    conn: Connection,
    devices: Vec<Device>,
    events: Vec<Event>,
    /// When the current poll's first request went out.
    sent_at: Option<Instant>,
    started: bool,
}

fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl Poller {
    pub(crate) fn new(config: ModbusConfig) -> std::io::Result<Self> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()?;
        let start = Instant::now();
        let devices = config
            .devices
            .iter()
            .map(|p| Device {
                period: Duration::from_secs_f64(1.0 / p.poll_hz),
                plan: p.clone(),
                next_due: start,
                seq: 0,
                last_t_s: f64::NEG_INFINITY,
                episode: None,
                next_attempt: start,
                stats: DeviceStats::default(),
            })
            .collect();
        Ok(Self {
            config,
            rt,
            conn: Connection {
                ctx: None,
                seen: None,
                next_try: start,
                backoff_s: FIRST_BACKOFF_S,
                opened: 0,
                lost: 0,
                failed_opens: 0,
            },
            devices,
            events: Vec::new(),
            sent_at: None,
            started: false,
        })
    }

    /// Waits (at most `max_wait`) for the next poll due, then polls every device due;
    /// answered polls are appended to `out`.
    pub(crate) fn poll_due(&mut self, out: &mut Vec<RawInput>, max_wait: Duration) {
        if !self.started {
            // The schedule starts with the first poll (the publisher may have waited for
            // its subscribers since the poller was made).
            self.started = true;
            let now = Instant::now();
            for d in &mut self.devices {
                d.next_due = now;
                d.next_attempt = now;
            }
            self.conn.next_try = now;
        }
        let Some(earliest) = self.devices.iter().map(|d| d.next_due).min() else {
            return;
        };
        let now = Instant::now();
        if earliest > now {
            std::thread::sleep((earliest - now).min(max_wait));
        }
        let now = Instant::now();
        let mut order: Vec<usize> = (0..self.devices.len())
            .filter(|&i| self.devices[i].next_due <= now)
            .collect();
        order.sort_by_key(|&i| self.devices[i].next_due);
        for i in order {
            self.poll_slot(i, out);
        }
    }

    fn poll_slot(&mut self, i: usize, out: &mut Vec<RawInput>) {
        let now = Instant::now();
        let d = &mut self.devices[i];
        // Slots that passed entirely while the bus was busy: counted, and their seqs
        // skipped so the pipeline sees the gap.
        let behind = (now.duration_since(d.next_due).as_secs_f64() * d.plan.poll_hz).floor() as u64;
        if behind > 0 {
            d.stats.polls += behind;
            d.stats.skipped_late += behind;
            d.seq += behind;
        }
        let seq = d.seq;
        d.seq += 1;
        d.stats.polls += 1;
        self.sent_at = None;
        let outcome = if d.episode.is_some_and(|e| e.silent) && now < d.next_attempt {
            Outcome::NotAnswering
        } else {
            self.attempt(i, seq)
        };
        // The next poll is one period after this one's first request went out (not after
        // a connection it had to open first), so the steps between samples are the
        // period plus the jitter of the answers, never a connection's time shorter: the
        // pipeline takes the shortest step as the nominal one.
        let d = &mut self.devices[i];
        d.next_due = self.sent_at.unwrap_or(now) + d.period;
        self.account(i, seq, outcome, out);
    }

    /// One poll of device `i`: opens the link if it is due to be, then sends its requests.
    fn attempt(&mut self, i: usize, seq: u64) -> Outcome {
        let timeout = Duration::from_secs_f64(self.config.timeout_s);
        if self.conn.ctx.is_none() {
            if Instant::now() < self.conn.next_try {
                return Outcome::LinkDown;
            }
            match self.rt.block_on(open(&self.config.link, timeout)) {
                Ok((ctx, seen)) => {
                    self.conn.ctx = Some(ctx);
                    self.conn.seen = seen;
                    self.conn.opened += 1;
                    self.conn.backoff_s = FIRST_BACKOFF_S;
                }
                Err(_) => {
                    self.conn.failed_opens += 1;
                    self.link_lost(false);
                    return Outcome::Failed(Failure::Connection, None);
                }
            }
        }
        let ctx = self.conn.ctx.as_mut().expect("opened above");
        let (rt, plan) = (&self.rt, &self.devices[i].plan);
        let mut sample = RawInput {
            slot: plan.slot,
            channel: plan.channel,
            seq,
            t_s: f64::NAN,
            temp_c: f64::NAN,
            accel: [f64::NAN; 3],
            mag: [f64::NAN; 3],
            gyro: [f64::NAN; 3],
            flags: 0,
        };
        ctx.set_slave(Slave(plan.unit));
        self.sent_at = Some(Instant::now());
        let mut failed = None;
        for r in &plan.requests {
            let read = async {
                match r.table {
                    Table::Holding => ctx.read_holding_registers(r.address, r.count).await,
                    Table::Input => ctx.read_input_registers(r.address, r.count).await,
                }
            };
            failed = match rt.block_on(async { tokio::time::timeout(timeout, read).await }) {
                Ok(Ok(Ok(words))) if words.len() == usize::from(r.count) => {
                    for f in &r.fields {
                        f.column.set(&mut sample, f.value(&words));
                    }
                    continue;
                }
                Ok(Ok(Ok(_))) => Some((Failure::Malformed, None)),
                Ok(Ok(Err(code))) => Some((Failure::Exception, Some(u8::from(code)))),
                Ok(Err(tokio_modbus::Error::Transport(_))) => Some((Failure::Connection, None)),
                Ok(Err(tokio_modbus::Error::Protocol(_))) => Some((Failure::Malformed, None)),
                Err(_elapsed) => Some((Failure::Timeout, None)),
            };
            break;
        }
        match failed {
            None => {
                sample.t_s = now_s();
                plan.finish(&mut sample);
                Outcome::Answered(sample)
            }
            Some((Failure::Timeout, _))
                if self.conn.seen.as_ref().is_some_and(|s| {
                    let seen = s.lock().unwrap_or_else(|e| e.into_inner());
                    super::serial::corrupted_answer(&seen, self.devices[i].plan.unit)
                }) =>
            {
                // An answer came, but its CRC was wrong.
                Outcome::Failed(Failure::Crc, None)
            }
            Some((why, code)) => {
                // After a broken or unreadable answer the stream may hold the rest of it
                // (or the codec has given up): a new connection starts clean. A timeout
                // keeps it (the RTU client clears its buffer before each request; on TCP a
                // late answer is caught by its transaction id, as malformed).
                if matches!(why, Failure::Connection | Failure::Malformed) {
                    self.link_lost(true);
                }
                Outcome::Failed(why, code)
            }
        }
    }

    fn link_lost(&mut self, was_open: bool) {
        if let Some(mut ctx) = self.conn.ctx.take() {
            let _ = self.rt.block_on(async {
                let close = tokio_modbus::client::Client::disconnect(&mut ctx);
                tokio::time::timeout(Duration::from_millis(100), close).await
            });
        }
        if was_open {
            self.conn.lost += 1;
        }
        self.conn.next_try = Instant::now() + Duration::from_secs_f64(self.conn.backoff_s);
        self.conn.backoff_s = (self.conn.backoff_s * 2.0).min(self.config.reconnect_max_s);
    }

    fn account(&mut self, i: usize, seq: u64, outcome: Outcome, out: &mut Vec<RawInput>) {
        let retry = Duration::from_secs_f64(self.config.retry_s);
        let d = &mut self.devices[i];
        let (unit, channel) = (f64::from(d.plan.unit), d.plan.channel);
        match outcome {
            Outcome::Answered(mut s) => {
                d.stats.answered += 1;
                // System time at the response, kept increasing per channel (a clock
                // stepped back by NTP must not make time run backwards in the data).
                if s.t_s <= d.last_t_s {
                    s.t_s = d.last_t_s.next_up();
                }
                d.last_t_s = s.t_s;
                if let Some(e) = d.episode.take() {
                    self.events.push(
                        Event::new(
                            EventKind::PollRecovered,
                            EventLevel::Info,
                            channel,
                            seq,
                            s.t_s,
                        )
                        .with_values(&[
                            unit,
                            e.polls as f64,
                            s.t_s - e.start_t_s,
                        ]),
                    );
                }
                out.push(s);
            }
            Outcome::Failed(why, code) => {
                match why {
                    Failure::Timeout => d.stats.timeouts += 1,
                    Failure::Exception => {
                        d.stats.exceptions += 1;
                        *d.stats
                            .exception_codes
                            .entry(code.unwrap_or(0))
                            .or_default() += 1;
                    }
                    Failure::Crc => d.stats.crc += 1,
                    Failure::Connection => d.stats.connection += 1,
                    Failure::Malformed => d.stats.malformed += 1,
                }
                let t_s = now_s();
                let silent = why == Failure::Timeout;
                if silent {
                    d.next_attempt = Instant::now() + retry;
                }
                match &mut d.episode {
                    Some(e) => {
                        e.polls += 1;
                        e.silent = silent;
                    }
                    None => {
                        let event = d.begin_episode(t_s, silent, (channel, seq), why, code);
                        self.events.push(event);
                    }
                }
            }
            Outcome::NotAnswering => {
                d.stats.skipped_not_answering += 1;
                if let Some(e) = &mut d.episode {
                    e.polls += 1;
                }
            }
            Outcome::LinkDown => {
                // Not attempted, but the device is not heard from: an episode of its own
                // (said once, as a connection failure) if it was answering until now.
                d.stats.skipped_link_down += 1;
                match &mut d.episode {
                    Some(e) => e.polls += 1,
                    None => {
                        let event = d.begin_episode(
                            now_s(),
                            false,
                            (channel, seq),
                            Failure::Connection,
                            None,
                        );
                        self.events.push(event);
                    }
                }
            }
        }
    }

    /// The events raised since the last call.
    pub(crate) fn take_events(&mut self, out: &mut Vec<Event>) {
        out.append(&mut self.events);
    }

    /// The summary's lines: per device, every poll accounted for.
    pub(crate) fn report(&self) -> String {
        let link = match &self.config.link {
            Link::Tcp { address } => format!("tcp {address}"),
            Link::Rtu { device, frame } => {
                format!("rtu {} at {} baud", device.display(), frame.baud)
            }
        };
        let c = &self.conn;
        let mut s = format!(
            "  modbus {link}: opened {} time(s), lost {}, failed to open {}\n",
            c.opened, c.lost, c.failed_opens
        );
        for d in &self.devices {
            let st = &d.stats;
            let codes: Vec<String> = st
                .exception_codes
                .iter()
                .map(|(k, n)| format!("code {k}: {n}"))
                .collect();
            s.push_str(&format!(
                "  modbus unit {} (channel {}): polls {} = answered {} + failed {} (timeout {}, exception {}{}, crc {}, connection {}, malformed {}) + not attempted {} (link down {}, not answering {}, late {})\n",
                d.plan.unit,
                d.plan.channel,
                st.polls,
                st.answered,
                st.failed(),
                st.timeouts,
                st.exceptions,
                if codes.is_empty() { String::new() } else { format!(" [{}]", codes.join(", ")) },
                st.crc,
                st.connection,
                st.malformed,
                st.skipped(),
                st.skipped_link_down,
                st.skipped_not_answering,
                st.skipped_late
            ));
        }
        s
    }
}

/// Opens the link.
/// Opens the link; on a serial line, with the tap on what it receives.
pub(crate) async fn open(
    link: &Link,
    timeout: Duration,
) -> std::io::Result<(Context, Option<super::serial::Seen>)> {
    match link {
        Link::Tcp { address } => {
            let addr = tokio::net::lookup_host(address.as_str())
                .await?
                .next()
                .ok_or_else(|| std::io::Error::other(format!("{address}: no address")))?;
            let stream = tokio::time::timeout(timeout, tokio::net::TcpStream::connect(addr))
                .await
                .map_err(|_| std::io::Error::from(std::io::ErrorKind::TimedOut))??;
            let _ = stream.set_nodelay(true);
            Ok((tokio_modbus::client::tcp::attach(stream), None))
        }
        Link::Rtu { device, frame } => {
            let (port, seen) = super::serial::Tapped::new(super::serial::open(device, frame)?);
            Ok((tokio_modbus::client::rtu::attach(port), Some(seen)))
        }
    }
}
