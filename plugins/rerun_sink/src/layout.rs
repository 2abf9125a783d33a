//! Where things go in the recording: the entity paths, the quantities, the channel table
//! and its colours.
//!
//! A quantity is one entity (`series/<quantity>`) whose instances are the channels, in
//! site order (instance i is slot i; its series is named `ch <id>`). One send is then one
//! chunk per quantity whatever the number of channels: an entity per channel and quantity
//! costs a chunk each (about 1.3 kB of overhead in the file, and the SDK's time) per send.

use inclino_ipc::OrientationSample;

use crate::decimate::Q;

/// One quantity of a result sample, as plotted.
#[derive(Debug, Clone, Copy)]
pub struct Quantity {
    /// The entity path segment (the payload field's name).
    pub path: &'static str,
    /// View title.
    pub title: &'static str,
    pub get: fn(&OrientationSample) -> f64,
}

/// The plotted quantities, in the order of a `Point`'s arrays.
pub const QUANTITIES: [Quantity; Q - 1] = [
    Quantity {
        path: "zenith_deg",
        title: "zenith, deg",
        get: |s| s.zenith_deg,
    },
    Quantity {
        path: "azimuth_deg",
        title: "azimuth, deg",
        get: |s| s.azimuth_deg,
    },
    Quantity {
        path: "tilt1_deg",
        title: "tilt 1, deg",
        get: |s| s.tilt1_deg,
    },
    Quantity {
        path: "tilt2_deg",
        title: "tilt 2, deg",
        get: |s| s.tilt2_deg,
    },
    Quantity {
        path: "gravity_g",
        title: "|g|, g",
        get: |s| s.gravity_g,
    },
    Quantity {
        path: "field_nt",
        title: "|T|, nT",
        get: |s| s.field_nt,
    },
    Quantity {
        path: "dip_deg",
        title: "dip, deg",
        get: |s| s.dip_deg,
    },
    Quantity {
        path: "temp_c",
        title: "temperature, C",
        get: |s| s.temp_c,
    },
];

/// Index of tilt 1 and tilt 2 in `QUANTITIES`.
pub const TILT1: usize = 2;
pub const TILT2: usize = 3;
/// Index in a `Point`'s arrays of the tilt change, degrees: since the baseline where the
/// `movement` stage gives it, else since the channel's first sample.
pub const CHANGE: usize = Q - 1;

/// Derived per-channel series beside the quantities.
pub const TILT_CHANGE: &str = "tilt_change_deg";
pub const FLAGS: &str = "flags";

/// `series/<quantity>`: every channel's points.
pub fn series_path(quantity: &str) -> String {
    format!("series/{quantity}")
}

/// `envelope/<quantity>/min` and `/max`: every channel's interval extremes, at the rows
/// where some interval held more than one sample.
pub fn envelope_path(quantity: &str, end: &str) -> String {
    format!("envelope/{quantity}/{end}")
}

pub const STRUCTURE: &str = "structure";
pub const SENSORS: &str = "structure/sensors";
pub const AXES: &str = "structure/axes";
pub const OUTLINE: &str = "structure/outline";
pub const ANOMALIES: &str = "structure/anomalies";
pub const ANOMALY_VECTORS: &str = "structure/anomaly_vectors";
pub const TILT_BARS: &str = "summary/tilt_change_deg";
/// `summary/flags/<word>`: channels with that flag in the last structure interval.
pub const FLAG_COUNTS: &str = "summary/flags";
pub const EVENTS: &str = "events";
/// The sink's own accounting: what it received, missed and decimated.
pub const SINK: &str = "sink";
pub const SINK_LOG: &str = "sink/log";

/// A monitoring site (docs/rerun-monitoring.md): the change since baseline in the site's
/// alarm unit, `series/tilt_change_<unit>`.
pub fn change_path(unit: inclino_sdk::AlarmUnit) -> String {
    format!("series/tilt_change_{}", unit.name())
}
/// `thresholds/line<L>/<level>`: the thresholds of the tilt rule at line L of the site
/// file, in the plotted unit.
pub fn threshold_path(rule_line: usize, level: &str) -> String {
    format!("thresholds/line{rule_line}/{level}")
}
pub const THRESHOLDS: &str = "thresholds";
/// The channels at alarm or action and those without data, labelled, over the sensors.
pub const STATE_MARKERS: &str = "structure/state";
/// The state table (markdown).
pub const STATE_TABLE: &str = "overview/state";
/// `overview/levels/<state>`: how many channels are in each state.
pub const LEVEL_COUNTS: &str = "overview/levels";
/// `overview/nearest/ch<id>`: the smoothed change of the channels near their thresholds.
pub const NEAREST: &str = "overview/nearest";
/// `alarms/ch<id>`: the alarm and no-data events again, for the overview's log.
pub const ALARMS: &str = "alarms";

/// The channels the sink knows: the site's, in its order, then any that appear unannounced.
#[derive(Debug, Clone, Default)]
pub struct Channels {
    pub ids: Vec<u32>,
    /// Site position, metres (x north, y east, z down); placed on a spare row when unknown.
    pub positions_m: Vec<[f64; 3]>,
    pub configured: Vec<bool>,
}

impl Channels {
    /// The site's channels with their configured positions (`None`: not configured).
    pub fn new(ids: &[u32], positions_m: &[Option<[f64; 3]>]) -> Self {
        let mut c = Channels::default();
        for (i, id) in ids.iter().enumerate() {
            c.add(*id, positions_m.get(i).copied().flatten());
        }
        c
    }

    pub fn len(&self) -> usize {
        self.ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Adds a channel; one without a position goes on a row south of the structure, 5 m
    /// apart, so it is still drawn.
    pub fn add(&mut self, id: u32, position_m: Option<[f64; 3]>) -> usize {
        let p = position_m.unwrap_or_else(|| {
            let placed = self.configured.iter().filter(|c| !**c).count() as f64;
            let south = self
                .positions_m
                .iter()
                .zip(&self.configured)
                .filter(|(_, c)| **c)
                .map(|(p, _)| p[0])
                .fold(f64::NEG_INFINITY, f64::max);
            let south = if south.is_finite() { south } else { 0.0 };
            [south + 10.0, placed * 5.0, 0.0]
        });
        self.ids.push(id);
        self.positions_m.push(p);
        self.configured.push(position_m.is_some());
        self.ids.len() - 1
    }
}

/// A channel's colour, the same in every view: hues spread by the golden angle so that
/// neighbours in the table differ.
pub fn channel_color(slot: usize) -> [u8; 3] {
    let hue = (slot as f64 * 137.507_764) % 360.0;
    hsv(hue, 0.65, 0.95)
}

/// The colour of a tilt change: green at 0, yellow at half of `full_deg`, red at and
/// beyond it; grey when unknown. Quantised to 16 steps so small noise does not flicker.
pub fn tilt_color(change_deg: f64, full_deg: f64) -> [u8; 3] {
    if !change_deg.is_finite() {
        return [140, 140, 140];
    }
    let x = ((change_deg / full_deg).clamp(0.0, 1.0) * 15.0).round() / 15.0;
    hsv(120.0 * (1.0 - x), 0.9, 0.95)
}

fn hsv(h: f64, s: f64, v: f64) -> [u8; 3] {
    let c = v * s;
    let hp = h / 60.0;
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    let byte = |u: f64| ((u + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    [byte(r), byte(g), byte(b)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tilt_colours_run_green_to_red() {
        assert_eq!(tilt_color(0.0, 0.01), [24, 242, 24]);
        assert_eq!(tilt_color(0.02, 0.01), [242, 24, 24]);
        let mid = tilt_color(0.005, 0.01);
        assert!(mid[0] > 200 && mid[1] > 200 && mid[2] < 60, "{mid:?}");
        assert_eq!(tilt_color(f64::NAN, 0.01), [140, 140, 140]);
    }

    #[test]
    fn channels_without_a_position_are_still_placed_apart() {
        let mut c = Channels::new(&[1, 2], &[Some([0.0, 0.0, 0.0]), Some([35.0, 5.0, 0.0])]);
        let a = c.add(9, None);
        let b = c.add(10, None);
        assert_eq!(c.positions_m[a], [45.0, 0.0, 0.0]);
        assert_eq!(c.positions_m[b], [45.0, 5.0, 0.0]);
        assert_eq!(c.len(), 4);
    }

    #[test]
    fn neighbouring_channels_get_different_colours() {
        for s in 0..500 {
            assert_ne!(channel_color(s), channel_color(s + 1));
        }
    }
}
