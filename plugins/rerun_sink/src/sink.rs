//! The sink: a subscriber of a site's orientation and events services that writes a Rerun
//! recording. It is never on the pipeline's path: the pipeline publishes results with
//! drop-for-slow-subscriber delivery, so a sink that falls behind (a slow disk, a slow
//! viewer: the Rerun SDK blocks its caller when its own queue is full) loses whole
//! batches at its own subscriber and nobody else notices. The sink counts what it lost
//! (from the batches' sequence numbers and the channels' sample sequence numbers) and what
//! it folded into min/max envelopes, and writes both into the recording.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use inclino_ipc::{
    ALARM_LEVEL_NONE, EventSample, EventTopic, Limits, OrientationSample, OrientationTopic,
    SiteServices,
};
use inclino_sdk::{AlarmLevel, EventKind, FLAG_WORDS, Flag, Monitoring};
use rerun::{RecordingStream, TimeColumn};

use crate::config::{RerunConfig, TimelineKind};
use crate::decimate::{Intervals, Q, Row};
use crate::layout::{self, CHANGE, Channels, QUANTITIES};
use crate::monitor::{self, Smoother, Watch};
use crate::structure::{AXIS_LENGTHS_M, body_axes};
use crate::target::{self, Link, Target, TargetError};

/// The timeline every row is on: the samples' own `t_s`.
pub const TIMELINE: &str = "sample_time";

/// Anomaly vectors are drawn this many metres per nT.
pub const ANOMALY_M_PER_NT: f64 = 0.02;

/// What the sink is to do.
#[derive(Debug, Clone)]
pub struct SinkOptions {
    /// The site name: subscribes to `inclino/<site>/orientation` and `/events`.
    pub site: String,
    /// The site's channels and positions (more are added as they appear).
    pub channels: Channels,
    /// The site's groups, baselines and alarm rules (empty: not a monitoring site).
    pub monitoring: Monitoring,
    pub config: RerunConfig,
    pub target: Target,
    /// Stop after this many wall seconds (the standalone process).
    pub duration_s: Option<f64>,
    /// Create this file once subscribed.
    pub ready_file: Option<std::path::PathBuf>,
    /// Stop on SIGINT or SIGTERM (the standalone process). A sink thread inside `inclino
    /// run` leaves that to the pipeline, which stops it after its last results.
    pub stop_on_signal: bool,
}

/// Why the sink stopped or could not start.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    #[error(transparent)]
    Target(#[from] TargetError),
    #[error(transparent)]
    Open(#[from] inclino_ipc::OpenError),
    #[error(transparent)]
    Receive(#[from] inclino_ipc::ReceiveError),
    #[error("rerun: {0}")]
    Rerun(String),
    #[error("the rerun sink thread stopped unexpectedly")]
    Thread,
    #[error(
        "rerun: {target} did not take the recording within {waited_s} s of the stop (a viewer that accepted the connection and stopped reading); its end was not delivered"
    )]
    Stalled { target: Target, waited_s: u64 },
}

impl From<rerun::SerializationError> for SinkError {
    fn from(e: rerun::SerializationError) -> Self {
        SinkError::Rerun(e.to_string())
    }
}

impl From<rerun::RecordingStreamError> for SinkError {
    fn from(e: rerun::RecordingStreamError) -> Self {
        SinkError::Rerun(e.to_string())
    }
}

/// What the sink did; every result sample it did not write on its own is in one of these.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SinkCounters {
    /// Result samples and batches received.
    pub samples: u64,
    pub batches: u64,
    /// Result batches published but never received (the pipeline dropped them for this
    /// sink, its queue being full).
    pub batches_missed: u64,
    /// Samples missing from the channels' sequence numbers, less the pipeline's own gaps
    /// (a jump at a sample flagged `gap` is upstream of the pipeline, not the sink's).
    pub samples_missed: u64,
    /// Points written (one per channel and display interval).
    pub points: u64,
    /// Samples folded into a point with others: not written on their own, but inside the
    /// point's min/max envelope and flag bits.
    pub decimated: u64,
    /// Samples whose `t_s` is not finite: they cannot be placed on the timeline.
    pub untimed: u64,
    /// Samples that came after their row had been sent: written in a row of their own at
    /// the same interval.
    pub late: u64,
    /// Events received and written; events batches missed.
    pub events: u64,
    pub events_batches_missed: u64,
    /// Channels that were not in the site file, added as they appeared.
    pub unknown_channels: u64,
}

impl std::fmt::Display for SinkCounters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "  rerun: samples received     {} in {} batches",
            self.samples, self.batches
        )?;
        writeln!(
            f,
            "  rerun: points written       {} ({} samples decimated into min/max envelopes)",
            self.points, self.decimated
        )?;
        writeln!(
            f,
            "  rerun: missed               {} batches, {} samples; {} samples without a time",
            self.batches_missed, self.samples_missed, self.untimed
        )?;
        writeln!(
            f,
            "  rerun: events written       {} (missed {} batches)",
            self.events, self.events_batches_missed
        )
    }
}

/// The end of a sink run.
#[derive(Debug, Clone)]
pub struct SinkSummary {
    pub counters: SinkCounters,
    pub target: Target,
    /// Whether the last flush to the target completed in time (a viewer that went away
    /// may not take the end of the recording).
    pub flushed: bool,
    /// For `--connect`: the connection as it ended and the messages not delivered.
    pub delivery: Option<(Link, u64)>,
}

impl std::fmt::Display for SinkSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.counters)?;
        match &self.target {
            Target::Rrd(p) => writeln!(
                f,
                "  rerun: recording written to {} (open it with `rerun {}`)",
                p.display(),
                p.display()
            ),
            t => match &self.delivery {
                Some((Link::Connected, 0)) | None => writeln!(
                    f,
                    "  rerun: recording sent to {t}{}",
                    if self.flushed {
                        ""
                    } else {
                        " (the last data may not have arrived: flush timed out)"
                    }
                ),
                Some((link, undelivered)) => writeln!(
                    f,
                    "  rerun: NOT DELIVERED to {t}: {undelivered} messages (chunks of rows) were not sent{}",
                    match link {
                        Link::Connecting => " because the viewer never answered".to_string(),
                        Link::Disconnected(why) => format!("; the connection ended: {why}"),
                        Link::Connected => String::new(),
                    }
                ),
            },
        }
    }
}

/// Shared between the sink thread and whoever stops it.
#[derive(Debug, Default)]
pub struct SinkControl {
    stop: AtomicBool,
    drained: AtomicBool,
    finished: AtomicBool,
}

impl SinkControl {
    /// Asks the sink to take what has been delivered to it, then close the recording.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// Whether the sink has taken everything delivered before `stop`.
    pub fn drained(&self) -> bool {
        self.drained.load(Ordering::SeqCst)
    }

    /// Stops the sink and waits up to `limit` until it has taken what was delivered to it
    /// (or has ended). Call it while the results' publisher is still up: iceoryx2 discards
    /// a departed publisher's unread samples.
    pub fn drain(&self, limit: Duration) {
        self.stop();
        let start = Instant::now();
        while !self.drained() && !self.finished.load(Ordering::SeqCst) && start.elapsed() < limit {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// How `t_s` becomes a time on the timeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TimeKind {
    Timestamp,
    Seconds,
}

impl TimeKind {
    fn column(self, times: impl IntoIterator<Item = f64>) -> TimeColumn {
        match self {
            TimeKind::Timestamp => TimeColumn::new_timestamp_secs_since_epoch(TIMELINE, times),
            TimeKind::Seconds => TimeColumn::new_duration_secs(TIMELINE, times),
        }
    }

    fn set(self, rec: &RecordingStream, t_s: f64) {
        match self {
            TimeKind::Timestamp => rec.set_timestamp_secs_since_epoch(TIMELINE, t_s),
            TimeKind::Seconds => rec.set_duration_secs(TIMELINE, t_s),
        }
    }
}

/// 2000-01-01 in Unix seconds: a `t_s` after it is taken for Unix time.
const UNIX_2000_S: f64 = 946_684_800.0;

/// The latest sample of a channel, for the structure (its axes are worked out only when
/// the structure is drawn).
#[derive(Debug, Clone, Copy)]
struct Latest {
    zenith_deg: f64,
    azimuth_deg: f64,
    sighting_deg: f64,
    heading_deg: f64,
    tilt_change_deg: f64,
}

#[derive(Debug, Default)]
struct ChannelState {
    last_seq: Option<u64>,
    tilt_ref_deg: Option<(f64, f64)>,
    latest: Option<Latest>,
    flags_since_tick: u32,
    anomaly_nt: Option<[f64; 3]>,
    /// Its samples carry the `movement` stage's change since baseline.
    movement: bool,
    /// Its alarm state: from its samples' `alarm_level`, no data from the events.
    state: monitor::State,
    /// No valid sample for the stage's `no_data_s` (its `no_data` event until
    /// `data_resumed` or a valid sample).
    no_data: bool,
    smoother: Smoother,
    /// It has its own line in the overview's plot of the channels near their thresholds.
    watched: bool,
}

/// Every channel's state for the overview: the count per state; a labelled marker
/// (position, colour, label) per channel at alarm, action or without data; the channels
/// without data; and, with the site's rules, each ruled channel's smoothed value against
/// its lowest threshold.
struct SiteStates {
    counts: [usize; monitor::STATES.len()],
    marks: Vec<[f32; 3]>,
    mark_colors: Vec<rerun::Color>,
    mark_labels: Vec<String>,
    no_data: Vec<u32>,
    near: Vec<monitor::Near>,
}

/// Everything between two sends.
struct State {
    rec: RecordingStream,
    config: RerunConfig,
    channels: Channels,
    slot_of: HashMap<u32, usize>,
    ch: Vec<ChannelState>,
    intervals: Intervals,
    /// Channels whose styles and static parts are in the recording.
    announced: usize,
    time: Option<TimeKind>,
    tick: Option<i64>,
    /// The latest sample time seen.
    t_max_s: Option<f64>,
    counters: SinkCounters,
    logged: SinkCounters,
    /// A monitoring site's rules and groups.
    watch: Option<Watch>,
    /// Some sample carried an alarm level: the structure is coloured by state.
    levels_seen: bool,
}

impl State {
    fn new(
        rec: RecordingStream,
        config: RerunConfig,
        channels: Channels,
        monitoring: &Monitoring,
    ) -> Self {
        let watch = Watch::new(monitoring, channels.len());
        let rate_hz = config.display_rate_hz;
        let slot_of = channels
            .ids
            .iter()
            .enumerate()
            .map(|(s, id)| (*id, s))
            .collect();
        let ch = (0..channels.len())
            .map(|_| ChannelState::default())
            .collect();
        Self {
            rec,
            config,
            channels,
            slot_of,
            ch,
            intervals: Intervals::new(rate_hz),
            announced: 0,
            time: None,
            tick: None,
            t_max_s: None,
            counters: SinkCounters::default(),
            logged: SinkCounters::default(),
            watch,
            levels_seen: false,
        }
    }

    /// Whether the structure is coloured by alarm state rather than by tilt change.
    fn by_state(&self) -> bool {
        self.watch.is_some() || self.levels_seen
    }

    fn time_kind(&mut self, t_s: f64) -> TimeKind {
        *self.time.get_or_insert(match self.config.timeline {
            TimelineKind::Timestamp => TimeKind::Timestamp,
            TimelineKind::Seconds => TimeKind::Seconds,
            TimelineKind::Auto if t_s > UNIX_2000_S => TimeKind::Timestamp,
            TimelineKind::Auto => TimeKind::Seconds,
        })
    }

    fn slot(&mut self, channel: u32) -> usize {
        if let Some(s) = self.slot_of.get(&channel) {
            return *s;
        }
        let s = self.channels.add(channel, None);
        self.slot_of.insert(channel, s);
        self.ch.push(ChannelState::default());
        self.counters.unknown_channels += 1;
        s
    }

    /// Takes one result sample.
    fn take(&mut self, s: &OrientationSample) -> Result<(), SinkError> {
        self.counters.samples += 1;
        if !s.t_s.is_finite() {
            self.counters.untimed += 1;
            return Ok(());
        }
        let kind = self.time_kind(s.t_s);
        self.t_max_s = Some(self.t_max_s.map_or(s.t_s, |t| t.max(s.t_s)));
        let slot = self.slot(s.channel);
        let n = self.ch.len();
        let c = &mut self.ch[slot];
        if let Some(last) = c.last_seq
            && s.seq > last + 1
            && !Flag::GAP.is_set(s.flags)
        {
            self.counters.samples_missed += s.seq - last - 1;
        }
        c.last_seq = Some(s.seq);
        let mut values = [f64::NAN; Q];
        for (v, q) in values.iter_mut().zip(&QUANTITIES) {
            *v = (q.get)(s);
        }
        if c.tilt_ref_deg.is_none() && s.tilt1_deg.is_finite() && s.tilt2_deg.is_finite() {
            c.tilt_ref_deg = Some((s.tilt1_deg, s.tilt2_deg));
        }
        // The movement stage's change since baseline where it gives one, else the change
        // since this channel's first sample.
        c.movement |= s.tilt_change_deg.is_finite() || s.alarm_level != ALARM_LEVEL_NONE;
        let change_deg = if c.movement {
            s.tilt_change_deg
        } else {
            tilt_change(c.tilt_ref_deg, s.tilt1_deg, s.tilt2_deg)
        };
        values[CHANGE] = change_deg;
        let valid = s.tilt1_change_deg.is_finite()
            && s.tilt2_change_deg.is_finite()
            && s.flags & monitor::EXCLUDED_FLAGS == 0;
        if valid {
            c.smoother.push(
                self.config.smoothing(),
                [s.tilt1_change_deg, s.tilt2_change_deg],
            );
            c.no_data = false;
        }
        if let Some(level) = AlarmLevel::from_code(s.alarm_level) {
            c.state = monitor::State::Level(level);
            self.levels_seen = true;
        }
        c.latest = Some(Latest {
            zenith_deg: s.zenith_deg,
            azimuth_deg: s.azimuth_deg,
            sighting_deg: s.sighting_deg,
            heading_deg: s.heading_deg,
            tilt_change_deg: change_deg,
        });
        c.flags_since_tick |= s.flags;
        self.intervals.push(slot, n, s.t_s, &values, s.flags);
        let tick = (s.t_s * self.config.structure_rate_hz).floor() as i64;
        if self.tick.is_none_or(|t| tick > t) {
            self.tick = Some(tick);
            self.structure(kind, s.t_s)?;
        }
        Ok(())
    }

    /// Writes an event as a text line at its channel, and keeps anomaly vectors for the 3D
    /// view.
    fn event(&mut self, e: &EventSample) -> Result<(), SinkError> {
        self.counters.events += 1;
        if !e.t_s.is_finite() {
            return Ok(());
        }
        let kind = EventKind::from_u32(e.kind);
        // An event names a channel but does not add one (its samples do).
        if let Some(&slot) = self.slot_of.get(&e.channel) {
            match kind {
                Some(EventKind::AnomalyEstimate) => {
                    let v = [e.values[0], e.values[1], e.values[2]];
                    self.ch[slot].anomaly_nt = v.iter().all(|x| x.is_finite()).then_some(v);
                }
                Some(EventKind::AnomalyCleared) => self.ch[slot].anomaly_nt = None,
                Some(EventKind::NoData) => self.ch[slot].no_data = true,
                Some(EventKind::DataResumed) => self.ch[slot].no_data = false,
                _ => {}
            }
        }
        let name = kind.map_or_else(
            || format!("event kind {}", e.kind),
            |k| k.name().to_string(),
        );
        let values: Vec<String> = e
            .values
            .iter()
            .filter(|v| v.is_finite())
            .map(|v| format!("{v}"))
            .collect();
        // Alarm events say what happened in words (level, value, threshold, unit).
        let said = kind.and_then(|k| monitor::describe_event(k, &e.values));
        let to_alarm_log = kind.is_some_and(monitor::is_alarm_event);
        let detail = said.unwrap_or_else(|| values.join(", "));
        let text = format!(
            "ch {} {name} (seq {}){}{detail}",
            e.channel,
            e.seq,
            if detail.is_empty() { "" } else { ": " },
        );
        let level = match e.level {
            1 => "INFO",
            2 => "WARN",
            3 => "ERROR",
            _ => "DEBUG",
        };
        let kind = self.time_kind(e.t_s);
        kind.set(&self.rec, e.t_s);
        if to_alarm_log {
            self.rec.log(
                format!("{}/ch{}", layout::ALARMS, e.channel),
                &rerun::TextLog::new(text.clone()).with_level(level),
            )?;
        }
        self.rec.log(
            format!("{}/ch{}", layout::EVENTS, e.channel),
            &rerun::TextLog::new(text).with_level(level),
        )?;
        Ok(())
    }

    /// The 3D structure, the tilt bars, the flag counts and the sink's own counters, at `t_s`.
    fn structure(&mut self, kind: TimeKind, t_s: f64) -> Result<(), SinkError> {
        self.announce()?;
        kind.set(&self.rec, t_s);
        let full = self.config.tilt_color_full_deg;
        let n = self.channels.len();
        let mut colors = Vec::with_capacity(n);
        let mut bars = Vec::with_capacity(n);
        let mut vectors = Vec::with_capacity(3 * n);
        let mut arrow_colors = Vec::with_capacity(3 * n);
        let mut anomalies = Vec::new();
        let mut anomaly_labels = Vec::new();
        let mut anomaly_origins = Vec::new();
        let mut anomaly_vectors = Vec::new();
        let mut flag_counts = [0u32; 32];
        let by_state = self.by_state();
        let monitoring_site = self.watch.is_some();
        let mut radii = Vec::with_capacity(n);
        for (slot, c) in self.ch.iter_mut().enumerate() {
            let change = c.latest.map_or(f64::NAN, |l| l.tilt_change_deg);
            let state = channel_state(c, monitoring_site);
            let color = if by_state {
                monitor::state_color(state)
            } else {
                layout::tilt_color(change, full)
            };
            radii.push(if by_state && state.needs_attention() {
                0.6
            } else {
                0.35
            });
            colors.push(rerun::Color::from_rgb(color[0], color[1], color[2]));
            bars.push(change as f32);
            let axes = c.latest.and_then(|l| {
                body_axes(l.zenith_deg, l.azimuth_deg, l.sighting_deg, l.heading_deg)
            });
            for (k, len) in AXIS_LENGTHS_M.iter().enumerate() {
                let a = axes.map_or([0.0; 3], |a| a[k]);
                vectors.push([
                    (a[0] * len) as f32,
                    (a[1] * len) as f32,
                    (a[2] * len) as f32,
                ]);
                arrow_colors.push(rerun::Color::from_rgb(color[0], color[1], color[2]));
            }
            let p = self.channels.positions_m[slot];
            let p32 = [p[0] as f32, p[1] as f32, p[2] as f32];
            if Flag::ANOMALY.is_set(c.flags_since_tick) {
                anomalies.push(p32);
                anomaly_labels.push(format!("ch {} anomaly", self.channels.ids[slot]));
                if let Some(v) = c.anomaly_nt {
                    anomaly_origins.push(p32);
                    anomaly_vectors.push(v.map(|x| (x * ANOMALY_M_PER_NT) as f32));
                }
            }
            for (bit, count) in flag_counts.iter_mut().enumerate() {
                if c.flags_since_tick & (1 << bit) != 0 {
                    *count += 1;
                }
            }
            c.flags_since_tick = 0;
        }
        let sensors = rerun::Points3D::update_fields().with_colors(colors);
        self.rec.log(
            layout::SENSORS,
            &if by_state {
                sensors.with_radii(radii)
            } else {
                sensors
            },
        )?;
        self.rec.log(
            layout::AXES,
            &rerun::Arrows3D::update_fields()
                .with_vectors(vectors)
                .with_colors(arrow_colors),
        )?;
        self.rec.log(
            layout::ANOMALIES,
            &rerun::Points3D::new(anomalies)
                .with_labels(anomaly_labels)
                .with_colors([rerun::Color::from_rgb(230, 30, 30)])
                .with_radii([1.2]),
        )?;
        self.rec.log(
            layout::ANOMALY_VECTORS,
            &rerun::Arrows3D::from_vectors(anomaly_vectors)
                .with_origins(anomaly_origins)
                .with_colors([rerun::Color::from_rgb(255, 120, 0)]),
        )?;
        self.rec
            .log(layout::TILT_BARS, &rerun::BarChart::new(bars))?;
        for (flag, word, _) in FLAG_WORDS {
            let bit = flag.0.trailing_zeros() as usize;
            self.rec.log(
                format!("{}/{word}", layout::FLAG_COUNTS),
                &rerun::Scalars::single(f64::from(flag_counts[bit])),
            )?;
        }
        if by_state {
            self.overview()?;
        }
        self.log_counters()?;
        Ok(())
    }

    /// A monitoring site's state at the current time: the raised and no-data channels
    /// labelled over the structure, the count per state, the thresholds, and (with the
    /// site's rules) the table and the smoothed change of the channels nearest their
    /// thresholds.
    fn overview(&mut self) -> Result<(), SinkError> {
        let SiteStates {
            counts,
            marks,
            mark_colors,
            mark_labels,
            no_data,
            near,
        } = self.site_states();
        self.rec.log(
            layout::STATE_MARKERS,
            &rerun::Points3D::new(marks)
                .with_colors(mark_colors)
                .with_labels(mark_labels)
                .with_radii([0.9])
                .with_show_labels(true),
        )?;
        for (state, n) in monitor::STATES.iter().zip(counts) {
            self.rec.log(
                format!(
                    "{}/{}",
                    layout::LEVEL_COUNTS,
                    state.name().replace(' ', "_")
                ),
                &rerun::Scalars::single(n as f64),
            )?;
        }
        let Some(watch) = &self.watch else {
            return Ok(());
        };
        for (r, rule) in watch.rules.iter().enumerate() {
            if rule.quantity != inclino_sdk::AlarmQuantity::Tilt {
                continue;
            }
            for (level, t) in AlarmLevel::RAISED.iter().zip(rule.thresholds) {
                if let Some(t) = t {
                    self.rec.log(
                        layout::threshold_path(rule.line, level.name()),
                        &rerun::Scalars::single(watch.plotted(r, t)),
                    )?;
                }
            }
        }
        self.nearest(&counts, &no_data, near)
    }

    /// Every channel's state now, gathered for the overview.
    fn site_states(&self) -> SiteStates {
        let monitoring_site = self.watch.is_some();
        let mut counts = [0usize; monitor::STATES.len()];
        let (mut marks, mut mark_colors, mut mark_labels) = (Vec::new(), Vec::new(), Vec::new());
        let mut no_data = Vec::new();
        let mut near = Vec::new();
        for (slot, c) in self.ch.iter().enumerate() {
            let state = channel_state(c, monitoring_site);
            if let Some(k) = monitor::STATES.iter().position(|s| *s == state) {
                counts[k] += 1;
            }
            let id = self.channels.ids[slot];
            if state == monitor::State::NoData {
                no_data.push(id);
            }
            // A labelled marker over the channels at alarm or action and those without
            // data; an alert is its larger yellow sensor alone (a settling zone raises
            // many alerts at once, and their labels would cover each other).
            if state.needs_attention() && state != monitor::State::Level(AlarmLevel::Alert) {
                let p = self.channels.positions_m[slot];
                marks.push([p[0] as f32, p[1] as f32, p[2] as f32]);
                let [r, g, b] = monitor::state_color(state);
                mark_colors.push(rerun::Color::from_rgb(r, g, b));
                mark_labels.push(format!("{id} {}", state.name()));
            }
            if let Some((rule, value)) = self
                .watch
                .as_ref()
                .and_then(|w| w.rule_value(slot, c.smoother.median()))
            {
                let lowest = self
                    .watch
                    .as_ref()
                    .and_then(|w| monitor::lowest_threshold(&w.rules[rule]));
                let ratio = lowest.map_or(f64::NAN, |t| value / t);
                let ratio = if state == monitor::State::NoData {
                    f64::NAN
                } else {
                    ratio
                };
                near.push(monitor::Near {
                    slot,
                    rule,
                    value,
                    ratio,
                    state,
                });
            }
        }
        SiteStates {
            counts,
            marks,
            mark_colors,
            mark_labels,
            no_data,
            near,
        }
    }

    /// With the site's rules: the table of the channels nearest their thresholds, and the
    /// smoothed change of each that came near.
    fn nearest(
        &mut self,
        counts: &[usize; monitor::STATES.len()],
        no_data: &[u32],
        near: Vec<monitor::Near>,
    ) -> Result<(), SinkError> {
        let Some(watch) = &self.watch else {
            return Ok(());
        };
        let ranked = monitor::rank(near);
        let rows = self.config.nearest_channels;
        self.rec.log(
            layout::STATE_TABLE,
            &rerun::TextDocument::new(monitor::table(
                watch,
                &self.channels.ids,
                counts,
                no_data,
                &ranked,
                rows,
            ))
            .with_media_type(rerun::MediaType::markdown()),
        )?;
        // A line for each channel that came near (its lowest threshold x WATCH_FRACTION)
        // among the first `rows`; it keeps its line from then on.
        for n in ranked.iter().take(rows) {
            if n.ratio >= monitor::WATCH_FRACTION && !self.ch[n.slot].watched {
                self.ch[n.slot].watched = true;
                let [r, g, b] = layout::channel_color(n.slot);
                self.rec.log_static(
                    format!("{}/ch{}", layout::NEAREST, self.channels.ids[n.slot]),
                    &rerun::SeriesLines::new()
                        .with_names([format!("ch {}", self.channels.ids[n.slot])])
                        .with_colors([rerun::Color::from_rgb(r, g, b)])
                        .with_widths([2.0]),
                )?;
            }
        }
        for (slot, c) in self.ch.iter().enumerate().filter(|(_, c)| c.watched) {
            let m = c.smoother.median();
            self.rec.log(
                format!("{}/ch{}", layout::NEAREST, self.channels.ids[slot]),
                &rerun::Scalars::single(watch.unit.from_deg(m[0].hypot(m[1]))),
            )?;
        }
        Ok(())
    }

    /// The sink's counters as series, and a warning line when it lost data since the last.
    fn log_counters(&mut self) -> Result<(), SinkError> {
        let c = self.counters;
        for (name, v) in [
            ("samples_received", c.samples),
            ("points_written", c.points),
            ("samples_decimated", c.decimated),
            ("batches_missed", c.batches_missed),
            ("samples_missed", c.samples_missed),
            ("samples_untimed", c.untimed),
            ("events_batches_missed", c.events_batches_missed),
        ] {
            self.rec.log(
                format!("{}/{name}", layout::SINK),
                &rerun::Scalars::single(v as f64),
            )?;
        }
        let l = self.logged;
        if c.batches_missed > l.batches_missed
            || c.samples_missed > l.samples_missed
            || c.events_batches_missed > l.events_batches_missed
        {
            self.rec.log(
                layout::SINK_LOG,
                &rerun::TextLog::new(format!(
                    "the sink fell behind: {} more result batches and {} more samples missed, {} more event batches \
                     (totals {}, {}, {}); the pipeline dropped them for this sink only",
                    c.batches_missed - l.batches_missed,
                    c.samples_missed - l.samples_missed,
                    c.events_batches_missed - l.events_batches_missed,
                    c.batches_missed,
                    c.samples_missed,
                    c.events_batches_missed
                ))
                .with_level("WARN"),
            )?;
        }
        if c.unknown_channels > l.unknown_channels {
            self.rec.log(
                layout::SINK_LOG,
                &rerun::TextLog::new(format!(
                    "{} channels not in the site file appeared ({} so far); drawn on a row south of the structure",
                    c.unknown_channels - l.unknown_channels,
                    c.unknown_channels
                ))
                .with_level("WARN"),
            )?;
        }
        self.logged = c;
        Ok(())
    }

    /// The styles of a monitoring site's state series: the count per state and the tilt
    /// rules' thresholds, in the states' colours.
    fn announce_monitoring(&mut self) -> Result<(), SinkError> {
        if !self.by_state() {
            return Ok(());
        }
        for state in monitor::STATES {
            let [r, g, b] = monitor::state_color(state);
            self.rec.log_static(
                format!(
                    "{}/{}",
                    layout::LEVEL_COUNTS,
                    state.name().replace(' ', "_")
                ),
                &rerun::SeriesLines::new()
                    .with_names([state.name()])
                    .with_colors([rerun::Color::from_rgb(r, g, b)])
                    .with_widths([2.0]),
            )?;
        }
        let Some(watch) = &self.watch else {
            return Ok(());
        };
        for (r, rule) in watch.rules.iter().enumerate() {
            if rule.quantity != inclino_sdk::AlarmQuantity::Tilt {
                continue;
            }
            for (level, t) in AlarmLevel::RAISED.iter().zip(rule.thresholds) {
                let Some(t) = t else { continue };
                let [cr, cg, cb] = monitor::state_color(monitor::State::Level(*level));
                self.rec.log_static(
                    layout::threshold_path(rule.line, level.name()),
                    &rerun::SeriesLines::new()
                        .with_names([format!(
                            "{} {} {}",
                            level.name(),
                            monitor::significant(watch.plotted(r, t)),
                            watch.unit.symbol()
                        )])
                        .with_colors([rerun::Color::from_rgb(cr, cg, cb)])
                        .with_widths([2.5]),
                )?;
            }
        }
        Ok(())
    }

    /// Styles and static parts of the channels, when there are channels not yet in the
    /// recording (static: rewritten whole).
    fn announce(&mut self) -> Result<(), SinkError> {
        let n = self.channels.len();
        if self.announced == n {
            return Ok(());
        }
        self.announced = n;
        let ids = &self.channels.ids;
        let names = |suffix: &str| -> Vec<String> {
            ids.iter().map(|id| format!("ch {id}{suffix}")).collect()
        };
        let colors: Vec<rerun::Color> = (0..n)
            .map(|slot| {
                let [r, g, b] = layout::channel_color(slot);
                rerun::Color::from_rgb(r, g, b)
            })
            .collect();
        let faint: Vec<rerun::Color> = (0..n)
            .map(|slot| {
                let [r, g, b] = layout::channel_color(slot);
                rerun::Color::from_unmultiplied_rgba(r, g, b, 110)
            })
            .collect();
        let value_paths = QUANTITIES
            .iter()
            .map(|q| q.path)
            .chain([layout::TILT_CHANGE, layout::FLAGS])
            .map(layout::series_path)
            .chain(self.watch.as_ref().map(|w| layout::change_path(w.unit)));
        for q in value_paths {
            self.rec.log_static(
                q,
                &rerun::SeriesLines::new()
                    .with_names(names(""))
                    .with_colors(colors.iter().copied())
                    .with_widths([1.5]),
            )?;
        }
        for q in QUANTITIES.iter().map(|q| q.path) {
            for (end, suffix) in [("min", " min"), ("max", " max")] {
                self.rec.log_static(
                    layout::envelope_path(q, end),
                    &rerun::SeriesLines::new()
                        .with_names(names(suffix))
                        .with_colors(faint.iter().copied())
                        .with_widths([0.75]),
                )?;
            }
        }
        // The structure's static parts, for every channel known now.
        let positions: Vec<[f32; 3]> = self
            .channels
            .positions_m
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
            .collect();
        let labels: Vec<String> = self.channels.ids.iter().map(|id| id.to_string()).collect();
        self.rec.log_static(
            layout::SENSORS,
            &rerun::Points3D::new(positions.iter().copied())
                .with_labels(labels)
                .with_radii([0.35]),
        )?;
        let origins: Vec<[f32; 3]> = positions.iter().flat_map(|p| [*p; 3]).collect();
        self.rec.log_static(
            layout::AXES,
            &rerun::Arrows3D::update_fields().with_origins(origins),
        )?;
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for p in &positions {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if lo[0].is_finite() {
            let m = 2.5;
            let (x0, y0, x1, y1) = (lo[0] - m, lo[1] - m, hi[0] + m, hi[1] + m);
            self.rec.log_static(
                layout::OUTLINE,
                &rerun::LineStrips3D::new([[
                    [x0, y0, 0.0],
                    [x1, y0, 0.0],
                    [x1, y1, 0.0],
                    [x0, y1, 0.0],
                    [x0, y0, 0.0],
                ]])
                .with_colors([rerun::Color::from_rgb(120, 120, 120)]),
            )?;
        }
        Ok(())
    }

    /// Sends the rows the stream is past (every row with `all`) as columns: one chunk per
    /// quantity, every channel an instance of it.
    fn send(&mut self, all: bool) -> Result<(), SinkError> {
        let Some(kind) = self.time else {
            return Ok(());
        };
        let rows = self.intervals.take(all);
        if rows.is_empty() {
            return Ok(());
        }
        self.announce()?;
        let times: Vec<f64> = rows.iter().map(|r| r.t_s).collect();
        let lengths: Vec<usize> = rows.iter().map(|r| r.points.len()).collect();
        let column = |rows: &[&Row], f: &dyn Fn(&crate::decimate::Point) -> f64| -> Vec<f64> {
            rows.iter()
                .flat_map(|r| r.points.iter().map(f))
                .collect::<Vec<f64>>()
        };
        let all_rows: Vec<&Row> = rows.iter().collect();
        for (k, q) in QUANTITIES.iter().enumerate() {
            self.rec.send_columns(
                layout::series_path(q.path),
                [kind.column(times.iter().copied())],
                rerun::Scalars::new(column(&all_rows, &|p| p.value[k]))
                    .columns(lengths.iter().copied())?,
            )?;
        }
        let tilt = column(&all_rows, &|p| p.value[CHANGE]);
        if let Some(w) = &self.watch {
            let unit = w.unit;
            self.rec.send_columns(
                layout::change_path(unit),
                [kind.column(times.iter().copied())],
                rerun::Scalars::new(tilt.iter().map(|d| unit.from_deg(*d)))
                    .columns(lengths.iter().copied())?,
            )?;
        }
        self.rec.send_columns(
            layout::series_path(layout::TILT_CHANGE),
            [kind.column(times.iter().copied())],
            rerun::Scalars::new(tilt).columns(lengths.iter().copied())?,
        )?;
        let flags = column(&all_rows, &|p| {
            if p.count > 0 {
                f64::from(p.flags)
            } else {
                f64::NAN
            }
        });
        self.rec.send_columns(
            layout::series_path(layout::FLAGS),
            [kind.column(times.iter().copied())],
            rerun::Scalars::new(flags).columns(lengths.iter().copied())?,
        )?;
        // Envelopes only where an interval held more than one sample of some channel.
        let decimated: Vec<&Row> = rows.iter().filter(|r| r.decimated()).collect();
        if !decimated.is_empty() {
            let times: Vec<f64> = decimated.iter().map(|r| r.t_s).collect();
            let lengths: Vec<usize> = decimated.iter().map(|r| r.points.len()).collect();
            for (k, q) in QUANTITIES.iter().enumerate() {
                for (end, f) in [
                    (
                        "min",
                        &(|p: &crate::decimate::Point| p.min[k])
                            as &dyn Fn(&crate::decimate::Point) -> f64,
                    ),
                    ("max", &|p: &crate::decimate::Point| p.max[k]),
                ] {
                    self.rec.send_columns(
                        layout::envelope_path(q.path, end),
                        [kind.column(times.iter().copied())],
                        rerun::Scalars::new(column(&decimated, f))
                            .columns(lengths.iter().copied())?,
                    )?;
                }
            }
        }
        for r in &rows {
            for p in r.points.iter().filter(|p| p.count > 0) {
                self.counters.points += 1;
                self.counters.decimated += u64::from(p.count - 1);
            }
        }
        self.counters.late = self.intervals.late;
        Ok(())
    }
}

/// A channel's state now: no data after its `no_data` event, or on a monitoring site
/// before its first sample; else the level its last sample carried.
fn channel_state(c: &ChannelState, monitoring_site: bool) -> monitor::State {
    if c.no_data || (monitoring_site && c.latest.is_none()) {
        monitor::State::NoData
    } else {
        c.state
    }
}

/// The tilt change since the reference, degrees (NaN without one).
fn tilt_change(reference: Option<(f64, f64)>, tilt1_deg: f64, tilt2_deg: f64) -> f64 {
    reference.map_or(f64::NAN, |(r1, r2)| (tilt1_deg - r1).hypot(tilt2_deg - r2))
}

/// Runs the sink until `control.stop()`, the duration, or a termination signal. `ready`
/// is called once it is subscribed (or with the error that stopped it from starting).
pub fn run(
    opts: &SinkOptions,
    control: &SinkControl,
    ready: &mut dyn FnMut(Result<(), String>),
) -> Result<SinkSummary, SinkError> {
    let started = (|| {
        opts.config
            .validate(&opts.channels.ids)
            .map_err(|e| e.to_string())?;
        let (rec, delivery) = target::open(&opts.target, &format!("inclino site {}", opts.site))
            .map_err(|e| e.to_string())?;
        let (node, _) = inclino_ipc::node(&format!("inclino-rerun-{}", std::process::id()))
            .map_err(|e| e.to_string())?;
        let names = SiteServices::for_site(&opts.site);
        let topic = OrientationTopic::open(&node, &names.orientation, Limits::ORIENTATION)
            .map_err(|e| e.to_string())?;
        let sub = topic
            .subscriber(opts.config.queue_batches)
            .map_err(|e| e.to_string())?;
        let wakeups = topic.wakeups().map_err(|e| e.to_string())?;
        let events =
            EventTopic::open(&node, &names.events, Limits::EVENTS).map_err(|e| e.to_string())?;
        let event_sub = events
            .subscriber(Limits::EVENTS.subscriber_buffer)
            .map_err(|e| e.to_string())?;
        Ok::<_, String>((rec, delivery, node, topic, sub, wakeups, events, event_sub))
    })();
    let (rec, delivery, node, _topic, mut sub, wakeups, _events, mut event_sub) = match started {
        Ok(parts) => {
            ready(Ok(()));
            parts
        }
        Err(e) => {
            ready(Err(e.clone()));
            return Err(SinkError::Rerun(e));
        }
    };
    if let Some(p) = &opts.ready_file {
        let _ = std::fs::write(p, b"ready\n");
    }
    let mut state = start_recording(opts, rec)?;
    // Its own thread: a viewer that stops reading blocks this one inside the SDK.
    let watching = delivery.clone().map(target::watch);
    let signalled = || opts.stop_on_signal && node.wait(Duration::ZERO).is_err();
    receive_until_stopped(
        opts,
        control,
        &signalled,
        &mut state,
        &wakeups,
        &mut sub,
        &mut event_sub,
    )?;
    let (c, flushed) = close(state, watching.as_ref())?;
    target::commit(&opts.target)?;
    Ok(SinkSummary {
        counters: c,
        target: opts.target.clone(),
        flushed,
        delivery: delivery.map(|d| (d.link(), d.undelivered())),
    })
}

/// The recording's start: on the samples' own time, its blueprint, the structure's
/// coordinates, the sink's description, and the site's channels and monitoring announced.
fn start_recording(opts: &SinkOptions, rec: RecordingStream) -> Result<State, SinkError> {
    // Every row is on the samples' own time: no wall-clock `log_time`.
    rec.set_log_time_enabled(false);
    let watch = Watch::new(&opts.monitoring, opts.channels.len());
    let layout = match &watch {
        Some(w) => crate::blueprint::monitoring_blueprint(
            &opts.site,
            &opts.channels.ids,
            &detail_channels(opts),
            w,
        ),
        None => crate::blueprint::blueprint(&opts.site, &opts.channels.ids, &detail_channels(opts)),
    };
    layout.send(
        &rec,
        rerun::blueprint::BlueprintActivation {
            make_active: true,
            make_default: true,
        },
    )?;
    rec.log_static(layout::STRUCTURE, &rerun::ViewCoordinates::FRD())?;
    rec.log_static(
        layout::SINK_LOG,
        &rerun::TextLog::new(describe(opts)).with_level("INFO"),
    )?;
    let mut state = State::new(
        rec,
        opts.config.clone(),
        opts.channels.clone(),
        &opts.monitoring,
    );
    state.announce()?;
    state.announce_monitoring()?;
    Ok(state)
}

/// Takes the results and events as they come and sends them every `send_interval_s`,
/// until the stop (everything delivered before it taken), the duration or a signal (what
/// has arrived taken once more).
fn receive_until_stopped(
    opts: &SinkOptions,
    control: &SinkControl,
    signalled: &dyn Fn() -> bool,
    state: &mut State,
    wakeups: &inclino_ipc::Wakeups,
    sub: &mut inclino_ipc::BatchSubscriber<OrientationSample>,
    event_sub: &mut inclino_ipc::BatchSubscriber<EventSample>,
) -> Result<(), SinkError> {
    let started = Instant::now();
    let send_every = Duration::from_secs_f64(opts.config.send_interval_s);
    let mut last_send = Instant::now();
    let mut failed = None;
    let mut receive = |state: &mut State,
                       sub: &mut inclino_ipc::BatchSubscriber<OrientationSample>,
                       event_sub: &mut inclino_ipc::BatchSubscriber<EventSample>|
     -> Result<(), SinkError> {
        sub.receive_all(|_, samples| {
            state.counters.batches += 1;
            for s in samples {
                if failed.is_none()
                    && let Err(e) = state.take(s)
                {
                    failed = Some(e);
                }
            }
        })?;
        state.counters.batches_missed = sub.batches_missed;
        event_sub.receive_all(|_, events| {
            for e in events {
                if failed.is_none()
                    && let Err(e) = state.event(e)
                {
                    failed = Some(e);
                }
            }
        })?;
        state.counters.events_batches_missed = event_sub.batches_missed;
        match failed.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    };
    loop {
        wakeups.wait(Duration::from_millis(50));
        let stopping = control.stop.load(Ordering::SeqCst);
        receive(state, sub, event_sub)?;
        if stopping {
            // Everything delivered before the stop is taken now.
            control.drained.store(true, Ordering::SeqCst);
            break;
        }
        if last_send.elapsed() >= send_every {
            state.send(false)?;
            last_send = Instant::now();
        }
        let out_of_time = opts
            .duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d);
        let signalled = signalled();
        if out_of_time || signalled {
            receive(state, sub, event_sub)?;
            break;
        }
    }
    Ok(())
}

/// The recording's end: the last rows, the structure as it ended, the summary line, the
/// flush (30 s at most) and the recording closed. Returns the counters and whether the
/// flush completed.
fn close(
    mut state: State,
    watching: Option<&Arc<AtomicBool>>,
) -> Result<(SinkCounters, bool), SinkError> {
    state.send(true)?;
    // The structure as it ended.
    if let (Some(kind), Some(t_s)) = (state.time, state.t_max_s) {
        state.structure(kind, t_s)?;
    }
    let c = state.counters;
    state.rec.log_static(
        format!("{}/summary", layout::SINK_LOG),
        &rerun::TextLog::new(format!(
            "closed: {} samples in {} batches; {} points written, {} samples decimated into min/max envelopes; \
             missed {} batches and {} samples; {} samples without a time; {} events (missed {} batches)",
            c.samples, c.batches, c.points, c.decimated, c.batches_missed, c.samples_missed, c.untimed,
            c.events, c.events_batches_missed
        ))
        .with_level(if c.batches_missed + c.samples_missed + c.events_batches_missed > 0 {
            "WARN"
        } else {
            "INFO"
        }),
    )?;
    let flushed = state
        .rec
        .flush_with_timeout(Duration::from_secs(30))
        .is_ok();
    if let Some(w) = watching {
        w.store(false, Ordering::SeqCst);
    }
    let State { rec, .. } = state;
    drop(rec);
    Ok((c, flushed))
}

fn detail_channels(opts: &SinkOptions) -> Vec<u32> {
    if opts.config.detail_channels.is_empty() {
        opts.channels.ids.first().copied().into_iter().collect()
    } else {
        opts.config.detail_channels.clone()
    }
}

fn describe(opts: &SinkOptions) -> String {
    let c = &opts.config;
    let decimation = if c.display_rate_hz > 0.0 {
        format!(
            "decimated to {} points per channel per second of sample time, each the last sample of its interval with the interval's min and max (envelope/<quantity>/min and max) and the OR of its flags",
            c.display_rate_hz
        )
    } else {
        "every sample (no decimation)".to_string()
    };
    format!(
        "inclino rerun sink: site `{}`, {} channels; results {decimation}; structure every {} s of sample time; \
         tilt colour full red at {} deg of tilt change since the start",
        opts.site,
        opts.channels.len(),
        1.0 / c.structure_rate_hz,
        c.tilt_color_full_deg
    )
}

/// The sink on its own thread (inside `inclino run`).
pub struct SinkThread {
    control: Arc<SinkControl>,
    handle: std::thread::JoinHandle<Result<SinkSummary, SinkError>>,
}

impl SinkThread {
    /// Starts the sink and returns once it is subscribed (so it sees the first results).
    pub fn start(opts: SinkOptions) -> Result<Self, SinkError> {
        let control = Arc::new(SinkControl::default());
        let (tx, rx) = std::sync::mpsc::channel();
        let handle = {
            let control = control.clone();
            std::thread::Builder::new()
                .name("inclino-rerun".into())
                .spawn(move || {
                    let result = run(&opts, &control, &mut |r| {
                        let _ = tx.send(r);
                    });
                    control.finished.store(true, Ordering::SeqCst);
                    result
                })
                .map_err(|e| SinkError::Rerun(format!("cannot start the sink thread: {e}")))?
        };
        match rx.recv() {
            Ok(Ok(())) => Ok(Self { control, handle }),
            Ok(Err(_)) | Err(_) => match handle.join() {
                Ok(Err(e)) => Err(e),
                _ => Err(SinkError::Thread),
            },
        }
    }

    /// Whether the sink has ended (by an error, or after a stop).
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Its control, to stop and drain it from elsewhere (the pipeline's `before_close`).
    pub fn control(&self) -> Arc<SinkControl> {
        self.control.clone()
    }

    /// Stops the sink (if not yet) and waits for it to close the recording.
    pub fn finish(self) -> Result<SinkSummary, SinkError> {
        self.control.stop();
        self.handle.join().map_err(|_| SinkError::Thread)?
    }

    /// As `finish`, but waits at most `limit`: a viewer that stopped reading blocks the
    /// Rerun SDK's caller without end, and a stop (systemd's, an operator's) must not wait
    /// on it. The thread is left behind; the process ends without it.
    pub fn finish_within(self, limit: Duration, target: &Target) -> Result<SinkSummary, SinkError> {
        self.control.stop();
        let start = Instant::now();
        while !self.handle.is_finished() {
            if start.elapsed() >= limit {
                return Err(SinkError::Stalled {
                    target: target.clone(),
                    waited_s: limit.as_secs(),
                });
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.handle.join().map_err(|_| SinkError::Thread)?
    }
}
