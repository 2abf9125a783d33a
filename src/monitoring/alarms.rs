//! The site's `[[alarms]]` tables (docs/monitoring.md, "Alarm levels") and the channel
//! keys of monitoring, checked with messages that name the site file's line and key, and
//! resolved with the baseline file into the stages' `Monitoring`.

use std::collections::HashMap;
use std::path::Path;

use inclino_sdk::{
    AlarmQuantity, AlarmRule, AlarmUnit, ChannelContext, ChannelMonitoring, Monitoring,
};
use serde::Deserialize;
use toml::Spanned;

use super::baseline;

/// One `[[alarms]]` table as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlarmSection {
    channels: Spanned<ChannelsSpec>,
    quantity: Spanned<String>,
    unit: Spanned<String>,
    levels: Spanned<LevelsSection>,
    persistence_s: Option<Spanned<f64>>,
    hysteresis: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum ChannelsSpec {
    Word(String),
    Ids(Vec<u32>),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LevelsSection {
    alert: Option<f64>,
    alarm: Option<f64>,
    action: Option<f64>,
}

/// `persistence_s` when the table does not give it.
pub(crate) const DEFAULT_PERSISTENCE_S: f64 = 60.0;
/// `hysteresis` when the table does not give it.
pub(crate) const DEFAULT_HYSTERESIS: f64 = 0.1;

/// A channel's monitoring keys as the site file gives them.
#[derive(Debug, Clone, Default)]
pub struct ChannelKeys {
    pub line: usize,
    pub group: Option<String>,
    pub gauge_length_m: Option<f64>,
}

/// Everything of a site that monitoring needs, not yet resolved.
pub struct Sources<'a> {
    pub site_path: &'a Path,
    pub site_text: &'a str,
    pub site_name: &'a str,
    pub channels: &'a [ChannelContext],
    pub keys: &'a [ChannelKeys],
    pub alarms: Vec<Spanned<AlarmSection>>,
    /// `[site] baseline`, relative to the site file.
    pub baseline: Option<&'a str>,
}

/// A failure to resolve monitoring: a message that already names file and line.
#[derive(Debug, thiserror::Error)]
pub enum MonitoringError {
    #[error("{0}")]
    Site(String),
    #[error(transparent)]
    Baseline(#[from] baseline::BaselineError),
}

fn at(text: &str, offset: usize) -> usize {
    crate::toml_text::line_of(text, offset)
}

/// Checks the alarm tables and channel keys and reads the baseline file.
pub fn resolve(s: Sources<'_>) -> Result<Monitoring, MonitoringError> {
    let c = Checker { s: &s };
    let slot_of: HashMap<u32, u32> = s
        .channels
        .iter()
        .enumerate()
        .map(|(slot, c)| (c.id, slot as u32))
        .collect();
    let mut channels = c.channel_keys()?;
    let mut alarms = Vec::with_capacity(s.alarms.len());
    let mut rule_of: HashMap<(u32, AlarmQuantity), usize> = HashMap::new();
    for (index, spanned) in s.alarms.iter().enumerate() {
        let rule = c.rule(index, spanned, &slot_of)?;
        c.one_rule_per_quantity(index, &rule, &channels, &mut rule_of)?;
        alarms.push(rule);
    }
    if let Some(name) = s.baseline {
        let path = s.site_path.parent().unwrap_or(Path::new(".")).join(name);
        attach_baseline(&path, &s, &slot_of, &mut channels)?;
    }
    Ok(Monitoring { channels, alarms })
}

/// The checks of the site file's monitoring, each naming the file, line and key.
struct Checker<'s, 'a> {
    s: &'s Sources<'a>,
}

impl Checker<'_, '_> {
    fn site_error(&self, line: usize, message: String) -> MonitoringError {
        MonitoringError::Site(format!(
            "site file {}: line {line}: {message}",
            self.s.site_path.display()
        ))
    }

    /// Each channel's group and gauge length (checked), without a baseline yet.
    fn channel_keys(&self) -> Result<Vec<ChannelMonitoring>, MonitoringError> {
        for (k, c) in self.s.keys.iter().zip(self.s.channels) {
            if let Some(g) = k.gauge_length_m
                && !(g.is_finite() && g > 0.0)
            {
                return Err(self.site_error(
                    k.line,
                    format!(
                        "channel {}: key `gauge_length_m` = {g} is not a positive length in m",
                        c.id
                    ),
                ));
            }
        }
        Ok(self
            .s
            .keys
            .iter()
            .map(|k| ChannelMonitoring {
                group: k.group.clone(),
                gauge_length_m: k.gauge_length_m,
                baseline: None,
            })
            .collect())
    }

    /// `[[alarms]]` table `index` (from 0) checked key by key.
    fn rule(
        &self,
        index: usize,
        spanned: &Spanned<AlarmSection>,
        slot_of: &HashMap<u32, u32>,
    ) -> Result<AlarmRule, MonitoringError> {
        let line = at(self.s.site_text, spanned.span().start);
        let a = spanned.get_ref();
        let key_error = |span: std::ops::Range<usize>, key: &str, what: String| {
            self.site_error(
                at(self.s.site_text, span.start),
                format!("[[alarms]] {}: key `{key}`: {what}", index + 1),
            )
        };
        let quantity = AlarmQuantity::from_name(a.quantity.get_ref()).ok_or_else(|| {
            let known: Vec<&str> = AlarmQuantity::ALL.iter().map(|q| q.name()).collect();
            key_error(
                a.quantity.span(),
                "quantity",
                format!(
                    "`{}` is not a quantity; one of {}",
                    a.quantity.get_ref(),
                    known.join(", ")
                ),
            )
        })?;
        let unit = AlarmUnit::from_name(a.unit.get_ref())
            .filter(|u| quantity.units().contains(u))
            .ok_or_else(|| {
                let known: Vec<&str> = quantity.units().iter().map(|u| u.name()).collect();
                key_error(
                    a.unit.span(),
                    "unit",
                    format!(
                        "`{}` is not a unit of {}; one of {}",
                        a.unit.get_ref(),
                        quantity.name(),
                        known.join(", ")
                    ),
                )
            })?;
        let thresholds =
            levels(&a.levels, unit).map_err(|what| key_error(a.levels.span(), "levels", what))?;
        let persistence_s = match &a.persistence_s {
            Some(p) => {
                let v = *p.get_ref();
                if !(v.is_finite() && v >= 0.0) {
                    return Err(key_error(
                        p.span(),
                        "persistence_s",
                        format!("{v} is not a duration in s (0 or more)"),
                    ));
                }
                v
            }
            None => DEFAULT_PERSISTENCE_S,
        };
        let hysteresis = match &a.hysteresis {
            Some(h) => {
                let v = *h.get_ref();
                if !(v.is_finite() && (0.0..1.0).contains(&v)) {
                    return Err(key_error(
                        h.span(),
                        "hysteresis",
                        format!("{v} is not a fraction in [0, 1)"),
                    ));
                }
                v
            }
            None => DEFAULT_HYSTERESIS,
        };
        let slots: Vec<u32> = match a.channels.get_ref() {
            ChannelsSpec::Word(w) if w == "all" => (0..self.s.channels.len() as u32).collect(),
            ChannelsSpec::Word(w) => {
                return Err(key_error(
                    a.channels.span(),
                    "channels",
                    format!("`{w}` is not \"all\" or a list of channel ids"),
                ));
            }
            ChannelsSpec::Ids(ids) => {
                let mut slots = Vec::with_capacity(ids.len());
                for id in ids {
                    let slot = slot_of.get(id).ok_or_else(|| {
                        key_error(
                            a.channels.span(),
                            "channels",
                            format!("the site has no channel {id}"),
                        )
                    })?;
                    slots.push(*slot);
                }
                slots
            }
        };
        Ok(AlarmRule {
            line,
            slots,
            quantity,
            unit,
            thresholds,
            persistence_s,
            hysteresis,
        })
    }

    /// One rule per quantity a channel, and a displacement rule only on a channel with a
    /// gauge length.
    fn one_rule_per_quantity(
        &self,
        index: usize,
        rule: &AlarmRule,
        channels: &[ChannelMonitoring],
        rule_of: &mut HashMap<(u32, AlarmQuantity), usize>,
    ) -> Result<(), MonitoringError> {
        for &slot in &rule.slots {
            let id = self.s.channels[slot as usize].id;
            if let Some(other) = rule_of.insert((id, rule.quantity), index) {
                return Err(self.site_error(
                    rule.line,
                    format!(
                        "[[alarms]] {}: channel {id} already has a {} rule ([[alarms]] {}): one \
                         rule per quantity a channel",
                        index + 1,
                        rule.quantity.name(),
                        other + 1
                    ),
                ));
            }
            if rule.quantity == AlarmQuantity::Displacement
                && channels[slot as usize].gauge_length_m.is_none()
            {
                return Err(self.site_error(
                    rule.line,
                    format!(
                        "[[alarms]] {}: a displacement rule watches channel {id}, which has no \
                         `gauge_length_m`",
                        index + 1
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The thresholds of alert, alarm and action: at least one, each positive, increasing.
fn levels(levels: &Spanned<LevelsSection>, unit: AlarmUnit) -> Result<[Option<f64>; 3], String> {
    let l = levels.get_ref();
    let thresholds = [l.alert, l.alarm, l.action];
    let given: Vec<(&str, f64)> = ["alert", "alarm", "action"]
        .into_iter()
        .zip(thresholds)
        .filter_map(|(n, t)| t.map(|t| (n, t)))
        .collect();
    if given.is_empty() {
        return Err("give at least one of alert, alarm, action".into());
    }
    for (name, t) in &given {
        if !(t.is_finite() && *t > 0.0) {
            return Err(format!(
                "{name} = {t} is not a positive threshold in {}",
                unit.name()
            ));
        }
    }
    for pair in given.windows(2) {
        if pair[1].1 <= pair[0].1 {
            return Err(format!(
                "{} = {} is not above {} = {}: levels must increase (alert < alarm < action)",
                pair[1].0, pair[1].1, pair[0].0, pair[0].1
            ));
        }
    }
    Ok(thresholds)
}

/// Reads the baseline file at `path` into the channels, refusing one made for another
/// site, a channel the site lacks, or a sensor changed since (without a rebase).
fn attach_baseline(
    path: &Path,
    s: &Sources<'_>,
    slot_of: &HashMap<u32, u32>,
    channels: &mut [ChannelMonitoring],
) -> Result<(), MonitoringError> {
    let (header, loaded) = baseline::load(path)?;
    let invalid = |line: usize, message: String| baseline::BaselineError::Invalid {
        path: path.to_owned(),
        message: format!("line {line}: {message}"),
    };
    if header.site != s.site_name {
        return Err(invalid(
            1,
            format!(
                "[baseline] site = \"{}\" but the site file names \"{}\"",
                header.site, s.site_name
            ),
        )
        .into());
    }
    for l in loaded {
        let c = &l.channel;
        let Some(&slot) = slot_of.get(&c.id) else {
            return Err(invalid(
                l.line,
                format!("channel {}: the site has no channel {}", c.id, c.id),
            )
            .into());
        };
        let now = s.channels[slot as usize].sensor.serial.as_deref();
        if c.sensor_serial.as_deref() != now {
            let show = |s: Option<&str>| s.map_or("(none)".to_string(), |s| format!("\"{s}\""));
            return Err(invalid(
                l.line,
                format!(
                    "channel {}: key `sensor_serial` = {} but the channel's sensor file now \
                     says serial {}: the sensor was changed without a rebase (make its \
                     baseline with `inclino baseline --rebase {}`)",
                    c.id,
                    show(c.sensor_serial.as_deref()),
                    show(now),
                    c.id
                ),
            )
            .into());
        }
        channels[slot as usize].baseline = Some(c.to_context());
    }
    Ok(())
}
