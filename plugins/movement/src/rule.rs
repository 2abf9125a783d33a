//! One channel's state under one alarm rule: per level, since when the smoothed value has
//! been at or beyond its threshold and since when below its clear threshold; a level is
//! taken after `persistence_s` beyond, left after `persistence_s` below
//! `(1 - hysteresis) x threshold`. The channel's level is the highest level taken.

use inclino_sdk::{AlarmLevel, AlarmRule};

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RuleState {
    pub(crate) level: AlarmLevel,
    /// Per level (alert, alarm, action): whether it is taken.
    taken: [bool; 3],
    /// Since when the value has been >= the threshold, NaN while it is not.
    beyond_since_s: [f64; 3],
    /// Since when the value has been < the clear threshold, NaN while it is not.
    below_since_s: [f64; 3],
}

impl Default for RuleState {
    fn default() -> Self {
        Self {
            level: AlarmLevel::Normal,
            taken: [false; 3],
            beyond_since_s: [f64::NAN; 3],
            below_since_s: [f64::NAN; 3],
        }
    }
}

/// A change of a channel's level under a rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Transition {
    pub(crate) from: AlarmLevel,
    pub(crate) to: AlarmLevel,
    /// The threshold crossed: the new level's when rising, the clear threshold of the
    /// lowest level left when falling.
    pub(crate) threshold: f64,
}

impl RuleState {
    /// Takes the smoothed value at `t_s`, in the rule's unit.
    pub(crate) fn observe(&mut self, rule: &AlarmRule, t_s: f64, value: f64) -> Option<Transition> {
        for (k, threshold) in rule.thresholds.iter().enumerate() {
            let Some(threshold) = *threshold else {
                continue;
            };
            let clear = (1.0 - rule.hysteresis) * threshold;
            if value >= threshold {
                if self.beyond_since_s[k].is_nan() {
                    self.beyond_since_s[k] = t_s;
                }
            } else {
                self.beyond_since_s[k] = f64::NAN;
            }
            if value < clear {
                if self.below_since_s[k].is_nan() {
                    self.below_since_s[k] = t_s;
                }
            } else {
                self.below_since_s[k] = f64::NAN;
            }
            if !self.taken[k] && t_s - self.beyond_since_s[k] >= rule.persistence_s {
                self.taken[k] = true;
            } else if self.taken[k] && t_s - self.below_since_s[k] >= rule.persistence_s {
                self.taken[k] = false;
            }
        }
        let to = (0..3)
            .rev()
            .find(|&k| self.taken[k])
            .map_or(AlarmLevel::Normal, |k| AlarmLevel::RAISED[k]);
        let from = self.level;
        if to == from {
            return None;
        }
        self.level = to;
        let threshold = if to > from {
            rule.threshold(to).unwrap_or(f64::NAN)
        } else {
            // The lowest configured level above the new one is the one whose clearing
            // brought the level down.
            AlarmLevel::RAISED
                .iter()
                .filter(|l| **l > to)
                .find_map(|l| rule.threshold(*l))
                .map_or(f64::NAN, |t| (1.0 - rule.hysteresis) * t)
        };
        Some(Transition {
            from,
            to,
            threshold,
        })
    }

    /// The state as text for a checkpoint: level, then per level taken (0/1), beyond
    /// since and below since (Rust's round-trip float form; NaN as `NaN`).
    pub(crate) fn freeze(&self, out: &mut String) {
        use std::fmt::Write;
        let _ = write!(out, "{}", self.level as u32);
        for k in 0..3 {
            let _ = write!(
                out,
                ",{},{:?},{:?}",
                u8::from(self.taken[k]),
                self.beyond_since_s[k],
                self.below_since_s[k]
            );
        }
    }

    pub(crate) fn thaw(text: &str) -> Result<RuleState, String> {
        let cells: Vec<&str> = text.split(',').collect();
        if cells.len() != 10 {
            return Err(format!(
                "alarm state `{text}` has {} cells, not 10",
                cells.len()
            ));
        }
        let number = |c: &str| {
            c.parse::<f64>()
                .map_err(|_| format!("alarm state `{text}`: `{c}` is not a number"))
        };
        let level = cells[0]
            .parse::<u32>()
            .ok()
            .and_then(AlarmLevel::from_code)
            .ok_or_else(|| format!("alarm state `{text}`: `{}` is not a level", cells[0]))?;
        let mut s = RuleState {
            level,
            ..Default::default()
        };
        for k in 0..3 {
            s.taken[k] = match cells[1 + 3 * k] {
                "0" => false,
                "1" => true,
                c => return Err(format!("alarm state `{text}`: `{c}` is not 0 or 1")),
            };
            s.beyond_since_s[k] = number(cells[2 + 3 * k])?;
            s.below_since_s[k] = number(cells[3 + 3 * k])?;
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::{AlarmQuantity, AlarmUnit};

    fn rule(persistence_s: f64) -> AlarmRule {
        AlarmRule {
            line: 1,
            slots: vec![0],
            quantity: AlarmQuantity::Tilt,
            unit: AlarmUnit::MmPerM,
            thresholds: [Some(0.5), Some(1.0), Some(2.0)],
            persistence_s,
            hysteresis: 0.1,
        }
    }

    #[test]
    fn raised_after_persistence_and_cleared_by_hysteresis() {
        let r = rule(10.0);
        let mut s = RuleState::default();
        // 0.6 from t = 0: alert is taken at t = 10, not before.
        for t in 0..10 {
            assert_eq!(s.observe(&r, t as f64, 0.6), None, "t = {t}");
        }
        let up = s.observe(&r, 10.0, 0.6).unwrap();
        assert_eq!(
            (up.from, up.to, up.threshold),
            (AlarmLevel::Normal, AlarmLevel::Alert, 0.5)
        );
        // 0.46 is below the threshold but above the clear threshold 0.45: it stays.
        for t in 11..100 {
            assert_eq!(s.observe(&r, t as f64, 0.46), None);
        }
        // Below 0.45 from t = 100: cleared at t = 110.
        for t in 100..110 {
            assert_eq!(s.observe(&r, t as f64, 0.44), None);
        }
        let down = s.observe(&r, 110.0, 0.44).unwrap();
        assert_eq!(down.to, AlarmLevel::Normal);
        assert!((down.threshold - 0.45).abs() < 1e-15);
    }

    #[test]
    fn a_short_excursion_raises_nothing() {
        let r = rule(60.0);
        let mut s = RuleState::default();
        for t in 0..59 {
            assert_eq!(s.observe(&r, t as f64, 5.0), None);
        }
        assert_eq!(s.observe(&r, 59.0, 0.1), None);
        assert_eq!(s.level, AlarmLevel::Normal);
    }

    #[test]
    fn jumps_to_the_highest_level_held() {
        let r = rule(0.0);
        let mut s = RuleState::default();
        let t = s.observe(&r, 0.0, 2.5).unwrap();
        assert_eq!(
            (t.from, t.to, t.threshold),
            (AlarmLevel::Normal, AlarmLevel::Action, 2.0)
        );
        let t = s.observe(&r, 1.0, 1.5).unwrap();
        assert_eq!((t.from, t.to), (AlarmLevel::Action, AlarmLevel::Alarm));
        assert!((t.threshold - 1.8).abs() < 1e-15);
    }

    #[test]
    fn freeze_thaw_round_trip() {
        let r = rule(10.0);
        let mut s = RuleState::default();
        for t in 0..15 {
            s.observe(&r, t as f64 + 0.1, 1.2);
        }
        let mut text = String::new();
        s.freeze(&mut text);
        let back = RuleState::thaw(&text).unwrap();
        let mut again = String::new();
        back.freeze(&mut again);
        // NaN is not equal to itself: compare through the text form.
        assert_eq!(again, text);
        assert_eq!(back.level, AlarmLevel::Alarm);
        assert!(RuleState::thaw("1,0,1").is_err());
        assert!(RuleState::thaw("7,0,NaN,NaN,0,NaN,NaN,0,NaN,NaN").is_err());
    }
}
