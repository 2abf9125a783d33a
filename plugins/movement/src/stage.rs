//! The movement stage: per channel slot a baseline, moving medians of the change, a rate
//! window and a state per alarm rule, all allocated at build.

use inclino_sdk::model::wrap_360;
use inclino_sdk::{Access, Columns};
use inclino_sdk::{
    AlarmLevel, AlarmQuantity, AlarmRule, AlarmUnit, Batch, BuildError, ChannelBaseline, Event,
    EventKind, EventLevel, Flag, SiteContext, Stage, StageError, StagePlugin,
};
use serde::Deserialize;

use crate::rate::RateWindow;
use crate::rule::{RuleState, Transition};
use crate::smoothing::MedianWindow;

/// Samples that never move the smoothing (their change is still computed and shown):
/// failed, saturated, stuck or spiking readings, a time going back, a |g| that is wrong,
/// a magnetic anomaly (docs/monitoring.md, "What is left out").
pub const EXCLUDED_FLAGS: u32 = Flag::MONITORING_EXCLUDED_BITS;

/// The largest moving-median window: a few minutes at 10 Hz.
pub const MAX_SMOOTHING_SAMPLES: u32 = 4001;

/// `[[stages]] type = "movement"`. Every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovementConfig {
    /// Valid samples the moving median is taken over (odd). Alarm decisions wait until
    /// a channel has this many.
    #[serde(default = "default_smoothing_samples")]
    pub smoothing_samples: u32,
    /// A channel without a valid sample for this long (data time) is in the no-data
    /// state; 0 turns it off.
    #[serde(default = "default_no_data_s")]
    pub no_data_s: f64,
    /// The span the rate of change is fitted over, s.
    #[serde(default = "default_rate_window_s")]
    pub rate_window_s: f64,
    /// A point of the rate fit every this many seconds of data.
    #[serde(default = "default_rate_step_s")]
    pub rate_step_s: f64,
    /// Remove the structure's thermal tilt where the baseline has a coefficient.
    #[serde(default = "default_thermal")]
    pub thermal: bool,
}

fn default_smoothing_samples() -> u32 {
    61
}
fn default_no_data_s() -> f64 {
    600.0
}
fn default_rate_window_s() -> f64 {
    21_600.0
}
fn default_rate_step_s() -> f64 {
    60.0
}
fn default_thermal() -> bool {
    true
}

impl Default for MovementConfig {
    fn default() -> Self {
        Self {
            smoothing_samples: default_smoothing_samples(),
            no_data_s: default_no_data_s(),
            rate_window_s: default_rate_window_s(),
            rate_step_s: default_rate_step_s(),
            thermal: default_thermal(),
        }
    }
}

/// One channel slot.
#[derive(Debug, Clone)]
struct Channel {
    id: u32,
    baseline: Option<ChannelBaseline>,
    /// Added to the direction in the sensor frame: the installation azimuth, or 0.
    direction_offset_deg: f64,
    gauge_length_m: Option<f64>,
    smoothed: [MedianWindow; 2],
    rate: RateWindow,
    /// Indices into `MovementStage::rules` and `states`, this channel's.
    rules: Vec<(usize, usize)>,
    last_valid_t_s: f64,
    in_no_data: bool,
}

pub struct MovementStage {
    channels: Vec<Channel>,
    rules: Vec<AlarmRule>,
    states: Vec<RuleState>,
    scratch: Vec<f64>,
    no_data_s: f64,
    thermal: bool,
    /// The newest data time seen, s (the no-data clock).
    site_t_s: f64,
    /// Slots this pipeline takes (no-data is judged only for them).
    takes: Vec<bool>,
}

fn bad(key: &'static str, reason: String) -> BuildError {
    BuildError::BadOption {
        stage: MovementStage::TYPE,
        key,
        reason,
    }
}

fn missing(what: String) -> BuildError {
    BuildError::MissingInput {
        stage: MovementStage::TYPE,
        what,
    }
}

impl StagePlugin for MovementStage {
    const TYPE: &'static str = "movement";
    /// The change of the tilts since the baseline.
    const ACCESS: Access = Access {
        reads: &[Columns::Tilts],
        writes: &[Columns::Movement],
    };
    type Config = MovementConfig;

    fn build(config: MovementConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let MovementConfig {
            smoothing_samples,
            no_data_s,
            rate_window_s,
            rate_step_s,
            thermal,
        } = config;
        if smoothing_samples % 2 == 0 || !(1..=MAX_SMOOTHING_SAMPLES).contains(&smoothing_samples) {
            return Err(bad(
                "smoothing_samples",
                format!("{smoothing_samples} is not an odd number in 1..={MAX_SMOOTHING_SAMPLES}"),
            ));
        }
        if !(no_data_s.is_finite() && no_data_s >= 0.0) {
            return Err(bad(
                "no_data_s",
                format!("{no_data_s} is not a duration in s (0 turns it off)"),
            ));
        }
        if !(rate_step_s.is_finite() && rate_step_s > 0.0) {
            return Err(bad(
                "rate_step_s",
                format!("{rate_step_s} is not a positive duration in s"),
            ));
        }
        if !(rate_window_s.is_finite() && rate_window_s >= 3.0 * rate_step_s)
            || rate_window_s / rate_step_s > 100_000.0
        {
            return Err(bad(
                "rate_window_s",
                format!(
                    "{rate_window_s} is not between 3 and 100000 rate steps of {rate_step_s} s"
                ),
            ));
        }
        let monitoring = &site.monitoring;
        if site
            .channels
            .iter()
            .enumerate()
            .all(|(slot, _)| monitoring.channel(slot).baseline.is_none())
        {
            return Err(missing(
                "a baseline: give the site one (`[site] baseline = \"baseline.toml\"`, made by \
                 `inclino baseline`)"
                    .into(),
            ));
        }
        let mut channels: Vec<Channel> = site
            .channels
            .iter()
            .enumerate()
            .map(|(slot, c)| {
                let m = monitoring.channel(slot);
                Channel {
                    id: c.id,
                    baseline: m.baseline,
                    direction_offset_deg: c.installation_azimuth_deg.unwrap_or(0.0),
                    gauge_length_m: m.gauge_length_m,
                    smoothed: [
                        MedianWindow::new(smoothing_samples as usize),
                        MedianWindow::new(smoothing_samples as usize),
                    ],
                    rate: RateWindow::new(rate_window_s, rate_step_s),
                    rules: Vec::new(),
                    last_valid_t_s: f64::NAN,
                    in_no_data: false,
                }
            })
            .collect();
        let mut states = Vec::new();
        for (r, rule) in monitoring.alarms.iter().enumerate() {
            for &slot in &rule.slots {
                let Some(channel) = channels.get_mut(slot as usize) else {
                    return Err(missing(format!(
                        "channel slot {slot} of the alarm rule at line {}",
                        rule.line
                    )));
                };
                let id = site.channels[slot as usize].id;
                if channel.baseline.is_none() {
                    return Err(missing(format!(
                        "a baseline for channel {id} (the alarm rule at line {} watches it)",
                        rule.line
                    )));
                }
                if rule.quantity == AlarmQuantity::Displacement && channel.gauge_length_m.is_none()
                {
                    return Err(missing(format!(
                        "`gauge_length_m` on channel {id} (the displacement rule at line {} \
                         watches it)",
                        rule.line
                    )));
                }
                channel.rules.push((r, states.len()));
                states.push(RuleState::default());
            }
        }
        let takes = (0..site.channels.len() as u32)
            .map(|s| site.share.takes(s))
            .collect();
        Ok(Box::new(MovementStage {
            channels,
            rules: monitoring.alarms.clone(),
            states,
            scratch: vec![0.0; smoothing_samples as usize],
            no_data_s,
            thermal,
            site_t_s: f64::NAN,
            takes,
        }))
    }
}

/// The change since baseline of one sample, degrees (NaN where it cannot be computed).
fn change_deg(base: &ChannelBaseline, thermal: bool, tilt_deg: [f64; 2], temp_c: f64) -> [f64; 2] {
    let mut d = [
        tilt_deg[0] - base.tilt1_deg + base.carried_tilt1_deg,
        tilt_deg[1] - base.tilt2_deg + base.carried_tilt2_deg,
    ];
    if thermal && let Some(th) = base.thermal {
        // Without a temperature the structure's thermal part is unknown: no change, not
        // a wrong one.
        let dt = temp_c - th.reference_temp_c;
        d[0] -= th.tilt1_deg_per_c * dt;
        d[1] -= th.tilt2_deg_per_c * dt;
    }
    d
}

impl MovementStage {
    /// The value a rule judges, in its unit, from the smoothed change.
    fn rule_value(
        rule: &AlarmRule,
        smoothed: [f64; 2],
        rate_deg_per_day: f64,
        gauge_m: Option<f64>,
    ) -> f64 {
        let resultant = smoothed[0].hypot(smoothed[1]);
        match rule.quantity {
            AlarmQuantity::Tilt => rule.unit.from_deg(resultant),
            AlarmQuantity::Tilt1 => rule.unit.from_deg(smoothed[0].abs()),
            AlarmQuantity::Tilt2 => rule.unit.from_deg(smoothed[1].abs()),
            AlarmQuantity::Displacement => {
                gauge_m.map_or(f64::NAN, |g| g * AlarmUnit::MmPerM.from_deg(resultant))
            }
            AlarmQuantity::Rate => rule.unit.from_deg(rate_deg_per_day),
        }
    }

    fn alarm_event(
        rule: &AlarmRule,
        tr: Transition,
        value: f64,
        (channel, seq, t_s): (u32, u64, f64),
    ) -> Event {
        let kind = match (tr.from, tr.to) {
            (AlarmLevel::Normal, _) => EventKind::AlarmRaised,
            (_, AlarmLevel::Normal) => EventKind::AlarmCleared,
            _ => EventKind::AlarmLevelChanged,
        };
        let level = match tr.to {
            AlarmLevel::Normal => EventLevel::Info,
            AlarmLevel::Alert => EventLevel::Warning,
            AlarmLevel::Alarm | AlarmLevel::Action => EventLevel::Error,
        };
        Event::new(kind, level, channel, seq, t_s).with_values(&[
            f64::from(tr.to as u32),
            f64::from(tr.from as u32),
            value,
            tr.threshold,
            f64::from(rule.quantity as u32),
            f64::from(rule.unit as u32),
        ])
    }

    /// Channels this pipeline takes that gave no valid sample for `no_data_s` of the
    /// site's data time.
    fn check_no_data(&mut self, batch: &mut Batch) {
        if self.no_data_s <= 0.0 || !self.site_t_s.is_finite() {
            return;
        }
        for (slot, c) in self.channels.iter_mut().enumerate() {
            if !self.takes[slot] || c.in_no_data || c.baseline.is_none() {
                continue;
            }
            if c.last_valid_t_s.is_nan() {
                // Never valid: counted from when the site was first heard.
                c.last_valid_t_s = self.site_t_s;
                continue;
            }
            let silent_s = self.site_t_s - c.last_valid_t_s;
            if silent_s > self.no_data_s {
                c.in_no_data = true;
                let at_s = c.last_valid_t_s + self.no_data_s;
                let e = Event::new(EventKind::NoData, EventLevel::Warning, c.id, 0, at_s)
                    .with_values(&[c.last_valid_t_s, silent_s, self.no_data_s]);
                batch.push_event(e);
            }
        }
    }
}

impl Stage for MovementStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        for i in 0..batch.len() {
            let slot = batch.slot[i];
            let Some(c) = self.channels.get_mut(slot as usize) else {
                return Err(StageError::UnknownSlot {
                    stage: Self::TYPE,
                    slot,
                });
            };
            let t_s = batch.t_s[i];
            if t_s.is_finite() && (self.site_t_s.is_nan() || t_s > self.site_t_s) {
                self.site_t_s = t_s;
            }
            let r = &mut batch.results;
            let Some(base) = c.baseline else {
                continue;
            };
            let d = change_deg(
                &base,
                self.thermal,
                [r.tilt1_deg[i], r.tilt2_deg[i]],
                batch.temp_c[i],
            );
            let resultant = d[0].hypot(d[1]);
            r.tilt1_change_deg[i] = d[0];
            r.tilt2_change_deg[i] = d[1];
            r.tilt_change_deg[i] = resultant;
            r.tilt_change_direction_deg[i] = if resultant > 0.0 {
                wrap_360(d[1].atan2(d[0]).to_degrees() + c.direction_offset_deg)
            } else {
                f64::NAN
            };
            r.displacement_mm[i] = c
                .gauge_length_m
                .map_or(f64::NAN, |g| g * AlarmUnit::MmPerM.from_deg(resultant));
            let valid =
                d[0].is_finite() && d[1].is_finite() && batch.flags[i] & EXCLUDED_FLAGS == 0;
            if valid {
                // A silence that began and ended inside one batch is seen on arrival.
                if !c.in_no_data && self.no_data_s > 0.0 && t_s - c.last_valid_t_s > self.no_data_s
                {
                    let at_s = c.last_valid_t_s + self.no_data_s;
                    let e = Event::new(EventKind::NoData, EventLevel::Warning, c.id, 0, at_s)
                        .with_values(&[c.last_valid_t_s, t_s - c.last_valid_t_s, self.no_data_s]);
                    batch.push_event(e);
                    c.in_no_data = true;
                }
                if c.in_no_data {
                    c.in_no_data = false;
                    let e = Event::new(
                        EventKind::DataResumed,
                        EventLevel::Info,
                        batch.channel[i],
                        batch.seq[i],
                        t_s,
                    )
                    .with_values(&[t_s - c.last_valid_t_s]);
                    batch.push_event(e);
                }
                c.last_valid_t_s = t_s;
                c.smoothed[0].push(d[0]);
                c.smoothed[1].push(d[1]);
            }
            let smoothed = [
                c.smoothed[0].median(&mut self.scratch),
                c.smoothed[1].median(&mut self.scratch),
            ];
            if valid {
                c.rate.observe(t_s, smoothed);
            }
            let rate_deg_per_day = c.rate.deg_per_day();
            batch.results.tilt_change_rate_deg_per_day[i] = rate_deg_per_day;
            if c.rules.is_empty() {
                continue;
            }
            let mut level = AlarmLevel::Normal;
            let ready = c.smoothed[0].is_full();
            for &(rule_index, state_index) in &c.rules {
                let state = &mut self.states[state_index];
                let rule = &self.rules[rule_index];
                if valid && ready {
                    let value =
                        Self::rule_value(rule, smoothed, rate_deg_per_day, c.gauge_length_m);
                    if value.is_finite()
                        && let Some(tr) = state.observe(rule, t_s, value)
                    {
                        let e = Self::alarm_event(
                            rule,
                            tr,
                            value,
                            (batch.channel[i], batch.seq[i], t_s),
                        );
                        batch.push_event(e);
                    }
                }
                level = level.max(state.level);
            }
            batch.results.alarm_level[i] = f64::from(level as u32);
        }
        self.check_no_data(batch);
        Ok(())
    }

    /// Each channel's alarm state, so a restarted pipeline raises nothing twice:
    /// `movement/1 <in no-data 0|1> <last valid t_s> <quantity>=<rule state> ...`.
    fn learned(&self, out: &mut Vec<(u32, String)>) {
        for (slot, c) in self.channels.iter().enumerate() {
            if c.baseline.is_none() {
                continue;
            }
            let mut line = format!(
                "{STATE_VERSION} {} {:?}",
                u8::from(c.in_no_data),
                c.last_valid_t_s
            );
            for &(rule_index, state_index) in &c.rules {
                line.push(' ');
                line.push_str(self.rules[rule_index].quantity.name());
                line.push('=');
                self.states[state_index].freeze(&mut line);
            }
            out.push((slot as u32, line));
        }
    }

    /// Takes back a line of `learned`; a rule the site no longer has is passed over (a
    /// changed site starts that rule at normal), a line it cannot read is an error.
    fn restore(&mut self, slot: u32, line: &str) -> Result<(), String> {
        let c = self
            .channels
            .get_mut(slot as usize)
            .ok_or_else(|| format!("channel slot {slot} is not in the site"))?;
        let mut cells = line.split(' ');
        if cells.next() != Some(STATE_VERSION) {
            return Err(format!("`{line}` does not start with `{STATE_VERSION}`"));
        }
        let in_no_data = match cells.next() {
            Some("0") => false,
            Some("1") => true,
            other => return Err(format!("`{line}`: no-data state {other:?} is not 0 or 1")),
        };
        let last_valid_t_s = cells
            .next()
            .and_then(|c| c.parse::<f64>().ok())
            .ok_or_else(|| format!("`{line}`: no last valid time"))?;
        let mut restored = Vec::new();
        for cell in cells {
            let (quantity, state) = cell
                .split_once('=')
                .ok_or_else(|| format!("`{line}`: `{cell}` is not quantity=state"))?;
            let quantity = AlarmQuantity::from_name(quantity)
                .ok_or_else(|| format!("`{line}`: `{quantity}` is not a quantity"))?;
            restored.push((quantity, RuleState::thaw(state)?));
        }
        c.in_no_data = in_no_data;
        c.last_valid_t_s = last_valid_t_s;
        for &(rule_index, state_index) in &c.rules {
            let q = self.rules[rule_index].quantity;
            if let Some((_, state)) = restored.iter().find(|(rq, _)| *rq == q) {
                self.states[state_index] = *state;
            }
        }
        Ok(())
    }
}

/// The first word of a checkpoint line: the layout's version.
const STATE_VERSION: &str = "movement/1";

#[cfg(test)]
mod tests {
    //! The stage on tilts as `orientation` leaves them: a channel settling through its
    //! levels, seen whole and seen by two pipelines with a checkpoint between them.

    use super::*;
    use inclino_sdk::{ChannelContext, ChannelMonitoring, Monitoring, RawInput};

    fn site(slots: usize) -> SiteContext {
        let base = ChannelBaseline {
            tilt1_deg: 0.1,
            tilt2_deg: -0.2,
            carried_tilt1_deg: 0.0,
            carried_tilt2_deg: 0.0,
            thermal: None,
        };
        SiteContext {
            channels: (0..slots)
                .map(|i| ChannelContext {
                    id: 10 + i as u32,
                    sensor_path: "synthetic".into(),
                    sensor: Default::default(),
                    installation_azimuth_deg: None,
                    uncertainty: Default::default(),
                })
                .collect(),
            monitoring: Monitoring {
                channels: vec![
                    ChannelMonitoring {
                        baseline: Some(base),
                        ..Default::default()
                    };
                    slots
                ],
                alarms: vec![AlarmRule {
                    line: 1,
                    slots: (0..slots as u32).collect(),
                    quantity: AlarmQuantity::Tilt,
                    unit: AlarmUnit::MmPerM,
                    thresholds: [Some(0.5), Some(1.0), Some(2.0)],
                    persistence_s: 30.0,
                    hysteresis: 0.1,
                }],
            },
            ..Default::default()
        }
    }

    /// Samples of `slots` channels every second from `from` to `to`: channel `k` settles
    /// by `k + 1` x 0.2 mm/m a minute from t = 60 s, with a small alternating wobble.
    fn batch(slots: usize, from: u64, to: u64) -> Batch {
        let mut b = Batch::with_capacity(((to - from) as usize) * slots);
        for k in from..to {
            for slot in 0..slots {
                let t = k as f64;
                let mm_per_m = ((t - 60.0).max(0.0) / 60.0) * 0.2 * (slot as f64 + 1.0)
                    + if k % 2 == 0 { 0.01 } else { -0.01 };
                b.push(&RawInput {
                    slot: slot as u32,
                    channel: 10 + slot as u32,
                    seq: k,
                    t_s: t,
                    temp_c: 20.0,
                    accel: [f64::NAN; 3],
                    mag: [f64::NAN; 3],
                    gyro: [f64::NAN; 3],
                    flags: 0,
                });
                let i = b.len() - 1;
                b.results.tilt1_deg[i] = 0.1 + (mm_per_m / 1000.0).atan().to_degrees();
                b.results.tilt2_deg[i] = -0.2;
            }
        }
        b
    }

    fn build(slots: usize) -> Box<dyn Stage> {
        let config = MovementConfig {
            smoothing_samples: 11,
            ..Default::default()
        };
        MovementStage::build(config, &site(slots)).unwrap()
    }

    fn alarms(b: &Batch) -> Vec<(u32, u64, EventKind, f64)> {
        b.events
            .iter()
            .filter(|e| e.kind != EventKind::NoData)
            .map(|e| (e.channel, e.seq, e.kind, e.values[0]))
            .collect()
    }

    #[test]
    fn a_checkpoint_carries_the_levels_so_nothing_is_raised_twice() {
        let slots = 3;
        let mut whole = build(slots);
        let mut all = batch(slots, 0, 1200);
        whole.process(&mut all).unwrap();
        let every = alarms(&all);
        assert!(every.len() >= 6, "the settlement raises levels: {every:?}");

        // The same data in two pipelines: the first stops at t = 400 s (levels raised),
        // its state goes through text to the second.
        let mut first = build(slots);
        let mut a = batch(slots, 0, 400);
        first.process(&mut a).unwrap();
        let mut lines = Vec::new();
        first.learned(&mut lines);
        assert_eq!(lines.len(), slots);
        let mut second = build(slots);
        for (slot, line) in &lines {
            second.restore(*slot, line).unwrap();
        }
        // As a resumed pipeline does: a warm-up of the last samples before the mark
        // (unpublished) refills the medians, then the new data.
        let mut warm = batch(slots, 380, 400);
        second.process(&mut warm).unwrap();
        let mut b = batch(slots, 400, 1200);
        second.process(&mut b).unwrap();
        let mut resumed = alarms(&a);
        resumed.extend(alarms(&b));
        assert_eq!(resumed, every, "the warm-up raised: {:?}", alarms(&warm));
        assert!(alarms(&warm).is_empty());
        // Without the checkpoint the second pipeline would raise again what was raised.
        let mut fresh = build(slots);
        let mut c = batch(slots, 400, 1200);
        fresh.process(&mut c).unwrap();
        assert!(
            alarms(&c)
                .iter()
                .any(|e| e.1 < 450 && e.2 == EventKind::AlarmRaised)
        );
    }

    #[test]
    fn restore_refuses_what_it_cannot_read() {
        let mut s = build(1);
        assert!(s.restore(0, "movement/2 0 1").is_err());
        assert!(s.restore(0, "movement/1 3 1").is_err());
        assert!(
            s.restore(0, "movement/1 0 1 lean=0,0,NaN,NaN,0,NaN,NaN,0,NaN,NaN")
                .is_err()
        );
        assert!(s.restore(5, "movement/1 0 1").is_err());
        // A rule the site no longer has is passed over.
        assert!(
            s.restore(0, "movement/1 0 1 rate=1,1,0,NaN,0,NaN,NaN,0,NaN,NaN")
                .is_ok()
        );
    }
}
