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
    /// Samples were missing before this one. `values`: first missing seq, count missing
    /// (both NaN when only the time step shows the gap: the sequence numbers run on), time
    /// step from the channel's previous sample s, its nominal step s (NaN while unknown).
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
    /// Sensor health (`plugins/health`): one event at the onset of each fault episode of a
    /// channel, one `HealthCleared` at its end, never one a sample. Where `values` name a
    /// reading: `reading` 0 accelerometer, 1 magnetometer, 2 gyro, 3 temperature, and
    /// `axis` 1..3; the raw value is in the sensor's raw unit.
    ///
    /// A failed reading (empty, NaN or infinite). `values`: reading, axis (NaN where the
    /// runtime or another stage flagged it and no raw reading is missing).
    InvalidInput = 30,
    /// A reading at or beyond the element's full scale. `values`: reading, axis, raw value,
    /// the element's reading in g, nT or deg/h, the full scale in the same unit.
    Saturated = 31,
    /// The same raw reading `stuck_samples` times in a row. `values`: reading, axis, raw
    /// value, identical readings so far.
    Stuck = 32,
    /// A spike. `values`: reading, axis, raw value, median of the recent readings (raw),
    /// the jump in noise sigmas (the smaller of the two), the threshold in sigmas.
    Spike = 33,
    /// Time went backwards. `values`: the channel's newest earlier t_s, how far back s.
    TimeBackwards = 34,
    /// A channel went silent: no sample for `vanish_periods` of its nominal step while the
    /// site's data time went on. `t_s` is when it became overdue (its last t_s plus the
    /// horizon), `seq` its last. `values`: its last t_s (NaN: never heard from), its
    /// nominal step s (for a channel never heard from: the longest of the others), the
    /// horizon in periods.
    ChannelVanished = 35,
    /// A channel that was absent sent a sample (flag `channel_appeared`). `values`: its
    /// previous t_s (NaN: never heard from), how long it was silent s.
    ChannelAppeared = 36,
    /// A fault episode ended: `clear_samples` samples in a row without it. `values`: the
    /// onset's kind (30..34), duration s (onset to last flagged sample), samples flagged,
    /// samples flagged without an event of their own (the onset's is the only one).
    HealthCleared = 39,
    /// Structural alarms (`plugins/movement`, `crate::alarm`). The three alarm kinds share
    /// one layout. `values`: the new level (0 normal, 1 alert, 2 alarm, 3 action), the
    /// previous level, the smoothed value that decided it, the threshold it crossed (for a
    /// fall: the clear threshold `(1 - hysteresis) x` the level left), the quantity (1 tilt,
    /// 2 tilt1, 3 tilt2, 4 displacement, 5 rate), the unit of value and threshold (1 deg,
    /// 2 arcsec, 3 mm_per_m, 4 mm, 5 mm_per_m_per_day, 6 arcsec_per_day). A channel has one
    /// rule per quantity, so channel and quantity name the rule.
    ///
    /// A channel left normal for a level.
    AlarmRaised = 40,
    /// A channel's level went up or down between raised levels.
    AlarmLevelChanged = 41,
    /// A channel went back to normal.
    AlarmCleared = 42,
    /// A channel gave no valid sample for the configured time while the site's data time
    /// went on. `t_s` is when it became overdue. `values`: its last valid t_s (NaN: none
    /// yet), seconds without a valid sample, the configured limit s.
    NoData = 43,
    /// A channel in the no-data state gave a valid sample again. `values`: seconds without
    /// a valid sample.
    DataResumed = 44,
    /// Someone acknowledged a channel's alarm (`inclino ack`). `values`: the level
    /// acknowledged, the acknowledgement's number in the site's journal (who and why are
    /// there).
    AlarmAcknowledged = 45,
    /// Acquisition (a Modbus source, docs/modbus.md): published by the source, not the
    /// pipeline, on the same events service. One event at the first failed poll of a
    /// device's fault episode, one `PollRecovered` at its next answered poll, never one a
    /// poll. `values`: the device's unit id, why (1 timeout, 2 exception response, 3 CRC
    /// error, 4 connection lost or not open, 5 malformed response), the exception code
    /// (NaN otherwise), failed polls of the device so far.
    PollFailed = 50,
    /// A device answered again. `values`: the unit id, polls failed in the episode, how
    /// long it lasted s.
    PollRecovered = 51,
}

impl EventKind {
    /// Every kind, in numeric order.
    pub const ALL: [EventKind; 26] = [
        EventKind::AnomalyOnset,
        EventKind::AnomalyEstimate,
        EventKind::AnomalyCleared,
        EventKind::Gap,
        EventKind::SubscriberOverflow,
        EventKind::EventsDropped,
        EventKind::ExternalStageMissed,
        EventKind::SourceRestart,
        EventKind::TiltRateAlarm,
        EventKind::TiltRateCleared,
        EventKind::InvalidInput,
        EventKind::Saturated,
        EventKind::Stuck,
        EventKind::Spike,
        EventKind::TimeBackwards,
        EventKind::ChannelVanished,
        EventKind::ChannelAppeared,
        EventKind::HealthCleared,
        EventKind::AlarmRaised,
        EventKind::AlarmLevelChanged,
        EventKind::AlarmCleared,
        EventKind::NoData,
        EventKind::DataResumed,
        EventKind::AlarmAcknowledged,
        EventKind::PollFailed,
        EventKind::PollRecovered,
    ];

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
            EventKind::InvalidInput => "invalid_input",
            EventKind::Saturated => "saturated",
            EventKind::Stuck => "stuck",
            EventKind::Spike => "spike",
            EventKind::TimeBackwards => "time_backwards",
            EventKind::ChannelVanished => "channel_vanished",
            EventKind::ChannelAppeared => "channel_appeared",
            EventKind::HealthCleared => "health_cleared",
            EventKind::AlarmRaised => "alarm_raised",
            EventKind::AlarmLevelChanged => "alarm_level_changed",
            EventKind::AlarmCleared => "alarm_cleared",
            EventKind::NoData => "no_data",
            EventKind::DataResumed => "data_resumed",
            EventKind::AlarmAcknowledged => "alarm_acknowledged",
            EventKind::PollFailed => "poll_failed",
            EventKind::PollRecovered => "poll_recovered",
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
            30 => EventKind::InvalidInput,
            31 => EventKind::Saturated,
            32 => EventKind::Stuck,
            33 => EventKind::Spike,
            34 => EventKind::TimeBackwards,
            35 => EventKind::ChannelVanished,
            36 => EventKind::ChannelAppeared,
            39 => EventKind::HealthCleared,
            40 => EventKind::AlarmRaised,
            41 => EventKind::AlarmLevelChanged,
            42 => EventKind::AlarmCleared,
            43 => EventKind::NoData,
            44 => EventKind::DataResumed,
            45 => EventKind::AlarmAcknowledged,
            50 => EventKind::PollFailed,
            51 => EventKind::PollRecovered,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_round_trip_by_number_and_have_distinct_names() {
        let mut names = std::collections::HashSet::new();
        let mut last = 0;
        for kind in EventKind::ALL {
            let n = kind as u32;
            assert!(n > last, "ALL is in numeric order");
            last = n;
            assert_eq!(EventKind::from_u32(n), Some(kind));
            assert!(names.insert(kind.name()), "{} twice", kind.name());
        }
        for n in 0..100 {
            if let Some(k) = EventKind::from_u32(n) {
                assert!(EventKind::ALL.contains(&k));
            }
        }
    }
}
