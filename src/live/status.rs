//! What the live pipeline counts, for its status line, its summary and its events; and
//! which channels are unhealthy now (from the health stage's events).

use std::fmt;

use inclino_sdk::{Event, EventKind, Flag};

use crate::live::alarm_board::AlarmBoard;
use crate::pipeline::HEALTH_FLAGS;

/// The health stage's episode kinds (onset events), in the order of `FAULT_NAMES`.
const EPISODES: [EventKind; 5] = [
    EventKind::InvalidInput,
    EventKind::Saturated,
    EventKind::Stuck,
    EventKind::Spike,
    EventKind::TimeBackwards,
];

/// Names of the faults a channel can have now (bits of a `HealthBoard` mask).
pub(crate) const FAULT_NAMES: [&str; 6] = [
    "invalid_input",
    "saturated",
    "stuck",
    "spike",
    "time_backwards",
    "vanished",
];
const VANISHED_BIT: u8 = 1 << 5;

/// What `run --status-json FILE` writes (docs/live.md): the counters by name, for
/// programs, so nobody parses the human status line. `format` changes only when a field
/// changes meaning or goes; new fields may be added.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StatusSnapshot {
    pub format: u32,
    /// Wall seconds since the pipeline started.
    pub elapsed_s: f64,
    /// Results a second over the last status interval (over the run, at the end).
    pub results_per_s: f64,
    pub counters: Counters,
    /// Samples carrying each health flag, by the flag's name.
    pub health_flagged: std::collections::BTreeMap<String, u64>,
    /// Fault episodes begun, by kind.
    pub fault_episodes: std::collections::BTreeMap<String, u64>,
    /// Channels with a fault now, and which.
    pub unhealthy_channels: Vec<UnhealthyChannel>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UnhealthyChannel {
    pub channel: u32,
    pub faults: Vec<String>,
}

impl StatusSnapshot {
    pub const FORMAT: u32 = 1;

    pub fn new(counters: &Counters, health: &HealthBoard, elapsed_s: f64, rate: f64) -> Self {
        Self {
            format: Self::FORMAT,
            elapsed_s,
            results_per_s: rate,
            counters: *counters,
            health_flagged: HEALTH_FLAGS
                .iter()
                .zip(counters.health_flagged)
                .map(|((_, name), n)| (name.to_string(), n))
                .collect(),
            fault_episodes: FAULT_NAMES
                .iter()
                .zip(counters.episodes.into_iter().chain([counters.vanished]))
                .map(|(name, n)| (name.to_string(), n))
                .collect(),
            unhealthy_channels: health
                .unhealthy()
                .map(|(channel, faults)| UnhealthyChannel {
                    channel,
                    faults: faults.into_iter().map(str::to_string).collect(),
                })
                .collect(),
        }
    }
}

/// Counters of one run; every sample that is not processed is in one of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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
    /// Samples carrying each of `HEALTH_FLAGS` (by name in `StatusSnapshot`).
    #[serde(skip)]
    pub health_flagged: [u64; HEALTH_FLAGS.len()],
    /// Samples flagged `invalid_input` but not `saturated` (a saturated reading is
    /// invalid too, in the saturation's episode).
    pub invalid_unsaturated: u64,
    /// Fault episodes begun (onset events), per kind of `FAULT_NAMES` but `vanished` (by
    /// name in `StatusSnapshot`).
    #[serde(skip)]
    pub episodes: [u64; EPISODES.len()],
    /// `channel_vanished` and `channel_appeared` events.
    pub vanished: u64,
    pub appeared: u64,
    /// Resuming (`run --resume-from`): samples taken from the archive (then published
    /// unless before the checkpoint); of them, those taken through the stages again
    /// before the checkpoint, unpublished (the warm-up); and the live samples the archive
    /// had given already (dropped).
    pub from_archive: u64,
    pub warmed_up: u64,
    pub resume_overlap: u64,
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
            health_flagged,
            invalid_unsaturated,
            episodes,
            vanished,
            appeared,
            from_archive,
            warmed_up,
            resume_overlap,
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
        for (a, b) in self.health_flagged.iter_mut().zip(health_flagged) {
            *a += b;
        }
        self.invalid_unsaturated += invalid_unsaturated;
        for (a, b) in self.episodes.iter_mut().zip(episodes) {
            *a += b;
        }
        self.vanished += vanished;
        self.appeared += appeared;
        self.from_archive += from_archive;
        self.warmed_up += warmed_up;
        self.resume_overlap += resume_overlap;
    }

    /// Counts the health flags of processed samples.
    pub(crate) fn count_flags(&mut self, flags: &[u32]) {
        for &bits in flags {
            if bits & Flag::HEALTH_BITS == 0 {
                continue;
            }
            for ((flag, _), n) in HEALTH_FLAGS.iter().zip(self.health_flagged.iter_mut()) {
                if flag.is_set(bits) {
                    *n += 1;
                }
            }
            if Flag::INVALID_INPUT.is_set(bits) && !Flag::SATURATED.is_set(bits) {
                self.invalid_unsaturated += 1;
            }
        }
        self.invalid = self.health_flagged[0];
    }

    /// Counts what published events say about health.
    pub(crate) fn count_event(&mut self, e: &Event) {
        match e.kind {
            EventKind::AnomalyOnset => self.anomalies += 1,
            EventKind::ChannelVanished => self.vanished += 1,
            EventKind::ChannelAppeared => self.appeared += 1,
            k => {
                if let Some(i) = EPISODES.iter().position(|x| *x == k) {
                    self.episodes[i] += 1;
                }
            }
        }
    }

    /// Fault episodes begun, all kinds.
    pub fn fault_episodes(&self) -> u64 {
        self.episodes.iter().sum::<u64>() + self.vanished
    }

    /// One status line.
    pub(crate) fn status_line(&self, elapsed_s: f64, rate: f64, health: &HealthBoard) -> String {
        format!(
            "[inclino] {elapsed_s:7.1} s  samples {}  {rate:.0}/s  gaps {} (missing {})  duplicates {}  drops: raw {} batches, subscribers {} samples  anomalies {}  faults {}  unhealthy {}  events {}",
            self.processed,
            self.gaps,
            self.missing,
            self.duplicates,
            self.raw_batches_missed,
            self.subscriber_samples_dropped,
            self.anomalies,
            self.fault_episodes(),
            health.brief(3),
            self.events,
        ) + &match health.alarms.brief() {
            a if a.is_empty() => a,
            a => format!("  {a}"),
        }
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
        if self.from_archive > 0 || self.resume_overlap > 0 {
            writeln!(
                f,
                "  resumed from the archive   {} samples ({} of them warm-up, unpublished); {} live samples it had given dropped",
                self.from_archive, self.warmed_up, self.resume_overlap
            )?;
        }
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
            "  sensor health              samples flagged, fault episodes (events), flagged without an event of their own"
        )?;
        for (k, (_, name)) in HEALTH_FLAGS.iter().enumerate() {
            let flagged = self.health_flagged[k];
            let own = if k == 0 {
                self.invalid_unsaturated
            } else {
                flagged
            };
            match EPISODES
                .iter()
                .position(|e| e.name() == *name)
                .map(|i| self.episodes[i])
            {
                Some(episodes) => writeln!(
                    f,
                    "    {name:<22} {flagged} {episodes} {}",
                    own.saturating_sub(episodes)
                )?,
                None => writeln!(f, "    {name:<22} {flagged}")?,
            }
        }
        writeln!(
            f,
            "    {:<22} {} (appeared {})",
            "channel_vanished", self.vanished, self.appeared
        )?;
        writeln!(
            f,
            "  events published           {} (dropped {})",
            self.events, self.events_dropped
        )
    }
}

/// Which channels have a fault now, by slot: set by an onset or `channel_vanished`
/// event, cleared by `health_cleared` or `channel_appeared`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HealthBoard {
    ids: Vec<u32>,
    /// Per slot: bits of `FAULT_NAMES`.
    faults: Vec<u8>,
    /// Every channel's alarm state (from the `movement` stage's events).
    pub alarms: AlarmBoard,
}

impl HealthBoard {
    pub fn new(ids: Vec<u32>) -> Self {
        let faults = vec![0; ids.len()];
        let alarms = AlarmBoard::new(ids.clone(), false);
        Self {
            ids,
            faults,
            alarms,
        }
    }

    /// The same, for a site with alarm rules: its status line shows the alarm states.
    pub(crate) fn with_alarms(mut self, monitored: bool) -> Self {
        self.alarms = AlarmBoard::new(self.ids.clone(), monitored);
        self
    }

    /// Adds another worker's board (each worker knows the faults of its own channels).
    pub fn merge(&mut self, other: &HealthBoard) {
        if self.faults.is_empty() {
            *self = other.clone();
            return;
        }
        for (a, b) in self.faults.iter_mut().zip(&other.faults) {
            *a |= b;
        }
        self.alarms.merge(&other.alarms);
    }

    /// Applies a health event of the channel in `slot`.
    pub(crate) fn observe(&mut self, slot: usize, e: &Event) {
        self.alarms.observe(slot, e);
        let Some(mask) = self.faults.get_mut(slot) else {
            return;
        };
        let bit = |kind: EventKind| EPISODES.iter().position(|k| *k == kind).map(|i| 1u8 << i);
        match e.kind {
            EventKind::ChannelVanished => *mask |= VANISHED_BIT,
            EventKind::ChannelAppeared => *mask &= !VANISHED_BIT,
            EventKind::HealthCleared => {
                if let Some(b) = EventKind::from_u32(e.values[0] as u32).and_then(bit) {
                    *mask &= !b;
                }
            }
            k => {
                if let Some(b) = bit(k) {
                    *mask |= b;
                }
            }
        }
    }

    /// The unhealthy channels: (id, fault names).
    pub fn unhealthy(&self) -> impl Iterator<Item = (u32, Vec<&'static str>)> + '_ {
        self.ids
            .iter()
            .zip(&self.faults)
            .filter(|(_, m)| **m != 0)
            .map(|(id, m)| {
                let names = FAULT_NAMES
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| m & (1 << i) != 0)
                    .map(|(_, n)| *n)
                    .collect();
                (*id, names)
            })
    }

    pub(crate) fn unhealthy_count(&self) -> usize {
        self.faults.iter().filter(|m| **m != 0).count()
    }

    /// `N` and the first `first` ids: `3 [2 5 9]`, `12 [2 5 9 ...]`.
    pub(crate) fn brief(&self, first: usize) -> String {
        let n = self.unhealthy_count();
        if n == 0 {
            return "0".into();
        }
        let ids: Vec<String> = self
            .unhealthy()
            .take(first)
            .map(|(id, _)| id.to_string())
            .collect();
        let more = if n > first { " ..." } else { "" };
        format!("{n} [{}{more}]", ids.join(" "))
    }
}

impl fmt::Display for HealthBoard {
    /// The unhealthy channels at the end of a run, at most 20 listed.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.unhealthy_count();
        write!(f, "  unhealthy channels now     {n}")?;
        for (k, (id, names)) in self.unhealthy().enumerate() {
            if k == 20 {
                write!(f, "; and {} more", n - 20)?;
                break;
            }
            write!(
                f,
                "{} {id} ({})",
                if k == 0 { ":" } else { ";" },
                names.join(", ")
            )?;
        }
        writeln!(f)?;
        write!(f, "{}", self.alarms.summary())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::EventLevel;

    #[test]
    fn board_follows_onsets_and_ends() {
        let mut b = HealthBoard::new(vec![7, 8, 9]);
        let ev = |kind, values: &[f64]| {
            Event::new(kind, EventLevel::Warning, 0, 0, 0.0).with_values(values)
        };
        b.observe(0, &ev(EventKind::Stuck, &[]));
        b.observe(2, &ev(EventKind::ChannelVanished, &[]));
        b.observe(2, &ev(EventKind::Spike, &[]));
        assert_eq!(b.brief(1), "2 [7 ...]");
        let all: Vec<_> = b.unhealthy().collect();
        assert_eq!(
            all,
            vec![(7, vec!["stuck"]), (9, vec!["spike", "vanished"])]
        );
        b.observe(
            0,
            &ev(EventKind::HealthCleared, &[EventKind::Stuck as u32 as f64]),
        );
        b.observe(2, &ev(EventKind::ChannelAppeared, &[]));
        assert_eq!(b.brief(3), "1 [9]");
        b.observe(
            2,
            &ev(EventKind::HealthCleared, &[EventKind::Spike as u32 as f64]),
        );
        assert_eq!(b.brief(3), "0");
        assert_eq!(b.to_string(), "  unhealthy channels now     0\n");
    }

    #[test]
    fn the_status_line_ends_with_every_channels_alarm_state() {
        use inclino_sdk::{AlarmLevel, AlarmQuantity, AlarmUnit};
        let alarm = |to: AlarmLevel, from: AlarmLevel, value: f64| {
            Event::new(EventKind::AlarmRaised, EventLevel::Warning, 0, 0, 0.0).with_values(&[
                f64::from(to as u32),
                f64::from(from as u32),
                value,
                0.5,
                f64::from(AlarmQuantity::Tilt as u32),
                f64::from(AlarmUnit::MmPerM as u32),
            ])
        };
        let c = Counters::default();
        // A site without rules: the line is as it was.
        let plain = HealthBoard::new(vec![7, 8, 9]);
        assert!(
            c.status_line(1.0, 0.0, &plain).ends_with("events 0"),
            "{}",
            c.status_line(1.0, 0.0, &plain)
        );
        let mut b = HealthBoard::new(vec![7, 8, 9]).with_alarms(true);
        assert!(
            c.status_line(1.0, 0.0, &b)
                .ends_with("events 0  alarms: none raised")
        );
        b.observe(1, &alarm(AlarmLevel::Alert, AlarmLevel::Normal, 0.61));
        b.observe(
            2,
            &Event::new(EventKind::NoData, EventLevel::Warning, 0, 0, 0.0),
        );
        let line = c.status_line(1.0, 0.0, &b);
        assert!(
            line.ends_with("events 0  alarms: 1 alert (ch 8 alert 0.610 mm/m), no data 1"),
            "{line}"
        );
        // The end-of-run summary lists them.
        assert!(
            b.to_string()
                .contains("  raised or without data    8 alert 0.610 mm/m; 9 no data\n"),
            "{b}"
        );
    }
}
