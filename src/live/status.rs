//! What the live pipeline counts, for its status line, its summary and its events.

use std::fmt;

/// Counters of one run; every sample that is not processed is in one of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Raw samples received.
    pub received: u64,
    /// Results published.
    pub processed: u64,
    /// Samples whose sequence number jumped over missing ones (counted once per gap) and
    /// the samples missing in those gaps.
    pub gaps: u64,
    pub missing: u64,
    /// Samples seen again (same or older sequence number, time not going on): dropped,
    /// not processed twice.
    pub duplicates: u64,
    /// Channels whose source began its sequence numbers again (time going on).
    pub source_restarts: u64,
    /// Samples of a channel the site does not configure: dropped.
    pub unknown_channel: u64,
    /// Raw batches that never reached the pipeline (its own buffer was full).
    pub raw_batches_missed: u64,
    /// Result deliveries to full subscribers that were dropped (their batches, samples).
    pub subscriber_batches_dropped: u64,
    pub subscriber_samples_dropped: u64,
    /// Events published, and events that did not fit a batch.
    pub events: u64,
    pub events_dropped: u64,
    /// Anomaly onsets seen.
    pub anomalies: u64,
    /// Samples flagged `invalid_input`.
    pub invalid: u64,
}

impl Counters {
    /// Adds another worker's counters to these.
    pub fn add(&mut self, o: &Counters) {
        let Counters {
            received,
            processed,
            gaps,
            missing,
            duplicates,
            source_restarts,
            unknown_channel,
            raw_batches_missed,
            subscriber_batches_dropped,
            subscriber_samples_dropped,
            events,
            events_dropped,
            anomalies,
            invalid,
        } = *o;
        self.received += received;
        self.processed += processed;
        self.gaps += gaps;
        self.missing += missing;
        self.duplicates += duplicates;
        self.source_restarts += source_restarts;
        self.unknown_channel += unknown_channel;
        self.raw_batches_missed += raw_batches_missed;
        self.subscriber_batches_dropped += subscriber_batches_dropped;
        self.subscriber_samples_dropped += subscriber_samples_dropped;
        self.events += events;
        self.events_dropped += events_dropped;
        self.anomalies += anomalies;
        self.invalid += invalid;
    }

    /// One status line.
    pub fn status_line(&self, elapsed_s: f64, rate: f64) -> String {
        format!(
            "[inclino] {elapsed_s:7.1} s  samples {}  {rate:.0}/s  gaps {} (missing {})  duplicates {}  drops: raw {} batches, subscribers {} samples  anomalies {}  events {}",
            self.processed,
            self.gaps,
            self.missing,
            self.duplicates,
            self.raw_batches_missed,
            self.subscriber_samples_dropped,
            self.anomalies,
            self.events,
        )
    }
}

impl fmt::Display for Counters {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "  raw samples received       {}", self.received)?;
        writeln!(f, "  results published          {}", self.processed)?;
        writeln!(
            f,
            "  gaps (samples missing)     {} ({})",
            self.gaps, self.missing
        )?;
        writeln!(f, "  duplicates dropped         {}", self.duplicates)?;
        writeln!(f, "  source restarts (channels) {}", self.source_restarts)?;
        writeln!(f, "  unknown-channel dropped    {}", self.unknown_channel)?;
        writeln!(
            f,
            "  raw batches missed         {}",
            self.raw_batches_missed
        )?;
        writeln!(
            f,
            "  dropped for slow subscribers {} batches, {} samples",
            self.subscriber_batches_dropped, self.subscriber_samples_dropped
        )?;
        writeln!(f, "  invalid readings flagged   {}", self.invalid)?;
        writeln!(f, "  anomaly onsets             {}", self.anomalies)?;
        writeln!(
            f,
            "  events published           {} (dropped {})",
            self.events, self.events_dropped
        )
    }
}
