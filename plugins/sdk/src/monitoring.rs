//! What a site knows about the structure it watches, beside its sensors: each channel's
//! baseline (the reference reading the change is measured from), its place in the
//! structure (group, gauge length) and the alarm rules (`[[alarms]]`). Resolved and
//! checked by the runtime when the site loads; read by the `movement` stage.

use crate::alarm::{AlarmLevel, AlarmQuantity, AlarmUnit};

/// A channel's reference tilt (docs/monitoring.md, "Baselines").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelBaseline {
    /// The robust mean tilts over the baseline window, degrees.
    pub tilt1_deg: f64,
    pub tilt2_deg: f64,
    /// The change the channel had already shown when this baseline was made (a rebase
    /// after a sensor swap carries the old sensor's change on), degrees; 0 otherwise.
    pub carried_tilt1_deg: f64,
    pub carried_tilt2_deg: f64,
    /// The structure's own thermal tilt, removed from the change when present.
    pub thermal: Option<ThermalTilt>,
}

/// A linear thermal tilt of the structure (a wall that leans with the sun): the change
/// is corrected by `-coefficient x (temp_c - reference_temp_c)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThermalTilt {
    pub tilt1_deg_per_c: f64,
    pub tilt2_deg_per_c: f64,
    pub reference_temp_c: f64,
}

/// A channel's place on the structure, by slot.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ChannelMonitoring {
    /// `[[channels]] group`: a zone of the structure (overviews group channels by it).
    pub group: Option<String>,
    /// `[[channels]] gauge_length_m`: the length over which the tilt change is a
    /// displacement (`displacement_mm`).
    pub gauge_length_m: Option<f64>,
    /// From the site's baseline file; `None`: the channel has none.
    pub baseline: Option<ChannelBaseline>,
}

/// One `[[alarms]]` table, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct AlarmRule {
    /// Line of the table in the site file (for messages).
    pub line: usize,
    /// The channel slots it applies to.
    pub slots: Vec<u32>,
    pub quantity: AlarmQuantity,
    pub unit: AlarmUnit,
    /// Thresholds of alert, alarm and action, in `unit`; a level may be left out, those
    /// given increase.
    pub thresholds: [Option<f64>; 3],
    /// How long the smoothed value must stay beyond a threshold (or below its clear
    /// threshold) before the level changes, s.
    pub persistence_s: f64,
    /// A level clears below `(1 - hysteresis) x` its threshold.
    pub hysteresis: f64,
}

impl AlarmRule {
    /// The threshold of a raised level.
    pub fn threshold(&self, level: AlarmLevel) -> Option<f64> {
        match level {
            AlarmLevel::Normal => None,
            l => self.thresholds[l as usize - 1],
        }
    }
}

/// The site's monitoring, by slot.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Monitoring {
    /// Per slot (empty when the site configures nothing of it).
    pub channels: Vec<ChannelMonitoring>,
    pub alarms: Vec<AlarmRule>,
}

impl Monitoring {
    /// Slot's part (the default when the site configures none).
    pub fn channel(&self, slot: usize) -> ChannelMonitoring {
        self.channels.get(slot).cloned().unwrap_or_default()
    }
}
