//! The `[source]` table of a site file (docs/interfaces.md, "Site file"): where `inclino run`
//! takes raw samples from, read and checked with the site, so a mistake in it is named
//! by every command that reads the site, not first by `run`. The sources themselves are
//! `live`'s; `modbus` and `toa5_tail` check their own keys (with the site's channels and
//! files) when they open.

use std::path::PathBuf;

use serde::Deserialize;

/// How fast a recorded or simulated source runs: a factor on its own time, or as fast as
/// it can.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Speed {
    Factor(f64),
    Named(SpeedName),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeedName {
    Max,
}

impl Speed {
    /// Wall seconds per source second (0: no waiting).
    pub fn wall_per_source_s(self) -> f64 {
        match self {
            Speed::Factor(f) => 1.0 / f,
            Speed::Named(SpeedName::Max) => 0.0,
        }
    }
}

impl Default for Speed {
    fn default() -> Self {
        Speed::Factor(1.0)
    }
}

/// A temporary external magnetic anomaly (a crane that drives up, parks, and leaves).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnomalyEpisode {
    /// When it starts ramping up, seconds after the start.
    pub start_s: f64,
    /// Ramp up and ramp down, each, seconds.
    #[serde(default = "default_ramp_s")]
    pub ramp_s: f64,
    /// Time parked at full strength, seconds.
    pub hold_s: f64,
    /// The added field at the nearest sensor, nT, north/east/down.
    pub field_nt: [f64; 3],
    /// Where it parks on the site, metres (x north, y east, z down).
    pub position_m: [f64; 3],
    /// Distance at which its field has fallen to half, metres.
    #[serde(default = "default_half_distance_m")]
    pub half_distance_m: f64,
}

fn default_ramp_s() -> f64 {
    5.0
}
fn default_half_distance_m() -> f64 {
    10.0
}

/// `[source] type = "simulator"`: a structure whose sensors have exactly the errors their
/// calibration files describe, so every stage has work to do and the results show it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatorConfig {
    #[serde(default = "default_rate_hz")]
    pub rate_hz: f64,
    #[serde(default)]
    pub speed: Speed,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The first tick's `t_s`, s (default: the wall clock when the run starts); a fixed
    /// one makes a run's time stamps reproducible.
    #[serde(default)]
    pub start_t_s: Option<f64>,
    /// Accelerometer noise, g (1-sigma per axis).
    #[serde(default = "default_noise_g")]
    pub noise_g: f64,
    /// Magnetometer noise, nT.
    #[serde(default = "default_noise_nt")]
    pub noise_nt: f64,
    /// Settlement: zenith change per simulated hour, degrees (sped up for a demo).
    #[serde(default = "default_settlement")]
    pub settlement_deg_per_h: f64,
    /// Every sensor stands upright (axis 3 vertical: a dual-axis tiltmeter on a floor, whose
    /// tilt1 and tilt2 follow the settlement one to one). Default: most lie along the
    /// structure's beams and every eighth stands upright.
    #[serde(default)]
    pub upright: bool,
    #[serde(default = "default_temp_mean")]
    pub temperature_mean_c: f64,
    #[serde(default = "default_temp_amp")]
    pub temperature_amplitude_c: f64,
    #[serde(default = "default_temp_period")]
    pub temperature_period_s: f64,
    #[serde(default)]
    pub anomalies: Vec<AnomalyEpisode>,
    /// Sensor faults injected at random (`[source.faults]`); none when absent. Boxed:
    /// it is large and most sites have none.
    #[serde(default)]
    pub faults: Option<Box<FaultConfig>>,
}

/// `[source.faults]`: sensor and link faults injected at random times, each kind at its
/// own rate per channel-hour of simulated time (Poisson), from their own seeded generator
/// (the clean signals are the same with and without faults). Every rate defaults to 0.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultConfig {
    #[serde(default = "default_fault_seed")]
    pub seed: u64,
    /// One reading of a random axis NaN, +inf or -inf (a third each).
    #[serde(default)]
    pub invalid_per_h: f64,
    /// One reading of a random axis off by `spike_sigmas` of its noise, either sign.
    #[serde(default)]
    pub spike_per_h: f64,
    #[serde(default = "default_spike_sigmas")]
    pub spike_sigmas: f64,
    /// An accelerometer axis pinned at `saturation_g` (a shock beyond its range) for
    /// `saturation_s`.
    #[serde(default)]
    pub saturation_per_h: f64,
    #[serde(default = "default_saturation_g")]
    pub saturation_g: f64,
    #[serde(default = "default_saturation_s")]
    pub saturation_s: f64,
    /// A random axis repeats its reading for `stuck_s`.
    #[serde(default)]
    pub stuck_per_h: f64,
    #[serde(default = "default_stuck_s")]
    pub stuck_s: f64,
    /// The channel publishes nothing for `dropout_s` (its sequence numbers run on).
    #[serde(default)]
    pub dropout_per_h: f64,
    #[serde(default = "default_dropout_s")]
    pub dropout_s: f64,
    /// The same for `vanish_s`: long enough for the health stage to call it vanished.
    #[serde(default)]
    pub vanish_per_h: f64,
    #[serde(default = "default_vanish_s")]
    pub vanish_s: f64,
    /// One sample stamped `time_backwards_s` early.
    #[serde(default)]
    pub time_backwards_per_h: f64,
    #[serde(default = "default_time_backwards_s")]
    pub time_backwards_s: f64,
}

fn default_fault_seed() -> u64 {
    7
}
fn default_spike_sigmas() -> f64 {
    1000.0
}
fn default_saturation_g() -> f64 {
    2.5
}
fn default_saturation_s() -> f64 {
    1.0
}
fn default_stuck_s() -> f64 {
    5.0
}
fn default_dropout_s() -> f64 {
    0.5
}
fn default_vanish_s() -> f64 {
    30.0
}
fn default_time_backwards_s() -> f64 {
    1.0
}

impl SimulatorConfig {
    /// The values the keys cannot say by their type: a rate, a start time, the faults'.
    pub(crate) fn check(&self) -> Result<(), String> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 10_000.0) {
            return Err(format!(
                "[source] rate_hz = {}: give a rate in (0, 10000] Hz",
                self.rate_hz
            ));
        }
        if let Some(f) = &self.faults {
            f.check()?;
        }
        if let Some(t) = self.start_t_s
            && !t.is_finite()
        {
            return Err(format!("[source] start_t_s = {t}: give a time in seconds"));
        }
        Ok(())
    }
}

impl FaultConfig {
    fn check(&self) -> Result<(), String> {
        let rates = [
            ("invalid_per_h", self.invalid_per_h),
            ("spike_per_h", self.spike_per_h),
            ("saturation_per_h", self.saturation_per_h),
            ("stuck_per_h", self.stuck_per_h),
            ("dropout_per_h", self.dropout_per_h),
            ("vanish_per_h", self.vanish_per_h),
            ("time_backwards_per_h", self.time_backwards_per_h),
        ];
        for (key, v) in rates {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "[source.faults] {key} = {v}: give a rate per channel-hour, 0 or more"
                ));
            }
        }
        let positive = [
            ("spike_sigmas", self.spike_sigmas),
            ("saturation_g", self.saturation_g),
            ("saturation_s", self.saturation_s),
            ("stuck_s", self.stuck_s),
            ("dropout_s", self.dropout_s),
            ("vanish_s", self.vanish_s),
            ("time_backwards_s", self.time_backwards_s),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "[source.faults] {key} = {v}: give a positive number"
                ));
            }
        }
        Ok(())
    }
}

fn default_rate_hz() -> f64 {
    10.0
}
fn default_seed() -> u64 {
    1
}
fn default_noise_g() -> f64 {
    1e-5
}
fn default_noise_nt() -> f64 {
    1.0
}
fn default_settlement() -> f64 {
    0.5
}
fn default_temp_mean() -> f64 {
    15.0
}
fn default_temp_amp() -> f64 {
    8.0
}
fn default_temp_period() -> f64 {
    600.0
}

/// `[source] type = "csv"`: a raw samples file replayed at its own timing.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CsvSourceConfig {
    /// Relative to the site file.
    pub path: PathBuf,
    #[serde(default)]
    pub speed: Speed,
}

/// The `[source]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum SourceConfig {
    Simulator(SimulatorConfig),
    Csv(CsvSourceConfig),
    /// Raw samples come from other processes on the raw service.
    Ipc {},
    /// Modbus TCP or RTU devices (`modbus`: read from the site file's text, with spans).
    Modbus(serde::de::IgnoredAny),
    /// A Campbell TOA5 file followed as the logger appends to it (`toa5_tail`: read from
    /// the site file's text, with spans).
    Toa5Tail(serde::de::IgnoredAny),
}
