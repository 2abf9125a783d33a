//! A monitoring site's state, as the overview shows it (docs/rerun-monitoring.md): each
//! channel's alarm state (from the `movement` stage's `alarm_level` and its no-data
//! events), the channels nearest their thresholds (ranked by the smoothed value over the
//! lowest threshold of their tilt rule), the thresholds to draw beside the change, and the
//! alarm events as sentences.

use std::collections::VecDeque;

use inclino_sdk::{AlarmLevel, AlarmQuantity, AlarmRule, AlarmUnit, EventKind, Flag, Monitoring};

/// Samples that do not move the sink's smoothing: the same the `movement` stage leaves
/// out of its decisions (docs/monitoring.md, "What is left out").
pub const EXCLUDED_FLAGS: u32 = Flag::MONITORING_EXCLUDED_BITS;

/// A channel whose smoothed value reaches this fraction of its lowest threshold gets its
/// own line in the overview's plot (and keeps it from then on).
pub const WATCH_FRACTION: f64 = 0.5;

/// What a channel's state is now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum State {
    /// No alarm is evaluated on it (no rule, or no `movement` stage).
    #[default]
    NotEvaluated,
    Level(AlarmLevel),
    /// No valid sample for the stage's `no_data_s` (or none yet).
    NoData,
}

impl State {
    pub fn name(self) -> &'static str {
        match self {
            State::NotEvaluated => "no rule",
            State::Level(l) => l.name(),
            State::NoData => "no data",
        }
    }

    /// Raised or without data: what an engineer must look at.
    pub fn needs_attention(self) -> bool {
        matches!(
            self,
            State::NoData
                | State::Level(AlarmLevel::Alert | AlarmLevel::Alarm | AlarmLevel::Action)
        )
    }
}

/// The colour of a state, the same in every view: traffic lights (green, yellow, orange,
/// red), grey without data, a pale blue where nothing is evaluated.
pub fn state_color(state: State) -> [u8; 3] {
    match state {
        State::Level(AlarmLevel::Normal) => [46, 160, 67],
        State::Level(AlarmLevel::Alert) => [242, 201, 0],
        State::Level(AlarmLevel::Alarm) => [245, 124, 0],
        State::Level(AlarmLevel::Action) => [214, 32, 32],
        State::NoData => [128, 128, 128],
        State::NotEvaluated => [120, 150, 190],
    }
}

/// The states in the order the overview counts them.
pub const STATES: [State; 6] = [
    State::Level(AlarmLevel::Normal),
    State::Level(AlarmLevel::Alert),
    State::Level(AlarmLevel::Alarm),
    State::Level(AlarmLevel::Action),
    State::NoData,
    State::NotEvaluated,
];

/// An angle given in an angular unit, in degrees (the inverse of `AlarmUnit::from_deg`).
pub fn to_deg(unit: AlarmUnit, v: f64) -> f64 {
    match unit {
        AlarmUnit::MmPerM => (v / 1000.0).atan().to_degrees(),
        AlarmUnit::Arcsec => v / inclino_sdk::alarm::ARCSEC_PER_DEG,
        _ => v,
    }
}

/// The moving median of a channel's change (tilt1, tilt2 since baseline, degrees) over its
/// last valid samples, as the `movement` stage decides on.
#[derive(Debug, Clone, Default)]
pub struct Smoother {
    window: VecDeque<[f64; 2]>,
}

impl Smoother {
    pub fn push(&mut self, samples: usize, change_deg: [f64; 2]) {
        if self.window.len() == samples {
            self.window.pop_front();
        }
        self.window.push_back(change_deg);
    }

    /// The medians of tilt1 and tilt2 change, degrees (NaN when empty).
    pub fn median(&self) -> [f64; 2] {
        let mut out = [f64::NAN; 2];
        for (k, o) in out.iter_mut().enumerate() {
            let mut v: Vec<f64> = self.window.iter().map(|d| d[k]).collect();
            if v.is_empty() {
                continue;
            }
            v.sort_by(f64::total_cmp);
            let n = v.len();
            *o = if n % 2 == 1 {
                v[n / 2]
            } else {
                0.5 * (v[n / 2 - 1] + v[n / 2])
            };
        }
        out
    }
}

/// The monitoring of a site, as the sink uses it.
#[derive(Debug, Clone)]
pub struct Watch {
    /// Per slot: the rule that ranks it (its tilt rule; else tilt1, tilt2, displacement).
    pub rule_of: Vec<Option<usize>>,
    pub rules: Vec<AlarmRule>,
    /// Per slot: `[[channels]] group` and gauge length.
    pub groups: Vec<Option<String>>,
    pub gauge_m: Vec<Option<f64>>,
    /// The unit the change is plotted in: the first tilt rule's (mm/m without one).
    pub unit: AlarmUnit,
}

impl Watch {
    /// For a site with alarm rules or baselines; `None` otherwise.
    pub fn new(m: &Monitoring, channels: usize) -> Option<Watch> {
        let has_baseline = m.channels.iter().any(|c| c.baseline.is_some());
        if m.alarms.is_empty() && !has_baseline {
            return None;
        }
        let order = [
            AlarmQuantity::Tilt,
            AlarmQuantity::Tilt1,
            AlarmQuantity::Tilt2,
            AlarmQuantity::Displacement,
        ];
        let rule_of = (0..channels as u32)
            .map(|slot| {
                order.iter().find_map(|q| {
                    m.alarms
                        .iter()
                        .position(|r| r.quantity == *q && r.slots.contains(&slot))
                })
            })
            .collect();
        let unit = m
            .alarms
            .iter()
            .find(|r| r.quantity == AlarmQuantity::Tilt)
            .or_else(|| m.alarms.iter().find(|r| r.unit.is_angle()))
            .map_or(AlarmUnit::MmPerM, |r| r.unit);
        Some(Watch {
            rule_of,
            rules: m.alarms.clone(),
            groups: (0..channels).map(|s| m.channel(s).group).collect(),
            gauge_m: (0..channels).map(|s| m.channel(s).gauge_length_m).collect(),
            unit,
        })
    }

    /// The groups in the order their first channel comes, with their slots.
    pub fn groups(&self) -> Vec<(String, Vec<usize>)> {
        let mut out: Vec<(String, Vec<usize>)> = Vec::new();
        for (slot, g) in self.groups.iter().enumerate() {
            let Some(g) = g else { continue };
            match out.iter_mut().find(|(name, _)| name == g) {
                Some((_, slots)) => slots.push(slot),
                None => out.push((g.clone(), vec![slot])),
            }
        }
        out
    }

    /// The tilt rules (resultant: what the change plots show) that cover any of `slots`,
    /// by index.
    pub fn tilt_rules_of(&self, slots: &[usize]) -> Vec<usize> {
        (0..self.rules.len())
            .filter(|&r| {
                self.rules[r].quantity == AlarmQuantity::Tilt
                    && slots
                        .iter()
                        .any(|s| self.rules[r].slots.contains(&(*s as u32)))
            })
            .collect()
    }

    /// The value the slot's ranking rule judges, in its unit, from the smoothed change.
    pub fn rule_value(&self, slot: usize, smoothed_deg: [f64; 2]) -> Option<(usize, f64)> {
        let r = (*self.rule_of.get(slot)?)?;
        let rule = &self.rules[r];
        let resultant = smoothed_deg[0].hypot(smoothed_deg[1]);
        let v = match rule.quantity {
            AlarmQuantity::Tilt => rule.unit.from_deg(resultant),
            AlarmQuantity::Tilt1 => rule.unit.from_deg(smoothed_deg[0].abs()),
            AlarmQuantity::Tilt2 => rule.unit.from_deg(smoothed_deg[1].abs()),
            AlarmQuantity::Displacement => {
                self.gauge_m[slot].map_or(f64::NAN, |g| g * AlarmUnit::MmPerM.from_deg(resultant))
            }
            AlarmQuantity::Rate => f64::NAN,
        };
        Some((r, v))
    }

    /// A threshold of a tilt rule in the plotted unit.
    pub fn plotted(&self, rule: usize, threshold: f64) -> f64 {
        self.unit.from_deg(to_deg(self.rules[rule].unit, threshold))
    }
}

/// The lowest threshold a rule configures (what "how near" is measured against).
pub fn lowest_threshold(rule: &AlarmRule) -> Option<f64> {
    rule.thresholds.iter().flatten().copied().next()
}

/// One channel in the ranking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Near {
    pub slot: usize,
    pub rule: usize,
    /// The smoothed value, in the rule's unit.
    pub value: f64,
    /// `value` over the rule's lowest threshold.
    pub ratio: f64,
    pub state: State,
}

/// The channels by how near they are to their thresholds: raised levels first (highest
/// first), then by value over the lowest threshold, largest first; channels without a
/// value or without data come last (ties by slot, so the order is stable).
pub fn rank(mut near: Vec<Near>) -> Vec<Near> {
    let key = |n: &Near| match n.state {
        State::Level(l) if n.ratio.is_finite() => (2, l as u32),
        _ if n.ratio.is_finite() => (1, 0),
        _ => (0, 0),
    };
    near.sort_by(|a, b| {
        key(b)
            .cmp(&key(a))
            .then(
                b.ratio
                    .partial_cmp(&a.ratio)
                    .unwrap_or(std::cmp::Ordering::Equal),
            )
            .then(a.slot.cmp(&b.slot))
    });
    near
}

/// A value to three significant digits.
pub fn significant(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return format!("{v}");
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

/// Normal channels the state table lists after the raised ones: the nearest their
/// lowest threshold.
pub const NEAREST_NORMAL_ROWS: usize = 5;

/// The overview's state table (markdown): the count per state, the channels without
/// data, the raised channels (worst first, at most `rows`), then the normal channels
/// nearest their lowest threshold.
pub fn table(
    watch: &Watch,
    ids: &[u32],
    counts: &[usize; STATES.len()],
    no_data: &[u32],
    ranked: &[Near],
    rows: usize,
) -> String {
    let mut out = String::new();
    let summary: Vec<String> = STATES
        .iter()
        .zip(counts)
        .filter(|(s, n)| **n > 0 || matches!(s, State::Level(_)))
        .map(|(s, n)| {
            if s.needs_attention() && *n > 0 {
                format!("**{n} {}**", s.name())
            } else {
                format!("{n} {}", s.name())
            }
        })
        .collect();
    out.push_str(&format!(
        "### {} channels: {}\n\n",
        ids.len(),
        summary.join(" · ")
    ));
    if !no_data.is_empty() {
        let listed: Vec<String> = no_data.iter().take(12).map(|id| id.to_string()).collect();
        out.push_str(&format!(
            "**No data:** ch {}{}\n\n",
            listed.join(", "),
            if no_data.len() > 12 { ", ..." } else { "" }
        ));
    }
    let raised: Vec<&Near> = ranked
        .iter()
        .filter(|n| matches!(n.state, State::Level(l) if l != AlarmLevel::Normal))
        .collect();
    let normal: Vec<&Near> = ranked
        .iter()
        .filter(|n| n.state == State::Level(AlarmLevel::Normal) && n.ratio.is_finite())
        .take(NEAREST_NORMAL_ROWS)
        .collect();
    let mut rank = 0;
    let mut section = |out: &mut String, title: String, list: &[&Near]| {
        out.push_str(&format!("{title}\n\n"));
        out.push_str("| # | ch | group | state | smoothed | thresholds | of lowest |\n");
        out.push_str("|---|---|---|---|---|---|---|\n");
        for n in list {
            rank += 1;
            out.push_str(&row(watch, ids, rank, n));
        }
        out.push('\n');
    };
    if !raised.is_empty() {
        let more = raised.len().saturating_sub(rows);
        let title = if more > 0 {
            format!("**Raised, worst first** (the first {rows}; {more} more)")
        } else {
            "**Raised, worst first**".to_string()
        };
        section(&mut out, title, &raised[..raised.len().min(rows)]);
    }
    if !normal.is_empty() {
        section(
            &mut out,
            "**Normal, nearest their lowest threshold**".to_string(),
            &normal,
        );
    }
    out
}

/// One channel's row of the state table.
fn row(watch: &Watch, ids: &[u32], rank: usize, n: &Near) -> String {
    let rule = &watch.rules[n.rule];
    let thresholds: Vec<String> = rule
        .thresholds
        .iter()
        .flatten()
        .map(|t| significant(*t))
        .collect();
    let state = if n.state.needs_attention() {
        format!("**{}**", n.state.name().to_uppercase())
    } else {
        n.state.name().to_string()
    };
    let bar = if n.ratio.is_finite() {
        let cells = (n.ratio * 10.0).round().clamp(0.0, 10.0) as usize;
        // ASCII: the viewer's fonts have no block glyphs (they drew as empty boxes).
        format!(
            "`{}{}` {:.0} %",
            "#".repeat(cells),
            ".".repeat(10 - cells),
            100.0 * n.ratio
        )
    } else {
        String::new()
    };
    // The quantity is named where it is not the resultant tilt (the usual rule).
    let quantity = match rule.quantity {
        AlarmQuantity::Tilt => String::new(),
        q => format!("{} ", q.name()),
    };
    format!(
        "| {rank} | {} | {} | {state} | {quantity}{} {} | {} {} | {bar} |\n",
        ids[n.slot],
        watch.groups[n.slot].as_deref().unwrap_or(""),
        significant(n.value),
        rule.unit.symbol(),
        thresholds.join(" / "),
        rule.unit.symbol(),
    )
}

/// An alarm event of the `movement` stage as a sentence: `alarm, tilt 1.23 mm/m >= 1.00
/// mm/m (was alert)`; `None` for other kinds.
pub fn describe_event(kind: EventKind, v: &[f64]) -> Option<String> {
    match kind {
        EventKind::AlarmRaised | EventKind::AlarmLevelChanged | EventKind::AlarmCleared => {
            let name = |x: f64| AlarmLevel::from_value(x).map_or("?", |l| l.name());
            let (to, from) = (name(v[0]), name(v[1]));
            let rising = v[0] > v[1];
            let quantity = AlarmQuantity::from_value(v[4]).map_or("?", |q| q.name());
            let unit = AlarmUnit::from_value(v[5]).map_or("", |u| u.symbol());
            Some(format!(
                "{to}, {quantity} {} {unit} {} {} {unit} (was {from})",
                significant(v[2]),
                if rising { ">=" } else { "<" },
                significant(v[3]),
            ))
        }
        EventKind::NoData => Some(format!(
            "no valid sample for {:.0} s (limit {:.0} s)",
            v[1], v[2]
        )),
        EventKind::DataResumed => Some(format!("after {:.0} s without a valid sample", v[0])),
        EventKind::AlarmAcknowledged => Some(format!(
            "{} acknowledged (journal entry {})",
            AlarmLevel::from_value(v[0]).map_or("?", |l| l.name()),
            v[1]
        )),
        _ => None,
    }
}

/// Whether an event belongs in the overview's alarm log.
pub fn is_alarm_event(kind: EventKind) -> bool {
    matches!(
        kind,
        EventKind::AlarmRaised
            | EventKind::AlarmLevelChanged
            | EventKind::AlarmCleared
            | EventKind::NoData
            | EventKind::DataResumed
            | EventKind::AlarmAcknowledged
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::ChannelMonitoring;

    fn rule(slots: Vec<u32>, q: AlarmQuantity, unit: AlarmUnit, t: [Option<f64>; 3]) -> AlarmRule {
        AlarmRule {
            line: 1,
            slots,
            quantity: q,
            unit,
            thresholds: t,
            persistence_s: 0.0,
            hysteresis: 0.1,
        }
    }

    fn near(slot: usize, ratio: f64, state: State) -> Near {
        Near {
            slot,
            rule: 0,
            value: ratio,
            ratio,
            state,
        }
    }

    #[test]
    fn raised_channels_come_first_then_the_nearest_their_threshold() {
        let (n, a, al) = (
            State::Level(AlarmLevel::Normal),
            State::Level(AlarmLevel::Alert),
            State::Level(AlarmLevel::Alarm),
        );
        let got: Vec<usize> = rank(vec![
            near(0, 0.2, n),
            near(1, f64::NAN, State::NoData),
            near(2, 0.9, n),
            // Still in alert while its smoothed value fell under the threshold (hysteresis).
            near(3, 0.95, a),
            near(4, 2.5, al),
            near(5, 0.9, n),
            near(6, 1.2, a),
        ])
        .iter()
        .map(|n| n.slot)
        .collect();
        assert_eq!(got, vec![4, 6, 3, 2, 5, 0, 1]);
    }

    #[test]
    fn state_colours_are_distinct_traffic_lights() {
        for (i, a) in STATES.iter().enumerate() {
            for b in &STATES[i + 1..] {
                assert_ne!(state_color(*a), state_color(*b), "{a:?} {b:?}");
            }
        }
        let [r, g, _] = state_color(State::Level(AlarmLevel::Normal));
        assert!(g > r, "normal is green");
        let [r, g, b] = state_color(State::Level(AlarmLevel::Action));
        assert!(r > 200 && g < 60 && b < 60, "action is red");
        let [r, g, b] = state_color(State::NoData);
        assert!(r == g && g == b, "no data is grey");
    }

    #[test]
    fn the_ranking_rule_is_the_tilt_rule_and_values_are_in_its_unit() {
        let m = Monitoring {
            channels: vec![
                ChannelMonitoring {
                    group: Some("north".into()),
                    ..Default::default()
                },
                ChannelMonitoring {
                    group: Some("south".into()),
                    gauge_length_m: Some(2.0),
                    ..Default::default()
                },
                ChannelMonitoring {
                    group: Some("north".into()),
                    ..Default::default()
                },
            ],
            alarms: vec![
                rule(
                    vec![0, 1],
                    AlarmQuantity::Rate,
                    AlarmUnit::MmPerMPerDay,
                    [Some(0.5), None, None],
                ),
                rule(
                    vec![1],
                    AlarmQuantity::Displacement,
                    AlarmUnit::Mm,
                    [Some(1.0), None, None],
                ),
                rule(
                    vec![0, 2],
                    AlarmQuantity::Tilt,
                    AlarmUnit::Arcsec,
                    [Some(100.0), Some(200.0), None],
                ),
            ],
        };
        let w = Watch::new(&m, 3).unwrap();
        assert_eq!(w.rule_of, vec![Some(2), Some(1), Some(2)]);
        assert_eq!(w.unit, AlarmUnit::Arcsec);
        assert_eq!(
            w.groups(),
            vec![
                ("north".to_string(), vec![0, 2]),
                ("south".to_string(), vec![1])
            ]
        );
        assert_eq!(w.tilt_rules_of(&[1]), Vec::<usize>::new());
        assert_eq!(w.tilt_rules_of(&[1, 2]), vec![2]);
        // 3 and 4 arcsec of change: 5 arcsec resultant.
        let d = [3.0 / 3600.0, 4.0 / 3600.0];
        let (r, v) = w.rule_value(0, d).unwrap();
        assert_eq!(r, 2);
        assert!((v - 5.0).abs() < 1e-9, "{v}");
        // Displacement over 2 m: 2 x 1000 tan(5 arcsec) mm.
        let (_, v) = w.rule_value(1, d).unwrap();
        let want = 2.0 * 1000.0 * (5.0f64 / 3600.0).to_radians().tan();
        assert!((v - want).abs() < 1e-12, "{v} vs {want}");
        assert!((w.plotted(2, 100.0) - 100.0).abs() < 1e-9);
        // mm/m round trip.
        assert!((AlarmUnit::MmPerM.from_deg(to_deg(AlarmUnit::MmPerM, 1.5)) - 1.5).abs() < 1e-12);
        assert!(Watch::new(&Monitoring::default(), 3).is_none());
    }

    #[test]
    fn the_smoother_takes_the_median_of_its_last_samples() {
        let mut s = Smoother::default();
        assert!(s.median()[0].is_nan());
        for (k, x) in [1.0, 100.0, 2.0, 3.0, 4.0].iter().enumerate() {
            s.push(3, [*x, -(k as f64)]);
        }
        // The last three: 2, 3, 4 (the spike of 100 has left).
        assert_eq!(s.median(), [3.0, -3.0]);
        s.push(3, [50.0, 0.0]);
        assert_eq!(s.median(), [4.0, -3.0]);
    }

    #[test]
    fn alarm_events_read_as_sentences() {
        let raised = [2.0, 1.0, 1.234, 1.0, 1.0, 3.0];
        assert_eq!(
            describe_event(EventKind::AlarmLevelChanged, &raised).unwrap(),
            "alarm, tilt 1.23 mm/m >= 1.00 mm/m (was alert)"
        );
        let cleared = [0.0, 1.0, 0.41, 0.45, 1.0, 3.0];
        assert_eq!(
            describe_event(EventKind::AlarmCleared, &cleared).unwrap(),
            "normal, tilt 0.410 mm/m < 0.450 mm/m (was alert)"
        );
        assert_eq!(
            describe_event(EventKind::NoData, &[100.0, 1830.0, 1800.0]).unwrap(),
            "no valid sample for 1830 s (limit 1800 s)"
        );
        assert!(describe_event(EventKind::Spike, &[0.0; 6]).is_none());
    }

    #[test]
    fn the_table_leads_with_the_counts_and_lists_the_nearest() {
        let m = Monitoring {
            channels: vec![ChannelMonitoring::default(); 3],
            alarms: vec![rule(
                vec![0, 1, 2],
                AlarmQuantity::Tilt,
                AlarmUnit::MmPerM,
                [Some(0.5), Some(1.0), Some(2.0)],
            )],
        };
        let w = Watch::new(&m, 3).unwrap();
        let ranked = rank(vec![
            near(0, 0.3, State::Level(AlarmLevel::Normal)),
            near(1, 2.4, State::Level(AlarmLevel::Alarm)),
            near(2, f64::NAN, State::NoData),
        ]);
        let t = table(&w, &[7, 8, 9], &[1, 0, 1, 0, 1, 0], &[9], &ranked, 2);
        let lines: Vec<&str> = t.lines().filter(|l| !l.is_empty()).collect();
        assert_eq!(
            lines[0],
            "### 3 channels: 1 normal · 0 alert · **1 alarm** · 0 action · **1 no data**"
        );
        assert_eq!(lines[1], "**No data:** ch 9");
        assert_eq!(lines[2], "**Raised, worst first**");
        assert_eq!(
            lines[5],
            "| 1 | 8 |  | **ALARM** | 2.40 mm/m | 0.500 / 1.00 / 2.00 mm/m | `##########` 240 % |"
        );
        assert_eq!(lines[6], "**Normal, nearest their lowest threshold**");
        assert_eq!(
            lines[9],
            "| 2 | 7 |  | normal | 0.300 mm/m | 0.500 / 1.00 / 2.00 mm/m | `###.......` 30 % |"
        );
        assert_eq!(lines.len(), 10, "{t}");
        // More raised channels than rows: the first `rows`, and how many more.
        let many: Vec<Near> = (0..3)
            .map(|s| near(s, 1.0 + s as f64, State::Level(AlarmLevel::Alert)))
            .collect();
        let t = table(&w, &[7, 8, 9], &[0, 3, 0, 0, 0, 0], &[], &rank(many), 2);
        assert!(
            t.contains("**Raised, worst first** (the first 2; 1 more)"),
            "{t}"
        );
        assert!(
            t.contains("| 1 | 9 |") && t.contains("| 2 | 8 |") && !t.contains("| 3 |"),
            "{t}"
        );
    }
}
