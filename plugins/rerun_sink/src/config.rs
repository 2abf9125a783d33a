//! The site file's `[rerun]` table: how the sink decimates, how often it sends, and what
//! the blueprint shows. Every key has a default; unknown keys are refused.

use serde::Deserialize;

/// `[rerun]` in a site file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RerunConfig {
    /// Points per channel per second of sample time; each point is the last sample of its
    /// interval with the interval's min and max beside it. 0 keeps every sample.
    #[serde(default = "default_display_rate_hz")]
    pub display_rate_hz: f64,
    /// Wall seconds between sends of the buffered columns: the live viewer's lag. Longer
    /// gives fewer, larger chunks (a smaller file).
    #[serde(default = "default_send_interval_s")]
    pub send_interval_s: f64,
    /// Updates per second of sample time of the 3D structure, the tilt bar chart and the
    /// per-flag channel counts.
    #[serde(default = "default_structure_rate_hz")]
    pub structure_rate_hz: f64,
    /// Tilt change since the recording began, degrees, drawn fully red (0 is green).
    #[serde(default = "default_tilt_color_full_deg")]
    pub tilt_color_full_deg: f64,
    /// Channels that get their own detail tab (every quantity of that channel alone);
    /// empty: the first configured channel.
    #[serde(default)]
    pub detail_channels: Vec<u32>,
    /// Result batches the sink holds unread before the pipeline drops for it (at most 64).
    #[serde(default = "default_queue_batches")]
    pub queue_batches: usize,
    /// A monitoring site's overview: how many raised channels its state table lists
    /// (worst first; the normal channels nearest their thresholds follow).
    #[serde(default = "default_nearest_channels")]
    pub nearest_channels: usize,
    /// Valid samples of the moving median that ranks the channels and draws their
    /// smoothed change (odd). Unset: the site's `movement` stage's `smoothing_samples`
    /// (`inclino run` fills it in), else `DEFAULT_SMOOTHING_SAMPLES`.
    #[serde(default)]
    pub smoothing_samples: Option<usize>,
    /// The time line: "timestamp" (t_s is Unix time), "seconds" (any origin), or "auto"
    /// (timestamp when the first sample's t_s is after 2000-01-01).
    #[serde(default)]
    pub timeline: TimelineKind,
}

/// How `t_s` is shown on the time line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimelineKind {
    #[default]
    Auto,
    Timestamp,
    Seconds,
}

fn default_display_rate_hz() -> f64 {
    10.0
}
fn default_send_interval_s() -> f64 {
    1.0
}
fn default_structure_rate_hz() -> f64 {
    1.0
}
fn default_tilt_color_full_deg() -> f64 {
    0.01
}
fn default_queue_batches() -> usize {
    64
}
fn default_nearest_channels() -> usize {
    10
}
/// The `movement` stage's default window, the sink's when nothing else is said.
pub const DEFAULT_SMOOTHING_SAMPLES: usize = 61;

impl Default for RerunConfig {
    fn default() -> Self {
        Self {
            display_rate_hz: default_display_rate_hz(),
            send_interval_s: default_send_interval_s(),
            structure_rate_hz: default_structure_rate_hz(),
            tilt_color_full_deg: default_tilt_color_full_deg(),
            detail_channels: Vec::new(),
            queue_batches: default_queue_batches(),
            nearest_channels: default_nearest_channels(),
            smoothing_samples: None,
            timeline: TimelineKind::Auto,
        }
    }
}

/// A `[rerun]` value that cannot be used: the key and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("[rerun] {key}: {reason}")]
pub struct ConfigError {
    pub key: &'static str,
    pub reason: String,
}

impl RerunConfig {
    /// The window of the sink's moving median (see `smoothing_samples`).
    pub fn smoothing(&self) -> usize {
        self.smoothing_samples.unwrap_or(DEFAULT_SMOOTHING_SAMPLES)
    }

    /// Checks every value against the channels the site configures.
    pub fn validate(&self, channel_ids: &[u32]) -> Result<(), ConfigError> {
        let bad = |key: &'static str, reason: String| Err(ConfigError { key, reason });
        if !(self.display_rate_hz.is_finite() && self.display_rate_hz >= 0.0) {
            return bad(
                "display_rate_hz",
                format!(
                    "{} is not a rate: give points per second (> 0), or 0 to keep every sample",
                    self.display_rate_hz
                ),
            );
        }
        if !(self.send_interval_s.is_finite()
            && self.send_interval_s > 0.0
            && self.send_interval_s <= 3600.0)
        {
            return bad(
                "send_interval_s",
                format!("{} s: give seconds in (0, 3600]", self.send_interval_s),
            );
        }
        if !(self.structure_rate_hz.is_finite() && self.structure_rate_hz > 0.0) {
            return bad(
                "structure_rate_hz",
                format!("{}: give updates per second (> 0)", self.structure_rate_hz),
            );
        }
        if !(self.tilt_color_full_deg.is_finite() && self.tilt_color_full_deg > 0.0) {
            return bad(
                "tilt_color_full_deg",
                format!(
                    "{}: give a positive angle, degrees",
                    self.tilt_color_full_deg
                ),
            );
        }
        if !(1..=64).contains(&self.queue_batches) {
            return bad(
                "queue_batches",
                format!("{}: give 1 to 64 batches", self.queue_batches),
            );
        }
        if !(1..=100).contains(&self.nearest_channels) {
            return bad(
                "nearest_channels",
                format!("{}: give 1 to 100 channels", self.nearest_channels),
            );
        }
        if let Some(n) = self.smoothing_samples
            && (n.is_multiple_of(2) || !(1..=4001).contains(&n))
        {
            return bad(
                "smoothing_samples",
                format!("{n} is not an odd number in 1..=4001"),
            );
        }
        if let Some(id) = self
            .detail_channels
            .iter()
            .find(|id| !channel_ids.is_empty() && !channel_ids.contains(id))
        {
            return bad(
                "detail_channels",
                format!("channel {id} is not configured in [[channels]]"),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<RerunConfig, String> {
        toml::from_str::<RerunConfig>(text).map_err(|e| e.message().to_string())
    }

    #[test]
    fn an_empty_table_is_the_defaults() {
        assert_eq!(parse("").unwrap(), RerunConfig::default());
        assert!(RerunConfig::default().validate(&[1, 2]).is_ok());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused_by_name() {
        let e = parse("display_rate = 5").unwrap_err();
        assert!(e.contains("display_rate"), "{e}");
        assert!(e.contains("display_rate_hz"), "lists the known keys: {e}");
        let e = parse("timeline = \"wall\"").unwrap_err();
        assert!(e.contains("wall"), "{e}");
        let cases: [(&str, &str); 8] = [
            ("nearest_channels = 0", "nearest_channels"),
            ("smoothing_samples = 60", "smoothing_samples"),
            ("display_rate_hz = -1.0", "display_rate_hz"),
            ("send_interval_s = 0.0", "send_interval_s"),
            ("structure_rate_hz = 0.0", "structure_rate_hz"),
            ("tilt_color_full_deg = 0.0", "tilt_color_full_deg"),
            ("queue_batches = 65", "queue_batches"),
            ("detail_channels = [9]", "detail_channels"),
        ];
        for (text, key) in cases {
            let e = parse(text).unwrap().validate(&[1, 2]).unwrap_err();
            assert_eq!(e.key, key, "{text}");
            assert!(
                e.to_string().starts_with(&format!("[rerun] {key}: ")),
                "{e}"
            );
        }
        assert!(
            parse("display_rate_hz = 0.0")
                .unwrap()
                .validate(&[1])
                .is_ok(),
            "0 keeps every sample"
        );
    }
}
