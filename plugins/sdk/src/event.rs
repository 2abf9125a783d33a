//! Events: what a stage or the runtime reports besides per-sample results (an anomaly's
//! onset, its estimate, its end; a subscriber that overflowed; a gap). Plain data, fixed
//! size, so the runtime can publish them on shared memory as they are.

/// What happened. The numeric values are an interface (events service, files).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EventKind {
    /// An external magnetic anomaly began on the channel. `values`: d|T| nT, d dip deg,
    /// detection statistic, threshold.
    AnomalyOnset = 1,
    /// The anomaly vector estimate. `values`: dT north, east, down (nT), d|T| nT, d dip deg,
    /// azimuth correction applied (deg; NaN without an azimuth reference).
    AnomalyEstimate = 2,
    /// The anomaly ended. `values`: duration s, peak d|T| nT, peak d dip deg.
    AnomalyCleared = 3,
    /// Samples were missing before this one. `values`: first missing seq, count missing.
    Gap = 10,
    /// A subscriber's buffer was full and data for it were dropped. `values`: batches
    /// dropped so far for that subscriber, samples dropped so far.
    SubscriberOverflow = 11,
    /// Events could not all be recorded in one batch. `values`: events dropped.
    EventsDropped = 12,
    /// An out-of-process stage's reply did not come or did not fit; the batch passed on
    /// unchanged. `values`: batches missed so far, why (0 no process attached, 1 request
    /// not sent, 2 timeout, 3 malformed reply).
    ExternalStageMissed = 13,
    /// A source started its sequence numbers again while its time went on (an acquisition
    /// process restarted): its samples are taken as a new stream, not dropped as
    /// duplicates. `values`: the seq expected, the seq received.
    SourceRestart = 14,
    /// The tilt-rate alarm was raised on the channel (`plugins/tilt_rate`). `values`: rate of
    /// tilt1 deg/h, rate of tilt2 deg/h (at the sample that raised it), threshold deg/h.
    TiltRateAlarm = 20,
    /// The tilt-rate alarm ended. `values`: duration s, peak |rate of tilt1| deg/h, peak
    /// |rate of tilt2| deg/h.
    TiltRateCleared = 21,
}

impl EventKind {
    /// The name used in logs and files.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::AnomalyOnset => "anomaly_onset",
            EventKind::AnomalyEstimate => "anomaly_estimate",
            EventKind::AnomalyCleared => "anomaly_cleared",
            EventKind::Gap => "gap",
            EventKind::SubscriberOverflow => "subscriber_overflow",
            EventKind::EventsDropped => "events_dropped",
            EventKind::ExternalStageMissed => "external_stage_missed",
            EventKind::SourceRestart => "source_restart",
            EventKind::TiltRateAlarm => "tilt_rate_alarm",
            EventKind::TiltRateCleared => "tilt_rate_cleared",
        }
    }

    /// From its numeric value.
    pub fn from_u32(v: u32) -> Option<EventKind> {
        Some(match v {
            1 => EventKind::AnomalyOnset,
            2 => EventKind::AnomalyEstimate,
            3 => EventKind::AnomalyCleared,
            10 => EventKind::Gap,
            11 => EventKind::SubscriberOverflow,
            12 => EventKind::EventsDropped,
            13 => EventKind::ExternalStageMissed,
            14 => EventKind::SourceRestart,
            20 => EventKind::TiltRateAlarm,
            21 => EventKind::TiltRateCleared,
            _ => return None,
        })
    }
}

/// How much it matters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u32)]
pub enum EventLevel {
    Info = 1,
    Warning = 2,
    Error = 3,
}

/// One event. `values` meaning depends on `kind` (see `EventKind`); unused are NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// Sample time the event refers to, seconds.
    pub t_s: f64,
    /// Sequence number of the sample it refers to.
    pub seq: u64,
    pub channel: u32,
    pub kind: EventKind,
    pub level: EventLevel,
    pub values: [f64; 6],
}

impl Event {
    pub fn new(kind: EventKind, level: EventLevel, channel: u32, seq: u64, t_s: f64) -> Self {
        Self {
            t_s,
            seq,
            channel,
            kind,
            level,
            values: [f64::NAN; 6],
        }
    }

    pub fn with_values(mut self, values: &[f64]) -> Self {
        for (slot, v) in self.values.iter_mut().zip(values) {
            *slot = *v;
        }
        self
    }
}
