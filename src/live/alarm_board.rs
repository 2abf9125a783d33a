//! Every channel's alarm state now, from the `movement` stage's events (docs/monitoring.md):
//! per slot and alarm quantity the level of the last alarm event with its value and unit,
//! and whether the channel is in the no-data state. The status line shows it in aggregate.

use inclino_sdk::{AlarmLevel, AlarmQuantity, AlarmUnit, Event, EventKind};

/// The last alarm event of one rule (channel and quantity) of a channel.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RuleNow {
    level: AlarmLevel,
    value: f64,
    unit: Option<AlarmUnit>,
}

/// One channel: its rules' levels (by `AlarmQuantity` code - 1) and its no-data state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct ChannelNow {
    rules: [Option<RuleNow>; AlarmQuantity::ALL.len()],
    no_data: bool,
}

impl ChannelNow {
    /// The channel's level (the highest of its rules') and the rule that gives it.
    fn worst(&self) -> Option<RuleNow> {
        self.rules.iter().flatten().copied().max_by_key(|r| r.level)
    }

    fn level(&self) -> AlarmLevel {
        self.worst().map_or(AlarmLevel::Normal, |r| r.level)
    }
}

/// The alarm states of a site's channels, by slot.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AlarmBoard {
    ids: Vec<u32>,
    channels: Vec<ChannelNow>,
    /// The site configures alarm rules (the status line then shows the states even when
    /// every channel is normal).
    monitored: bool,
}

impl AlarmBoard {
    pub fn new(ids: Vec<u32>, monitored: bool) -> Self {
        let channels = vec![ChannelNow::default(); ids.len()];
        Self {
            ids,
            channels,
            monitored,
        }
    }

    /// Adds another worker's board (each worker sees the events of its own channels).
    pub fn merge(&mut self, other: &AlarmBoard) {
        if self.channels.is_empty() {
            *self = other.clone();
            return;
        }
        self.monitored |= other.monitored;
        for (a, b) in self.channels.iter_mut().zip(&other.channels) {
            for (ra, rb) in a.rules.iter_mut().zip(&b.rules) {
                if ra.is_none_or(|r| rb.is_some_and(|o| o.level > r.level)) && rb.is_some() {
                    *ra = *rb;
                }
            }
            a.no_data |= b.no_data;
        }
    }

    /// Applies an event of the channel in `slot` (other kinds are passed over).
    pub(crate) fn observe(&mut self, slot: usize, e: &Event) {
        let Some(c) = self.channels.get_mut(slot) else {
            return;
        };
        match e.kind {
            EventKind::AlarmRaised | EventKind::AlarmLevelChanged | EventKind::AlarmCleared => {
                let (Some(level), Some(q)) = (
                    AlarmLevel::from_value(e.values[0]),
                    AlarmQuantity::from_value(e.values[4]),
                ) else {
                    return;
                };
                self.monitored = true;
                c.rules[q as usize - 1] = Some(RuleNow {
                    level,
                    value: e.values[2],
                    unit: AlarmUnit::from_value(e.values[5]),
                });
            }
            EventKind::NoData => {
                self.monitored = true;
                c.no_data = true;
            }
            EventKind::DataResumed => c.no_data = false,
            _ => {}
        }
    }

    /// Channels at each raised level (alert, alarm, action) and in no data.
    pub fn counts(&self) -> ([usize; 3], usize) {
        let mut raised = [0; 3];
        for c in &self.channels {
            let l = c.level();
            if l != AlarmLevel::Normal {
                raised[l as usize - 1] += 1;
            }
        }
        (raised, self.channels.iter().filter(|c| c.no_data).count())
    }

    /// For the status line: `alarms: 3 alert, 1 alarm (ch 17 alarm 1.2 mm/m), no data 2`,
    /// `alarms: none raised`; empty when the site has no alarms and none were seen.
    pub(crate) fn brief(&self) -> String {
        if !self.monitored {
            return String::new();
        }
        let (raised, no_data) = self.counts();
        let mut parts: Vec<String> = AlarmLevel::RAISED
            .iter()
            .zip(raised)
            .filter(|(_, n)| *n > 0)
            .map(|(l, n)| format!("{n} {}", l.name()))
            .collect();
        let mut text = if parts.is_empty() {
            "alarms: none raised".to_string()
        } else {
            // The worst channel: the highest level, then the first in site order.
            let worst = self
                .channels
                .iter()
                .zip(&self.ids)
                .filter_map(|(c, id)| c.worst().map(|r| (r, *id)))
                .filter(|(r, _)| r.level != AlarmLevel::Normal)
                .max_by(|(a, ia), (b, ib)| a.level.cmp(&b.level).then(ib.cmp(ia)));
            if let Some((r, id)) = worst {
                let unit = r.unit.map_or("", |u| u.symbol());
                let last = parts.len() - 1;
                parts[last] = format!(
                    "{} (ch {id} {} {} {unit})",
                    parts[last],
                    r.level.name(),
                    significant(r.value)
                );
            }
            format!("alarms: {}", parts.join(", "))
        };
        if no_data > 0 {
            text.push_str(&format!(", no data {no_data}"));
        }
        text
    }

    /// The raised and no-data channels at the end of a run, at most 20 listed.
    pub fn summary(&self) -> String {
        if !self.monitored {
            return String::new();
        }
        let mut out = format!("  alarm states now           {}\n", self.brief());
        let listed: Vec<String> = self
            .channels
            .iter()
            .zip(&self.ids)
            .filter(|(c, _)| c.level() != AlarmLevel::Normal || c.no_data)
            .map(|(c, id)| match (c.worst(), c.no_data) {
                (Some(r), nd) if r.level != AlarmLevel::Normal => format!(
                    "{id} {} {} {}{}",
                    r.level.name(),
                    significant(r.value),
                    r.unit.map_or("", |u| u.symbol()),
                    if nd { ", no data" } else { "" }
                ),
                _ => format!("{id} no data"),
            })
            .collect();
        if listed.is_empty() {
            return out;
        }
        out.push_str("  raised or without data    ");
        for (k, l) in listed.iter().enumerate() {
            if k == 20 {
                out.push_str(&format!("; and {} more", listed.len() - 20));
                break;
            }
            if k > 0 {
                out.push_str("; ");
            }
            out.push_str(l);
        }
        out.push('\n');
        out
    }
}

/// A value to three significant digits (`1.23`, `0.0512`, `152`).
fn significant(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return format!("{v}");
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::EventLevel;

    fn alarm(
        kind: EventKind,
        to: AlarmLevel,
        from: AlarmLevel,
        value: f64,
        q: AlarmQuantity,
    ) -> Event {
        Event::new(kind, EventLevel::Warning, 0, 0, 0.0).with_values(&[
            f64::from(to as u32),
            f64::from(from as u32),
            value,
            1.0,
            f64::from(q as u32),
            f64::from(AlarmUnit::MmPerM as u32),
        ])
    }

    #[test]
    fn the_board_counts_levels_and_names_the_worst_channel() {
        let mut b = AlarmBoard::new((1..=20).collect(), true);
        assert_eq!(b.brief(), "alarms: none raised");
        let (n, a) = (AlarmLevel::Normal, AlarmLevel::Alert);
        for slot in [2, 5, 9] {
            b.observe(
                slot,
                &alarm(EventKind::AlarmRaised, a, n, 0.61, AlarmQuantity::Tilt),
            );
        }
        // Channel 17 goes to alarm; its rate rule raises an alert beside it.
        b.observe(
            16,
            &alarm(EventKind::AlarmRaised, a, n, 0.7, AlarmQuantity::Tilt),
        );
        b.observe(
            16,
            &alarm(
                EventKind::AlarmLevelChanged,
                AlarmLevel::Alarm,
                a,
                1.234,
                AlarmQuantity::Tilt,
            ),
        );
        b.observe(
            16,
            &alarm(EventKind::AlarmRaised, a, n, 0.8, AlarmQuantity::Rate),
        );
        let nodata = Event::new(EventKind::NoData, EventLevel::Warning, 0, 0, 0.0);
        b.observe(3, &nodata);
        b.observe(4, &nodata);
        assert_eq!(
            b.brief(),
            "alarms: 3 alert, 1 alarm (ch 17 alarm 1.23 mm/m), no data 2"
        );
        // A cleared channel and resumed data leave the counts.
        b.observe(
            2,
            &alarm(EventKind::AlarmCleared, n, a, 0.4, AlarmQuantity::Tilt),
        );
        b.observe(
            4,
            &Event::new(EventKind::DataResumed, EventLevel::Info, 0, 0, 0.0),
        );
        assert_eq!(b.counts(), ([2, 1, 0], 1));
        assert_eq!(
            b.summary(),
            "  alarm states now           alarms: 2 alert, 1 alarm (ch 17 alarm 1.23 mm/m), no data 1\n\
             \x20 raised or without data    4 no data; 6 alert 0.610 mm/m; 10 alert 0.610 mm/m; 17 alarm 1.23 mm/m\n"
        );
    }

    #[test]
    fn boards_of_workers_merge_and_a_site_without_alarms_says_nothing() {
        let mut a = AlarmBoard::new(vec![1, 2], true);
        let mut b = AlarmBoard::new(vec![1, 2], true);
        let (n, al) = (AlarmLevel::Normal, AlarmLevel::Alarm);
        b.observe(
            1,
            &alarm(EventKind::AlarmRaised, al, n, 1.5, AlarmQuantity::Tilt),
        );
        a.merge(&b);
        assert_eq!(a.brief(), "alarms: 1 alarm (ch 2 alarm 1.50 mm/m)");
        let mut empty = AlarmBoard::default();
        empty.merge(&a);
        assert_eq!(empty.counts(), ([0, 1, 0], 0));
        assert_eq!(AlarmBoard::new(vec![1], false).brief(), "");
        assert_eq!(AlarmBoard::new(vec![1], false).summary(), "");
    }

    #[test]
    fn values_keep_three_significant_digits() {
        assert_eq!(significant(1.234), "1.23");
        assert_eq!(significant(0.05123), "0.0512");
        assert_eq!(significant(152.4), "152");
    }
}
